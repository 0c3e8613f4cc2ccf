//! DQN with epsilon-greedy exploration (Mnih et al. 2013), trained with Adam.
//!
//! Acting: during the first `random_steps` env steps, uniformly random; after that, random
//! with probability epsilon, which falls linearly from `epsilon_start` to `epsilon_end` over
//! `epsilon_decay_steps` env steps (counted from step 0, as the reference does: with the
//! defaults epsilon has reached 0.01 when the random phase ends).

use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::backend::BackendKind;
use crate::config::AgentConfig;
use crate::error::{AgentError, require};
use crate::learner::{AgentSnapshot, LearnerSpec, QLearner, Weights};
use crate::strategy::{Agent, Strategy, StrategyConfig, torch_adam};

/// DQN's epsilon schedule (reference: LinearEpsilonGreedy, 1.0 -> 0.01 over 1000 steps).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    pub epsilon_start: f64,
    pub epsilon_end: f64,
    /// Env steps over which epsilon falls from start to end.
    pub epsilon_decay_steps: u64,
}

impl Default for DqnConfig {
    fn default() -> Self {
        Self {
            epsilon_start: 1.0,
            epsilon_end: 0.01,
            epsilon_decay_steps: 1000,
        }
    }
}

impl StrategyConfig for DqnConfig {
    fn validate(&self) -> Result<(), AgentError> {
        for (key, value) in [
            ("epsilon_start", self.epsilon_start),
            ("epsilon_end", self.epsilon_end),
        ] {
            require((0.0..=1.0).contains(&value), key, "in [0, 1]", value)?;
        }
        Ok(())
    }
}

impl DqnConfig {
    /// Epsilon after `step` env steps.
    pub fn epsilon(&self, step: u64) -> f64 {
        if step >= self.epsilon_decay_steps {
            return self.epsilon_end;
        }
        let frac = step as f64 / self.epsilon_decay_steps as f64;
        self.epsilon_start + frac * (self.epsilon_end - self.epsilon_start)
    }
}

/// The DQN agent.
pub struct Dqn {
    learner: QLearner,
    schedule: DqnConfig,
}

impl Strategy for Dqn {
    type Config = DqnConfig;

    fn new(
        config: &AgentConfig,
        obs_dim: usize,
        n_actions: usize,
        seeds: &[u64],
        backend: BackendKind,
    ) -> Result<Self, AgentError> {
        let spec = LearnerSpec::single(torch_adam());
        let learner = QLearner::new(config, obs_dim, n_actions, seeds, backend, spec)?;
        Ok(Self {
            learner,
            schedule: config.dqn.clone(),
        })
    }
}

impl Agent for Dqn {
    learner_field!();

    fn explore(&mut self, obs: &[f32], actions: &mut [usize]) -> Result<(), AgentError> {
        let epsilon = self.schedule.epsilon(self.learner.counters().env_steps);
        self.learner.greedy(obs, Weights::Mean, actions)?;
        for (lane, action) in actions.iter_mut().enumerate() {
            // Every lane draws its coin (and, on heads, its action) from its own stream.
            if self.learner.explore_rngs[lane].random::<f64>() < epsilon {
                *action = self.learner.random_action(lane);
            }
        }
        Ok(())
    }

    fn snapshot(&self) -> Result<AgentSnapshot, AgentError> {
        self.learner.snapshot(Vec::new(), Vec::new())
    }

    fn restore(&mut self, snapshot: AgentSnapshot) -> Result<(), AgentError> {
        self.learner.restore(snapshot).map(drop)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epsilon_falls_linearly_then_stays() {
        let s = DqnConfig::default();
        assert_eq!(s.epsilon(0), 1.0);
        assert!((s.epsilon(500) - 0.505).abs() < 1e-12);
        assert_eq!(s.epsilon(1000), 0.01);
        assert_eq!(s.epsilon(50_000), 0.01);
    }
}
