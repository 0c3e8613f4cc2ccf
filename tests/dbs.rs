//! `real train` on the DBS gym: the P_beta calibration is computed once per model
//! configuration and cached; a run writes the usual outputs.

mod common;

use common::{config, real, summary};

#[test]
fn dbs_training_calibrates_once_and_reuses_the_cache() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |out: &str| {
        real()
            .current_dir(tmp.path())
            .arg("train")
            .arg("--config")
            .arg(config("dbs/dqn.toml"))
            .args([
                "--set",
                "train.env_steps=150",
                "--set",
                "train.eval_every=150",
            ])
            .args([
                "--set",
                "train.eval_episodes=1",
                "--set",
                "env.steps_per_episode=50",
            ])
            .args([
                "--set",
                "agent.random_steps=100",
                "--set",
                "agent.learning_starts=100",
            ])
            .args(["--out", out])
            .output()
            .expect("the real binary runs")
    };
    let first = run("a");
    let stderr = String::from_utf8_lossy(&first.stderr);
    assert!(first.status.success(), "{stderr}");
    assert!(stderr.contains("calibrating P_beta"), "{stderr}");
    let cached: Vec<_> = std::fs::read_dir(tmp.path().join("results/cache"))
        .unwrap()
        .collect();
    assert_eq!(cached.len(), 1);

    // Another run of the same model (C and the episode length do not enter the constant)
    // reads the cache, and its per-step rewards are on the calibrated scale: an episode of
    // 50 steps with P_beta near 1 and a cost of at least C = 0.09 a step returns about -50
    // to -110, never the raw (spikes/ms)^2 scale near 0.
    let second = run("b");
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(second.status.success(), "{stderr}");
    assert!(!stderr.contains("calibrating"), "{stderr}");
    let s = summary(&tmp.path().join("b"));
    assert_eq!(s["env"], "dbs");
    let ret = s["final_return"].as_f64().unwrap();
    assert!((-120.0..-30.0).contains(&ret), "final_return {ret}");

    // `real eval --timeline` on the run: the Fig. 3 time lines of its controller and of
    // open-loop 130 Hz, as CSV rows per step and a summary with standard errors.
    let timeline = |stimulation: &str| {
        let out = real()
            .current_dir(tmp.path())
            .args([
                "eval",
                "--run",
                "b",
                "--timeline",
                "--stimulation",
                stimulation,
            ])
            .args(["--off-ms", "1300", "--on-ms", "500", "--episodes", "2"])
            .output()
            .expect("the real binary runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let dir = tmp.path().join("b");
        let csv = std::fs::read_to_string(dir.join(format!("timeline-{stimulation}.csv")));
        let json = std::fs::read_to_string(dir.join(format!("timeline-{stimulation}.json")));
        (
            csv.unwrap(),
            serde_json::from_str::<serde_json::Value>(&json.unwrap()).unwrap(),
        )
    };
    let (csv, json) = timeline("130");
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("seed,episode,time_ms,on,attacked,frequency_hz,beta_normalised,error_index,reward")
    );
    // 2 time lines of 3 steps off and 5 on.
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 16);
    assert_eq!(rows[2][2..6], ["1300", "0", "0", "0"]);
    assert_eq!(rows[3][2..6], ["1400", "1", "0", "130"]);
    assert_eq!(json["timelines"], 2);
    assert_eq!(json["frequency_hz"]["mean"], 130.0);
    assert_eq!(json["frequency_hz"]["se"], 0.0);
    assert!(json["beta_normalised"]["se"].as_f64().unwrap() > 0.0);
    let (_, agent) = timeline("agent");
    let hz = agent["frequency_hz"]["mean"].as_f64().unwrap();
    assert!((15.0..=180.0).contains(&hz), "controller frequency {hz}");
    assert_eq!(agent["per_timeline"].as_array().unwrap().len(), 2);
}

#[test]
fn dbs_config_errors_name_the_key() {
    let out = real()
        .arg("train")
        .arg("--config")
        .arg(config("dbs/dqn.toml"))
        .args(["--set", "env.step_ms=0"])
        .output()
        .expect("the real binary runs");
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("`env.step_ms`"), "{stderr}");
}
