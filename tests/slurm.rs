//! `real sweep --executor slurm` against a running SLURM (`scripts/slurm-local.sh start`
//! gives a one-node cluster): the array's runs are the local executor's, a task cancelled
//! with `scancel` is its row's error, and a second invocation redoes only it.
//!
//! Without SLURM the test says it is skipped (on stderr, which the harness does not
//! capture) and returns; with `REAL_SLURM_REQUIRED=1` (as `.ci/run` sets it) a SLURM that
//! does not answer fails it.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use real_results::layout::{CHECKPOINT, RUNS, group_dir_name};

use crate::common::{config, real};

/// Whether a SLURM node is up to run tasks; if not, says why the test is skipped, or fails
/// when SLURM is required.
fn slurm_ready() -> bool {
    let node = Command::new("sinfo")
        .args(["--noheader", "--format=%T"])
        .output();
    let problem = match &node {
        Err(e) => format!("cannot run sinfo: {e}"),
        Ok(o) if !o.status.success() => {
            format!(
                "sinfo failed: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            )
        }
        Ok(o) => {
            let states = String::from_utf8_lossy(&o.stdout);
            if states
                .lines()
                .any(|s| matches!(s.trim(), "idle" | "mixed" | "allocated"))
            {
                return true;
            }
            format!("no node is up (sinfo: {:?})", states.trim())
        }
    };
    assert!(
        std::env::var("REAL_SLURM_REQUIRED").as_deref() != Ok("1"),
        "REAL_SLURM_REQUIRED=1 but SLURM is not available: {problem}"
    );
    // Straight to stderr: the harness captures `eprintln!` of a passing test.
    let _ = writeln!(
        std::io::stderr(),
        "SKIPPED slurm::a_slurm_sweep_equals_the_local_one_and_redoes_a_cancelled_task: SLURM is not available ({problem}); start it with \
         `scripts/slurm-local.sh start` (REAL_SLURM_REQUIRED=1 makes this a failure)"
    );
    false
}

/// The sweep's two combinations: a short run, and a long one that is cancelled. The long
/// one checkpoints every 10000 of its 100000 env steps, so that once its first checkpoint
/// exists nine tenths of it (seconds, even on a loaded machine) are still to run.
const SHORT: &str = "train.env_steps=20000";
const LONG: &str = "train.env_steps=100000";

/// `real sweep` of [`SHORT`] and [`LONG`] x 2 seeds of DQN on a 6-state chain into `out`, on
/// `executor`.
fn sweep_command(executor: &str, out: &Path) -> Command {
    let mut command = real();
    command
        .arg("sweep")
        .arg("--config")
        .arg(config("nchain/dqn.toml"))
        .args(["--set", "env.n=6", "--set", "train.checkpoint_every=10000"])
        .args(["--grid", "train.env_steps=20000,100000", "--seeds", "1..2"])
        .args(["--executor", executor, "--out"])
        .arg(out);
    command
}

fn sweep(executor: &str, out: &Path) -> Output {
    sweep_command(executor, out)
        .output()
        .expect("the real binary runs")
}

fn table(out: &Path) -> String {
    std::fs::read_to_string(out.join("table.csv")).expect("table.csv exists")
}

/// The table with its one measured column, `env_steps_per_cpu_s` (CPU time differs between
/// any two runs, local or not), emptied.
fn without_throughput(table: &str) -> String {
    let mut lines = table.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "env_steps_per_cpu_s")
        .expect("a throughput column");
    let mut out = header.join(",") + "\n";
    for line in lines {
        let mut fields: Vec<&str> = line.split(',').collect();
        fields[col] = "";
        out += &(fields.join(",") + "\n");
    }
    out
}

/// Runs the SLURM sweep into `out` and cancels task 1 of its array (the [`LONG`] run) once
/// it has written its first checkpoint; returns the array's job id and the sweep's output.
/// Cancelling as soon as SLURM says the task runs is a race: on a loaded machine a short
/// run can finish its work before `scancel` lands, and the next invocation rightly skips
/// it as complete.
fn sweep_cancelling_task_1(out: &Path) -> (String, Output) {
    let mut child = sweep_command("slurm", out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the real binary runs");
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut seen = String::new();
    let job = loop {
        let mut line = String::new();
        assert!(
            stderr.read_line(&mut line).unwrap() > 0,
            "no array submitted: {seen}"
        );
        seen += &line;
        if let Some(rest) = line.strip_prefix("SLURM array job ") {
            break rest.split(':').next().unwrap().to_string();
        }
    };
    let task = format!("{job}_1");
    let checkpoint = out
        .join(RUNS)
        .join(LONG)
        .join(group_dir_name("nchain-dqn", &[1, 2]))
        .join(CHECKPOINT);
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let queue = Command::new("squeue")
            .args(["--noheader", "--array", "--format=%K %T", "--jobs", &job])
            .output()
            .unwrap();
        let queue = String::from_utf8_lossy(&queue.stdout);
        if queue.lines().any(|l| l.trim() == "1 RUNNING") && checkpoint.exists() {
            break;
        }
        assert!(
            queue.lines().any(|l| l.starts_with("1 ")),
            "task {task} ended before it could be cancelled: {queue}"
        );
        assert!(
            Instant::now() < deadline,
            "task {task} never wrote {}",
            checkpoint.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        Command::new("scancel")
            .arg(&task)
            .status()
            .unwrap()
            .success()
    );
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).unwrap();
    let mut output = child.wait_with_output().unwrap();
    output.stderr = (seen + &rest).into_bytes();
    (job, output)
}

#[test]
fn a_slurm_sweep_equals_the_local_one_and_redoes_a_cancelled_task() {
    if !slurm_ready() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let (local, cluster) = (tmp.path().join("local"), tmp.path().join("slurm"));
    let run = sweep("local", &local);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );

    // First invocation: task 1 is cancelled while it runs; task 0 finishes.
    let (job, first) = sweep_cancelling_task_1(&cluster);
    let stderr = String::from_utf8_lossy(&first.stderr);
    assert_eq!(first.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("1 of 2 combinations"), "{stderr}");
    let text = table(&cluster);
    let rows: Vec<&str> = text.lines().skip(1).collect();
    assert!(rows[0].starts_with("20000,ok,2,"), "{}", rows[0]);
    assert!(
        rows[1].starts_with(&format!("100000,failed: SLURM task {job}_1 CANCELLED: ")),
        "{}",
        rows[1]
    );

    // Second invocation: only the cancelled combination runs again.
    let second = sweep("slurm", &cluster);
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(second.status.success(), "{stderr}");
    assert_eq!(stderr.matches("complete, skipped").count(), 1, "{stderr}");
    assert!(
        stderr.contains(&format!("{SHORT}: complete, skipped")),
        "{stderr}"
    );
    assert!(stderr.contains(&format!("{LONG}: done")), "{stderr}");

    // The same runs, byte for byte: every seed's evaluations (the cancelled one resumed or
    // restarted) and the table, but for the measured throughput.
    for combination in [SHORT, LONG] {
        for seed in [1, 2] {
            let evals = |root: &Path| {
                std::fs::read(
                    root.join(RUNS)
                        .join(combination)
                        .join(format!("nchain-dqn-seed{seed}/evals.csv")),
                )
                .unwrap()
            };
            assert!(
                evals(&cluster) == evals(&local),
                "{combination} seed {seed}"
            );
        }
    }
    let slurm_table = table(&cluster);
    assert_eq!(
        without_throughput(&slurm_table),
        without_throughput(&table(&local))
    );
    // And the local executor, finding everything done, writes the SLURM sweep's table
    // again to the byte.
    let again = sweep("local", &cluster);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{stderr}");
    assert_eq!(stderr.matches("complete, skipped").count(), 2, "{stderr}");
    assert_eq!(table(&cluster), slurm_table);
}
