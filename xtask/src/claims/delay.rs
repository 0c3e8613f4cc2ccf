//! The delay claims: REAL with delays against REAL without, standard against standard.

use super::*;

/// Each seed's last greedy evaluation (`evals.csv`) in a sweep combination folder.
fn last_evaluations(combination: &Path) -> Result<Vec<f64>> {
    let mut out = Vec::new();
    for dir in dirs_with(combination, EVALS) {
        if !dir.join(SUMMARY).is_file() {
            continue;
        }
        let path = dir.join(EVALS);
        let text = std::fs::read_to_string(&path)?;
        let mut lines = text.lines();
        let header = split_csv_line(lines.next().unwrap_or_default());
        let column = header.iter().position(|h| h == "mean_return");
        if let (Some(k), Some(last)) = (column, lines.last())
            && let Ok(v) = split_csv_line(last)[k].parse()
        {
            out.push(v);
        }
    }
    Ok(out)
}

/// The delay claims: with delay against without, standard against standard and REAL
/// against REAL, by the solve rate of each run's last evaluation.
pub(super) fn delay_sentences(
    results: &Path,
    delay_n: usize,
    protocol: &Protocol,
) -> Result<Vec<Sentence>> {
    let sweeps = results.join("sweeps");
    let mut out = Vec::new();
    let solved = |returns: &[f64]| {
        Count::of(
            returns
                .iter()
                .map(|&r| r >= protocol.nchain.optimum - protocol.nchain.solved_tolerance),
        )
    };
    let n = delay_n.to_string();
    for (id, delayed, undelayed, what, other) in [
        (
            "delay-real-no-harm",
            "delay-real-lmcdqn",
            "fig1c-lmcdqn",
            "REAL",
            "REAL",
        ),
        (
            "delay-standard-no-harm",
            "delay-lmcdqn",
            "fig1b-lmcdqn",
            "Standard training",
            "standard training",
        ),
    ] {
        let claim = protocol.claim(id, "solve_rate", "newcombe", Rule::NoHarm)?;
        let without = solved(&last_evaluations(&combination_dir(
            &sweeps.join(undelayed),
            CHAIN_LENGTH,
            &n,
        ))?);
        let arms = lambda_arms(&sweeps.join(delayed), &solved)?;
        if arms.is_empty() || without.trials == 0 {
            if id == "delay-real-no-harm" {
                out.push(Sentence::plain(
                    "Delayed feedback: its runs are not in this results folder (`sweeps/delay-*` \
                     and the N = 25 Adam LMCDQN runs of Fig. 1 it compares with: `cargo xtask \
                     reproduce-figures --only delay` where `--only fig1` ran), so its claims \
                     are not judged here."
                        .into(),
                ));
            }
            continue;
        }
        let margin = protocol.delay.solve_rate_margin;
        let d = differences(&arms, without, protocol);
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
                 them. {what} of Adam LMCDQN at N = {delay_n} under Poisson delays of mean lambda \
                 episodes against {} without delay (`sweeps/{undelayed}`, {}), by the solve \
                 rate of each run's last greedy evaluation, with - without (Newcombe's 95% \
                 interval): {}. No harm means every interval above -{margin}",
                claim.id,
                other,
                count(without),
                d.shown.join("; ")
            ),
        ));
    }
    Ok(out)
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

/// Per mean delay lambda of the delay sweep `sweep` (in increasing order), the solve count of
/// its runs' last evaluations (`solved`); lambdas with no finished run are left out.
fn lambda_arms(sweep: &Path, solved: &dyn Fn(&[f64]) -> Count) -> Result<Vec<(String, Count)>> {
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
        let count = solved(&last_evaluations(&combination_dir(
            sweep,
            DELAY_LAMBDA,
            &v,
        ))?);
        if count.trials > 0 {
            arms.push((v, count));
        }
    }
    Ok(arms)
}
