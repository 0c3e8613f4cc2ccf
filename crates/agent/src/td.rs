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

use crate::qnet::{QNetwork, WeightNoise};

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

/// The target side of the minibatches of a round, lane-major: lane `l` holds the rows of
/// minibatch 0, then 1, ... of that lane.
#[derive(Debug, Default, Clone)]
pub struct TargetBatch {
    /// `[lanes, rows, obs_dim]`.
    pub next_obs: Vec<f32>,
    /// `[lanes, rows]`.
    pub rewards: Vec<f32>,
    /// `[lanes, rows]`: 0 where the transition is terminal, else 1.
    pub continues: Vec<f32>,
}

/// Sizes of a lane-major minibatch; `lanes` counts seeds (one replay each).
#[derive(Debug, Clone, Copy)]
pub struct BatchShape {
    pub lanes: usize,
    pub batch: usize,
    pub obs_dim: usize,
    pub ensemble: Ensemble,
}

/// `y = r + gamma * continues * max_a' Q_target(s', a')` for `rounds` minibatches per lane:
/// `[lanes, rounds * batch, heads]`, on the target network's (inner, non-autodiff) device.
/// `noise` is the target's noise sample in a noisy network.
pub fn td_targets(
    target: &QNetwork,
    noise: Option<&WeightNoise>,
    batch: TargetBatch,
    shape: BatchShape,
    rounds: usize,
    gamma: f64,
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
    let next_value = ensemble.state_values(next_q);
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
    let obs = Tensor::<3>::from_data(TensorData::new(batch.obs, [lanes, b, obs_dim]), device);
    let actions =
        Tensor::<3, Int>::from_data(TensorData::new(batch.actions, [lanes, b, 1]), device);
    let q = online.forward(ensemble.spread(obs), noise);
    match ensemble {
        Ensemble::Single => (q.gather(2, actions) - td_target)
            .square()
            .sum()
            .div_scalar(b as f64),
        Ensemble::MaskedHeads { n_heads } => {
            let n_actions = q.dims()[2] / n_heads;
            let actions = actions.unsqueeze_dim::<4>(3).repeat_dim(2, n_heads);
            let q_taken = q
                .reshape([lanes, b, n_heads, n_actions])
                .gather(3, actions)
                .reshape([lanes, b, n_heads]);
            let masks = Tensor::<3>::from_data(
                TensorData::new(batch.extras, [lanes, b, n_heads]),
                device,
            );
            ((q_taken - td_target).square() * masks)
                .sum()
                .div_scalar((b * n_heads) as f64)
        }
        Ensemble::PerturbedCopies { n_copies } => {
            let q_taken = q
                .gather(2, ensemble.spread(actions))
                .reshape([lanes, n_copies, b]);
            // Extras are `[lanes, batch, copies]`; the copies' rows are `[lanes, copies, batch]`.
            let perturbations = Tensor::<3>::from_data(
                TensorData::new(batch.extras, [lanes, b, n_copies]),
                device,
            )
            .swap_dims(1, 2);
            let copy_target = td_target.reshape([lanes, 1, b]) + perturbations;
            (q_taken - copy_target)
                .square()
                .sum()
                .div_scalar(b as f64)
        }
    }
}
