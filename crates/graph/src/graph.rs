//! [`ScanGraph`]: one scan's navigation graph, built exactly as `load_nav_graphs` (DUET/HAMT/ObVLN).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::{Arc, Mutex};

use rayon::prelude::*;

use crate::dijkstra::DistanceTable;
use crate::parse::parse_connectivity;
use crate::{BlockedEdges, GraphError};

/// One panorama of a connectivity file.
#[derive(Debug, Clone, PartialEq)]
pub struct Viewpoint {
    pub id: String,
    /// `(pose[3], pose[7], pose[11])`, metres, z up.
    pub position: [f64; 3],
    pub included: bool,
}

/// Neighbour order of a node, i.e. which networkx graph a search reproduces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AdjOrder {
    /// The graph as `load_nav_graphs` builds it: ascending viewpoint index.
    #[default]
    Loaded,
    /// The graph after `G.copy()` (what `get_block_data.py` and `step00_block_edge.py` search): a
    /// node's neighbours that precede it in networkx node order come first, in node order, then the
    /// others in ascending index.
    Copied,
}

/// Default number of cached [`DistanceTable`]s per scan (the cache is cleared when full).
pub const DEFAULT_CACHE_CAPACITY: usize = 64;

struct DistanceCache {
    capacity: usize,
    tables: HashMap<BlockedEdges, Arc<DistanceTable>>,
}

/// Undirected navigation graph of one scan. Viewpoints are addressed by their index in the
/// connectivity file; graph nodes are included viewpoints with at least one included unobstructed
/// neighbour; edges are weighted by the Euclidean distance of the positions (f64).
pub struct ScanGraph {
    scan: String,
    viewpoints: Vec<Viewpoint>,
    index: HashMap<String, usize>,
    /// CSR offsets into `adj`, `loaded_nb`, `copied_nb` (len = viewpoints + 1).
    off: Vec<u32>,
    adj: Vec<(usize, f64)>,
    pub(crate) loaded_nb: Vec<u32>,
    pub(crate) copied_nb: Vec<u32>,
    node_order: Vec<usize>,
    num_nodes: usize,
    num_edges: usize,
    cache: Mutex<DistanceCache>,
}

impl std::fmt::Debug for ScanGraph {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScanGraph")
            .field("scan", &self.scan)
            .field("viewpoints", &self.viewpoints.len())
            .field("nodes", &self.num_nodes)
            .field("edges", &self.num_edges)
            .finish()
    }
}

impl ScanGraph {
    /// Loads `<dir>/<scan>_connectivity.json`; the scan id comes from the file name.
    pub fn load(path: &Path) -> Result<ScanGraph, GraphError> {
        let scan = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_suffix("_connectivity.json"))
            .filter(|s| !s.is_empty())
            .ok_or_else(|| GraphError::BadFileName {
                file: path.to_path_buf(),
            })?
            .to_string();
        let json = std::fs::read_to_string(path).map_err(|source| GraphError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_json_str(&scan, &json, &path.display().to_string())
    }

    /// Loads scan `scan` from a connectivity directory.
    pub fn load_scan(connectivity_dir: &Path, scan: &str) -> Result<ScanGraph, GraphError> {
        let path = connectivity_dir.join(format!("{scan}_connectivity.json"));
        let json = std::fs::read_to_string(&path).map_err(|source| GraphError::Io {
            file: path.clone(),
            source,
        })?;
        Self::from_json_str(scan, &json, &path.display().to_string())
    }

    /// Builds the graph from connectivity JSON text; `origin` names the source in errors.
    /// Reproduces `load_nav_graphs` (including its `'Graph should be undirected'` assertion, as an error).
    pub fn from_json_str(scan: &str, json: &str, origin: &str) -> Result<ScanGraph, GraphError> {
        let raw = parse_connectivity(json, origin)?;
        let n = raw.len();
        let mut index = HashMap::with_capacity(n);
        let mut viewpoints = Vec::with_capacity(n);
        for (i, r) in raw.iter().enumerate() {
            if r.pose.len() != 16 {
                return Err(GraphError::WrongLength {
                    file: origin.into(),
                    index: i,
                    id: r.image_id.clone(),
                    field: "pose",
                    found: r.pose.len(),
                    expected: 16,
                });
            }
            if r.unobstructed.len() != n {
                return Err(GraphError::WrongLength {
                    file: origin.into(),
                    index: i,
                    id: r.image_id.clone(),
                    field: "unobstructed",
                    found: r.unobstructed.len(),
                    expected: n,
                });
            }
            if let Some(&first) = index.get(&r.image_id) {
                return Err(GraphError::DuplicateViewpoint {
                    file: origin.into(),
                    id: r.image_id.clone(),
                    first,
                    second: i,
                });
            }
            index.insert(r.image_id.clone(), i);
            viewpoints.push(Viewpoint {
                id: r.image_id.clone(),
                position: [r.pose[3], r.pose[7], r.pose[11]],
                included: r.included,
            });
        }
        // Edges exactly as load_nav_graphs adds them: for included i, j ascending with
        // unobstructed[i][j] and j included. Record networkx node insertion order on the way.
        let mut nbrs: Vec<Vec<u32>> = vec![Vec::new(); n];
        let mut in_graph = vec![false; n];
        let mut node_order = Vec::new();
        let mut num_edges = 0;
        for (i, r) in raw.iter().enumerate() {
            if !r.included {
                continue;
            }
            for (j, &conn) in r.unobstructed.iter().enumerate() {
                if !conn || !raw[j].included {
                    continue;
                }
                if i == j {
                    return Err(GraphError::SelfLoop {
                        file: origin.into(),
                        index: i,
                        id: r.image_id.clone(),
                    });
                }
                if !raw[j].unobstructed[i] {
                    return Err(GraphError::Asymmetric {
                        file: origin.into(),
                        i,
                        j,
                        id_i: r.image_id.clone(),
                        id_j: raw[j].image_id.clone(),
                    });
                }
                for v in [i, j] {
                    if !in_graph[v] {
                        in_graph[v] = true;
                        node_order.push(v);
                    }
                }
                if j > i {
                    num_edges += 1;
                }
                nbrs[i].push(j as u32);
            }
        }
        let mut pos_in_order = vec![u32::MAX; n];
        for (p, &v) in node_order.iter().enumerate() {
            pos_in_order[v] = p as u32;
        }
        let mut off = Vec::with_capacity(n + 1);
        let mut adj = Vec::with_capacity(2 * num_edges);
        let mut loaded_nb = Vec::with_capacity(2 * num_edges);
        let mut copied_nb = Vec::with_capacity(2 * num_edges);
        off.push(0u32);
        for (i, list) in nbrs.iter().enumerate() {
            // `list` is ascending (j loop order) = networkx adjacency order of the loaded graph.
            for &j in list {
                let j = j as usize;
                adj.push((j, distance(viewpoints[i].position, viewpoints[j].position)));
                loaded_nb.push(j as u32);
            }
            // Graph.copy(): for u in node order, for v in adj[u]: add_edge(u, v). Neighbours of i
            // that precede i in node order are inserted first (in node order), the rest when i's
            // own turn comes (in its loaded order).
            let pi = pos_in_order[i];
            let mut before: Vec<u32> = list
                .iter()
                .copied()
                .filter(|&j| pos_in_order[j as usize] < pi)
                .collect();
            before.sort_unstable_by_key(|&j| pos_in_order[j as usize]);
            copied_nb.extend_from_slice(&before);
            copied_nb.extend(
                list.iter()
                    .copied()
                    .filter(|&j| pos_in_order[j as usize] > pi),
            );
            off.push(adj.len() as u32);
        }
        Ok(ScanGraph {
            scan: scan.to_string(),
            viewpoints,
            index,
            off,
            adj,
            loaded_nb,
            copied_nb,
            num_nodes: node_order.len(),
            node_order,
            num_edges,
            cache: Mutex::new(DistanceCache {
                capacity: DEFAULT_CACHE_CAPACITY,
                tables: HashMap::new(),
            }),
        })
    }

    pub fn scan(&self) -> &str {
        &self.scan
    }

    /// All viewpoints, in file order (index = position in the connectivity array).
    pub fn viewpoints(&self) -> &[Viewpoint] {
        &self.viewpoints
    }

    /// Number of viewpoints in the file (included or not).
    pub fn len(&self) -> usize {
        self.viewpoints.len()
    }

    pub fn is_empty(&self) -> bool {
        self.viewpoints.is_empty()
    }

    pub fn index(&self, vp: &str) -> Option<usize> {
        self.index.get(vp).copied()
    }

    /// Index of viewpoint `vp`, or [`GraphError::UnknownViewpoint`] naming scan and id.
    pub fn index_of(&self, vp: &str) -> Result<usize, GraphError> {
        self.index(vp).ok_or_else(|| GraphError::UnknownViewpoint {
            scan: self.scan.clone(),
            id: vp.to_string(),
        })
    }

    /// Indices of a list of viewpoint ids (first unknown one is the error).
    pub fn indices_of<S: AsRef<str>>(&self, vps: &[S]) -> Result<Vec<usize>, GraphError> {
        vps.iter().map(|v| self.index_of(v.as_ref())).collect()
    }

    /// Blocked edges given as viewpoint-id pairs (e.g. an R2R-UNO `comb`); unknown ids are errors.
    pub fn blocked_from_ids<S: AsRef<str>>(
        &self,
        edges: &[(S, S)],
    ) -> Result<BlockedEdges, GraphError> {
        let pairs: Result<Vec<_>, _> = edges
            .iter()
            .map(|(a, b)| Ok((self.index_of(a.as_ref())?, self.index_of(b.as_ref())?)))
            .collect();
        Ok(BlockedEdges::from_pairs(pairs?))
    }

    pub fn id(&self, i: usize) -> &str {
        &self.viewpoints[i].id
    }

    pub fn position(&self, i: usize) -> [f64; 3] {
        self.viewpoints[i].position
    }

    /// Position as MatterSim holds it (float32).
    pub fn position_f32(&self, i: usize) -> [f32; 3] {
        self.viewpoints[i].position.map(|x| x as f32)
    }

    pub fn is_included(&self, i: usize) -> bool {
        self.viewpoints[i].included
    }

    /// Whether viewpoint `i` is a graph node (included with at least one edge).
    #[inline]
    pub fn is_node(&self, i: usize) -> bool {
        self.off[i] != self.off[i + 1]
    }

    /// Neighbours of `i` with edge weights, ascending viewpoint index (networkx adjacency order of
    /// the graph `load_nav_graphs` returns). Empty for non-nodes.
    #[inline]
    pub fn neighbors(&self, i: usize) -> &[(usize, f64)] {
        &self.adj[self.off[i] as usize..self.off[i + 1] as usize]
    }

    /// Neighbour indices of `i` in the given networkx adjacency order.
    #[inline]
    pub fn neighbors_in(&self, order: AdjOrder, i: usize) -> &[u32] {
        let r = self.off[i] as usize..self.off[i + 1] as usize;
        match order {
            AdjOrder::Loaded => &self.loaded_nb[r],
            AdjOrder::Copied => &self.copied_nb[r],
        }
    }

    /// The order in which networkx iterates the nodes of the loaded graph (`for n in G`).
    pub fn nx_node_order(&self) -> &[usize] {
        &self.node_order
    }

    pub fn num_nodes(&self) -> usize {
        self.num_nodes
    }

    /// Number of undirected edges.
    pub fn num_edges(&self) -> usize {
        self.num_edges
    }

    pub fn has_edge(&self, a: usize, b: usize) -> bool {
        self.edge_weight(a, b).is_some()
    }

    /// Weight (Euclidean length) of edge `{a, b}` if it exists.
    pub fn edge_weight(&self, a: usize, b: usize) -> Option<f64> {
        let nb = self.neighbors(a);
        nb.binary_search_by_key(&b, |&(j, _)| j)
            .ok()
            .map(|k| nb[k].1)
    }

    /// Summed edge weight of a walk, `None` if two consecutive viewpoints are not adjacent.
    pub fn path_length(&self, path: &[usize]) -> Option<f64> {
        path.windows(2).map(|w| self.edge_weight(w[0], w[1])).sum()
    }

    /// All-pairs weighted shortest distances with `blocked` edges removed, computed once per
    /// blocked set and cached (thread-safe; the cache holds up to [`Self::set_cache_capacity`]
    /// tables and is cleared when full). Replaces the reference's `shortest_distances/*.pkl`.
    pub fn distances(&self, blocked: &BlockedEdges) -> Arc<DistanceTable> {
        if let Some(t) = self
            .cache
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .tables
            .get(blocked)
        {
            return t.clone();
        }
        let table = Arc::new(DistanceTable::compute(self, blocked));
        let mut c = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        if c.capacity == 0 {
            return table;
        }
        if c.tables.len() >= c.capacity {
            c.tables.clear();
        }
        c.tables.entry(blocked.clone()).or_insert(table).clone()
    }

    /// Sets how many distance tables [`Self::distances`] keeps (0 disables caching).
    pub fn set_cache_capacity(&self, capacity: usize) {
        let mut c = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        c.capacity = capacity;
        if c.tables.len() > capacity {
            c.tables.clear();
        }
    }

    /// The graph as a petgraph `UnGraph` (node weight = viewpoint index, one petgraph node per
    /// viewpoint, edge weight = length).
    pub fn to_petgraph(&self) -> petgraph::graph::UnGraph<usize, f64> {
        let mut g = petgraph::graph::UnGraph::with_capacity(self.len(), self.num_edges);
        let nodes: Vec<_> = (0..self.len()).map(|i| g.add_node(i)).collect();
        for i in 0..self.len() {
            for &(j, w) in self.neighbors(i) {
                if j > i {
                    g.add_edge(nodes[i], nodes[j], w);
                }
            }
        }
        g
    }
}

/// Euclidean distance, computed with the same libm calls as the reference's
/// `((x1-x2)**2 + (y1-y2)**2 + (z1-z2)**2)**0.5` (Python float `**` is C `pow`; `black_box` keeps
/// LLVM from rewriting `pow(x, 2)` as `x * x`, which can differ in the last bit).
pub fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    let two = std::hint::black_box(2.0f64);
    let half = std::hint::black_box(0.5f64);
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    (dx.powf(two) + dy.powf(two) + dz.powf(two)).powf(half)
}

/// Scan ids listed in `<dir>/scans.txt`, or, without it, of all `*_connectivity.json` files (sorted).
pub fn list_scans(connectivity_dir: &Path) -> Result<Vec<String>, GraphError> {
    let list = connectivity_dir.join("scans.txt");
    let scans: Vec<String> = if list.is_file() {
        let text = std::fs::read_to_string(&list).map_err(|source| GraphError::Io {
            file: list.clone(),
            source,
        })?;
        let mut seen = std::collections::HashSet::new();
        text.lines()
            .map(str::trim)
            .filter(|s| !s.is_empty() && seen.insert(*s))
            .map(String::from)
            .collect()
    } else {
        let rd = std::fs::read_dir(connectivity_dir).map_err(|source| GraphError::Io {
            file: connectivity_dir.to_path_buf(),
            source,
        })?;
        let mut v = Vec::new();
        for e in rd {
            let e = e.map_err(|source| GraphError::Io {
                file: connectivity_dir.to_path_buf(),
                source,
            })?;
            if let Some(s) = e
                .file_name()
                .to_str()
                .and_then(|n| n.strip_suffix("_connectivity.json"))
            {
                v.push(s.to_string());
            }
        }
        v.sort();
        v
    };
    if scans.is_empty() {
        return Err(GraphError::NoScans {
            dir: connectivity_dir.to_path_buf(),
        });
    }
    Ok(scans)
}

/// Loads every scan of a connectivity directory (see [`list_scans`]) in parallel.
pub fn load_all(connectivity_dir: &Path) -> Result<BTreeMap<String, Arc<ScanGraph>>, GraphError> {
    let scans = list_scans(connectivity_dir)?;
    load_scans(connectivity_dir, &scans)
}

/// Loads the given scans in parallel.
pub fn load_scans<S: AsRef<str> + Sync>(
    connectivity_dir: &Path,
    scans: &[S],
) -> Result<BTreeMap<String, Arc<ScanGraph>>, GraphError> {
    scans
        .par_iter()
        .map(|s| {
            ScanGraph::load_scan(connectivity_dir, s.as_ref())
                .map(|g| (s.as_ref().to_string(), Arc::new(g)))
        })
        .collect()
}
