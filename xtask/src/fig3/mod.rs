//! The DBS tables of paper Fig. 3 over training seeds: the C tuning (`tables/dbs-c.csv`), and
//! at each strategy's chosen C the standard and the REAL controller with the baselines
//! (`tables/fig3.csv`, and one row per seed in `tables/fig3-seeds.csv`).
//!
//! A seed's value of a metric is its controller's mean over its test networks (the time-line
//! report in its summary.json); a controller's mean, standard error and Student's t 95%
//! interval are over those per-seed values, so they measure how training varies, not only the
//! networks it is tested on. The baselines (untreated, healthy, open loop) are not trained and
//! are deterministic per test network: they are recorded once, on the test networks of every
//! seed of the first chosen run, and their statistics are over those networks.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};
use real_results::layout::{CHECKPOINT, CONFIG, SEEDS, columns};
use real_results::stats::SeedStats;

use crate::landscape::Reference;
use crate::protocol::Protocol;

use crate::tables::{
    ADVERSARIAL_TRAINING, STIMULATION_COST, STRONGEST, TRAINED, UNATTACKED, baseline_stem,
    combination_dir, dbs_run_name, dirs_with, seed_dir, seed_summaries, timeline_stem_of,
    write_table,
};
use crate::{real_binary, repo};

mod attack;
mod tuning;

use attack::attack_rows;
pub use tuning::{Tuned, candidates, choose_cost, chosen_cost, real_sweep, tuned, tuning_sweep};

/// The metrics of a Fig. 3 test: column name, and the field of the time-line report (and of
/// each time line's summary in it).
pub const METRICS: [(&str, &str); 4] = [
    (columns::EI, "error_index"),
    (columns::HZ, "frequency_hz"),
    (columns::BETA, "beta_normalised"),
    (columns::REWARD, "reward"),
];

/// The index of the reward in [`METRICS`].
const REWARD: usize = 3;

/// The time-line tests of a DBS run's controller: unattacked, under the trained attacker and
/// under the strongest one (runs with constant attackers).
pub const TESTS: [&str; 3] = [UNATTACKED, TRAINED, STRONGEST];

/// The baselines of Fig. 3: `real eval --timeline --stimulation <name>` on a chosen run.
pub const BASELINES: [(&str, &str); 3] = [
    ("untreated", "untreated PD"),
    ("healthy", "healthy"),
    ("130", "open loop 130 Hz"),
];

/// The header of `tables/fig3-seeds.csv`: each seed's means of [`METRICS`], then its reward
/// against the landscape's ([`crate::landscape::Reference`]): the best constant policy's at
/// the same C and reading and the regret (that reward minus the seed's), open-loop 130 Hz's
/// and the regret against it.
pub const FIG3_SEEDS_HEADER: &str = "stimulation,training,stimulation_cost,test,seed,timelines,\
ei,hz,beta,reward,best_constant_hz,best_constant_reward,regret,open_loop_reward,regret_130";

/// The per-seed quantities against the landscape, after [`METRICS`] in the tables.
const REGRETS: [&str; 2] = ["regret", "regret_130"];

/// What the landscape says a controller at cost `cost` could earn: the best constant
/// frequency and its reward, and open-loop 130 Hz's reward.
#[derive(Debug, Clone, Copy, Default)]
struct Yardstick {
    best: Option<(f64, f64)>,
    open_loop: Option<f64>,
}

impl Yardstick {
    fn of(reference: Option<&Reference>, reading: Option<&(String, String)>, cost: &str) -> Self {
        let (Some(reference), Some(reading), Ok(cost)) = (reference, reading, cost.parse::<f64>())
        else {
            return Self::default();
        };
        Self {
            best: reference.best(reading, cost),
            open_loop: reference.open_loop(reading, cost),
        }
    }

    /// `(seed, regret)` against the best constant policy (`which` 0) or open loop (1) of
    /// each seed's reward in `rewards`.
    fn regrets(&self, rewards: &[(u64, f64)], which: usize) -> Vec<(u64, f64)> {
        let against = match which {
            0 => self.best.map(|b| b.1),
            _ => self.open_loop,
        };
        match against {
            Some(r) => rewards.iter().map(|&(seed, v)| (seed, r - v)).collect(),
            None => Vec::new(),
        }
    }
}

/// The reading of P_beta (`env.beta_source`, `env.beta_normalisation`) the runs under a
/// sweep combination folder were trained with, from their config.toml.
pub fn reading_of(combination: &Path) -> Result<Option<(String, String)>> {
    for dir in dirs_with(combination, CONFIG) {
        let path = dir.join(CONFIG);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let config: toml::Value =
            toml::from_str(&text).with_context(|| format!("{} is not TOML", path.display()))?;
        let field = |k: &str| {
            config["env"]
                .get(k)
                .and_then(|v| v.as_str())
                .map(String::from)
        };
        if let (Some(source), Some(normalisation)) =
            (field("beta_source"), field("beta_normalisation"))
        {
            return Ok(Some((source, normalisation)));
        }
    }
    Ok(None)
}

/// One test of one seed's controller: how many test networks, and each metric's mean over
/// them ([`METRICS`] order; an EI is `None` where no window had an SMC pulse).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TestMeans {
    pub timelines: usize,
    pub metrics: [Option<f64>; 4],
}

/// The time-line tests of one finished seed, by test ([`TESTS`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SeedTests {
    pub seed: u64,
    pub tests: BTreeMap<String, TestMeans>,
}

/// Every finished seed of the combination folder `combination` with time lines, by seed.
pub fn seed_tests(combination: &Path) -> Result<Vec<SeedTests>> {
    let mut out = Vec::new();
    for (path, json) in seed_summaries(combination)? {
        // A failed seed's summary has neither.
        let (Some(seed), Some(reports)) = (json["seed"].as_u64(), json["timeline"].as_array())
        else {
            continue;
        };
        let mut tests = BTreeMap::new();
        for report in reports {
            let (Some(test), Some(timelines)) =
                (report["adversary"].as_str(), report["timelines"].as_u64())
            else {
                bail!("{}: a time line without adversary or count", path.display());
            };
            let metrics = METRICS.map(|(_, field)| report[field]["mean"].as_f64());
            tests.insert(
                test.to_string(),
                TestMeans {
                    timelines: timelines as usize,
                    metrics,
                },
            );
        }
        out.push(SeedTests { seed, tests });
    }
    out.sort_by_key(|s| s.seed);
    Ok(out)
}

/// `(seed, value)` of metric `metric` ([`METRICS`] index) of `test` over `seeds`, where it
/// has one.
pub fn seed_values(seeds: &[SeedTests], test: &str, metric: usize) -> Vec<(u64, f64)> {
    seeds
        .iter()
        .filter_map(|s| Some((s.seed, s.tests.get(test)?.metrics[metric]?)))
        .collect()
}

/// The columns of one quantity: `<name>_mean,_se,_ci95_low,_ci95_high`, then its value per
/// seed, `<name>_seed_<k>`.
fn block_header(name: &str, seeds: &[u64]) -> String {
    let stats = [
        columns::MEAN,
        columns::SE,
        columns::CI95_LOW,
        columns::CI95_HIGH,
    ];
    let mut cells: Vec<String> = stats.iter().map(|s| format!("{name}_{s}")).collect();
    cells.extend(
        seeds
            .iter()
            .map(|&k| format!("{name}_{}", columns::seed(k))),
    );
    cells.join(",")
}

/// The cells of [`block_header`]: the statistics of `samples` (empty if there are none),
/// then the value of each of `seeds` in `per_seed` (empty where it has none).
fn block_cells(samples: &[f64], per_seed: &[(u64, f64)], seeds: &[u64]) -> String {
    let mut cells = match SeedStats::of(samples) {
        Some(s) => vec![
            s.mean.to_string(),
            s.standard_error.to_string(),
            s.ci95.0.to_string(),
            s.ci95.1.to_string(),
        ],
        None => vec![String::new(); 4],
    };
    for k in seeds {
        let value = per_seed.iter().find(|(seed, _)| seed == k);
        cells.push(value.map_or(String::new(), |(_, v)| v.to_string()));
    }
    cells.join(",")
}

/// The cells of one quantity over training seeds: statistics of the per-seed values, then
/// each seed's value.
fn over_seeds(per_seed: &[(u64, f64)], seeds: &[u64]) -> String {
    let values: Vec<f64> = per_seed.iter().map(|(_, v)| *v).collect();
    block_cells(&values, per_seed, seeds)
}

/// Every seed of any of `groups`, sorted.
fn all_seeds<'a>(groups: impl IntoIterator<Item = &'a [SeedTests]>) -> Vec<u64> {
    let mut seeds: Vec<u64> = groups
        .into_iter()
        .flat_map(|g| g.iter().map(|s| s.seed))
        .collect();
    seeds.sort_unstable();
    seeds.dedup();
    seeds
}

/// Per strategy, the DBS runs Fig. 3 shows: the seed folders of the standard runs at the
/// chosen C and of the REAL runs at that C.
pub struct DbsChoice {
    pub algo: String,
    pub cost: String,
    pub standard: Vec<PathBuf>,
    pub real: Vec<PathBuf>,
    /// The standard runs' folder of the most seeds ([`group_dir`]): `real eval --timeline`
    /// records the baselines there, on the test networks of each of its seeds.
    pub group: Option<PathBuf>,
}

/// The run folder under the combination folder `combination` of the most seeds (by its
/// seeds.json; of equal ones, the first by name), if any: a checkpoint folder, or one
/// restored from the run records without its checkpoint, alike, so that every machine
/// picks the same folder.
pub fn group_dir(combination: &Path) -> Result<Option<PathBuf>> {
    let mut best: Option<(usize, PathBuf)> = None;
    let mut dirs = dirs_with(combination, CHECKPOINT);
    dirs.extend(dirs_with(combination, SEEDS));
    dirs.sort();
    dirs.dedup();
    for dir in dirs {
        let path = dir.join(SEEDS);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let seeds: Vec<u64> = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a list of seeds", path.display()))?;
        if best.as_ref().is_none_or(|(n, _)| seeds.len() > *n) {
            best = Some((seeds.len(), dir));
        }
    }
    Ok(best.map(|(_, dir)| dir))
}

/// The seed folders of `seeds` of `algo`'s runs in the combination `key = value` of `sweep`.
fn seed_dirs(
    sweep: &Path,
    key: &str,
    value: &str,
    algo: &str,
    seeds: &[SeedTests],
) -> Vec<PathBuf> {
    let run = dbs_run_name(algo);
    seeds
        .iter()
        .map(|s| seed_dir(sweep, key, value, &run, s.seed))
        .collect()
}

/// The seeds of the controllers a chosen strategy shows, by training (`standard`, `real`).
type Controllers = [(&'static str, Vec<SeedTests>); 2];

/// Per strategy, every completed C of its tuning sweep.
type TuningRows = Vec<(String, Tuned)>;

/// Writes `<results>/tables/dbs-c.csv`, `fig3.csv` and `fig3-seeds.csv` from
/// `<results>/sweeps`, recording the baselines on the first chosen run if they are missing;
/// returns the chosen runs. Without any C-tuning run it writes nothing (so tables committed
/// from another machine's runs stay).
pub fn fig3_table(results: &Path, algos: &[String], protocol: &Protocol) -> Result<Vec<DbsChoice>> {
    let sweeps = results.join("sweeps");
    let (tuning_rows, chosen) = choose_runs(&sweeps, algos, protocol)?;
    if tuning_rows.is_empty() {
        println!(
            "no DBS runs under {}: the Fig. 3 tables stay as they are",
            sweeps.display()
        );
        return Ok(Vec::new());
    }
    let reference = Reference::find(results)?;
    let yardstick = |algo: &str, cost: &str| {
        let reading = tuning_rows
            .iter()
            .find(|(a, t)| a == algo && t.cost == cost)
            .and_then(|(_, t)| t.reading.clone());
        Yardstick::of(reference.as_ref(), reading.as_ref(), cost)
    };
    write_table(
        &results.join("tables/dbs-c.csv"),
        &dbs_c_rows(&tuning_rows, reference.as_ref()),
    )?;
    let seeds = all_seeds(
        chosen
            .iter()
            .flat_map(|(_, groups)| groups.iter().map(|(_, s)| s.as_slice())),
    );
    let mut header =
        format!("stimulation,training,{STIMULATION_COST_COLUMN},test,n_seeds,timelines");
    for name in METRICS.map(|(m, _)| m).iter().chain(&REGRETS) {
        header += &format!(",{}", block_header(name, &seeds));
    }
    let mut fig3 = vec![header];
    let mut per_seed = vec![FIG3_SEEDS_HEADER.to_string()];
    for (choice, groups) in &chosen {
        let yardstick = yardstick(&choice.algo, &choice.cost);
        for (training, group) in groups {
            for test in TESTS {
                let key = format!("{},{training},{},{test}", choice.algo, choice.cost);
                if let Some(line) = fig3_row(&key, group, test, &yardstick, &seeds) {
                    fig3.push(line);
                    per_seed.extend(fig3_seed_rows(&key, group, test, &yardstick));
                }
            }
        }
    }
    let choices: Vec<DbsChoice> = chosen.into_iter().map(|(c, _)| c).collect();
    if let Some(first) = choices.first()
        && let Some(dir) = &first.group
    {
        // Against the landscape at the first chosen run's C, per network.
        let yardstick = yardstick(&first.algo, &first.cost);
        fig3.extend(baseline_rows(dir, &yardstick, &seeds)?);
    }
    write_table(&results.join("tables/fig3.csv"), &fig3)?;
    write_table(&results.join("tables/fig3-seeds.csv"), &per_seed)?;
    write_table(
        &results.join("tables/fig3-attack.csv"),
        &attack_rows(&choices)?,
    )?;
    Ok(choices)
}

/// Every strategy's completed C values, and for each strategy whose tuning chose a C, the
/// chosen runs and their controllers' tests.
fn choose_runs(
    sweeps: &Path,
    algos: &[String],
    protocol: &Protocol,
) -> Result<(TuningRows, Vec<(DbsChoice, Controllers)>)> {
    let mut tuning_rows: TuningRows = Vec::new();
    let mut chosen: Vec<(DbsChoice, Controllers)> = Vec::new();
    for algo in algos {
        let sweep = tuning_sweep(sweeps, algo);
        let tuned = tuned(&sweep)?;
        if let Some(cost) =
            choose_cost(&candidates(&tuned), protocol.dbs.effective_ei).map(str::to_string)
        {
            println!("{algo}: chosen C = {cost}");
            let standard = tuned
                .iter()
                .find(|t| t.cost == cost)
                .map(|t| t.seeds.clone())
                .unwrap_or_default();
            let real_dir = real_sweep(sweeps, algo);
            let real = seed_tests(&combination_dir(&real_dir, ADVERSARIAL_TRAINING, "true"))?;
            let choice = DbsChoice {
                algo: algo.clone(),
                standard: seed_dirs(&sweep, STIMULATION_COST, &cost, algo, &standard),
                real: seed_dirs(&real_dir, ADVERSARIAL_TRAINING, "true", algo, &real),
                group: group_dir(&combination_dir(&sweep, STIMULATION_COST, &cost))?,
                cost,
            };
            chosen.push((choice, [("standard", standard), ("real", real)]));
        }
        tuning_rows.extend(tuned.into_iter().map(|t| (algo.clone(), t)));
    }
    Ok((tuning_rows, chosen))
}

/// A number as a cell, empty for none.
fn cell(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| v.to_string())
}

/// The cells of every metric and regret of `test` over the seeds of `group`.
fn metric_cells(group: &[SeedTests], test: &str, yardstick: &Yardstick, seeds: &[u64]) -> String {
    let mut out = String::new();
    for m in 0..METRICS.len() {
        out += &format!(",{}", over_seeds(&seed_values(group, test, m), seeds));
    }
    let rewards = seed_values(group, test, REWARD);
    for which in 0..REGRETS.len() {
        out += &format!(
            ",{}",
            over_seeds(&yardstick.regrets(&rewards, which), seeds)
        );
    }
    out
}

/// `dbs-c.csv`: one row per strategy and C of the tuning, every test's metrics and regrets.
fn dbs_c_rows(tuning_rows: &TuningRows, reference: Option<&Reference>) -> Vec<String> {
    let seeds = all_seeds(tuning_rows.iter().map(|(_, t)| t.seeds.as_slice()));
    let mut header = format!(
        "algo,{STIMULATION_COST_COLUMN},n_seeds,final_return_mean,final_return_se,\
         best_constant_hz,best_constant_reward,open_loop_reward"
    );
    for test in TESTS {
        for name in METRICS.map(|(m, _)| m).iter().chain(&REGRETS) {
            header += &format!(",{}", block_header(&format!("{test}_{name}"), &seeds));
        }
    }
    let mut rows = vec![header];
    for (algo, t) in tuning_rows {
        let yardstick = Yardstick::of(reference, t.reading.as_ref(), &t.cost);
        let mut line = format!(
            "{algo},{},{},{},{},{},{}",
            t.cost,
            t.seeds.len(),
            t.final_return,
            cell(yardstick.best.map(|b| b.0)),
            cell(yardstick.best.map(|b| b.1)),
            cell(yardstick.open_loop)
        );
        for test in TESTS {
            line += &metric_cells(&t.seeds, test, &yardstick, &seeds);
        }
        rows.push(line);
    }
    rows
}

/// The `fig3.csv` row of `test` over the controllers of `group` (`key`: its first four
/// cells), none if no controller has that test.
fn fig3_row(
    key: &str,
    group: &[SeedTests],
    test: &str,
    yardstick: &Yardstick,
    seeds: &[u64],
) -> Option<String> {
    let with_test: Vec<&TestMeans> = group.iter().filter_map(|s| s.tests.get(test)).collect();
    let timelines = with_test.iter().map(|t| t.timelines).max()?;
    Some(format!(
        "{key},{},{timelines}{}",
        with_test.len(),
        metric_cells(group, test, yardstick, seeds)
    ))
}

/// The `fig3-seeds.csv` rows of `test`, one per controller of `group` that has it.
fn fig3_seed_rows(
    key: &str,
    group: &[SeedTests],
    test: &str,
    yardstick: &Yardstick,
) -> Vec<String> {
    let best = yardstick.best;
    let open_loop = yardstick.open_loop;
    group
        .iter()
        .filter_map(|s| Some((s, s.tests.get(test)?)))
        .map(|(s, t)| {
            let values: Vec<String> = t.metrics.iter().map(|&v| cell(v)).collect();
            let reward = t.metrics[REWARD];
            format!(
                "{key},{},{},{},{},{},{},{},{}",
                s.seed,
                t.timelines,
                values.join(","),
                cell(best.map(|b| b.0)),
                cell(best.map(|b| b.1)),
                cell(best.zip(reward).map(|(b, r)| b.1 - r)),
                cell(open_loop),
                cell(open_loop.zip(reward).map(|(o, r)| o - r)),
            )
        })
        .collect()
}

/// The `fig3.csv` rows of the open-loop baselines, recorded (if missing) on the test
/// networks of the run in `dir`: statistics over networks.
fn baseline_rows(dir: &Path, yardstick: &Yardstick, seeds: &[u64]) -> Result<Vec<String>> {
    record_baselines(dir)?;
    let mut rows = Vec::new();
    for (stimulation, _) in BASELINES {
        let file = dir.join(format!("{}.json", baseline_stem(stimulation)));
        let networks = network_values(&file)?;
        let mut line = format!("{stimulation},none,,{UNATTACKED},0,{}", networks.len());
        for m in 0..METRICS.len() {
            let samples: Vec<f64> = networks.iter().filter_map(|n| n[m]).collect();
            line += &format!(",{}", block_cells(&samples, &[], seeds));
        }
        let rewards: Vec<(u64, f64)> = networks
            .iter()
            .filter_map(|n| n[REWARD])
            .enumerate()
            .map(|(i, r)| (i as u64, r))
            .collect();
        for which in 0..REGRETS.len() {
            let samples: Vec<f64> = yardstick
                .regrets(&rewards, which)
                .into_iter()
                .map(|(_, v)| v)
                .collect();
            line += &format!(",{}", block_cells(&samples, &[], seeds));
        }
        rows.push(line);
    }
    Ok(rows)
}

/// The column of the stimulation cost in this module's tables.
const STIMULATION_COST_COLUMN: &str = "stimulation_cost";

/// Records every missing baseline on the test networks of the run in `dir`.
fn record_baselines(dir: &Path) -> Result<()> {
    let mut real = None;
    for (stimulation, _) in BASELINES {
        let file = dir.join(format!("{}.json", baseline_stem(stimulation)));
        if file.exists() {
            continue;
        }
        let binary = match &real {
            Some(binary) => binary,
            None => real.insert(real_binary(&repo(), &[])?),
        };
        let status = Command::new(binary)
            .args(["eval", "--timeline", "--stimulation", stimulation, "--run"])
            .arg(dir)
            .status()?;
        if !status.success() {
            bail!(
                "real eval --timeline --stimulation {stimulation} --run {} failed",
                dir.display()
            );
        }
    }
    Ok(())
}

/// Each time line's metrics ([`METRICS`] order) of a time-line report (`per_timeline`): one
/// per test network of each seed.
fn network_values(path: &Path) -> Result<Vec<[Option<f64>; 4]>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let json: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a time-line report", path.display()))?;
    let Some(timelines) = json["per_timeline"].as_array() else {
        bail!("{}: no per_timeline", path.display());
    };
    Ok(timelines
        .iter()
        .map(|t| METRICS.map(|(_, field)| t[field].as_f64()))
        .collect())
}

/// The controllers' time-line CSVs of a test, one per seed folder that recorded it.
pub fn timeline_csvs(runs: &[PathBuf], test: &str) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for run in runs {
        if let Some(stem) = timeline_stem_of(run, test)? {
            out.push(run.join(format!("{stem}.csv")));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use real_results::layout::SUMMARY;

    fn seed(seed: u64, ei: Option<f64>, hz: f64) -> SeedTests {
        let means = TestMeans {
            timelines: 10,
            metrics: [ei, Some(hz), Some(0.5), Some(-1.0)],
        };
        SeedTests {
            seed,
            tests: BTreeMap::from([(UNATTACKED.to_string(), means)]),
        }
    }

    #[test]
    fn the_cost_is_the_lowest_frequency_below_the_ei_threshold_else_the_lowest_ei() {
        let c = |cost: &str, ei: f64, hz: f64| (cost.to_string(), ei, hz);
        let some_below = [
            c("0.09", 0.05, 120.0),
            c("0.13", 0.08, 90.0),
            c("0.17", 0.2, 40.0),
        ];
        assert_eq!(choose_cost(&some_below, 0.1), Some("0.13"));
        let none_below = [
            c("0.09", 0.15, 120.0),
            c("0.13", 0.3, 90.0),
            c("0.17", 0.4, 40.0),
        ];
        assert_eq!(choose_cost(&none_below, 0.1), Some("0.09"));
        assert_eq!(choose_cost(&[], 0.1), None);
    }

    #[test]
    fn the_rule_applies_to_the_means_over_seeds() {
        // At 0.13, one seed is far above the threshold: the seed mean 0.12 is not below 0.1,
        // though two of three seeds are; at 0.09 every seed is.
        let tuned = |cost: &str, seeds: Vec<SeedTests>| Tuned {
            cost: cost.into(),
            final_return: ",".into(),
            seeds,
            reading: None,
        };
        let tuning = [
            tuned(
                "0.09",
                vec![seed(1, Some(0.05), 130.0), seed(2, Some(0.07), 110.0)],
            ),
            tuned(
                "0.13",
                vec![
                    seed(1, Some(0.02), 60.0),
                    seed(2, Some(0.04), 50.0),
                    seed(3, Some(0.3), 40.0),
                ],
            ),
            // A seed without EI (no SMC pulse) counts for the frequency only.
            tuned("0.17", vec![seed(1, None, 20.0), seed(2, Some(0.5), 30.0)]),
        ];
        let c = candidates(&tuning);
        assert_eq!(c.len(), 3);
        assert_eq!(c[0].0, "0.09");
        assert!((c[0].1 - 0.06).abs() < 1e-12 && (c[0].2 - 120.0).abs() < 1e-12);
        assert!((c[1].1 - 0.12).abs() < 1e-12 && (c[1].2 - 50.0).abs() < 1e-12);
        assert!((c[2].1 - 0.5).abs() < 1e-12 && (c[2].2 - 25.0).abs() < 1e-12);
        assert_eq!(choose_cost(&c, 0.1), Some("0.09"));
    }

    #[test]
    fn a_block_has_the_statistics_over_seeds_then_each_seeds_value() {
        let seeds = [1, 2, 3];
        assert_eq!(
            block_header("none_ei", &seeds),
            "none_ei_mean,none_ei_se,none_ei_ci95_low,none_ei_ci95_high,\
             none_ei_seed_1,none_ei_seed_2,none_ei_seed_3"
        );
        // Seeds 1 and 3: mean 0.2, se = sd / sqrt(2) = 0.1; Student's t with one degree of
        // freedom, 0.2 -+ 12.706 x 0.1.
        let cells = over_seeds(&[(1, 0.1), (3, 0.3)], &seeds);
        let parsed: Vec<Option<f64>> = cells.split(',').map(|c| c.parse().ok()).collect();
        let close = |i: usize, v: f64| (parsed[i].unwrap() - v).abs() < 1e-12;
        assert!(
            close(0, 0.2)
                && close(1, 0.1)
                && close(2, 0.2 - 1.2706204736174698)
                && close(3, 0.2 + 1.2706204736174698),
            "{cells}"
        );
        assert_eq!(parsed[4..], [Some(0.1), None, Some(0.3)]);
        assert_eq!(over_seeds(&[], &seeds), ",,,,,,");
    }

    #[test]
    fn without_runs_the_tables_stay_as_they_are() {
        let tmp = tempfile::tempdir().unwrap();
        let table = tmp.path().join("tables/fig3.csv");
        std::fs::create_dir_all(table.parent().unwrap()).unwrap();
        std::fs::write(&table, "committed\n").unwrap();
        let algos = ["dqn".to_string()];
        let protocol = Protocol::load(&crate::repo()).unwrap();
        assert!(
            fig3_table(tmp.path(), &algos, &protocol)
                .unwrap()
                .is_empty()
        );
        assert_eq!(std::fs::read_to_string(&table).unwrap(), "committed\n");
        assert!(!tmp.path().join("tables/dbs-c.csv").exists());
    }

    #[test]
    fn the_baselines_folder_is_the_one_of_the_most_seeds() {
        let tmp = tempfile::tempdir().unwrap();
        assert_eq!(group_dir(tmp.path()).unwrap(), None);
        let folder = |name: &str, seeds: Option<&str>, checkpoint: bool| {
            let dir = tmp.path().join(name);
            std::fs::create_dir_all(&dir).unwrap();
            if checkpoint {
                std::fs::write(dir.join(CHECKPOINT), "").unwrap();
            }
            if let Some(seeds) = seeds {
                std::fs::write(dir.join(SEEDS), seeds).unwrap();
            }
            dir
        };
        // Seed 1 alone, then seeds 2 to 4 together (a sweep resumed with more seeds).
        folder("dbs-seed1", Some("[1]"), true);
        let group = folder("dbs-seeds2_3_4", Some("[2,3,4]"), true);
        std::fs::create_dir_all(tmp.path().join("dbs-seed5")).unwrap();
        assert_eq!(group_dir(tmp.path()).unwrap(), Some(group.clone()));
        // A group restored from the run records, without its checkpoint, counts alike: of
        // groups of as many seeds the first by name, wherever the weights are.
        folder("dbs-seeds6_7_8", Some("[6,7,8]"), false);
        assert_eq!(group_dir(tmp.path()).unwrap(), Some(group));
        let restored = folder("dbs-seeds10_11_12_13", Some("[10,11,12,13]"), false);
        assert_eq!(group_dir(tmp.path()).unwrap(), Some(restored));
        folder("dbs-broken", None, true);
        let e = format!("{:#}", group_dir(tmp.path()).unwrap_err());
        assert!(e.contains("dbs-broken") && e.contains(SEEDS), "{e}");
    }

    #[test]
    fn a_seeds_tests_come_from_its_summary() {
        let tmp = tempfile::tempdir().unwrap();
        let write = |dir: &str, text: &str| {
            let dir = tmp.path().join(dir);
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(dir.join(SUMMARY), text).unwrap();
        };
        write(
            "dbs-seed2",
            r#"{"seed": 2, "timeline": [
                {"adversary": "none", "timelines": 10, "error_index": null,
                 "frequency_hz": {"mean": 45.0, "se": 1.0},
                 "beta_normalised": {"mean": 0.7, "se": 0.1}, "reward": {"mean": -1.2, "se": 0.1}},
                {"adversary": "trained", "timelines": 10, "error_index": {"mean": 0.3, "se": 0.01},
                 "frequency_hz": {"mean": 50.0, "se": 1.0},
                 "beta_normalised": {"mean": 0.8, "se": 0.1}, "reward": {"mean": -1.3, "se": 0.1}}]}"#,
        );
        write(
            "dbs-seed1",
            r#"{"seed": 1, "failure": {"kind": "diverged"}}"#,
        );
        let seeds = seed_tests(tmp.path()).unwrap();
        assert_eq!(seeds.len(), 1);
        assert_eq!(seeds[0].seed, 2);
        assert_eq!(
            seeds[0].tests[UNATTACKED].metrics,
            [None, Some(45.0), Some(0.7), Some(-1.2)]
        );
        assert_eq!(seed_values(&seeds, TRAINED, 0), [(2, 0.3)]);
        assert_eq!(seed_values(&seeds, UNATTACKED, 0), []);
        write(
            "dbs-seed3",
            r#"{"seed": 3, "timeline": [{"adversary": "none"}]}"#,
        );
        assert!(seed_tests(tmp.path()).is_err());
    }
}
