//! `cargo xtask uno-visual`: R2R-UNO's visual pipeline (steps 01–06 and the ViT features) over the
//! entries of `<data-dir>/R2R-UNO/block_edge_list.json`, resumable per entry.

use std::path::PathBuf;

use anyhow::{Context, Result};
use burn::tensor::{Device, Tensor, TensorData};
use clap::{Args, ValueEnum};
use obvln_uno_visual::image::Rgb;
use obvln_uno_visual::pipeline::{
    DirectoryViews, FeatureExtractor, PipelineConfig, SyntheticViews, ViewSource, entries, run,
};
use obvln_uno_visual::resize::{CROP, vit_input};
use obvln_uno_visual::select::{
    DirectoryInpainter, Inpainter, MaskOverlapScorer, ScoreFile, Scorer, SyntheticInpainter,
};
use obvln_uno_visual::{Fidelity, VisualError};
use obvln_vit::{VisionTransformer, VitConfig};
use obvln_vlnbert::DeviceSpec;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum VitSize {
    /// `vit_base_patch16_224` (768-d; give `--vit-weights` for real features).
    Base,
    /// A 2-layer ViT of `--vit-dim` width on the same 224 / 16 grid (seeded random weights):
    /// fast, for synthetic runs.
    Tiny,
}

#[derive(Args)]
pub struct UnoVisualArgs {
    /// Data root with connectivity/ and R2R-UNO/block_edge_list.json (default: $VLN_DATA_DIR).
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// The views: a directory `<scan>/<vp>/<ix>.jpg` (MatterSim renders), or `synthetic`.
    #[arg(long)]
    views: String,
    /// Output directory (rerun with the same one to resume).
    #[arg(long)]
    out: PathBuf,
    #[arg(long, value_enum, default_value = "reference")]
    fidelity: FidelityArg,
    /// `synthetic`, or a directory of candidates `<scan>/<path>/<vpA>/<vpB>/<pointId>_<obj>.jpg`.
    #[arg(long, default_value = "synthetic")]
    inpainter: String,
    /// `synthetic` (mask overlap), or step 04's `inpaint_score.json` from your own CLIP run.
    #[arg(long, default_value = "synthetic")]
    scores: String,
    #[command(flatten)]
    vit: VitArgs,
    /// Only the first N entries.
    #[arg(long)]
    limit: Option<usize>,
    /// Also write the released layout `inpaint_features.hdf5` (float64, gzip, attributes) here.
    #[cfg(feature = "hdf5")]
    #[arg(long)]
    hdf5: Option<PathBuf>,
}

/// The image encoder of the features.
#[derive(Args)]
pub struct VitArgs {
    #[arg(long, value_enum, default_value = "base")]
    vit: VitSize,
    /// Width of `--vit tiny` (the feature width the environment reads must match its views').
    #[arg(long, default_value_t = 768)]
    vit_dim: usize,
    /// timm weights (safetensors or .pth) for `--vit base`.
    #[arg(long)]
    vit_weights: Option<PathBuf>,
    /// Seeds the random ViT (without weights), the synthetic views and the choices.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value = "cpu")]
    device: DeviceSpec,
    /// Views per ViT batch (the reference uses 64; 36 = one panorama).
    #[arg(long, default_value_t = 36)]
    batch: usize,
}

impl VitArgs {
    fn extractor(&self) -> Result<VitFeatures> {
        let device = self.device.device()?;
        device.seed(self.seed);
        let (config, dim) = match self.vit {
            VitSize::Base => (VitConfig::base(), 768),
            VitSize::Tiny => (
                VitConfig::new()
                    .with_embed_dim(self.vit_dim)
                    .with_depth(2)
                    .with_num_heads(4),
                self.vit_dim,
            ),
        };
        let mut model = config.init(&device);
        if let Some(w) = &self.vit_weights {
            model
                .load_timm(w)?
                .require_complete(w)
                .with_context(|| format!("{}: not a complete timm ViT state dict", w.display()))?;
        } else {
            tracing::warn!("no --vit-weights: features come from a seeded random ViT");
        }
        Ok(VitFeatures {
            model,
            device,
            dim,
            batch: self.batch,
        })
    }
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum FidelityArg {
    Reference,
    Fixed,
}

/// The ViT features of the 36 views (token 0 after the final norm).
struct VitFeatures {
    model: VisionTransformer,
    device: Device,
    dim: usize,
    batch: usize,
}

impl FeatureExtractor for VitFeatures {
    fn dim(&self) -> usize {
        self.dim
    }
    fn extract(&mut self, views: &[Rgb]) -> Result<Vec<f32>, VisualError> {
        let mut out = Vec::with_capacity(views.len() * self.dim);
        for chunk in views.chunks(self.batch.max(1)) {
            let mut x = Vec::with_capacity(chunk.len() * 3 * CROP * CROP);
            for v in chunk {
                x.extend(vit_input(v));
            }
            let t: Tensor<4> = Tensor::from_data(
                TensorData::new(x, [chunk.len(), 3, CROP, CROP]),
                &self.device,
            );
            out.extend(self.model.forward_features(t).into_data().iter::<f32>());
        }
        Ok(out)
    }
}

pub fn run_cmd(args: UnoVisualArgs) -> Result<()> {
    let data = match &args.data_dir {
        Some(d) => d.clone(),
        None => obvln_io::data_dir().context("give --data-dir or set VLN_DATA_DIR")?,
    };
    let fidelity = match args.fidelity {
        FidelityArg::Reference => Fidelity::Reference,
        FidelityArg::Fixed => Fidelity::Fixed,
    };
    let graphs = obvln_graph::load_all(&data.join("connectivity"))
        .with_context(|| format!("loading {}", data.join("connectivity").display()))?;
    let list = data.join("R2R-UNO/block_edge_list.json");
    let mut all = entries(&list, &graphs, fidelity)?;
    if let Some(n) = args.limit {
        all.truncate(n);
    }
    let seed = args.vit.seed;
    let mut extractor = args.vit.extractor()?;
    let mut views: Box<dyn ViewSource> = if args.views == "synthetic" {
        Box::new(SyntheticViews::new(seed))
    } else {
        Box::new(DirectoryViews {
            dir: PathBuf::from(&args.views),
        })
    };
    let mut inpainter: Box<dyn Inpainter> = if args.inpainter == "synthetic" {
        Box::new(SyntheticInpainter { seed })
    } else {
        Box::new(DirectoryInpainter {
            dir: PathBuf::from(&args.inpainter),
        })
    };
    let mut scorer: Box<dyn Scorer> = if args.scores == "synthetic" {
        Box::new(MaskOverlapScorer)
    } else {
        Box::new(ScoreFile::load(&PathBuf::from(&args.scores))?)
    };
    let cfg = PipelineConfig {
        fidelity,
        seed,
        out: args.out.clone(),
        progress: true,
    };
    let t = std::time::Instant::now();
    let report = run(
        &all,
        views.as_mut(),
        inpainter.as_mut(),
        scorer.as_mut(),
        &mut extractor,
        &cfg,
    )?;
    println!(
        "{} entries ({} scored, {} projected in this run; {} top-3 fallbacks; {} neighbours skipped) in {:.1} s -> {}",
        report.entries,
        report.scored_now,
        report.projected_now,
        report.fallbacks,
        report.skipped_neighbours,
        t.elapsed().as_secs_f64(),
        args.out.join("inpaint_features.safetensors").display()
    );
    #[cfg(feature = "hdf5")]
    if let Some(h5) = &args.hdf5 {
        let store = obvln_data::features::SafetensorsFeatureStore::open(
            &args.out.join("inpaint_features.safetensors"),
        )?;
        let n = obvln_data::features::hdf5_import::export_inpaint_hdf5(&store, h5)?;
        println!("{n} datasets -> {}", h5.display());
    }
    Ok(())
}

/// `cargo xtask features extract`: the released `pth_vit_base_patch16_224_imagenet.hdf5` recipe
/// (the 36 views of every included viewpoint through the ViT, token 0) into a views store.
#[derive(Args)]
pub struct ExtractArgs {
    /// Data root with connectivity/ (default: $VLN_DATA_DIR).
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// The views: a directory `<scan>/<vp>/<ix>.jpg`, or `synthetic`.
    #[arg(long)]
    views: String,
    /// Output views store (.safetensors, keys `{scan}_{vp}`).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    vit: VitArgs,
    /// Only the first N viewpoints (scans sorted, connectivity order).
    #[arg(long)]
    limit: Option<usize>,
}

pub fn extract(args: ExtractArgs) -> Result<()> {
    let data = match &args.data_dir {
        Some(d) => d.clone(),
        None => obvln_io::data_dir().context("give --data-dir or set VLN_DATA_DIR")?,
    };
    let graphs = obvln_graph::load_all(&data.join("connectivity"))
        .with_context(|| format!("loading {}", data.join("connectivity").display()))?;
    let mut todo: Vec<(String, String)> = Vec::new();
    for (scan, g) in &graphs {
        for (i, v) in g.viewpoints().iter().enumerate() {
            if v.included {
                todo.push((scan.clone(), g.id(i).to_string()));
            }
        }
    }
    if let Some(n) = args.limit {
        todo.truncate(n);
    }
    let mut extractor = args.vit.extractor()?;
    let mut views: Box<dyn ViewSource> = if args.views == "synthetic" {
        Box::new(SyntheticViews::new(args.vit.seed))
    } else {
        Box::new(DirectoryViews {
            dir: PathBuf::from(&args.views),
        })
    };
    let keys: Vec<String> = todo.iter().map(|(s, v)| format!("{s}_{v}")).collect();
    let pb = obvln_io::progress_bar(todo.len() as u64, "views");
    obvln_data::features::write_features_with(
        &args.out,
        extractor.dim(),
        obvln_data::features::FeatureKind::Views,
        &keys,
        |i, key, buf| {
            let (scan, vp) = &todo[i];
            let invalid = |e: VisualError| obvln_data::features::FeatureError::Invalid {
                file: key.to_string(),
                problem: e.to_string(),
            };
            let all: Vec<Rgb> = (0..36)
                .map(|ix| views.view(scan, vp, ix))
                .collect::<Result<_, _>>()
                .map_err(invalid)?;
            buf.copy_from_slice(&extractor.extract(&all).map_err(invalid)?);
            pb.inc(1);
            Ok(())
        },
    )?;
    pb.finish_and_clear();
    println!("{} viewpoints -> {}", todo.len(), args.out.display());
    Ok(())
}
