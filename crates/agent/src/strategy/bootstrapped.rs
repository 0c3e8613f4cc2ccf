//! Bootstrapped DQN (Osband et al. 2016): deep exploration with an ensemble of heads.
//!
//! `n_heads` heads share the MLP torso: the last layer has `n_heads * n_actions` outputs, so
//! every head is computed by the same batched ops ([`Ensemble::MaskedHeads`] in `td.rs`).
//! - Storing: each transition gets one Bernoulli(`p_mask`) mask per head, drawn once from the
//!   lane's mask stream and kept in the replay; head `h` learns only from transitions whose
//!   mask for `h` is 1, bootstrapping from its own target head.
//! - Acting: one head per training episode, drawn uniformly when the episode begins; the
//!   agent is greedy on it (no epsilon).
//! - Evaluation: majority vote of the heads' greedy actions, ties to the lowest action.

use rand::RngExt;

use crate::backend::BackendKind;
use crate::config::{AgentConfig, BootstrappedConfig};
use crate::error::AgentError;
use crate::learner::{AgentSnapshot, LearnerSpec, QLearner, Weights, argmax};
use crate::replay::Transition;
use crate::rng::{StreamRng, stream};
use crate::strategy::{Agent, Strategy, torch_adam};
use crate::td::Ensemble;

const MASK_STREAM: &str = "bootstrap-mask";
const HEAD_STREAM: &str = "episode-head";
const HEAD_VALUE: &str = "episode-head";

/// The Bootstrapped DQN agent.
pub struct BootstrappedDqn {
    learner: QLearner,
    config: BootstrappedConfig,
    /// Per lane: the masks of stored transitions.
    mask_rngs: Vec<StreamRng>,
    /// Per lane: the head of each new episode.
    head_rngs: Vec<StreamRng>,
    /// Per lane: the head acting in the current episode (0 until the first episode begins).
    episode_heads: Vec<usize>,
    /// Scratch: one transition's masks.
    masks: Vec<f32>,
}

impl Strategy for BootstrappedDqn {
    type Config = BootstrappedConfig;

    fn new(
        config: &AgentConfig,
        obs_dim: usize,
        n_actions: usize,
        seeds: &[u64],
        backend: BackendKind,
    ) -> Result<Self, AgentError> {
        let own = config.bootstrapped.clone();
        let spec = LearnerSpec {
            optimizer: torch_adam(),
            ensemble: Ensemble::MaskedHeads {
                n_heads: own.n_heads,
            },
            noisy_sigma0: None,
        };
        let learner = QLearner::new(config, obs_dim, n_actions, seeds, backend, spec)?;
        Ok(Self {
            learner,
            mask_rngs: seeds
                .iter()
                .map(|&s| stream(s, "agent/bootstrap-mask"))
                .collect(),
            head_rngs: seeds
                .iter()
                .map(|&s| stream(s, "agent/episode-head"))
                .collect(),
            episode_heads: vec![0; seeds.len()],
            masks: Vec::with_capacity(own.n_heads),
            config: own,
        })
    }
}

/// The action most heads choose greedily; on a tie of votes, the lowest action. `q` holds
/// one lane's `[n_heads, n_actions]` Q-values.
pub fn majority_vote(q: &[f32], n_actions: usize) -> usize {
    // Vote counts are small integers, exact in f32, so `argmax` breaks their ties too.
    let mut votes = vec![0.0f32; n_actions];
    for head_q in q.chunks_exact(n_actions) {
        votes[argmax(head_q)] += 1.0;
    }
    argmax(&votes)
}

impl Agent for BootstrappedDqn {
    learner_field!();

    fn explore(&mut self, obs: &[f32], actions: &mut [usize]) -> Result<(), AgentError> {
        let q = self.learner.q_values(obs, Weights::Mean)?;
        let n_actions = self.learner.n_actions();
        let per_lane = self.config.n_heads * n_actions;
        for (lane, action) in actions.iter_mut().enumerate() {
            let head = lane * per_lane + self.episode_heads[lane] * n_actions;
            *action = argmax(&q[head..head + n_actions]);
        }
        Ok(())
    }

    fn act_greedy(&mut self, obs: &[f32], actions: &mut [usize]) -> Result<(), AgentError> {
        let q = self.learner.q_values(obs, Weights::Mean)?;
        let n_actions = self.learner.n_actions();
        let per_lane = self.config.n_heads * n_actions;
        for (action, lane_q) in actions.iter_mut().zip(q.chunks_exact(per_lane)) {
            *action = majority_vote(lane_q, n_actions);
        }
        Ok(())
    }

    fn begin_episode(&mut self, lane: usize) {
        self.episode_heads[lane] = self.head_rngs[lane].random_range(0..self.config.n_heads);
    }

    fn remember(&mut self, lane: usize, transition: &Transition) {
        let (p_mask, rng) = (self.config.p_mask, &mut self.mask_rngs[lane]);
        self.masks.clear();
        self.masks.extend(
            (0..self.config.n_heads).map(|_| f32::from(u8::from(rng.random::<f64>() < p_mask))),
        );
        self.learner
            .remember_with_extras(lane, transition, &self.masks);
    }

    fn snapshot(&self) -> Result<AgentSnapshot, AgentError> {
        self.learner.snapshot(
            vec![
                (MASK_STREAM.to_string(), self.mask_rngs.clone()),
                (HEAD_STREAM.to_string(), self.head_rngs.clone()),
            ],
            vec![(
                HEAD_VALUE.to_string(),
                self.episode_heads.iter().map(|&h| h as u64).collect(),
            )],
        )
    }

    fn restore(&mut self, snapshot: AgentSnapshot) -> Result<(), AgentError> {
        let mut rest = self.learner.restore(snapshot)?;
        self.mask_rngs = rest.take_streams(MASK_STREAM, self.learner.lanes())?;
        self.head_rngs = rest.take_streams(HEAD_STREAM, self.learner.lanes())?;
        let heads = rest.take_lane_values(HEAD_VALUE)?;
        if let Some(&bad) = heads.iter().find(|&&h| h >= self.config.n_heads as u64) {
            return Err(AgentError::Checkpoint(format!(
                "episode head {bad} of {} heads",
                self.config.n_heads
            )));
        }
        self.episode_heads = heads.into_iter().map(|h| h as usize).collect();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::StrategyConfig;
    use crate::config::Algo;

    fn agent(p_mask: f64, seeds: &[u64]) -> BootstrappedDqn {
        let mut config = AgentConfig::new(Algo::Bootstrapped);
        config.bootstrapped = BootstrappedConfig { n_heads: 6, p_mask };
        BootstrappedDqn::new(&config, 3, 2, seeds, BackendKind::Ndarray).unwrap()
    }

    #[test]
    fn majority_vote_counts_heads_and_breaks_ties_low() {
        // Heads' greedy actions: 2, 1, 2, 0 -> 2 wins.
        let q = [0., 0., 1., 0., 1., 0., 0., 0., 5., 9., 0., 0.];
        assert_eq!(majority_vote(&q, 3), 2);
        // Greedy actions 1, 0 (one vote each): the lowest action.
        assert_eq!(majority_vote(&[0., 1., 1., 0.], 2), 0);
        // A head's own tie goes to its lowest action too: both heads vote 0.
        assert_eq!(majority_vote(&[1., 1., 3., 3.], 2), 0);
    }

    #[test]
    fn masks_are_drawn_once_per_transition_and_head() {
        let mut a = agent(0.5, &[7]);
        let obs = [1.0, 0.0, 0.0];
        let t = Transition {
            obs: &obs,
            action: 1,
            reward: 0.0,
            next_obs: &obs,
            terminal: false,
            next_action: None,
        };
        for _ in 0..50 {
            a.remember(0, &t);
        }
        let snap = a.snapshot().unwrap();
        // The masks the replay holds are exactly the stream's draws, transition by transition.
        let mut rng = stream(7, "agent/bootstrap-mask");
        let expected: Vec<f32> = (0..50 * 6)
            .map(|_| f32::from(u8::from(rng.random::<f64>() < 0.5)))
            .collect();
        let mut stored = crate::td::OnlineBatch::default();
        let slots: Vec<usize> = (0..50).collect();
        snap.replays[0].gather_into(&slots, &mut stored, &mut Default::default());
        assert_eq!(stored.extras, expected);
        // Sampling the same slot twice returns the same masks: they are fixed, not redrawn.
        let mut twice = crate::td::OnlineBatch::default();
        snap.replays[0].gather_into(&[3, 3], &mut twice, &mut Default::default());
        assert_eq!(twice.extras[..6], twice.extras[6..]);
        assert_eq!(twice.extras[..6], expected[18..24]);
        let ones = expected.iter().filter(|&&m| m == 1.0).count();
        assert!((100..200).contains(&ones), "about half: {ones} of 300");
    }

    #[test]
    fn the_episode_head_is_redrawn_per_episode_and_survives_a_snapshot() {
        let mut a = agent(1.0, &[1, 2]);
        let mut heads = Vec::new();
        for _ in 0..20 {
            a.begin_episode(1);
            heads.push(a.episode_heads[1]);
        }
        assert!(heads.iter().any(|&h| h != heads[0]), "{heads:?}");
        assert!(heads.iter().all(|&h| h < 6));
        assert_eq!(a.episode_heads[0], 0, "lane 0 untouched");
        let snap = a.snapshot().unwrap();
        let mut b = agent(1.0, &[1, 2]);
        b.restore(snap).unwrap();
        assert_eq!(b.episode_heads, a.episode_heads);
        a.begin_episode(1);
        b.begin_episode(1);
        assert_eq!(b.episode_heads, a.episode_heads);
    }

    #[test]
    fn config_errors_name_the_key() {
        let bad = BootstrappedConfig {
            n_heads: 10,
            p_mask: 0.0,
        };
        assert!(bad.validate().unwrap_err().to_string().contains("`p_mask`"));
        let bad = BootstrappedConfig {
            n_heads: 0,
            p_mask: 1.0,
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("`n_heads`")
        );
    }
}
