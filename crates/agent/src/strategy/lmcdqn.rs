//! Adam LMCDQN (Ishfaq et al. 2024): Thompson-style exploration by Langevin sampling.
//!
//! The Q-network's parameters are updated by Adam SGLD (`optim/adam_sgld.rs`): every gradient
//! step adds scaled Gaussian noise, so the network is an approximate posterior sample. The
//! agent acts greedily on it; exploration comes only from the noise in the weights.

use crate::backend::BackendKind;
use crate::config::{AgentConfig, LmcdqnConfig};
use crate::error::AgentError;
use crate::learner::{AgentSnapshot, LearnerSpec, QLearner, Weights};
use crate::optim::NoiseStreams;
use crate::rng::stream;
use crate::strategy::{Agent, Strategy};

const NOISE_STREAM: &str = "sgld-noise";

/// The Adam LMCDQN agent.
pub struct AdamLmcDqn {
    learner: QLearner,
    /// The Langevin noise streams, shared with the optimizer (saved with checkpoints).
    noise: NoiseStreams,
}

impl Strategy for AdamLmcDqn {
    type Config = LmcdqnConfig;

    fn new(
        config: &AgentConfig,
        obs_dim: usize,
        n_actions: usize,
        seeds: &[u64],
        backend: BackendKind,
    ) -> Result<Self, AgentError> {
        let noise = NoiseStreams::new(
            seeds
                .iter()
                .map(|&s| stream(s, "agent/sgld-noise"))
                .collect(),
        );
        let optimizer = config.lmcdqn.init(noise.clone());
        let spec = LearnerSpec::single(optimizer);
        let learner = QLearner::new(config, obs_dim, n_actions, seeds, backend, spec)?;
        Ok(Self { learner, noise })
    }
}

impl Agent for AdamLmcDqn {
    learner_field!();

    fn explore(&mut self, obs: &[f32], actions: &mut [usize]) -> Result<(), AgentError> {
        self.learner.greedy(obs, Weights::Mean, actions)
    }

    fn snapshot(&self) -> Result<AgentSnapshot, AgentError> {
        self.learner.snapshot(
            vec![(NOISE_STREAM.to_string(), self.noise.snapshot())],
            Vec::new(),
        )
    }

    fn restore(&mut self, snapshot: AgentSnapshot) -> Result<(), AgentError> {
        let mut rest = self.learner.restore(snapshot)?;
        self.noise
            .restore(rest.take_streams(NOISE_STREAM, self.learner.lanes())?);
        Ok(())
    }
}
