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
    LaneSetup, Nucleus, RESPONSE_WINDOW_MS, SAMPLES_PER_MS, SmcPulses, TRANSIENT_MS, TimeWindow,
    error_index, stable_hash,
};
use crate::{Env, EnvError, LaneStep, Step, VecEnv};

mod cache;
mod reading;

pub use cache::{BetaReferenceCache, WarmupCache};
use reading::MeasuredNetwork;
pub use reading::{BetaNormalisation, BetaSource};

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

/// Configuration of [`DbsEnv`]. Every field has a default: the paper's (section 3.2) where it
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
    /// The sliding window of the Error Index that [`DbsEnv::info`] reports, ms, ending at
    /// the step's end (1000: about 14 SMC pulses per estimate).
    pub ei_window_ms: f64,
    /// What P_beta is the beta power of: `"spikes"` (the default: GPi spike trains) or
    /// `"potential"` (GPi membrane potentials); see [`BetaSource`].
    pub beta_source: BetaSource,
    /// What the observed and rewarded P_beta is divided by: `"untreated"` (the default: the
    /// untreated PD model's mean), `"healthy"` (the healthy model's) or `"none"`; see
    /// [`BetaNormalisation`]. [`BetaCalibration`] computes the constant.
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
fn samples_of(key: &str, duration_ms: f64) -> Result<u64, EnvError> {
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
/// the step, averaged (see the module documentation), from the configured source.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct StepBetaReadout {
    estimator: BetaPowerEstimator,
    source: BetaSource,
    step_samples: u64,
    evaluations: u64,
}

impl StepBetaReadout {
    fn new(config: &DbsConfig, timing: Timing) -> Result<Self, EnvError> {
        Ok(Self {
            estimator: BetaPowerEstimator::new(config.beta_window_ms)?,
            source: config.beta_source,
            step_samples: timing.step_samples,
            evaluations: config.beta_evaluations_per_step as u64,
        })
    }

    /// The raw P_beta, in the source's units, of the step of `lane` that ends at
    /// `end_sample`.
    fn step_beta(&mut self, measured: &MeasuredNetwork, lane: usize, end_sample: u64) -> f64 {
        let stride = self.step_samples / self.evaluations;
        let window_ms = self.estimator.window_ms();
        let total: f64 = (0..self.evaluations)
            .map(|k| {
                let window_end_sample = end_sample - k * stride;
                match self.source {
                    BetaSource::Spikes => {
                        let gpi = measured.network.nucleus_spike_samples(lane, Nucleus::Gpi);
                        let window_end_ms = window_end_sample as f64 * DT_MS;
                        self.estimator.beta_power(gpi, window_end_ms - window_ms)
                    }
                    BetaSource::Potential => {
                        // Evaluation ends fall on whole ms (checked with the config).
                        let start_ms = window_end_sample / SAMPLES_PER_MS - window_ms as u64;
                        let signals = measured
                            .potential_window(lane, start_ms, window_ms as usize)
                            .expect("the trailing window is recorded");
                        self.estimator.beta_power_of_binned(&signals)
                    }
                }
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

/// Bumped whenever the cached warm-ups' file format changes. A simulator that computes other
/// bits changes the keys by itself ([`simulator_fingerprint`]).
const WARMUP_VERSION: u32 = 1;

/// A hash of what the simulator computes with `exp`: 200 ms of one fixed Parkinsonian
/// network under 130 Hz DBS, every potential at the end and every spike. It is part of every
/// warm-up key, so that a build whose model or kernel computes other bits (which the
/// network's bit test would flag) never reads an older build's warm-ups. Computed once per
/// process and exponential (about 15 ms with the fast one).
fn simulator_fingerprint(exp: ExpKind) -> u64 {
    static FINGERPRINTS: [std::sync::OnceLock<u64>; 2] =
        [std::sync::OnceLock::new(), std::sync::OnceLock::new()];
    let slot = match exp {
        ExpKind::Fast => 0,
        ExpKind::Libm => 1,
    };
    *FINGERPRINTS[slot].get_or_init(|| {
        const MS: f64 = 200.0;
        let setup = LaneSetup {
            condition: Condition::Parkinsonian,
            initial: InitialState::from_seed(1, 10),
            smc: SmcPulses::from_seed(1, MS),
        };
        let mut network = BatchedNetwork::new(&[setup], exp).expect("a valid network");
        let mut train = DbsTrain::new(130.0).expect("a valid frequency");
        for sample in 1..=(MS / DT_MS) as u64 {
            let current = train.current_at(sample);
            network.step(&[current]).expect("one lane");
        }
        let mut words = Vec::new();
        let mut potentials = vec![0.0; network.n_neurons()];
        for nucleus in Nucleus::ALL {
            network.potentials_into(nucleus, 0, &mut potentials);
            words.extend(potentials.iter().map(|v| v.to_bits()));
            for neuron in 0..network.n_neurons() {
                words.extend_from_slice(network.spike_samples(0, nucleus, neuron));
                words.push(u64::MAX);
            }
        }
        real_results::stable::fnv1a(words.iter().flat_map(|word| word.to_le_bytes()))
    })
}

/// Every input of [`warmed_up_network`] for one seed, as a stable string: the
/// [`WarmupCache`] key.
fn warmup_key(
    config: &DbsConfig,
    condition: Condition,
    seed: u64,
    timing: Timing,
    total_samples: u64,
) -> String {
    format!(
        "dbs-warmup-v{WARMUP_VERSION};simulator={:016x};n_neurons={};exp={};beta_source={};\
         condition={};warmup_samples={};total_samples={total_samples};seed={seed}",
        simulator_fingerprint(config.exp),
        config.n_neurons,
        config.exp.name(),
        config.beta_source.name(),
        condition.name(),
        timing.warmup_samples,
    )
}

/// The networks of `seeds`, warmed up without stimulation: one lane per seed, SMC pulses
/// drawn for `total_samples`, recorded for the config's P_beta source.
fn warmed_up_network(
    config: &DbsConfig,
    condition: Condition,
    seeds: &[u64],
    timing: Timing,
    total_samples: u64,
) -> Result<MeasuredNetwork, EnvError> {
    let total_ms = total_samples as f64 * DT_MS;
    let lanes: Vec<LaneSetup> = seeds
        .iter()
        .map(|&seed| LaneSetup {
            condition,
            initial: InitialState::from_seed(seed, config.n_neurons),
            smc: SmcPulses::from_seed(seed, total_ms),
        })
        .collect();
    let network = BatchedNetwork::new(&lanes, config.exp)?;
    let mut measured = MeasuredNetwork::new(network, config.beta_source);
    let no_stimulation = vec![0.0; seeds.len()];
    let all = vec![true; seeds.len()];
    for _ in 0..timing.warmup_samples {
        measured.step_some(&no_stimulation, &all)?;
    }
    Ok(measured)
}

/// The computation of the P_beta normalisation constant of [`DbsConfig::beta_normalisation`]:
/// the mean raw step P_beta of the untreated Parkinsonian (or the healthy) model over
/// `n_seeds` episodes of `n_steps` steps without stimulation, measured exactly as [`DbsEnv`]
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
const CALIBRATION_VERSION: u32 = 1;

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
    /// source's units: the `beta_reference` of [`DbsVecEnv::new`].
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

/// One lane's episode: everything of a lane but its network, which lives in the batch.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct DbsLane {
    /// The seed stream episodes are drawn from, and the index of the next episode in it.
    stream_seed: u64,
    next_episode: u64,
    episode_seed: u64,
    smc: SmcPulses,
    dbs: DbsTrain,
    steps: usize,
    done: bool,
    info: DbsStepInfo,
    observation: Vec<f32>,
}

/// The closed-loop DBS environment (see the module documentation) for a batch of lanes: one
/// [`BatchedNetwork`] holds every lane's network, so a step simulates them all in one
/// vectorised pass, and lanes that reset together are warmed up together. Each lane computes
/// exactly what it computes alone ([`DbsEnv`]). Serialisable whole, mid-episode included, for
/// checkpoints.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DbsVecEnv {
    config: DbsConfig,
    timing: Timing,
    beta_reference: f64,
    measured: MeasuredNetwork,
    readout: StepBetaReadout,
    lanes: Vec<DbsLane>,
    /// Where warm-ups are looked up and stored, if anywhere (checkpoints keep it, and so do
    /// clones).
    warmup_cache: Option<WarmupCache>,
    /// Per-step scratch: each lane's DBS current, whether it steps, and its actions'
    /// frequencies.
    #[serde(skip)]
    currents: Vec<f64>,
    #[serde(skip)]
    active: Vec<bool>,
    #[serde(skip)]
    frequencies_hz: Vec<Option<f64>>,
}

impl DbsVecEnv {
    /// Builds `lanes` lanes (at least one). `beta_reference` is the untreated-PD P_beta of
    /// [`BetaCalibration::run`] for this config, (spikes/ms)^2. No episode runs until a lane's
    /// first reset; stepping a lane before it is [`EnvError::EpisodeOver`].
    pub fn new(config: &DbsConfig, beta_reference: f64, lanes: usize) -> Result<Self, EnvError> {
        let timing = config.timing()?;
        if !(beta_reference.is_finite() && beta_reference > 0.0) {
            return Err(invalid(
                "beta_reference",
                format!("must be finite and > 0, got {beta_reference}"),
            ));
        }
        if lanes == 0 {
            return Err(invalid("lanes", "must be at least 1, got 0".into()));
        }
        let smc = SmcPulses::new(Vec::new())?;
        let setup = LaneSetup {
            condition: config.condition,
            initial: InitialState::from_seed(0, config.n_neurons),
            smc: smc.clone(),
        };
        let network = BatchedNetwork::new(&vec![setup; lanes], config.exp)?;
        let measured = MeasuredNetwork::new(network, config.beta_source);
        let lane = DbsLane {
            stream_seed: 0,
            next_episode: 0,
            episode_seed: 0,
            smc,
            dbs: DbsTrain::new(0.0)?,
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
        };
        Ok(Self {
            config: config.clone(),
            timing,
            beta_reference,
            measured,
            readout: StepBetaReadout::new(config, timing)?,
            lanes: vec![lane; lanes],
            warmup_cache: None,
            currents: vec![0.0; lanes],
            active: vec![false; lanes],
            frequencies_hz: Vec::with_capacity(lanes),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DbsConfig {
        &self.config
    }

    /// Looks warm-ups up in `cache` and stores the ones simulated there (`None`: simulates
    /// every warm-up). The results are the same bits either way.
    pub fn set_warmup_cache(&mut self, cache: Option<WarmupCache>) {
        self.warmup_cache = cache;
    }

    /// See [`DbsVecEnv::set_warmup_cache`].
    pub fn warmup_cache(&self) -> Option<&WarmupCache> {
        self.warmup_cache.as_ref()
    }

    /// The untreated-PD P_beta that normalises the observation and reward, (spikes/ms)^2.
    pub fn beta_reference(&self) -> f64 {
        self.beta_reference
    }

    /// The seed `lane`'s current episode's initial state and SMC pulses were drawn from
    /// ([`InitialState::from_seed`], [`SmcPulses::from_seed`]).
    pub fn episode_seed(&self, lane: usize) -> u64 {
        self.lanes[lane].episode_seed
    }

    /// What `lane`'s last step (or reset) measured: EI, P_beta raw and normalised, the
    /// frequency in force.
    pub fn info(&self, lane: usize) -> &DbsStepInfo {
        &self.lanes[lane].info
    }

    /// Advances one control step, in every lane where `frequencies_hz[lane]` is `Some`, at
    /// any frequency in 0..=[`crate::bgm::MAX_DBS_HZ`] Hz, 0 meaning no stimulation: the
    /// open-loop and untreated baselines of the evaluation. The cost is `C f / 15 Hz`, which
    /// is `C i` for the actions' frequencies `15 i`.
    pub fn step_hz(
        &mut self,
        frequencies_hz: &[Option<f64>],
        steps: &mut [LaneStep],
    ) -> Result<(), EnvError> {
        self.step_hz_observed(frequencies_hz, steps, |_, _| {})
    }

    /// [`DbsVecEnv::step_hz`], calling `on_sample(lane, current)` with the DBS current of
    /// every sample of every stepped lane.
    fn step_hz_observed(
        &mut self,
        frequencies_hz: &[Option<f64>],
        steps: &mut [LaneStep],
        mut on_sample: impl FnMut(usize, f64),
    ) -> Result<(), EnvError> {
        let n_lanes = self.lanes.len();
        crate::vec_env::check_lanes(n_lanes, frequencies_hz.len(), steps.len())?;
        // Scratch is not serialised: size it after a checkpoint's load.
        self.currents.resize(n_lanes, 0.0);
        self.active.resize(n_lanes, false);
        for (lane, frequency_hz) in self.lanes.iter().zip(frequencies_hz) {
            if frequency_hz.is_some() && lane.done {
                return Err(EnvError::EpisodeOver);
            }
        }
        for ((lane, frequency_hz), active) in self
            .lanes
            .iter_mut()
            .zip(frequencies_hz)
            .zip(&mut self.active)
        {
            *active = frequency_hz.is_some();
            if let Some(hz) = frequency_hz {
                lane.dbs.set_frequency(*hz)?;
            }
        }
        for _ in 0..self.timing.step_samples {
            for (index, lane) in self.lanes.iter_mut().enumerate() {
                if self.active[index] {
                    let current = lane.dbs.current_at(self.measured.network.sample(index) + 1);
                    on_sample(index, current);
                    self.currents[index] = current;
                }
            }
            self.measured.step_some(&self.currents, &self.active)?;
        }
        for (index, frequency_hz) in frequencies_hz.iter().enumerate() {
            let Some(frequency_hz) = *frequency_hz else {
                continue;
            };
            self.measure_step(index, frequency_hz);
            let lane = &mut self.lanes[index];
            lane.steps += 1;
            lane.done = lane.steps >= self.config.steps_per_episode;
            lane.observation.copy_within(1.., 0);
            let newest = observed_value(&self.config, lane.info.beta_normalised);
            *lane.observation.last_mut().expect("history_len >= 1") = newest;
            // f / 15 is exactly i for the actions' frequencies, so the cost is exactly C i.
            let cost = self.config.stimulation_cost * (frequency_hz / FREQUENCY_STEP_HZ);
            steps[index] = LaneStep {
                reward: -lane.info.beta_normalised - cost,
                terminated: false,
                truncated: lane.done,
            };
        }
        Ok(())
    }

    /// Records the step of `lane` that just ended in its `info`, then forgets the spikes
    /// that no later read-out will look at.
    fn measure_step(&mut self, lane: usize, frequency_hz: f64) {
        let end_sample = self.measured.network.sample(lane);
        let end_ms = end_sample as f64 * DT_MS;
        let beta_power = self.readout.step_beta(&self.measured, lane, end_sample);
        let ei_window = TimeWindow {
            start_ms: (end_ms - self.config.ei_window_ms).max(TRANSIENT_MS),
            end_ms,
        };
        self.lanes[lane].info = DbsStepInfo {
            time_ms: end_ms,
            frequency_hz,
            beta_power,
            beta_normalised: beta_power / self.beta_reference,
            error_index: error_index(
                self.measured
                    .network
                    .nucleus_spike_samples(lane, Nucleus::Thalamus),
                self.lanes[lane].smc.onsets_ms(),
                ei_window,
            ),
        };
        // The next step's windows all start after `end_ms - lookback_ms`.
        let lookback_ms = self.config.beta_window_ms.max(self.config.ei_window_ms);
        let lookback_samples = (lookback_ms / DT_MS).ceil() as u64;
        self.measured
            .forget_before(lane, end_sample.saturating_sub(lookback_samples));
    }
}

/// A normalised P_beta as the agent sees it: as is, or quantised.
fn observed_value(config: &DbsConfig, beta_normalised: f64) -> f32 {
    match config.observation_levels {
        None => beta_normalised as f32,
        Some(levels) => {
            let top = config.observation_max;
            let steps = (levels - 1) as f64;
            let level = (beta_normalised.clamp(0.0, top) / top * steps).round();
            (level / steps * top) as f32
        }
    }
}

/// What an evaluation of the DBS gym averages over its steps: the stimulation frequency
/// (Hz), the normalised P_beta and the sliding-window EI.
pub const DBS_METRICS: [&str; 3] = ["frequency_hz", "beta", "ei"];

impl VecEnv for DbsVecEnv {
    fn lanes(&self) -> usize {
        self.lanes.len()
    }

    fn metric_names(&self) -> &'static [&'static str] {
        &DBS_METRICS
    }

    fn step_metrics(&self, lane: usize, out: &mut [f64]) {
        let info = &self.lanes[lane].info;
        out.copy_from_slice(&[
            info.frequency_hz,
            info.beta_normalised,
            info.error_index.unwrap_or(f64::NAN),
        ]);
    }

    fn observation_dim(&self) -> usize {
        self.config.history_len
    }

    fn n_actions(&self) -> usize {
        N_FREQUENCIES
    }

    /// Draws each lane's new network from the next seed of its stream (`Some(seed)` restarts
    /// the stream at `seed`), warms the new networks up together without stimulation (or
    /// reads their warm-ups from the cache), and fills each lane's whole history with the
    /// P_beta of the warm-up's last step-length interval.
    fn reset(&mut self, resets: &[(usize, Option<u64>)]) -> Result<(), EnvError> {
        if resets.is_empty() {
            return Ok(());
        }
        let mut seeds = Vec::with_capacity(resets.len());
        for &(index, seed) in resets {
            let lane = &mut self.lanes[index];
            if let Some(seed) = seed {
                lane.stream_seed = seed;
                lane.next_episode = 0;
            }
            lane.episode_seed = episode_seed(lane.stream_seed, lane.next_episode);
            lane.next_episode += 1;
            seeds.push(lane.episode_seed);
        }
        let total_samples = self.timing.episode_samples(self.config.steps_per_episode);
        let (condition, timing) = (self.config.condition, self.timing);
        let keys: Vec<String> = match &self.warmup_cache {
            Some(_) => seeds
                .iter()
                .map(|&seed| warmup_key(&self.config, condition, seed, timing, total_samples))
                .collect(),
            None => Vec::new(),
        };
        let cached: Vec<Option<MeasuredNetwork>> = match &self.warmup_cache {
            // A file holding another model (written by hand, say) is simulated again too.
            Some(cache) => keys
                .iter()
                .map(|key| {
                    Ok(cache
                        .load(key)?
                        .filter(|single| self.measured.same_model(single)))
                })
                .collect::<Result<_, EnvError>>()?,
            None => vec![None; seeds.len()],
        };
        let missing: Vec<usize> = (0..seeds.len()).filter(|&i| cached[i].is_none()).collect();
        let missing_seeds: Vec<u64> = missing.iter().map(|&i| seeds[i]).collect();
        let warm = match missing.is_empty() {
            true => None,
            false => Some(warmed_up_network(
                &self.config,
                condition,
                &missing_seeds,
                timing,
                total_samples,
            )?),
        };
        if let (Some(cache), Some(warm)) = (&self.warmup_cache, &warm) {
            for (warm_lane, &i) in missing.iter().enumerate() {
                // A cache that cannot be written is an error naming the file: the run's
                // results would not change, but every later run would simulate its warm-ups.
                cache.store(&keys[i], warm.single_lane(warm_lane)?)?;
            }
        }
        // The lanes without a cached warm-up are the batch simulated above, in order.
        let mut next_missing = 0;
        for (i, &(index, _)) in resets.iter().enumerate() {
            let (source, source_lane) = match (&cached[i], &warm) {
                (Some(single), _) => (single, 0),
                (None, Some(warm)) => {
                    next_missing += 1;
                    (warm, next_missing - 1)
                }
                (None, None) => unreachable!("a lane is missing only if the batch was simulated"),
            };
            self.measured.copy_lane_from(index, source, source_lane)?;
            let lane = &mut self.lanes[index];
            lane.smc = SmcPulses::from_seed(lane.episode_seed, total_samples as f64 * DT_MS);
            lane.dbs = DbsTrain::new(0.0)?;
            lane.steps = 0;
            lane.done = false;
            self.measure_step(index, 0.0);
            let lane = &mut self.lanes[index];
            let value = observed_value(&self.config, lane.info.beta_normalised);
            lane.observation.iter_mut().for_each(|x| *x = value);
        }
        Ok(())
    }

    fn observation(&self, lane: usize) -> &[f32] {
        &self.lanes[lane].observation
    }

    fn step(&mut self, actions: &[Option<usize>], steps: &mut [LaneStep]) -> Result<(), EnvError> {
        if let Some(&action) = actions.iter().flatten().find(|&&a| a >= N_FREQUENCIES) {
            return Err(EnvError::InvalidAction {
                action,
                n_actions: N_FREQUENCIES,
            });
        }
        // The scratch is taken out for the call, which borrows the env mutably.
        let mut frequencies_hz = std::mem::take(&mut self.frequencies_hz);
        frequencies_hz.clear();
        frequencies_hz.extend(actions.iter().map(|a| a.map(action_frequency_hz)));
        let result = self.step_hz(&frequencies_hz, steps);
        self.frequencies_hz = frequencies_hz;
        result
    }
}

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

    fn lane_step(&self, step: LaneStep) -> Step<'_> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bgm::{DBS_PULSE_SAMPLES, MAX_DBS_HZ};

    /// The default model with `steps` steps per episode.
    fn config(steps: usize) -> DbsConfig {
        DbsConfig {
            steps_per_episode: steps,
            ..DbsConfig::default()
        }
    }

    /// Runs `frequencies_hz` from a reset with `seed`; returns each step's reward and info and
    /// the observation after it.
    fn run(
        env: &mut DbsEnv,
        seed: u64,
        frequencies_hz: &[f64],
    ) -> Vec<(f64, DbsStepInfo, Vec<f32>)> {
        env.reset(Some(seed)).unwrap();
        frequencies_hz
            .iter()
            .map(|&hz| {
                let step = env.step_hz(hz).unwrap();
                let (reward, observation) = (step.reward, step.observation.to_vec());
                (reward, *env.info(), observation)
            })
            .collect()
    }

    fn mean_beta(steps: &[(f64, DbsStepInfo, Vec<f32>)]) -> f64 {
        steps
            .iter()
            .map(|(_, info, _)| info.beta_normalised)
            .sum::<f64>()
            / steps.len() as f64
    }

    #[test]
    fn pulse_train_stays_continuous_when_the_frequency_changes() {
        let actions = [8, 0, 11, 3, 3, 5, 1, 10, 0, 0, 7, 2];
        let mut env = DbsVecEnv::new(&config(actions.len()), 1.0, 1).unwrap();
        env.reset(&[(0, Some(11))]).unwrap();
        let first_sample = env.measured.network.sample(0) + 1;
        // Per sample: the DBS current the network got and the frequency in force.
        let mut currents = Vec::new();
        let mut in_force_hz = Vec::new();
        for &action in &actions {
            let hz = action_frequency_hz(action);
            let mut steps = [LaneStep::default()];
            env.step_hz_observed(&[Some(hz)], &mut steps, |_, current| {
                currents.push(current);
                in_force_hz.push(hz);
            })
            .unwrap();
        }
        let onsets: Vec<usize> = (0..currents.len())
            .filter(|&k| currents[k] > 0.0 && (k == 0 || currents[k - 1] == 0.0))
            .collect();
        assert_eq!(onsets[0], 0, "stimulation starts with the first step");
        assert_eq!(first_sample, env.timing.warmup_samples + 1);
        for pair in onsets.windows(2) {
            let scheduled_hz = in_force_hz[pair[0]];
            let period = (1000.0 / scheduled_hz / DT_MS).round() as usize;
            assert_eq!(
                pair[1] - pair[0],
                period,
                "pulse at {} ({scheduled_hz} Hz)",
                pair[0]
            );
        }
        // Every step boundary crossed a pulse interval rather than restarting the train.
        let step_samples = env.timing.step_samples as usize;
        let restarts = (1..actions.len())
            .filter(|&step| onsets.contains(&(step * step_samples)))
            .count();
        assert!(
            restarts <= 1,
            "{restarts} pulses fall exactly on step boundaries"
        );
        let on_samples = currents.iter().filter(|&&c| c > 0.0).count();
        assert_eq!(on_samples, onsets.len() * DBS_PULSE_SAMPLES as usize);
    }

    #[test]
    fn calibration_makes_untreated_pd_read_about_one_on_fresh_seeds() {
        let config = config(20);
        let calibration = BetaCalibration {
            n_seeds: 8,
            n_steps: 20,
        };
        let reference = calibration.run(&config).unwrap();
        let mut env = DbsEnv::new(&config, reference).unwrap();
        let per_episode: Vec<f64> = (100..106)
            .map(|seed| mean_beta(&run(&mut env, seed, &[0.0; 20])))
            .collect();
        let mean = per_episode.iter().sum::<f64>() / per_episode.len() as f64;
        assert!((0.75..1.25).contains(&mean), "{per_episode:?}");
    }

    #[test]
    fn stimulation_at_130_hz_removes_most_beta_power() {
        let mut env = DbsEnv::new(&config(30), 1.0).unwrap();
        for seed in [3, 4] {
            let untreated = mean_beta(&run(&mut env, seed, &[0.0; 30])[10..]);
            let treated = mean_beta(&run(&mut env, seed, &[130.0; 30])[10..]);
            assert!(
                treated < 0.3 * untreated,
                "seed {seed}: {treated} vs {untreated}"
            );
        }
    }

    /// Per source: the raw mean step P_beta of steps 5-20 (after the 1 s warm-up), healthy, untreated PD and
    /// PD under 45 and 130 Hz, for seeds 3 and 4 (the ordering the paper's Fig. 3 rests on).
    #[test]
    fn each_beta_source_orders_healthy_dbs_and_untreated_pd() {
        for source in [BetaSource::Spikes, BetaSource::Potential] {
            let mean_raw = |condition: Condition, hz: f64, seed: u64| {
                let config = DbsConfig {
                    condition,
                    beta_source: source,
                    ..config(20)
                };
                let mut env = DbsEnv::new(&config, 1.0).unwrap();
                mean_beta(&run(&mut env, seed, &[hz; 20])[5..])
            };
            for seed in [3, 4] {
                let healthy = mean_raw(Condition::Healthy, 0.0, seed);
                let pd = mean_raw(Condition::Parkinsonian, 0.0, seed);
                let pd_45 = mean_raw(Condition::Parkinsonian, 45.0, seed);
                let pd_130 = mean_raw(Condition::Parkinsonian, 130.0, seed);
                eprintln!(
                    "{source:?} seed {seed}: healthy {healthy:.4e}, PD {pd:.4e}, \
                     45 Hz {pd_45:.4e}, 130 Hz {pd_130:.4e}"
                );
                assert!(healthy < pd, "{source:?} seed {seed}");
                assert!(pd_130 < pd, "{source:?} seed {seed}");
            }
        }
    }

    /// The episode recomputed from the simulator and the metrics functions alone, on the full
    /// spike record: each step's (reward, observation, EI).
    fn expected_episode(
        config: &DbsConfig,
        beta_reference: f64,
        seed: u64,
        actions: &[usize],
    ) -> Vec<(f64, Vec<f32>, Option<f64>)> {
        let total_ms = config.warmup_ms + config.step_ms * actions.len() as f64;
        let smc = SmcPulses::from_seed(seed, total_ms);
        let lane = LaneSetup {
            condition: Condition::Parkinsonian,
            initial: InitialState::from_seed(seed, config.n_neurons),
            smc: smc.clone(),
        };
        let mut network = BatchedNetwork::new(&[lane], ExpKind::Fast).unwrap();
        let mut train = DbsTrain::new(0.0).unwrap();
        let mut estimator = BetaPowerEstimator::new(config.beta_window_ms).unwrap();
        let advance = |network: &mut BatchedNetwork, train: &mut DbsTrain, ms: f64| {
            for _ in 0..(ms / DT_MS).round() as u64 {
                let current = train.current_at(network.sample(0) + 1);
                network.step(&[current]).unwrap();
            }
        };
        // The trailing 500 ms estimate ending 0, 20, 40, 60 and 80 ms before the step's end.
        let step_beta = |network: &BatchedNetwork, estimator: &mut BetaPowerEstimator| {
            let gpi: Vec<Vec<u64>> = (0..config.n_neurons)
                .map(|j| network.spike_samples(0, Nucleus::Gpi, j).to_vec())
                .collect();
            let end_ms = network.time_ms(0);
            let sum: f64 = [0.0, 20.0, 40.0, 60.0, 80.0]
                .iter()
                .map(|back_ms| {
                    estimator
                        .beta_power(&gpi, end_ms - back_ms - 500.0)
                        .unwrap()
                })
                .sum();
            sum / 5.0 / beta_reference
        };
        advance(&mut network, &mut train, config.warmup_ms);
        let mut history = vec![step_beta(&network, &mut estimator) as f32; config.history_len];
        actions
            .iter()
            .map(|&action| {
                let hz = 15.0 * (action + 1) as f64;
                train.set_frequency(hz).unwrap();
                advance(&mut network, &mut train, config.step_ms);
                let beta = step_beta(&network, &mut estimator);
                history.remove(0);
                history.push(beta as f32);
                let th: Vec<Vec<u64>> = (0..config.n_neurons)
                    .map(|j| network.spike_samples(0, Nucleus::Thalamus, j).to_vec())
                    .collect();
                let end_ms = network.time_ms(0);
                // The sliding 1000 ms, after the 200 ms transient.
                let window = TimeWindow {
                    start_ms: (end_ms - 1000.0).max(200.0),
                    end_ms,
                };
                let ei = error_index(&th, smc.onsets_ms(), window);
                let reward = -beta - config.stimulation_cost * (action + 1) as f64;
                (reward, history.clone(), ei)
            })
            .collect()
    }

    #[test]
    fn reward_and_observation_follow_the_definition_on_a_short_episode() {
        let config = DbsConfig {
            history_len: 3,
            stimulation_cost: 0.1,
            ..config(14)
        };
        let beta_reference = 2.5e-3;
        let actions = [8, 2, 11, 0, 5, 5, 9, 1, 0, 11, 4, 8, 8, 3];
        let mut env = DbsEnv::new(&config, beta_reference).unwrap();
        env.reset(Some(5)).unwrap();
        let seed = env.episode_seed();
        let expected = expected_episode(&config, beta_reference, seed, &actions);
        for (step_index, (&action, (reward, observation, ei))) in
            actions.iter().zip(&expected).enumerate()
        {
            let step = env.step(action).unwrap();
            assert_eq!(step.reward, *reward, "step {step_index}");
            assert_eq!(
                step.observation,
                observation.as_slice(),
                "step {step_index}"
            );
            assert_eq!(step.truncated, step_index + 1 == actions.len());
            assert!(!step.terminated);
            let info = env.info();
            assert_eq!(info.error_index, *ei, "step {step_index}");
            assert_eq!(info.frequency_hz, action_frequency_hz(action));
            let beta_power = info.beta_normalised * beta_reference;
            assert!((beta_power - info.beta_power).abs() <= 1e-15 * info.beta_power);
        }
        // By hand, from the last two steps: C i costs 0.1 * 9 and 0.1 * 4.
        let last = &expected[expected.len() - 1];
        assert!((last.0 + 0.1 * 4.0 + last.1[2] as f64).abs() < 1e-6);
        assert!(expected.iter().all(|(_, _, ei)| ei.is_some()));
    }

    #[test]
    fn quantised_observations_take_the_nearest_level() {
        let config = DbsConfig {
            observation_levels: Some(5),
            observation_max: 2.0,
            ..config(3)
        };
        let observed: Vec<f32> = [0.0, 0.24, 0.26, 0.74, 1.0, 1.9, 7.0, -0.1]
            .iter()
            .map(|&x| observed_value(&config, x))
            .collect();
        assert_eq!(observed, [0.0, 0.0, 0.5, 0.5, 1.0, 2.0, 2.0, 0.0]);
    }

    #[test]
    fn the_same_seed_reproduces_an_episode_and_none_continues_the_stream() {
        let actions = [11.0 * 15.0, 45.0, 90.0, 15.0];
        let mut env = DbsEnv::new(&config(4), 1.0).unwrap();
        let first = run(&mut env, 9, &actions);
        let first_seed = env.episode_seed();
        assert_eq!(run(&mut env, 9, &actions), first);
        env.reset(None).unwrap();
        let second_seed = env.episode_seed();
        assert_ne!(second_seed, first_seed);
        let mut other = DbsEnv::new(&config(4), 1.0).unwrap();
        other.reset(Some(9)).unwrap();
        other.reset(None).unwrap();
        assert_eq!(other.episode_seed(), second_seed);
        assert_ne!(run(&mut env, 10, &actions), first);
    }

    #[test]
    fn each_lane_of_a_batch_is_the_env_alone() {
        // Lane 1 sits out some steps and lane 2 restarts its episode in the middle, so the
        // lanes' networks are at different samples.
        let steps_per_episode = 4;
        let mut batch = DbsVecEnv::new(&config(steps_per_episode), 2e-3, 3).unwrap();
        batch
            .reset(&[(0, Some(5)), (1, Some(6)), (2, Some(7))])
            .unwrap();
        let mut alone: Vec<DbsEnv> = (5..8)
            .map(|seed| {
                let mut env = DbsEnv::new(&config(steps_per_episode), 2e-3).unwrap();
                env.reset(Some(seed)).unwrap();
                env
            })
            .collect();
        let mut steps = [LaneStep::default(); 3];
        for t in 0..steps_per_episode {
            let actions = [Some(t), (t != 1).then_some(8), Some(11 - t)];
            if t == 2 {
                batch.reset(&[(2, None)]).unwrap();
                alone[2].reset(None).unwrap();
            }
            batch.step(&actions, &mut steps).unwrap();
            for (lane, env) in alone.iter_mut().enumerate() {
                let Some(action) = actions[lane] else {
                    continue;
                };
                let step = env.step(action).unwrap();
                assert_eq!(
                    batch.observation(lane),
                    step.observation,
                    "lane {lane}, t {t}"
                );
                assert_eq!(steps[lane].reward, step.reward, "lane {lane}, t {t}");
                assert_eq!(steps[lane].truncated, step.truncated);
                assert_eq!(batch.info(lane), env.info());
            }
        }
        assert!(steps[0].truncated && !steps[1].truncated && !steps[2].truncated);
        let finished = batch.step(&[Some(0), None, None], &mut steps);
        assert_eq!(finished.unwrap_err(), EnvError::EpisodeOver);
    }

    /// Two episodes per lane of a batch of two (the second lane restarts alone), stepped at
    /// a few frequencies: every lane's observations, rewards and infos.
    fn two_episodes_each(env: &mut DbsVecEnv) -> Vec<(Vec<f32>, f64, DbsStepInfo)> {
        let steps_per_episode = env.config().steps_per_episode;
        let mut seen = Vec::new();
        let mut steps = [LaneStep::default(); 2];
        env.reset(&[(0, Some(3)), (1, Some(4))]).unwrap();
        for episode in 0..2 {
            if episode == 1 {
                env.reset(&[(1, None)]).unwrap();
                env.reset(&[(0, None)]).unwrap();
            }
            for t in 0..steps_per_episode {
                env.step(&[Some(t), Some(11 - t)], &mut steps).unwrap();
                for (lane, step) in steps.iter().enumerate() {
                    let observation = env.observation(lane).to_vec();
                    seen.push((observation, step.reward, *env.info(lane)));
                }
            }
        }
        seen
    }

    #[test]
    fn the_simulator_fingerprint_sees_a_few_ulp_of_difference() {
        // The two exponentials differ by a few ulp; 200 ms of simulation show it.
        let fast = simulator_fingerprint(ExpKind::Fast);
        assert_eq!(simulator_fingerprint(ExpKind::Fast), fast);
        assert_ne!(simulator_fingerprint(ExpKind::Libm), fast);
    }

    #[test]
    fn a_warm_up_cache_that_cannot_be_written_or_read_is_an_error_naming_the_file() {
        let root = std::env::temp_dir().join(format!("real-warmup-io-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let mut env = DbsVecEnv::new(&config(3), 2e-3, 1).unwrap();
        let total = env.timing.episode_samples(env.config.steps_per_episode);
        let key = warmup_key(
            &env.config,
            env.config.condition,
            episode_seed(1, 0),
            env.timing,
            total,
        );
        let cache = WarmupCache::new(&root);
        // The warm-up is not cached, and its temporary file's name is taken by a folder:
        // the write fails, naming the file.
        let file = cache.file(&key);
        let name = file.file_name().unwrap().to_str().unwrap().to_string();
        std::fs::create_dir_all(
            root.join(format!(".{name}.tmp-{}", std::process::id()))
                .join("x"),
        )
        .unwrap();
        env.set_warmup_cache(Some(cache.clone()));
        let err = env.reset(&[(0, Some(1))]).unwrap_err();
        assert!(matches!(err, EnvError::WriteFile { .. }), "{err}");
        assert!(err.to_string().contains(&name), "{err}");
        // A cache entry that is a folder cannot be read: an error naming it, not a miss.
        std::fs::create_dir_all(&file).unwrap();
        let err = env.reset(&[(0, Some(1))]).unwrap_err();
        assert!(matches!(err, EnvError::ReadFile { .. }), "{err}");
        assert!(err.to_string().contains(&name), "{err}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn cached_warm_ups_give_the_same_episodes_and_are_read_back() {
        let dir = std::env::temp_dir().join(format!("real-warmup-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cache = WarmupCache::new(&dir);
        let env_with = |cache: Option<WarmupCache>| {
            let mut env = DbsVecEnv::new(&config(3), 2e-3, 2).unwrap();
            env.set_warmup_cache(cache);
            env
        };
        let uncached = two_episodes_each(&mut env_with(None));
        // The first run fills the cache (four warm-ups), the second reads it.
        assert_eq!(
            two_episodes_each(&mut env_with(Some(cache.clone()))),
            uncached
        );
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|entry| entry.unwrap().path())
            .collect();
        files.sort();
        assert_eq!(files.len(), 4, "{files:?}");
        assert_eq!(
            two_episodes_each(&mut env_with(Some(cache.clone()))),
            uncached
        );

        // The cache is read: an entry whose network is another seed's changes the episode.
        let env = env_with(None);
        let key = |seed| {
            let total = env.timing.episode_samples(env.config.steps_per_episode);
            warmup_key(&env.config, env.config.condition, seed, env.timing, total)
        };
        let first_seed = episode_seed(3, 0);
        let other = warmed_up_network(&env.config, env.config.condition, &[99], env.timing, {
            env.timing.episode_samples(env.config.steps_per_episode)
        })
        .unwrap();
        cache.store(&key(first_seed), other).unwrap();
        assert_ne!(
            two_episodes_each(&mut env_with(Some(cache.clone()))),
            uncached
        );

        // A damaged file, or one written for another key, is simulated again and replaced.
        let path = cache.file(&key(first_seed));
        std::fs::write(&path, b"not a warm-up").unwrap();
        assert_eq!(
            two_episodes_each(&mut env_with(Some(cache.clone()))),
            uncached
        );
        let second_seed = episode_seed(4, 0);
        std::fs::copy(cache.file(&key(second_seed)), &path).unwrap();
        assert_eq!(
            two_episodes_each(&mut env_with(Some(cache.clone()))),
            uncached
        );
        assert!(cache.load(&key(first_seed)).unwrap().is_some());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_checkpointed_env_continues_identically() {
        let mut env = DbsEnv::new(&config(8), 3e-3).unwrap();
        env.reset(Some(21)).unwrap();
        for action in [8, 3, 11] {
            env.step(action).unwrap();
        }
        let bytes = postcard::to_stdvec(&env).unwrap();
        let mut restored: DbsEnv = postcard::from_bytes(&bytes).unwrap();
        for action in [0, 5, 9, 9, 2] {
            let expected = env.step(action).unwrap();
            let (reward, observation) = (expected.reward, expected.observation.to_vec());
            let got = restored.step(action).unwrap();
            assert_eq!(
                (got.reward, got.observation),
                (reward, observation.as_slice())
            );
            assert_eq!(restored.info(), env.info());
        }
        assert_eq!(restored.reset(None), env.reset(None));
    }

    #[test]
    fn stepping_outside_an_episode_or_the_action_space_is_an_error() {
        let mut env = DbsEnv::new(&config(2), 1.0).unwrap();
        assert_eq!(env.step(0).unwrap_err(), EnvError::EpisodeOver);
        env.reset(Some(1)).unwrap();
        assert_eq!(
            env.step(N_FREQUENCIES).unwrap_err(),
            EnvError::InvalidAction {
                action: 12,
                n_actions: 12
            }
        );
        assert!(matches!(
            env.step_hz(MAX_DBS_HZ + 1.0),
            Err(EnvError::InvalidDbsFrequency { .. })
        ));
        assert!(!env.step(0).unwrap().truncated);
        assert!(env.step(11).unwrap().truncated);
        assert_eq!(env.step(0).unwrap_err(), EnvError::EpisodeOver);
        assert_eq!((env.observation_dim(), env.n_actions()), (8, 12));
    }

    #[test]
    fn config_errors_name_the_key() {
        let cases: [(&str, DbsConfig); 11] = [
            (
                "n_neurons",
                DbsConfig {
                    n_neurons: 0,
                    ..DbsConfig::default()
                },
            ),
            (
                "step_ms",
                DbsConfig {
                    step_ms: 0.0,
                    ..DbsConfig::default()
                },
            ),
            (
                "step_ms",
                DbsConfig {
                    step_ms: 100.005,
                    ..DbsConfig::default()
                },
            ),
            ("steps_per_episode", config(0)),
            (
                "warmup_ms",
                DbsConfig {
                    warmup_ms: 700.0,
                    ..DbsConfig::default()
                },
            ),
            (
                "stimulation_cost",
                DbsConfig {
                    stimulation_cost: -0.1,
                    ..DbsConfig::default()
                },
            ),
            (
                "history_len",
                DbsConfig {
                    history_len: 0,
                    ..DbsConfig::default()
                },
            ),
            (
                "observation_levels",
                DbsConfig {
                    observation_levels: Some(1),
                    ..DbsConfig::default()
                },
            ),
            (
                "beta_window_ms",
                DbsConfig {
                    beta_window_ms: 50.0,
                    ..DbsConfig::default()
                },
            ),
            (
                "beta_evaluations_per_step",
                DbsConfig {
                    beta_evaluations_per_step: 7,
                    ..DbsConfig::default()
                },
            ),
            (
                "ei_window_ms",
                DbsConfig {
                    ei_window_ms: f64::NAN,
                    ..DbsConfig::default()
                },
            ),
        ];
        for (key, config) in cases {
            match DbsEnv::new(&config, 1.0) {
                Err(EnvError::InvalidConfig { key: found, .. }) => assert_eq!(found, key),
                other => panic!("{key}: {other:?}"),
            }
        }
        let reference_error = DbsEnv::new(&DbsConfig::default(), 0.0).unwrap_err();
        assert!(reference_error.to_string().contains("`beta_reference`"));
        let typo = serde_json::from_str::<DbsConfig>(r#"{"stimulation_cots": 0.1}"#);
        assert!(typo.unwrap_err().to_string().contains("stimulation_cots"));
        let partial: DbsConfig = serde_json::from_str(r#"{"step_ms": 50.0}"#).unwrap();
        assert_eq!(
            partial,
            DbsConfig {
                step_ms: 50.0,
                ..DbsConfig::default()
            }
        );
    }

    #[test]
    fn the_calibration_key_names_exactly_what_the_constant_depends_on() {
        let calibration = BetaCalibration::default();
        let base = DbsConfig::default();
        assert_eq!(
            calibration.key(&base),
            "dbs-beta-reference-v1;n_neurons=10;step_ms=100;warmup_ms=1000;beta_window_ms=500;\
             beta_evaluations_per_step=5;exp=fast;n_seeds=16;n_steps=50;beta_source=spikes;\
             beta_normalisation=untreated"
        );
        let unaffected = DbsConfig {
            stimulation_cost: 0.17,
            steps_per_episode: 60,
            history_len: 4,
            observation_levels: Some(10),
            ei_window_ms: 500.0,
            condition: Condition::Healthy,
            ..base.clone()
        };
        assert_eq!(
            calibration.key_hash(&unaffected),
            calibration.key_hash(&base)
        );
        for affected in [
            DbsConfig {
                step_ms: 50.0,
                ..base.clone()
            },
            DbsConfig {
                beta_source: BetaSource::Potential,
                ..base.clone()
            },
            DbsConfig {
                beta_normalisation: BetaNormalisation::Healthy,
                ..base.clone()
            },
        ] {
            assert_ne!(calibration.key_hash(&affected), calibration.key_hash(&base));
        }
        let raw = DbsConfig {
            beta_normalisation: BetaNormalisation::None,
            ..base.clone()
        };
        assert_eq!(calibration.run(&raw).unwrap(), 1.0, "nothing to divide by");
        let misaligned = DbsConfig {
            beta_source: BetaSource::Potential,
            step_ms: 100.5,
            beta_evaluations_per_step: 1,
            ..base.clone()
        };
        let error = misaligned.validate().unwrap_err().to_string();
        assert!(error.contains("`beta_source`"), "{error}");
        assert!(
            BetaCalibration {
                n_seeds: 0,
                n_steps: 1
            }
            .run(&base)
            .is_err()
        );
    }
}
