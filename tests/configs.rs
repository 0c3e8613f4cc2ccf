//! Every config shipped under `configs/` resolves and passes `real train`'s checks (`real
//! show-config`), so a config that extends another, or an edit to a shared one, cannot
//! break a run unnoticed; and a bad value is an error naming its key.

use std::path::{Path, PathBuf};
use std::process::Output;

use crate::common::{real, repo};

/// Every `.toml` under `dir`.
fn configs(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        if path.is_dir() {
            out.extend(configs(&path));
        } else if path.extension().is_some_and(|e| e == "toml") {
            out.push(path);
        }
    }
    out
}

/// `real show-config --config <config>` with `--set` for each of `overrides`.
fn show_config(config: &Path, overrides: &[&str]) -> Output {
    let mut command = real();
    command.args(["show-config", "--config"]).arg(config);
    for o in overrides {
        command.args(["--set", o]);
    }
    command.output().unwrap()
}

#[test]
fn every_shipped_config_resolves() {
    let all = configs(&repo().join("configs"));
    assert!(all.len() >= 30, "{} configs", all.len());
    for path in all {
        let out = show_config(&path, &[]);
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{}: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            text.contains("[agent]") && text.contains("[train]"),
            "{text}"
        );
    }
}

#[test]
fn show_config_applies_extends_and_overrides_and_names_a_bad_key() {
    let config = repo().join("configs/classic/lmcdqn-cartpole.toml");
    let out = show_config(&config, &["agent.lr=1e-3"]);
    let text = String::from_utf8_lossy(&out.stdout);
    // From the DQN config it extends, its own strategy, and the override.
    assert!(text.contains("kind = \"cartpole\""), "{text}");
    assert!(text.contains("algo = \"lmcdqn\""), "{text}");
    assert!(text.contains("lr = 0.001"), "{text}");
    let out = show_config(&config, &["agent.batch_size=0"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("agent.batch_size"), "{err}");
}
