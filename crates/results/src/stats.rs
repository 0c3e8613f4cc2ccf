//! Summary statistics over seeds: what a results table reports for each setting.
//!
//! Every table gives the mean, its standard error, Student's t 95% interval (which covers;
//! a percentile bootstrap of 5 or 10 seeds covers 82-92%, `crate::means` tests the t
//! interval's coverage) and the interquartile mean (Agarwal et al. 2021), whose pooled value
//! over several settings has a stratified-bootstrap interval as rliable computes it
//! ([`pooled_iqm`]). Scores of RL runs are often bimodal (a seed finds the far end of the
//! chain or it does not): where they are, `crate::proportions` holds the statistics that fit.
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
    /// Student's t 95% interval of the mean (a point for one value).
    pub ci95: (f64, f64),
    /// Interquartile mean: the mean of the middle half of the sorted values.
    pub iqm: f64,
}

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
            ci95: t_ci95(values),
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

/// Mean and Student's t 95% interval of `values` as `(mean, low, high)`, or `None` if there
/// are none; one value has the interval of a point.
pub fn mean_ci(values: &[f64]) -> Option<(f64, f64, f64)> {
    (!values.is_empty()).then(|| {
        let (low, high) = t_ci95(values);
        (mean(values), low, high)
    })
}

/// Student's t 95% interval of the mean; a point for one value.
fn t_ci95(values: &[f64]) -> (f64, f64) {
    crate::means::t_interval(values, 0.95).map_or((values[0], values[0]), |t| (t.low, t.high))
}

pub use crate::means::{mean, standard_error};

/// Mean of the values left after dropping the lowest and highest `floor(n / 4)` (scipy's
/// `trim_mean(x, 0.25)`, which rliable's IQM uses).
pub fn interquartile_mean(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let cut = sorted.len() / 4;
    mean(&sorted[cut..sorted.len() - cut])
}

/// The seed of the stratified bootstrap's generator: the same values always give the same
/// interval.
pub const BOOTSTRAP_SEED: u64 = 0x4a68_8790_f827_b7ca;

/// Resamples of [`pooled_iqm`]'s bootstrap (rliable's default is 2000; more keep the
/// interval's ends steady to a few thousandths).
pub const BOOTSTRAP_RESAMPLES: usize = 20_000;

/// The interquartile mean of every score of several settings together, with its 95%
/// stratified percentile-bootstrap interval: each resample draws every setting's scores
/// from that setting's own (rliable's `get_interval_estimates` with `StratifiedBootstrap`).
/// `None` if a setting has no score or a score is not finite.
pub fn pooled_iqm(settings: &[&[f64]]) -> Option<(f64, f64, f64)> {
    if settings.is_empty()
        || settings
            .iter()
            .any(|s| s.is_empty() || s.iter().any(|v| !v.is_finite()))
    {
        return None;
    }
    let all: Vec<f64> = settings.iter().flat_map(|s| s.iter().copied()).collect();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(BOOTSTRAP_SEED);
    let mut resample = Vec::with_capacity(all.len());
    let mut iqms: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| {
            resample.clear();
            for s in settings {
                resample.extend((0..s.len()).map(|_| s[rng.random_range(0..s.len())]));
            }
            interquartile_mean(&resample)
        })
        .collect();
    iqms.sort_by(f64::total_cmp);
    Some((
        interquartile_mean(&all),
        quantile(&iqms, 0.025),
        quantile(&iqms, 0.975),
    ))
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
    fn the_pooled_iqm_resamples_each_setting_on_its_own() {
        let a = [0.0, 10.0, 10.0, 0.0, 10.0, 10.0, 10.0, 0.0, 10.0, 10.0];
        let b = [5.0; 10];
        let (iqm, low, high) = pooled_iqm(&[&a, &b]).unwrap();
        assert_eq!(iqm, interquartile_mean(&[&a[..], &b[..]].concat()));
        assert!(
            low <= iqm && iqm <= high && low < high,
            "{low} {iqm} {high}"
        );
        assert_eq!(pooled_iqm(&[&a, &b]), pooled_iqm(&[&a, &b]));
        // A setting of constants alone cannot move.
        assert_eq!(pooled_iqm(&[&b]), Some((5.0, 5.0, 5.0)));
        assert!(pooled_iqm(&[&a, &[]]).is_none());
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
