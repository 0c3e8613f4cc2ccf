//! Summary statistics over seeds: what a results table reports for each setting.
//!
//! Scores of RL runs are few (10 seeds) and often bimodal (a seed finds the far end of the
//! chain or it does not), so every table gives, beside the mean and its standard error, a
//! percentile-bootstrap confidence interval and the interquartile mean (Agarwal et al. 2021).
//! [`MeanSe`] is the plain mean and standard error of the DBS time lines (over test networks
//! and control steps), with [`MeanSe::pooled`] to merge groups of samples exactly.

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

/// Mean, spread and robust summaries of one set of per-seed scores.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeedStats {
    pub n: usize,
    pub mean: f64,
    /// Standard error of the mean (sample standard deviation / sqrt(n)); 0 for one value.
    pub standard_error: f64,
    /// 95% percentile-bootstrap interval of the mean.
    pub ci95: (f64, f64),
    /// Interquartile mean: the mean of the middle half of the sorted values.
    pub iqm: f64,
}

/// Resamples of the bootstrap: enough that the 2.5% and 97.5% quantiles move by well under
/// a standard error between seeds of the resampler.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;

impl SeedStats {
    /// Statistics of `values`; `None` when there are none or one is not finite.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
            return None;
        }
        Some(Self {
            n: values.len(),
            mean: mean(values),
            standard_error: standard_error(values),
            ci95: bootstrap_ci(values, 0.95, BOOTSTRAP_RESAMPLES),
            iqm: interquartile_mean(values),
        })
    }
}

/// A mean and its standard error (of samples that may be split into groups).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanSe {
    pub mean: f64,
    pub se: f64,
}

impl MeanSe {
    pub fn of(values: &[f64]) -> Self {
        Self {
            mean: mean(values),
            se: standard_error(values),
        }
    }

    /// The mean and standard error of all samples of several groups together, from each
    /// group's sample count and `MeanSe`: what [`MeanSe::of`] gives on the concatenated
    /// samples.
    pub fn pooled(groups: &[(usize, MeanSe)]) -> Self {
        let total: usize = groups.iter().map(|(n, _)| n).sum();
        if total == 0 {
            return Self::of(&[]);
        }
        let mean = groups.iter().map(|(n, g)| *n as f64 * g.mean).sum::<f64>() / total as f64;
        if total == 1 {
            return Self { mean, se: 0.0 };
        }
        // Sum of squared deviations: within each group, (n - 1) s^2 = n (n - 1) se^2, plus
        // between groups, n (m_g - m)^2.
        let squares: f64 = groups
            .iter()
            .map(|&(n, g)| {
                let n = n as f64;
                // A group of one has no spread of its own (and maybe a NaN se).
                let within = if n > 1.0 {
                    n * (n - 1.0) * g.se * g.se
                } else {
                    0.0
                };
                within + n * (g.mean - mean).powi(2)
            })
            .sum();
        let variance = squares / (total - 1) as f64;
        Self {
            mean,
            se: (variance / total as f64).sqrt(),
        }
    }
}

impl std::fmt::Display for MeanSe {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.4} (se {:.4})", self.mean, self.se)
    }
}

/// Mean and 95% bootstrap interval of `values` as `(mean, low, high)`, or `None` if there
/// are none; one value has the interval of a point.
pub fn mean_ci(values: &[f64]) -> Option<(f64, f64, f64)> {
    match values {
        [] => None,
        [v] => Some((*v, *v, *v)),
        _ => {
            let (low, high) = bootstrap_ci(values, 0.95, BOOTSTRAP_RESAMPLES);
            Some((mean(values), low, high))
        }
    }
}

pub fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len() as f64
}

/// Sample standard deviation (n - 1 in the denominator) over sqrt(n).
pub fn standard_error(values: &[f64]) -> f64 {
    let n = values.len();
    if n < 2 {
        return 0.0;
    }
    let m = mean(values);
    let var = values.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1) as f64;
    (var / n as f64).sqrt()
}

/// Mean of the values left after dropping the lowest and highest `floor(n / 4)` (scipy's
/// `trim_mean(x, 0.25)`, which rliable's IQM uses).
pub fn interquartile_mean(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let cut = sorted.len() / 4;
    mean(&sorted[cut..sorted.len() - cut])
}

/// The seed of the bootstrap's generator. It is the state that `real_agent::rng::stream(0,
/// "stats/bootstrap")` starts from (the stream the bootstrap drew from before this crate was
/// split off, so intervals recorded earlier are reproduced; `real-robust` tests the match).
pub const BOOTSTRAP_SEED: u64 = 0x4a68_8790_f827_b7ca;

/// The bootstrap's generator, always started from [`BOOTSTRAP_SEED`].
pub fn bootstrap_rng() -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(BOOTSTRAP_SEED)
}

/// Percentile-bootstrap interval of the mean at `level` (e.g. 0.95), from `resamples`
/// resamples drawn with a fixed stream: the same values always give the same interval.
pub fn bootstrap_ci(values: &[f64], level: f64, resamples: usize) -> (f64, f64) {
    let n = values.len();
    let mut rng = bootstrap_rng();
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| (0..n).map(|_| values[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let tail = (1.0 - level) / 2.0;
    (quantile(&means, tail), quantile(&means, 1.0 - tail))
}

/// A difference of means between two settings, with its 95% percentile-bootstrap interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Difference {
    pub mean: f64,
    pub ci95: (f64, f64),
}

impl Difference {
    /// The whole interval is above zero: a clear increase.
    pub fn clearly_positive(&self) -> bool {
        self.ci95.0 > 0.0
    }

    /// The whole interval is below zero: a clear decrease.
    pub fn clearly_negative(&self) -> bool {
        self.ci95.1 < 0.0
    }
}

/// `after - before` on paired samples (the same seeds tested two ways): the mean of the
/// per-seed differences and the bootstrap interval from resampling seeds. `None` if the
/// lengths differ, a value is not finite, or there are none.
pub fn paired_difference(before: &[f64], after: &[f64]) -> Option<Difference> {
    if before.len() != after.len() {
        return None;
    }
    let differences: Vec<f64> = before.iter().zip(after).map(|(b, a)| a - b).collect();
    let stats = SeedStats::of(&differences)?;
    Some(Difference {
        mean: stats.mean,
        ci95: stats.ci95,
    })
}

/// `mean(y) - mean(x)` of independent samples (seeds trained two ways), with the bootstrap
/// interval from resampling each sample on its own. `None` if either is empty or holds a
/// value that is not finite.
pub fn unpaired_difference(x: &[f64], y: &[f64]) -> Option<Difference> {
    let finite = |v: &[f64]| !v.is_empty() && v.iter().all(|v| v.is_finite());
    if !finite(x) || !finite(y) {
        return None;
    }
    let mut rng = bootstrap_rng();
    let mut resample = |v: &[f64]| {
        let n = v.len();
        (0..n).map(|_| v[rng.random_range(0..n)]).sum::<f64>() / n as f64
    };
    let mut differences: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| {
            let mx = resample(x);
            resample(y) - mx
        })
        .collect();
    differences.sort_by(f64::total_cmp);
    Some(Difference {
        mean: mean(y) - mean(x),
        ci95: (quantile(&differences, 0.025), quantile(&differences, 0.975)),
    })
}

/// The probability of improvement `P(Y > X)` of a random seed of `y` over a random seed of
/// `x`, ties counting half (the Mann-Whitney statistic over all pairs, as rliable defines
/// it; Agarwal et al. 2021). 0.5 is no difference.
pub fn probability_of_improvement(x: &[f64], y: &[f64]) -> f64 {
    let mut score = 0.0;
    for a in x {
        for b in y {
            score += match b.total_cmp(a) {
                std::cmp::Ordering::Greater => 1.0,
                std::cmp::Ordering::Equal => 0.5,
                std::cmp::Ordering::Less => 0.0,
            };
        }
    }
    score / (x.len() * y.len()) as f64
}

/// The share of the best response's damage an attacker does: `(unattacked - attacked) /
/// (unattacked - best_response)`, 1 for a best response, 0 for no damage; `None` where the
/// best response does no damage.
pub fn damage_ratio(unattacked: f64, best_response: f64, attacked: f64) -> Option<f64> {
    let best = unattacked - best_response;
    (best > 0.0).then(|| (unattacked - attacked) / best)
}

/// Linear-interpolated quantile `q` of sorted values (numpy's default).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_standard_error_match_a_hand_computed_case() {
        let v = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0];
        // Mean 5; squared deviations sum to 32; sample variance 32 / 7; se = sqrt(32/7/8).
        let s = SeedStats::of(&v).unwrap();
        assert_eq!(s.mean, 5.0);
        assert!((s.standard_error - (32.0f64 / 7.0 / 8.0).sqrt()).abs() < 1e-12);
        // Drop 2 from each end of the sorted 8: mean of [4, 4, 5, 5] = 4.5.
        assert_eq!(s.iqm, 4.5);
    }

    #[test]
    fn iqm_ignores_outliers_on_both_sides() {
        // n = 10: floor(10 / 4) = 2 dropped per side, mean of the middle six.
        let v = [-100.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 1e6];
        assert_eq!(interquartile_mean(&v), 3.5);
    }

    #[test]
    fn a_paired_difference_sees_a_small_shift_that_an_unpaired_one_cannot() {
        // Seeds differ a lot; each drops by about 0.1 when attacked.
        let before = [1.0, 5.0, 9.0, 3.0, 7.0, 2.0, 8.0, 4.0, 6.0, 10.0];
        let after: Vec<f64> = before
            .iter()
            .enumerate()
            .map(|(i, b)| b - 0.1 - 0.01 * (i % 3) as f64)
            .collect();
        let paired = paired_difference(&before, &after).unwrap();
        assert!((paired.mean + 0.11).abs() < 0.01, "{paired:?}");
        assert!(paired.clearly_negative(), "{paired:?}");
        let unpaired = unpaired_difference(&before, &after).unwrap();
        assert!(!unpaired.clearly_negative() && !unpaired.clearly_positive());
        assert!((unpaired.mean - paired.mean).abs() < 1e-12);
        assert!(paired_difference(&before, &after[1..]).is_none());
    }

    #[test]
    fn unpaired_differences_and_probability_of_improvement() {
        let x = [0.0, 0.1, 0.2, 0.0, 0.1];
        let y = [10.0, 9.9, 10.0, 9.8, 10.0];
        let gain = unpaired_difference(&x, &y).unwrap();
        assert!(
            gain.clearly_positive() && (gain.mean - 9.86).abs() < 1e-9,
            "{gain:?}"
        );
        assert_eq!(probability_of_improvement(&x, &y), 1.0);
        assert_eq!(probability_of_improvement(&y, &x), 0.0);
        // Identical samples: a tie, and an interval around zero.
        let tie = unpaired_difference(&x, &x).unwrap();
        assert!(!tie.clearly_positive() && !tie.clearly_negative());
        assert_eq!(probability_of_improvement(&x, &x), 0.5);
        assert!(unpaired_difference(&[], &y).is_none());
    }

    #[test]
    fn bootstrap_interval_brackets_the_mean_and_is_reproducible() {
        let v = [0.0, 10.0, 10.0, 0.0, 10.0, 10.0, 10.0, 0.0, 10.0, 10.0];
        let (lo, hi) = bootstrap_ci(&v, 0.95, BOOTSTRAP_RESAMPLES);
        // A resample's mean is the count of 10s in ten draws with p = 0.7, Binomial(10, 0.7):
        // P(X <= 3) = 1.1% and P(X <= 4) = 4.7%, so the 2.5% quantile is 4; P(X = 10) = 2.8%
        // exceeds 2.5%, so the 97.5% quantile is 10.
        assert_eq!((lo, hi), (4.0, 10.0));
        assert_eq!((lo, hi), bootstrap_ci(&v, 0.95, BOOTSTRAP_RESAMPLES));
    }

    #[test]
    fn a_constant_has_a_point_interval_and_no_error() {
        let s = SeedStats::of(&[3.0; 5]).unwrap();
        assert_eq!((s.standard_error, s.ci95, s.iqm), (0.0, (3.0, 3.0), 3.0));
        assert!(SeedStats::of(&[]).is_none());
        assert!(SeedStats::of(&[1.0, f64::NAN]).is_none());
    }

    #[test]
    fn quantiles_interpolate_like_numpy() {
        let sorted = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&sorted, 0.5), 2.5);
        assert_eq!(quantile(&sorted, 0.0), 1.0);
        assert_eq!(quantile(&sorted, 1.0), 4.0);
        assert!((quantile(&sorted, 0.025) - 1.075).abs() < 1e-12);
    }

    #[test]
    fn pooled_groups_equal_the_concatenated_samples() {
        let a = [0.1, 0.4, 0.2];
        let b = [0.9, 0.3];
        let c = [0.5];
        let all: Vec<f64> = a.iter().chain(&b).chain(&c).copied().collect();
        let pooled = MeanSe::pooled(&[
            (a.len(), MeanSe::of(&a)),
            (b.len(), MeanSe::of(&b)),
            (c.len(), MeanSe::of(&c)),
        ]);
        let direct = MeanSe::of(&all);
        assert!((pooled.mean - direct.mean).abs() < 1e-12);
        assert!(
            (pooled.se - direct.se).abs() < 1e-12,
            "{pooled:?} vs {direct:?}"
        );
        // By hand: mean 2.4 / 6 = 0.4; squares 0.09 + 0 + 0.04 + 0.25 + 0.01 + 0.01 = 0.4,
        // variance 0.4 / 5 = 0.08, se = sqrt(0.08 / 6).
        assert!((pooled.mean - 0.4).abs() < 1e-12);
        assert!((pooled.se - (0.08f64 / 6.0).sqrt()).abs() < 1e-12);
    }
}
