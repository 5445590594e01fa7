//! Hop-count shortest paths reproducing networkx's unweighted `nx.shortest_path(G, a, b)`
//! (`bidirectional_shortest_path` / `_bidirectional_pred_succ`, networkx 2.6.3 = 3.x), and
//! connectivity.

use crate::{AdjOrder, BlockedEdges, ScanGraph};

const UNSEEN: u32 = u32::MAX;
const ROOT: u32 = u32::MAX - 1;

impl ScanGraph {
    /// `nx.shortest_path(G, a, b)` without weight on the loaded graph minus `blocked`
    /// ([`AdjOrder::Loaded`]). `None` if there is no path or `a`/`b` is not a graph node
    /// (networkx raises `NetworkXNoPath` / `NodeNotFound`).
    pub fn bfs_path(&self, a: usize, b: usize, blocked: &BlockedEdges) -> Option<Vec<usize>> {
        self.bfs_path_in(AdjOrder::Loaded, a, b, blocked)
    }

    /// [`Self::bfs_path`] with an explicit adjacency order (use [`AdjOrder::Copied`] to reproduce
    /// searches on `G.copy()`, as the R2R-UNO scripts do).
    ///
    /// Port of `_bidirectional_pred_succ`: alternately expands a whole level of the forward or
    /// the reverse fringe (forward when `len(forward) <= len(reverse)`), neighbours in adjacency
    /// order, and stops at the first neighbour seen by the other side; the path is the pred chain
    /// to that meeting node followed by its succ chain.
    pub fn bfs_path_in(
        &self,
        order: AdjOrder,
        a: usize,
        b: usize,
        blocked: &BlockedEdges,
    ) -> Option<Vec<usize>> {
        let mut scratch = BfsScratch::default();
        let mut out = Vec::new();
        self.bfs_path_with(order, a, b, blocked, &mut scratch, &mut out)
            .then_some(out)
    }

    /// Allocation-free form of [`Self::bfs_path_in`]: writes the path into `out` (cleared first)
    /// and returns whether one exists.
    pub fn bfs_path_with(
        &self,
        order: AdjOrder,
        a: usize,
        b: usize,
        blocked: &BlockedEdges,
        scratch: &mut BfsScratch,
        out: &mut Vec<usize>,
    ) -> bool {
        out.clear();
        if a >= self.len() || b >= self.len() || !self.is_node(a) || !self.is_node(b) {
            return false;
        }
        if a == b {
            out.push(a);
            return true;
        }
        let nb = |v: usize| self.neighbors_in(order, v);
        let s = scratch;
        s.reset(self.len());
        s.pred[a] = ROOT;
        s.succ[b] = ROOT;
        s.fwd.push(a as u32);
        s.rev.push(b as u32);
        let mut meet = None;
        'search: while !s.fwd.is_empty() && !s.rev.is_empty() {
            if s.fwd.len() <= s.rev.len() {
                std::mem::swap(&mut s.fwd, &mut s.level);
                s.fwd.clear();
                for k in 0..s.level.len() {
                    let v = s.level[k] as usize;
                    for &w in nb(v) {
                        let w = w as usize;
                        if blocked.contains(v, w) {
                            continue;
                        }
                        if s.pred[w] == UNSEEN {
                            s.fwd.push(w as u32);
                            s.pred[w] = v as u32;
                        }
                        if s.succ[w] != UNSEEN {
                            meet = Some(w);
                            break 'search;
                        }
                    }
                }
            } else {
                std::mem::swap(&mut s.rev, &mut s.level);
                s.rev.clear();
                for k in 0..s.level.len() {
                    let v = s.level[k] as usize;
                    for &w in nb(v) {
                        let w = w as usize;
                        if blocked.contains(v, w) {
                            continue;
                        }
                        if s.succ[w] == UNSEEN {
                            s.succ[w] = v as u32;
                            s.rev.push(w as u32);
                        }
                        if s.pred[w] != UNSEEN {
                            meet = Some(w);
                            break 'search;
                        }
                    }
                }
            }
        }
        let Some(w) = meet else { return false };
        let mut v = w as u32;
        while v != ROOT {
            out.push(v as usize);
            v = s.pred[v as usize];
        }
        out.reverse();
        let mut v = s.succ[w];
        while v != ROOT {
            out.push(v as usize);
            v = s.succ[v as usize];
        }
        true
    }

    /// Whether `a` and `b` are connected in the graph minus `blocked` (`nx.has_path`; `false` for
    /// non-nodes, `true` for `a == b` when it is a node).
    pub fn has_path(&self, a: usize, b: usize, blocked: &BlockedEdges) -> bool {
        if a >= self.len() || b >= self.len() || !self.is_node(a) || !self.is_node(b) {
            return false;
        }
        if a == b {
            return true;
        }
        let mut seen = vec![false; self.len()];
        let mut stack = vec![a];
        seen[a] = true;
        while let Some(v) = stack.pop() {
            for &w in self.neighbors_in(AdjOrder::Loaded, v) {
                let w = w as usize;
                if !seen[w] && !blocked.contains(v, w) {
                    if w == b {
                        return true;
                    }
                    seen[w] = true;
                    stack.push(w);
                }
            }
        }
        false
    }

    /// Connected-component label of every viewpoint in the graph minus `blocked`
    /// (`u32::MAX` for non-nodes; labels numbered from 0 in index order of their smallest member).
    pub fn components(&self, blocked: &BlockedEdges) -> Vec<u32> {
        let mut label = vec![u32::MAX; self.len()];
        let mut next = 0;
        let mut stack = Vec::new();
        for s in 0..self.len() {
            if label[s] != u32::MAX || !self.is_node(s) {
                continue;
            }
            label[s] = next;
            stack.push(s);
            while let Some(v) = stack.pop() {
                for &w in self.neighbors_in(AdjOrder::Loaded, v) {
                    let w = w as usize;
                    if label[w] == u32::MAX && !blocked.contains(v, w) {
                        label[w] = next;
                        stack.push(w);
                    }
                }
            }
            next += 1;
        }
        label
    }
}

/// Reusable buffers for [`ScanGraph::bfs_path_with`].
#[derive(Debug, Default, Clone)]
pub struct BfsScratch {
    pred: Vec<u32>,
    succ: Vec<u32>,
    fwd: Vec<u32>,
    rev: Vec<u32>,
    level: Vec<u32>,
}

impl BfsScratch {
    fn reset(&mut self, n: usize) {
        self.pred.clear();
        self.pred.resize(n, UNSEEN);
        self.succ.clear();
        self.succ.resize(n, UNSEEN);
        self.fwd.clear();
        self.rev.clear();
        self.level.clear();
    }
}
