//! The agent's topological map: `FloydGraph` and `GraphMap` of
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/graph_utils.py> and of
//! `models/graph_utils.py` in ObVLN's
//! <https://github.com/honghd16/ObstructedVLN/tree/93a593c/VLN-DUET/map_nav_src_obvln>
//! (virtual nodes: `GraphMap.update_graph`, `GraphMap.connect_virtual`).
//!
//! Replicated exactly, quirks included: distances default to the sentinel
//! 95959595, `update(k)` relaxes only through `k`, `path()` returns `[y]` for never-connected pairs,
//! node embeddings are `[sum, count]` entries that may be shared between nodes.
//! This module has no burn imports: the embedding type is a parameter ([`Embed`]).

use std::collections::{HashMap, HashSet};

/// Distance of unknown pairs (the reference's `defaultdict` default).
pub const SENTINEL: f64 = 95959595.0;
/// `MAX_DIST` of the reference position features.
pub const MAX_DIST: f64 = 30.0;
/// `MAX_STEP` of the reference position features.
pub const MAX_STEP: f64 = 10.0;
/// Nodes at map distance ≥ this from the current node are unreachable virtual nodes (ObVLN's
/// `GMapNavAgent._nav_gmap_variable` and `GMapNavAgent._teacher_action_r4r`).
pub const UNREACHABLE: f64 = 1e7;

/// Incremental Floyd graph (`FloydGraph`).
#[derive(Debug, Clone, Default)]
pub struct FloydGraph {
    dis: HashMap<String, HashMap<String, f64>>,
    point: HashMap<String, HashMap<String, String>>,
    rows: Vec<String>,
    visited: HashSet<String>,
}

impl FloydGraph {
    pub fn new() -> Self {
        Self::default()
    }

    fn raw(&self, x: &str, y: &str) -> f64 {
        self.dis
            .get(x)
            .and_then(|r| r.get(y))
            .copied()
            .unwrap_or(SENTINEL)
    }

    fn touch_row(&mut self, x: &str) {
        if !self.dis.contains_key(x) {
            self.dis.insert(x.to_string(), HashMap::new());
            self.rows.push(x.to_string());
        }
    }

    fn set(&mut self, x: &str, y: &str, d: f64, via: &str) {
        self.touch_row(x);
        self.touch_row(y);
        self.dis.get_mut(x).expect("row").insert(y.to_string(), d);
        self.dis.get_mut(y).expect("row").insert(x.to_string(), d);
        self.point
            .entry(x.to_string())
            .or_default()
            .insert(y.to_string(), via.to_string());
        self.point
            .entry(y.to_string())
            .or_default()
            .insert(x.to_string(), via.to_string());
    }

    /// `distance(x, y)`: 0 for x = y, else the stored distance or [`SENTINEL`].
    pub fn distance(&self, x: &str, y: &str) -> f64 {
        if x == y { 0.0 } else { self.raw(x, y) }
    }

    /// `add_edge`: only if `d` is strictly below the stored distance.
    pub fn add_edge(&mut self, x: &str, y: &str, d: f64) {
        // The reference's `self._dis[x][y]` read creates row x even when nothing changes.
        self.touch_row(x);
        if d < self.raw(x, y) {
            self.set(x, y, d, "");
        }
    }

    /// `update(k)`: relax every known pair through `k` only, then mark `k` visited.
    pub fn update(&mut self, k: &str) {
        let rows = self.rows.clone();
        let mut changes = Vec::new();
        for x in &rows {
            let dxk = self.raw(x, k);
            for y in &rows {
                if x != y {
                    let s = dxk + self.raw(k, y);
                    if s < self.raw(x, y) {
                        changes.push((x.clone(), y.clone(), s));
                    }
                }
            }
        }
        // Distances through k are never changed by this loop (dis[k][k] is the sentinel), so
        // applying after the scan equals the reference's in-place loop.
        for (x, y, s) in changes {
            if s < self.raw(&x, &y) {
                self.set(&x, &y, s, k);
            }
        }
        self.visited.insert(k.to_string());
    }

    pub fn mark_visited(&mut self, k: &str) {
        self.visited.insert(k.to_string());
    }

    pub fn visited(&self, k: &str) -> bool {
        self.visited.contains(k)
    }

    /// `path(x, y)`: nodes after x up to and including y; `[y]` for direct or unknown pairs.
    pub fn path(&self, x: &str, y: &str) -> Vec<String> {
        if x == y {
            return Vec::new();
        }
        match self.point.get(x).and_then(|r| r.get(y)) {
            Some(k) if !k.is_empty() => {
                let k = k.clone();
                let mut p = self.path(x, &k);
                p.extend(self.path(&k, y));
                p
            }
            _ => vec![y.to_string()],
        }
    }
}

/// Embedding arithmetic the map needs (sum and division by a count).
pub trait Embed: Clone {
    fn add(&self, other: &Self) -> Self;
    fn div(&self, count: usize) -> Self;
}

impl Embed for Vec<f64> {
    fn add(&self, other: &Self) -> Self {
        self.iter().zip(other).map(|(a, b)| a + b).collect()
    }
    fn div(&self, count: usize) -> Self {
        self.iter().map(|a| a / count as f64).collect()
    }
}

/// A reference `[sum, count]` list. `cell` indexes the sum tensor: the reference accumulates with
/// an in-place `+=` on a view of the panorama output, so two entries created from the same token
/// of the same step share one sum (the seen-node quirk of ObVLN's `GMapNavAgent.rollout`: every
/// seen node accumulates the first seen-node token).
#[derive(Debug, Clone, Copy)]
struct Entry {
    cell: usize,
    count: usize,
}

/// A seen (virtual) node as observed at the current node (an `ob['seen_node']` entry of ObVLN's
/// `DynamicBatch.make_candidate` / `AugBatch.make_candidate`).
#[derive(Debug, Clone, PartialEq)]
pub struct SeenNode {
    pub id: String,
    pub real_id: String,
    pub position: [f64; 3],
}

/// A navigable candidate as the map needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct MapCandidate {
    pub id: String,
    pub position: [f64; 3],
}

/// `GraphMap` (DUET) with the ObVLN additions (`real_name`, `another_side`, `connect_virtual`).
#[derive(Debug, Clone)]
pub struct GraphMap<E> {
    pub start_vp: String,
    positions: Vec<(String, [f64; 3])>,
    pos_index: HashMap<String, usize>,
    pub graph: FloydGraph,
    cells: Vec<E>,
    entries: Vec<Entry>,
    node_entry: HashMap<String, usize>,
    slot_cells: HashMap<u64, usize>,
    stop_scores: Vec<(String, f64)>,
    step_ids: HashMap<String, usize>,
    pub real_name: HashMap<String, String>,
    another_side: Vec<(String, String)>,
    /// Virtual-node merge threshold θ (metres; reference: `<= 5`).
    pub theta: f64,
    /// Connect and merge virtual nodes (`false`: seen nodes stay plain unreachable nodes, as in
    /// the `oracle` graph variant).
    pub virtual_merge: bool,
}

fn dist3(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// `calculate_vp_rel_pos_fts`: (heading, elevation, xyz distance).
pub fn rel_pos(
    a: [f64; 3],
    b: [f64; 3],
    base_heading: f64,
    base_elevation: f64,
) -> (f64, f64, f64) {
    let dx = b[0] - a[0];
    let dy = b[1] - a[1];
    let dz = b[2] - a[2];
    let xy = (dx * dx + dy * dy).sqrt().max(1e-8);
    let xyz = (dx * dx + dy * dy + dz * dz).sqrt().max(1e-8);
    let mut heading = (dx / xy).asin();
    if b[1] < a[1] {
        heading = std::f64::consts::PI - heading;
    }
    heading -= base_heading;
    let elevation = (dz / xyz).asin() - base_elevation;
    (heading, elevation, xyz)
}

impl<E: Embed> GraphMap<E> {
    pub fn new(start_vp: &str) -> Self {
        GraphMap {
            start_vp: start_vp.to_string(),
            positions: Vec::new(),
            pos_index: HashMap::new(),
            graph: FloydGraph::new(),
            cells: Vec::new(),
            entries: Vec::new(),
            node_entry: HashMap::new(),
            slot_cells: HashMap::new(),
            stop_scores: Vec::new(),
            step_ids: HashMap::new(),
            real_name: HashMap::new(),
            another_side: Vec::new(),
            theta: 5.0,
            virtual_merge: true,
        }
    }

    fn set_position(&mut self, vp: &str, p: [f64; 3]) {
        match self.pos_index.get(vp) {
            Some(&i) => self.positions[i].1 = p,
            None => {
                self.pos_index.insert(vp.to_string(), self.positions.len());
                self.positions.push((vp.to_string(), p));
            }
        }
    }

    /// Node position; `None` for unknown nodes.
    pub fn position(&self, vp: &str) -> Option<[f64; 3]> {
        self.pos_index.get(vp).map(|&i| self.positions[i].1)
    }

    /// Node ids in first-insertion order (`node_positions.keys()`).
    pub fn nodes(&self) -> impl Iterator<Item = &str> {
        self.positions.iter().map(|(k, _)| k.as_str())
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// `update_graph(ob)` with the ObVLN seen-node handling (an empty `seen` gives DUET's version).
    pub fn update_graph(
        &mut self,
        cur: &str,
        cur_pos: [f64; 3],
        cands: &[MapCandidate],
        seen: &[SeenNode],
    ) {
        self.set_position(cur, cur_pos);
        for c in cands {
            self.set_position(&c.id, c.position);
            self.graph.add_edge(cur, &c.id, dist3(cur_pos, c.position));
        }
        if self.virtual_merge && !seen.is_empty() {
            let pairs = self.another_side.clone();
            for (k, v) in &pairs {
                let d1 = dist3(cur_pos, self.position(k).expect("seen node has a position"));
                let d2 = dist3(cur_pos, self.position(v).expect("observer has a position"));
                if v != cur && d1 <= self.theta && d2 <= self.theta && !self.graph.visited(k) {
                    self.connect_virtual(cur, k);
                }
            }
        }
        for s in seen {
            self.set_position(&s.id, s.position);
            self.graph.add_edge(cur, &s.id, SENTINEL);
            self.real_name.insert(s.id.clone(), s.real_id.clone());
            match self.another_side.iter_mut().find(|(k, _)| *k == s.id) {
                Some(e) => e.1 = cur.to_string(),
                None => self.another_side.push((s.id.clone(), cur.to_string())),
            }
            if !self.virtual_merge {
                continue;
            }
            let pairs = self.another_side.clone();
            for (_, v) in &pairs {
                let pv = self.position(v).expect("observer has a position");
                let d1 = dist3(pv, cur_pos);
                let d2 = dist3(pv, s.position);
                if v != cur && d1 <= self.theta && d2 <= self.theta && !self.graph.visited(&s.id) {
                    self.connect_virtual(v, &s.id);
                }
            }
        }
        self.graph.update(cur);
    }

    /// `connect_virtual(real, virtual)`: zero-weight edge, mark visited, merge embeddings.
    pub fn connect_virtual(&mut self, real: &str, virt: &str) {
        self.graph.add_edge(real, virt, 0.0);
        self.graph.mark_visited(virt);
        match (
            self.node_entry.get(real).copied(),
            self.node_entry.get(virt).copied(),
        ) {
            (Some(r), Some(v)) => {
                let sum = self.cells[self.entries[r].cell].add(&self.cells[self.entries[v].cell]);
                let count = self.entries[r].count + self.entries[v].count;
                self.cells.push(sum);
                self.entries.push(Entry {
                    cell: self.cells.len() - 1,
                    count,
                });
                let e = self.entries.len() - 1;
                self.node_entry.insert(real.to_string(), e);
                self.node_entry.insert(virt.to_string(), e);
            }
            (Some(r), None) => {
                self.node_entry.insert(virt.to_string(), r);
            }
            (None, Some(v)) => {
                self.node_entry.insert(real.to_string(), v);
            }
            (None, None) => tracing::warn!("no embedding for both virtual and real nodes"),
        }
    }

    /// `update_node_embed(vp, e, rewrite)`. `slot` names the tensor `e` is a view of (e.g. step and
    /// token index): entries first created from the same slot share their sum (reference aliasing).
    pub fn update_node_embed(&mut self, vp: &str, e: E, rewrite: bool, slot: Option<u64>) {
        let new_entry = |this: &mut Self, e: E| {
            let cell = match slot.and_then(|s| this.slot_cells.get(&s).copied()) {
                Some(c) => c,
                None => {
                    this.cells.push(e);
                    let c = this.cells.len() - 1;
                    if let Some(s) = slot {
                        this.slot_cells.insert(s, c);
                    }
                    c
                }
            };
            this.entries.push(Entry { cell, count: 1 });
            this.node_entry
                .insert(vp.to_string(), this.entries.len() - 1);
        };
        if rewrite {
            new_entry(self, e);
            return;
        }
        match self.node_entry.get(vp).copied() {
            Some(i) => {
                let c = self.entries[i].cell;
                self.cells[c] = self.cells[c].add(&e);
                self.entries[i].count += 1;
            }
            None => new_entry(self, e),
        }
    }

    /// Forget slot names (call once per step: slots of earlier steps are never reused).
    pub fn clear_slots(&mut self) {
        self.slot_cells.clear();
    }

    /// `get_node_embed`: sum / count; `None` if the node has no embedding.
    pub fn node_embed(&self, vp: &str) -> Option<E> {
        self.node_entry.get(vp).map(|&i| {
            let e = self.entries[i];
            self.cells[e.cell].div(e.count)
        })
    }

    /// The `[sum, count]` count of a node (for tests and debugging).
    pub fn embed_count(&self, vp: &str) -> Option<usize> {
        self.node_entry.get(vp).map(|&i| self.entries[i].count)
    }

    pub fn set_stop_score(&mut self, vp: &str, p: f64) {
        match self.stop_scores.iter_mut().find(|(k, _)| k == vp) {
            Some(e) => e.1 = p,
            None => self.stop_scores.push((vp.to_string(), p)),
        }
    }

    /// The node with the largest recorded stop probability (first-insertion order, strict `>`).
    pub fn best_stop_node(&self) -> Option<&str> {
        let mut best: Option<(&str, f64)> = None;
        for (k, v) in &self.stop_scores {
            if best.is_none_or(|(_, b)| *v > b) {
                best = Some((k, *v));
            }
        }
        best.map(|(k, _)| k)
    }

    pub fn set_step_id(&mut self, vp: &str, step: usize) {
        self.step_ids.insert(vp.to_string(), step);
    }

    pub fn step_id(&self, vp: &str) -> usize {
        self.step_ids.get(vp).copied().unwrap_or(0)
    }

    /// `get_pos_fts(cur, vps, heading, elevation)`: 7 features per entry (`None` = [stop]).
    pub fn pos_fts(
        &self,
        cur: &str,
        vps: &[Option<&str>],
        heading: f64,
        elevation: f64,
    ) -> Vec<[f32; 7]> {
        let a = self.position(cur).unwrap_or([0.0; 3]);
        vps.iter()
            .map(|vp| match vp {
                None => [0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0],
                Some(vp) => {
                    let b = self.position(vp).unwrap_or([0.0; 3]);
                    let (h, e, d) = rel_pos(a, b, heading, elevation);
                    // The reference casts the angles to float32 before sin/cos.
                    let (h, e) = (h as f32, e as f32);
                    [
                        h.sin(),
                        h.cos(),
                        e.sin(),
                        e.cos(),
                        (d / MAX_DIST) as f32,
                        (self.graph.distance(cur, vp) / MAX_DIST) as f32,
                        (self.graph.path(cur, vp).len() as f64 / MAX_STEP) as f32,
                    ]
                }
            })
            .collect()
    }

    /// Visited and unvisited nodes in insertion order (`_nav_gmap_variable`).
    pub fn split_visited(&self) -> (Vec<String>, Vec<String>) {
        let (mut v, mut u) = (Vec::new(), Vec::new());
        for k in self.nodes() {
            if self.graph.visited(k) {
                v.push(k.to_string())
            } else {
                u.push(k.to_string())
            }
        }
        (v, u)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(id: &str, p: [f64; 3]) -> MapCandidate {
        MapCandidate {
            id: id.into(),
            position: p,
        }
    }

    #[test]
    fn graph_map_floyd_sentinel_and_direct_path() {
        let mut g = FloydGraph::new();
        assert_eq!(g.distance("a", "a"), 0.0);
        assert_eq!(g.distance("a", "b"), SENTINEL);
        assert_eq!(g.path("a", "b"), vec!["b"]); // never connected: [y]
        g.add_edge("a", "b", 1.0);
        g.add_edge("a", "b", 2.0); // not smaller: ignored
        assert_eq!(g.distance("b", "a"), 1.0);
        g.add_edge("a", "x", SENTINEL); // no-op: not strictly below the default
        assert_eq!(g.distance("a", "x"), SENTINEL);
    }

    #[test]
    fn graph_map_update_relaxes_only_through_k() {
        // chain a-b-c-d: edges added before any update; update(b) joins a and c only.
        let mut g = FloydGraph::new();
        g.add_edge("a", "b", 1.0);
        g.add_edge("b", "c", 2.0);
        g.add_edge("c", "d", 4.0);
        g.update("b");
        assert_eq!(g.distance("a", "c"), 3.0);
        assert_eq!(g.distance("a", "d"), SENTINEL); // would need c as intermediate
        assert_eq!(g.path("a", "c"), vec!["b", "c"]);
        g.update("c");
        assert_eq!(g.distance("a", "d"), 7.0);
        assert_eq!(g.distance("b", "d"), 6.0);
        assert_eq!(g.path("a", "d"), vec!["b", "c", "d"]);
        assert!(g.visited("b") && g.visited("c") && !g.visited("a"));
        // distances to k itself are never relaxed through k: dis[k][k] stays the sentinel
        assert_eq!(g.raw("b", "b"), SENTINEL);
    }

    #[test]
    fn graph_map_episode_positions_and_features() {
        // start s at origin; candidates n (north, 2 m) and e (east, 3 m); then move to n, which sees m.
        let mut m: GraphMap<Vec<f64>> = GraphMap::new("s");
        m.update_graph(
            "s",
            [0.0, 0.0, 0.0],
            &[c("n", [0.0, 2.0, 0.0]), c("e", [3.0, 0.0, 0.0])],
            &[],
        );
        m.update_graph(
            "n",
            [0.0, 2.0, 0.0],
            &[c("s", [0.0, 0.0, 0.0]), c("m", [0.0, 4.0, 1.0])],
            &[],
        );
        assert_eq!(m.nodes().collect::<Vec<_>>(), vec!["s", "n", "e", "m"]);
        assert_eq!(m.graph.distance("e", "n"), 3.0 + 2.0);
        let dm = (4.0f64 + 1.0).sqrt();
        // update(n) relaxes e-m through n (e-n was known through s)
        assert!((m.graph.distance("e", "m") - (5.0 + dm)).abs() < 1e-12);
        assert_eq!(m.graph.path("e", "m"), vec!["s", "n", "m"]);
        assert!((m.graph.distance("s", "m") - (2.0 + dm)).abs() < 1e-12);
        assert_eq!(m.graph.path("s", "m"), vec!["n", "m"]);
        let (v, u) = m.split_visited();
        assert_eq!(
            (v, u),
            (
                vec!["s".to_string(), "n".into()],
                vec!["e".to_string(), "m".into()]
            )
        );
        // position features from n with heading 0: e is at dx=3, dy=-2 => heading pi - asin(3/√13)
        let f = m.pos_fts("n", &[None, Some("e"), Some("n")], 0.0, 0.0);
        assert_eq!(f[0], [0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        let h = (std::f64::consts::PI - (3.0 / 13f64.sqrt()).asin()) as f32;
        assert!((f[1][0] - h.sin()).abs() < 1e-6 && (f[1][1] - h.cos()).abs() < 1e-6);
        assert!((f[1][4] - (13f64.sqrt() / 30.0) as f32).abs() < 1e-7);
        assert!((f[1][5] - (5.0 / 30.0) as f32).abs() < 1e-7);
        assert!((f[1][6] - 0.2).abs() < 1e-7); // path n->e = [s, e]
        // cur itself: heading = asin(0/1e-8) = 0, xyz term 1e-8/30, zeros after
        assert_eq!(f[2][..4], [0.0, 1.0, 0.0, 1.0]);
        assert_eq!(f[2][5..], [0.0, 0.0]);
    }

    #[test]
    fn graph_map_embeddings_average_and_stop_node() {
        let mut m: GraphMap<Vec<f64>> = GraphMap::new("s");
        m.update_node_embed("a", vec![1.0], false, Some(1));
        m.update_node_embed("a", vec![3.0], false, Some(2));
        assert_eq!(m.node_embed("a"), Some(vec![2.0]));
        m.update_node_embed("a", vec![10.0], true, None);
        assert_eq!(m.node_embed("a"), Some(vec![10.0]));
        m.set_stop_score("s", 0.3);
        m.set_stop_score("a", 0.5);
        m.set_stop_score("b", 0.5); // tie keeps the earliest
        assert_eq!(m.best_stop_node(), Some("a"));
        m.set_stop_score("a", 0.1); // overwritten on revisit
        assert_eq!(m.best_stop_node(), Some("b"));
    }

    #[test]
    fn graph_map_seen_nodes_share_first_sum_quirk() {
        // Two seen nodes first stored from the same token share one sum; a later in-place
        // accumulation into one shows in both (reference `+=` on a tensor view).
        let mut m: GraphMap<Vec<f64>> = GraphMap::new("s");
        m.update_node_embed("v1", vec![1.0], false, Some(7));
        m.update_node_embed("v2", vec![1.0], false, Some(7));
        m.clear_slots();
        m.update_node_embed("v1", vec![2.0], false, Some(8));
        m.update_node_embed("v2", vec![2.0], false, Some(8));
        assert_eq!(m.node_embed("v1"), Some(vec![2.5])); // (1 + 2 + 2) / 2
        assert_eq!(m.node_embed("v2"), Some(vec![2.5]));
    }

    fn seen(id: &str, real: &str, p: [f64; 3]) -> SeenNode {
        SeenNode {
            id: id.into(),
            real_id: real.into(),
            position: p,
        }
    }

    #[test]
    fn graph_map_virtual_node_unreachable_then_connected_at_current_node() {
        // a sees blocked neighbour b (virtual v at (0,3,0)); detour a -> d -> b'.
        let mut m: GraphMap<Vec<f64>> = GraphMap::new("a");
        let v = seen("seen_node_a_1", "b", [0.0, 3.0, 0.0]);
        m.update_graph(
            "a",
            [0.0, 0.0, 0.0],
            &[c("d", [2.0, 1.0, 0.0])],
            std::slice::from_ref(&v),
        );
        m.update_node_embed("a", vec![1.0], true, None);
        m.update_node_embed("d", vec![4.0], false, Some(1));
        m.update_node_embed(&v.id, vec![6.0], false, Some(2));
        assert_eq!(m.graph.distance("a", &v.id), SENTINEL);
        assert_eq!(m.graph.path("a", &v.id), vec![v.id.clone()]);
        assert!(!m.graph.visited(&v.id));
        assert_eq!(m.real_name[&v.id], "b");
        // at d (2.24 m from a, 2.83 m from v) the agent sees the same obstruction from the other side
        let w = seen("seen_node_d_2", "b2", [1.0, 3.5, 0.0]);
        m.update_graph(
            "d",
            [2.0, 1.0, 0.0],
            &[c("a", [0.0, 0.0, 0.0])],
            std::slice::from_ref(&w),
        );
        // case 2: d itself observes a seen node, v (observed at a != d) is within θ of d and a.
        assert!(m.graph.visited(&v.id));
        assert_eq!(m.graph.distance("d", &v.id), 0.0);
        // update(d) made v a zero-distance twin of d
        assert!((m.graph.distance("a", &v.id) - 5f64.sqrt()).abs() < 1e-12);
        assert_eq!(
            m.graph.path("a", &v.id),
            vec!["d".to_string(), v.id.clone()]
        );
        // merge: d had [4,1], v [6,1] => shared [10, 2]
        assert_eq!(m.node_embed(&v.id), Some(vec![5.0]));
        assert_eq!(m.node_embed("d"), Some(vec![5.0]));
        assert_eq!(m.embed_count("d"), Some(2));
        // case 3: w is within θ of a (observer of v, != d) and ‖a − d‖ ≤ θ => connect_virtual(a, w)
        assert!(m.graph.visited(&w.id));
        assert_eq!(m.graph.distance("a", &w.id), 0.0);
        // w had no embedding: it shares a's entry
        assert_eq!(m.node_embed(&w.id), Some(vec![1.0]));
        // a later rewrite of d replaces d's entry only
        m.update_node_embed("d", vec![0.0], true, None);
        assert_eq!(m.node_embed(&v.id), Some(vec![5.0]));
    }

    #[test]
    fn graph_map_virtual_node_beyond_theta_stays_unreachable() {
        let mut m: GraphMap<Vec<f64>> = GraphMap::new("a");
        let v = seen("seen_node_a_1", "b", [0.0, 3.0, 0.0]);
        m.update_graph(
            "a",
            [0.0, 0.0, 0.0],
            &[c("d", [0.0, -6.0, 0.0])],
            std::slice::from_ref(&v),
        );
        let w = seen("seen_node_d_1", "e", [0.0, -9.0, 0.0]);
        m.update_graph(
            "d",
            [0.0, -6.0, 0.0],
            &[c("a", [0.0, 0.0, 0.0])],
            std::slice::from_ref(&w),
        );
        assert!(!m.graph.visited(&v.id) && !m.graph.visited(&w.id));
        assert!(m.graph.distance("d", &v.id) >= UNREACHABLE);
    }
}
