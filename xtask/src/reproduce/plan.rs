//! The sweeps a reproduction queues: stage 1 (everything that depends on nothing else) and
//! each strategy's stage 2 (REAL on DBS at its chosen C), written as `real sweep` plans.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::experiments::{FIG1_SETTINGS, Only, fig1_sweep};
use crate::fig3::{chosen_cost, real_sweep, tuning_sweep};
use crate::tables::{ADVERSARIAL_TRAINING, CHAIN_LENGTH, DELAY_LAMBDA, STIMULATION_COST};
use crate::{FIG1_ALGOS, FIG3_ALGOS, repo};

use super::scale::Scale;

/// One `[[sweep]]` of a plan.
pub(super) struct SweepSpec {
    pub(super) config: String,
    pub(super) grid: Vec<String>,
    pub(super) set: Vec<String>,
    pub(super) seeds: String,
    pub(super) out: PathBuf,
    /// The queue starts jobs of higher priority first ([`Priority`]).
    pub(super) priority: Priority,
    /// At most this many seeds of a combination per process (`real sweep`'s
    /// `seeds_per_run`; none: all at once).
    pub(super) seeds_per_run: Option<usize>,
}

/// Seeds per process of the DBS sweeps: a 10-seed DBS combination with its attack tests is
/// hours of one core, so it runs as two processes, each of which a machine's session can
/// finish (and `records` keep) on its own.
const DBS_SEEDS_PER_RUN: usize = 5;

/// The queue's order of the experiments: longest jobs first, so that the queue does not end
/// on one long job with the other cores idle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Priority {
    /// N-Chain runs: minutes each.
    NChain = 0,
    /// DBS C tuning: the longest runs of stage 1, and each strategy's stage 2 waits for its.
    DbsTuning = 1,
    /// REAL on DBS: twice a standard DBS run.
    DbsReal = 2,
}

impl SweepSpec {
    pub(super) fn toml(&self) -> String {
        let quote = |s: &str| format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""));
        let list = |v: &[String]| {
            let items: Vec<String> = v.iter().map(|s| quote(s)).collect();
            format!("[{}]", items.join(", "))
        };
        let per_run = self
            .seeds_per_run
            .map_or(String::new(), |n| format!("seeds_per_run = {n}\n"));
        format!(
            "[[sweep]]\nconfig = {}\ngrid = {}\nset = {}\nseeds = {}\nout = {}\npriority = {}\n{per_run}\n",
            quote(&self.config),
            list(&self.grid),
            list(&self.set),
            quote(&self.seeds),
            quote(&self.out.display().to_string()),
            self.priority as i64
        )
    }
}

pub(super) fn configs(rel: &str) -> String {
    repo().join("configs").join(rel).display().to_string()
}

/// Stage 1: Fig. 1 (a-c), the DBS C-tuning runs (standard training, attack test and time
/// lines), and the delay experiment.
pub(super) fn stage1(scale: &Scale, only: Option<Only>, sweeps: &Path) -> Vec<SweepSpec> {
    let wants = |o: Only| match only {
        None => !matches!(o, Only::Fig1P01 | Only::Fig3Potential),
        Some(x) => x == o,
    };
    let owned = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<String>>();
    let ns: Vec<String> = scale.ns.iter().map(usize::to_string).collect();
    let mut specs = Vec::new();
    for (prefix, p, experiment) in FIG1_SETTINGS {
        if !wants(experiment) {
            continue;
        }
        for algo in FIG1_ALGOS {
            for (setting, adversarial) in [("b", false), ("c", true)] {
                let mut set = owned(&scale.nchain_set);
                if !adversarial {
                    set.push(format!("{ADVERSARIAL_TRAINING}=false"));
                }
                if let Some(p) = p {
                    set.push(format!("robust.p={p}"));
                }
                specs.push(SweepSpec {
                    config: configs(&format!("nchain/real-{algo}.toml")),
                    grid: vec![format!("{CHAIN_LENGTH}={}", ns.join(","))],
                    set,
                    seeds: scale.nchain_seeds(algo, adversarial),
                    out: sweeps.join(fig1_sweep(prefix, setting, algo)),
                    priority: Priority::NChain,
                    seeds_per_run: None,
                });
            }
        }
    }
    if wants(Only::Fig3) {
        for algo in FIG3_ALGOS {
            let mut set = owned(&scale.dbs_set);
            set.push(format!("{ADVERSARIAL_TRAINING}=false"));
            specs.push(SweepSpec {
                config: configs(&format!("dbs/real-{algo}.toml")),
                grid: vec![format!("{STIMULATION_COST}={}", scale.costs)],
                set,
                seeds: scale.dbs_seeds(false),
                out: tuning_sweep(sweeps, algo),
                priority: Priority::DbsTuning,
                seeds_per_run: Some(DBS_SEEDS_PER_RUN),
            });
        }
    }
    if wants(Only::Delay) {
        for (name, config, real) in [
            ("delay-lmcdqn", "nchain/delay-lmcdqn-poisson.toml", false),
            ("delay-real-lmcdqn", "nchain/delay-real-lmcdqn.toml", true),
        ] {
            let mut set = owned(&scale.nchain_set);
            set.push(format!("{CHAIN_LENGTH}={}", scale.delay_n));
            if !real {
                // Only REAL configs have an attack test to shorten.
                set.retain(|s| !s.starts_with("robust."));
            }
            specs.push(SweepSpec {
                config: configs(config),
                grid: vec![format!("{DELAY_LAMBDA}={}", scale.lambdas)],
                set,
                seeds: scale.delay_seeds(real),
                out: sweeps.join(name),
                priority: Priority::NChain,
                seeds_per_run: None,
            });
        }
    }
    specs
}

/// Stage 2 of `algo`: REAL on the DBS gym at its chosen C (none while no C is tuned).
pub(super) fn stage2(scale: &Scale, sweeps: &Path, algo: &str) -> Result<Option<SweepSpec>> {
    let Some(cost) = chosen_cost(sweeps, algo, &scale.protocol)? else {
        return Ok(None);
    };
    let mut set: Vec<String> = scale.dbs_set.iter().map(|s| s.to_string()).collect();
    set.push(format!("{STIMULATION_COST}={cost}"));
    Ok(Some(SweepSpec {
        config: configs(&format!("dbs/real-{algo}.toml")),
        // One combination, whose folder `fig3::fig3_table` reads.
        grid: vec![format!("{ADVERSARIAL_TRAINING}=true")],
        set,
        seeds: scale.dbs_seeds(true),
        out: real_sweep(sweeps, algo),
        priority: Priority::DbsReal,
        seeds_per_run: Some(DBS_SEEDS_PER_RUN),
    }))
}

/// Writes `specs` as `<results>/plan-<name>.toml`; returns its path.
pub(super) fn write_plan(results: &Path, name: &str, specs: &[SweepSpec]) -> Result<PathBuf> {
    let plan: String = specs.iter().map(SweepSpec::toml).collect();
    let path = results.join(format!("plan-{name}.toml"));
    let tmp = results.join(format!(".plan-{name}.toml.tmp"));
    std::fs::create_dir_all(results)?;
    std::fs::write(&tmp, plan).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, &path)
        .with_context(|| format!("cannot move {} into place", path.display()))?;
    Ok(path)
}
