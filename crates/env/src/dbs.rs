//! Closed-loop deep brain stimulation (paper section 3.2) on the basal-ganglia model of
//! [`crate::bgm`]: the controller picks the frequency of the DBS pulse train on the STN once
//! per control step and sees only the beta-band power of GPi spiking.
//!
//! One episode: a fresh network (initial state and SMC pulses drawn from the episode's seed),
//! a warm-up without stimulation that the agent does not see, then
//! [`DbsConfig::steps_per_episode`] control steps, the last reported as truncation.
//!
//! **P_beta of a step.** The beta power is estimated on a trailing window
//! ([`DbsConfig::beta_window_ms`], 500 ms), longer than a step (100 ms) because a 100 ms
//! window resolves the 13-35 Hz band into two FFT bins. The step's value P̄_t is that trailing
//! estimate evaluated at [`DbsConfig::beta_evaluations_per_step`] evenly spaced ends inside
//! the step (the last at the step's end) and averaged: the paper's "average P_beta over the
//! sampling period". Consecutive windows 20 ms apart share 96 % of their bins, so five points
//! sample this smooth curve well, and averaging them halves the estimate's step-to-step
//! noise compared with the end point alone at a cost of about 1 % of the simulation.
//! Normalised P_beta is P̄_t divided by the untreated-PD reference of [`BetaCalibration`].
//!
//! **Observation** is the last [`DbsConfig::history_len`] normalised P̄ values, oldest
//! first, optionally quantised. **Reward** is `-P̄_t/reference - C i_t` for stimulation at
//! `15 i_t` Hz. EI is never part of either; [`DbsEnv::info`] records it for evaluation.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::bgm::{
    BatchedNetwork, BetaPowerEstimator, Condition, DT_MS, DbsTrain, ExpKind, InitialState,
    LaneSetup, Nucleus, RESPONSE_WINDOW_MS, SmcPulses, TRANSIENT_MS, TimeWindow,
    error_index, stable_hash,
};
use crate::{Env, EnvError, Step};

/// Number of actions: action `a` stimulates at `15 (a + 1)` Hz, 15 to 180 Hz (paper: i in
/// 1..=12, F = 15 i).
pub const N_FREQUENCIES: usize = 12;
/// The frequency step between actions, Hz.
pub const FREQUENCY_STEP_HZ: f64 = 15.0;

/// The stimulation frequency of action `a` (0-based), Hz: `15 (a + 1)`.
pub fn action_frequency_hz(action: usize) -> f64 {
    FREQUENCY_STEP_HZ * (action + 1) as f64
}

fn invalid(key: &str, message: String) -> EnvError {
    EnvError::InvalidConfig {
        key: key.into(),
        message,
    }
}

/// Configuration of [`DbsEnv`]. Every field has a default (SPEC.md, "DBS environment").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DbsConfig {
    /// Healthy or Parkinsonian (`"pd"`, the default). Healthy is for reference runs.
    pub condition: Condition,
    /// Neurons per nucleus (paper: 10).
    pub n_neurons: usize,
    /// Simulated time of one control step, ms (SPEC: 100). A multiple of 0.01 ms.
    pub step_ms: f64,
    /// Control steps per episode (SPEC: 100, i.e. 10 s); the last is a truncation.
    pub steps_per_episode: usize,
    /// Time simulated without stimulation at every reset and not shown to the agent, ms
    /// (SPEC: 1000). At least 200 (the transient) + `beta_window_ms` + `step_ms`, so that
    /// the first observation is measured on full windows after the transient.
    pub warmup_ms: f64,
    /// C, the cost per 15 Hz of stimulation: an action at `15 i` Hz costs `C i`, for i in
    /// 1..=12, as the paper writes `C a_t` with `a_t` in [1, 12] (paper tunes C in
    /// [0.09, 0.17]). 0.09 by default: against untreated PD reading 1, stimulation at
    /// 135 Hz (i = 9, which removes most beta power) costs 0.81 and is worth it; from
    /// C = 0.11 on it no longer is, and the tuning decides.
    pub stimulation_cost: f64,
    /// Past per-step normalised P_beta values in the observation (SPEC: 8).
    pub history_len: usize,
    /// Quantise each observed value to this many evenly spaced levels on
    /// [0, `observation_max`] (values above are clipped), or not at all (the default).
    pub observation_levels: Option<usize>,
    /// The top quantisation level, in units of untreated PD (used only with
    /// `observation_levels`; 45 Hz DBS reads 1.5-1.8).
    pub observation_max: f64,
    /// Trailing window of the P_beta estimate, whole ms (bgm-model.md: 500).
    pub beta_window_ms: f64,
    /// Trailing-window estimates averaged into one step's P_beta, at evenly spaced ends
    /// inside the step; must divide the step's samples (default 5: every 20 ms).
    pub beta_evaluations_per_step: usize,
    /// The sliding window of the Error Index that [`DbsEnv::info`] reports, ms, ending at
    /// the step's end (issue 6: 1000).
    pub ei_window_ms: f64,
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
            exp: ExpKind::Fast,
        }
    }
}

/// A duration in ms as a whole number of samples, or an error naming `key`.
fn samples_of(key: &str, duration_ms: f64) -> Result<u64, EnvError> {
    let samples = (duration_ms / DT_MS).round();
    if !(duration_ms.is_finite() && samples >= 1.0 && samples <= 1e12)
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

    /// Validates and derives the sample counts the environment runs on.
    fn timing(&self) -> Result<Timing, EnvError> {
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
struct Timing {
    step_samples: u64,
    warmup_samples: u64,
}

impl Timing {
    /// The last sample of the episode's simulation.
    fn episode_samples(&self, steps_per_episode: usize) -> u64 {
        self.warmup_samples + self.step_samples * steps_per_episode as u64
    }
}

/// P_beta of one control step, raw: the trailing-window estimate at evenly spaced ends inside
/// the step, averaged (see the module documentation).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct StepBetaReadout {
    estimator: BetaPowerEstimator,
    step_samples: u64,
    evaluations: u64,
}

impl StepBetaReadout {
    fn new(config: &DbsConfig, timing: Timing) -> Result<Self, EnvError> {
        Ok(Self {
            estimator: BetaPowerEstimator::new(config.beta_window_ms)?,
            step_samples: timing.step_samples,
            evaluations: config.beta_evaluations_per_step as u64,
        })
    }

    /// The raw P_beta, (spikes/ms)^2, of the step of `lane` that ends at `end_sample`.
    fn step_beta(&mut self, network: &BatchedNetwork, lane: usize, end_sample: u64) -> f64 {
        let gpi = network.nucleus_spike_samples(lane, Nucleus::Gpi);
        let stride = self.step_samples / self.evaluations;
        let window_ms = self.estimator.window_ms();
        let total: f64 = (0..self.evaluations)
            .map(|k| {
                let window_end_ms = (end_sample - k * stride) as f64 * DT_MS;
                self.estimator
                    .beta_power(gpi, window_end_ms - window_ms)
                    .expect("a validated network has at least one GPi neuron")
            })
            .sum();
        total / self.evaluations as f64
    }
}

/// The seed of episode `episode_index` of the stream `stream_seed`: each episode draws its
/// network from its own ChaCha8 stream, so an episode is reproducible from these two numbers.
fn episode_seed(stream_seed: u64, episode_index: u64) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(stream_seed);
    rng.set_stream(episode_index);
    rng.next_u64()
}

/// The networks of `seeds`, warmed up without stimulation: one lane per seed, SMC pulses
/// drawn for `total_samples`.
fn warmed_up_network(
    config: &DbsConfig,
    condition: Condition,
    seeds: &[u64],
    timing: Timing,
    total_samples: u64,
) -> Result<BatchedNetwork, EnvError> {
    let total_ms = total_samples as f64 * DT_MS;
    let lanes: Vec<LaneSetup> = seeds
        .iter()
        .map(|&seed| LaneSetup {
            condition,
            initial: InitialState::from_seed(seed, config.n_neurons),
            smc: SmcPulses::from_seed(seed, total_ms),
        })
        .collect();
    let mut network = BatchedNetwork::new(&lanes, config.exp)?;
    let no_stimulation = vec![0.0; seeds.len()];
    for _ in 0..timing.warmup_samples {
        network.step(&no_stimulation)?;
    }
    Ok(network)
}

/// The computation of the P_beta normalisation constant: the mean raw step P_beta of the
/// untreated Parkinsonian model over `n_seeds` episodes of `n_steps` steps without
/// stimulation, measured exactly as [`DbsEnv`] measures a step. It depends on the config's
/// simulation and read-out parameters only (not on C, the observation or the episode length),
/// so training and evaluation envs of one model share it.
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
    /// 16 episodes of 5 s: about 6 s of compute on one core.
    fn default() -> Self {
        Self {
            n_seeds: 16,
            n_steps: 50,
        }
    }
}

/// Bumped whenever the simulator or the read-out changes what a calibration returns, so that
/// cached constants are recomputed.
const CALIBRATION_VERSION: u32 = 1;

impl BetaCalibration {
    /// Every parameter the constant depends on, as a stable, human-readable string: a cache
    /// key (see also [`BetaCalibration::key_hash`]).
    pub fn key(&self, config: &DbsConfig) -> String {
        let exp = match config.exp {
            ExpKind::Fast => "fast",
            ExpKind::Libm => "libm",
        };
        format!(
            "dbs-beta-reference-v{CALIBRATION_VERSION};n_neurons={};step_ms={};warmup_ms={};\
             beta_window_ms={};beta_evaluations_per_step={};exp={exp};n_seeds={};n_steps={}",
            config.n_neurons,
            config.step_ms,
            config.warmup_ms,
            config.beta_window_ms,
            config.beta_evaluations_per_step,
            self.n_seeds,
            self.n_steps,
        )
    }

    /// A stable 64-bit hash (FNV-1a) of [`BetaCalibration::key`], e.g. for a file name.
    pub fn key_hash(&self, config: &DbsConfig) -> u64 {
        stable_hash(&self.key(config))
    }

    /// Runs the untreated episodes and returns the mean raw P_beta, (spikes/ms)^2: the
    /// `beta_reference` of [`DbsEnv::new`].
    pub fn run(&self, config: &DbsConfig) -> Result<f64, EnvError> {
        let timing = config.timing()?;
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
        let mut network = warmed_up_network(
            config,
            Condition::Parkinsonian,
            &seeds,
            timing,
            total_samples,
        )?;
        let mut readout = StepBetaReadout::new(config, timing)?;
        let no_stimulation = vec![0.0; seeds.len()];
        let mut total = 0.0;
        for _ in 0..self.n_steps {
            for _ in 0..timing.step_samples {
                network.step(&no_stimulation)?;
            }
            for lane in 0..seeds.len() {
                total += readout.step_beta(&network, lane, network.sample());
            }
        }
        Ok(total / (self.n_steps * self.n_seeds) as f64)
    }
}

/// What the last control step measured, for evaluation logs. After a reset it describes the
/// warm-up's last step-length interval (no stimulation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DbsStepInfo {
    /// Simulated time at the end of the step since the episode's start (warm-up included), ms.
    pub time_ms: f64,
    /// The stimulation frequency in force during the step, Hz (0 for none).
    pub frequency_hz: f64,
    /// The step's P_beta, raw, (spikes/ms)^2.
    pub beta_power: f64,
    /// The step's P_beta divided by the untreated-PD reference: the observed value.
    pub beta_normalised: f64,
    /// The Error Index on the sliding window of `ei_window_ms` that ends with the step
    /// (clipped to start after the 200 ms transient); `None` if no SMC pulse falls in it.
    pub error_index: Option<f64>,
}

/// The closed-loop DBS environment (see the module documentation). Serialisable whole,
/// mid-episode included, for checkpoints.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DbsEnv {
    config: DbsConfig,
    timing: Timing,
    beta_reference: f64,
    /// The seed stream episodes are drawn from, and the index of the next episode in it.
    stream_seed: u64,
    next_episode: u64,
    episode_seed: u64,
    network: BatchedNetwork,
    smc: SmcPulses,
    dbs: DbsTrain,
    readout: StepBetaReadout,
    steps: usize,
    done: bool,
    info: DbsStepInfo,
    observation: Vec<f32>,
}

impl DbsEnv {
    /// Builds the environment. `beta_reference` is the untreated-PD P_beta of
    /// [`BetaCalibration::run`] for this config, (spikes/ms)^2. No episode runs until the
    /// first [`Env::reset`]; stepping before it is [`EnvError::EpisodeOver`].
    pub fn new(config: &DbsConfig, beta_reference: f64) -> Result<Self, EnvError> {
        let timing = config.timing()?;
        if !(beta_reference.is_finite() && beta_reference > 0.0) {
            return Err(invalid(
                "beta_reference",
                format!("must be finite and > 0, got {beta_reference}"),
            ));
        }
        let smc = SmcPulses::new(Vec::new())?;
        let network = BatchedNetwork::new(
            &[LaneSetup {
                condition: config.condition,
                initial: InitialState::from_seed(0, config.n_neurons),
                smc: smc.clone(),
            }],
            config.exp,
        )?;
        Ok(Self {
            config: config.clone(),
            timing,
            beta_reference,
            stream_seed: 0,
            next_episode: 0,
            episode_seed: 0,
            network,
            smc,
            dbs: DbsTrain::new(0.0)?,
            readout: StepBetaReadout::new(config, timing)?,
            steps: 0,
            done: true,
            info: DbsStepInfo {
                time_ms: 0.0,
                frequency_hz: 0.0,
                beta_power: 0.0,
                beta_normalised: 0.0,
                error_index: None,
            },
            observation: vec![0.0; config.history_len],
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DbsConfig {
        &self.config
    }

    /// The untreated-PD P_beta that normalises the observation and reward, (spikes/ms)^2.
    pub fn beta_reference(&self) -> f64 {
        self.beta_reference
    }

    /// The seed the current episode's initial state and SMC pulses were drawn from
    /// ([`InitialState::from_seed`], [`SmcPulses::from_seed`]).
    pub fn episode_seed(&self) -> u64 {
        self.episode_seed
    }

    /// What the last step (or the reset) measured: EI, P_beta raw and normalised, the
    /// frequency in force.
    pub fn info(&self) -> &DbsStepInfo {
        &self.info
    }

    /// The SMC pulse onsets of the current episode, ms.
    pub fn smc_onsets_ms(&self) -> &[f64] {
        self.smc.onsets_ms()
    }

    /// Advances one control step at any frequency in 0..=[`crate::bgm::MAX_DBS_HZ`] Hz, 0
    /// meaning no stimulation: the open-loop and untreated baselines of the evaluation. The
    /// cost is `C f / 15 Hz`, which is `C i` for the actions' frequencies `15 i`.
    pub fn step_hz(&mut self, frequency_hz: f64) -> Result<Step<'_>, EnvError> {
        self.step_hz_observed(frequency_hz, |_| {})
    }

    /// [`DbsEnv::step_hz`], calling `on_sample` with the DBS current of every sample.
    fn step_hz_observed(
        &mut self,
        frequency_hz: f64,
        mut on_sample: impl FnMut(f64),
    ) -> Result<Step<'_>, EnvError> {
        if self.done {
            return Err(EnvError::EpisodeOver);
        }
        self.dbs.set_frequency(frequency_hz)?;
        for _ in 0..self.timing.step_samples {
            let current = self.dbs.current_at(self.network.sample() + 1);
            on_sample(current);
            self.network.step(std::slice::from_ref(&current))?;
        }
        self.steps += 1;
        self.done = self.steps >= self.config.steps_per_episode;
        self.measure_step(frequency_hz);
        self.observation.copy_within(1.., 0);
        let newest = self.observed_value(self.info.beta_normalised);
        *self.observation.last_mut().expect("history_len >= 1") = newest;
        let cost = self.config.stimulation_cost * frequency_hz / FREQUENCY_STEP_HZ;
        Ok(Step {
            observation: &self.observation,
            reward: -self.info.beta_normalised - cost,
            terminated: false,
            truncated: self.done,
        })
    }

    /// Records the step that just ended in `info`, then forgets the spikes that no later
    /// read-out will look at.
    fn measure_step(&mut self, frequency_hz: f64) {
        let end_sample = self.network.sample();
        let end_ms = end_sample as f64 * DT_MS;
        let beta_power = self.readout.step_beta(&self.network, 0, end_sample);
        let ei_window = TimeWindow {
            start_ms: (end_ms - self.config.ei_window_ms).max(TRANSIENT_MS),
            end_ms,
        };
        self.info = DbsStepInfo {
            time_ms: end_ms,
            frequency_hz,
            beta_power,
            beta_normalised: beta_power / self.beta_reference,
            error_index: error_index(
                self.network.nucleus_spike_samples(0, Nucleus::Thalamus),
                self.smc.onsets_ms(),
                ei_window,
            ),
        };
        // The next step's windows all start after `end_ms - lookback_ms`.
        let lookback_ms = self.config.beta_window_ms.max(self.config.ei_window_ms);
        let lookback_samples = (lookback_ms / DT_MS).ceil() as u64;
        self.network
            .forget_spikes_before(end_sample.saturating_sub(lookback_samples));
    }

    /// A normalised P_beta as the agent sees it: as is, or quantised.
    fn observed_value(&self, beta_normalised: f64) -> f32 {
        match self.config.observation_levels {
            None => beta_normalised as f32,
            Some(levels) => {
                let top = self.config.observation_max;
                let steps = (levels - 1) as f64;
                let level = (beta_normalised.clamp(0.0, top) / top * steps).round();
                (level / steps * top) as f32
            }
        }
    }
}

impl Env for DbsEnv {
    fn observation_dim(&self) -> usize {
        self.config.history_len
    }

    fn n_actions(&self) -> usize {
        N_FREQUENCIES
    }

    /// Draws a new network from the next seed of the env's stream (`Some(seed)` restarts the
    /// stream at `seed`), warms it up without stimulation, and fills the whole history with
    /// the P_beta of the warm-up's last step-length interval.
    fn reset(&mut self, seed: Option<u64>) -> &[f32] {
        if let Some(seed) = seed {
            self.stream_seed = seed;
            self.next_episode = 0;
        }
        self.episode_seed = episode_seed(self.stream_seed, self.next_episode);
        self.next_episode += 1;
        let total_samples = self.timing.episode_samples(self.config.steps_per_episode);
        self.network = warmed_up_network(
            &self.config,
            self.config.condition,
            &[self.episode_seed],
            self.timing,
            total_samples,
        )
        .expect("a validated config builds a valid network");
        self.smc = SmcPulses::from_seed(self.episode_seed, total_samples as f64 * DT_MS);
        self.dbs = DbsTrain::new(0.0).expect("0 Hz is a valid frequency");
        self.steps = 0;
        self.done = false;
        self.measure_step(0.0);
        let value = self.observed_value(self.info.beta_normalised);
        self.observation.iter_mut().for_each(|x| *x = value);
        &self.observation
    }

    fn step(&mut self, action: usize) -> Result<Step<'_>, EnvError> {
        if action >= N_FREQUENCIES {
            return Err(EnvError::InvalidAction {
                action,
                n_actions: N_FREQUENCIES,
            });
        }
        self.step_hz(action_frequency_hz(action))
    }
}
