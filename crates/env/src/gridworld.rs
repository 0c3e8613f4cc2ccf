//! A gridworld: the smallest environment with more than two actions and a goal, and the
//! worked example of `docs/extending.md` (this file, its line in `lib.rs`, one line in the
//! `real` command's list of environments).
//!
//! The agent starts in the top-left cell of a `size x size` grid and moves up, right, down
//! or left (a move into the wall stays put). Reaching the bottom-right cell ends the episode
//! with reward 1 (terminated); every other step costs `step_cost`; after `horizon` steps the
//! episode is cut (truncated). The observation is the one-hot code of the cell.
//! Deterministic, so the best return is `1 - (2 (size - 1) - 1) step_cost`.

use serde::{Deserialize, Serialize};

use crate::{Env, EnvError, EnvSpec, Step};

/// The `[env]` table of `kind = "gridworld"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GridworldConfig {
    /// Cells per side (at least 2).
    pub size: usize,
    /// Steps before the episode is cut.
    pub horizon: usize,
    /// The reward of a step that does not reach the goal (a cost: >= 0 lowers it).
    pub step_cost: f64,
}

impl Default for GridworldConfig {
    fn default() -> Self {
        Self {
            size: 5,
            horizon: 50,
            step_cost: 0.01,
        }
    }
}

impl EnvSpec for GridworldConfig {
    type Env = Gridworld;

    fn validate(&self) -> Result<(), EnvError> {
        let invalid = |key: &str, message: String| EnvError::InvalidConfig {
            key: key.into(),
            message,
        };
        if self.size < 2 {
            return Err(invalid(
                "size",
                format!("must be at least 2, got {}", self.size),
            ));
        }
        if self.horizon == 0 {
            return Err(invalid("horizon", "must be at least 1, got 0".into()));
        }
        if !self.step_cost.is_finite() || self.step_cost < 0.0 {
            return Err(invalid(
                "step_cost",
                format!("must be finite and >= 0, got {}", self.step_cost),
            ));
        }
        Ok(())
    }

    fn build(&self) -> Result<Gridworld, EnvError> {
        EnvSpec::validate(self)?;
        Ok(Gridworld {
            config: self.clone(),
            cell: 0,
            steps: 0,
            done: false,
            obs: vec![0.0; self.size * self.size],
        })
    }

    fn label(&self) -> String {
        format!("gridworld-{}", self.size)
    }
}

/// The gridworld; its whole state is serialisable for checkpoints.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Gridworld {
    config: GridworldConfig,
    /// `row * size + column`.
    cell: usize,
    steps: usize,
    done: bool,
    obs: Vec<f32>,
}

/// Up, right, down, left: (row, column) steps.
const MOVES: [(isize, isize); 4] = [(-1, 0), (0, 1), (1, 0), (0, -1)];

impl Env for Gridworld {
    fn observation_dim(&self) -> usize {
        self.obs.len()
    }

    fn n_actions(&self) -> usize {
        MOVES.len()
    }

    fn reset(&mut self, _seed: Option<u64>) -> Result<&[f32], EnvError> {
        self.cell = 0;
        self.steps = 0;
        self.done = false;
        self.obs.fill(0.0);
        self.obs[0] = 1.0;
        Ok(&self.obs)
    }

    fn step(&mut self, action: usize) -> Result<Step<'_>, EnvError> {
        let Some(&(dr, dc)) = MOVES.get(action) else {
            return Err(EnvError::InvalidAction {
                action,
                n_actions: MOVES.len(),
            });
        };
        if self.done {
            return Err(EnvError::EpisodeOver);
        }
        let size = self.config.size as isize;
        let (row, col) = (
            (self.cell / self.config.size) as isize,
            (self.cell % self.config.size) as isize,
        );
        let (row, col) = ((row + dr).clamp(0, size - 1), (col + dc).clamp(0, size - 1));
        self.obs[self.cell] = 0.0;
        self.cell = (row * size + col) as usize;
        self.obs[self.cell] = 1.0;
        self.steps += 1;
        let terminated = self.cell == self.obs.len() - 1;
        let truncated = !terminated && self.steps >= self.config.horizon;
        self.done = terminated || truncated;
        Ok(Step {
            observation: &self.obs,
            reward: if terminated {
                1.0
            } else {
                -self.config.step_cost
            },
            terminated,
            truncated,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shortest_path_earns_the_best_return_and_walls_hold() {
        let config = GridworldConfig::default();
        let mut env = config.build().unwrap();
        assert_eq!(env.reset(None).unwrap()[0], 1.0);
        // Into the top wall: stays in cell 0.
        let step = env.step(0).unwrap();
        assert_eq!((step.observation[0], step.reward), (1.0, -0.01));
        env.reset(None).unwrap();
        let mut total = 0.0;
        for action in [1, 1, 1, 1, 2, 2, 2, 2] {
            let step = env.step(action).unwrap();
            total += step.reward;
            assert_eq!(step.terminated, action == 2 && env.cell == 24);
        }
        assert!((total - (1.0 - 7.0 * 0.01)).abs() < 1e-12);
        assert!(matches!(env.step(1), Err(EnvError::EpisodeOver)));
        assert!(matches!(env.step(4), Err(EnvError::InvalidAction { .. })));
    }

    #[test]
    fn the_horizon_truncates() {
        let mut env = GridworldConfig {
            horizon: 3,
            ..GridworldConfig::default()
        }
        .build()
        .unwrap();
        env.reset(None).unwrap();
        let steps: Vec<bool> = (0..3).map(|_| env.step(0).unwrap().truncated).collect();
        assert_eq!(steps, [false, false, true]);
    }

    #[test]
    fn a_bad_config_names_its_key() {
        let err = GridworldConfig {
            size: 1,
            ..GridworldConfig::default()
        }
        .build()
        .unwrap_err();
        assert!(err.to_string().contains("size"), "{err}");
    }
}
