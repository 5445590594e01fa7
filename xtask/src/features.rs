//! `cargo xtask features import|info`: convert the official HDF5 feature releases into the native
//! safetensors store (obvln_data::features) and inspect such a store.

use std::path::PathBuf;

#[cfg(feature = "hdf5")]
use anyhow::Context;
use clap::{Args, Subcommand};
use obvln_data::features::{FeatureKind, InpaintStore, SafetensorsFeatureStore};

#[derive(Args)]
pub struct FeaturesArgs {
    #[command(subcommand)]
    command: FeaturesCommand,
}

#[derive(Subcommand)]
enum FeaturesCommand {
    /// Convert pth_vit_base_patch16_224_imagenet.hdf5 / inpaint_features.hdf5 to safetensors
    /// (needs `cargo xtask` built with `--features hdf5`).
    Import(ImportArgs),
    /// The ViT features of every included viewpoint's 36 views (the released views file's recipe).
    #[cfg(feature = "model")]
    Extract(crate::uno_visual::ExtractArgs),
    /// Print key count, dimension and kind of a safetensors feature file.
    Info {
        /// The .safetensors feature file.
        file: PathBuf,
    },
}

#[derive(Args)]
#[cfg_attr(not(feature = "hdf5"), allow(dead_code))]
struct ImportArgs {
    /// Source HDF5 file (one (36, W) dataset per key).
    #[arg(long)]
    hdf5: PathBuf,
    /// Output .safetensors file (written atomically).
    #[arg(long)]
    out: PathBuf,
    /// Columns kept per view (the first `dim` of W; 768 = the ViT-B/16 feature without logits).
    #[arg(long, default_value_t = 768)]
    dim: usize,
    /// `views` (keys scan_vp) or `inpaint` (keys scan_pathid_vpA_vpB).
    #[arg(long, default_value = "views")]
    kind: String,
    /// For `views`: require a key for every included viewpoint of the scans in this connectivity
    /// directory (e.g. $VLN_DATA_DIR/connectivity).
    #[arg(long)]
    connectivity: Option<PathBuf>,
}

pub fn run(args: FeaturesArgs) -> anyhow::Result<()> {
    match args.command {
        FeaturesCommand::Import(a) => import(a),
        #[cfg(feature = "model")]
        FeaturesCommand::Extract(a) => crate::uno_visual::extract(a),
        FeaturesCommand::Info { file } => {
            let store = SafetensorsFeatureStore::open(&file)?;
            println!(
                "{}: {} keys, dim {}, kind {}",
                file.display(),
                store.len(),
                InpaintStore::dim(&store),
                store.kind().map(FeatureKind::as_str).unwrap_or("unknown")
            );
            Ok(())
        }
    }
}

/// Keys `"{scan}_{vp}"` of every included viewpoint.
#[cfg_attr(not(feature = "hdf5"), allow(dead_code))]
fn expected_view_keys(conn: &std::path::Path) -> anyhow::Result<Vec<String>> {
    let scans = obvln_graph::list_scans(conn)?;
    let graphs = obvln_graph::load_scans(conn, &scans)?;
    Ok(graphs
        .iter()
        .flat_map(|(scan, g)| {
            g.viewpoints()
                .iter()
                .filter(|v| v.included)
                .map(move |v| obvln_data::features::view_key(scan, &v.id))
        })
        .collect())
}

#[cfg(feature = "hdf5")]
fn import(a: ImportArgs) -> anyhow::Result<()> {
    use obvln_data::features::hdf5_import::{ImportOptions, import_hdf5};
    let kind: FeatureKind = a.kind.parse().map_err(anyhow::Error::msg)?;
    let expected_keys = match (&a.connectivity, kind) {
        (Some(conn), FeatureKind::Views) => Some(expected_view_keys(conn)?),
        (Some(_), FeatureKind::Inpaint) => {
            anyhow::bail!("--connectivity only applies to --kind views")
        }
        (None, _) => None,
    };
    let opts = ImportOptions {
        dim: a.dim,
        kind,
        expected_keys,
        progress: true,
    };
    let rep = import_hdf5(&a.hdf5, &a.out, &opts)
        .with_context(|| format!("importing {}", a.hdf5.display()))?;
    println!(
        "{}: {} keys, source widths {:?}, kept {} columns as f32 -> {}",
        a.hdf5.display(),
        rep.keys,
        rep.source_widths,
        rep.dim,
        a.out.display()
    );
    Ok(())
}

#[cfg(not(feature = "hdf5"))]
fn import(_: ImportArgs) -> anyhow::Result<()> {
    anyhow::bail!(
        "this xtask was built without HDF5 support: run `cargo run --package xtask --features hdf5 -- \
         features import ...` (needs the system libhdf5, Debian package libhdf5-dev)"
    )
}
