//! One sentence per claim of the paper, judged by the verdict protocol
//! (`results/PROTOCOL.md`, [`crate::protocol`]): what the paper says, what the runs here
//! give, and one of three words ([`crate::verdict`]). Every level, margin and threshold comes
//! from the protocol; a claim the protocol lists with another statistic or test than the one
//! computed here is an error, not a sentence.

use std::path::Path;

use anyhow::Result;
use real_results::layout::{EVALS, RUNS, SUMMARY};
use real_results::means::{TEstimate, paired_t, t_interval, welch};
use real_results::multiplicity::holm;
use real_results::proportions::{
    Count, Stratum, cochran_mantel_haenszel, exact_stratified, fisher_exact,
    fisher_minimum_detectable, mantel_haenszel_difference, newcombe_difference,
    pooled_minimum_detectable, sign_minimum_detectable, sign_test,
};

use crate::fig1::{Cell, Fig1, Training};
use crate::plots::strategy_label;
use crate::protocol::{Claim, Direction, Protocol, Rule};
use crate::tables::{
    CHAIN_LENGTH, DELAY_LAMBDA, STRONGEST, TRAINED, UNATTACKED, combination_dir, dirs_with,
    split_csv_line,
};
use crate::verdict::{self, Judgement, MemberTest, Verdict};

mod classic;
mod delay;
mod fig1;
mod fig3;

pub use classic::{ArmReturns, cartpole_sentence};

use delay::delay_sentences;
pub use delay::delay_table;
use fig1::{
    attacker, fig1a_drop, fig1b_attack_drop, fig1c_real_improves, fig1c_real_lmcdqn, leads,
};
use fig3::fig3_sentences;

/// A sentence of the results README, with the claim and verdict it states, if any.
#[derive(Debug, Clone, PartialEq)]
pub struct Sentence {
    /// `(claim id, setting)`, e.g. `("fig1c-real-improves", "p = 0.1")`.
    pub claim: Option<(String, String)>,
    pub verdict: Option<Verdict>,
    pub text: String,
}

impl Sentence {
    fn judged(claim: &Claim, setting: &str, judgement: &Judgement, text: String) -> Self {
        Self {
            claim: Some((claim.id.clone(), setting.to_string())),
            verdict: Some(judgement.verdict),
            text: format!("{text}{}", judgement.ending()),
        }
    }

    fn plain(text: String) -> Self {
        Self {
            claim: None,
            verdict: None,
            text,
        }
    }
}

/// `0.026`, `7.1e-6`: a p-value.
fn p(value: f64) -> String {
    if value < 1e-3 {
        format!("{value:.1e}")
    } else {
        format!("{value:.3}")
    }
}

/// `+0.12 [-0.05, +0.30]`.
fn signed(value: f64, low: f64, high: f64) -> String {
    format!("{value:+.2} [{low:+.2}, {high:+.2}]")
}

/// `7/10`.
fn count(c: Count) -> String {
    format!("{}/{}", c.successes, c.trials)
}

/// What a Fisher test of `trials` could detect from the comparison's `base` rate at `level`.
fn could_detect_gain(
    trials: (u64, u64),
    base: f64,
    level: f64,
    protocol: &Protocol,
    direction: Direction,
) -> String {
    let higher = direction == Direction::Higher;
    let word = if higher { "gain" } else { "drop" };
    match fisher_minimum_detectable(trials, base, level, protocol.power, higher) {
        Some(d) => format!("a {word} of >= {d:.2} from {base:.2}"),
        None => format!("no {word} from {base:.2}"),
    }
}

/// What the pooled test over `strata` could detect.
fn could_detect_pooled(strata: &[Stratum], protocol: &Protocol, direction: Direction) -> String {
    let higher = direction == Direction::Higher;
    let word = if higher { "gain" } else { "drop" };
    match pooled_minimum_detectable(strata, protocol.alpha, protocol.power, higher) {
        Some(d) => format!(
            "the pooled test could detect a common {word} of >= {d:.2} in the rate at {:.0}% power",
            100.0 * protocol.power
        ),
        None => format!("the pooled test could detect no common {word} from these rates"),
    }
}

/// The level a member of a Holm family of `m` must pass at first.
fn holm_level(protocol: &Protocol, m: usize) -> f64 {
    protocol.alpha / m.max(1) as f64
}

/// The sentences of a results folder; `delay_n` is the chain length of its delay experiment.
pub fn sentences(results: &Path, delay_n: usize, protocol: &Protocol) -> Result<Vec<Sentence>> {
    let tables = results.join("tables");
    let fig1 = Fig1::read(&tables.join("fig1-seeds.csv"))?;
    let stronger = Fig1::read(&tables.join("fig1-p0.1-seeds.csv"))?;
    let mut out = Vec::new();
    if fig1.is_empty() {
        out.push(Sentence::plain(
            "Fig. 1: not run in this results folder yet (`cargo xtask reproduce-figures --only fig1`).".into(),
        ));
    } else {
        out.extend(fig1a_drop(&fig1, protocol)?);
        out.extend(leads(&fig1, Training::Standard, "p = 0.01", protocol)?);
    }
    for (experiment, setting) in [(&fig1, "p = 0.01"), (&stronger, "p = 0.1")] {
        if experiment.is_empty() {
            continue;
        }
        out.extend(attacker(experiment, setting, protocol));
        out.extend(fig1b_attack_drop(experiment, setting, protocol)?);
        out.extend(fig1c_real_improves(experiment, setting, protocol)?);
        out.extend(fig1c_real_lmcdqn(experiment, setting, protocol)?);
        out.extend(leads(experiment, Training::Real, setting, protocol)?);
    }
    out.extend(delay_sentences(results, delay_n, protocol)?);
    out.extend(fig3_sentences(results, protocol)?);
    let seeds_here = fig3::seeds_per_controller(results)?;
    for (_, folder, _, description) in crate::experiments::FIG3_READINGS {
        let reading = fig3_sentences(&results.join(folder), protocol)?;
        if reading.is_empty() {
            out.push(Sentence::plain(format!(
                "Fig. 3 with {description}: not run in this results folder yet (`cargo xtask \
                 reproduce-figures --only {folder}`)."
            )));
        }
        // A sensitivity analysis compares with the default reading only if both are one
        // generation of runs; a folder from another one says so.
        let seeds_there = fig3::seeds_per_controller(&results.join(folder))?;
        let generation = if seeds_there == seeds_here {
            String::new()
        } else {
            format!(
                ", another generation of runs: {seeds_there} training seeds per controller \
                 against the default reading's {seeds_here}"
            )
        };
        out.extend(reading.into_iter().map(|s| Sentence {
            claim: s.claim.map(|(id, setting)| (id, format!("{setting}, {folder}"))),
            verdict: s.verdict,
            text: format!(
                "Sensitivity analysis of an unstated choice, not a tuning toward the paper: with \
                 {description} (`--only {folder}`, {folder}/README.md{generation}): {}",
                s.text
            ),
        }));
    }
    out.extend(
        crate::landscape::sentences(results)?
            .into_iter()
            .map(Sentence::plain),
    );
    Ok(out)
}

/// The sentences of the results folder of Fig. 3 under another reading of P_beta
/// ([`crate::experiments::FIG3_READINGS`]), described by `description`.
pub fn reading_sentences(
    results: &Path,
    description: &str,
    protocol: &Protocol,
) -> Result<Vec<Sentence>> {
    let mut out = vec![Sentence::plain(format!(
        "This folder is Fig. 3 with {description}, instead of the default GPi spike trains: a \
         sensitivity analysis of a choice the paper leaves unstated, not a tuning toward its \
         claims. Same strategies, C grid, seeds and rules as the default reading's Fig. 3."
    ))];
    let fig3 = fig3_sentences(results, protocol)?;
    if fig3.is_empty() {
        out.push(Sentence::plain(
            "Fig. 3: no DBS run has finished here yet.".into(),
        ));
    }
    out.extend(fig3);
    Ok(out)
}

/// A pooled test's judgement and its description.
struct Pooled {
    judgement: Judgement,
    text: String,
}

/// The exact stratified test over `strata` under `claim`'s pooled rule, with the
/// Mantel-Haenszel difference, its interval and the CMH statistic.
fn pooled_test(strata: &[Stratum], claim: &Claim, protocol: &Protocol, of: &str) -> Pooled {
    let level = 1.0 - protocol.alpha;
    let exact = exact_stratified(strata);
    let mh = mantel_haenszel_difference(strata, level);
    let effect = mh.map_or(0.0, |d| d.value);
    let verdict = verdict::pooled(
        MemberTest {
            p_value: exact,
            effect,
        },
        claim.direction,
        protocol,
    );
    let cmh = cochran_mantel_haenszel(strata).map_or(String::new(), |(s, q)| {
        format!(", CMH chi2 = {s:.2} (p = {})", p(q))
    });
    let text = format!(
        "the Mantel-Haenszel difference of {of} {} (95%), exact stratified p = {}{cmh}",
        mh.map_or("-".into(), |d| signed(d.value, d.low, d.high)),
        p(exact)
    );
    Pooled {
        judgement: Judgement {
            verdict,
            could_detect: Some(could_detect_pooled(strata, protocol, claim.direction)),
        },
        text,
    }
}

/// What the tables of a results folder are, for its README.
pub const TABLES: &str = "\
- `tables/fig1-seeds.csv`: one row per trained protagonist: strategy, N, `training` (standard \
or real, each on seeds of its own), seed, its greedy test return without attack \
(`unattacked`) and under a PR-MDP adversary (p = 0.01) trained against it until its damage \
stopped growing (`attacked`), the exact values of N-Chain's oracle (the protagonist alone, \
against the exact best response, against the trained attacker; the robust optimum) and \
`solved` (its greedy policy optimal). Standard training's rows are Fig. 1 (a) (`unattacked`) \
and (b) (`attacked`), REAL's are (c). From `sweeps/fig1b-<algo>` \
(`configs/nchain/real-<algo>.toml --set robust.adversarial_training=false`) and \
`sweeps/fig1c-<algo>` (`configs/nchain/real-<algo>.toml`).
- `tables/fig1.csv`: per strategy and N, each arm's seeds, solves, solve rate and Wilson 95% \
interval; REAL minus standard solve rate with Newcombe's 95% interval, Fisher's p, its Holm \
adjustment over the cells and the smallest gain Fisher's test could detect at 80% power at \
the level of Holm's first step; the mean returns (a), (b), (c) with standard errors; the \
attack's effect (b) - (a) with the paired t 95% interval and the sign test (drops, rises, p); \
(c) - (b) with Welch's 95% interval; the exact values' means and the smallest share of the best \
response's damage a trained attacker did. The last row, `pooled`, takes every cell as a \
stratum: the Mantel-Haenszel difference with its 95% interval, the exact stratified p, the \
CMH statistic and p, the pooled test's minimum detectable gain, and the interquartile mean of \
the attacked returns of each arm over every cell (each cell's first k seeds, k the fewest any \
cell has, so that every cell counts the same) with rliable's stratified-bootstrap 95% \
interval. `tables/fig1-p0.1.csv` and `tables/fig1-p0.1-seeds.csv` are the same at p = 0.1 \
(`--only fig1-p0.1`, sweeps `fig1b-p0.1-<algo>`, `fig1c-p0.1-<algo>`), where run.
- `tables/delay-seeds.csv`: the delay experiment (`--only delay`), one row per Adam LMCDQN \
run at its N: `training` (standard or real), the mean delay `lambda` of its Poisson episodic \
delays (`none`: Fig. 1's runs without delay, `sweeps/fig1b-lmcdqn`, `sweeps/fig1c-lmcdqn`), \
seed, and the return of its last greedy evaluation, which the delay claims judge. From \
`sweeps/delay-lmcdqn` (`configs/nchain/delay-lmcdqn-poisson.toml`) and \
`sweeps/delay-real-lmcdqn` (`configs/nchain/delay-real-lmcdqn.toml`), where run.
- `tables/dbs-c.csv`: the DBS controllers trained without adversary at each C \
(`configs/dbs/real-<algo>.toml --set robust.adversarial_training=false --grid \
env.stimulation_cost=...`, `sweeps/dbs-c-<algo>`, several training seeds per C): the final \
return, and after switch-on of the Fig. 3 time lines (4000 ms untreated, then the controller \
for 6000 ms, 10 test networks per seed) the EI, frequency (Hz), normalised P_beta and reward, \
unattacked (`none_*`) and under an adversary trained against the controller (`trained_*`, \
p = 0.1). Each seed's value is its mean over its test networks; `_mean`, `_se`, `_ci95_low`, \
`_ci95_high` are the mean, standard error and Student's t 95% interval over seeds, and \
`_seed_<k>` each seed's value.
- `tables/fig3.csv`: per strategy, at its chosen C (the lowest mean frequency among the C whose \
mean EI over seeds stays below the protocol's effective EI, else the lowest EI), the standard \
and the REAL controller (`sweeps/fig3-<algo>`), unattacked and attacked, with the same columns \
over seeds; and the baselines (untreated PD, healthy, open loop 130 Hz), which are not trained \
(`n_seeds` 0): recorded on the test networks of every seed of the first chosen run, their \
statistics are over those networks.
- `tables/fig3-seeds.csv`: the controllers of `tables/fig3.csv`, one row per training seed.
- `tables/dbs-landscape.csv`: per reading of P_beta (`beta_source`, `beta_normalisation`) and \
stimulation (healthy, untreated, constant 15-180 Hz and 130 Hz), P_beta and EI after switch-on \
of the Fig. 3 time lines, mean and standard error over the test networks \
(`real dbs-landscape`, `sweeps/dbs-landscape`). `tables/dbs-landscape-optima.csv`: per reading \
and C in 0-0.3, the reward-optimal action frequency, its P_beta, EI and reward. \
`tables/dbs-landscape-readings.csv`: per reading, whether it separates healthy from PD, \
orders 130 Hz < 45 Hz < untreated (paired t 95% intervals over the networks), moves the optimum \
with C in [0.09, 0.17], and makes an EI < 0.1 policy optimal there.
- `sweeps/*/table.csv`: every sweep's own table (status, mean, standard error, Student's t 95% \
interval, IQM, throughput, attack and time-line columns, each seed's value).
";

#[cfg(test)]
mod tests {
    use super::*;

    /// Every claim of the protocol is judged here, under its own id: a claim added to the
    /// protocol without code, or judged under another name, fails.
    #[test]
    fn every_protocol_claim_is_judged() {
        let protocol = Protocol::load(&crate::repo()).unwrap();
        let code: String = [
            include_str!("mod.rs"),
            include_str!("fig1.rs"),
            include_str!("delay.rs"),
            include_str!("fig3.rs"),
            include_str!("classic.rs"),
        ]
        .iter()
        .map(|s| s.split("#[cfg(test)]").next().unwrap())
        .collect();
        for claim in &protocol.claims {
            let by_name = code.contains(&format!("\"{}\"", claim.id));
            assert!(by_name, "claim {} is not judged", claim.id);
        }
    }

    /// The numbers in the code of `source` outside comments, strings and its tests.
    fn code_numbers(source: &str) -> Vec<String> {
        let code = source.split("#[cfg(test)]").next().unwrap();
        let (mut out, mut chars) = (Vec::new(), code.chars().peekable());
        let mut previous = ' ';
        while let Some(c) = chars.next() {
            match c {
                '/' if chars.peek() == Some(&'/') => {
                    while chars.next().is_some_and(|c| c != '\n') {}
                }
                '"' => {
                    while let Some(c) = chars.next() {
                        match c {
                            '\\' => {
                                chars.next();
                            }
                            '"' => break,
                            _ => {}
                        }
                    }
                }
                '0'..='9' if !previous.is_alphanumeric() && previous != '_' => {
                    let mut number = c.to_string();
                    while let Some(&d) = chars.peek() {
                        let exponent_sign = (d == '-' || d == '+') && number.ends_with('e');
                        // A point belongs to the number only before a digit (`0..n` is a range).
                        let point =
                            d == '.' && chars.clone().nth(1).is_some_and(|c| c.is_ascii_digit());
                        if d.is_ascii_digit() || point || d == 'e' || exponent_sign {
                            number.push(d);
                            chars.next();
                        } else {
                            break;
                        }
                    }
                    if number.contains('.') || number.contains('e') {
                        out.push(number);
                    }
                }
                _ => {}
            }
            previous = c;
        }
        out
    }

    /// The judging code holds no threshold of its own: every level, margin and threshold of a
    /// verdict comes from the protocol. The only numbers allowed are arithmetic (0, 1, 2,
    /// percent) and when a p-value is printed in scientific notation.
    #[test]
    fn verdicts_take_every_threshold_from_the_protocol() {
        let allowed = ["0.0", "1.0", "2.0", "100.0", "1e-3"];
        for (name, source) in [
            ("claims/mod.rs", include_str!("mod.rs")),
            ("claims/fig1.rs", include_str!("fig1.rs")),
            ("claims/delay.rs", include_str!("delay.rs")),
            ("claims/fig3.rs", include_str!("fig3.rs")),
            ("claims/classic.rs", include_str!("classic.rs")),
            ("verdict.rs", include_str!("../verdict.rs")),
            ("fig1.rs", include_str!("../fig1.rs")),
        ] {
            let found: Vec<String> = code_numbers(source)
                .into_iter()
                .filter(|n| !allowed.contains(&n.as_str()))
                .collect();
            assert!(
                found.is_empty(),
                "{name} judges with numbers of its own: {found:?}"
            );
        }
        // The scan sees a threshold written into code.
        let planted =
            "fn rule(x: f64) -> bool { x < 0.05 } // 0.1 in a comment\nconst S: &str = \"0.2\";";
        assert_eq!(code_numbers(planted), ["0.05"]);
    }
}
