//! HAMT as a [`Policy`] (`Seq2SeqCMTAgent.rollout` with `ob_type = 'pano'` of
//! <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/r2r/agent_cmt.py>): the
//! observation tokens of each step (candidates, STOP, the other views), one history token per
//! decision, the teacher by step index along the episode path, and one-hop moves.
//!
//! The history token of step t needs the action chosen at t; the [`Policy`] trait reports the
//! move through [`Policy::update`], so the token is computed at the start of the next
//! [`Policy::score`] (from what step t saw and the candidate taken) — the same inputs, position
//! id and order as the reference, which computes it just before moving.

pub mod tokens;

use burn::tensor::{Bool, Device, Int, Tensor, TensorData};
use obvln_env::{Episode, Observation};
use obvln_hamt::{
    DecisionInput, HistoryInput, HistoryStep, LanguageInput, NavCMT, StepTokens, TextContext,
};
use obvln_vlnbert::init;

use crate::AgentError;
use crate::policy::{Move, Policy, Scores, TeacherStep};
use crate::rollout::Feedback;
use crate::timing;
pub use tokens::{LeftNode, ObTokens, observation_tokens};

/// HAMT's agent settings (`--max_instr_len`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HamtAgentConfig {
    /// Instructions are cut to this many tokens (run_r2r.sh: 60; the final [SEP] of longer ones
    /// is lost, as in the reference).
    pub max_instr_len: usize,
}

impl Default for HamtAgentConfig {
    fn default() -> Self {
        Self { max_instr_len: 60 }
    }
}

/// HAMT as a [`Policy`].
pub struct HamtPolicy<'a> {
    pub model: &'a NavCMT,
    pub config: HamtAgentConfig,
    pub device: Device,
}

/// The batch's text and the global history token, computed once per rollout.
#[derive(Debug, Clone)]
pub struct HamtInstructions {
    /// The language pass's output with the first cross-modal layer's projections of it.
    pub text: TextContext,
    pub txt_masks: Tensor<2, Bool>,
    /// `[B, D]` the global history token.
    pub global: Tensor<2>,
}

/// Per-episode state: the history tokens so far and what the last decision left behind.
#[derive(Debug, Clone, Default)]
pub struct HamtState {
    /// `[1, D]` per step taken (the global token is not included).
    pub history: Vec<Tensor<2>>,
    /// The node the agent decided at last, kept until the move is known.
    pub left: Option<LeftNode>,
    /// The history inputs of the last move (computed into a token at the next score).
    pub pending: Option<tokens::PendingStep>,
    /// Moves taken (the next history position id).
    pub moves: usize,
}

fn float<const D: usize>(data: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

impl HamtPolicy<'_> {
    /// History tokens of the items with a pending move, batched by position id.
    fn flush_history(&self, states: &mut [HamtState], ended: &[bool]) -> Result<(), AgentError> {
        let device = &self.device;
        let mut by_step: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
        for (i, s) in states.iter().enumerate() {
            if let Some(p) = &s.pending
                && !ended[i]
            {
                by_step.entry(p.step).or_default().push(i);
            }
        }
        for (step, items) in by_step {
            let n = items.len();
            let first = states[items[0]]
                .pending
                .as_ref()
                .map(|p| p.img.len())
                .unwrap_or(0);
            let (f, views) = (first, tokens::VIEWS);
            let (mut img, mut ang, mut pimg, mut pang) = (
                Vec::with_capacity(n * f),
                Vec::with_capacity(n * 4),
                Vec::with_capacity(n * views * f),
                Vec::with_capacity(n * views * 4),
            );
            for &i in &items {
                let p = states[i].pending.as_ref().expect("grouped above");
                img.extend_from_slice(&p.img);
                ang.extend_from_slice(&p.angle);
                pimg.extend_from_slice(&p.pano);
                pang.extend(p.pano_angles.iter().flatten());
            }
            let input = HistoryInput::Step(HistoryStep {
                img_feats: float(img, [n, f], device),
                ang_feats: float(ang, [n, 4], device),
                pano_img_feats: Some(float(pimg, [n, views, f], device)),
                pano_ang_feats: Some(float(pang, [n, views, 4], device)),
                step,
            });
            let tok = timing::model(device, || self.model.history(input))?;
            for (row, &i) in items.iter().enumerate() {
                states[i].history.push(tok.clone().narrow(0, row, 1));
                states[i].pending = None;
            }
        }
        Ok(())
    }
}

impl Policy for HamtPolicy<'_> {
    type State = HamtState;
    type Instructions = HamtInstructions;
    const MOVES_AT_LAST_STEP: bool = true;

    fn start(&self, _ob: &Observation) -> HamtState {
        HamtState::default()
    }

    /// Mode `language` and the global history token.
    fn encode_instructions(&self, eps: &[Episode]) -> Result<HamtInstructions, AgentError> {
        let b = eps.len();
        let (txt_ids, txt_masks) =
            crate::policy::instruction_batch(eps, self.config.max_instr_len, &self.device);
        let (text, global) = timing::model(&self.device, || {
            let txt_embeds = self.model.language(LanguageInput {
                txt_ids,
                txt_masks: txt_masks.clone(),
            });
            let global = self.model.history(HistoryInput::Global { batch: b });
            (self.model.text_context(txt_embeds), global)
        });
        let global = global?;
        Ok(HamtInstructions {
            text,
            txt_masks,
            global,
        })
    }

    /// The pending history tokens, then the visual pass over history ‖ observation tokens.
    fn score(
        &self,
        ins: &HamtInstructions,
        states: &mut [HamtState],
        obs: &[Observation],
        ended: &[bool],
        _t: usize,
        _with_states: bool,
    ) -> Result<Scores, AgentError> {
        let b = states.len();
        let device = &self.device;
        self.flush_history(states, ended)?;
        for i in 0..b {
            if !ended[i] {
                states[i].left = Some(LeftNode::at(&obs[i]));
            }
        }

        // observation tokens, padded
        let toks: Vec<ObTokens> = obs.iter().map(observation_tokens).collect();
        let n = toks.iter().map(ObTokens::len).max().unwrap_or(1).max(1);
        let f = obs.first().map(|o| o.feature_dim).unwrap_or(0);
        let mut img = vec![0f32; b * n * f];
        let mut ang = vec![0f32; b * n * 4];
        let mut nav = vec![0i64; b * n];
        let mut lens = Vec::with_capacity(b);
        for (i, tk) in toks.iter().enumerate() {
            img[i * n * f..i * n * f + tk.img.len()].copy_from_slice(&tk.img);
            for (j, a) in tk.angles.iter().enumerate() {
                ang[(i * n + j) * 4..(i * n + j + 1) * 4].copy_from_slice(a);
            }
            nav[i * n..i * n + tk.len()].copy_from_slice(&tk.nav_types);
            lens.push(tk.len());
        }

        // history: the global token, then the item's steps, zero-padded
        let t_max = 1 + states.iter().map(|s| s.history.len()).max().unwrap_or(0);
        let d = ins.global.dims()[1];
        let rows: Vec<Tensor<2>> = states
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let mut r = vec![ins.global.clone().narrow(0, i, 1)];
                r.extend(s.history.iter().cloned());
                let pad = t_max - r.len();
                if pad > 0 {
                    r.push(Tensor::zeros([pad, d], device));
                }
                Tensor::cat(r, 0)
            })
            .collect();
        let hist_lens: Vec<usize> = states.iter().map(|s| 1 + s.history.len()).collect();
        let input = DecisionInput {
            text: ins.text.clone(),
            step: StepTokens {
                txt_masks: ins.txt_masks.clone(),
                hist_embeds: Tensor::stack(rows, 0),
                hist_masks: init::seq_masks(&hist_lens, t_max, device),
                ob_img_feats: float(img, [b, n, f], device),
                ob_ang_feats: float(ang, [b, n, 4], device),
                ob_nav_types: Tensor::<2, Int>::from_data(TensorData::new(nav, [b, n]), device),
                ob_masks: init::seq_masks(&lens, n, device),
            },
        };
        let out = timing::model(device, || self.model.decide(input))?;
        Ok(Scores {
            logits: out.act_logits,
            states: Some(out.states),
        })
    }

    /// Teacher forcing: the candidate leading to `path[t + 1]`, STOP at the path's end (the
    /// reference's rule by step index). Otherwise the first hop of a shortest path to the
    /// episode's last path node on the episode's graph.
    fn teacher(
        &self,
        _state: &HamtState,
        ob: &Observation,
        ep: &Episode,
        step: TeacherStep,
        env_distance: &dyn Fn(&str, &str) -> f64,
    ) -> i64 {
        let stop = ob.candidates.len() as i64;
        let target = if step.imitation {
            match ep.path.get(step.t + 1) {
                Some(v) => v.clone(),
                None => return stop,
            }
        } else {
            let Some(goal) = ep.path.last() else {
                return stop;
            };
            if ob.viewpoint == *goal {
                return stop;
            }
            let best = ob
                .candidates
                .iter()
                .map(|c| {
                    let via = env_distance(&ob.viewpoint, &c.viewpoint)
                        + env_distance(&c.viewpoint, goal);
                    (via, c.viewpoint.clone())
                })
                .filter(|(d, _)| d.is_finite())
                .min_by(|a, b| a.0.total_cmp(&b.0));
            match best {
                Some((_, v)) => v,
                None => return stop,
            }
        };
        ob.candidates
            .iter()
            .position(|c| c.viewpoint == target)
            .map(|k| k as i64)
            .unwrap_or(stop)
    }

    fn decide(
        &self,
        _state: &HamtState,
        ob: &Observation,
        _ep: &Episode,
        _feedback: Feedback,
        a: usize,
    ) -> Move {
        match ob.candidates.get(a) {
            Some(c) => Move::Walk(vec![c.viewpoint.clone()]),
            None => Move::Stop,
        }
    }

    /// The move is known now: the history inputs of the node left, with the taken candidate's
    /// angle.
    fn update(&self, state: &mut HamtState, ob: &Observation) {
        if let Some(left) = state.left.take() {
            state.pending = Some(left.into_step(&ob.viewpoint, state.moves));
            state.moves += 1;
        }
    }
}
