//! What the DBS gym computes again and again, cached in a folder: the P_beta reference of a
//! config ([`BetaReferenceCache`]) and episodes' warm-ups ([`WarmupCache`]).
//!
//! The P_beta reference: [`BetaCalibration::run`]
//! simulates 16 untreated episodes of 6 s (warm-up included) as one batch, about 4.5 s of
//! CPU time with the default model, so each configuration's value is computed once and kept in a file named by the
//! hash of its key ([`BetaCalibration::key`]); the key is stored inside too and checked on
//! every read, so a hash collision or an older simulator's value is never used. The `real`
//! command keeps its cache in `results/cache/`, the Python package in a user cache folder;
//! both go through this type.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::reading::MeasuredNetwork;
use super::{BetaCalibration, DbsConfig};
use crate::EnvError;
use crate::bgm::stable_hash;
use crate::files::write_atomic;

/// A folder of cached P_beta references.
#[derive(Debug, Clone, PartialEq)]
pub struct BetaReferenceCache {
    dir: PathBuf,
    calibration: BetaCalibration,
}

/// One cached calibration, as its file holds it.
#[derive(Debug, Serialize, Deserialize)]
struct CachedReference {
    key: String,
    beta_reference: f64,
}

impl BetaReferenceCache {
    /// The cache in `dir` (created when the first value is stored), for the default
    /// [`BetaCalibration`].
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self {
            dir: dir.into(),
            calibration: BetaCalibration::default(),
        }
    }

    /// The file that holds `config`'s value.
    pub fn file(&self, config: &DbsConfig) -> PathBuf {
        let hash = self.calibration.key_hash(config);
        self.dir
            .join(format!("dbs-beta-reference-{hash:016x}.json"))
    }

    /// The calibration the values are computed with.
    pub fn calibration(&self) -> &BetaCalibration {
        &self.calibration
    }

    /// The cached value of `config`, if its file exists and was written for exactly this
    /// key; a file that is not a cached calibration is an error naming it.
    pub fn cached(&self, config: &DbsConfig) -> Result<Option<f64>, EnvError> {
        let path = self.file(config);
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(read_error(&path, e.to_string())),
        };
        let entry: CachedReference = serde_json::from_str(&text).map_err(|e| {
            read_error(
                &path,
                format!("not a cached calibration ({e}); delete it to recompute"),
            )
        })?;
        let valid = entry.key == self.calibration.key(config)
            && entry.beta_reference.is_finite()
            && entry.beta_reference > 0.0;
        Ok(valid.then_some(entry.beta_reference))
    }

    /// Computes `config`'s value and stores it, replacing any cached one.
    pub fn calibrate(&self, config: &DbsConfig) -> Result<f64, EnvError> {
        let value = self.calibration.run(config)?;
        let entry = CachedReference {
            key: self.calibration.key(config),
            beta_reference: value,
        };
        let json = serde_json::to_string_pretty(&entry).expect("a string and a number");
        write_atomic(&self.file(config), (json + "\n").as_bytes())?;
        Ok(value)
    }

    /// `config`'s value: cached, or computed and cached.
    pub fn beta_reference(&self, config: &DbsConfig) -> Result<f64, EnvError> {
        match self.cached(config)? {
            Some(value) => Ok(value),
            None => self.calibrate(config),
        }
    }
}

/// Networks after an episode's warm-up, one file per warm-up, so that runs that draw the
/// same episodes (every strategy and stimulation cost of a sweep trains and tests on its
/// seeds' same episode streams) simulate each warm-up once. A warm-up is untreated and a
/// function of its episode seed and the model alone (`DbsVecEnv`'s `warmup_key`, which also
/// holds a fingerprint of the simulator's arithmetic), so a cached one is the same bits as a
/// fresh one. The file holds its key, checked on every
/// read; a file that cannot be read as the warm-up of exactly this key is treated as absent
/// and written anew. About 12 kB per warm-up (n = 10 neurons per nucleus).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WarmupCache {
    dir: PathBuf,
}

/// One cached warm-up, as its file holds it.
#[derive(Serialize, Deserialize)]
struct CachedWarmup {
    key: String,
    network: MeasuredNetwork,
}

impl WarmupCache {
    /// The cache in `dir` (created when the first warm-up is stored).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    pub(crate) fn file(&self, key: &str) -> PathBuf {
        self.dir
            .join(format!("dbs-warmup-{:016x}.bin", stable_hash(key)))
    }

    /// The one-lane network cached under `key`, if there is one: `None` without a file and
    /// for a file that is not exactly that warm-up (damaged, another key), an error naming the
    /// file if it exists but cannot be read.
    pub(crate) fn load(&self, key: &str) -> Result<Option<MeasuredNetwork>, EnvError> {
        let path = self.file(key);
        let bytes = match std::fs::read(&path) {
            Ok(bytes) => bytes,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(read_error(&path, e.to_string())),
        };
        let Ok(entry) = postcard::from_bytes::<CachedWarmup>(&bytes) else {
            return Ok(None);
        };
        Ok((entry.key == key && entry.network.network.n_lanes() == 1).then_some(entry.network))
    }

    /// Stores the one-lane `network` under `key`.
    pub(crate) fn store(&self, key: &str, network: MeasuredNetwork) -> Result<(), EnvError> {
        let entry = CachedWarmup {
            key: key.to_owned(),
            network,
        };
        let bytes = postcard::to_stdvec(&entry).expect("a network serialises");
        write_atomic(&self.file(key), &bytes)
    }
}

fn read_error(path: &Path, message: String) -> EnvError {
    EnvError::ReadFile {
        file: path.display().to_string(),
        message,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::BetaNormalisation;

    #[test]
    fn a_value_is_stored_under_its_key_and_a_stale_or_damaged_file_is_not_used() {
        let dir = std::env::temp_dir().join(format!("real-env-cache-test-{}", std::process::id()));
        let cache = BetaReferenceCache::new(&dir);
        // No normalisation calibrates instantly (the constant is 1) but is cached the same way.
        let config = DbsConfig {
            beta_normalisation: BetaNormalisation::None,
            ..DbsConfig::default()
        };
        assert_eq!(cache.cached(&config).unwrap(), None);
        assert_eq!(cache.beta_reference(&config).unwrap(), 1.0);
        assert_eq!(cache.cached(&config).unwrap(), Some(1.0));
        let path = cache.file(&config);
        // Written for another key (e.g. by an older simulator version): recomputed.
        let other_key = std::fs::read_to_string(&path)
            .unwrap()
            .replace("dbs-beta-reference-v", "dbs-beta-reference-old-v");
        std::fs::write(&path, other_key).unwrap();
        assert_eq!(cache.cached(&config).unwrap(), None);
        std::fs::write(&path, "not json").unwrap();
        let error = cache.cached(&config).unwrap_err().to_string();
        assert!(error.contains(&path.display().to_string()), "{error}");
        assert!(error.contains("not a cached calibration"), "{error}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
