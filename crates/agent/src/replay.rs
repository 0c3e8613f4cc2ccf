//! Uniform experience replay: one ring buffer per lane.
//!
//! Besides the transition itself, each slot holds a fixed number of strategy extras drawn once
//! when the transition is stored (Bootstrapped DQN's per-head masks, PHE's per-copy reward
//! perturbations), so a transition keeps them for as long as it stays in the buffer.

use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::rng::StreamRng;
#[cfg(doc)]
use crate::td::Bootstrap;
use crate::td::{OnlineBatch, TargetBatch};

/// One transition, as the training loop hands it to an agent.
#[derive(Debug, Clone, Copy)]
pub struct Transition<'a> {
    pub obs: &'a [f32],
    pub action: usize,
    pub reward: f32,
    pub next_obs: &'a [f32],
    /// No bootstrap from `next_obs`: a true terminal state, or a time limit that the loop
    /// treats as terminal (the reference code's choice for N-Chain).
    pub terminal: bool,
    /// The action another policy would take at `next_obs`, for a [`Bootstrap::Mixed`] target
    /// (`None` where nobody else acts; the [`Bootstrap::Max`] target ignores it).
    pub next_action: Option<usize>,
}

/// A fixed-capacity ring buffer of transitions, stored as flat arrays.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    /// Strategy extras per transition (0 for plain DQN).
    extras_dim: usize,
    /// Next slot to write.
    cursor: usize,
    len: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<u32>,
    /// [`Transition::next_action`], 0 where it is `None`.
    next_actions: Vec<u32>,
    rewards: Vec<f32>,
    /// 0 where the transition is terminal, else 1: multiplies the bootstrapped value.
    continues: Vec<f32>,
    /// `[capacity, extras_dim]`.
    extras: Vec<f32>,
}

impl ReplayBuffer {
    pub fn new(capacity: usize, obs_dim: usize, extras_dim: usize) -> Self {
        Self {
            capacity,
            obs_dim,
            extras_dim,
            cursor: 0,
            len: 0,
            obs: vec![0.0; capacity * obs_dim],
            next_obs: vec![0.0; capacity * obs_dim],
            actions: vec![0; capacity],
            next_actions: vec![0; capacity],
            rewards: vec![0.0; capacity],
            continues: vec![0.0; capacity],
            extras: vec![0.0; capacity * extras_dim],
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether `self` (say, read from a checkpoint) has the sizes of `other` and consistent
    /// contents, so that it can stand in for it.
    pub fn fits(&self, other: &ReplayBuffer) -> bool {
        let (c, d, e) = (self.capacity, self.obs_dim, self.extras_dim);
        (c, d, e) == (other.capacity, other.obs_dim, other.extras_dim)
            && self.cursor < c
            && self.len <= c
            && self.obs.len() == c * d
            && self.next_obs.len() == c * d
            && self.actions.len() == c
            && self.next_actions.len() == c
            && self.rewards.len() == c
            && self.continues.len() == c
            && self.extras.len() == c * e
    }

    /// Stores a transition and its `extras_dim` extras, overwriting the oldest once full.
    pub fn push(&mut self, t: &Transition, extras: &[f32]) {
        debug_assert_eq!(
            extras.len(),
            self.extras_dim,
            "the strategy sizes its extras"
        );
        let slot = self.cursor;
        let d = self.obs_dim;
        let e = self.extras_dim;
        self.extras[slot * e..(slot + 1) * e].copy_from_slice(extras);
        self.obs[slot * d..(slot + 1) * d].copy_from_slice(t.obs);
        self.next_obs[slot * d..(slot + 1) * d].copy_from_slice(t.next_obs);
        self.actions[slot] = t.action as u32;
        self.next_actions[slot] = t.next_action.unwrap_or(0) as u32;
        self.rewards[slot] = t.reward;
        self.continues[slot] = if t.terminal { 0.0 } else { 1.0 };
        self.cursor = (self.cursor + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// Draws `batch` slots uniformly with replacement and appends them to `out`.
    pub fn sample_slots(&self, rng: &mut StreamRng, batch: usize, out: &mut Vec<usize>) {
        out.extend((0..batch).map(|_| rng.random_range(0..self.len)));
    }

    /// Appends the stored fields of `slots`: what the online network needs (and the extras,
    /// which weight or shift its TD errors) to `online`, what the TD target needs to `target`.
    pub fn gather_into(&self, slots: &[usize], online: &mut OnlineBatch, target: &mut TargetBatch) {
        let d = self.obs_dim;
        let e = self.extras_dim;
        for &slot in slots {
            online
                .obs
                .extend_from_slice(&self.obs[slot * d..(slot + 1) * d]);
            online.actions.push(self.actions[slot] as i64);
            online
                .extras
                .extend_from_slice(&self.extras[slot * e..(slot + 1) * e]);
            target
                .next_obs
                .extend_from_slice(&self.next_obs[slot * d..(slot + 1) * d]);
            target.next_actions.push(self.next_actions[slot] as i64);
            target.rewards.push(self.rewards[slot]);
            target.continues.push(self.continues[slot]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn transition(obs: &[f32], action: usize) -> Transition<'_> {
        Transition {
            obs,
            action,
            reward: action as f32,
            next_obs: obs,
            terminal: action == 2,
            next_action: Some(4 - action),
        }
    }

    #[test]
    fn wraps_around_and_overwrites_the_oldest() {
        let mut buf = ReplayBuffer::new(3, 1, 2);
        for a in 0..5 {
            buf.push(&transition(&[a as f32], a), &[a as f32, -(a as f32)]);
        }
        assert_eq!(buf.len(), 3);
        // Slots now hold transitions 3, 4, 2.
        let (mut online, mut target) = (OnlineBatch::default(), TargetBatch::default());
        buf.gather_into(&[0, 1, 2], &mut online, &mut target);
        assert_eq!(online.obs, vec![3.0, 4.0, 2.0]);
        assert_eq!(online.actions, vec![3, 4, 2]);
        assert_eq!(online.extras, vec![3.0, -3.0, 4.0, -4.0, 2.0, -2.0]);
        assert_eq!(target.next_obs, vec![3.0, 4.0, 2.0]);
        assert_eq!(target.next_actions, vec![1, 0, 2]);
        assert_eq!(target.continues, vec![1.0, 1.0, 0.0]);
    }

    #[test]
    fn samples_only_filled_slots() {
        let mut buf = ReplayBuffer::new(100, 1, 0);
        for a in 0..4 {
            buf.push(&transition(&[0.0], a), &[]);
        }
        let mut rng = crate::rng::stream(1, "replay");
        let mut slots = Vec::new();
        buf.sample_slots(&mut rng, 1000, &mut slots);
        assert!(slots.iter().all(|&s| s < 4));
        assert!((0..4).all(|s| slots.contains(&s)));
    }
}
