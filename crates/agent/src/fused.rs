//! Three Burn ops for the hot path: `lane_linear`, one layer (`x W + b`, then ReLU on hidden
//! layers), `lane_mlp`, a whole plain MLP whose parameters are one `[lanes, n]` tensor, and
//! `squared_td_loss`, a single Q-function's TD loss.
//!
//! Composed from tensor ops, a layer is three autodiff nodes (matmul, broadcast add, relu) and
//! the loss five (gather, sub, square, sum, div), each paying Burn's dispatch, graph and
//! gradient-map bookkeeping, which for this project's tiny tensors costs more than the
//! arithmetic. As a backend extension each is one node whose forward and backward call the
//! backend's kernels directly. `lane_mlp` goes one step further: the whole network is one
//! node on one parameter tensor, so autodiff registers one node and one gradient per network
//! and the optimizer makes one pass, where a node per layer and a tensor per weight and bias
//! paid that bookkeeping per layer and per tensor. On NdArray the element-wise steps are
//! single passes instead of allocating ops. Every step computes what the composed ops
//! compute, the same operations in the same order, so results are bit for bit those of the
//! composed ops (tested below): fusing changes the cost of a run, never its numbers.
//!
//! The file is long (about 900 lines) on purpose: each op's forward, backward and NdArray
//! kernels are written against one another and must agree bit for bit with the composed
//! ops. rustc partitions a crate into codegen units by module; kept in one module, the
//! inlining of the kernels into the autodiff nodes (this file's whole point) does not depend
//! on how the release build splits the crate.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::{FloatTensor, IndexingUpdateOp, IntTensor};
use burn::backend::{Autodiff, Backend, Dispatch, TensorMetadata};
use burn::tensor::{Slice, Tensor, TensorData};
use std::ops::Range;

#[allow(deprecated)] // NdArray is deprecated upstream but still the design's default backend.
mod extension {
    #[cfg(feature = "flex")]
    use burn::backend::Flex;
    use burn::backend::tensor::FloatTensor;
    use burn::backend::{Backend, NdArray, backend_extension};

    /// The three fused ops and their element-wise steps, each step defaulting to the
    /// backend's own ops; NdArray replaces the steps with single passes
    /// ([`super::ndarray_kernels`]). Autodiff overrides the three ops (one node each).
    #[cfg_attr(feature = "flex", backend_extension(NdArray, Flex, Autodiff))]
    #[cfg_attr(not(feature = "flex"), backend_extension(NdArray, Autodiff))]
    pub trait FusedBackend: Backend + super::FlatLayout {
        /// `x [lanes, rows, in] W [lanes, in, out] + b [lanes, 1, out]`, then ReLU if `relu`.
        fn lane_linear(
            x: FloatTensor<Self>,
            weight: FloatTensor<Self>,
            bias: FloatTensor<Self>,
            relu: bool,
        ) -> FloatTensor<Self> {
            Self::bias_activation(Self::lane_matmul(x, weight), bias, relu)
        }

        /// The plain MLP of layer sizes `sizes` (ReLU after every hidden layer) on
        /// `x [lanes, rows, sizes[0]]`, lane `k`'s parameters the row `k` of `params`
        /// `[lanes, n]`: W1, b1, W2, b2, ... as [`super::layer_blocks`] lays them out. Each
        /// layer is [`FusedBackend::lane_linear`] on its blocks of the row (autodiff makes
        /// the whole network one node).
        fn lane_mlp(
            x: FloatTensor<Self>,
            params: FloatTensor<Self>,
            sizes: Vec<usize>,
        ) -> FloatTensor<Self> {
            super::mlp_forward::<Self>(x, &params, &sizes, None)
        }

        /// `a b` lane by lane, `a [lanes, m, k]`, `b [lanes, k, n]`: a layer's product.
        fn lane_matmul(a: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
            Self::float_matmul(a, b)
        }

        /// `z + b` (b broadcast over the rows), then ReLU if `relu`.
        fn bias_activation(
            z: FloatTensor<Self>,
            bias: FloatTensor<Self>,
            relu: bool,
        ) -> FloatTensor<Self> {
            super::composed_bias_activation::<Self>(z, bias, relu)
        }

        /// `a b^T` lane by lane, `a [lanes, m, k]`, `b [lanes, n, k]`: x's gradient `grad W^T`.
        fn matmul_rhs_transposed(a: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
            Self::float_matmul(a, Self::float_transpose(b))
        }

        /// `a^T b` lane by lane, `a [lanes, k, m]`, `b [lanes, k, n]`: W's gradient `x^T grad`.
        fn matmul_lhs_transposed(a: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
            Self::float_matmul(Self::float_transpose(a), b)
        }

        /// ReLU's backward from its output: `grad` where `output > 0`, else 0.
        fn relu_mask(output: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self> {
            Self::relu_backward(output, grad)
        }

        /// `[lanes, rows, n] -> [lanes, 1, n]`: the bias gradient.
        fn sum_rows(grad: FloatTensor<Self>) -> FloatTensor<Self> {
            Self::float_sum_dim(grad, 1)
        }

        /// `sum over lanes and rows of (q[l, r, a_lr] - y[l, r])^2 / batch`: the TD loss of a
        /// single Q-function (autodiff makes it one node).
        fn squared_td_loss(
            q: FloatTensor<Self>,
            target: FloatTensor<Self>,
            actions: Vec<i64>,
            batch: usize,
        ) -> FloatTensor<Self> {
            let errors = Self::td_errors(q, target, actions);
            super::mean_square::<Self>(errors, batch)
        }

        /// `q[l, r, a_lr] - y[l, r]`: the `[lanes, rows, 1]` TD errors of the taken actions
        /// `actions` (`[lanes, rows]`).
        fn td_errors(
            q: FloatTensor<Self>,
            target: FloatTensor<Self>,
            actions: Vec<i64>,
        ) -> FloatTensor<Self> {
            super::composed_td_errors::<Self>(q, target, actions)
        }

        /// The gradient of `s * sum(e^2)` with respect to `q` for the TD errors `e` and the
        /// one-element `scale` s: `0 + (s e + s e)` on the taken action, 0 on the others, as
        /// the backward passes of gather, subtraction, square (`e * e`) and sum compute it.
        fn td_error_grad(
            errors: FloatTensor<Self>,
            scale: FloatTensor<Self>,
            actions: Vec<i64>,
            n_actions: usize,
        ) -> FloatTensor<Self> {
            super::composed_td_error_grad::<Self>(errors, scale, actions, n_actions)
        }

        /// Every lane's columns `start..start + rows * cols` of `t [lanes, n]`, as
        /// `[lanes, rows, cols]` in standard layout: one layer's weight or bias out of a flat
        /// MLP's parameters, one gradient step's TD targets out of a round's.
        fn lane_columns(
            t: FloatTensor<Self>,
            start: usize,
            rows: usize,
            cols: usize,
        ) -> FloatTensor<Self> {
            super::composed_lane_columns::<Self>(t, start, rows, cols)
        }

        /// `t` with a buffer of its own, so that reading it to the host moves the buffer out
        /// instead of copying: NdArray reads a tensor whose buffer is shared (say, with a
        /// module that still holds it) element by element, through ndarray's n-dimensional
        /// iterator, and a memcpy here is much cheaper. Elsewhere `t` as it is.
        fn unshared(t: FloatTensor<Self>) -> FloatTensor<Self> {
            t
        }
    }

    #[cfg(feature = "flex")]
    impl FusedBackend for Flex {}

    impl FusedBackend for NdArray {
        fn bias_activation(
            z: FloatTensor<Self>,
            bias: FloatTensor<Self>,
            relu: bool,
        ) -> FloatTensor<Self> {
            super::ndarray_kernels::bias_activation(z, bias, relu)
        }

        fn relu_mask(output: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self> {
            super::ndarray_kernels::relu_mask(output, grad)
        }

        fn lane_matmul(a: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
            super::ndarray_kernels::lane_matmul(a, b, false, false)
        }

        fn matmul_rhs_transposed(a: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
            super::ndarray_kernels::lane_matmul(a, b, false, true)
        }

        fn matmul_lhs_transposed(a: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
            super::ndarray_kernels::lane_matmul(a, b, true, false)
        }

        fn sum_rows(grad: FloatTensor<Self>) -> FloatTensor<Self> {
            super::ndarray_kernels::sum_rows(grad)
        }

        fn td_errors(
            q: FloatTensor<Self>,
            target: FloatTensor<Self>,
            actions: Vec<i64>,
        ) -> FloatTensor<Self> {
            super::ndarray_kernels::td_errors(q, target, &actions)
        }

        fn td_error_grad(
            errors: FloatTensor<Self>,
            scale: FloatTensor<Self>,
            actions: Vec<i64>,
            n_actions: usize,
        ) -> FloatTensor<Self> {
            super::ndarray_kernels::td_error_grad(errors, scale, &actions, n_actions)
        }

        fn lane_columns(
            t: FloatTensor<Self>,
            start: usize,
            rows: usize,
            cols: usize,
        ) -> FloatTensor<Self> {
            super::ndarray_kernels::lane_columns(t, start, rows, cols)
        }

        fn unshared(t: FloatTensor<Self>) -> FloatTensor<Self> {
            super::ndarray_kernels::unshared(t)
        }
    }
}
pub use extension::FusedBackend;

/// How [`FusedBackend::lane_mlp`] puts its layers' gradients back together: by the backend's
/// concatenation by default; on NdArray, whose concatenation appends element by element, by
/// one copy per lane's row. (Not a [`FusedBackend`] method: its argument is a list of
/// tensors, and the fused MLP calls it on the inner backend only.)
pub trait FlatLayout: Backend {
    /// The `[lanes, n_i]` tensors `parts` side by side, `[lanes, sum of n_i]`: the layers'
    /// gradients as one gradient of the flat parameters.
    fn cat_columns(parts: Vec<FloatTensor<Self>>) -> FloatTensor<Self> {
        Self::float_cat(parts, 1)
    }
}

#[allow(deprecated)] // NdArray is deprecated upstream but still the design's default backend.
impl FlatLayout for burn::backend::NdArray {
    fn cat_columns(parts: Vec<FloatTensor<Self>>) -> FloatTensor<Self> {
        ndarray_kernels::cat_columns(parts)
    }
}

#[cfg(feature = "flex")]
impl FlatLayout for burn::backend::Flex {}

/// [`FusedBackend::lane_columns`] by the backend's slice and reshape.
fn composed_lane_columns<B: Backend>(
    params: FloatTensor<B>,
    start: usize,
    rows: usize,
    cols: usize,
) -> FloatTensor<B> {
    let lanes = params.shape().as_slice()[0];
    let columns = Slice::from(start..start + rows * cols);
    let block = B::float_slice(params, &[Slice::from(0..lanes), columns]);
    B::float_reshape(block, [lanes, rows, cols].into())
}

// Autodiff and dispatch tensors never reach these: the fused MLP runs on the inner backend's
// tensors.
impl<B: Backend, C: CheckpointStrategy> FlatLayout for Autodiff<B, C> {}
impl FlatLayout for Dispatch {}

fn composed_bias_activation<B: Backend>(
    z: FloatTensor<B>,
    bias: FloatTensor<B>,
    relu: bool,
) -> FloatTensor<B> {
    let z = B::float_add(z, bias);
    if relu { B::relu(z) } else { z }
}

fn composed_td_errors<B: Backend>(
    q: FloatTensor<B>,
    target: FloatTensor<B>,
    actions: Vec<i64>,
) -> FloatTensor<B> {
    let taken = B::float_gather(2, q, action_indices::<B>(&target, actions));
    B::float_sub(taken, target)
}

fn composed_td_error_grad<B: Backend>(
    errors: FloatTensor<B>,
    scale: FloatTensor<B>,
    actions: Vec<i64>,
    n_actions: usize,
) -> FloatTensor<B> {
    let [lanes, rows, _] = dims::<B>(&errors);
    let (device, dtype) = (errors.device(), errors.dtype());
    let indices = action_indices::<B>(&errors, actions);
    let grad = doubled_scaled::<B>(errors, scale);
    let zeros = B::float_zeros([lanes, rows, n_actions].into(), &device, dtype.into());
    B::float_scatter(2, zeros, indices, grad, IndexingUpdateOp::Add)
}

/// `sum(e * e) / batch`.
fn mean_square<B: Backend>(errors: FloatTensor<B>, batch: usize) -> FloatTensor<B> {
    let squares = B::float_mul(errors.clone(), errors);
    B::float_div_scalar(B::float_sum(squares), (batch as f64).into())
}

/// `s e + s e` for the one-element `scale` s (broadcast): the square's backward, `s e` once
/// for each factor of `e * e`, summed.
fn doubled_scaled<B: Backend>(errors: FloatTensor<B>, scale: FloatTensor<B>) -> FloatTensor<B> {
    let half = B::float_mul(errors, B::float_reshape(scale, [1, 1, 1].into()));
    B::float_add(half.clone(), half)
}

/// `[d0, d1, d2]` of a 3-d tensor.
fn dims<B: Backend>(t: &FloatTensor<B>) -> [usize; 3] {
    t.shape()
        .as_slice()
        .try_into()
        .expect("the fused ops take 3-d tensors")
}

/// `actions` as the `[lanes, rows, 1]` index tensor of a `[lanes, rows, _]` tensor `like`.
fn action_indices<B: Backend>(like: &FloatTensor<B>, actions: Vec<i64>) -> IntTensor<B> {
    let [lanes, rows, _] = dims::<B>(like);
    B::int_from_data(TensorData::new(actions, [lanes, rows, 1]), &like.device())
}

/// Single passes over NdArray's f32 arrays, each computing exactly what the composed NdArray
/// ops compute (same operations on each element, in the same order), without their
/// temporaries: the broadcast add allocates, ReLU's backward builds a mask array,
/// `sum_axis` over the rows adds one whole row array at a time, and `matmul` copies a
/// transposed operand, then packs both for matrixmultiply ([`crate::gemm`] does neither).
#[allow(deprecated)]
mod ndarray_kernels {
    use burn::backend::NdArray;
    use burn::backend::ops::{ActivationOps, FloatTensorOps};
    use burn::backend::tensor::FloatTensor;
    use burn_ndarray::NdArrayTensor;
    use ndarray::{ArcArray, Array, IxDyn};

    use crate::gemm::{self, Strided};

    fn f32_array(t: NdArrayTensor) -> ArcArray<f32, IxDyn> {
        match t {
            NdArrayTensor::F32(storage) => storage.into_owned(),
            _ => unreachable!("Q-network tensors are f32"),
        }
    }

    /// `[lanes, rows, n]` of a standard-layout 3-d array.
    fn dims3(a: &ArcArray<f32, IxDyn>) -> Option<[usize; 3]> {
        match a.shape() {
            &[lanes, rows, n] if a.is_standard_layout() => Some([lanes, rows, n]),
            _ => None,
        }
    }

    pub fn bias_activation(
        z: FloatTensor<NdArray>,
        bias: FloatTensor<NdArray>,
        relu: bool,
    ) -> FloatTensor<NdArray> {
        let (mut z, bias) = (f32_array(z), f32_array(bias));
        let (Some([lanes, _, n]), Some(b_dims)) = (dims3(&z), dims3(&bias)) else {
            return super::composed_bias_activation::<NdArray>(z.into(), bias.into(), relu);
        };
        if b_dims != [lanes, 1, n] {
            return super::composed_bias_activation::<NdArray>(z.into(), bias.into(), relu);
        }
        let b = bias.as_slice().expect("standard layout");
        let out = z.as_slice_mut().expect("standard layout");
        add_bias(out, b, lanes, n, relu);
        z.into()
    }

    crate::widest::widest! {
        /// `out [lanes, rows, n] += b [lanes, 1, n]`, then NdArray's relu when `relu`.
        fn add_bias(out: &mut [f32], b: &[f32], lanes: usize, n: usize, relu: bool) {
            let per_lane = out.len() / lanes.max(1);
            for (block, b) in out
                .chunks_exact_mut(per_lane.max(1))
                .zip(b.chunks_exact(n.max(1)))
            {
                for row in block.chunks_exact_mut(n.max(1)) {
                    for (v, &bi) in row.iter_mut().zip(b) {
                        *v += bi;
                        // NdArray's relu: `x < 0` becomes 0; -0.0 and NaN stay.
                        if relu && *v < 0.0 {
                            *v = 0.0;
                        }
                    }
                }
            }
        }
    }

    /// `a b` lane by lane, `a` or `b` optionally transposed, by [`crate::gemm`]: the values
    /// of `float_matmul` (of the transposed tensor), without its copy of a transposed operand
    /// into standard layout or matrixmultiply's packing.
    pub fn lane_matmul(
        a: FloatTensor<NdArray>,
        b: FloatTensor<NdArray>,
        transpose_a: bool,
        transpose_b: bool,
    ) -> FloatTensor<NdArray> {
        let (a, b) = (f32_array(a), f32_array(b));
        let (Some([lanes, a_rows, a_cols]), Some([b_lanes, b_rows, b_cols])) =
            (dims3(&a), dims3(&b))
        else {
            return composed_matmul(a, b, transpose_a, transpose_b);
        };
        let (a_data, b_data) = (
            a.as_slice().expect("standard layout"),
            b.as_slice().expect("standard layout"),
        );
        let a0 = Strided::stored(a_data, a_rows, a_cols, transpose_a);
        let b0 = Strided::stored(b_data, b_rows, b_cols, transpose_b);
        if lanes != b_lanes || a0.cols != b0.rows {
            return composed_matmul(a, b, transpose_a, transpose_b);
        }
        let (m, n) = (a0.rows, b0.cols);
        let mut out = Vec::with_capacity(lanes * m * n);
        let mut scratch = Vec::new();
        let a_lanes = a_data.chunks_exact(a_rows * a_cols);
        let b_lanes = b_data.chunks_exact(b_rows * b_cols);
        for (a, b) in a_lanes.zip(b_lanes) {
            let (a, b) = (
                Strided::stored(a, a_rows, a_cols, transpose_a),
                Strided::stored(b, b_rows, b_cols, transpose_b),
            );
            gemm::matmul(a, b, &mut out, &mut scratch);
        }
        Array::from_shape_vec(IxDyn(&[lanes, m, n]), out)
            .expect("lanes * m * n values")
            .into_shared()
            .into()
    }

    /// NdArray's own `float_matmul` of the (transposed) operands.
    fn composed_matmul(
        a: ArcArray<f32, IxDyn>,
        b: ArcArray<f32, IxDyn>,
        transpose_a: bool,
        transpose_b: bool,
    ) -> FloatTensor<NdArray> {
        let t = |x: ArcArray<f32, IxDyn>, on: bool| match on {
            true => NdArray::float_transpose(x.into()),
            false => x.into(),
        };
        NdArray::float_matmul(t(a, transpose_a), t(b, transpose_b))
    }

    pub fn relu_mask(
        output: FloatTensor<NdArray>,
        grad: FloatTensor<NdArray>,
    ) -> FloatTensor<NdArray> {
        let (output, mut grad) = (f32_array(output), f32_array(grad));
        if output.shape() != grad.shape()
            || !output.is_standard_layout()
            || !grad.is_standard_layout()
        {
            return <NdArray as ActivationOps<NdArray>>::relu_backward(output.into(), grad.into());
        }
        let g = grad.as_slice_mut().expect("standard layout");
        mask_by_output(g, output.as_slice().expect("standard layout"));
        grad.into()
    }

    crate::widest::widest! {
        /// relu_backward: `g` becomes 0 where `output <= 0` (a select, so that the loop
        /// vectorises).
        fn mask_by_output(g: &mut [f32], output: &[f32]) {
            for (gi, &oi) in g.iter_mut().zip(output) {
                *gi = if oi <= 0.0 { 0.0 } else { *gi };
            }
        }
    }

    pub fn td_errors(
        q: FloatTensor<NdArray>,
        target: FloatTensor<NdArray>,
        actions: &[i64],
    ) -> FloatTensor<NdArray> {
        let (q, target) = (f32_array(q), f32_array(target));
        let Some([lanes, rows, n_actions]) = dims3(&q) else {
            return super::composed_td_errors::<NdArray>(q.into(), target.into(), actions.to_vec());
        };
        let q = q.as_slice().expect("standard layout");
        // The target may be a slice of a round's targets: read it in logical order.
        let errors: Vec<f32> = q
            .chunks_exact(n_actions)
            .zip(actions)
            .zip(target.iter())
            .map(|((q_row, &a), &y)| q_row[a as usize] - y)
            .collect();
        Array::from_shape_vec(IxDyn(&[lanes, rows, 1]), errors)
            .expect("one error per row")
            .into_shared()
            .into()
    }

    pub fn td_error_grad(
        errors: FloatTensor<NdArray>,
        scale: FloatTensor<NdArray>,
        actions: &[i64],
        n_actions: usize,
    ) -> FloatTensor<NdArray> {
        let (errors, scale) = (f32_array(errors), f32_array(scale));
        let (&[lanes, rows, 1], Some(&s)) = (errors.shape(), scale.iter().next()) else {
            return super::composed_td_error_grad::<NdArray>(
                errors.into(),
                scale.into(),
                actions.to_vec(),
                n_actions,
            );
        };
        let scale = s;
        let mut grad = vec![0.0f32; lanes * rows * n_actions];
        for ((g_row, &a), &e) in grad
            .chunks_exact_mut(n_actions)
            .zip(actions)
            .zip(errors.iter())
        {
            // `e * s` is `s * e`: multiplication commutes exactly.
            let half = e * scale;
            // A scatter-add into zeros: `0 + g`, which turns -0 into +0 as the op does.
            g_row[a as usize] = 0.0 + (half + half);
        }
        Array::from_shape_vec(IxDyn(&[lanes, rows, n_actions]), grad)
            .expect("lanes * rows * n_actions values")
            .into_shared()
            .into()
    }

    /// [`super::FusedBackend::lane_columns`] as one copy of each lane's columns, where the
    /// slice and reshape of the composed op copy element by element.
    pub fn lane_columns(
        params: FloatTensor<NdArray>,
        start: usize,
        rows: usize,
        cols: usize,
    ) -> FloatTensor<NdArray> {
        let params = f32_array(params);
        let (&[lanes, n], Some(data)) = (params.shape(), params.as_slice()) else {
            return super::composed_lane_columns::<NdArray>(params.into(), start, rows, cols);
        };
        let columns = start..start + rows * cols;
        let mut out = Vec::with_capacity(lanes * columns.len());
        for row in data.chunks_exact(n.max(1)).take(lanes) {
            out.extend_from_slice(&row[columns.clone()]);
        }
        Array::from_shape_vec(IxDyn(&[lanes, rows, cols]), out)
            .expect("lanes * rows * cols values")
            .into_shared()
            .into()
    }

    /// [`super::FusedBackend::unshared`]: one copy of the buffer if another handle shares it.
    pub fn unshared(t: FloatTensor<NdArray>) -> FloatTensor<NdArray> {
        let mut a = f32_array(t);
        if a.is_standard_layout() {
            // Copies the buffer only if it is shared.
            let _ = a.as_slice_mut();
        }
        a.into()
    }

    /// [`super::FlatLayout::cat_columns`] as one copy of each lane's row of each part,
    /// where ndarray's concatenation appends element by element.
    pub fn cat_columns(parts: Vec<FloatTensor<NdArray>>) -> FloatTensor<NdArray> {
        let parts: Vec<_> = parts.into_iter().map(f32_array).collect();
        let lanes = parts.first().map_or(0, |p| p.shape()[0]);
        let rows: Option<Vec<(&[f32], usize)>> = parts
            .iter()
            .map(|p| match (p.shape(), p.as_slice()) {
                (&[l, n], Some(data)) if l == lanes => Some((data, n)),
                _ => None,
            })
            .collect();
        let Some(rows) = rows else {
            let parts = parts.into_iter().map(Into::into).collect();
            return <NdArray as FloatTensorOps<NdArray>>::float_cat(parts, 1);
        };
        let width: usize = rows.iter().map(|&(_, n)| n).sum();
        let mut out = Vec::with_capacity(lanes * width);
        for lane in 0..lanes {
            for &(data, n) in &rows {
                out.extend_from_slice(&data[lane * n..(lane + 1) * n]);
            }
        }
        Array::from_shape_vec(IxDyn(&[lanes, width]), out)
            .expect("lanes * width values")
            .into_shared()
            .into()
    }

    pub fn sum_rows(grad: FloatTensor<NdArray>) -> FloatTensor<NdArray> {
        let grad = f32_array(grad);
        // With one column, ndarray sums the rows as a lane (a different order): leave it.
        let Some([lanes, rows, n]) = dims3(&grad).filter(|d| d[2] > 1) else {
            return <NdArray as FloatTensorOps<NdArray>>::float_sum_dim(grad.into(), 1);
        };
        let g = grad.as_slice().expect("standard layout");
        let mut out = vec![0.0f32; lanes * n];
        add_rows(&mut out, g, rows, n);
        Array::from_shape_vec(IxDyn(&[lanes, 1, n]), out)
            .expect("lanes * n values")
            .into_shared()
            .into()
    }

    crate::widest::widest! {
        /// `out [lanes, n] += sum of g's rows [lanes, rows, n]`, each column's rows added in
        /// order from zero, as `sum_axis` does (vectorised across columns only).
        fn add_rows(out: &mut [f32], g: &[f32], rows: usize, n: usize) {
            for (acc, block) in out.chunks_exact_mut(n).zip(g.chunks_exact(rows * n)) {
                for row in block.chunks_exact(n) {
                    for (a, &x) in acc.iter_mut().zip(row) {
                        *a += x;
                    }
                }
            }
        }
    }
}

/// Where one layer's parameters lie in a lane's row of a flat MLP's parameters: the weight
/// `[fan_in, fan_out]` row-major from `offset`, then the bias `[fan_out]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerBlock {
    pub fan_in: usize,
    pub fan_out: usize,
    pub offset: usize,
}

impl LayerBlock {
    pub fn weight(&self) -> Range<usize> {
        self.offset..self.offset + self.fan_in * self.fan_out
    }

    pub fn bias(&self) -> Range<usize> {
        let start = self.weight().end;
        start..start + self.fan_out
    }
}

/// The blocks of the layers of sizes `[input, hidden..., outputs]`, in order, one after
/// another: the last one's bias ends at the row's length.
pub fn layer_blocks(sizes: &[usize]) -> Vec<LayerBlock> {
    let mut offset = 0;
    sizes
        .windows(2)
        .map(|pair| {
            let block = LayerBlock {
                fan_in: pair[0],
                fan_out: pair[1],
                offset,
            };
            offset = block.bias().end;
            block
        })
        .collect()
}

/// The length of a lane's row of parameters laid out in `blocks`.
pub fn row_len(blocks: &[LayerBlock]) -> usize {
    blocks.last().map_or(0, |block| block.bias().end)
}

/// The MLP forward pass of [`FusedBackend::lane_mlp`], layer by layer; with `saved`, each
/// layer's input and weight block are kept for the backward pass.
fn mlp_forward<B: FusedBackend>(
    mut x: FloatTensor<B>,
    params: &FloatTensor<B>,
    sizes: &[usize],
    mut saved: Option<&mut LaneMlpState<B>>,
) -> FloatTensor<B> {
    let blocks = layer_blocks(sizes);
    let hidden = blocks.len().saturating_sub(1);
    for (idx, block) in blocks.iter().enumerate() {
        let weight = B::lane_columns(params.clone(), block.offset, block.fan_in, block.fan_out);
        let bias = B::lane_columns(params.clone(), block.bias().start, 1, block.fan_out);
        if let Some(saved) = saved.as_deref_mut() {
            saved.inputs.push(x.clone());
            saved.weights.push(weight.clone());
        }
        x = B::lane_linear(x, weight, bias, idx < hidden);
    }
    x
}

/// The backward pass of the fused MLP: every layer's gradients exactly as a chain of
/// [`LaneLinearGrad`] computes them, written into one `[lanes, n]` gradient of the flat
/// parameters.
#[derive(Debug)]
struct LaneMlpGrad {
    sizes: Vec<usize>,
}

#[derive(Debug, Clone)]
struct LaneMlpState<B: Backend> {
    /// Each layer's input: `x`, then the hidden layers' ReLU outputs.
    inputs: Vec<FloatTensor<B>>,
    /// Each layer's weight block `[lanes, in, out]`, as the forward pass cut it out.
    weights: Vec<FloatTensor<B>>,
}

impl<B: FusedBackend> Backward<B, 2> for LaneMlpGrad {
    type State = LaneMlpState<B>;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [x_node, params_node] = ops.parents;
        let LaneMlpState { inputs, weights } = ops.state;
        let lanes = inputs[0].shape().as_slice()[0];
        let blocks = layer_blocks(&self.sizes);
        let hidden = blocks.len().saturating_sub(1);
        // Last layer first, each bias before its weight; reversed at the end into row order.
        let mut param_grads = Vec::with_capacity(2 * blocks.len());
        // The gradient of the current layer's output, then (when needed) of its input.
        let mut grad = Some(grads.consume::<B>(&ops.node));
        for (idx, block) in blocks.iter().enumerate().rev() {
            let Some(mut layer_grad) = grad.take() else {
                break;
            };
            // A fused layer's order: relu's backward, the bias, x's gradient, W's.
            if idx < hidden {
                layer_grad = B::relu_mask(inputs[idx + 1].clone(), layer_grad);
            }
            if params_node.is_some() {
                let bias = B::sum_rows(layer_grad.clone());
                param_grads.push(B::float_reshape(bias, [lanes, block.fan_out].into()));
            }
            if idx > 0 || x_node.is_some() {
                let weight = weights[idx].clone();
                grad = Some(B::matmul_rhs_transposed(layer_grad.clone(), weight));
            }
            if params_node.is_some() {
                let weight = B::matmul_lhs_transposed(inputs[idx].clone(), layer_grad);
                let len = block.fan_in * block.fan_out;
                param_grads.push(B::float_reshape(weight, [lanes, len].into()));
            }
        }
        if let (Some(node), Some(grad_x)) = (x_node, grad) {
            grads.register::<B>(node.id, grad_x);
        }
        if let Some(node) = params_node {
            param_grads.reverse();
            grads.register::<B>(node.id, B::cat_columns(param_grads));
        }
    }
}

/// The backward pass of one fused layer; its state holds what the gradients need: `x` (for
/// W's gradient), `W` (for x's) and, after a ReLU, the output (for its mask).
#[derive(Debug)]
struct LaneLinearGrad;

#[derive(Debug, Clone)]
struct LaneLinearState<B: Backend> {
    x: Option<FloatTensor<B>>,
    weight: Option<FloatTensor<B>>,
    activated: Option<FloatTensor<B>>,
}

impl<B: FusedBackend> Backward<B, 3> for LaneLinearGrad {
    type State = LaneLinearState<B>;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [x_node, weight_node, bias_node] = ops.parents;
        let mut grad = grads.consume::<B>(&ops.node);
        let state = ops.state;
        // The composed layer's order: relu's backward, then the add's (the bias sums the
        // broadcast rows), then the matmul's.
        if let Some(output) = state.activated {
            grad = B::relu_mask(output, grad);
        }
        if let Some(node) = bias_node {
            grads.register::<B>(node.id, B::sum_rows(grad.clone()));
        }
        if let Some(node) = x_node {
            let weight = state.weight.expect("saved when x is tracked");
            let grad_x = B::matmul_rhs_transposed(grad.clone(), weight);
            grads.register::<B>(node.id, grad_x);
        }
        if let Some(node) = weight_node {
            let x = state.x.expect("saved when the weight is tracked");
            grads.register::<B>(node.id, B::matmul_lhs_transposed(x, grad));
        }
    }
}

impl<B: Backend + FusedBackend, C: CheckpointStrategy> FusedBackend for Autodiff<B, C> {
    fn lane_linear(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        relu: bool,
    ) -> FloatTensor<Self> {
        let (x_tracked, weight_tracked) = (x.is_tracked(), weight.is_tracked());
        match LaneLinearGrad
            .prepare::<C>([x.node(), weight.node(), bias.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (x, weight, bias) = (x.into_primitive(), weight.into_primitive(), bias);
                let z = B::lane_matmul(x.clone(), weight.clone());
                let out = B::bias_activation(z, bias.into_primitive(), relu);
                let state = LaneLinearState {
                    x: weight_tracked.then_some(x),
                    weight: x_tracked.then_some(weight),
                    activated: relu.then(|| out.clone()),
                };
                prep.finish(state, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::lane_linear(
                x.into_primitive(),
                weight.into_primitive(),
                bias.into_primitive(),
                relu,
            )),
        }
    }

    fn lane_mlp(
        x: FloatTensor<Self>,
        params: FloatTensor<Self>,
        sizes: Vec<usize>,
    ) -> FloatTensor<Self> {
        let grad = LaneMlpGrad {
            sizes: sizes.clone(),
        };
        match grad
            .prepare::<C>([x.node(), params.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let mut saved = LaneMlpState {
                    inputs: Vec::with_capacity(sizes.len()),
                    weights: Vec::with_capacity(sizes.len()),
                };
                let params = params.into_primitive();
                let out = mlp_forward::<B>(x.into_primitive(), &params, &sizes, Some(&mut saved));
                prep.finish(saved, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::lane_mlp(
                x.into_primitive(),
                params.into_primitive(),
                sizes,
            )),
        }
    }

    fn squared_td_loss(
        q: FloatTensor<Self>,
        target: FloatTensor<Self>,
        actions: Vec<i64>,
        batch: usize,
    ) -> FloatTensor<Self> {
        let n_actions = dims::<B>(q.primitive())[2];
        let prep = SquaredTdLossGrad { batch }
            .prepare::<C>([q.node(), target.node()])
            .compute_bound()
            .stateful();
        let errors = B::td_errors(q.into_primitive(), target.into_primitive(), actions.clone());
        let loss = mean_square::<B>(errors.clone(), batch);
        match prep {
            OpsKind::Tracked(prep) => prep.finish((errors, actions, n_actions), loss),
            OpsKind::UnTracked(prep) => prep.finish(loss),
        }
    }
}

/// The backward pass of the fused TD loss; its state is the TD errors, the taken actions and
/// the number of actions.
#[derive(Debug)]
struct SquaredTdLossGrad {
    batch: usize,
}

impl<B: FusedBackend> Backward<B, 2> for SquaredTdLossGrad {
    type State = (FloatTensor<B>, Vec<i64>, usize);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [q_node, target_node] = ops.parents;
        let (errors, actions, n_actions) = ops.state;
        // The division's backward: the incoming gradient times `1 / batch` in f32.
        let incoming = grads.consume::<B>(&ops.node);
        let scale = B::float_mul_scalar(incoming, (1.0 / self.batch as f32).into());
        if let Some(node) = target_node {
            // The subtraction's backward negates the error's gradient for `y`.
            let grad = doubled_scaled::<B>(errors.clone(), scale.clone());
            grads.register::<B>(node.id, B::float_neg(grad));
        }
        if let Some(node) = q_node {
            grads.register::<B>(node.id, B::td_error_grad(errors, scale, actions, n_actions));
        }
    }
}

/// `x W + b`, then ReLU if `relu`, as one op on any of the project's backends.
pub fn lane_linear(x: Tensor<3>, weight: Tensor<3>, bias: Tensor<3>, relu: bool) -> Tensor<3> {
    Tensor::from_dispatch(<Dispatch as FusedBackend>::lane_linear(
        x.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
        relu,
    ))
}

/// The plain MLP of layer sizes `sizes` on `x [lanes, rows, sizes[0]]`, lane `k`'s
/// parameters row `k` of `params [lanes, n]` (laid out by [`layer_blocks`]), as one op.
pub fn lane_mlp(x: Tensor<3>, params: Tensor<2>, sizes: &[usize]) -> Tensor<3> {
    Tensor::from_dispatch(<Dispatch as FusedBackend>::lane_mlp(
        x.into_dispatch(),
        params.into_dispatch(),
        sizes.to_vec(),
    ))
}

/// [`FusedBackend::lane_columns`] on any of the project's backends.
pub fn lane_columns(t: Tensor<2>, start: usize, rows: usize, cols: usize) -> Tensor<3> {
    Tensor::from_dispatch(<Dispatch as FusedBackend>::lane_columns(
        t.into_dispatch(),
        start,
        rows,
        cols,
    ))
}

/// The f32 values of `t`, moved out of its buffer where it can be (see
/// [`FusedBackend::unshared`]).
pub fn into_f32_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    Tensor::<D>::from_dispatch(<Dispatch as FusedBackend>::unshared(t.into_dispatch()))
        .into_data()
        .try_into_vec::<f32>()
        .expect("float tensors of this project are f32")
}

/// `sum over lanes and rows of (q[l, r, a_lr] - y[l, r])^2 / batch` for Q-values `q`
/// `[lanes, rows, actions]`, targets `target` `[lanes, rows, 1]` and the taken `actions`
/// `[lanes, rows]`, as one op.
pub fn squared_td_loss(
    q: Tensor<3>,
    target: Tensor<3>,
    actions: Vec<i64>,
    batch: usize,
) -> Tensor<1> {
    Tensor::from_dispatch(<Dispatch as FusedBackend>::squared_td_loss(
        q.into_dispatch(),
        target.into_dispatch(),
        actions,
        batch,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::activation::relu;
    use burn::tensor::{Device, Gradients as TensorGrads, TensorData};
    use rand::RngExt;

    use crate::BackendKind;
    use crate::rng::stream;

    fn random(shape: [usize; 3], device: &Device, seed: u64) -> Tensor<3> {
        let mut rng = stream(seed, "fused-test");
        let n = shape.iter().product();
        let values: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        Tensor::from_data(TensorData::new(values, shape), device)
    }

    fn bits(t: Tensor<3>) -> Vec<u32> {
        t.into_data()
            .try_to_vec::<f32>()
            .unwrap()
            .iter()
            .map(|v| v.to_bits())
            .collect()
    }

    /// Two layers with the fused op and with composed ops, on a loss that weights every
    /// output differently: the outputs and every gradient agree bit for bit.
    fn matches_composed(device: Device, x_tracked: bool) {
        let (lanes, rows, input, hidden, out) = (2, 5, 3, 4, 2);
        let x = random([lanes, rows, input], &device, 1);
        let w1 = random([lanes, input, hidden], &device, 2).require_grad();
        let b1 = random([lanes, 1, hidden], &device, 3).require_grad();
        let w2 = random([lanes, hidden, out], &device, 4).require_grad();
        let b2 = random([lanes, 1, out], &device, 5).require_grad();
        let weights = random([lanes, rows, out], &device, 6);
        let x = if x_tracked { x.require_grad() } else { x };

        let fused = lane_linear(
            lane_linear(x.clone(), w1.clone(), b1.clone(), true),
            w2.clone(),
            b2.clone(),
            false,
        );
        let composed =
            relu(x.clone().matmul(w1.clone()) + b1.clone()).matmul(w2.clone()) + b2.clone();
        assert_eq!(bits(fused.clone()), bits(composed.clone()));

        let fused_grads = (fused * weights.clone()).sum().backward();
        let composed_grads = (composed * weights).sum().backward();
        let mut tracked = vec![&w1, &b1, &w2, &b2];
        if x_tracked {
            tracked.push(&x);
        }
        assert_same_grads(&fused_grads, &composed_grads, &tracked);
    }

    /// Every tensor's gradient agrees bit for bit between the two backward passes.
    fn assert_same_grads(fused: &TensorGrads, composed: &TensorGrads, tensors: &[&Tensor<3>]) {
        for t in tensors {
            let f = t.grad(fused).expect("fused gradient");
            let c = t.grad(composed).expect("composed gradient");
            assert_eq!(bits(f), bits(c));
        }
    }

    /// `check` on every built backend's autodiff device, with its flag off and on.
    fn on_every_backend(check: fn(Device, bool)) {
        for &backend in BackendKind::BUILT {
            for flag in [false, true] {
                check(backend.autodiff_device().unwrap(), flag);
            }
        }
    }

    #[test]
    fn fused_layers_equal_composed_layers_bit_for_bit() {
        on_every_backend(matches_composed);
    }

    /// The fused TD loss against `(q.gather(2, a) - y).square().sum() / batch`: the loss
    /// and the gradients of `q` and (when tracked) `y` agree bit for bit, also scaled.
    fn loss_matches_composed(device: Device, target_tracked: bool) {
        let (lanes, rows, n_actions) = (2, 7, 3);
        let q = random([lanes, rows, n_actions], &device, 10).require_grad();
        let target = random([lanes, rows, 1], &device, 11);
        let target = if target_tracked {
            target.require_grad()
        } else {
            target
        };
        let mut rng = stream(12, "fused-test");
        let actions: Vec<i64> = (0..lanes * rows)
            .map(|_| rng.random_range(0..n_actions as i64))
            .collect();
        let fused = squared_td_loss(q.clone(), target.clone(), actions.clone(), rows);
        let indices = Tensor::<3, burn::tensor::Int>::from_data(
            TensorData::new(actions, [lanes, rows, 1]),
            &device,
        );
        let composed = (q.clone().gather(2, indices) - target.clone())
            .square()
            .sum()
            .div_scalar(rows as f64);
        let as_bits = |t: Tensor<1>| t.into_data().try_to_vec::<f32>().unwrap()[0].to_bits();
        assert_eq!(as_bits(fused.clone()), as_bits(composed.clone()));

        // Scaled by 3, so the incoming gradient is not 1.
        let fused_grads = fused.mul_scalar(3.0).backward();
        let composed_grads = composed.mul_scalar(3.0).backward();
        let mut tracked = vec![&q];
        if target_tracked {
            tracked.push(&target);
        }
        assert_same_grads(&fused_grads, &composed_grads, &tracked);
    }

    #[test]
    fn fused_td_loss_equals_composed_loss_bit_for_bit() {
        on_every_backend(loss_matches_composed);
    }

    /// The fused MLP against the same layers as separate tensors, each a fused layer (the
    /// chain of [`LaneLinearGrad`] nodes), on a loss weighting every output differently: the
    /// outputs and every gradient (the flat one split back into its blocks) agree bit for
    /// bit, and so do the untracked outputs.
    fn mlp_matches_layers(device: Device, lanes: usize, hidden: &[usize]) {
        let rows = 5;
        let mut sizes = vec![3];
        sizes.extend(hidden);
        sizes.push(2);
        let blocks = layer_blocks(&sizes);
        let layers: Vec<(Tensor<3>, Tensor<3>)> = blocks
            .iter()
            .enumerate()
            .map(|(idx, block)| {
                let seed = 20 + 2 * idx as u64;
                let w = random([lanes, block.fan_in, block.fan_out], &device, seed);
                let b = random([lanes, 1, block.fan_out], &device, seed + 1);
                (w.require_grad(), b.require_grad())
            })
            .collect();
        let row_blocks = |w: &Tensor<3>, b: &Tensor<3>| {
            let len = w.dims()[1] * w.dims()[2];
            [
                w.clone().reshape([lanes, len]),
                b.clone().reshape([lanes, b.dims()[2]]),
            ]
        };
        let flat_values = Tensor::cat(
            layers.iter().flat_map(|(w, b)| row_blocks(w, b)).collect(),
            1,
        );
        let flat = Tensor::<2>::from_data(flat_values.into_data(), &device).require_grad();
        let x = random([lanes, rows, sizes[0]], &device, 19);
        let weights = random([lanes, rows, 2], &device, 18);

        let fused = lane_mlp(x.clone(), flat.clone(), &sizes);
        let mut layered = x.clone();
        for (idx, (w, b)) in layers.iter().enumerate() {
            layered = lane_linear(layered, w.clone(), b.clone(), idx + 1 < layers.len());
        }
        assert_eq!(bits(fused.clone()), bits(layered.clone()));
        let untracked = lane_mlp(x, flat.clone().detach(), &sizes);
        assert_eq!(bits(untracked), bits(layered.clone()));

        let fused_grads = (fused * weights.clone()).sum().backward();
        let layered_grads = (layered * weights).sum().backward();
        let flat_grad = flat.grad(&fused_grads).expect("flat gradient");
        for ((w, b), block) in layers.iter().zip(&blocks) {
            for (t, range) in [(w, block.weight()), (b, block.bias())] {
                let part = flat_grad.clone().slice([0..lanes, range]).reshape(t.dims());
                let layered = t.grad(&layered_grads).expect("layer gradient");
                assert_eq!(bits(part), bits(layered));
            }
        }
    }

    #[test]
    fn the_fused_mlp_equals_its_layers_bit_for_bit() {
        for &backend in BackendKind::BUILT {
            for lanes in [1, 3] {
                for hidden in [&[4][..], &[4, 6]] {
                    mlp_matches_layers(backend.autodiff_device().unwrap(), lanes, hidden);
                }
            }
        }
    }

    #[test]
    fn fused_layers_run_without_autodiff() {
        #[allow(deprecated)]
        let device = Device::ndarray();
        let x = random([1, 3, 2], &device, 7);
        let w = random([1, 2, 2], &device, 8);
        let b = random([1, 1, 2], &device, 9);
        let composed = relu(x.clone().matmul(w.clone()) + b.clone());
        assert_eq!(bits(lane_linear(x, w, b, true)), bits(composed));
    }
}
