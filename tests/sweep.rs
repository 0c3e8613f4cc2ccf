//! `real sweep`: combinations, skipping finished runs, per-combination failures, the table.

use real_results::layout::attackers;
use std::path::Path;

use crate::common::{config, final_return, real};

fn sweep(out: &Path, extra: &[&str]) -> std::process::Output {
    sweep_seeds(out, "1..2", extra)
}

/// `real sweep` of DQN on a 6-state chain, 2000 env steps, `seeds`, into `out`.
fn sweep_seeds(out: &Path, seeds: &str, extra: &[&str]) -> std::process::Output {
    real()
        .arg("sweep")
        .arg("--config")
        .arg(config("nchain/dqn.toml"))
        .args(["--set", "env.n=6", "--set", "train.env_steps=2000"])
        .args(["--seeds", seeds, "--jobs", "2", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .expect("the real binary runs")
}

/// Rows of table.csv as field lists (no quoted commas in the rows this test reads).
fn table(out: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(out.join("table.csv")).expect("table.csv exists");
    let mut lines = text
        .lines()
        .map(|l| l.split(',').map(String::from).collect());
    (lines.next().expect("header"), lines.collect())
}

#[test]
fn a_grid_runs_every_combination_and_tabulates_each_seed() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sw");
    let run = sweep(
        &out,
        &[
            "--grid",
            "agent.lr=1e-3,1e-2",
            "--grid",
            "agent.gamma=0.99,0.9",
        ],
    );
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let (header, rows) = table(&out);
    assert_eq!(
        header[..6],
        ["agent.lr", "agent.gamma", "status", "seeds", "mean", "se"].map(String::from)
    );
    assert_eq!(rows.len(), 4);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    for row in &rows {
        assert_eq!(row[col("status")], "ok");
        // Each seed's value is that seed's own summary, and the mean is theirs.
        let label = format!("agent.lr={}_agent.gamma={}", row[0], row[1]);
        let mut values = Vec::new();
        for seed in [1, 2] {
            let dir = out
                .join("runs")
                .join(&label)
                .join(format!("nchain-dqn-seed{seed}"));
            let value: f64 = row[col(&format!("seed_{seed}"))].parse().unwrap();
            assert_eq!(value, final_return(&dir));
            values.push(value);
        }
        let mean: f64 = row[col("mean")].parse().unwrap();
        assert!((mean - (values[0] + values[1]) / 2.0).abs() < 1e-12);
    }

    // Everything is done: a second sweep runs nothing and leaves the results alone.
    let summary = out.join("runs/agent.lr=1e-3_agent.gamma=0.9/nchain-dqn-seed2/summary.json");
    let before = std::fs::metadata(&summary).unwrap().modified().unwrap();
    let again = sweep(
        &out,
        &[
            "--grid",
            "agent.lr=1e-3,1e-2",
            "--grid",
            "agent.gamma=0.99,0.9",
        ],
    );
    assert!(again.status.success());
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert_eq!(stderr.matches("complete, skipped").count(), 4, "{stderr}");
    assert_eq!(
        std::fs::metadata(&summary).unwrap().modified().unwrap(),
        before
    );

    // A recorded config is compared by value: one written without the sub-table of a
    // strategy it does not use (as older versions wrote them) still counts; one whose value
    // differs does not, and that combination runs again.
    let seed_dir = out.join("runs/agent.lr=1e-3_agent.gamma=0.9/nchain-dqn-seed2");
    let recorded = std::fs::read_to_string(seed_dir.join("config.toml")).unwrap();
    let start = recorded
        .find("[agent.phe]")
        .expect("the PHE sub-table is recorded");
    let end = recorded[start..]
        .find("\n\n")
        .map_or(recorded.len(), |e| start + e + 2);
    let older = format!("{}{}", &recorded[..start], &recorded[end..]);
    std::fs::write(seed_dir.join("config.toml"), &older).unwrap();
    let grid = [
        "--grid",
        "agent.lr=1e-3,1e-2",
        "--grid",
        "agent.gamma=0.99,0.9",
    ];
    let third = sweep(&out, &grid);
    let stderr = String::from_utf8_lossy(&third.stderr);
    assert_eq!(stderr.matches("complete, skipped").count(), 4, "{stderr}");
    let changed = older.replace("gamma = 0.9\n", "gamma = 0.95\n");
    assert_ne!(changed, older);
    std::fs::write(seed_dir.join("config.toml"), &changed).unwrap();
    let fourth = sweep(&out, &grid);
    let stderr = String::from_utf8_lossy(&fourth.stderr);
    assert_eq!(stderr.matches("complete, skipped").count(), 3, "{stderr}");
    assert!(
        stderr.contains("agent.lr=1e-3,agent.gamma=0.9: done"),
        "{stderr}"
    );
}

#[test]
fn a_failing_combination_is_reported_and_the_others_finish() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sw");
    // A file where one combination's folder should be makes its process fail at run time;
    // `env.n = 1` is rejected before any process starts.
    std::fs::create_dir_all(out.join("runs")).unwrap();
    std::fs::write(out.join("runs/env.n=5"), "in the way").unwrap();
    let run = sweep(&out, &["--grid", "env.n=1,5,7"]);
    assert!(!run.status.success());
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("2 of 3 combinations"), "{stderr}");
    let text = std::fs::read_to_string(out.join("table.csv")).unwrap();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    assert!(
        rows[0].starts_with("1,\"invalid:") && rows[0].contains("`env.n`"),
        "{}",
        rows[0]
    );
    assert!(
        rows[1].starts_with("5,failed: ") && rows[1].contains("cannot create folder"),
        "{}",
        rows[1]
    );
    assert!(rows[2].starts_with("7,ok,2,"), "{}", rows[2]);
}

/// A combination whose training diverges (DQN at lr = 1e8: a non-finite TD loss at its first
/// gradient step, env step 1001) is a failed row that says where, and the other finishes. A
/// second sweep does not run it again (it would diverge again) and still reports it.
#[test]
fn a_diverging_combination_is_a_failed_row_naming_step_and_seed() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sw");
    for round in ["first", "second"] {
        let run = sweep(&out, &["--grid", "agent.lr=1e-3,1e8"]);
        assert!(!run.status.success(), "{round}");
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(stderr.contains("1 of 2 combinations"), "{round}: {stderr}");
        let text = std::fs::read_to_string(out.join("table.csv")).unwrap();
        let rows: Vec<&str> = text.lines().skip(1).collect();
        assert!(rows[0].starts_with("1e-3,ok,2,"), "{round}: {}", rows[0]);
        assert!(
            rows[1].starts_with(
                "1e8,\"failed: training diverged at env step 1001 of the protagonist, seed 1: \
                 non-finite TD loss\",0,"
            ),
            "{round}: {}",
            rows[1]
        );
        if round == "second" {
            assert_eq!(stderr.matches("complete, skipped").count(), 2, "{stderr}");
        }
    }
}

#[test]
fn runs_with_an_attack_test_tabulate_it_per_attacker() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sw");
    let run = real()
        .arg("sweep")
        .arg("--config")
        .arg(config("nchain/real-dqn.toml"))
        .args(["--set", "env.n=6", "--set", "train.env_steps=2000"])
        .args([
            "--set",
            "robust.attack_env_steps=500",
            "--set",
            "robust.test_episodes=5",
        ])
        .args(["--seeds", "1..2", "--out"])
        .arg(&out)
        .output()
        .expect("the real binary runs");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let (header, rows) = table(&out);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    // The column is the mean over seeds of each seed's own attack summary.
    let per_seed: Vec<f64> = [1, 2]
        .iter()
        .map(|seed| {
            let dir = out.join(format!("runs/base/nchain-real-dqn-seed{seed}"));
            let attack = &crate::common::summary(&dir)["attack"];
            let trained = attack
                .as_array()
                .unwrap()
                .iter()
                .find(|a| a["attacker"] == attackers::TRAINED)
                .expect("a trained attacker was tested");
            trained["mean_return"].as_f64().unwrap()
        })
        .collect();
    let mean: f64 = rows[0][col("attack_trained_mean")].parse().unwrap();
    assert!((mean - (per_seed[0] + per_seed[1]) / 2.0).abs() < 1e-12);
    for name in [attackers::NONE, attackers::RANDOM] {
        assert!(!rows[0][col(&format!("attack_{name}_mean"))].is_empty());
    }
}

/// `--plan`: several sweeps in one queue, each with its own table; a plan that a sweep
/// already completed is skipped, and a bad plan is an error naming the file.
#[test]
fn a_plan_runs_several_sweeps_as_one_queue() {
    let tmp = tempfile::tempdir().unwrap();
    let dqn = config("nchain/dqn.toml");
    let lmcdqn = config("nchain/lmcdqn.toml");
    let plan = format!(
        r#"
[[sweep]]
config = "{}"
grid = ["env.n=5,6"]
set = ["train.env_steps=1000"]
seeds = "1"
out = "a"

[[sweep]]
config = "{}"
set = ["env.n=5", "train.env_steps=1000"]
seeds = "1..2"
out = "b"
"#,
        dqn.display(),
        lmcdqn.display()
    );
    std::fs::write(tmp.path().join("plan.toml"), plan).unwrap();
    let run = || {
        real()
            .current_dir(tmp.path())
            .args(["sweep", "--plan", "plan.toml", "--jobs", "2"])
            .output()
            .expect("the real binary runs")
    };
    let first = run();
    let stderr = String::from_utf8_lossy(&first.stderr);
    assert!(first.status.success(), "{stderr}");
    let (_, a) = table(&tmp.path().join("a"));
    let (_, b) = table(&tmp.path().join("b"));
    assert_eq!(a.len(), 2);
    assert_eq!(b.len(), 1);
    assert!(
        a.iter()
            .chain(&b)
            .all(|row| row.contains(&"ok".to_string()))
    );
    // Progress lines name the sweep.
    assert!(stderr.contains("a/env.n=5: done"), "{stderr}");
    assert!(stderr.contains("b/base: done"), "{stderr}");
    let again = run();
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{stderr}");
    assert_eq!(stderr.matches("complete, skipped").count(), 3, "{stderr}");

    std::fs::write(
        tmp.path().join("bad.toml"),
        "[[sweep]]\nconfig = \"x.toml\"\n",
    )
    .unwrap();
    let bad = real()
        .current_dir(tmp.path())
        .args(["sweep", "--plan", "bad.toml"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(
        stderr.contains("bad.toml") && stderr.contains("seeds"),
        "{stderr}"
    );
}

/// `--plans-from-stdin`: a plan named on stdin while the queue runs joins it (here once the
/// first sweep's table is announced on stdout, as xtask queues stage 2), the queue starts
/// higher priorities first, and a plan that cannot be read fails the sweep by its name
/// after the other jobs have run.
#[test]
fn plans_from_stdin_join_the_running_queue_by_priority() {
    use std::io::{BufRead, BufReader, Write};
    let tmp = tempfile::tempdir().unwrap();
    let spec = |out: &str, n: usize, priority: i64| {
        format!(
            "[[sweep]]\nconfig = \"{}\"\nset = [\"env.n={n}\", \"train.env_steps=1000\"]\n\
             seeds = \"1\"\nout = \"{out}\"\npriority = {priority}\n\n",
            config("nchain/dqn.toml").display()
        )
    };
    std::fs::write(
        tmp.path().join("plan.toml"),
        spec("low", 5, 0) + &spec("high", 6, 1),
    )
    .unwrap();
    std::fs::write(tmp.path().join("more.toml"), spec("more", 7, 0)).unwrap();
    let mut child = real()
        .current_dir(tmp.path())
        .args([
            "sweep",
            "--plan",
            "plan.toml",
            "--jobs",
            "1",
            "--plans-from-stdin",
        ])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the real binary runs");
    let mut stdin = child.stdin.take();
    let mut announced = Vec::new();
    for line in BufReader::new(child.stdout.take().unwrap()).lines() {
        let line = line.unwrap();
        let Some(table) = line.strip_prefix(real_results::layout::TABLE_WRITTEN) else {
            continue;
        };
        announced.push(table.to_string());
        if table == "high/table.csv" {
            let mut input = stdin.take().expect("high is announced once");
            writeln!(input, "missing.toml\nmore.toml").unwrap();
        }
    }
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        announced,
        ["high/table.csv", "low/table.csv", "more/table.csv"],
        "{stderr}"
    );
    for sweep in ["high", "low", "more"] {
        let (_, rows) = table(&tmp.path().join(sweep));
        assert!(rows[0].contains(&"ok".to_string()), "{sweep}: {rows:?}");
    }
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("missing.toml"), "{stderr}");
}

/// `--seeds-per-run`: a combination's seeds in several processes (here 3 seeds, at most 2
/// to a process), each seed's evaluations byte for byte those of the one batched process,
/// and the same table but for the measured throughput.
#[test]
fn seeds_split_over_processes_compute_what_one_process_does() {
    let tmp = tempfile::tempdir().unwrap();
    let (whole, split) = (tmp.path().join("whole"), tmp.path().join("split"));
    for (out, extra) in [(&whole, &[][..]), (&split, &["--seeds-per-run", "2"][..])] {
        let run = sweep_seeds(out, "1..3", extra);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
    }
    let combination = |out: &Path| out.join("runs/base");
    // Two processes: seeds 1 and 2 together, seed 3 alone.
    assert!(combination(&split).join("nchain-dqn-seeds1_2").is_dir());
    assert!(!combination(&split).join("nchain-dqn-seeds1_2_3").exists());
    assert!(combination(&whole).join("nchain-dqn-seeds1_2_3").is_dir());
    for seed in 1..=3 {
        let evals = |out: &Path| {
            std::fs::read(combination(out).join(format!("nchain-dqn-seed{seed}/evals.csv")))
                .unwrap()
        };
        assert!(evals(&whole) == evals(&split), "seed {seed}");
    }
    let without_throughput = |out: &Path| {
        let (header, rows) = table(out);
        let col = header
            .iter()
            .position(|h| h == "env_steps_per_cpu_s")
            .unwrap();
        let rows: Vec<Vec<String>> = rows
            .into_iter()
            .map(|mut r| {
                r[col].clear();
                r
            })
            .collect();
        rows
    };
    assert_eq!(without_throughput(&whole).len(), 1);
    assert_eq!(without_throughput(&whole), without_throughput(&split));
}
