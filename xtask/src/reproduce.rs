//! `cargo xtask reproduce-figures`: every experiment of the paper through the `real`
//! binary, then the tables, the figures and `README.md` of the results folder.
//!
//! The experiments run as one `real sweep --plan` queue (`--jobs` processes at once, with an
//! overall progress bar and one per job; finished runs are skipped and interrupted ones
//! resume). Stage 1 holds everything that depends on nothing else; stage 2 is REAL on the DBS
//! gym at the stimulation cost C that stage 1 chose per strategy. A strategy's stage-2 sweep
//! joins the same queue (`--plans-from-stdin`) as soon as `real sweep` reports its C-tuning
//! table written, so it does not wait for the rest of stage 1; the queue starts the longest
//! jobs first (sweep `priority`: REAL on DBS, then the C tuning, then N-Chain), so the last
//! jobs to end are short ones. Each invocation adds its wall and CPU time to the results'
//! [`crate::ledger`].
//!
//! With `--executor slurm` the same queue runs as SLURM job arrays (`real sweep --executor
//! slurm`): stage 1 is one array, and each strategy's stage 2 is an array of its own,
//! submitted when its C-tuning table is written, i.e. when that sweep's tasks have ended.
//! A `--dependency=afterok` submission at the start cannot replace this: stage 2's runs
//! depend on which C the tuning table chooses, and `afterok` would also hold stage 2 back
//! for good when any tuning task failed, where a table with the other C values serves.

use std::fmt::Write as _;
use std::io::{BufRead, BufReader, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::SystemTime;

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use real_results::layout::{RUNS, SUMMARY, TABLE, TABLE_WRITTEN};

use crate::experiments::{FIG1_SETTINGS, FIG3_READINGS, Only, fig1_sweep};
use crate::fig3::{chosen_cost, real_sweep, tuning_sweep};
use crate::ledger::{self, Entry, Invocation};
use crate::protocol::{Protocol, Seeds};
use crate::tables::{ADVERSARIAL_TRAINING, CHAIN_LENGTH, DELAY_LAMBDA, STIMULATION_COST};
use crate::{FIG1_ALGOS, FIG3_ALGOS, plots, real_binary, render_figures, repo};

/// The scale of a reproduction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Profile {
    /// The same pipeline on a reduced scale, in minutes: short chains, 2 seeds, few steps,
    /// into results/quick/.
    Quick,
    /// The paper's scale: 10 seeds, N in {25, 50, 75}, every strategy, into results/.
    Full,
}

/// What a profile runs.
pub struct Scale {
    /// Where the sweeps, tables, figures and README go, relative to the repository.
    pub results: &'static str,
    pub ns: Vec<usize>,
    /// Training seeds per arm: every N-Chain cell, the headline strategy's cells
    /// ([`Seeds::headline_algo`]), every DBS controller (batched in one process per C), every
    /// delay; where each arm's seeds start comes from the protocol.
    pub arm_seeds: ArmSeeds,
    pub first_seeds: Seeds,
    /// Extra overrides of every N-Chain run.
    pub nchain_set: Vec<&'static str>,
    /// Extra overrides of every DBS run.
    pub dbs_set: Vec<&'static str>,
    pub costs: &'static str,
    pub lambdas: &'static str,
    pub delay_n: usize,
    /// The arguments of `real dbs-landscape` (its test networks and time lines).
    pub landscape: Vec<&'static str>,
    /// The protocol the scale's seeds come from, whose rules stage 2 chooses C by.
    pub protocol: Protocol,
}

/// Seeds per arm.
pub struct ArmSeeds {
    pub nchain: u64,
    pub nchain_headline: u64,
    pub dbs: u64,
    pub delay: u64,
}

impl Scale {
    /// The seeds of the N-Chain arm of `algo`, standard or REAL training.
    fn nchain_seeds(&self, algo: &str, real: bool) -> String {
        let n = match algo == self.first_seeds.headline_algo {
            true => self.arm_seeds.nchain_headline,
            false => self.arm_seeds.nchain,
        };
        Seeds::range(self.first(real), n)
    }

    /// The seeds of a DBS controller arm, standard or REAL training.
    fn dbs_seeds(&self, real: bool) -> String {
        Seeds::range(self.first(real), self.arm_seeds.dbs)
    }

    /// The seeds of a delay arm, standard or REAL training.
    fn delay_seeds(&self, real: bool) -> String {
        let first = match real {
            true => self.first_seeds.delay_real_first,
            false => self.first_seeds.delay_standard_first,
        };
        Seeds::range(first, self.arm_seeds.delay)
    }

    fn first(&self, real: bool) -> u64 {
        match real {
            true => self.first_seeds.real_first,
            false => self.first_seeds.standard_first,
        }
    }
}

impl Profile {
    /// The scale of the profile; the full profile's seeds per arm are the protocol's, the
    /// quick profile's two per arm (a smoke test of the pipeline, no evidence either way).
    pub fn scale(self, protocol: &Protocol) -> Scale {
        let seeds = &protocol.seeds;
        match self {
            Profile::Full => Scale {
                results: "results",
                ns: vec![25, 50, 75],
                arm_seeds: ArmSeeds {
                    nchain: seeds.nchain,
                    nchain_headline: seeds.nchain_headline,
                    dbs: seeds.dbs,
                    delay: seeds.delay,
                },
                first_seeds: seeds.clone(),
                nchain_set: vec![],
                dbs_set: vec![],
                costs: "0.09,0.13,0.17",
                lambdas: "1,2,5,10",
                delay_n: 25,
                // 10 test networks, one time line each, simulated as one batch; the config's
                // time lines (4000 ms off, 6000 ms on).
                landscape: vec!["--seeds", "1..10", "--episodes", "1"],
                protocol: protocol.clone(),
            },
            Profile::Quick => Scale {
                results: "results/quick",
                ns: vec![5, 8],
                // Two DBS seeds, so that the statistics over training seeds run; each with
                // one test network (`timeline.episodes=1` below).
                arm_seeds: ArmSeeds {
                    nchain: 2,
                    nchain_headline: 2,
                    dbs: 2,
                    delay: 2,
                },
                first_seeds: seeds.clone(),
                nchain_set: vec![
                    "train.env_steps=2000",
                    "train.eval_every=500",
                    "train.eval_episodes=5",
                    "train.final_window=2",
                    "robust.attack_env_steps=500",
                    "robust.attack_eval_every=250",
                    "robust.attack_eval_episodes=10",
                    "robust.test_episodes=10",
                ],
                dbs_set: vec![
                    "train.env_steps=200",
                    "train.eval_every=200",
                    "train.eval_episodes=1",
                    "train.final_window=1",
                    "env.steps_per_episode=20",
                    "agent.random_steps=100",
                    "agent.learning_starts=100",
                    "robust.attack_env_steps=100",
                    "robust.attack_eval_every=50",
                    "robust.attack_eval_episodes=1",
                    "robust.test_episodes=1",
                    "robust.episodes_per_phase=2",
                    "timeline.episodes=1",
                ],
                costs: "0.09,0.17",
                lambdas: "1,5",
                delay_n: 5,
                landscape: vec![
                    "--seeds",
                    "1..2",
                    "--episodes",
                    "1",
                    "--set",
                    "timeline.off_ms=1500",
                    "--set",
                    "timeline.on_ms=1500",
                ],
                protocol: protocol.clone(),
            },
        }
    }
}

/// Where the runs of the sweeps go: `real sweep`'s `--executor`, and for SLURM the options of
/// its arrays (`real sweep`'s `--partition`, `--time` and `--cpus-per-task` are shorthands
/// for three of them).
#[derive(clap::Args, Debug, Clone)]
pub struct ExecutorArgs {
    /// `local`: processes on this machine, `--jobs` at once; `slurm`: SLURM job arrays,
    /// `--jobs` tasks running at once if given (README: "On a SLURM cluster").
    #[arg(long, default_value = "local", value_parser = ["local", "slurm"])]
    executor: String,
    /// With `--executor slurm`: an `sbatch` option of every array (repeatable), e.g.
    /// `--sbatch-arg=--partition=long --sbatch-arg=--time=04:00:00`.
    #[arg(long = "sbatch-arg", value_name = "ARG", allow_hyphen_values = true)]
    sbatch_args: Vec<String>,
}

impl ExecutorArgs {
    /// The arguments of `real sweep` that say where its runs go, `jobs` at once if given
    /// (the local executor's default: the number of cores).
    fn sweep_args(&self, jobs: Option<usize>) -> Vec<String> {
        let local = self.executor == "local";
        let jobs = match (jobs, local) {
            (Some(j), _) => Some(j.max(1)),
            (None, true) => Some(std::thread::available_parallelism().map_or(1, |n| n.get())),
            (None, false) => None,
        };
        let mut out = vec![format!("--executor={}", self.executor)];
        out.extend(jobs.map(|j| format!("--jobs={j}")));
        out.extend(self.sbatch_args.iter().map(|a| format!("--sbatch-arg={a}")));
        out
    }
}

/// One `[[sweep]]` of a plan.
struct SweepSpec {
    config: String,
    grid: Vec<String>,
    set: Vec<String>,
    seeds: String,
    out: PathBuf,
    /// The queue starts jobs of higher priority first ([`Priority`]).
    priority: Priority,
}

/// The queue's order of the experiments: longest jobs first, so that the queue does not end
/// on one long job with the other cores idle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Priority {
    /// N-Chain runs: minutes each.
    NChain = 0,
    /// DBS C tuning: the longest runs of stage 1, and each strategy's stage 2 waits for its.
    DbsTuning = 1,
    /// REAL on DBS: twice a standard DBS run.
    DbsReal = 2,
}

impl SweepSpec {
    fn toml(&self) -> String {
        let quote = |s: &str| format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""));
        let list = |v: &[String]| {
            let items: Vec<String> = v.iter().map(|s| quote(s)).collect();
            format!("[{}]", items.join(", "))
        };
        format!(
            "[[sweep]]\nconfig = {}\ngrid = {}\nset = {}\nseeds = {}\nout = {}\npriority = {}\n\n",
            quote(&self.config),
            list(&self.grid),
            list(&self.set),
            quote(&self.seeds),
            quote(&self.out.display().to_string()),
            self.priority as i64
        )
    }
}

fn configs(rel: &str) -> String {
    repo().join("configs").join(rel).display().to_string()
}

/// Stage 1: Fig. 1 (a-c), the DBS C-tuning runs (standard training, attack test and time
/// lines), and the delay experiment.
fn stage1(scale: &Scale, only: Option<Only>, sweeps: &Path) -> Vec<SweepSpec> {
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
            });
        }
    }
    specs
}

/// Stage 2 of `algo`: REAL on the DBS gym at its chosen C (none while no C is tuned).
fn stage2(scale: &Scale, sweeps: &Path, algo: &str) -> Result<Option<SweepSpec>> {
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
    }))
}

/// Writes `specs` as `<results>/plan-<name>.toml`; returns its path.
fn write_plan(results: &Path, name: &str, specs: &[SweepSpec]) -> Result<PathBuf> {
    let plan: String = specs.iter().map(SweepSpec::toml).collect();
    let path = results.join(format!("plan-{name}.toml"));
    let tmp = results.join(format!(".plan-{name}.toml.tmp"));
    std::fs::create_dir_all(results)?;
    std::fs::write(&tmp, plan).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, &path)
        .with_context(|| format!("cannot move {} into place", path.display()))?;
    Ok(path)
}

/// Runs `stage1` as one `real sweep` queue (`executor`: the arguments saying where its runs
/// go), and for each strategy of `fig3_algos`, as soon as the queue reports its C-tuning
/// table written, queues its stage 2 on the same queue; brings the `invocation`'s ledger row
/// up to date whenever a sweep ends and at least every [`LEDGER_EVERY`], so that a killed
/// invocation leaves its time up to then. Returns whether every combination completed.
fn run_sweeps(
    real: &Path,
    results: &Path,
    scale: &Scale,
    stage1: &[SweepSpec],
    fig3_algos: &[&str],
    executor: &[String],
    invocation: &mut Invocation,
) -> Result<bool> {
    if stage1.is_empty() {
        return Ok(true);
    }
    let plan = write_plan(results, "stage1", stage1)?;
    eprintln!("stage 1: {} sweeps ({})", stage1.len(), plan.display());
    let sweeps = results.join("sweeps");
    // The C-tuning tables whose stage 2 is still to queue.
    let mut waiting: Vec<(&str, PathBuf)> = fig3_algos
        .iter()
        .map(|&algo| (algo, tuning_sweep(&sweeps, algo).join(TABLE)))
        .collect();
    let mut command = Command::new(real);
    command
        .arg("sweep")
        .args(executor)
        .arg("--plan")
        .arg(&plan)
        .current_dir(repo())
        .stdout(Stdio::piped());
    if !waiting.is_empty() {
        command.arg("--plans-from-stdin").stdin(Stdio::piped());
    }
    let mut child = command.spawn().context("cannot start `real sweep`")?;
    let mut stdin = child.stdin.take();
    let stdout = child.stdout.take().expect("stdout is piped");
    // The sweep's lines arrive through a channel, so that the ledger is also brought up to
    // date while no line comes (a DBS run can take twenty minutes).
    let (lines_tx, lines) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            if lines_tx.send(line).is_err() {
                break;
            }
        }
    });
    let sweep = child.id();
    // This process's CPU time and the sweep's, with its running training runs.
    let cpu_so_far = || ledger::cpu_s() + ledger::tree_cpu_s(sweep);
    loop {
        let line = match lines.recv_timeout(LEDGER_EVERY) {
            Ok(line) => line.context("cannot read the output of `real sweep`")?,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                invocation.update(cpu_so_far(), false)?;
                continue;
            }
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        };
        println!("{line}");
        let Some(table) = line.strip_prefix(TABLE_WRITTEN) else {
            continue;
        };
        invocation.update(cpu_so_far(), false)?;
        let Some(i) = waiting.iter().position(|(_, t)| t == Path::new(table)) else {
            continue;
        };
        let (algo, _) = waiting.remove(i);
        match stage2(scale, &sweeps, algo)? {
            Some(spec) => {
                let plan = write_plan(results, &format!("stage2-{algo}"), &[spec])?;
                eprintln!("stage 2 of {algo}: queued ({})", plan.display());
                if let Some(stdin) = stdin.as_mut() {
                    writeln!(stdin, "{}", plan.display())
                        .context("cannot queue stage 2 on `real sweep`")?;
                }
            }
            None => eprintln!("{algo}: no C-tuning run completed, so no REAL run"),
        }
        if waiting.is_empty() {
            // Closing stdin lets the queue end when its jobs do.
            stdin = None;
        }
    }
    drop(stdin);
    let status = child.wait().context("cannot wait for `real sweep`")?;
    Ok(status.success())
}

/// How often a running invocation rewrites its ledger row at least.
const LEDGER_EVERY: std::time::Duration = std::time::Duration::from_secs(60);

pub fn reproduce(
    profile: Profile,
    jobs: Option<usize>,
    only: Option<Only>,
    executor: &ExecutorArgs,
) -> Result<()> {
    let root = repo();
    let protocol = Protocol::load(&root)?;
    let mut scale = profile.scale(&protocol);
    let reading = FIG3_READINGS.iter().find(|r| Some(r.0) == only);
    let results = match reading {
        Some((_, folder, set, _)) => {
            scale.dbs_set.extend_from_slice(set);
            root.join(scale.results).join(folder)
        }
        None => root.join(scale.results),
    };
    let sweeps = results.join("sweeps");
    let name = |v: Option<clap::builder::PossibleValue>| {
        v.map_or(String::new(), |v| v.get_name().to_string())
    };
    let mut invocation = Invocation::start(
        &results,
        Entry {
            commit: commit(),
            profile: name(profile.to_possible_value()),
            only: name(only.and_then(|o| o.to_possible_value())),
            started: ledger::iso8601(SystemTime::now()),
            wall_s: 0.0,
            cpu_s: 0.0,
            fresh: recorded_runs(&sweeps).summaries == 0,
            ended: false,
        },
    )?;
    // A reading's folder holds its Fig. 3 and nothing else.
    let only = match reading {
        Some(_) => Some(Only::Fig3),
        None => only,
    };
    let real = real_binary(&root, &[])?;
    let fig3_algos: &[&str] = match only.is_none_or(|o| o == Only::Fig3) {
        true => &FIG3_ALGOS,
        false => &[],
    };
    // The landscape runs beside the sweeps: one process, a few CPU-minutes.
    let landscape = match only.is_none_or(|o| o == Only::Landscape) {
        true => Some(crate::landscape::start(
            &real,
            &root,
            &results,
            &scale.landscape,
        )?),
        false => None,
    };
    let complete = run_sweeps(
        &real,
        &results,
        &scale,
        &stage1(&scale, only, &sweeps),
        fig3_algos,
        &executor.sweep_args(jobs),
        &mut invocation,
    )?;
    if let Some(landscape) = landscape {
        landscape.finish()?;
    }
    let figures = render_figures(&results, &scale.ns)?;
    let entries = invocation.update(ledger::cpu_s(), true)?;
    let invocations = ledger::current(&entries);
    let claims = match reading {
        Some((_, _, _, description)) => {
            crate::claims::reading_sentences(&results, description, &protocol)?
        }
        None => crate::claims::sentences(&results, scale.delay_n, &protocol)?,
    };
    let protocol_change = crate::protocol::last_change(&root);
    write_readme(
        &results,
        profile,
        &figures,
        invocations,
        &claims,
        protocol_change.as_ref(),
    )?;
    eprintln!(
        "reproduction took {:.0} s; figures in {}",
        invocations.last().map_or(0.0, |e| e.wall_s),
        results.join("figures").display()
    );
    if !complete {
        bail!(
            "some runs did not complete: see the status column of the tables under {}",
            sweeps.display()
        );
    }
    Ok(())
}

/// The commit the runs were made with (`unknown` outside git).
fn commit() -> String {
    Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .current_dir(repo())
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map_or("unknown".into(), |o| {
            String::from_utf8_lossy(&o.stdout).trim().to_string()
        })
}

/// What the training runs under a sweeps folder recorded.
struct RecordedRuns {
    /// Seed folders with a summary.json.
    summaries: usize,
    /// CPU seconds of their processes.
    cpu_s: f64,
}

/// The runs under `sweeps` (`sweeps/<sweep>/runs/<combination>/<seed>/`; the seeds of one
/// combination share a process, whose time each seed's summary repeats).
fn recorded_runs(sweeps: &Path) -> RecordedRuns {
    let dirs = |p: &Path| -> Vec<PathBuf> {
        std::fs::read_dir(p)
            .map(|e| {
                e.flatten()
                    .map(|e| e.path())
                    .filter(|p| p.is_dir())
                    .collect()
            })
            .unwrap_or_default()
    };
    let mut runs = RecordedRuns {
        summaries: 0,
        cpu_s: 0.0,
    };
    for sweep in dirs(sweeps) {
        for combination in dirs(&sweep.join(RUNS)) {
            // One process per combination normally; a resumed or partly rerun one may have
            // several summaries with different process times: count each distinct one once.
            let mut seen: Vec<f64> = Vec::new();
            for seed in dirs(&combination) {
                let Ok(text) = std::fs::read_to_string(seed.join(SUMMARY)) else {
                    continue;
                };
                let Ok(json) = serde_json::from_str::<serde_json::Value>(&text) else {
                    continue;
                };
                runs.summaries += 1;
                if let Some(cpu) = json["cpu_s"].as_f64()
                    && !seen.contains(&cpu)
                {
                    seen.push(cpu);
                }
            }
            runs.cpu_s += seen.iter().sum::<f64>();
        }
    }
    runs
}

/// `1 h 58 min`, `7 min 29 s`, `12 s`.
fn duration(seconds: f64) -> String {
    let s = seconds.round() as u64;
    match (s / 3600, s / 60 % 60, s % 60) {
        (0, 0, sec) => format!("{sec} s"),
        (0, min, sec) => format!("{min} min {sec} s"),
        (h, min, _) => format!("{h} h {min} min"),
    }
}

/// `<results>/README.md`: for the quick profile first a warning that it is a smoke test;
/// the commits and time of the invocations behind the results (`invocations`, the ledger's
/// current rows, the last one this invocation); the protocol's commit (`protocol`: commit and
/// UTC time of its last change) and whether it changed after those invocations began; a
/// table of the verdicts; one sentence per claim of the paper (`claims`), the decided ones
/// first; each figure with its caption; the tables.
fn write_readme(
    results: &Path,
    profile: Profile,
    figures: &[PathBuf],
    invocations: &[Entry],
    claims: &[crate::claims::Sentence],
    protocol: Option<&(String, String)>,
) -> Result<()> {
    use crate::verdict::Verdict;
    let mut out = String::new();
    let _ = writeln!(out, "# Results\n");
    if profile == Profile::Quick {
        let _ = writeln!(
            out,
            "**This is the quick profile: a smoke test of the whole pipeline at reduced scale (2 \
             seeds per arm, N = 5 and 8, a few thousand steps per run, short DBS episodes). Its \
             sentences only show that every rule runs; they are no evidence for or against the \
             paper either way. The evidence is the full profile's, in `results/README.md`.**\n"
        );
    }
    let mut commits: Vec<&str> = Vec::new();
    for e in invocations {
        if !commits.contains(&e.commit.as_str()) {
            commits.push(&e.commit);
        }
    }
    let commits: Vec<String> = commits.iter().map(|c| format!("`{c}`")).collect();
    let wall_s: f64 = invocations.iter().map(|e| e.wall_s).sum();
    let cpu_s: f64 = invocations.iter().map(|e| e.cpu_s).sum();
    let last = invocations.last().map_or(0.0, |e| e.wall_s);
    let cut_short = invocations.iter().filter(|e| !e.ended).count();
    let _ = writeln!(
        out,
        "Generated by `cargo xtask reproduce-figures --profile {}` at commit(s) {}. The results \
         come from {} invocation(s) (`{}`: each one's wall and CPU time, since the last that \
         began with no run; {cut_short} cut short, counted up to their last minute), which \
         took {} of wall time in total on this machine ({} cores) and {} of CPU time (every \
         process they started: the build of `real`, the training runs, the tables and \
         figures); the last took {}. The training runs \
         behind the results took {} of CPU time by their own summaries. Run folders \
         (`sweeps/*/runs/`) are not committed; the tables and figures are.\n",
        profile
            .to_possible_value()
            .map_or(String::new(), |v| v.get_name().to_string()),
        commits.join(", "),
        invocations.len(),
        ledger::LEDGER,
        duration(wall_s),
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        duration(cpu_s),
        duration(last),
        duration(recorded_runs(&results.join("sweeps")).cpu_s),
    );
    let began = invocations.first().map(|e| e.started.as_str());
    let _ = writeln!(
        out,
        "{}\n",
        match (protocol, began) {
            (Some((commit, changed)), Some(began)) if changed.as_str() > began => format!(
                "Every verdict follows the protocol `{}` as of commit `{commit}` ({changed}), \
                 which **changed after the runs it judges began** (the first invocation behind \
                 these results started at {began}); `results/NOTES.md` says what changed.",
                crate::protocol::PROTOCOL
            ),
            (Some((commit, changed)), _) => format!(
                "Every verdict follows the protocol `{}` as of commit `{commit}` ({changed}), \
                 fixed before the runs it judges began{}.",
                crate::protocol::PROTOCOL,
                began.map_or(String::new(), |b| format!(" ({b})"))
            ),
            (None, _) => format!(
                "Every verdict follows the protocol `{}` (its commit is unknown: no git).",
                crate::protocol::PROTOCOL
            ),
        }
    );
    let _ = writeln!(
        out,
        "## Verdicts\n\n| claim | setting | verdict |\n|---|---|---|"
    );
    for s in claims {
        if let (Some((id, setting)), Some(v)) = (&s.claim, s.verdict) {
            let _ = writeln!(out, "| `{id}` | {setting} | {} |", v.word());
        }
    }
    let _ = writeln!(out, "\n## The paper's claims\n");
    let decided = |s: &&crate::claims::Sentence| {
        matches!(s.verdict, Some(Verdict::Reproduced | Verdict::Contradicted))
    };
    let undecided = |s: &&crate::claims::Sentence| s.verdict == Some(Verdict::NotDecided);
    let described = |s: &&crate::claims::Sentence| s.verdict.is_none();
    for s in claims
        .iter()
        .filter(decided)
        .chain(claims.iter().filter(undecided))
        .chain(claims.iter().filter(described))
    {
        let _ = writeln!(out, "- {}", s.text);
    }
    let _ = writeln!(out, "\n## Figures\n");
    for path in figures {
        let name = path
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().to_string());
        let stem = name.trim_end_matches(".png");
        let _ = writeln!(
            out,
            "### {stem}\n\n![{stem}](figures/{name})\n\n{}\n",
            plots::caption(stem)
        );
    }
    let _ = writeln!(out, "## Tables\n\n{}", crate::claims::TABLES);
    let _ = writeln!(
        out,
        "Tuning sweeps, speed and cost measurements and other tables: `NOTES.md`."
    );
    let path = results.join("README.md");
    let tmp = results.join(".README.md.tmp");
    std::fs::write(&tmp, out).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, &path)
        .with_context(|| format!("cannot move {} into place", path.display()))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fig3::BASELINES;
    use crate::figures::tests::png_size;
    use crate::tables::{
        SweepTable, TRAINED, UNATTACKED, baseline_stem, combination_dir, dbs_run_name, seed_dir,
        sweep_table,
    };
    use real_results::layout::columns::{
        BETA, CI95_HIGH, CI95_LOW, EI, ENV_STEPS_PER_CPU_S, HZ, IQM, MEAN, REWARD, SE, SEEDS,
        STATUS,
    };
    use real_results::layout::{
        CHECKPOINT, EVALS, SEEDS as SEEDS_JSON, TABLE, columns, group_dir_name, timeline_stem,
    };
    use serde_json::{Value, json};

    fn write(path: &Path, text: &str) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, text).unwrap();
    }

    /// A sweep's `table.csv` header as `real sweep` writes it: the axis, the statistics of
    /// the seeds' final returns, per attacker those of the attack test, per adversary the DBS
    /// time lines' metrics, then each seed's final return.
    fn table_header(axis: &str, attackers: &[&str], adversaries: &[&str], seeds: &[u64]) -> String {
        let mut header = vec![axis.to_string()];
        let stats = [
            STATUS,
            SEEDS,
            MEAN,
            SE,
            CI95_LOW,
            CI95_HIGH,
            IQM,
            ENV_STEPS_PER_CPU_S,
        ];
        header.extend(stats.map(String::from));
        for attacker in attackers {
            for stat in [MEAN, SE, CI95_LOW, CI95_HIGH] {
                header.push(columns::attack(attacker, stat));
            }
        }
        for adversary in adversaries {
            for metric in [EI, HZ, BETA, REWARD] {
                for stat in [MEAN, SE] {
                    header.push(columns::timeline(adversary, metric, stat));
                }
            }
        }
        header.extend(seeds.iter().map(|&seed| columns::seed(seed)));
        header.join(",") + "\n"
    }

    /// The `robust.p` of the synthetic REAL runs: not the configs' 0.1, so that a time-line
    /// file name built by hand instead of read from summary.json fails the test.
    const P: f64 = 0.2;

    /// A time-line report as `real` writes it (`<stem>.json`, and without `per_timeline` in
    /// summary.json): two time lines after switch-on.
    fn report(stimulation: &str, adversary: &str, ei: f64, hz: f64) -> Value {
        json!({
            "stimulation": stimulation,
            "adversary": adversary,
            "p": if adversary == UNATTACKED { 0.0 } else { P },
            "off_ms": 1000.0,
            "on_ms": 1000.0,
            "ei_window_ms": 1000.0,
            "timelines": 2,
            "error_index": {"mean": ei, "se": 0.01},
            "beta_normalised": {"mean": 0.5, "se": 0.1},
            "frequency_hz": {"mean": hz, "se": 1.0},
            "reward": {"mean": -1.0, "se": 0.1},
        })
    }

    /// `<stem>.csv` of two time lines (10 control steps each, switched on at step 5) around
    /// `level`.
    fn timeline_csv(level: f64) -> String {
        let mut s = String::from(
            "seed,episode,time_ms,on,attacked,frequency_hz,beta_normalised,error_index,reward\n",
        );
        for episode in 0..2 {
            for t in 0..10 {
                let on = u8::from(t >= 5);
                let v = level + 0.1 * episode as f64 + 0.01 * t as f64;
                s += &format!(
                    "1,{episode},{},{on},0,60,{v},{},-1\n",
                    1100 + 100 * t,
                    v / 2.0
                );
            }
        }
        s
    }

    /// Writes the time lines `tests` (report, level of its CSV) into `dir` under their stems.
    fn write_timelines(dir: &Path, tests: &[(Value, f64)]) {
        for (report, level) in tests {
            let stem = timeline_stem(
                report["stimulation"].as_str().unwrap(),
                report["adversary"].as_str().unwrap(),
                report["p"].as_f64().unwrap(),
            );
            // The two time lines' own means, around the report's.
            let line = |episode: u64, shift: f64| {
                let mean = |field: &str| report[field]["mean"].as_f64().unwrap() + shift;
                json!({"seed": 1, "episode": episode, "error_index": mean("error_index"),
                       "frequency_hz": mean("frequency_hz"),
                       "beta_normalised": mean("beta_normalised"), "reward": mean("reward")})
            };
            let mut full = report.clone();
            full["per_timeline"] = json!([line(0, -0.01), line(1, 0.01)]);
            write(&dir.join(format!("{stem}.json")), &full.to_string());
            write(&dir.join(format!("{stem}.csv")), &timeline_csv(*level));
        }
    }

    /// A finished seed's summary.json (the fields the tasks read, and the tests after
    /// training: the attack test's return, for DBS runs the time lines).
    fn summary(name: &str, seed: u64, final_return: f64, timeline: &[(Value, f64)]) -> String {
        let mut s = json!({
            "name": name,
            "seed": seed,
            "lanes": 1,
            "env_steps": 2000,
            "cpu_s": 10.0 + seed as f64,
            "env_steps_per_cpu_s": 1000.0,
            "final_return": final_return,
            "attack": [{"attacker": UNATTACKED, "p": 0.0, "episodes": 10,
                        "mean_return": final_return, "std_err": 0.0},
                       {"attacker": TRAINED, "p": P, "episodes": 10,
                        "mean_return": final_return - 1.0, "std_err": 0.5}],
        });
        if !timeline.is_empty() {
            s["timeline"] = timeline.iter().map(|(r, _)| r.clone()).collect();
        }
        s.to_string()
    }

    /// A results folder with every kind of input the figures read, named as `real` names
    /// them: sweep tables for Fig. 1, the C tuning and the delays, learning curves, and the
    /// DBS runs' time lines with their reports and the summaries that list them.
    fn synthetic_results(root: &Path) {
        let sweeps = root.join("sweeps");
        let fig1_header = table_header(CHAIN_LENGTH, &[TRAINED], &[], &[1, 2]);
        for algo in FIG1_ALGOS {
            let run = format!("nchain-real-{algo}");
            for (k, sweep) in ["fig1b", "fig1c"].iter().enumerate() {
                let c = k as f64;
                let table = format!(
                    "{fig1_header}25,ok,2,9,0.5,8,10,9,1000,{},0.5,7,9,8.5,9.5\n\
                     50,ok,2,6,1,4,8,6,1000,{},1,3,7,5,7\n",
                    8.0 + c,
                    5.0 + c
                );
                let sweep = sweeps.join(format!("{sweep}-{algo}"));
                write(&sweep.join(TABLE), &table);
                for seed in [1, 2] {
                    let evals = format!(
                        "env_step,grad_step,mean_return,return_0\n1000,1,0,0\n2000,1001,{seed},{seed}\n"
                    );
                    let dir = seed_dir(&sweep, CHAIN_LENGTH, "25", &run, seed);
                    write(&dir.join(EVALS), &evals);
                    // Standard training solves the chain with seed 1 only, REAL with both.
                    let solved = seed == 1 || k == 1;
                    let mut json: Value =
                        serde_json::from_str(&summary(&run, seed, seed as f64, &[])).unwrap();
                    json["exact"] = json!({
                        "unattacked_return": if solved { 10.0 } else { 0.033 },
                        "best_response_return": if solved { 9.35 } else { 0.032 },
                        "trained_attacker_return": if solved { 9.36 } else { 0.032 },
                        "robust_optimum_return": 9.35,
                    });
                    write(&dir.join(SUMMARY), &json.to_string());
                }
            }
        }
        // DBS: two training seeds per C. At C = 0.09 every strategy's seeds have EI 0.05 and
        // 0.06 (mean 0.055 < 0.1, the only C below the threshold: chosen), 0.01 more under
        // attack; REAL at that C has EI 0.09 and 0.11 under attack.
        let dbs_seeds = [1, 2];
        let dbs_header = table_header(
            STIMULATION_COST,
            &[TRAINED],
            &[UNATTACKED, TRAINED],
            &dbs_seeds,
        );
        let tests_of = |ei: f64, hz: f64, level: f64| {
            [
                (report("agent", UNATTACKED, ei, hz), level),
                (report("agent", TRAINED, ei + 0.05, hz), 0.5),
            ]
        };
        for (i, algo) in FIG3_ALGOS.iter().enumerate() {
            let run = dbs_run_name(algo);
            let tuning = tuning_sweep(&sweeps, algo);
            let mut table = dbs_header.clone();
            for (cost, ei, hz) in [("0.09", 0.05, 120.0), ("0.17", 0.3, 40.0)] {
                let none = format!("{ei},0.01,{hz},1,0.5,0.1,-1,0.1");
                let trained = format!("{},0.01,{hz},1,0.6,0.1,-1.1,0.1", ei + 0.05);
                table += &format!(
                    "{cost},ok,2,-90,0,-90,-90,-90,50,-95,0,-95,-95,{none},{trained},-90,-90\n"
                );
                for seed in dbs_seeds {
                    let dir = seed_dir(&tuning, STIMULATION_COST, cost, &run, seed);
                    let shift = 0.01 * (seed - 1) as f64;
                    let tests = tests_of(ei + shift, hz, 0.3 + 0.1 * i as f64);
                    write_timelines(&dir, &tests);
                    write(&dir.join(SUMMARY), &summary(&run, seed, -90.0, &tests));
                }
            }
            write(&tuning.join(TABLE), &table);
            let fig3 = real_sweep(&sweeps, algo);
            let mut table = table_header(
                ADVERSARIAL_TRAINING,
                &[TRAINED],
                &[UNATTACKED, TRAINED],
                &dbs_seeds,
            );
            table += "true,ok,2,-95,0,-95,-95,-95,40,-96,0,-96,-96,\
                      0.08,0.01,90,1,0.5,0.1,-1,0.1,0.1,0.01,100,1,0.5,0.1,-1,0.1,-95,-95\n";
            write(&fig3.join(TABLE), &table);
            for (seed, attacked) in [(1, 0.09), (2, 0.11)] {
                let real = seed_dir(&fig3, ADVERSARIAL_TRAINING, "true", &run, seed);
                let tests = [
                    (report("agent", UNATTACKED, 0.08, 90.0), 0.35),
                    (report("agent", TRAINED, attacked, 100.0), 0.4),
                ];
                write_timelines(&real, &tests);
                write(&real.join(SUMMARY), &summary(&run, seed, -95.0, &tests));
            }
            // The seeds' checkpoint folder, where `real eval --timeline --stimulation <name>`
            // records the baselines of the first chosen run.
            let group = combination_dir(&tuning, STIMULATION_COST, "0.09")
                .join(group_dir_name(&run, &dbs_seeds));
            write(&group.join(CHECKPOINT), "");
            write(&group.join(SEEDS_JSON), "[1,2]");
            write(
                &group.join(real_results::layout::CONFIG),
                "[env]\nbeta_source = \"spikes\"\nbeta_normalisation = \"untreated\"\n",
            );
            if i == 0 {
                for (name, _) in BASELINES {
                    write_timelines(&group, &[(report(name, UNATTACKED, 0.4, 0.0), 1.0)]);
                    assert!(
                        group
                            .join(format!("{}.json", baseline_stem(name)))
                            .is_file()
                    );
                }
            }
        }
        // The reward landscape: the best constant policy earns -0.8 per step at C = 0.09,
        // open-loop 130 Hz's P_beta 0.13 earns -0.13 - 0.09 x 130 / 15 = -0.91.
        write(
            &root.join("tables/dbs-landscape-optima.csv"),
            "beta_source,beta_normalisation,stimulation_cost,optimal_hz,optimal_beta,optimal_ei,\
             optimal_reward\nspikes,untreated,0.09,120,0.08,0.0002,-0.8\n",
        );
        write(
            &root.join("tables/dbs-landscape.csv"),
            "beta_source,beta_normalisation,stimulation,frequency_hz,timelines,beta_mean,beta_se,\
             ei_mean,ei_se\nspikes,untreated,constant,130,10,0.13,0.01,0.001,0.0005\n",
        );
        let delay_header = table_header(DELAY_LAMBDA, &[], &[], &[1, 2]);
        for (name, shift) in [("delay-lmcdqn", 0.0), ("delay-real-lmcdqn", 1.0)] {
            let mut table = delay_header.clone();
            for (lambda, mean) in [(1, 9.0), (5, 7.0)] {
                let m = mean + shift;
                let (lo, hi) = (m - 1.0, m + 1.0);
                table += &format!("{lambda},ok,2,{m},0.5,{lo},{hi},{m},1000,{lo},{hi}\n");
            }
            write(&sweep_table(&sweeps, name), &table);
            // Each delayed run's last evaluation: both seeds solve at lambda 1, one at 5.
            for (lambda, solved) in [("1", [true, true]), ("5", [true, false])] {
                for (seed, solved) in [1u64, 2].into_iter().zip(solved) {
                    let dir = seed_dir(&sweeps.join(name), DELAY_LAMBDA, lambda, "delay", seed);
                    let last = if solved { 10.0 } else { 0.03 };
                    write(
                        &dir.join(EVALS),
                        &format!("env_step,grad_step,mean_return\n1000,1,0\n2000,2,{last}\n"),
                    );
                    write(&dir.join(SUMMARY), &summary("delay", seed, last, &[]));
                }
            }
        }
    }

    #[test]
    fn every_figure_renders_from_a_synthetic_results_folder() {
        let tmp = tempfile::tempdir().unwrap();
        synthetic_results(tmp.path());
        let written = render_figures(tmp.path(), &[25, 50]).unwrap();
        let names: Vec<String> = written
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().to_string())
            .collect();
        let expected = [
            "fig1a.png",
            "fig1b.png",
            "fig1c.png",
            "fig3a.png",
            "fig3b.png",
            "fig3c.png",
            "fig3d.png",
            "delay.png",
            "dbs-landscape.png",
        ];
        assert_eq!(names, expected);
        let (w, h) = crate::figures::PANEL_SIZE;
        let sizes: Vec<(u32, u32)> = written.iter().map(|p| png_size(p)).collect();
        // Fig. 1 (a) and (c): the return panel and one learning-curve panel per N, two columns.
        assert_eq!(sizes[0], (2 * w, 2 * h));
        assert_eq!(sizes[1], (w, h));
        assert_eq!(sizes[2], (2 * w, 2 * h));
        assert!(sizes[3..8].iter().all(|&s| s == (w, h)), "{sizes:?}");

        // The tables behind them: over training seeds for the controllers, over test
        // networks for the baselines.
        let fig3 = SweepTable::read(&tmp.path().join("tables/fig3.csv"))
            .unwrap()
            .unwrap();
        let row = |key: &str| {
            fig3.rows
                .iter()
                .find(|r| r[..4].join(",") == key)
                .unwrap_or_else(|| panic!("no row {key} in {:?}", fig3.rows))
        };
        let value = |row: &[String], column: &str| -> Option<f64> {
            row[fig3.col(column).unwrap_or_else(|| panic!("no {column}"))]
                .parse()
                .ok()
        };
        let close = |v: Option<f64>, x: f64| v.is_some_and(|v| (v - x).abs() < 1e-9);
        let real = row("lmcdqn,real,0.09,trained");
        assert_eq!(value(real, "n_seeds"), Some(2.0));
        assert!(close(value(real, "ei_mean"), 0.1) && close(value(real, "ei_se"), 0.01));
        // Student's t with one degree of freedom: 0.1 -+ 12.706 x 0.01.
        assert!(close(value(real, "ei_ci95_low"), 0.1 - 0.12706204736174698));
        assert!(close(
            value(real, "ei_ci95_high"),
            0.1 + 0.12706204736174698
        ));
        assert!(close(value(real, "ei_seed_1"), 0.09) && close(value(real, "ei_seed_2"), 0.11));
        let standard = row("dqn,standard,0.09,none");
        assert!(close(value(standard, "ei_mean"), 0.055), "{standard:?}");
        let untreated = row("untreated,none,,none");
        assert_eq!(value(untreated, "n_seeds"), Some(0.0));
        assert!(close(value(untreated, "ei_mean"), 0.4) && close(value(untreated, "ei_se"), 0.01));
        assert_eq!(value(untreated, "ei_seed_1"), None);
        let seeds = std::fs::read_to_string(tmp.path().join("tables/fig3-seeds.csv")).unwrap();
        // 3 strategies x (standard, REAL) x 2 tests x 2 seeds, and the header.
        assert_eq!(seeds.lines().count(), 25, "{seeds}");
        // Each seed's reward (-1 in every report) against the landscape: 0.2 below the best
        // constant policy, 0.09 above open loop.
        let first = seeds.lines().nth(1).unwrap();
        let tail: Vec<f64> = first
            .split(',')
            .rev()
            .take(5)
            .map(|c| c.parse().unwrap())
            .collect();
        let expected = [0.09, -0.91, 0.2, -0.8, 120.0];
        assert!(
            tail.iter().zip(expected).all(|(a, b)| (a - b).abs() < 1e-9),
            "{first}"
        );
        assert!(
            close(value(standard, "regret_mean"), 0.2)
                && close(value(standard, "regret_130_mean"), 0.09)
        );
        let tuning = SweepTable::read(&tmp.path().join("tables/dbs-c.csv"))
            .unwrap()
            .unwrap();
        assert_eq!(tuning.rows.len(), 6);
        assert!(
            tuning.col("trained_hz_seed_2").is_some(),
            "{:?}",
            tuning.header
        );

        // The Fig. 1 table: per cell the solve counts and tests, then the pooled row.
        let fig1 = SweepTable::read(&tmp.path().join("tables/fig1.csv"))
            .unwrap()
            .unwrap();
        assert_eq!(fig1.rows.len(), FIG1_ALGOS.len() + 1);
        let first = &fig1.rows[0];
        let number = |row: &[String], c: &str| fig1.number(row, c).unwrap();
        assert_eq!(number(first, "standard_solved"), Some(1.0));
        assert_eq!(number(first, "real_solved"), Some(2.0));
        assert_eq!(number(first, "p_value"), Some(1.0));
        let pooled = fig1.rows.last().unwrap();
        assert_eq!(pooled[0], crate::fig1::POOLED);
        assert_eq!(number(pooled, "standard_solved"), Some(5.0));
        assert_eq!(number(pooled, "real_solved"), Some(10.0));
        // Exact: each stratum's REAL solves are 1 or 2 with probability 1/2, so 10 of 10 has
        // 1/32, and as probable only 5: p = 2/32. The asymptotic CMH test says 0.025.
        assert!(
            (number(pooled, "p_value").unwrap() - 0.0625).abs() < 1e-12,
            "{pooled:?}"
        );
        assert!((number(pooled, "cmh_p").unwrap() - 0.025347318676365246).abs() < 1e-12);

        // A sentence per claim, each ending in one of the three words.
        let protocol = crate::protocol::Protocol::load(&repo()).unwrap();
        let claims = crate::claims::sentences(tmp.path(), 25, &protocol).unwrap();
        let by_id = |id: &str| {
            claims
                .iter()
                .find(|s| s.claim.as_ref().is_some_and(|c| c.0 == id))
                .unwrap_or_else(|| panic!("no sentence for {id}: {claims:#?}"))
        };
        for s in claims.iter().filter(|s| s.verdict.is_some()) {
            let word = s.verdict.unwrap().word();
            assert!(s.text.contains(&format!(": {word}")), "{}", s.text);
        }
        // Five strategies, each 1/2 -> 2/2: the exact pooled test does not decide.
        let improves = by_id("fig1c-real-improves");
        assert_eq!(
            improves.verdict,
            Some(crate::verdict::Verdict::NotDecided),
            "{}",
            improves.text
        );
        assert!(
            improves.text.contains("exact stratified p = 0.062"),
            "{}",
            improves.text
        );
        let lmc = by_id("fig1c-real-lmcdqn");
        assert!(
            lmc.text.contains("N = 25: standard 1/2 -> REAL 2/2"),
            "{}",
            lmc.text
        );
        assert!(
            lmc.text
                .contains("not decided (at the Holm level it could detect no gain from 0.50"),
            "{}",
            lmc.text
        );
        // Two seeds per arm cannot place an interval of EI within 0.15.
        let ei = by_id("fig3-real-ei");
        assert!(
            ei.text
                .contains("Adam LMCDQN's mean EI 0.100 [-0.027, 0.227]"),
            "{}",
            ei.text
        );
        assert_eq!(ei.verdict, Some(crate::verdict::Verdict::NotDecided));
        let delay = by_id("delay-real-no-harm");
        assert!(
            delay.text.contains("lambda 1: 2/2") && delay.text.contains("lambda 5: 1/2"),
            "{}",
            delay.text
        );
        assert!(
            claims.iter().any(|s| s
                .text
                .starts_with("Fig. 3 with P_beta read from the GPi neurons' membrane")
                && s.text.contains("--only fig3-potential")),
            "{claims:#?}"
        );
        assert!(
            claims
                .iter()
                .any(|s| s.text.starts_with("DBS reward landscape: not run"))
        );

        // The README's time is the ledger's current invocations together.
        let entry = |wall_s: f64, fresh: bool| Entry {
            commit: "abc1234".into(),
            profile: "quick".into(),
            only: String::new(),
            started: "2026-12-16T12:00:00Z".into(),
            wall_s,
            cpu_s: 2.0 * wall_s,
            fresh,
            ended: true,
        };
        let invocations = [entry(3000.0, true), entry(612.0, false)];
        let protocol_change = ("abc1234".to_string(), "2026-12-16T11:00:00Z".to_string());
        // A decided claim after the others, to see it first in the README.
        let mut claims = claims.clone();
        claims.push(crate::claims::Sentence {
            claim: Some(("fig1a-drop".into(), String::new())),
            verdict: Some(crate::verdict::Verdict::Contradicted),
            text: "A decided sentence: contradicted.".into(),
        });
        write_readme(
            tmp.path(),
            Profile::Quick,
            &written,
            &invocations,
            &claims,
            Some(&protocol_change),
        )
        .unwrap();
        let readme = std::fs::read_to_string(tmp.path().join("README.md")).unwrap();
        assert!(
            readme.starts_with("# Results\n\n**This is the quick profile: a smoke test"),
            "{readme}"
        );
        assert!(readme.contains("fixed before the runs it judges began (2026-12-16T12:00:00Z)"));
        assert!(
            readme.contains("| `fig1c-real-improves` | p = 0.01 | not decided |"),
            "{readme}"
        );
        // Decided sentences come first.
        assert!(readme.find("A decided sentence").unwrap() < readme.find(&ei.text).unwrap());
        let later = ("def5678".to_string(), "2026-12-16T13:00:00Z".to_string());
        write_readme(
            tmp.path(),
            Profile::Full,
            &written,
            &invocations,
            &claims,
            Some(&later),
        )
        .unwrap();
        let readme = std::fs::read_to_string(tmp.path().join("README.md")).unwrap();
        assert!(
            readme.contains("**changed after the runs it judges began**"),
            "{readme}"
        );
        assert!(!readme.contains("smoke test"));
        assert!(
            readme.contains("from 2 invocation(s)")
                && readme.contains("took 1 h 0 min of wall time in total")
                && readme.contains("and 2 h 0 min of CPU time")
                && readme.contains("the last took 10 min 12 s"),
            "{readme}"
        );
        assert!(readme.contains("![fig3d](figures/fig3d.png)"));
    }

    #[test]
    fn fig3_under_another_reading_has_its_own_folder_and_its_sentences_reach_the_main_readme() {
        let tmp = tempfile::tempdir().unwrap();
        let (_, folder, set, description) = FIG3_READINGS[0];
        assert_eq!(set, ["env.beta_source=potential"]);
        let reading = tmp.path().join(folder);
        synthetic_results(&reading);
        let algos: Vec<String> = FIG3_ALGOS.iter().map(|a| a.to_string()).collect();
        let protocol = crate::protocol::Protocol::load(&repo()).unwrap();
        assert_eq!(
            crate::fig3::fig3_table(&reading, &algos, &protocol)
                .unwrap()
                .len(),
            3
        );

        let own = crate::claims::reading_sentences(&reading, description, &protocol).unwrap();
        assert!(
            own[0].text.contains("sensitivity analysis"),
            "{}",
            own[0].text
        );
        assert!(own[1].text.starts_with("Fig. 3 (a, b)"), "{own:#?}");
        let main = crate::claims::sentences(tmp.path(), 25, &protocol).unwrap();
        let shown: Vec<&crate::claims::Sentence> = main
            .iter()
            .filter(|s| s.text.starts_with("Sensitivity analysis"))
            .collect();
        assert_eq!(shown.len(), own.len() - 1, "{main:#?}");
        assert!(
            shown[0].text.ends_with(own[1].text.as_str()) && shown[0].text.contains(description)
        );
        assert_eq!(shown[0].claim.as_ref().unwrap().1, ", fig3-potential");
        // The default reading's own Fig. 3 has not run there.
        assert!(
            !main.iter().any(|s| s.text.starts_with("Fig. 3 (a, b)")),
            "{main:#?}"
        );
    }
}
