//! `cargo xtask bench hamt-step`: one synthetic HAMT training iteration (spec of `Seq2SeqCMTAgent.train`
//! in <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/r2r/agent_cmt.py>, feedback
//! `sample`): a teacher-forced rollout with the imitation loss (weight 0.2), then a sampled rollout
//! with A2C, one backward over the sum, gradient clipping of NavCMT at 40, and one AdamW step for
//! NavCMT and one for the critic.
//!
//! Each rollout: a language pass over 60 tokens; 6 steps of a visual pass over the history so far
//! and 37 observation tokens (4 candidates, stop, 32 other views), then the history token of the
//! step (its view, the chosen direction, the 36-view panorama). The sampled rollout draws actions
//! from the softmax, with fixed rewards and an extra visual pass for the bootstrap value. No sample
//! ends early. The same iteration as the PyTorch script the README names, at equal shapes.

use anyhow::Result;
use burn::optim::GradientsParams;
use burn::tensor::activation::{log_softmax, softmax};
use burn::tensor::{Bool, Device, Distribution, Int, Tensor, TensorData};
use clap::{Args, ValueEnum};
use obvln_hamt::{
    Critic, Decision, DecisionInput, HamtConfig, HistoryInput, HistoryStep, LanguageInput, NavCMT,
    StepTokens, TextContext,
};
use obvln_vlnbert::{DeviceSpec, init};

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum HamtPreset {
    /// run_r2r.sh sizes (NavCMT 170,431,489 parameters).
    Base,
    /// The small test configuration.
    Tiny,
}

#[derive(Args, Debug)]
pub struct BenchHamtArgs {
    /// cpu (= flex, pure-Rust), tch-cpu or tch-cuda[:N].
    #[arg(long, default_value = "flex")]
    pub device: DeviceSpec,
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Steps per rollout.
    #[arg(long, default_value_t = 6)]
    pub steps: usize,
    #[arg(long, default_value_t = 1)]
    pub warmup: usize,
    #[arg(long, default_value_t = 3)]
    pub iters: usize,
    #[arg(long, value_enum, default_value = "base")]
    pub preset: HamtPreset,
    /// `fp32` or `bf16` (matmuls and attention products in bf16, the rest fp32).
    #[arg(long, default_value = "fp32")]
    pub precision: obvln_vlnbert::Precision,
}

/// Text length (`max_instr_len` of run_r2r.sh).
const LT: usize = 60;
/// Candidates per observation.
const NC: usize = 4;
/// Views of a panorama.
const VIEWS: usize = 36;
/// Observation tokens: candidates, stop, the other views.
const N_OB: usize = NC + 1 + (VIEWS - NC);
const ML_WEIGHT: f64 = 0.2;
const GAMMA: f64 = 0.9;
const ENTROPY_WEIGHT: f64 = 0.01;
const CLIP_NORM: f64 = 40.0;

fn int2(data: Vec<i64>, shape: [usize; 2], device: &Device) -> Tensor<2, Int> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

fn bool2(data: Vec<bool>, shape: [usize; 2], device: &Device) -> Tensor<2, Bool> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

fn normal<const D: usize>(shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Normal(0.0, 1.0), device)
}

/// A fixed pseudo-random stream (Knuth's multiplicative hash).
fn hash(i: u64) -> u64 {
    i.wrapping_mul(2_654_435_761) >> 7
}

/// The observation and history inputs of one step (made outside the model, as the env does).
struct StepInputs {
    ob_img: Tensor<3>,
    ob_ang: Tensor<3>,
    hist_img: Tensor<2>,
    hist_ang: Tensor<2>,
    pano_img: Tensor<3>,
    pano_ang: Tensor<3>,
}

fn step_inputs(cfg: &HamtConfig, b: usize, device: &Device) -> StepInputs {
    let (f, a) = (cfg.image_feat_size, cfg.angle_feat_size);
    // the stop token has zero image and angle features
    let zero_stop = |t: Tensor<3>| {
        let w = t.dims()[2];
        t.slice_assign([0..b, NC..NC + 1, 0..w], Tensor::zeros([b, 1, w], device))
    };
    StepInputs {
        ob_img: zero_stop(normal([b, N_OB, f], device)),
        ob_ang: zero_stop(normal([b, N_OB, a], device)),
        hist_img: normal([b, f], device),
        hist_ang: normal([b, a], device),
        pano_img: normal([b, VIEWS, f], device),
        pano_ang: normal([b, VIEWS, a], device),
    }
}

struct Episode {
    txt_ids: Tensor<2, Int>,
    txt_masks: Tensor<2, Bool>,
    ob_nav: Tensor<2, Int>,
    ob_masks: Tensor<2, Bool>,
    steps: Vec<StepInputs>,
    /// Bootstrap observation after the last step.
    last: StepInputs,
}

fn episode(cfg: &HamtConfig, b: usize, steps: usize, seed: u64, device: &Device) -> Episode {
    let ids: Vec<i64> = (0..(b * LT) as u64)
        .map(|i| 1 + (hash(i + seed) % (cfg.bert.vocab_size as u64 - 1)) as i64)
        .collect();
    let nav: Vec<i64> = (0..b * N_OB)
        .map(|i| match i % N_OB {
            j if j < NC => 1,
            NC => 2,
            _ => 0,
        })
        .collect();
    Episode {
        txt_ids: int2(ids, [b, LT], device),
        txt_masks: bool2(vec![true; b * LT], [b, LT], device),
        ob_nav: int2(nav, [b, N_OB], device),
        ob_masks: bool2(vec![true; b * N_OB], [b, N_OB], device),
        steps: (0..steps).map(|_| step_inputs(cfg, b, device)).collect(),
        last: step_inputs(cfg, b, device),
    }
}

/// Visual pass of one step over the history so far (as the policy makes it: `decide`).
fn visual(
    model: &NavCMT,
    ep: &Episode,
    text: &TextContext,
    hist: &[Tensor<2>],
    ob: &StepInputs,
    device: &Device,
) -> Result<Decision> {
    let b = ep.txt_masks.dims()[0];
    Ok(model.decide(DecisionInput {
        text: text.clone(),
        step: StepTokens {
            txt_masks: ep.txt_masks.clone(),
            hist_embeds: Tensor::stack(hist.to_vec(), 1),
            hist_masks: init::seq_masks(&vec![hist.len(); b], hist.len(), device),
            ob_img_feats: ob.ob_img.clone(),
            ob_ang_feats: ob.ob_ang.clone(),
            ob_nav_types: ep.ob_nav.clone(),
            ob_masks: ep.ob_masks.clone(),
        },
    })?)
}

fn history_token(model: &NavCMT, s: &StepInputs, step: usize) -> Result<Tensor<2>> {
    Ok(model.history(HistoryInput::Step(HistoryStep {
        img_feats: s.hist_img.clone(),
        ang_feats: s.hist_ang.clone(),
        pano_img_feats: Some(s.pano_img.clone()),
        pano_ang_feats: Some(s.pano_ang.clone()),
        step,
    }))?)
}

/// Summed cross-entropy of a teacher-forced rollout (targets among the candidates and stop).
fn teacher_rollout(model: &NavCMT, ep: &Episode, device: &Device) -> Result<Tensor<1>> {
    let b = ep.txt_masks.dims()[0];
    let text = model.text_context(model.language(LanguageInput {
        txt_ids: ep.txt_ids.clone(),
        txt_masks: ep.txt_masks.clone(),
    }));
    let mut hist = vec![model.history(HistoryInput::Global { batch: b })?];
    let mut ml = Tensor::<1>::zeros([1], device);
    for (t, s) in ep.steps.iter().enumerate() {
        let out = visual(model, ep, &text, &hist, s, device)?;
        let target: Vec<i64> = (0..b)
            .map(|i| (hash((t * b + i) as u64) % (NC as u64 + 1)) as i64)
            .collect();
        let target = int2(target, [b, 1], device);
        ml = ml + log_softmax(out.act_logits, 1).gather(1, target).sum().neg();
        hist.push(history_token(model, s, t)?);
    }
    Ok(ml)
}

/// A2C loss of a sampled rollout, normalised by the number of steps taken (`normalize total`).
fn sampled_rollout(
    model: &NavCMT,
    critic: &Critic,
    ep: &Episode,
    seed: u64,
    device: &Device,
) -> Result<Tensor<1>> {
    let b = ep.txt_masks.dims()[0];
    let text = model.text_context(model.language(LanguageInput {
        txt_ids: ep.txt_ids.clone(),
        txt_masks: ep.txt_masks.clone(),
    }));
    let mut hist = vec![model.history(HistoryInput::Global { batch: b })?];
    let (mut log_probs, mut entropies, mut states, mut rewards) = (vec![], vec![], vec![], vec![]);
    for (t, s) in ep.steps.iter().enumerate() {
        let out = visual(model, ep, &text, &hist, s, device)?;
        let logits = out.act_logits;
        let ninf = logits.clone().equal_elem(f32::NEG_INFINITY);
        let logp = log_softmax(logits.clone(), 1);
        let p = softmax(logits, 1);
        // 0 · log 0 = 0 at the masked entries
        let entropy = (p.clone() * logp.clone().mask_fill(ninf, 0.0))
            .sum_dim(1)
            .neg();
        // sample on the host from the probabilities (inverse CDF of a fixed uniform stream)
        let probs: Vec<f32> = p.into_data().iter::<f32>().collect();
        let actions: Vec<i64> = (0..b)
            .map(|i| {
                let u = (hash(seed + (t * b + i) as u64) % 1_000_000) as f32 / 1e6;
                let row = &probs[i * N_OB..(i + 1) * N_OB];
                let mut acc = 0.0;
                row.iter()
                    .position(|&q| {
                        acc += q;
                        u < acc
                    })
                    .unwrap_or(NC) as i64
            })
            .collect();
        log_probs.push(logp.gather(1, int2(actions, [b, 1], device)).reshape([b]));
        entropies.push(entropy.reshape([b]));
        states.push(out.states);
        rewards.push(
            (0..b)
                .map(|i| (hash(seed * 31 + (t * b + i) as u64) % 400) as f32 / 100.0 - 2.0)
                .collect::<Vec<f32>>(),
        );
        hist.push(history_token(model, s, t)?);
    }
    let last = visual(model, ep, &text, &hist, &ep.last, device)?;
    let mut ret = critic.forward(last.states).detach();
    let mut rl = Tensor::<1>::zeros([1], device);
    for t in (0..ep.steps.len()).rev() {
        let r: Tensor<1> = Tensor::from_data(TensorData::new(rewards[t].clone(), [b]), device);
        ret = ret.mul_scalar(GAMMA) + r;
        let v = critic.forward(states[t].clone());
        let adv = (ret.clone() - v.clone()).detach();
        rl = rl
            + (log_probs[t].clone().neg() * adv).sum()
            + (ret.clone() - v).powi_scalar(2).sum().mul_scalar(0.5)
            - entropies[t].clone().sum().mul_scalar(ENTROPY_WEIGHT);
    }
    let total = (ep.steps.len() * b) as f64;
    Ok(rl.div_scalar(total))
}

fn first_param_value(model: &NavCMT) -> f32 {
    model
        .next_action
        .net
        .l0
        .weight
        .val()
        .slice([0..1, 0..1])
        .into_scalar()
}

pub fn run(a: BenchHamtArgs) -> Result<()> {
    let device = a.device.device()?.autodiff();
    device.seed(0);
    let cfg = match a.preset {
        HamtPreset::Base => HamtConfig::base(),
        HamtPreset::Tiny => HamtConfig::tiny(),
    };
    let mut model = cfg.init(&device);
    let mut critic = cfg.init_critic(&device);
    let mut optim = train::optim::adamw(train::optim::AdamWSettings {
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-5,
        weight_decay: 0.01,
    });
    let mut critic_optim = train::optim::adamw(train::optim::AdamWSettings {
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-5,
        weight_decay: 0.01,
    });
    let mut times = Vec::new();
    for i in 0..a.warmup + a.iters {
        let (ep_tf, ep_sample) = (
            episode(&cfg, a.batch, a.steps, 2 * i as u64, &device),
            episode(&cfg, a.batch, a.steps, 2 * i as u64 + 1, &device),
        );
        let mut phases = crate::bench::Phases::start();
        let (ml, rl) = obvln_vlnbert::autocast(a.precision, || -> Result<_> {
            let ml = teacher_rollout(&model, &ep_tf, &device)?;
            let rl = sampled_rollout(&model, &critic, &ep_sample, i as u64 * 7919, &device)?;
            Ok((ml, rl))
        })?;
        let loss = ml.mul_scalar(ML_WEIGHT / a.batch as f64) + rl;
        let value: f32 = loss.clone().into_scalar();
        phases.forward_done();
        let mut grads = loss.backward();
        let mut model_grads = GradientsParams::from_module(&mut grads, &model);
        let critic_grads = GradientsParams::from_module(&mut grads, &critic);
        train::params::clip_grad_norm(&model, &mut model_grads, CLIP_NORM);
        phases.backward_done();
        model = optim.step(1e-5, model, model_grads);
        critic = critic_optim.step(1e-5, critic, critic_grads);
        // the step is lazy on some backends: read one value back so its time is counted here
        let _ = first_param_value(&model);
        let dt = phases.finish(i, value);
        if i >= a.warmup {
            times.push(dt);
        }
    }
    crate::bench::report(
        "obvln-hamt",
        &a.device.to_string(),
        &format!("{:?}", a.preset),
        a.precision,
        a.batch,
        a.steps,
        times,
    );
    Ok(())
}
