//! A vectorisable exponential for the BGM hot loop.
//!
//! The gating functions call `exp` about 23 times per neuron and step; libm's `exp` is a
//! scalar call, so it would keep the loop from vectorising and dominate its cost. This one is
//! branch-free straight-line arithmetic (Cody-Waite range reduction, a degree-12 Taylor
//! polynomial, the exponent written into the bits), which LLVM turns into SIMD code. Its
//! relative error is a few ulp (the unit test bounds it by 1e-15), the size of the rounding
//! differences between two orderings of the same sum, so it changes no spike time: the golden
//! tests compare it with libm over whole runs.
//!
//! The polynomial uses separate multiplies and adds, never `mul_add`: a fused multiply-add
//! would round differently on machines with and without FMA, and results must be the same on
//! every machine.

/// `exp(x)` to a few ulp for `x` in [-708, 709]; inputs outside are clamped to that range
/// (the model never gets near it) and NaN stays NaN.
#[inline(always)]
pub fn fast_exp(x: f64) -> f64 {
    // ln 2 split so that k * LN2_HI is exact for |k| < 2^20 (fdlibm's ln2_hi, ln2_lo).
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // Adding 1.5 * 2^52 rounds to the nearest integer and leaves it in the low mantissa bits.
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    let x = x.clamp(-708.0, 709.0);
    let shifted = x * std::f64::consts::LOG2_E + SHIFTER;
    let k = shifted - SHIFTER;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    // exp(r) for |r| <= ln(2)/2: Taylor to r^12, whose remainder is below 2e-16 there.
    let mut p = 1.0 / 479_001_600.0;
    p = p * r + 1.0 / 39_916_800.0;
    p = p * r + 1.0 / 3_628_800.0;
    p = p * r + 1.0 / 362_880.0;
    p = p * r + 1.0 / 40_320.0;
    p = p * r + 1.0 / 5_040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    // 2^k: the low 12 bits of (bits(shifted) + 1023) are k + 1023, the biased exponent.
    let scale = f64::from_bits(shifted.to_bits().wrapping_add(1023) << 52);
    p * scale
}

/// Which exponential the simulator uses.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum ExpKind {
    /// [`fast_exp`]: vectorised, a few ulp. The default.
    #[default]
    Fast,
    /// The platform's `f64::exp`: scalar and several times slower; the accuracy reference.
    Libm,
}

/// The exponential as a type, so the kernel is compiled once per kind with the call inlined.
pub(crate) trait Exponential {
    fn exp(x: f64) -> f64;
}

pub(crate) struct FastExponential;

impl Exponential for FastExponential {
    #[inline(always)]
    fn exp(x: f64) -> f64 {
        fast_exp(x)
    }
}

pub(crate) struct LibmExponential;

impl Exponential for LibmExponential {
    #[inline(always)]
    fn exp(x: f64) -> f64 {
        x.exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_is_within_a_few_ulp_of_libm() {
        let mut worst: f64 = 0.0;
        let n_points = 2_000_001;
        for point in 0..n_points {
            let x = -700.0 + 1400.0 * point as f64 / (n_points - 1) as f64;
            let exact = x.exp();
            worst = worst.max(((fast_exp(x) - exact) / exact).abs());
        }
        assert!(worst < 1e-15, "max relative error {worst:e}");
    }

    #[test]
    fn fast_exp_keeps_nan_and_clamps_the_range() {
        assert!(fast_exp(f64::NAN).is_nan());
        assert_eq!(fast_exp(0.0), 1.0);
        assert!(fast_exp(1e6).is_finite());
        assert!(fast_exp(-1e6) > 0.0);
    }
}
