//! DQN with perturbed-history exploration (PHE; Ishfaq et al. 2021, LSVI-PHE in Explorer).
//!
//! `n_copies` Q-networks per seed, batched as extra lanes of one network stack
//! ([`Ensemble::PerturbedCopies`] in `td.rs`), each from its own init stream.
//! - Storing: each transition gets `n_copies` Gaussian reward perturbations `N(0, sigma^2)`,
//!   drawn once from the lane's perturbation stream and kept in the replay: copy `m` fits the
//!   history with rewards `r + xi_m`, a fixed perturbed history, as LSVI-PHE does.
//! - Training: one minibatch per seed, shared by its copies (the reference's choice: the
//!   perturbations, not the sampling, make the copies differ). The bootstrapped value is the
//!   max over target copies and actions, as in the reference, so the targets are optimistic
//!   in the same way the policy is.
//! - Acting, in training and evaluation: greedy on the max over copies (no epsilon).
//!
//! Unlike the Explorer code, which redraws the reward noise at every gradient step, the
//! perturbations are fixed per transition (the PHE paper's perturbed history, Ishfaq et al. 2021);
//! the reference's extra noisy L2 penalty on the parameters is left out.

use rand_distr::{Distribution, Normal};

use crate::backend::BackendKind;
use crate::config::{AgentConfig, PheConfig};
use crate::error::{AgentError, invalid};
use crate::learner::{AgentSnapshot, LearnerSpec, QLearner, Weights, argmax};
use crate::replay::Transition;
use crate::rng::{StreamRng, stream};
use crate::strategy::{Agent, Strategy, torch_adam};
use crate::td::Ensemble;

const PERTURBATION_STREAM: &str = "reward-perturbation";

/// The PHE agent.
pub struct Phe {
    learner: QLearner,
    n_copies: usize,
    perturbation: Normal<f32>,
    /// Per lane: the reward perturbations of stored transitions.
    perturbation_rngs: Vec<StreamRng>,
    /// Scratch: one transition's perturbations.
    perturbations: Vec<f32>,
}

impl Strategy for Phe {
    type Config = PheConfig;

    fn new(
        config: &AgentConfig,
        obs_dim: usize,
        n_actions: usize,
        seeds: &[u64],
        backend: BackendKind,
    ) -> Result<Self, AgentError> {
        let own = &config.phe;
        let spec = LearnerSpec {
            optimizer: torch_adam(),
            ensemble: Ensemble::PerturbedCopies {
                n_copies: own.n_copies,
            },
            noisy_sigma0: None,
        };
        let learner = QLearner::new(config, obs_dim, n_actions, seeds, backend, spec)?;
        let perturbation =
            Normal::new(0.0, own.sigma as f32).map_err(|e| invalid("phe.sigma", e.to_string()))?;
        Ok(Self {
            learner,
            n_copies: own.n_copies,
            perturbation,
            perturbation_rngs: seeds
                .iter()
                .map(|&s| stream(s, "agent/reward-perturbation"))
                .collect(),
            perturbations: Vec::with_capacity(own.n_copies),
        })
    }
}

impl Phe {
    /// Greedy on the max over copies: `q` is `[lanes, copies, n_actions]`.
    fn greedy_on_max(&mut self, obs: &[f32], actions: &mut [usize]) -> Result<(), AgentError> {
        let q = self.learner.q_values(obs, Weights::Mean)?;
        let n_actions = self.learner.n_actions();
        let mut optimistic = vec![f32::NEG_INFINITY; n_actions];
        for (action, lane_q) in actions
            .iter_mut()
            .zip(q.chunks_exact(self.n_copies * n_actions))
        {
            optimistic.fill(f32::NEG_INFINITY);
            for copy_q in lane_q.chunks_exact(n_actions) {
                for (best, &value) in optimistic.iter_mut().zip(copy_q) {
                    *best = best.max(value);
                }
            }
            *action = argmax(&optimistic);
        }
        Ok(())
    }
}

impl Agent for Phe {
    learner_field!();

    fn explore(&mut self, obs: &[f32], actions: &mut [usize]) -> Result<(), AgentError> {
        self.greedy_on_max(obs, actions)
    }

    fn act_greedy(&mut self, obs: &[f32], actions: &mut [usize]) -> Result<(), AgentError> {
        self.greedy_on_max(obs, actions)
    }

    fn remember(&mut self, lane: usize, transition: &Transition) {
        let rng = &mut self.perturbation_rngs[lane];
        self.perturbations.clear();
        self.perturbations
            .extend((0..self.n_copies).map(|_| self.perturbation.sample(rng)));
        self.learner
            .remember_with_extras(lane, transition, &self.perturbations);
    }

    fn snapshot(&self) -> Result<AgentSnapshot, AgentError> {
        self.learner.snapshot(
            vec![(
                PERTURBATION_STREAM.to_string(),
                self.perturbation_rngs.clone(),
            )],
            Vec::new(),
        )
    }

    fn restore(&mut self, snapshot: AgentSnapshot) -> Result<(), AgentError> {
        let mut rest = self.learner.restore(snapshot)?;
        self.perturbation_rngs = rest.take_streams(PERTURBATION_STREAM, self.learner.lanes())?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::StrategyConfig;
    use crate::config::Algo;
    use crate::td::OnlineBatch;

    fn agent(seeds: &[u64]) -> Phe {
        let mut config = AgentConfig::new(Algo::Phe);
        config.phe = PheConfig {
            n_copies: 3,
            sigma: 0.5,
        };
        Phe::new(&config, 2, 2, seeds, BackendKind::Ndarray).unwrap()
    }

    #[test]
    fn perturbations_are_fixed_per_transition_and_copy() {
        let mut a = agent(&[4, 9]);
        let obs = [1.0, 0.0];
        let t = Transition {
            obs: &obs,
            action: 0,
            reward: 1.0,
            next_obs: &obs,
            terminal: false,
            next_action: None,
        };
        for _ in 0..40 {
            a.remember(1, &t);
        }
        let snap = a.snapshot().unwrap();
        let mut rng = stream(9, "agent/reward-perturbation");
        let normal = Normal::new(0.0f32, 0.5).unwrap();
        let expected: Vec<f32> = (0..40 * 3).map(|_| normal.sample(&mut rng)).collect();
        let mut stored = OnlineBatch::default();
        let slots: Vec<usize> = (0..40).collect();
        snap.replays[1].gather_into(&slots, &mut stored, &mut Default::default());
        assert_eq!(
            stored.extras, expected,
            "drawn once, in transition then copy order"
        );
        let mut again = OnlineBatch::default();
        snap.replays[1].gather_into(&[7, 7], &mut again, &mut Default::default());
        assert_eq!(
            again.extras,
            [&expected[21..24], &expected[21..24]].concat()
        );
        assert!(snap.replays[0].is_empty(), "lane 0 stored nothing");
        let spread = expected.iter().map(|x| x * x).sum::<f32>() / expected.len() as f32;
        assert!(
            (0.15..0.4).contains(&spread),
            "variance near 0.25: {spread}"
        );
    }

    #[test]
    fn acts_greedily_on_the_max_over_copies() {
        let mut a = agent(&[1, 2]);
        let obs = [1.0, 0.0, 1.0, 1.0];
        let q = a.learner.q_values(&obs, Weights::Mean).unwrap();
        assert_eq!(q.len(), 2 * 3 * 2, "lanes x copies x actions");
        let mut actions = [9, 9];
        a.act(&obs, &mut actions).unwrap();
        for (lane, &action) in actions.iter().enumerate() {
            let lane_q = &q[6 * lane..6 * lane + 6];
            let best = |act: usize| (0..3).map(|c| lane_q[2 * c + act]).fold(f32::MIN, f32::max);
            let expected = if best(1) > best(0) { 1 } else { 0 };
            assert_eq!(action, expected, "lane {lane}: {lane_q:?}");
        }
        // The copies are distinct networks.
        assert_ne!(q[0..2], q[2..4]);
    }

    #[test]
    fn validate_names_the_key() {
        let bad = PheConfig {
            n_copies: 0,
            sigma: 1.0,
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("`n_copies`")
        );
        let bad = PheConfig {
            n_copies: 2,
            sigma: f64::NAN,
        };
        assert!(bad.validate().unwrap_err().to_string().contains("`sigma`"));
    }
}
