//! Adam SGLD: the Langevin update of Adam LMCDQN (paper Algorithm 2, as the public code runs it).
//!
//! For gradient `g`, with no bias correction:
//!
//! ```text
//! m = b1 m + (1 - b1) g
//! v = b2 v + (1 - b2) g^2
//! w = w - lr g - lr a m / (sqrt(v) + eps) + noise_scale sqrt(2 lr) xi,   xi ~ N(0, I)
//! ```
//!
//! `noise_scale` is `beta^(-1/2)` for inverse temperature `beta`; `a` is the bias factor. The
//! paper prints the momentum term with a plus sign and no `lr`; the code's form above descends.
//! The noise comes from the run's own streams ([`NoiseStreams`]), one per lane, never from
//! Burn's global generator.

use std::sync::{Arc, Mutex};

use burn::optim::{LearningRate, ModuleOptimizer, Optimizer, RecordState, StateSink, StateSource};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::error::{AgentError, require};
use crate::fused::into_f32_vec;
use crate::rng::StreamRng;

/// Hyperparameters of [`AdamSgld`] (defaults: the public reference code's N-Chain settings,
/// `configs/nchain/REFERENCE.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdamSgldConfig {
    /// First-moment smoothing factor (paper: alpha_1).
    pub beta1: f64,
    /// Second-moment smoothing factor (paper: alpha_2).
    pub beta2: f64,
    /// Added to sqrt(v) against division by zero (paper: C_1).
    pub eps: f64,
    /// Bias factor: weight of the rescaled momentum (paper: a).
    pub a: f64,
    /// Noise scale beta^(-1/2) (paper: beta is the inverse temperature).
    pub noise_scale: f64,
}

impl Default for AdamSgldConfig {
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            a: 0.1,
            noise_scale: 1e-4,
        }
    }
}

impl AdamSgldConfig {
    /// Checks ranges; keys are relative to the config's own section.
    pub fn validate(&self) -> Result<(), AgentError> {
        for (key, value) in [("beta1", self.beta1), ("beta2", self.beta2)] {
            require((0.0..1.0).contains(&value), key, "in [0, 1)", value)?;
        }
        // Written so that NaN fails every check.
        require(self.eps > 0.0, "eps", "> 0", self.eps)?;
        require(self.a >= 0.0, "a", ">= 0", self.a)?;
        require(
            self.noise_scale >= 0.0,
            "noise_scale",
            ">= 0",
            self.noise_scale,
        )
    }

    /// The optimizer, drawing its noise from `noise`.
    pub fn init(&self, noise: NoiseStreams) -> ModuleOptimizer {
        AdamSgld {
            config: self.clone(),
            noise,
        }
        .into()
    }
}

/// Per-lane Gaussian noise streams, shared between the optimizer and the agent that owns it
/// (which saves them with checkpoints).
#[derive(Debug, Clone)]
pub struct NoiseStreams(Arc<Mutex<Vec<StreamRng>>>);

impl NoiseStreams {
    pub fn new(streams: Vec<StreamRng>) -> Self {
        Self(Arc::new(Mutex::new(streams)))
    }

    /// A copy of the streams' current states.
    pub fn snapshot(&self) -> Vec<StreamRng> {
        self.0.lock().expect("noise streams poisoned").clone()
    }

    pub fn restore(&self, streams: Vec<StreamRng>) {
        *self.0.lock().expect("noise streams poisoned") = streams;
    }

    /// Adds `scale * xi` to every element of `w`, `xi` standard normal, lane-major: lane `k`
    /// perturbs the `k`-th `len / lanes` block from its own stream, so a lane draws the same
    /// numbers whatever else shares the stack.
    fn add_scaled_normals(&self, w: &mut [f32], scale: f32) {
        let mut streams = self.0.lock().expect("noise streams poisoned");
        super::normals::add_scaled_normals(&mut streams, w, scale);
    }
}

/// The constants of one Adam step (without the noise), in f32.
#[derive(Debug, Clone, Copy)]
struct Moments {
    b1: f32,
    b2: f32,
    eps: f32,
    lr: f32,
    lr_a: f32,
}

crate::widest::widest! {
    /// The step on every element: `m`, `v`, then `w`. Written over zipped slices so that LLVM
    /// vectorises it (indexing four slices kept a bounds check per element, and the loop
    /// scalar), in the widest vectors the CPU has.
    fn moment_step(k: Moments, w: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
        let n = w.len();
        assert!(g.len() == n && m.len() == n && v.len() == n, "one moment per weight");
        let Moments { b1, b2, eps, lr, lr_a } = k;
        for (((wi, &gi), mi), vi) in w.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
            *mi = b1 * *mi + (1.0 - b1) * gi;
            *vi = b2 * *vi + (1.0 - b2) * gi * gi;
            *wi -= lr * gi + lr_a * *mi / (vi.sqrt() + eps);
        }
    }
}

/// The Adam SGLD optimizer; see the module documentation for the update.
#[derive(Debug, Clone)]
pub struct AdamSgld {
    config: AdamSgldConfig,
    noise: NoiseStreams,
}

/// Adam SGLD state of one parameter tensor: the two moment estimates, kept on the host.
///
/// The update runs on the host anyway (see [`AdamSgld::step`]), so keeping m and v there
/// saves two tensor reads and two tensor builds per parameter tensor and step.
#[derive(Debug, Clone)]
pub struct AdamSgldState<const D: usize> {
    pub shape: [usize; D],
    pub m: Vec<f32>,
    pub v: Vec<f32>,
}

impl<const D: usize> RecordState for AdamSgldState<D> {
    fn state_flatten(&self, prefix: &str, out: &mut StateSink) {
        out.push_tensor(prefix, "m", TensorData::new(self.m.clone(), self.shape));
        out.push_tensor(prefix, "v", TensorData::new(self.v.clone(), self.shape));
    }

    fn state_unflatten(prefix: &str, src: &mut StateSource, _device: &Device) -> Option<Self> {
        let m = src.take_tensor(prefix, "m")?;
        let v = src.take_tensor(prefix, "v")?;
        let shape: [usize; D] = m.shape().as_slice().try_into().ok()?;
        if v.shape().as_slice() != shape.as_slice() {
            return None;
        }
        Some(Self {
            shape,
            m: m.try_into_vec().ok()?,
            v: v.try_into_vec().ok()?,
        })
    }
}

impl Optimizer for AdamSgld {
    type State<const D: usize> = AdamSgldState<D>;

    /// One fused pass over the elements. On the CPU backends this project runs, reading a
    /// tensor's data is a copy of a few thousand floats, while the same update written as
    /// tensor ops costs ~17 dispatched ops (each allocating) per parameter tensor: the fused
    /// pass is what keeps the optimizer a small part of a gradient step.
    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        weight: Tensor<D>,
        grad: Tensor<D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<D>, Option<Self::State<D>>) {
        let c = &self.config;
        let device = weight.device();
        let shape = weight.shape();
        let n = shape.num_elements();
        let mut w = into_f32_vec(weight);
        let g = into_f32_vec(grad);
        // m and v start at zero (paper Algorithm 1, line 1).
        let mut state = state.unwrap_or_else(|| AdamSgldState {
            shape: shape.dims(),
            m: vec![0.0; n],
            v: vec![0.0; n],
        });
        let (m, v) = (&mut state.m, &mut state.v);
        let moments = Moments {
            b1: c.beta1 as f32,
            b2: c.beta2 as f32,
            eps: c.eps as f32,
            lr: lr as f32,
            lr_a: (lr * c.a) as f32,
        };
        moment_step(moments, &mut w, &g, m, v);
        if c.noise_scale > 0.0 {
            let scale = (c.noise_scale * (2.0 * lr).sqrt()) as f32;
            self.noise.add_scaled_normals(&mut w, scale);
        }
        let weight = Tensor::<D>::from_data(TensorData::new(w, shape), &device);
        (weight, Some(state))
    }

    /// The state lives on the host, whatever the parameter's device.
    fn to_device<const D: usize>(state: Self::State<D>, _device: &Device) -> Self::State<D> {
        state
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream;
    use burn::module::{Module, Param, ParamId};
    use burn::optim::GradientsParams;
    use rand_distr::{Distribution, StandardNormal};

    #[derive(Module, Debug)]
    struct Scalar2 {
        w: Param<Tensor<1>>,
    }

    fn device() -> Device {
        #[allow(deprecated)]
        Device::ndarray().autodiff()
    }

    /// One parameter vector `w` with loss `sum(g * w)`, so the gradient is exactly `g`.
    fn step_once(
        config: &AdamSgldConfig,
        optim: &mut ModuleOptimizer,
        w: Vec<f32>,
        g: &[f32],
        lr: f64,
    ) -> Vec<f32> {
        let device = device();
        let n = w.len();
        let model = Scalar2 {
            w: Param::initialized(
                ParamId::from(0),
                Tensor::from_data(TensorData::new(w, [n]), &device).require_grad(),
            ),
        };
        let g_t = Tensor::<1>::from_data(TensorData::new(g.to_vec(), [n]), &device);
        let loss = (model.w.val() * g_t).sum();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let _ = config;
        let model = optim.step(lr, model, grads);
        model.w.val().try_into_vec_as::<f32>().unwrap()
    }

    #[test]
    fn matches_the_formula_on_a_hand_computed_case() {
        let config = AdamSgldConfig {
            noise_scale: 0.0,
            ..Default::default()
        };
        let mut optim = config.init(NoiseStreams::new(vec![stream(0, "noise")]));
        // Step 1: m = 0.05, v = 0.00025, m / (sqrt(v) + eps) = 3.1622757,
        // w = 1 - 0.1 * 0.5 - 0.1 * 0.1 * 3.1622757 = 0.91837724.
        let w1 = step_once(&config, &mut optim, vec![1.0], &[0.5], 0.1);
        assert!((w1[0] - 0.918_377_2).abs() < 1e-6, "{w1:?}");
        // Step 2 with g = -1: m = 0.9 * 0.05 - 0.1 = -0.055,
        // v = 0.999 * 0.00025 + 0.001 = 0.00124975, sqrt(v) = 0.035352086,
        // w = 0.91837724 + 0.1 + 0.01 * 0.055 / 0.035352086 = 1.0339349.
        let w2 = step_once(&config, &mut optim, w1, &[-1.0], 0.1);
        assert!((w2[0] - 1.033_935).abs() < 1e-6, "{w2:?}");
    }

    #[test]
    fn noise_is_scaled_gaussian_from_the_lane_stream() {
        let lr = 0.01;
        let clean = AdamSgldConfig {
            noise_scale: 0.0,
            ..Default::default()
        };
        let noisy = AdamSgldConfig {
            noise_scale: 0.3,
            ..Default::default()
        };
        let w0 = vec![0.5, -0.25, 1.0, 2.0];
        let g = [0.1, -0.2, 0.3, 0.0];
        let mut clean_optim = clean.init(NoiseStreams::new(vec![stream(3, "noise")]));
        let mut noisy_optim = noisy.init(NoiseStreams::new(vec![stream(3, "noise")]));
        let w_clean = step_once(&clean, &mut clean_optim, w0.clone(), &g, lr);
        let w_noisy = step_once(&noisy, &mut noisy_optim, w0, &g, lr);
        let mut rng = stream(3, "noise");
        for i in 0..4 {
            let xi: f32 = StandardNormal.sample(&mut rng);
            let expected = 0.3 * (2.0 * lr as f32).sqrt() * xi;
            assert!(
                (w_noisy[i] - w_clean[i] - expected).abs() < 1e-6,
                "element {i}"
            );
        }
    }

    #[test]
    fn state_survives_a_save_load_round_trip() {
        let config = AdamSgldConfig {
            noise_scale: 0.0,
            ..Default::default()
        };
        let mut optim = config.init(NoiseStreams::new(vec![stream(0, "noise")]));
        let w1 = step_once(&config, &mut optim, vec![1.0, 2.0], &[0.5, 0.25], 0.1);
        let bytes = optim.into_bytes().unwrap();
        let mut restored = config
            .init(NoiseStreams::new(vec![stream(0, "noise")]))
            .from_bytes(bytes)
            .unwrap();
        let a = step_once(&config, &mut optim, w1.clone(), &[-1.0, 0.5], 0.1);
        let b = step_once(&config, &mut restored, w1, &[-1.0, 0.5], 0.1);
        assert_eq!(a, b);
    }

    #[test]
    fn validate_names_the_key() {
        let err = AdamSgldConfig {
            beta2: 1.0,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert!(err.to_string().contains("`beta2`"), "{err}");
    }
}
