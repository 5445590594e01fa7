//! R2R annotations (raw `R2R_<split>.json`, DUET `R2R_<split>_enc.json`, PREVALENT augmentation,
//! DUET pretraining `*.jsonl`) and the R2R-UNO block lists (`block_edge_list.json`,
//! `block_{x}_edge_list.json`). Readers: `load_instr_datasets` / `construct_instrs` of
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/r2r/data_utils.py>; writers of
//! the block lists: `R2R-UNO/step00_block_edge.py` and `VLN-DUET/preprocess/get_block_data.py` of
//! <https://github.com/honghd16/ObstructedVLN/tree/93a593c>.

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::tokenizer::{BertTokenizer, TokenizerError};

#[derive(Debug, thiserror::Error)]
pub enum AnnotationError {
    #[error(transparent)]
    Io(#[from] obvln_io::IoError),
    #[error("{file}: item {index}{}: {problem}", path_id.map(|p| format!(" (path_id {p})")).unwrap_or_default())]
    Item {
        file: PathBuf,
        index: usize,
        path_id: Option<u64>,
        problem: String,
    },
    #[error("{file}: line {line}: {problem}")]
    Line {
        file: PathBuf,
        line: usize,
        problem: String,
    },
    #[error("{file}: {key}: {problem}")]
    Key {
        file: PathBuf,
        key: String,
        problem: String,
    },
    #[error("path_id {path_id} appears in both {first} and {second}")]
    DuplicatePathId {
        path_id: u64,
        first: PathBuf,
        second: PathBuf,
    },
    #[error("no annotation file for split {split:?}: tried {}", tried.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))]
    MissingSplit { split: String, tried: Vec<PathBuf> },
    #[error("path_id {path_id} ({scan}) has no instr_encodings and no tokenizer was given")]
    MissingEncodings { path_id: u64, scan: String },
    #[error("path_id {path_id}, instruction {index}: {source}")]
    Tokenize {
        path_id: u64,
        index: usize,
        #[source]
        source: TokenizerError,
    },
}

fn item_err(
    file: &Path,
    index: usize,
    path_id: Option<u64>,
    problem: impl Into<String>,
) -> AnnotationError {
    AnnotationError::Item {
        file: file.to_path_buf(),
        index,
        path_id,
        problem: problem.into(),
    }
}

/// One R2R path with its instructions (raw, `_enc` and PREVALENT files share this schema).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PathAnnotation {
    pub path_id: u64,
    pub scan: String,
    /// Viewpoint ids, start first, goal last (test split: only the start).
    pub path: Vec<String>,
    /// Start heading in radians (start elevation is 0).
    pub heading: f64,
    /// Path length in metres rounded to 2 decimals; absent in test and PREVALENT files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distance: Option<f64>,
    pub instructions: Vec<String>,
    /// One token-id list per instruction (`_enc` files only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instr_encodings: Option<Vec<Vec<u32>>>,
}

/// One instruction as an episode item (DUET `construct_instrs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstructionItem {
    /// `"<path_id>_<j>"`.
    pub instr_id: String,
    pub path_id: u64,
    pub instr_index: usize,
    pub scan: String,
    pub path: Vec<String>,
    pub heading: f64,
    /// Empty when read from a pretraining jsonl without text.
    pub instruction: String,
    pub instr_encoding: Vec<u32>,
}

pub(crate) fn validate_path(
    file: &Path,
    index: usize,
    p: &PathAnnotation,
) -> Result<(), AnnotationError> {
    let bad = |m: String| Err(item_err(file, index, Some(p.path_id), m));
    if p.scan.is_empty() {
        return bad("empty scan".into());
    }
    if p.path.is_empty() {
        return bad("empty path".into());
    }
    if let Some(i) = p.path.iter().position(|v| v.is_empty()) {
        return bad(format!("path[{i}] is an empty viewpoint id"));
    }
    if !p.heading.is_finite() {
        return bad("heading is not finite".into());
    }
    if let Some(enc) = &p.instr_encodings
        && enc.len() != p.instructions.len()
    {
        return bad(format!(
            "{} instr_encodings for {} instructions",
            enc.len(),
            p.instructions.len()
        ));
    }
    Ok(())
}

/// Reads a JSON array of [`PathAnnotation`] (`R2R_<split>.json`, `R2R_<split>_enc.json`,
/// `prevalent_aug_train_enc.json`). Errors name the file, item index and path_id.
pub fn load_paths(file: &Path) -> Result<Vec<PathAnnotation>, AnnotationError> {
    let items: Vec<serde_json::Value> = obvln_io::read_json(file)?;
    let mut out = Vec::with_capacity(items.len());
    for (index, v) in items.into_iter().enumerate() {
        let path_id = v.get("path_id").and_then(|p| p.as_u64());
        let p: PathAnnotation =
            serde_json::from_value(v).map_err(|e| item_err(file, index, path_id, e.to_string()))?;
        validate_path(file, index, &p)?;
        out.push(p);
    }
    Ok(out)
}

/// The file of `split` in `dir`: a split containing '/' is itself a path (DUET's `--aug`
/// convention); otherwise `R2R_<split>_enc.json` if present, else `R2R_<split>.json`.
pub fn split_file(dir: &Path, split: &str) -> Result<PathBuf, AnnotationError> {
    if split.contains('/') {
        return Ok(PathBuf::from(split));
    }
    let tried = vec![
        dir.join(format!("R2R_{split}_enc.json")),
        dir.join(format!("R2R_{split}.json")),
    ];
    tried
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .ok_or(AnnotationError::MissingSplit {
            split: split.to_string(),
            tried,
        })
}

/// Paths of several splits, concatenated in order (DUET `load_instr_datasets`), checking that
/// path_ids are unique within and across the files.
pub fn load_splits(dir: &Path, splits: &[&str]) -> Result<Vec<PathAnnotation>, AnnotationError> {
    let mut seen: HashMap<u64, PathBuf> = HashMap::new();
    let mut out = Vec::new();
    for split in splits {
        let file = split_file(dir, split)?;
        let paths = load_paths(&file)?;
        for p in &paths {
            if let Some(first) = seen.insert(p.path_id, file.clone()) {
                return Err(AnnotationError::DuplicatePathId {
                    path_id: p.path_id,
                    first,
                    second: file,
                });
            }
        }
        out.extend(paths);
    }
    Ok(out)
}

/// One item per instruction (DUET `construct_instrs`): `instr_id = "<path_id>_<j>"`,
/// `instr_encoding = instr_encodings[j][:max_instr_len]`. Paths without stored encodings are
/// encoded with `tokenizer` (same convention); without one that is an error.
pub fn construct_instrs(
    paths: &[PathAnnotation],
    max_instr_len: usize,
    tokenizer: Option<&BertTokenizer>,
) -> Result<Vec<InstructionItem>, AnnotationError> {
    let mut out = Vec::new();
    for p in paths {
        for (j, instruction) in p.instructions.iter().enumerate() {
            let instr_encoding = match (&p.instr_encodings, tokenizer) {
                (Some(enc), _) => {
                    let e = enc
                        .get(j)
                        .ok_or_else(|| AnnotationError::MissingEncodings {
                            path_id: p.path_id,
                            scan: p.scan.clone(),
                        })?;
                    e[..e.len().min(max_instr_len)].to_vec()
                }
                (None, Some(tok)) => {
                    tok.encode_instruction(instruction, max_instr_len)
                        .map_err(|source| AnnotationError::Tokenize {
                            path_id: p.path_id,
                            index: j,
                            source,
                        })?
                }
                (None, None) => {
                    return Err(AnnotationError::MissingEncodings {
                        path_id: p.path_id,
                        scan: p.scan.clone(),
                    });
                }
            };
            out.push(InstructionItem {
                instr_id: format!("{}_{}", p.path_id, j),
                path_id: p.path_id,
                instr_index: j,
                scan: p.scan.clone(),
                path: p.path.clone(),
                heading: p.heading,
                instruction: instruction.clone(),
                instr_encoding,
            });
        }
    }
    Ok(out)
}

/// Adds `instr_encodings` (full `[CLS] … [SEP]`, untruncated) to paths that lack them — what the
/// DUET `_enc.json` files hold.
pub fn encode_paths(
    paths: &mut [PathAnnotation],
    tokenizer: &BertTokenizer,
) -> Result<(), AnnotationError> {
    for p in paths.iter_mut().filter(|p| p.instr_encodings.is_none()) {
        let enc = p
            .instructions
            .iter()
            .enumerate()
            .map(|(j, s)| {
                tokenizer
                    .encode(s)
                    .map_err(|source| AnnotationError::Tokenize {
                        path_id: p.path_id,
                        index: j,
                        source,
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        p.instr_encodings = Some(enc);
    }
    Ok(())
}

#[derive(Deserialize)]
struct JsonlItem {
    instr_id: String,
    #[serde(default)]
    path_id: Option<u64>,
    scan: String,
    path: Vec<String>,
    heading: f64,
    #[serde(default)]
    instruction: String,
    instr_encoding: Vec<u32>,
}

/// DUET pretraining jsonl (`pretrain_map/R2R_<split>_enc.jsonl`, one instruction per line:
/// `instr_id, scan, path, heading, instr_encoding`). path_id and instr_index come from
/// `instr_id = "<path_id>_<j>"` (a `path_id` field wins if present). Encodings are kept whole
/// (the pretraining loader slices to `max_txt_len` itself).
pub fn load_pretrain_jsonl(file: &Path) -> Result<Vec<InstructionItem>, AnnotationError> {
    let text = fs::read_to_string(file).map_err(|e| obvln_io::IoError::io(file, e))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |problem: String| AnnotationError::Line {
            file: file.to_path_buf(),
            line: i + 1,
            problem,
        };
        let it: JsonlItem = serde_json::from_str(line).map_err(|e| bad(e.to_string()))?;
        let (prefix, j) = it.instr_id.rsplit_once('_').ok_or_else(|| {
            bad(format!(
                "instr_id {:?} is not <path_id>_<index>",
                it.instr_id
            ))
        })?;
        let instr_index: usize = j
            .parse()
            .map_err(|_| bad(format!("instr_id {:?}: bad instruction index", it.instr_id)))?;
        let path_id = match it.path_id {
            Some(p) => p,
            None => prefix.parse().map_err(|_| {
                bad(format!(
                    "instr_id {:?}: path_id is not an integer",
                    it.instr_id
                ))
            })?,
        };
        if it.path.is_empty() {
            return Err(bad("empty path".into()));
        }
        out.push(InstructionItem {
            instr_id: it.instr_id,
            path_id,
            instr_index,
            scan: it.scan,
            path: it.path,
            heading: it.heading,
            instruction: it.instruction,
            instr_encoding: it.instr_encoding,
        });
    }
    Ok(out)
}

/// An undirected edge as stored (`[vpA, vpB]`, in gt-path direction).
pub type Edge = [String; 2];

/// One R2R-UNO entry `[blocked_edges, new_path, original_path, detailed_path]`
/// (`get_block_data.py`); (de)serialises as that 4-element array.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "RawEntry", into = "RawEntry")]
pub struct BlockEntry {
    pub blocked_edges: Vec<Edge>,
    /// The episode path slot (`path` of the ObVLN item).
    pub new_path: Vec<String>,
    pub original_path: Vec<String>,
    /// The gt trajectory for metrics.
    pub detailed_path: Vec<String>,
}

#[derive(Serialize, Deserialize)]
struct RawEntry(Vec<Edge>, Vec<String>, Vec<String>, Vec<String>);

impl From<RawEntry> for BlockEntry {
    fn from(r: RawEntry) -> Self {
        BlockEntry {
            blocked_edges: r.0,
            new_path: r.1,
            original_path: r.2,
            detailed_path: r.3,
        }
    }
}

impl From<BlockEntry> for RawEntry {
    fn from(e: BlockEntry) -> Self {
        RawEntry(
            e.blocked_edges,
            e.new_path,
            e.original_path,
            e.detailed_path,
        )
    }
}

/// `block_{x}_edge_list.json`: scan → path_id (string) → entries; keys sorted as `sort_keys`.
pub type BlockSet = BTreeMap<String, BTreeMap<String, Vec<BlockEntry>>>;

/// `block_edge_list.json` (step00): scan → path_id (string) → redundant gt-path edges.
pub type RedundantEdges = BTreeMap<String, BTreeMap<String, Vec<Edge>>>;

/// Reads one `block_{x}_edge_list.json`; with `expect_edges = Some(x)` every entry must block
/// exactly x edges. Errors name file, scan/path_id/entry and problem.
pub fn load_block_set(
    file: &Path,
    expect_edges: Option<usize>,
) -> Result<BlockSet, AnnotationError> {
    let set: BlockSet = obvln_io::read_json(file)?;
    for (scan, per_path) in &set {
        for (pid, entries) in per_path {
            let key = |k: usize| format!("{scan}/{pid}/entry {k}");
            if pid.parse::<u64>().is_err() {
                return Err(AnnotationError::Key {
                    file: file.into(),
                    key: format!("{scan}/{pid}"),
                    problem: "path_id is not an integer".into(),
                });
            }
            for (k, e) in entries.iter().enumerate() {
                let bad = |problem: String| AnnotationError::Key {
                    file: file.into(),
                    key: key(k),
                    problem,
                };
                if let Some(x) = expect_edges
                    && e.blocked_edges.len() != x
                {
                    return Err(bad(format!(
                        "{} blocked edges, expected {x}",
                        e.blocked_edges.len()
                    )));
                }
                if e.blocked_edges.is_empty() {
                    return Err(bad("no blocked edges".into()));
                }
                for (name, p) in [
                    ("new_path", &e.new_path),
                    ("original_path", &e.original_path),
                    ("detailed_path", &e.detailed_path),
                ] {
                    if p.is_empty() {
                        return Err(bad(format!("empty {name}")));
                    }
                }
            }
        }
    }
    Ok(set)
}

/// Writes a block set in the reference layout (`json.dump(sort_keys=True, indent=4)`), atomically.
pub fn write_block_set(file: &Path, set: &BlockSet) -> Result<(), AnnotationError> {
    obvln_io::atomic_write_json(file, set, Some(4))?;
    Ok(())
}

/// Reads `block_edge_list.json`.
pub fn load_redundant_edges(file: &Path) -> Result<RedundantEdges, AnnotationError> {
    Ok(obvln_io::read_json(file)?)
}

/// The R2R-UNO sets by block count x.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BlockSets {
    pub sets: BTreeMap<usize, BlockSet>,
}

impl BlockSets {
    /// Reads `dir/block_{x}_edge_list.json` for each x.
    pub fn load(dir: &Path, xs: &[usize]) -> Result<BlockSets, AnnotationError> {
        let mut sets = BTreeMap::new();
        for &x in xs {
            sets.insert(x, load_block_set(&dir.join(block_file_name(x)), Some(x))?);
        }
        Ok(BlockSets { sets })
    }

    /// Entries of (x, scan, path_id) in stored order; empty when absent.
    pub fn entries(&self, x: usize, scan: &str, path_id: u64) -> &[BlockEntry] {
        self.sets
            .get(&x)
            .and_then(|s| s.get(scan))
            .and_then(|p| p.get(&path_id.to_string()))
            .map(Vec::as_slice)
            .unwrap_or(&[])
    }

    /// Total entries of set x.
    pub fn count(&self, x: usize) -> usize {
        self.sets
            .get(&x)
            .map(|s| s.values().flat_map(|p| p.values()).map(Vec::len).sum())
            .unwrap_or(0)
    }
}

/// `block_{x}_edge_list.json`.
pub fn block_file_name(x: usize) -> String {
    format!("block_{x}_edge_list.json")
}

#[cfg(test)]
mod tests;
