//! `real train` end to end: determinism, config errors, failures, and learning on N = 10
//! (every strategy's lane invariance and resume: `strategies.rs`).

use crate::common::{assert_solves_short_chain, real, train};
use real_results::layout::EVALS;

/// Short N = 10 runs used by several tests.
const SHORT: &[&str] = &[
    "--set",
    "env.n=10",
    "--set",
    "train.env_steps=4000",
    "--set",
    "train.checkpoint_every=1000",
];

#[test]
fn same_config_and_seed_give_identical_evals() {
    let tmp = tempfile::tempdir().unwrap();
    for algo in ["lmcdqn", "dqn"] {
        let (a, b) = (
            tmp.path().join(format!("{algo}-a")),
            tmp.path().join(format!("{algo}-b")),
        );
        train(&format!("nchain/{algo}.toml"), &a, SHORT);
        train(&format!("nchain/{algo}.toml"), &b, SHORT);
        let csv_a = std::fs::read(a.join(EVALS)).unwrap();
        assert_eq!(csv_a, std::fs::read(b.join(EVALS)).unwrap(), "{algo}");
        assert_eq!(
            String::from_utf8(csv_a).unwrap().lines().count(),
            5,
            "header + 4 evaluations"
        );
    }
}

#[test]
fn config_errors_name_the_key_and_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["--set", "env.n=1"], "env.n"),
        (&["--set", "agent.lr=-1"], "agent.lr"),
        (&["--set", "agent.batch_size=20000"], "agent.batch_size"),
        (
            &["--set", "agent.lmcdqn.noise_scale=\"big\""],
            "agent.lmcdqn.noise_scale",
        ),
        (&["--set", "agent.learning_rate=1"], "learning_rate"),
        (&["--set", "train.eval_every=0"], "train.eval_every"),
    ];
    for (args, key) in cases {
        crate::common::assert_config_error("nchain/lmcdqn.toml", &tmp.path().join("x"), args, key);
    }
    let missing = real()
        .args(["train", "--config", "/nonexistent.toml"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent.toml"));
}

/// Both strategies solve N = 10 on three fixed seeds (see `assert_solves_short_chain`).
/// Seeds 4-6: on N = 10, about one seed in ten never reaches the right end while exploring
/// (seed 2's 1000 random DQN steps never do; seeds 1 and 3 of Adam LMCDQN settle left), and
/// such a run stays left whatever the implementation, so those seeds would not test it.
#[test]
fn dqn_and_adam_lmcdqn_solve_a_short_chain() {
    let tmp = tempfile::tempdir().unwrap();
    assert_solves_short_chain("dqn", tmp.path(), 4..=6, &["--set", "agent.lr=1e-4"]);
    assert_solves_short_chain("lmcdqn", tmp.path(), 4..=6, &[]);
}

/// A checkpoint whose bytes decode into a state that does not fit (zeros: no seeds, no
/// envs, as bytes written by another version can) is an error naming the file, not a panic.
#[test]
fn a_checkpoint_that_does_not_fit_is_an_error_not_a_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    crate::common::train(
        "nchain/dqn.toml",
        &run,
        &[
            "--set",
            "env.n=5",
            "--set",
            "train.env_steps=200",
            "--set",
            "train.eval_every=100",
        ],
    );
    std::fs::write(run.join("checkpoint.bin"), vec![0u8; 4096]).unwrap();
    let out = crate::common::resume(&run);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("damaged or from another version"),
        "{stderr}"
    );
    assert!(stderr.contains("checkpoint.bin is damaged"), "{stderr}");
    assert!(stderr.contains("(0 seeds, 0 env lanes)"), "{stderr}");
}

/// A run killed before it wrote any checkpoint (here: checkpoints off, killed as soon as it
/// has recorded its config and seeds) starts over from its recorded config on `--resume`,
/// and ends with the same evals as a run that was never interrupted, seed by seed.
#[test]
fn a_run_killed_before_its_first_checkpoint_resumes_from_its_config() {
    let tmp = tempfile::tempdir().unwrap();
    let args = [
        "--set",
        "env.n=10",
        "--set",
        "train.env_steps=6000",
        "--set",
        "train.checkpoint_every=0",
        "--seeds",
        "1..2",
    ];
    let full = tmp.path().join("full");
    train("nchain/lmcdqn.toml", &full, &args);

    let cut = tmp.path().join("cut");
    let group = cut.join("nchain-lmcdqn-seeds1_2");
    crate::common::kill_once_written(
        crate::common::train_command("nchain/lmcdqn.toml", &cut, &args),
        &group.join("seeds.json"),
    );
    assert!(
        !group.join("checkpoint.bin").exists(),
        "killed before any checkpoint"
    );

    let out = crate::common::resume(&group);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("starting the run over"), "{stderr}");
    for seed in [1, 2] {
        let evals = |root: &std::path::Path| {
            std::fs::read(root.join(format!("nchain-lmcdqn-seed{seed}/evals.csv"))).unwrap()
        };
        assert_eq!(evals(&full), evals(&cut), "seed {seed}");
    }

    // A folder that holds neither a config nor a checkpoint is no run to resume.
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let out = crate::common::resume(&empty);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("holds no config.toml"), "{stderr}");
}

/// Training that diverges (Adam SGLD at lr = 0.1 on N-Chain: the TD loss is non-finite
/// at env step 50) stops with an error naming the step, the seed and the quantity; the
/// evaluations and the checkpoint written before it (every 20 steps) stay, hold no NaN or
/// infinity, and the failure is recorded in every seed's summary.json.
#[test]
fn a_diverged_run_is_an_error_and_writes_nothing_non_finite() {
    let tmp = tempfile::tempdir().unwrap();
    let out_dir = tmp.path().join("runs");
    let output = crate::common::train_command(
        "nchain/lmcdqn.toml",
        &out_dir,
        &[
            "--set",
            "agent.lr=0.1",
            "--set",
            "train.env_steps=3000",
            "--set",
            "train.eval_every=20",
            "--set",
            "train.checkpoint_every=20",
            "--seeds",
            "1..2",
        ],
    )
    .output()
    .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("diverged at env step 50 of the protagonist, seed 1: non-finite TD loss"),
        "{stderr}"
    );
    for seed in [1, 2] {
        let dir = out_dir.join(format!("nchain-lmcdqn-seed{seed}"));
        let failure = &crate::common::summary(&dir)["failure"];
        assert_eq!(failure["kind"], "diverged");
        assert_eq!(failure["env_step"], 50);
        assert_eq!(failure["seed"], 1);
        let evals = std::fs::read_to_string(dir.join(EVALS)).unwrap();
        assert_eq!(
            evals.lines().count(),
            3,
            "header + the evaluations at 20 and 40"
        );
    }
    for entry in walk(&out_dir) {
        if entry.extension().is_some_and(|e| e == "bin") {
            continue;
        }
        let text = std::fs::read_to_string(&entry).unwrap().to_lowercase();
        assert!(
            !text.contains("nan") && !text.contains("inf"),
            "{}: {text}",
            entry.display()
        );
    }
    // The checkpoint is the one of env step 40: it loads, and its protagonist is finite.
    let eval = real()
        .arg("eval")
        .arg("--run")
        .arg(out_dir.join("nchain-lmcdqn-seeds1_2"))
        .args(["--episodes", "2"])
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&eval.stdout).to_lowercase();
    assert!(
        eval.status.success(),
        "{}",
        String::from_utf8_lossy(&eval.stderr)
    );
    assert!(!report.contains("nan"), "{report}");
}

/// Every file under `dir`.
fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        match path.is_dir() {
            true => files.extend(walk(&path)),
            false => files.push(path),
        }
    }
    files
}

/// `REAL_PORTABLE_KERNELS=1` runs every CPU-specific kernel's portable version (the matrix
/// products, the element-wise loops, the Langevin normals; the simulator's loops below): the
/// same bits. Ten seeds of Adam LMCDQN (the eight-lane normals) and of NoisyNet DQN (the
/// noisy layers' products), each both ways.
#[test]
fn the_portable_kernels_compute_the_same_bits() {
    let tmp = tempfile::tempdir().unwrap();
    for algo in ["lmcdqn", "noisynet"] {
        let run = |portable: &str| {
            let out = tmp.path().join(format!("{algo}-{portable}"));
            let status = crate::common::train_command(
                &format!("nchain/{algo}.toml"),
                &out,
                &[
                    "--seeds",
                    "1..10",
                    "--set",
                    "env.n=10",
                    "--set",
                    "train.env_steps=1500",
                    "--set",
                    "train.eval_every=500",
                ],
            )
            .env(real_results::stable::PORTABLE_KERNELS, portable)
            .output()
            .unwrap();
            assert!(
                status.status.success(),
                "{}",
                String::from_utf8_lossy(&status.stderr)
            );
            let name = format!("nchain-{algo}");
            (1..=10)
                .map(|seed| {
                    std::fs::read(out.join(format!("{name}-seed{seed}/evals.csv"))).unwrap()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run("0"), run("1"), "{algo}");
    }
}

/// The example environment of `docs/extending.md` (its file in `crates/env` and one line in
/// the command's list): `real train` on its config finds the shortest path, 0.93, on five
/// seeds trained together.
#[test]
fn the_gridworld_example_is_learned() {
    let tmp = tempfile::tempdir().unwrap();
    train("gridworld/dqn.toml", tmp.path(), &["--seeds", "1..5"]);
    for seed in 1..=5 {
        let dir = tmp.path().join(format!("gridworld-dqn-seed{seed}"));
        let ret = crate::common::final_return(&dir);
        assert!((ret - 0.93).abs() < 1e-9, "seed {seed}: {ret}");
    }
}
