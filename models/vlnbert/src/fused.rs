//! Linear layers, layer norm, softmax and dropout as single autodiff operations on libtorch.
//!
//! burn 0.22.1's autodiff backend has no layer-norm, softmax or dropout operation of its own: it
//! records them as the primitives their default implementations are made of (layer norm: mean,
//! subtraction, product, mean, square root, division, product, sum; softmax: max, subtraction,
//! exponential, sum, division; dropout: a Bernoulli draw and two products), each with its own
//! backward. PyTorch runs each as one kernel forward and one backward. On a training device of
//! libtorch (`Autodiff<LibTorch>`) the functions here do the same: the forward is ATen's
//! (`native_layer_norm` and `_softmax`, the kernels `torch.nn.LayerNorm` and `torch.softmax`
//! run), the backward one pass (`_softmax_backward_data`, and for layer norm, whose backward tch
//! does not bind, one pass over each row written out below); dropout is one product with a
//! scaled mask forward and backward, the mask drawn as `dropout_mask` describes on the
//! CPU and by `native_dropout` elsewhere. Every other device, dtype or autodiff mode
//! takes burn's composition unchanged, so flex numbers do not move.
//!
//! A linear layer's weight is used at every navigation step of a rollout, so its gradient is a
//! sum of one `xᵀ·dy` per use. Autograd (PyTorch's, and burn's) computes each product into a
//! new tensor and adds it to the running sum — a second full pass over a weight-sized tensor
//! per use, as long as the product itself when the rows are few. Here each product is
//! accumulated into the running sum by the GEMM itself (`addmm_`, β = 1), and the input
//! gradient the same way; the forward is one `addmm` (bias fused), as `F.linear`.

use burn::nn::{Dropout, Linear};
use burn::tensor::{Distribution, Tensor};

/// Whether `x` takes the single-operation path (an f32 tensor on a libtorch training device).
#[cfg(feature = "tch")]
pub fn is_fused<const D: usize>(x: &Tensor<D>) -> bool {
    libtorch::primitive(x).is_some()
}

/// Whether `x` takes the single-operation path (never without feature `tch`).
#[cfg(not(feature = "tch"))]
pub fn is_fused<const D: usize>(_x: &Tensor<D>) -> bool {
    false
}

/// `layer.forward(x)` (`x · W + b`, burn's `[d_in, d_out]` weight layout).
pub fn linear<const D: usize>(layer: &Linear, x: Tensor<D>) -> Tensor<D> {
    #[cfg(feature = "tch")]
    if let Some(y) = libtorch::linear(
        &x,
        &layer.weight.val(),
        layer.bias.as_ref().map(|b| b.val()).as_ref(),
    ) {
        return y;
    }
    layer.forward(x)
}

/// `burn::tensor::module::linear(x, weight, bias)` for a weight that is not a [`Linear`].
pub fn linear_tensor<const D: usize>(
    x: Tensor<D>,
    weight: Tensor<2>,
    bias: Option<Tensor<1>>,
) -> Tensor<D> {
    #[cfg(feature = "tch")]
    if let Some(y) = libtorch::linear(&x, &weight, bias.as_ref()) {
        return y;
    }
    burn::tensor::module::linear(x, weight, bias)
}

/// `F.layer_norm(x, [d], gamma, beta, eps)` over the last dimension.
pub fn layer_norm<const D: usize>(
    x: Tensor<D>,
    gamma: Tensor<1>,
    beta: Option<Tensor<1>>,
    eps: f64,
) -> Tensor<D> {
    #[cfg(feature = "tch")]
    if let Some(y) = libtorch::layer_norm(&x, &gamma, beta.as_ref(), eps) {
        return y;
    }
    burn::tensor::module::layer_norm(x, gamma, beta, eps)
}

/// `torch.softmax(x, dim)`.
pub fn softmax<const D: usize>(x: Tensor<D>, dim: usize) -> Tensor<D> {
    #[cfg(feature = "tch")]
    if let Some(y) = libtorch::softmax(&x, dim) {
        return y;
    }
    burn::tensor::activation::softmax(x, dim)
}

/// `nn.Dropout(p)(x)`: active only in training mode on an autodiff device (burn's rule).
pub fn dropout<const D: usize>(layer: &Dropout, x: Tensor<D>) -> Tensor<D> {
    if !layer.training.is_enabled() || !x.device().is_autodiff() || layer.prob == 0.0 {
        return x;
    }
    #[cfg(feature = "tch")]
    if let Some(y) = libtorch::dropout(&x, layer.prob) {
        return y;
    }
    let keep = 1.0 - layer.prob;
    let mask = x.random_like(Distribution::Bernoulli(keep));
    (x * mask) * (1.0 / keep)
}

// burn marks its libtorch backend deprecated; it is the one this project trains on
#[cfg(feature = "tch")]
#[allow(deprecated)]
mod libtorch {
    use burn::backend::autodiff::NodeId;
    use burn::backend::autodiff::checkpoint::base::Checkpointer;
    use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
    use burn::backend::autodiff::grads::Gradients;
    use burn::backend::autodiff::ops::{Backward, Ops, OpsKind, unary};
    use burn::backend::libtorch::TchTensor;
    use burn::backend::{Autodiff, LibTorch};
    use burn::tensor::Tensor;

    type Ad = Autodiff<LibTorch, NoCheckpointing>;
    type AdTensor = <Ad as burn_backend::BackendTypes>::FloatTensorPrimitive;

    /// The autodiff libtorch primitive of an f32 tensor, or `None` on any other device.
    pub(super) fn primitive<const D: usize>(t: &Tensor<D>) -> Option<AdTensor> {
        let p = t.clone().try_into_primitive::<Ad>().ok()?;
        (p.primitive().tensor.kind() == tch::Kind::Float).then_some(p)
    }

    fn wrap<const D: usize>(t: AdTensor) -> Tensor<D> {
        Tensor::from_primitive::<Ad>(t)
    }

    /// Adds `a · b` (2-D operands) to the gradient of `target` (shaped `shape`): into the
    /// registered sum by the GEMM when nobody else holds it (`addmm_`), else as a new tensor.
    fn add_product(
        grads: &mut Gradients,
        target: &AdTensor,
        id: NodeId,
        a: &tch::Tensor,
        b: &tch::Tensor,
        shape: &[i64],
    ) {
        let rows_cols = [a.size()[0], b.size()[1]];
        let sum = match grads.remove::<LibTorch>(target) {
            Some(acc)
                if acc.can_mut()
                    && acc.tensor.is_contiguous()
                    && acc.tensor.size() == shape
                    && acc.tensor.kind() == tch::Kind::Float =>
            {
                let _ = acc.tensor.view(rows_cols).addmm_(a, b);
                acc
            }
            Some(acc) => TchTensor::new(acc.tensor.reshape(rows_cols).addmm(a, b).reshape(shape)),
            None => TchTensor::new(a.mm(b).reshape(shape)),
        };
        grads.register::<LibTorch>(id, sum);
    }

    /// Input and weight of one linear use.
    type LinearState = (AdTensor, AdTensor);

    /// `dx = dy · Wᵀ`, `dW = xᵀ · dy`, `db = Σ_rows dy`.
    fn linear_backward(
        (x, w): LinearState,
        [px, pw, pb]: [Option<NodeId>; 3],
        dy: TchTensor,
        grads: &mut Gradients,
    ) {
        let (xt, wt) = (&x.primitive().tensor, &w.primitive().tensor);
        let (d_in, d_out) = (wt.size()[0], wt.size()[1]);
        let dy2 = dy.tensor.reshape([-1, d_out]);
        if let Some(p) = px {
            add_product(grads, &x, p, &dy2, &wt.tr(), &xt.size());
        }
        if let Some(p) = pw {
            let x2 = xt.reshape([-1, d_in]);
            add_product(grads, &w, p, &x2.tr(), &dy2, &[d_in, d_out]);
        }
        if let Some(p) = pb {
            let db = dy2.sum_dim_intlist([0].as_slice(), false, tch::Kind::Float);
            grads.register::<LibTorch>(p, TchTensor::new(db));
        }
    }

    #[derive(Debug)]
    struct LinearBackward;

    impl Backward<LibTorch, 3> for LinearBackward {
        type State = LinearState;

        fn backward(
            self,
            ops: Ops<Self::State, 3>,
            grads: &mut Gradients,
            _checkpointer: &mut Checkpointer,
        ) {
            let dy = grads.consume::<LibTorch>(&ops.node);
            let [px, pw, pb] = ops.parents.map(|p| p.map(|p| p.id));
            linear_backward(ops.state, [px, pw, pb], dy, grads);
        }
    }

    #[derive(Debug)]
    struct LinearNoBiasBackward;

    impl Backward<LibTorch, 2> for LinearNoBiasBackward {
        type State = LinearState;

        fn backward(
            self,
            ops: Ops<Self::State, 2>,
            grads: &mut Gradients,
            _checkpointer: &mut Checkpointer,
        ) {
            let dy = grads.consume::<LibTorch>(&ops.node);
            let [px, pw] = ops.parents.map(|p| p.map(|p| p.id));
            linear_backward(ops.state, [px, pw, None], dy, grads);
        }
    }

    pub(super) fn linear<const D: usize>(
        x: &Tensor<D>,
        weight: &Tensor<2>,
        bias: Option<&Tensor<1>>,
    ) -> Option<Tensor<D>> {
        let (x, w) = (primitive(x)?, primitive(weight)?);
        let b = match bias {
            Some(b) => Some(primitive(b)?),
            None => None,
        };
        let (xt, wt) = (&x.primitive().tensor, &w.primitive().tensor);
        let mut size = xt.size();
        let (d_in, d_out) = (wt.size()[0], wt.size()[1]);
        // a shape mismatch goes to burn, whose error names it
        if size.last() != Some(&d_in)
            || b.as_ref()
                .is_some_and(|b| b.primitive().tensor.size() != [d_out])
        {
            return None;
        }
        let x2 = xt.reshape([-1, d_in]);
        let y2 = match &b {
            Some(b) => b.primitive().tensor.addmm(&x2, wt),
            None => x2.mm(wt),
        };
        *size.last_mut()? = d_out;
        let out = TchTensor::new(y2.reshape(size.as_slice()));
        let state = || (x.clone(), w.clone());
        let out = match &b {
            Some(b) => match LinearBackward
                .prepare::<NoCheckpointing>([x.node(), w.node(), b.node()])
                .compute_bound()
                .stateful()
            {
                OpsKind::Tracked(prep) => prep.finish(state(), out),
                OpsKind::UnTracked(prep) => prep.finish(out),
            },
            None => match LinearNoBiasBackward
                .prepare::<NoCheckpointing>([x.node(), w.node()])
                .compute_bound()
                .stateful()
            {
                OpsKind::Tracked(prep) => prep.finish(state(), out),
                OpsKind::UnTracked(prep) => prep.finish(out),
            },
        };
        Some(wrap(out))
    }

    #[derive(Debug)]
    struct LayerNormBackward;

    /// Input, per-row mean and 1/σ (`native_layer_norm`'s), gamma.
    type LayerNormState = (TchTensor, TchTensor, TchTensor, TchTensor);

    impl Backward<LibTorch, 3> for LayerNormBackward {
        type State = LayerNormState;

        fn backward(
            self,
            ops: Ops<Self::State, 3>,
            grads: &mut Gradients,
            _checkpointer: &mut Checkpointer,
        ) {
            let (x, mean, rstd, gamma) = ops.state;
            let dy = grads.consume::<LibTorch>(&ops.node);
            let [px, pg, pb] = ops.parents;
            let (dx, dgamma, dbeta) = super::layer_norm_backward::backward(
                &dy.tensor,
                &x.tensor,
                &mean.tensor,
                &rstd.tensor,
                &gamma.tensor,
            );
            if let Some(p) = px {
                grads.register::<LibTorch>(p.id, TchTensor::new(dx));
            }
            if let Some(p) = pg {
                grads.register::<LibTorch>(p.id, TchTensor::new(dgamma));
            }
            if let Some(p) = pb {
                grads.register::<LibTorch>(p.id, TchTensor::new(dbeta));
            }
        }
    }

    pub(super) fn layer_norm<const D: usize>(
        x: &Tensor<D>,
        gamma: &Tensor<1>,
        beta: Option<&Tensor<1>>,
        eps: f64,
    ) -> Option<Tensor<D>> {
        let (x, gamma, beta) = (primitive(x)?, primitive(gamma)?, primitive(beta?)?);
        let d = *x.primitive().tensor.size().last()?;
        let (out, mean, rstd) = x.primitive().tensor.native_layer_norm(
            [d],
            Some(&gamma.primitive().tensor),
            Some(&beta.primitive().tensor),
            eps,
        );
        let prep = LayerNormBackward
            .prepare::<NoCheckpointing>([x.node(), gamma.node(), beta.node()])
            .compute_bound()
            .stateful();
        let out = match prep {
            OpsKind::Tracked(prep) => {
                // the TchTensor clones share the storage count, so burn-tch's in-place
                // reuse never overwrites a saved input
                let state = (
                    x.primitive().clone(),
                    TchTensor::new(mean),
                    TchTensor::new(rstd),
                    gamma.primitive().clone(),
                );
                prep.finish(state, TchTensor::new(out))
            }
            OpsKind::UnTracked(prep) => prep.finish(TchTensor::new(out)),
        };
        Some(wrap(out))
    }

    #[derive(Debug)]
    struct SoftmaxBackward;

    impl Backward<LibTorch, 1> for SoftmaxBackward {
        /// The output and the dimension.
        type State = (TchTensor, i64);

        fn backward(
            self,
            ops: Ops<Self::State, 1>,
            grads: &mut Gradients,
            _checkpointer: &mut Checkpointer,
        ) {
            let (out, dim) = ops.state;
            unary::<LibTorch, _>(ops.parents, ops.node, grads, |dy| {
                TchTensor::new(tch::Tensor::internal_softmax_backward_data(
                    &dy.tensor,
                    &out.tensor,
                    dim,
                    tch::Kind::Float,
                ))
            });
        }
    }

    pub(super) fn softmax<const D: usize>(x: &Tensor<D>, dim: usize) -> Option<Tensor<D>> {
        let x = primitive(x)?;
        let out = x.primitive().tensor.internal_softmax(dim as i64, false);
        let prep = SoftmaxBackward
            .prepare::<NoCheckpointing>([x.node()])
            .compute_bound()
            .stateful();
        let out = TchTensor::new(out);
        let out = match prep {
            OpsKind::Tracked(prep) => prep.finish((out.clone(), dim as i64), out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        };
        Some(wrap(out))
    }

    #[derive(Debug)]
    struct DropoutBackward;

    impl Backward<LibTorch, 1> for DropoutBackward {
        /// The scaled mask: 1/(1−p) where kept, 0 where dropped.
        type State = TchTensor;

        fn backward(
            self,
            ops: Ops<Self::State, 1>,
            grads: &mut Gradients,
            _checkpointer: &mut Checkpointer,
        ) {
            let mask = ops.state;
            unary::<LibTorch, _>(ops.parents, ops.node, grads, |dy| {
                TchTensor::new(&dy.tensor * &mask.tensor)
            });
        }
    }

    pub(super) fn dropout<const D: usize>(x: &Tensor<D>, p: f64) -> Option<Tensor<D>> {
        let x = primitive(x)?;
        let input = &x.primitive().tensor;
        let mask = if input.device() == tch::Device::Cpu {
            super::dropout_mask::scaled(input, p)
        } else {
            let (_, keep) = input.native_dropout(p, true);
            keep.to_kind(tch::Kind::Float) * (1.0 / (1.0 - p))
        };
        let out = TchTensor::new(input * &mask);
        let prep = DropoutBackward
            .prepare::<NoCheckpointing>([x.node()])
            .compute_bound()
            .stateful();
        let out = match prep {
            OpsKind::Tracked(prep) => prep.finish(TchTensor::new(mask), out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        };
        Some(wrap(out))
    }
}

/// Dropout masks on the CPU. ATen's `bernoulli_(p)` draws one Mersenne-Twister number per
/// element on one thread on non-Intel CPUs (its MKL path is Intel-only); on this project's AMD
/// machine that serial draw was a tenth of a training step's wall time. Here each element's
/// keep/drop is a counter-based hash of (call seed, index) — 32-bit multiplies that vectorise —
/// and the call seed is drawn from libtorch's generator, so `Device::seed` (the config's seed)
/// still fixes every mask. The masks are not PyTorch's (its stream could not be replayed
/// anyway: the order of draws differs between the two implementations).
#[cfg(feature = "tch")]
mod dropout_mask {
    /// Chris Wellons' `lowbias32` integer hash.
    #[inline]
    fn lowbias32(mut x: u32) -> u32 {
        x ^= x >> 16;
        x = x.wrapping_mul(0x7feb_352d);
        x ^= x >> 15;
        x = x.wrapping_mul(0x846c_a68b);
        x ^ (x >> 16)
    }

    /// Keep element `i` of a call with key `key` with probability `threshold / 2³²`.
    #[inline]
    pub(super) fn keep(key: u32, i: u32, threshold: u64) -> bool {
        (lowbias32(i.wrapping_mul(0x9e37_79b9) ^ key) as u64) < threshold
    }

    /// The call key from a 64-bit seed.
    pub(super) fn key(seed: u64) -> u32 {
        lowbias32(seed as u32 ^ lowbias32((seed >> 32) as u32))
    }

    /// `scale = 1/(1−p)` where kept, 0 where dropped, shaped as `x`, f32, CPU.
    pub(super) fn scaled(x: &tch::Tensor, p: f64) -> tch::Tensor {
        let seed = tch::Tensor::randint(i64::MAX, [1], (tch::Kind::Int64, tch::Device::Cpu))
            .int64_value(&[0]) as u64;
        let n = x.numel();
        let mask = tch::Tensor::empty(x.size(), (tch::Kind::Float, tch::Device::Cpu));
        // SAFETY: `mask` was just allocated, contiguous f32 with n elements, only written here
        let m = unsafe { std::slice::from_raw_parts_mut(mask.data_ptr() as *mut f32, n) };
        fill(m, key(seed), p);
        mask
    }

    pub(super) fn fill(m: &mut [f32], key: u32, p: f64) {
        let threshold = ((1.0 - p) * 4_294_967_296.0).round() as u64;
        let scale = (1.0 / (1.0 - p)) as f32;
        for (i, v) in m.iter_mut().enumerate() {
            *v = if keep(key, i as u32, threshold) {
                scale
            } else {
                0.0
            };
        }
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn masks_keep_the_asked_fraction_and_differ_between_keys() {
            let n = 1 << 20;
            let (mut a, mut b) = (vec![0.0f32; n], vec![0.0f32; n]);
            for p in [0.1, 0.5] {
                fill(&mut a, key(1), p);
                fill(&mut b, key(2), p);
                let dropped = a.iter().filter(|&&v| v == 0.0).count() as f64 / n as f64;
                assert!((dropped - p).abs() < 0.002, "p {p}: dropped {dropped}");
                let both = a.iter().zip(&b).filter(|(x, y)| **x == 0.0 && **y == 0.0);
                let joint = both.count() as f64 / n as f64;
                // independent masks: P(both dropped) = p²
                assert!((joint - p * p).abs() < 0.002, "p {p}: joint {joint}");
                // neighbours are independent too
                let pairs = a.windows(2).filter(|w| w[0] == 0.0 && w[1] == 0.0).count();
                let adjacent = pairs as f64 / (n - 1) as f64;
                assert!(
                    (adjacent - p * p).abs() < 0.002,
                    "p {p}: adjacent {adjacent}"
                );
                assert!(a.iter().all(|&v| v == 0.0 || v == (1.0 / (1.0 - p)) as f32));
            }
        }
    }
}

/// The layer-norm backward, algebraically that of ATen's CPU kernel
/// (`LayerNormBackwardKernelImplInternal` of
/// <https://github.com/pytorch/pytorch/blob/v2.9.0/aten/src/ATen/native/cpu/layer_norm_kernel.cpp>):
/// per row, with x̂ = (x − μ)·rstd and g = dy·γ, `dx = rstd·(g − mean(g) − x̂·mean(g·x̂))`;
/// `dγ = Σ_rows dy·x̂`, `dβ = Σ_rows dy`. The test compares it with libtorch's autograd.
#[cfg(feature = "tch")]
mod layer_norm_backward {
    const LANES: usize = 8;

    /// `(dx, dγ, dβ)` for f32 tensors on any device: one pass over the rows on the CPU, ATen
    /// operations elsewhere. One thread: libtorch's OpenMP workers still spin from the previous operation,
    /// and a second pool on the same cores would only fight them.
    pub(super) fn backward(
        dy: &tch::Tensor,
        x: &tch::Tensor,
        mean: &tch::Tensor,
        rstd: &tch::Tensor,
        gamma: &tch::Tensor,
    ) -> (tch::Tensor, tch::Tensor, tch::Tensor) {
        if x.device() != tch::Device::Cpu || gamma.numel() == 0 {
            return with_aten(dy, x, mean, rstd, gamma);
        }
        let (dy, x) = (dy.contiguous(), x.contiguous());
        let (mean, rstd, gamma) = (mean.contiguous(), rstd.contiguous(), gamma.contiguous());
        let d = gamma.numel();
        let n = x.numel() / d.max(1);
        let dx = tch::Tensor::empty_like(&x);
        let read = |t: &tch::Tensor, len: usize| {
            // SAFETY: a contiguous f32 CPU tensor of `len` elements, alive for this call
            unsafe { std::slice::from_raw_parts(t.data_ptr() as *const f32, len) }
        };
        let (dy_s, x_s) = (read(&dy, n * d), read(&x, n * d));
        let (mean_s, rstd_s, gamma_s) = (read(&mean, n), read(&rstd, n), read(&gamma, d));
        // SAFETY: `dx` was allocated above (contiguous f32, n·d elements) and only written here
        let dx_s = unsafe { std::slice::from_raw_parts_mut(dx.data_ptr() as *mut f32, n * d) };
        let (mut dgamma, mut dbeta) = (vec![0.0f32; d], vec![0.0f32; d]);
        let inv_d = 1.0 / d as f32;
        for (r, dx) in dx_s.chunks_exact_mut(d).enumerate() {
            let (dy, x) = (&dy_s[r * d..(r + 1) * d], &x_s[r * d..(r + 1) * d]);
            let (mu, s) = (mean_s[r], rstd_s[r]);
            // eight partial sums, so the reductions vectorise
            let (mut sum_g, mut sum_gx) = ([0.0f32; LANES], [0.0f32; LANES]);
            for i in 0..d {
                let xh = (x[i] - mu) * s;
                let g = dy[i] * gamma_s[i];
                sum_g[i % LANES] += g;
                sum_gx[i % LANES] += g * xh;
                dgamma[i] += dy[i] * xh;
                dbeta[i] += dy[i];
            }
            let mean_g = sum_g.iter().sum::<f32>() * inv_d;
            let mean_gx = sum_gx.iter().sum::<f32>() * inv_d;
            for i in 0..d {
                let xh = (x[i] - mu) * s;
                dx[i] = s * (dy[i] * gamma_s[i] - mean_g - xh * mean_gx);
            }
        }
        (
            dx,
            tch::Tensor::from_slice(&dgamma),
            tch::Tensor::from_slice(&dbeta),
        )
    }

    fn with_aten(
        dy: &tch::Tensor,
        x: &tch::Tensor,
        mean: &tch::Tensor,
        rstd: &tch::Tensor,
        gamma: &tch::Tensor,
    ) -> (tch::Tensor, tch::Tensor, tch::Tensor) {
        let d = gamma.numel() as i64;
        let dims: Vec<i64> = (0..x.dim() as i64 - 1).collect();
        let xh = (x - mean) * rstd;
        let g = dy * gamma;
        let mean_g = g.mean_dim(-1, true, tch::Kind::Float);
        let mean_gx = (&g * &xh).mean_dim(-1, true, tch::Kind::Float);
        let dx = (g - mean_g - &xh * mean_gx) * rstd;
        let dgamma = (dy * &xh).sum_dim_intlist(dims.as_slice(), false, tch::Kind::Float);
        let dbeta = dy.sum_dim_intlist(dims.as_slice(), false, tch::Kind::Float);
        (dx, dgamma.reshape([d]), dbeta.reshape([d]))
    }
}
