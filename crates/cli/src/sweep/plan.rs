//! What a sweep is: its spec (the flags, or one `[[sweep]]` table of a plan), its axes and
//! combinations with their resolved configs, and which seeds of each still need training.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use real_results::layout::{
    self, CHECKPOINT, CONFIG, RUNS, SUMMARY, SWEEP, group_dir_name, seed_dir_name,
};
use serde::{Deserialize, Serialize};

use crate::config::RunConfig;
use crate::output::{SeedSummary, write_atomic};
use crate::train::parse_seeds;

/// One sweep: what the flags (or one `[[sweep]]` table of a plan) say.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct SweepSpec {
    pub(super) config: PathBuf,
    #[serde(default)]
    pub(super) grid: Vec<String>,
    pub(super) seeds: String,
    #[serde(default)]
    pub(super) set: Vec<String>,
    pub(super) out: Option<PathBuf>,
    /// The queue starts jobs of higher priority first.
    #[serde(default)]
    pub(super) priority: i64,
    /// At most this many seeds of a combination per `real train` process (default: all in
    /// one): smaller processes end sooner, so less is lost when a machine goes away.
    #[serde(default)]
    pub(super) seeds_per_run: Option<usize>,
}

/// `--plan`: several sweeps.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Plan {
    pub(super) sweep: Vec<SweepSpec>,
}

/// The sweeps of a plan file.
pub(super) fn read_plan(path: &Path) -> Result<Vec<SweepSpec>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read plan {}", path.display()))?;
    let plan: Plan =
        toml::from_str(&text).map_err(|e| anyhow!("plan {}: {}", path.display(), e.message()))?;
    if plan.sweep.is_empty() {
        bail!("plan {}: no [[sweep]] table", path.display());
    }
    Ok(plan.sweep)
}

/// A sweep ready to run: its seeds, axes, output folder and combinations.
pub(super) struct Sweep {
    pub(super) spec: SweepSpec,
    pub(super) seeds: Vec<u64>,
    pub(super) axes: Vec<Axis>,
    pub(super) root: PathBuf,
    pub(super) combos: Vec<Combination>,
}

/// One grid axis: a dotted config key and its values (as written, TOML syntax).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Axis {
    pub(super) key: String,
    pub(super) values: Vec<String>,
}

/// One point of the grid and what became of it.
pub(super) struct Combination {
    /// `(key, value)` per axis, in axis order.
    pub(super) assignment: Vec<(String, String)>,
    /// Folder of its runs: `<out>/runs/<label>`.
    pub(super) dir: PathBuf,
    /// The resolved config, or why there is none.
    pub(super) config: Result<RunConfig, String>,
    /// Set when its process fails.
    pub(super) failure: Option<String>,
}

impl Combination {
    pub(super) fn label(&self) -> String {
        layout::combination_label(&self.assignment)
    }

    pub(super) fn overrides(&self, base: &[String]) -> Vec<String> {
        let mut all = base.to_vec();
        all.extend(self.assignment.iter().map(|(k, v)| format!("{k}={v}")));
        all
    }
}

/// What one process of a combination does.
pub(super) enum Work {
    /// Train these seeds from scratch.
    Fresh(Vec<u64>),
    /// Continue from the checkpoint in this folder.
    Resume(PathBuf),
}

/// Provenance of a sweep, written next to its table.
#[derive(Serialize)]
pub(super) struct SweepRecord<'a> {
    pub(super) config: String,
    pub(super) grid: &'a [String],
    pub(super) set: &'a [String],
    pub(super) seeds: &'a [u64],
}

/// Parses a sweep's flags, resolves every combination's config and writes `sweep.json`.
pub(super) fn prepare(spec: SweepSpec) -> Result<Sweep> {
    let seeds = parse_seeds(&spec.seeds)?;
    let axes = spec
        .grid
        .iter()
        .map(|g| parse_axis(g))
        .collect::<Result<Vec<_>>>()?;
    // The base config must be sound on its own; each combination is then checked by itself.
    let base = RunConfig::load(&spec.config, &spec.set)?;
    let root = spec
        .out
        .clone()
        .unwrap_or_else(|| Path::new("results/sweeps").join(&base.name));
    let combos: Vec<Combination> = product(&axes)
        .into_iter()
        .map(|assignment| {
            let mut c = Combination {
                assignment,
                dir: PathBuf::new(),
                config: Err(String::new()),
                failure: None,
            };
            c.dir = root
                .join(RUNS)
                .join(layout::combination_dir_name(&c.label()));
            c.config = RunConfig::load(&spec.config, &c.overrides(&spec.set))
                .map_err(|e| format!("{e:#}"));
            c
        })
        .collect();
    let record = SweepRecord {
        config: spec.config.display().to_string(),
        grid: &spec.grid,
        set: &spec.set,
        seeds: &seeds,
    };
    write_atomic(
        &root.join(SWEEP),
        (serde_json::to_string_pretty(&record)? + "\n").as_bytes(),
    )?;
    Ok(Sweep {
        spec,
        seeds,
        axes,
        root,
        combos,
    })
}

impl Sweep {
    /// Per combination, the summaries its seeds have recorded.
    pub(super) fn recorded(&self) -> Vec<Vec<Option<SeedSummary>>> {
        self.combos
            .iter()
            .map(|c| seed_summaries(c, &self.seeds))
            .collect()
    }

    /// How a combination is named in progress lines: prefixed by the sweep's folder name
    /// when several sweeps share the queue.
    pub(super) fn label(&self, combo: &Combination, named: bool) -> String {
        match named {
            false => combo.label(),
            true => {
                let name = self.root.file_name().map_or_else(
                    || self.root.display().to_string(),
                    |n| n.to_string_lossy().to_string(),
                );
                format!("{name}/{}", combo.label())
            }
        }
    }
}

/// `key=v1,v2,...`; commas inside brackets or quotes belong to the value (`hidden=[32,32]`).
pub(super) fn parse_axis(spec: &str) -> Result<Axis> {
    let (key, values) = spec
        .split_once('=')
        .ok_or_else(|| anyhow!("--grid {spec:?}: expected key=v1,v2,..."))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(str::is_empty) {
        bail!("--grid {spec:?}: bad key {key:?}");
    }
    let mut out = Vec::new();
    let (mut depth, mut quoted, mut current) = (0i32, false, String::new());
    for ch in values.chars() {
        match ch {
            '"' => quoted = !quoted,
            '[' if !quoted => depth += 1,
            ']' if !quoted => depth -= 1,
            ',' if !quoted && depth == 0 => {
                out.push(std::mem::take(&mut current).trim().to_string());
                continue;
            }
            _ => {}
        }
        current.push(ch);
    }
    out.push(current.trim().to_string());
    if out.iter().any(String::is_empty) {
        bail!("--grid {spec:?}: empty value");
    }
    Ok(Axis {
        key: key.to_string(),
        values: out,
    })
}

/// Every combination of the axes' values, the last axis varying fastest.
pub(super) fn product(axes: &[Axis]) -> Vec<Vec<(String, String)>> {
    let mut out = vec![Vec::new()];
    for axis in axes {
        out = out
            .into_iter()
            .flat_map(|prefix| {
                axis.values.iter().map(move |v| {
                    let mut next = prefix.clone();
                    next.push((axis.key.clone(), v.clone()));
                    next
                })
            })
            .collect();
    }
    out
}

/// Folder of `seed` in a combination's folder (what `real train` makes of `--out`).
pub(super) fn seed_dir(dir: &Path, config: &RunConfig, seed: u64) -> PathBuf {
    dir.join(seed_dir_name(&config.name, seed))
}

/// Which seeds still need training, as the processes that train them: the missing seeds
/// in order, `per_run` at most to a process (all at once without), each resuming from a
/// checkpoint of exactly its seeds if there is one. Empty when every seed is done. A seed
/// counts as done only if its summary exists and its recorded config is this one, so
/// editing the base config never silently reuses stale results.
pub(super) fn work(
    config: &RunConfig,
    dir: &Path,
    seeds: &[u64],
    per_run: Option<usize>,
) -> Vec<Work> {
    let mut missing = Vec::new();
    for &seed in seeds {
        let sdir = seed_dir(dir, config, seed);
        // A recorded failure counts as done: the run is a function of its config and seed,
        // so it would fail again.
        let done = sdir.join(SUMMARY).exists() && records(&sdir, config, seed);
        if !done {
            missing.push(seed);
        }
    }
    let per_run = per_run.unwrap_or(missing.len()).max(1);
    missing
        .chunks(per_run)
        .map(|seeds| {
            let ckpt_dir = match seeds {
                [seed] => seed_dir(dir, config, *seed),
                many => dir.join(group_dir_name(&config.name, many)),
            };
            if ckpt_dir.join(CHECKPOINT).exists() && records(&ckpt_dir, config, seeds[0]) {
                Work::Resume(ckpt_dir)
            } else {
                Work::Fresh(seeds.to_vec())
            }
        })
        .collect()
}

/// Whether `dir/config.toml` records `config` with `seed`: compared as parsed, resolved
/// configs, so a file written by an older version that lacked a sub-table it did not use
/// (filled with its default when read) still counts, and any changed value does not.
pub(super) fn records(dir: &Path, config: &RunConfig, seed: u64) -> bool {
    let expected = RunConfig {
        seed,
        ..config.clone()
    }
    .resolved();
    RunConfig::load(&dir.join(CONFIG), &[]).is_ok_and(|recorded| recorded.resolved() == expected)
}

/// Per-seed summaries of a combination that exist, finished or failed.
pub(super) fn seed_summaries(combo: &Combination, seeds: &[u64]) -> Vec<Option<SeedSummary>> {
    let Ok(config) = &combo.config else {
        return vec![None; seeds.len()];
    };
    seeds
        .iter()
        .map(|&seed| SeedSummary::read(&seed_dir(&combo.dir, config, seed)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_values_split_on_top_level_commas_only() {
        let axis = parse_axis("agent.hidden=[32,32],[64, 64]").unwrap();
        assert_eq!(axis.key, "agent.hidden");
        assert_eq!(axis.values, vec!["[32,32]", "[64, 64]"]);
        let axis = parse_axis("agent.lr = 1e-3, 3e-4").unwrap();
        assert_eq!(axis.values, vec!["1e-3", "3e-4"]);
        assert!(parse_axis("agent.lr").is_err());
        assert!(parse_axis("agent.lr=1e-3,").is_err());
        assert!(parse_axis(".lr=1").is_err());
    }

    #[test]
    fn the_product_has_every_combination_last_axis_fastest() {
        let axes = [parse_axis("a=1,2").unwrap(), parse_axis("b=x,y,z").unwrap()];
        let p = product(&axes);
        assert_eq!(p.len(), 6);
        assert_eq!(
            p[0],
            vec![("a".into(), "1".into()), ("b".into(), "x".into())]
        );
        assert_eq!(
            p[5],
            vec![("a".into(), "2".into()), ("b".into(), "z".into())]
        );
        assert_eq!(product(&[]), vec![Vec::<(String, String)>::new()]);
    }
}
