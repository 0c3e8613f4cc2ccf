//! `tables/fig3-attack.csv`: every Fig. 3 controller's attack test under every adversary.

use std::collections::BTreeMap;

use anyhow::{Context, Result};

use super::{DbsChoice, STIMULATION_COST_COLUMN};

/// `tables/fig3-attack.csv`: per Fig. 3 controller and seed, its attack test (mean return
/// per test episode) under every attacker it faced (none, random, each constant action,
/// trained, strongest), the best constant attacker and its frequency, the damage (unattacked
/// minus attacked return) of the random, the best constant and the trained attacker, and
/// whether the trained one reached the best constant one's damage while it trained.
pub(super) fn attack_rows(choices: &[DbsChoice]) -> Result<Vec<String>> {
    let seeds = seed_summaries(choices)?;
    // Every attacker any seed faced, in the order of the first that faced the most.
    let names: Vec<String> = seeds
        .iter()
        .map(|s| {
            s.4["attack"]
                .as_array()
                .map(|a| {
                    a.iter()
                        .filter_map(|e| e["attacker"].as_str().map(String::from))
                        .collect::<Vec<_>>()
                })
                .unwrap_or_default()
        })
        .max_by_key(Vec::len)
        .unwrap_or_default();
    let mut header = format!("stimulation,training,{STIMULATION_COST_COLUMN},seed");
    for name in &names {
        header += &format!(",{name}_return");
    }
    header += ",best_constant_action,best_constant_hz,damage_random,damage_best_constant,\
               damage_trained,trained_reached_best_constant";
    let mut rows = vec![header];
    for (algo, training, cost, seed, json) in &seeds {
        rows.push(format!(
            "{algo},{training},{cost},{seed}{}",
            attack_cells(json, &names)
        ));
    }
    Ok(rows)
}

/// Every Fig. 3 controller seed's run summary: strategy, training, C, seed, summary.
type SeedSummary<'a> = (String, &'a str, String, u64, serde_json::Value);

fn seed_summaries(choices: &[DbsChoice]) -> Result<Vec<SeedSummary<'_>>> {
    let mut seeds = Vec::new();
    for choice in choices {
        for (training, dirs) in [("standard", &choice.standard), ("real", &choice.real)] {
            for dir in dirs {
                let path = dir.join(real_results::layout::SUMMARY);
                let Ok(text) = std::fs::read_to_string(&path) else {
                    continue;
                };
                let json: serde_json::Value = serde_json::from_str(&text)
                    .with_context(|| format!("{} is not a run summary", path.display()))?;
                let Some(seed) = json["seed"].as_u64() else {
                    continue;
                };
                seeds.push((
                    choice.algo.clone(),
                    training,
                    choice.cost.clone(),
                    seed,
                    json,
                ));
            }
        }
    }
    Ok(seeds)
}

/// A seed's cells after its key: its return under each of `names`, its best constant
/// attacker, the damages, and whether the trained attacker reached the best constant one.
fn attack_cells(json: &serde_json::Value, names: &[String]) -> String {
    use real_results::layout::attackers;
    let cell = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
    let returns: BTreeMap<String, f64> = json["attack"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|e| {
            Some((
                e["attacker"].as_str()?.to_string(),
                e["mean_return"].as_f64()?,
            ))
        })
        .collect();
    let mut line = String::new();
    for name in names {
        line += &format!(",{}", cell(returns.get(name).copied()));
    }
    let best = returns
        .iter()
        .filter_map(|(name, r)| Some((attackers::constant_action(name)?, *r)))
        .min_by(|a, b| a.1.total_cmp(&b.1));
    let unattacked = returns.get(attackers::NONE).copied();
    let damage = |attacked: Option<f64>| unattacked.zip(attacked).map(|(u, a)| u - a);
    let reached = json["attacker"]["reached_target"].as_bool();
    line += &format!(
        ",{},{},{},{},{},{}",
        best.map_or(String::new(), |b| b.0.to_string()),
        cell(best.map(|b| crate::landscape::action_hz(b.0))),
        cell(damage(returns.get(attackers::RANDOM).copied())),
        cell(damage(best.map(|b| b.1))),
        cell(damage(returns.get(attackers::TRAINED).copied())),
        reached.map_or(String::new(), |r| r.to_string()),
    );
    line
}
