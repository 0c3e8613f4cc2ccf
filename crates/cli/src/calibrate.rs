//! `real calibrate-dbs`: recomputes the P_beta calibration of a config's DBS model and
//! replaces the cached value (`dbs.rs`).

use std::path::PathBuf;

use anyhow::{Result, bail};
use real_env::BetaReferenceCache;

use crate::config::{EnvConfig, RunConfig};
use crate::dbs::{CACHE_DIR, calibrate};

#[derive(clap::Args)]
pub struct CalibrateArgs {
    /// A run config with a `[env] kind = "dbs"` section.
    #[arg(long)]
    config: PathBuf,
    /// Override a config key, e.g. `--set env.step_ms=50`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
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
    let value = calibrate(dbs, &BetaReferenceCache::new(CACHE_DIR))?;
    println!("{value:e}");
    Ok(())
}
