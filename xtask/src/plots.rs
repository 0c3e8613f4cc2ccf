//! The paper's figures from the run folders: what each figure shows, read from the sweeps'
//! tables, `evals.csv` files and time-line CSVs, as [`Panel`]s for [`crate::figures`].
//!
//! Every interval is Student's t 95% confidence interval of the mean
//! ([`mean_ci`]): over seeds for returns, learning curves and the DBS controllers' time lines
//! (each seed's mean over its test networks), over test networks for the DBS baselines.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use real_results::layout::{EVALS, TABLE, columns};
use real_results::stats::mean_ci;

use crate::figures::{Line, Panel, Style};
use crate::tables::{
    CHAIN_LENGTH, Columns, DELAY_LAMBDA, SweepTable, column_pairs, combination_dir, dirs_with,
    split_csv_line, sweep_table, trained_attack, unattacked_test,
};

/// A line through `(x, samples)` points: the mean and interval of each point's samples.
pub fn line_of(label: &str, points: &BTreeMap<OrderedX, Vec<f64>>) -> Line {
    let mut line = Line {
        label: label.into(),
        x: Vec::new(),
        mean: Vec::new(),
        low: Vec::new(),
        high: Vec::new(),
    };
    for (x, samples) in points {
        if let Some((m, lo, hi)) = mean_ci(samples) {
            line.x.push(x.0);
            line.mean.push(m);
            line.low.push(lo);
            line.high.push(hi);
        }
    }
    line
}

/// An x value as a map key, ordered numerically.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrderedX(pub f64);

impl Eq for OrderedX {}

impl PartialOrd for OrderedX {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for OrderedX {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// The strategies' names in figures.
pub fn strategy_label(algo: &str) -> &str {
    match algo {
        "dqn" => "DQN",
        "lmcdqn" => "Adam LMCDQN",
        "bootstrapped" => "Bootstrapped DQN",
        "noisynet" => "NoisyNet DQN",
        "phe" => "PHE",
        other => other,
    }
}

/// Fig. 1: per setting, the return vs N of each strategy (10 seeds, 95% CI), and the
/// learning curves of standard and REAL training per N. Reads `<sweeps>/fig1b-<algo>` (its
/// final protagonist's unattacked test is setting (a), its attacked return (b)) and `fig1c-<algo>` ((c), and REAL's
/// learning curves). Returns `(file stem, panels, columns)` per figure.
pub fn fig1(
    sweeps: &Path,
    algos: &[String],
    ns: &[usize],
) -> Result<Vec<(String, Vec<Panel>, usize)>> {
    // Per figure: its stem, the sweep it reads, the columns of the return it shows (by
    // statistic) and its title.
    let settings: [(&str, &str, Columns, &str); 3] = [
        (
            "fig1a",
            "fig1b",
            unattacked_test,
            "(a) trained and tested without adversary",
        ),
        (
            "fig1b",
            "fig1b",
            trained_attack,
            "(b) standard training, tested under attack",
        ),
        (
            "fig1c",
            "fig1c",
            trained_attack,
            "(c) REAL training, tested under attack",
        ),
    ];
    let mut figures = Vec::new();
    for (stem, sweep, column, title) in settings {
        let mut lines = Vec::new();
        for algo in algos {
            let path = sweep_table(sweeps, &format!("{sweep}-{algo}"));
            if let Some(table) = SweepTable::read(&path)? {
                lines.extend(return_line(&table, algo, column, ns));
            }
        }
        let mut panels = vec![Panel {
            title: title.into(),
            x_label: "chain length N".into(),
            y_label: "return (mean over seeds, 95% CI)".into(),
            style: Style::ErrorBars,
            lines,
            marker: None,
            secondary: None,
        }];
        // Learning curves: (a) and (b) share standard training; (c) is REAL's.
        if stem != "fig1b" {
            let training = if stem == "fig1c" { "REAL" } else { "standard" };
            for n in ns {
                panels.push(learning_curves(sweeps, sweep, algos, *n, training)?);
            }
        }
        if panels.iter().any(|p| !p.lines.is_empty()) {
            let columns = panels.len().min(2);
            figures.push((stem.to_string(), panels, columns));
        }
    }
    Ok(figures)
}

/// One strategy's return against N from its sweep table (the statistic's mean and 95% CI
/// columns, by `column`); `None` if no N has them.
fn return_line(table: &SweepTable, algo: &str, column: Columns, ns: &[usize]) -> Option<Line> {
    let mut line = Line {
        label: strategy_label(algo).into(),
        x: Vec::new(),
        mean: Vec::new(),
        low: Vec::new(),
        high: Vec::new(),
    };
    for n in ns {
        let Some(row) = table.row(CHAIN_LENGTH, &n.to_string()) else {
            continue;
        };
        let get = |stat: &str| {
            table
                .col(&column(stat))
                .and_then(|c| row[c].parse::<f64>().ok())
        };
        if let (Some(m), Some(lo), Some(hi)) = (
            get(columns::MEAN),
            get(columns::CI95_LOW),
            get(columns::CI95_HIGH),
        ) {
            line.x.push(*n as f64);
            line.mean.push(m);
            line.low.push(lo);
            line.high.push(hi);
        }
    }
    (!line.x.is_empty()).then_some(line)
}

/// The greedy test return over training at chain length `n`, one band per strategy with
/// runs in `<sweeps>/<sweep>-<algo>`.
fn learning_curves(
    sweeps: &Path,
    sweep: &str,
    algos: &[String],
    n: usize,
    training: &str,
) -> Result<Panel> {
    let mut lines = Vec::new();
    for algo in algos {
        let sweep_dir = sweeps.join(format!("{sweep}-{algo}"));
        let dir = combination_dir(&sweep_dir, CHAIN_LENGTH, &n.to_string());
        let mut points: BTreeMap<OrderedX, Vec<f64>> = BTreeMap::new();
        for run in dirs_with(&dir, EVALS) {
            for (step, value) in column_pairs(&run.join(EVALS), "mean_return")? {
                points.entry(OrderedX(step)).or_default().push(value);
            }
        }
        if !points.is_empty() {
            lines.push(line_of(strategy_label(algo), &points));
        }
    }
    Ok(Panel {
        title: format!("N = {n}: {training} training"),
        x_label: "env steps".into(),
        y_label: "greedy test return".into(),
        style: Style::Band,
        lines,
        marker: None,
        secondary: None,
    })
}

/// One time-line CSV: per metric (`beta_normalised`, `error_index`), the samples at each
/// time (one per time line).
fn read_timelines(path: &Path) -> Result<[BTreeMap<OrderedX, Vec<f64>>; 2]> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header = split_csv_line(lines.next().unwrap_or_default());
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .with_context(|| format!("{} has no {name} column", path.display()))
    };
    let (time, beta, ei) = (
        col("time_ms")?,
        col("beta_normalised")?,
        col("error_index")?,
    );
    let mut out: [BTreeMap<OrderedX, Vec<f64>>; 2] = [BTreeMap::new(), BTreeMap::new()];
    for line in lines {
        let fields = split_csv_line(line);
        let Some(t) = fields.get(time).and_then(|f| f.parse::<f64>().ok()) else {
            continue;
        };
        for (k, c) in [beta, ei].into_iter().enumerate() {
            // An empty EI (no SMC pulse in the window) is no sample.
            if let Some(v) = fields.get(c).and_then(|f| f.parse::<f64>().ok()) {
                out[k].entry(OrderedX(t)).or_default().push(v);
            }
        }
    }
    Ok(out)
}

/// Per metric of [`read_timelines`], the samples at each time of the controllers of several
/// seeds (one CSV each): each seed's mean over its test time lines, so that a band over them
/// is over training seeds.
fn seed_means(paths: &[PathBuf]) -> Result<[BTreeMap<OrderedX, Vec<f64>>; 2]> {
    let mut out: [BTreeMap<OrderedX, Vec<f64>>; 2] = [BTreeMap::new(), BTreeMap::new()];
    for path in paths {
        for (metric, points) in read_timelines(path)?.into_iter().enumerate() {
            for (t, samples) in points {
                if !samples.is_empty() {
                    let mean = real_results::stats::mean(&samples);
                    out[metric].entry(t).or_default().push(mean);
                }
            }
        }
    }
    Ok(out)
}

/// Fig. 3: P_beta and EI over time for the baselines and each strategy's controller; (a, b)
/// controllers trained and tested without adversary, (c, d) trained with REAL and tested
/// under an adversary trained against them. `controllers[i] = (label, CSVs without attack,
/// CSVs under attack)`, one CSV per training seed (bands over seeds); `baselines = (label,
/// CSV)`, untrained (bands over its test networks). Files that do not exist are left out.
pub fn fig3(
    baselines: &[(String, PathBuf)],
    controllers: &[(String, Vec<PathBuf>, Vec<PathBuf>)],
    switch_on_ms: f64,
) -> Result<Vec<(String, Vec<Panel>, usize)>> {
    let mut baseline_series = Vec::new();
    for (label, path) in baselines {
        if path.is_file() {
            baseline_series.push((label.clone(), read_timelines(path)?));
        }
    }
    let mut figures = Vec::new();
    let rows = [
        ("fig3a", "fig3b", 1, "without adversary"),
        ("fig3c", "fig3d", 2, "REAL, under the trained adversary"),
    ];
    for (beta_stem, ei_stem, which, condition) in rows {
        let mut series = baseline_series.clone();
        for (label, plain, attacked) in controllers {
            let paths: Vec<PathBuf> = match which {
                1 => plain,
                _ => attacked,
            }
            .iter()
            .filter(|p| p.is_file())
            .cloned()
            .collect();
            if !paths.is_empty() {
                series.push((label.clone(), seed_means(&paths)?));
            }
        }
        if series.is_empty() {
            continue;
        }
        for (stem, metric, y_label) in [
            (beta_stem, 0, "normalised P_beta (untreated PD = 1)"),
            (ei_stem, 1, "Error Index (1000 ms windows)"),
        ] {
            let lines = series
                .iter()
                .map(|(label, s)| line_of(label, &s[metric]))
                .collect();
            let title = match metric {
                0 => format!("P_beta over time, {condition}"),
                _ => format!("EI over time, {condition}"),
            };
            let panel = Panel {
                title,
                x_label: "time (ms)".into(),
                y_label: y_label.into(),
                style: Style::Band,
                lines,
                marker: Some((switch_on_ms, "switch-on".into())),
                secondary: None,
            };
            figures.push((stem.to_string(), vec![panel], 1));
        }
    }
    Ok(figures)
}

/// The delay experiment: final return vs mean delay (episodes), one line per training
/// (`(label, sweep folder)`, each swept over `delay.lambda`).
pub fn delay(
    sweeps: &[(String, PathBuf)],
    title: &str,
) -> Result<Vec<(String, Vec<Panel>, usize)>> {
    let mut lines = Vec::new();
    for (label, dir) in sweeps {
        let Some(table) = SweepTable::read(&dir.join(TABLE))? else {
            continue;
        };
        let (Some(key), Some(status)) = (table.col(DELAY_LAMBDA), table.col(columns::STATUS))
        else {
            continue;
        };
        let mut line = Line {
            label: label.clone(),
            x: Vec::new(),
            mean: Vec::new(),
            low: Vec::new(),
            high: Vec::new(),
        };
        let mut rows: Vec<&Vec<String>> = table.rows.iter().filter(|r| r[status] == "ok").collect();
        rows.sort_by(|a, b| {
            let x = |r: &Vec<String>| r[key].parse::<f64>().unwrap_or(f64::NAN);
            x(a).total_cmp(&x(b))
        });
        for row in rows {
            let get = |name: &str| table.col(name).and_then(|c| row[c].parse::<f64>().ok());
            if let (Some(x), Some(m), Some(lo), Some(hi)) = (
                row[key].parse::<f64>().ok(),
                get(columns::MEAN),
                get(columns::CI95_LOW),
                get(columns::CI95_HIGH),
            ) {
                line.x.push(x);
                line.mean.push(m);
                line.low.push(lo);
                line.high.push(hi);
            }
        }
        if !line.x.is_empty() {
            lines.push(line);
        }
    }
    if lines.is_empty() {
        return Ok(Vec::new());
    }
    let panel = Panel {
        title: title.into(),
        x_label: "mean episodic delay (episodes, Poisson)".into(),
        y_label: "final return (mean over seeds, 95% CI)".into(),
        style: Style::ErrorBars,
        lines,
        marker: None,
        secondary: None,
    };
    Ok(vec![("delay".to_string(), vec![panel], 1)])
}

/// The reproduction's figures, in the order its README shows them.
const FIGURES: [&str; 9] = [
    "fig1a",
    "fig1b",
    "fig1c",
    "fig3a",
    "fig3b",
    "fig3c",
    "fig3d",
    "delay",
    "dbs-landscape",
];

/// The reproduction's figures present in `dir`, in README order: drawn by this invocation
/// or kept from an earlier one whose runs are on another machine, as their tables are kept.
pub fn figures_in(dir: &Path) -> Vec<PathBuf> {
    FIGURES
        .iter()
        .map(|stem| dir.join(format!("{stem}.png")))
        .filter(|path| path.is_file())
        .collect()
}

/// What a figure shows, for the results README.
pub fn caption(stem: &str) -> &'static str {
    match stem {
        "fig1a" => {
            "Fig. 1 (a): the final standard protagonist's greedy test return without adversary vs \
            chain length, mean over seeds with Student's t 95% intervals (the claims judge the solve \
            rate, `tables/fig1.csv`), and the learning curves (greedy test return vs env steps, mean \
            and t 95% band over seeds) per N. Runs: `sweeps/fig1b-<algo>`, configs \
            `configs/nchain/real-<algo>.toml --set robust.adversarial_training=false`."
        }
        "fig1b" => {
            "Fig. 1 (b): the protagonists of (a), frozen, tested under a PR-MDP adversary \
            (p = 0.01) trained against each of them: mean test return over seeds, 95% intervals."
        }
        "fig1c" => {
            "Fig. 1 (c): protagonists trained with REAL (`configs/nchain/real-<algo>.toml`, \
            `sweeps/fig1c-<algo>`), tested as in (b); and REAL's learning curves."
        }
        "fig3a" => {
            "Fig. 3 (a): normalised GPi beta power over time; 4000 ms untreated, then the \
            stimulation switched on (dashed line). Controllers trained and tested without adversary at \
            their chosen C: the mean over training seeds of each seed's mean over its test networks, \
            with a Student's t 95% band over seeds. Baselines (untrained) on the test networks of every \
            seed of the first chosen run: mean and 95% band over those networks."
        }
        "fig3b" => {
            "Fig. 3 (b): the Error Index on sliding 1000 ms windows, same time lines as (a)."
        }
        "fig3c" => {
            "Fig. 3 (c): P_beta of controllers trained with REAL (p = 0.1), tested under an \
            adversary trained against them; the baselines as in (a)."
        }
        "fig3d" => "Fig. 3 (d): EI of the time lines of (c).",
        "dbs-landscape" => {
            "The DBS reward landscape (`real dbs-landscape --config configs/dbs/dqn.toml`, \
            tables/dbs-landscape*.csv): the mean reward per step of constant stimulation, \
            -P_beta - C f / 15 Hz, vs its frequency f, at the paper's C = 0.09, 0.13, 0.17, with \
            95% bands from P_beta's standard error over the test networks, the reward-optimal \
            action frequency marked (its EI in the legend), and the EI of each frequency on the \
            right axis (dashed); one panel per reading of P_beta (its source, GPi spikes or \
            membrane potentials, and its normalisation). The 130 Hz point is clinical DBS, not \
            an action."
        }
        "delay" => {
            "The delay experiment: Adam LMCDQN's final return vs the mean of the Poisson \
            episodic delay in training, standard training (`configs/nchain/delay-lmcdqn-poisson.toml`, \
            `sweeps/delay-lmcdqn`) and REAL (`configs/nchain/delay-real-lmcdqn.toml`, \
            `sweeps/delay-real-lmcdqn`); 95% intervals over seeds."
        }
        _ => "",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_figures_of_a_results_folder_are_its_reproduction_figures_in_order() {
        let tmp = tempfile::tempdir().unwrap();
        for name in [
            "delay.png",
            "fig3a.png",
            "fig1b.png",
            "dbs-study.png",
            "fig1a.csv",
        ] {
            std::fs::write(tmp.path().join(name), "").unwrap();
        }
        let names: Vec<String> = figures_in(tmp.path())
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["fig1b.png", "fig3a.png", "delay.png"]);
        assert!(FIGURES.iter().all(|stem| !caption(stem).is_empty()));
    }

    #[test]
    fn the_interval_of_a_line_point_is_the_t_interval_of_its_samples() {
        // Two samples: mean 1.5, se 0.5, Student's t with one degree of freedom (12.706).
        let mut points = BTreeMap::new();
        points.insert(OrderedX(20.0), vec![1.0, 2.0]);
        points.insert(OrderedX(10.0), vec![3.0]);
        points.insert(OrderedX(30.0), vec![]);
        let line = line_of("x", &points);
        assert_eq!(line.x, [10.0, 20.0]);
        assert_eq!(line.mean, [3.0, 1.5]);
        let half = 0.5 * 12.706204736174698;
        assert_eq!(line.low[0], 3.0);
        assert!(
            (line.low[1] - (1.5 - half)).abs() < 1e-9 && (line.high[1] - (1.5 + half)).abs() < 1e-9
        );
        assert_eq!(mean_ci(&[]), None);
    }
}
