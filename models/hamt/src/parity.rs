//! HAMT parity fixtures: `config.json`, `weights.safetensors` (official keys `vln_bert.*`),
//! `inputs.safetensors` → the language → history → visual chain → the seven [`OUTPUT_NAMES`],
//! compared by the generic harness of [`obvln_vlnbert::parity`].

use std::collections::BTreeMap;
use std::path::Path;

use burn::tensor::{Device, Tensor, TensorData};
use obvln_vlnbert::init;
use obvln_vlnbert::parity::{HostTensor, Inputs, NamedOutputs, host, read_safetensors};

use crate::{
    HamtConfig, HamtError, HistoryInput, HistoryStep, LanguageInput, NavCMT, StepTokens,
    VisualInput,
};

/// Names of the seven outputs.
pub const OUTPUT_NAMES: [&str; 7] = [
    "txt_embeds",
    "hist_embeds",
    "act_logits",
    "txt_embeds_out",
    "hist_embeds_out",
    "ob_embeds_out",
    "states",
];

/// Per-step slices `[B, ...]` of a host tensor `[S, B, ...]`.
fn steps<const D: usize>(
    inp: &Inputs,
    key: &str,
    rank: usize,
    device: &Device,
) -> Result<Vec<Tensor<D>>, HamtError> {
    let HostTensor::Float { shape, data } = inp.get(key, rank)? else {
        return Err(inp.error(key, "expected a float tensor").into());
    };
    let per: usize = shape[1..].iter().product();
    Ok((0..shape[0])
        .map(|s| {
            Tensor::from_data(
                TensorData::new(data[s * per..(s + 1) * per].to_vec(), shape[1..].to_vec()),
                device,
            )
        })
        .collect())
}

/// Runs language → history (global token, then the S steps with position ids 0..S) → visual on
/// a parity input map (eval: no dropout unless the device is autodiff).
pub fn run_chain(
    model: &NavCMT,
    file: &Path,
    inputs: &BTreeMap<String, HostTensor>,
    device: &Device,
) -> Result<NamedOutputs, HamtError> {
    let inp = Inputs::new(file, inputs);
    let txt_masks = inp.bool2("txt_masks", device)?;
    let txt_embeds = model.language(LanguageInput {
        txt_ids: inp.int2("txt_ids", device)?,
        txt_masks: txt_masks.clone(),
    });
    let [b, _, _] = txt_embeds.dims();
    let img = steps::<2>(&inp, "hist_img_feats", 3, device)?;
    let ang = steps::<2>(&inp, "hist_ang_feats", 3, device)?;
    let pano_img = steps::<3>(&inp, "hist_pano_img_feats", 4, device)?;
    let pano_ang = steps::<3>(&inp, "hist_pano_ang_feats", 4, device)?;
    let s = img.len();
    if ang.len() != s || pano_img.len() != s || pano_ang.len() != s {
        return Err(inp
            .error(
                "hist_ang_feats",
                format!(
                    "history step counts differ: img {s}, ang {}, pano img {}, pano ang {}",
                    ang.len(),
                    pano_img.len(),
                    pano_ang.len()
                ),
            )
            .into());
    }
    let mut hist = vec![model.history(HistoryInput::Global { batch: b })?];
    for (step, (((img, ang), pi), pa)) in img
        .into_iter()
        .zip(ang)
        .zip(pano_img)
        .zip(pano_ang)
        .enumerate()
    {
        hist.push(model.history(HistoryInput::Step(HistoryStep {
            img_feats: img,
            ang_feats: ang,
            pano_img_feats: Some(pi),
            pano_ang_feats: Some(pa),
            step,
        }))?);
    }
    let hist_embeds = Tensor::stack(hist, 1);
    let hist_lens = inp.lens("hist_lens")?;
    if hist_lens.len() != b || hist_lens.iter().any(|&n| n == 0 || n > s + 1) {
        return Err(inp
            .error(
                "hist_lens",
                format!("{b} lengths in 1..={}, got {hist_lens:?}", s + 1),
            )
            .into());
    }
    let out = model.visual(VisualInput {
        txt_embeds: txt_embeds.clone(),
        step: StepTokens {
            txt_masks,
            hist_embeds: hist_embeds.clone(),
            hist_masks: init::seq_masks(&hist_lens, s + 1, device),
            ob_img_feats: inp.float("ob_img_feats", device)?,
            ob_ang_feats: inp.float("ob_ang_feats", device)?,
            ob_nav_types: inp.int2("ob_nav_types", device)?,
            ob_masks: inp.bool2("ob_masks", device)?,
        },
    })?;
    let mut m = BTreeMap::new();
    m.insert("txt_embeds".to_string(), host(txt_embeds));
    m.insert("hist_embeds".to_string(), host(hist_embeds));
    m.insert("act_logits".to_string(), host(out.act_logits));
    m.insert("txt_embeds_out".to_string(), host(out.txt_embeds));
    m.insert("hist_embeds_out".to_string(), host(out.hist_embeds));
    m.insert("ob_embeds_out".to_string(), host(out.ob_embeds));
    m.insert("states".to_string(), host(out.states));
    Ok(m)
}

/// Loads a fixture directory (every NavCMT tensor must be in its `weights.safetensors`) and runs
/// the chain on `device`.
pub fn run_fixture(dir: &Path, device: &Device) -> Result<(NavCMT, NamedOutputs), HamtError> {
    let config = HamtConfig::from_json_file(&dir.join("config.json"))?;
    let weights = dir.join("weights.safetensors");
    let mut model = config.init(device);
    let report = model.load_official(&weights)?;
    report.require_complete(&weights)?;
    let inputs_path = dir.join("inputs.safetensors");
    let inputs = read_safetensors(&inputs_path)?;
    let outs = run_chain(&model, &inputs_path, &inputs, device)?;
    Ok((model, outs))
}
