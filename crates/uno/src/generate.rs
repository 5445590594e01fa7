//! Block-x generation (`get_block_data.py --nums x`) and the redundant-edge list (`step00_block_edge.py`).

use indicatif::{ParallelProgressIterator, ProgressBar};
use obvln_graph::{AdjOrder, BfsScratch, BlockedEdges, ScanGraph};
use rayon::prelude::*;

use crate::{IndexedPath, UnoError, UnoInput};

/// Which definition of an obstructed episode to generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Fidelity {
    /// Entry-for-entry the released `get_block_data.py`: hop-count (networkx BFS on `G.copy()`)
    /// detours, `new_path` = the gt viewpoints inside the "reachable" set (often without the far
    /// end of a blocked edge, sometimes without the goal), filter `len(new_path) <= 10 + 5x`.
    #[default]
    Reference,
    /// What the paper states: detours are metric (Dijkstra) shortest paths in the obstructed
    /// graph, the episode path (`new_path` slot) is the walkable real path (= `detailed_path`), and
    /// the limit `len(real path) <= 10 + 5x` (nodes) applies to it.
    Paper,
}

impl std::str::FromStr for Fidelity {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "reference" => Ok(Fidelity::Reference),
            "paper" => Ok(Fidelity::Paper),
            _ => Err(format!("unknown fidelity {s:?} (reference|paper)")),
        }
    }
}

/// One obstructed version of a path: `[comb, new_path, original_path, detailed_path]` in the
/// reference's JSON, here as viewpoint indices of the path's scan graph.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    /// The blocked edges, in path order, each as (path[i], path[i+1]).
    pub comb: Vec<(usize, usize)>,
    pub new_path: Vec<usize>,
    pub original_path: Vec<usize>,
    pub detailed_path: Vec<usize>,
}

/// All entries of one block count, `per_path[k]` for `input.paths[k]` (possibly empty).
#[derive(Debug, Clone)]
pub struct BlockSet {
    pub nums: usize,
    pub fidelity: Fidelity,
    pub per_path: Vec<Vec<Entry>>,
}

impl BlockSet {
    pub fn num_entries(&self) -> usize {
        self.per_path.iter().map(Vec::len).sum()
    }
}

/// The maximum path length the reference allows for `nums` blocked edges: `10 + 5 * nums`.
pub fn length_limit(nums: usize) -> usize {
    10 + 5 * nums
}

/// `step00_block_edge.py`: per path, the edges (path order) whose removal alone keeps their
/// endpoints connected.
pub fn block_edge_list(input: &UnoInput) -> Vec<Vec<(usize, usize)>> {
    input
        .paths
        .par_iter()
        .map(|p| {
            p.nodes
                .windows(2)
                .filter(|w| {
                    p.graph
                        .has_path(w[0], w[1], &BlockedEdges::from_pairs([(w[0], w[1])]))
                })
                .map(|w| (w[0], w[1]))
                .collect()
        })
        .collect()
}

/// `get_block_data.py --nums nums` (or its paper variant) over all paths, in parallel.
pub fn generate(input: &UnoInput, nums: usize, fidelity: Fidelity) -> Result<BlockSet, UnoError> {
    generate_with_progress(input, nums, fidelity, &ProgressBar::hidden())
}

/// [`generate`] ticking `pb` once per path.
pub fn generate_with_progress(
    input: &UnoInput,
    nums: usize,
    fidelity: Fidelity,
    pb: &ProgressBar,
) -> Result<BlockSet, UnoError> {
    if nums == 0 {
        return Err(UnoError::BadBlockCount(nums));
    }
    let per_path = input
        .paths
        .par_iter()
        .progress_with(pb.clone())
        .map_init(Scratch::default, |s, p| path_entries(p, nums, fidelity, s))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(BlockSet {
        nums,
        fidelity,
        per_path,
    })
}

#[derive(Default)]
struct Scratch {
    bfs: BfsScratch,
    cand: Vec<bool>,
    tmp: Vec<usize>,
}

/// All entries of one path (itertools.combinations order).
pub fn path_entries_of(
    p: &IndexedPath,
    nums: usize,
    fidelity: Fidelity,
) -> Result<Vec<Entry>, UnoError> {
    path_entries(p, nums, fidelity, &mut Scratch::default())
}

fn path_entries(
    p: &IndexedPath,
    nums: usize,
    fidelity: Fidelity,
    s: &mut Scratch,
) -> Result<Vec<Entry>, UnoError> {
    let g: &ScanGraph = &p.graph;
    let path = &p.nodes;
    let edges: Vec<(usize, usize)> = path.windows(2).map(|w| (w[0], w[1])).collect();
    let mut out = Vec::new();
    if nums > edges.len() {
        return Ok(out);
    }
    let mut idx: Vec<usize> = (0..nums).collect();
    let mut bypasses: Vec<Vec<usize>> = vec![Vec::new(); nums];
    loop {
        let comb: Vec<(usize, usize)> = idx.iter().map(|&k| edges[k]).collect();
        let blocked = BlockedEdges::from_pairs(comb.iter().copied());
        if blocked.len() < nums {
            let (a, b) = comb[0];
            return Err(UnoError::RepeatedEdge {
                split: p.split.clone(),
                path_id: p.path_id,
                scan: p.scan.clone(),
                a: g.id(a).into(),
                b: g.id(b).into(),
            });
        }
        // Valid iff every blocked edge's endpoints stay connected in G - comb (equivalent to the
        // reference's sequential has_path test). The same searches give the detours.
        let mut valid = true;
        for (k, &(a, b)) in comb.iter().enumerate() {
            let found = match fidelity {
                Fidelity::Reference => g.bfs_path_with(
                    AdjOrder::Copied,
                    a,
                    b,
                    &blocked,
                    &mut s.bfs,
                    &mut bypasses[k],
                ),
                Fidelity::Paper => match g.dijkstra_path(a, b, &blocked) {
                    Some((_, path)) => {
                        bypasses[k] = path;
                        true
                    }
                    None => false,
                },
            };
            if !found {
                valid = false;
                break;
            }
        }
        if valid {
            let detailed_path = splice(path, &comb, &bypasses);
            let original_path = dedup(path);
            let entry = match fidelity {
                Fidelity::Reference => {
                    let new_path = reference_new_path(g, path, &blocked, s)?;
                    (new_path.len() <= length_limit(nums)).then_some(Entry {
                        comb,
                        new_path,
                        original_path,
                        detailed_path,
                    })
                }
                Fidelity::Paper => (detailed_path.len() <= length_limit(nums)).then(|| Entry {
                    comb,
                    new_path: detailed_path.clone(),
                    original_path,
                    detailed_path,
                }),
            };
            out.extend(entry);
        }
        if !next_combination(&mut idx, edges.len()) {
            break;
        }
    }
    Ok(out)
}

/// itertools.combinations successor (lexicographic index tuples); false after the last.
fn next_combination(idx: &mut [usize], n: usize) -> bool {
    let r = idx.len();
    let mut i = r;
    while i > 0 {
        i -= 1;
        if idx[i] != i + n - r {
            idx[i] += 1;
            for j in i + 1..r {
                idx[j] = idx[j - 1] + 1;
            }
            return true;
        }
    }
    false
}

/// The gt path with each blocked edge (in order) replaced by its detour:
/// `detailed[:i] + bypass + detailed[i+2:]`, `i = path.index(e0) + adjustment`.
fn splice(path: &[usize], comb: &[(usize, usize)], bypasses: &[Vec<usize>]) -> Vec<usize> {
    let mut detailed = path.to_vec();
    let mut adjustment: isize = 0;
    for (&(e0, _), bypass) in comb.iter().zip(bypasses) {
        let first = path
            .iter()
            .position(|&v| v == e0)
            .expect("edge endpoint is on the path");
        let i = (first as isize + adjustment) as usize;
        detailed.splice(i..i + 2, bypass.iter().copied());
        adjustment += bypass.len() as isize - 2;
    }
    detailed
}

fn dedup(path: &[usize]) -> Vec<usize> {
    let mut out: Vec<usize> = Vec::with_capacity(path.len());
    for &v in path {
        if !out.contains(&v) {
            out.push(v);
        }
    }
    out
}

/// The reference's `new_path` loop (see [`Fidelity::Reference`]).
fn reference_new_path(
    g: &ScanGraph,
    path: &[usize],
    blocked: &BlockedEdges,
    s: &mut Scratch,
) -> Result<Vec<usize>, UnoError> {
    let goal = *path.last().expect("non-empty path");
    s.cand.clear();
    s.cand.resize(g.len(), false);
    let mut new_path: Vec<usize> = Vec::with_capacity(path.len());
    let add = |cand: &mut Vec<bool>, v: usize| {
        cand[v] = true;
        for &(w, _) in g.neighbors(v) {
            if !blocked.contains(v, w) {
                cand[w] = true;
            }
        }
    };
    for &vp in path {
        if new_path.contains(&vp) {
            continue;
        }
        if new_path.is_empty() || s.cand[vp] {
            new_path.push(vp);
            add(&mut s.cand, vp);
            continue;
        }
        let from = *new_path.last().expect("non-empty");
        // G - comb stays connected between path nodes, so the search always succeeds.
        let found = g.bfs_path_with(AdjOrder::Copied, from, vp, blocked, &mut s.bfs, &mut s.tmp);
        debug_assert!(found);
        // real_bypass = the tail of bypass[1:] after its last node already in new_path.
        let bypass = &s.tmp[1.min(s.tmp.len())..];
        let start = bypass
            .iter()
            .rposition(|v| new_path.contains(v))
            .map_or(0, |k| k + 1);
        for &v in &bypass[start..] {
            if v == goal {
                break;
            }
            add(&mut s.cand, v);
        }
    }
    Ok(new_path)
}
