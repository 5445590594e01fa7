//! JSON output in the reference layout and the paper's Table-1 statistics.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;
use serde::ser::{SerializeMap, SerializeSeq, Serializer};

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

/// `{scan: {path_id: [k indices into paths]}}`.
fn grouped(
    input: &UnoInput,
    keep: impl Fn(usize) -> bool,
    order: KeyOrder,
) -> BTreeMap<&str, Vec<(i64, usize)>> {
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
    m
}

struct Ids<'a>(&'a ScanGraph, &'a [usize]);
impl Serialize for Ids<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(self.1.len()))?;
        for &i in self.1 {
            seq.serialize_element(self.0.id(i))?;
        }
        seq.end()
    }
}

struct Edges<'a>(&'a ScanGraph, &'a [(usize, usize)]);
impl Serialize for Edges<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(self.1.len()))?;
        for &(a, b) in self.1 {
            seq.serialize_element(&[self.0.id(a), self.0.id(b)])?;
        }
        seq.end()
    }
}

/// `block_{x}_edge_list.json` content.
struct BlockJson<'a> {
    input: &'a UnoInput,
    set: &'a BlockSet,
    order: KeyOrder,
}

impl Serialize for BlockJson<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let groups = grouped(self.input, |_| true, self.order);
        let mut top = s.serialize_map(Some(groups.len()))?;
        for (scan, ids) in &groups {
            top.serialize_entry(
                scan,
                &ScanBlocks {
                    input: self.input,
                    set: self.set,
                    ids,
                },
            )?;
        }
        top.end()
    }
}

struct ScanBlocks<'a> {
    input: &'a UnoInput,
    set: &'a BlockSet,
    ids: &'a [(i64, usize)],
}

impl Serialize for ScanBlocks<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.ids.len()))?;
        for &(id, k) in self.ids {
            m.serialize_entry(
                &id.to_string(),
                &PathBlocks {
                    g: &self.input.paths[k].graph,
                    entries: &self.set.per_path[k],
                },
            )?;
        }
        m.end()
    }
}

struct PathBlocks<'a> {
    g: &'a ScanGraph,
    entries: &'a [crate::Entry],
}

impl Serialize for PathBlocks<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(self.entries.len()))?;
        for e in self.entries {
            seq.serialize_element(&(
                Edges(self.g, &e.comb),
                Ids(self.g, &e.new_path),
                Ids(self.g, &e.original_path),
                Ids(self.g, &e.detailed_path),
            ))?;
        }
        seq.end()
    }
}

/// `block_edge_list.json` content (only paths with at least one edge).
struct EdgeListJson<'a> {
    input: &'a UnoInput,
    lists: &'a [Vec<(usize, usize)>],
    order: KeyOrder,
}

impl Serialize for EdgeListJson<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let groups = grouped(self.input, |k| !self.lists[k].is_empty(), self.order);
        let mut top = s.serialize_map(Some(groups.len()))?;
        for (scan, ids) in &groups {
            let inner: Vec<(String, Edges)> = ids
                .iter()
                .map(|&(id, k)| {
                    (
                        id.to_string(),
                        Edges(&self.input.paths[k].graph, &self.lists[k]),
                    )
                })
                .collect();
            top.serialize_entry(scan, &OrderedMap(&inner))?;
        }
        top.end()
    }
}

struct OrderedMap<'a, V>(&'a [(String, V)]);
impl<V: Serialize> Serialize for OrderedMap<'_, V> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

fn to_bytes<T: Serialize>(value: &T, pretty: bool) -> Vec<u8> {
    let mut buf = Vec::with_capacity(1 << 20);
    if pretty {
        let fmt = serde_json::ser::PrettyFormatter::with_indent(b"    ");
        let mut ser = serde_json::Serializer::with_formatter(&mut buf, fmt);
        value
            .serialize(&mut ser)
            .expect("in-memory JSON serialization cannot fail");
    } else {
        serde_json::to_writer(&mut buf, value).expect("in-memory JSON serialization cannot fail");
    }
    buf
}

/// The bytes the reference writes for `block_{x}_edge_list.json`
/// (`json.dump(block_list, f, indent=4, sort_keys=True)`, int path_id keys, no trailing newline).
pub fn block_json_bytes(input: &UnoInput, set: &BlockSet) -> Vec<u8> {
    to_bytes(
        &BlockJson {
            input,
            set,
            order: KeyOrder::Numeric,
        },
        true,
    )
}

/// Canonical form `json.dumps(obj, sort_keys=True, separators=(",", ":"))` of the same file.
pub fn block_json_canonical(input: &UnoInput, set: &BlockSet) -> Vec<u8> {
    to_bytes(
        &BlockJson {
            input,
            set,
            order: KeyOrder::Lexicographic,
        },
        false,
    )
}

/// The bytes the reference writes for `block_edge_list.json`.
pub fn edge_list_json_bytes(input: &UnoInput, lists: &[Vec<(usize, usize)>]) -> Vec<u8> {
    to_bytes(
        &EdgeListJson {
            input,
            lists,
            order: KeyOrder::Numeric,
        },
        true,
    )
}

/// Canonical form of `block_edge_list.json`.
pub fn edge_list_json_canonical(input: &UnoInput, lists: &[Vec<(usize, usize)>]) -> Vec<u8> {
    to_bytes(
        &EdgeListJson {
            input,
            lists,
            order: KeyOrder::Lexicographic,
        },
        false,
    )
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
