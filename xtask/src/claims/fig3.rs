//! The Fig. 3 claims (DBS): the strategies' effective shares, the attack's effect on every
//! controller, REAL's EI under attack, and REAL against standard training under attack.

use super::*;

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

/// The most training seeds any Fig. 3 controller of `results` has (0 without the table):
/// what tells two generations of Fig. 3 apart.
pub(super) fn seeds_per_controller(results: &Path) -> Result<usize> {
    let seeds = Fig3Seeds::read(&results.join("tables/fig3-seeds.csv"))?;
    let mut per_controller: std::collections::BTreeMap<_, std::collections::BTreeSet<u64>> =
        Default::default();
    for (key, seed, _) in &seeds.0 {
        per_controller.entry(key).or_default().insert(*seed);
    }
    Ok(per_controller.values().map(|s| s.len()).max().unwrap_or(0))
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

/// What every Fig. 3 claim reads: the per-seed table, the protocol, and which attack the
/// claims judge (the strongest found where the runs tested constant attackers beside the
/// trained one, else the trained one).
struct Fig3<'a> {
    seeds: Fig3Seeds,
    protocol: &'a Protocol,
    results: &'a Path,
    attacked: &'static str,
    attack_words: &'static str,
    headline: &'a str,
    algos: Vec<String>,
}

/// The Fig. 3 sentences, from `tables/fig3-seeds.csv` (per training seed) and
/// `tables/fig3.csv` (the baselines over their test networks).
pub(super) fn fig3_sentences(results: &Path, protocol: &Protocol) -> Result<Vec<Sentence>> {
    let seeds = Fig3Seeds::read(&results.join("tables/fig3-seeds.csv"))?;
    if seeds.0.is_empty() {
        return Ok(vec![]);
    }
    let strongest = seeds.0.iter().any(|(k, _, _)| k.2 == STRONGEST);
    let fig3 = Fig3 {
        algos: seeds.algos(),
        seeds,
        protocol,
        results,
        attacked: if strongest { STRONGEST } else { TRAINED },
        attack_words: if strongest {
            "the strongest adversary found (per controller the trained one or the best constant \
             frequency, whichever did more damage)"
        } else {
            "an adversary trained against it"
        },
        headline: protocol.seeds.headline_algo.as_str(),
    };
    let mut out = fig3.lowest()?;
    out.extend(fig3.adversaries()?);
    out.extend(fig3.attack_raises()?);
    out.extend(fig3.real_ei()?);
    out.extend(fig3.real_robust()?);
    Ok(out)
}

impl Fig3<'_> {
    /// The effective controllers (mean EI below the protocol's) of `(algo, training)` under
    /// `test`.
    fn effective(&self, algo: &str, training: &str, test: &str) -> Count {
        let ei = self.seeds.plain(algo, training, test, "ei");
        Count::of(ei.iter().map(|&e| e < self.protocol.dbs.effective_ei))
    }

    /// The converged controllers: regret within the protocol's share of the best constant
    /// policy's reward (none counted without the landscape).
    fn converged(&self, algo: &str, training: &str, test: &str) -> Count {
        let regrets = self.seeds.values(algo, training, test, "regret");
        let best = self
            .seeds
            .values(algo, training, test, "best_constant_reward");
        let share = self.protocol.dbs.converged_share;
        Count::of(
            regrets
                .iter()
                .zip(&best)
                .map(|(r, b)| r.1 <= share * b.1.abs()),
        )
    }

    /// A controller described: its effective share, means with t intervals, convergence.
    fn controller(&self, algo: &str, training: &str, test: &str) -> String {
        let level = 1.0 - self.protocol.alpha;
        let metric = |m: &str| t_interval(&self.seeds.plain(algo, training, test, m), level);
        let within = self.converged(algo, training, test);
        format!(
            "{} {} effective, EI {} at {} Hz, P_beta {}, reward {} per step{}",
            strategy_label(algo),
            count(self.effective(algo, training, test)),
            show_t(metric("ei"), 3),
            show_t(metric("hz"), 0),
            show_t(metric("beta"), 2),
            show_t(metric("reward"), 3),
            match within.trials {
                0 => String::new(),
                _ => format!(
                    ", {} within {:.0}% of the best constant stimulation's reward",
                    count(within),
                    100.0 * self.protocol.dbs.converged_share
                ),
            }
        )
    }

    /// `fig3-lmcdqn-lowest`: the headline strategy's effective share against the runner-up.
    fn lowest(&self) -> Result<Vec<Sentence>> {
        let Fig3 {
            protocol,
            results,
            headline,
            algos,
            ..
        } = self;
        let level = 1.0 - protocol.alpha;
        let effective_ei = protocol.dbs.effective_ei;
        let mut out = Vec::new();
        let claim = protocol.claim(
            "fig3-lmcdqn-lowest",
            "effective_share",
            "fisher",
            Rule::AllMembers,
        )?;
        let own = self.effective(headline, "standard", UNATTACKED);
        let runner = algos.iter().filter(|a| *a != headline).max_by(|a, b| {
            self.effective(a, "standard", UNATTACKED)
                .rate()
                .total_cmp(&self.effective(b, "standard", UNATTACKED).rate())
        });
        if let (Some(runner), true) = (runner, own.trials > 0) {
            let other = self.effective(runner, "standard", UNATTACKED);
            let stratum = Stratum::new(own, other);
            let member = MemberTest::fisher(stratum);
            let (verdict, _) = verdict::all_members(&[member], claim.direction, protocol);
            let ei_gap = self.ei_gap(level);
            let listed: Vec<String> = algos
                .iter()
                .map(|a| self.controller(a, "standard", UNATTACKED))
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
        Ok(out)
    }

    /// The secondary statistic of the lowest-EI claim: the headline strategy's mean EI
    /// against the other strategy with the lowest mean EI (Welch's interval and p).
    fn ei_gap(&self, level: f64) -> Option<String> {
        let ei = |a: &str| self.seeds.plain(a, "standard", UNATTACKED, "ei");
        let headline = self.headline;
        let (lowest, _) = self
            .algos
            .iter()
            .filter(|a| *a != headline)
            .filter_map(|a| t_interval(&ei(a), level).map(|t| (a, t.value)))
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        let w = welch(&ei(lowest), &ei(headline), level)?;
        Some(format!(
            "mean EI {} - {} {} (Welch, p = {})",
            strategy_label(headline),
            strategy_label(lowest),
            signed(w.value, w.low, w.high),
            p(w.p_value)
        ))
    }

    /// The attack test's adversaries against each other (described, not judged).
    fn adversaries(&self) -> Result<Vec<Sentence>> {
        let results = self.results;
        let mut out = Vec::new();
        if let Some(table) =
            crate::tables::SweepTable::read(&results.join("tables/fig3-attack.csv"))?
        {
            let (mut compared, mut reached, mut random_ahead) = (0, 0, 0);
            let mut frequencies: Vec<String> = Vec::new();
            for row in &table.rows {
                let get = |c: &str| table.number(row, c).ok().flatten();
                if let (Some(trained), Some(constant)) =
                    (get("damage_trained"), get("damage_best_constant"))
                {
                    compared += 1;
                    reached += usize::from(trained >= constant);
                    random_ahead += usize::from(
                        get("damage_random").is_some_and(|r| r > trained.max(constant)),
                    );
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
        Ok(out)
    }

    /// `fig3-attack-raises`: every controller, attacked against unattacked, paired by seed.
    fn attack_raises(&self) -> Result<Vec<Sentence>> {
        let Fig3 {
            seeds,
            protocol,
            attacked,
            attack_words,
            algos,
            ..
        } = self;
        let level = 1.0 - protocol.alpha;
        let mut out = Vec::new();
        let claim = protocol.claim("fig3-attack-raises", "ei", "paired_t", Rule::AllMembers)?;
        let mut members = Vec::new();
        let mut shown = Vec::new();
        let mut estimates = Vec::new();
        for algo in algos {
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
        Ok(out)
    }

    /// `fig3-real-ei`: REAL with the headline strategy keeps EI around 0.1 under attack.
    fn real_ei(&self) -> Result<Vec<Sentence>> {
        let Fig3 {
            seeds,
            protocol,
            attacked,
            attack_words,
            headline,
            algos,
            ..
        } = self;
        let level = 1.0 - protocol.alpha;
        let mut out = Vec::new();
        let claim = protocol.claim("fig3-real-ei", "ei", "t", Rule::IntervalUpper)?;
        if let Some(t) = t_interval(&seeds.plain(headline, "real", attacked, "ei"), level) {
            let bound = protocol.dbs.ei_around_upper;
            let verdict = verdict::interval_upper(t.low, t.high, bound);
            let listed: Vec<String> = algos
                .iter()
                .map(|a| self.controller(a, "real", attacked))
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
        Ok(out)
    }

    /// `fig3-real-robust`: REAL against standard training under attack, by effective share.
    fn real_robust(&self) -> Result<Vec<Sentence>> {
        let Fig3 {
            seeds,
            protocol,
            attacked,
            attack_words,
            algos,
            ..
        } = self;
        let level = 1.0 - protocol.alpha;
        let mut out = Vec::new();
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
                        self.effective(a, "real", attacked),
                        self.effective(a, "standard", attacked),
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Two generations of Fig. 3 are told apart by their seeds per controller: the most
    /// any controller has, whichever test or training its rows are of.
    #[test]
    fn seeds_per_controller_is_the_most_any_controller_has() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(seeds_per_controller(dir.path()).unwrap(), 0);
        std::fs::create_dir_all(dir.path().join("tables")).unwrap();
        let rows = [
            "stimulation,training,test,seed,ei",
            "dqn,standard,none,1,0.3",
            "dqn,standard,none,2,0.1",
            "dqn,standard,strongest,1,0.3",
            "dqn,real,none,3,0.2",
            "dqn,real,none,4,0.2",
            "dqn,real,none,5,0.2",
            "lmcdqn,standard,none,1,0.05",
        ];
        std::fs::write(dir.path().join("tables/fig3-seeds.csv"), rows.join("\n")).unwrap();
        assert_eq!(seeds_per_controller(dir.path()).unwrap(), 3);
    }
}
