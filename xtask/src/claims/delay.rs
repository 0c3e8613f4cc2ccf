//! The delay claims: REAL with delays against REAL without, standard against standard.
//! The runs' last evaluations go into `tables/delay-seeds.csv` where the runs are
//! ([`delay_table`]), and the sentences read that table, so that a results folder regenerated
//! on a machine without the runs keeps them, as it keeps Fig. 1's.

use anyhow::{Context, bail};

use super::*;

/// The delay experiment's per-run table, relative to a results folder.
const TABLE: &str = "tables/delay-seeds.csv";
/// Its `lambda` for the runs trained without delay.
const UNDELAYED: &str = "none";
/// Per training: its name in the table, the delay sweep, the Fig. 1 sweep of its runs
/// without delay, the claim, and how the sentence names the training.
const ARMS: [(&str, &str, &str, &str, &str); 2] = [
    (
        "real",
        "delay-real-lmcdqn",
        "fig1c-lmcdqn",
        "delay-real-no-harm",
        "REAL",
    ),
    (
        "standard",
        "delay-lmcdqn",
        "fig1b-lmcdqn",
        "delay-standard-no-harm",
        "standard training",
    ),
];

/// Finished runs, by seed: the return of each one's last greedy evaluation.
type Runs = Vec<(u64, f64)>;

/// Each finished seed's last greedy evaluation (`evals.csv`) in a sweep combination folder,
/// with its seed (from its summary).
fn last_evaluations(combination: &Path) -> Result<Runs> {
    let mut out = Vec::new();
    for dir in dirs_with(combination, EVALS) {
        let Ok(summary) = std::fs::read_to_string(dir.join(SUMMARY)) else {
            continue;
        };
        let summary: serde_json::Value = serde_json::from_str(&summary)
            .with_context(|| format!("{} is not a run summary", dir.join(SUMMARY).display()))?;
        let Some(seed) = summary["seed"].as_u64() else {
            bail!("{}: no seed", dir.join(SUMMARY).display());
        };
        let path = dir.join(EVALS);
        let text = std::fs::read_to_string(&path)?;
        let mut lines = text.lines();
        let header = split_csv_line(lines.next().unwrap_or_default());
        let column = header.iter().position(|h| h == "mean_return");
        if let (Some(k), Some(last)) = (column, lines.last())
            && let Ok(v) = split_csv_line(last)[k].parse()
        {
            out.push((seed, v));
        }
    }
    Ok(out)
}

/// Writes `tables/delay-seeds.csv` from the sweeps of `results` (a row per run: training,
/// mean delay lambda or `none`, seed, last evaluation's return; the runs without delay are
/// Fig. 1's at N = `delay_n`), if they hold a delayed and an undelayed run of some training;
/// otherwise the table stays as it is.
pub fn delay_table(results: &Path, delay_n: usize) -> Result<()> {
    let sweeps = results.join("sweeps");
    let mut rows = vec!["training,lambda,seed,last_return".to_string()];
    let mut complete = false;
    for (training, delayed, undelayed, _, _) in ARMS {
        let without = last_evaluations(&combination_dir(
            &sweeps.join(undelayed),
            CHAIN_LENGTH,
            &delay_n.to_string(),
        ))?;
        let arms = lambda_arms(&sweeps.join(delayed))?;
        complete |= !without.is_empty() && !arms.is_empty();
        for (lambda, runs) in std::iter::once((UNDELAYED.to_string(), without)).chain(arms) {
            rows.extend(
                runs.iter()
                    .map(|(seed, r)| format!("{training},{lambda},{seed},{r}")),
            );
        }
    }
    if !complete {
        println!(
            "no delay runs under {}: its table stays as it is",
            results.display()
        );
        return Ok(());
    }
    crate::tables::write_table(&results.join(TABLE), &rows)
}

/// The delay claims: with delay against without, standard against standard and REAL
/// against REAL, by the solve rate of each run's last evaluation (`tables/delay-seeds.csv`).
pub(super) fn delay_sentences(
    results: &Path,
    delay_n: usize,
    protocol: &Protocol,
) -> Result<Vec<Sentence>> {
    let mut out = Vec::new();
    let solved = |returns: &[f64]| {
        Count::of(
            returns
                .iter()
                .map(|&r| r >= protocol.nchain.optimum - protocol.nchain.solved_tolerance),
        )
    };
    let table = read_table(&results.join(TABLE))?;
    for (training, _, undelayed, id, what) in ARMS {
        let claim = protocol.claim(id, "solve_rate", "newcombe", Rule::NoHarm)?;
        let arm = |lambda: &str| -> Vec<f64> {
            table
                .iter()
                .filter(|(t, l, _)| t == training && l == lambda)
                .map(|(_, _, r)| *r)
                .collect()
        };
        let without = solved(&arm(UNDELAYED));
        // In the table's order, which [`delay_table`] wrote in increasing mean delay.
        let mut lambdas: Vec<&str> = Vec::new();
        for (t, l, _) in &table {
            if t == training && l != UNDELAYED && !lambdas.contains(&l.as_str()) {
                lambdas.push(l);
            }
        }
        let arms: Vec<(String, Count)> = lambdas
            .iter()
            .map(|l| (l.to_string(), solved(&arm(l))))
            .collect();
        if arms.is_empty() || without.trials == 0 {
            if training == ARMS[0].0 {
                out.push(Sentence::plain(
                    "Delayed feedback: not run in this results folder yet (`cargo xtask reproduce-figures --only delay`).".into(),
                ));
            }
            continue;
        }
        let margin = protocol.delay.solve_rate_margin;
        let d = differences(&arms, without, protocol);
        let what_capitalised = what[..1].to_uppercase() + &what[1..];
        out.push(Sentence::judged(
            claim,
            &format!("N = {delay_n}"),
            &Judgement {
                verdict: verdict::no_harm(&d.lows, &d.strict_highs, margin),
                could_detect: Some(format!(
                    "with these seeds an interval reaches up to {:.2} below its estimate, so no harm beyond {margin} could be shown unless the delayed runs' solve rate were at least {:+.2} against the undelayed",
                    d.width,
                    d.width - margin
                )),
            },
            format!(
                "Delayed feedback [`{}`]: the paper finds that training with episodic delays handles \
                 them. {what_capitalised} of Adam LMCDQN at N = {delay_n} under Poisson delays of \
                 mean lambda episodes against {what} without delay (`sweeps/{undelayed}`, {}), by \
                 the solve rate of each run's last greedy evaluation, with - without (Newcombe's \
                 95% interval): {}. No harm means every interval above -{margin}",
                claim.id,
                count(without),
                d.shown.join("; ")
            ),
        ));
    }
    Ok(out)
}

/// The rows of `tables/delay-seeds.csv` (training, lambda, last return), in its order; none
/// if it is missing.
fn read_table(path: &Path) -> Result<Vec<(String, String, f64)>> {
    let Some(table) = crate::tables::SweepTable::read(path)? else {
        return Ok(Vec::new());
    };
    let mut rows = Vec::new();
    for row in &table.rows {
        let value = table
            .number(row, "last_return")?
            .with_context(|| format!("{}: a row without its return", path.display()))?;
        let cell = |name| table.cell(row, name).map(str::to_string);
        rows.push((cell("training")?, cell("lambda")?, value));
    }
    Ok(rows)
}

/// Each delayed arm against the undelayed one: the lower ends of the 95% intervals of the
/// solve-rate difference, the upper ends at the Bonferroni-strict level the no-harm rule
/// reads, the shown text per arm, and the widest half-width (what the seeds could resolve).
struct Differences {
    lows: Vec<f64>,
    strict_highs: Vec<f64>,
    shown: Vec<String>,
    width: f64,
}

fn differences(arms: &[(String, Count)], without: Count, protocol: &Protocol) -> Differences {
    let strict = 1.0 - protocol.alpha / arms.len() as f64;
    let mut d = Differences {
        lows: Vec::new(),
        strict_highs: Vec::new(),
        shown: Vec::new(),
        width: 0.0,
    };
    for (lambda, delayed) in arms {
        let stratum = Stratum::new(*delayed, without);
        let (Some(diff), Some(s)) = (
            newcombe_difference(stratum, 1.0 - protocol.alpha),
            newcombe_difference(stratum, strict),
        ) else {
            continue;
        };
        d.lows.push(diff.low);
        d.strict_highs.push(s.high);
        d.width = d.width.max((diff.high - diff.low) / 2.0);
        d.shown.push(format!(
            "lambda {lambda}: {} ({})",
            count(*delayed),
            signed(diff.value, diff.low, diff.high)
        ));
    }
    d
}

/// Per mean delay lambda of the delay sweep `sweep` (in increasing order), its finished
/// runs' last evaluations with their seeds; lambdas with no finished run are left out.
fn lambda_arms(sweep: &Path) -> Result<Vec<(String, Runs)>> {
    let mut lambdas: Vec<(f64, String)> = std::fs::read_dir(sweep.join(RUNS))
        .map(|entries| {
            entries
                .flatten()
                .filter_map(|e| {
                    let name = e.file_name().to_string_lossy().to_string();
                    let value = name.strip_prefix(&format!("{DELAY_LAMBDA}="))?.to_string();
                    Some((value.parse().ok()?, value))
                })
                .collect()
        })
        .unwrap_or_default();
    lambdas.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut arms = Vec::new();
    for (_, v) in lambdas {
        let runs = last_evaluations(&combination_dir(sweep, DELAY_LAMBDA, &v))?;
        if !runs.is_empty() {
            arms.push((v, runs));
        }
    }
    Ok(arms)
}
