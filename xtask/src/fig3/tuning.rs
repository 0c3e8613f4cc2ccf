//! The C tuning of Fig. 3: each strategy's completed C values and the rule that chooses one.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use real_results::layout::{TABLE, columns};

use crate::protocol::Protocol;

use super::{SeedTests, reading_of, seed_tests, seed_values};
use crate::tables::{STIMULATION_COST, SweepTable, UNATTACKED, combination_dir, final_return};

/// One completed C of a strategy's C-tuning sweep: its final return (`mean,se` cells of the
/// sweep table) and its seeds' tests.
pub struct Tuned {
    pub cost: String,
    pub final_return: String,
    pub seeds: Vec<SeedTests>,
    /// The reading of P_beta its runs were trained with.
    pub reading: Option<(String, String)>,
}

/// The completed C values of the C-tuning sweep in `sweep` (none if it has no table yet).
pub fn tuned(sweep: &Path) -> Result<Vec<Tuned>> {
    let Some(table) = SweepTable::read(&sweep.join(TABLE))? else {
        return Ok(Vec::new());
    };
    let (Some(k), Some(status)) = (table.col(STIMULATION_COST), table.col(columns::STATUS)) else {
        bail!(
            "{}/{TABLE} has no {STIMULATION_COST} or {} column",
            sweep.display(),
            columns::STATUS
        );
    };
    let mut out = Vec::new();
    for row in table.rows.iter().filter(|r| r[status] == "ok") {
        let cost = row[k].clone();
        let combination = combination_dir(sweep, STIMULATION_COST, &cost);
        out.push(Tuned {
            seeds: seed_tests(&combination)?,
            reading: reading_of(&combination)?,
            final_return: table.mean_se(row, final_return),
            cost,
        });
    }
    Ok(out)
}

/// `(C, mean EI, mean frequency)` of the unattacked controllers at each tuned C: means over
/// seeds of each seed's mean over its test networks.
pub fn candidates(tuned: &[Tuned]) -> Vec<(String, f64, f64)> {
    let mean_of = |t: &Tuned, metric: usize| {
        let values: Vec<f64> = seed_values(&t.seeds, UNATTACKED, metric)
            .into_iter()
            .map(|(_, v)| v)
            .collect();
        (!values.is_empty()).then(|| real_results::stats::mean(&values))
    };
    tuned
        .iter()
        .filter_map(|t| Some((t.cost.clone(), mean_of(t, 0)?, mean_of(t, 1)?)))
        .collect()
}

/// The paper's choice of C from `(C, mean EI, mean frequency)`: the lowest mean frequency
/// among the C that keep EI below `effective_ei` (the protocol's, after Gao et al. 2020); if
/// none does, the lowest EI.
pub fn choose_cost(candidates: &[(String, f64, f64)], effective_ei: f64) -> Option<&str> {
    let below: Vec<_> = candidates.iter().filter(|c| c.1 < effective_ei).collect();
    let chosen = match below.is_empty() {
        false => below.into_iter().min_by(|a, b| a.2.total_cmp(&b.2)),
        true => candidates.iter().min_by(|a, b| a.1.total_cmp(&b.1)),
    };
    chosen.map(|c| c.0.as_str())
}

/// The C-tuning sweep of `algo` under `sweeps`.
pub fn tuning_sweep(sweeps: &Path, algo: &str) -> PathBuf {
    sweeps.join(format!("dbs-c-{algo}"))
}

/// The sweep of `algo`'s REAL controller at its chosen C under `sweeps`.
pub fn real_sweep(sweeps: &Path, algo: &str) -> PathBuf {
    sweeps.join(format!("fig3-{algo}"))
}

/// `algo`'s chosen C from its C-tuning sweep, if it has a completed C.
pub fn chosen_cost(sweeps: &Path, algo: &str, protocol: &Protocol) -> Result<Option<String>> {
    let tuned = tuned(&tuning_sweep(sweeps, algo))?;
    Ok(choose_cost(&candidates(&tuned), protocol.dbs.effective_ei).map(str::to_string))
}
