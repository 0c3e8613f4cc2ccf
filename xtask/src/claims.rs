//! One sentence per claim of the paper, computed from the result tables: what the paper
//! says, what the runs here give, and whether that reproduces it.
//!
//! The rules are deliberately simple and stated in each sentence: a difference counts only
//! when it exceeds two standard errors of the difference (independent seeds:
//! `sqrt(se_1^2 + se_2^2)`).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;
use real_results::layout::columns;

use crate::plots::strategy_label;
use crate::tables::{SweepTable, sweep_table};

/// What the tables of a results folder are, for its README.
pub const TABLES: &str = "\
- `tables/fig1.csv`: per strategy and N, mean and standard error over seeds of (a) the final \
return of standard training (the mean of its last evaluations), (b) that protagonist's return \
over the test episodes under a PR-MDP adversary (p = 0.01) trained against it, (c) the same for \
a protagonist trained with REAL, and `c_train`, REAL training's own final return. From \
`sweeps/fig1b-<algo>` (`configs/nchain/real-<algo>.toml --set robust.adversarial_training=false`) \
and `sweeps/fig1c-<algo>` (`configs/nchain/real-<algo>.toml`).
- `tables/dbs-c.csv`: the DBS controllers trained without adversary at each C \
(`configs/dbs/real-<algo>.toml --set robust.adversarial_training=false --grid \
env.stimulation_cost=...`, `sweeps/dbs-c-<algo>`): final return, and after switch-on of the \
Fig. 3 time lines (4000 ms untreated, then the controller for 6000 ms, 10 test networks) the \
mean EI, frequency (Hz), normalised P_beta and reward with standard errors over test networks, \
unattacked (`none_*`) and under an adversary trained against the controller (`trained_*`, \
p = 0.1).
- `tables/fig3.csv`: per strategy, at its chosen C (the lowest mean frequency among the C whose \
EI stays below 0.1, else the lowest EI), the standard and the REAL controller (`sweeps/fig3-<algo>`), \
unattacked and attacked; and the baselines (untreated PD, healthy, open loop 130 Hz) on the same \
test networks.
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

/// `mean (se)` of `<prefix>_mean` and `<prefix>_se`: columns of this task's own tables
/// (`tables/fig1.csv`, `tables/fig3.csv`, written by [`crate::tables`]), not of a sweep's.
fn cell(row: &BTreeMap<String, f64>, prefix: &str) -> Option<(f64, f64)> {
    Some((
        *row.get(&format!("{prefix}_mean"))?,
        *row.get(&format!("{prefix}_se"))?,
    ))
}

/// Whether `x` exceeds `y` by more than two standard errors of the difference.
fn clearly_above(x: (f64, f64), y: (f64, f64)) -> bool {
    x.0 - y.0 > 2.0 * x.1.hypot(y.1)
}

fn verdict(held: usize, of: usize) -> &'static str {
    match (held, of) {
        (_, 0) => "not testable here",
        (h, o) if h == o => "reproduced",
        (0, _) => "not reproduced",
        _ => "partly reproduced",
    }
}

pub fn sentences(results: &Path) -> Result<Vec<String>> {
    let mut out = Vec::new();
    let fig1 = read_keyed(&results.join("tables/fig1.csv"), 2)?;
    let algos: Vec<String> = {
        let mut v: Vec<String> = fig1
            .keys()
            .filter_map(|k| k.split('/').next().map(String::from))
            .collect();
        v.dedup();
        v
    };
    let ns: Vec<usize> = {
        let mut v: Vec<usize> = fig1
            .keys()
            .filter_map(|k| k.split('/').nth(1)?.parse().ok())
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let get = |algo: &str, n: usize, setting: &str| {
        fig1.get(&format!("{algo}/{n}"))
            .and_then(|row| cell(row, setting))
    };
    let fmt = |x: Option<(f64, f64)>| x.map_or("-".into(), |(m, s)| format!("{m:.2} ({s:.2})"));
    if let (Some(&first), Some(&last)) = (ns.first(), ns.last()) {
        // (a): Bootstrapped and PHE drop as N grows; Adam LMCDQN holds and leads at the largest N.
        let drops = ["bootstrapped", "phe"]
            .iter()
            .filter(|a| matches!((get(a, first, "a"), get(a, last, "a")), (Some(x), Some(y)) if clearly_above(x, y)))
            .count();
        let lmc_last = get("lmcdqn", last, "a");
        let lmc_leads = lmc_last.is_some_and(|l| {
            algos
                .iter()
                .filter(|a| *a != "lmcdqn")
                .all(|a| get(a, last, "a").is_none_or(|o| l.0 >= o.0))
        });
        let list: Vec<String> = algos
            .iter()
            .map(|a| {
                format!(
                    "{} {} -> {}",
                    strategy_label(a),
                    fmt(get(a, first, "a")),
                    fmt(get(a, last, "a"))
                )
            })
            .collect();
        out.push(format!(
            "Fig. 1 (a), standard training: the paper finds Bootstrapped DQN and PHE competitive at \
             N = 25 but dropping as N grows, with Adam LMCDQN holding up. Here (mean (se) over seeds, \
             N = {first} -> {last}): {}. Bootstrapped DQN and PHE drop by more than 2 se in {drops} of 2, \
             Adam LMCDQN {} at N = {last}: {}.",
            list.join("; "),
            if lmc_leads { "leads" } else { "does not lead" },
            verdict(drops + usize::from(lmc_leads), 3)
        ));
        // Per (strategy, N) cell, how often `to` is clearly above and below `from`; and at how
        // many N Adam LMCDQN has the best `to`.
        let compare = |from: &str, to: &str| {
            let (mut cells, mut above, mut below, mut lmc_best) = (0, 0, 0, 0);
            for &n in &ns {
                for a in &algos {
                    if let (Some(x), Some(y)) = (get(a, n, from), get(a, n, to)) {
                        cells += 1;
                        above += usize::from(clearly_above(y, x));
                        below += usize::from(clearly_above(x, y));
                    }
                }
                let best = algos
                    .iter()
                    .filter_map(|a| get(a, n, to).map(|v| (a, v.0)))
                    .max_by(|x, y| x.1.total_cmp(&y.1));
                lmc_best += usize::from(best.is_some_and(|(a, _)| a == "lmcdqn"));
            }
            (cells, above, below, lmc_best)
        };
        // (b): every method drops from (a) to (b); Adam LMCDQN outperforms the others.
        let (cells, _, dropped, lmc_best) = compare("a", "b");
        out.push(format!(
            "Fig. 1 (b), standard training tested under attack: the paper finds every method's \
             return dropping from (a) and Adam LMCDQN ahead of the others. Here the return drops \
             by more than 2 se in {dropped} of {cells} (strategy, N) cells, and Adam LMCDQN has \
             the best (b) at {lmc_best} of {} N: {}.",
            ns.len(),
            verdict(
                usize::from(dropped == cells) + usize::from(lmc_best == ns.len()),
                2
            )
        ));
        // (c): adversarial training improves every strategy; REAL Adam LMCDQN is the most robust.
        let (cells, improved, worse, lmc_best) = compare("b", "c");
        let per_n: Vec<String> = ns
            .iter()
            .map(|&n| {
                let row: Vec<String> = algos
                    .iter()
                    .map(|a| format!("{} {}", strategy_label(a), fmt(get(a, n, "c"))))
                    .collect();
                format!("N = {n}: {}", row.join(", "))
            })
            .collect();
        out.push(format!(
            "Fig. 1 (c), REAL training tested under attack: the paper finds adversarial training \
             improving every strategy over (b), and REAL with Adam LMCDQN the most robust. Here \
             (c) exceeds (b) by more than 2 se in {improved} of {cells} cells (and falls below it \
             in {worse}), and Adam LMCDQN has the best (c) at {lmc_best} of {} N ({}): {}.",
            ns.len(),
            per_n.join("; "),
            verdict(
                usize::from(improved == cells) + usize::from(lmc_best == ns.len()),
                2
            )
        ));
    }

    let fig3 = read_keyed(&results.join("tables/fig3.csv"), 4)?;
    let ei = |algo: &str, training: &str, test: &str| {
        fig3.iter()
            .find(|(k, _)| {
                let parts: Vec<&str> = k.split('/').collect();
                parts.first() == Some(&algo)
                    && parts.get(1) == Some(&training)
                    && parts.get(3) == Some(&test)
            })
            .and_then(|(_, row)| Some((cell(row, "ei")?, cell(row, "hz")?)))
    };
    let fmt_ei = |x: Option<((f64, f64), (f64, f64))>| {
        x.map_or("-".into(), |((e, s), (h, _))| {
            format!("EI {e:.3} ({s:.3}) at {h:.0} Hz")
        })
    };
    if !fig3.is_empty() {
        let lmc = ei("lmcdqn", "standard", "none");
        let others: Vec<_> = ["dqn", "bootstrapped"]
            .iter()
            .filter_map(|a| ei(a, "standard", "none"))
            .collect();
        let lowest = lmc.is_some_and(|l| others.iter().all(|o| l.0.0 <= o.0.0));
        out.push(format!(
            "Fig. 3 (a, b), controllers trained and tested without adversary: the paper finds Adam \
             LMCDQN reaching the lowest P_beta and EI. Here: Adam LMCDQN {}, DQN {}, Bootstrapped DQN \
             {} (untreated PD {}, open loop 130 Hz {}): Adam LMCDQN's EI is {}the lowest: {}.",
            fmt_ei(lmc),
            fmt_ei(ei("dqn", "standard", "none")),
            fmt_ei(ei("bootstrapped", "standard", "none")),
            fmt_ei(ei("untreated", "none", "none")),
            fmt_ei(ei("130", "none", "none")),
            if lowest { "" } else { "not " },
            verdict(usize::from(lowest), usize::from(lmc.is_some()))
        ));
        let real = ei("lmcdqn", "real", "trained");
        let around = real.is_some_and(|((e, _), _)| (0.05..=0.15).contains(&e));
        out.push(format!(
            "Fig. 3 (c, d), REAL controllers under a trained adversary (p = 0.1): the paper finds \
             REAL with Adam LMCDQN keeping EI around 0.1. Here: Adam LMCDQN {}, DQN {}, \
             Bootstrapped DQN {} (\"around 0.1\" read as 0.05-0.15): {}.",
            fmt_ei(real),
            fmt_ei(ei("dqn", "real", "trained")),
            fmt_ei(ei("bootstrapped", "real", "trained")),
            verdict(usize::from(around), usize::from(real.is_some()))
        ));
    }

    let sweeps = results.join("sweeps");
    let delay = |name: &str| read_keyed(&sweep_table(&sweeps, name), 1);
    let (standard, real) = (delay("delay-lmcdqn")?, delay("delay-real-lmcdqn")?);
    if standard.is_empty() && real.is_empty() {
        out.push(
            "Delayed feedback: not run in this results folder yet (`cargo xtask \
             reproduce-figures --only delay`)."
                .to_string(),
        );
    } else {
        let show = |t: &BTreeMap<String, BTreeMap<String, f64>>| {
            let mut v: Vec<(f64, String)> = t
                .iter()
                .filter_map(|(k, row)| {
                    let (m, s) = (row.get(columns::MEAN)?, row.get(columns::SE)?);
                    Some((k.parse::<f64>().ok()?, format!("{k}: {m:.2} ({s:.2})")))
                })
                .collect();
            v.sort_by(|a, b| a.0.total_cmp(&b.0));
            v.into_iter().map(|x| x.1).collect::<Vec<_>>().join(", ")
        };
        let lowest = |t: &BTreeMap<String, BTreeMap<String, f64>>| {
            t.values()
                .filter_map(|row| row.get(columns::MEAN).copied())
                .fold(f64::INFINITY, f64::min)
        };
        let holds = lowest(&real) >= lowest(&standard);
        out.push(format!(
            "Delayed feedback: the paper finds that training with varying episodic delays handles \
             them. Here Adam LMCDQN's final return per mean Poisson delay (episodes), standard \
             training: {}; REAL: {}. REAL's worst case is {}below standard training's: {}.",
            show(&standard),
            show(&real),
            if holds { "not " } else { "" },
            verdict(usize::from(holds), 1)
        ));
    }
    Ok(out)
}
