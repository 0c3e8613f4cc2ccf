//! Shared harness for the integration tests: run the `real` binary, read its outputs.

#![allow(dead_code)] // each test file uses a different part of the harness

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
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json exists");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

pub fn final_return(dir: &Path) -> f64 {
    summary(dir)["final_return"]
        .as_f64()
        .expect("final_return is a number")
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
