//! Fig. 1's protagonists and their statistics: every trained protagonist of an experiment
//! (standard training and REAL, per strategy and N), read from the sweeps or from
//! `tables/<prefix>-seeds.csv`, and the tables `tables/<prefix>.csv` the claims are judged on.
//!
//! The primary statistic is the solve rate ([`crate::protocol::NChain`]); the secondary ones
//! are the test returns without attack ((a)) and under the trained attacker ((b), (c)).

use std::path::Path;

use anyhow::{Context, Result, bail};
use real_results::means::{paired_t, welch};
use real_results::multiplicity::holm;
use real_results::proportions::{
    Count, Stratum, cochran_mantel_haenszel, exact_stratified, fisher_exact,
    fisher_minimum_detectable, mantel_haenszel_difference, newcombe_difference,
    pooled_minimum_detectable, sign_test, wilson_cc,
};
use real_results::stats::{MeanSe, pooled_iqm};

use crate::experiments::fig1_sweep;
use crate::protocol::Protocol;
use crate::tables::{CHAIN_LENGTH, combination_dir, seed_attacks, split_csv_line, write_table};

/// How a protagonist was trained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Training {
    Standard,
    Real,
}

impl Training {
    pub fn name(self) -> &'static str {
        match self {
            Training::Standard => "standard",
            Training::Real => "real",
        }
    }

    fn parse(name: &str) -> Option<Self> {
        [Training::Standard, Training::Real]
            .into_iter()
            .find(|t| t.name() == name)
    }
}

/// One trained protagonist and its attack test.
#[derive(Debug, Clone, PartialEq)]
pub struct Protagonist {
    pub seed: u64,
    /// Its greedy test return without attack.
    pub unattacked: f64,
    /// Its test return under the attacker trained against it.
    pub attacked: f64,
    /// `[unattacked, best response, trained attacker, robust optimum]` by N-Chain's oracle.
    pub exact: Option<[f64; 4]>,
}

impl Protagonist {
    /// Whether its greedy policy is optimal (`None` without the oracle's values).
    pub fn solved(&self, protocol: &Protocol) -> Option<bool> {
        let optimum = protocol.nchain.optimum;
        self.exact
            .map(|e| e[0] >= optimum - protocol.nchain.solved_tolerance)
    }
}

/// The protagonists of one strategy and N.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    pub algo: String,
    pub n: usize,
    pub standard: Vec<Protagonist>,
    pub real: Vec<Protagonist>,
}

impl Cell {
    pub fn arm(&self, training: Training) -> &[Protagonist] {
        match training {
            Training::Standard => &self.standard,
            Training::Real => &self.real,
        }
    }

    /// How many of the arm's protagonists with oracle values solve the chain.
    pub fn solved(&self, training: Training, protocol: &Protocol) -> Count {
        Count::of(self.arm(training).iter().filter_map(|p| p.solved(protocol)))
    }

    /// REAL against standard training by solve rate.
    pub fn real_against_standard(&self, protocol: &Protocol) -> Stratum {
        Stratum::new(
            self.solved(Training::Real, protocol),
            self.solved(Training::Standard, protocol),
        )
    }

    fn values(&self, training: Training, f: impl Fn(&Protagonist) -> f64) -> Vec<f64> {
        self.arm(training).iter().map(f).collect()
    }

    /// The attacked minus the unattacked return of each standard protagonist.
    pub fn attack_drops(&self) -> Vec<f64> {
        self.values(Training::Standard, |p| p.attacked - p.unattacked)
    }
}

/// Every cell of one Fig. 1 experiment, in the order of the strategies and N given.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Fig1 {
    pub cells: Vec<Cell>,
}

/// The header of `tables/<prefix>-seeds.csv`.
pub const SEEDS_HEADER: &str = "algo,n,training,seed,unattacked,attacked,exact_unattacked,\
exact_best_response,exact_trained_attacker,robust_optimum,solved";

impl Fig1 {
    /// The protagonists of experiment `prefix` under `sweeps` (`<sweep>/runs/<combination>/
    /// <seed>/summary.json`); cells without any are left out.
    pub fn from_sweeps(
        sweeps: &Path,
        prefix: &str,
        algos: &[String],
        ns: &[usize],
    ) -> Result<Self> {
        let mut cells = Vec::new();
        for algo in algos {
            for n in ns {
                let arm = |setting: &str| -> Result<Vec<Protagonist>> {
                    let sweep = sweeps.join(fig1_sweep(prefix, setting, algo));
                    Ok(
                        seed_attacks(&combination_dir(&sweep, CHAIN_LENGTH, &n.to_string()))?
                            .into_iter()
                            .map(|s| Protagonist {
                                seed: s.seed,
                                unattacked: s.unattacked,
                                attacked: s.trained,
                                exact: s.exact,
                            })
                            .collect(),
                    )
                };
                let (standard, real) = (arm("b")?, arm("c")?);
                if !standard.is_empty() || !real.is_empty() {
                    cells.push(Cell {
                        algo: algo.clone(),
                        n: *n,
                        standard,
                        real,
                    });
                }
            }
        }
        Ok(Self { cells })
    }

    /// The protagonists of a `tables/<prefix>-seeds.csv` (none if it does not exist).
    pub fn read(path: &Path) -> Result<Self> {
        let Ok(text) = std::fs::read_to_string(path) else {
            return Ok(Self::default());
        };
        let mut lines = text.lines();
        if lines.next() != Some(SEEDS_HEADER) {
            bail!(
                "{} does not have the header of a Fig. 1 seeds table ({SEEDS_HEADER})",
                path.display()
            );
        }
        let mut out = Self::default();
        for (i, line) in lines.enumerate() {
            let row = split_csv_line(line);
            let bad = || format!("{} line {}: {line:?}", path.display(), i + 2);
            let number = |k: usize| -> Result<f64> { row[k].parse().with_context(bad) };
            let optional = |k: usize| row[k].parse::<f64>().ok();
            if row.len() != SEEDS_HEADER.split(',').count() {
                bail!("{}: wrong number of fields", bad());
            }
            let training = Training::parse(&row[2]).with_context(bad)?;
            let exact = match (optional(6), optional(7), optional(8), optional(9)) {
                (Some(u), Some(b), Some(t), Some(r)) => Some([u, b, t, r]),
                _ => None,
            };
            let protagonist = Protagonist {
                seed: row[3].parse().with_context(bad)?,
                unattacked: number(4)?,
                attacked: number(5)?,
                exact,
            };
            let n: usize = row[1].parse().with_context(bad)?;
            let cell = match out.cells.iter_mut().find(|c| c.algo == row[0] && c.n == n) {
                Some(cell) => cell,
                None => {
                    out.cells.push(Cell {
                        algo: row[0].clone(),
                        n,
                        standard: Vec::new(),
                        real: Vec::new(),
                    });
                    out.cells.last_mut().expect("just pushed")
                }
            };
            match training {
                Training::Standard => cell.standard.push(protagonist),
                Training::Real => cell.real.push(protagonist),
            }
        }
        Ok(out)
    }

    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// The cell of `algo` at `n`.
    pub fn cell(&self, algo: &str, n: usize) -> Option<&Cell> {
        self.cells.iter().find(|c| c.algo == algo && c.n == n)
    }

    /// The strategies in order of first appearance.
    pub fn algos(&self) -> Vec<&str> {
        let mut out: Vec<&str> = Vec::new();
        for c in &self.cells {
            if !out.contains(&c.algo.as_str()) {
                out.push(&c.algo);
            }
        }
        out
    }

    /// The chain lengths, increasing.
    pub fn ns(&self) -> Vec<usize> {
        let mut ns: Vec<usize> = self.cells.iter().map(|c| c.n).collect();
        ns.sort_unstable();
        ns.dedup();
        ns
    }

    /// Writes `tables/<prefix>-seeds.csv` and `tables/<prefix>.csv` into `tables`.
    pub fn write(&self, tables: &Path, prefix: &str, protocol: &Protocol) -> Result<()> {
        let mut seeds = vec![SEEDS_HEADER.to_string()];
        let cell = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
        for c in &self.cells {
            for training in [Training::Standard, Training::Real] {
                for p in c.arm(training) {
                    let exact = |i: usize| cell(p.exact.map(|e| e[i]));
                    seeds.push(format!(
                        "{},{},{},{},{},{},{},{},{},{},{}",
                        c.algo,
                        c.n,
                        training.name(),
                        p.seed,
                        p.unattacked,
                        p.attacked,
                        exact(0),
                        exact(1),
                        exact(2),
                        exact(3),
                        p.solved(protocol)
                            .map_or(String::new(), |s| u8::from(s).to_string()),
                    ));
                }
            }
        }
        write_table(&tables.join(format!("{prefix}-seeds.csv")), &seeds)?;
        write_table(
            &tables.join(format!("{prefix}.csv")),
            &self.summary_rows(protocol),
        )
    }

    /// `tables/<prefix>.csv`: a row per cell, then the pooled row over every cell.
    fn summary_rows(&self, protocol: &Protocol) -> Vec<String> {
        let alpha = protocol.alpha;
        let level = 1.0 - alpha;
        let strata: Vec<Stratum> = self
            .cells
            .iter()
            .map(|c| c.real_against_standard(protocol))
            .collect();
        let fisher: Vec<f64> = strata.iter().map(|&s| fisher_exact(s)).collect();
        let adjusted = holm(&fisher);
        // The level the first step of Holm's adjustment over the cells needs.
        let cells_level = alpha / self.cells.len().max(1) as f64;
        let mut rows = vec![SUMMARY_COLUMNS.join(",")];
        for (i, c) in self.cells.iter().enumerate() {
            let mut row = Row::default();
            row.set("algo", &c.algo);
            row.set("n", c.n);
            row.counts(strata[i], level);
            row.interval(
                "solve_difference",
                newcombe_difference(strata[i], level).map(|d| (d.value, d.low, d.high)),
            );
            row.set("p_value", fisher[i]);
            row.set("holm_p_cells", adjusted[i]);
            row.maybe(
                "mde_gain",
                fisher_minimum_detectable(
                    (strata[i].arm.trials, strata[i].comparison.trials),
                    strata[i].comparison.rate(),
                    cells_level,
                    protocol.power,
                    true,
                ),
            );
            let a = c.values(Training::Standard, |p| p.unattacked);
            let b = c.values(Training::Standard, |p| p.attacked);
            let real = c.values(Training::Real, |p| p.attacked);
            row.mean_se("a", &a);
            row.mean_se("b", &b);
            row.mean_se("c", &real);
            row.interval(
                "b_minus_a",
                paired_t(&a, &b, level).map(|d| (d.value, d.low, d.high)),
            );
            let (sign_p, downs, ups) = sign_test(&c.attack_drops());
            row.set("attack_drops", downs);
            row.set("attack_rises", ups);
            row.set("attack_sign_p", sign_p);
            row.interval(
                "c_minus_b",
                welch(&b, &real, level).map(|d| (d.value, d.low, d.high)),
            );
            row.exact_columns(c);
            rows.push(row.render());
        }
        rows.push(self.pooled_row(&strata, protocol).render());
        rows
    }

    /// The pooled row of `tables/<prefix>.csv`: every cell a stratum.
    fn pooled_row(&self, strata: &[Stratum], protocol: &Protocol) -> Row {
        let level = 1.0 - protocol.alpha;
        let mut row = Row::default();
        row.set("algo", POOLED);
        row.set("strata", self.cells.len());
        let total = |f: fn(&Stratum) -> Count| {
            strata.iter().map(f).fold(Count::new(0, 0), |a, b| {
                Count::new(a.successes + b.successes, a.trials + b.trials)
            })
        };
        row.counts(
            Stratum::new(total(|s| s.arm), total(|s| s.comparison)),
            level,
        );
        row.interval(
            "solve_difference",
            mantel_haenszel_difference(strata, level).map(|d| (d.value, d.low, d.high)),
        );
        row.set("p_value", exact_stratified(strata));
        row.maybe(
            "mde_gain",
            pooled_minimum_detectable(strata, protocol.alpha, protocol.power, true),
        );
        if let Some((statistic, p)) = cochran_mantel_haenszel(strata) {
            row.set("cmh_statistic", statistic);
            row.set("cmh_p", p);
        }
        // The secondary pooled figure: the IQM of the attacked returns over every cell, with
        // rliable's stratified bootstrap. As rliable's tasks, every cell counts the same: its
        // first k seeds, k the fewest any cell has.
        for (training, prefix) in [(Training::Standard, "b"), (Training::Real, "c")] {
            let mut settings: Vec<Vec<f64>> = self
                .cells
                .iter()
                .map(|c| {
                    let mut arm = c.arm(training).to_vec();
                    arm.sort_by_key(|p| p.seed);
                    arm.iter().map(|p| p.attacked).collect::<Vec<f64>>()
                })
                .filter(|v| !v.is_empty())
                .collect();
            let k = settings.iter().map(Vec::len).min().unwrap_or(0);
            settings.iter_mut().for_each(|s| s.truncate(k));
            let refs: Vec<&[f64]> = settings.iter().map(Vec::as_slice).collect();
            row.interval(&format!("{prefix}_iqm"), pooled_iqm(&refs));
        }
        row
    }
}

/// One row of `tables/<prefix>.csv` by column name; [`Row::render`] writes it in the order of
/// [`SUMMARY_COLUMNS`], empty where nothing was set, so header and rows cannot disagree.
#[derive(Default)]
struct Row(std::collections::BTreeMap<String, String>);

impl Row {
    /// The exact attack values of a cell's arms (where the oracle gives them): the mean
    /// best-response and trained-attacker values, the smallest damage ratio, and the robust
    /// optimum.
    fn exact_columns(&mut self, c: &Cell) {
        for (training, prefix) in [(Training::Standard, "b"), (Training::Real, "c")] {
            let exact: Vec<[f64; 4]> = c.arm(training).iter().filter_map(|p| p.exact).collect();
            let mean_of = |k: usize| {
                (!exact.is_empty()).then(|| {
                    real_results::stats::mean(&exact.iter().map(|e| e[k]).collect::<Vec<_>>())
                })
            };
            self.maybe(&format!("{prefix}_exact_best_response_mean"), mean_of(1));
            self.maybe(&format!("{prefix}_exact_trained_attacker_mean"), mean_of(2));
            self.maybe(
                &format!("{prefix}_damage_ratio_min"),
                exact
                    .iter()
                    .filter_map(|e| real_results::stats::damage_ratio(e[0], e[1], e[2]))
                    .reduce(f64::min),
            );
        }
        self.maybe(
            "robust_optimum",
            c.standard
                .iter()
                .chain(&c.real)
                .find_map(|p| p.exact)
                .map(|e| e[3]),
        );
    }

    fn set(&mut self, column: &str, value: impl ToString) {
        assert!(SUMMARY_COLUMNS.contains(&column), "no column {column}");
        self.0.insert(column.to_string(), value.to_string());
    }

    fn maybe(&mut self, column: &str, value: Option<f64>) {
        if let Some(v) = value {
            self.set(column, v);
        }
    }

    /// `<name>`, `<name>_low`, `<name>_high` (or `<name>_mean` for a name ending in a
    /// setting letter) of an estimate.
    fn interval(&mut self, name: &str, estimate: Option<(f64, f64, f64)>) {
        if let Some((value, low, high)) = estimate {
            let centre = match SUMMARY_COLUMNS.contains(&name) {
                true => name.to_string(),
                false => format!("{name}_mean"),
            };
            self.set(&centre, value);
            self.set(&format!("{name}_low"), low);
            self.set(&format!("{name}_high"), high);
        }
    }

    /// `<name>_mean`, `<name>_se` of values (nothing for none).
    fn mean_se(&mut self, name: &str, values: &[f64]) {
        if !values.is_empty() {
            let m = MeanSe::of(values);
            self.set(&format!("{name}_mean"), m.mean);
            self.set(&format!("{name}_se"), m.se);
        }
    }

    /// Seeds, solved count, rate and Wilson interval of each arm of REAL against standard.
    fn counts(&mut self, stratum: Stratum, level: f64) {
        for (count, arm) in [(stratum.comparison, "standard"), (stratum.arm, "real")] {
            self.set(&format!("{arm}_seeds"), count.trials);
            self.set(&format!("{arm}_solved"), count.successes);
            if count.trials > 0 {
                let (low, high) = wilson_cc(count, level);
                self.set(&format!("{arm}_solve_rate"), count.rate());
                self.set(&format!("{arm}_solve_low"), low);
                self.set(&format!("{arm}_solve_high"), high);
            }
        }
    }

    fn render(&self) -> String {
        SUMMARY_COLUMNS
            .iter()
            .map(|c| self.0.get(*c).map_or("", String::as_str))
            .collect::<Vec<_>>()
            .join(",")
    }
}

/// The `algo` of the pooled row of `tables/<prefix>.csv`.
pub const POOLED: &str = "pooled";

/// The columns of `tables/<prefix>.csv`.
pub const SUMMARY_COLUMNS: [&str; 49] = [
    "algo",
    "n",
    "standard_seeds",
    "standard_solved",
    "standard_solve_rate",
    "standard_solve_low",
    "standard_solve_high",
    "real_seeds",
    "real_solved",
    "real_solve_rate",
    "real_solve_low",
    "real_solve_high",
    "solve_difference",
    "solve_difference_low",
    "solve_difference_high",
    "p_value",
    "holm_p_cells",
    "mde_gain",
    "cmh_statistic",
    "cmh_p",
    "strata",
    "a_mean",
    "a_se",
    "b_mean",
    "b_se",
    "c_mean",
    "c_se",
    "b_minus_a_mean",
    "b_minus_a_low",
    "b_minus_a_high",
    "attack_drops",
    "attack_rises",
    "attack_sign_p",
    "c_minus_b_mean",
    "c_minus_b_low",
    "c_minus_b_high",
    "b_exact_best_response_mean",
    "b_exact_trained_attacker_mean",
    "b_damage_ratio_min",
    "c_exact_best_response_mean",
    "c_exact_trained_attacker_mean",
    "c_damage_ratio_min",
    "robust_optimum",
    "b_iqm_mean",
    "b_iqm_low",
    "b_iqm_high",
    "c_iqm_mean",
    "c_iqm_low",
    "c_iqm_high",
];
