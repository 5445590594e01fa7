//! `nn.LayerNorm(d, eps)` whose forward is [`fused::layer_norm`](crate::fused::layer_norm): one
//! autodiff operation on libtorch, burn's composition elsewhere. Fields and record as
//! `burn::nn::LayerNorm`'s (`gamma`, `beta`, `epsilon`), so checkpoints load as before.

use burn::module::{Module, Param};
use burn::tensor::Tensor;

#[derive(Module, Debug)]
pub struct LayerNorm {
    pub gamma: Param<Tensor<1>>,
    pub beta: Option<Param<Tensor<1>>>,
    pub epsilon: f64,
}

impl LayerNorm {
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        crate::fused::layer_norm(
            x,
            self.gamma.val(),
            self.beta.as_ref().map(|b| b.val()),
            self.epsilon,
        )
    }
}
