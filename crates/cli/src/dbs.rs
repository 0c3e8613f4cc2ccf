//! The DBS environment as the `real` command builds it: its P_beta calibration and its
//! warm-ups, cached on disk (`real calibrate-dbs`, `calibrate.rs`, recomputes the first).
//!
//! The DBS gym normalises P_beta by the mean of untreated Parkinsonian (or healthy) runs of
//! the same model configuration and reading. Computing it takes a few seconds, so it is done
//! once per configuration and kept under `results/cache/` by `real_env::BetaReferenceCache`
//! (which the Python package shares). The episodes' warm-ups are kept there too
//! (`real_env::WarmupCache`, `results/cache/warmups/`), so that the runs of a sweep, which
//! train and test on the same episodes, simulate each warm-up once.

use std::path::PathBuf;

use anyhow::Result;
use real_env::{BetaReferenceCache, DbsConfig, DbsVecEnv, WarmupCache};

/// Where calibrations are cached, relative to the working folder like `results/runs`.
pub(crate) const CACHE_DIR: &str = "results/cache";
/// The subfolder of [`CACHE_DIR`] where warm-ups are cached: about 12 kB per episode of a
/// seed's streams (some 500 per seed of the Fig. 3 runs); deleting it costs only their
/// simulation.
const WARMUP_SUBDIR: &str = "warmups";

/// A `DbsVecEnv` of `lanes` lanes for `config`, its P_beta reference read from the cache or
/// computed and cached, its warm-ups cached (a checkpoint keeps the cache's folder).
pub fn calibrated_env(config: &DbsConfig, lanes: usize) -> Result<DbsVecEnv> {
    let mut env = DbsVecEnv::new(config, beta_reference(config)?, lanes)?;
    env.set_warmup_cache(Some(WarmupCache::new(
        PathBuf::from(CACHE_DIR).join(WARMUP_SUBDIR),
    )));
    Ok(env)
}

/// The P_beta reference of `config`, read from the cache or computed and cached.
pub fn beta_reference(config: &DbsConfig) -> Result<f64> {
    let cache = BetaReferenceCache::new(CACHE_DIR);
    match cache.cached(config)? {
        Some(value) => Ok(value),
        None => calibrate(config, &cache),
    }
}

/// Computes and caches `config`'s reference, saying so on stderr (it takes a few seconds).
pub(crate) fn calibrate(config: &DbsConfig, cache: &BetaReferenceCache) -> Result<f64> {
    let calibration = cache.calibration();
    eprintln!(
        "calibrating P_beta ({} / {}): {} episodes of {} steps...",
        config.beta_source.name(),
        config.beta_normalisation.name(),
        calibration.n_seeds,
        calibration.n_steps
    );
    let value = cache.calibrate(config)?;
    eprintln!(
        "P_beta reference {value:e} cached in {}",
        cache.file(config).display()
    );
    Ok(value)
}
