//! Small matrix products, bit for bit as matrixmultiply (NdArray's `matmul`) computes them.
//!
//! The Q-networks' products are tiny (a batch of 32 rows, layers 32 wide): matrixmultiply
//! spends more on packing its operands into aligned panels and on partial tiles than on
//! multiplying. These loops read the operands where they lie. Every output element is the
//! sum matrixmultiply's kernels form: one accumulator starting at +0 that adds
//! `a[i, p] * b[p, j]` for `p = 0, 1, ..., k - 1` in order, with a fused multiply-add exactly
//! where matrixmultiply selects a fused kernel (x86: FMA and AVX2 detected; aarch64: NEON),
//! and a rounded product then a rounded sum elsewhere. Its epilogue, `alpha * ab` or
//! `alpha * ab + 0` with `alpha = 1`, changes nothing: an accumulator that starts at +0 never
//! holds -0. So the products are identical, which the tests check against `general_mat_mul`
//! on every shape the networks use. (Wider, 512-bit versions were tried and were slower:
//! `docs/experiment-log.md`.)

use std::mem::MaybeUninit;

/// A row-major `rows x cols` matrix read with arbitrary strides (a transposed view swaps
/// them).
#[derive(Debug, Clone, Copy)]
pub struct Strided<'a> {
    pub data: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    pub row_stride: usize,
    pub col_stride: usize,
}

impl<'a> Strided<'a> {
    /// A contiguous row-major matrix.
    pub fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// The transpose of a contiguous row-major `rows x cols` matrix, as a `cols x rows` view.
    pub fn transposed(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self {
            data,
            rows: cols,
            cols: rows,
            row_stride: 1,
            col_stride: cols,
        }
    }

    /// A contiguous row-major `rows x cols` matrix, or its transpose when `transposed`.
    pub fn stored(data: &'a [f32], rows: usize, cols: usize, transposed: bool) -> Self {
        match transposed {
            true => Self::transposed(data, rows, cols),
            false => Self::row_major(data, rows, cols),
        }
    }

    fn is_row_major(&self) -> bool {
        self.col_stride == 1 && self.row_stride == self.cols
    }
}

/// Appends `a b` to `out`, row-major `m x n`, for `a` `m x k` and `b` `k x n`.
///
/// `b` is read row by row; a strided `b` (a transposed view) is first copied into
/// `scratch`, which the caller keeps so that repeated products do not allocate. The output
/// is written once, never zeroed first: on these sizes zeroing cost a fifth of a product.
pub fn matmul(a: Strided, b: Strided, out: &mut Vec<f32>, scratch: &mut Vec<f32>) {
    matmul_with(dispatch, a, b, out, scratch)
}

/// The kernel that writes all `m x n` values of `a b`, `b` row-major with `n` columns.
type Kernel = fn(Strided, &[f32], usize, &mut [MaybeUninit<f32>]);

/// [`matmul`] by `kernel`.
fn matmul_with(kernel: Kernel, a: Strided, b: Strided, out: &mut Vec<f32>, scratch: &mut Vec<f32>) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(b.rows, k, "inner dimensions agree");
    for (what, x) in [("a", &a), ("b", &b)] {
        assert!(
            x.rows == 0
                || x.cols == 0
                || (x.rows - 1) * x.row_stride + (x.cols - 1) * x.col_stride < x.data.len(),
            "{what}'s view lies in its data"
        );
    }
    let b_rows: &[f32] = if b.is_row_major() {
        &b.data[..k * n]
    } else {
        scratch.resize(k * n, 0.0);
        for (p, row) in scratch.chunks_exact_mut(n.max(1)).enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = b.data[p * b.row_stride + j * b.col_stride];
            }
        }
        scratch
    };
    let len = out.len();
    out.reserve(m * n);
    let spare = &mut out.spare_capacity_mut()[..m * n];
    if k == 0 {
        spare.fill(MaybeUninit::new(0.0));
    } else if m > 0 && n > 0 {
        kernel(a, b_rows, n, spare);
    }
    // SAFETY: the kernel wrote every one of the m x n values (the vector blocks all rows of
    // their columns, the narrow blocks or `columns` all rows of the rest).
    unsafe { out.set_len(len + m * n) };
}

/// Picks the loop compiled for the CPU's features, fused exactly when matrixmultiply fuses;
/// with the portable kernels forced ([`real_results::stable::portable_kernels`]), the
/// portable loop that computes the same bits.
fn dispatch(a: Strided, b: &[f32], n: usize, out: &mut [MaybeUninit<f32>]) {
    if real_results::stable::portable_kernels() {
        return portable(a, b, n, out);
    }
    #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
    {
        if std::is_x86_feature_detected!("fma") && std::is_x86_feature_detected!("avx2") {
            // SAFETY: the features the function is compiled for were just detected.
            return unsafe { x86::fused(a, b, n, out) };
        }
        if std::is_x86_feature_detected!("avx") {
            // SAFETY: as above.
            return unsafe { x86::separate(a, b, n, out) };
        }
    }
    portable(a, b, n, out)
}

/// The portable loop, fused exactly where matrixmultiply fuses on this CPU, so the same bits
/// as the vector loops.
fn portable(a: Strided, b: &[f32], n: usize, out: &mut [MaybeUninit<f32>]) {
    #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
    if std::is_x86_feature_detected!("fma") && std::is_x86_feature_detected!("avx2") {
        return columns::<Fused>(a, b, n, 0, out);
    }
    #[cfg(target_arch = "aarch64")]
    if std::arch::is_aarch64_feature_detected!("neon") {
        return columns::<Fused>(a, b, n, 0, out);
    }
    columns::<Separate>(a, b, n, 0, out)
}

/// Columns of a vector block: sixteen f32, two 256-bit registers.
const COLS: usize = 16;
/// Rows of a vector block: four rows share each load of `b`'s block row, and the 4 x 2
/// accumulators leave registers for the loads.
const ROWS: usize = 4;

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
mod x86 {
    #[cfg(target_arch = "x86")]
    use std::arch::x86::*;
    #[cfg(target_arch = "x86_64")]
    use std::arch::x86_64::*;

    use std::mem::MaybeUninit;

    use super::{COLS, ROWS, Strided};

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn fused(a: Strided, b: &[f32], n: usize, out: &mut [MaybeUninit<f32>]) {
        // SAFETY: the caller detected AVX2 and FMA.
        unsafe {
            let done = vector_blocks::<true>(a, b, n, out);
            narrow_blocks::<true>(a, b, n, done, out);
        }
    }

    #[target_feature(enable = "avx")]
    pub(super) unsafe fn separate(a: Strided, b: &[f32], n: usize, out: &mut [MaybeUninit<f32>]) {
        // SAFETY: the caller detected AVX.
        unsafe {
            let done = vector_blocks::<false>(a, b, n, out);
            narrow_blocks::<false>(a, b, n, done, out);
        }
    }

    /// `x * y + acc` as matrixmultiply's kernels form it: one fused op, or a product and a
    /// sum (its AVX kernel's `_mm256_add_ps(_mm256_mul_ps(x, y), acc)`).
    #[inline(always)]
    unsafe fn multiply_add<const FUSED: bool>(x: __m256, y: __m256, acc: __m256) -> __m256 {
        // SAFETY: the caller's features (see `vector_blocks`).
        unsafe {
            if FUSED {
                _mm256_fmadd_ps(x, y, acc)
            } else {
                _mm256_add_ps(_mm256_mul_ps(x, y), acc)
            }
        }
    }

    /// The columns `0..16 * (n / 16)` in blocks of `ROWS x COLS` accumulators held in
    /// registers while `p` runs over the inner dimension; returns the first column not done.
    ///
    /// SAFETY: AVX (and FMA when `FUSED`) are available; `matmul` checked that `a`'s view
    /// lies in its data, that `b` holds `k x n` values and `out` `m x n`.
    #[inline(always)]
    unsafe fn vector_blocks<const FUSED: bool>(
        a: Strided,
        b: &[f32],
        n: usize,
        out: &mut [MaybeUninit<f32>],
    ) -> usize {
        // SAFETY: see above; every pointer stays inside the checked lengths.
        unsafe {
            let m = a.rows;
            let (b_ptr, out_ptr) = (b.as_ptr(), out.as_mut_ptr() as *mut f32);
            let blocks = n / COLS;
            for block in 0..blocks {
                let j0 = block * COLS;
                let mut i = 0;
                while i + ROWS <= m {
                    wide_block::<FUSED, ROWS>(a, b_ptr, n, i, j0, out_ptr);
                    i += ROWS;
                }
                for i in i..m {
                    wide_block::<FUSED, 1>(a, b_ptr, n, i, j0, out_ptr);
                }
            }
            blocks * COLS
        }
    }

    /// Rows `i..i + R`, columns `j0..j0 + 16` of [`vector_blocks`], the accumulators held
    /// in registers while `p` runs over the inner dimension. Pointers step through `a`'s rows
    /// and `b`'s block rows (an index product per term cost as many instructions as the
    /// multiply-adds); `wrapping_add` because the last step points past the data and is never
    /// read.
    ///
    /// SAFETY: as [`vector_blocks`].
    #[inline(always)]
    unsafe fn wide_block<const FUSED: bool, const R: usize>(
        a: Strided,
        b_ptr: *const f32,
        n: usize,
        i: usize,
        j0: usize,
        out_ptr: *mut f32,
    ) {
        // SAFETY: see above.
        unsafe {
            let mut acc = [[_mm256_setzero_ps(); 2]; R];
            let mut a_at: [*const f32; R] =
                std::array::from_fn(|r| a.data.as_ptr().add((i + r) * a.row_stride));
            let mut row = b_ptr.add(j0);
            for _ in 0..a.cols {
                let (lo, hi) = (_mm256_loadu_ps(row), _mm256_loadu_ps(row.add(8)));
                for (acc, x) in acc.iter_mut().zip(&mut a_at) {
                    let xv = _mm256_broadcast_ss(&**x);
                    acc[0] = multiply_add::<FUSED>(xv, lo, acc[0]);
                    acc[1] = multiply_add::<FUSED>(xv, hi, acc[1]);
                    *x = x.wrapping_add(a.col_stride);
                }
                row = row.wrapping_add(n);
            }
            for (r, acc) in acc.iter().enumerate() {
                let dst = out_ptr.add((i + r) * n + j0);
                _mm256_storeu_ps(dst, acc[0]);
                _mm256_storeu_ps(dst.add(8), acc[1]);
            }
        }
    }

    /// The columns `from..n` (fewer than 16: the output layer's actions, a width's
    /// remainder) in blocks of eight, the last one masked, `ROWS` rows at a time sharing
    /// each load of `b`: one vector multiply-add per row and term where a scalar loop paid
    /// one per element, with its index arithmetic and bounds checks.
    ///
    /// SAFETY: as [`vector_blocks`]; masked lanes are neither read nor written.
    #[inline(always)]
    unsafe fn narrow_blocks<const FUSED: bool>(
        a: Strided,
        b: &[f32],
        n: usize,
        from: usize,
        out: &mut [MaybeUninit<f32>],
    ) {
        // SAFETY: see above; every unmasked lane lies inside the checked lengths.
        unsafe {
            let m = a.rows;
            let (b_ptr, out_ptr) = (b.as_ptr(), out.as_mut_ptr() as *mut f32);
            for j0 in (from..n).step_by(8) {
                let width = (n - j0).min(8);
                let lanes: [i32; 8] = std::array::from_fn(|l| -i32::from(l < width));
                let mask = _mm256_loadu_si256(lanes.as_ptr() as *const __m256i);
                let mut i = 0;
                while i + ROWS <= m {
                    narrow_block::<FUSED, ROWS>(a, b_ptr, n, i, j0, mask, out_ptr);
                    i += ROWS;
                }
                for i in i..m {
                    narrow_block::<FUSED, 1>(a, b_ptr, n, i, j0, mask, out_ptr);
                }
            }
        }
    }

    /// Rows `i..i + R`, columns `j0..j0 + 8` under `mask`, of [`narrow_blocks`].
    ///
    /// SAFETY: as [`narrow_blocks`].
    #[inline(always)]
    unsafe fn narrow_block<const FUSED: bool, const R: usize>(
        a: Strided,
        b_ptr: *const f32,
        n: usize,
        i: usize,
        j0: usize,
        mask: __m256i,
        out_ptr: *mut f32,
    ) {
        // SAFETY: see above.
        unsafe {
            let mut acc = [_mm256_setzero_ps(); R];
            let mut a_at: [*const f32; R] =
                std::array::from_fn(|r| a.data.as_ptr().add((i + r) * a.row_stride));
            let mut row = b_ptr.add(j0);
            for _ in 0..a.cols {
                let y = _mm256_maskload_ps(row, mask);
                for (acc, x) in acc.iter_mut().zip(&mut a_at) {
                    *acc = multiply_add::<FUSED>(_mm256_broadcast_ss(&**x), y, *acc);
                    *x = x.wrapping_add(a.col_stride);
                }
                row = row.wrapping_add(n);
            }
            for (r, acc) in acc.iter().enumerate() {
                _mm256_maskstore_ps(out_ptr.add((i + r) * n + j0), mask, *acc);
            }
        }
    }
}

/// How one term joins the accumulator.
trait MultiplyAdd {
    fn multiply_add(a: f32, b: f32, acc: f32) -> f32;
}

/// One rounding: `a * b + acc` exactly, then rounded (`mul_add` is correctly rounded on
/// every target, in hardware or by libm's `fmaf`).
struct Fused;

impl MultiplyAdd for Fused {
    #[inline(always)]
    fn multiply_add(a: f32, b: f32, acc: f32) -> f32 {
        a.mul_add(b, acc)
    }
}

/// Two roundings: the product, then the sum.
struct Separate;

impl MultiplyAdd for Separate {
    #[inline(always)]
    fn multiply_add(a: f32, b: f32, acc: f32) -> f32 {
        a * b + acc
    }
}

/// The columns `from..n`, one at a time, `ROWS` rows sharing each value of `b`: every
/// product where the x86 vector loops are not compiled or not available.
#[inline(always)]
fn columns<M: MultiplyAdd>(
    a: Strided,
    b: &[f32],
    n: usize,
    from: usize,
    out: &mut [MaybeUninit<f32>],
) {
    let (m, k) = (a.rows, a.cols);
    for j in from..n {
        // `b`'s column j, and the offset of each row's term p in `a` stepped, not multiplied.
        let column = || b[j..].iter().step_by(n).take(k);
        let mut i = 0;
        while i + ROWS <= m {
            let mut acc = [0.0f32; ROWS];
            let mut at: [usize; ROWS] = std::array::from_fn(|r| (i + r) * a.row_stride);
            for &y in column() {
                for (acc, at) in acc.iter_mut().zip(&mut at) {
                    *acc = M::multiply_add(a.data[*at], y, *acc);
                    *at += a.col_stride;
                }
            }
            for (r, &acc) in acc.iter().enumerate() {
                out[(i + r) * n + j].write(acc);
            }
            i += ROWS;
        }
        for i in i..m {
            let mut acc = 0.0f32;
            let mut at = i * a.row_stride;
            for &y in column() {
                acc = M::multiply_add(a.data[at], y, acc);
                at += a.col_stride;
            }
            out[i * n + j].write(acc);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::linalg::general_mat_mul;
    use ndarray::{Array2, ArrayView2, ShapeBuilder};
    use rand::RngExt;

    use crate::rng::stream;

    fn random(len: usize, seed: u64) -> Vec<f32> {
        let mut rng = stream(seed, "gemm-test");
        (0..len).map(|_| rng.random_range(-2.0f32..2.0)).collect()
    }

    fn bits(values: &[f32]) -> Vec<u32> {
        values.iter().map(|v| v.to_bits()).collect()
    }

    /// `a b` by matrixmultiply (through ndarray), `a` `m x k` and `b` `k x n` given as
    /// row-major data, each optionally stored transposed.
    fn reference(a: ArrayView2<f32>, b: ArrayView2<f32>) -> Vec<f32> {
        let mut out = Array2::<f32>::zeros((a.nrows(), b.ncols()));
        general_mat_mul(1.0, &a, &b, 0.0, &mut out);
        out.into_raw_vec_and_offset().0
    }

    /// A `rows x cols` operand held in `data`, stored transposed (as `cols x rows`) when
    /// `transposed`: its view for [`matmul`] and for ndarray.
    fn operand(
        data: &[f32],
        rows: usize,
        cols: usize,
        transposed: bool,
    ) -> (Strided<'_>, ArrayView2<'_, f32>) {
        let (stored_rows, stored_cols) = if transposed {
            (cols, rows)
        } else {
            (rows, cols)
        };
        let view = ArrayView2::from_shape((stored_rows, stored_cols), data).unwrap();
        let strided = Strided::stored(data, stored_rows, stored_cols, transposed);
        (
            strided,
            if transposed {
                view.reversed_axes()
            } else {
                view
            },
        )
    }

    #[test]
    fn products_equal_matrixmultiply_bit_for_bit() {
        every_shape_equals_matrixmultiply(dispatch);
    }

    /// The portable loop, which `REAL_PORTABLE_KERNELS=1` forces (and aarch64 runs): the same
    /// bits as matrixmultiply, on every CPU.
    #[test]
    fn the_portable_loop_equals_matrixmultiply() {
        every_shape_equals_matrixmultiply(portable);
        real_results::stable::with_portable_kernels(true, || {
            every_shape_equals_matrixmultiply(dispatch)
        });
    }

    /// Every shape a Q-network product takes (forward, x's and W's gradients, 1 and 25
    /// inputs, widths 2, 25, 32, 64, batches 1, 32 and a round's 1280 rows), plain and
    /// transposed operands, by `kernel`: identical bits to matrixmultiply.
    fn every_shape_equals_matrixmultiply(kernel: Kernel) {
        let sizes = [1, 2, 3, 5, 8, 9, 16, 17, 25, 32, 33, 64];
        let mut seed = 0;
        let mut scratch = Vec::new();
        for &m in &sizes {
            for &k in &sizes {
                for &n in &sizes {
                    for (ta, tb) in [(false, false), (false, true), (true, false)] {
                        seed += 1;
                        let a_data = random(m * k, seed);
                        let b_data = random(k * n, seed + 10_000);
                        let (a, a_view) = operand(&a_data, m, k, ta);
                        let (b, b_view) = operand(&b_data, k, n, tb);
                        let mut out = vec![f32::NAN];
                        matmul_with(kernel, a, b, &mut out, &mut scratch);
                        assert_eq!(out.remove(0).to_bits(), f32::NAN.to_bits(), "appends");
                        assert_eq!(
                            bits(&out),
                            bits(&reference(a_view, b_view)),
                            "m {m} k {k} n {n} transposed a {ta} b {tb}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn large_row_counts_and_zeros_agree_too() {
        // A round's target forward (1280 rows), with exact zeros and negative zeros in the
        // input, as ReLU outputs and zero rewards produce.
        let (m, k, n) = (1280, 32, 32);
        let mut a_data = random(m * k, 1);
        for (i, v) in a_data.iter_mut().enumerate() {
            match i % 7 {
                0 => *v = 0.0,
                3 => *v = -0.0,
                _ => {}
            }
        }
        let b_data = random(k * n, 2);
        let mut out = Vec::new();
        matmul(
            Strided::row_major(&a_data, m, k),
            Strided::row_major(&b_data, k, n),
            &mut out,
            &mut Vec::new(),
        );
        let a_view = ArrayView2::from_shape((m, k), &a_data).unwrap();
        let b_view = ArrayView2::from_shape((k, n).strides((n, 1)), &b_data).unwrap();
        assert_eq!(bits(&out), bits(&reference(a_view, b_view)));
    }
}
