//! `real train`, `real sweep` and `real eval --timeline` on the DBS gym: the P_beta
//! calibration is computed once per model configuration and cached; runs write the usual
//! outputs plus the Fig. 3 time lines; a trained controller beats constant stimulation.

use real_results::layout::{CONFIG, EVALS, SEEDS, attackers};
use std::path::Path;
use std::process::Output;

use crate::common::{config, real, summary};

/// `real <command> --config configs/<config_file>` in `dir`, shortened to `env_steps`
/// steps of `steps_per_episode`-step episodes with 100 random warm-up steps and one test
/// episode per evaluation, plus `extra` arguments.
fn short_dbs(
    dir: &Path,
    command: &str,
    config_file: &str,
    (env_steps, steps_per_episode): (u64, u64),
    extra: &[&str],
) -> Output {
    let set = |key: &str, value: u64| ["--set".to_string(), format!("{key}={value}")];
    real()
        .current_dir(dir)
        .arg(command)
        .arg("--config")
        .arg(config(config_file))
        .args(set("train.env_steps", env_steps))
        .args(set("train.eval_every", env_steps))
        .args(set("train.eval_episodes", 1))
        .args(set("env.steps_per_episode", steps_per_episode))
        .args(set("agent.random_steps", 100))
        .args(set("agent.learning_starts", 100))
        .args(extra)
        .output()
        .expect("the real binary runs")
}

/// Time lines of 3 steps off (after the 1000 ms warm-up) and 5 on, one per seed.
const SHORT_TIMELINES: [&str; 6] = [
    "--set",
    "timeline.off_ms=1300",
    "--set",
    "timeline.on_ms=500",
    "--set",
    "timeline.episodes=1",
];

#[test]
fn dbs_training_calibrates_once_and_reuses_the_cache() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |out: &str| {
        let mut extra = SHORT_TIMELINES.to_vec();
        extra.extend(["--out", out]);
        short_dbs(tmp.path(), "train", "dbs/dqn.toml", (150, 50), &extra)
    };
    let first = run("a");
    let stderr = String::from_utf8_lossy(&first.stderr);
    assert!(first.status.success(), "{stderr}");
    assert!(stderr.contains("calibrating P_beta"), "{stderr}");
    let files_in = |dir: &str| -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(tmp.path().join(dir))
            .unwrap()
            .map(|entry| entry.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    };
    let references = || -> Vec<String> {
        let mut names = files_in("results/cache");
        names.retain(|name| name.starts_with("dbs-beta-reference-"));
        names
    };
    assert_eq!(references().len(), 1);
    // Every episode's warm-up (training, evaluation, time line) is cached.
    let warmups = files_in("results/cache/warmups");
    assert!(warmups.len() >= 3, "{warmups:?}");

    // Another run of the same model (C and the episode length do not enter the constant)
    // reads the cache, and its per-step rewards are on the calibrated scale: an episode of
    // 50 steps with P_beta near 1 and a cost of at least C = 0.09 a step returns about -50
    // to -110, never the raw (spikes/ms)^2 scale near 0.
    let second = run("b");
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(second.status.success(), "{stderr}");
    assert!(!stderr.contains("calibrating"), "{stderr}");
    assert_eq!(references().len(), 1);
    // The same seed draws the same episodes: every warm-up was read, none added, and the
    // run's numbers are the first run's.
    assert_eq!(files_in("results/cache/warmups"), warmups);
    for file in [EVALS, "timeline-agent.csv"] {
        let [a, b] = ["a", "b"].map(|run| std::fs::read(tmp.path().join(run).join(file)).unwrap());
        assert!(a == b, "{file} differs between the runs");
    }
    let s = summary(&tmp.path().join("b"));
    assert_eq!(s["env"], "dbs");
    let ret = s["final_return"].as_f64().unwrap();
    assert!((-120.0..-30.0).contains(&ret), "final_return {ret}");
    // After training, the final controller's time line (no attack test: unattacked only).
    let timelines = s["timeline"].as_array().unwrap();
    assert_eq!(timelines.len(), 1);
    assert_eq!(timelines[0]["adversary"], attackers::NONE);
    assert_eq!(timelines[0]["timelines"], 1);
    assert!(timelines[0].get("per_timeline").is_none());
    let rows = std::fs::read_to_string(tmp.path().join("b/timeline-agent.csv")).unwrap();
    assert_eq!(rows.lines().count(), 1 + 8);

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
            .args(["--episodes", "2"]) // --off-ms and --on-ms from the run's [timeline]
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

    // A baseline reads only the run's config and seeds: a run kept without its weights (a
    // DBS run record) records the same time line; an adversary there is an error.
    let kept = tmp.path().join("kept");
    std::fs::create_dir(&kept).unwrap();
    for file in [CONFIG, SEEDS] {
        std::fs::copy(tmp.path().join("b").join(file), kept.join(file)).unwrap();
    }
    let baseline = |adversary: &str| {
        real()
            .current_dir(tmp.path())
            .args([
                "eval",
                "--run",
                "kept",
                "--timeline",
                "--stimulation",
                "130",
            ])
            .args(["--episodes", "2", "--adversary", adversary])
            .output()
            .expect("the real binary runs")
    };
    let out = baseline(attackers::NONE);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert_eq!(
        std::fs::read_to_string(kept.join("timeline-130.csv")).unwrap(),
        csv
    );
    let out = baseline(attackers::RANDOM);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("--adversary random"), "{stderr}");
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

#[test]
fn timeline_config_errors_name_the_key() {
    let run = |config_file: &str, set: &str| {
        let out = real()
            .arg("train")
            .arg("--config")
            .arg(config(config_file))
            .args(["--set", set])
            .output()
            .expect("the real binary runs");
        assert_eq!(out.status.code(), Some(2));
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    let stderr = run("dbs/dqn.toml", "timeline.off_ms=1350");
    assert!(stderr.contains("`timeline.off_ms`"), "{stderr}");
    let stderr = run("dbs/dqn.toml", "timeline.on_ms=0");
    assert!(stderr.contains("`timeline.on_ms`"), "{stderr}");
    let stderr = run("dbs/dqn.toml", "timeline.episode=3");
    assert!(
        stderr.contains("timeline") && stderr.contains("episode"),
        "{stderr}"
    );
    let stderr = run("nchain/dqn.toml", "timeline.episodes=3");
    assert!(stderr.contains("`timeline`: only DBS runs"), "{stderr}");
}

/// `real sweep` over C on the DBS gym tabulates the final controller's time lines: what
/// tuning C by EI and frequency reads.
#[test]
fn a_dbs_sweep_tabulates_ei_and_frequency() {
    let tmp = tempfile::tempdir().unwrap();
    let mut extra = vec![
        "--grid",
        "env.stimulation_cost=0.09,0.17",
        "--seeds",
        "1..2",
    ];
    extra.extend(SHORT_TIMELINES);
    // EI windows short enough to lie wholly inside the 500 ms switched on.
    extra.extend(["--set", "env.ei_window_ms=300", "--out", "sweep"]);
    let out = short_dbs(tmp.path(), "sweep", "dbs/dqn.toml", (120, 40), &extra);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = std::fs::read_to_string(tmp.path().join("sweep/table.csv")).unwrap();
    let mut lines = table.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let column = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
    };
    let (ei, hz, hz_se) = (
        column("timeline_none_ei_mean"),
        column("timeline_none_hz_mean"),
        column("timeline_none_hz_se"),
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2);
    for row in rows {
        let ei: f64 = row[ei].parse().unwrap();
        let hz: f64 = row[hz].parse().unwrap();
        let hz_se: f64 = row[hz_se].parse().unwrap();
        assert!((0.0..=1.0).contains(&ei), "EI {ei}");
        assert!((15.0..=180.0).contains(&hz), "frequency {hz}");
        assert!(hz_se >= 0.0 && hz_se.is_finite());
    }
}

/// Issue 6: Adam LMCDQN trained for 3000 steps (30 episodes) earns more reward than every
/// constant frequency at or below its own mean frequency, on the same test networks (the
/// time lines of a seed are the same networks whatever stimulates them). It does so by
/// varying the frequency: at C = 0.09 its 3 time lines average about 105 Hz and -0.99 a step,
/// against -1.14 for the best such constant (15 Hz; 90 Hz earns -1.23).
#[test]
fn a_trained_controller_beats_constant_stimulation_of_no_higher_mean_frequency() {
    let tmp = tempfile::tempdir().unwrap();
    // Time lines that are exactly training episodes: the warm-up, then 10 s switched on.
    let timeline = [
        "--set",
        "timeline.off_ms=1000",
        "--set",
        "timeline.on_ms=10000",
        "--set",
        "timeline.episodes=3",
    ];
    let out = real()
        .current_dir(tmp.path())
        .arg("train")
        .arg("--config")
        .arg(config("dbs/lmcdqn.toml"))
        .args([
            "--set",
            "train.env_steps=3000",
            "--set",
            "train.eval_every=3000",
        ])
        .args([
            "--set",
            "train.eval_episodes=1",
            "--set",
            "train.final_window=1",
        ])
        .args(timeline)
        .args(["--out", "run"])
        .output()
        .expect("the real binary runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&tmp.path().join("run"));
    let controller = &s["timeline"][0];
    let hz = controller["frequency_hz"]["mean"].as_f64().unwrap();
    let reward = controller["reward"]["mean"].as_f64().unwrap();
    let mut compared = Vec::new();
    for i in 1..=12 {
        let constant_hz = 15 * i;
        if constant_hz as f64 > hz {
            break;
        }
        let out = real()
            .current_dir(tmp.path())
            .args(["eval", "--run", "run", "--timeline"])
            .args(["--stimulation", &constant_hz.to_string()])
            .output()
            .expect("the real binary runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let path = tmp.path().join(format!("run/timeline-{constant_hz}.json"));
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        compared.push((constant_hz, json["reward"]["mean"].as_f64().unwrap()));
    }
    assert!(!compared.is_empty(), "the controller averages {hz} Hz");
    for (constant_hz, constant_reward) in &compared {
        assert!(
            reward > *constant_reward,
            "controller ({hz:.1} Hz) earns {reward:.4} a step, constant {constant_hz} Hz \
             {constant_reward:.4}; all: {compared:?}"
        );
    }
}

/// REAL (p = 0.1) with delayed feedback on the DBS gym, through the same loop as N-Chain:
/// the attack test and the time lines under the trained attacker follow training.
#[test]
fn real_with_delayed_feedback_trains_on_the_dbs_gym() {
    let tmp = tempfile::tempdir().unwrap();
    let mut extra = vec![
        "--set",
        "robust.attack_env_steps=40",
        "--set",
        "robust.test_episodes=1",
    ];
    extra.extend(["--set", "delay.kind=constant", "--set", "delay.episodes=2"]);
    extra.extend(SHORT_TIMELINES);
    extra.extend(["--out", "run"]);
    let out = short_dbs(tmp.path(), "train", "dbs/real-dqn.toml", (300, 20), &extra);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&tmp.path().join("run"));
    assert!(s["iterations"].as_u64().unwrap() >= 1);
    assert!(s["adversary_env_steps"].as_u64().unwrap() > 0);
    // A delay of 2 episodes: the last 2 trajectories are still held at the end, counted.
    assert_eq!(s["pending_trajectories"], 2);
    // Every constant frequency as the attacker, then the trained one and the strongest.
    let attack = s["attack"].as_array().unwrap();
    let attackers: Vec<&str> = attack
        .iter()
        .map(|a| a["attacker"].as_str().unwrap())
        .collect();
    let mut expected = vec![attackers::NONE.to_string(), attackers::RANDOM.to_string()];
    expected.extend((0..12).map(|a| format!("constant-{a}")));
    expected.extend([
        attackers::TRAINED.to_string(),
        attackers::STRONGEST.to_string(),
    ]);
    assert_eq!(attackers, expected);
    // The strongest is the trained attacker or the best constant one, whichever did more
    // damage on the same test episodes.
    let mean = |name: &str| {
        attack.iter().find(|a| a["attacker"] == name).unwrap()["mean_return"]
            .as_f64()
            .unwrap()
    };
    let best_constant = (0..12)
        .map(|a| mean(&format!("constant-{a}")))
        .fold(f64::INFINITY, f64::min);
    assert_eq!(
        mean(attackers::STRONGEST),
        mean(attackers::TRAINED).min(best_constant)
    );
    // The attacker had the best constant one's damage to reach on its evaluation episodes.
    assert!(
        s["attacker"]["target_return"].as_f64().is_some(),
        "{}",
        s["attacker"]
    );
    assert!(s["attacker"]["reached_target"].as_bool().is_some());
    let timelines: Vec<(&str, f64)> = s["timeline"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| (t["adversary"].as_str().unwrap(), t["p"].as_f64().unwrap()))
        .collect();
    assert_eq!(
        timelines,
        [
            (attackers::NONE, 0.0),
            (attackers::TRAINED, 0.1),
            (attackers::STRONGEST, 0.1)
        ]
    );
    for stem in [attackers::TRAINED, attackers::STRONGEST] {
        let path = tmp
            .path()
            .join(format!("run/timeline-agent-{stem}-p0.1.csv"));
        assert_eq!(
            std::fs::read_to_string(path).unwrap().lines().count(),
            1 + 8
        );
    }
    assert!(tmp.path().join("run/delays.csv").exists());
}

/// `real train` of `configs/dbs/lmcdqn.toml`, shortened (60 steps of 20-step episodes, a
/// checkpoint every 20 steps, short time lines), in `dir` (whose results/cache the runs
/// share) into `out`, with `extra` arguments.
fn short_lmcdqn_command(dir: &Path, out: &str, extra: &[&str]) -> std::process::Command {
    let mut args = vec![
        "--set",
        "train.env_steps=60",
        "--set",
        "train.eval_every=30",
        "--set",
        "train.eval_episodes=1",
        "--set",
        "train.checkpoint_every=20",
        "--set",
        "env.steps_per_episode=20",
        "--set",
        "agent.learning_starts=32",
    ];
    args.extend(SHORT_TIMELINES);
    args.extend(extra);
    let mut command = crate::common::train_command("dbs/lmcdqn.toml", &dir.join(out), &args);
    command.current_dir(dir);
    command
}

/// The outputs of one seed's run folder that depend on its numbers.
fn lane_outputs(dir: &Path) -> (String, String) {
    let read = |file: &str| std::fs::read_to_string(dir.join(file)).unwrap();
    (read(EVALS), read("timeline-agent.csv"))
}

#[test]
fn a_dbs_seed_in_a_batch_equals_the_seed_alone_also_through_a_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |out: &str, extra: &[&str]| {
        let output = short_lmcdqn_command(tmp.path(), out, extra)
            .output()
            .unwrap();
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
    };
    run("alone2", &["--seed", "2"]);
    run("alone5", &["--seed", "5"]);
    run("batch", &["--seeds", "1..5"]);
    let lane = |seed: u64| lane_outputs(&tmp.path().join(format!("batch/dbs-lmcdqn-seed{seed}")));
    for seed in [2, 5] {
        let alone = lane_outputs(&tmp.path().join(format!("alone{seed}")));
        assert_eq!(lane(seed), alone, "seed {seed}");
    }
    assert_ne!(lane(2).1, lane(5).1, "seeds should differ");

    // The same batch killed at its first checkpoint (in the group's folder) and resumed.
    let cut = tmp.path().join("cut");
    let group = cut.join("dbs-lmcdqn-seeds1_2_3_4_5");
    crate::common::kill_once_written(
        short_lmcdqn_command(tmp.path(), "cut", &["--seeds", "1..5"]),
        &group.join("checkpoint.bin"),
    );
    assert!(
        !cut.join("dbs-lmcdqn-seed1/summary.json").exists(),
        "stopped early"
    );
    let resumed = crate::common::resume(&group);
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    for seed in 1..=5 {
        let folder = cut.join(format!("dbs-lmcdqn-seed{seed}"));
        assert_eq!(
            lane_outputs(&folder),
            lane(seed),
            "seed {seed} after resume"
        );
    }
}
