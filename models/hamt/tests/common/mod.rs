//! Helpers shared by the test files (included with `mod common;`).
#![allow(dead_code)]

use burn::tensor::{Bool, Device, Distribution, Int, Tensor, TensorData};
use obvln_hamt::{
    HamtConfig, HistoryInput, HistoryStep, LanguageInput, NavCMT, StepTokens, VisualInput,
};
use obvln_vlnbert::init;

/// burn's device RNG is process-global: tests that draw from it (or seed it) run one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// This package's directory, read at run time (cargo sets it for tests): a test binary reused
/// from a shared target dir built in another checkout must still read this checkout's fixtures.
pub fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")))
}

pub fn rand2(shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::random(shape, Distribution::Normal(0.0, 1.0), device)
}

pub fn rand3(shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::random(shape, Distribution::Normal(0.0, 1.0), device)
}

pub fn int2(v: Vec<i64>, shape: [usize; 2], device: &Device) -> Tensor<2, Int> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

pub fn bool2(v: Vec<bool>, shape: [usize; 2], device: &Device) -> Tensor<2, Bool> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// A small episode step: B = 2, text of 5 / 3 tokens, 2 history steps (item 1 has one), 6
/// observation tokens (2 candidates, stop, 2 views, 1 padding for item 1).
pub struct Step {
    pub language: LanguageInput,
    pub steps: Vec<HistoryStep>,
    pub hist_lens: Vec<usize>,
    pub ob_img: Tensor<3>,
    pub ob_ang: Tensor<3>,
    pub ob_nav: Tensor<2, Int>,
    pub ob_masks: Tensor<2, Bool>,
}

pub fn step_inputs(c: &HamtConfig, device: &Device) -> Step {
    let (f, a) = (c.image_feat_size, c.angle_feat_size);
    let txt_ids = int2(vec![1, 5, 7, 9, 2, 1, 4, 2, 0, 0], [2, 5], device);
    let txt_masks = bool2(
        vec![true, true, true, true, true, true, true, true, false, false],
        [2, 5],
        device,
    );
    let steps = (0..2)
        .map(|s| HistoryStep {
            img_feats: rand2([2, f], device),
            ang_feats: rand2([2, a], device),
            pano_img_feats: Some(rand3([2, 36, f], device)),
            pano_ang_feats: Some(rand3([2, 36, a], device)),
            step: s,
        })
        .collect();
    Step {
        language: LanguageInput { txt_ids, txt_masks },
        steps,
        hist_lens: vec![3, 2],
        ob_img: rand3([2, 6, f], device),
        ob_ang: rand3([2, 6, a], device),
        ob_nav: int2(vec![1, 1, 2, 0, 0, 0, 1, 2, 0, 0, 0, 0], [2, 6], device),
        ob_masks: bool2(
            vec![
                true, true, true, true, true, true, true, true, true, true, true, false,
            ],
            [2, 6],
            device,
        ),
    }
}

/// language → history → visual on [`step_inputs`].
pub fn run_step(model: &NavCMT, s: &Step, device: &Device) -> obvln_hamt::VisualOutput {
    let txt_embeds = model.language(s.language.clone());
    let mut hist = vec![model.history(HistoryInput::Global { batch: 2 }).unwrap()];
    for st in &s.steps {
        hist.push(model.history(HistoryInput::Step(st.clone())).unwrap());
    }
    let t = hist.len();
    model
        .visual(VisualInput {
            txt_embeds,
            step: StepTokens {
                txt_masks: s.language.txt_masks.clone(),
                hist_embeds: Tensor::stack(hist, 1),
                hist_masks: init::seq_masks(&s.hist_lens, t, device),
                ob_img_feats: s.ob_img.clone(),
                ob_ang_feats: s.ob_ang.clone(),
                ob_nav_types: s.ob_nav.clone(),
                ob_masks: s.ob_masks.clone(),
            },
        })
        .unwrap()
}
