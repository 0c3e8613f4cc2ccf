//! Shared harness for the integration tests: run the `real` binary, read its outputs.

use real_results::layout::{EVALS, SUMMARY};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn real() -> Command {
    Command::new(env!("CARGO_BIN_EXE_real"))
}

/// The repository's top folder (configs/ lives there).
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

pub fn config(rel: &str) -> PathBuf {
    repo().join("configs").join(rel)
}

/// `real train --config CONFIG --out OUT ARGS...`, not yet run.
pub fn train_command(config_rel: &str, out: &Path, args: &[&str]) -> Command {
    let mut command = real();
    command
        .arg("train")
        .arg("--config")
        .arg(config(config_rel))
        .arg("--out")
        .arg(out)
        .args(args);
    command
}

/// Runs `real train --config CONFIG --out OUT ARGS...` and fails the test with its stderr
/// if it does not succeed.
pub fn train(config_rel: &str, out: &Path, args: &[&str]) -> Output {
    let output = train_command(config_rel, out, args)
        .output()
        .expect("the real binary runs");
    assert!(
        output.status.success(),
        "real train failed:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

pub fn summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join(SUMMARY)).expect("summary.json exists");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

pub fn final_return(dir: &Path) -> f64 {
    summary(dir)["final_return"]
        .as_f64()
        .expect("final_return is a number")
}

/// `evals.csv` of every seed of a batched run `real train --seeds FIRST..LAST` into `out`
/// (`name` is the config's run name, which names the per-seed folders).
pub fn batched_evals(
    config_rel: &str,
    name: &str,
    out: &Path,
    args: &[&str],
    seeds: std::ops::RangeInclusive<u64>,
) -> Vec<Vec<u8>> {
    let spec = format!("{}..{}", seeds.start(), seeds.end());
    train(config_rel, out, &[args, &["--seeds", &spec]].concat());
    seeds
        .map(|seed| std::fs::read(out.join(format!("{name}-seed{seed}/evals.csv"))).unwrap())
        .collect()
}

/// `evals.csv` of `real train --seed SEED` into `out`.
pub fn alone_evals(config_rel: &str, out: &Path, args: &[&str], seed: u64) -> Vec<u8> {
    train(
        config_rel,
        out,
        &[args, &["--seed", &seed.to_string()]].concat(),
    );
    std::fs::read(out.join(EVALS)).unwrap()
}

/// Starts `command` (its stderr discarded) and kills it as soon as `marker` exists.
pub fn kill_once_written(mut command: Command, marker: &Path) {
    use std::time::{Duration, Instant};
    let mut child = command.stderr(std::process::Stdio::null()).spawn().unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while !marker.exists() {
        assert!(
            Instant::now() < deadline,
            "{} never written",
            marker.display()
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    child.kill().unwrap();
    child.wait().unwrap();
}

/// `real train --resume DIR`, run to its end.
pub fn resume(dir: &Path) -> Output {
    // In the run's parent folder, so that the run's caches (relative to the working folder,
    // like `results/cache/`) stay beside it.
    real()
        .current_dir(dir.parent().expect("a run folder has a parent"))
        .arg("train")
        .arg("--resume")
        .arg(dir)
        .output()
        .expect("the real binary runs")
}

/// Runs `config_rel` with `args` to the end in `dir/full`; runs it again in `dir/cut`, kills
/// it as soon as its first checkpoint exists, and resumes it. Returns both `evals.csv`.
pub fn uninterrupted_and_resumed(
    config_rel: &str,
    dir: &Path,
    args: &[&str],
) -> (Vec<u8>, Vec<u8>) {
    let full = dir.join("full");
    train(config_rel, &full, args);

    let cut = dir.join("cut");
    kill_once_written(
        train_command(config_rel, &cut, args),
        &cut.join("checkpoint.bin"),
    );
    assert!(
        !cut.join(SUMMARY).exists(),
        "the run was stopped before its end"
    );
    assert!(resume(&cut).status.success());
    (
        std::fs::read(full.join(EVALS)).unwrap(),
        std::fs::read(cut.join(EVALS)).unwrap(),
    )
}

/// Trains `nchain/ALGO.toml` on N = 10 for 20000 env steps with `seeds` batched, plus `extra`
/// args, and asserts every seed's final return (mean of the last 10 evaluations, 20 greedy
/// episodes each) is at least 9.5, where 10 is optimal and always-left earns 0.017.
pub fn assert_solves_short_chain(
    algo: &str,
    out: &Path,
    seeds: std::ops::RangeInclusive<u64>,
    extra: &[&str],
) {
    let started = std::time::Instant::now();
    let spec = format!("{}..{}", seeds.start(), seeds.end());
    let args = [
        &[
            "--set",
            "env.n=10",
            "--set",
            "train.env_steps=20000",
            "--seeds",
            &spec,
        ],
        extra,
    ]
    .concat();
    train(&format!("nchain/{algo}.toml"), out, &args);
    for seed in seeds.clone() {
        let ret = final_return(&out.join(format!("nchain-{algo}-seed{seed}")));
        assert!(ret >= 9.5, "{algo} seed {seed}: final_return {ret}");
    }
    eprintln!(
        "{algo}: {} seeds in {:.1} s",
        seeds.count(),
        started.elapsed().as_secs_f64()
    );
}

/// Runs `real train` on `config_rel` with `args` and checks that it fails with exit code 2,
/// without a panic, and with a message naming `key` and the config file.
pub fn assert_config_error(config_rel: &str, out: &Path, args: &[&str], key: &str) {
    let output = train_command(config_rel, out, args).output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    let file = Path::new(config_rel).file_name().unwrap().to_string_lossy();
    assert_eq!(output.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(stderr.contains(key), "{args:?} should name {key}: {stderr}");
    assert!(
        stderr.contains(&*file),
        "{args:?} should name the file: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}
