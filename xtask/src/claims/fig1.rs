//! The Fig. 1 claims (N-Chain): the drop with N, the attack's effect, who leads, and what
//! REAL training changes, judged by solve rates.

use super::*;

/// `fig1a-drop`: Bootstrapped DQN and PHE solve the chain less often at the largest N than
/// at the smallest, pooled over the two.
pub(super) fn fig1a_drop(fig1: &Fig1, protocol: &Protocol) -> Result<Vec<Sentence>> {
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
    let members: Vec<MemberTest> = strata.iter().map(|&s| MemberTest::fisher(s)).collect();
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

/// The attacker behind (b) and (c), against the exact best response (described, not judged).
pub(super) fn attacker(fig1: &Fig1, setting: &str, protocol: &Protocol) -> Vec<Sentence> {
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
pub(super) fn fig1b_attack_drop(
    fig1: &Fig1,
    setting: &str,
    protocol: &Protocol,
) -> Result<Vec<Sentence>> {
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
pub(super) fn leads(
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
        members.push(MemberTest::fisher(stratum));
        rows.push((n, other.algo.clone(), stratum));
    }
    if members.is_empty() {
        return Ok(vec![]);
    }
    let (verdict, adjusted) = verdict::all_members(&members, claim.direction, protocol);
    let (shown, detect) = leads_rows(&rows, &adjusted, headline, claim.direction, protocol);
    let what = match training {
        Training::Standard => {
            "ahead of the others under attack (the attacked return of a protagonist follows whether it solves the chain)"
        }
        Training::Real => "the most robust under REAL training",
    };
    Ok(vec![Sentence::judged(
        claim,
        setting,
        &holm_judgement(verdict, &detect),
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

/// Per N of `leads`: the sentence's comparison with the runner-up, and what its test could
/// detect at the Holm level.
fn leads_rows(
    rows: &[(usize, String, Stratum)],
    adjusted: &[f64],
    headline: &str,
    direction: Direction,
    protocol: &Protocol,
) -> (Vec<String>, Vec<String>) {
    let level = 1.0 - protocol.alpha;
    let level_m = holm_level(protocol, rows.len());
    let mut shown = Vec::new();
    let mut detect = Vec::new();
    for ((n, other, stratum), holm_p) in rows.iter().zip(adjusted) {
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
        detect.push(detect_at_n(*stratum, *n, level_m, protocol, direction));
    }
    (shown, detect)
}

/// `fig1c-real-improves`: REAL against standard training by solve rate, every cell a
/// stratum of the pooled test.
pub(super) fn fig1c_real_improves(
    fig1: &Fig1,
    setting: &str,
    protocol: &Protocol,
) -> Result<Vec<Sentence>> {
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
pub(super) fn fig1c_real_lmcdqn(
    fig1: &Fig1,
    setting: &str,
    protocol: &Protocol,
) -> Result<Vec<Sentence>> {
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
    let members: Vec<MemberTest> = strata.iter().map(|&s| MemberTest::fisher(s)).collect();
    let (verdict, adjusted) = verdict::all_members(&members, claim.direction, protocol);
    let level = 1.0 - protocol.alpha;
    let level_m = holm_level(protocol, members.len());
    let shown = per_n_rows(&cells, &strata, &adjusted, level);
    let detect: Vec<String> = cells
        .iter()
        .zip(&strata)
        .map(|(c, s)| detect_at_n(*s, c.n, level_m, protocol, claim.direction))
        .collect();
    Ok(vec![Sentence::judged(
        claim,
        setting,
        &holm_judgement(verdict, &detect),
        format!(
            "Fig. 1 (c) at {setting} [`{}`]: the paper finds REAL with {} consistently robust. Solve \
             rate, REAL against standard training (Fisher, Holm over the N): {}",
            claim.id,
            strategy_label(headline),
            shown.join("; ")
        ),
    )])
}

/// Per chain length, the headline strategy's solve counts standard -> REAL, the Newcombe
/// difference, and Fisher's p before and after Holm's adjustment.
fn per_n_rows(cells: &[&Cell], strata: &[Stratum], adjusted: &[f64], level: f64) -> Vec<String> {
    cells
        .iter()
        .zip(strata)
        .zip(adjusted)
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
        .collect()
}

/// A per-N family's judgement: its verdict, and what each member could detect at its
/// Holm level.
fn holm_judgement(verdict: Verdict, detect: &[String]) -> Judgement {
    Judgement {
        verdict,
        could_detect: Some(format!(
            "at the Holm level it could detect {}",
            detect.join(", ")
        )),
    }
}

/// What a per-N member's Fisher test could detect from its comparison arm's rate.
fn detect_at_n(
    s: Stratum,
    n: usize,
    level: f64,
    protocol: &Protocol,
    direction: Direction,
) -> String {
    let gain = could_detect_gain(
        (s.arm.trials, s.comparison.trials),
        s.comparison.rate(),
        level,
        protocol,
        direction,
    );
    format!("{gain} at N = {n}")
}
