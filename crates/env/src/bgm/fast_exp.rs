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
    let [y] = fast_exp_lockstep([x]);
    y
}

/// [`fast_exp`] of N arguments, every step taken for all N before the next. Each value gets
/// exactly the operations of [`fast_exp`], so the same bits; only the instruction order
/// differs. That order matters: one exponential is a chain of about 30 dependent operations
/// (some 130 cycles), and chains emitted one after another fill the CPU's scheduler with
/// operations waiting on their predecessor, so few chains progress at once. In lockstep,
/// N chains advance together.
#[inline(always)]
pub(crate) fn fast_exp_lockstep<const N: usize>(x: [f64; N]) -> [f64; N] {
    fast_exp_lockstep_from::<N, true>(x)
}

/// The smallest and largest argument [`fast_exp`] takes as it is; it clamps others to them.
pub(crate) const FAST_EXP_RANGE: (f64, f64) = (-708.0, 709.0);

/// [`fast_exp_lockstep`], with the clamp to [`FAST_EXP_RANGE`] only if `CLAMP`. Without it,
/// the result is the same, bit for bit, for every argument in the range (where the clamp
/// returns its argument), and undefined garbage outside it.
#[inline(always)]
fn fast_exp_lockstep_from<const N: usize, const CLAMP: bool>(x: [f64; N]) -> [f64; N] {
    // ln 2 split so that k * LN2_HI is exact for |k| < 2^20 (fdlibm's ln2_hi, ln2_lo).
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // Adding 1.5 * 2^52 rounds to the nearest integer and leaves it in the low mantissa bits.
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    // exp(r) for |r| <= ln(2)/2: Taylor to r^12, whose remainder is below 2e-16 there; the
    // coefficients of Horner's scheme after the leading 1/12!.
    const HORNER: [f64; 12] = [
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ];
    let x = if CLAMP {
        x.map(|x| x.clamp(FAST_EXP_RANGE.0, FAST_EXP_RANGE.1))
    } else {
        x
    };
    let shifted = x.map(|x| x * std::f64::consts::LOG2_E + SHIFTER);
    let k = shifted.map(|shifted| shifted - SHIFTER);
    let r: [f64; N] = std::array::from_fn(|i| (x[i] - k[i] * LN2_HI) - k[i] * LN2_LO);
    let mut p = [1.0 / 479_001_600.0; N];
    for c in HORNER {
        for i in 0..N {
            p[i] = p[i] * r[i] + c;
        }
    }
    // 2^k: the low 12 bits of (bits(shifted) + 1023) are k + 1023, the biased exponent.
    std::array::from_fn(|i| p[i] * f64::from_bits(shifted[i].to_bits().wrapping_add(1023) << 52))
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

impl ExpKind {
    /// The name in configs and cache keys.
    pub fn name(self) -> &'static str {
        match self {
            ExpKind::Fast => "fast",
            ExpKind::Libm => "libm",
        }
    }
}

/// The exponential as a type, so the kernel is compiled once per kind with the call inlined.
/// `exp` takes the N exponentials a gating function needs at once (see
/// [`fast_exp_lockstep`]).
pub(crate) trait Exponential {
    /// An exponential that gives the same bits as this one for arguments in
    /// [`FAST_EXP_RANGE`] and may be cheaper, but is only defined there; the caller proves
    /// that its arguments are in range before using it.
    type InRange: Exponential;
    /// Whether [`Exponential::InRange`] is cheaper, so that proving the range pays.
    const IN_RANGE_IS_CHEAPER: bool;
    fn exp<const N: usize>(x: [f64; N]) -> [f64; N];
}

pub(crate) struct FastExponential;

impl Exponential for FastExponential {
    type InRange = InRangeFastExponential;
    const IN_RANGE_IS_CHEAPER: bool = true;
    #[inline(always)]
    fn exp<const N: usize>(x: [f64; N]) -> [f64; N] {
        fast_exp_lockstep(x)
    }
}

/// [`FastExponential`] without the clamp: for arguments known to be in [`FAST_EXP_RANGE`].
pub(crate) struct InRangeFastExponential;

impl Exponential for InRangeFastExponential {
    type InRange = Self;
    const IN_RANGE_IS_CHEAPER: bool = false;
    #[inline(always)]
    fn exp<const N: usize>(x: [f64; N]) -> [f64; N] {
        fast_exp_lockstep_from::<N, false>(x)
    }
}

pub(crate) struct LibmExponential;

impl Exponential for LibmExponential {
    type InRange = Self;
    const IN_RANGE_IS_CHEAPER: bool = false;
    #[inline(always)]
    fn exp<const N: usize>(x: [f64; N]) -> [f64; N] {
        x.map(f64::exp)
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
