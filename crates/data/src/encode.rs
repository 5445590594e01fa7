//! Writing `_enc.json` files: an R2R-format file (`R2R_<split>.json`, or a PREVALENT-style
//! augmentation file with the same schema) with `instr_encodings` added, one token-id list per
//! instruction — what the official `R2R_<split>_enc.json` / `prevalent_aug_train_enc.json` of
//! VLN-DUET and VLN-HAMT hold and what [`crate::annotations::load_paths`] /
//! [`crate::annotations::construct_instrs`] read.
//!
//! An encoding is bert-base-uncased's `[CLS] + tokens + [SEP]` (`tokenizer(instructions).input_ids`)
//! kept whole: the readers slice it to `max_instr_len` themselves (`construct_instrs` of
//! cshizhe/VLN-DUET @93e8b23, `map_nav_src/r2r/data_utils.py`). With `max_len` the encoder
//! truncates at tokenisation instead, keeping the `[SEP]`: `[CLS] + tokens[:max_len - 2] + [SEP]`,
//! the rule of the commented-out tokeniser in `construct_instrs` of cshizhe/VLN-HAMT @c8b9ee1,
//! `finetune_src/r2r/data_utils.py`.
//!
//! Every other key of an entry is kept, in its order; an existing `instr_encodings` is replaced.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde_json::Value;

use crate::annotations::{PathAnnotation, validate_path};
use crate::tokenizer::BertTokenizer;

/// The key the encoder adds.
pub const ENCODINGS_KEY: &str = "instr_encodings";

/// Entries tokenised per batch (the tokenizer spreads a batch over the cores).
const BATCH: usize = 512;

#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    #[error(transparent)]
    Io(#[from] obvln_io::IoError),
    #[error("{file}: expected a JSON array of paths (R2R / PREVALENT format), found {found}")]
    NotAnArray { file: PathBuf, found: &'static str },
    #[error("{file}: entry {index}{}: {problem}", path_id.as_ref().map(|p| format!(" (path_id {p})")).unwrap_or_default())]
    Entry {
        file: PathBuf,
        index: usize,
        path_id: Option<String>,
        problem: String,
    },
    #[error("--max-len {0}: must be at least 2 ([CLS] and [SEP])")]
    MaxLen(usize),
}

/// What [`encode_file`] wrote.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct EncodeSummary {
    pub paths: usize,
    pub instructions: usize,
    /// Entries that already had `instr_encodings` (replaced).
    pub replaced: usize,
    /// Instructions cut to `max_len` ids.
    pub truncated: usize,
    /// Ids of the longest encoding written.
    pub longest: usize,
}

/// `[CLS] + tokens + [SEP]`; with `max_len`, `[CLS] + tokens[:max_len - 2] + [SEP]`.
pub fn truncate_encoding(mut ids: Vec<u32>, max_len: Option<usize>) -> Vec<u32> {
    if let Some(n) = max_len
        && ids.len() > n
        && n >= 2
    {
        let sep = ids[ids.len() - 1];
        ids.truncate(n - 1);
        ids.push(sep);
    }
    ids
}

fn json_type(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// Reads `input` (a JSON array of paths), adds `instr_encodings` to every entry and writes
/// `output` atomically (compact JSON; `input` and `output` may be the same file). Errors name the
/// file, the entry index and its path_id; on any error no output file is written.
pub fn encode_file(
    input: &Path,
    output: &Path,
    tokenizer: &BertTokenizer,
    max_len: Option<usize>,
) -> Result<EncodeSummary, EncodeError> {
    if let Some(n) = max_len.filter(|&n| n < 2) {
        return Err(EncodeError::MaxLen(n));
    }
    let value: Value = obvln_io::read_json(input)?;
    let Value::Array(mut items) = value else {
        return Err(EncodeError::NotAnArray {
            file: input.to_path_buf(),
            found: json_type(&value),
        });
    };
    let summary = encode_items(input, &mut items, tokenizer, max_len)?;
    obvln_io::atomic_write_json(output, &items, None)?;
    Ok(summary)
}

/// [`encode_file`] on parsed entries; `file` names the source in errors.
pub fn encode_items(
    file: &Path,
    items: &mut [Value],
    tokenizer: &BertTokenizer,
    max_len: Option<usize>,
) -> Result<EncodeSummary, EncodeError> {
    if let Some(n) = max_len.filter(|&n| n < 2) {
        return Err(EncodeError::MaxLen(n));
    }
    let pb = obvln_io::progress_bar(items.len() as u64, "encode");
    let mut summary = EncodeSummary {
        paths: items.len(),
        ..Default::default()
    };
    for (chunk_index, chunk) in items.chunks_mut(BATCH).enumerate() {
        let first = chunk_index * BATCH;
        let mut texts: Vec<String> = Vec::new();
        let mut counts = Vec::with_capacity(chunk.len());
        for (k, item) in chunk.iter().enumerate() {
            let instructions = instructions_of(file, first + k, item)?;
            counts.push(instructions.len());
            texts.extend(instructions);
        }
        let encodings = encode_texts(file, first, chunk, &counts, &texts, tokenizer)?;
        let mut next = encodings.into_iter();
        for (k, (item, &n)) in chunk.iter_mut().zip(&counts).enumerate() {
            let index = first + k;
            let mut enc: Vec<Vec<u32>> = Vec::with_capacity(n);
            for ids in next.by_ref().take(n) {
                let full = ids.len();
                let ids = truncate_encoding(ids, max_len);
                summary.truncated += usize::from(ids.len() < full);
                summary.longest = summary.longest.max(ids.len());
                enc.push(ids);
            }
            summary.instructions += n;
            let obj = item.as_object_mut().expect("checked by instructions_of");
            let encoded = Value::from(enc);
            match obj.get_mut(ENCODINGS_KEY) {
                Some(old) => {
                    summary.replaced += 1;
                    *old = encoded;
                }
                None => {
                    obj.insert(ENCODINGS_KEY.to_string(), encoded);
                }
            }
            // What the loaders will read: the same schema and checks as `load_paths`.
            let path = PathAnnotation::deserialize(&*item)
                .map_err(|e| entry_err(file, index, item, e.to_string()))?;
            validate_path(file, index, &path)
                .map_err(|e| entry_err(file, index, item, item_problem(e)))?;
        }
        pb.inc(chunk.len() as u64);
    }
    pb.finish_and_clear();
    Ok(summary)
}

/// The problem of an `AnnotationError::Item` without its file/index prefix (re-wrapped here).
fn item_problem(e: crate::annotations::AnnotationError) -> String {
    match e {
        crate::annotations::AnnotationError::Item { problem, .. } => problem,
        other => other.to_string(),
    }
}

fn path_id_of(item: &Value) -> Option<String> {
    item.get("path_id").map(|p| match p {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    })
}

fn entry_err(file: &Path, index: usize, item: &Value, problem: String) -> EncodeError {
    EncodeError::Entry {
        file: file.to_path_buf(),
        index,
        path_id: path_id_of(item),
        problem,
    }
}

fn instructions_of(file: &Path, index: usize, item: &Value) -> Result<Vec<String>, EncodeError> {
    let Some(obj) = item.as_object() else {
        return Err(entry_err(
            file,
            index,
            item,
            format!("expected an object, found {}", json_type(item)),
        ));
    };
    let Some(list) = obj.get("instructions") else {
        return Err(entry_err(file, index, item, "no \"instructions\"".into()));
    };
    let Some(list) = list.as_array() else {
        return Err(entry_err(
            file,
            index,
            item,
            format!("\"instructions\" is {}, expected a list", json_type(list)),
        ));
    };
    list.iter()
        .enumerate()
        .map(|(j, s)| {
            s.as_str().map(str::to_string).ok_or_else(|| {
                entry_err(
                    file,
                    index,
                    item,
                    format!("instructions[{j}] is {}, expected a string", json_type(s)),
                )
            })
        })
        .collect()
}

/// Encodes `texts` as one batch; on a failure the instruction that failed is found and named.
fn encode_texts(
    file: &Path,
    first: usize,
    chunk: &[Value],
    counts: &[usize],
    texts: &[String],
    tokenizer: &BertTokenizer,
) -> Result<Vec<Vec<u32>>, EncodeError> {
    let batch: Vec<&str> = texts.iter().map(String::as_str).collect();
    if let Ok(encodings) = tokenizer.inner().encode_batch(batch, true) {
        return Ok(encodings.iter().map(|e| e.get_ids().to_vec()).collect());
    }
    let mut out = Vec::with_capacity(texts.len());
    let mut t = texts.iter();
    for (k, (item, &n)) in chunk.iter().zip(counts).enumerate() {
        for j in 0..n {
            let text = t.next().expect("counts sum to texts");
            let ids = tokenizer
                .encode(text)
                .map_err(|e| entry_err(file, first + k, item, format!("instructions[{j}]: {e}")))?;
            out.push(ids);
        }
    }
    Ok(out)
}
