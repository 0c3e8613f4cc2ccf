//! Acrobot-v1 (`gymnasium/envs/classic_control/acrobot.py`): swing the tip of a two-link
//! pendulum, torque on the middle joint only, above a line one link over the base. One RK4
//! step of dt = 0.2 s of the "book" dynamics, then the angles wrapped to [-pi, pi] and the
//! velocities bounded; every operation in Gymnasium's order. Reward -1 per step, 0 on the
//! terminating one.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use super::{Episode, PhysicalState};
use crate::{Env, EnvError, EnvSpec, Step};

classic_config! {
    /// The `[env]` table of `kind = "acrobot"`.
    AcrobotConfig => Acrobot, "acrobot", 500
}

const DT: f64 = 0.2;
const LINK_LENGTH_1: f64 = 1.0;
const LINK_MASS_1: f64 = 1.0;
const LINK_MASS_2: f64 = 1.0;
const LINK_COM_POS_1: f64 = 0.5;
const LINK_COM_POS_2: f64 = 0.5;
const LINK_MOI: f64 = 1.0;
const GRAVITY: f64 = 9.8;
const TORQUES: [f64; 3] = [-1.0, 0.0, 1.0];

/// Acrobot-v1; its whole state is serialisable for checkpoints.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Acrobot {
    /// theta1, theta2, dtheta1, dtheta2.
    state: [f64; 4],
    obs: [f32; 6],
    episode: Episode,
}

/// The time derivative of (theta1, theta2, dtheta1, dtheta2) under `torque` (Gymnasium's
/// `_dsdt` with `book_or_nips = "book"`).
fn derivative(s: [f64; 4], torque: f64) -> [f64; 4] {
    let (m1, m2, l1) = (LINK_MASS_1, LINK_MASS_2, LINK_LENGTH_1);
    let (lc1, lc2, i1, i2, g) = (LINK_COM_POS_1, LINK_COM_POS_2, LINK_MOI, LINK_MOI, GRAVITY);
    let [theta1, theta2, dtheta1, dtheta2] = s;
    let d1 =
        m1 * (lc1 * lc1) + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * theta2.cos()) + i1 + i2;
    let d2 = m2 * (lc2 * lc2 + l1 * lc2 * theta2.cos()) + i2;
    let phi2 = m2 * lc2 * g * (theta1 + theta2 - PI / 2.0).cos();
    let phi1 = -m2 * l1 * lc2 * (dtheta2 * dtheta2) * theta2.sin()
        - 2.0 * m2 * l1 * lc2 * dtheta2 * dtheta1 * theta2.sin()
        + (m1 * lc1 + m2 * l1) * g * (theta1 - PI / 2.0).cos()
        + phi2;
    let ddtheta2 =
        (torque + d2 / d1 * phi1 - m2 * l1 * lc2 * (dtheta1 * dtheta1) * theta2.sin() - phi2)
            / (m2 * (lc2 * lc2) + i2 - (d2 * d2) / d1);
    let ddtheta1 = -(d2 * ddtheta2 + phi1) / d1;
    [dtheta1, dtheta2, ddtheta1, ddtheta2]
}

/// `y + h k`, element by element.
fn along(y: [f64; 4], h: f64, k: [f64; 4]) -> [f64; 4] {
    std::array::from_fn(|j| y[j] + h * k[j])
}

/// One classic Runge-Kutta step of `DT` (Gymnasium's `rk4` over `[0, dt]`).
fn rk4(y: [f64; 4], torque: f64) -> [f64; 4] {
    let dt2 = DT / 2.0;
    let k1 = derivative(y, torque);
    let k2 = derivative(along(y, dt2, k1), torque);
    let k3 = derivative(along(y, dt2, k2), torque);
    let k4 = derivative(along(y, DT, k3), torque);
    std::array::from_fn(|j| y[j] + DT / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]))
}

/// Gymnasium's `wrap(x, -pi, pi)`: whole turns added or taken away.
fn wrap(mut x: f64) -> f64 {
    let diff = PI - -PI;
    while x > PI {
        x -= diff;
    }
    while x < -PI {
        x += diff;
    }
    x
}

/// Gymnasium's `bound`: `min(max(x, -limit), limit)`.
fn bound(x: f64, limit: f64) -> f64 {
    x.max(-limit).min(limit)
}

impl Acrobot {
    fn new(episode: Episode) -> Self {
        Self {
            state: [0.0; 4],
            obs: [0.0; 6],
            episode,
        }
    }

    fn observe(&mut self) {
        let [t1, t2, v1, v2] = self.state;
        self.obs = [t1.cos(), t1.sin(), t2.cos(), t2.sin(), v1, v2].map(|x| x as f32);
    }
}

impl Env for Acrobot {
    fn observation_dim(&self) -> usize {
        6
    }

    fn n_actions(&self) -> usize {
        TORQUES.len()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<&[f32], EnvError> {
        self.episode.reset(seed);
        // Gymnasium stores the draws as float32.
        for x in &mut self.state {
            *x = self.episode.uniform(-0.1, 0.1) as f32 as f64;
        }
        self.observe();
        Ok(&self.obs)
    }

    fn step(&mut self, action: usize) -> Result<Step<'_>, EnvError> {
        self.episode.check(action, TORQUES.len())?;
        let next = rk4(self.state, TORQUES[action]);
        self.state = [
            wrap(next[0]),
            wrap(next[1]),
            bound(next[2], 4.0 * PI),
            bound(next[3], 9.0 * PI),
        ];
        let [t1, t2, _, _] = self.state;
        let up = -t1.cos() - (t2 + t1).cos() > 1.0;
        let (terminated, truncated) = self.episode.end_step(up);
        self.observe();
        Ok(Step {
            observation: &self.obs,
            reward: if terminated { 0.0 } else { -1.0 },
            terminated,
            truncated,
        })
    }
}

impl PhysicalState for Acrobot {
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
        let (means, ranges) = reset_stats(&AcrobotConfig::default(), n);
        // The observation is (cos, sin, cos, sin) of the angles, then the velocities.
        let se = 0.2 / 12f64.sqrt() / (n as f64).sqrt();
        for k in [1, 3, 4, 5] {
            assert!(means[k].abs() < 5.0 * se, "{k}: {}", means[k]);
            assert!(
                ranges[k].0 >= -0.1 && ranges[k].1 <= 0.1,
                "{k}: {:?}",
                ranges[k]
            );
        }
        for k in [0, 2] {
            assert!(
                ranges[k].0 >= (0.1f64).cos() as f32 as f64,
                "{k}: {:?}",
                ranges[k]
            );
        }
    }

    #[test]
    fn angles_wrap_and_velocities_are_bounded() {
        assert_eq!(wrap(PI + 0.5), PI + 0.5 - 2.0 * PI);
        assert_eq!(wrap(-PI - 0.5), -PI - 0.5 + 2.0 * PI);
        assert_eq!(wrap(1.0), 1.0);
        assert_eq!(bound(100.0, 4.0 * PI), 4.0 * PI);
        assert_eq!(bound(-100.0, 9.0 * PI), -9.0 * PI);
    }

    #[test]
    fn a_pumping_policy_swings_up_and_the_last_step_pays_zero() {
        // Torque along the first link's velocity pumps energy in.
        let mut env = AcrobotConfig::default().build().unwrap();
        env.reset(Some(2)).unwrap();
        let mut steps = 0;
        let last = loop {
            let action = if env.state[3] >= 0.0 { 2 } else { 0 };
            let step = env.step(action).unwrap();
            steps += 1;
            if step.done() {
                break (step.reward, step.terminated);
            }
            assert_eq!(step.reward, -1.0);
        };
        assert_eq!(last, (0.0, true), "after {steps} steps");
        assert!(steps < 500);
    }
}
