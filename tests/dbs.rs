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
