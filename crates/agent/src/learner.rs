//! What every value-based strategy shares: online and target networks, the optimizer, one
//! replay buffer per lane, the training cadence and target sync. A strategy file adds how it
//! acts, and chooses (in a [`LearnerSpec`]) its optimizer, its [`Ensemble`] and whether the
//! network is noisy.

use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::backend::BackendKind;
use crate::config::AgentConfig;
use crate::error::AgentError;
use crate::fused::lane_columns;
use crate::qnet::{HostParams, NetShape, NoiseSampler, QNetwork};
use crate::replay::{ReplayBuffer, Transition};
use crate::rng::{StreamRng, stream};
use crate::td::{BatchShape, Bootstrap, Ensemble, OnlineBatch, TargetBatch, td_loss, td_targets};

/// Env and gradient step counts of an agent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counters {
    /// Env steps seen (one per lane per step: lanes move in lockstep).
    pub env_steps: u64,
    /// Gradient steps taken.
    pub grad_steps: u64,
}

/// Everything needed to continue an agent exactly where it stopped.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AgentSnapshot {
    pub algo: String,
    pub lanes: usize,
    pub online: HostParams,
    pub target: HostParams,
    /// Burn's own optimizer record (burnpack bytes): m and v per parameter tensor.
    pub optimizer: Vec<u8>,
    pub replays: Vec<ReplayBuffer>,
    /// Named per-lane random streams.
    pub streams: Vec<(String, Vec<StreamRng>)>,
    /// Named per-lane integers a strategy keeps between steps (Bootstrapped DQN's head).
    pub lane_values: Vec<(String, Vec<u64>)>,
    pub counters: Counters,
}

impl AgentSnapshot {
    /// Takes the streams saved under `name`, checking there are `count` of them.
    pub fn take_streams(&mut self, name: &str, count: usize) -> Result<Vec<StreamRng>, AgentError> {
        let idx = self
            .streams
            .iter()
            .position(|(n, _)| n == name)
            .ok_or_else(|| AgentError::Checkpoint(format!("no `{name}` streams saved")))?;
        let streams = self.streams.swap_remove(idx).1;
        if streams.len() != count {
            return Err(AgentError::Checkpoint(format!(
                "{} `{name}` streams, expected {count}",
                streams.len()
            )));
        }
        Ok(streams)
    }

    /// Copies seed lane `lane`'s networks (online and target parameters) from `other`, a
    /// snapshot of the same agent: restored, this lane then acts as it did in `other`. The
    /// replays, streams and optimizer state stay this snapshot's.
    pub fn copy_lane_networks(
        &mut self,
        lane: usize,
        other: &AgentSnapshot,
    ) -> Result<(), AgentError> {
        if other.lanes != self.lanes || other.algo != self.algo || lane >= self.lanes {
            return Err(AgentError::Checkpoint(format!(
                "cannot copy lane {lane} of a {}-lane {} snapshot into a {}-lane {} one",
                other.lanes, other.algo, self.lanes, self.algo
            )));
        }
        let pairs = [
            (&mut self.online, &other.online),
            (&mut self.target, &other.target),
        ];
        for (mine, theirs) in pairs {
            if mine.len() != theirs.len() {
                return Err(AgentError::Checkpoint("networks differ in shape".into()));
            }
            for (tensor, source) in mine.iter_mut().zip(theirs) {
                if tensor.len() != source.len() {
                    return Err(AgentError::Checkpoint("networks differ in shape".into()));
                }
                // Tensors are lane-major, and a seed's copies are adjacent network lanes.
                let per_lane = tensor.len() / self.lanes;
                let block = lane * per_lane..(lane + 1) * per_lane;
                tensor[block.clone()].copy_from_slice(&source[block]);
            }
        }
        Ok(())
    }

    /// Takes the per-lane values saved under `name`, checking there is one per lane.
    pub fn take_lane_values(&mut self, name: &str) -> Result<Vec<u64>, AgentError> {
        let idx = self
            .lane_values
            .iter()
            .position(|(n, _)| n == name)
            .ok_or_else(|| AgentError::Checkpoint(format!("no `{name}` values saved")))?;
        let values = self.lane_values.swap_remove(idx).1;
        if values.len() != self.lanes {
            return Err(AgentError::Checkpoint(format!(
                "{} `{name}` values for {} lanes",
                values.len(),
                self.lanes
            )));
        }
        Ok(values)
    }
}

/// What a strategy chooses about the shared core.
pub struct LearnerSpec {
    pub optimizer: ModuleOptimizer,
    pub ensemble: Ensemble,
    /// NoisyNet's sigma0: `Some` makes every layer a factorised noisy layer.
    pub noisy_sigma0: Option<f64>,
}

impl LearnerSpec {
    /// One plain Q-network per seed trained by `optimizer`.
    pub fn single(optimizer: ModuleOptimizer) -> Self {
        Self {
            optimizer,
            ensemble: Ensemble::Single,
            noisy_sigma0: None,
        }
    }
}

/// Which weights a forward pass of a noisy network uses (a plain network has only one set).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Weights {
    /// The mean weights `mu`: evaluation.
    Mean,
    /// A fresh noise sample from the lanes' streams: exploration.
    Sampled,
}

/// The shared core of a value-based agent over `lanes` independent runs.
pub struct QLearner {
    pub(crate) config: AgentConfig,
    /// The network stack: `seeds * copies` lanes, `heads * n_actions` outputs.
    shape: NetShape,
    ensemble: Ensemble,
    /// Seeds (one replay and one set of streams each).
    lanes: usize,
    obs_dim: usize,
    n_actions: usize,
    device: Device,
    online: QNetwork,
    target: QNetwork,
    /// Non-autodiff copy of `online` for acting; `None` after an update until next needed.
    acting: Option<QNetwork>,
    optimizer: ModuleOptimizer,
    replays: Vec<ReplayBuffer>,
    replay_rngs: Vec<StreamRng>,
    /// Random actions of the warm-up phase and of exploration.
    pub(crate) explore_rngs: Vec<StreamRng>,
    /// Weight noise of a noisy network, one stream per network lane.
    noise: Option<NoiseSampler>,
    counters: Counters,
    slots: Vec<usize>,
    /// The TD target's value of the next state (set by the loop, not saved: it is part of
    /// how the loop runs the agent, not of the agent's state).
    bootstrap: Bootstrap,
}

impl QLearner {
    /// A learner for one lane per seed in `seeds`.
    pub fn new(
        config: &AgentConfig,
        obs_dim: usize,
        n_actions: usize,
        seeds: &[u64],
        backend: BackendKind,
        spec: LearnerSpec,
    ) -> Result<Self, AgentError> {
        config.validate()?;
        let LearnerSpec {
            optimizer,
            ensemble,
            noisy_sigma0,
        } = spec;
        let device = backend.autodiff_device()?;
        let mut sizes = vec![obs_dim];
        sizes.extend(&config.hidden);
        sizes.push(ensemble.heads() * n_actions);
        let copies = ensemble.copies();
        // A network lane is (seed, copy); each copy of a seed has its own init stream.
        let lane_streams = |name: &str| -> Vec<StreamRng> {
            seeds
                .iter()
                .flat_map(|&s| {
                    (0..copies).map(move |copy| match ensemble {
                        Ensemble::PerturbedCopies { .. } => {
                            stream(s, &format!("{name}/copy{copy}"))
                        }
                        _ => stream(s, name),
                    })
                })
                .collect()
        };
        let shape = NetShape {
            sizes,
            lanes: seeds.len() * copies,
            noisy_sigma0,
        };
        let online = QNetwork::new(&shape, &mut lane_streams("agent/init"), &device);
        let target = online.valid();
        let noise = noisy_sigma0
            .map(|_| NoiseSampler::new(&shape.sizes, lane_streams("agent/weight-noise")));
        let extras = ensemble.extras_per_transition();
        Ok(Self {
            config: config.clone(),
            shape,
            ensemble,
            lanes: seeds.len(),
            obs_dim,
            n_actions,
            device,
            online,
            target,
            acting: None,
            optimizer,
            replays: seeds
                .iter()
                .map(|_| ReplayBuffer::new(config.replay_capacity, obs_dim, extras))
                .collect(),
            replay_rngs: seeds.iter().map(|&s| stream(s, "agent/replay")).collect(),
            explore_rngs: seeds.iter().map(|&s| stream(s, "agent/explore")).collect(),
            noise,
            counters: Counters::default(),
            slots: Vec::new(),
            bootstrap: Bootstrap::Max,
        })
    }

    pub fn lanes(&self) -> usize {
        self.lanes
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }

    pub fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// During the first `random_steps` env steps every lane acts uniformly at random: fills
    /// `actions` and returns true then, else leaves them and returns false.
    pub fn random_phase_actions(&mut self, actions: &mut [usize]) -> bool {
        if self.counters.env_steps >= self.config.random_steps {
            return false;
        }
        for (lane, action) in actions.iter_mut().enumerate() {
            *action = self.random_action(lane);
        }
        true
    }

    /// A uniformly random action for `lane`, from its exploration stream.
    pub fn random_action(&mut self, lane: usize) -> usize {
        self.explore_rngs[lane].random_range(0..self.n_actions)
    }

    /// Q-values of the current online network for one observation per lane (`obs` is
    /// `[lanes * obs_dim]`): `[lanes, copies, heads, n_actions]`, flat.
    pub fn q_values(&mut self, obs: &[f32], weights: Weights) -> Result<Vec<f32>, AgentError> {
        let expected = self.lanes * self.obs_dim;
        if obs.len() != expected {
            return Err(AgentError::ShapeMismatch {
                what: "observation batch",
                got: obs.len(),
                expected,
            });
        }
        let acting = self.acting.get_or_insert_with(|| self.online.valid());
        let inner = self.device.clone().inner();
        let x = Tensor::<3>::from_data(
            TensorData::new(obs.to_vec(), [self.lanes, 1, self.obs_dim]),
            &inner,
        );
        let noise = match (weights, &mut self.noise) {
            (Weights::Sampled, Some(sampler)) => Some(sampler.sample(1, 1, &inner)),
            _ => None,
        };
        acting
            .forward(self.ensemble.spread(x), noise.as_ref())
            .try_into_vec_as::<f32>()
            .map_err(|e| AgentError::Tensor(format!("{e:?}")))
    }

    /// Greedy actions of a one-Q-function-per-lane network, one per lane, with `weights` (ties
    /// go to the lowest action). Ensembles choose their own way over [`QLearner::q_values`].
    pub fn greedy(
        &mut self,
        obs: &[f32],
        weights: Weights,
        actions: &mut [usize],
    ) -> Result<(), AgentError> {
        debug_assert_eq!(self.ensemble, Ensemble::Single);
        let q = self.q_values(obs, weights)?;
        for (lane, action) in actions.iter_mut().enumerate() {
            *action = argmax(&q[lane * self.n_actions..(lane + 1) * self.n_actions]);
        }
        Ok(())
    }

    /// Which value of the next state the TD targets bootstrap from from now on.
    pub fn set_bootstrap(&mut self, bootstrap: Bootstrap) {
        self.bootstrap = bootstrap;
    }

    /// Stores one transition of `lane` (of a strategy without replay extras).
    pub fn remember(&mut self, lane: usize, t: &Transition) {
        self.replays[lane].push(t, &[]);
    }

    /// Stores one transition of `lane` with its `ensemble.extras_per_transition()` extras.
    pub fn remember_with_extras(&mut self, lane: usize, t: &Transition, extras: &[f32]) {
        self.replays[lane].push(t, extras);
    }

    /// Marks the end of one env step of every lane; trains when the cadence says so.
    pub fn end_env_step(&mut self) -> Result<(), AgentError> {
        self.counters.env_steps += 1;
        // With delayed feedback a replay can still be empty after `learning_starts` env
        // steps; training waits until every lane holds data (a lane whose first trajectory
        // arrives late then holds back the batch: only then does a batched lane differ from
        // its seed run alone).
        let due = self.counters.env_steps >= self.config.learning_starts
            && self
                .counters
                .env_steps
                .is_multiple_of(self.config.train_every)
            && self.replays.iter().all(|r| !r.is_empty());
        if due {
            // Split the round at target syncs: within a piece the target network is fixed.
            let mut remaining = self.config.grad_steps();
            while remaining > 0 {
                let every = self.config.target_sync_every;
                let until_sync = every - self.counters.grad_steps % every;
                let steps = remaining.min(until_sync);
                self.train_round(steps as usize)?;
                remaining -= steps;
            }
        }
        Ok(())
    }

    /// The minibatches of a round of `steps` gradient steps: per step the online network's
    /// batch of every lane, and the target network's rows of all of them together.
    fn sample_round(
        &mut self,
        steps: usize,
    ) -> Result<(Vec<OnlineBatch>, TargetBatch), AgentError> {
        let b = self.config.batch_size;
        let rows = self.lanes * b;
        let extras = self.ensemble.extras_per_transition();
        let mut online: Vec<OnlineBatch> = (0..steps)
            .map(|_| OnlineBatch::with_capacity(rows, self.obs_dim, extras))
            .collect();
        let mut target = TargetBatch::with_capacity(steps * rows, self.obs_dim);
        // Lane-outer: each lane draws its minibatches in step order from its own stream, as
        // separate steps would, and its target rows stay contiguous.
        let lanes = self.replays.iter().zip(self.replay_rngs.iter_mut());
        for (lane, (replay, rng)) in lanes.enumerate() {
            if replay.is_empty() {
                return Err(AgentError::EmptyReplay { lane });
            }
            for batch in online.iter_mut() {
                self.slots.clear();
                replay.sample_slots(rng, b, &mut self.slots);
                replay.gather_into(&self.slots, batch, &mut target);
            }
        }
        Ok((online, target))
    }

    /// `steps` gradient steps, each on a fresh minibatch per lane, with no target sync until
    /// the last: the TD targets of all `steps` minibatches come from one target forward pass.
    fn train_round(&mut self, steps: usize) -> Result<(), AgentError> {
        let b = self.config.batch_size;
        let shape = BatchShape {
            lanes: self.lanes,
            batch: b,
            obs_dim: self.obs_dim,
            ensemble: self.ensemble,
        };
        let (online, target) = self.sample_round(steps)?;
        let inner = self.device.clone().inner();
        // A noisy network draws independent noise for the target's view of every minibatch
        // and for the online network's, as NoisyNet-DQN does (Fortunato et al. 2018, eq. 8).
        let target_noise = self.noise.as_mut().map(|n| n.sample(steps, b, &inner));
        let td_target = td_targets(
            &self.target,
            target_noise.as_ref(),
            target,
            shape,
            steps,
            self.config.gamma,
            self.bootstrap,
            &inner,
        );
        let heads = self.ensemble.heads();
        // `[lanes, steps * b * heads]`, so that each step's targets are a block of columns.
        let td_target = td_target.reshape([self.lanes, steps * b * heads]);
        let mut last_loss = None;
        for (step, batch) in online.into_iter().enumerate() {
            let step_target = lane_columns(td_target.clone(), step * b * heads, b, heads);
            let noise = self.noise.as_mut().map(|n| n.sample(1, 1, &self.device));
            let loss = td_loss(
                &self.online,
                noise.as_ref(),
                batch,
                step_target,
                shape,
                &self.device,
            );
            if step + 1 == steps {
                // Read before the backward pass, so the loss has one owner again when
                // backward runs (a second handle would keep Burn from reusing buffers).
                last_loss = Some(
                    loss.clone()
                        .try_into_vec_as::<f32>()
                        .map_err(|e| AgentError::Tensor(format!("{e:?}")))?,
                );
            }
            let grads = GradientsParams::from_grads(loss.backward(), &self.online);
            let network = std::mem::replace(&mut self.online, QNetwork::placeholder());
            self.online = self.optimizer.step(self.config.lr, network, grads);
            self.counters.grad_steps += 1;
        }
        self.acting = None;
        // Divergence check: one scalar read per round. The loss sums every lane, so on a
        // non-finite one the parameters (just updated with its gradient) say which lane.
        // A non-finite parameter shows in the next round's loss; before an evaluation or a
        // checkpoint the loop checks the parameters themselves (`check_finite`).
        if last_loss.is_some_and(|value| !value.iter().all(|v| v.is_finite())) {
            return Err(AgentError::Diverged {
                lane: self.first_non_finite_lane()?,
                quantity: "TD loss",
            });
        }
        if self
            .counters
            .grad_steps
            .is_multiple_of(self.config.target_sync_every)
        {
            self.target = self.online.valid();
        }
        Ok(())
    }

    /// Errs with [`AgentError::Diverged`] if a parameter of the online network is not finite.
    pub fn check_finite(&self) -> Result<(), AgentError> {
        match self.first_non_finite_lane()? {
            Some(lane) => Err(AgentError::Diverged {
                lane: Some(lane),
                quantity: "parameters",
            }),
            None => Ok(()),
        }
    }

    /// The first seed lane with a non-finite online parameter (tensors are lane-major, and a
    /// seed's copies are adjacent network lanes).
    fn first_non_finite_lane(&self) -> Result<Option<usize>, AgentError> {
        let copies = self.shape.lanes / self.lanes;
        let mut first: Option<usize> = None;
        for tensor in self.online.to_host()? {
            let per_lane = tensor.len() / self.shape.lanes;
            if let Some(idx) = tensor.iter().position(|v| !v.is_finite()) {
                let lane = idx / per_lane / copies;
                first = Some(first.map_or(lane, |f| f.min(lane)));
            }
        }
        Ok(first)
    }

    /// Saves networks, optimizer, replays, streams and counters; `streams` adds the
    /// strategy's own named streams.
    pub fn snapshot(
        &self,
        streams: Vec<(String, Vec<StreamRng>)>,
        lane_values: Vec<(String, Vec<u64>)>,
    ) -> Result<AgentSnapshot, AgentError> {
        let optimizer = self
            .optimizer
            .into_bytes()
            .map_err(|e| AgentError::Checkpoint(format!("optimizer record: {e:?}")))?;
        let mut all = vec![
            ("replay".to_string(), self.replay_rngs.clone()),
            ("explore".to_string(), self.explore_rngs.clone()),
        ];
        if let Some(noise) = &self.noise {
            all.push((WEIGHT_NOISE.to_string(), noise.rngs.clone()));
        }
        all.extend(streams);
        Ok(AgentSnapshot {
            algo: self.config.algo.name().to_string(),
            lanes: self.lanes,
            online: self.online.to_host()?,
            target: self.target.to_host()?,
            optimizer: optimizer.to_vec(),
            replays: self.replays.clone(),
            streams: all,
            lane_values,
            counters: self.counters,
        })
    }

    /// Restores what [`QLearner::snapshot`] saved; returns the snapshot with the strategy's
    /// own streams left in it.
    pub fn restore(&mut self, mut snap: AgentSnapshot) -> Result<AgentSnapshot, AgentError> {
        if snap.algo != self.config.algo.name() || snap.lanes != self.lanes {
            return Err(AgentError::Checkpoint(format!(
                "saved by {} with {} lanes, restoring into {} with {} lanes",
                snap.algo,
                snap.lanes,
                self.config.algo.name(),
                self.lanes
            )));
        }
        self.online = QNetwork::from_host(&self.shape, &snap.online, &self.device)?;
        self.target = QNetwork::from_host(&self.shape, &snap.target, &self.device.clone().inner())?;
        self.acting = None;
        let bytes = burn::tensor::Bytes::from_bytes_vec(std::mem::take(&mut snap.optimizer));
        check_optimizer_record(bytes.clone(), &self.shape.param_shapes())?;
        let fresh = std::mem::replace(&mut self.optimizer, ModuleOptimizer::from(NoOptimizer));
        self.optimizer = fresh
            .from_bytes(bytes)
            .map_err(|e| AgentError::Checkpoint(format!("optimizer record: {e:?}")))?;
        let template = &self.replays[0];
        if snap.replays.len() != self.lanes || !snap.replays.iter().all(|r| r.fits(template)) {
            return Err(AgentError::Checkpoint(
                "replay buffers do not match this agent's sizes".into(),
            ));
        }
        self.replays = std::mem::take(&mut snap.replays);
        self.replay_rngs = snap.take_streams("replay", self.lanes)?;
        self.explore_rngs = snap.take_streams("explore", self.lanes)?;
        if let Some(noise) = &mut self.noise {
            noise.rngs = snap.take_streams(WEIGHT_NOISE, self.shape.lanes)?;
        }
        self.counters = snap.counters;
        Ok(snap)
    }
}

const WEIGHT_NOISE: &str = "weight-noise";

/// Errs unless every tensor of an optimizer record belongs to a parameter of the network
/// (`param_shapes`, by id) and has its shape. Burn would load the state of a parameter of
/// another shape, such as one of the six tensors a plain network had before its parameters
/// became one, and panic at the next step.
fn check_optimizer_record(
    bytes: burn::tensor::Bytes,
    param_shapes: &[Vec<usize>],
) -> Result<(), AgentError> {
    let error = |what: String| AgentError::Checkpoint(format!("optimizer record: {what}"));
    let reader = burn_pack::Reader::from_bytes(bytes).map_err(|e| error(format!("{e:?}")))?;
    for tensor in reader.into_tensors().map_err(|e| error(format!("{e:?}")))? {
        let expected = tensor.param_id.and_then(|id| param_shapes.get(id as usize));
        if expected.is_none_or(|dims| dims.as_slice() != tensor.shape.as_slice()) {
            return Err(error(format!(
                "`{}` {:?} fits no parameter of this network (saved by another version?)",
                tensor.name,
                tensor.shape.as_slice()
            )));
        }
    }
    Ok(())
}

/// Placeholder while the real optimizer is moved out and back in during a restore.
#[derive(Clone)]
struct NoOptimizer;

impl burn::optim::Optimizer for NoOptimizer {
    type State<const D: usize> = ();
    fn step<const D: usize>(
        &self,
        _lr: burn::optim::LearningRate,
        tensor: Tensor<D>,
        _grad: Tensor<D>,
        _state: Option<()>,
    ) -> (Tensor<D>, Option<()>) {
        (tensor, None)
    }
    fn to_device<const D: usize>(state: (), _device: &Device) {
        state
    }
}

/// Index of the largest value; the first one on ties.
pub fn argmax(values: &[f32]) -> usize {
    let mut best = 0;
    for (idx, &v) in values.iter().enumerate().skip(1) {
        if v > values[best] {
            best = idx;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::{AdamSgldConfig, NoiseStreams};
    use crate::rng::stream;

    /// The record of one Adam SGLD step on a plain network of `sizes`.
    fn optimizer_record(shape: &NetShape) -> burn::tensor::Bytes {
        #[allow(deprecated)]
        let device = Device::ndarray().autodiff();
        let network = QNetwork::new(shape, &mut [stream(1, "init")], &device);
        let x = Tensor::<3>::from_data(TensorData::new(vec![0.5f32; 3], [1, 1, 3]), &device);
        let grads =
            GradientsParams::from_grads(network.forward(x, None).sum().backward(), &network);
        let mut optimizer = AdamSgldConfig::default().init(NoiseStreams::new(vec![stream(1, "n")]));
        let _ = optimizer.step(0.1, network, grads);
        optimizer.into_bytes().unwrap()
    }

    #[test]
    fn an_optimizer_record_of_another_network_is_an_error() {
        let shape = |sizes: Vec<usize>| NetShape {
            sizes,
            lanes: 1,
            noisy_sigma0: None,
        };
        let plain = shape(vec![3, 4, 2]);
        let record = optimizer_record(&plain);
        assert!(check_optimizer_record(record.clone(), &plain.param_shapes()).is_ok());
        // The same layers held as six tensors (a noisy network's first six), as before.
        let layered = NetShape {
            noisy_sigma0: Some(0.5),
            ..plain.clone()
        };
        let err = check_optimizer_record(record.clone(), &layered.param_shapes()).unwrap_err();
        assert!(err.to_string().contains("fits no parameter"), "{err}");
        assert!(check_optimizer_record(record, &shape(vec![3, 5, 2]).param_shapes()).is_err());
    }
}
