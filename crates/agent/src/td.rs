//! The one-step TD loss that every value-based strategy trains on.
//!
//! A training round of `k` gradient steps with no target sync inside it computes the TD
//! targets of all `k` minibatches in one forward pass of the target network (it does not
//! change within the round), then takes the `k` steps one after another. That gives exactly
//! the numbers of `k` separate steps at a fraction of Burn's per-op cost.
//!
//! The [`Ensemble`] says how many Q-functions one seed has and how they share a TD loss; every
//! arrangement is one batched network, never several networks run one after another.

use burn::tensor::kind::Basic;
use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::fused::squared_td_loss;
use crate::qnet::{QNetwork, WeightNoise};

/// Which value of the next state a TD target bootstraps from.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Bootstrap {
    /// `max_a Q(s', a)`: the learner itself acts at the next step (Q-learning).
    #[default]
    Max,
    /// `q * max_a Q(s', a) + (1 - q) * Q(s', a')`, with `a'` the transition's stored
    /// [`Transition::next_action`](crate::Transition::next_action): at the next step the
    /// learner acts with probability `q`, and otherwise a fixed policy whose choice at `s'`
    /// is `a'`. Build it with [`Bootstrap::mixed`].
    Mixed { q: f64 },
}

impl Bootstrap {
    /// The mixed target with weight `q` on the max; `q = 1` is [`Bootstrap::Max`], so that a
    /// learner nobody else interrupts trains exactly as plain Q-learning does.
    pub fn mixed(q: f64) -> Self {
        if q >= 1.0 {
            Bootstrap::Max
        } else {
            Bootstrap::Mixed { q }
        }
    }
}

/// How the Q-functions of one seed are arranged, and so how their TD loss is formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ensemble {
    /// One Q-function per seed (DQN, Adam LMCDQN, NoisyNet DQN).
    Single,
    /// `n_heads` output heads on a shared torso (Bootstrapped DQN): the last layer has
    /// `n_heads * n_actions` outputs. Head `h` bootstraps from target head `h`, and its squared
    /// TD error on a transition is weighted by the transition's 0/1 mask for `h` (the replay
    /// extras, one per head).
    MaskedHeads { n_heads: usize },
    /// `n_copies` whole networks per seed, as network lanes `seed * n_copies + copy` (PHE).
    /// The seed's Q-function is the max over its copies, in acting and in the bootstrapped
    /// value; copy `m` regresses on that target plus the transition's fixed reward
    /// perturbation for `m` (the replay extras, one per copy).
    PerturbedCopies { n_copies: usize },
}

impl Ensemble {
    /// Network lanes per seed.
    pub fn copies(self) -> usize {
        match self {
            Ensemble::PerturbedCopies { n_copies } => n_copies,
            _ => 1,
        }
    }

    /// Output heads per network lane.
    pub fn heads(self) -> usize {
        match self {
            Ensemble::MaskedHeads { n_heads } => n_heads,
            _ => 1,
        }
    }

    /// Extras the replay stores per transition.
    pub fn extras_per_transition(self) -> usize {
        match self {
            Ensemble::Single => 0,
            Ensemble::MaskedHeads { n_heads } => n_heads,
            Ensemble::PerturbedCopies { n_copies } => n_copies,
        }
    }

    /// Repeats each seed's rows for each of its copies: `[seeds, rows, d]` to
    /// `[seeds * copies, rows, d]`.
    pub fn spread<K: Basic>(self, x: Tensor<3, K>) -> Tensor<3, K> {
        match self {
            Ensemble::PerturbedCopies { n_copies } => {
                let [seeds, rows, d] = x.dims();
                x.unsqueeze_dim::<4>(1)
                    .repeat_dim(1, n_copies)
                    .reshape([seeds * n_copies, rows, d])
            }
            _ => x,
        }
    }

    /// `Q(s, a)` per seed and head for one action per row (`actions`: `[seeds, rows, 1]`):
    /// `[seeds * copies, rows, heads * n_actions]` to `[seeds, rows, heads]` (copies pooled by
    /// their max, as [`Ensemble::state_values`] pools them).
    fn action_values(self, q: Tensor<3>, actions: Tensor<3, Int>) -> Tensor<3> {
        match self {
            Ensemble::Single => q.gather(2, actions),
            Ensemble::MaskedHeads { n_heads } => {
                let [lanes, rows, outputs] = q.dims();
                let actions = actions.unsqueeze_dim::<4>(2).repeat_dim(2, n_heads);
                q.reshape([lanes, rows, n_heads, outputs / n_heads])
                    .gather(3, actions)
                    .reshape([lanes, rows, n_heads])
            }
            Ensemble::PerturbedCopies { n_copies } => {
                let [lanes, rows, _] = q.dims();
                let seeds = lanes / n_copies;
                q.gather(2, self.spread(actions))
                    .reshape([seeds, n_copies, rows])
                    .max_dim(1)
                    .reshape([seeds, rows, 1])
            }
        }
    }

    /// `max_a Q(s, a)` per seed and head: `[seeds * copies, rows, heads * n_actions]` to
    /// `[seeds, rows, heads]` (copies pooled by their max).
    fn state_values(self, q: Tensor<3>) -> Tensor<3> {
        match self {
            Ensemble::Single => q.max_dim(2),
            Ensemble::MaskedHeads { n_heads } => {
                let [lanes, rows, outputs] = q.dims();
                q.reshape([lanes, rows, n_heads, outputs / n_heads])
                    .max_dim(3)
                    .reshape([lanes, rows, n_heads])
            }
            Ensemble::PerturbedCopies { n_copies } => {
                let [lanes, rows, _] = q.dims();
                let seeds = lanes / n_copies;
                q.max_dim(2)
                    .reshape([seeds, n_copies, rows])
                    .max_dim(1)
                    .reshape([seeds, rows, 1])
            }
        }
    }
}

/// The online side of one minibatch for all lanes, lane-major on the host.
#[derive(Debug, Default, Clone)]
pub struct OnlineBatch {
    /// `[lanes, batch, obs_dim]`.
    pub obs: Vec<f32>,
    /// `[lanes, batch]`.
    pub actions: Vec<i64>,
    /// `[lanes, batch, extras]`: the replay extras of each transition.
    pub extras: Vec<f32>,
}

impl OnlineBatch {
    /// An empty batch with room for `rows` transitions, so gathering never reallocates.
    pub fn with_capacity(rows: usize, obs_dim: usize, extras: usize) -> Self {
        Self {
            obs: Vec::with_capacity(rows * obs_dim),
            actions: Vec::with_capacity(rows),
            extras: Vec::with_capacity(rows * extras),
        }
    }
}

/// The target side of the minibatches of a round, lane-major: lane `l` holds the rows of
/// minibatch 0, then 1, ... of that lane.
#[derive(Debug, Default, Clone)]
pub struct TargetBatch {
    /// `[lanes, rows, obs_dim]`.
    pub next_obs: Vec<f32>,
    /// `[lanes, rows]`: the stored next actions (used by [`Bootstrap::Mixed`]).
    pub next_actions: Vec<i64>,
    /// `[lanes, rows]`.
    pub rewards: Vec<f32>,
    /// `[lanes, rows]`: 0 where the transition is terminal, else 1.
    pub continues: Vec<f32>,
}

impl TargetBatch {
    /// An empty batch with room for `rows` transitions, so gathering never reallocates.
    pub fn with_capacity(rows: usize, obs_dim: usize) -> Self {
        Self {
            next_obs: Vec::with_capacity(rows * obs_dim),
            next_actions: Vec::with_capacity(rows),
            rewards: Vec::with_capacity(rows),
            continues: Vec::with_capacity(rows),
        }
    }
}

/// Sizes of a lane-major minibatch; `lanes` counts seeds (one replay each).
#[derive(Debug, Clone, Copy)]
pub struct BatchShape {
    pub lanes: usize,
    pub batch: usize,
    pub obs_dim: usize,
    pub ensemble: Ensemble,
}

/// `y = r + gamma * continues * V(s')` for `rounds` minibatches per lane, with `V(s')` the
/// target network's value of the next state under `bootstrap` (`max_a' Q_target(s', a')` for
/// [`Bootstrap::Max`]): `[lanes, rounds * batch, heads]`, on the target network's (inner,
/// non-autodiff) device. `noise` is the target's noise sample in a noisy network.
#[allow(clippy::too_many_arguments)]
pub fn td_targets(
    target: &QNetwork,
    noise: Option<&WeightNoise>,
    batch: TargetBatch,
    shape: BatchShape,
    rounds: usize,
    gamma: f64,
    bootstrap: Bootstrap,
    device: &Device,
) -> Tensor<3> {
    let BatchShape {
        lanes,
        batch: b,
        obs_dim,
        ensemble,
    } = shape;
    let rows = rounds * b;
    let next_obs = Tensor::<3>::from_data(
        TensorData::new(batch.next_obs, [lanes, rows, obs_dim]),
        device,
    );
    let rewards = Tensor::<3>::from_data(TensorData::new(batch.rewards, [lanes, rows, 1]), device);
    let continues =
        Tensor::<3>::from_data(TensorData::new(batch.continues, [lanes, rows, 1]), device);
    let next_q = target.forward(ensemble.spread(next_obs), noise);
    let next_value = match bootstrap {
        Bootstrap::Max => ensemble.state_values(next_q),
        Bootstrap::Mixed { q } => {
            let next_actions = Tensor::<3, Int>::from_data(
                TensorData::new(batch.next_actions, [lanes, rows, 1]),
                device,
            );
            let others = ensemble.action_values(next_q.clone(), next_actions);
            ensemble.state_values(next_q).mul_scalar(q) + others.mul_scalar(1.0 - q)
        }
    };
    rewards + next_value * continues.mul_scalar(gamma)
}

/// The TD loss of one minibatch, `td_target` its `[lanes, batch, heads]` targets:
/// - one Q-function: `sum over lanes of mean over the batch of (Q(s, a) - y)^2`;
/// - masked heads: per lane, `sum over batch and heads of mask * (Q_h(s, a) - y_h)^2`,
///   divided by `batch * heads`. A head's error counts only on its own transitions, and
///   dividing by the fixed `batch * heads` (not by the head's mask count) keeps a head with
///   few masked rows from taking larger steps, and never divides by zero; the shared torso
///   gets the mean of its heads' gradients (Osband et al. 2016 normalise it by 1/K);
/// - perturbed copies: per copy, `mean over the batch of (Q_m(s, a) - (y + xi_m))^2`, summed
///   over copies (each copy gets the gradient it would get trained alone).
///
/// Summing the per-lane terms (rather than averaging over lanes) gives each lane's
/// parameters exactly the gradient they would get alone. `online` lives on the autodiff
/// `device`; the targets are constants of the graph.
pub fn td_loss(
    online: &QNetwork,
    noise: Option<&WeightNoise>,
    batch: OnlineBatch,
    td_target: Tensor<3>,
    shape: BatchShape,
    device: &Device,
) -> Tensor<1> {
    let BatchShape {
        lanes,
        batch: b,
        obs_dim,
        ensemble,
    } = shape;
    let OnlineBatch {
        obs,
        actions,
        extras,
    } = batch;
    let obs = Tensor::<3>::from_data(TensorData::new(obs, [lanes, b, obs_dim]), device);
    let q = online.forward(ensemble.spread(obs), noise);
    match ensemble {
        Ensemble::Single => {
            // One op, bit-identical to `(q.gather(2, a) - y).square().sum() / b`.
            squared_td_loss(q, td_target, actions, b)
        }
        Ensemble::MaskedHeads { n_heads } => {
            let n_actions = q.dims()[2] / n_heads;
            let weights = on_taken_actions(&actions, &extras, n_heads, n_actions);
            let weights = Tensor::<4>::from_data(
                TensorData::new(weights, [lanes, b, n_heads, n_actions]),
                device,
            );
            let q = q.reshape([lanes, b, n_heads, n_actions]);
            let td_target = td_target.reshape([lanes, b, n_heads, 1]);
            ((q - td_target).square() * weights)
                .sum()
                .div_scalar((b * n_heads) as f64)
        }
        Ensemble::PerturbedCopies { n_copies } => {
            let actions =
                Tensor::<3, Int>::from_data(TensorData::new(actions, [lanes, b, 1]), device);
            let q_taken = q
                .gather(2, ensemble.spread(actions))
                .reshape([lanes, n_copies, b]);
            // Extras are `[lanes, batch, copies]`; the copies' rows are `[lanes, copies, batch]`.
            let perturbations =
                Tensor::<3>::from_data(TensorData::new(extras, [lanes, b, n_copies]), device)
                    .swap_dims(1, 2);
            let copy_target = td_target.reshape([lanes, 1, b]) + perturbations;
            (q_taken - copy_target).square().sum().div_scalar(b as f64)
        }
    }
}

/// `[rows, groups, n_actions]`: `weights[row * groups + g]` on the row's action, 0 on the
/// others. Multiplying squared TD errors by it and summing over actions gives
/// `weight * (Q(s, a) - y)^2` with exactly the gradients of a gather, without NdArray's
/// per-element gather and scatter (a third of a Bootstrapped DQN step with its 10 heads; for
/// one group per row a gather costs no more).
fn on_taken_actions(actions: &[i64], weights: &[f32], groups: usize, n_actions: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; actions.len() * groups * n_actions];
    for (row, (&action, row_weights)) in
        actions.iter().zip(weights.chunks_exact(groups)).enumerate()
    {
        for (group, &weight) in row_weights.iter().enumerate() {
            out[(row * groups + group) * n_actions + action as usize] = weight;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qnet::NetShape;
    use crate::rng::stream;

    fn device() -> Device {
        #[allow(deprecated)]
        Device::ndarray()
    }

    /// A random network stack with `lanes` lanes, input 3, and its host Q-values for `obs`.
    fn network(lanes: usize, outputs: usize, obs: &[f32], rows: usize) -> (QNetwork, Vec<f32>) {
        let shape = NetShape {
            sizes: vec![3, 4, outputs],
            lanes,
            noisy_sigma0: None,
        };
        let mut rngs: Vec<_> = (0..lanes as u64).map(|l| stream(l, "td-test")).collect();
        let net = QNetwork::new(&shape, &mut rngs, &device());
        let x = Tensor::from_data(TensorData::new(obs.to_vec(), [lanes, rows, 3]), &device());
        let q = net.forward(x, None).try_into_vec_as::<f32>().unwrap();
        (net, q)
    }

    fn scalar(t: Tensor<1>) -> f32 {
        t.try_into_vec_as::<f32>().unwrap()[0]
    }

    #[test]
    fn a_masked_head_learns_only_from_its_own_transitions() {
        // One seed, 2 heads x 2 actions, a minibatch of 2.
        let obs = [1.0, 0.0, 0.0, 1.0, 1.0, 0.0];
        let (net, q) = network(1, 4, &obs, 2);
        let shape = BatchShape {
            lanes: 1,
            batch: 2,
            obs_dim: 3,
            ensemble: Ensemble::MaskedHeads { n_heads: 2 },
        };
        let y = [0.5f32, -0.5, 2.0, 1.0]; // [row, head]
        let masks = vec![1.0, 0.0, 1.0, 1.0]; // row 0 trains head 0 only
        let batch = OnlineBatch {
            obs: obs.to_vec(),
            actions: vec![1, 0],
            extras: masks.clone(),
        };
        let target = Tensor::from_data(TensorData::new(y.to_vec(), [1, 2, 2]), &device());
        let loss = scalar(td_loss(&net, None, batch, target, shape, &device()));
        let mut expected = 0.0;
        for (row, action) in [(0, 1), (1, 0)] {
            for head in 0..2 {
                let err = q[row * 4 + head * 2 + action] - y[row * 2 + head];
                expected += masks[row * 2 + head] * err * err;
            }
        }
        expected /= 4.0;
        assert!((loss - expected).abs() < 1e-6, "{loss} vs {expected}");
    }

    #[test]
    fn each_head_bootstraps_from_its_own_target_head() {
        let next_obs = [0.0, 1.0, 1.0];
        let (net, q) = network(1, 4, &next_obs, 1);
        let shape = BatchShape {
            lanes: 1,
            batch: 1,
            obs_dim: 3,
            ensemble: Ensemble::MaskedHeads { n_heads: 2 },
        };
        let batch = TargetBatch {
            next_obs: next_obs.to_vec(),
            next_actions: vec![1],
            rewards: vec![0.25],
            continues: vec![1.0],
        };
        let targets = |bootstrap| {
            td_targets(
                &net,
                None,
                batch.clone(),
                shape,
                1,
                0.5,
                bootstrap,
                &device(),
            )
            .try_into_vec_as::<f32>()
            .unwrap()
        };
        let (y, mixed) = (targets(Bootstrap::Max), targets(Bootstrap::mixed(0.25)));
        assert_eq!(y.len(), 2);
        for head in 0..2 {
            let max = q[2 * head].max(q[2 * head + 1]);
            assert!((y[head] - (0.25 + 0.5 * max)).abs() < 1e-6);
            // The stored next action is 1: each head's own Q(s', 1).
            let expected = 0.25 + 0.5 * (0.25 * max + 0.75 * q[2 * head + 1]);
            assert!((mixed[head] - expected).abs() < 1e-6);
        }
    }

    #[test]
    fn a_mixed_target_weighs_the_max_against_the_stored_next_action() {
        // Two seeds, one Q-function each, one row each; seed 1's transition is terminal.
        let next_obs = [1.0, 0.0, 1.0, 0.0, 1.0, 1.0];
        let (net, q) = network(2, 2, &next_obs, 1);
        let shape = BatchShape {
            lanes: 2,
            batch: 1,
            obs_dim: 3,
            ensemble: Ensemble::Single,
        };
        let batch = TargetBatch {
            next_obs: next_obs.to_vec(),
            next_actions: vec![0, 1],
            rewards: vec![1.0, -1.0],
            continues: vec![1.0, 0.0],
        };
        let targets = |bootstrap| {
            td_targets(
                &net,
                None,
                batch.clone(),
                shape,
                1,
                0.9,
                bootstrap,
                &device(),
            )
            .try_into_vec_as::<f32>()
            .unwrap()
        };
        let mixed = targets(Bootstrap::mixed(0.01));
        let expected = 1.0 + 0.9 * (0.01 * q[0].max(q[1]) + 0.99 * q[0]);
        assert!(
            (mixed[0] - expected).abs() < 1e-6,
            "{} vs {expected}",
            mixed[0]
        );
        assert_eq!(mixed[1], -1.0, "terminal: no bootstrap");
        // q = 1 is the max target itself, bit for bit.
        assert_eq!(Bootstrap::mixed(1.0), Bootstrap::Max);
        let max: Vec<u32> = targets(Bootstrap::Max)
            .iter()
            .map(|v| v.to_bits())
            .collect();
        let one: Vec<u32> = targets(Bootstrap::mixed(1.0))
            .iter()
            .map(|v| v.to_bits())
            .collect();
        assert_eq!(max, one);
    }

    #[test]
    fn perturbed_copies_bootstrap_from_the_max_over_copies_and_fit_their_own_rewards() {
        // Two seeds of 3 copies each: network lanes are (seed, copy), seed-major.
        let next_obs = [0.0, 1.0, 1.0, 1.0, 0.0, 0.0];
        let spread: Vec<f32> = [&next_obs[..3]; 3]
            .concat()
            .into_iter()
            .chain([&next_obs[3..]; 3].concat())
            .collect();
        let (net, q) = network(6, 2, &spread, 1);
        let ensemble = Ensemble::PerturbedCopies { n_copies: 3 };
        let shape = BatchShape {
            lanes: 2,
            batch: 1,
            obs_dim: 3,
            ensemble,
        };
        let batch = TargetBatch {
            next_obs: next_obs.to_vec(),
            next_actions: vec![0, 1],
            rewards: vec![1.0, 0.0],
            continues: vec![1.0, 0.0],
        };
        let mixed = td_targets(
            &net,
            None,
            batch.clone(),
            shape,
            1,
            0.9,
            Bootstrap::mixed(0.5),
            &device(),
        )
        .try_into_vec_as::<f32>()
        .unwrap();
        let y = td_targets(&net, None, batch, shape, 1, 0.9, Bootstrap::Max, &device());
        let y_host = y.clone().try_into_vec_as::<f32>().unwrap();
        let seed0_max = q[..6].iter().cloned().fold(f32::MIN, f32::max);
        assert!((y_host[0] - (1.0 + 0.9 * seed0_max)).abs() < 1e-6);
        assert_eq!(y_host[1], 0.0, "terminal: no bootstrap");
        // The seed's Q(s', 0) is the max over its copies of their Q_m(s', 0).
        let seed0_left = (0..3).map(|m| q[m * 2]).fold(f32::MIN, f32::max);
        let expected = 1.0 + 0.9 * (0.5 * seed0_max + 0.5 * seed0_left);
        assert!(
            (mixed[0] - expected).abs() < 1e-6,
            "{} vs {expected}",
            mixed[0]
        );

        // The loss of copy m regresses Q_m(s, a) on y + xi_m.
        let xi = [0.1f32, -0.2, 0.3, 0.0, 0.5, -0.5]; // [seed, copy]
        let batch = OnlineBatch {
            obs: next_obs.to_vec(),
            actions: vec![1, 0],
            extras: xi.to_vec(),
        };
        let loss = scalar(td_loss(&net, None, batch, y, shape, &device()));
        let mut expected = 0.0;
        for (seed, &y_seed) in y_host.iter().enumerate() {
            for copy in 0..3 {
                let lane = seed * 3 + copy;
                let action = 1 - seed;
                let err = q[lane * 2 + action] - (y_seed + xi[lane]);
                expected += err * err;
            }
        }
        assert!((loss - expected).abs() < 1e-5, "{loss} vs {expected}");
    }
}
