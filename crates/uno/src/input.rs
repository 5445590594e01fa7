//! Inputs: connectivity graphs and the R2R paths (scan, path_id, path) of train/val_seen/val_unseen.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;
use std::sync::Arc;

use obvln_graph::ScanGraph;
use serde::Deserialize;

use crate::UnoError;

/// The splits the reference scripts read, in their order.
pub const SPLITS: [&str; 3] = ["train", "val_seen", "val_unseen"];

/// The three fields of an R2R item the R2R-UNO scripts use.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct R2rPath {
    pub split: String,
    pub scan: String,
    pub path_id: i64,
    pub path: Vec<String>,
}

#[derive(Deserialize)]
struct RawItem {
    scan: String,
    path_id: i64,
    path: Vec<String>,
}

/// Reads `R2R_<split>.json` (or, if absent, DUET's `R2R_<split>_enc.json`) from `r2r_dir`, keeping
/// only scan, path_id and path (all the R2R-UNO scripts read).
pub fn read_r2r_paths(r2r_dir: &Path, splits: &[&str]) -> Result<Vec<R2rPath>, UnoError> {
    let mut out = Vec::new();
    for split in splits {
        let mut file = r2r_dir.join(format!("R2R_{split}.json"));
        if !file.is_file() {
            let enc = r2r_dir.join(format!("R2R_{split}_enc.json"));
            if enc.is_file() {
                file = enc;
            }
        }
        let items: Vec<serde_json::Value> = obvln_io::read_json(&file)?;
        for (index, v) in items.into_iter().enumerate() {
            let item: RawItem = serde_json::from_value(v).map_err(|e| UnoError::BadItem {
                file: file.clone(),
                index,
                message: e.to_string(),
            })?;
            out.push(R2rPath {
                split: split.to_string(),
                scan: item.scan,
                path_id: item.path_id,
                path: item.path,
            });
        }
    }
    Ok(out)
}

/// One R2R path resolved to viewpoint indices of its scan graph.
#[derive(Debug, Clone)]
pub struct IndexedPath {
    pub split: String,
    pub scan: String,
    pub path_id: i64,
    pub nodes: Vec<usize>,
    pub graph: Arc<ScanGraph>,
}

/// Graphs + resolved paths, in input order (split order, then file order), checked as the
/// reference requires: unique path_ids, known scans, every viewpoint a graph node, every
/// consecutive pair an edge (the reference's `remove_edge` would raise otherwise).
#[derive(Debug, Clone)]
pub struct UnoInput {
    pub graphs: BTreeMap<String, Arc<ScanGraph>>,
    pub paths: Vec<IndexedPath>,
}

impl UnoInput {
    /// Loads `<data_dir>/connectivity` (only the scans the paths use) and the R2R paths of
    /// [`SPLITS`] from `<data_dir>/R2R`.
    pub fn load(data_dir: &Path) -> Result<Self, UnoError> {
        Self::load_from(&data_dir.join("connectivity"), &data_dir.join("R2R"))
    }

    pub fn load_from(connectivity_dir: &Path, r2r_dir: &Path) -> Result<Self, UnoError> {
        let paths = read_r2r_paths(r2r_dir, &SPLITS)?;
        let scans: BTreeSet<&str> = paths.iter().map(|p| p.scan.as_str()).collect();
        let scans: Vec<&str> = scans.into_iter().collect();
        let graphs = obvln_graph::load_scans(connectivity_dir, &scans)?;
        Self::new(graphs, paths)
    }

    pub fn new(
        graphs: BTreeMap<String, Arc<ScanGraph>>,
        paths: Vec<R2rPath>,
    ) -> Result<Self, UnoError> {
        let mut seen: HashMap<i64, String> = HashMap::with_capacity(paths.len());
        let mut out = Vec::with_capacity(paths.len());
        for p in paths {
            if let Some(first) = seen.insert(p.path_id, p.split.clone()) {
                return Err(UnoError::DuplicatePathId {
                    path_id: p.path_id,
                    first,
                    second: p.split,
                });
            }
            let Some(g) = graphs.get(&p.scan) else {
                return Err(UnoError::UnknownScan {
                    split: p.split,
                    path_id: p.path_id,
                    scan: p.scan,
                });
            };
            let mut nodes = Vec::with_capacity(p.path.len());
            for vp in &p.path {
                match g.index(vp) {
                    Some(i) if g.is_node(i) => nodes.push(i),
                    _ => {
                        return Err(UnoError::NotANode {
                            split: p.split.clone(),
                            path_id: p.path_id,
                            scan: p.scan.clone(),
                            vp: vp.clone(),
                        });
                    }
                }
            }
            for w in nodes.windows(2) {
                if !g.has_edge(w[0], w[1]) {
                    return Err(UnoError::NotAnEdge {
                        split: p.split.clone(),
                        path_id: p.path_id,
                        scan: p.scan.clone(),
                        a: g.id(w[0]).to_string(),
                        b: g.id(w[1]).to_string(),
                    });
                }
            }
            out.push(IndexedPath {
                split: p.split,
                scan: p.scan,
                path_id: p.path_id,
                nodes,
                graph: g.clone(),
            });
        }
        Ok(UnoInput { graphs, paths: out })
    }
}
