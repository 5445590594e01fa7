//! `cargo xtask bench duet-step`: one synthetic DUET training rollout at a given config.
//!
//! Language encoding of 44 tokens, then 6 steps of panorama (36 views, the first 4 navigable) and
//! navigation (map of stop + (t+1) visited + 4 unvisited slots), cross-entropy on the fused logits
//! summed over steps, backward, AdamW step. Visited-node embeddings are the masked-mean panorama
//! embedding of the step they were visited (kept in the graph across steps); the 4 unvisited nodes
//! are this step's candidate tokens; the target is the first unvisited slot. The same rollout as the
//! PyTorch script the note names, at equal shapes.

use anyhow::Result;
use burn::optim::GradientsParams;
use burn::tensor::activation::log_softmax;
use burn::tensor::{Bool, Device, Distribution, Int, Tensor, TensorData};
use clap::Args;
use obvln_duet::{DuetConfig, GlocalTextPathNavCMT, LanguageInput, NavigationInput, PanoramaInput};
use obvln_vlnbert::DeviceSpec;

#[derive(Args, Debug)]
pub struct BenchDuetArgs {
    /// cpu (= flex, pure-Rust), tch-cpu or tch-cuda[:N].
    #[arg(long, default_value = "flex")]
    pub device: DeviceSpec,
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Navigation steps per rollout.
    #[arg(long, default_value_t = 6)]
    pub steps: usize,
    #[arg(long, default_value_t = 1)]
    pub warmup: usize,
    #[arg(long, default_value_t = 3)]
    pub iters: usize,
    /// Model size: `base` (official R2R) or `tiny`.
    #[arg(long, default_value = "base")]
    pub preset: String,
    /// `fp32` or `bf16` (matmuls and attention products in bf16, the rest fp32).
    #[arg(long, default_value = "fp32")]
    pub precision: obvln_vlnbert::Precision,
}

const LT: usize = 44;
const LP: usize = 36;
const NC: usize = 4;

fn int2(data: Vec<i64>, shape: [usize; 2], device: &Device) -> Tensor<2, Int> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

fn bool2(data: Vec<bool>, shape: [usize; 2], device: &Device) -> Tensor<2, Bool> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

fn rand3(shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::random(shape, Distribution::Uniform(0.0, 1.0), device)
}

/// One rollout's summed cross-entropy (the graph is kept for backward).
fn rollout_loss(
    model: &GlocalTextPathNavCMT,
    cfg: &DuetConfig,
    b: usize,
    steps: usize,
    device: &Device,
) -> Result<Tensor<1>> {
    let h = cfg.bert.hidden_size;
    // fixed pseudo-random token ids (Knuth's multiplicative hash), never [PAD]
    let ids: Vec<i64> = (0..(b * LT) as u64)
        .map(|i| {
            1 + ((i.wrapping_mul(2_654_435_761) >> 7) % (cfg.bert.vocab_size as u64 - 1)) as i64
        })
        .collect();
    let txt_ids = int2(ids, [b, LT], device);
    let txt_masks = bool2(vec![true; b * LT], [b, LT], device);
    let txt_embeds = model.language(LanguageInput {
        txt_ids,
        txt_masks: txt_masks.clone(),
    });
    let text_context = model.text_context(txt_embeds.clone());
    let mut visited: Vec<Tensor<2>> = Vec::new();
    let mut loss = Tensor::<1>::zeros([1], device);
    for t in 0..steps {
        let view = Tensor::<3>::random(
            [b, LP, cfg.image_feat_size],
            Distribution::Normal(0.0, 1.0),
            device,
        );
        let loc = rand3([b, LP, 7], device);
        let nav: Vec<i64> = (0..b * LP).map(|i| (i % LP < NC) as i64).collect();
        let pano = model.panorama(PanoramaInput {
            view_img_fts: view,
            loc_fts: loc,
            nav_types: int2(nav.clone(), [b, LP], device),
            view_lens: vec![LP; b],
        })?;
        // every view is valid here, so the masked mean is the plain mean
        visited.push(pano.pano_embeds.clone().mean_dim(1).reshape([b, h]));
        let nv = t + 1;
        let lg = 1 + nv + NC;
        let gmap_img = Tensor::cat(
            vec![
                Tensor::<3>::zeros([b, 1, h], device),
                Tensor::stack(visited.clone(), 1),
                pano.pano_embeds.clone().narrow(1, 0, NC),
            ],
            1,
        );
        let ids: Vec<Option<i64>> = std::iter::once(None)
            .chain((0..nv as i64).map(Some))
            .chain((100..100 + NC as i64).map(Some))
            .collect();
        let step_ids: Vec<i64> = (0..b)
            .flat_map(|_| {
                std::iter::once(0)
                    .chain(1..=nv as i64)
                    .chain(std::iter::repeat_n(0, NC))
            })
            .collect();
        let dists = rand3([b, lg, lg], device).mul_scalar(10.0);
        let visited_mask: Vec<bool> = (0..b * lg).map(|i| (1..=nv).contains(&(i % lg))).collect();
        let vp_img = Tensor::cat(
            vec![Tensor::<3>::zeros([b, 1, h], device), pano.pano_embeds],
            1,
        );
        let vp_nav: Vec<bool> = (0..b * (LP + 1)).map(|i| i % (LP + 1) <= NC).collect();
        let cands: Vec<Option<i64>> = std::iter::once(None)
            .chain((100..100 + NC as i64).map(Some))
            .chain(std::iter::repeat_n(None, LP - NC))
            .collect();
        let out = model.navigation(NavigationInput {
            txt_embeds: txt_embeds.clone(),
            txt_masks: txt_masks.clone(),
            text_context: Some(text_context.clone()),
            gmap_img_embeds: gmap_img,
            gmap_step_ids: int2(step_ids, [b, lg], device),
            gmap_pos_fts: rand3([b, lg, 7], device),
            gmap_masks: bool2(vec![true; b * lg], [b, lg], device),
            gmap_pair_dists: dists,
            gmap_visited_masks: bool2(visited_mask.clone(), [b, lg], device),
            gmap_visited_host: Some(visited_mask),
            gmap_vpids: vec![ids; b],
            vp_img_embeds: vp_img,
            vp_pos_fts: rand3([b, LP + 1, 14], device),
            vp_masks: bool2(vec![true; b * (LP + 1)], [b, LP + 1], device),
            vp_nav_masks: bool2(vp_nav, [b, LP + 1], device),
            vp_cand_vpids: vec![cands; b],
        })?;
        let target = int2(vec![(1 + nv) as i64; b], [b, 1], device);
        let ce = log_softmax(out.fused_logits, 1)
            .gather(1, target)
            .mean()
            .neg();
        loss = loss + ce;
    }
    Ok(loss)
}

fn first_param_value(model: &GlocalTextPathNavCMT) -> f32 {
    model
        .embeddings
        .word_embeddings
        .weight
        .val()
        .slice([0..1, 0..1])
        .into_scalar()
}

pub fn run(a: BenchDuetArgs) -> Result<()> {
    let device = a.device.device()?.autodiff();
    let cfg = match a.preset.as_str() {
        "base" => DuetConfig::base(),
        "tiny" => DuetConfig::tiny(),
        other => anyhow::bail!("--preset {other:?}: expected base or tiny"),
    };
    let mut model = cfg.init(&device);
    let mut optim = train::optim::adamw(train::optim::AdamWSettings {
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-5,
        weight_decay: 0.0,
    });
    let mut times = Vec::new();
    for i in 0..a.warmup + a.iters {
        let mut phases = crate::bench::Phases::start();
        let loss = obvln_vlnbert::autocast(a.precision, || {
            rollout_loss(&model, &cfg, a.batch, a.steps, &device)
        })?;
        let value: f32 = loss.clone().into_scalar();
        phases.forward_done();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        phases.backward_done();
        model = optim.step(1e-5, model, grads);
        // the step is lazy on some backends: read one value back so its time is counted here
        let _ = first_param_value(&model);
        let dt = phases.finish(i, value);
        if i >= a.warmup {
            times.push(dt);
        }
    }
    crate::bench::report(
        "obvln-duet",
        &a.device.to_string(),
        &a.preset.clone(),
        a.precision,
        a.batch,
        a.steps,
        times,
    );
    Ok(())
}
