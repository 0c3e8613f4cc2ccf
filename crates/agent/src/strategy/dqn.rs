//! DQN with epsilon-greedy exploration (Mnih et al. 2013), trained with Adam.
//!
//! Acting: during the first `random_steps` env steps, uniformly random; after that, random
//! with probability epsilon, which falls linearly from `epsilon_start` to `epsilon_end` over
//! `epsilon_decay_steps` env steps (counted from step 0, as the reference does: with the
//! defaults epsilon has reached 0.01 when the random phase ends).

use rand::RngExt;

use crate::backend::BackendKind;
use crate::config::{AgentConfig, DqnConfig};
use crate::error::AgentError;
use crate::learner::{AgentSnapshot, LearnerSpec, QLearner, Weights};
use crate::strategy::{Agent, Strategy, torch_adam};

/// Epsilon after `step` env steps: linear from `epsilon_start` to `epsilon_end` over
/// `epsilon_decay_steps`, then flat.
pub fn epsilon(schedule: &DqnConfig, step: u64) -> f64 {
    if step >= schedule.epsilon_decay_steps {
        return schedule.epsilon_end;
    }
    let frac = step as f64 / schedule.epsilon_decay_steps as f64;
    schedule.epsilon_start + frac * (schedule.epsilon_end - schedule.epsilon_start)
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
        let epsilon = epsilon(&self.schedule, self.learner.counters().env_steps);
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
        assert_eq!(epsilon(&s, 0), 1.0);
        assert!((epsilon(&s, 500) - 0.505).abs() < 1e-12);
        assert_eq!(epsilon(&s, 1000), 0.01);
        assert_eq!(epsilon(&s, 50_000), 0.01);
    }
}
