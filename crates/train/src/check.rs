//! What a data root holds and lacks for a config (`cargo xtask data check`): every input
//! [`crate::data::load`] reads, checked as far as it can be without training — connectivity of the
//! scans the splits use, annotation splits, tokenizer, feature stores (key coverage of the
//! viewpoints those scans hold, width), inpainted features of the blocked edges, R2R-UNO block sets
//! against the annotations, the pretrained checkpoint — each missing piece with where it comes from.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use obvln_data::annotations::{
    BlockSet, PathAnnotation, block_file_name, load_block_set, load_paths, split_file,
};
use obvln_data::features::{
    FeatureKind, InpaintStore, SafetensorsFeatureStore, inpaint_key, view_key,
};
use obvln_data::tokenizer::BertTokenizer;
use obvln_graph::ScanGraph;

use crate::config::{Config, ModelKind, Preset};

/// Width of the official ViT-B/16 features the released checkpoints take.
pub const OFFICIAL_FEATURE_DIM: usize = 768;

/// Keys or scans listed by name in a finding before "… and N more".
const LIST: usize = 5;

/// How a piece stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Status {
    Ok,
    /// Usable, with a gap the run works around (e.g. inpainted views falling back to the normal ones).
    Warning,
    /// Absent or unusable: the config cannot run.
    Missing,
}

impl Status {
    fn label(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Warning => "warning",
            Status::Missing => "MISSING",
        }
    }
}

/// The inputs of a config.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub enum Piece {
    /// `connectivity/<scan>_connectivity.json` of the scans the splits use.
    Connectivity,
    /// The annotation file of a split (`data.train_split`, `data.eval_splits`).
    Split(String),
    /// `data.aug` (PREVALENT augmentation).
    Augmentation,
    /// `tokenizer/tokenizer.json`.
    Tokenizer,
    /// `data.features`.
    Features,
    /// `data.inpaint_features`.
    Inpaint,
    /// `R2R-UNO/block_{x}_edge_list.json`.
    Uno(usize),
    /// `model.checkpoint`.
    Checkpoint,
}

impl fmt::Display for Piece {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Piece::Connectivity => write!(f, "connectivity"),
            Piece::Split(s) => write!(f, "split {s}"),
            Piece::Augmentation => write!(f, "augmentation"),
            Piece::Tokenizer => write!(f, "tokenizer"),
            Piece::Features => write!(f, "features"),
            Piece::Inpaint => write!(f, "inpaint"),
            Piece::Uno(x) => write!(f, "R2R-UNO Block-{x}"),
            Piece::Checkpoint => write!(f, "checkpoint"),
        }
    }
}

/// One checked piece.
#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    pub piece: Piece,
    pub status: Status,
    /// The file or directory it is about.
    pub path: PathBuf,
    /// What was found, or what is missing (keys, scans, entries by name).
    pub detail: String,
    /// Where the missing piece comes from (set unless `status` is `Ok`).
    pub source: Option<String>,
    /// Needed for training only (evaluation runs without it).
    pub train_only: bool,
}

/// The findings of one config on one data root.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigReport {
    /// `name` of the config.
    pub name: String,
    pub config_file: PathBuf,
    pub root: PathBuf,
    pub findings: Vec<Finding>,
}

impl ConfigReport {
    /// Nothing missing: the config trains (and evaluates).
    pub fn can_run(&self) -> bool {
        self.findings.iter().all(|f| f.status != Status::Missing)
    }

    /// Nothing missing that evaluation needs.
    pub fn can_evaluate(&self) -> bool {
        self.findings
            .iter()
            .all(|f| f.status != Status::Missing || f.train_only)
    }

    pub fn missing(&self) -> impl Iterator<Item = &Finding> {
        self.findings.iter().filter(|f| f.status == Status::Missing)
    }

    /// The finding of `piece`.
    pub fn finding(&self, piece: &Piece) -> Option<&Finding> {
        self.findings.iter().find(|f| &f.piece == piece)
    }

    /// `ready`, `cannot train (evaluation inputs complete)` or `CANNOT RUN`.
    pub fn verdict(&self) -> &'static str {
        if self.can_run() {
            "ready"
        } else if self.can_evaluate() {
            "cannot train (evaluation inputs complete)"
        } else {
            "CANNOT RUN"
        }
    }
}

impl fmt::Display for ConfigReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let missing = self.missing().count();
        let warnings = self
            .findings
            .iter()
            .filter(|x| x.status == Status::Warning)
            .count();
        writeln!(
            f,
            "{} ({}) on {}: {} ({missing} missing, {warnings} warnings)",
            self.name,
            self.config_file.display(),
            self.root.display(),
            self.verdict()
        )?;
        for x in &self.findings {
            writeln!(
                f,
                "  {:<8} {:<18} {}: {}{}",
                x.status.label(),
                x.piece.to_string(),
                x.path.display(),
                x.detail,
                if x.train_only && x.status == Status::Missing {
                    " (training only)"
                } else {
                    ""
                }
            )?;
            if let Some(s) = &x.source {
                writeln!(f, "  {:<8} {:<18} -> {s}", "", "")?;
            }
        }
        Ok(())
    }
}

/// "a, b, c … and N more".
fn list<S: AsRef<str>>(items: &[S]) -> String {
    let shown: Vec<&str> = items.iter().take(LIST).map(AsRef::as_ref).collect();
    let mut s = shown.join(", ");
    if items.len() > LIST {
        s.push_str(&format!(" … and {} more", items.len() - LIST));
    }
    s
}

/// For a config whose data root is not `$VLN_DATA_DIR` (the demo's synthetic world): how to make it.
fn synth_hint(cfg: &Config) -> String {
    if cfg.data.root == "$VLN_DATA_DIR" {
        String::new()
    } else {
        format!(
            "; or the synthetic world of its data.root: cargo xtask synth --out {}",
            cfg.data.root
        )
    }
}

/// Checks configs against one data root, loading each file once for all of them.
pub struct Checker {
    root: PathBuf,
    graphs: HashMap<String, Result<Arc<ScanGraph>, String>>,
    annotations: HashMap<PathBuf, Result<Arc<Vec<PathAnnotation>>, String>>,
    stores: HashMap<PathBuf, Result<Arc<SafetensorsFeatureStore>, String>>,
    blocks: HashMap<(PathBuf, usize), Result<Arc<BlockSet>, String>>,
    tokenizer: Option<Result<usize, String>>,
}

/// The annotations of one split as the check saw them.
struct SplitPaths {
    train_only: bool,
    paths: Arc<Vec<PathAnnotation>>,
}

impl Checker {
    pub fn new(root: &Path) -> Self {
        Checker {
            root: root.to_path_buf(),
            graphs: HashMap::new(),
            annotations: HashMap::new(),
            stores: HashMap::new(),
            blocks: HashMap::new(),
            tokenizer: None,
        }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// What the root holds, one line per directory of the layout (`data/README.md`).
    pub fn inventory(&self) -> Vec<String> {
        let r = &self.root;
        let mut out = Vec::new();
        let conn = r.join("connectivity");
        out.push(match obvln_graph::list_scans(&conn) {
            Ok(s) => format!("connectivity/: {} scans", s.len()),
            Err(_) if conn.is_dir() => "connectivity/: no scans".into(),
            Err(_) => "connectivity/: absent".into(),
        });
        out.push(format!("R2R/: {}", names(&r.join("R2R"), ".json")));
        out.push(format!(
            "tokenizer/tokenizer.json: {}",
            if r.join("tokenizer").join("tokenizer.json").is_file() {
                "present"
            } else {
                "absent"
            }
        ));
        let mut stores = Vec::new();
        find_files(r, r, ".safetensors", 3, &mut stores);
        stores.sort();
        out.push(format!(
            "feature stores (*.safetensors): {}",
            if stores.is_empty() {
                "none".into()
            } else {
                stores.join(", ")
            }
        ));
        out.push(format!("R2R-UNO/: {}", names(&r.join("R2R-UNO"), ".json")));
        out
    }

    fn graph(&mut self, scan: &str) -> Result<Arc<ScanGraph>, String> {
        let dir = self.root.join("connectivity");
        self.graphs
            .entry(scan.to_string())
            .or_insert_with(|| {
                ScanGraph::load_scan(&dir, scan)
                    .map(Arc::new)
                    .map_err(|e| e.to_string())
            })
            .clone()
    }

    fn paths(&mut self, file: &Path) -> Result<Arc<Vec<PathAnnotation>>, String> {
        self.annotations
            .entry(file.to_path_buf())
            .or_insert_with(|| load_paths(file).map(Arc::new).map_err(|e| e.to_string()))
            .clone()
    }

    fn store(&mut self, file: &Path) -> Result<Arc<SafetensorsFeatureStore>, String> {
        self.stores
            .entry(file.to_path_buf())
            .or_insert_with(|| {
                SafetensorsFeatureStore::open(file)
                    .map(Arc::new)
                    .map_err(|e| e.to_string())
            })
            .clone()
    }

    fn block_set(&mut self, file: &Path, x: usize) -> Result<Arc<BlockSet>, String> {
        self.blocks
            .entry((file.to_path_buf(), x))
            .or_insert_with(|| {
                load_block_set(file, Some(x))
                    .map(Arc::new)
                    .map_err(|e| e.to_string())
            })
            .clone()
    }

    /// Checks `cfg` (read from `config_file`) against the root. Training needs the train split,
    /// `data.aug`, `data.train_blocks` and `model.checkpoint` on top of what evaluation needs.
    pub fn check(&mut self, cfg: &Config, config_file: &Path) -> ConfigReport {
        let root = self.root.clone();
        let synth = synth_hint(cfg);
        let mut findings = Vec::new();
        let r2r_dir = root.join("R2R");

        // Annotation splits: eval splits first, then the train split (training only).
        let mut splits: Vec<(String, bool)> = cfg
            .data
            .eval_splits
            .iter()
            .map(|s| (s.clone(), false))
            .collect();
        if !cfg.data.eval_splits.contains(&cfg.data.train_split) {
            splits.push((cfg.data.train_split.clone(), true));
        }
        let mut loaded: BTreeMap<String, SplitPaths> = BTreeMap::new();
        for (split, train_only) in &splits {
            let piece = Piece::Split(split.clone());
            let source = Some(format!(
                "the R2R release (Matterport3DSimulator tasks/R2R/data/download.sh) into {}{synth}",
                r2r_dir.display()
            ));
            match split_file(&r2r_dir, split) {
                Err(e) => findings.push(Finding {
                    piece,
                    status: Status::Missing,
                    path: r2r_dir.join(format!("R2R_{split}.json")),
                    detail: e.to_string(),
                    source,
                    train_only: *train_only,
                }),
                Ok(file) => match self.paths(&file) {
                    Err(e) => findings.push(Finding {
                        piece,
                        status: Status::Missing,
                        path: file,
                        detail: e,
                        source,
                        train_only: *train_only,
                    }),
                    Ok(paths) => {
                        findings.push(Finding {
                            piece,
                            status: Status::Ok,
                            detail: annotation_summary(&paths),
                            path: file,
                            source: None,
                            train_only: *train_only,
                        });
                        loaded.insert(
                            split.clone(),
                            SplitPaths {
                                train_only: *train_only,
                                paths,
                            },
                        );
                    }
                },
            }
        }
        let mut aug_paths = None;
        if !cfg.data.aug.is_empty() {
            let file = root.join(&cfg.data.aug);
            let source = Some(
                "the VLN-DUET release's R2R/annotations/prevalent_aug_train_enc.json (PREVALENT's \
                 prevalent_aug.json encoded with cargo xtask encode works too); data.aug = \"\" \
                 trains without"
                    .to_string(),
            );
            let (status, detail) = if !file.is_file() {
                (Status::Missing, "not found".to_string())
            } else {
                match self.paths(&file) {
                    Err(e) => (Status::Missing, e),
                    Ok(paths) => {
                        let d = annotation_summary(&paths);
                        aug_paths = Some(paths);
                        (Status::Ok, d)
                    }
                }
            };
            findings.push(Finding {
                piece: Piece::Augmentation,
                status,
                path: file,
                detail,
                source: (status != Status::Ok).then_some(source).flatten(),
                train_only: true,
            });
        }

        // Connectivity of every scan the loaded annotations use.
        let mut eval_scans = BTreeSet::new();
        let mut train_scans = BTreeSet::new();
        for s in loaded.values() {
            let set = if s.train_only {
                &mut train_scans
            } else {
                &mut eval_scans
            };
            set.extend(s.paths.iter().map(|p| p.scan.clone()));
        }
        if let Some(a) = &aug_paths {
            train_scans.extend(a.iter().map(|p| p.scan.clone()));
        }
        let all_scans: BTreeSet<String> = eval_scans.union(&train_scans).cloned().collect();
        let conn = root.join("connectivity");
        let mut graphs: BTreeMap<String, Arc<ScanGraph>> = BTreeMap::new();
        {
            let source = Some(format!(
                "the connectivity/ folder of peteanderson80/Matterport3DSimulator into {}{synth}",
                conn.display()
            ));
            let mut bad: Vec<String> = Vec::new();
            let mut bad_eval = false;
            for scan in &all_scans {
                match self.graph(scan) {
                    Ok(g) => {
                        graphs.insert(scan.clone(), g);
                    }
                    Err(e) => {
                        bad_eval |= eval_scans.contains(scan);
                        bad.push(
                            if conn.join(format!("{scan}_connectivity.json")).is_file() {
                                e
                            } else {
                                format!("{scan}_connectivity.json")
                            },
                        );
                    }
                }
            }
            let (status, detail) = if !conn.is_dir() {
                (Status::Missing, "not found".to_string())
            } else if !bad.is_empty() {
                (
                    Status::Missing,
                    format!(
                        "{} of the {} scans the splits use lack or fail: {}",
                        bad.len(),
                        all_scans.len(),
                        list(&bad)
                    ),
                )
            } else if all_scans.is_empty() {
                (
                    Status::Ok,
                    "present (no split loaded, so no scan checked)".to_string(),
                )
            } else {
                (
                    Status::Ok,
                    format!("the {} scans the splits use all load", all_scans.len()),
                )
            };
            findings.push(Finding {
                piece: Piece::Connectivity,
                status,
                path: conn,
                detail,
                source: (status != Status::Ok).then_some(source).flatten(),
                train_only: !bad_eval && !bad.is_empty(),
            });
        }

        // Tokenizer.
        {
            let file = root.join("tokenizer").join("tokenizer.json");
            let tok = self
                .tokenizer
                .get_or_insert_with(|| {
                    BertTokenizer::from_file(&file)
                        .map(|t| t.vocab_size())
                        .map_err(|e| e.to_string())
                })
                .clone();
            let (status, detail) = match tok {
                Ok(n) => (Status::Ok, format!("{n} tokens")),
                Err(_) if !file.is_file() => (Status::Missing, "not found".to_string()),
                Err(e) => (Status::Missing, e),
            };
            findings.push(Finding {
                piece: Piece::Tokenizer,
                status,
                path: file,
                detail,
                source: (status != Status::Ok).then(|| {
                    format!(
                        "bert-base-uncased's tokenizer.json (its Hugging Face model page) into \
                         {}/tokenizer/{synth}",
                        root.display()
                    )
                }),
                train_only: false,
            });
        }

        // View features: every included viewpoint of every scan the splits use.
        let features_file = root.join(&cfg.data.features);
        let features_dim =
            self.check_views(cfg, &features_file, &graphs, &eval_scans, &mut findings);

        // R2R-UNO block sets: eval_blocks on the eval splits, train_blocks on the train split.
        let mut xs: BTreeMap<usize, bool> = BTreeMap::new();
        for &x in &cfg.data.train_blocks {
            xs.insert(x, true);
        }
        for &x in &cfg.data.eval_blocks {
            xs.insert(x, false);
        }
        let mut block_sets: BTreeMap<usize, Arc<BlockSet>> = BTreeMap::new();
        for (&x, &train_only) in &xs {
            let file = root.join("R2R-UNO").join(block_file_name(x));
            let source = Some(format!(
                "cargo xtask uno --data-dir {root} --out {root}/R2R-UNO (from this root's \
                 connectivity and R2R annotations){synth}",
                root = root.display()
            ));
            let (status, detail) = if !file.is_file() {
                (Status::Missing, "not found".to_string())
            } else {
                match self.block_set(&file, x) {
                    Err(e) => (Status::Missing, e),
                    Ok(set) => {
                        let r = uno_against_annotations(
                            &set,
                            x,
                            &loaded,
                            &cfg.data.train_split,
                            &cfg.data.eval_blocks,
                            &graphs,
                        );
                        block_sets.insert(x, set);
                        r
                    }
                }
            };
            findings.push(Finding {
                piece: Piece::Uno(x),
                status,
                path: file,
                detail,
                source: (status != Status::Ok).then_some(source).flatten(),
                train_only,
            });
        }

        // Inpainted views of the blocked edges of every obstructed episode the run uses.
        if cfg.data.use_inpaint && !cfg.data.inpaint_features.is_empty() {
            let file = root.join(&cfg.data.inpaint_features);
            self.check_inpaint(
                cfg,
                &file,
                features_dim,
                &loaded,
                &block_sets,
                &mut findings,
            );
        }

        // Pretrained checkpoint (relative to the working directory, as `train` reads it).
        if !cfg.model.checkpoint.is_empty() {
            let file = PathBuf::from(&cfg.model.checkpoint);
            let ok = file.is_file();
            let release = match cfg.model.kind {
                ModelKind::Duet(_) => {
                    "the pretrained DUET of the VLN-DUET release (R2R pretraining, \
                     model_step_100000.pt)"
                }
                ModelKind::Hamt(_) => {
                    "the HAMT stage-1 pretraining checkpoint of the VLN-HAMT release \
                     (vitbase-6tasks-pretrain/model_step_130000.pt)"
                }
            };
            findings.push(Finding {
                piece: Piece::Checkpoint,
                status: if ok { Status::Ok } else { Status::Missing },
                detail: if ok {
                    "present".into()
                } else {
                    format!(
                        "not found (relative to the working directory {})",
                        std::env::current_dir()
                            .map(|d| d.display().to_string())
                            .unwrap_or_default()
                    )
                },
                path: file,
                source: (!ok).then(|| {
                    format!(
                        "{release}{}",
                        if cfg.model.require_checkpoint {
                            ""
                        } else {
                            "; model.checkpoint = \"\" trains from scratch"
                        }
                    )
                }),
                train_only: true,
            });
        }

        ConfigReport {
            name: cfg.name.clone(),
            config_file: config_file.to_path_buf(),
            root,
            findings,
        }
    }

    /// The features finding; returns the store's width when it opened.
    fn check_views(
        &mut self,
        cfg: &Config,
        file: &Path,
        graphs: &BTreeMap<String, Arc<ScanGraph>>,
        eval_scans: &BTreeSet<String>,
        findings: &mut Vec<Finding>,
    ) -> Option<usize> {
        let synth = synth_hint(cfg);
        let source = format!(
            "convert the VLN-DUET release's pth_vit_base_patch16_224_imagenet.hdf5: cargo xtask \
             features import --hdf5 pth_vit_base_patch16_224_imagenet.hdf5 --out {} \
             --connectivity {}{synth}",
            file.display(),
            self.root.join("connectivity").display()
        );
        let mut push = |status: Status, detail: String, train_only: bool| {
            findings.push(Finding {
                piece: Piece::Features,
                status,
                path: file.to_path_buf(),
                detail,
                source: (status != Status::Ok).then(|| source.clone()),
                train_only,
            })
        };
        if !file.is_file() {
            push(Status::Missing, "not found".into(), false);
            return None;
        }
        let store = match self.store(file) {
            Ok(s) => s,
            Err(e) => {
                push(Status::Missing, e, false);
                return None;
            }
        };
        let dim = InpaintStore::dim(&*store);
        if store.kind() == Some(FeatureKind::Inpaint) {
            push(
                Status::Missing,
                "holds inpainted views (metadata kind \"inpaint\"), not view features".into(),
                false,
            );
            return Some(dim);
        }
        let mut missing: Vec<String> = Vec::new();
        let mut missing_eval = false;
        let mut scans_missing = BTreeSet::new();
        let mut needed = 0usize;
        for (scan, g) in graphs {
            for vp in g.viewpoints().iter().filter(|v| v.included) {
                needed += 1;
                let key = view_key(scan, &vp.id);
                if !store.contains(&key) {
                    missing_eval |= eval_scans.contains(scan);
                    scans_missing.insert(scan.clone());
                    missing.push(key);
                }
            }
        }
        let width = format!("{} keys, width {dim}", store.len());
        if !missing.is_empty() {
            push(
                Status::Missing,
                format!(
                    "{width}; {} of the {needed} viewpoints of the splits' scans lack features \
                     ({} scans: {}): {}",
                    missing.len(),
                    scans_missing.len(),
                    list(&scans_missing.into_iter().collect::<Vec<_>>()),
                    list(&missing)
                ),
                !missing_eval,
            );
        } else if !cfg.model.checkpoint.is_empty()
            && cfg.model.preset == Preset::Base
            && dim != OFFICIAL_FEATURE_DIM
        {
            push(
                Status::Warning,
                format!(
                    "{width}; the official base checkpoints take width {OFFICIAL_FEATURE_DIM} \
                     (import with --dim {OFFICIAL_FEATURE_DIM})"
                ),
                false,
            );
        } else {
            push(
                Status::Ok,
                format!("{width}; all {needed} viewpoints of the splits' scans covered"),
                false,
            );
        }
        Some(dim)
    }

    fn check_inpaint(
        &mut self,
        cfg: &Config,
        file: &Path,
        features_dim: Option<usize>,
        loaded: &BTreeMap<String, SplitPaths>,
        block_sets: &BTreeMap<usize, Arc<BlockSet>>,
        findings: &mut Vec<Finding>,
    ) {
        let synth = synth_hint(cfg);
        let source = format!(
            "convert the ObstructedVLN release's inpaint_features.hdf5: cargo xtask features \
             import --kind inpaint --hdf5 inpaint_features.hdf5 --out {}; or data.use_inpaint = \
             false{synth}",
            file.display()
        );
        let mut push = |status: Status, detail: String| {
            findings.push(Finding {
                piece: Piece::Inpaint,
                status,
                path: file.to_path_buf(),
                detail,
                source: (status != Status::Ok).then(|| source.clone()),
                train_only: false,
            })
        };
        if !file.is_file() {
            push(Status::Missing, "not found".into());
            return;
        }
        let store = match self.store(file) {
            Ok(s) => s,
            Err(e) => {
                push(Status::Missing, e);
                return;
            }
        };
        let dim = InpaintStore::dim(&*store);
        if let Some(d) = features_dim.filter(|&d| d != dim) {
            push(
                Status::Missing,
                format!("width {dim}, but data.features has width {d}"),
            );
            return;
        }
        // (split, x) pairs the run builds obstructed episodes from.
        let mut keys = BTreeSet::new();
        for (split, s) in loaded {
            let mut xs: BTreeSet<usize> = BTreeSet::new();
            if split == &cfg.data.train_split {
                xs.extend(&cfg.data.train_blocks);
            }
            if cfg.data.eval_splits.contains(split) {
                xs.extend(&cfg.data.eval_blocks);
            }
            for x in &xs {
                let Some(set) = block_sets.get(x) else {
                    continue;
                };
                for p in s.paths.iter() {
                    let pid = p.path_id.to_string();
                    let Some(entries) = set.get(&p.scan).and_then(|m| m.get(&pid)) else {
                        continue;
                    };
                    for e in entries {
                        for [a, b] in &e.blocked_edges {
                            keys.insert(inpaint_key(&p.scan, &pid, a, b));
                            keys.insert(inpaint_key(&p.scan, &pid, b, a));
                        }
                    }
                }
            }
        }
        let missing: Vec<&String> = keys.iter().filter(|k| !store.contains(k)).collect();
        let head = format!("{} keys, width {dim}", store.len());
        if missing.is_empty() {
            push(
                Status::Ok,
                format!(
                    "{head}; all {} blocked-edge views of the obstructed episodes covered",
                    keys.len()
                ),
            );
        } else {
            push(
                Status::Warning,
                format!(
                    "{head}; {} of the {} blocked-edge views lack inpainted features (those fall \
                     back to the normal views): {}",
                    missing.len(),
                    keys.len(),
                    list(&missing)
                ),
            );
        }
    }
}

/// "N paths, M instructions, encodings stored | tokenised when loaded".
fn annotation_summary(paths: &[PathAnnotation]) -> String {
    let instructions: usize = paths.iter().map(|p| p.instructions.len()).sum();
    let encoded = paths.iter().filter(|p| p.instr_encodings.is_some()).count();
    format!(
        "{} paths, {instructions} instructions, {}",
        paths.len(),
        if encoded == paths.len() {
            "instr_encodings stored".to_string()
        } else if encoded == 0 {
            "tokenised when loaded".to_string()
        } else {
            format!("{encoded} with instr_encodings, the rest tokenised when loaded")
        }
    )
}

/// Block set x against the annotations: every entry of a loaded split's path must start from that
/// path (`original_path`) and block edges of its scan's graph; splits evaluated on x should have
/// entries.
fn uno_against_annotations(
    set: &BlockSet,
    x: usize,
    loaded: &BTreeMap<String, SplitPaths>,
    train_split: &str,
    eval_blocks: &[usize],
    graphs: &BTreeMap<String, Arc<ScanGraph>>,
) -> (Status, String) {
    let entries: usize = set.values().flat_map(|m| m.values()).map(Vec::len).sum();
    let mut mismatched: Vec<String> = Vec::new();
    let mut per_split = Vec::new();
    let mut empty_eval = Vec::new();
    for (split, s) in loaded {
        let mut with = 0usize;
        for p in s.paths.iter() {
            let pid = p.path_id.to_string();
            let Some(list) = set.get(&p.scan).and_then(|m| m.get(&pid)) else {
                continue;
            };
            with += 1;
            for (k, e) in list.iter().enumerate() {
                let at = || format!("{}/{pid}/entry {k}", p.scan);
                if e.original_path != p.path {
                    mismatched.push(format!("{} (original_path is not the R2R path)", at()));
                } else if let Some(g) = graphs.get(&p.scan) {
                    let unknown = e
                        .blocked_edges
                        .iter()
                        .flatten()
                        .find(|v| g.index(v).is_none());
                    let not_edge = e.blocked_edges.iter().find(|[a, b]| {
                        matches!((g.index(a), g.index(b)), (Some(i), Some(j)) if !g.has_edge(i, j))
                    });
                    if let Some(v) = unknown {
                        mismatched.push(format!("{} (viewpoint {v} not in {})", at(), p.scan));
                    } else if let Some([a, b]) = not_edge {
                        mismatched.push(format!("{} ({a}–{b} is not an edge)", at()));
                    }
                }
            }
        }
        per_split.push(format!("{split} {with}/{}", s.paths.len()));
        if with == 0 && split != train_split && eval_blocks.contains(&x) {
            empty_eval.push(split.clone());
        }
    }
    let coverage = format!(
        "{entries} entries; paths with entries: {}",
        if per_split.is_empty() {
            "no split loaded".to_string()
        } else {
            per_split.join(", ")
        }
    );
    if !mismatched.is_empty() {
        (
            Status::Missing,
            format!(
                "{coverage}; {} entries do not match the annotations or graphs (generated from \
                 other data?): {}",
                mismatched.len(),
                list(&mismatched)
            ),
        )
    } else if !empty_eval.is_empty() {
        (
            Status::Warning,
            format!(
                "{coverage}; no Block-{x} episodes for {}",
                empty_eval.join(", ")
            ),
        )
    } else {
        (Status::Ok, coverage)
    }
}

/// File names in `dir` ending in `suffix`, sorted, or "absent" / "none".
fn names(dir: &Path, suffix: &str) -> String {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return "absent".into();
    };
    let mut v: Vec<String> = rd
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(suffix))
        .collect();
    v.sort();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

/// Files under `dir` (to `depth` levels) ending in `suffix`, relative to `root`.
fn find_files(root: &Path, dir: &Path, suffix: &str, depth: usize, out: &mut Vec<String>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() && depth > 0 {
            find_files(root, &p, suffix, depth - 1, out);
        } else if p.to_string_lossy().ends_with(suffix) {
            out.push(p.strip_prefix(root).unwrap_or(&p).display().to_string());
        }
    }
}

/// Checks one config against `root` (see [`Checker::check`]).
pub fn check_config(cfg: &Config, config_file: &Path, root: &Path) -> ConfigReport {
    Checker::new(root).check(cfg, config_file)
}
