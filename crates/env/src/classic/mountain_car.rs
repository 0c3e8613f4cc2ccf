//! MountainCar-v0 (`gymnasium/envs/classic_control/mountain_car.py`): an underpowered car in
//! a valley must rock back and forth to reach the flag on the right hill. Gymnasium's update,
//! clipping and the velocity reset at the left wall, in its order; reward -1 on every step.
//! Its sparse goal makes it the exploration test among the classic tasks.

use serde::{Deserialize, Serialize};

use super::{Episode, PhysicalState};
use crate::{Env, EnvError, EnvSpec, Step};

classic_config! {
    /// The `[env]` table of `kind = "mountaincar"`.
    MountainCarConfig => MountainCar, "mountaincar", 200
}

const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GOAL_POSITION: f64 = 0.5;
const GOAL_VELOCITY: f64 = 0.0;
const FORCE: f64 = 0.001;
const GRAVITY: f64 = 0.0025;

/// MountainCar-v0; its whole state is serialisable for checkpoints.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MountainCar {
    /// position, velocity.
    state: [f64; 2],
    obs: [f32; 2],
    episode: Episode,
}

impl MountainCar {
    fn new(episode: Episode) -> Self {
        Self {
            state: [0.0; 2],
            obs: [0.0; 2],
            episode,
        }
    }
}

impl Env for MountainCar {
    fn observation_dim(&self) -> usize {
        2
    }

    fn n_actions(&self) -> usize {
        3
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<&[f32], EnvError> {
        self.episode.reset(seed);
        self.state = [self.episode.uniform(-0.6, -0.4), 0.0];
        self.obs = self.state.map(|x| x as f32);
        Ok(&self.obs)
    }

    fn step(&mut self, action: usize) -> Result<Step<'_>, EnvError> {
        self.episode.check(action, 3)?;
        let [mut position, mut velocity] = self.state;
        velocity += (action as f64 - 1.0) * FORCE + (3.0 * position).cos() * -GRAVITY;
        velocity = velocity.clamp(-MAX_SPEED, MAX_SPEED);
        position += velocity;
        position = position.clamp(MIN_POSITION, MAX_POSITION);
        if position == MIN_POSITION && velocity < 0.0 {
            velocity = 0.0;
        }
        self.state = [position, velocity];
        let goal = position >= GOAL_POSITION && velocity >= GOAL_VELOCITY;
        let (terminated, truncated) = self.episode.end_step(goal);
        self.obs = self.state.map(|x| x as f32);
        Ok(Step {
            observation: &self.obs,
            reward: -1.0,
            terminated,
            truncated,
        })
    }
}

impl PhysicalState for MountainCar {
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
        let (means, ranges) = reset_stats(&MountainCarConfig::default(), n);
        let se = 0.2 / 12f64.sqrt() / (n as f64).sqrt();
        assert!((means[0] + 0.5).abs() < 5.0 * se, "{}", means[0]);
        assert!(
            ranges[0].0 >= -0.6 && ranges[0].1 <= -0.4,
            "{:?}",
            ranges[0]
        );
        assert_eq!((means[1], ranges[1]), (0.0, (0.0, 0.0)));
    }

    #[test]
    fn rocking_reaches_the_flag_and_doing_nothing_times_out() {
        let mut env = MountainCarConfig::default().build().unwrap();
        env.reset(Some(3)).unwrap();
        // Push along the velocity: the energy-pumping policy.
        let mut steps = 0;
        loop {
            let action = if env.state[1] >= 0.0 { 2 } else { 0 };
            let step = env.step(action).unwrap();
            steps += 1;
            assert_eq!(step.reward, -1.0);
            if step.done() {
                assert!(step.terminated, "truncated after {steps} steps");
                break;
            }
        }
        env.reset(None).unwrap();
        let ends: Vec<bool> = (0..200).map(|_| env.step(1).unwrap().truncated).collect();
        assert!(ends[199] && !ends[..199].iter().any(|&t| t));
    }

    #[test]
    fn the_left_wall_stops_the_car() {
        let mut env = MountainCarConfig::default().build().unwrap();
        env.reset(Some(1)).unwrap();
        env.state = [-1.19, -0.05];
        env.step(0).unwrap();
        assert_eq!(env.state, [MIN_POSITION, 0.0]);
    }
}
