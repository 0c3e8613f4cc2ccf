//! Where a run writes ([`RunLayout`]) and its resumable record ([`Checkpoint`]), shared by
//! `real train` (which writes them) and `real eval` (which reads them).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use real_env::VecEnv;
use real_results::layout::{CHECKPOINT, SEEDS, group_dir_name, seed_dir_name};
use real_robust::TrainerState;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::output::{write_atomic, write_postcard};

/// Where a run writes.
#[derive(Debug, Clone, PartialEq)]
pub struct RunLayout {
    pub seeds: Vec<u64>,
    /// One results folder per seed.
    pub seed_dirs: Vec<PathBuf>,
    /// Holds config.toml, seeds.json and checkpoint.bin: the seed folder for one seed, a
    /// group folder beside the seed folders for several.
    pub checkpoint_dir: PathBuf,
}

impl RunLayout {
    /// The layout of run `name` with `seeds` under `out` (one seed: `out` is its folder,
    /// default `results/runs/<name>-seed<N>`; several: `out` is the parent of the seed
    /// folders and of the group folder, default `results/runs`).
    pub fn new(name: &str, seeds: &[u64], out: Option<&Path>) -> Self {
        if let [seed] = seeds {
            let dir = out
                .map(Path::to_path_buf)
                .unwrap_or_else(|| Path::new("results/runs").join(seed_dir_name(name, *seed)));
            return Self {
                seeds: seeds.to_vec(),
                seed_dirs: vec![dir.clone()],
                checkpoint_dir: dir,
            };
        }
        let parent = out
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("results/runs"));
        Self {
            seeds: seeds.to_vec(),
            seed_dirs: seeds
                .iter()
                .map(|&s| parent.join(seed_dir_name(name, s)))
                .collect(),
            checkpoint_dir: parent.join(group_dir_name(name, seeds)),
        }
    }

    /// Records the seeds in the checkpoint folder, so that a run killed before its first
    /// checkpoint can start over ([`RunLayout::recorded`]).
    pub fn write_seeds(&self) -> Result<()> {
        let json = serde_json::to_string(&self.seeds)? + "\n";
        Ok(write_atomic(
            &self.checkpoint_dir.join(SEEDS),
            json.as_bytes(),
        )?)
    }

    /// The layout of the run whose checkpoint folder is `dir`, from its seeds.json (a folder
    /// without one, written by an older version, is a one-seed run of `seed`).
    pub fn recorded(dir: &Path, name: &str, seed: u64) -> Result<Self> {
        let path = dir.join(SEEDS);
        let seeds: Vec<u64> = match std::fs::read_to_string(&path) {
            Ok(text) => serde_json::from_str(&text)
                .with_context(|| format!("{} is not a list of seeds", path.display()))?,
            Err(_) => vec![seed],
        };
        if seeds.is_empty() {
            bail!("{} lists no seeds", path.display());
        }
        if let [_] = seeds.as_slice() {
            return Ok(Self::new(name, &seeds, Some(dir)));
        }
        let layout = Self::new(name, &seeds, dir.parent());
        if layout.checkpoint_dir != dir {
            bail!(
                "{} records seeds {seeds:?}, whose group folder would be {}",
                path.display(),
                layout.checkpoint_dir.display()
            );
        }
        Ok(layout)
    }
}

/// The resumable record of a run: the loop's state plus where its results go.
#[derive(Serialize, Deserialize)]
pub struct Checkpoint<E> {
    pub seeds: Vec<u64>,
    pub seed_dirs: Vec<PathBuf>,
    /// Wall and CPU seconds spent before this checkpoint (earlier sessions of the run).
    pub wall_s: f64,
    pub cpu_s: f64,
    pub state: TrainerState<E>,
}

impl<E: VecEnv + Serialize + DeserializeOwned> Checkpoint<E> {
    /// Reads `dir/checkpoint.bin`.
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join(CHECKPOINT);
        let bytes = std::fs::read(&path)
            .with_context(|| format!("cannot read checkpoint {}", path.display()))?;
        let ckpt: Self = postcard::from_bytes(&bytes).with_context(|| {
            format!(
                "checkpoint {} is damaged or from another version",
                path.display()
            )
        })?;
        // postcard is not self-describing: bytes of another version can decode into a
        // nonsensical state instead of failing. One env lane per seed is the cheap check.
        if ckpt.state.side.lanes() != ckpt.seeds.len() || ckpt.seeds.is_empty() {
            bail!(
                "checkpoint {} is damaged or from another version ({} seeds, {} env lanes)",
                path.display(),
                ckpt.seeds.len(),
                ckpt.state.side.lanes()
            );
        }
        Ok(ckpt)
    }

    /// Writes `dir/checkpoint.bin` atomically.
    pub fn write(&self, dir: &Path) -> Result<()> {
        write_postcard(&dir.join(CHECKPOINT), self)
    }
}
