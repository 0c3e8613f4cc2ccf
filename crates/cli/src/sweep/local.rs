//! The local executor: each task a child `real train` of this process, `--jobs` at once, its
//! progress lines followed into a bar of its own and the sweep's.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Instant;

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};

use super::queue::{Executor, PER_JOB, Report, Tail, Task, Ui};

pub(super) struct Local {
    /// The `real` binary.
    exe: PathBuf,
    /// Processes at once.
    jobs: usize,
}

impl Local {
    pub(super) fn new(exe: PathBuf, jobs: usize) -> Self {
        Self { exe, jobs }
    }
}

impl Executor for Local {
    fn slots(&self) -> usize {
        self.jobs
    }

    fn start(&mut self, tasks: Vec<Task>, tx: &mpsc::Sender<Report>, ui: &Ui) -> Result<()> {
        for task in tasks {
            let mut cmd = Command::new(&self.exe);
            cmd.args(&task.args);
            let bar = ui.terminal.then(|| {
                let bar = ui.multi.add(ProgressBar::new(1));
                bar.set_style(
                    ProgressStyle::with_template(
                        "  {prefix} [{elapsed_precise}] {bar:30} {pos}/{len} {msg}",
                    )
                    .expect("valid template"),
                );
                bar.set_prefix(task.label.clone());
                bar
            });
            if !ui.terminal {
                eprintln!("{}: started", task.label);
            }
            let overall = ui.overall.clone();
            let tx = tx.clone();
            std::thread::spawn(move || {
                let started = Instant::now();
                let result = run_job(cmd, bar.as_ref(), overall.as_ref());
                if let Some(bar) = bar {
                    bar.finish_and_clear();
                }
                let _ = tx.send(task.done(result, started.elapsed().as_secs_f64()));
            });
        }
        Ok(())
    }
}

/// Runs one `real train` process to the end, following its progress lines; the error is the
/// tail of what it printed.
fn run_job(
    mut cmd: Command,
    bar: Option<&ProgressBar>,
    overall: Option<&ProgressBar>,
) -> Result<(), String> {
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start `real train`: {e}"))?;
    let stderr = child.stderr.take().expect("stderr is piped");
    let mut tail = Tail::default();
    let mut credited = 0u64;
    for line in BufReader::new(stderr).lines() {
        let Ok(line) = line else { break };
        if let Some((step, total, test_return)) = tail.keep(line) {
            if let Some(bar) = bar {
                bar.set_length(total);
                bar.set_position(step);
                bar.set_message(format!("test return {test_return:.3}"));
            }
            if let Some(overall) = overall {
                let share = step * PER_JOB / total.max(1);
                overall.inc(share.saturating_sub(credited));
                credited = credited.max(share);
            }
        }
    }
    let status = child
        .wait()
        .map_err(|e| format!("cannot wait for `real train`: {e}"))?;
    if let Some(overall) = overall {
        // The caller sets the position when the job ends; take back this job's share.
        overall.set_position(overall.position().saturating_sub(credited));
    }
    if status.success() {
        return Ok(());
    }
    Err(format!("{status}: {}", tail.text()))
}
