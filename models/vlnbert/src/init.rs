//! Parameter initialisation as HF `BertPreTrainedModel._init_weights`, and the mask helpers of
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/ops.py> (the same in
//! <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vilmodel_cmt.py>).

use burn::module::Param;
use burn::nn::{Dropout, DropoutConfig, Embedding, Linear};

use crate::LayerNorm;
use burn::tensor::{Device, Distribution, Tensor};

/// `nn.Linear(d_in, d_out)`: weight ~ N(0, std²), bias 0 (burn layout: weight `[d_in, d_out]`).
pub fn linear(d_in: usize, d_out: usize, std: f64, device: &Device) -> Linear {
    let weight = Tensor::<2>::random([d_in, d_out], Distribution::Normal(0.0, std), device);
    Linear {
        weight: Param::from_tensor(weight),
        bias: Some(Param::from_tensor(Tensor::zeros([d_out], device))),
    }
}

/// `nn.Linear(d_in, d_out)` with PyTorch's default init (kaiming-uniform with a = √5, i.e. weight
/// and bias ~ U(−1/√d_in, 1/√d_in)), for modules outside `BertPreTrainedModel._init_weights`.
pub fn torch_linear(d_in: usize, d_out: usize, device: &Device) -> Linear {
    let bound = 1.0 / (d_in as f64).sqrt();
    let u = Distribution::Uniform(-bound, bound);
    Linear {
        weight: Param::from_tensor(Tensor::<2>::random([d_in, d_out], u, device)),
        bias: Some(Param::from_tensor(Tensor::random([d_out], u, device))),
    }
}

/// `nn.LayerNorm(d, eps)`: weight 1, bias 0.
pub fn layer_norm(d: usize, eps: f64, device: &Device) -> LayerNorm {
    LayerNorm {
        gamma: Param::from_tensor(Tensor::ones([d], device)),
        beta: Some(Param::from_tensor(Tensor::zeros([d], device))),
        epsilon: eps,
    }
}

/// `nn.Embedding(n, d[, padding_idx])`: weight ~ N(0, std²), padding row 0.
pub fn embedding(
    n: usize,
    d: usize,
    std: f64,
    padding_idx: Option<usize>,
    device: &Device,
) -> Embedding {
    let mut weight = Tensor::<2>::random([n, d], Distribution::Normal(0.0, std), device);
    if let Some(p) = padding_idx.filter(|&p| p < n) {
        weight = weight.slice_assign([p..p + 1, 0..d], Tensor::zeros([1, d], device));
    }
    Embedding {
        weight: Param::from_tensor(weight),
    }
}

/// `nn.Dropout(p)`; active only on an autodiff device in training mode.
pub fn dropout(p: f64) -> Dropout {
    DropoutConfig::new(p).init()
}

/// Xavier-uniform `[rows, cols]` (PyTorch's default for `MultiheadAttention.in_proj_weight`).
pub fn xavier_uniform(rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    let bound = (6.0 / (rows + cols) as f64).sqrt();
    Tensor::<2>::random([rows, cols], Distribution::Uniform(-bound, bound), device)
}

/// `[B, 1, 1, L]` additive mask `(1 − m) · −10000` (`extend_neg_masks` in models/ops.py).
pub fn extend_neg_masks(masks: Tensor<2, burn::tensor::Bool>) -> Tensor<4> {
    let m = masks.float();
    m.neg()
        .add_scalar(1.0)
        .mul_scalar(-10000.0)
        .unsqueeze_dims(&[1, 2])
}

/// `[B, L]` validity mask `index < len` (`gen_seq_masks`).
pub fn seq_masks(lens: &[usize], max_len: usize, device: &Device) -> Tensor<2, burn::tensor::Bool> {
    let data: Vec<bool> = lens
        .iter()
        .flat_map(|&n| (0..max_len).map(move |j| j < n))
        .collect();
    Tensor::from_data(
        burn::tensor::TensorData::new(data, [lens.len(), max_len]),
        device,
    )
}
