//! Everything the `real` binary writes: atomic files, evals.csv, summary.json, checkpoints.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use real_env::Actor;
use real_robust::{DelayRecord, EvalRecord, LaneReport, TestOutcome};
use serde::{Deserialize, Serialize};

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so a
/// crash never leaves a half-written file and never destroys the previous version.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create folder {}", dir.display()))?;
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let tmp: PathBuf = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let mut file =
        std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    file.write_all(bytes)
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    file.sync_all()
        .with_context(|| format!("cannot sync {}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("cannot move {} into place", path.display()))?;
    Ok(())
}

/// `env_step,grad_step,mean_return,return_0..return_{k-1}`, one row per evaluation.
pub fn evals_csv(evals: &[EvalRecord]) -> String {
    let mut out = String::from("env_step,grad_step,mean_return");
    let episodes = evals.first().map_or(0, |e| e.returns.len());
    for i in 0..episodes {
        let _ = write!(out, ",return_{i}");
    }
    out.push('\n');
    for e in evals {
        let _ = write!(out, "{},{},{}", e.env_step, e.grad_step, e.mean_return());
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

/// `summary.json` of one seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Summary {
    pub name: String,
    pub algo: String,
    pub env: String,
    /// Chain length (N-Chain only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub n: Option<usize>,
    pub seed: u64,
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
    /// DBS runs: the Fig. 3 time lines of the final controller, unattacked and (with an
    /// attack test) under the trained attacker.
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub timeline: Vec<crate::timeline::TimelineReport>,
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

/// `learner,episode,delay`: the realised delays of one seed.
pub fn delays_csv(log: &[(Actor, DelayRecord)]) -> String {
    let mut out = String::from("learner,episode,delay\n");
    for (actor, record) in log {
        let learner = match actor {
            Actor::Protagonist => "protagonist",
            Actor::Adversary => "adversary",
        };
        let _ = writeln!(out, "{learner},{},{}", record.episode, record.delay);
    }
    out
}

/// CPU seconds and peak resident memory of this process.
pub fn process_usage() -> (f64, f64) {
    // SAFETY: getrusage writes into the zeroed struct we own.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let ok = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) } == 0;
    if !ok {
        return (f64::NAN, f64::NAN);
    }
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    let cpu = secs(usage.ru_utime) + secs(usage.ru_stime);
    // ru_maxrss is in kilobytes on Linux.
    (cpu, usage.ru_maxrss as f64 / 1024.0)
}
