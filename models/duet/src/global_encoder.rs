//! `GlobalMapEncoder` of <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vilmodel.py>.

use burn::module::Module;
use burn::nn::{Embedding, Linear};
use burn::tensor::{Device, Tensor};

use crate::DuetConfig;
use crate::local_encoder::PosEmbeddings;
use crate::lxrt::CrossmodalEncoder;
use obvln_vlnbert::init;

/// Global (topological map) branch.
#[derive(Module, Debug)]
pub struct GlobalMapEncoder {
    pub gmap_pos_embeddings: PosEmbeddings,
    pub gmap_step_embeddings: Embedding,
    pub encoder: CrossmodalEncoder,
    pub sprel_linear: Option<Linear>,
}

impl GlobalMapEncoder {
    pub fn new(c: &DuetConfig, device: &Device) -> Self {
        Self {
            gmap_pos_embeddings: PosEmbeddings::new(c.angle_feat_size + 3, c, device),
            gmap_step_embeddings: init::embedding(
                c.max_action_steps,
                c.bert.hidden_size,
                c.bert.initializer_range,
                None,
                device,
            ),
            encoder: CrossmodalEncoder::new(c, device),
            sprel_linear: c
                .graph_sprels
                .then(|| init::linear(1, 1, c.bert.initializer_range, device)),
        }
    }

    /// `sprel_linear(d.unsqueeze(3)).squeeze(3).unsqueeze(1)`: `[B, Lg, Lg]` → `[B, 1, Lg, Lg]`.
    pub fn sprels(&self, pair_dists: Tensor<3>) -> Option<Tensor<4>> {
        let lin = self.sprel_linear.as_ref()?;
        let [b, l, _] = pair_dists.dims();
        let s = lin.forward(pair_dists.unsqueeze_dim::<4>(3));
        Some(s.reshape([b, 1, l, l]))
    }
}
