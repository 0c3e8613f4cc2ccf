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
    for (_, folder, _, description) in crate::experiments::FIG3_READINGS {
        let reading = fig3_sentences(&results.join(folder), protocol)?;
        if reading.is_empty() {
            out.push(Sentence::plain(format!(
                "Fig. 3 with {description}: not run in this results folder yet (`cargo xtask \
                 reproduce-figures --only {folder}`)."
            )));
        }
        out.extend(reading.into_iter().map(|s| Sentence {
            claim: s.claim.map(|(id, setting)| (id, format!("{setting}, {folder}"))),
            verdict: s.verdict,
            text: format!(
                "Sensitivity analysis of an unstated choice, not a tuning toward the paper: with \
                 {description} (`--only {folder}`, {folder}/README.md): {}",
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

/// `fig1a-drop`: Bootstrapped DQN and PHE solve the chain less often at the largest N than
/// at the smallest, pooled over the two.
fn fig1a_drop(fig1: &Fig1, protocol: &Protocol) -> Result<Vec<Sentence>> {
    let claim = protocol.claim("fig1a-drop", "solve_rate", "fisher", Rule::Pooled)?;
    let ns = fig1.ns();
    let (first, last) = (ns[0], ns[ns.len() - 1]);
    let solved = |algo: &str, n: usize| {
        fig1.cell(algo, n)
            .map(|c| c.solved(Training::Standard, protocol))
    };
    let mut strata = Vec::new();
    let mut shown = Vec::new();
    for algo in ["bootstrapped", "phe"] {
        let (Some(small), Some(large)) = (solved(algo, first), solved(algo, last)) else {
            continue;
        };
        let stratum = Stratum::new(large, small);
        shown.push(format!(
            "{} {} at N = {first} -> {} at N = {last} (Fisher p = {})",
            strategy_label(algo),
            count(small),
            count(large),
            p(fisher_exact(stratum))
        ));
        strata.push(stratum);
    }
    if strata.is_empty() {
        return Ok(vec![]);
    }
    let every: Vec<String> = fig1
        .algos()
        .iter()
        .map(|algo| {
            let per_n: Vec<String> = ns
                .iter()
                .filter_map(|&n| fig1.cell(algo, n))
                .map(|c| count(c.solved(Training::Standard, protocol)))
                .collect();
            format!("{} {}", strategy_label(algo), per_n.join(" -> "))
        })
        .collect();
    let members: Vec<MemberTest> = strata
        .iter()
        .map(|&s| MemberTest {
            p_value: fisher_exact(s),
            effect: s.arm.rate() - s.comparison.rate(),
        })
        .collect();
    let (_, adjusted) = verdict::all_members(&members, claim.direction, protocol);
    let alone = adjusted.iter().filter(|&&a| a <= protocol.alpha).count();
    let pooled = pooled_test(&strata, claim, protocol, "solve rates");
    let ns_text: Vec<String> = ns.iter().map(usize::to_string).collect();
    Ok(vec![Sentence::judged(
        claim,
        "",
        &pooled.judgement,
        format!(
            "Fig. 1 (a) [`{}`]: the paper finds Bootstrapped DQN and PHE competitive at N = 25 but \
             dropping as N grows. Solve rates of the standard protagonists (greedy policy optimal \
             by the exact oracle; N = {}): {}. Here {}; pooled over the two, {}; significant alone \
             after Holm in {alone} of {}",
            claim.id,
            ns_text.join(", "),
            every.join("; "),
            shown.join(", "),
            pooled.text,
            strata.len()
        ),
    )])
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

/// The attacker behind (b) and (c), against the exact best response (described, not judged).
fn attacker(fig1: &Fig1, setting: &str, protocol: &Protocol) -> Vec<Sentence> {
    let ratios: Vec<f64> = fig1
        .cells
        .iter()
        .flat_map(|c| c.standard.iter().chain(&c.real))
        .filter_map(|p| p.exact)
        .filter_map(|e| real_results::stats::damage_ratio(e[0], e[1], e[2]))
        .collect();
    if ratios.is_empty() {
        return vec![];
    }
    let share = protocol.nchain.attacker_damage_share;
    let near = ratios.iter().filter(|&&r| r >= share).count();
    let min = ratios.iter().copied().fold(f64::INFINITY, f64::min);
    vec![Sentence::plain(format!(
        "The attacker of (b) and (c) at {setting}, trained until its damage stopped growing, \
         evaluated exactly by dynamic programming on the chain: over {} protagonists whose exact \
         best response does damage, it does at least {:.0}% of that damage for {near}, and at least \
         {:.0}% for every one.",
        ratios.len(),
        100.0 * share,
        (100.0 * min).round() + 0.0
    ))]
}

/// `fig1b-attack-drop`: per strategy, the attacked return of each standard protagonist
/// against its unattacked one, by the exact sign test; Holm over the strategies.
fn fig1b_attack_drop(fig1: &Fig1, setting: &str, protocol: &Protocol) -> Result<Vec<Sentence>> {
    let claim = protocol.claim("fig1b-attack-drop", "return", "sign", Rule::AllMembers)?;
    let level = 1.0 - protocol.alpha;
    let algos = fig1.algos();
    let mut members = Vec::new();
    let mut shown = Vec::new();
    let mut untied = Vec::new();
    for algo in &algos {
        let cells: Vec<&Cell> = fig1.cells.iter().filter(|c| c.algo == *algo).collect();
        let drops: Vec<f64> = cells.iter().flat_map(|c| c.attack_drops()).collect();
        let (p_value, downs, ups) = sign_test(&drops);
        let mean = t_interval(&drops, level);
        members.push(MemberTest {
            p_value,
            effect: ups as f64 - downs as f64,
        });
        untied.push(downs + ups);
        shown.push(format!(
            "{} {downs} of {} drop and {ups} rise (p = {}; mean (b) - (a) {})",
            strategy_label(algo),
            drops.len(),
            p(p_value),
            mean.map_or("-".into(), |t| signed(t.value, t.low, t.high))
        ));
    }
    let (verdict, adjusted) = verdict::all_members(&members, claim.direction, protocol);
    let significant = adjusted.iter().filter(|&&a| a <= protocol.alpha).count();
    let level_m = holm_level(protocol, members.len());
    let fewest = untied.iter().copied().min().unwrap_or(0);
    let could_detect = match sign_minimum_detectable(fewest, level_m, protocol.power) {
        Some(share) => format!(
            "with {fewest} untied protagonists the sign test at the Holm level could detect drops in >= {:.0}% of them",
            100.0 * share
        ),
        None => format!("{fewest} untied protagonist(s) are too few for the Holm level"),
    };
    Ok(vec![Sentence::judged(
        claim,
        setting,
        &Judgement {
            verdict,
            could_detect: Some(could_detect),
        },
        format!(
            "Fig. 1 (b) at {setting} [`{}`]: the paper finds every method's return dropping under \
             attack. Per strategy, each standard protagonist's return under the attacker trained \
             against it minus its unattacked return, over its protagonists of every N, exact sign \
             test (95% paired t interval of the mean): {}; significant after Holm over the {} \
             strategies in {significant}",
            claim.id,
            shown.join("; "),
            members.len()
        ),
    )])
}

/// The runner-up of `algo` at `n` in `training`: the other strategy with the most solves.
fn runner_up<'a>(
    fig1: &'a Fig1,
    algo: &str,
    n: usize,
    training: Training,
    protocol: &Protocol,
) -> Option<&'a Cell> {
    fig1.cells
        .iter()
        .filter(|c| c.n == n && c.algo != algo && c.solved(training, protocol).trials > 0)
        .max_by(|a, b| {
            let rate = |c: &Cell| c.solved(training, protocol).rate();
            rate(a).total_cmp(&rate(b))
        })
}

/// `fig1b-lmcdqn-leads` (standard protagonists) and `fig1c-lmcdqn-leads` (REAL): the
/// headline strategy against the runner-up per N, Fisher, Holm over the N.
fn leads(
    fig1: &Fig1,
    training: Training,
    setting: &str,
    protocol: &Protocol,
) -> Result<Vec<Sentence>> {
    let (id, figure) = match training {
        Training::Standard => ("fig1b-lmcdqn-leads", "Fig. 1 (a, b)"),
        Training::Real => ("fig1c-lmcdqn-leads", "Fig. 1 (c)"),
    };
    let claim = protocol.claim(id, "solve_rate", "fisher", Rule::AllMembers)?;
    let headline = protocol.seeds.headline_algo.as_str();
    let mut members = Vec::new();
    let mut rows = Vec::new();
    for n in fig1.ns() {
        let (Some(own), Some(other)) = (
            fig1.cell(headline, n),
            runner_up(fig1, headline, n, training, protocol),
        ) else {
            continue;
        };
        let stratum = Stratum::new(
            own.solved(training, protocol),
            other.solved(training, protocol),
        );
        members.push(MemberTest {
            p_value: fisher_exact(stratum),
            effect: stratum.arm.rate() - stratum.comparison.rate(),
        });
        rows.push((n, other.algo.clone(), stratum));
    }
    if members.is_empty() {
        return Ok(vec![]);
    }
    let (verdict, adjusted) = verdict::all_members(&members, claim.direction, protocol);
    let level = 1.0 - protocol.alpha;
    let level_m = holm_level(protocol, members.len());
    let mut shown = Vec::new();
    let mut detect = Vec::new();
    for ((n, other, stratum), holm_p) in rows.iter().zip(&adjusted) {
        let d = newcombe_difference(*stratum, level);
        shown.push(format!(
            "N = {n}: {} {} against {} {}, {} (p = {}, Holm p = {})",
            strategy_label(headline),
            count(stratum.arm),
            strategy_label(other),
            count(stratum.comparison),
            d.map_or("-".into(), |d| signed(d.value, d.low, d.high)),
            p(fisher_exact(*stratum)),
            p(*holm_p)
        ));
        detect.push(format!(
            "{} at N = {n}",
            could_detect_gain(
                (stratum.arm.trials, stratum.comparison.trials),
                stratum.comparison.rate(),
                level_m,
                protocol,
                claim.direction
            )
        ));
    }
    let what = match training {
        Training::Standard => {
            "ahead of the others under attack (the attacked return of a protagonist follows whether it solves the chain)"
        }
        Training::Real => "the most robust under REAL training",
    };
    Ok(vec![Sentence::judged(
        claim,
        setting,
        &Judgement {
            verdict,
            could_detect: Some(format!(
                "at the Holm level it could detect {}",
                detect.join(", ")
            )),
        },
        format!(
            "{figure}{} [`{}`]: the paper finds {} {what}. Solve rate of the {} protagonists \
             against the runner-up (the other strategy with the most solves), Fisher, Holm over \
             the N: {}",
            match training {
                Training::Standard => String::new(),
                Training::Real => format!(" at {setting}"),
            },
            claim.id,
            strategy_label(headline),
            match training {
                Training::Standard => "standard",
                Training::Real => "REAL",
            },
            shown.join("; ")
        ),
    )])
}

/// `fig1c-real-improves`: REAL against standard training by solve rate, every cell a
/// stratum of the pooled test.
fn fig1c_real_improves(fig1: &Fig1, setting: &str, protocol: &Protocol) -> Result<Vec<Sentence>> {
    let claim = protocol.claim("fig1c-real-improves", "solve_rate", "fisher", Rule::Pooled)?;
    let cells: Vec<&Cell> = fig1
        .cells
        .iter()
        .filter(|c| !c.real.is_empty() && !c.standard.is_empty())
        .collect();
    if cells.is_empty() {
        return Ok(vec![]);
    }
    let strata: Vec<Stratum> = cells
        .iter()
        .map(|c| c.real_against_standard(protocol))
        .collect();
    let tests: Vec<f64> = strata.iter().map(|&s| fisher_exact(s)).collect();
    let adjusted = holm(&tests);
    let (mut higher, mut lower, mut up_sig, mut down_sig) = (0, 0, 0, 0);
    for (s, a) in strata.iter().zip(&adjusted) {
        let d = s.arm.rate() - s.comparison.rate();
        higher += usize::from(d > 0.0);
        lower += usize::from(d < 0.0);
        up_sig += usize::from(d > 0.0 && *a <= protocol.alpha);
        down_sig += usize::from(d < 0.0 && *a <= protocol.alpha);
    }
    let level = 1.0 - protocol.alpha;
    let mut returns_up = 0;
    let mut returns_down = 0;
    for c in &cells {
        let b: Vec<f64> = c.standard.iter().map(|p| p.attacked).collect();
        let real: Vec<f64> = c.real.iter().map(|p| p.attacked).collect();
        if let Some(w) = welch(&b, &real, level) {
            returns_up += usize::from(w.low > 0.0);
            returns_down += usize::from(w.high < 0.0);
        }
    }
    let per_cell: Vec<String> = cells
        .iter()
        .zip(&strata)
        .map(|(c, s)| {
            format!(
                "{} N = {} {} -> {}",
                strategy_label(&c.algo),
                c.n,
                count(s.comparison),
                count(s.arm)
            )
        })
        .collect();
    let pooled = pooled_test(&strata, claim, protocol, "solve rates");
    Ok(vec![Sentence::judged(
        claim,
        setting,
        &pooled.judgement,
        format!(
            "Fig. 1 (c) at {setting} [`{}`]: the paper finds adversarial training improving every \
             strategy over (b). Solve rates, standard -> REAL training (independent seeds): {}. \
             Pooled over the {} cells, {}. REAL is higher in {higher} cells and lower in {lower} \
             (Fisher per cell, significant after Holm: {up_sig} higher, {down_sig} lower); the \
             attacked return (secondary, Welch's 95% interval) is clearly higher in {returns_up} \
             cells and clearly lower in {returns_down}",
            claim.id,
            per_cell.join("; "),
            cells.len(),
            pooled.text
        ),
    )])
}

/// `fig1c-real-lmcdqn`: REAL against standard training of the headline strategy per N.
fn fig1c_real_lmcdqn(fig1: &Fig1, setting: &str, protocol: &Protocol) -> Result<Vec<Sentence>> {
    let claim = protocol.claim(
        "fig1c-real-lmcdqn",
        "solve_rate",
        "fisher",
        Rule::AllMembers,
    )?;
    let headline = protocol.seeds.headline_algo.as_str();
    let cells: Vec<&Cell> = fig1
        .cells
        .iter()
        .filter(|c| c.algo == headline && !c.real.is_empty())
        .collect();
    if cells.is_empty() {
        return Ok(vec![]);
    }
    let strata: Vec<Stratum> = cells
        .iter()
        .map(|c| c.real_against_standard(protocol))
        .collect();
    let members: Vec<MemberTest> = strata
        .iter()
        .map(|&s| MemberTest {
            p_value: fisher_exact(s),
            effect: s.arm.rate() - s.comparison.rate(),
        })
        .collect();
    let (verdict, adjusted) = verdict::all_members(&members, claim.direction, protocol);
    let level = 1.0 - protocol.alpha;
    let level_m = holm_level(protocol, members.len());
    let shown: Vec<String> = cells
        .iter()
        .zip(&strata)
        .zip(&adjusted)
        .map(|((c, s), a)| {
            let d = newcombe_difference(*s, level);
            format!(
                "N = {}: standard {} -> REAL {}, {} (p = {}, Holm p = {})",
                c.n,
                count(s.comparison),
                count(s.arm),
                d.map_or("-".into(), |d| signed(d.value, d.low, d.high)),
                p(fisher_exact(*s)),
                p(*a)
            )
        })
        .collect();
    let detect: Vec<String> = cells
        .iter()
        .zip(&strata)
        .map(|(c, s)| {
            format!(
                "{} at N = {}",
                could_detect_gain(
                    (s.arm.trials, s.comparison.trials),
                    s.comparison.rate(),
                    level_m,
                    protocol,
                    claim.direction
                ),
                c.n
            )
        })
        .collect();
    Ok(vec![Sentence::judged(
        claim,
        setting,
        &Judgement {
            verdict,
            could_detect: Some(format!(
                "at the Holm level it could detect {}",
                detect.join(", ")
            )),
        },
        format!(
            "Fig. 1 (c) at {setting} [`{}`]: the paper finds REAL with {} consistently robust. Solve \
             rate, REAL against standard training (Fisher, Holm over the N): {}",
            claim.id,
            strategy_label(headline),
            shown.join("; ")
        ),
    )])
}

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
fn delay_sentences(results: &Path, delay_n: usize, protocol: &Protocol) -> Result<Vec<Sentence>> {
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
        let mut lambdas: Vec<(f64, String)> = std::fs::read_dir(sweeps.join(delayed).join(RUNS))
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
        let arms: Vec<(String, Count)> = lambdas
            .iter()
            .map(|(_, v)| {
                Ok((
                    v.clone(),
                    solved(&last_evaluations(&combination_dir(
                        &sweeps.join(delayed),
                        DELAY_LAMBDA,
                        v,
                    ))?),
                ))
            })
            .collect::<Result<Vec<_>>>()?
            .into_iter()
            .filter(|(_, c)| c.trials > 0)
            .collect();
        if arms.is_empty() || without.trials == 0 {
            if id == "delay-real-no-harm" {
                out.push(Sentence::plain(
                    "Delayed feedback: not run in this results folder yet (`cargo xtask reproduce-figures --only delay`).".into(),
                ));
            }
            continue;
        }
        let margin = protocol.delay.solve_rate_margin;
        let strict = 1.0 - protocol.alpha / arms.len() as f64;
        let mut lows = Vec::new();
        let mut strict_highs = Vec::new();
        let mut shown = Vec::new();
        let mut half_widths = Vec::new();
        for (lambda, delayed) in &arms {
            let stratum = Stratum::new(*delayed, without);
            let (Some(d), Some(s)) = (
                newcombe_difference(stratum, 1.0 - protocol.alpha),
                newcombe_difference(stratum, strict),
            ) else {
                continue;
            };
            lows.push(d.low);
            strict_highs.push(s.high);
            half_widths.push((d.high - d.low) / 2.0);
            shown.push(format!(
                "lambda {lambda}: {} ({})",
                count(*delayed),
                signed(d.value, d.low, d.high)
            ));
        }
        let verdict = verdict::no_harm(&lows, &strict_highs, margin);
        let width = half_widths.iter().copied().fold(0.0, f64::max);
        out.push(Sentence::judged(
            claim,
            &format!("N = {delay_n}"),
            &Judgement {
                verdict,
                could_detect: Some(format!(
                    "with these seeds an interval reaches up to {width:.2} below its estimate, so no harm beyond {margin} could be shown unless the delayed runs' solve rate were at least {:+.2} against the undelayed",
                    width - margin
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
                shown.join("; ")
            ),
        ));
    }
    Ok(out)
}

/// The Fig. 3 controllers of `tables/fig3-seeds.csv`: `(algo, training, test)` -> each
/// seed's `(seed, metrics)`, metrics by column name.
struct Fig3Seeds(Vec<Fig3Row>);

/// `((algo, training, test), seed, metrics by column name)`.
type Fig3Row = (
    (String, String, String),
    u64,
    std::collections::BTreeMap<String, f64>,
);

impl Fig3Seeds {
    fn read(path: &Path) -> Result<Self> {
        let Ok(text) = std::fs::read_to_string(path) else {
            return Ok(Self(Vec::new()));
        };
        let mut lines = text.lines().map(split_csv_line);
        let Some(header) = lines.next() else {
            return Ok(Self(Vec::new()));
        };
        let col = |name: &str| header.iter().position(|h| h == name);
        let (Some(algo), Some(training), Some(test), Some(seed)) = (
            col("stimulation"),
            col("training"),
            col("test"),
            col("seed"),
        ) else {
            anyhow::bail!(
                "{} lacks stimulation, training, test or seed",
                path.display()
            );
        };
        let mut rows = Vec::new();
        for row in lines {
            let metrics = header
                .iter()
                .zip(&row)
                .filter_map(|(h, v)| Some((h.clone(), v.parse::<f64>().ok()?)))
                .collect();
            let Ok(s) = row[seed].parse() else { continue };
            rows.push((
                (row[algo].clone(), row[training].clone(), row[test].clone()),
                s,
                metrics,
            ));
        }
        Ok(Self(rows))
    }

    /// `(seed, value)` of `metric` of the controller `(algo, training)` under `test`.
    fn values(&self, algo: &str, training: &str, test: &str, metric: &str) -> Vec<(u64, f64)> {
        self.0
            .iter()
            .filter(|(k, _, _)| k.0 == algo && k.1 == training && k.2 == test)
            .filter_map(|(_, seed, m)| Some((*seed, *m.get(metric)?)))
            .collect()
    }

    fn plain(&self, algo: &str, training: &str, test: &str, metric: &str) -> Vec<f64> {
        self.values(algo, training, test, metric)
            .into_iter()
            .map(|(_, v)| v)
            .collect()
    }

    /// The controllers' strategies, in order of appearance.
    fn algos(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for (k, _, _) in &self.0 {
            if !out.contains(&k.0) {
                out.push(k.0.clone());
            }
        }
        out
    }
}

/// The values of the seeds that both `a` and `b` have, in seed order.
fn paired_by_seed(a: &[(u64, f64)], b: &[(u64, f64)]) -> (Vec<f64>, Vec<f64>) {
    a.iter()
        .filter_map(|(seed, x)| Some((*x, b.iter().find(|(s, _)| s == seed)?.1)))
        .unzip()
}

/// `0.123 [0.100, 0.150]`: a mean over seeds with its t interval.
fn show_t(t: Option<TEstimate>, digits: usize) -> String {
    t.map_or("-".into(), |t| {
        format!(
            "{:.digits$} [{:.digits$}, {:.digits$}]",
            t.value, t.low, t.high
        )
    })
}

/// The Fig. 3 sentences, from `tables/fig3-seeds.csv` (per training seed) and
/// `tables/fig3.csv` (the baselines over their test networks).
fn fig3_sentences(results: &Path, protocol: &Protocol) -> Result<Vec<Sentence>> {
    let seeds = Fig3Seeds::read(&results.join("tables/fig3-seeds.csv"))?;
    if seeds.0.is_empty() {
        return Ok(vec![]);
    }
    let level = 1.0 - protocol.alpha;
    let effective_ei = protocol.dbs.effective_ei;
    // The attack the claims judge: the strongest attacker found where the runs tested
    // constant ones beside the trained one, else the trained one.
    let attacked = match seeds.0.iter().any(|(k, _, _)| k.2 == STRONGEST) {
        true => STRONGEST,
        false => TRAINED,
    };
    let attack_words = match attacked {
        STRONGEST => {
            "the strongest adversary found (per controller the trained one or the best constant frequency, whichever did more damage)"
        }
        _ => "an adversary trained against it",
    };
    let effective = |algo: &str, training: &str, test: &str| {
        Count::of(
            seeds
                .plain(algo, training, test, "ei")
                .iter()
                .map(|&e| e < effective_ei),
        )
    };
    // A controller converged when its regret is within the protocol's share of the best
    // constant policy's reward (unknown without the landscape).
    let converged = |algo: &str, training: &str, test: &str| {
        let regrets = seeds.values(algo, training, test, "regret");
        let best = seeds.values(algo, training, test, "best_constant_reward");
        let share = protocol.dbs.converged_share;
        Count::of(
            regrets
                .iter()
                .zip(&best)
                .map(|(r, b)| r.1 <= share * b.1.abs()),
        )
    };
    let controller = |algo: &str, training: &str, test: &str| {
        let metric = |m: &str| t_interval(&seeds.plain(algo, training, test, m), level);
        let within = converged(algo, training, test);
        format!(
            "{} {} effective, EI {} at {} Hz, P_beta {}, reward {} per step{}",
            strategy_label(algo),
            count(effective(algo, training, test)),
            show_t(metric("ei"), 3),
            show_t(metric("hz"), 0),
            show_t(metric("beta"), 2),
            show_t(metric("reward"), 3),
            match within.trials {
                0 => String::new(),
                _ => format!(
                    ", {} within {:.0}% of the best constant stimulation's reward",
                    count(within),
                    100.0 * protocol.dbs.converged_share
                ),
            }
        )
    };
    let headline = protocol.seeds.headline_algo.as_str();
    let algos = seeds.algos();
    let mut out = Vec::new();

    // fig3-lmcdqn-lowest.
    let claim = protocol.claim(
        "fig3-lmcdqn-lowest",
        "effective_share",
        "fisher",
        Rule::AllMembers,
    )?;
    let own = effective(headline, "standard", UNATTACKED);
    let runner = algos.iter().filter(|a| *a != headline).max_by(|a, b| {
        effective(a, "standard", UNATTACKED)
            .rate()
            .total_cmp(&effective(b, "standard", UNATTACKED).rate())
    });
    if let (Some(runner), true) = (runner, own.trials > 0) {
        let other = effective(runner, "standard", UNATTACKED);
        let stratum = Stratum::new(own, other);
        let member = MemberTest {
            p_value: fisher_exact(stratum),
            effect: own.rate() - other.rate(),
        };
        let (verdict, _) = verdict::all_members(&[member], claim.direction, protocol);
        let lowest_other = algos
            .iter()
            .filter(|a| *a != headline)
            .filter_map(|a| {
                t_interval(&seeds.plain(a, "standard", UNATTACKED, "ei"), level)
                    .map(|t| (a, t.value))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let ei_gap = lowest_other.and_then(|(a, _)| {
            welch(
                &seeds.plain(a, "standard", UNATTACKED, "ei"),
                &seeds.plain(headline, "standard", UNATTACKED, "ei"),
                level,
            )
            .map(|w| {
                format!(
                    "mean EI {} - {} {} (Welch, p = {})",
                    strategy_label(headline),
                    strategy_label(a),
                    signed(w.value, w.low, w.high),
                    p(w.p_value)
                )
            })
        });
        let listed: Vec<String> = algos
            .iter()
            .map(|a| controller(a, "standard", UNATTACKED))
            .collect();
        let baselines = baseline_text(results)?;
        let d = newcombe_difference(stratum, level);
        out.push(Sentence::judged(
            claim,
            "",
            &Judgement {
                verdict,
                could_detect: Some(format!(
                    "it could detect {}",
                    could_detect_gain(
                        (own.trials, other.trials),
                        other.rate(),
                        protocol.alpha,
                        protocol,
                        claim.direction
                    )
                )),
            },
            format!(
                "Fig. 3 (a, b) [`{}`]: the paper finds {} reaching the lowest P_beta and EI. \
                 Controllers trained and tested without adversary, per training seed its mean over \
                 its test networks; effective means mean EI < {effective_ei}; means with t 95% \
                 intervals over seeds: {}{baselines}. Share of effective controllers against the \
                 runner-up {}: {} (Fisher p = {}); secondary, {}",
                claim.id,
                strategy_label(headline),
                listed.join("; "),
                strategy_label(runner),
                d.map_or("-".into(), |d| signed(d.value, d.low, d.high)),
                p(member.p_value),
                ei_gap.unwrap_or_else(|| "-".into())
            ),
        ));
    }

    // The attack test's adversaries against each other (described, not judged).
    if let Some(table) = crate::tables::SweepTable::read(&results.join("tables/fig3-attack.csv"))? {
        let (mut compared, mut reached, mut random_ahead) = (0, 0, 0);
        let mut frequencies: Vec<String> = Vec::new();
        for row in &table.rows {
            let get = |c: &str| table.number(row, c).ok().flatten();
            if let (Some(trained), Some(constant)) =
                (get("damage_trained"), get("damage_best_constant"))
            {
                compared += 1;
                reached += usize::from(trained >= constant);
                random_ahead +=
                    usize::from(get("damage_random").is_some_and(|r| r > trained.max(constant)));
                if let Some(hz) = get("best_constant_hz") {
                    frequencies.push(format!("{hz}"));
                }
            }
        }
        if compared > 0 {
            frequencies.sort();
            frequencies.dedup();
            out.push(Sentence::plain(format!(
                "The DBS attack test's adversaries (`tables/fig3-attack.csv`: the damage, \
                 unattacked minus attacked test return, of every constant frequency, a random and \
                 the trained attacker, on the same test episodes): the trained attacker did at \
                 least the best constant attacker's damage for {reached} of {compared} \
                 controllers (the best constant frequencies: {} Hz), and the random attacker did \
                 more than both for {random_ahead}.",
                frequencies.join(", ")
            )));
        }
    }

    // fig3-attack-raises: every controller, attacked against unattacked, paired by seed.
    let claim = protocol.claim("fig3-attack-raises", "ei", "paired_t", Rule::AllMembers)?;
    let mut members = Vec::new();
    let mut shown = Vec::new();
    let mut estimates = Vec::new();
    for algo in &algos {
        for training in ["standard", "real"] {
            let (before, after) = paired_by_seed(
                &seeds.values(algo, training, UNATTACKED, "ei"),
                &seeds.values(algo, training, attacked, "ei"),
            );
            let Some(t) = paired_t(&before, &after, level) else {
                continue;
            };
            let (b0, b1) = paired_by_seed(
                &seeds.values(algo, training, UNATTACKED, "beta"),
                &seeds.values(algo, training, attacked, "beta"),
            );
            let beta = paired_t(&b0, &b1, level);
            members.push(MemberTest {
                p_value: t.p_value,
                effect: t.value,
            });
            estimates.push(t);
            shown.push(format!(
                "{} {training} EI {} (p = {}), P_beta {}",
                strategy_label(algo),
                signed(t.value, t.low, t.high),
                p(t.p_value),
                beta.map_or("-".into(), |b| signed(b.value, b.low, b.high))
            ));
        }
    }
    if !members.is_empty() {
        let (verdict, adjusted) = verdict::all_members(&members, claim.direction, protocol);
        let significant = adjusted.iter().filter(|&&a| a <= protocol.alpha).count();
        let level_m = holm_level(protocol, members.len());
        let mde = estimates
            .iter()
            .map(|t| t.minimum_detectable(level_m, protocol.power))
            .fold(0.0, f64::max);
        out.push(Sentence::judged(
            claim,
            "",
            &Judgement {
                verdict,
                could_detect: Some(format!("at the Holm level it could detect a mean EI rise of about >= {mde:.3} in every controller")),
            },
            format!(
                "Fig. 3 (c, d) [`{}`]: the paper finds the attack (p = 0.1) raising P_beta and EI for \
                 every variant. Per controller, under {attack_words} - unattacked on the same test \
                 networks, paired by seed (paired t 95%): {}; significant after Holm over the {} \
                 controllers in {significant}",
                claim.id,
                shown.join("; "),
                members.len()
            ),
        ));
    }

    // fig3-real-ei: REAL with the headline strategy keeps EI around 0.1 under attack.
    let claim = protocol.claim("fig3-real-ei", "ei", "t", Rule::IntervalUpper)?;
    if let Some(t) = t_interval(&seeds.plain(headline, "real", attacked, "ei"), level) {
        let bound = protocol.dbs.ei_around_upper;
        let verdict = verdict::interval_upper(t.low, t.high, bound);
        let listed: Vec<String> = algos
            .iter()
            .map(|a| controller(a, "real", attacked))
            .collect();
        out.push(Sentence::judged(
            claim,
            "",
            &Judgement {
                verdict,
                could_detect: Some(format!(
                    "its 95% interval is +-{:.3} wide, so it could decide only a mean EI further than that from {bound}",
                    (t.high - t.low) / 2.0
                )),
            },
            format!(
                "Fig. 3 (c, d) [`{}`]: the paper finds REAL with {} keeping EI around 0.1 under \
                 attack. REAL controllers under {attack_words} (p = 0.1): {}. \
                 \"Around 0.1\" read as at most {bound}: {}'s mean EI {}",
                claim.id,
                strategy_label(headline),
                listed.join("; "),
                strategy_label(headline),
                show_t(Some(t), 3)
            ),
        ));
    }

    // fig3-real-robust: REAL against standard training under attack, by effective share.
    let claim = protocol.claim(
        "fig3-real-robust",
        "effective_share",
        "fisher",
        Rule::Pooled,
    )?;
    let strata: Vec<(String, Stratum)> = algos
        .iter()
        .map(|a| {
            (
                a.clone(),
                Stratum::new(
                    effective(a, "real", attacked),
                    effective(a, "standard", attacked),
                ),
            )
        })
        .filter(|(_, s)| s.arm.trials > 0 && s.comparison.trials > 0)
        .collect();
    if !strata.is_empty() {
        let only: Vec<Stratum> = strata.iter().map(|(_, s)| *s).collect();
        let pooled = pooled_test(&only, claim, protocol, "effective shares");
        let shown: Vec<String> = strata
            .iter()
            .map(|(a, s)| {
                let w = welch(
                    &seeds.plain(a, "standard", attacked, "ei"),
                    &seeds.plain(a, "real", attacked, "ei"),
                    level,
                );
                format!(
                    "{} effective {} -> {} (Fisher p = {}; mean EI REAL - standard {})",
                    strategy_label(a),
                    count(s.comparison),
                    count(s.arm),
                    p(fisher_exact(*s)),
                    w.map_or("-".into(), |w| signed(w.value, w.low, w.high))
                )
            })
            .collect();
        out.push(Sentence::judged(
            claim,
            "",
            &pooled.judgement,
            format!(
                "Robustness of the DBS controllers [`{}`]: REAL should make more controllers \
                 effective under attack. Standard -> REAL training, both under {attack_words}: {}; \
                 pooled over the strategies, {}",
                claim.id,
                shown.join("; "),
                pooled.text
            ),
        ));
    }
    Ok(out)
}

/// ` (untreated PD EI 0.399 at 0 Hz, open loop 130 Hz EI 0.001 at 130 Hz, on the same
/// seeds' test networks)`, or nothing without baselines.
fn baseline_text(results: &Path) -> Result<String> {
    let Some(table) = crate::tables::SweepTable::read(&results.join("tables/fig3.csv"))? else {
        return Ok(String::new());
    };
    let mut parts = Vec::new();
    for (name, label) in [("untreated", "untreated PD"), ("130", "open loop 130 Hz")] {
        let Some(row) = table
            .rows
            .iter()
            .find(|r| r.first().map(String::as_str) == Some(name))
        else {
            continue;
        };
        if let (Some(ei), Some(hz)) = (table.number(row, "ei_mean")?, table.number(row, "hz_mean")?)
        {
            parts.push(format!("{label} EI {ei:.3} at {hz:.0} Hz"));
        }
    }
    Ok(match parts.is_empty() {
        true => String::new(),
        false => format!(" ({}, on the same seeds' test networks)", parts.join(", ")),
    })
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
        let source = include_str!("claims.rs");
        let code = source.split("#[cfg(test)]").next().unwrap();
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
            ("claims.rs", include_str!("claims.rs")),
            ("verdict.rs", include_str!("verdict.rs")),
            ("fig1.rs", include_str!("fig1.rs")),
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
