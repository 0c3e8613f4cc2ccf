//! The tuning sweeps behind the classic-control configs of the strategies without published
//! hyperparameters (`cargo xtask benchmark --tune`).
//!
//! DQN runs CleanRL's published settings untouched. Adam LMCDQN, Bootstrapped DQN and
//! NoisyNet DQN share every setting with it except their exploration, and each tunes the
//! learning rate and one knob of its own exploration on a 2 x 2 grid, on every task, over
//! the tuning seeds 101-103 (disjoint from the benchmark's 1-10, so that the benchmark does
//! not score the seeds it was chosen on). The pick is the grid point with the highest mean
//! greedy score; a tie goes to the higher training score, then to the first in grid order.
//! Writes `<results>/tuning.csv`, a row per grid point; a test checks that every config
//! holds its task's pick.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use real_results::layout::{RUNS, combination_dir_name, combination_label};
use real_results::stats::mean_ci;

use super::{Entry, seed_runs};
use crate::tables::write_table;

/// A strategy's tuning grid: every combination of the axes' values (dotted config keys,
/// values as written in TOML).
pub(super) struct Tuning {
    pub algo: &'static str,
    pub axes: &'static [(&'static str, &'static [&'static str])],
}

pub(super) const TUNING: [Tuning; 3] = [
    Tuning {
        algo: "bootstrapped",
        axes: &[
            ("agent.lr", &["2.5e-4", "1e-3"]),
            ("agent.bootstrapped.n_heads", &["5", "10"]),
        ],
    },
    Tuning {
        algo: "lmcdqn",
        axes: &[
            ("agent.lr", &["2.5e-4", "1e-3"]),
            ("agent.lmcdqn.noise_scale", &["1e-3", "1e-2"]),
        ],
    },
    Tuning {
        algo: "noisynet",
        axes: &[
            ("agent.lr", &["2.5e-4", "1e-3"]),
            ("agent.noisynet.sigma0", &["0.1", "0.5"]),
        ],
    },
];

/// The seeds every grid point trains on.
pub(super) const TUNING_SEEDS: &str = "101..103";

/// The tuning grid of `algo`, if it has one.
pub(super) fn tuning_of(algo: &str) -> Option<&'static Tuning> {
    TUNING.iter().find(|t| t.algo == algo)
}

impl Tuning {
    /// The sweep's `grid` entries (`key=v1,v2`).
    pub(super) fn grid(&self) -> Vec<String> {
        self.axes
            .iter()
            .map(|(key, values)| format!("{key}={}", values.join(",")))
            .collect()
    }

    /// Every grid point, in the sweep's order (the last axis varies fastest).
    pub(super) fn points(&self) -> Vec<Vec<(&'static str, &'static str)>> {
        let mut points = vec![Vec::new()];
        for (key, values) in self.axes {
            points = points
                .into_iter()
                .flat_map(|point| {
                    values.iter().map(move |v| {
                        let mut p = point.clone();
                        p.push((*key, *v));
                        p
                    })
                })
                .collect();
        }
        points
    }
}

/// The tuning sweep's folder of a benchmark config.
pub(super) fn sweep_dir(results: &Path, e: &Entry) -> PathBuf {
    results.join("sweeps").join(format!("tune-{}", e.name()))
}

/// One grid point's scores over the tuning seeds.
pub(super) struct PointScore {
    /// `key=value` per axis, space-separated.
    pub setting: String,
    pub greedy: Vec<f64>,
    pub training: Vec<f64>,
}

impl PointScore {
    fn means(&self) -> (f64, f64) {
        (
            real_results::stats::mean(&self.greedy),
            real_results::stats::mean(&self.training),
        )
    }
}

/// The pick among `points` (in grid order): the highest mean greedy score, then the highest
/// mean training score, then the first.
pub(super) fn pick(points: &[PointScore]) -> Option<usize> {
    let mut best: Option<usize> = None;
    for (i, p) in points.iter().enumerate() {
        let better = best.is_none_or(|b| {
            let (g, t) = p.means();
            let (bg, bt) = points[b].means();
            g > bg || (g == bg && t > bt)
        });
        if better {
            best = Some(i);
        }
    }
    best
}

/// Writes `<results>/tuning.csv` from the tuning runs that exist; says each pick (of a
/// complete grid).
pub(super) fn write(results: &Path, entries: &[Entry]) -> Result<()> {
    let mut rows =
        vec!["algo,env,setting,seeds,greedy_mean,greedy_low,greedy_high,training_mean,pick,greedy_by_seed".to_string()];
    for e in entries {
        let Some(tuning) = tuning_of(&e.algo) else {
            continue;
        };
        let mut scores = Vec::new();
        for point in tuning.points() {
            let dir = sweep_dir(results, e)
                .join(RUNS)
                .join(combination_dir_name(&combination_label(&point)));
            let seeds = seed_runs(&dir)?;
            if seeds.is_empty() {
                continue;
            }
            let setting: Vec<String> = point.iter().map(|(k, v)| format!("{k}={v}")).collect();
            scores.push(PointScore {
                setting: setting.join(" "),
                greedy: seeds.iter().map(|s| s.greedy).collect(),
                training: seeds.iter().map(|s| s.training).collect(),
            });
        }
        // A pick only once every grid point has run: a partial grid names none.
        let complete = scores.len() == tuning.points().len();
        let chosen = pick(&scores).filter(|_| complete);
        for (i, s) in scores.iter().enumerate() {
            let (m, lo, hi) = mean_ci(&s.greedy).unwrap_or((f64::NAN, f64::NAN, f64::NAN));
            let by_seed: Vec<String> = s.greedy.iter().map(|g| format!("{g:.2}")).collect();
            rows.push(format!(
                "{},{},{},{},{m},{lo},{hi},{},{},{}",
                e.algo,
                e.task.kind,
                s.setting,
                s.greedy.len(),
                s.means().1,
                chosen == Some(i),
                by_seed.join(" ")
            ));
        }
        if let Some(i) = chosen {
            println!("{}: pick {}", e.name(), scores[i].setting);
        }
    }
    if rows.len() == 1 {
        bail!(
            "no finished tuning run under {}",
            results.join("sweeps").display()
        );
    }
    write_table(&results.join("tuning.csv"), &rows).context("writing the tuning table")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tables::split_csv_line;

    /// The value at a dotted `key` of a config file, following its `extends` chain.
    fn config_value(path: &Path, key: &str) -> Option<toml::Value> {
        let text = std::fs::read_to_string(path).unwrap();
        let table: toml::Table = toml::from_str(&text).unwrap();
        let mut value = Some(&table);
        let mut parts = key.split('.').peekable();
        while let Some(part) = parts.next() {
            let v = value.and_then(|t| t.get(part));
            match (v, parts.peek()) {
                (Some(v), None) => return Some(v.clone()),
                (Some(toml::Value::Table(t)), Some(_)) => value = Some(t),
                _ => break,
            }
        }
        let base = table.get("extends")?.as_str()?;
        config_value(&path.parent().unwrap().join(base), key)
    }

    fn number(v: &toml::Value) -> f64 {
        v.as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .unwrap()
    }

    #[test]
    fn grid_points_follow_the_sweeps_order() {
        let t = tuning_of("lmcdqn").unwrap();
        let labels: Vec<String> = t.points().iter().map(|p| combination_label(p)).collect();
        assert_eq!(
            labels[..2],
            [
                "agent.lr=2.5e-4,agent.lmcdqn.noise_scale=1e-3",
                "agent.lr=2.5e-4,agent.lmcdqn.noise_scale=1e-2"
            ]
        );
        assert_eq!(labels.len(), 4);
        let score = |g: &[f64], t: &[f64]| PointScore {
            setting: String::new(),
            greedy: g.to_vec(),
            training: t.to_vec(),
        };
        // The greedy mean first, the training mean on a tie, then the first.
        let points = [
            score(&[1.0, 3.0], &[0.0]),
            score(&[2.0, 2.0], &[1.0]),
            score(&[2.0], &[1.0]),
        ];
        assert_eq!(pick(&points), Some(1));
        assert_eq!(pick(&[]), None);
    }

    /// Every tuned config whose grid `tuning.csv` holds in full keeps its pick, the table's
    /// picks follow the rule, and a partial grid has none; every grid is complete.
    #[test]
    fn each_tuned_config_holds_its_pick() {
        let root = crate::repo();
        let text = std::fs::read_to_string(root.join("results/benchmarks/tuning.csv")).unwrap();
        let mut lines = text.lines();
        let header = split_csv_line(lines.next().unwrap());
        let col = |name: &str| header.iter().position(|h| h == name).unwrap();
        let rows: Vec<Vec<String>> = lines.map(split_csv_line).collect();
        let entries = super::super::entries(&root, &[]).unwrap();
        let tuned: Vec<&Entry> = entries
            .iter()
            .filter(|e| tuning_of(&e.algo).is_some())
            .collect();
        let mut checked = 0;
        for e in &tuned {
            let mine: Vec<&Vec<String>> = rows
                .iter()
                .filter(|r| r[col("algo")] == e.algo && r[col("env")] == e.task.kind)
                .collect();
            if mine.len() < tuning_of(&e.algo).unwrap().points().len() {
                // Its grid has not finished, so nothing is picked yet.
                assert!(
                    mine.iter().all(|r| r[col("pick")] == "false"),
                    "{}",
                    e.name()
                );
                continue;
            }
            let scores: Vec<PointScore> = mine
                .iter()
                .map(|r| PointScore {
                    setting: r[col("setting")].clone(),
                    greedy: vec![r[col("greedy_mean")].parse().unwrap()],
                    training: vec![r[col("training_mean")].parse().unwrap()],
                })
                .collect();
            let chosen = pick(&scores).unwrap();
            for (i, r) in mine.iter().enumerate() {
                assert_eq!(r[col("pick")] == "true", i == chosen, "{}", e.name());
            }
            for kv in scores[chosen].setting.split(' ') {
                let (key, value) = kv.split_once('=').unwrap();
                let configured = config_value(&e.config, key)
                    .unwrap_or_else(|| panic!("{} has no {key}", e.config.display()));
                assert_eq!(
                    number(&configured),
                    value.parse::<f64>().unwrap(),
                    "{}: {key} is not the tuning's pick",
                    e.config.display()
                );
            }
            checked += 1;
        }
        assert_eq!(
            checked,
            tuned.len(),
            "a config's grid is not in tuning.csv in full"
        );
    }
}
