//! The DBS environment's P_beta calibration, cached on disk, and `real calibrate-dbs`.
//!
//! The DBS gym normalises P_beta by the mean of untreated Parkinsonian (or healthy) runs of
//! the same model configuration and reading. Computing it takes a few seconds, so it is done once per configuration and
//! kept under `results/cache/`, in a file named by the hash of everything it depends on (the
//! key is stored inside too and checked on every read).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use real_env::{BetaCalibration, DbsConfig, DbsVecEnv};
use serde::{Deserialize, Serialize};

use crate::config::{EnvConfig, RunConfig};
use crate::output::write_atomic;

/// Where calibrations are cached, relative to the working folder like `results/runs`.
const CACHE_DIR: &str = "results/cache";

#[derive(clap::Args)]
pub struct CalibrateArgs {
    /// A run config with a `[env] kind = "dbs"` section.
    #[arg(long)]
    config: PathBuf,
    /// Override a config key, e.g. `--set env.step_ms=50`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

/// One cached calibration.
#[derive(Debug, Serialize, Deserialize)]
struct CachedReference {
    key: String,
    beta_reference: f64,
}

/// Recomputes the calibration of a config's DBS model and replaces the cached value.
pub fn run(args: CalibrateArgs) -> Result<()> {
    let config = RunConfig::load(&args.config, &args.set)?;
    let EnvConfig::Dbs(dbs) = &config.env else {
        bail!(
            "`env.kind`: `real calibrate-dbs` needs a DBS config, got {}",
            config.env.label()
        );
    };
    let value = calibrate(dbs, Path::new(CACHE_DIR))?;
    println!("{value:e}");
    Ok(())
}

/// A `DbsVecEnv` of `lanes` lanes for `config`, its P_beta reference read from the cache or
/// computed and cached.
pub fn calibrated_env(config: &DbsConfig, lanes: usize) -> Result<DbsVecEnv> {
    Ok(DbsVecEnv::new(config, beta_reference(config)?, lanes)?)
}

/// The P_beta reference of `config`, read from the cache or computed and cached.
pub fn beta_reference(config: &DbsConfig) -> Result<f64> {
    let cache = Path::new(CACHE_DIR);
    match cached(config, cache)? {
        Some(value) => Ok(value),
        None => calibrate(config, cache),
    }
}

fn cache_file(config: &DbsConfig, dir: &Path) -> PathBuf {
    let hash = BetaCalibration::default().key_hash(config);
    dir.join(format!("dbs-beta-reference-{hash:016x}.json"))
}

/// The cached value, if present and written for exactly this key.
fn cached(config: &DbsConfig, dir: &Path) -> Result<Option<f64>> {
    let path = cache_file(config, dir);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    let entry: CachedReference = serde_json::from_str(&text)
        .with_context(|| format!("cached calibration {} is damaged", path.display()))?;
    let key = BetaCalibration::default().key(config);
    Ok(
        (entry.key == key && entry.beta_reference.is_finite() && entry.beta_reference > 0.0)
            .then_some(entry.beta_reference),
    )
}

fn calibrate(config: &DbsConfig, dir: &Path) -> Result<f64> {
    let calibration = BetaCalibration::default();
    eprintln!(
        "calibrating P_beta ({} / {}): {} episodes of {} steps...",
        config.beta_source.name(),
        config.beta_normalisation.name(),
        calibration.n_seeds,
        calibration.n_steps
    );
    let value = calibration.run(config)?;
    let entry = CachedReference {
        key: calibration.key(config),
        beta_reference: value,
    };
    let path = cache_file(config, dir);
    write_atomic(
        &path,
        (serde_json::to_string_pretty(&entry)? + "\n").as_bytes(),
    )?;
    eprintln!("P_beta reference {value:e} cached in {}", path.display());
    Ok(value)
}
