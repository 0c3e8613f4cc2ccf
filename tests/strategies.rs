//! Bootstrapped DQN, NoisyNet DQN and PHE end to end: each solves a short chain, a seed in a
//! batch equals the seed alone, and a killed run resumes to the same evaluations.

mod common;

use std::time::Instant;

use common::{alone_evals, batched_evals, final_return, train, uninterrupted_and_resumed};

const STRATEGIES: [&str; 3] = ["bootstrapped", "noisynet", "phe"];

fn config(algo: &str) -> String {
    format!("nchain/{algo}.toml")
}

/// Each strategy solves N = 10 with its config defaults on three fixed seeds: the mean of the
/// last 10 evaluations (20 greedy episodes each) is at least 9.5, where 10 is optimal and
/// always-left earns 0.017.
#[test]
fn each_strategy_solves_a_short_chain() {
    let tmp = tempfile::tempdir().unwrap();
    for algo in STRATEGIES {
        let started = Instant::now();
        let args = [
            "--set",
            "env.n=10",
            "--set",
            "train.env_steps=10000",
            "--seeds",
            "1..3",
        ];
        train(&config(algo), tmp.path(), &args);
        for seed in 1..=3 {
            let ret = final_return(&tmp.path().join(format!("nchain-{algo}-seed{seed}")));
            assert!(ret >= 9.5, "{algo} seed {seed}: final_return {ret}");
        }
        eprintln!("{algo}: 3 seeds in {:.1} s", started.elapsed().as_secs_f64());
    }
}

#[test]
fn a_seed_in_a_batch_equals_the_seed_alone() {
    // N = 25 and early evaluations, so that seeds are still exploring and their curves differ;
    // learning from step 200 so that training shapes the evaluations.
    let args = [
        "--set",
        "env.n=25",
        "--set",
        "train.env_steps=2000",
        "--set",
        "train.eval_every=250",
        "--set",
        "agent.learning_starts=200",
    ];
    let tmp = tempfile::tempdir().unwrap();
    for algo in STRATEGIES {
        let name = format!("nchain-{algo}");
        let dir = tmp.path().join(algo);
        let batched = batched_evals(&config(algo), &name, &dir.join("group"), &args, 1..=3);
        let alone = alone_evals(&config(algo), &dir.join("alone"), &args, 2);
        assert_eq!(alone, batched[1], "{algo}: seed 2");
        assert!(
            batched[0] != batched[1] || batched[1] != batched[2],
            "{algo}: seeds should explore differently"
        );
    }
}

#[test]
fn a_killed_run_resumes_to_the_same_evals() {
    let args = [
        "--set",
        "env.n=10",
        "--set",
        "train.env_steps=6000",
        "--set",
        "train.checkpoint_every=2000",
    ];
    let tmp = tempfile::tempdir().unwrap();
    for algo in STRATEGIES {
        let (full, resumed) =
            uninterrupted_and_resumed(&config(algo), &tmp.path().join(algo), &args);
        assert_eq!(full, resumed, "{algo}");
    }
}
