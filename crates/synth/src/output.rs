//! Writing a synthetic data root, atomically as a whole.
//!
//! Layout (the one the real-data loaders read):
//! ```text
//! <out>/connectivity/<scan>_connectivity.json, scans.txt     Matterport format
//! <out>/R2R/R2R_{train,val_seen,val_unseen}.json              raw R2R format
//! <out>/R2R-UNO/block_edge_list.json, block_{1,2,3}_edge_list.json
//! <out>/features/views.safetensors                            "{scan}_{vp}": f32 [36, dim]
//! <out>/features/inpaint.safetensors                          "{scan}_{path_id}_{here}_{other}"
//! <out>/tokenizer/tokenizer.json, vocab.txt                   WordPiece over the world's words
//! <out>/world.json                                            rooms, objects, viewpoint rooms
//! <out>/manifest.json                                         config, counts, sha256 of each file
//! ```

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use serde_json::{Value, json};
use sha2::{Digest, Sha256};

use crate::{GENERATOR_VERSION, NUM_VIEWS, Split, SynthConfig, SynthError, World, vocab};

/// What [`generate`] wrote.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SynthSummary {
    pub out_dir: PathBuf,
    pub buildings: usize,
    pub viewpoints: usize,
    pub edges: usize,
    /// Paths per split (train, val_seen, val_unseen).
    pub paths: BTreeMap<String, usize>,
    pub instructions: usize,
    pub objects: usize,
    pub view_keys: usize,
    pub inpaint_keys: usize,
    /// Entries of block_edge_list.json (blockable path edges).
    pub blockable_edges: usize,
    pub dim: usize,
    pub total_bytes: u64,
    /// Relative path → sha256 (hex) of every written file except manifest.json.
    pub files: BTreeMap<String, String>,
}

fn out_err(path: &Path, problem: impl std::fmt::Display) -> SynthError {
    SynthError::Output {
        path: path.to_path_buf(),
        problem: problem.to_string(),
    }
}

/// Streams a safetensors feature file: every key F32 `[36, dim]`, keys in the given order,
/// `__metadata__` as obvln-data's `SafetensorsFeatureStore` documents it (format, kind, dim,
/// num_views) but in a fixed order, so equal inputs give equal bytes (safetensors' own writer
/// serialises the metadata from a `HashMap`, in random order).
fn write_features<F>(
    path: &Path,
    dim: usize,
    kind: &str,
    keys: &[String],
    mut fill: F,
) -> Result<(), SynthError>
where
    F: FnMut(usize) -> Vec<f32>,
{
    let size = NUM_VIEWS * dim * 4;
    let mut header = serde_json::Map::new();
    header.insert(
        "__metadata__".into(),
        json!({"format": "obvln-features-v1", "kind": kind, "dim": dim.to_string(), "num_views": NUM_VIEWS.to_string()}),
    );
    for (i, k) in keys.iter().enumerate() {
        header.insert(k.clone(), json!({"dtype": "F32", "shape": [NUM_VIEWS, dim], "data_offsets": [i * size, (i + 1) * size]}));
    }
    let mut header = serde_json::to_vec(&Value::Object(header)).map_err(|e| out_err(path, e))?;
    header.resize(header.len().next_multiple_of(8), b' ');
    obvln_io::atomic_write(path, |w| {
        use std::io::Write;
        w.write_all(&(header.len() as u64).to_le_bytes())?;
        w.write_all(&header)?;
        let mut bytes = Vec::with_capacity(size);
        for (i, key) in keys.iter().enumerate() {
            let values = fill(i);
            if values.len() * 4 != size {
                return Err(std::io::Error::other(format!(
                    "key {:?}: {} values, expected {}",
                    key,
                    values.len(),
                    size / 4
                )));
            }
            bytes.clear();
            for v in values {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
            w.write_all(&bytes)?;
        }
        Ok(())
    })?;
    Ok(())
}

fn round(x: f64, decimals: i32) -> f64 {
    let m = 10f64.powi(decimals);
    (x * m).round() / m
}

/// Builds the world for `config` and writes it to `out_dir`.
///
/// Everything goes to `<out_dir>.tmp-<pid>` first; only when all files are written is that
/// directory renamed to `out_dir` (an existing `out_dir` is replaced). On error the temporary
/// directory is removed and `out_dir` is untouched.
pub fn generate(config: &SynthConfig, out_dir: &Path) -> Result<SynthSummary, SynthError> {
    let world = World::build(config)?;
    let name = out_dir
        .file_name()
        .ok_or_else(|| out_err(out_dir, "output path has no final component"))?;
    let mut tmp_name = name.to_os_string();
    tmp_name.push(format!(".tmp-{}", std::process::id()));
    let tmp = out_dir.with_file_name(tmp_name);
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(|e| obvln_io::IoError::io(&tmp, e))?;
    }
    fs::create_dir_all(&tmp).map_err(|e| obvln_io::IoError::io(&tmp, e))?;
    let result = write_world(&world, &tmp).and_then(|mut summary| {
        if out_dir.exists() {
            let mut old_name = name.to_os_string();
            old_name.push(format!(".old-{}", std::process::id()));
            let old = out_dir.with_file_name(old_name);
            fs::rename(out_dir, &old).map_err(|e| obvln_io::IoError::io(out_dir, e))?;
            fs::rename(&tmp, out_dir).map_err(|e| {
                let _ = fs::rename(&old, out_dir);
                obvln_io::IoError::io(out_dir, e)
            })?;
            fs::remove_dir_all(&old).map_err(|e| obvln_io::IoError::io(&old, e))?;
        } else {
            fs::rename(&tmp, out_dir).map_err(|e| obvln_io::IoError::io(out_dir, e))?;
        }
        summary.out_dir = out_dir.to_path_buf();
        Ok(summary)
    });
    if result.is_err() {
        let _ = fs::remove_dir_all(&tmp);
    }
    result
}

/// The raw R2R JSON of one split.
pub fn r2r_json(world: &World, split: Split) -> Value {
    let items: Vec<Value> = world
        .episodes
        .iter()
        .filter(|e| e.split == split)
        .map(|e| {
            let b = &world.buildings[e.building];
            json!({
                "distance": e.distance,
                "scan": b.scan,
                "path_id": e.path_id,
                "path": e.path.iter().map(|&v| b.viewpoints[v].id.as_str()).collect::<Vec<_>>(),
                "heading": e.heading,
                "instructions": e.instructions,
            })
        })
        .collect();
    Value::Array(items)
}

fn world_json(world: &World) -> Value {
    let scans: Vec<Value> = world
        .buildings
        .iter()
        .map(|b| {
            let rooms: Vec<Value> = b
                .rooms
                .iter()
                .map(|r| json!({"type": vocab::ROOM_TYPES[r.kind], "local_rect": r.rect.map(|x| round(x, 4))}))
                .collect();
            let objects: Vec<Value> = b
                .objects
                .iter()
                .map(|o| json!({"type": vocab::OBJECTS[o.kind], "position": o.position, "rooms": o.rooms}))
                .collect();
            let viewpoints: Vec<Value> =
                b.viewpoints.iter().map(|v| json!({"image_id": v.id, "rooms": v.rooms, "door": v.door})).collect();
            json!({
                "scan": b.scan,
                "rotation": round(b.rotation, 6),
                "offset": b.offset.map(|x| round(x, 6)),
                "floor_z": b.floor_z,
                "rooms": rooms,
                "objects": objects,
                "viewpoints": viewpoints,
            })
        })
        .collect();
    json!({"scans": scans})
}

fn write_world(world: &World, root: &Path) -> Result<SynthSummary, SynthError> {
    let cfg = &world.config;
    let dim = cfg.dim;
    // Connectivity.
    let conn = root.join("connectivity");
    let pb = obvln_io::progress_bar(0, "synth");
    for b in &world.buildings {
        let p = conn.join(format!("{}_connectivity.json", b.scan));
        obvln_io::atomic_write_json(&p, &b.connectivity_json(), None)?;
    }
    let mut scans: Vec<&str> = world.buildings.iter().map(|b| b.scan.as_str()).collect();
    scans.sort_unstable();
    obvln_io::atomic_write_bytes(
        &conn.join("scans.txt"),
        format!("{}\n", scans.join("\n")).as_bytes(),
    )?;
    // R2R.
    let mut paths = BTreeMap::new();
    for split in Split::ALL {
        let v = r2r_json(world, split);
        paths.insert(split.name().to_string(), v.as_array().map_or(0, Vec::len));
        obvln_io::atomic_write_json(
            &root.join("R2R").join(format!("R2R_{}.json", split.name())),
            &v,
            None,
        )?;
    }
    // Views.
    let mut view_items: Vec<(String, usize, usize)> = Vec::new();
    for (bi, b) in world.buildings.iter().enumerate() {
        for (vi, vp) in b.viewpoints.iter().enumerate() {
            view_items.push((format!("{}_{}", b.scan, vp.id), bi, vi));
        }
    }
    view_items.sort();
    let keys: Vec<String> = view_items.iter().map(|x| x.0.clone()).collect();
    pb.inc_length(keys.len() as u64);
    write_features(
        &root.join("features").join("views.safetensors"),
        dim,
        "views",
        &keys,
        |i| {
            pb.inc(1);
            world.view_features(view_items[i].1, view_items[i].2)
        },
    )?;
    let view_keys = keys.len();
    // Obstructions: block lists from obvln-uno, inpainted views for each blockable edge.
    let mut inpaint_keys = 0;
    let mut blockable_edges = 0;
    if cfg.obstructions {
        let lists = crate::uno::write_block_sets(root)?;
        let mut items: Vec<(String, usize, u64, usize, usize)> = Vec::new();
        for (scan, path_id, edges) in &lists {
            let bi = world
                .building_index(scan)
                .ok_or_else(|| out_err(root, format!("unknown scan {scan}")))?;
            let b = &world.buildings[bi];
            let pid = u64::try_from(*path_id).map_err(|e| out_err(root, e))?;
            blockable_edges += edges.len();
            for (x, y) in edges {
                let xi = b
                    .viewpoint_index(x)
                    .ok_or_else(|| out_err(root, format!("unknown viewpoint {x}")))?;
                let yi = b
                    .viewpoint_index(y)
                    .ok_or_else(|| out_err(root, format!("unknown viewpoint {y}")))?;
                for (here, other) in [(xi, yi), (yi, xi)] {
                    let key = format!(
                        "{}_{}_{}_{}",
                        b.scan, pid, b.viewpoints[here].id, b.viewpoints[other].id
                    );
                    items.push((key, bi, pid, here, other));
                }
            }
        }
        items.sort();
        items.dedup_by(|a, b| a.0 == b.0);
        let keys: Vec<String> = items.iter().map(|x| x.0.clone()).collect();
        pb.inc_length(keys.len() as u64);
        write_features(
            &root.join("features").join("inpaint.safetensors"),
            dim,
            "inpaint",
            &keys,
            |i| {
                pb.inc(1);
                let (_, bi, pid, here, other) = items[i];
                world.inpainted_features(bi, pid, here, other)
            },
        )?;
        inpaint_keys = keys.len();
    }
    pb.finish_and_clear();
    // Tokenizer.
    let vocab_words = vocab::vocabulary();
    crate::tok::write_tokenizer(&root.join("tokenizer"), &vocab_words)?;
    // World description.
    obvln_io::atomic_write_json(&root.join("world.json"), &world_json(world), None)?;

    // Manifest with checksums.
    let mut files = BTreeMap::new();
    let mut total_bytes = 0u64;
    hash_tree(root, root, &mut files, &mut total_bytes)?;
    let summary = SynthSummary {
        out_dir: root.to_path_buf(),
        buildings: world.buildings.len(),
        viewpoints: world.buildings.iter().map(|b| b.viewpoints.len()).sum(),
        edges: world.buildings.iter().map(|b| b.num_edges()).sum(),
        paths,
        instructions: world.episodes.iter().map(|e| e.instructions.len()).sum(),
        objects: world.buildings.iter().map(|b| b.objects.len()).sum(),
        view_keys,
        inpaint_keys,
        blockable_edges,
        dim,
        total_bytes,
        files,
    };
    let manifest = json!({
        "generator": GENERATOR_VERSION,
        "seed": cfg.seed,
        "config": cfg,
        "dim": dim,
        "num_views": NUM_VIEWS,
        "counts": {
            "buildings": summary.buildings,
            "val_unseen_buildings": cfg.val_unseen_buildings,
            "viewpoints": summary.viewpoints,
            "edges": summary.edges,
            "paths": summary.paths,
            "instructions": summary.instructions,
            "objects": summary.objects,
            "view_keys": summary.view_keys,
            "inpaint_keys": summary.inpaint_keys,
            "blockable_edges": summary.blockable_edges,
            "vocab_size": vocab_words.len(),
        },
        "total_bytes": total_bytes,
        "sha256": summary.files,
    });
    obvln_io::atomic_write_json(&root.join("manifest.json"), &manifest, Some(2))?;
    Ok(summary)
}

fn hash_tree(
    root: &Path,
    dir: &Path,
    files: &mut BTreeMap<String, String>,
    total: &mut u64,
) -> Result<(), SynthError> {
    let mut entries: Vec<PathBuf> = fs::read_dir(dir)
        .map_err(|e| obvln_io::IoError::io(dir, e))?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<_, _>>()
        .map_err(|e| obvln_io::IoError::io(dir, e))?;
    entries.sort();
    for p in entries {
        if p.is_dir() {
            hash_tree(root, &p, files, total)?;
        } else {
            let bytes = fs::read(&p).map_err(|e| obvln_io::IoError::io(&p, e))?;
            *total += bytes.len() as u64;
            let rel = p.strip_prefix(root).map_err(|e| out_err(&p, e))?;
            let rel = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy())
                .collect::<Vec<_>>()
                .join("/");
            let digest = Sha256::digest(&bytes);
            files.insert(rel, digest.iter().map(|b| format!("{b:02x}")).collect());
        }
    }
    Ok(())
}
