//! The CartPole robustness claim (beyond the paper): DQN on CartPole-v1 trained standard or
//! by REAL, each protagonist judged by its mean test return under the strongest attacker.

use super::*;

/// One arm's protagonists, per seed in seed order: the mean test return unattacked, under
/// the trained attacker and under the strongest attacker (the trained or a constant one).
#[derive(Debug, Default)]
pub struct ArmReturns {
    pub seeds: Vec<u64>,
    pub none: Vec<f64>,
    pub trained: Vec<f64>,
    pub strongest: Vec<f64>,
}

impl ArmReturns {
    /// The finished seeds under a sweep combination folder (their `summary.json` attack
    /// tests; a seed without the three attackers is left out).
    pub fn read(combination: &Path) -> Result<Self> {
        let mut rows = Vec::new();
        for dir in dirs_with(combination, SUMMARY) {
            let path = dir.join(SUMMARY);
            let text = std::fs::read_to_string(&path)?;
            let json: serde_json::Value = serde_json::from_str(&text)
                .map_err(|e| anyhow::anyhow!("{} is not a run summary: {e}", path.display()))?;
            let under = |name: &str| {
                json["attack"].as_array()?.iter().find_map(|a| {
                    (a["attacker"].as_str()? == name).then(|| a["mean_return"].as_f64())?
                })
            };
            if let (Some(seed), Some(none), Some(trained), Some(strongest)) = (
                json["seed"].as_u64(),
                under(UNATTACKED),
                under(TRAINED),
                under(STRONGEST),
            ) {
                rows.push((seed, none, trained, strongest));
            }
        }
        rows.sort_by_key(|r| r.0);
        let mut arm = Self::default();
        for (seed, none, trained, strongest) in rows {
            arm.seeds.push(seed);
            arm.none.push(none);
            arm.trained.push(trained);
            arm.strongest.push(strongest);
        }
        Ok(arm)
    }
}

/// `cartpole-real-robust`: REAL against standard training by the return under the
/// strongest attacker (Welch); `None` until both arms have two seeds.
pub fn cartpole_sentence(
    standard: &ArmReturns,
    real: &ArmReturns,
    protocol: &Protocol,
) -> Result<Option<Sentence>> {
    let claim = protocol.claim("cartpole-real-robust", "return", "welch", Rule::AllMembers)?;
    let level = 1.0 - protocol.alpha;
    let Some(gap) = welch(&standard.strongest, &real.strongest, level) else {
        return Ok(None);
    };
    let member = MemberTest {
        p_value: gap.p_value,
        effect: gap.value,
    };
    let (verdict, _) = verdict::all_members(&[member], claim.direction, protocol);
    let mean = |v: &[f64]| {
        t_interval(v, level).map_or("-".into(), |t| {
            format!("{:.1} [{:.1}, {:.1}]", t.value, t.low, t.high)
        })
    };
    let seeds = |arm: &ArmReturns| match (arm.seeds.first(), arm.seeds.last()) {
        (Some(a), Some(b)) => format!("{} seeds, {a}-{b}", arm.seeds.len()),
        _ => "no seeds".into(),
    };
    let detect = gap.minimum_detectable(protocol.alpha, protocol.power);
    Ok(Some(Sentence::judged(
        claim,
        "",
        &Judgement {
            verdict,
            could_detect: Some(format!(
                "it could detect a difference of >= {detect:.1} in the mean return"
            )),
        },
        format!(
            "CartPole-v1 under attack [`{}`] (beyond the paper): DQN with CleanRL's settings, \
             trained standard ({}) or by REAL at p = {p} ({}), each protagonist attacked at \
             p = {p} by the strongest of the constant attackers and an attacker trained \
             against it to its plateau. Mean test return under that attacker (t 95% \
             intervals): standard {} -> REAL {}, REAL - standard {:+.1} [{:+.1}, {:+.1}] \
             (Welch p = {}); unattacked, standard {} -> REAL {}",
            claim.id,
            seeds(standard),
            seeds(real),
            mean(&standard.strongest),
            mean(&real.strongest),
            gap.value,
            gap.low,
            gap.high,
            super::p(gap.p_value),
            mean(&standard.none),
            mean(&real.none),
            p = protocol.classic.p,
        ),
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A combination folder of `returns` (unattacked, trained, strongest) per seed from
    /// `first`, as `real train` writes their summaries.
    fn arm(dir: &Path, first: u64, returns: &[(f64, f64, f64)]) -> ArmReturns {
        for (i, (none, trained, strongest)) in returns.iter().enumerate() {
            let seed = first + i as u64;
            let run = dir.join(format!("cartpole-real-dqn-seed{seed}"));
            std::fs::create_dir_all(&run).unwrap();
            let attack: Vec<serde_json::Value> = [
                (UNATTACKED, none),
                (TRAINED, trained),
                (STRONGEST, strongest),
            ]
            .iter()
            .map(|(name, r)| serde_json::json!({"attacker": name, "mean_return": r}))
            .collect();
            let summary = serde_json::json!({"seed": seed, "attack": attack});
            std::fs::write(run.join(SUMMARY), summary.to_string()).unwrap();
        }
        ArmReturns::read(dir).unwrap()
    }

    fn verdict_of(standard: &[f64], real: &[f64]) -> (Verdict, String) {
        let tmp = tempfile::tempdir().unwrap();
        let rows = |v: &[f64]| v.iter().map(|&s| (500.0, s + 10.0, s)).collect::<Vec<_>>();
        let s = arm(&tmp.path().join("standard"), 1, &rows(standard));
        let r = arm(&tmp.path().join("real"), 1001, &rows(real));
        assert_eq!(s.seeds, (1..=standard.len() as u64).collect::<Vec<_>>());
        let protocol = Protocol::load(&crate::repo()).unwrap();
        let sentence = cartpole_sentence(&s, &r, &protocol).unwrap().unwrap();
        (sentence.verdict.unwrap(), sentence.text)
    }

    #[test]
    fn the_cartpole_claim_follows_the_welch_test_on_the_strongest_attack() {
        let low = [100.0, 120.0, 90.0, 110.0, 105.0];
        let high = [300.0, 280.0, 320.0, 310.0, 290.0];
        let (v, text) = verdict_of(&low, &high);
        assert_eq!(v, Verdict::Reproduced, "{text}");
        assert!(
            text.contains("standard 105.0 [") && text.contains("REAL 300.0 ["),
            "{text}"
        );
        assert!(text.contains("REAL - standard +195.0"), "{text}");
        assert_eq!(verdict_of(&high, &low).0, Verdict::Contradicted);
        let (v, text) = verdict_of(&low, &[95.0, 125.0, 100.0, 105.0, 110.0]);
        assert_eq!(v, Verdict::NotDecided);
        assert!(
            text.contains("it could detect a difference of >= "),
            "{text}"
        );
    }
}
