//! `NavCMT` and its three modes (`language`, `history`, `visual`):
//! <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vilmodel_cmt.py>, with the
//! feature dropout and the critic state of the `VLNBertCMT` wrapper
//! (<https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/model_HAMT.py>).

use burn::module::Module;
use burn::nn::Dropout;
use burn::tensor::{Bool, Device, Int, Tensor};
use obvln_vlnbert::{BertEmbeddings, BertEmbeddingsConfig, init};

use crate::heads::NextActionPrediction;
use crate::history_embeddings::HistoryEmbeddings;
use crate::image_embeddings::ImageEmbeddings;
use crate::lxrt::{LxmertEncoder, TextContext};
use crate::{Critic, HamtConfig, HamtError};

/// Mode `language` input.
#[derive(Debug, Clone)]
pub struct LanguageInput {
    /// `[B, Lt]` WordPiece ids.
    pub txt_ids: Tensor<2, Int>,
    /// `[B, Lt]` true = real token.
    pub txt_masks: Tensor<2, Bool>,
}

/// One history step as the agent records it after choosing an action at step `step`.
#[derive(Debug, Clone)]
pub struct HistoryStep {
    /// `[B, F]` feature of the view the agent faces.
    pub img_feats: Tensor<2>,
    /// `[B, A]` angle feature of the chosen candidate (zeros for stop / ended).
    pub ang_feats: Tensor<2>,
    /// `[B, V, F]` the step's panorama (needed with `hist_enc_pano`, ignored otherwise).
    pub pano_img_feats: Option<Tensor<3>>,
    /// `[B, V, A]`.
    pub pano_ang_feats: Option<Tensor<3>>,
    /// Position id (the step index t, `< max_action_steps`).
    pub step: usize,
}

/// Mode `history` input: the global token, or the token of one step.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // built and consumed once per call, never stored
pub enum HistoryInput {
    /// The global history token, expanded to `batch` rows (one dropout mask shared by all rows,
    /// as the reference computes it once and expands).
    Global {
        batch: usize,
    },
    Step(HistoryStep),
}

/// Mode `visual` input (one step).
#[derive(Debug, Clone)]
pub struct VisualInput {
    /// `[B, Lt, D]` from [`NavCMT::language`].
    pub txt_embeds: Tensor<3>,
    pub step: StepTokens,
}

/// The per-step inputs of a visual pass besides the text.
#[derive(Debug, Clone)]
pub struct StepTokens {
    /// `[B, Lt]`.
    pub txt_masks: Tensor<2, Bool>,
    /// `[B, T, D]`: the global token then one token per step.
    pub hist_embeds: Tensor<3>,
    /// `[B, T]` true = valid (`position < hist_lens`).
    pub hist_masks: Tensor<2, Bool>,
    /// `[B, N, F]` raw features of the observation tokens.
    pub ob_img_feats: Tensor<3>,
    /// `[B, N, A]`.
    pub ob_ang_feats: Tensor<3>,
    /// `[B, N]` 0 non-navigable view / padding, 1 candidate, 2 stop.
    pub ob_nav_types: Tensor<2, Int>,
    /// `[B, N]` true = valid token.
    pub ob_masks: Tensor<2, Bool>,
}

/// [`NavCMT::decide`] input: the rollout's text and one step.
#[derive(Debug, Clone)]
pub struct DecisionInput {
    /// From [`NavCMT::text_context`] over the [`NavCMT::language`] output.
    pub text: TextContext,
    pub step: StepTokens,
}

/// [`NavCMT::decide`] output: what a policy reads of a step.
#[derive(Debug, Clone)]
pub struct Decision {
    /// `[B, N]`, −inf where `ob_nav_types == 0`.
    pub act_logits: Tensor<2>,
    /// `[B, D]` the critic's input `txt[:, 0] ⊙ hist[:, 0]`.
    pub states: Tensor<2>,
}

/// Mode `visual` output.
#[derive(Debug, Clone)]
pub struct VisualOutput {
    /// `[B, N]`, −inf where `ob_nav_types == 0`.
    pub act_logits: Tensor<2>,
    /// `[B, Lt, D]` text after the cross-modal layers.
    pub txt_embeds: Tensor<3>,
    /// `[B, T, D]` history after the cross-modal layers.
    pub hist_embeds: Tensor<3>,
    /// `[B, N, D]` observation tokens after the cross-modal layers.
    pub ob_embeds: Tensor<3>,
    /// `[B, D]` the critic's input `txt[:, 0] ⊙ hist[:, 0]`.
    pub states: Tensor<2>,
}

/// The HAMT navigation model; field names = official module names (keys `vln_bert.<field>…` in
/// the fine-tuned checkpoints).
#[derive(Module, Debug)]
pub struct NavCMT {
    pub embeddings: BertEmbeddings,
    pub img_embeddings: ImageEmbeddings,
    pub hist_embeddings: HistoryEmbeddings,
    pub encoder: LxmertEncoder,
    pub next_action: NextActionPrediction,
    /// `VLNBertCMT.drop_env` (dropout on raw image features; no parameters).
    pub drop_env: Dropout,
    pub fix_lang_embedding: bool,
    pub fix_hist_embedding: bool,
    pub fix_obs_embedding: bool,
}

impl HamtConfig {
    /// Builds the model with `BertPreTrainedModel._init_weights` initialisation (seed the device
    /// for reproducibility: parameters are drawn in field order).
    pub fn init(&self, device: &Device) -> NavCMT {
        NavCMT {
            embeddings: BertEmbeddingsConfig::new(self.bert.clone()).init(device),
            img_embeddings: ImageEmbeddings::new(self, device),
            hist_embeddings: HistoryEmbeddings::new(self, device),
            encoder: LxmertEncoder::new(self, device),
            next_action: NextActionPrediction::new(self, device),
            drop_env: init::dropout(self.feat_dropout),
            fix_lang_embedding: self.fix_lang_embedding,
            fix_hist_embedding: self.fix_hist_embedding,
            fix_obs_embedding: self.fix_obs_embedding,
        }
    }

    /// The critic (PyTorch default init).
    pub fn init_critic(&self, device: &Device) -> Critic {
        Critic::new(self, device)
    }
}

fn shape_err(what: &str, expected: String, got: String) -> HamtError {
    HamtError::Shape {
        what: what.into(),
        expected,
        got,
    }
}

/// A copy of `module` whose parameters record no autodiff graph, for the passes the reference
/// detaches. Detaching the output of a recorded pass is not enough in burn: its autodiff frees a
/// graph only when a backward runs through it, and the frozen layers' graph is one that none does
/// (it kept 1.4 GB per base training iteration). Dropout still applies: the device is unchanged.
fn untracked<M: Module>(module: &M) -> M {
    module.clone().no_grad()
}

impl NavCMT {
    /// Mode `language`: embeddings and the language layers, `[B, Lt, D]`; with
    /// `fix_lang_embedding` computed without a graph (the reference's `detach`,
    /// [vilmodel_cmt.py](https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vilmodel_cmt.py#L643)).
    pub fn language(&self, input: LanguageInput) -> Tensor<3> {
        let masks = init::extend_neg_masks(input.txt_masks);
        if self.fix_lang_embedding {
            let e = untracked(&self.embeddings).forward(input.txt_ids);
            untracked(&self.encoder).language(e, masks)
        } else {
            let e = self.embeddings.forward(input.txt_ids);
            self.encoder.language(e, masks)
        }
    }

    /// Mode `history` (with `drop_env` on the image features): `[B, D]`; with
    /// `fix_hist_embedding` computed without a graph (the reference's `detach`).
    pub fn history(&self, input: HistoryInput) -> Result<Tensor<2>, HamtError> {
        let frozen;
        let he = if self.fix_hist_embedding {
            frozen = untracked(&self.hist_embeddings);
            &frozen
        } else {
            &self.hist_embeddings
        };
        let h = match input {
            HistoryInput::Global { batch } => he.global().repeat_dim(0, batch),
            HistoryInput::Step(s) => {
                let rows = self.hist_embeddings.position_embeddings.weight.dims()[0];
                if s.step >= rows {
                    return Err(shape_err(
                        "history step",
                        format!("< max_action_steps = {rows}"),
                        s.step.to_string(),
                    ));
                }
                let [b, _] = s.img_feats.dims();
                let pano = match (he.encodes_pano(), s.pano_img_feats, s.pano_ang_feats) {
                    (false, _, _) => None,
                    (true, Some(img), Some(ang)) => {
                        let [bi, v, _] = img.dims();
                        let [ba, va, _] = ang.dims();
                        if (bi, ba, va) != (b, b, v) {
                            return Err(shape_err(
                                "history pano features",
                                format!("[{b}, V, F] and [{b}, V, A]"),
                                format!("{:?} and {:?}", img.dims(), ang.dims()),
                            ));
                        }
                        Some((self.drop_env.forward(img), ang))
                    }
                    (true, _, _) => {
                        return Err(shape_err(
                            "history pano features",
                            "image and angle features of the panorama (hist_enc_pano)".into(),
                            "none".into(),
                        ));
                    }
                };
                he.step(
                    self.drop_env.forward(s.img_feats),
                    s.ang_feats,
                    s.step,
                    pano,
                )
            }
        };
        Ok(h)
    }

    /// Mode `visual`: observation embeddings (with `drop_env`), the cross-modal layers over text
    /// and history ‖ observations, the action logits (`act_pred_token = ob_txt`) and the critic
    /// state.
    pub fn visual(&self, input: VisualInput) -> Result<VisualOutput, HamtError> {
        let [_, t, _] = input.step.hist_embeds.dims();
        let [_, n, _] = input.step.ob_img_feats.dims();
        let (ext_txt, visn, ext_visn, nav0) =
            self.step_tokens(input.txt_embeds.dims(), input.step)?;
        let (txt, visn) = self
            .encoder
            .cross_modal(input.txt_embeds, ext_txt, visn, ext_visn);
        let hist = visn.clone().narrow(1, 0, t);
        let ob = visn.narrow(1, t, n);
        let (act_logits, states) = self.heads(&txt, &hist, &ob, nav0);
        Ok(VisualOutput {
            act_logits,
            txt_embeds: txt,
            hist_embeds: hist,
            ob_embeds: ob,
            states,
        })
    }

    /// The rollout's text for [`Self::decide`]: the first cross-modal layer's projections of the
    /// language pass's output, computed once.
    pub fn text_context(&self, txt_embeds: Tensor<3>) -> TextContext {
        self.encoder.text_context(txt_embeds)
    }

    /// Mode `visual` for a policy's decision: the same action logits and critic state as
    /// [`Self::visual`] (same operations on the rows they depend on), with the first layer's text
    /// projections taken from `input.text` and the last layer's text computed for `[CLS]` only,
    /// the one text row they read.
    pub fn decide(&self, input: DecisionInput) -> Result<Decision, HamtError> {
        let [_, t, _] = input.step.hist_embeds.dims();
        let [_, n, _] = input.step.ob_img_feats.dims();
        let (ext_txt, visn, ext_visn, nav0) =
            self.step_tokens(input.text.text.dims(), input.step)?;
        let (cls, visn) = self
            .encoder
            .cross_modal_cls(&input.text, ext_txt, visn, ext_visn);
        let hist = visn.clone().narrow(1, 0, t);
        let ob = visn.narrow(1, t, n);
        let (act_logits, states) = self.heads(&cls, &hist, &ob, nav0);
        Ok(Decision { act_logits, states })
    }

    /// Shape checks, the additive masks, the observation embeddings and the history ‖
    /// observation sequence of one visual pass; `nav0` marks the non-navigable tokens.
    #[allow(clippy::type_complexity)]
    fn step_tokens(
        &self,
        [b, lt, _]: [usize; 3],
        input: StepTokens,
    ) -> Result<(Tensor<4>, Tensor<3>, Tensor<4>, Tensor<2, Bool>), HamtError> {
        let [bh, t, _] = input.hist_embeds.dims();
        let [bo, n, _] = input.ob_img_feats.dims();
        let checks = [
            ("txt_masks", input.txt_masks.dims(), [b, lt]),
            ("hist_masks", input.hist_masks.dims(), [b, t]),
            ("ob_nav_types", input.ob_nav_types.dims(), [b, n]),
            ("ob_masks", input.ob_masks.dims(), [b, n]),
        ];
        if bh != b || bo != b {
            return Err(shape_err(
                "visual batch (hist_embeds, ob_img_feats)",
                format!("batch {b} of txt_embeds"),
                format!("{bh}, {bo}"),
            ));
        }
        for (what, got, want) in checks {
            if got != want {
                return Err(shape_err(what, format!("{want:?}"), format!("{got:?}")));
            }
        }
        let ext_txt = init::extend_neg_masks(input.txt_masks);
        let ext_hist = init::extend_neg_masks(input.hist_masks);
        let ext_ob = init::extend_neg_masks(input.ob_masks);
        let nav0 = input.ob_nav_types.clone().equal_elem(0);
        let ob_img_feats = self.drop_env.forward(input.ob_img_feats);
        let ob = if self.fix_obs_embedding {
            untracked(&self.img_embeddings).forward(
                ob_img_feats,
                input.ob_ang_feats,
                untracked(&self.embeddings).token_type_row(1),
                input.ob_nav_types,
            )
        } else {
            self.img_embeddings.forward(
                ob_img_feats,
                input.ob_ang_feats,
                self.embeddings.token_type_row(1),
                input.ob_nav_types,
            )
        };
        let visn = Tensor::cat(vec![input.hist_embeds, ob], 1);
        let ext_visn = Tensor::cat(vec![ext_hist, ext_ob], 3);
        Ok((ext_txt, visn, ext_visn, nav0))
    }

    /// Action logits (`ob ⊙ txt[CLS]`, −inf at `nav0`) and the critic state `txt[CLS] ⊙ hist[0]`.
    fn heads(
        &self,
        txt: &Tensor<3>,
        hist: &Tensor<3>,
        ob: &Tensor<3>,
        nav0: Tensor<2, Bool>,
    ) -> (Tensor<2>, Tensor<2>) {
        let [b, n, d] = ob.dims();
        let cls = txt.clone().narrow(1, 0, 1);
        let act_logits = self
            .next_action
            .forward(ob.clone() * cls.clone())
            .reshape([b, n])
            .mask_fill(nav0, f32::NEG_INFINITY);
        let states = cls.reshape([b, d]) * hist.clone().narrow(1, 0, 1).reshape([b, d]);
        (act_logits, states)
    }
}
