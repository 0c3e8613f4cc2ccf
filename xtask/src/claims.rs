//! One sentence per claim of the paper, computed from the result tables: what the paper
//! says, what the runs here give, and whether that reproduces it.
//!
//! Each sentence states the rule it applies, one of two:
//! - *paired* (the same protagonists tested two ways, as (a) and (b)): the mean of the
//!   per-seed differences with a 95% bootstrap interval over seeds; a change counts when the
//!   interval excludes zero ([`paired_change`]);
//! - *unpaired* (seeds trained two ways, as (b) and (c), or standard and delayed training):
//!   the difference of means with a 95% bootstrap interval that resamples each side on its
//!   own, and the probability of improvement P(Y > X) (Agarwal et al. 2021); a change counts
//!   when the interval excludes zero ([`unpaired_change`]).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;
use real_results::layout::columns;
use real_results::stats::{
    Difference, paired_difference, probability_of_improvement, unpaired_difference,
};

use crate::plots::strategy_label;
use crate::tables::{
    CHAIN_LENGTH, SOLVED_RETURN, SweepTable, TRAINED, UNATTACKED, split_csv_line, sweep_table,
};

/// Which way a difference went under a rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Change {
    /// The interval lies wholly below zero.
    Lower,
    /// The interval lies wholly above zero.
    Higher,
    /// The interval contains zero.
    None,
}

impl Change {
    fn of(d: &Difference) -> Self {
        if d.clearly_negative() {
            Change::Lower
        } else if d.clearly_positive() {
            Change::Higher
        } else {
            Change::None
        }
    }
}

/// The paired rule: `after - before` on the same seeds (`None` without matching seeds).
pub fn paired_change(before: &[f64], after: &[f64]) -> Option<(Change, Difference)> {
    let d = paired_difference(before, after)?;
    Some((Change::of(&d), d))
}

/// The unpaired rule: `mean(y) - mean(x)` of independent seeds, and P(y > x).
pub fn unpaired_change(x: &[f64], y: &[f64]) -> Option<(Change, Difference, f64)> {
    let d = unpaired_difference(x, y)?;
    Some((Change::of(&d), d, probability_of_improvement(x, y)))
}

/// The sentences of the results folder of Fig. 3 under another reading of P_beta
/// ([`crate::reproduce::FIG3_READINGS`]), described by `description`.
pub fn reading_sentences(results: &Path, description: &str) -> Result<Vec<String>> {
    let mut out = vec![format!(
        "This folder is Fig. 3 with {description}, instead of the default GPi spike trains: a \
         sensitivity analysis of a choice the paper leaves unstated, not a tuning toward its \
         claims. Same strategies, C grid, seeds and rules as the default reading's Fig. 3."
    )];
    let fig3 = fig3_sentences(results)?;
    if fig3.is_empty() {
        out.push("Fig. 3: no DBS run has finished here yet.".to_string());
    }
    out.extend(fig3);
    Ok(out)
}

/// `m [lo, hi]` of a difference.
fn show(d: &Difference) -> String {
    format!("{:+.2} [{:+.2}, {:+.2}]", d.mean, d.ci95.0, d.ci95.1)
}

/// What the tables of a results folder are, for its README.
pub const TABLES: &str = "\
- `tables/fig1-seeds.csv`: per strategy, N and seed, (a) the final standard protagonist's \
greedy test without adversary, (b) its test under a PR-MDP adversary (p = 0.01) trained \
against it until its damage stopped growing, (c) the same for a protagonist trained with REAL, \
and the exact values of N-Chain's oracle (the protagonist alone, against the exact best \
response, against the trained attacker; the robust optimum). From `sweeps/fig1b-<algo>` \
(`configs/nchain/real-<algo>.toml --set robust.adversarial_training=false`) and \
`sweeps/fig1c-<algo>` (`configs/nchain/real-<algo>.toml`).
- `tables/fig1.csv`: per strategy and N, the means and standard errors over seeds of (a), (b), \
(c) and of `c_train` (REAL training's own final return), the share of seeds whose (a) solves \
the chain, the paired difference (b) - (a) and the unpaired (c) - (b) with 95% bootstrap \
intervals, P(c > b), the exact values' means and the smallest share of the best response's \
damage a trained attacker did. `tables/fig1-p0.1.csv` and `tables/fig1-p0.1-seeds.csv` are the \
same at p = 0.1 (`--only fig1-p0.1`, sweeps `fig1b-p0.1-<algo>`, `fig1c-p0.1-<algo>`), where run.
- `tables/dbs-c.csv`: the DBS controllers trained without adversary at each C \
(`configs/dbs/real-<algo>.toml --set robust.adversarial_training=false --grid \
env.stimulation_cost=...`, `sweeps/dbs-c-<algo>`, several training seeds per C): the final \
return, and after switch-on of the Fig. 3 time lines (4000 ms untreated, then the controller \
for 6000 ms, 10 test networks per seed) the EI, frequency (Hz), normalised P_beta and reward, \
unattacked (`none_*`) and under an adversary trained against the controller (`trained_*`, \
p = 0.1). Each seed's value is its mean over its test networks; `_mean`, `_se`, `_ci95_low`, \
`_ci95_high` are the mean, standard error and 95% bootstrap interval over seeds, and \
`_seed_<k>` each seed's value.
- `tables/fig3.csv`: per strategy, at its chosen C (the lowest mean frequency among the C whose \
mean EI over seeds stays below 0.1, else the lowest EI), the standard and the REAL controller \
(`sweeps/fig3-<algo>`), unattacked and attacked, with the same columns over seeds; and the \
baselines (untreated PD, healthy, open loop 130 Hz), which are not trained (`n_seeds` 0): \
recorded on the test networks of every seed of the first chosen run, their statistics are \
over those networks.
- `tables/fig3-seeds.csv`: the controllers of `tables/fig3.csv`, one row per training seed.
- `tables/dbs-landscape.csv`: per reading of P_beta (`beta_source`, `beta_normalisation`) and \
stimulation (healthy, untreated, constant 15-180 Hz and 130 Hz), P_beta and EI after switch-on \
of the Fig. 3 time lines, mean and standard error over the test networks \
(`real dbs-landscape`, `sweeps/dbs-landscape`). `tables/dbs-landscape-optima.csv`: per reading \
and C in 0-0.3, the reward-optimal action frequency, its P_beta, EI and reward. \
`tables/dbs-landscape-readings.csv`: per reading, whether it separates healthy from PD, \
orders 130 Hz < 45 Hz < untreated (paired 95% intervals over the networks), moves the optimum \
with C in [0.09, 0.17], and makes an EI < 0.1 policy optimal there.
- `sweeps/*/table.csv`: every sweep's own table (status, mean, standard error, 95% bootstrap \
interval, IQM, throughput, attack and time-line columns, each seed's value).
";

/// A table of `key -> column -> value` from a CSV with a header, keyed by the first
/// `key_columns` fields joined with `/`.
fn read_keyed(path: &Path, key_columns: usize) -> Result<BTreeMap<String, BTreeMap<String, f64>>> {
    let mut out = BTreeMap::new();
    let Some(table) = SweepTable::read(path)? else {
        return Ok(out);
    };
    for row in &table.rows {
        let key = row[..key_columns.min(row.len())].join("/");
        let values = table
            .header
            .iter()
            .zip(row)
            .filter_map(|(h, v)| v.parse::<f64>().ok().map(|v| (h.clone(), v)))
            .collect();
        out.insert(key, values);
    }
    Ok(out)
}

/// The seeds' final returns (`seed_<k>` columns) of a sweep table row.
fn seed_values(table: &SweepTable, row: &[String]) -> Vec<f64> {
    table
        .header
        .iter()
        .zip(row)
        .filter(|(h, _)| h.starts_with("seed_"))
        .filter_map(|(_, v)| v.parse().ok())
        .collect()
}

/// Per value of column `key_column`, the seeds' final returns of each completed row of a
/// sweep table (empty if it does not exist).
fn per_seed_returns(path: &Path, key_column: usize) -> Result<BTreeMap<String, Vec<f64>>> {
    let mut out = BTreeMap::new();
    let Some(table) = SweepTable::read(path)? else {
        return Ok(out);
    };
    let status = table.col(columns::STATUS);
    for row in &table.rows {
        if status.is_some_and(|s| row[s] != "ok") {
            continue;
        }
        out.insert(row[key_column].clone(), seed_values(&table, row));
    }
    Ok(out)
}

/// The verdict on a claim of no harm from the intervals of `after - before`: it holds when
/// every interval excludes a drop larger than [`DELAY_MARGIN`], fails when one lies wholly
/// below zero, and is undecided when an interval reaches past the margin without excluding
/// zero.
fn no_harm(differences: &[Difference]) -> &'static str {
    if differences.is_empty() {
        "not testable here"
    } else if differences.iter().any(|d| d.clearly_negative()) {
        "not reproduced"
    } else if differences.iter().all(within_margin) {
        "reproduced"
    } else {
        "not decided by these seeds"
    }
}

/// Whether the interval excludes a drop larger than [`DELAY_MARGIN`].
fn within_margin(d: &Difference) -> bool {
    d.ci95.0 >= -DELAY_MARGIN
}

/// The largest drop of N-Chain's final return (best 10) that still counts as handling the
/// delays: a tenth of the best return.
const DELAY_MARGIN: f64 = 1.0;

/// `share` as a whole percentage; a share that rounds to zero reads 0%, not -0% (a trained
/// attacker doing no damage comes out as a rounding error of either sign).
fn percent(share: f64) -> String {
    // Adding +0 turns -0 into +0.
    format!("{:.0}%", (100.0 * share).round() + 0.0)
}

fn verdict(held: usize, of: usize) -> &'static str {
    match (held, of) {
        (_, 0) => "not testable here",
        (h, o) if h == o => "reproduced",
        (0, _) => "not reproduced",
        _ => "partly reproduced",
    }
}

/// The rows of one cell of `tables/fig1-seeds.csv`, one per seed: column -> value.
type SeedRows = Vec<BTreeMap<String, f64>>;

/// The rows of a long per-seed table (`tables/fig1-seeds.csv`, `tables/fig3-seeds.csv`),
/// grouped by their first `key_columns` fields.
fn seed_rows(path: &Path, key_columns: usize) -> Result<BTreeMap<Vec<String>, SeedRows>> {
    let mut out: BTreeMap<Vec<String>, SeedRows> = BTreeMap::new();
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(out);
    };
    let mut lines = text.lines().map(split_csv_line);
    let Some(header) = lines.next() else {
        return Ok(out);
    };
    for row in lines {
        if row.len() < key_columns {
            continue;
        }
        let values = header
            .iter()
            .zip(&row)
            .filter_map(|(h, v)| v.parse::<f64>().ok().map(|v| (h.clone(), v)))
            .collect();
        out.entry(row[..key_columns].to_vec())
            .or_default()
            .push(values);
    }
    Ok(out)
}

/// Per `(algo, n)`, the seeds' rows of `tables/fig1-seeds.csv`.
fn fig1_seeds(path: &Path) -> Result<BTreeMap<(String, usize), SeedRows>> {
    Ok(seed_rows(path, 2)?
        .into_iter()
        .filter_map(|(key, rows)| Some(((key[0].clone(), key[1].parse().ok()?), rows)))
        .collect())
}

/// The Fig. 1 sentences from the per-seed table of the experiment `prefix`
/// ([`crate::reproduce::FIG1_SETTINGS`]), each after `label` (the setting, if not the
/// paper's).
fn fig1_sentences(results: &Path, prefix: &str, label: &str) -> Result<Vec<String>> {
    let mut out = Vec::new();
    let cells = fig1_seeds(&results.join(format!("tables/{prefix}-seeds.csv")))?;
    let mut algos: Vec<String> = cells.keys().map(|(a, _)| a.clone()).collect();
    algos.dedup();
    let mut ns: Vec<usize> = cells.keys().map(|&(_, n)| n).collect();
    ns.sort_unstable();
    ns.dedup();
    let (Some(&first), Some(&last)) = (ns.first(), ns.last()) else {
        return Ok(out);
    };
    // The seeds of one cell that have `column` (all of them, or the rule is not applied).
    let column = |algo: &str, n: usize, name: &str| -> Vec<f64> {
        let rows = cells
            .get(&(algo.to_string(), n))
            .map_or(&[][..], Vec::as_slice);
        let values: Vec<f64> = rows.iter().filter_map(|r| r.get(name).copied()).collect();
        if values.len() == rows.len() {
            values
        } else {
            Vec::new()
        }
    };
    let mean = |v: &[f64]| (!v.is_empty()).then(|| real_results::stats::mean(v));
    let fmt = |m: Option<f64>| m.map_or("-".into(), |m| format!("{m:.2}"));

    // (a): Bootstrapped and PHE drop as N grows; Adam LMCDQN holds and leads at the largest N.
    let drops = ["bootstrapped", "phe"]
        .iter()
        .filter(|a| {
            let (x, y) = (column(a, first, "a"), column(a, last, "a"));
            matches!(unpaired_change(&x, &y), Some((Change::Lower, _, _)))
        })
        .count();
    let lmc_last = mean(&column("lmcdqn", last, "a"));
    let lmc_leads = lmc_last.is_some_and(|l| {
        algos
            .iter()
            .filter(|a| *a != "lmcdqn")
            .all(|a| mean(&column(a, last, "a")).is_none_or(|o| l >= o))
    });
    let solved = |algo: &str, n: usize| {
        let exact = column(algo, n, "b_exact_unattacked");
        match exact.len() {
            0 => "-".to_string(),
            k => format!(
                "{}/{k}",
                exact.iter().filter(|&&v| v >= SOLVED_RETURN).count()
            ),
        }
    };
    let list: Vec<String> = algos
        .iter()
        .map(|a| {
            let per_n: Vec<String> = ns
                .iter()
                .map(|&n| {
                    format!(
                        "{} ({} solved)",
                        fmt(mean(&column(a, n, "a"))),
                        solved(a, n)
                    )
                })
                .collect();
            format!("{} {}", strategy_label(a), per_n.join(" -> "))
        })
        .collect();
    let ns_text: Vec<String> = ns.iter().map(usize::to_string).collect();
    out.push(format!(
        "Fig. 1 (a), standard training, the final protagonist's greedy test without adversary: \
         the paper finds Bootstrapped DQN and PHE competitive at N = 25 but dropping as N grows, \
         with Adam LMCDQN holding up. Here (mean over seeds and seeds that solve the chain, \
         N = {}): {}. By the unpaired rule (95% bootstrap interval of the difference of means \
         excluding zero), Bootstrapped DQN and PHE drop from N = {first} to N = {last} in \
         {drops} of 2; Adam LMCDQN {} at N = {last} (by mean): {}.",
        ns_text.join(", "),
        list.join("; "),
        if lmc_leads { "leads" } else { "does not lead" },
        verdict(drops + usize::from(lmc_leads), 3)
    ));

    // The attacker behind (b) and (c), against the exact best response.
    let mut ratios = Vec::new();
    for (setting, prefix) in [("b", "b_exact"), ("c", "c_exact")] {
        for (algo, n) in cells.keys() {
            let u = column(algo, *n, &format!("{prefix}_unattacked"));
            let best = column(algo, *n, &format!("{prefix}_best_response"));
            let trained = column(algo, *n, &format!("{prefix}_trained_attacker"));
            for ((&u, &b), &t) in u.iter().zip(&best).zip(&trained) {
                if let Some(ratio) = real_results::stats::damage_ratio(u, b, t) {
                    ratios.push((setting, ratio));
                }
            }
        }
    }
    if !ratios.is_empty() {
        let below = ratios.iter().filter(|(_, r)| *r < 0.95).count();
        let min = ratios.iter().map(|(_, r)| *r).fold(f64::INFINITY, f64::min);
        out.push(format!(
            "The attacker of (b) and (c), trained until its damage stopped growing, evaluated \
             exactly by dynamic programming on the chain: over {} protagonists whose exact best \
             response does damage, it does at least 95% of that damage for {}, and at least \
             {} for every one.",
            ratios.len(),
            ratios.len() - below,
            percent(min)
        ));
    }

    // Per (strategy, N) cell: how a rule judges `to` against `from`; and at how many N Adam
    // LMCDQN has the best mean `to`.
    let lmc_best = |to: &str| {
        ns.iter()
            .filter(|&&n| {
                algos
                    .iter()
                    .filter_map(|a| mean(&column(a, n, to)).map(|m| (a, m)))
                    .max_by(|x, y| x.1.total_cmp(&y.1))
                    .is_some_and(|(a, _)| a == "lmcdqn")
            })
            .count()
    };
    // (b): every method drops from (a) to (b); Adam LMCDQN outperforms the others.
    let (mut cells_b, mut dropped, mut shown) = (0, 0, Vec::new());
    for &n in &ns {
        for a in &algos {
            if let Some((change, d)) = paired_change(&column(a, n, "a"), &column(a, n, "b")) {
                cells_b += 1;
                dropped += usize::from(change == Change::Lower);
                shown.push(format!("{} N = {n}: {}", strategy_label(a), show(&d)));
            }
        }
    }
    let lmc_b = lmc_best("b");
    out.push(format!(
        "Fig. 1 (b), standard training tested under attack: the paper finds every method's \
         return dropping from (a) and Adam LMCDQN ahead of the others. Here, by the paired rule \
         (the same protagonists: mean per-seed (b) - (a) with a 95% bootstrap interval over \
         seeds, a drop when the interval lies below zero), the return drops in {dropped} of \
         {cells_b} (strategy, N) cells ({}), and Adam LMCDQN has the best mean (b) at {lmc_b} \
         of {} N: {}.",
        shown.join("; "),
        ns.len(),
        verdict(
            usize::from(cells_b > 0 && dropped == cells_b) + usize::from(lmc_b == ns.len()),
            2
        )
    ));
    // (c): adversarial training improves every strategy; REAL Adam LMCDQN is the most robust.
    let (mut cells_c, mut improved, mut worse, mut shown) = (0, 0, 0, Vec::new());
    for &n in &ns {
        for a in &algos {
            if let Some((change, d, p)) = unpaired_change(&column(a, n, "b"), &column(a, n, "c")) {
                cells_c += 1;
                improved += usize::from(change == Change::Higher);
                worse += usize::from(change == Change::Lower);
                shown.push(format!(
                    "{} N = {n}: {}, P(c > b) = {p:.2}",
                    strategy_label(a),
                    show(&d)
                ));
            }
        }
    }
    let lmc_c = lmc_best("c");
    out.push(format!(
        "Fig. 1 (c), REAL training tested under attack: the paper finds adversarial training \
         improving every strategy over (b), and REAL with Adam LMCDQN the most robust. Here, by \
         the unpaired rule (different training: the difference of means (c) - (b) with a 95% \
         bootstrap interval, and the probability of improvement), (c) is above (b) in \
         {improved} of {cells_c} cells and below it in {worse} ({}), and Adam LMCDQN has the \
         best mean (c) at {lmc_c} of {} N: {}.",
        shown.join("; "),
        ns.len(),
        verdict(
            usize::from(cells_c > 0 && improved == cells_c) + usize::from(lmc_c == ns.len()),
            2
        )
    ));
    Ok(out.into_iter().map(|s| format!("{label}{s}")).collect())
}

/// The sentences of a results folder; `delay_n` is the chain length of its delay experiment.
pub fn sentences(results: &Path, delay_n: usize) -> Result<Vec<String>> {
    let mut out = fig1_sentences(results, "fig1", "")?;
    out.extend(fig1_sentences(
        results,
        "fig1-p0.1",
        "At the stronger p = 0.1 (`--only fig1-p0.1`, tables/fig1-p0.1.csv): ",
    )?);
    out.extend(fig3_sentences(results)?);
    for (_, folder, _, description) in crate::reproduce::FIG3_READINGS {
        let reading = fig3_sentences(&results.join(folder))?;
        if reading.is_empty() {
            out.push(format!(
                "Fig. 3 with {description}: not run in this results folder yet (`cargo xtask \
                 reproduce-figures --only {folder}`)."
            ));
        }
        out.extend(reading.into_iter().map(|s| {
            format!(
                "Sensitivity analysis of an unstated choice, not a tuning toward the paper: with \
                 {description} (`--only {folder}`, {folder}/README.md): {s}"
            )
        }));
    }
    out.extend(crate::landscape::sentences(results)?);

    let sweeps = results.join("sweeps");
    let delay = |name: &str| per_seed_returns(&sweep_table(&sweeps, name), 0);
    let (standard, real) = (delay("delay-lmcdqn")?, delay("delay-real-lmcdqn")?);
    if standard.is_empty() && real.is_empty() {
        out.push(
            "Delayed feedback: not run in this results folder yet (`cargo xtask \
             reproduce-figures --only delay`)."
                .to_string(),
        );
    } else {
        // The same strategy without delay: standard training's final return at that N.
        let fig1b = SweepTable::read(&sweep_table(&sweeps, "fig1b-lmcdqn"))?;
        let no_delay: Vec<f64> = fig1b
            .as_ref()
            .and_then(|t| {
                let row = t.row(CHAIN_LENGTH, &delay_n.to_string())?;
                Some(seed_values(t, row))
            })
            .unwrap_or_default();
        let judge = |runs: &BTreeMap<String, Vec<f64>>| {
            let mut differences = Vec::new();
            let mut shown = Vec::new();
            let mut by_lambda: Vec<(&String, &Vec<f64>)> = runs.iter().collect();
            by_lambda.sort_by(|x, y| {
                let key = |s: &str| s.parse::<f64>().unwrap_or(f64::INFINITY);
                key(x.0).total_cmp(&key(y.0))
            });
            for (lambda, returns) in by_lambda {
                if let Some((_, d, p)) = unpaired_change(&no_delay, returns) {
                    shown.push(format!("lambda {lambda}: {}, P = {p:.2}", show(&d)));
                    differences.push(d);
                }
            }
            (differences, shown)
        };
        let (standard_d, standard_shown) = judge(&standard);
        let (real_d, real_shown) = judge(&real);
        let counts = |d: &[Difference]| {
            let lower = d.iter().filter(|d| d.clearly_negative()).count();
            let within = d.iter().filter(|d| within_margin(d)).count();
            (lower, within, d.len())
        };
        let (real_lower, real_within, delays) = counts(&real_d);
        let (standard_lower, standard_within, standard_delays) = counts(&standard_d);
        out.push(format!(
            "Delayed feedback: the paper finds that training with varying episodic delays handles \
             them. Here, Adam LMCDQN's final return under Poisson delays (mean lambda episodes) \
             against the same strategy without delay (N = {delay_n}, `sweeps/fig1b-lmcdqn`), by \
             the unpaired rule (difference of means with a 95% bootstrap interval, and the \
             probability that the delayed run does better): standard training {}; REAL {}. Read \
             as a claim of no harm, with a margin of {DELAY_MARGIN} (a tenth of the chain's \
             best return): REAL's interval lies wholly below zero at {real_lower} of {delays} \
             delays and excludes a drop beyond the margin at {real_within} (standard training: \
             {standard_lower} and {standard_within} of {standard_delays}): {}.",
            if standard_shown.is_empty() {
                "-".to_string()
            } else {
                standard_shown.join("; ")
            },
            if real_shown.is_empty() {
                "-".to_string()
            } else {
                real_shown.join("; ")
            },
            no_harm(&real_d)
        ));
    }
    Ok(out)
}

/// The Fig. 3 controllers of `tables/fig3-seeds.csv`: per (strategy, training, test), each
/// seed's value of a metric (its mean over its test networks).
struct Fig3Seeds(BTreeMap<Vec<String>, SeedRows>);

impl Fig3Seeds {
    /// `(seed, value)` of `metric` of the controller `(algo, training)` under `test`.
    fn values(&self, algo: &str, training: &str, test: &str, metric: &str) -> Vec<(u64, f64)> {
        let key: Vec<String> = [algo, training, test].map(String::from).to_vec();
        let rows = self.0.get(&key).map_or(&[][..], Vec::as_slice);
        rows.iter()
            .filter_map(|r| Some((*r.get("seed")? as u64, *r.get(metric)?)))
            .collect()
    }
}

/// The values of `values`, without their seeds.
fn plain(values: &[(u64, f64)]) -> Vec<f64> {
    values.iter().map(|(_, v)| *v).collect()
}

/// The values of the seeds that both `a` and `b` have, in seed order: the pairs of the
/// paired rule.
fn paired_by_seed(a: &[(u64, f64)], b: &[(u64, f64)]) -> (Vec<f64>, Vec<f64>) {
    a.iter()
        .filter_map(|(seed, x)| Some((*x, b.iter().find(|(s, _)| s == seed)?.1)))
        .unzip()
}

/// `0.123 [0.100, 0.150]`: a mean over seeds and its 95% bootstrap interval.
fn show_ci(values: &[f64], digits: usize) -> String {
    real_results::stats::mean_ci(values).map_or("-".into(), |(m, lo, hi)| {
        format!("{m:.digits$} [{lo:.digits$}, {hi:.digits$}]")
    })
}

/// The Fig. 3 sentences, from `tables/fig3-seeds.csv` (the controllers, per training seed)
/// and `tables/fig3.csv` (the baselines' means over their test networks).
fn fig3_sentences(results: &Path) -> Result<Vec<String>> {
    let seeds = Fig3Seeds(
        seed_rows(&results.join("tables/fig3-seeds.csv"), 4)?
            .into_iter()
            // Key: (stimulation, training, test), without the cost.
            .map(|(k, rows)| (vec![k[0].clone(), k[1].clone(), k[3].clone()], rows))
            .collect(),
    );
    let mut out = Vec::new();
    if seeds.0.is_empty() {
        return Ok(out);
    }
    let baselines = read_keyed(&results.join("tables/fig3.csv"), 4)?;
    let baseline = |name: &str| {
        baselines
            .get(&format!("{name}/none//none"))
            .and_then(|row| Some((*row.get("ei_mean")?, *row.get("hz_mean")?)))
            .map_or("-".into(), |(ei, hz)| format!("EI {ei:.3} at {hz:.0} Hz"))
    };
    let controller = |algo: &str, training: &str, test: &str| {
        let metric = |m: &str| plain(&seeds.values(algo, training, test, m));
        let ei = metric("ei");
        format!(
            "{} EI {} at {} Hz, P_beta {} ({} seeds)",
            strategy_label(algo),
            show_ci(&ei, 3),
            show_ci(&metric("hz"), 0),
            show_ci(&metric("beta"), 2),
            ei.len()
        )
    };
    let others = ["dqn", "bootstrapped"];

    // (a, b): Adam LMCDQN reaches the lowest P_beta and EI.
    let (mut lower, mut compared, mut shown) = (0, 0, Vec::new());
    for metric in ["ei", "beta"] {
        let lmc = plain(&seeds.values("lmcdqn", "standard", UNATTACKED, metric));
        for other in others {
            let other_values = plain(&seeds.values(other, "standard", UNATTACKED, metric));
            if let Some((change, d, p)) = unpaired_change(&lmc, &other_values) {
                compared += 1;
                lower += usize::from(change == Change::Higher);
                shown.push(format!(
                    "{metric} {} - Adam LMCDQN: {}, P = {p:.2}",
                    strategy_label(other),
                    show(&d)
                ));
            }
        }
    }
    let listed: Vec<String> = ["lmcdqn", "dqn", "bootstrapped"]
        .iter()
        .map(|a| controller(a, "standard", UNATTACKED))
        .collect();
    out.push(format!(
        "Fig. 3 (a, b), controllers trained and tested without adversary: the paper finds Adam \
         LMCDQN reaching the lowest P_beta and EI. Here (per training seed, the controller's \
         mean over its test networks; the mean over seeds with a 95% bootstrap interval over \
         seeds): {} (untreated PD {}, open loop 130 Hz {}, on the same seeds' test networks). By \
         the unpaired rule (strategies trained apart: the difference of means with a 95% \
         bootstrap interval, and P(the other is higher)), Adam LMCDQN is lower in {lower} of \
         {compared} comparisons ({}): {}.",
        listed.join("; "),
        baseline("untreated"),
        baseline("130"),
        shown.join("; "),
        verdict(lower, compared)
    ));

    // (c, d): REAL with Adam LMCDQN keeps EI around 0.1 under attack.
    let real_ei = plain(&seeds.values("lmcdqn", "real", TRAINED, "ei"));
    let around = real_results::stats::mean_ci(&real_ei).map(|(_, lo, hi)| {
        if (0.05..=0.15).contains(&lo) && (0.05..=0.15).contains(&hi) {
            "reproduced"
        } else if hi < 0.05 || lo > 0.15 {
            "not reproduced"
        } else {
            "not decided by these seeds"
        }
    });
    let listed: Vec<String> = ["lmcdqn", "dqn", "bootstrapped"]
        .iter()
        .map(|a| controller(a, "real", TRAINED))
        .collect();
    out.push(format!(
        "Fig. 3 (c, d), REAL controllers under an adversary trained against them (p = 0.1): \
         the paper finds REAL with Adam LMCDQN keeping EI around 0.1. Here: {}. \"Around \
         0.1\" read as 0.05-0.15, by the 95% interval over seeds (within it: reproduced; \
         wholly outside: not reproduced): {}.",
        listed.join("; "),
        around.unwrap_or("not testable here")
    ));

    // REAL against standard training, both under their trained attackers.
    let (mut improved, mut compared, mut shown) = (0, 0, Vec::new());
    for algo in ["lmcdqn", "dqn", "bootstrapped"] {
        let ei = |training: &str, test: &str| seeds.values(algo, training, test, "ei");
        let standard_attacked = ei("standard", TRAINED);
        let (unattacked, attacked) =
            paired_by_seed(&ei("standard", UNATTACKED), &standard_attacked);
        let attack = paired_change(&unattacked, &attacked).map_or("-".into(), |(_, d)| show(&d));
        if let Some((change, d, p)) =
            unpaired_change(&plain(&standard_attacked), &plain(&ei("real", TRAINED)))
        {
            compared += 1;
            improved += usize::from(change == Change::Lower);
            shown.push(format!(
                "{}: the attack moves the standard controller's EI by {attack}; REAL - \
                 standard under attack {}, P(REAL higher) = {p:.2}",
                strategy_label(algo),
                show(&d)
            ));
        }
    }
    out.push(format!(
        "Robustness of the DBS controllers: REAL should lower the EI under attack. Per \
         strategy, the attack's effect on the standard controller by the paired rule (the same \
         controllers, attacked - unattacked, paired by seed) and REAL against standard \
         training under attack by the unpaired rule: {}. REAL lowers the attacked EI in \
         {improved} of {compared} strategies: {}.",
        if shown.is_empty() {
            "-".to_string()
        } else {
            shown.join("; ")
        },
        verdict(improved, compared)
    ));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ten seeds whose returns spread widely, as N-Chain's solve-or-fail seeds do.
    const SPREAD: [f64; 10] = [0.1, 10.0, 9.9, 0.2, 10.0, 9.8, 0.1, 10.0, 9.7, 9.9];

    fn shifted(by: f64) -> Vec<f64> {
        SPREAD.iter().map(|v| v + by).collect()
    }

    #[test]
    fn percentages_round_and_never_read_minus_zero() {
        assert_eq!(percent(-3.6e-15), "0%");
        assert_eq!(percent(0.954), "95%");
        assert_eq!(percent(-0.2), "-20%");
    }

    #[test]
    fn no_harm_needs_every_interval_inside_the_margin() {
        let d = |lo: f64, hi: f64| Difference {
            mean: (lo + hi) / 2.0,
            ci95: (lo, hi),
        };
        assert_eq!(no_harm(&[d(-0.8, 2.8), d(-0.4, 3.0)]), "reproduced");
        // Wide intervals that neither exclude zero nor a large drop decide nothing.
        assert_eq!(
            no_harm(&[d(-0.8, 2.8), d(-2.9, 2.9)]),
            "not decided by these seeds"
        );
        // One clear drop fails the claim, however the others look.
        assert_eq!(no_harm(&[d(-0.8, 2.8), d(-0.9, -0.1)]), "not reproduced");
        assert_eq!(no_harm(&[]), "not testable here");
    }

    #[test]
    fn the_paired_rule_sees_a_clear_drop_a_clear_gain_and_a_tie() {
        // Every seed loses 0.3 (+- 0.05): small against the spread between seeds, clear per seed.
        let attacked: Vec<f64> = SPREAD
            .iter()
            .enumerate()
            .map(|(i, v)| v - 0.3 + 0.05 * (i % 3) as f64 - 0.05)
            .collect();
        let (change, d) = paired_change(&SPREAD, &attacked).unwrap();
        assert_eq!(change, Change::Lower, "{d:?}");
        assert!((d.mean + 0.3).abs() < 0.02);
        let (change, _) = paired_change(&attacked, &SPREAD).unwrap();
        assert_eq!(change, Change::Higher);
        // Half the seeds up, half down by the same amount: no change.
        let mixed: Vec<f64> = SPREAD
            .iter()
            .enumerate()
            .map(|(i, v)| if i % 2 == 0 { v + 0.3 } else { v - 0.3 })
            .collect();
        assert_eq!(paired_change(&SPREAD, &mixed).unwrap().0, Change::None);
        assert!(
            paired_change(&SPREAD, &mixed[1..]).is_none(),
            "seeds must pair up"
        );
    }

    #[test]
    fn the_unpaired_rule_sees_a_clear_drop_a_clear_gain_and_a_tie() {
        // The same 0.3 shift that the paired rule sees is lost in the seeds' spread ...
        assert_eq!(
            unpaired_change(&SPREAD, &shifted(-0.3)).unwrap().0,
            Change::None
        );
        // ... a shift beyond it is not.
        let all_solved = [10.0, 9.9, 10.0, 9.8, 10.0, 9.9, 10.0, 10.0, 9.7, 9.9];
        let (change, d, p) = unpaired_change(&SPREAD, &all_solved).unwrap();
        assert_eq!(change, Change::Higher, "{d:?}");
        assert!(p > 0.6, "P(improvement) {p}");
        let (change, _, p) = unpaired_change(&all_solved, &SPREAD).unwrap();
        assert_eq!(change, Change::Lower);
        assert!(p < 0.4);
        let (change, d, p) = unpaired_change(&SPREAD, &SPREAD).unwrap();
        assert_eq!((change, d.mean, p), (Change::None, 0.0, 0.5));
    }

    /// A results folder with only `tables/fig1-seeds.csv`: one strategy, two N; at N = 25 the
    /// attack drops every seed's return by about 0.4 and REAL adds nothing; at N = 50 the
    /// attack does nothing and REAL solves every seed.
    fn fig1_folder() -> tempfile::TempDir {
        let tmp = tempfile::tempdir().unwrap();
        let mut csv = format!("{}\n", crate::tables::FIG1_SEEDS_HEADER);
        for (seed, &a) in SPREAD.iter().enumerate() {
            let seed = seed + 1;
            let drop = 0.4 + 0.01 * (seed % 4) as f64;
            let exact = format!("{a},{},{}", a - 0.5, a - 0.5);
            csv += &format!(
                "lmcdqn,25,{seed},{a},{},{},{exact},{exact},9.6\n",
                a - drop,
                a - drop
            );
            csv += &format!("lmcdqn,50,{seed},{a},{a},10,{exact},{exact},9.6\n");
        }
        std::fs::create_dir_all(tmp.path().join("tables")).unwrap();
        std::fs::write(tmp.path().join("tables/fig1-seeds.csv"), csv).unwrap();
        tmp
    }

    #[test]
    fn fig1_sentences_apply_each_rule_cell_by_cell() {
        let tmp = fig1_folder();
        let s = fig1_sentences(tmp.path(), "fig1", "").unwrap();
        assert_eq!(s.len(), 4, "{s:#?}");
        assert!(
            s[0].contains("6.97 (3/10 solved) -> 6.97 (3/10 solved)"),
            "{}",
            s[0]
        );
        assert!(
            s[1].contains("over 40 protagonists") && s[1].contains("for 40"),
            "{}",
            s[1]
        );
        assert!(s[2].contains("drops in 1 of 2"), "{}", s[2]);
        assert!(s[2].ends_with("partly reproduced."), "{}", s[2]);
        assert!(
            s[3].contains("above (b) in 1 of 2 cells and below it in 0"),
            "{}",
            s[3]
        );
        assert!(
            s[3].contains("N = 50: +3.03 [+0.16, +5.97], P(c > b) = 0.85"),
            "{}",
            s[3]
        );
    }
}
