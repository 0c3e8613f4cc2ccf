//! Episodic delayed feedback (paper section 2.3): the trajectory of episode k enters the
//! learner's replay only when episode k + tau_k begins.
//!
//! [`DelayedFeedback`] sits between one lane's environment and its learner. It only decides
//! *when* a transition is handed over; the loop does the handing, so this file knows nothing
//! of agents. Everything here is serialisable: pending trajectories are part of checkpoints.

use rand_distr::{Distribution, Geometric, Poisson};
use real_agent::Transition;
use real_agent::rng::StreamRng;
use serde::{Deserialize, Serialize};

use crate::DelayConfig;

/// The transitions of one episode, stored flat.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Index of the episode (0 = the lane's first) that produced it.
    pub episode: u64,
    obs_dim: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<u32>,
    next_actions: Vec<Option<u32>>,
    rewards: Vec<f32>,
    terminal: Vec<bool>,
}

impl Trajectory {
    fn new(episode: u64, obs_dim: usize) -> Self {
        Self {
            episode,
            obs_dim,
            ..Self::default()
        }
    }

    fn push(&mut self, t: &Transition) {
        self.obs.extend_from_slice(t.obs);
        self.next_obs.extend_from_slice(t.next_obs);
        self.actions.push(t.action as u32);
        self.next_actions.push(t.next_action.map(|a| a as u32));
        self.rewards.push(t.reward);
        self.terminal.push(t.terminal);
    }

    pub fn len(&self) -> usize {
        self.actions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// The `i`-th transition.
    pub fn transition(&self, i: usize) -> Transition<'_> {
        let d = self.obs_dim;
        Transition {
            obs: &self.obs[i * d..(i + 1) * d],
            action: self.actions[i] as usize,
            reward: self.rewards[i],
            next_obs: &self.next_obs[i * d..(i + 1) * d],
            terminal: self.terminal[i],
            next_action: self.next_actions[i].map(|a| a as usize),
        }
    }
}

/// One realised delay, for the log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct DelayRecord {
    pub episode: u64,
    /// tau, in episodes.
    pub delay: u64,
}

/// The delay distribution of [`DelayConfig`] in a form every serde format can store
/// (checkpoints use postcard, which cannot read the config's internally tagged enum).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
enum EpisodeDelay {
    None,
    Constant(u64),
    Poisson(f64),
    Geometric(f64),
}

impl From<DelayConfig> for EpisodeDelay {
    fn from(config: DelayConfig) -> Self {
        match config {
            DelayConfig::None => EpisodeDelay::None,
            DelayConfig::Constant { episodes } => EpisodeDelay::Constant(episodes),
            DelayConfig::Poisson { lambda } => EpisodeDelay::Poisson(lambda),
            DelayConfig::Geometric { p } => EpisodeDelay::Geometric(p),
        }
    }
}

/// One lane's delayed feedback for one learner.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DelayedFeedback {
    delay: EpisodeDelay,
    rng: StreamRng,
    obs_dim: usize,
    /// Episodes begun so far; the current episode is `begun - 1`.
    begun: u64,
    /// The current episode's transitions, when its delay is not zero.
    current: Option<Trajectory>,
    /// Finished, not yet released trajectories with their release episode, in episode order.
    pending: Vec<(u64, Trajectory)>,
    /// Every realised delay, one per episode begun (empty without delays).
    pub realised: Vec<DelayRecord>,
    /// Transitions handed to the learner (at once or released).
    pub delivered_transitions: u64,
    /// Trajectories released after a delay.
    pub released_trajectories: u64,
}

impl DelayedFeedback {
    /// Feedback for one lane; `rng` is the lane's own delay stream. `config` must have passed
    /// [`DelayConfig::validate`] (as `Trainer::new` ensures).
    pub fn new(config: DelayConfig, rng: StreamRng, obs_dim: usize) -> Self {
        Self {
            delay: config.into(),
            rng,
            obs_dim,
            begun: 0,
            current: None,
            pending: Vec::new(),
            realised: Vec::new(),
            delivered_transitions: 0,
            released_trajectories: 0,
        }
    }

    /// A new episode begins (call after every reset, the first included). Moves the episode
    /// that just ended to the pending list, returns the trajectories whose release episode
    /// has come (oldest first), and draws the new episode's delay.
    pub fn begin_episode(&mut self) -> Vec<Trajectory> {
        let episode = self.begun;
        self.begun += 1;
        if let Some(finished) = self.current.take() {
            let release = finished.episode + self.last_delay();
            self.pending.push((release, finished));
        }
        let (due, waiting): (Vec<_>, Vec<_>) = std::mem::take(&mut self.pending)
            .into_iter()
            .partition(|(release, _)| *release <= episode);
        self.pending = waiting;
        let released: Vec<Trajectory> = due.into_iter().map(|(_, t)| t).collect();
        self.released_trajectories += released.len() as u64;
        self.delivered_transitions += released.iter().map(|t| t.len() as u64).sum::<u64>();
        if let Some(delay) = self.draw() {
            self.realised.push(DelayRecord { episode, delay });
            if delay > 0 {
                self.current = Some(Trajectory::new(episode, self.obs_dim));
            }
        }
        released
    }

    /// Routes one transition of the current episode: `true` means hand it to the learner now;
    /// `false` means it was kept for later.
    pub fn observe(&mut self, t: &Transition) -> bool {
        match &mut self.current {
            Some(trajectory) => {
                trajectory.push(t);
                false
            }
            None => {
                self.delivered_transitions += 1;
                true
            }
        }
    }

    /// Trajectories not yet released (the current one included, if it is being held).
    pub fn pending_trajectories(&self) -> usize {
        self.pending.len()
            + self
                .current
                .as_ref()
                .map_or(0, |t| (!t.is_empty()) as usize)
    }

    /// Transitions not yet released.
    pub fn pending_transitions(&self) -> u64 {
        let held: usize = self.pending.iter().map(|(_, t)| t.len()).sum();
        (held + self.current.as_ref().map_or(0, Trajectory::len)) as u64
    }

    fn last_delay(&self) -> u64 {
        self.realised.last().map_or(0, |r| r.delay)
    }

    /// The delay of a new episode; `None` without delayed feedback (no number is drawn, so a
    /// run without delays is unchanged).
    fn draw(&mut self) -> Option<u64> {
        match self.delay {
            EpisodeDelay::None => None,
            EpisodeDelay::Constant(episodes) => Some(episodes),
            EpisodeDelay::Poisson(lambda) => {
                let poisson = Poisson::new(lambda).expect("lambda validated > 0");
                Some(poisson.sample(&mut self.rng) as u64)
            }
            EpisodeDelay::Geometric(p) => {
                let geometric = Geometric::new(p).expect("p validated in (0, 1]");
                Some(geometric.sample(&mut self.rng))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use real_agent::rng::stream;

    /// Plays `episodes` episodes of `len` steps; every transition's observation is its
    /// episode index. Returns, per episode k, the episodes visible to the learner when k
    /// begins, and the feedback at the end.
    fn play(config: DelayConfig, episodes: u64, len: usize) -> (Vec<Vec<u64>>, DelayedFeedback) {
        let mut feedback = DelayedFeedback::new(config, stream(1, "delay"), 1);
        let mut visible: Vec<u64> = Vec::new();
        let mut at_start = Vec::new();
        for k in 0..episodes {
            for t in feedback.begin_episode() {
                visible.extend((0..t.len()).map(|i| t.transition(i).obs[0] as u64));
            }
            let mut seen: Vec<u64> = visible.clone();
            seen.dedup();
            at_start.push(seen);
            for _ in 0..len {
                let obs = [k as f32];
                let t = Transition {
                    obs: &obs,
                    action: 0,
                    reward: 0.0,
                    next_obs: &obs,
                    terminal: false,
                    next_action: None,
                };
                if feedback.observe(&t) {
                    visible.push(k);
                }
            }
        }
        (at_start, feedback)
    }

    #[test]
    fn constant_delay_shows_exactly_the_episodes_up_to_k_minus_d() {
        for d in 1..4u64 {
            let (at_start, _) = play(DelayConfig::Constant { episodes: d }, 12, 3);
            for (k, seen) in at_start.iter().enumerate() {
                let expected: Vec<u64> = (0..(k as u64 + 1).saturating_sub(d)).collect();
                assert_eq!(seen, &expected, "d = {d}, episode {k}");
            }
        }
    }

    #[test]
    fn no_delay_and_zero_delay_hand_every_transition_over_at_once() {
        for config in [DelayConfig::None, DelayConfig::Constant { episodes: 0 }] {
            let (_, feedback) = play(config, 5, 4);
            assert_eq!(feedback.delivered_transitions, 20);
            assert_eq!(feedback.pending_transitions(), 0);
        }
    }

    #[test]
    fn random_delays_never_lose_a_transition() {
        for config in [
            DelayConfig::Poisson { lambda: 3.0 },
            DelayConfig::Geometric { p: 0.3 },
        ] {
            let (_, feedback) = play(config, 200, 5);
            assert_eq!(
                feedback.delivered_transitions + feedback.pending_transitions(),
                1000,
                "{config:?}"
            );
            assert_eq!(feedback.realised.len(), 200);
            let mean = feedback.realised.iter().map(|r| r.delay).sum::<u64>() as f64 / 200.0;
            let expected = match config {
                DelayConfig::Poisson { lambda } => lambda,
                DelayConfig::Geometric { p } => (1.0 - p) / p,
                _ => unreachable!(),
            };
            assert!(
                (mean - expected).abs() < 0.6,
                "{config:?}: mean delay {mean}"
            );
        }
    }
}
