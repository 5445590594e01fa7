//! `NextActionPrediction` of
//! <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vilmodel_cmt.py> and `Critic`
//! of <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/model_HAMT.py>.

use burn::module::Module;
use burn::nn::{Dropout, Linear};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use obvln_vlnbert::LayerNorm;
use obvln_vlnbert::init;
use obvln_vlnbert::precision;

use crate::HamtConfig;

/// `nn.Sequential(Linear(D, D), ReLU, LayerNorm(D, 1e-12), Dropout, Linear(D, 1))`; fields `l0`,
/// `l2`, `l3`, `l4` are the official `0`, `2`, `3`, `4`.
#[derive(Module, Debug)]
pub struct NextActionNet {
    pub l0: Linear,
    pub l2: LayerNorm,
    pub l3: Dropout,
    pub l4: Linear,
}

/// The action head.
#[derive(Module, Debug)]
pub struct NextActionPrediction {
    pub net: NextActionNet,
}

impl NextActionPrediction {
    pub fn new(c: &HamtConfig, device: &Device) -> Self {
        let (d, std) = (c.bert.hidden_size, c.bert.initializer_range);
        Self {
            net: NextActionNet {
                l0: init::linear(d, d, std, device),
                l2: init::layer_norm(d, 1e-12, device),
                l3: init::dropout(c.pred_head_dropout_prob),
                l4: init::linear(d, 1, std, device),
            },
        }
    }

    /// `[.., D]` → `[.., 1]`.
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let n = &self.net;
        precision::linear(
            &n.l4,
            n.l3.forward(n.l2.forward(relu(precision::linear(&n.l0, x)))),
        )
    }
}

/// `nn.Sequential(Linear(D, 512), ReLU, Dropout(0.5), Linear(512, 1))`; fields `l0`, `l2`, `l3` are
/// the official `0`, `2`, `3`.
#[derive(Module, Debug)]
pub struct CriticNet {
    pub l0: Linear,
    pub l2: Dropout,
    pub l3: Linear,
}

/// The A2C value head (a separate module with its own optimizer in the reference). Its linears
/// keep PyTorch's default init (it is not a `BertPreTrainedModel`).
#[derive(Module, Debug)]
pub struct Critic {
    pub state2value: CriticNet,
}

impl Critic {
    pub fn new(c: &HamtConfig, device: &Device) -> Self {
        let (d, h) = (c.bert.hidden_size, c.critic_hidden_size);
        Self {
            state2value: CriticNet {
                l0: init::torch_linear(d, h, device),
                l2: init::dropout(c.critic_dropout),
                l3: init::torch_linear(h, 1, device),
            },
        }
    }

    /// `[B, D]` states → `[B]` values.
    pub fn forward(&self, states: Tensor<2>) -> Tensor<1> {
        let n = &self.state2value;
        let v = precision::linear(&n.l3, n.l2.forward(relu(precision::linear(&n.l0, states))));
        let [b, _] = v.dims();
        v.reshape([b])
    }
}
