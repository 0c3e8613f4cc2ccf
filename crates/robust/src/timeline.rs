//! The DBS evaluation of paper Fig. 3: a time line of `off_ms` without stimulation, then a
//! stimulation (a trained controller, an open-loop frequency, or none) switched on for
//! `on_ms`, with P_beta and the sliding-window Error Index recorded at every control step.
//!
//! The time line is one long episode of the run's [`DbsVecEnv`] (all lanes simulated together): the env's warm-up (not
//! recorded: it holds the model's start-up transient) is the first part of the off period,
//! and the remaining `off_ms - warmup_ms` are recorded steps at 0 Hz, so a controller's first
//! observation after switch-on is real untreated history, as in the paper's figure. Episode
//! `i` of lane `k` is drawn from the stream of seed `k` alone, so every stimulation (and
//! every attacker) is tested on the same networks: differences between them are paired.

use rand::RngExt;
use real_agent::Agent;
use real_agent::rng::stream;
use real_env::{DbsConfig, DbsStepInfo, DbsVecEnv, LaneStep, VecEnv, action_frequency_hz};
use real_results::layout;
use real_results::stats::MeanSe;
use serde::{Deserialize, Serialize};

use crate::attack::{Adversary, Attacker, opponent};

use crate::RobustError;

/// What stimulates once the time line switches on.
pub enum Stimulation<'a> {
    /// Nothing (untreated PD, or the healthy model).
    Off,
    /// Open-loop DBS at a fixed frequency, Hz.
    Constant(f64),
    /// A trained controller, acting greedily on the observation (one lane per seed).
    Controller(&'a mut dyn Agent),
}

/// The shape of the time lines: the `[timeline]` section of a DBS run's config.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimelineSpec {
    /// Time from the network's start to switch-on, ms (paper: 4000), the env's warm-up
    /// included.
    pub off_ms: f64,
    /// Time with the stimulation on, ms.
    pub on_ms: f64,
    /// Time lines per seed.
    pub episodes: usize,
}

impl Default for TimelineSpec {
    fn default() -> Self {
        Self {
            off_ms: 4000.0,
            on_ms: 6000.0,
            episodes: 10,
        }
    }
}

impl TimelineSpec {
    /// The recorded steps before and after switch-on on `env`'s model, or an error naming
    /// the key that does not fit it.
    pub fn steps(&self, env: &DbsConfig) -> Result<(usize, usize), RobustError> {
        let invalid = |key: &str, message: String| RobustError::InvalidConfig {
            key: key.into(),
            message,
        };
        if self.off_ms.is_nan() || self.off_ms < env.warmup_ms {
            return Err(invalid(
                "off_ms",
                format!(
                    "{} ms is shorter than the env's warm-up of {} ms",
                    self.off_ms, env.warmup_ms
                ),
            ));
        }
        let off_steps = whole_steps(self.off_ms - env.warmup_ms, env.step_ms).ok_or_else(|| {
            invalid(
                "off_ms",
                format!(
                    "{} ms minus the warm-up of {} ms is not a whole number of {} ms steps",
                    self.off_ms, env.warmup_ms, env.step_ms
                ),
            )
        })?;
        let on_steps = whole_steps(self.on_ms, env.step_ms)
            .filter(|&n| n > 0)
            .ok_or_else(|| {
                invalid(
                    "on_ms",
                    format!(
                        "{} ms is not a positive whole number of {} ms steps",
                        self.on_ms, env.step_ms
                    ),
                )
            })?;
        if self.episodes == 0 {
            return Err(invalid("episodes", "must be >= 1, got 0".into()));
        }
        Ok((off_steps, on_steps))
    }
}

/// One recorded control step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimelineStep {
    /// End of the step since the network's start, ms.
    pub time_ms: f64,
    /// The stimulation is switched on.
    pub on: bool,
    /// The attacker set this step's frequency.
    pub attacked: bool,
    /// The frequency in force, Hz (0: none).
    pub frequency_hz: f64,
    /// The step's P_beta over the untreated-PD reference.
    pub beta_normalised: f64,
    /// EI on the sliding window ending with the step; `None` if no SMC pulse falls in it.
    pub error_index: Option<f64>,
    /// The env's reward for the step (`-beta - C f / 15 Hz`).
    pub reward: f64,
}

impl TimelineStep {
    /// The step the env reports in `info`, with whether stimulation was on and attacked.
    fn of(info: &DbsStepInfo, on: bool, attacked: bool, reward: f64) -> Self {
        Self {
            time_ms: info.time_ms,
            on,
            attacked,
            frequency_hz: info.frequency_hz,
            beta_normalised: info.beta_normalised,
            error_index: info.error_index,
            reward,
        }
    }
}

/// One time line's means over its switched-on part.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimelineSummary {
    /// Mean EI over the windows that lie wholly after switch-on (a window reaching back into
    /// the off period would mix in untreated behaviour); `None` if there are none.
    pub error_index: Option<f64>,
    pub beta_normalised: f64,
    pub frequency_hz: f64,
    pub reward: f64,
}

impl TimelineSummary {
    /// The summary of `steps`, switched on at `switch_on_ms`, whose EI windows are
    /// `ei_window_ms` long.
    pub fn of(steps: &[TimelineStep], switch_on_ms: f64, ei_window_ms: f64) -> Self {
        let on: Vec<&TimelineStep> = steps.iter().filter(|s| s.on).collect();
        let mean_of = |f: fn(&TimelineStep) -> f64| {
            real_results::stats::mean(&on.iter().map(|s| f(s)).collect::<Vec<_>>())
        };
        // Half a sample of slack for the rounding of step ends.
        let ei: Vec<f64> = on
            .iter()
            .filter(|s| s.time_ms - ei_window_ms >= switch_on_ms - 0.005)
            .filter_map(|s| s.error_index)
            .collect();
        Self {
            error_index: (!ei.is_empty()).then(|| real_results::stats::mean(&ei)),
            beta_normalised: mean_of(|s| s.beta_normalised),
            frequency_hz: mean_of(|s| s.frequency_hz),
            reward: mean_of(|s| s.reward),
        }
    }
}

/// One time line's summary, labelled by its seed and episode.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LabelledSummary {
    pub seed: u64,
    pub episode: usize,
    #[serde(flatten)]
    pub summary: TimelineSummary,
}

/// The time lines of one stimulation under one attacker, summarised after switch-on. Every
/// time line (seed and episode) is one evaluation sample; the mean EI is over the time lines
/// that have an EI window wholly after switch-on.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TimelineReport {
    pub stimulation: String,
    pub adversary: String,
    pub p: f64,
    pub off_ms: f64,
    pub on_ms: f64,
    pub ei_window_ms: f64,
    pub timelines: usize,
    /// `None` if no time line has an EI window with an SMC pulse after switch-on.
    pub error_index: Option<MeanSe>,
    pub beta_normalised: MeanSe,
    pub frequency_hz: MeanSe,
    pub reward: MeanSe,
    /// Each time line's means (left out of summary.json).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub per_timeline: Vec<LabelledSummary>,
}

impl TimelineReport {
    /// The report of `timelines` (per seed, per episode) of `stimulation` under `attacker`,
    /// labelled `label` (e.g. `trained`, or the folder a saved attacker came from); an
    /// unattacked report is labelled `none` with p = 0.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        stimulation: &str,
        attacker: Attacker,
        label: &str,
        p: f64,
        seeds: &[u64],
        timelines: &[Vec<Vec<TimelineStep>>],
        spec: &TimelineSpec,
        ei_window_ms: f64,
    ) -> Self {
        let mut per_timeline = Vec::new();
        for (&seed, episodes) in seeds.iter().zip(timelines) {
            for (episode, steps) in episodes.iter().enumerate() {
                per_timeline.push(LabelledSummary {
                    seed,
                    episode,
                    summary: TimelineSummary::of(steps, spec.off_ms, ei_window_ms),
                });
            }
        }
        let column = |f: fn(&TimelineSummary) -> f64| {
            let values: Vec<f64> = per_timeline.iter().map(|t| f(&t.summary)).collect();
            MeanSe::of(&values)
        };
        let ei: Vec<f64> = per_timeline
            .iter()
            .filter_map(|t| t.summary.error_index)
            .collect();
        let (adversary, p) = match attacker {
            Attacker::None => ("none".to_string(), 0.0),
            _ => (label.to_string(), p),
        };
        Self {
            stimulation: stimulation.into(),
            adversary,
            p,
            off_ms: spec.off_ms,
            on_ms: spec.on_ms,
            ei_window_ms,
            timelines: per_timeline.len(),
            error_index: (!ei.is_empty()).then(|| MeanSe::of(&ei)),
            beta_normalised: column(|s| s.beta_normalised),
            frequency_hz: column(|s| s.frequency_hz),
            reward: column(|s| s.reward),
            per_timeline,
        }
    }

    /// The file stem of its time lines ([`layout::timeline_stem`]).
    pub fn stem(&self) -> String {
        layout::timeline_stem(&self.stimulation, &self.adversary, self.p)
    }

    /// The report without the per-time-line rows, for summary.json.
    pub fn brief(&self) -> Self {
        Self {
            per_timeline: Vec::new(),
            ..self.clone()
        }
    }

    /// One line for a reader.
    pub fn line(&self) -> String {
        format!(
            "{}: after switch-on, over {} time lines: EI {}, P_beta {}, frequency {} Hz, \
             reward {}",
            self.stem(),
            self.timelines,
            self.error_index
                .map_or("none (no SMC pulse)".into(), |e| e.to_string()),
            self.beta_normalised,
            self.frequency_hz,
            self.reward
        )
    }
}

/// `duration_ms` as a whole number of `step_ms` steps, if it is one.
fn whole_steps(duration_ms: f64, step_ms: f64) -> Option<usize> {
    let steps = (duration_ms / step_ms).round();
    (duration_ms.is_finite() && steps >= 0.0 && (steps * step_ms - duration_ms).abs() < 1e-6)
        .then_some(steps as usize)
}

/// Records `spec.episodes` time lines per seed of `env`'s model under `stimulation`, with
/// `adversary` taking over with probability `p` while it is on. Returns the steps of every time line, per lane and episode.
/// A controller must have a lane per seed, and only a controller can be attacked.
fn check_stimulation(
    stimulation: &Stimulation,
    attacker: Attacker,
    lanes: usize,
) -> Result<(), RobustError> {
    if let Stimulation::Controller(agent) = stimulation
        && agent.lanes() != lanes
    {
        return Err(RobustError::LaneMismatch {
            agent: agent.lanes(),
            run: lanes,
        });
    }
    if attacker != Attacker::None && !matches!(stimulation, Stimulation::Controller(_)) {
        return Err(RobustError::InvalidConfig {
            key: "adversary".into(),
            message: "an attacker can only be tested against a trained controller".into(),
        });
    }
    Ok(())
}

pub fn dbs_timelines(
    mut stimulation: Stimulation,
    adversary: Adversary,
    env: &DbsVecEnv,
    seeds: &[u64],
    spec: &TimelineSpec,
    p: f64,
) -> Result<Vec<Vec<Vec<TimelineStep>>>, RobustError> {
    let attacker = adversary.attacker;
    let base = env.config();
    let (off_steps, on_steps) = spec.steps(base)?;
    check_stimulation(&stimulation, attacker, seeds.len())?;
    let config = DbsConfig {
        steps_per_episode: off_steps + on_steps,
        ..base.clone()
    };
    let mut envs = DbsVecEnv::new(&config, env.beta_reference(), seeds.len())?;
    envs.set_warmup_cache(env.warmup_cache().cloned());
    let mut env_seeds: Vec<_> = seeds.iter().map(|&s| stream(s, "timeline/env")).collect();
    let mut coins: Vec<_> = seeds.iter().map(|&s| stream(s, "timeline/coin")).collect();
    let mut random: Vec<_> = seeds
        .iter()
        .map(|&s| stream(s, "timeline/random-adversary"))
        .collect();
    let mut opponent = opponent(adversary, &mut random)?;
    let p = if attacker == Attacker::None { 0.0 } else { p };

    let (lanes, d) = (seeds.len(), config.history_len);
    let mut obs = vec![0.0; lanes * d];
    let (mut own, mut other) = (vec![0; lanes], vec![0; lanes]);
    let mut attacked = vec![false; lanes];
    let mut timelines = vec![Vec::with_capacity(spec.episodes); lanes];
    let mut frequencies_hz = vec![None; lanes];
    let mut lane_steps = vec![LaneStep::default(); lanes];
    for _ in 0..spec.episodes {
        let resets: Vec<(usize, Option<u64>)> = (0..lanes)
            .map(|lane| (lane, Some(env_seeds[lane].random::<u64>())))
            .collect();
        envs.reset(&resets)?;
        for lane in 0..lanes {
            obs[lane * d..(lane + 1) * d].copy_from_slice(envs.observation(lane));
        }
        let mut steps = vec![Vec::with_capacity(off_steps + on_steps); lanes];
        for t in 0..off_steps + on_steps {
            let on = t >= off_steps;
            if on {
                if let Stimulation::Controller(agent) = &mut stimulation {
                    agent.act_greedy(&obs, &mut own)?;
                }
                for (lane, coin) in coins.iter_mut().enumerate() {
                    attacked[lane] = p > 0.0 && coin.random::<f64>() < p;
                }
                opponent.act(&obs, &attacked, &mut other, real_env::N_FREQUENCIES)?;
            }
            for (lane, frequency_hz) in frequencies_hz.iter_mut().enumerate() {
                *frequency_hz = Some(match (&stimulation, on) {
                    (_, false) | (Stimulation::Off, true) => 0.0,
                    _ if attacked[lane] => action_frequency_hz(other[lane]),
                    (Stimulation::Constant(hz), true) => *hz,
                    (Stimulation::Controller(_), true) => action_frequency_hz(own[lane]),
                });
            }
            envs.step_hz(&frequencies_hz, &mut lane_steps)?;
            for (lane, steps) in steps.iter_mut().enumerate() {
                obs[lane * d..(lane + 1) * d].copy_from_slice(envs.observation(lane));
                steps.push(TimelineStep::of(
                    envs.info(lane),
                    on,
                    on && attacked[lane],
                    lane_steps[lane].reward,
                ));
            }
        }
        for (lane, steps) in steps.into_iter().enumerate() {
            timelines[lane].push(steps);
        }
    }
    Ok(timelines)
}
