//! The results folder's `README.md`: provenance (commits, time, machine, protocol), the
//! verdict table, the claims' sentences, the figures and the tables.

use std::fmt::Write as _;

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Result;
use clap::ValueEnum;
use real_results::layout::{RUNS, SUMMARY};

use crate::ledger::{self, Entry};
use crate::{plots, repo};

use super::scale::Profile;
use crate::claims::Sentence;
use crate::verdict::Verdict;

/// The commit the runs were made with (`unknown` outside git).
pub(super) fn commit() -> String {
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
pub(super) struct RecordedRuns {
    /// Seed folders with a summary.json.
    pub(super) summaries: usize,
    /// CPU seconds of their processes.
    pub(super) cpu_s: f64,
}

/// The runs under `sweeps` (`sweeps/<sweep>/runs/<combination>/<seed>/`; the seeds of one
/// combination share a process, whose time each seed's summary repeats).
pub(super) fn recorded_runs(sweeps: &Path) -> RecordedRuns {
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
pub(super) fn duration(seconds: f64) -> String {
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
pub(super) fn write_readme(
    results: &Path,
    profile: Profile,
    figures: &[PathBuf],
    invocations: &[Entry],
    claims: &[Sentence],
    protocol: Option<&(String, String)>,
) -> Result<()> {
    let mut out = String::from("# Results\n\n");
    if profile == Profile::Quick {
        out.push_str(QUICK_WARNING);
    }
    out.push_str(&provenance(results, profile, invocations));
    let began = invocations.first().map(|e| e.started.as_str());
    let _ = writeln!(out, "{}\n", protocol_line(protocol, began));
    out.push_str(&verdicts(claims));
    out.push_str(&figures_section(figures));
    let _ = writeln!(out, "## Tables\n\n{}", crate::claims::TABLES);
    let _ = writeln!(
        out,
        "Tuning sweeps, speed and cost measurements and other tables: `NOTES.md`."
    );
    crate::tables::write_text(&results.join("README.md"), &out)
}

const QUICK_WARNING: &str = "**This is the quick profile: a smoke test of the whole pipeline \
    at reduced scale (2 seeds per arm, N = 5 and 8, a few thousand steps per run, short DBS \
    episodes). Its sentences only show that every rule runs; they are no evidence for or \
    against the paper either way. The evidence is the full profile's, in \
    `results/README.md`.**\n\n";

/// Which commits, invocations, machine and time made the results.
fn provenance(results: &Path, profile: Profile, invocations: &[Entry]) -> String {
    let mut commits: Vec<String> = Vec::new();
    for e in invocations {
        let c = format!("`{}`", e.commit);
        if !commits.contains(&c) {
            commits.push(c);
        }
    }
    let wall_s: f64 = invocations.iter().map(|e| e.wall_s).sum();
    let cpu_s: f64 = invocations.iter().map(|e| e.cpu_s).sum();
    let last = invocations.last().map_or(0.0, |e| e.wall_s);
    let cut_short = invocations.iter().filter(|e| !e.ended).count();
    let dates: Vec<&str> = [invocations.first(), invocations.last()]
        .into_iter()
        .flatten()
        .map(|e| e.started.get(..10).unwrap_or(&e.started))
        .collect();
    let by_experiment: Vec<String> = ledger::cpu_by_experiment(invocations)
        .into_iter()
        .map(|(only, cpu_s)| {
            let only = match only.as_str() {
                "" => "all experiments".to_string(),
                only => format!("`--only {only}`"),
            };
            format!("{only} {}", duration(cpu_s))
        })
        .collect();
    format!(
        "Generated by `cargo xtask reproduce-figures --profile {}` at commit(s) {}. The results \
         come from {} invocation(s) begun from {} to {} (`{}`: each one's wall and CPU time; \
         an invocation that began with no run starts its experiments over, and those before \
         it no longer count; {cut_short} cut short, counted up to their last minute), which \
         took {} of wall time in total, the last of them on `{}` (CPU model x cores), \
         and {} of CPU time (every process they started: the build of `real`, the training \
         runs, the tables and figures; by experiment: {}); the last took {}. The training \
         runs behind the results took {} of CPU time by their own summaries. Run folders \
         (`sweeps/*/runs/`) are not committed, but for the DBS stages' records \
         (`records/`, without weights); the tables and figures are.\n\n",
        profile
            .to_possible_value()
            .map_or(String::new(), |v| v.get_name().to_string()),
        commits.join(", "),
        invocations.len(),
        dates.first().unwrap_or(&"?"),
        dates.last().unwrap_or(&"?"),
        ledger::LEDGER,
        duration(wall_s),
        ledger::machine(),
        duration(cpu_s),
        by_experiment.join(", "),
        duration(last),
        duration(recorded_runs(&results.join("sweeps")).cpu_s),
    )
}

/// Which protocol the verdicts follow, and whether it changed after the runs (`began`: the
/// first invocation's start) began.
fn protocol_line(protocol: Option<&(String, String)>, began: Option<&str>) -> String {
    let file = crate::protocol::PROTOCOL;
    match (protocol, began) {
        (Some((commit, changed)), Some(began)) if changed.as_str() > began => format!(
            "Every verdict follows the protocol `{file}` as of commit `{commit}` ({changed}), \
             which **changed after the runs it judges began** (the first invocation behind \
             these results started at {began}); `results/NOTES.md` says what changed."
        ),
        (Some((commit, changed)), _) => format!(
            "Every verdict follows the protocol `{file}` as of commit `{commit}` ({changed}), \
             fixed before the runs it judges began{}.",
            began.map_or(String::new(), |b| format!(" ({b})"))
        ),
        (None, _) => {
            format!("Every verdict follows the protocol `{file}` (its commit is unknown: no git).")
        }
    }
}

/// The verdict table, then one sentence per claim: the decided ones first, then the
/// undecided, then those described without a verdict.
fn verdicts(claims: &[Sentence]) -> String {
    let mut out = String::from("## Verdicts\n\n| claim | setting | verdict |\n|---|---|---|\n");
    for s in claims {
        if let (Some((id, setting)), Some(v)) = (&s.claim, s.verdict) {
            let _ = writeln!(out, "| `{id}` | {setting} | {} |", v.word());
        }
    }
    out.push_str("\n## The paper's claims\n\n");
    let rank = |s: &Sentence| match s.verdict {
        Some(Verdict::Reproduced | Verdict::Contradicted) => 0,
        Some(Verdict::NotDecided) => 1,
        None => 2,
    };
    let mut ordered: Vec<&Sentence> = claims.iter().collect();
    // Stable: within a rank, the claims keep their order.
    ordered.sort_by_key(|s| rank(s));
    for s in ordered {
        let _ = writeln!(out, "- {}", s.text);
    }
    out
}

/// Each figure with its caption.
fn figures_section(figures: &[PathBuf]) -> String {
    let mut out = String::from("\n## Figures\n\n");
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
    out
}
