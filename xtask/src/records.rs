//! Run records: what the tables and figures read of a finished DBS run, kept under
//! `<results>/records/` and committed, so that the DBS stages, longer than one machine's
//! session, continue on the next machine where the last one stopped.
//!
//! A record mirrors a run folder of `<results>/sweeps/` (the same relative path) with every
//! file but the network weights (`*.bin`: checkpoint, attacker, megabytes each), which
//! nothing reads once a seed has finished, and the per-step traces of the time-line tests
//! no figure draws (random, strongest and constant adversaries: their reports are kept).
//! [`restore`] copies the records into the sweeps where a file is missing, once at the start
//! of an invocation; `real sweep` then counts a recorded seed as done (its summary and config
//! are there) and trains only the others, and the tables read recorded and fresh seeds
//! alike. [`save`] records every finished seed that has no record yet, and the files a
//! table added since (the open-loop baselines, recorded once on a chosen run).
//! A run is a function of its config and seed, so a seed trained on either machine has the
//! same record.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use real_results::layout::{RUNS, SEEDS, SUMMARY, TABLE, attackers};

use crate::FIG3_ALGOS;
use crate::fig3::{real_sweep, tuning_sweep};

/// The records folder of a results folder.
fn dir(results: &Path) -> PathBuf {
    results.join("records")
}

/// The sweeps whose runs are recorded: the DBS stages of Fig. 3 (C tuning and REAL).
fn recorded_sweeps(sweeps: &Path) -> Vec<PathBuf> {
    FIG3_ALGOS
        .iter()
        .flat_map(|algo| [tuning_sweep(sweeps, algo), real_sweep(sweeps, algo)])
        .collect()
}

/// Whether a file of a run folder goes into its record: not the weights (`.bin`), nor a
/// file being written (`<name>.tmp`, `.<name>.tmp-<pid>`), nor the per-step trace of a test
/// no figure draws (tens of kB per test; its statistics are in the test's report, which is
/// kept).
fn kept(path: &Path) -> bool {
    let name = path
        .file_name()
        .map_or(String::new(), |n| n.to_string_lossy().into());
    let being_written = name.starts_with('.') || name.ends_with(".tmp");
    let undrawn_trace = name.starts_with("timeline-")
        && name.ends_with(".csv")
        && [
            format!("-{}-p", attackers::RANDOM),
            format!("-{}-p", attackers::STRONGEST),
            format!("-{}", attackers::CONSTANT),
        ]
        .iter()
        .any(|adversary| name.contains(adversary.as_str()));
    !being_written && !undrawn_trace && !name.ends_with(".bin")
}

/// Copies every recorded file missing under `<results>/sweeps` into place; returns how many.
pub fn restore(results: &Path) -> Result<usize> {
    let (records, sweeps) = (dir(results), results.join("sweeps"));
    let mut copied = 0;
    for file in files_under(&records)? {
        let target = sweeps.join(file.strip_prefix(&records).expect("under the records"));
        if !target.exists() {
            copy(&file, &target)?;
            copied += 1;
        }
    }
    if copied > 0 {
        eprintln!(
            "records: {copied} files of earlier runs restored from {}",
            records.display()
        );
    }
    Ok(copied)
}

/// Records the kept files of every finished seed folder of the recorded sweeps (one with a
/// summary) that its record lacks, and each sweep's table as it is now; returns how many
/// files it copied.
pub fn save(results: &Path) -> Result<usize> {
    let (records, sweeps) = (dir(results), results.join("sweeps"));
    let mut copied = 0;
    for sweep in recorded_sweeps(&sweeps) {
        // The sweep's table changes as seeds finish: the record keeps the latest. (Its
        // `sweep.json`, provenance with this machine's paths, is written anew by every
        // sweep.)
        let table = sweep.join(TABLE);
        if table.is_file() {
            let target = records.join(table.strip_prefix(&sweeps).expect("under sweeps"));
            if std::fs::read(&target).ok() != Some(std::fs::read(&table)?) {
                copy(&table, &target)?;
                copied += 1;
            }
        }
        for combination in subdirs(&sweep.join(RUNS))? {
            let runs = subdirs(&combination)?;
            // Seeds trained together share a folder (config, seeds, checkpoint, and later
            // the baselines) without a summary: it is recorded once a seed has finished.
            let any_finished = runs.iter().any(|r| r.join(SUMMARY).is_file());
            for run in runs {
                if !(run.join(SUMMARY).is_file() || any_finished && run.join(SEEDS).is_file()) {
                    continue;
                }
                for file in files_under(&run)?.into_iter().filter(|f| kept(f)) {
                    let target = records.join(file.strip_prefix(&sweeps).expect("under sweeps"));
                    if !target.exists() {
                        copy(&file, &target)?;
                        copied += 1;
                    }
                }
            }
        }
    }
    if copied > 0 {
        eprintln!("records: {copied} files saved under {}", records.display());
    }
    Ok(copied)
}

/// `from` to `to` through a temporary file and a rename, creating `to`'s folder.
fn copy(from: &Path, to: &Path) -> Result<()> {
    let parent = to.parent().expect("a file in a folder");
    std::fs::create_dir_all(parent)
        .with_context(|| format!("cannot create {}", parent.display()))?;
    let mut tmp = to.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::copy(from, &tmp)
        .with_context(|| format!("cannot copy {} to {}", from.display(), tmp.display()))?;
    std::fs::rename(&tmp, to).with_context(|| format!("cannot move {} into place", to.display()))
}

/// The entries directly in `dir`, sorted; none if `dir` does not exist.
fn entries(dir: &Path) -> Result<Vec<PathBuf>> {
    let Ok(listing) = std::fs::read_dir(dir) else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    for entry in listing {
        out.push(
            entry
                .with_context(|| format!("cannot list {}", dir.display()))?
                .path(),
        );
    }
    out.sort();
    Ok(out)
}

/// The folders directly in `dir`, sorted.
fn subdirs(dir: &Path) -> Result<Vec<PathBuf>> {
    Ok(entries(dir)?.into_iter().filter(|p| p.is_dir()).collect())
}

/// Every file under `dir`, at any depth, sorted.
fn files_under(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for path in entries(dir)? {
        match path.is_dir() {
            true => out.extend(files_under(&path)?),
            false => out.push(path),
        }
    }
    out.sort();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use real_results::layout::{CHECKPOINT, CONFIG, EVALS};

    fn write(path: &Path, text: &str) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, text).unwrap();
    }

    /// The relative paths of the files under `dir`.
    fn listing(dir: &Path) -> Vec<String> {
        files_under(dir)
            .unwrap()
            .iter()
            .map(|f| f.strip_prefix(dir).unwrap().display().to_string())
            .collect()
    }

    #[test]
    fn finished_seeds_are_recorded_without_weights_and_restored_where_missing() {
        let tmp = tempfile::tempdir().unwrap();
        let results = tmp.path();
        let sweeps = results.join("sweeps");
        let combination = tuning_sweep(&sweeps, "dqn").join("runs/env.stimulation_cost=0.09");
        let (done, running, group) = (
            combination.join("dbs-real-dqn-seed1"),
            combination.join("dbs-real-dqn-seed2"),
            combination.join("dbs-real-dqn-seeds1_2"),
        );
        for (dir, files) in [
            (
                &done,
                &[
                    CONFIG,
                    EVALS,
                    SUMMARY,
                    "timeline-agent.csv",
                    "timeline-agent-trained-p0.1.csv",
                    "timeline-agent-strongest-p0.1.csv",
                    "timeline-agent-strongest-p0.1.json",
                    "timeline-agent-constant-120-p0.1.csv",
                ][..],
            ),
            (&running, &[CONFIG, EVALS][..]),
            (&group, &[CONFIG, SEEDS, CHECKPOINT][..]),
        ] {
            for file in files {
                write(&dir.join(file), file);
            }
        }
        let table = tuning_sweep(&sweeps, "dqn").join("table.csv");
        write(&table, "seed 1");
        write(&tuning_sweep(&sweeps, "dqn").join("sweep.json"), "{}");
        write(&done.join(".summary.json.tmp-17"), "half");
        write(&done.join("evals.csv.tmp"), "half");
        // Not a DBS stage: never recorded.
        write(
            &sweeps.join("fig1b-dqn/runs/env.n=25/seed1").join(SUMMARY),
            "{}",
        );

        assert_eq!(save(results).unwrap(), 9);
        let c = "dbs-c-dqn/runs/env.stimulation_cost=0.09";
        let expected = [
            format!("{c}/dbs-real-dqn-seed1/config.toml"),
            format!("{c}/dbs-real-dqn-seed1/evals.csv"),
            format!("{c}/dbs-real-dqn-seed1/summary.json"),
            format!("{c}/dbs-real-dqn-seed1/timeline-agent-strongest-p0.1.json"),
            format!("{c}/dbs-real-dqn-seed1/timeline-agent-trained-p0.1.csv"),
            format!("{c}/dbs-real-dqn-seed1/timeline-agent.csv"),
            format!("{c}/dbs-real-dqn-seeds1_2/config.toml"),
            format!("{c}/dbs-real-dqn-seeds1_2/seeds.json"),
            "dbs-c-dqn/table.csv".to_string(),
        ];
        assert_eq!(listing(&dir(results)), expected);
        assert_eq!(save(results).unwrap(), 0, "nothing new to record");
        // The table, rewritten once more seeds have finished, is recorded again.
        write(&table, "seeds 1 and 2");
        assert_eq!(save(results).unwrap(), 1);

        // A fresh machine: the sweeps hold only what the records restore.
        std::fs::remove_dir_all(&sweeps).unwrap();
        assert_eq!(restore(results).unwrap(), 9);
        assert_eq!(listing(&sweeps), expected);
        assert_eq!(std::fs::read_to_string(&table).unwrap(), "seeds 1 and 2");
        assert_eq!(
            std::fs::read_to_string(done.join(SUMMARY)).unwrap(),
            SUMMARY
        );
        // A file already there (a newer run's) is left alone.
        write(&done.join(EVALS), "fresh");
        assert_eq!(restore(results).unwrap(), 0);
        assert_eq!(std::fs::read_to_string(done.join(EVALS)).unwrap(), "fresh");
    }
}
