//! [`BetaCalibration`]: the untreated-PD reference that normalises P_beta, measured on
//! untreated episodes of a stream of their own and cached by its key.

use serde::{Deserialize, Serialize};

use super::config::{DbsConfig, invalid};
use super::reading::{BetaNormalisation, StepBetaReadout};
use super::warmup::{episode_seed, warmed_up_network};
use crate::EnvError;
use crate::bgm::{Condition, stable_hash};

/// The computation of the P_beta normalisation constant of [`DbsConfig::beta_normalisation`]:
/// the mean raw step P_beta of the untreated Parkinsonian (or the healthy) model over
/// `n_seeds` episodes of `n_steps` steps without stimulation, measured exactly as [`DbsEnv`](super::DbsEnv)
/// measures a step (1 for no normalisation). It depends on the config's simulation and
/// read-out parameters only (not on C, the observation or the episode length, nor on the
/// config's condition), so training and evaluation envs of one model share it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BetaCalibration {
    /// Untreated episodes, simulated as one batch (their seeds come from a stream of their
    /// own, `dbs/calibration`, which no training or evaluation seed reaches by chance).
    pub n_seeds: usize,
    /// Measured steps per episode, after the warm-up.
    pub n_steps: usize,
}

impl Default for BetaCalibration {
    /// 16 episodes of 5 s (after the warm-up), simulated as one batch; the default config then
    /// gives 1.775e-3 (spikes/ms)^2.
    fn default() -> Self {
        Self {
            n_seeds: 16,
            n_steps: 50,
        }
    }
}

/// Bumped whenever the simulator or the read-out changes what a calibration returns, so that
/// cached constants are recomputed.
pub(super) const CALIBRATION_VERSION: u32 = 1;

impl BetaCalibration {
    /// Every parameter the constant depends on, as a stable, human-readable string: a cache
    /// key (see also [`BetaCalibration::key_hash`]).
    pub fn key(&self, config: &DbsConfig) -> String {
        format!(
            "dbs-beta-reference-v{CALIBRATION_VERSION};n_neurons={};step_ms={};warmup_ms={};\
             beta_window_ms={};beta_evaluations_per_step={};exp={};n_seeds={};n_steps={};\
             beta_source={};beta_normalisation={}",
            config.n_neurons,
            config.step_ms,
            config.warmup_ms,
            config.beta_window_ms,
            config.beta_evaluations_per_step,
            config.exp.name(),
            self.n_seeds,
            self.n_steps,
            config.beta_source.name(),
            config.beta_normalisation.name(),
        )
    }

    /// A stable 64-bit hash (FNV-1a) of [`BetaCalibration::key`], e.g. for a file name.
    pub fn key_hash(&self, config: &DbsConfig) -> u64 {
        stable_hash(&self.key(config))
    }

    /// Runs the reference model's episodes and returns their mean raw P_beta, in the
    /// source's units: the `beta_reference` of [`DbsVecEnv::new`](super::DbsVecEnv::new).
    pub fn run(&self, config: &DbsConfig) -> Result<f64, EnvError> {
        let timing = config.timing()?;
        let condition = match config.beta_normalisation {
            BetaNormalisation::Untreated => Condition::Parkinsonian,
            BetaNormalisation::Healthy => Condition::Healthy,
            BetaNormalisation::None => return Ok(1.0),
        };
        if self.n_seeds == 0 {
            return Err(invalid("n_seeds", "must be at least 1, got 0".into()));
        }
        if self.n_steps == 0 {
            return Err(invalid("n_steps", "must be at least 1, got 0".into()));
        }
        let stream_seed = stable_hash("dbs/calibration");
        let seeds: Vec<u64> = (0..self.n_seeds as u64)
            .map(|index| episode_seed(stream_seed, index))
            .collect();
        let total_samples = timing.episode_samples(self.n_steps);
        let mut measured = warmed_up_network(config, condition, &seeds, timing, total_samples)?;
        let mut readout = StepBetaReadout::new(config, timing)?;
        let no_stimulation = vec![0.0; seeds.len()];
        let all = vec![true; seeds.len()];
        let mut total = 0.0;
        for _ in 0..self.n_steps {
            for _ in 0..timing.step_samples {
                measured.step_some(&no_stimulation, &all)?;
            }
            for lane in 0..seeds.len() {
                let end_sample = measured.network.sample(lane);
                total += readout.step_beta(&measured, lane, end_sample);
            }
        }
        Ok(total / (self.n_steps * self.n_seeds) as f64)
    }
}
