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

use std::io::{BufRead, BufReader, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::SystemTime;

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use real_results::layout::{TABLE, TABLE_WRITTEN};

use crate::experiments::{FIG3_READINGS, Only};
use crate::fig3::tuning_sweep;
use crate::ledger::{self, Entry, Invocation};
use crate::protocol::Protocol;
use crate::{FIG3_ALGOS, real_binary, render_figures, repo};

mod plan;
mod readme;
mod scale;
#[cfg(test)]
mod tests;

use plan::{SweepSpec, stage1, stage2, write_plan};
use readme::{commit, recorded_runs, write_readme};
use scale::Scale;
pub use scale::{ExecutorArgs, Profile};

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
                crate::records::save(results)?;
                continue;
            }
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        };
        println!("{line}");
        let Some(table) = line.strip_prefix(TABLE_WRITTEN) else {
            continue;
        };
        invocation.update(cpu_so_far(), false)?;
        crate::records::save(results)?;
        let Some(i) = waiting.iter().position(|(_, t)| t == Path::new(table)) else {
            continue;
        };
        let (algo, _) = waiting.remove(i);
        if let Some(plan) = stage2_plan(results, scale, &sweeps, algo)?
            && let Some(stdin) = stdin.as_mut()
        {
            writeln!(stdin, "{}", plan.display())
                .context("cannot queue stage 2 on `real sweep`")?;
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

/// Writes the plan of `algo`'s stage 2 and returns its path (none while no C is tuned).
fn stage2_plan(
    results: &Path,
    scale: &Scale,
    sweeps: &Path,
    algo: &str,
) -> Result<Option<PathBuf>> {
    let Some(spec) = stage2(scale, sweeps, algo)? else {
        eprintln!("{algo}: no C-tuning run completed, so no REAL run");
        return Ok(None);
    };
    let plan = write_plan(results, &format!("stage2-{algo}"), &[spec])?;
    eprintln!("stage 2 of {algo}: queued ({})", plan.display());
    Ok(Some(plan))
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
    // Before anything looks at the sweeps: a recorded seed is one the sweep need not train.
    crate::records::restore(&results)?;
    let mut invocation = start_invocation(&results, profile, only)?;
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
    render_figures(&results, &scale.ns)?;
    let entries = invocation.update(ledger::cpu_s(), true)?;
    let invocations = ledger::current(&entries);
    let claims = match reading {
        Some((_, _, _, description)) => {
            crate::claims::reading_sentences(&results, description, &protocol)?
        }
        None => {
            crate::claims::delay_table(&results, scale.delay_n)?;
            crate::claims::sentences(&results, scale.delay_n, &protocol)?
        }
    };
    let protocol_change = crate::protocol::last_change(&root);
    write_readme(
        &results,
        profile,
        &crate::plots::figures_in(&results.join("figures")),
        &invocations,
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

/// This invocation's ledger row, begun now.
fn start_invocation(results: &Path, profile: Profile, only: Option<Only>) -> Result<Invocation> {
    let name = |v: Option<clap::builder::PossibleValue>| {
        v.map_or(String::new(), |v| v.get_name().to_string())
    };
    Invocation::start(
        results,
        Entry {
            commit: commit(),
            profile: name(profile.to_possible_value()),
            only: name(only.and_then(|o| o.to_possible_value())),
            started: ledger::iso8601(SystemTime::now()),
            wall_s: 0.0,
            cpu_s: 0.0,
            fresh: recorded_runs(&results.join("sweeps")).summaries == 0,
            ended: false,
        },
    )
}
