//! DUET parity fixtures: `config.json`, `weights.safetensors` (official keys),
//! `inputs.safetensors` → the language → panorama → navigation chain → the seven
//! [`OUTPUT_NAMES`], compared by the generic harness of [`obvln_vlnbert::parity`].

use std::collections::BTreeMap;
use std::path::Path;

use burn::tensor::{Device, Tensor};
use obvln_vlnbert::parity::{HostTensor, Inputs, NamedOutputs, host, read_safetensors};

use crate::{
    DuetConfig, DuetError, GlocalTextPathNavCMT, LanguageInput, NavigationInput, PanoramaInput,
};

/// Names of the seven outputs, in file order.
pub const OUTPUT_NAMES: [&str; 7] = [
    "txt_embeds",
    "pano_embeds",
    "gmap_embeds",
    "vp_embeds",
    "global_logits",
    "local_logits",
    "fused_logits",
];

/// Runs language → panorama → navigation on a parity input map (eval: no dropout unless the
/// device is autodiff). Returns the seven outputs.
pub fn run_chain(
    model: &GlocalTextPathNavCMT,
    file: &Path,
    inputs: &BTreeMap<String, HostTensor>,
    device: &Device,
) -> Result<NamedOutputs, DuetError> {
    let inp = Inputs::new(file, inputs);
    let txt_masks = inp.bool2("txt_masks", device)?;
    let txt_embeds = model.language(LanguageInput {
        txt_ids: inp.int2("txt_ids", device)?,
        txt_masks: txt_masks.clone(),
    });
    let pano = model.panorama(PanoramaInput {
        view_img_fts: inp.float("view_img_fts", device)?,
        loc_fts: inp.float("loc_fts", device)?,
        nav_types: inp.int2("nav_types", device)?,
        view_lens: inp.lens("view_lens")?,
    })?;
    let [b, _, d] = pano.pano_embeds.dims();
    let vp_img_embeds = Tensor::cat(
        vec![Tensor::zeros([b, 1, d], device), pano.pano_embeds.clone()],
        1,
    );
    let nav = model.navigation(NavigationInput {
        txt_embeds: txt_embeds.clone(),
        txt_masks,
        text_context: None,
        gmap_img_embeds: inp.float("gmap_img_embeds", device)?,
        gmap_step_ids: inp.int2("gmap_step_ids", device)?,
        gmap_pos_fts: inp.float("gmap_pos_fts", device)?,
        gmap_masks: inp.bool2("gmap_masks", device)?,
        gmap_pair_dists: inp.float("gmap_pair_dists", device)?,
        gmap_visited_masks: inp.bool2("gmap_visited_masks", device)?,
        gmap_visited_host: None,
        gmap_vpids: inp.id_lists("gmap_vpids")?,
        vp_img_embeds,
        vp_pos_fts: inp.float("vp_pos_fts", device)?,
        vp_masks: inp.bool2("vp_masks", device)?,
        vp_nav_masks: inp.bool2("vp_nav_masks", device)?,
        vp_cand_vpids: inp.id_lists("vp_cand_vpids")?,
    })?;
    let mut out = BTreeMap::new();
    out.insert("txt_embeds".to_string(), host(txt_embeds));
    out.insert("pano_embeds".to_string(), host(pano.pano_embeds));
    out.insert("gmap_embeds".to_string(), host(nav.gmap_embeds));
    out.insert("vp_embeds".to_string(), host(nav.vp_embeds));
    out.insert("global_logits".to_string(), host(nav.global_logits));
    out.insert("local_logits".to_string(), host(nav.local_logits));
    out.insert("fused_logits".to_string(), host(nav.fused_logits));
    Ok(out)
}

/// Loads a fixture directory (every model tensor must be in its `weights.safetensors`) and runs
/// the chain on `device`.
pub fn run_fixture(
    dir: &Path,
    device: &Device,
) -> Result<(GlocalTextPathNavCMT, NamedOutputs), DuetError> {
    let config = DuetConfig::from_json_file(&dir.join("config.json"))?;
    let weights = dir.join("weights.safetensors");
    let (model, report) = config.init_official(&weights, device)?;
    report.require_complete(&weights)?;
    let inputs_path = dir.join("inputs.safetensors");
    let inputs = read_safetensors(&inputs_path)?;
    let outs = run_chain(&model, &inputs_path, &inputs, device)?;
    Ok((model, outs))
}
