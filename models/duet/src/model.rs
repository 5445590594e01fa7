//! `GlocalTextPathNavCMT` and its three modes:
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vilmodel.py>.

use obvln_vlnbert::fused;
use std::collections::{HashMap, HashSet};

use burn::module::Module;
use burn::nn::Dropout;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Bool, Device, Int, Tensor, TensorData};

use obvln_vlnbert::{
    BertEmbeddings, BertEmbeddingsConfig, BertEncoderConfig, KeyValue, LanguageEncoder, init,
};

use crate::global_encoder::GlobalMapEncoder;
use crate::heads::ClsPrediction;
use crate::image_embeddings::ImageEmbeddings;
use crate::local_encoder::LocalVPEncoder;
use crate::{DuetConfig, DuetError};

/// Mode `language` input.
#[derive(Debug, Clone)]
pub struct LanguageInput {
    /// `[B, Lt]` WordPiece ids.
    pub txt_ids: Tensor<2, Int>,
    /// `[B, Lt]` true = real token.
    pub txt_masks: Tensor<2, Bool>,
}

/// Mode `panorama` input (one step).
#[derive(Debug, Clone)]
pub struct PanoramaInput {
    /// `[B, Lp, image_feat_size]` raw view features.
    pub view_img_fts: Tensor<3>,
    /// `[B, Lp, angle_feat_size + 3]`.
    pub loc_fts: Tensor<3>,
    /// `[B, Lp]` 1 = candidate token, 0 = other view / padding.
    pub nav_types: Tensor<2, Int>,
    /// Valid tokens per item (length B, each ≤ Lp).
    pub view_lens: Vec<usize>,
}

/// Mode `panorama` output.
#[derive(Debug, Clone)]
pub struct PanoramaOutput {
    /// `[B, Lp, D]` (padded rows hold finite garbage).
    pub pano_embeds: Tensor<3>,
    /// `[B, Lp]` true = valid token.
    pub pano_masks: Tensor<2, Bool>,
}

/// Text keys/values of the cross-attention layers (global and local encoder), one per layer.
#[derive(Clone, Debug)]
pub struct TextContext {
    pub global: Vec<KeyValue>,
    pub local: Vec<KeyValue>,
}

/// Mode `navigation` input (one step), as built by the agent (`NavMapAgent` in
/// <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/r2r/agent.py>).
#[derive(Debug, Clone)]
pub struct NavigationInput {
    pub txt_embeds: Tensor<3>,
    pub txt_masks: Tensor<2, Bool>,
    /// [`GlocalTextPathNavCMT::text_context`] of `txt_embeds`, computed once per rollout; `None`
    /// computes it here.
    pub text_context: Option<TextContext>,
    /// `[B, Lg, D]` (row 0 = stop = zeros).
    pub gmap_img_embeds: Tensor<3>,
    /// `[B, Lg]`.
    pub gmap_step_ids: Tensor<2, Int>,
    /// `[B, Lg, angle_feat_size + 3]`.
    pub gmap_pos_fts: Tensor<3>,
    /// `[B, Lg]` true = real slot.
    pub gmap_masks: Tensor<2, Bool>,
    /// `[B, Lg, Lg]` metres.
    pub gmap_pair_dists: Tensor<3>,
    /// `[B, Lg]` true = visited node.
    pub gmap_visited_masks: Tensor<2, Bool>,
    /// The same mask on the host (row-major `[B, Lg]`) when the caller has it, which spares a
    /// device→host read per step (the fused-logit plan is built on the host); `None`: read back.
    pub gmap_visited_host: Option<Vec<bool>>,
    /// Per item, node id per map slot (index 0 = stop = `None`; may be shorter than Lg).
    pub gmap_vpids: Vec<Vec<Option<i64>>>,
    /// `[B, Lv, D]` = `[zeros; pano_embeds]`.
    pub vp_img_embeds: Tensor<3>,
    /// `[B, Lv, 2·angle_feat_size + 6]`.
    pub vp_pos_fts: Tensor<3>,
    /// `[B, Lv]` true = real token.
    pub vp_masks: Tensor<2, Bool>,
    /// `[B, Lv]` true = stop or candidate.
    pub vp_nav_masks: Tensor<2, Bool>,
    /// Per item, candidate node id per local slot (index 0 = `None`; may be shorter than Lv).
    pub vp_cand_vpids: Vec<Vec<Option<i64>>>,
}

/// Mode `navigation` output; logits keep −inf at masked entries.
#[derive(Debug, Clone)]
pub struct NavigationOutput {
    pub gmap_embeds: Tensor<3>,
    pub vp_embeds: Tensor<3>,
    /// `[B, Lg]`.
    pub global_logits: Tensor<2>,
    /// `[B, Lv]`.
    pub local_logits: Tensor<2>,
    /// `[B, Lg]`: global + local scattered onto map slots ([`FusePlan`]).
    pub fused_logits: Tensor<2>,
}

/// The DUET navigation model; field names = official module names.
#[derive(Module, Debug)]
pub struct GlocalTextPathNavCMT {
    pub embeddings: BertEmbeddings,
    pub lang_encoder: LanguageEncoder,
    pub img_embeddings: ImageEmbeddings,
    pub local_encoder: LocalVPEncoder,
    pub global_encoder: GlobalMapEncoder,
    pub global_sap_head: ClsPrediction,
    pub local_sap_head: ClsPrediction,
    pub sap_fuse_linear: Option<ClsPrediction>,
    /// `VLNBert.drop_env` (feature dropout on raw view features; no parameters).
    pub feat_dropout: Dropout,
}

impl DuetConfig {
    /// Builds the model with `BertPreTrainedModel._init_weights` initialisation (seed the device
    /// for reproducibility: parameters are drawn in field order).
    pub fn init(&self, device: &Device) -> GlocalTextPathNavCMT {
        let d = self.bert.hidden_size;
        GlocalTextPathNavCMT {
            embeddings: BertEmbeddingsConfig::new(self.bert.clone()).init(device),
            lang_encoder: BertEncoderConfig::new(self.bert.clone(), self.num_l_layers).init(device),
            img_embeddings: ImageEmbeddings::new(self, device),
            local_encoder: LocalVPEncoder::new(self, device),
            global_encoder: GlobalMapEncoder::new(self, device),
            global_sap_head: ClsPrediction::new(d, self, device),
            local_sap_head: ClsPrediction::new(d, self, device),
            sap_fuse_linear: self
                .glocal_fuse
                .then(|| ClsPrediction::new(2 * d, self, device)),
            feat_dropout: init::dropout(self.feat_dropout),
        }
    }
}

impl GlocalTextPathNavCMT {
    /// Mode `language` (`forward_text`): `[B, Lt, D]`.
    pub fn language(&self, input: LanguageInput) -> Tensor<3> {
        let e = self.embeddings.forward(input.txt_ids);
        self.lang_encoder
            .forward(e, Some(init::extend_neg_masks(input.txt_masks)))
    }

    /// Mode `panorama` (`VLNBert` feature dropout + `forward_panorama_per_step`).
    pub fn panorama(&self, input: PanoramaInput) -> Result<PanoramaOutput, DuetError> {
        let [b, lp, _] = input.view_img_fts.dims();
        if input.view_lens.len() != b || input.view_lens.iter().any(|&n| n > lp) {
            return Err(DuetError::Shape {
                what: "view_lens".into(),
                expected: format!("{b} lengths ≤ {lp} (view_img_fts [{b}, {lp}, _])"),
                got: format!("{:?}", input.view_lens),
            });
        }
        let device = input.view_img_fts.device();
        let pano_masks = init::seq_masks(&input.view_lens, lp, &device);
        let fts = fused::dropout(&self.feat_dropout, input.view_img_fts);
        let pano_embeds = self.img_embeddings.forward(
            fts,
            input.loc_fts,
            input.nav_types,
            self.embeddings.token_type_row(1),
            pano_masks.clone(),
        );
        Ok(PanoramaOutput {
            pano_embeds,
            pano_masks,
        })
    }

    /// The text's keys/values for every cross-attention layer of both encoders (they depend on
    /// `txt_embeds` only, which is fixed for an episode).
    pub fn text_context(&self, txt_embeds: Tensor<3>) -> TextContext {
        TextContext {
            global: self.global_encoder.encoder.text_context(txt_embeds.clone()),
            local: self.local_encoder.encoder.text_context(txt_embeds),
        }
    }

    /// Mode `navigation` (`forward_navigation_per_step`).
    pub fn navigation(&self, input: NavigationInput) -> Result<NavigationOutput, DuetError> {
        let [b, lg, d] = input.gmap_img_embeds.dims();
        let [bv, lv, _] = input.vp_img_embeds.dims();
        if bv != b || input.gmap_vpids.len() != b || input.vp_cand_vpids.len() != b {
            return Err(DuetError::Shape {
                what: "navigation batch (vp_img_embeds, gmap_vpids, vp_cand_vpids)".into(),
                expected: format!("batch {b} of gmap_img_embeds"),
                got: format!(
                    "vp {bv}, gmap_vpids {}, vp_cand_vpids {}",
                    input.gmap_vpids.len(),
                    input.vp_cand_vpids.len()
                ),
            });
        }
        let device = input.gmap_img_embeds.device();
        let ext_txt = init::extend_neg_masks(input.txt_masks);
        let text = match input.text_context {
            Some(t) => t,
            None => self.text_context(input.txt_embeds),
        };

        // global branch
        let ge = &self.global_encoder;
        let g0 = input.gmap_img_embeds
            + ge.gmap_step_embeddings.forward(input.gmap_step_ids)
            + ge.gmap_pos_embeddings.forward(input.gmap_pos_fts);
        let sprels = ge.sprels(input.gmap_pair_dists);
        let gmap_embeds = ge.encoder.forward(
            &text.global,
            ext_txt.clone(),
            g0,
            init::extend_neg_masks(input.gmap_masks.clone()),
            sprels,
        );

        // local branch
        let le = &self.local_encoder;
        let v0 = input.vp_img_embeds + le.vp_pos_embeddings.forward(input.vp_pos_fts);
        let vp_embeds = le.encoder.forward(
            &text.local,
            ext_txt,
            v0,
            init::extend_neg_masks(input.vp_masks),
            None,
        );

        // logits
        let fuse_weights: Tensor<2> = match &self.sap_fuse_linear {
            Some(head) => {
                let g_stop = gmap_embeds.clone().narrow(1, 0, 1).reshape([b, d]);
                let v_stop = vp_embeds.clone().narrow(1, 0, 1).reshape([b, d]);
                sigmoid(head.forward(Tensor::cat(vec![g_stop, v_stop], 1)))
            }
            None => Tensor::<2>::full([b, 1], 0.5, &device),
        };
        let global_logits = self
            .global_sap_head
            .forward(gmap_embeds.clone())
            .reshape([b, lg])
            .mul(fuse_weights.clone())
            .mask_fill(input.gmap_visited_masks.clone(), f32::NEG_INFINITY)
            .mask_fill(input.gmap_masks.bool_not(), f32::NEG_INFINITY);
        let local_logits = self
            .local_sap_head
            .forward(vp_embeds.clone())
            .reshape([b, lv])
            .mul(fuse_weights.neg().add_scalar(1.0))
            .mask_fill(input.vp_nav_masks.bool_not(), f32::NEG_INFINITY);

        let visited: Vec<bool> = match input.gmap_visited_host {
            Some(v) if v.len() == b * lg => v,
            Some(v) => {
                return Err(DuetError::Shape {
                    what: "gmap_visited_host".into(),
                    expected: format!("{} entries ([B, Lg] = [{b}, {lg}])", b * lg),
                    got: v.len().to_string(),
                });
            }
            None => input
                .gmap_visited_masks
                .int()
                .into_data()
                .iter::<i64>()
                .map(|v| v != 0)
                .collect(),
        };
        let plan = FusePlan::new(&visited, lg, lv, &input.gmap_vpids, &input.vp_cand_vpids);
        let fused_logits = plan.apply(global_logits.clone(), local_logits.clone(), &device);

        Ok(NavigationOutput {
            gmap_embeds,
            vp_embeds,
            global_logits,
            local_logits,
            fused_logits,
        })
    }
}

/// Index plan of the local→global logit scatter (the `fused_logits` loop of
/// `GlocalTextPathNavCMT.forward_navigation_per_step` in
/// <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vilmodel.py>), built on the
/// host.
///
/// With `ext = [local | 0 | bw]` (`[B, Lv + 2]`), `fused = global + gather(ext, add_idx)` and
/// `bw = sum(gather([local | 0], bw_idx))`: pure gathers, so gradients flow and −inf propagates
/// without 0·∞ products.
#[derive(Debug, Clone, PartialEq)]
pub struct FusePlan {
    pub batch: usize,
    pub lg: usize,
    pub lv: usize,
    /// `[B, K]` local slots of visited candidates (padding → `lv`, the zero column).
    pub bw_idx: Vec<i64>,
    pub k: usize,
    /// `[B, Lg]` index into `[local | 0 | bw]`.
    pub add_idx: Vec<i64>,
}

impl FusePlan {
    /// `visited` is `[B, Lg]` row-major.
    pub fn new(
        visited: &[bool],
        lg: usize,
        lv: usize,
        gmap_vpids: &[Vec<Option<i64>>],
        vp_cand_vpids: &[Vec<Option<i64>>],
    ) -> Self {
        let batch = gmap_vpids.len();
        let zero = lv as i64;
        let bw = lv as i64 + 1;
        let mut bw_rows: Vec<Vec<i64>> = Vec::with_capacity(batch);
        let mut add_idx = vec![zero; batch * lg];
        for i in 0..batch {
            let gv = &gmap_vpids[i];
            let visited_nodes: HashSet<i64> = gv
                .iter()
                .enumerate()
                .take(lg)
                .filter(|(j, _)| visited[i * lg + j])
                .filter_map(|(_, v)| *v)
                .collect();
            let mut tmp: HashMap<i64, i64> = HashMap::new();
            let mut bw_row = Vec::new();
            for (j, c) in vp_cand_vpids[i].iter().enumerate().take(lv).skip(1) {
                if let Some(c) = c {
                    if visited_nodes.contains(c) {
                        bw_row.push(j as i64);
                    } else {
                        tmp.insert(*c, j as i64);
                    }
                }
            }
            bw_rows.push(bw_row);
            add_idx[i * lg] = 0;
            for (j, v) in gv.iter().enumerate().take(lg).skip(1) {
                if let Some(v) = v
                    && !visited_nodes.contains(v)
                {
                    add_idx[i * lg + j] = tmp.get(v).copied().unwrap_or(bw);
                }
            }
        }
        let k = bw_rows.iter().map(Vec::len).max().unwrap_or(0).max(1);
        let mut bw_idx = vec![zero; batch * k];
        for (i, row) in bw_rows.iter().enumerate() {
            bw_idx[i * k..i * k + row.len()].copy_from_slice(row);
        }
        Self {
            batch,
            lg,
            lv,
            bw_idx,
            k,
            add_idx,
        }
    }

    /// `fused = global + gather([local | 0 | bw], add_idx)`.
    pub fn apply(&self, global: Tensor<2>, local: Tensor<2>, device: &Device) -> Tensor<2> {
        let b = self.batch;
        let zeros = Tensor::<2>::zeros([b, 1], device);
        let local0 = Tensor::cat(vec![local, zeros], 1);
        let bw_idx =
            Tensor::<2, Int>::from_data(TensorData::new(self.bw_idx.clone(), [b, self.k]), device);
        let bw = local0.clone().gather(1, bw_idx).sum_dim(1);
        let ext = Tensor::cat(vec![local0, bw], 1);
        let add_idx = Tensor::<2, Int>::from_data(
            TensorData::new(self.add_idx.clone(), [b, self.lg]),
            device,
        );
        global + ext.gather(1, add_idx)
    }
}
