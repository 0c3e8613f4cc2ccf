//! The Q-network: an MLP whose every parameter has a leading lane dimension.
//!
//! A lane is one independent run (one seed). Weights are `[lanes, in, out]`, biases
//! `[lanes, 1, out]`, inputs `[lanes, batch, in]`; a batched matmul runs every lane at the cost
//! of little more than one. Lane `k` of a stack computes exactly what the same seed computes
//! alone: the lanes never mix, and each lane's initial weights come from its own stream.
//!
//! A plain network ([`FlatMlp`]) holds all of them in one `[lanes, n]` tensor, lane `k`'s row
//! its W1, b1, W2, b2, ...: the whole network is one fused op, one autodiff node and one
//! optimizer pass, at the numbers of the same layers held apart.
//!
//! A network can be *noisy* (NoisyNet, Fortunato et al. 2018): every layer then also has
//! factorised Gaussian noise scales `sigma`, and a forward pass with a [`WeightNoise`] sample
//! uses the weights `mu + sigma * (f(eps_in) f(eps_out)^T)`; without a sample it uses the mean
//! weights `mu`.

use burn::module::{Module, Param, ParamId};
use burn::tensor::activation;
use burn::tensor::{Device, Tensor, TensorData};
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

use crate::AgentError;
use crate::fused::{lane_linear, lane_mlp, layer_blocks, row_len};
use crate::rng::StreamRng;

/// The factorised noise scales of one noisy layer.
#[derive(Module, Debug)]
pub struct NoiseScales {
    /// `[lanes, in, out]`.
    pub weight: Param<Tensor<3>>,
    /// `[lanes, 1, out]`.
    pub bias: Param<Tensor<3>>,
}

/// One factorised noisy layer (NoisyNet) for all lanes.
#[derive(Module, Debug)]
pub struct LaneLinear {
    /// `[lanes, in, out]`: the mean weights `mu`.
    pub weight: Param<Tensor<3>>,
    /// `[lanes, 1, out]`.
    pub bias: Param<Tensor<3>>,
    pub sigma: NoiseScales,
}

/// One sample of factorised noise for one layer: `f(eps)` with `f(x) = sign(x) sqrt(|x|)`.
#[derive(Debug, Clone)]
pub struct LayerNoise {
    /// `[lanes, rows, in]`, `rows` 1 (one sample for the whole batch) or the batch's rows.
    pub input: Tensor<3>,
    /// `[lanes, rows, out]`.
    pub output: Tensor<3>,
}

/// A noise sample for every layer of a noisy network.
pub type WeightNoise = Vec<LayerNoise>;

impl LaneLinear {
    /// `x W + b`, then ReLU if `relu`. With noise, `W = mu + sigma_w * (e_in e_out^T)` and
    /// `b = mu_b + sigma_b * e_out`, computed without forming `W`:
    /// `x (sigma_w * e_in e_out^T) = ((x * e_in) sigma_w) * e_out`.
    fn forward(&self, x: Tensor<3>, noise: Option<&LayerNoise>, relu: bool) -> Tensor<3> {
        match noise {
            Some(noise) => {
                let mean = x.clone().matmul(self.weight.val()) + self.bias.val();
                let scaled = (x * noise.input.clone()).matmul(self.sigma.weight.val())
                    + self.sigma.bias.val();
                let z = mean + scaled * noise.output.clone();
                if relu { activation::relu(z) } else { z }
            }
            // The mean layer is one fused op (bit-identical to the composed ops, cheaper).
            None => lane_linear(x, self.weight.val(), self.bias.val(), relu),
        }
    }
}

/// A plain MLP whose parameters are one tensor: lane `k`'s row holds its W1, b1, W2, b2, ...
/// (each in the row-major layout of a `[in, out]` weight), so a forward pass is one fused op
/// and its backward one autodiff node with one gradient, and an optimizer step one pass.
#[derive(Module, Debug)]
pub struct FlatMlp {
    /// `[lanes, n_params]`, laid out by [`layer_blocks`] of `sizes`.
    pub params: Param<Tensor<2>>,
    /// Layer sizes `[input, hidden..., outputs]`.
    #[module(skip)]
    pub sizes: Vec<usize>,
}

/// A noisy MLP (NoisyNet), layer by layer: a noise sample changes every layer's weights.
#[derive(Module, Debug)]
pub struct NoisyMlp {
    pub layers: Vec<LaneLinear>,
}

/// An MLP Q-network with ReLU hidden layers, for `lanes` independent runs.
#[derive(Module, Debug)]
pub enum QNetwork {
    Plain(FlatMlp),
    Noisy(NoisyMlp),
}

/// Host copy of a network's parameters, one vector per weight and bias in layer order
/// (weight then bias, lane-major); a noisy network appends every layer's sigma weight and
/// bias after them. The checkpoint format of both kinds of network.
pub type HostParams = Vec<Vec<f32>>;

/// The shape of a network stack.
#[derive(Debug, Clone, PartialEq)]
pub struct NetShape {
    /// Layer sizes `[input, hidden..., outputs]`.
    pub sizes: Vec<usize>,
    pub lanes: usize,
    /// NoisyNet's sigma0: `Some` makes every layer noisy, its sigma starting at
    /// `sigma0 / sqrt(fan_in)`.
    pub noisy_sigma0: Option<f64>,
}

impl NetShape {
    /// The shape of every [`HostParams`] tensor, in its order.
    fn host_shapes(&self) -> Vec<[usize; 3]> {
        let layers = self
            .sizes
            .windows(2)
            .map(|pair| [[self.lanes, pair[0], pair[1]], [self.lanes, 1, pair[1]]]);
        let copies = if self.noisy_sigma0.is_some() { 2 } else { 1 };
        layers.collect::<Vec<_>>().repeat(copies).concat()
    }

    /// The shape of every parameter tensor, by [`ParamId`].
    pub fn param_shapes(&self) -> Vec<Vec<usize>> {
        match self.noisy_sigma0 {
            None => {
                let n_params = row_len(&layer_blocks(&self.sizes));
                vec![vec![self.lanes, n_params]]
            }
            Some(_) => self
                .host_shapes()
                .iter()
                .map(|dims| dims.to_vec())
                .collect(),
        }
    }
}

impl QNetwork {
    /// Initialised like PyTorch's `nn.Linear` (weights and biases uniform in
    /// `±1/sqrt(fan_in)`, which is also NoisyNet's `mu` init), lane `k` from `init_rngs[k]`:
    /// for each layer, lane by lane, its weight then its bias.
    pub fn new(shape: &NetShape, init_rngs: &mut [StreamRng], device: &Device) -> Self {
        let lanes = init_rngs.len();
        debug_assert_eq!(lanes, shape.lanes);
        let mut host: HostParams = Vec::new();
        for pair in shape.sizes.windows(2) {
            let (fan_in, fan_out) = (pair[0], pair[1]);
            let bound = 1.0 / (fan_in as f32).sqrt();
            let mut weight = Vec::with_capacity(lanes * fan_in * fan_out);
            let mut bias = Vec::with_capacity(lanes * fan_out);
            for rng in init_rngs.iter_mut() {
                weight.extend((0..fan_in * fan_out).map(|_| rng.random_range(-bound..bound)));
                bias.extend((0..fan_out).map(|_| rng.random_range(-bound..bound)));
            }
            host.push(weight);
            host.push(bias);
        }
        if let Some(sigma0) = shape.noisy_sigma0 {
            for pair in shape.sizes.windows(2) {
                let sigma = (sigma0 / (pair[0] as f64).sqrt()) as f32;
                host.push(vec![sigma; lanes * pair[0] * pair[1]]);
                host.push(vec![sigma; lanes * pair[1]]);
            }
        }
        Self::from_host(shape, &host, device).expect("sizes match by construction")
    }

    /// Rebuilds a network from [`QNetwork::to_host`] output. Parameter ids are fixed by
    /// position (a plain network's one tensor is id 0), so optimizer state saved with a
    /// checkpoint finds its parameters again.
    pub fn from_host(
        shape: &NetShape,
        host: &HostParams,
        device: &Device,
    ) -> Result<Self, AgentError> {
        let shapes = shape.host_shapes();
        if host.len() != shapes.len() {
            return Err(AgentError::Checkpoint(format!(
                "network has {} parameter tensors, expected {}",
                host.len(),
                shapes.len()
            )));
        }
        for (values, dims) in host.iter().zip(&shapes) {
            let expected = dims.iter().product::<usize>();
            if values.len() != expected {
                return Err(AgentError::ShapeMismatch {
                    what: "checkpointed parameter",
                    got: values.len(),
                    expected,
                });
            }
        }
        let param = |idx: usize, values: Vec<f32>, dims: [usize; 3]| {
            Param::initialized(ParamId::from(idx as u64), leaf(values, dims, device))
        };
        if shape.noisy_sigma0.is_none() {
            let lanes = shape.lanes;
            let blocks = layer_blocks(&shape.sizes);
            let n_params = row_len(&blocks);
            let mut rows = Vec::with_capacity(lanes * n_params);
            for lane in 0..lanes {
                for (tensor, dims) in host.iter().zip(&shapes) {
                    let per_lane = dims[1] * dims[2];
                    rows.extend_from_slice(&tensor[lane * per_lane..(lane + 1) * per_lane]);
                }
            }
            return Ok(QNetwork::Plain(FlatMlp {
                params: Param::initialized(ParamId::from(0), leaf(rows, [lanes, n_params], device)),
                sizes: shape.sizes.clone(),
            }));
        }
        let n_layers = shape.sizes.len() - 1;
        let layers = (0..n_layers)
            .map(|layer| {
                let (mu, sigma) = (2 * layer, 2 * (n_layers + layer));
                LaneLinear {
                    weight: param(mu, host[mu].clone(), shapes[mu]),
                    bias: param(mu + 1, host[mu + 1].clone(), shapes[mu + 1]),
                    sigma: NoiseScales {
                        weight: param(sigma, host[sigma].clone(), shapes[sigma]),
                        bias: param(sigma + 1, host[sigma + 1].clone(), shapes[sigma + 1]),
                    },
                }
            })
            .collect();
        Ok(QNetwork::Noisy(NoisyMlp { layers }))
    }

    /// Copies every parameter to the host (for checkpoints), as [`HostParams`]: a plain
    /// network's rows are split into its weights and biases.
    pub fn to_host(&self) -> Result<HostParams, AgentError> {
        match self {
            QNetwork::Plain(net) => {
                let rows = read(net.params.val())?;
                let blocks = layer_blocks(&net.sizes);
                let n_params = row_len(&blocks);
                let lanes = rows.len() / n_params.max(1);
                let mut host: HostParams = Vec::with_capacity(2 * blocks.len());
                for block in &blocks {
                    for range in [block.weight(), block.bias()] {
                        let mut tensor = Vec::with_capacity(lanes * range.len());
                        for row in rows.chunks_exact(n_params) {
                            tensor.extend_from_slice(&row[range.clone()]);
                        }
                        host.push(tensor);
                    }
                }
                Ok(host)
            }
            QNetwork::Noisy(net) => {
                let mut host = Vec::with_capacity(4 * net.layers.len());
                for layer in &net.layers {
                    host.push(read(layer.weight.val())?);
                    host.push(read(layer.bias.val())?);
                }
                for layer in &net.layers {
                    host.push(read(layer.sigma.weight.val())?);
                    host.push(read(layer.sigma.bias.val())?);
                }
                Ok(host)
            }
        }
    }

    /// Q-values `[lanes, batch, outputs]` for observations `[lanes, batch, input]`, with the
    /// noise sample `noise` in a noisy network, else with the (mean) weights. A plain network
    /// has no noise to apply; nothing draws a sample for one.
    pub fn forward(&self, mut x: Tensor<3>, noise: Option<&WeightNoise>) -> Tensor<3> {
        match self {
            QNetwork::Plain(net) => {
                debug_assert!(noise.is_none(), "a plain network takes no weight noise");
                lane_mlp(x, net.params.val(), &net.sizes)
            }
            QNetwork::Noisy(net) => {
                let last = net.layers.len() - 1;
                for (idx, layer) in net.layers.iter().enumerate() {
                    x = layer.forward(x, noise.map(|n| &n[idx]), idx < last);
                }
                x
            }
        }
    }

    /// A network without parameters, holding the place of one that is moved out and back
    /// (an optimizer step takes the network by value).
    pub fn placeholder() -> Self {
        QNetwork::Noisy(NoisyMlp { layers: Vec::new() })
    }
}

/// A parameter tensor of `values`, tracked on an autodiff device.
fn leaf<const D: usize>(values: Vec<f32>, dims: [usize; D], device: &Device) -> Tensor<D> {
    let tensor = Tensor::from_data(TensorData::new(values, dims), device);
    if device.is_autodiff() {
        tensor.require_grad()
    } else {
        tensor
    }
}

fn read<const D: usize>(tensor: Tensor<D>) -> Result<Vec<f32>, AgentError> {
    tensor
        .try_into_vec_as::<f32>()
        .map_err(|e| AgentError::Tensor(format!("{e:?}")))
}

/// Draws factorised noise samples for a noisy network, one stream per lane.
#[derive(Debug, Clone)]
pub struct NoiseSampler {
    /// Layer sizes `[input, hidden..., outputs]`.
    sizes: Vec<usize>,
    /// One stream per network lane.
    pub rngs: Vec<StreamRng>,
}

impl NoiseSampler {
    pub fn new(sizes: &[usize], rngs: Vec<StreamRng>) -> Self {
        Self {
            sizes: sizes.to_vec(),
            rngs,
        }
    }

    /// `samples` independent noise samples per lane, each shared by `rows_per_sample`
    /// consecutive rows of a `[lanes, samples * rows_per_sample, ...]` input (with one sample
    /// the tensors have a single row and broadcast over the batch). Lane by lane, layer by
    /// layer, each sample draws `in` then `out` standard normals from the lane's stream.
    pub fn sample(
        &mut self,
        samples: usize,
        rows_per_sample: usize,
        device: &Device,
    ) -> WeightNoise {
        let lanes = self.rngs.len();
        let rows = if samples == 1 {
            1
        } else {
            samples * rows_per_sample
        };
        let repeat = if samples == 1 { 1 } else { rows_per_sample };
        let n_layers = self.sizes.len() - 1;
        let mut inputs: Vec<Vec<f32>> = vec![Vec::new(); n_layers];
        let mut outputs: Vec<Vec<f32>> = vec![Vec::new(); n_layers];
        let mut eps = Vec::new();
        for rng in self.rngs.iter_mut() {
            for _ in 0..samples {
                for (layer, pair) in self.sizes.windows(2).enumerate() {
                    for (width, out) in [
                        (pair[0], &mut inputs[layer]),
                        (pair[1], &mut outputs[layer]),
                    ] {
                        eps.clear();
                        eps.extend((0..width).map(|_| {
                            let x: f32 = StandardNormal.sample(rng);
                            x.signum() * x.abs().sqrt()
                        }));
                        for _ in 0..repeat {
                            out.extend_from_slice(&eps);
                        }
                    }
                }
            }
        }
        self.sizes
            .windows(2)
            .zip(inputs.into_iter().zip(outputs))
            .map(|(pair, (input, output))| LayerNoise {
                input: Tensor::from_data(TensorData::new(input, [lanes, rows, pair[0]]), device),
                output: Tensor::from_data(TensorData::new(output, [lanes, rows, pair[1]]), device),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream;
    use burn::tensor::Device;

    fn device() -> Device {
        #[allow(deprecated)]
        Device::ndarray()
    }

    fn shape(sizes: &[usize], lanes: usize, noisy_sigma0: Option<f64>) -> NetShape {
        NetShape {
            sizes: sizes.to_vec(),
            lanes,
            noisy_sigma0,
        }
    }

    #[test]
    fn a_lane_of_a_stack_equals_the_same_seed_alone() {
        let device = device();
        let sizes = [3, 8, 2];
        let mut alone_rng = [stream(2, "init")];
        let alone = QNetwork::new(&shape(&sizes, 1, None), &mut alone_rng, &device);
        let mut stack_rngs = [stream(1, "init"), stream(2, "init"), stream(3, "init")];
        let stack = QNetwork::new(&shape(&sizes, 3, None), &mut stack_rngs, &device);

        let obs: Vec<f32> = (0..3 * 5 * 3).map(|i| (i as f32 * 0.37).sin()).collect();
        let lane_obs = obs[15..30].to_vec();
        let q_stack = stack.forward(
            Tensor::from_data(TensorData::new(obs, [3, 5, 3]), &device),
            None,
        );
        let q_alone = alone.forward(
            Tensor::from_data(TensorData::new(lane_obs, [1, 5, 3]), &device),
            None,
        );
        let q_stack = q_stack.try_into_vec_as::<f32>().unwrap();
        let q_alone = q_alone.try_into_vec_as::<f32>().unwrap();
        assert_eq!(&q_stack[10..20], &q_alone[..]);
    }

    #[test]
    fn a_plain_network_keeps_its_host_params_in_one_row_per_lane() {
        let device = device();
        let net_shape = shape(&[3, 4, 2], 2, None);
        let shapes = net_shape.host_shapes();
        let host: HostParams = shapes
            .iter()
            .enumerate()
            .map(|(t, dims)| {
                let len = dims.iter().product::<usize>();
                (0..len).map(|i| (100 * t + i) as f32).collect()
            })
            .collect();
        let net = QNetwork::from_host(&net_shape, &host, &device).unwrap();
        assert_eq!(net.to_host().unwrap(), host);
        // Lane 1's row is its W1, b1, W2, b2.
        let QNetwork::Plain(flat) = &net else {
            panic!("a network without sigma0 is plain");
        };
        let rows = flat.params.val().try_into_vec_as::<f32>().unwrap();
        let lane_1: Vec<f32> = host
            .iter()
            .zip(&shapes)
            .flat_map(|(tensor, dims)| {
                let per_lane = dims[1] * dims[2];
                tensor[per_lane..2 * per_lane].to_vec()
            })
            .collect();
        assert_eq!(rows[rows.len() / 2..], lane_1[..]);
        let err = QNetwork::from_host(&net_shape, &host[..3].to_vec(), &device).unwrap_err();
        assert!(err.to_string().contains("3 parameter tensors"), "{err}");
    }

    #[test]
    fn noise_samples_have_the_layer_shapes() {
        let device = device();
        let mut sampler = NoiseSampler::new(&[5, 4, 3], vec![stream(1, "n"), stream(2, "n")]);
        let one = sampler.sample(1, 32, &device);
        assert_eq!(one.len(), 2);
        assert_eq!(one[0].input.dims(), [2, 1, 5]);
        assert_eq!(one[0].output.dims(), [2, 1, 4]);
        assert_eq!(one[1].input.dims(), [2, 1, 4]);
        assert_eq!(one[1].output.dims(), [2, 1, 3]);
        // Three samples for three minibatches of 2 rows: each sample repeated over its rows.
        let three = sampler.sample(3, 2, &device);
        assert_eq!(three[1].output.dims(), [2, 6, 3]);
        let out = three[1].output.clone().try_into_vec_as::<f32>().unwrap();
        assert_eq!(out[0..3], out[3..6]);
        assert_ne!(out[0..3], out[6..9]);
        // f(x) = sign(x) sqrt(|x|) of standard normals, lane 0 from its own stream.
        let mut rng = stream(1, "n");
        let x: f32 = StandardNormal.sample(&mut rng);
        let first = one[0].input.clone().try_into_vec_as::<f32>().unwrap()[0];
        assert_eq!(first, x.signum() * x.abs().sqrt());
    }

    #[test]
    fn a_noisy_layer_uses_mu_plus_sigma_times_the_outer_noise_product() {
        let device = device();
        let net_shape = shape(&[2, 3], 1, Some(0.5));
        let net = QNetwork::new(&net_shape, &mut [stream(4, "init")], &device);
        let host = net.to_host().unwrap();
        assert_eq!(host.len(), 4, "mu_w, mu_b, sigma_w, sigma_b");
        let sigma = 0.5 / 2f32.sqrt();
        assert!(host[2].iter().chain(&host[3]).all(|&s| s == sigma));
        let bound = 1.0 / 2f32.sqrt();
        assert!(host[0].iter().all(|w| w.abs() <= bound));

        let mut sampler = NoiseSampler::new(&[2, 3], vec![stream(1, "noise")]);
        let noise = sampler.sample(1, 1, &device);
        let e_in = noise[0].input.clone().try_into_vec_as::<f32>().unwrap();
        let e_out = noise[0].output.clone().try_into_vec_as::<f32>().unwrap();
        let x = [0.7f32, -1.3];
        let q = net
            .forward(
                Tensor::from_data(TensorData::new(x.to_vec(), [1, 1, 2]), &device),
                Some(&noise),
            )
            .try_into_vec_as::<f32>()
            .unwrap();
        for j in 0..3 {
            let mut expected = host[1][j] + host[3][j] * e_out[j];
            for i in 0..2 {
                expected += x[i] * (host[0][3 * i + j] + host[2][3 * i + j] * e_in[i] * e_out[j]);
            }
            assert!(
                (q[j] - expected).abs() < 1e-5,
                "output {j}: {} vs {expected}",
                q[j]
            );
        }
        // Without a sample the layer is its mean: x mu + mu_b.
        let mean = net
            .forward(
                Tensor::from_data(TensorData::new(x.to_vec(), [1, 1, 2]), &device),
                None,
            )
            .try_into_vec_as::<f32>()
            .unwrap();
        for j in 0..3 {
            let expected = host[1][j] + x[0] * host[0][j] + x[1] * host[0][3 + j];
            assert!((mean[j] - expected).abs() < 1e-6);
        }
    }
}
