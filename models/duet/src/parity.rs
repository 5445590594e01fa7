//! Parity fixtures (issue 4 §4): `config.json`, `weights.safetensors` (official keys),
//! `inputs.safetensors` → the language → panorama → navigation chain → `outputs.safetensors`.

use std::collections::BTreeMap;
use std::path::Path;

use burn::tensor::{Bool, Device, Int, Tensor, TensorData};
use safetensors::{Dtype, SafeTensors};

use crate::{
    DuetConfig, DuetError, GlocalTextPathNavCMT, LanguageInput, NavigationInput, PanoramaInput,
};

/// Output name → (shape, row-major f32 values).
pub type NamedOutputs = BTreeMap<String, (Vec<usize>, Vec<f32>)>;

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

/// A host tensor read from a safetensors file (values widened to f64 / i64).
#[derive(Debug, Clone, PartialEq)]
pub enum HostTensor {
    Float { shape: Vec<usize>, data: Vec<f32> },
    Int { shape: Vec<usize>, data: Vec<i64> },
}

impl HostTensor {
    pub fn shape(&self) -> &[usize] {
        match self {
            Self::Float { shape, .. } | Self::Int { shape, .. } => shape,
        }
    }
}

/// Reads every tensor of a safetensors file (f32/f64 → f32; i64/i32/u8/bool → i64).
pub fn read_safetensors(path: &Path) -> Result<BTreeMap<String, HostTensor>, DuetError> {
    let bytes = std::fs::read(path).map_err(|e| DuetError::io(path, e))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| DuetError::Tensor {
        file: path.to_path_buf(),
        key: String::new(),
        problem: e.to_string(),
    })?;
    let mut out = BTreeMap::new();
    for (name, view) in st.tensors() {
        let shape = view.shape().to_vec();
        let raw = view.data();
        let bad = |problem: String| DuetError::Tensor {
            file: path.to_path_buf(),
            key: name.clone(),
            problem,
        };
        let t = match view.dtype() {
            Dtype::F32 => HostTensor::Float {
                shape,
                data: raw
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
            },
            Dtype::F64 => HostTensor::Float {
                shape,
                data: raw
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f32)
                    .collect(),
            },
            Dtype::I64 => HostTensor::Int {
                shape,
                data: raw
                    .chunks_exact(8)
                    .map(|c| i64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                    .collect(),
            },
            Dtype::I32 => HostTensor::Int {
                shape,
                data: raw
                    .chunks_exact(4)
                    .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64)
                    .collect(),
            },
            Dtype::U8 | Dtype::BOOL => HostTensor::Int {
                shape,
                data: raw.iter().map(|&b| b as i64).collect(),
            },
            other => return Err(bad(format!("unsupported dtype {other:?}"))),
        };
        out.insert(name, t);
    }
    Ok(out)
}

/// Serialises f32 tensors (name → (shape, values)) as safetensors.
pub fn safetensors_bytes(tensors: &NamedOutputs) -> Result<Vec<u8>, DuetError> {
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(k, (s, v))| {
            (
                k.clone(),
                s.clone(),
                v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            )
        })
        .collect();
    let views = bytes
        .iter()
        .map(|(k, s, b)| {
            safetensors::tensor::TensorView::new(Dtype::F32, s.clone(), b)
                .map(|v| (k.clone(), v))
                .map_err(|e| DuetError::Weights(format!("{k}: {e}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let meta = std::collections::HashMap::from([("producer".to_string(), PRODUCER.to_string())]);
    safetensors::serialize(views, Some(meta)).map_err(|e| DuetError::Weights(e.to_string()))
}

/// `producer` metadata of files written by [`safetensors_bytes`].
pub const PRODUCER: &str = "obvln-duet";

/// True if `path` is a safetensors file written by this crate (not a reference from PyTorch).
pub fn is_our_output(path: &Path) -> bool {
    let Ok(bytes) = std::fs::read(path) else {
        return false;
    };
    let Ok((_, meta)) = SafeTensors::read_metadata(&bytes) else {
        return false;
    };
    meta.metadata()
        .as_ref()
        .and_then(|m| m.get("producer"))
        .is_some_and(|p| p == PRODUCER)
}

struct Inputs<'a> {
    file: &'a Path,
    map: &'a BTreeMap<String, HostTensor>,
}

impl Inputs<'_> {
    fn get(&self, key: &str, rank: usize) -> Result<&HostTensor, DuetError> {
        let t = self.map.get(key).ok_or_else(|| DuetError::Tensor {
            file: self.file.to_path_buf(),
            key: key.into(),
            problem: "missing".into(),
        })?;
        if t.shape().len() != rank {
            return Err(DuetError::Tensor {
                file: self.file.to_path_buf(),
                key: key.into(),
                problem: format!(
                    "rank {} (shape {:?}), expected {rank}",
                    t.shape().len(),
                    t.shape()
                ),
            });
        }
        Ok(t)
    }

    fn ints(&self, key: &str, rank: usize) -> Result<(Vec<usize>, Vec<i64>), DuetError> {
        match self.get(key, rank)? {
            HostTensor::Int { shape, data } => Ok((shape.clone(), data.clone())),
            HostTensor::Float { .. } => Err(DuetError::Tensor {
                file: self.file.to_path_buf(),
                key: key.into(),
                problem: "expected an integer/bool tensor, found float".into(),
            }),
        }
    }

    fn float<const D: usize>(&self, key: &str, device: &Device) -> Result<Tensor<D>, DuetError> {
        match self.get(key, D)? {
            HostTensor::Float { shape, data } => Ok(Tensor::from_data(
                TensorData::new(data.clone(), shape.clone()),
                device,
            )),
            HostTensor::Int { .. } => Err(DuetError::Tensor {
                file: self.file.to_path_buf(),
                key: key.into(),
                problem: "expected a float tensor".into(),
            }),
        }
    }

    fn int2(&self, key: &str, device: &Device) -> Result<Tensor<2, Int>, DuetError> {
        let (s, d) = self.ints(key, 2)?;
        Ok(Tensor::from_data(TensorData::new(d, s), device))
    }

    fn bool2(&self, key: &str, device: &Device) -> Result<Tensor<2, Bool>, DuetError> {
        let (s, d) = self.ints(key, 2)?;
        let b: Vec<bool> = d.iter().map(|&v| v != 0).collect();
        Ok(Tensor::from_data(TensorData::new(b, s), device))
    }

    fn id_lists(&self, key: &str) -> Result<Vec<Vec<Option<i64>>>, DuetError> {
        let (s, d) = self.ints(key, 2)?;
        Ok(d.chunks(s[1].max(1))
            .take(s[0])
            .map(|row| row.iter().map(|&v| (v >= 0).then_some(v)).collect())
            .collect())
    }
}

fn host(t: Tensor<2>) -> (Vec<usize>, Vec<f32>) {
    let s = t.dims().to_vec();
    (s, t.into_data().iter::<f32>().collect())
}

fn host3(t: Tensor<3>) -> (Vec<usize>, Vec<f32>) {
    let s = t.dims().to_vec();
    (s, t.into_data().iter::<f32>().collect())
}

/// Runs language → panorama → navigation on a parity input map (eval: no dropout unless the
/// device is autodiff). Returns the seven outputs.
pub fn run_chain(
    model: &GlocalTextPathNavCMT,
    file: &Path,
    inputs: &BTreeMap<String, HostTensor>,
    device: &Device,
) -> Result<NamedOutputs, DuetError> {
    let inp = Inputs { file, map: inputs };
    let txt_masks = inp.bool2("txt_masks", device)?;
    let txt_embeds = model.language(LanguageInput {
        txt_ids: inp.int2("txt_ids", device)?,
        txt_masks: txt_masks.clone(),
    });
    let (_, lens) = inp.ints("view_lens", 1)?;
    let view_lens = lens
        .iter()
        .map(|&n| usize::try_from(n))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|_| DuetError::Tensor {
            file: file.to_path_buf(),
            key: "view_lens".into(),
            problem: "negative length".into(),
        })?;
    let pano = model.panorama(PanoramaInput {
        view_img_fts: inp.float("view_img_fts", device)?,
        loc_fts: inp.float("loc_fts", device)?,
        nav_types: inp.int2("nav_types", device)?,
        view_lens,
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
        gmap_vpids: inp.id_lists("gmap_vpids")?,
        vp_img_embeds,
        vp_pos_fts: inp.float("vp_pos_fts", device)?,
        vp_masks: inp.bool2("vp_masks", device)?,
        vp_nav_masks: inp.bool2("vp_nav_masks", device)?,
        vp_cand_vpids: inp.id_lists("vp_cand_vpids")?,
    })?;
    let mut out = BTreeMap::new();
    out.insert("txt_embeds".to_string(), host3(txt_embeds));
    out.insert("pano_embeds".to_string(), host3(pano.pano_embeds));
    out.insert("gmap_embeds".to_string(), host3(nav.gmap_embeds));
    out.insert("vp_embeds".to_string(), host3(nav.vp_embeds));
    out.insert("global_logits".to_string(), host(nav.global_logits));
    out.insert("local_logits".to_string(), host(nav.local_logits));
    out.insert("fused_logits".to_string(), host(nav.fused_logits));
    Ok(out)
}

/// Error of one output against the reference.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputError {
    pub name: String,
    /// max |ours − ref| / max(|ref|, 1) over entries finite in both.
    pub rel_err: f64,
    /// Entries where exactly one side is −inf (or any side NaN / +inf), or shapes differ.
    pub inf_mismatch: usize,
    pub shape_ok: bool,
}

impl OutputError {
    /// Issue 4 criterion: rel_err ≤ 1e-4 and identical −inf positions.
    pub fn passes(&self, tol: f64) -> bool {
        self.shape_ok && self.inf_mismatch == 0 && self.rel_err <= tol
    }
}

/// Compares one output.
pub fn compare(name: &str, ours: &(Vec<usize>, Vec<f32>), reference: &HostTensor) -> OutputError {
    let (rs, rd) = match reference {
        HostTensor::Float { shape, data } => (shape, data),
        HostTensor::Int { .. } => {
            return OutputError {
                name: name.into(),
                rel_err: f64::INFINITY,
                inf_mismatch: 0,
                shape_ok: false,
            };
        }
    };
    if &ours.0 != rs {
        return OutputError {
            name: name.into(),
            rel_err: f64::INFINITY,
            inf_mismatch: 0,
            shape_ok: false,
        };
    }
    let mut max_abs_ref = 1f64;
    let mut max_diff = 0f64;
    let mut inf_mismatch = 0;
    for (&a, &r) in ours.1.iter().zip(rd) {
        let (a_ninf, r_ninf) = (a == f32::NEG_INFINITY, r == f32::NEG_INFINITY);
        if a_ninf != r_ninf || a.is_nan() || r.is_nan() || a == f32::INFINITY || r == f32::INFINITY
        {
            inf_mismatch += 1;
        } else if !a_ninf {
            max_diff = max_diff.max((a as f64 - r as f64).abs());
            max_abs_ref = max_abs_ref.max((r as f64).abs());
        }
    }
    OutputError {
        name: name.into(),
        rel_err: max_diff / max_abs_ref,
        inf_mismatch,
        shape_ok: true,
    }
}

/// Loads a fixture directory, runs the chain on `device` and returns the outputs; with
/// `write`, also writes `dir/outputs.safetensors` atomically (never over `reference.safetensors`).
pub fn run_fixture(
    dir: &Path,
    device: &Device,
) -> Result<(GlocalTextPathNavCMT, NamedOutputs), DuetError> {
    let config = DuetConfig::from_json_file(&dir.join("config.json"))?;
    let (model, report) = config.init_official(&dir.join("weights.safetensors"), device)?;
    if !report.missing.is_empty() {
        return Err(DuetError::Weights(format!(
            "{}: {} model tensors missing from the fixture, e.g. {}",
            dir.join("weights.safetensors").display(),
            report.missing.len(),
            report.missing[0]
        )));
    }
    let inputs_path = dir.join("inputs.safetensors");
    let inputs = read_safetensors(&inputs_path)?;
    let outs = run_chain(&model, &inputs_path, &inputs, device)?;
    Ok((model, outs))
}

/// Compares outputs to a reference file (all seven names must be present there).
pub fn compare_all(
    ours: &NamedOutputs,
    reference_path: &Path,
) -> Result<Vec<OutputError>, DuetError> {
    let reference = read_safetensors(reference_path)?;
    OUTPUT_NAMES
        .iter()
        .map(|&n| {
            let r = reference.get(n).ok_or_else(|| DuetError::Tensor {
                file: reference_path.to_path_buf(),
                key: n.into(),
                problem: "missing".into(),
            })?;
            let o = ours
                .get(n)
                .ok_or_else(|| DuetError::Shape(format!("no output {n}")))?;
            Ok(compare(n, o, r))
        })
        .collect()
}
