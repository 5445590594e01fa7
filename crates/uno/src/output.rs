//! JSON output in the reference layout and the paper's Table-1 statistics.

use std::collections::BTreeMap;
use std::path::Path;

use rayon::prelude::*;
use serde::Serialize;

use crate::{BlockSet, UnoError, UnoInput};
use obvln_graph::ScanGraph;

/// Key order of the output: scans sorted as strings; path_ids sorted numerically (Python sorts the
/// int keys before `json.dump` turns them into strings) or as strings (the order of a re-dumped,
/// loaded file, i.e. the canonical form).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyOrder {
    /// As the reference writes the file.
    Numeric,
    /// As `json.dumps(json.load(f), sort_keys=True)` orders it.
    Lexicographic,
}

/// `{scan: [(path_id, index into input.paths)]}` for the kept paths, keys in `order`.
fn grouped(
    input: &UnoInput,
    keep: impl Fn(usize) -> bool,
    order: KeyOrder,
) -> Vec<(&str, Vec<(i64, usize)>)> {
    let mut m: BTreeMap<&str, Vec<(i64, usize)>> = BTreeMap::new();
    for (k, p) in input.paths.iter().enumerate() {
        if keep(k) {
            m.entry(p.scan.as_str()).or_default().push((p.path_id, k));
        }
    }
    for v in m.values_mut() {
        match order {
            KeyOrder::Numeric => v.sort_by_key(|&(id, _)| id),
            KeyOrder::Lexicographic => v.sort_by_key(|&(id, _)| id.to_string()),
        }
    }
    m.into_iter().collect()
}

/// A JSON writer producing exactly Python's `json.dump(obj, f, indent=4)` (pretty) or
/// `json.dumps(obj, separators=(",", ":"))` (compact), `ensure_ascii` escaping included.
struct Json {
    buf: Vec<u8>,
    pretty: bool,
    /// Escaped, quoted viewpoint ids of the scan being written (index = viewpoint index).
    quoted: Vec<Vec<u8>>,
}

impl Json {
    fn newline(&mut self, level: usize) {
        if self.pretty {
            self.buf.push(b'\n');
            self.buf.resize(self.buf.len() + 4 * level, b' ');
        }
    }

    fn string(&mut self, s: &str) {
        self.buf.push(b'"');
        if s.bytes()
            .all(|b| (0x20..0x7f).contains(&b) && b != b'"' && b != b'\\')
        {
            self.buf.extend_from_slice(s.as_bytes());
        } else {
            for c in s.chars() {
                match c {
                    '"' => self.buf.extend_from_slice(b"\\\""),
                    '\\' => self.buf.extend_from_slice(b"\\\\"),
                    '\n' => self.buf.extend_from_slice(b"\\n"),
                    '\r' => self.buf.extend_from_slice(b"\\r"),
                    '\t' => self.buf.extend_from_slice(b"\\t"),
                    '\u{8}' => self.buf.extend_from_slice(b"\\b"),
                    '\u{c}' => self.buf.extend_from_slice(b"\\f"),
                    c if (' '..='~').contains(&c) => self.buf.push(c as u8),
                    c => {
                        let mut units = [0u16; 2];
                        for u in c.encode_utf16(&mut units) {
                            self.buf.extend_from_slice(format!("\\u{u:04x}").as_bytes());
                        }
                    }
                }
            }
        }
        self.buf.push(b'"');
    }

    fn key(&mut self, level: usize, first: bool, k: &str) {
        if !first {
            self.buf.push(b',');
        }
        self.newline(level);
        self.string(k);
        self.buf
            .extend_from_slice(if self.pretty { b": " } else { b":" });
    }

    /// A list whose items are written by `item` (called with the item's level).
    fn list<T>(&mut self, level: usize, items: &[T], mut item: impl FnMut(&mut Self, &T, usize)) {
        if items.is_empty() {
            self.buf.extend_from_slice(b"[]");
            return;
        }
        self.buf.push(b'[');
        for (k, x) in items.iter().enumerate() {
            if k > 0 {
                self.buf.push(b',');
            }
            self.newline(level + 1);
            item(self, x, level + 1);
        }
        self.newline(level);
        self.buf.push(b']');
    }

    fn ids(&mut self, level: usize, ids: &[usize]) {
        self.list(level, ids, |w, &i, _| {
            let Json { buf, quoted, .. } = w;
            buf.extend_from_slice(&quoted[i]);
        });
    }

    fn quote_ids(&mut self, g: &ScanGraph) {
        let saved = std::mem::take(&mut self.buf);
        self.quoted = (0..g.len())
            .map(|i| {
                self.buf = Vec::new();
                self.string(g.id(i));
                std::mem::take(&mut self.buf)
            })
            .collect();
        self.buf = saved;
    }

    fn edges(&mut self, level: usize, edges: &[(usize, usize)]) {
        self.list(level, edges, |w, &(a, b), l| w.ids(l, &[a, b]));
    }
}

/// `{scan: {path_id: value}}` with one chunk per scan written in parallel by `value`.
fn write_nested(
    input: &UnoInput,
    keep: impl Fn(usize) -> bool,
    order: KeyOrder,
    pretty: bool,
    value: impl Fn(&mut Json, usize, usize) + Sync,
) -> Vec<u8> {
    let groups = grouped(input, keep, order);
    if groups.is_empty() {
        return b"{}".to_vec();
    }
    let chunks: Vec<Vec<u8>> = groups
        .par_iter()
        .enumerate()
        .map(|(n, (scan, ids))| {
            let mut w = Json {
                buf: Vec::with_capacity(1 << 20),
                pretty,
                quoted: Vec::new(),
            };
            w.quote_ids(&input.paths[ids[0].1].graph);
            w.key(1, n == 0, scan);
            w.buf.push(b'{');
            for (k, &(id, p)) in ids.iter().enumerate() {
                w.key(2, k == 0, &id.to_string());
                value(&mut w, 2, p);
            }
            w.newline(1);
            w.buf.push(b'}');
            w.buf
        })
        .collect();
    let mut out = Vec::with_capacity(chunks.iter().map(Vec::len).sum::<usize>() + 4);
    out.push(b'{');
    for c in &chunks {
        out.extend_from_slice(c);
    }
    if pretty {
        out.push(b'\n');
    }
    out.push(b'}');
    out
}

fn block_json(input: &UnoInput, set: &BlockSet, order: KeyOrder, pretty: bool) -> Vec<u8> {
    write_nested(
        input,
        |_| true,
        order,
        pretty,
        |w, level, p| {
            w.list(level, &set.per_path[p], |w, e, l| {
                w.buf.push(b'[');
                w.newline(l + 1);
                w.edges(l + 1, &e.comb);
                for ids in [&e.new_path, &e.original_path, &e.detailed_path] {
                    w.buf.push(b',');
                    w.newline(l + 1);
                    w.ids(l + 1, ids);
                }
                w.newline(l);
                w.buf.push(b']');
            })
        },
    )
}

fn edge_list_json(
    input: &UnoInput,
    lists: &[Vec<(usize, usize)>],
    order: KeyOrder,
    pretty: bool,
) -> Vec<u8> {
    write_nested(
        input,
        |k| !lists[k].is_empty(),
        order,
        pretty,
        |w, level, p| w.edges(level, &lists[p]),
    )
}

/// The bytes the reference writes for `block_{x}_edge_list.json`
/// (`json.dump(block_list, f, indent=4, sort_keys=True)`, int path_id keys, no trailing newline).
pub fn block_json_bytes(input: &UnoInput, set: &BlockSet) -> Vec<u8> {
    block_json(input, set, KeyOrder::Numeric, true)
}

/// Canonical form `json.dumps(obj, sort_keys=True, separators=(",", ":"))` of the same file.
pub fn block_json_canonical(input: &UnoInput, set: &BlockSet) -> Vec<u8> {
    block_json(input, set, KeyOrder::Lexicographic, false)
}

/// The bytes the reference writes for `block_edge_list.json`.
pub fn edge_list_json_bytes(input: &UnoInput, lists: &[Vec<(usize, usize)>]) -> Vec<u8> {
    edge_list_json(input, lists, KeyOrder::Numeric, true)
}

/// Canonical form of `block_edge_list.json`.
pub fn edge_list_json_canonical(input: &UnoInput, lists: &[Vec<(usize, usize)>]) -> Vec<u8> {
    edge_list_json(input, lists, KeyOrder::Lexicographic, false)
}

/// Writes `block_{x}_edge_list.json` atomically.
pub fn write_block_json(path: &Path, input: &UnoInput, set: &BlockSet) -> Result<(), UnoError> {
    obvln_io::atomic_write_bytes(path, &block_json_bytes(input, set))?;
    Ok(())
}

/// Writes `block_edge_list.json` atomically.
pub fn write_edge_list_json(
    path: &Path,
    input: &UnoInput,
    lists: &[Vec<(usize, usize)>],
) -> Result<(), UnoError> {
    obvln_io::atomic_write_bytes(path, &edge_list_json_bytes(input, lists))?;
    Ok(())
}

/// Table-1 row for one block set (plus what the reference script prints).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BlockStats {
    pub nums: usize,
    /// Number of entries (obstructed paths).
    pub num: usize,
    pub entries_per_split: BTreeMap<String, usize>,
    /// Real path (`detailed_path`) length in nodes.
    pub mean_len: f64,
    pub min_len: usize,
    pub max_len: usize,
    pub paths: usize,
    pub paths_with_entries: usize,
    /// `paths_with_entries / paths` (paper: 98.8% for Block-1).
    pub share_with_entries: f64,
    /// Entries whose `new_path` does not contain the goal (`detailed_path[-1]`).
    pub new_path_lacks_goal: usize,
    /// Entries whose real path is longer than `10 + 5x` (kept by the reference).
    pub longer_than_limit: usize,
}

pub fn block_stats(input: &UnoInput, set: &BlockSet) -> BlockStats {
    let mut per_split = BTreeMap::new();
    let (mut sum, mut min, mut max, mut num, mut lacks, mut long) =
        (0usize, usize::MAX, 0, 0, 0, 0);
    for (p, entries) in input.paths.iter().zip(&set.per_path) {
        *per_split.entry(p.split.clone()).or_insert(0) += entries.len();
        for e in entries {
            let l = e.detailed_path.len();
            num += 1;
            sum += l;
            min = min.min(l);
            max = max.max(l);
            let goal = *e.detailed_path.last().expect("non-empty");
            lacks += usize::from(!e.new_path.contains(&goal));
            long += usize::from(l > crate::length_limit(set.nums));
        }
    }
    let with = set.per_path.iter().filter(|e| !e.is_empty()).count();
    BlockStats {
        nums: set.nums,
        num,
        entries_per_split: per_split,
        mean_len: if num > 0 {
            sum as f64 / num as f64
        } else {
            0.0
        },
        min_len: if num > 0 { min } else { 0 },
        max_len: max,
        paths: input.paths.len(),
        paths_with_entries: with,
        share_with_entries: if input.paths.is_empty() {
            0.0
        } else {
            with as f64 / input.paths.len() as f64
        },
        new_path_lacks_goal: lacks,
        longer_than_limit: long,
    }
}

/// The paper's Table 1 (R2R-UNO) for the given sets, as text.
pub fn table1(stats: &[BlockStats]) -> String {
    let mut s = String::from(
        "| set     |    Num | mean len | min | max | paths with >=1 | share  | new_path lacks goal | len > 10+5x |\n\
         |---------|-------:|---------:|----:|----:|---------------:|-------:|--------------------:|------------:|\n",
    );
    for b in stats {
        s.push_str(&format!(
            "| Block-{} | {:>6} | {:>8.2} | {:>3} | {:>3} | {:>6} / {:>5} | {:>5.1}% | {:>19} | {:>11} |\n",
            b.nums,
            b.num,
            b.mean_len,
            b.min_len,
            b.max_len,
            b.paths_with_entries,
            b.paths,
            100.0 * b.share_with_entries,
            b.new_path_lacks_goal,
            b.longer_than_limit
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::Json;

    #[test]
    fn strings_escaped_like_python_ensure_ascii() {
        // json.dumps("é\"\\\n\x7f😀\x01ab") in Python 3
        let mut w = Json {
            buf: Vec::new(),
            pretty: false,
            quoted: Vec::new(),
        };
        w.string("é\"\\\n\u{7f}😀\u{1}ab");
        assert_eq!(
            String::from_utf8(w.buf).unwrap(),
            r#""\u00e9\"\\\n\u007f\ud83d\ude00\u0001ab""#
        );
    }
}
