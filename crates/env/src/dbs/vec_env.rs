//! [`DbsVecEnv`]: many DBS episodes stepped as lanes of one batched network, the environment
//! every DBS run trains and tests on.

use serde::{Deserialize, Serialize};

use super::cache::WarmupCache;
use super::config::{
    DbsConfig, FREQUENCY_STEP_HZ, N_FREQUENCIES, Timing, action_frequency_hz, invalid,
};
use super::reading::{MeasuredNetwork, StepBetaReadout};
use super::warmup::{episode_seed, warmed_up_network, warmup_key};
use crate::bgm::{
    BatchedNetwork, DT_MS, DbsTrain, InitialState, LaneSetup, Nucleus, SmcPulses, TRANSIENT_MS,
    TimeWindow, error_index,
};
use crate::{EnvError, LaneStep, VecEnv};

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
pub(super) struct DbsLane {
    /// The seed stream episodes are drawn from, and the index of the next episode in it.
    pub(super) stream_seed: u64,
    pub(super) next_episode: u64,
    pub(super) episode_seed: u64,
    pub(super) smc: SmcPulses,
    pub(super) dbs: DbsTrain,
    pub(super) steps: usize,
    pub(super) done: bool,
    pub(super) info: DbsStepInfo,
    pub(super) observation: Vec<f32>,
}

/// The closed-loop DBS environment (see the module documentation) for a batch of lanes: one
/// [`BatchedNetwork`] holds every lane's network, so a step simulates them all in one
/// vectorised pass, and lanes that reset together are warmed up together. Each lane computes
/// exactly what it computes alone ([`DbsEnv`](super::DbsEnv)). Serialisable whole, mid-episode included, for
/// checkpoints.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DbsVecEnv {
    pub(super) config: DbsConfig,
    pub(super) timing: Timing,
    beta_reference: f64,
    pub(super) measured: MeasuredNetwork,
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
    /// [`BetaCalibration::run`](super::BetaCalibration::run) for this config, (spikes/ms)^2. No episode runs until a lane's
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
    pub(super) fn step_hz_observed(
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
    pub(super) fn measure_step(&mut self, lane: usize, frequency_hz: f64) {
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
pub(super) fn observed_value(config: &DbsConfig, beta_normalised: f64) -> f32 {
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
const DBS_METRICS: [&str; 3] = ["frequency_hz", "beta", "ei"];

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
