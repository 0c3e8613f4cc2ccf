//! [`DbsConfig`]: every `env.*` key of a DBS run, its defaults and its validation, and the
//! sample counts ([`Timing`]) a validated config implies.

use serde::{Deserialize, Serialize};

use super::reading::{BetaNormalisation, BetaSource};
use crate::EnvError;
use crate::bgm::{
    BetaPowerEstimator, Condition, DT_MS, ExpKind, RESPONSE_WINDOW_MS, SAMPLES_PER_MS, TRANSIENT_MS,
};

/// Number of actions: action `a` stimulates at `15 (a + 1)` Hz, 15 to 180 Hz (paper: i in
/// 1..=12, F = 15 i).
pub const N_FREQUENCIES: usize = 12;
/// The frequency step between actions, Hz.
pub const FREQUENCY_STEP_HZ: f64 = 15.0;

/// The stimulation frequency of action `a` (0-based), Hz: `15 (a + 1)`.
pub fn action_frequency_hz(action: usize) -> f64 {
    FREQUENCY_STEP_HZ * (action + 1) as f64
}

pub(super) fn invalid(key: &str, message: String) -> EnvError {
    EnvError::InvalidConfig {
        key: key.into(),
        message,
    }
}

/// Configuration of [`DbsEnv`](super::DbsEnv). Every field has a default: the paper's (section 3.2) where it
/// states one, else this project's choice, said so below.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DbsConfig {
    /// Healthy or Parkinsonian (`"pd"`, the default). Healthy is for reference runs.
    pub condition: Condition,
    /// Neurons per nucleus (paper: 10).
    pub n_neurons: usize,
    /// Simulated time of one control step, ms (100; the paper does not state it). A multiple
    /// of 0.01 ms.
    pub step_ms: f64,
    /// Control steps per episode (100, i.e. 10 s; not stated in the paper); the last is a
    /// truncation.
    pub steps_per_episode: usize,
    /// Time simulated without stimulation at every reset and not shown to the agent, ms
    /// (1000; not stated in the paper). At least 200 (the transient) + `beta_window_ms` + `step_ms`, so that
    /// the first observation is measured on full windows after the transient.
    pub warmup_ms: f64,
    /// C, the cost per 15 Hz of stimulation: an action at `15 i` Hz costs `C i`, for i in
    /// 1..=12, as the paper writes `C a_t` with `a_t` in [1, 12] (paper tunes C in
    /// [0.09, 0.17]). The index, not the frequency in Hz over 180, is what makes that range
    /// a real trade-off. On the reward landscape of the 10 test networks (`real
    /// dbs-landscape`, this default reading of P_beta): untreated PD reads 1.05, constant
    /// 15 Hz 0.92 (EI 0.37) and 120 Hz 0.078 (EI 0.0002), so 120 Hz is the reward-optimal
    /// constant frequency up to C = 0.12 (at C = 0.09 it earns -0.80 a step against -1.01
    /// for 15 Hz) and the useless 15 Hz from C = 0.13 on: the paper's range straddles the
    /// switch. A cost of C i / 12 would make 120 Hz best for every C in the range.
    pub stimulation_cost: f64,
    /// Past per-step normalised P_beta values in the observation (8; the paper's state is "the
    /// discretized sequence of past P_beta signals", of unstated length).
    pub history_len: usize,
    /// Quantise each observed value to this many evenly spaced levels on
    /// [0, `observation_max`] (values above are clipped), or not at all (the default).
    pub observation_levels: Option<usize>,
    /// The top quantisation level, in units of untreated PD (used only with
    /// `observation_levels`; 45 Hz DBS reads 1.5-1.8).
    pub observation_max: f64,
    /// Trailing window of the P_beta estimate, whole ms (500; `docs/bgm-model.md`).
    pub beta_window_ms: f64,
    /// Trailing-window estimates averaged into one step's P_beta, at evenly spaced ends
    /// inside the step; must divide the step's samples (default 5: every 20 ms).
    pub beta_evaluations_per_step: usize,
    /// The sliding window of the Error Index that [`DbsEnv::info`](super::DbsEnv::info) reports, ms, ending at
    /// the step's end (1000: about 14 SMC pulses per estimate).
    pub ei_window_ms: f64,
    /// What P_beta is the beta power of: `"spikes"` (the default: GPi spike trains) or
    /// `"potential"` (GPi membrane potentials); see [`BetaSource`].
    pub beta_source: BetaSource,
    /// What the observed and rewarded P_beta is divided by: `"untreated"` (the default: the
    /// untreated PD model's mean), `"healthy"` (the healthy model's) or `"none"`; see
    /// [`BetaNormalisation`]. [`BetaCalibration`](super::BetaCalibration) computes the constant.
    pub beta_normalisation: BetaNormalisation,
    /// The simulator's exponential.
    pub exp: ExpKind,
}

impl Default for DbsConfig {
    fn default() -> Self {
        Self {
            condition: Condition::Parkinsonian,
            n_neurons: 10,
            step_ms: 100.0,
            steps_per_episode: 100,
            warmup_ms: 1000.0,
            stimulation_cost: 0.09,
            history_len: 8,
            observation_levels: None,
            observation_max: 2.0,
            beta_window_ms: crate::bgm::DEFAULT_BETA_WINDOW_MS,
            beta_evaluations_per_step: 5,
            ei_window_ms: 1000.0,
            beta_source: BetaSource::Spikes,
            beta_normalisation: BetaNormalisation::Untreated,
            exp: ExpKind::Fast,
        }
    }
}

/// A duration in ms as a whole number of samples, or an error naming `key`.
pub(super) fn samples_of(key: &str, duration_ms: f64) -> Result<u64, EnvError> {
    let samples = (duration_ms / DT_MS).round();
    if !(duration_ms.is_finite() && (1.0..=1e12).contains(&samples))
        || (samples * DT_MS - duration_ms).abs() > 1e-9 * duration_ms.max(1.0)
    {
        return Err(invalid(
            key,
            format!("{duration_ms} ms is not a positive multiple of {DT_MS} ms"),
        ));
    }
    Ok(samples as u64)
}

impl DbsConfig {
    /// Checks ranges; the error names the offending key.
    pub fn validate(&self) -> Result<(), EnvError> {
        self.timing().map(|_| ())
    }

    /// The reward's cost and the observation's shape.
    fn check_reward_and_observation(&self) -> Result<(), EnvError> {
        if !(self.stimulation_cost.is_finite() && self.stimulation_cost >= 0.0) {
            return Err(invalid(
                "stimulation_cost",
                format!("must be finite and >= 0, got {}", self.stimulation_cost),
            ));
        }
        if self.history_len == 0 {
            return Err(invalid("history_len", "must be at least 1, got 0".into()));
        }
        if let Some(levels) = self.observation_levels
            && levels < 2
        {
            return Err(invalid(
                "observation_levels",
                format!("must be at least 2, got {levels}"),
            ));
        }
        if !(self.observation_max.is_finite() && self.observation_max > 0.0) {
            return Err(invalid(
                "observation_max",
                format!("must be finite and > 0, got {}", self.observation_max),
            ));
        }
        Ok(())
    }

    /// Validates and derives the sample counts the environment runs on.
    pub(super) fn timing(&self) -> Result<Timing, EnvError> {
        if self.n_neurons == 0 {
            return Err(invalid("n_neurons", "must be at least 1, got 0".into()));
        }
        let step_samples = samples_of("step_ms", self.step_ms)?;
        if self.steps_per_episode == 0 {
            return Err(invalid(
                "steps_per_episode",
                "must be at least 1, got 0".into(),
            ));
        }
        // Checks beta_window_ms and names it.
        BetaPowerEstimator::new(self.beta_window_ms)?;
        let warmup_samples = samples_of("warmup_ms", self.warmup_ms)?;
        let min_warmup_ms = TRANSIENT_MS + self.beta_window_ms + self.step_ms;
        if self.warmup_ms < min_warmup_ms {
            return Err(invalid(
                "warmup_ms",
                format!(
                    "{} ms is shorter than the {TRANSIENT_MS} ms transient + beta_window_ms + \
                     step_ms = {min_warmup_ms} ms",
                    self.warmup_ms
                ),
            ));
        }
        self.check_reward_and_observation()?;
        let evaluations = self.beta_evaluations_per_step as u64;
        if evaluations == 0 || step_samples % evaluations != 0 {
            return Err(invalid(
                "beta_evaluations_per_step",
                format!(
                    "{evaluations} does not divide the step's {step_samples} samples (and must \
                     be at least 1)"
                ),
            ));
        }
        // The potential source reads whole-ms bins, so its windows must end on whole ms.
        if self.beta_source == BetaSource::Potential
            && !(warmup_samples.is_multiple_of(SAMPLES_PER_MS)
                && (step_samples / evaluations).is_multiple_of(SAMPLES_PER_MS))
        {
            return Err(invalid(
                "beta_source",
                format!(
                    "\"potential\" needs a warm-up ({} ms) and evaluation spacing (step_ms / \
                     beta_evaluations_per_step = {} ms) of whole ms",
                    self.warmup_ms,
                    self.step_ms / evaluations as f64
                ),
            ));
        }
        if !(self.ei_window_ms.is_finite() && self.ei_window_ms > RESPONSE_WINDOW_MS) {
            return Err(invalid(
                "ei_window_ms",
                format!(
                    "must be finite and longer than the {RESPONSE_WINDOW_MS} ms response \
                     window, got {}",
                    self.ei_window_ms
                ),
            ));
        }
        Ok(Timing {
            step_samples,
            warmup_samples,
        })
    }
}

/// The sample counts of a validated config.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(super) struct Timing {
    pub(super) step_samples: u64,
    pub(super) warmup_samples: u64,
}

impl Timing {
    /// The last sample of the episode's simulation.
    pub(super) fn episode_samples(&self, steps_per_episode: usize) -> u64 {
        self.warmup_samples + self.step_samples * steps_per_episode as u64
    }
}
