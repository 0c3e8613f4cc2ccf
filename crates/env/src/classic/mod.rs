//! Gymnasium's classic control (`gymnasium/envs/classic_control/`): CartPole-v1, Acrobot-v1
//! and MountainCar-v0, as Gymnasium defines them, step for step.
//!
//! Each keeps its state in `f64` and returns it as `f32`, as Gymnasium does; each counts its
//! steps and reports the last allowed one as truncated (Gymnasium's `TimeLimit`, which
//! `gymnasium.make` adds: 500, 500 and 200 steps), never as terminated. The reset draws come
//! from the environment's own stream (`reset(Some(seed))` reseeds it, `reset(None)` goes on),
//! uniform on the same intervals as Gymnasium's; Gymnasium draws them from NumPy's PCG64, so
//! the draws themselves differ while their distribution is the same.
//!
//! [`PhysicalState`] exposes the `f64` state, so that a trajectory can be replayed in
//! Gymnasium with its state set to this one's before every step: `real classic-trace`
//! writes such a trajectory, and `tests/python/test_classic_parity.py` replays it.

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use crate::EnvError;

/// The `[env]` table of a classic task, `$config`, building `$env` (through its
/// `new(Episode)`): its one key is Gymnasium's time limit, `$max_steps` by default.
macro_rules! classic_config {
    ($(#[$doc:meta])* $config:ident => $env:ident, $label:literal, $max_steps:literal) => {
        $(#[$doc])*
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $config {
            /// Gymnasium's `TimeLimit` of the task.
            pub max_episode_steps: usize,
        }

        impl Default for $config {
            fn default() -> Self {
                Self {
                    max_episode_steps: $max_steps,
                }
            }
        }

        impl EnvSpec for $config {
            type Env = $env;

            fn validate(&self) -> Result<(), EnvError> {
                super::check_max_steps(self.max_episode_steps)
            }

            fn build(&self) -> Result<$env, EnvError> {
                self.validate()?;
                Ok($env::new(super::Episode::new(self.max_episode_steps)))
            }

            fn label(&self) -> String {
                $label.into()
            }
        }
    };
}

mod acrobot;
mod cartpole;
mod mountain_car;

pub use acrobot::{Acrobot, AcrobotConfig};
pub use cartpole::{CartPole, CartPoleConfig};
pub use mountain_car::{MountainCar, MountainCarConfig};

/// An environment whose whole dynamic state is a vector of `f64` that Gymnasium's version
/// holds as `env.unwrapped.state`.
pub trait PhysicalState {
    /// The state, in Gymnasium's order.
    fn state(&self) -> &[f64];
}

/// The reset stream and step count every classic environment shares.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Episode {
    rng: Xoshiro256PlusPlus,
    /// Steps taken in the current episode.
    steps: usize,
    /// The episode ended (terminated or truncated); a step before the next reset is an error.
    done: bool,
    /// Gymnasium's `TimeLimit`.
    max_steps: usize,
}

impl Episode {
    fn new(max_steps: usize) -> Self {
        Self {
            rng: Xoshiro256PlusPlus::seed_from_u64(0),
            steps: 0,
            done: true,
            max_steps,
        }
    }

    /// Starts an episode: reseeds the stream if `seed` is given.
    fn reset(&mut self, seed: Option<u64>) {
        if let Some(seed) = seed {
            self.rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        }
        self.steps = 0;
        self.done = false;
    }

    /// A draw uniform on `[low, high)`, as NumPy's `uniform(low, high)` computes it.
    fn uniform(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.rng.random::<f64>()
    }

    /// Checks that a step may be taken with `action` of `n_actions`.
    fn check(&self, action: usize, n_actions: usize) -> Result<(), EnvError> {
        if action >= n_actions {
            return Err(EnvError::InvalidAction { action, n_actions });
        }
        if self.done {
            return Err(EnvError::EpisodeOver);
        }
        Ok(())
    }

    /// Counts a step that `terminated` or not: (terminated, truncated).
    fn end_step(&mut self, terminated: bool) -> (bool, bool) {
        self.steps += 1;
        let truncated = !terminated && self.steps >= self.max_steps;
        self.done = terminated || truncated;
        (terminated, truncated)
    }
}

/// Checks a `max_episode_steps` key.
fn check_max_steps(max_episode_steps: usize) -> Result<(), EnvError> {
    match max_episode_steps {
        0 => Err(EnvError::InvalidConfig {
            key: "max_episode_steps".into(),
            message: "must be at least 1, got 0".into(),
        }),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Env, EnvSpec};

    /// Mean and range of the first observation over `n` resets of one stream.
    pub(super) fn reset_stats<S: EnvSpec>(spec: &S, n: usize) -> (Vec<f64>, Vec<(f64, f64)>) {
        let mut env = spec.build().unwrap();
        let dim = env.observation_dim();
        let mut sums = vec![0.0; dim];
        let mut ranges = vec![(f64::INFINITY, f64::NEG_INFINITY); dim];
        for episode in 0..n {
            let seed = (episode == 0).then_some(7);
            let obs = env.reset(seed).unwrap();
            for (k, &x) in obs.iter().enumerate() {
                sums[k] += x as f64;
                ranges[k] = (ranges[k].0.min(x as f64), ranges[k].1.max(x as f64));
            }
        }
        (sums.iter().map(|s| s / n as f64).collect(), ranges)
    }

    #[test]
    fn a_reseeded_stream_repeats_and_an_unseeded_reset_goes_on() {
        let mut a = Episode::new(10);
        let mut b = Episode::new(10);
        a.reset(Some(3));
        b.reset(Some(3));
        let first = a.uniform(-1.0, 1.0);
        assert_eq!(first, b.uniform(-1.0, 1.0));
        a.reset(None);
        assert_ne!(first, a.uniform(-1.0, 1.0));
    }
}
