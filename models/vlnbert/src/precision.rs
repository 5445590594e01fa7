//! Mixed precision (`[train] precision = "bf16"`), in the manner of `torch.autocast`: a
//! per-thread setting that the model blocks read at every matmul. Inside [`autocast`] with
//! [`Precision::Bf16`], [`linear`] and [`matmul`] round their operands to bf16 and return fp32;
//! everything else — the fp32 master weights and the optimizer state, softmax / log-softmax,
//! layer norm, GELU, the residual sums and the loss — stays fp32. Without gradients (evaluation)
//! a weight is rounded once per autocast region and the copy reused (autocast's weight cache);
//! in training it is rounded at every call, so that every use's gradient reaches the fp32
//! parameter through its own conversion and the uses are summed in fp32.

use std::cell::{Cell, RefCell};
use std::collections::HashMap;

use burn::module::{Param, ParamId};
use burn::nn::Linear;
use burn::tensor::{DType, Tensor};
use serde::{Deserialize, Serialize};

/// The precision of the matmuls.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// Everything in fp32 (the reference).
    #[default]
    Fp32,
    /// Matmuls and attention products in bf16, the rest in fp32.
    Bf16,
}

impl std::str::FromStr for Precision {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "fp32" => Ok(Self::Fp32),
            "bf16" => Ok(Self::Bf16),
            other => Err(format!(
                "unknown precision {other:?}; expected fp32 or bf16"
            )),
        }
    }
}

impl std::fmt::Display for Precision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Fp32 => "fp32",
            Self::Bf16 => "bf16",
        })
    }
}

thread_local! {
    static CURRENT: Cell<Precision> = const { Cell::new(Precision::Fp32) };
    static WEIGHTS: RefCell<HashMap<ParamId, Tensor<2>>> = RefCell::new(HashMap::new());
}

/// Restores the previous precision (and drops the weight cache) even if the body panics.
struct Region {
    previous: Precision,
}

impl Drop for Region {
    fn drop(&mut self) {
        CURRENT.with(|c| c.set(self.previous));
        if self.previous == Precision::Fp32 {
            WEIGHTS.with(|w| w.borrow_mut().clear());
        }
    }
}

/// Runs `body` with the matmuls of this thread in `precision`.
pub fn autocast<T>(precision: Precision, body: impl FnOnce() -> T) -> T {
    let _region = Region {
        previous: CURRENT.with(|c| c.replace(precision)),
    };
    body()
}

/// The precision of this thread's matmuls now.
pub fn current() -> Precision {
    CURRENT.with(Cell::get)
}

/// The bf16 copy of a weight: without gradients made once per autocast region; with gradients
/// made at every call, so that each use's weight gradient is widened to fp32 before the uses are
/// summed (a shared bf16 copy would sum a rollout's many contributions in bf16).
fn bf16_weight(weight: &Param<Tensor<2>>) -> Tensor<2> {
    let value = weight.val();
    if value.is_require_grad() {
        return value.cast(DType::BF16);
    }
    WEIGHTS.with(|w| {
        w.borrow_mut()
            .entry(weight.id)
            .or_insert_with(|| value.cast(DType::BF16))
            .clone()
    })
}

/// `layer.forward(x)` at the current precision.
pub fn linear<const D: usize>(layer: &Linear, x: Tensor<D>) -> Tensor<D> {
    match current() {
        Precision::Fp32 => crate::fused::linear(layer, x),
        Precision::Bf16 => burn::tensor::module::linear(
            x.cast(DType::BF16),
            bf16_weight(&layer.weight),
            layer.bias.as_ref().map(|b| b.val().cast(DType::BF16)),
        )
        .cast(DType::F32),
    }
}

/// `burn::tensor::module::linear(x, weight, bias)` at the current precision, for a weight that
/// is not a plain [`Linear`] (rounded at every call).
pub fn linear_tensor<const D: usize>(
    x: Tensor<D>,
    weight: Tensor<2>,
    bias: Option<Tensor<1>>,
) -> Tensor<D> {
    match current() {
        Precision::Fp32 => crate::fused::linear_tensor(x, weight, bias),
        Precision::Bf16 => burn::tensor::module::linear(
            x.cast(DType::BF16),
            weight.cast(DType::BF16),
            bias.map(|b| b.cast(DType::BF16)),
        )
        .cast(DType::F32),
    }
}

/// `a.matmul(b)` at the current precision (the attention products).
pub fn matmul<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> Tensor<D> {
    match current() {
        Precision::Fp32 => a.matmul(b),
        Precision::Bf16 => a
            .cast(DType::BF16)
            .matmul(b.cast(DType::BF16))
            .cast(DType::F32),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, Distribution, TensorData};

    fn bf16_round(v: f32) -> f32 {
        // round to nearest even on the top 16 bits
        let bits = v.to_bits();
        let lsb = (bits >> 16) & 1;
        f32::from_bits((bits + 0x7FFF + lsb) & 0xFFFF_0000)
    }

    #[test]
    fn region_sets_and_restores() {
        assert_eq!(current(), Precision::Fp32);
        autocast(Precision::Bf16, || {
            assert_eq!(current(), Precision::Bf16);
            autocast(Precision::Fp32, || assert_eq!(current(), Precision::Fp32));
            assert_eq!(current(), Precision::Bf16);
        });
        assert_eq!(current(), Precision::Fp32);
        let r = std::panic::catch_unwind(|| autocast(Precision::Bf16, || panic!("boom")));
        assert!(r.is_err());
        assert_eq!(current(), Precision::Fp32);
    }

    /// bf16 rounds the operands; the product of the rounded operands is what comes out.
    #[test]
    fn bf16_matmul_rounds_the_operands() {
        let device = Device::flex();
        let a = Tensor::<2>::from_data(
            TensorData::new(vec![1.0f32 + 1.0 / 512.0, 3.0], [1, 2]),
            &device,
        );
        let b = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 1.0 / 3.0], [2, 1]), &device);
        let exact: f32 = matmul(a.clone(), b.clone()).into_scalar();
        assert!((exact - (1.0 + 1.0 / 512.0 + 1.0)).abs() < 1e-6);
        let mixed: f32 = autocast(Precision::Bf16, || matmul(a, b)).into_scalar();
        let expected = bf16_round(bf16_round(1.0 + 1.0 / 512.0) + 3.0 * bf16_round(1.0 / 3.0));
        assert_eq!(mixed, expected);
        assert_ne!(mixed, exact);
    }

    #[test]
    fn bf16_linear_is_close_and_differentiable() {
        let device = Device::flex().autodiff();
        let layer = crate::init::linear(16, 8, 0.5, &device);
        let x = Tensor::<3>::random([2, 3, 16], Distribution::Normal(0.0, 1.0), &device);
        let full = linear(&layer, x.clone());
        let mixed = autocast(Precision::Bf16, || {
            // two calls share one rounded weight
            linear(&layer, x.clone()) + linear(&layer, x.clone())
        })
        .div_scalar(2.0);
        let err: f32 = (full.clone() - mixed.clone()).abs().max().into_scalar();
        let scale: f32 = full.abs().max().into_scalar();
        assert!(err > 0.0 && err < 2e-2 * scale, "{err} vs {scale}");
        let grads = mixed.sum().backward();
        let g = layer.weight.val().grad(&grads).expect("weight gradient");
        assert_eq!(g.dtype(), DType::F32);
        assert_eq!(g.dims(), [16, 8]);
    }
}
