//! `ClsPrediction` of <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vilmodel.py>.

use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use obvln_vlnbert::LayerNorm;
use obvln_vlnbert::precision;

use crate::DuetConfig;
use obvln_vlnbert::init;

/// `nn.Sequential(Linear(in, D), ReLU, LayerNorm(D, 1e-12), Linear(D, 1))`;
/// fields `l0`, `l2`, `l3` are the official `0`, `2`, `3`.
#[derive(Module, Debug)]
pub struct ClsNet {
    pub l0: Linear,
    pub l2: LayerNorm,
    pub l3: Linear,
}

/// Scoring head.
#[derive(Module, Debug)]
pub struct ClsPrediction {
    pub net: ClsNet,
}

impl ClsPrediction {
    pub fn new(input_size: usize, c: &DuetConfig, device: &Device) -> Self {
        let (d, std) = (c.bert.hidden_size, c.bert.initializer_range);
        Self {
            net: ClsNet {
                l0: init::linear(input_size, d, std, device),
                l2: init::layer_norm(d, 1e-12, device),
                l3: init::linear(d, 1, std, device),
            },
        }
    }

    /// `[.., in]` → `[.., 1]`.
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let n = &self.net;
        precision::linear(&n.l3, n.l2.forward(relu(precision::linear(&n.l0, x))))
    }
}
