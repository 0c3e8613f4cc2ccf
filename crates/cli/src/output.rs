//! Everything the `real` binary writes: atomic files, evals.csv, summary.json, attack.csv,
//! delays.csv and the Fig. 3 time lines.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use real_env::Actor;
use real_results::layout::{SUMMARY, attack_columns};
use real_robust::{
    Attacker, AttackerTraining, DelayRecord, EvalRecord, ExactAttack, LaneReport, TestOutcome,
    TimelineReport, TimelineStep, TrainingEpisode,
};
use serde::{Deserialize, Serialize};

use crate::config::RunConfig;

/// Every file the binary writes goes through it (temporary file, then rename).
pub use real_env::write_atomic;

/// Writes `value` to `path` in postcard, atomically, serialised straight into the file: held
/// in memory whole, the bytes of ten lanes' replays were a third of a run's peak RSS.
pub fn write_postcard<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    Ok(real_env::write_atomic_with(path, |w| {
        postcard::to_io(value, w)
            .map(drop)
            .map_err(std::io::Error::other)
    })?)
}

/// `env_step,grad_step,mean_return,return_0..return_{k-1}`, one row per evaluation.
pub fn evals_csv(evals: &[EvalRecord], metric_names: &[&str]) -> String {
    let mut out = String::from("env_step,grad_step,mean_return");
    for name in metric_names {
        let _ = write!(out, ",mean_{name}");
    }
    let episodes = evals.first().map_or(0, |e| e.returns.len());
    for i in 0..episodes {
        let _ = write!(out, ",return_{i}");
    }
    out.push('\n');
    for e in evals {
        let _ = write!(out, "{},{},{}", e.env_step, e.grad_step, e.mean_return());
        for m in &e.metrics {
            let _ = write!(out, ",{m}");
        }
        for r in &e.returns {
            let _ = write!(out, ",{r}");
        }
        out.push('\n');
    }
    out
}

/// Mean of the last `window` evaluation means (the run's score).
pub fn final_return(evals: &[EvalRecord], window: usize) -> f64 {
    let tail = &evals[evals.len().saturating_sub(window)..];
    tail.iter().map(EvalRecord::mean_return).sum::<f64>() / tail.len().max(1) as f64
}

/// What a run is: the first fields of every `summary.json`, finished or failed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunIdentity {
    pub name: String,
    pub algo: String,
    pub env: String,
    /// Chain length (N-Chain only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub n: Option<usize>,
    pub seed: u64,
}

impl RunIdentity {
    /// Seed `seed` of the run `config` describes.
    pub fn of(config: &RunConfig, seed: u64) -> Self {
        Self {
            name: config.name.clone(),
            algo: config.agent.algo.name().to_string(),
            env: config.env.label(),
            n: config.env.chain_length(),
            seed,
        }
    }
}

/// `summary.json` of one seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Summary {
    #[serde(flatten)]
    pub run: RunIdentity,
    pub backend: String,
    /// Seeds trained together in this process (their wall and CPU time are shared).
    pub lanes: usize,
    pub env_steps: u64,
    pub grad_steps: u64,
    pub wall_s: f64,
    pub cpu_s: f64,
    /// Env steps of this seed per wall second.
    pub env_steps_per_s: f64,
    /// Env steps of all lanes per CPU second of the process.
    pub env_steps_per_cpu_s: f64,
    pub final_return: f64,
    pub peak_rss_mb: f64,
    /// Algorithm 1 and delayed-feedback counts (zero for standard training).
    #[serde(flatten)]
    pub training: LaneReport,
    /// The attack test (runs with a `[robust]` section): one entry per attacker.
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub attack: Vec<AttackSummary>,
    /// How the attack test's attacker trained (runs with an attack budget).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub attacker: Option<AttackerReport>,
    /// The attack test's exact values, where the env has an oracle (N-Chain).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub exact: Option<ExactAttack>,
    /// DBS runs: the Fig. 3 time lines of the final controller, unattacked and (with an
    /// attack test) under the trained attacker.
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub timeline: Vec<TimelineReport>,
}

/// How one seed's attacker trained (its curve is attacker-evals.csv).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttackerReport {
    /// Env steps it trained.
    pub env_steps: u64,
    /// The env step of its best evaluation, whose networks the attack test used.
    pub best_env_step: u64,
    /// Stopped because its damage stopped growing (`false`: it reached the cap).
    pub converged: bool,
    /// The protagonist's mean return on the attacker's evaluation episodes under the best
    /// constant attacker, which the attacker had to reach before it could stop (runs with
    /// `robust.constant_attackers`).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub target_return: Option<f64>,
    /// Its best evaluation reached that target.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub reached_target: Option<bool>,
}

impl From<&AttackerTraining> for AttackerReport {
    fn from(t: &AttackerTraining) -> Self {
        let best = t
            .evals
            .iter()
            .find(|e| e.env_step == t.best_env_step)
            .map(|e| e.mean_return);
        Self {
            env_steps: t.env_steps,
            best_env_step: t.best_env_step,
            converged: t.converged,
            target_return: t.target_return,
            reached_target: t
                .target_return
                .zip(best)
                .map(|(target, best)| best <= target),
        }
    }
}

/// attacker-evals.csv: `env_step,mean_return,std_err,improved`, one row per evaluation of
/// one seed's attacker while it trained.
pub fn attacker_evals_csv(training: &AttackerTraining) -> String {
    let mut out = String::from("env_step,mean_return,std_err,improved\n");
    for e in &training.evals {
        let _ = writeln!(
            out,
            "{},{},{},{}",
            e.env_step, e.mean_return, e.std_err, e.improved
        );
    }
    out
}

/// Why a run stopped before its end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunFailure {
    /// `"diverged"`: training produced a non-finite value.
    pub kind: String,
    /// The whole message, as `real train` printed it.
    pub message: String,
    /// Whose training failed: `protagonist` or `adversary` (REAL's, or the attacker's).
    pub learner: String,
    /// The learner's env step at which it was found.
    pub env_step: u64,
    /// The seed whose lane failed, if it is known.
    pub seed: Option<u64>,
    /// What was non-finite (`TD loss`, `parameters`).
    pub quantity: String,
}

/// `summary.json` of a seed whose run failed: what it is, and why it stopped. Its evals.csv
/// and the last checkpoint are the ones written before the failure.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FailedSummary {
    #[serde(flatten)]
    pub run: RunIdentity,
    pub failure: RunFailure,
}

/// A seed's summary.json, finished or failed.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
pub enum SeedSummary {
    Finished(Box<Summary>),
    Failed(Box<FailedSummary>),
}

impl SeedSummary {
    /// Reads `dir/summary.json`; `None` if there is none or it is not a summary.
    pub fn read(dir: &Path) -> Option<Self> {
        let text = std::fs::read_to_string(dir.join(SUMMARY)).ok()?;
        serde_json::from_str(&text).ok()
    }
}

/// The protagonist's test return under one attacker.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AttackSummary {
    pub attacker: String,
    pub p: f64,
    pub episodes: usize,
    pub mean_return: f64,
    pub std_err: f64,
}

impl From<&TestOutcome> for AttackSummary {
    fn from(o: &TestOutcome) -> Self {
        Self {
            attacker: o.attacker.name().to_string(),
            p: o.p,
            episodes: o.returns.len(),
            mean_return: o.mean_return(),
            std_err: o.std_err(),
        }
    }
}

/// `seed,attacker,p,episodes,mean_return,std_err`: one row per seed and attacker.
pub fn outcomes_csv(seeds: &[u64], per_lane: &[Vec<TestOutcome>]) -> String {
    let mut out = String::from("seed,attacker,p,episodes,mean_return,std_err\n");
    for (seed, outcomes) in seeds.iter().zip(per_lane) {
        for o in outcomes {
            let s = AttackSummary::from(o);
            let _ = writeln!(
                out,
                "{seed},{},{},{},{},{}",
                s.attacker, s.p, s.episodes, s.mean_return, s.std_err
            );
        }
    }
    out
}

/// attack.csv: one row per seed, `seed,p,episodes`, then each attacker's mean test return
/// and its standard error, then (where the env has an oracle) the exact values and the
/// trained attacker's share of the best response's damage (empty where undefined).
pub fn attack_csv(
    seeds: &[u64],
    per_lane: &[Vec<TestOutcome>],
    exact: Option<&[ExactAttack]>,
) -> String {
    let attackers: Vec<Attacker> = per_lane
        .first()
        .map(|outcomes| outcomes.iter().map(|o| o.attacker).collect())
        .unwrap_or_default();
    let mut out = String::from("seed,p,episodes");
    for a in &attackers {
        let name = a.name();
        let _ = write!(
            out,
            ",{},{}",
            attack_columns::mean_return(&name),
            attack_columns::std_err(&name)
        );
    }
    if exact.is_some() {
        for name in attack_columns::EXACT {
            let _ = write!(out, ",{name}");
        }
        let _ = write!(out, ",{}", attack_columns::DAMAGE_RATIO);
    }
    out.push('\n');
    let cell = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
    for (lane, (seed, outcomes)) in seeds.iter().zip(per_lane).enumerate() {
        let attacked = outcomes.iter().find(|o| o.attacker != Attacker::None);
        let p = attacked.map_or(0.0, |o| o.p);
        let episodes = outcomes.first().map_or(0, |o| o.returns.len());
        let _ = write!(out, "{seed},{p},{episodes}");
        for o in outcomes {
            let _ = write!(out, ",{},{}", o.mean_return(), o.std_err());
        }
        if let Some(e) = exact.and_then(|e| e.get(lane)) {
            let _ = write!(
                out,
                ",{},{},{},{},{}",
                e.unattacked_return,
                e.best_response_return,
                cell(e.trained_attacker_return),
                e.robust_optimum_return,
                cell(e.damage_ratio())
            );
        }
        out.push('\n');
    }
    out
}

/// `learner,episode,delay`: the realised delays of one seed.
pub fn delays_csv(log: &[(Actor, DelayRecord)]) -> String {
    let mut out = String::from("learner,episode,delay\n");
    for (actor, record) in log {
        let _ = writeln!(out, "{},{},{}", actor.name(), record.episode, record.delay);
    }
    out
}

/// `episodes.csv`: one row per training episode of the protagonist.
pub fn episodes_csv(episodes: &[TrainingEpisode]) -> String {
    let mut out = String::from("env_step,return,length\n");
    for e in episodes {
        let _ = writeln!(out, "{},{},{}", e.env_step, e.episode_return, e.length);
    }
    out
}

/// CPU seconds and peak resident memory (MB) of this process.
pub fn process_usage() -> (f64, f64) {
    real_results::stable::usage(libc::RUSAGE_SELF)
}

/// Writes `<stem>.csv` (the steps of `timelines`, per seed and episode) and `<stem>.json`
/// (`report`) into `dir`.
pub fn write_timelines(
    dir: &Path,
    report: &TimelineReport,
    seeds: &[u64],
    timelines: &[Vec<Vec<TimelineStep>>],
) -> Result<()> {
    let stem = report.stem();
    write_atomic(
        &dir.join(format!("{stem}.csv")),
        timeline_csv(seeds, timelines).as_bytes(),
    )?;
    let json = serde_json::to_string_pretty(report)? + "\n";
    Ok(write_atomic(
        &dir.join(format!("{stem}.json")),
        json.as_bytes(),
    )?)
}

/// `seed,episode,time_ms,on,attacked,frequency_hz,beta_normalised,error_index,reward`: one
/// row per control step (error_index empty where no SMC pulse fell in the window).
fn timeline_csv(seeds: &[u64], timelines: &[Vec<Vec<TimelineStep>>]) -> String {
    let mut out = String::from(
        "seed,episode,time_ms,on,attacked,frequency_hz,beta_normalised,error_index,reward\n",
    );
    for (seed, episodes) in seeds.iter().zip(timelines) {
        for (episode, steps) in episodes.iter().enumerate() {
            for s in steps {
                let ei = s.error_index.map_or(String::new(), |e| e.to_string());
                let _ = writeln!(
                    out,
                    "{seed},{episode},{},{},{},{},{},{ei},{}",
                    s.time_ms,
                    u8::from(s.on),
                    u8::from(s.attacked),
                    s.frequency_hz,
                    s.beta_normalised,
                    s.reward
                );
            }
        }
    }
    out
}
