//! Weighted shortest paths (networkx `_dijkstra_multisource` semantics).
//!
//! Distances are the float values networkx computes (`dist[v] + weight`, the minimum found).
//! Paths: a node's predecessor is the neighbour whose relaxation last *strictly* improved its
//! tentative distance, nodes popped by (distance, push counter) and neighbours scanned in
//! ascending index ([`crate::AdjOrder::Loaded`]) — i.e. the path `nx.dijkstra_path` /
//! `single_source_dijkstra_path` returns on the graph `load_nav_graphs` builds.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::{BlockedEdges, ScanGraph};

const NONE: u32 = u32::MAX;

#[derive(PartialEq)]
struct Item(f64, u64, u32);
impl Eq for Item {}
impl Ord for Item {
    fn cmp(&self, o: &Self) -> Ordering {
        // min-heap on (distance, counter)
        o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
    }
}
impl PartialOrd for Item {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// Single-source result: distance and predecessor of every viewpoint.
#[derive(Debug, Clone)]
pub struct ShortestPaths {
    pub source: usize,
    /// `f64::INFINITY` where unreachable.
    pub dist: Vec<f64>,
    pred: Vec<u32>,
}

impl ShortestPaths {
    /// Distance to `t` (`f64::INFINITY` if unreachable).
    pub fn distance(&self, t: usize) -> f64 {
        self.dist[t]
    }

    /// Path source → `t` (empty if unreachable).
    pub fn path_to(&self, t: usize) -> Vec<usize> {
        walk_back(self.source, t, &self.dist, &self.pred)
    }
}

fn walk_back(source: usize, t: usize, dist: &[f64], pred: &[u32]) -> Vec<usize> {
    if !dist[t].is_finite() {
        return Vec::new();
    }
    let mut p = vec![t];
    let mut v = t;
    while v != source {
        v = pred[v] as usize;
        p.push(v);
    }
    p.reverse();
    p
}

fn run(
    g: &ScanGraph,
    src: usize,
    blocked: &BlockedEdges,
    target: Option<usize>,
    dist: &mut [f64],
    pred: &mut [u32],
) {
    let n = g.len();
    dist.fill(f64::INFINITY);
    pred.fill(NONE);
    if src >= n || !g.is_node(src) {
        return;
    }
    let mut seen = vec![f64::INFINITY; n];
    let mut done = vec![false; n];
    let mut heap = BinaryHeap::new();
    let mut count = 0u64;
    seen[src] = 0.0;
    heap.push(Item(0.0, count, src as u32));
    while let Some(Item(d, _, v)) = heap.pop() {
        let v = v as usize;
        if done[v] {
            continue;
        }
        done[v] = true;
        dist[v] = d;
        if Some(v) == target {
            break;
        }
        for &(u, w) in g.neighbors(v) {
            if done[u] || blocked.contains(v, u) {
                continue;
            }
            let vu = d + w;
            if vu < seen[u] {
                seen[u] = vu;
                count += 1;
                heap.push(Item(vu, count, u as u32));
                pred[u] = v as u32;
            }
        }
    }
}

impl ScanGraph {
    /// Single-source Dijkstra on the graph minus `blocked` (all targets).
    pub fn shortest_from(&self, source: usize, blocked: &BlockedEdges) -> ShortestPaths {
        let mut dist = vec![0.0; self.len()];
        let mut pred = vec![0; self.len()];
        run(self, source, blocked, None, &mut dist, &mut pred);
        ShortestPaths { source, dist, pred }
    }

    /// `nx.dijkstra_path` + length from `a` to `b` on the graph minus `blocked` (stops when `b` is
    /// settled); `None` if unreachable or not graph nodes.
    pub fn dijkstra_path(
        &self,
        a: usize,
        b: usize,
        blocked: &BlockedEdges,
    ) -> Option<(f64, Vec<usize>)> {
        if b >= self.len() {
            return None;
        }
        let mut dist = vec![0.0; self.len()];
        let mut pred = vec![0; self.len()];
        run(self, a, blocked, Some(b), &mut dist, &mut pred);
        dist[b]
            .is_finite()
            .then(|| (dist[b], walk_back(a, b, &dist, &pred)))
    }
}

/// All-pairs weighted shortest distances and paths of one graph with some edges blocked
/// (`nx.all_pairs_dijkstra_path_length`); rows/columns are viewpoint indices. Non-nodes are
/// unreachable from everything (also from themselves).
#[derive(Debug, Clone)]
pub struct DistanceTable {
    n: usize,
    blocked: BlockedEdges,
    dist: Vec<f64>,
    pred: Vec<u32>,
}

impl DistanceTable {
    /// Runs Dijkstra from every graph node.
    pub fn compute(g: &ScanGraph, blocked: &BlockedEdges) -> Self {
        let n = g.len();
        let mut dist = vec![f64::INFINITY; n * n];
        let mut pred = vec![NONE; n * n];
        for s in 0..n {
            if g.is_node(s) {
                run(
                    g,
                    s,
                    blocked,
                    None,
                    &mut dist[s * n..(s + 1) * n],
                    &mut pred[s * n..(s + 1) * n],
                );
            }
        }
        DistanceTable {
            n,
            blocked: blocked.clone(),
            dist,
            pred,
        }
    }

    /// Shortest distance `a` → `b` in metres (`f64::INFINITY` if unreachable).
    pub fn distance(&self, a: usize, b: usize) -> f64 {
        self.dist[a * self.n + b]
    }

    /// Row of distances from `a`.
    pub fn row(&self, a: usize) -> &[f64] {
        &self.dist[a * self.n..(a + 1) * self.n]
    }

    /// Shortest path `a` → `b` (inclusive; empty if unreachable).
    pub fn path(&self, a: usize, b: usize) -> Vec<usize> {
        let r = a * self.n..(a + 1) * self.n;
        walk_back(a, b, &self.dist[r.clone()], &self.pred[r])
    }

    /// The blocked edges this table was computed for.
    pub fn blocked(&self) -> &BlockedEdges {
        &self.blocked
    }

    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
}
