//! Element-wise loops compiled for the widest vectors the CPU has.
//!
//! The workspace builds for baseline x86-64, so that one binary runs on any x86-64 machine;
//! the loops LLVM vectorises then take four f32 at a time. A function defined with
//! [`widest!`] is compiled twice, for that baseline and for AVX-512F (sixteen at a time), and
//! picks at run time. Only element-wise loops (and sums vectorised across columns, each
//! column still summed in row order) go through it: every element gets the same IEEE
//! operations in the same order, and Rust never fuses a multiply and an add on its own, so
//! both versions compute the same bits.

/// `fn name(args) { body }`, with `body` compiled once for the build's baseline and once for
/// AVX-512F, run where the CPU has it (and the portable kernels are not forced).
macro_rules! widest {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn body($($arg: $ty),*) $body

            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f")]
            fn avx512($($arg: $ty),*) {
                body($($arg),*)
            }

            #[cfg(target_arch = "x86_64")]
            if !real_results::stable::portable_kernels() && std::is_x86_feature_detected!("avx512f") {
                // SAFETY: the feature `avx512` is compiled for was just detected.
                return unsafe { avx512($($arg),*) };
            }
            body($($arg),*)
        }
    };
}

pub(crate) use widest;
