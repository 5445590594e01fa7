//! The passes the reference detaches (`--fix_lang_embedding`, `--fix_hist_embedding`) must not keep
//! memory across iterations. burn's autodiff frees a recorded graph only when a backward runs
//! through it; a language pass recorded on the frozen layers and then detached is a graph of its
//! own that no backward ever reaches, so it used to stay for the life of the process (about 1.4 GB
//! per base HAMT training iteration). One test per binary: the resident size is the process's.
#![cfg(target_os = "linux")]

mod common;

use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Tensor};
use common::{bool2, int2, rand2, rand3};
use obvln_hamt::{
    HamtConfig, HistoryInput, HistoryStep, LanguageInput, NavCMT, StepTokens, VisualInput,
};
use obvln_vlnbert::init;

/// Resident set size of this process, in bytes (`VmRSS` of /proc/self/status).
fn resident_bytes() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").expect("read /proc/self/status");
    let kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .expect("VmRSS in /proc/self/status");
    kb * 1024
}

const B: usize = 16;
const LT: usize = 60;
const N_OB: usize = 8;

/// One training-like iteration: a frozen language pass, frozen history tokens, a tracked visual
/// pass and a backward through it (so the frozen passes' memory could only be kept by a graph
/// that no backward reaches).
fn iteration(model: &NavCMT, c: &HamtConfig, device: &Device) {
    let (f, a) = (c.image_feat_size, c.angle_feat_size);
    let ids: Vec<i64> = (0..(B * LT) as i64).map(|i| 1 + i % 90).collect();
    let txt_masks = bool2(vec![true; B * LT], [B, LT], device);
    let txt_embeds = model.language(LanguageInput {
        txt_ids: int2(ids, [B, LT], device),
        txt_masks: txt_masks.clone(),
    });
    let mut hist = vec![model.history(HistoryInput::Global { batch: B }).unwrap()];
    for step in 0..3 {
        hist.push(
            model
                .history(HistoryInput::Step(HistoryStep {
                    img_feats: rand2([B, f], device),
                    ang_feats: rand2([B, a], device),
                    pano_img_feats: Some(rand3([B, 36, f], device)),
                    pano_ang_feats: Some(rand3([B, 36, a], device)),
                    step,
                }))
                .unwrap(),
        );
    }
    let nav: Vec<i64> = (0..B * N_OB).map(|i| (i % N_OB < 3) as i64).collect();
    let out = model
        .visual(VisualInput {
            txt_embeds,
            step: StepTokens {
                txt_masks,
                hist_embeds: Tensor::stack(hist, 1),
                hist_masks: init::seq_masks(&[4; B], 4, device),
                ob_img_feats: rand3([B, N_OB, f], device),
                ob_ang_feats: rand3([B, N_OB, a], device),
                ob_nav_types: int2(nav, [B, N_OB], device),
                ob_masks: bool2(vec![true; B * N_OB], [B, N_OB], device),
            },
        })
        .unwrap();
    let loss = log_softmax(out.act_logits, 1).narrow(1, 0, 1).sum().neg();
    let _grads = loss.backward();
}

#[test]
fn frozen_language_and_history_passes_keep_no_memory_across_iterations() {
    for (name, device) in obvln_vlnbert::test_devices() {
        let device = device.autodiff();
        let c = HamtConfig::tiny();
        assert!(c.fix_lang_embedding && c.fix_hist_embedding);
        let model = c.init(&device);
        for _ in 0..5 {
            iteration(&model, &c, &device);
        }
        let before = resident_bytes();
        for _ in 0..40 {
            iteration(&model, &c, &device);
        }
        let grown = resident_bytes().saturating_sub(before);
        // a kept graph of the 40 language passes alone holds > 200 MB here
        assert!(
            grown < 48 << 20,
            "{name}: resident size grew by {} MB over 40 iterations",
            grown >> 20
        );
    }
}
