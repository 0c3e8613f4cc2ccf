//! The three words of the protocol and the rules that choose one ([`crate::protocol::Rule`]):
//! every sentence about a claim of the paper ends with a [`Judgement`] made here.

use real_results::multiplicity::holm;
use real_results::proportions::{Stratum, fisher_exact};

use crate::protocol::{Direction, Protocol};

/// What the data decide about a claim.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Reproduced,
    Contradicted,
    NotDecided,
}

impl Verdict {
    pub fn word(self) -> &'static str {
        match self {
            Verdict::Reproduced => "reproduced",
            Verdict::Contradicted => "contradicted",
            Verdict::NotDecided => "not decided",
        }
    }
}

/// A verdict and, for "not decided", what the experiment could have detected.
#[derive(Debug, Clone, PartialEq)]
pub struct Judgement {
    pub verdict: Verdict,
    /// For [`Verdict::NotDecided`]: the minimum detectable effect, as a phrase.
    pub could_detect: Option<String>,
}

impl Judgement {
    /// `: reproduced.` or `: not decided (it could detect ...).`
    pub fn ending(&self) -> String {
        match (&self.verdict, &self.could_detect) {
            (Verdict::NotDecided, Some(mde)) => format!(": not decided ({mde})."),
            (v, _) => format!(": {}.", v.word()),
        }
    }
}

/// One member of a claim's family: its test's p-value and the sign of its effect (arm minus
/// comparison, or after minus before).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MemberTest {
    pub p_value: f64,
    pub effect: f64,
}

impl MemberTest {
    /// Two proportions compared: Fisher's exact p, and the arm's rate minus the comparison's.
    pub fn fisher(stratum: Stratum) -> Self {
        MemberTest {
            p_value: fisher_exact(stratum),
            effect: stratum.arm.rate() - stratum.comparison.rate(),
        }
    }
}

/// Whether `effect` goes the way of `direction` (`true`), the other way (`false`), or
/// neither (zero).
fn goes(effect: f64, direction: Direction) -> Option<bool> {
    if effect == 0.0 || effect.is_nan() {
        return None;
    }
    Some((effect > 0.0) == (direction == Direction::Higher))
}

/// The `all_members` rule: reproduced when every member is significant in the paper's
/// direction after Holm, contradicted when any is significant the other way. Returns the
/// verdict (without its detectable effect) and the Holm-adjusted p-values.
pub fn all_members(
    members: &[MemberTest],
    direction: Direction,
    protocol: &Protocol,
) -> (Verdict, Vec<f64>) {
    let adjusted = holm(&members.iter().map(|m| m.p_value).collect::<Vec<_>>());
    let significant = |want: bool| {
        members
            .iter()
            .zip(&adjusted)
            .filter(|(m, p)| **p <= protocol.alpha && goes(m.effect, direction) == Some(want))
            .count()
    };
    let verdict = if members.is_empty() {
        Verdict::NotDecided
    } else if significant(false) > 0 {
        Verdict::Contradicted
    } else if significant(true) == members.len() {
        Verdict::Reproduced
    } else {
        Verdict::NotDecided
    };
    (verdict, adjusted)
}

/// The `pooled` rule: the pooled test decides, in the direction of the pooled effect.
pub fn pooled(test: MemberTest, direction: Direction, protocol: &Protocol) -> Verdict {
    match (test.p_value <= protocol.alpha, goes(test.effect, direction)) {
        (true, Some(true)) => Verdict::Reproduced,
        (true, Some(false)) => Verdict::Contradicted,
        _ => Verdict::NotDecided,
    }
}

/// The `interval_upper` rule ("at most about `bound`"): reproduced when the interval's upper
/// end is at or below the bound, contradicted when its lower end is above it.
pub fn interval_upper(low: f64, high: f64, bound: f64) -> Verdict {
    if high <= bound {
        Verdict::Reproduced
    } else if low > bound {
        Verdict::Contradicted
    } else {
        Verdict::NotDecided
    }
}

/// The `no_harm` rule over members' intervals of (with - without): reproduced when every
/// 95% interval lies above `-margin`; contradicted when some interval at the level
/// `1 - alpha / m` (`strict`) lies wholly below `-margin`.
pub fn no_harm(lower_ends: &[f64], strict_upper_ends: &[f64], margin: f64) -> Verdict {
    if lower_ends.is_empty() {
        Verdict::NotDecided
    } else if strict_upper_ends.iter().any(|&u| u < -margin) {
        Verdict::Contradicted
    } else if lower_ends.iter().all(|&l| l > -margin) {
        Verdict::Reproduced
    } else {
        Verdict::NotDecided
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn protocol() -> Protocol {
        Protocol::load(&crate::repo()).unwrap()
    }

    fn m(p_value: f64, effect: f64) -> MemberTest {
        MemberTest { p_value, effect }
    }

    #[test]
    fn all_members_needs_each_after_holm_and_any_opposite_contradicts() {
        let p = protocol();
        let up = Direction::Higher;
        assert_eq!(
            all_members(&[m(0.001, 1.0), m(0.02, 0.5)], up, &p).0,
            Verdict::Reproduced
        );
        // 0.03 alone passes 5%, but Holm makes it 0.06 beside a second member.
        assert_eq!(
            all_members(&[m(0.001, 1.0), m(0.03, 0.5), m(0.03, 0.5)], up, &p).0,
            Verdict::NotDecided
        );
        assert_eq!(
            all_members(&[m(0.001, 1.0), m(0.001, -0.5)], up, &p).0,
            Verdict::Contradicted
        );
        assert_eq!(
            all_members(&[m(0.001, -1.0)], Direction::Lower, &p).0,
            Verdict::Reproduced
        );
        assert_eq!(all_members(&[], up, &p).0, Verdict::NotDecided);
    }

    #[test]
    fn the_pooled_and_interval_rules() {
        let p = protocol();
        assert_eq!(
            pooled(m(0.01, -0.2), Direction::Higher, &p),
            Verdict::Contradicted
        );
        assert_eq!(
            pooled(m(0.01, 0.2), Direction::Higher, &p),
            Verdict::Reproduced
        );
        assert_eq!(
            pooled(m(0.2, 0.2), Direction::Higher, &p),
            Verdict::NotDecided
        );
        assert_eq!(interval_upper(0.05, 0.14, 0.15), Verdict::Reproduced);
        assert_eq!(interval_upper(0.16, 0.3, 0.15), Verdict::Contradicted);
        assert_eq!(interval_upper(0.1, 0.3, 0.15), Verdict::NotDecided);
        assert_eq!(
            no_harm(&[-0.1, -0.15], &[0.3, 0.2], 0.2),
            Verdict::Reproduced
        );
        assert_eq!(
            no_harm(&[-0.1, -0.6], &[0.3, -0.25], 0.2),
            Verdict::Contradicted
        );
        assert_eq!(
            no_harm(&[-0.1, -0.6], &[0.3, 0.1], 0.2),
            Verdict::NotDecided
        );
    }

    #[test]
    fn not_decided_says_what_could_be_detected() {
        let j = Judgement {
            verdict: Verdict::NotDecided,
            could_detect: Some("it could detect a gain of >= 0.30 from 0.50".into()),
        };
        assert_eq!(
            j.ending(),
            ": not decided (it could detect a gain of >= 0.30 from 0.50)."
        );
    }
}
