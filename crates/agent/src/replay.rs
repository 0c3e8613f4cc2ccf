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

/// A fixed-capacity ring buffer of transitions, each slot's fields side by side in one row:
/// `obs | next_obs | extras | reward | continue | action | next_action`, all f32.
///
/// One row per slot because sampling is random access: with every field in an array of its
/// own, a sampled transition touched some ten cache lines (two observation rows and a line
/// for each scalar field), and copying them out was a seventh of a ten-seed training run
/// once the buffers (2 MB a lane on N-Chain) outgrew the caches; a row touches four or five.
/// Actions are stored as f32, exact below 2^24.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    /// Strategy extras per transition (0 for plain DQN).
    extras_dim: usize,
    /// Next slot to write.
    cursor: usize,
    len: usize,
    /// `[capacity, row_len]`.
    rows: Vec<f32>,
}

/// The largest action a row stores exactly.
const MAX_ACTION: usize = 1 << 24;

impl ReplayBuffer {
    pub fn new(capacity: usize, obs_dim: usize, extras_dim: usize) -> Self {
        let mut buffer = Self {
            capacity,
            obs_dim,
            extras_dim,
            cursor: 0,
            len: 0,
            rows: Vec::new(),
        };
        buffer.rows = vec![0.0; capacity * buffer.row_len()];
        buffer
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Values per slot: two observations, the extras and four scalars.
    fn row_len(&self) -> usize {
        2 * self.obs_dim + self.extras_dim + 4
    }

    /// Whether `self` (say, read from a checkpoint) has the sizes of `other` and consistent
    /// contents, so that it can stand in for it.
    pub fn fits(&self, other: &ReplayBuffer) -> bool {
        let (c, d, e) = (self.capacity, self.obs_dim, self.extras_dim);
        (c, d, e) == (other.capacity, other.obs_dim, other.extras_dim)
            && self.cursor < c
            && self.len <= c
            && self.rows.len() == c * self.row_len()
    }

    /// Stores a transition and its `extras_dim` extras, overwriting the oldest once full.
    pub fn push(&mut self, t: &Transition, extras: &[f32]) {
        debug_assert_eq!(
            extras.len(),
            self.extras_dim,
            "the strategy sizes its extras"
        );
        let next_action = t.next_action.unwrap_or(0);
        assert!(
            t.action < MAX_ACTION && next_action < MAX_ACTION,
            "actions below 2^24 are stored exactly"
        );
        let (d, width) = (self.obs_dim, self.row_len());
        let row = &mut self.rows[self.cursor * width..(self.cursor + 1) * width];
        let (obs, rest) = row.split_at_mut(d);
        let (next_obs, rest) = rest.split_at_mut(d);
        let (stored_extras, scalars) = rest.split_at_mut(self.extras_dim);
        obs.copy_from_slice(t.obs);
        next_obs.copy_from_slice(t.next_obs);
        stored_extras.copy_from_slice(extras);
        let continues = if t.terminal { 0.0 } else { 1.0 };
        scalars.copy_from_slice(&[t.reward, continues, t.action as f32, next_action as f32]);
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
        let (d, e, width) = (self.obs_dim, self.extras_dim, self.row_len());
        let row_of = |slot: usize| &self.rows[slot * width..(slot + 1) * width];
        // The rows are random and mostly not in cache: asking for a few rows ahead keeps
        // several misses in flight instead of one at a time.
        const AHEAD: usize = 4;
        for &slot in slots.iter().take(AHEAD) {
            prefetch(row_of(slot));
        }
        for (i, &slot) in slots.iter().enumerate() {
            if let Some(&ahead) = slots.get(i + AHEAD) {
                prefetch(row_of(ahead));
            }
            let row = row_of(slot);
            let (obs, rest) = row.split_at(d);
            let (next_obs, rest) = rest.split_at(d);
            let (extras, scalars) = rest.split_at(e);
            let &[reward, continues, action, next_action] = scalars else {
                unreachable!("a row ends in four scalars")
            };
            online.obs.extend_from_slice(obs);
            online.actions.push(action as i64);
            online.extras.extend_from_slice(extras);
            target.next_obs.extend_from_slice(next_obs);
            target.next_actions.push(next_action as i64);
            target.rewards.push(reward);
            target.continues.push(continues);
        }
    }
}

/// Asks the CPU to bring `row`'s cache lines in; a hint, without effect on any value.
#[inline(always)]
fn prefetch(row: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        let start = row.as_ptr().cast::<i8>();
        let bytes = std::mem::size_of_val(row);
        // SAFETY: SSE is part of x86-64, and a prefetch never faults (every address is in
        // `row` anyway).
        unsafe {
            for offset in (0..bytes).step_by(64) {
                _mm_prefetch::<_MM_HINT_T0>(start.wrapping_add(offset));
            }
            if bytes > 0 {
                _mm_prefetch::<_MM_HINT_T0>(start.wrapping_add(bytes - 1));
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = row;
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
    fn actions_come_back_exactly_up_to_the_largest_storable() {
        let mut buf = ReplayBuffer::new(2, 1, 0);
        let largest = MAX_ACTION - 1;
        let t = Transition {
            obs: &[0.5],
            action: largest,
            reward: 1.0,
            next_obs: &[0.5],
            terminal: false,
            next_action: Some(largest - 1),
        };
        buf.push(&t, &[]);
        let (mut online, mut target) = (OnlineBatch::default(), TargetBatch::default());
        buf.gather_into(&[0], &mut online, &mut target);
        assert_eq!(online.actions, vec![largest as i64]);
        assert_eq!(target.next_actions, vec![largest as i64 - 1]);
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
