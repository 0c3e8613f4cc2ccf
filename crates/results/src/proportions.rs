//! Solve-or-fail outcomes: proportions, their differences, exact tests and power.
//!
//! An N-Chain protagonist solves the chain or it does not, and a DBS controller is effective
//! or it is not, so a share of seeds is the statistic their data can decide. Every interval
//! here called 95% covers at least 93% at n = 5, 10 and 50 (the tests below enumerate every
//! outcome): Wilson's score interval with continuity correction for one proportion, and the
//! square-root combination of those Wilson distances (Newcombe's method 11; over strata the
//! MOVER of Zou and Donner) for differences. The p-values follow SciPy's and statsmodels'
//! definitions, so they can be checked against them (`crates/results/tests/python/`).

use crate::dist;

/// Successes out of trials of one arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Count {
    pub successes: u64,
    pub trials: u64,
}

impl Count {
    pub fn new(successes: u64, trials: u64) -> Self {
        assert!(successes <= trials, "{successes} successes of {trials}");
        Self { successes, trials }
    }

    /// The count of `true`s.
    pub fn of(outcomes: impl IntoIterator<Item = bool>) -> Self {
        let (mut successes, mut trials) = (0, 0);
        for o in outcomes {
            successes += u64::from(o);
            trials += 1;
        }
        Self { successes, trials }
    }

    /// The observed proportion (NaN without trials).
    pub fn rate(&self) -> f64 {
        self.successes as f64 / self.trials as f64
    }
}

/// Wilson's score interval with continuity correction (Newcombe 1998a, method 4) at two-sided
/// `level`; `(0, 1)` without trials.
pub fn wilson_cc(count: Count, level: f64) -> (f64, f64) {
    let Count {
        successes: x,
        trials: n,
    } = count;
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = dist::normal_quantile(0.5 + level / 2.0);
    let (nf, zz) = (n as f64, z * z);
    let p = x as f64 / nf;
    let q = 1.0 - p;
    let denominator = 2.0 * (nf + zz);
    let low = if x == 0 {
        0.0
    } else {
        let root = (zz - 2.0 - 1.0 / nf + 4.0 * p * (nf * q + 1.0))
            .max(0.0)
            .sqrt();
        ((2.0 * nf * p + zz - 1.0 - z * root) / denominator).max(0.0)
    };
    let high = if x == n {
        1.0
    } else {
        let root = (zz + 2.0 - 1.0 / nf + 4.0 * p * (nf * q - 1.0))
            .max(0.0)
            .sqrt();
        ((2.0 * nf * p + zz + 1.0 + z * root) / denominator).min(1.0)
    };
    (low, high)
}

/// An estimate with its interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub value: f64,
    pub low: f64,
    pub high: f64,
}

/// One stratum of a two-arm comparison: the arm of interest and the comparison arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stratum {
    pub arm: Count,
    pub comparison: Count,
}

impl Stratum {
    pub fn new(arm: Count, comparison: Count) -> Self {
        Self { arm, comparison }
    }

    /// Both arms have trials.
    fn usable(&self) -> bool {
        self.arm.trials > 0 && self.comparison.trials > 0
    }

    /// The Mantel-Haenszel weight `n1 n0 / (n1 + n0)`.
    fn weight(&self) -> f64 {
        let (n1, n0) = (self.arm.trials as f64, self.comparison.trials as f64);
        n1 * n0 / (n1 + n0)
    }
}

/// `rate(arm) - rate(comparison)` with Newcombe's hybrid score interval from continuity-
/// corrected Wilson intervals (Newcombe 1998, method 11); `None` if an arm has no trials.
pub fn newcombe_difference(stratum: Stratum, level: f64) -> Option<Estimate> {
    mantel_haenszel_difference(&[stratum], level)
}

/// The Mantel-Haenszel common difference of proportions over strata, `sum w_k (p1_k - p0_k)`
/// with weights `w_k` proportional to `n1_k n0_k / N_k`, and its interval by the method of
/// variance estimates recovery over the strata's continuity-corrected Wilson intervals (for
/// one stratum, Newcombe's method 11). Strata without trials in an arm are left out; `None`
/// if none remain.
pub fn mantel_haenszel_difference(strata: &[Stratum], level: f64) -> Option<Estimate> {
    let usable: Vec<&Stratum> = strata.iter().filter(|s| s.usable()).collect();
    let total: f64 = usable.iter().map(|s| s.weight()).sum();
    if usable.is_empty() {
        return None;
    }
    let (mut value, mut below, mut above) = (0.0, 0.0, 0.0);
    for s in usable {
        let w = s.weight() / total;
        let (p1, p0) = (s.arm.rate(), s.comparison.rate());
        let (l1, u1) = wilson_cc(s.arm, level);
        let (l0, u0) = wilson_cc(s.comparison, level);
        value += w * (p1 - p0);
        below += w * w * ((p1 - l1).powi(2) + (u0 - p0).powi(2));
        above += w * w * ((u1 - p1).powi(2) + (p0 - l0).powi(2));
    }
    Some(Estimate {
        value,
        low: (value - below.sqrt()).max(-1.0),
        high: (value + above.sqrt()).min(1.0),
    })
}

/// Relative tolerance under which two outcomes' probabilities count as equal when a
/// two-sided exact p-value sums the outcomes no more probable than the observed one (R's
/// `fisher.test` uses the same; it only absorbs rounding, never a real difference).
const TIE: f64 = 1e-7;

/// The hypergeometric distribution of the arm's successes given a 2x2 table's margins, as
/// `(lowest value, probabilities from it)`: computed by the ratio of neighbouring terms from
/// the mode and normalised, so every probability has a relative error of a few ulps.
fn hypergeometric(stratum: &Stratum) -> (u64, Vec<f64>) {
    let n1 = stratum.arm.trials;
    let n0 = stratum.comparison.trials;
    let successes = stratum.arm.successes + stratum.comparison.successes;
    let total = n1 + n0;
    let low = successes.saturating_sub(n0);
    let high = successes.min(n1);
    // P(x + 1) / P(x) = (n1 - x)(s - x) / ((x + 1)(n0 - s + x + 1)).
    let ratio = |x: u64| {
        ((n1 - x) as f64 * (successes - x) as f64)
            / ((x + 1) as f64 * (total - n1 - successes + x + 1) as f64)
    };
    let mut weights = vec![1.0; (high - low + 1) as usize];
    let mode =
        (((successes + 1) as f64 * (n1 + 1) as f64 / (total + 2) as f64) as u64).clamp(low, high);
    let m = (mode - low) as usize;
    for i in m + 1..weights.len() {
        weights[i] = weights[i - 1] * ratio(low + i as u64 - 1);
    }
    for i in (0..m).rev() {
        weights[i] = weights[i + 1] / ratio(low + i as u64);
    }
    let sum: f64 = weights.iter().sum();
    weights.iter_mut().for_each(|w| *w /= sum);
    (low, weights)
}

/// The two-sided p-value of `observed` under `probabilities`: the total probability of the
/// values no more probable than it.
fn two_sided(probabilities: &[f64], observed: usize) -> f64 {
    let limit = probabilities[observed] * (1.0 + TIE);
    probabilities
        .iter()
        .filter(|&&p| p <= limit)
        .sum::<f64>()
        .min(1.0)
}

/// Fisher's exact test of one 2x2 table (the arm's successes given the margins), two-sided;
/// 1 when a margin is empty, as SciPy's `fisher_exact`.
pub fn fisher_exact(stratum: Stratum) -> f64 {
    exact_stratified(&[stratum])
}

/// The exact conditional test of a common odds ratio of 1 over strata (R's `mantelhaen.test
/// (exact = TRUE)`): the distribution of the pooled successes of the arm, each stratum's
/// hypergeometric given its margins convolved, two-sided as Fisher's test. For one stratum,
/// Fisher's exact test.
pub fn exact_stratified(strata: &[Stratum]) -> f64 {
    let mut low = 0;
    let mut distribution = vec![1.0];
    let mut observed = 0;
    for s in strata.iter().filter(|s| s.usable()) {
        let (s_low, probabilities) = hypergeometric(s);
        let mut next = vec![0.0; distribution.len() + probabilities.len() - 1];
        for (i, a) in distribution.iter().enumerate() {
            for (j, b) in probabilities.iter().enumerate() {
                next[i + j] += a * b;
            }
        }
        distribution = next;
        low += s_low;
        observed += s.arm.successes;
    }
    two_sided(&distribution, (observed - low) as usize)
}

/// The Cochran-Mantel-Haenszel statistic of strata without continuity correction and its
/// chi-squared (1 df) p-value, as statsmodels' `StratifiedTable.test_null_odds()`; strata
/// of fewer than two trials carry no information and are left out. `None` without variance.
pub fn cochran_mantel_haenszel(strata: &[Stratum]) -> Option<(f64, f64)> {
    let (mut excess, mut variance) = (0.0, 0.0);
    for s in strata.iter().filter(|s| s.usable()) {
        let (n1, n0) = (s.arm.trials as f64, s.comparison.trials as f64);
        let total = n1 + n0;
        let successes = (s.arm.successes + s.comparison.successes) as f64;
        excess += s.arm.successes as f64 - n1 * successes / total;
        variance += n1 * n0 * successes * (total - successes) / (total * total * (total - 1.0));
    }
    (variance > 0.0).then(|| {
        let statistic = excess * excess / variance;
        (statistic, dist::chi_squared_1_sf(statistic))
    })
}

/// The exact sign test of paired differences, two-sided (ties dropped): `2 P(X <= min(up,
/// down))` for X binomial with `up + down` trials and p = 1/2, at most 1 (statsmodels'
/// `mcnemar(exact=True)`, SciPy's `binomtest` at p = 1/2). `(p-value, downs, ups)`.
pub fn sign_test(differences: &[f64]) -> (f64, u64, u64) {
    let ups = differences.iter().filter(|&&d| d > 0.0).count() as u64;
    let downs = differences.iter().filter(|&&d| d < 0.0).count() as u64;
    let n = ups + downs;
    let tail: f64 = (0..=ups.min(downs))
        .map(|k| dist::binomial_pmf(k, n, 0.5))
        .sum();
    ((2.0 * tail).min(1.0), downs, ups)
}

/// The probability that Fisher's test at two-sided `level` finds the arm's rate above the
/// comparison's (or below, `higher = false`), for true rates `p_arm` and `p_comparison` with
/// the given trials: every outcome of both arms enumerated.
pub fn fisher_power(trials: (u64, u64), rates: (f64, f64), level: f64, higher: bool) -> f64 {
    let (n1, n0) = trials;
    let (p1, p0) = rates;
    let mut power = 0.0;
    for x1 in 0..=n1 {
        let w1 = dist::binomial_pmf(x1, n1, p1);
        for x0 in 0..=n0 {
            let (c1, c0) = (Count::new(x1, n1), Count::new(x0, n0));
            let right_way = match higher {
                true => c1.rate() > c0.rate(),
                false => c1.rate() < c0.rate(),
            };
            if right_way && fisher_exact(Stratum::new(c1, c0)) <= level {
                power += w1 * dist::binomial_pmf(x0, n0, p0);
            }
        }
    }
    power
}

/// The smallest change of the arm's rate from the comparison's `base` (up when `higher`)
/// that Fisher's test at `level` detects with probability `power`, with the given trials;
/// `None` if no rate up to 1 (down to 0) gets there.
pub fn fisher_minimum_detectable(
    trials: (u64, u64),
    base: f64,
    level: f64,
    power: f64,
    higher: bool,
) -> Option<f64> {
    let at = |delta: f64| {
        let target = if higher { base + delta } else { base - delta };
        fisher_power(trials, (target, base), level, higher)
    };
    let room = if higher { 1.0 - base } else { base };
    smallest_reaching(room, power, at)
}

/// The smallest common change `delta` of every stratum's rate from its comparison arm's
/// observed rate (capped at 0 and 1) that the Mantel-Haenszel difference detects at
/// two-sided `level` with probability `power`, by the normal approximation; `None` if none
/// gets there.
pub fn pooled_minimum_detectable(
    strata: &[Stratum],
    level: f64,
    power: f64,
    higher: bool,
) -> Option<f64> {
    let usable: Vec<&Stratum> = strata.iter().filter(|s| s.usable()).collect();
    let total: f64 = usable.iter().map(|s| s.weight()).sum();
    let z = dist::normal_quantile(1.0 - level / 2.0) + dist::normal_quantile(power);
    let signal_to_noise = |delta: f64| {
        let (mut effect, mut variance) = (0.0, 0.0);
        for s in &usable {
            let w = s.weight() / total;
            let p0 = s.comparison.rate();
            let p1 = if higher {
                (p0 + delta).min(1.0)
            } else {
                (p0 - delta).max(0.0)
            };
            effect += w * (p1 - p0).abs();
            variance += w
                * w
                * (p1 * (1.0 - p1) / s.arm.trials as f64
                    + p0 * (1.0 - p0) / s.comparison.trials as f64);
        }
        match variance > 0.0 {
            true => effect / variance.sqrt(),
            false => f64::INFINITY * effect,
        }
    };
    if usable.is_empty() {
        return None;
    }
    // Reaching `z` standard errors stands in for reaching `power`.
    smallest_reaching(1.0, z, |d| signal_to_noise(d).min(f64::MAX))
}

/// The smallest share of drops (among untied pairs) that the exact sign test of `pairs`
/// untied pairs detects at two-sided `level` with probability `power`; `None` if even all
/// drops would not.
pub fn sign_minimum_detectable(pairs: u64, level: f64, power: f64) -> Option<f64> {
    let at = |share: f64| {
        (0..=pairs)
            .filter(|&downs| {
                let tail: f64 = (0..=downs.min(pairs - downs))
                    .map(|k| dist::binomial_pmf(k, pairs, 0.5))
                    .sum();
                2 * downs > pairs && (2.0 * tail).min(1.0) <= level
            })
            .map(|downs| dist::binomial_pmf(downs, pairs, share))
            .sum::<f64>()
    };
    smallest_reaching(0.5, power, |d| at(0.5 + d)).map(|d| 0.5 + d)
}

/// The smallest `x` in `(0, room]` with `f(x) >= target` for an `f` that grows with `x`, by
/// bisection to 1e-4; `None` if `f(room)` falls short.
fn smallest_reaching(room: f64, target: f64, f: impl Fn(f64) -> f64) -> Option<f64> {
    if room <= 0.0 || f(room) < target {
        return None;
    }
    let (mut low, mut high) = (0.0, room);
    while high - low > 1e-4 {
        let mid = 0.5 * (low + high);
        if f(mid) >= target {
            high = mid;
        } else {
            low = mid;
        }
    }
    Some(high)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(x1: u64, n1: u64, x0: u64, n0: u64) -> Stratum {
        Stratum::new(Count::new(x1, n1), Count::new(x0, n0))
    }

    #[test]
    fn fisher_matches_the_lady_tasting_tea_and_scipy() {
        // scipy.stats.fisher_exact([[8, 2], [1, 5]]).pvalue = 0.034965034965034975
        assert!((fisher_exact(s(8, 10, 1, 6)) - 0.034965034965034975).abs() < 1e-15);
        // [[3, 1], [1, 3]]: the classic tea test, two-sided 0.48571428571428565.
        assert!((fisher_exact(s(3, 4, 1, 4)) - 0.48571428571428565).abs() < 1e-15);
        assert_eq!(fisher_exact(s(0, 10, 0, 10)), 1.0);
        assert_eq!(fisher_exact(s(5, 10, 5, 10)), 1.0);
    }

    #[test]
    fn one_stratum_of_the_stratified_test_is_fisher_and_strata_add_evidence() {
        let one = s(9, 10, 3, 10);
        assert_eq!(exact_stratified(&[one]), fisher_exact(one));
        let p_two = exact_stratified(&[one, one]);
        assert!(p_two < fisher_exact(one) / 5.0, "{p_two}");
        // Opposite strata cancel.
        assert!(exact_stratified(&[one, s(3, 10, 9, 10)]) > 0.9);
    }

    #[test]
    fn cmh_of_balanced_strata() {
        // One stratum 9/10 vs 3/10: E = 6, V = 10*10*12*8/(400*19) = 1.2632; (3^2)/V = 7.125.
        let (stat, p) = cochran_mantel_haenszel(&[s(9, 10, 3, 10)]).unwrap();
        assert!((stat - 7.125).abs() < 1e-12, "{stat}");
        assert!((p - 0.007601).abs() < 1e-5, "{p}");
        assert!(cochran_mantel_haenszel(&[s(0, 10, 0, 10)]).is_none());
    }

    #[test]
    fn the_sign_test_is_the_doubled_binomial_tail() {
        let (p, downs, ups) = sign_test(&[
            -1.0, -0.5, -0.1, 0.0, -2.0, -0.3, -0.2, -0.4, -0.6, -0.7, -0.8,
        ]);
        assert_eq!((downs, ups), (10, 0));
        assert!((p - 2.0 / 1024.0).abs() < 1e-15);
        assert_eq!(sign_test(&[0.0, 0.0]).0, 1.0);
        assert_eq!(sign_test(&[1.0, -1.0]).0, 1.0);
    }

    #[test]
    fn wilson_cc_matches_newcombes_worked_examples() {
        // Newcombe (1998a), Table I, method 4 (score interval with continuity correction).
        let check = |x, n, lo: f64, hi: f64| {
            let (l, h) = wilson_cc(Count::new(x, n), 0.95);
            assert!(
                (l - lo).abs() < 6e-5 && (h - hi).abs() < 6e-5,
                "{x}/{n}: {l} {h}"
            );
        };
        check(81, 263, 0.2535, 0.3682);
        check(15, 148, 0.0598, 0.1644);
        check(0, 20, 0.0, 0.2005);
        check(1, 29, 0.0018, 0.1963);
    }

    #[test]
    fn newcombe_method_11_matches_newcombes_worked_examples() {
        // Newcombe (1998b), Table II, method 11.
        let check = |t: Stratum, lo: f64, hi: f64| {
            let d = newcombe_difference(t, 0.95).unwrap();
            assert!(
                (d.low - lo).abs() < 6e-5 && (d.high - hi).abs() < 6e-5,
                "{t:?}: {d:?}"
            );
        };
        check(s(56, 70, 48, 80), 0.0428, 0.3422);
        check(s(9, 10, 3, 10), 0.1013, 0.8387);
        check(s(6, 7, 2, 7), -0.0290, 0.8423);
        check(s(5, 56, 0, 29), -0.0667, 0.2037);
        check(s(0, 10, 0, 20), -0.2005, 0.3445);
        check(s(10, 10, 0, 20), 0.6014, 1.0);
        assert!(newcombe_difference(s(0, 0, 1, 2), 0.95).is_none());
    }

    #[test]
    fn minimum_detectable_gains_shrink_with_seeds() {
        let ten = fisher_minimum_detectable((10, 10), 0.5, 0.05, 0.8, true);
        let fifty = fisher_minimum_detectable((50, 50), 0.5, 0.05, 0.8, true).unwrap();
        // 0.5 -> 0.8 needs 44 seeds per arm: 50 detect it, 10 detect nothing up from 0.5.
        assert!(fifty <= 0.3 && fifty > 0.2, "{fifty}");
        assert!(ten.is_none(), "{ten:?}");
        // From 0 at 10 seeds per arm: 0.58 (SciPy's fisher_exact, every outcome enumerated:
        // power 0.798 at 0.58, 0.834 at 0.6).
        let from_zero = fisher_minimum_detectable((10, 10), 0.0, 0.05, 0.8, true).unwrap();
        assert!((from_zero - 0.581).abs() < 0.002, "{from_zero}");
        let pooled = pooled_minimum_detectable(&[s(5, 50, 25, 50); 3], 0.05, 0.8, true).unwrap();
        assert!(pooled < fifty, "{pooled} {fifty}");
        // Ten untied pairs: all ten must drop at 5% (p = 0.002), nine give 0.021.
        let share = sign_minimum_detectable(10, 0.05, 0.8).unwrap();
        assert!(share > 0.8 && share < 1.0, "{share}");
    }

    /// The probability that an interval covers, over every outcome of `n` trials per arm:
    /// Wilson-CC for one rate, Newcombe for two, MOVER for two and three strata; every one at
    /// least 93% on a grid of rates at n = 5, 10 and 50.
    #[test]
    fn every_interval_called_95_percent_covers_at_least_93_percent() {
        let grid: Vec<f64> = (1..20)
            .map(|i| i as f64 / 20.0)
            .chain([0.01, 0.99])
            .collect();
        let pmf =
            |n: u64, p: f64| -> Vec<f64> { (0..=n).map(|k| dist::binomial_pmf(k, n, p)).collect() };
        for n in [5u64, 10, 50] {
            let wilson: Vec<(f64, f64)> =
                (0..=n).map(|x| wilson_cc(Count::new(x, n), 0.95)).collect();
            for &p in &grid {
                let cover: f64 = pmf(n, p)
                    .iter()
                    .zip(&wilson)
                    .filter(|(_, (lo, hi))| *lo <= p && p <= *hi)
                    .map(|(w, _)| w)
                    .sum();
                assert!(cover >= 0.93, "Wilson n = {n}, p = {p}: {cover}");
            }
            // Two independent arms: every outcome's interval once, then each pair of rates.
            let mut intervals = Vec::new();
            for x1 in 0..=n {
                for x0 in 0..=n {
                    intervals.push(newcombe_difference(s(x1, n, x0, n), 0.95).unwrap());
                }
            }
            for &p1 in grid.iter().step_by(2) {
                for &p0 in grid.iter().step_by(2) {
                    let (w1, w0) = (pmf(n, p1), pmf(n, p0));
                    let mut cover = 0.0;
                    for x1 in 0..=n as usize {
                        for x0 in 0..=n as usize {
                            let d = intervals[x1 * (n as usize + 1) + x0];
                            if d.low <= p1 - p0 + 1e-12 && p1 - p0 - 1e-12 <= d.high {
                                cover += w1[x1] * w0[x0];
                            }
                        }
                    }
                    assert!(cover >= 0.93, "Newcombe n = {n}, {p1} - {p0}: {cover}");
                }
            }
        }
        // Strata: a common difference over different base rates.
        for (n, k) in [(5u64, 3usize), (10, 3), (50, 2)] {
            for delta in [0.0, 0.2, 0.4] {
                for bases in [
                    [0.1, 0.5, 0.3],
                    [0.3, 0.3, 0.3],
                    [0.0, 0.2, 0.45],
                    [0.55, 0.05, 0.0],
                ] {
                    let rates: Vec<(f64, f64)> =
                        bases[..k].iter().map(|&b| (b + delta, b)).collect();
                    let cover = stratified_cover(n, &rates);
                    assert!(cover >= 0.93, "MOVER n = {n}, {rates:?}: {cover}");
                }
            }
        }
    }

    /// The coverage of the Mantel-Haenszel interval over strata of `n` trials per arm with
    /// true rates `(arm, comparison)`, by enumerating every outcome.
    fn stratified_cover(n: u64, rates: &[(f64, f64)]) -> f64 {
        let truth: f64 = rates.iter().map(|(p1, p0)| p1 - p0).sum::<f64>() / rates.len() as f64;
        let pmf = |p: f64| -> Vec<f64> { (0..=n).map(|k| dist::binomial_pmf(k, n, p)).collect() };
        let tables: Vec<(Vec<f64>, Vec<f64>)> =
            rates.iter().map(|&(p1, p0)| (pmf(p1), pmf(p0))).collect();
        let outcomes = (n + 1).pow(2 * rates.len() as u32);
        let mut cover = 0.0;
        let mut strata = Vec::with_capacity(rates.len());
        for code in 0..outcomes {
            let (mut rest, mut weight) = (code, 1.0);
            strata.clear();
            for (w1, w0) in &tables {
                let (x1, x0) = (rest % (n + 1), rest / (n + 1) % (n + 1));
                rest /= (n + 1) * (n + 1);
                weight *= w1[x1 as usize] * w0[x0 as usize];
                strata.push(s(x1, n, x0, n));
            }
            // Outcomes this rare cannot move the coverage by 1e-6 together.
            if weight < 1e-13 {
                continue;
            }
            let d = mantel_haenszel_difference(&strata, 0.95).unwrap();
            if d.low <= truth + 1e-12 && truth - 1e-12 <= d.high {
                cover += weight;
            }
        }
        cover
    }
}
