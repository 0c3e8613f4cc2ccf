//! The sweep's table: one row per combination, written from one list of columns (each a name
//! and how a row fills it), so that header and cells cannot disagree.

use std::fmt::Write as _;

use real_results::layout::{attack_columns, columns};
use real_results::stats::{MeanSe, SeedStats};
use real_robust::{ExactAttack, TimelineReport};

use super::plan::{Axis, Combination};
use crate::output::{RunFailure, SeedSummary, Summary};

/// The finished runs' summaries among `all`, per seed.
pub(super) fn finished(all: &[Option<SeedSummary>]) -> Vec<Option<&Summary>> {
    all.iter()
        .map(|s| match s {
            Some(SeedSummary::Finished(summary)) => Some(summary.as_ref()),
            _ => None,
        })
        .collect()
}

/// The first failure recorded among `all`.
pub(super) fn recorded_failure(all: &[Option<SeedSummary>]) -> Option<&RunFailure> {
    all.iter().find_map(|s| match s {
        Some(SeedSummary::Failed(failed)) => Some(&failed.as_ref().failure),
        _ => None,
    })
}

pub(super) fn status(
    combo: &Combination,
    summaries: &[Option<SeedSummary>],
    seeds: usize,
) -> String {
    let done = finished(summaries).iter().flatten().count();
    match (&combo.config, recorded_failure(summaries), &combo.failure) {
        (Err(e), _, _) => format!("invalid: {e}"),
        (_, Some(failure), _) => format!("failed: {}", failure.message),
        (_, None, Some(e)) => format!("failed: {e}"),
        _ if done < seeds => format!("incomplete: {done} of {seeds} seeds"),
        _ => "ok".into(),
    }
}

/// The sweep's table: one row per combination, the columns of [`table_columns`].
pub(super) fn table_csv(
    axes: &[Axis],
    combos: &[Combination],
    recorded: &[Vec<Option<SeedSummary>>],
    seeds: &[u64],
) -> String {
    let all: Vec<Vec<Option<&Summary>>> = recorded.iter().map(|r| finished(r)).collect();
    let finished_summaries = || all.iter().flatten().flatten();
    let mut attackers: Vec<String> = Vec::new();
    let mut timelines: Vec<String> = Vec::new();
    for summary in finished_summaries() {
        for a in &summary.attack {
            if !attackers.contains(&a.attacker) {
                attackers.push(a.attacker.clone());
            }
        }
        // DBS runs: each time-line test (by adversary) gets its metrics.
        for t in &summary.timeline {
            if !timelines.contains(&t.adversary) {
                timelines.push(t.adversary.clone());
            }
        }
    }
    let exact = finished_summaries().any(|summary| summary.exact.is_some());
    let columns = table_columns(axes, attackers, exact, timelines, seeds);
    let mut out: String = columns
        .iter()
        .map(|(name, _)| name.as_str())
        .collect::<Vec<_>>()
        .join(",");
    out.push('\n');
    for ((combo, sums), recorded) in combos.iter().zip(&all).zip(recorded) {
        let row = RowData {
            combo,
            sums,
            recorded,
            seeds: seeds.len(),
        };
        let cells: Vec<String> = columns.iter().map(|(_, cell)| cell(&row)).collect();
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    out
}

/// What a column of the sweep table reads of one combination: the combination, its finished
/// seeds' summaries (one per seed of the sweep), everything recorded for its seeds, and the
/// sweep's number of seeds.
pub(super) struct RowData<'a> {
    pub(super) combo: &'a Combination,
    pub(super) sums: &'a [Option<&'a Summary>],
    pub(super) recorded: &'a [Option<SeedSummary>],
    pub(super) seeds: usize,
}

/// A column of the sweep table: its name and how a row fills it, so that the header and the
/// cells come from one list.
pub(super) type Column<'a> = (String, Box<dyn Fn(&RowData) -> String + 'a>);

/// A number as a cell, empty for none.
pub(super) fn cell(value: Option<f64>) -> String {
    value.map_or(String::new(), |v| v.to_string())
}

/// The columns `name(stat)` of the statistics `stats` over seeds of the per-seed values that
/// `values` reads of a row.
pub(super) fn seed_stat_columns<'a>(
    stats: &[&'static str],
    name: impl Fn(&str) -> String,
    values: impl Fn(&RowData) -> Vec<f64> + Clone + 'a,
) -> Vec<Column<'a>> {
    let mut out: Vec<Column<'a>> = Vec::new();
    for &stat in stats {
        let values = values.clone();
        out.push((
            name(stat),
            Box::new(move |row| {
                cell(SeedStats::of(&values(row)).map(|s| match stat {
                    columns::MEAN => s.mean,
                    columns::SE => s.standard_error,
                    columns::CI95_LOW => s.ci95.0,
                    columns::CI95_HIGH => s.ci95.1,
                    _ => s.iqm,
                }))
            }),
        ));
    }
    out
}

/// The columns `name(mean)` and `name(se)` of the value that `value` reads of a row.
pub(super) fn mean_se_columns<'a>(
    name: impl Fn(&str) -> String,
    value: impl Fn(&RowData) -> Option<MeanSe> + Clone + 'a,
) -> Vec<Column<'a>> {
    let se = value.clone();
    vec![
        (
            name(columns::MEAN),
            Box::new(move |row| cell(value(row).map(|m| m.mean))),
        ),
        (
            name(columns::SE),
            Box::new(move |row| cell(se(row).map(|m| m.se))),
        ),
    ]
}

/// The columns of the sweep table, in order: the axes, status, the statistics of the seeds'
/// final returns, throughput; for runs with an attack test (a `[robust]` section) the
/// statistics over seeds of the protagonist's test return under each of `attackers`, and for
/// N-Chain (`exact`) the oracle's exact values; for DBS runs the Fig. 3 time lines' EI,
/// frequency (Hz), P_beta and reward after switch-on under each of `timelines`, mean and
/// standard error over all time lines of all seeds; then every seed's final return.
pub(super) fn table_columns<'a>(
    axes: &'a [Axis],
    attackers: Vec<String>,
    exact: bool,
    timelines: Vec<String>,
    seeds: &'a [u64],
) -> Vec<Column<'a>> {
    let mut out: Vec<Column<'a>> = Vec::new();
    for (i, axis) in axes.iter().enumerate() {
        out.push((
            csv_field(&axis.key),
            Box::new(move |row| csv_field(&row.combo.assignment[i].1)),
        ));
    }
    out.push((
        columns::STATUS.into(),
        Box::new(|row| csv_field(&status(row.combo, row.recorded, row.seeds))),
    ));
    let finals =
        |row: &RowData| -> Vec<f64> { row.sums.iter().flatten().map(|s| s.final_return).collect() };
    out.push((
        columns::SEEDS.into(),
        Box::new(move |row| finals(row).len().to_string()),
    ));
    let stats = [
        columns::MEAN,
        columns::SE,
        columns::CI95_LOW,
        columns::CI95_HIGH,
        columns::IQM,
    ];
    out.extend(seed_stat_columns(&stats, |stat| stat.to_string(), finals));
    // Seeds trained together share one process: its throughput counts all of them.
    out.push((
        columns::ENV_STEPS_PER_CPU_S.into(),
        Box::new(|row| {
            let speeds: Vec<f64> = row
                .sums
                .iter()
                .flatten()
                .map(|s| s.env_steps_per_cpu_s)
                .collect();
            match speeds.is_empty() {
                true => String::new(),
                false => format!("{:.0}", real_results::stats::mean(&speeds)),
            }
        }),
    ));
    for name in attackers {
        out.extend(attack_test_columns(name, &stats[..4]));
    }
    if exact {
        out.extend(exact_columns());
    }
    for name in timelines {
        out.extend(timeline_columns(name));
    }
    for (i, &seed) in seeds.iter().enumerate() {
        out.push((
            columns::seed(seed),
            Box::new(move |row| cell(row.sums[i].map(|s| s.final_return))),
        ));
    }
    out
}

/// The statistics `stats` over seeds of the attack test's return under `attacker`.
fn attack_test_columns<'a>(attacker: String, stats: &[&'static str]) -> Vec<Column<'a>> {
    let name = attacker.clone();
    let returns = move |row: &RowData| -> Vec<f64> {
        row.sums
            .iter()
            .flatten()
            .filter_map(|s| s.attack.iter().find(|a| a.attacker == attacker))
            .map(|a| a.mean_return)
            .collect()
    };
    seed_stat_columns(stats, |stat| columns::attack(&name, stat), returns)
}

/// N-Chain's oracle values of the attack test (mean and standard error over seeds), then the
/// trained attacker's share of the best response's damage (mean and minimum).
fn exact_columns<'a>() -> Vec<Column<'a>> {
    let exact_of = |row: &RowData| -> Vec<ExactAttack> {
        row.sums.iter().flatten().filter_map(|s| s.exact).collect()
    };
    let mut out: Vec<Column<'a>> = Vec::new();
    for (name, value) in EXACT_VALUES {
        out.extend(mean_se_columns(
            |stat| columns::exact(name, stat),
            move |row| {
                let xs: Vec<f64> = exact_of(row).iter().filter_map(value).collect();
                (!xs.is_empty()).then(|| MeanSe::of(&xs))
            },
        ));
    }
    let ratios = move |row: &RowData| -> Vec<f64> {
        exact_of(row)
            .iter()
            .filter_map(|e| e.damage_ratio())
            .collect()
    };
    out.push((
        columns::exact(attack_columns::DAMAGE_RATIO, columns::MEAN),
        Box::new(move |row| {
            let r = ratios(row);
            cell((!r.is_empty()).then(|| real_results::stats::mean(&r)))
        }),
    ));
    out.push((
        columns::exact(attack_columns::DAMAGE_RATIO, columns::MIN),
        Box::new(move |row| cell(ratios(row).into_iter().reduce(f64::min))),
    ));
    out
}

/// The DBS time lines' metrics under `adversary`: mean and standard error over every time
/// line of every seed.
fn timeline_columns<'a>(adversary: String) -> Vec<Column<'a>> {
    let mut out: Vec<Column<'a>> = Vec::new();
    for (metric, value) in TIMELINE_METRICS {
        let name = adversary.clone();
        out.extend(mean_se_columns(
            |stat| columns::timeline(&adversary, metric, stat),
            move |row| {
                let groups: Vec<(usize, MeanSe)> = row
                    .sums
                    .iter()
                    .flatten()
                    .filter_map(|s| s.timeline.iter().find(|t| t.adversary == name))
                    .filter_map(|r| value(r).map(|m| (r.timelines, m)))
                    .collect();
                (!groups.is_empty()).then(|| MeanSe::pooled(&groups))
            },
        ));
    }
    out
}

/// The exact values of the attack test in the table: column name, value.
pub(super) type ExactValue = (&'static str, fn(&ExactAttack) -> Option<f64>);
pub(super) const EXACT_VALUES: [ExactValue; 4] = [
    (attack_columns::EXACT_UNATTACKED, |e| {
        Some(e.unattacked_return)
    }),
    (attack_columns::EXACT_BEST_RESPONSE, |e| {
        Some(e.best_response_return)
    }),
    (attack_columns::EXACT_TRAINED_ATTACKER, |e| {
        e.trained_attacker_return
    }),
    (attack_columns::ROBUST_OPTIMUM, |e| {
        Some(e.robust_optimum_return)
    }),
];

/// The time-line metrics of the table: column name, value.
pub(super) type TimelineMetric = (&'static str, fn(&TimelineReport) -> Option<MeanSe>);
pub(super) const TIMELINE_METRICS: [TimelineMetric; 4] = [
    (columns::EI, |r| r.error_index),
    (columns::HZ, |r| Some(r.frequency_hz)),
    (columns::BETA, |r| Some(r.beta_normalised)),
    (columns::REWARD, |r| Some(r.reward)),
];

/// The table for a reader: label, mean +- se, CI, IQM.
pub(super) fn table_text(
    combos: &[Combination],
    recorded: &[Vec<Option<SeedSummary>>],
    seeds: usize,
) -> String {
    let width = combos
        .iter()
        .map(|c| c.label().len())
        .max()
        .unwrap_or(4)
        .max(11);
    let mut out = format!(
        "{:width$}  {:>16}  {:>17}  {:>7}  seeds\n",
        "combination", "mean +- se", "95% CI", "IQM"
    );
    for (combo, recorded) in combos.iter().zip(recorded) {
        let values: Vec<f64> = finished(recorded)
            .iter()
            .flatten()
            .map(|s| s.final_return)
            .collect();
        let label = combo.label();
        match SeedStats::of(&values) {
            Some(s) if values.len() == seeds => {
                let _ = writeln!(
                    out,
                    "{label:width$}  {:>8.3} +- {:<5.3}  [{:>6.3}, {:>6.3}]  {:>7.3}  {}",
                    s.mean, s.standard_error, s.ci95.0, s.ci95.1, s.iqm, s.n
                );
            }
            _ => {
                let _ = writeln!(out, "{label:width$}  {}", status(combo, recorded, seeds));
            }
        }
    }
    out
}

/// A CSV field, quoted when it holds a comma, quote or newline.
pub(super) fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use real_results::layout;

    #[test]
    fn csv_fields_with_commas_are_quoted() {
        assert_eq!(csv_field("ok"), "ok");
        assert_eq!(csv_field("[32,32]"), "\"[32,32]\"");
        assert_eq!(csv_field("say \"x\", y"), "\"say \"\"x\"\", y\"");
        assert_eq!(
            layout::combination_dir_name("agent.hidden=[32,32],env.n=5"),
            "agent.hidden=_32_32__env.n=5"
        );
    }
}
