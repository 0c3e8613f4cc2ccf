//! NoisyNet DQN (Fortunato et al. 2018): exploration by learned noise in the weights.
//!
//! Every layer is a factorised Gaussian noisy layer (`qnet.rs`): weights
//! `mu + sigma * (f(eps_in) f(eps_out)^T)`, `mu ~ U(±1/sqrt(in))`, sigma starting at
//! `sigma0 / sqrt(in)`, both trained by Adam. The noise comes from each lane's own
//! `agent/weight-noise` stream and is drawn afresh for every action selection and every
//! training minibatch. The agent acts greedily on the noisy network (no epsilon); evaluation
//! uses the mean weights `mu`.
//!
//! The target network is a noisy network too (a copy of `mu` and `sigma` at each sync) and
//! gets its own independent noise sample per minibatch, as in the NoisyNet-DQN loss of
//! Fortunato et al. (eq. 8: `y = r + gamma max_b Q(s', b, eps'; zeta^-)`) and in the
//! reference code. The alternative, a mean-weight target, would lower the variance of `y`,
//! but then the TD target would not be the loss the paper defines and the reference runs.

use crate::backend::BackendKind;
use crate::config::{AgentConfig, NoisyNetConfig};
use crate::error::AgentError;
use crate::learner::{AgentSnapshot, LearnerSpec, QLearner, Weights};
use crate::strategy::{Agent, Strategy, torch_adam};
use crate::td::Ensemble;

/// The NoisyNet DQN agent.
pub struct NoisyNetDqn {
    learner: QLearner,
}

impl Strategy for NoisyNetDqn {
    type Config = NoisyNetConfig;

    fn new(
        config: &AgentConfig,
        obs_dim: usize,
        n_actions: usize,
        seeds: &[u64],
        backend: BackendKind,
    ) -> Result<Self, AgentError> {
        let spec = LearnerSpec {
            optimizer: torch_adam(),
            ensemble: Ensemble::Single,
            noisy_sigma0: Some(config.noisynet.sigma0),
        };
        let learner = QLearner::new(config, obs_dim, n_actions, seeds, backend, spec)?;
        Ok(Self { learner })
    }
}

impl Agent for NoisyNetDqn {
    learner_field!();

    fn explore(&mut self, obs: &[f32], actions: &mut [usize]) -> Result<(), AgentError> {
        self.learner.greedy(obs, Weights::Sampled, actions)
    }

    // `act_greedy` is the trait's default: greedy with `Weights::Mean`.

    fn snapshot(&self) -> Result<AgentSnapshot, AgentError> {
        // The weight-noise streams belong to the learner, which draws training noise too.
        self.learner.snapshot(Vec::new(), Vec::new())
    }

    fn restore(&mut self, snapshot: AgentSnapshot) -> Result<(), AgentError> {
        self.learner.restore(snapshot).map(drop)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::StrategyConfig;
    use crate::config::Algo;

    fn agent(sigma0: f64) -> NoisyNetDqn {
        let mut config = AgentConfig::new(Algo::Noisynet);
        config.noisynet.sigma0 = sigma0;
        NoisyNetDqn::new(&config, 4, 3, &[5, 6], BackendKind::Ndarray).unwrap()
    }

    #[test]
    fn sampled_weights_vary_and_mean_weights_do_not() {
        let mut a = agent(0.5);
        let obs: Vec<f32> = (0..8).map(|i| (i % 3) as f32).collect();
        let mean = a.learner.q_values(&obs, Weights::Mean).unwrap();
        assert_eq!(mean.len(), 2 * 3);
        assert_eq!(mean, a.learner.q_values(&obs, Weights::Mean).unwrap());
        let s1 = a.learner.q_values(&obs, Weights::Sampled).unwrap();
        let s2 = a.learner.q_values(&obs, Weights::Sampled).unwrap();
        assert_ne!(s1, s2, "fresh noise for every action selection");
        assert_ne!(s1, mean);
        // With sigma0 = 0 the noisy network is its mean network.
        let mut quiet = agent(0.0);
        let q_mean = quiet.learner.q_values(&obs, Weights::Mean).unwrap();
        assert_eq!(q_mean, mean, "same mu init");
        assert_eq!(
            q_mean,
            quiet.learner.q_values(&obs, Weights::Sampled).unwrap()
        );
    }

    #[test]
    fn evaluation_uses_the_mean_weights() {
        let mut a = agent(0.5);
        let obs = vec![1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0];
        let q = a.learner.q_values(&obs, Weights::Mean).unwrap();
        let mut actions = [9, 9];
        a.act_greedy(&obs, &mut actions).unwrap();
        for lane in 0..2 {
            assert_eq!(
                actions[lane],
                crate::learner::argmax(&q[3 * lane..3 * lane + 3])
            );
        }
    }

    #[test]
    fn validate_names_the_key() {
        let err = NoisyNetConfig { sigma0: -1.0 }.validate().unwrap_err();
        assert!(err.to_string().contains("`sigma0`"), "{err}");
    }
}
