//! The SLURM executor: each batch of queued tasks is one `sbatch --array` job whose task `i`
//! runs the batch's `i`-th `real train` (the same command the local executor runs) in the
//! current folder, writing the same run folders, so they must be on a file system the
//! nodes share.
//!
//! The sweep follows the array with `squeue` and learns how each task ended without
//! accounting storage (`sacct` needs slurmdbd, which a small cluster may not run): each
//! array has a folder of its own (`<dir>/array-<k>/`: `script.sh`, `<task>.log`), and the
//! job script writes each task's exit status to `<task>.status` there when `real train`
//! exits; a task killed before that (cancelled, timed out, out of memory, its node lost) has
//! none, and its state comes from `scontrol show job`, or once the controller has forgotten
//! the job, from the job completion log if `JobCompType=jobcomp/filetxt`. The row's error
//! is that, with the tail of the task's log. Nothing is resubmitted: running the sweep
//! again runs what is still missing.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

use super::queue::{Executor, Report, Tail, Task, Ui};
use crate::output::write_atomic;

/// The folder of the arrays' scripts, logs and exit statuses, in a sweep's folder (or beside
/// a plan).
pub(super) const DIR: &str = "slurm";

/// How often the sweep asks `squeue` about an array.
const POLL: Duration = Duration::from_secs(2);

/// How long `squeue` may keep failing before the sweep gives up on an array's tasks.
const SQUEUE_PATIENCE: Duration = Duration::from_secs(120);

/// The options of `--executor slurm`.
#[derive(clap::Args, Debug, Clone, Default)]
pub(super) struct SlurmArgs {
    /// With `--executor slurm`: the partition of the array (`sbatch --partition`).
    #[arg(long)]
    partition: Option<String>,
    /// With `--executor slurm`: each task's time limit (`sbatch --time`, e.g. 02:00:00).
    #[arg(long, value_name = "HH:MM:SS")]
    time: Option<String>,
    /// With `--executor slurm`: cores per task (`sbatch --cpus-per-task`; `real train` uses
    /// one).
    #[arg(long, value_name = "N")]
    cpus_per_task: Option<u32>,
    /// With `--executor slurm`: a further `sbatch` option, e.g. `--sbatch-arg=--mem=4G`
    /// (repeatable).
    #[arg(long = "sbatch-arg", value_name = "ARG", allow_hyphen_values = true)]
    sbatch_args: Vec<String>,
}

impl SlurmArgs {
    /// The first of these flags given, if any.
    pub(super) fn first_given(&self) -> Option<&'static str> {
        [
            (self.partition.is_some(), "--partition"),
            (self.time.is_some(), "--time"),
            (self.cpus_per_task.is_some(), "--cpus-per-task"),
            (!self.sbatch_args.is_empty(), "--sbatch-arg"),
        ]
        .into_iter()
        .find_map(|(given, flag)| given.then_some(flag))
    }

    /// The `sbatch` options they stand for.
    fn sbatch_options(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Some(p) = &self.partition {
            out.push(format!("--partition={p}"));
        }
        if let Some(t) = &self.time {
            out.push(format!("--time={t}"));
        }
        if let Some(n) = self.cpus_per_task {
            out.push(format!("--cpus-per-task={n}"));
        }
        out.extend(self.sbatch_args.iter().cloned());
        out
    }
}

pub(super) struct Slurm {
    /// The `real` binary.
    exe: PathBuf,
    args: SlurmArgs,
    /// Tasks of one array running at once (`--array=...%N`), if limited.
    throttle: Option<usize>,
    /// Where scripts, logs and statuses go (absolute).
    dir: PathBuf,
    /// Where the tasks run: this process's folder, which the tasks' paths are relative to.
    cwd: PathBuf,
}

impl Slurm {
    pub(super) fn new(
        exe: PathBuf,
        args: SlurmArgs,
        throttle: Option<usize>,
        dir: &Path,
    ) -> Result<Self> {
        let cwd = std::env::current_dir().context("cannot read the current folder")?;
        Ok(Self {
            exe,
            args,
            throttle: throttle.map(|n| n.max(1)),
            dir: cwd.join(dir),
            cwd,
        })
    }

    /// A new folder for one array's files, `array-<k>` with the first free k: its files
    /// are named by task alone, and no file of an earlier array (or of an earlier cluster
    /// whose job ids started again at 1) can be taken for one of its.
    fn array_dir(&self) -> Result<PathBuf> {
        std::fs::create_dir_all(&self.dir)
            .with_context(|| format!("cannot create folder {}", self.dir.display()))?;
        let mut k = 1;
        loop {
            let dir = self.dir.join(format!("array-{k}"));
            match std::fs::create_dir(&dir) {
                Ok(()) => return Ok(dir),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => k += 1,
                Err(e) => bail!("cannot create folder {}: {e}", dir.display()),
            }
        }
    }

    /// The array's job script: task `i` runs `tasks[i]`, then records its exit status in
    /// `dir/<i>.status`.
    fn script(&self, tasks: &[Task], dir: &Path) -> Result<String, String> {
        let mut out = String::from(
            "#!/bin/bash\n# Written by `real sweep --executor slurm`: task i runs the i-th \
             `real train` of the sweep's queue,\n# then records its exit status for the sweep.\n\
             case \"$SLURM_ARRAY_TASK_ID\" in\n",
        );
        for (i, task) in tasks.iter().enumerate() {
            let mut words = vec![shell_word(self.exe.as_os_str())?];
            for arg in &task.args {
                words.push(shell_word(arg)?);
            }
            let _ = writeln!(out, "{i}) # {}\n    {} ;;", task.label, words.join(" "));
        }
        let _ = write!(
            out,
            "*) echo \"real sweep: this array has no task $SLURM_ARRAY_TASK_ID\" >&2; false ;;\n\
             esac\n\
             code=$?\n\
             status={}/\"$SLURM_ARRAY_TASK_ID.status\"\n\
             echo \"$code\" >\"$status.tmp\" && mv \"$status.tmp\" \"$status\"\n\
             exit \"$code\"\n",
            shell_word(dir.as_os_str())?
        );
        Ok(out)
    }

    /// Submits `dir/script.sh` as an array of `n` tasks logging to `dir/<task>.log`;
    /// returns its job id.
    fn submit(&self, dir: &Path, n: usize) -> Result<u64, String> {
        let mut array = format!("--array=0-{}", n - 1);
        if let Some(k) = self.throttle {
            let _ = write!(array, "%{k}");
        }
        let output = Command::new("sbatch")
            .args(["--parsable", "--job-name=real-sweep", &array])
            .arg(format!("--chdir={}", self.cwd.display()))
            .arg(format!("--output={}/%a.log", dir.display()))
            .args(self.args.sbatch_options())
            .arg(dir.join(SCRIPT))
            .output()
            .map_err(|e| format!("cannot run sbatch (is SLURM installed here?): {e}"))?;
        let stdout = String::from_utf8_lossy(&output.stdout);
        if !output.status.success() {
            let stderr = String::from_utf8_lossy(&output.stderr);
            let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
            return Err(format!(
                "sbatch failed ({}): {}",
                output.status,
                lines.join(" | ")
            ));
        }
        // `--parsable`: `<job id>[;<cluster>]`.
        let id = stdout.trim().split(';').next().unwrap_or("");
        id.parse()
            .map_err(|_| format!("sbatch printed no job id: {stdout:?}"))
    }
}

/// The job script's name in its array's folder.
const SCRIPT: &str = "script.sh";

impl Executor for Slurm {
    fn slots(&self) -> usize {
        // SLURM decides what runs when; the sweep hands it everything queued.
        usize::MAX
    }

    fn start(&mut self, tasks: Vec<Task>, tx: &mpsc::Sender<Report>, ui: &Ui) -> Result<()> {
        let dir = self.array_dir()?;
        let script = match self.script(&tasks, &dir) {
            Ok(script) => script,
            Err(e) => return fail_all(&tasks, e, tx, ui),
        };
        write_atomic(&dir.join(SCRIPT), script.as_bytes())?;
        let job = match self.submit(&dir, tasks.len()) {
            Ok(job) => job,
            Err(e) => return fail_all(&tasks, e, tx, ui),
        };
        ui.say(format!(
            "SLURM array job {job}: {} submitted (script, logs and exit statuses in {})",
            count(tasks.len()),
            dir.display()
        ));
        if !ui.terminal {
            for (i, task) in tasks.iter().enumerate() {
                eprintln!("{}: task {job}_{i}", task.label);
            }
        }
        let tx = tx.clone();
        std::thread::spawn(move || follow(job, tasks, &dir, &tx));
        Ok(())
    }
}

/// `tasks` could not be submitted: each ends at once with `error`.
fn fail_all(tasks: &[Task], error: String, tx: &mpsc::Sender<Report>, ui: &Ui) -> Result<()> {
    ui.say(format!("{} not submitted: {error}", count(tasks.len())));
    for task in tasks {
        tx.send(task.done(Err(error.clone()), 0.0))
            .expect("the main loop listens");
    }
    Ok(())
}

/// `1 task`, `2 tasks`.
fn count(tasks: usize) -> String {
    match tasks {
        1 => "1 task".into(),
        n => format!("{n} tasks"),
    }
}

/// `arg` as one word of a bash command line.
fn shell_word(arg: &std::ffi::OsStr) -> Result<String, String> {
    let s = arg
        .to_str()
        .ok_or_else(|| format!("{arg:?} is not UTF-8, which a job script cannot hold"))?;
    Ok(format!("'{}'", s.replace('\'', r"'\''")))
}

/// Waits for the tasks of array `job` to leave the queue and reports each one's end.
fn follow(job: u64, tasks: Vec<Task>, dir: &Path, tx: &mpsc::Sender<Report>) {
    // Per task: its index, and since when it has been seen running (at first, submitted).
    let submitted = Instant::now();
    let mut left: Vec<(usize, Task, Instant, bool)> = tasks
        .into_iter()
        .enumerate()
        .map(|(i, t)| (i, t, submitted, false))
        .collect();
    let mut failing_since: Option<Instant> = None;
    while !left.is_empty() {
        std::thread::sleep(POLL);
        let queued = match queued_tasks(job) {
            Ok(queued) => {
                failing_since = None;
                queued
            }
            Err(e) => {
                let since = *failing_since.get_or_insert_with(Instant::now);
                if since.elapsed() < SQUEUE_PATIENCE {
                    continue;
                }
                for (i, task, _, _) in left.drain(..) {
                    let error = format!("lost track of SLURM task {job}_{i}: {e}");
                    let _ = tx.send(task.done(Err(error), 0.0));
                }
                return;
            }
        };
        left.retain_mut(|(i, task, since, seen_running)| {
            if let Some(state) = queued.get(i) {
                if state == "RUNNING" && !*seen_running {
                    (*since, *seen_running) = (Instant::now(), true);
                }
                return true;
            }
            let seconds = since.elapsed().as_secs_f64();
            let _ = tx.send(task.done(outcome(job, *i, dir), seconds));
            false
        });
    }
}

/// The tasks of array `job` still in the queue (pending, running, completing, ...) and
/// their states. A job the controller no longer knows has none.
fn queued_tasks(job: u64) -> Result<HashMap<usize, String>, String> {
    let output = Command::new("squeue")
        .args(["--noheader", "--array", "--format=%K %T"])
        .arg(format!("--jobs={job}"))
        .output()
        .map_err(|e| format!("cannot run squeue: {e}"))?;
    let stderr = String::from_utf8_lossy(&output.stderr);
    if !output.status.success() {
        if stderr.contains("Invalid job id") {
            return Ok(HashMap::new());
        }
        return Err(format!(
            "squeue failed ({}): {}",
            output.status,
            stderr.trim()
        ));
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    Ok(stdout
        .lines()
        .filter_map(|line| {
            let (task, state) = line.trim().split_once(' ')?;
            Some((task.parse().ok()?, state.trim().to_string()))
        })
        .collect())
}

/// How task `task` of array `job` ended: its exit status file, else what SLURM says; the
/// error carries the tail of its log.
fn outcome(job: u64, task: usize, dir: &Path) -> Result<(), String> {
    let id = format!("{job}_{task}");
    let status_file = dir.join(format!("{task}.status"));
    let exit: Option<i32> = std::fs::read_to_string(&status_file)
        .ok()
        .and_then(|s| s.trim().parse().ok());
    if exit == Some(0) {
        return Ok(());
    }
    let record = scontrol_record(&id).or_else(|| jobcomp_record(job, task));
    if exit.is_none()
        && let Some(r) = &record
        && r.succeeded()
    {
        return Ok(());
    }
    let mut what = Vec::new();
    if let Some(code) = exit {
        what.push(format!("exit status: {code}"));
    }
    match &record {
        // A plain failure is said by its exit status.
        Some(r) if exit.is_some() && r.field("JobState") == Some("FAILED") => {}
        Some(r) => what.push(format!("SLURM task {id} {}", r.describe())),
        None if exit.is_none() => what.push(format!(
            "SLURM task {id} ended without an exit status (no {}; neither `scontrol show job` \
             nor a job completion log knows it)",
            status_file.display()
        )),
        None => {}
    }
    let mut tail = Tail::default();
    if let Ok(log) = std::fs::read_to_string(dir.join(format!("{task}.log"))) {
        for line in log.lines() {
            tail.keep(line.to_string());
        }
    }
    let tail = tail.text();
    match tail.is_empty() {
        true => Err(what.join(", ")),
        false => Err(format!("{}: {tail}", what.join(", "))),
    }
}

/// What SLURM recorded of a job: the fields of a `Key=Value ...` record, as `scontrol show
/// job --oneliner` prints it and `jobcomp/filetxt` writes it.
#[derive(Debug, PartialEq)]
struct JobRecord(HashMap<String, String>);

impl JobRecord {
    fn parse(line: &str) -> Self {
        Self(
            line.split_whitespace()
                .filter_map(|word| word.split_once('='))
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect(),
        )
    }

    fn field(&self, key: &str) -> Option<&str> {
        self.0.get(key).map(String::as_str)
    }

    /// Whether it is task `task` of array `job`.
    fn is_task(&self, job: u64, task: usize) -> bool {
        self.field("ArrayJobId") == Some(&job.to_string())
            && self.field("ArrayTaskId") == Some(&task.to_string())
    }

    fn succeeded(&self) -> bool {
        self.field("JobState") == Some("COMPLETED") && self.field("ExitCode") == Some("0:0")
    }

    /// `CANCELLED`, `TIMEOUT`, `FAILED (NonZeroExitCode)`, ...
    fn describe(&self) -> String {
        let state = self.field("JobState").unwrap_or("in an unknown state");
        match self.field("Reason") {
            Some(reason) if reason != "None" => format!("{state} ({reason})"),
            _ => state.to_string(),
        }
    }
}

/// `scontrol show job` of `id` (`<job>_<task>`), while the controller still holds it
/// (`MinJobAge` after its end).
fn scontrol_record(id: &str) -> Option<JobRecord> {
    let output = Command::new("scontrol")
        .args(["show", "job", "--oneliner", id])
        .output()
        .ok()
        .filter(|o| o.status.success())?;
    let text = String::from_utf8_lossy(&output.stdout);
    text.lines()
        .map(JobRecord::parse)
        .find(|r| r.field("JobState").is_some())
}

/// The task's record in the job completion log, when the cluster writes one as text
/// (`JobCompType=jobcomp/filetxt`, the file `JobCompLoc`).
fn jobcomp_record(job: u64, task: usize) -> Option<JobRecord> {
    let output = Command::new("scontrol")
        .args(["show", "config"])
        .output()
        .ok()
        .filter(|o| o.status.success())?;
    let config = String::from_utf8_lossy(&output.stdout);
    let setting = |key: &str| {
        config.lines().find_map(|line| {
            let (k, v) = line.split_once('=')?;
            (k.trim() == key).then(|| v.trim().to_string())
        })
    };
    if setting("JobCompType")? != "jobcomp/filetxt" {
        return None;
    }
    let log = std::fs::read_to_string(setting("JobCompLoc")?).ok()?;
    // The last record of the task: a requeued task has several.
    log.lines()
        .rev()
        .map(JobRecord::parse)
        .find(|r| r.is_task(job, task))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn job_records_from_scontrol_and_jobcomp_read_alike() {
        // Fields of a line of `scontrol show job --oneliner` for a task that exited with 3.
        let scontrol = "JobId=4 ArrayJobId=1 ArrayTaskId=2 JobName=real-sweep \
                        JobState=FAILED Reason=NonZeroExitCode Requeue=1 ExitCode=3:0 \
                        RunTime=00:00:03 WorkDir=/tmp/sl";
        let r = JobRecord::parse(scontrol);
        assert!(r.is_task(1, 2) && !r.is_task(1, 3) && !r.is_task(4, 2));
        assert!(!r.succeeded());
        assert_eq!(r.describe(), "FAILED (NonZeroExitCode)");
        // As jobcomp/filetxt wrote it on slurm-wlm 22.05 (scripts/slurm-local.sh's cluster
        // with `JobCompType=jobcomp/filetxt`) for a task cancelled with scancel.
        let filetxt = "JobId=54 UserId=root(0) GroupId=root(0) Name=sbatch JobState=CANCELLED \
                       Partition=local TimeLimit=UNLIMITED StartTime=2026-12-16T15:12:44 \
                       EndTime=2026-12-16T15:12:45 NodeList=vm NodeCnt=1 ProcCnt=1 \
                       WorkDir=/tmp/sl ReservationName= Tres=cpu=1,mem=22899M,node=1,billing=1 \
                       Account= QOS= WcKey= Cluster=unknown SubmitTime=2026-12-16T15:12:41 \
                       EligibleTime=2026-12-16T15:12:41 ArrayJobId=54 ArrayTaskId=1 \
                       DerivedExitCode=0:0 ExitCode=0:0 ";
        let r = JobRecord::parse(filetxt);
        assert!(r.is_task(54, 1) && !r.is_task(54, 0));
        assert!(!r.succeeded());
        assert_eq!(r.describe(), "CANCELLED");
        let done = JobRecord::parse("JobState=COMPLETED Reason=None ExitCode=0:0");
        assert!(done.succeeded());
    }

    #[test]
    fn shell_words_survive_quotes() {
        assert_eq!(shell_word("a b".as_ref()).unwrap(), "'a b'");
        assert_eq!(shell_word("it's".as_ref()).unwrap(), r"'it'\''s'");
    }
}
