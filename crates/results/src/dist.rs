//! The few distribution functions the tests and intervals need, from `statrs`.

use statrs::distribution::{ContinuousCDF, Normal, StudentsT};
use statrs::function::{erf, gamma};

/// The standard normal quantile.
pub fn normal_quantile(p: f64) -> f64 {
    Normal::standard().inverse_cdf(p)
}

/// Student's t quantile with `df` degrees of freedom (any positive real, for Welch).
pub fn t_quantile(p: f64, df: f64) -> f64 {
    StudentsT::new(0.0, 1.0, df)
        .expect("positive degrees of freedom")
        .inverse_cdf(p)
}

/// Student's t distribution function.
pub fn t_cdf(x: f64, df: f64) -> f64 {
    StudentsT::new(0.0, 1.0, df)
        .expect("positive degrees of freedom")
        .cdf(x)
}

/// `P(X > x)` for X chi-squared with one degree of freedom: `erfc(sqrt(x / 2))`.
pub fn chi_squared_1_sf(x: f64) -> f64 {
    erf::erfc((x / 2.0).sqrt())
}

/// The binomial probability of `k` successes in `n` trials of probability `p`.
pub fn binomial_pmf(k: u64, n: u64, p: f64) -> f64 {
    if k > n {
        return 0.0;
    }
    if p <= 0.0 || p >= 1.0 {
        let certain = if p <= 0.0 { 0 } else { n };
        return f64::from(u8::from(k == certain));
    }
    let (k, n) = (k as f64, n as f64);
    let ln_choose =
        gamma::ln_gamma(n + 1.0) - gamma::ln_gamma(k + 1.0) - gamma::ln_gamma(n - k + 1.0);
    (ln_choose + k * p.ln() + (n - k) * (-p).ln_1p()).exp()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values from SciPy 1.17 (`scipy.stats.t.ppf`, `norm.ppf`, `chi2.sf`, `binom.pmf`).
    #[test]
    fn quantiles_and_tails_match_scipy() {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1.0);
        assert!(close(t_quantile(0.975, 4.0), 2.7764451051977934));
        assert!(close(t_quantile(0.975, 9.0), 2.262157162798205));
        assert!(close(t_quantile(0.8, 9.0), 0.8834038596855346));
        assert!(close(t_quantile(0.975, 17.42), 2.1059472832813895));
        assert!(close(t_cdf(-2.5, 7.3), 0.019825117332800214));
        assert!(close(normal_quantile(0.975), 1.959963984540054));
        assert!(close(normal_quantile(0.8), 0.8416212335729143));
        assert!(close(chi_squared_1_sf(7.125), 0.007601641475220178));
        assert!((chi_squared_1_sf(40.0) - 2.5396285894708634e-10).abs() < 1e-20);
        assert!(close(binomial_pmf(3, 10, 0.3), 0.2668279319999998));
        assert_eq!(binomial_pmf(0, 5, 0.0), 1.0);
        assert_eq!(binomial_pmf(5, 5, 1.0), 1.0);
        assert_eq!(binomial_pmf(6, 5, 0.5), 0.0);
    }
}
