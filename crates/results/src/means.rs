//! Means over seeds: Student's t interval, Welch's test for independent arms, the paired t
//! test for the same controllers tested two ways, and their minimum detectable effects.
//!
//! With normal data each interval covers exactly its level; the coverage test below checks
//! at least 93% at n = 5, 10 and 50 by simulation. Values without spread (every seed equal)
//! give a point interval and a p-value of 0 if the means differ, 1 if they do not.

use crate::dist;

/// A mean (or a difference of means) with its interval, standard error, degrees of freedom
/// and the two-sided p-value of "it is 0".
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TEstimate {
    pub value: f64,
    pub low: f64,
    pub high: f64,
    pub se: f64,
    pub df: f64,
    pub p_value: f64,
}

impl TEstimate {
    fn new(value: f64, se: f64, df: f64, level: f64) -> Self {
        if se == 0.0 || !se.is_finite() {
            let p_value = if value == 0.0 { 1.0 } else { 0.0 };
            return Self {
                value,
                low: value,
                high: value,
                se: 0.0,
                df,
                p_value,
            };
        }
        let half = dist::t_quantile(0.5 + level / 2.0, df) * se;
        let t = value / se;
        Self {
            value,
            low: value - half,
            high: value + half,
            se,
            df,
            p_value: (2.0 * dist::t_cdf(-t.abs(), df)).min(1.0),
        }
    }

    /// The smallest true value of the same sign as `direction` (positive or negative) that a
    /// test at two-sided `level` detects with probability `power`, for this standard error
    /// and degrees of freedom: `(t_{1 - level / 2} + t_{power}) se`.
    pub fn minimum_detectable(&self, level: f64, power: f64) -> f64 {
        (dist::t_quantile(1.0 - level / 2.0, self.df) + dist::t_quantile(power, self.df)) * self.se
    }
}

/// The arithmetic mean (NaN for no values).
pub fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len() as f64
}

/// The sample variance, n - 1 in the denominator (for at least two values).
fn variance(values: &[f64]) -> f64 {
    let m = mean(values);
    values.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (values.len() - 1) as f64
}

/// The standard error of the mean: the sample standard deviation over sqrt(n); 0 for fewer
/// than two values.
pub fn standard_error(values: &[f64]) -> f64 {
    match values.len() {
        0 | 1 => 0.0,
        n => (variance(values) / n as f64).sqrt(),
    }
}

/// Student's t interval of the mean of `values` at `level` (and the test of mean 0); `None`
/// for fewer than two values.
pub fn t_interval(values: &[f64], level: f64) -> Option<TEstimate> {
    let n = values.len();
    if n < 2 {
        return None;
    }
    let se = (variance(values) / n as f64).sqrt();
    Some(TEstimate::new(mean(values), se, (n - 1) as f64, level))
}

/// Welch's two-sample t: `mean(y) - mean(x)` of independent samples, with the
/// Welch-Satterthwaite degrees of freedom (SciPy's `ttest_ind(equal_var=False)`); `None`
/// when a sample has fewer than two values.
pub fn welch(x: &[f64], y: &[f64], level: f64) -> Option<TEstimate> {
    if x.len() < 2 || y.len() < 2 {
        return None;
    }
    let (vx, vy) = (variance(x) / x.len() as f64, variance(y) / y.len() as f64);
    let se = (vx + vy).sqrt();
    let df = (vx + vy).powi(2) / (vx * vx / (x.len() - 1) as f64 + vy * vy / (y.len() - 1) as f64);
    let df = if df.is_finite() {
        df
    } else {
        (x.len() + y.len() - 2) as f64
    };
    Some(TEstimate::new(mean(y) - mean(x), se, df, level))
}

/// The paired t: the mean of `after - before` (the same seeds tested two ways); `None` if
/// the lengths differ or there are fewer than two pairs.
pub fn paired_t(before: &[f64], after: &[f64], level: f64) -> Option<TEstimate> {
    if before.len() != after.len() {
        return None;
    }
    let d: Vec<f64> = before.iter().zip(after).map(|(b, a)| a - b).collect();
    t_interval(&d, level)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    use rand_xoshiro::Xoshiro256PlusPlus;

    /// Values from SciPy 1.17: `ttest_ind(y, x, equal_var=False)` with its
    /// `confidence_interval(0.95)`, and `ttest_1samp(v, 0)`.
    #[test]
    fn welch_and_student_match_scipy() {
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        let w = welch(&[1.0, 2.0, 3.0, 4.0], &[2.0, 4.0, 6.0, 8.0, 7.0], 0.95).unwrap();
        assert!(close(w.value / w.se, 2.3095536484282606), "{w:?}");
        assert!(close(w.df, 6.305007843837187) && close(w.p_value, 0.058236123377147675));
        assert!(close(w.low, -0.13680258811525192) && close(w.high, 5.936802588115253));
        let t = t_interval(&[0.1, 0.4, 0.35, 0.2, 0.3], 0.95).unwrap();
        assert!(close(t.p_value, 0.007417872381932224), "{t:?}");
        assert!(close(t.low, 0.12048385530547989) && close(t.high, 0.41951614469452014));
    }

    #[test]
    fn constant_samples_give_points() {
        let t = t_interval(&[0.3; 4], 0.95).unwrap();
        assert_eq!((t.low, t.high, t.p_value), (0.3, 0.3, 0.0));
        assert_eq!(
            paired_t(&[1.0, 2.0], &[1.0, 2.0], 0.95).unwrap().p_value,
            1.0
        );
        assert!(t_interval(&[1.0], 0.95).is_none());
        assert!(paired_t(&[1.0, 2.0], &[1.0], 0.95).is_none());
    }

    /// Every interval of this module covers at least 93% of normal samples (5 000 draws per
    /// case, so a 95% interval falls below 93% by chance with probability under 1e-10).
    #[test]
    fn t_intervals_cover_normal_data() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let mut normal = |n: usize, mean: f64, sd: f64| -> Vec<f64> {
            (0..n)
                .map(|_| {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    mean + sd * z
                })
                .collect()
        };
        let draws = 5000;
        for n in [5, 10, 50] {
            let (mut one, mut two, mut paired) = (0, 0, 0);
            for _ in 0..draws {
                let x = normal(n, 0.3, 0.15);
                let y = normal(n + 1, 0.5, 0.3);
                let noise = normal(n, 0.1, 0.05);
                let after: Vec<f64> = x.iter().zip(&noise).map(|(a, e)| a + e).collect();
                let t = t_interval(&x, 0.95).unwrap();
                one += usize::from(t.low <= 0.3 && 0.3 <= t.high);
                let w = welch(&x, &y, 0.95).unwrap();
                two += usize::from(w.low <= 0.2 && 0.2 <= w.high);
                let p = paired_t(&x, &after, 0.95).unwrap();
                paired += usize::from(p.low <= 0.1 && 0.1 <= p.high);
            }
            for (name, covered) in [("one", one), ("welch", two), ("paired", paired)] {
                let share = covered as f64 / draws as f64;
                assert!(share >= 0.93, "{name} n = {n}: {share}");
            }
        }
    }

    #[test]
    fn the_minimum_detectable_difference_is_about_2_8_standard_errors() {
        let t = TEstimate::new(0.0, 0.1, 1e6, 0.95);
        assert!((t.minimum_detectable(0.05, 0.8) - 0.2802).abs() < 1e-3);
    }
}
