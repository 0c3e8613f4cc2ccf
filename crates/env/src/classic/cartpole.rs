//! CartPole-v1 (`gymnasium/envs/classic_control/cartpole.py`): push a cart left or right to
//! keep the pole on it upright. Constants, the explicit Euler update and the order of every
//! operation are Gymnasium's; reward +1 on every step, the last (terminated) one included.

use serde::{Deserialize, Serialize};

use super::{Episode, PhysicalState};
use crate::{Env, EnvError, EnvSpec, Step};

classic_config! {
    /// The `[env]` table of `kind = "cartpole"`.
    CartPoleConfig => CartPole, "cartpole", 500
}

const GRAVITY: f64 = 9.8;
const MASS_CART: f64 = 1.0;
const MASS_POLE: f64 = 0.1;
const TOTAL_MASS: f64 = MASS_POLE + MASS_CART;
/// Half the pole's length.
const LENGTH: f64 = 0.5;
const POLE_MASS_LENGTH: f64 = MASS_POLE * LENGTH;
const FORCE_MAG: f64 = 10.0;
/// Seconds between updates.
const TAU: f64 = 0.02;
const X_THRESHOLD: f64 = 2.4;

/// 12 degrees, computed as Gymnasium does (`12 * 2 * pi / 360`).
fn theta_threshold() -> f64 {
    12.0 * 2.0 * std::f64::consts::PI / 360.0
}

/// CartPole-v1; its whole state is serialisable for checkpoints.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CartPole {
    /// x, x_dot, theta, theta_dot.
    state: [f64; 4],
    obs: [f32; 4],
    episode: Episode,
}

impl CartPole {
    fn new(episode: Episode) -> Self {
        Self {
            state: [0.0; 4],
            obs: [0.0; 4],
            episode,
        }
    }
}

impl Env for CartPole {
    fn observation_dim(&self) -> usize {
        4
    }

    fn n_actions(&self) -> usize {
        2
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<&[f32], EnvError> {
        self.episode.reset(seed);
        for x in &mut self.state {
            *x = self.episode.uniform(-0.05, 0.05);
        }
        self.obs = self.state.map(|x| x as f32);
        Ok(&self.obs)
    }

    fn step(&mut self, action: usize) -> Result<Step<'_>, EnvError> {
        self.episode.check(action, 2)?;
        let [x, x_dot, theta, theta_dot] = self.state;
        let force = if action == 1 { FORCE_MAG } else { -FORCE_MAG };
        let (sin_theta, cos_theta) = (theta.sin(), theta.cos());
        let temp = (force + POLE_MASS_LENGTH * (theta_dot * theta_dot) * sin_theta) / TOTAL_MASS;
        let theta_acc = (GRAVITY * sin_theta - cos_theta * temp)
            / (LENGTH * (4.0 / 3.0 - MASS_POLE * (cos_theta * cos_theta) / TOTAL_MASS));
        let x_acc = temp - POLE_MASS_LENGTH * theta_acc * cos_theta / TOTAL_MASS;
        self.state = [
            x + TAU * x_dot,
            x_dot + TAU * x_acc,
            theta + TAU * theta_dot,
            theta_dot + TAU * theta_acc,
        ];
        let [x, _, theta, _] = self.state;
        let limit = theta_threshold();
        // Gymnasium's four comparisons (a NaN state does not end the episode, as there).
        #[allow(clippy::manual_range_contains)]
        let fell = x < -X_THRESHOLD || x > X_THRESHOLD || theta < -limit || theta > limit;
        let (terminated, truncated) = self.episode.end_step(fell);
        self.obs = self.state.map(|x| x as f32);
        Ok(Step {
            observation: &self.obs,
            reward: 1.0,
            terminated,
            truncated,
        })
    }
}

impl PhysicalState for CartPole {
    fn state(&self) -> &[f64] {
        &self.state
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::reset_stats;
    use super::*;

    #[test]
    fn resets_are_uniform_on_gymnasiums_interval() {
        let n = 4000;
        let (means, ranges) = reset_stats(&CartPoleConfig::default(), n);
        // Uniform on [-0.05, 0.05): sd 0.1 / sqrt(12); the mean within 5 standard errors.
        let se = 0.1 / 12f64.sqrt() / (n as f64).sqrt();
        for (mean, (lo, hi)) in means.iter().zip(ranges) {
            assert!(mean.abs() < 5.0 * se, "{mean}");
            assert!(lo >= -0.05 && hi < 0.05 && hi - lo > 0.099, "{lo} {hi}");
        }
    }

    #[test]
    fn pushing_one_way_fells_the_pole_and_every_step_pays_one() {
        let mut env = CartPoleConfig::default().build().unwrap();
        env.reset(Some(1)).unwrap();
        let mut steps = 0;
        loop {
            let step = env.step(1).unwrap();
            assert_eq!(step.reward, 1.0);
            steps += 1;
            if step.done() {
                assert!(step.terminated && !step.truncated);
                break;
            }
        }
        // Always pushing right fells the pole within a few dozen steps.
        assert!((5..60).contains(&steps), "{steps}");
        assert!(matches!(env.step(0), Err(EnvError::EpisodeOver)));
        assert!(matches!(env.step(2), Err(EnvError::InvalidAction { .. })));
    }

    #[test]
    fn the_time_limit_truncates() {
        let mut env = CartPoleConfig {
            max_episode_steps: 3,
        }
        .build()
        .unwrap();
        env.reset(Some(1)).unwrap();
        let ends: Vec<(bool, bool)> = [0, 1, 0]
            .iter()
            .map(|&a| {
                let s = env.step(a).unwrap();
                (s.terminated, s.truncated)
            })
            .collect();
        assert_eq!(ends, [(false, false), (false, false), (false, true)]);
    }

    #[test]
    fn a_bad_config_names_its_key() {
        let err = CartPoleConfig {
            max_episode_steps: 0,
        }
        .build()
        .unwrap_err();
        assert!(err.to_string().contains("max_episode_steps"), "{err}");
    }
}
