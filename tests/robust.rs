//! `real train` with `[robust]` and `[delay]`, and `real eval`, end to end.

use crate::common::{real, summary, train};
use real_results::layout::{ATTACK, EVALS, attackers};

/// Short N = 10 runs with a small attack budget.
const SHORT: &[&str] = &[
    "--set",
    "env.n=10",
    "--set",
    "train.env_steps=3000",
    "--set",
    "robust.attack_env_steps=500",
    "--set",
    "robust.test_episodes=20",
];

/// With p = 0 the adversary never acts, so the protagonist's run is the standard run of the
/// same strategy, byte for byte, although the adversary phases run in between.
#[test]
fn p_zero_gives_exactly_the_standard_run() {
    let tmp = tempfile::tempdir().unwrap();
    for algo in ["dqn", "lmcdqn"] {
        let (standard, robust) = (
            tmp.path().join(format!("{algo}-standard")),
            tmp.path().join(format!("{algo}-real")),
        );
        train(&format!("nchain/{algo}.toml"), &standard, &SHORT[..4]);
        train(
            &format!("nchain/real-{algo}.toml"),
            &robust,
            &[SHORT, &["--set", "robust.p=0"]].concat(),
        );
        assert_eq!(
            std::fs::read(standard.join(EVALS)).unwrap(),
            std::fs::read(robust.join(EVALS)).unwrap(),
            "{algo}"
        );
        let s = summary(&robust);
        assert!(s["adversary_env_steps"].as_u64().unwrap() > 2000, "{s}");
        assert_eq!(s["adversary_takeovers"], 0);
    }
}

/// REAL keeps lanes independent: seed 2 of a batch trains and is attacked exactly as seed 2
/// alone (N-Chain's episodes have one length, so no lane ever waits for a phase to end).
#[test]
fn a_real_seed_in_a_batch_equals_the_seed_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let args = [SHORT, &["--set", "robust.p=0.2"]].concat();
    let group = tmp.path().join("group");
    train(
        "nchain/real-dqn.toml",
        &group,
        &[&args[..], &["--seeds", "1..2"]].concat(),
    );
    let alone = tmp.path().join("alone");
    train(
        "nchain/real-dqn.toml",
        &alone,
        &[&args[..], &["--seed", "2"]].concat(),
    );
    for file in [EVALS, ATTACK] {
        assert_eq!(
            std::fs::read(group.join("nchain-real-dqn-seed2").join(file)).unwrap(),
            std::fs::read(alone.join(file)).unwrap(),
            "{file}"
        );
    }
}

/// With p = 1 every executed action of a protagonist phase is the adversary's.
#[test]
fn p_one_executes_only_adversary_actions() {
    let tmp = tempfile::tempdir().unwrap();
    train(
        "nchain/real-dqn.toml",
        tmp.path(),
        &[SHORT, &["--set", "robust.p=1"]].concat(),
    );
    let s = summary(tmp.path());
    assert_eq!(s["adversary_takeovers"], 3000, "{s}");
    let attack = std::fs::read_to_string(tmp.path().join(ATTACK)).unwrap();
    let lines: Vec<&str> = attack.lines().collect();
    assert_eq!(lines.len(), 2, "header + one seed:\n{attack}");
    assert!(
        lines[0].starts_with(
            "seed,p,episodes,none_return,none_se,random_return,random_se,trained_return,\
             trained_se,exact_unattacked_return,exact_best_response_return,\
             exact_trained_attacker_return,robust_optimum_return,exact_damage_ratio"
        ),
        "{attack}"
    );
    assert!(lines[1].starts_with("1,1,"), "seed 1 at p = 1:\n{attack}");
}

/// A delayed run logs its delays and counts what is still pending; `real eval` tests any
/// saved run and writes its table.
#[test]
fn delays_are_logged_and_eval_reads_a_saved_run() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    train(
        "nchain/delay-real-lmcdqn.toml",
        &run,
        &[SHORT, &["--set", "delay.lambda=3.0"]].concat(),
    );
    let delays = std::fs::read_to_string(run.join("delays.csv")).unwrap();
    assert!(delays.starts_with("learner,episode,delay\n"));
    assert!(delays.contains("\nprotagonist,") && delays.contains("\nadversary,"));
    let s = summary(&run);
    assert!(s["released_trajectories"].as_u64().unwrap() > 0, "{s}");
    assert!(s["pending_trajectories"].as_u64().unwrap() > 0, "{s}");

    let out = real()
        .args(["eval", "--run"])
        .arg(&run)
        .args([
            "--adversary",
            attackers::RANDOM,
            "--p",
            "0.5",
            "--episodes",
            "7",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = std::fs::read_to_string(run.join("eval-random-p0.5.csv")).unwrap();
    assert!(table.starts_with("seed,attacker,p,episodes,mean_return,std_err\n1,random,0.5,7,"));
    let again = real()
        .args(["eval", "--run"])
        .arg(&run)
        .args(["--adversary"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    assert!(run.join("eval-from-run-p0.01.csv").exists());
}

#[test]
fn robust_config_errors_name_the_key_and_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["--set", "robust.p=1.5"], "robust.p"),
        (
            &["--set", "robust.episodes_per_phase=0"],
            "robust.episodes_per_phase",
        ),
        (&["--set", "robust.rounds=3"], "rounds"),
        (
            &["--set", "adversary.algo=\"dqn\"", "--set", "adversary.lr=0"],
            "adversary.lr",
        ),
        (
            &["--set", "delay.kind=\"poisson\"", "--set", "delay.lambda=0"],
            "delay.lambda",
        ),
        (&["--set", "delay.kind=\"later\""], "later"),
    ];
    for (args, key) in cases {
        crate::common::assert_config_error(
            "nchain/real-lmcdqn.toml",
            &tmp.path().join("x"),
            args,
            key,
        );
    }
}

/// Delayed feedback longer than `learning_starts`: no trajectory has arrived when the first
/// gradient step is due, so training waits for data instead of failing (a constant delay of
/// 5 episodes of 14 steps holds everything back for 70 steps; learning starts at 32).
#[test]
fn training_waits_for_the_first_delayed_trajectory() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    train(
        "nchain/delay-lmcdqn-constant.toml",
        &run,
        &[
            "--set",
            "env.n=5",
            "--set",
            "train.env_steps=1000",
            "--set",
            "train.eval_every=500",
        ],
    );
    let s = summary(&run);
    assert!(s["grad_steps"].as_u64().unwrap() > 0, "{s}");
    // Rounds of 40 gradient steps every 10 env steps, from the first release (step 70, when
    // episode 5 begins) to step 1000: 94 rounds. Without waiting they would start at step 40.
    assert_eq!(s["grad_steps"].as_u64().unwrap(), 40 * 94, "{s}");
}
