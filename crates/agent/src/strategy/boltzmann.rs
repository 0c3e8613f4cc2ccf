//! DQN with Boltzmann (softmax) exploration: DQN's network, target and training, with the
//! epsilon-greedy rule replaced by drawing each action with probability proportional to
//! `exp(Q(s, a) / temperature)`. The strategy added as `docs/extending.md`'s worked
//! example: this file, its `[agent.boltzmann]` table (`config::BoltzmannConfig`) and its
//! line in the registry (`config::with_strategies`).

use rand::RngExt;

use crate::backend::BackendKind;
use crate::config::{AgentConfig, BoltzmannConfig};
use crate::error::AgentError;
use crate::learner::{AgentSnapshot, LearnerSpec, QLearner, Weights};
use crate::strategy::{Agent, Strategy, torch_adam};

/// The Boltzmann-exploration DQN agent.
pub struct BoltzmannDqn {
    learner: QLearner,
    temperature: f64,
}

impl Strategy for BoltzmannDqn {
    type Config = BoltzmannConfig;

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
            temperature: config.boltzmann.temperature,
        })
    }
}

/// The action whose share of the softmax of `q / temperature` holds `u` (in [0, 1)): the
/// inverse of the distribution function, action by action.
fn softmax_action(q: &[f32], temperature: f64, u: f64) -> usize {
    let max = q.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let weights = q.iter().map(|&v| ((v as f64 - max) / temperature).exp());
    let total: f64 = weights.clone().sum();
    let mut below = 0.0;
    for (action, w) in weights.enumerate() {
        below += w / total;
        if u < below {
            return action;
        }
    }
    q.len() - 1
}

impl Agent for BoltzmannDqn {
    learner_field!();

    fn explore(&mut self, obs: &[f32], actions: &mut [usize]) -> Result<(), AgentError> {
        let q = self.learner.q_values(obs, Weights::Mean)?;
        let n = self.learner.n_actions();
        for (lane, action) in actions.iter_mut().enumerate() {
            // Each lane draws from its own stream.
            let u = self.learner.explore_rngs[lane].random::<f64>();
            *action = softmax_action(&q[lane * n..(lane + 1) * n], self.temperature, u);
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
    use super::softmax_action;

    #[test]
    fn softmax_draws_follow_the_q_values() {
        let q = [0.0, 1.0, 0.0];
        // With exp(1/0.5) = 7.39, action 1 holds (0.106, 0.894] of the unit interval.
        assert_eq!(softmax_action(&q, 0.5, 0.05), 0);
        assert_eq!(softmax_action(&q, 0.5, 0.5), 1);
        assert_eq!(softmax_action(&q, 0.5, 0.95), 2);
        // A cold temperature is greedy, a hot one uniform.
        assert_eq!(softmax_action(&q, 1e-3, 0.01), 1);
        assert_eq!(softmax_action(&q, 1e6, 0.2), 0);
        assert_eq!(softmax_action(&q, 1e6, 0.5), 1);
    }
}
