//! Which Burn backend a run uses, and the floating-point mode of the training thread.

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::error::AgentError;

/// The Burn CPU backend. NdArray is the design card's default; flex is its upstream successor.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// `burn-ndarray`, with SIMD and rayon off (they slow tiny tensors down).
    #[default]
    Ndarray,
    /// `burn-flex`, the pure-Rust CPU backend that replaces NdArray upstream. Only in builds
    /// with the `flex` feature.
    Flex,
}

impl BackendKind {
    /// The backends this build has.
    pub const BUILT: &[BackendKind] = &[
        BackendKind::Ndarray,
        #[cfg(feature = "flex")]
        BackendKind::Flex,
    ];

    /// `Ok` if this build has the backend; otherwise the error for the `backend` key, saying
    /// how to get it.
    pub fn check_built(self) -> Result<(), AgentError> {
        if Self::BUILT.contains(&self) {
            return Ok(());
        }
        Err(AgentError::InvalidConfig {
            key: "backend".into(),
            message: format!(
                "this build has no {self:?} backend; build with `--features flex` \
                 (e.g. `cargo build --release -p real-cli --features flex`)"
            ),
        })
    }

    /// The autodiff device on this backend (an error if this build lacks it).
    pub fn autodiff_device(self) -> Result<Device, AgentError> {
        self.check_built()?;
        Ok(match self {
            #[allow(deprecated)] // NdArray is deprecated upstream but still the design's default.
            BackendKind::Ndarray => Device::ndarray().autodiff(),
            #[cfg(feature = "flex")]
            BackendKind::Flex => Device::flex().autodiff(),
            #[cfg(not(feature = "flex"))]
            BackendKind::Flex => unreachable!("check_built rejects a backend this build lacks"),
        })
    }
}

/// Sets flush-to-zero (FTZ) on the calling thread: a floating-point result too small to be a
/// normal number becomes zero instead of a subnormal.
///
/// Over long runs, the Adam moments of dead ReLU units decay into subnormal numbers, and
/// arithmetic on them is 1.3-4x slower. Flushing them to zero keeps step time flat. Every
/// training thread calls this before it builds an agent, so results do not depend on which
/// thread ran them.
///
/// Why this is sound: Rust assumes the default floating-point environment, and changing the
/// exception masks, the rounding mode or denormals-are-zero (DAZ, MXCSR bit 6) is undefined
/// behaviour (the documentation of `core::arch::x86_64::_mm_setcsr`); flush-to-zero is not
/// among them, and only FTZ (bit 15) is set here. FTZ alone is enough: no arithmetic result
/// is ever subnormal, so a subnormal could only enter through bits written by hand, and none
/// of this project's code writes them (the BGM's `fast_exp` builds 2^k with k >= -1021).
/// Results are bit-identical to those of FTZ with DAZ (checked against runs recorded with
/// both, all five strategies).
pub fn flush_denormals() {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: reads MXCSR and writes it back with only the FTZ bit added; the asm touches no
    // memory but the local it is given.
    unsafe {
        let mut csr: u32 = 0;
        std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack));
        csr |= 0x8000; // FTZ (bit 15)
        std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack));
    }
}
