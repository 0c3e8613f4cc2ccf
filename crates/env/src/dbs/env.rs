//! [`DbsEnv`]: one DBS episode at a time, as [`crate::Env`]; a one-lane [`DbsVecEnv`].

use serde::{Deserialize, Serialize};

use super::config::{DbsConfig, N_FREQUENCIES};
use super::vec_env::{DbsStepInfo, DbsVecEnv};
use crate::{Env, EnvError, LaneStep, Step, VecEnv};

/// The closed-loop DBS environment of one network: a [`DbsVecEnv`] of one lane, as an
/// [`Env`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DbsEnv {
    batch: DbsVecEnv,
}

impl DbsEnv {
    /// See [`DbsVecEnv::new`].
    pub fn new(config: &DbsConfig, beta_reference: f64) -> Result<Self, EnvError> {
        Ok(Self {
            batch: DbsVecEnv::new(config, beta_reference, 1)?,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DbsConfig {
        self.batch.config()
    }

    /// See [`DbsVecEnv::beta_reference`].
    pub fn beta_reference(&self) -> f64 {
        self.batch.beta_reference()
    }

    /// See [`DbsVecEnv::episode_seed`].
    pub fn episode_seed(&self) -> u64 {
        self.batch.episode_seed(0)
    }

    /// See [`DbsVecEnv::info`].
    pub fn info(&self) -> &DbsStepInfo {
        self.batch.info(0)
    }

    /// See [`DbsVecEnv::step_hz`].
    pub fn step_hz(&mut self, frequency_hz: f64) -> Result<Step<'_>, EnvError> {
        let mut steps = [LaneStep::default()];
        self.batch.step_hz(&[Some(frequency_hz)], &mut steps)?;
        Ok(self.lane_step(steps[0]))
    }

    pub(super) fn lane_step(&self, step: LaneStep) -> Step<'_> {
        Step {
            observation: self.batch.observation(0),
            reward: step.reward,
            terminated: step.terminated,
            truncated: step.truncated,
        }
    }
}

impl Env for DbsEnv {
    fn observation_dim(&self) -> usize {
        self.batch.observation_dim()
    }

    fn n_actions(&self) -> usize {
        N_FREQUENCIES
    }

    /// See [`DbsVecEnv`]'s reset.
    fn reset(&mut self, seed: Option<u64>) -> Result<&[f32], EnvError> {
        self.batch.reset(&[(0, seed)])?;
        Ok(self.batch.observation(0))
    }

    fn step(&mut self, action: usize) -> Result<Step<'_>, EnvError> {
        let mut steps = [LaneStep::default()];
        self.batch.step(&[Some(action)], &mut steps)?;
        Ok(self.lane_step(steps[0]))
    }
}
