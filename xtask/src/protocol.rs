//! The verdict protocol, `results/PROTOCOL.md`: the levels, margins, thresholds and seeds
//! every claim is judged by, read from the TOML block at the end of that file. Nothing in
//! xtask judges a claim with a number that does not come from here.

use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::Deserialize;

/// The protocol file, relative to the repository.
pub const PROTOCOL: &str = "results/PROTOCOL.md";

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Protocol {
    /// Two-sided level of every test.
    pub alpha: f64,
    /// Power at which minimum detectable effects are stated.
    pub power: f64,
    /// Multiple-comparison adjustment within a claim's members ("holm").
    pub correction: String,
    pub seeds: Seeds,
    pub nchain: NChain,
    pub dbs: Dbs,
    pub delay: Delay,
    pub classic: Classic,
    #[serde(rename = "claim")]
    pub claims: Vec<Claim>,
}

/// Training seeds per arm, and where each arm's seeds start (arms never share a seed).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Seeds {
    pub nchain: u64,
    /// Seeds per arm of [`Seeds::headline_algo`]'s N-Chain cells.
    pub nchain_headline: u64,
    pub headline_algo: String,
    pub dbs: u64,
    pub delay: u64,
    pub standard_first: u64,
    pub real_first: u64,
    pub delay_standard_first: u64,
    pub delay_real_first: u64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NChain {
    /// N-Chain's optimal return.
    pub optimum: f64,
    /// A protagonist solves the chain when its exact return is within this of the optimum.
    pub solved_tolerance: f64,
    /// The share of the exact best response's damage an attacker's sentence counts.
    pub attacker_damage_share: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dbs {
    /// A controller is effective when its mean EI is below this.
    pub effective_ei: f64,
    /// The upper edge of "EI around 0.1".
    pub ei_around_upper: f64,
    /// A controller has converged when its regret against the best constant stimulation is
    /// at most this share of that policy's reward.
    pub converged_share: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Delay {
    /// The no-harm margin on the solve rate.
    pub solve_rate_margin: f64,
}

/// The CartPole robustness test (beyond the paper).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Classic {
    /// Seeds per arm.
    pub seeds: u64,
    /// The adversary probability of REAL's training and of the attack test.
    pub p: f64,
}

/// One claim: its primary statistic, test, rule and the paper's direction.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Claim {
    pub id: String,
    pub statistic: String,
    pub test: String,
    pub rule: Rule,
    pub direction: Direction,
}

/// How a claim's members decide it (PROTOCOL.md, "Rules").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rule {
    Pooled,
    AllMembers,
    IntervalUpper,
    NoHarm,
}

/// The paper's direction of an effect.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    Higher,
    Lower,
}

impl Seeds {
    /// `first..last` of `n` seeds from `first`, as `real sweep --seeds` takes them.
    pub fn range(first: u64, n: u64) -> String {
        format!("{first}..{}", first + n.max(1) - 1)
    }
}

impl Protocol {
    /// The protocol of the repository at `root`.
    pub fn load(root: &Path) -> Result<Self> {
        Self::read(&root.join(PROTOCOL))
    }

    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the protocol {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("in the protocol {}", path.display()))
    }

    /// The protocol in the first ```toml block of a Markdown text.
    pub fn parse(markdown: &str) -> Result<Self> {
        let start = markdown.find("```toml\n").context("no ```toml block")? + "```toml\n".len();
        let len = markdown[start..]
            .find("```")
            .context("the ```toml block is not closed")?;
        let protocol: Protocol = toml::from_str(&markdown[start..start + len])?;
        protocol.validate()?;
        Ok(protocol)
    }

    fn validate(&self) -> Result<()> {
        let open = |x: f64| x > 0.0 && x < 1.0;
        if !open(self.alpha) {
            bail!("alpha = {} is not in (0, 1)", self.alpha);
        }
        if !open(self.power) {
            bail!("power = {} is not in (0, 1)", self.power);
        }
        if self.correction != "holm" {
            bail!(
                "correction = {:?}: only \"holm\" is implemented",
                self.correction
            );
        }
        let s = &self.seeds;
        if s.nchain == 0
            || s.nchain_headline == 0
            || s.dbs == 0
            || s.delay == 0
            || self.classic.seeds == 0
        {
            bail!("[seeds]: every arm needs at least one seed");
        }
        if !open(self.classic.p) {
            bail!("[classic] p = {} is not in (0, 1)", self.classic.p);
        }
        // Each arm's seeds are its own.
        let widest = s
            .nchain
            .max(s.nchain_headline)
            .max(s.dbs)
            .max(self.classic.seeds);
        let arms = [
            ("standard_first", s.standard_first, widest),
            ("real_first", s.real_first, widest),
            ("delay_standard_first", s.delay_standard_first, s.delay),
            ("delay_real_first", s.delay_real_first, s.delay),
        ];
        for (i, (name, first, n)) in arms.iter().enumerate() {
            for (other, other_first, other_n) in &arms[i + 1..] {
                if first < &(other_first + other_n) && other_first < &(first + n) {
                    bail!("[seeds]: the seeds from {name} and from {other} overlap");
                }
            }
        }
        let mut ids: Vec<&str> = self.claims.iter().map(|c| c.id.as_str()).collect();
        ids.sort_unstable();
        if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
            bail!("claim {:?} is listed twice", w[0]);
        }
        Ok(())
    }

    /// The claim `id`, checked to have the statistic, test and rule the code applies to it.
    pub fn claim(&self, id: &str, statistic: &str, test: &str, rule: Rule) -> Result<&Claim> {
        let claim = self
            .claims
            .iter()
            .find(|c| c.id == id)
            .with_context(|| format!("{PROTOCOL} has no claim {id:?}"))?;
        if claim.statistic != statistic || claim.test != test || claim.rule != rule {
            bail!(
                "{PROTOCOL}: claim {id:?} asks for statistic {:?} by test {:?} under the rule \
                 {:?}; xtask computes {statistic:?} by {test:?} under {rule:?}",
                claim.statistic,
                claim.test,
                claim.rule
            );
        }
        Ok(claim)
    }
}

/// The commit that last changed the protocol and its time in UTC (`2026-12-21T13:29:10Z`,
/// the ledger's format, so the two compare as strings), if git knows it.
pub fn last_change(root: &Path) -> Option<(String, String)> {
    let out = std::process::Command::new("git")
        .args([
            "log",
            "-1",
            "--format=%h %cd",
            "--date=format-local:%Y-%m-%dT%H:%M:%SZ",
            "--",
            PROTOCOL,
        ])
        .env("TZ", "UTC")
        .current_dir(root)
        .output()
        .ok()
        .filter(|o| o.status.success())?;
    let text = String::from_utf8_lossy(&out.stdout);
    let (commit, date) = text.trim().split_once(' ')?;
    Some((commit.to_string(), date.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo_protocol() -> Protocol {
        Protocol::load(&crate::repo()).unwrap()
    }

    #[test]
    fn the_repository_protocol_parses_and_keeps_arms_apart() {
        let p = repo_protocol();
        assert!(p.claims.len() >= 10);
        assert_eq!(Seeds::range(1001, 50), "1001..1050");
        assert_eq!(Seeds::range(1, 1), "1..1");
    }

    #[test]
    fn a_bad_protocol_is_an_error_naming_the_problem() {
        let text = std::fs::read_to_string(crate::repo().join(PROTOCOL)).unwrap();
        let err = |from: &str, to: &str| {
            assert!(text.contains(from), "{from}");
            format!(
                "{:#}",
                Protocol::parse(&text.replacen(from, to, 1)).unwrap_err()
            )
        };
        assert!(err("alpha = 0.05", "alpha = 1.5").contains("alpha"));
        assert!(err("alpha = 0.05", "alpha = 0.05\nbeta = 1").contains("beta"));
        assert!(err("real_first = 1001", "real_first = 5").contains("overlap"));
        assert!(err("rule = \"pooled\"", "rule = \"vibes\"").contains("vibes"));
        let p = repo_protocol();
        let e = p
            .claim("fig1a-drop", "return", "fisher", Rule::Pooled)
            .unwrap_err();
        assert!(format!("{e}").contains("fig1a-drop"));
        assert!(
            p.claim("fig1a-drop", "solve_rate", "fisher", Rule::NoHarm)
                .is_err()
        );
        assert!(
            p.claim("fig1a-drop", "solve_rate", "fisher", Rule::Pooled)
                .is_ok()
        );
        assert!(p.claim("no-such-claim", "x", "y", Rule::Pooled).is_err());
    }
}
