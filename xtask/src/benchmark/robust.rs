//! `cargo xtask benchmark --robust`: REAL on CartPole-v1 against standard training, each
//! protagonist attacked after training (the protocol's claim `cartpole-real-robust`).
//!
//! Both arms run `configs/classic/robust/real-dqn-cartpole.toml` at the protocol's
//! `[classic] p`, the standard one with `robust.adversarial_training=false`, on the
//! protocol's seeds of each arm. Writes `<results>/robust.csv` (per arm: the mean test return
//! unattacked, under the trained attacker and under the strongest, with t 95% intervals) and
//! `<results>/robust-seeds.csv` (every protagonist), and returns the README's sentence.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Result;
use real_results::layout::RUNS;
use real_results::means::{t_interval, welch};

use crate::claims::{ArmReturns, cartpole_sentence};
use crate::protocol::{Protocol, Seeds};
use crate::tables::write_table;

/// The REAL config; the standard arm is the same file without adversarial training.
pub(super) const CONFIG: &str = "configs/classic/robust/real-dqn-cartpole.toml";

/// The two arms: name, whether REAL trains adversarially.
const ARMS: [(&str, bool); 2] = [("standard", false), ("real", true)];

fn sweep_dir(results: &Path, arm: &str) -> PathBuf {
    results
        .join("sweeps")
        .join(format!("robust-{arm}-dqn-cartpole"))
}

/// The plan's sweeps of both arms.
pub(super) fn plan(root: &Path, results: &Path, protocol: &Protocol) -> String {
    let mut plan = String::new();
    for (arm, real) in ARMS {
        let first = match real {
            true => protocol.seeds.real_first,
            false => protocol.seeds.standard_first,
        };
        let set = [
            format!("robust.p={}", protocol.classic.p),
            format!("robust.adversarial_training={real}"),
        ];
        let _ = write!(
            plan,
            "[[sweep]]\nconfig = {:?}\nset = {set:?}\nseeds = {:?}\nout = {:?}\n\n",
            root.join(CONFIG).display().to_string(),
            Seeds::range(first, protocol.classic.seeds),
            sweep_dir(results, arm).display().to_string()
        );
    }
    plan
}

/// The tables and the README's sentence, if both arms have finished seeds.
pub(super) fn write(results: &Path, protocol: &Protocol) -> Result<Option<String>> {
    let [standard, real] =
        ARMS.map(|(arm, _)| ArmReturns::read(&sweep_dir(results, arm).join(RUNS).join("base")));
    let (standard, real) = (standard?, real?);
    if standard.seeds.is_empty() || real.seeds.is_empty() {
        return Ok(None);
    }
    let level = 1.0 - protocol.alpha;
    let mut rows = vec![
        "training,seeds,none_mean,none_low,none_high,trained_mean,trained_low,trained_high,\
         strongest_mean,strongest_low,strongest_high,welch_diff,welch_low,welch_high,welch_p"
            .to_string(),
    ];
    let mut per_seed = vec!["training,seed,none,trained,strongest".to_string()];
    // The REAL row also holds the claim's test: REAL - standard under the strongest attacker.
    let gap = welch(&standard.strongest, &real.strongest, level);
    for ((name, is_real), arm) in ARMS.iter().zip([&standard, &real]) {
        let cells = |v: &[f64]| {
            t_interval(v, level)
                .map_or(",,".into(), |t| format!("{},{},{}", t.value, t.low, t.high))
        };
        let test = match (is_real, gap) {
            (true, Some(g)) => format!("{},{},{},{}", g.value, g.low, g.high, g.p_value),
            _ => ",,,".into(),
        };
        rows.push(format!(
            "{name},{},{},{},{},{test}",
            arm.seeds.len(),
            cells(&arm.none),
            cells(&arm.trained),
            cells(&arm.strongest)
        ));
        for (i, seed) in arm.seeds.iter().enumerate() {
            per_seed.push(format!(
                "{name},{seed},{},{},{}",
                arm.none[i], arm.trained[i], arm.strongest[i]
            ));
        }
    }
    write_table(&results.join("robust.csv"), &rows)?;
    write_table(&results.join("robust-seeds.csv"), &per_seed)?;
    let sentence = cartpole_sentence(&standard, &real, protocol)?;
    Ok(sentence.map(|s| s.text))
}
