//! `LocalVPEncoder` of <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vilmodel.py>.

use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::{Device, Tensor};
use obvln_vlnbert::LayerNorm;
use obvln_vlnbert::precision;

use crate::DuetConfig;
use crate::lxrt::CrossmodalEncoder;
use obvln_vlnbert::init;

/// `nn.Sequential(Linear(d_in, D), LayerNorm(D, 1e-12))`; fields `l0`/`l1` are the official `0`/`1`.
#[derive(Module, Debug)]
pub struct PosEmbeddings {
    pub l0: Linear,
    pub l1: LayerNorm,
}

impl PosEmbeddings {
    pub fn new(d_in: usize, c: &DuetConfig, device: &Device) -> Self {
        Self {
            l0: init::linear(d_in, c.bert.hidden_size, c.bert.initializer_range, device),
            l1: init::layer_norm(c.bert.hidden_size, 1e-12, device),
        }
    }

    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.l1.forward(precision::linear(&self.l0, x))
    }
}

/// Local (current viewpoint) branch.
#[derive(Module, Debug)]
pub struct LocalVPEncoder {
    pub vp_pos_embeddings: PosEmbeddings,
    pub encoder: CrossmodalEncoder,
}

impl LocalVPEncoder {
    pub fn new(c: &DuetConfig, device: &Device) -> Self {
        Self {
            vp_pos_embeddings: PosEmbeddings::new(c.angle_feat_size * 2 + 6, c, device),
            encoder: CrossmodalEncoder::new(c, device),
        }
    }
}
