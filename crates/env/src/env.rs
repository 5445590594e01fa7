//! The batched environment: episodes, agent state, observations, teacher, bookkeeping
//! (`R2RNavBatch` of <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/r2r/env.py>,
//! `DynamicBatch` of ObstructedVLN's `map_nav_src/r2r/dyenv.py` and
//! `map_nav_src_obvln/r2r/dyenv.py`, `AugBatch` of `map_nav_src_obvln/r2r/augenv.py`, all under
//! <https://github.com/honghd16/ObstructedVLN/tree/93a593c/VLN-DUET>).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use obvln_data::features::{FeatureStore, InpaintStore, NUM_VIEWS};
use obvln_graph::{BlockedEdges, DistanceTable, ScanGraph};
use rayon::prelude::*;

use crate::EnvError;
use crate::angles::{
    angle_feature, duet_view_angles, start_view_index, view_elevation, view_heading,
};
use crate::candidates::{ScanCandidates, ScanLayout};
use crate::obs::{CandidateObs, Observation, SeenNode};

/// Which behaviour to reproduce where the released code and the paper differ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fidelity {
    /// As released: training envs (augenv.py) place seen nodes with the axis-swapped formula.
    #[default]
    Reference,
    /// The correct (evaluation-env) formula everywhere.
    Paper,
}

impl std::str::FromStr for Fidelity {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "reference" => Ok(Fidelity::Reference),
            "paper" => Ok(Fidelity::Paper),
            _ => Err(format!(
                "unknown fidelity {s:?} (expected `reference` or `paper`)"
            )),
        }
    }
}

/// Environment settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EnvConfig {
    pub fidelity: Fidelity,
    /// A training env (`AugBatch`) rather than an evaluation env (`DynamicBatch`).
    pub training: bool,
    /// Emit blocked neighbours as seen nodes (ObVLN envs); the +OE baseline env only hides them.
    pub seen_nodes: bool,
    /// Swap in inpainted panoramas at blocked-edge endpoints (`--use_inpaint`).
    pub use_inpaint: bool,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            fidelity: Fidelity::Reference,
            training: false,
            seen_nodes: true,
            use_inpaint: true,
        }
    }
}

/// Distance of a seen node from the current viewpoint (metres).
pub const SEEN_NODE_DISTANCE: f64 = 3.0;

/// Which seen-node position formula an env uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeenFormula {
    /// obvln dyenv.py: `c + d·(cos e·sin h, cos e·cos h, sin e)` (MatterSim convention).
    Eval,
    /// augenv.py: `c + d·(sin e·cos h, sin e·sin h, cos e)` (released training bug).
    Train,
}

impl EnvConfig {
    pub fn seen_formula(&self) -> SeenFormula {
        match (self.fidelity, self.training) {
            (Fidelity::Reference, true) => SeenFormula::Train,
            _ => SeenFormula::Eval,
        }
    }
}

/// Estimated seen-node position (`calculate_new_position` of dyenv.py / augenv.py).
pub fn seen_node_position(
    c: [f64; 3],
    heading: f64,
    elevation: f64,
    formula: SeenFormula,
) -> [f64; 3] {
    let d = SEEN_NODE_DISTANCE;
    match formula {
        SeenFormula::Eval => [
            c[0] + d * elevation.cos() * heading.sin(),
            c[1] + d * elevation.cos() * heading.cos(),
            c[2] + d * elevation.sin(),
        ],
        SeenFormula::Train => [
            c[0] + d * elevation.sin() * heading.cos(),
            c[1] + d * elevation.sin() * heading.sin(),
            c[2] + d * elevation.cos(),
        ],
    }
}

/// One navigation episode (filled by the agent / training code).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Episode {
    /// e.g. `"4332_0"`, or `"4332_0_1_2"` for R2R-UNO copies.
    pub instr_id: String,
    pub scan: String,
    /// `str(path_id)` (inpaint keys use it).
    pub path_id: String,
    /// Annotation heading (radians); snapped at reset.
    pub heading: f64,
    pub instr_encoding: Vec<u32>,
    /// Teacher path (R2R path, or `new_path` for obstructed copies); `path[0]` is the start.
    pub path: Vec<String>,
    /// Ground truth for metrics (`detailed_path` for obstructed copies).
    pub gt_path: Vec<String>,
    pub r2r_path: Vec<String>,
    /// R2R goal (`r2r_path[-1]`).
    pub endpoint: String,
    /// Blocked edges in stored order (empty = unobstructed).
    pub blocked: Vec<[String; 2]>,
}

/// One scan: graph, MatterSim layout and candidate cache.
#[derive(Debug)]
pub struct Scene {
    pub graph: Arc<ScanGraph>,
    pub layout: ScanLayout,
    pub candidates: ScanCandidates,
}

impl Scene {
    pub fn new(graph: Arc<ScanGraph>) -> Self {
        let layout = ScanLayout::from_graph(&graph);
        let candidates = ScanCandidates::build(&layout);
        Self {
            graph,
            layout,
            candidates,
        }
    }
}

/// All scans the envs may visit (shared by train and eval envs).
#[derive(Debug, Default)]
pub struct World {
    scenes: BTreeMap<String, Arc<Scene>>,
}

impl World {
    /// Builds scenes (candidate caches) for the given graphs, in parallel.
    pub fn from_graphs(graphs: &BTreeMap<String, Arc<ScanGraph>>) -> Self {
        let scenes = graphs
            .par_iter()
            .map(|(s, g)| (s.clone(), Arc::new(Scene::new(g.clone()))))
            .collect();
        Self { scenes }
    }

    /// Loads every scan of a connectivity directory.
    pub fn load(connectivity_dir: &Path) -> Result<Self, EnvError> {
        Ok(Self::from_graphs(&obvln_graph::load_all(connectivity_dir)?))
    }

    /// Loads the given scans only.
    pub fn load_scans<S: AsRef<str> + Sync>(
        connectivity_dir: &Path,
        scans: &[S],
    ) -> Result<Self, EnvError> {
        Ok(Self::from_graphs(&obvln_graph::load_scans(
            connectivity_dir,
            scans,
        )?))
    }

    pub fn scene(&self, scan: &str) -> Result<&Arc<Scene>, EnvError> {
        self.scenes
            .get(scan)
            .ok_or_else(|| EnvError::UnknownScan(scan.to_string()))
    }

    pub fn scenes(&self) -> &BTreeMap<String, Arc<Scene>> {
        &self.scenes
    }

    /// Whether `nodes` is a walk on the episode's obstructed graph: every consecutive pair is an
    /// edge of its scan that the episode does not block (an unknown scan or node is no walk).
    pub fn is_walk(&self, ep: &Episode, nodes: &[String]) -> bool {
        let Ok(scene) = self.scene(&ep.scan) else {
            return false;
        };
        let g = &scene.graph;
        nodes.windows(2).all(|w| {
            let (Some(a), Some(b)) = (g.index(&w[0]), g.index(&w[1])) else {
                return false;
            };
            let blocked = ep
                .blocked
                .iter()
                .any(|[x, y]| (x == &w[0] && y == &w[1]) || (x == &w[1] && y == &w[0]));
            g.has_edge(a, b) && !blocked
        })
    }
}

struct Slot {
    episode: Episode,
    scene: Arc<Scene>,
    /// Blocked edges as indices, stored order.
    blocked_pairs: Vec<(usize, usize)>,
    blocked: BlockedEdges,
    distances: Arc<DistanceTable>,
    goal: usize,
    at: usize,
    view_index: usize,
    trajectory: Vec<usize>,
}

/// A batch of episodes in one environment (DUET `R2RNavBatch` / ObVLN `DynamicBatch`, `AugBatch`).
pub struct NavEnv {
    world: Arc<World>,
    features: Arc<dyn FeatureStore>,
    inpaint: Option<Arc<dyn InpaintStore>>,
    config: EnvConfig,
    slots: Vec<Slot>,
}

impl NavEnv {
    pub fn new(
        world: Arc<World>,
        features: Arc<dyn FeatureStore>,
        inpaint: Option<Arc<dyn InpaintStore>>,
        config: EnvConfig,
    ) -> Self {
        Self {
            world,
            features,
            inpaint,
            config,
            slots: Vec::new(),
        }
    }

    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    pub fn world(&self) -> &Arc<World> {
        &self.world
    }

    /// Number of episodes in the current batch.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Starts `episodes`: each at `path[0]` facing the snapped annotation heading (elevation 0),
    /// with its blocked graph's distance table; returns the first observations.
    pub fn reset(&mut self, episodes: Vec<Episode>) -> Result<Vec<Observation>, EnvError> {
        let slots = episodes
            .into_par_iter()
            .map(|ep| self.make_slot(ep))
            .collect::<Result<Vec<_>, _>>()?;
        self.slots = slots;
        self.observations()
    }

    fn make_slot(&self, episode: Episode) -> Result<Slot, EnvError> {
        let scene = self.world.scene(&episode.scan)?.clone();
        let g = &scene.graph;
        let idx = |vp: &str| {
            g.index(vp).ok_or_else(|| EnvError::UnknownViewpoint {
                scan: episode.scan.clone(),
                viewpoint: vp.to_string(),
            })
        };
        let start = episode
            .path
            .first()
            .ok_or_else(|| EnvError::EmptyPath(episode.instr_id.clone()))
            .and_then(|s| idx(s))?;
        let goal = idx(&episode.endpoint)?;
        let blocked_pairs = episode
            .blocked
            .iter()
            .map(|[a, b]| Ok((idx(a)?, idx(b)?)))
            .collect::<Result<Vec<_>, EnvError>>()?;
        let blocked = BlockedEdges::from_pairs(blocked_pairs.iter().copied());
        let distances = g.distances(&blocked);
        let view_index = start_view_index(episode.heading);
        Ok(Slot {
            episode,
            scene,
            blocked_pairs,
            blocked,
            distances,
            goal,
            at: start,
            view_index,
            trajectory: vec![start],
        })
    }

    fn slot(&self, i: usize) -> Result<&Slot, EnvError> {
        self.slots.get(i).ok_or(EnvError::BadSlot {
            index: i,
            len: self.slots.len(),
        })
    }

    fn slot_mut(&mut self, i: usize) -> Result<&mut Slot, EnvError> {
        let len = self.slots.len();
        self.slots
            .get_mut(i)
            .ok_or(EnvError::BadSlot { index: i, len })
    }

    pub fn episode(&self, i: usize) -> Result<&Episode, EnvError> {
        Ok(&self.slot(i)?.episode)
    }

    /// Observations of the whole batch (parallel over items).
    pub fn observations(&self) -> Result<Vec<Observation>, EnvError> {
        (0..self.slots.len())
            .into_par_iter()
            .map(|i| self.observation(i))
            .collect()
    }

    /// Observation of item `i` (DUET `_get_obs`, ObVLN `make_candidate` with seen nodes).
    pub fn observation(&self, i: usize) -> Result<Observation, EnvError> {
        let s = self.slot(i)?;
        let scene = &s.scene;
        let scan = s.episode.scan.as_str();
        let c = s.at;
        let cur_id = scene.layout.ids[c].as_str();
        let (features, inpainted) = self.features_at(s)?;
        let base = s.view_index;
        let mut candidates = Vec::new();
        let mut seen_nodes = Vec::new();
        let pos = scene.layout.positions[c];
        let here = [pos[0] as f64, pos[1] as f64, pos[2] as f64];
        for cand in scene.candidates.of(c) {
            if s.blocked.contains(c, cand.viewpoint) {
                if self.config.seen_nodes {
                    let (vh, ve) = (view_heading(cand.point_id), view_elevation(cand.point_id));
                    let (h, e) = (vh - view_heading(base), ve - view_elevation(base));
                    seen_nodes.push(SeenNode {
                        id: format!("seen_node_{cur_id}_{}", cand.idx),
                        real_viewpoint: scene.layout.ids[cand.viewpoint].clone(),
                        real_index: cand.viewpoint,
                        point_id: cand.point_id,
                        heading: h,
                        elevation: e,
                        normalized_heading: vh,
                        normalized_elevation: ve,
                        angle: angle_feature(h, e),
                        position: seen_node_position(here, vh, ve, self.config.seen_formula()),
                        real_position: cand.position,
                        idx: cand.idx,
                    });
                }
                continue;
            }
            let (h, e) = cand.relative_to(base);
            let (hh, he) = cand.relative_to_hamt(base);
            candidates.push(CandidateObs {
                viewpoint: scene.layout.ids[cand.viewpoint].clone(),
                viewpoint_index: cand.viewpoint,
                point_id: cand.point_id,
                heading: h,
                elevation: e,
                normalized_heading: cand.normalized_heading,
                normalized_elevation: cand.normalized_elevation,
                angle: angle_feature(h, e),
                hamt_angle: angle_feature(hh, he),
                position: cand.position,
                distance: cand.distance,
                angle_distance: cand.angle_distance,
                idx: cand.idx,
            });
        }
        Ok(Observation {
            scan: scan.to_string(),
            viewpoint: cur_id.to_string(),
            viewpoint_index: c,
            view_index: base,
            heading: view_heading(base),
            elevation: view_elevation(base),
            position: pos,
            feature_dim: self.features.dim(),
            features,
            inpainted,
            view_angles: duet_view_angles(base),
            candidates,
            seen_nodes,
            distance_to_goal: s.distances.distance(c, s.goal),
        })
    }

    /// `getStates`: with `use_inpaint`, the first stored blocked edge having the current node at
    /// either end selects the inpainted key (current, other end); a missing key falls back to the
    /// normal features (the released code raises a KeyError there).
    fn features_at(
        &self,
        s: &Slot,
    ) -> Result<(obvln_data::features::ViewFeatures, bool), EnvError> {
        let scan = s.episode.scan.as_str();
        let ids = &s.scene.layout.ids;
        if self.config.use_inpaint
            && let Some(store) = &self.inpaint
            && let Some(&(a, b)) = s
                .blocked_pairs
                .iter()
                .find(|&&(a, b)| a == s.at || b == s.at)
        {
            let other = if a == s.at { b } else { a };
            if let Some(f) = store.inpainted(scan, &s.episode.path_id, &ids[s.at], &ids[other])? {
                check_len(&f, store.dim(), scan, &ids[s.at])?;
                return Ok((f, true));
            }
            tracing::debug!(scan, here = %ids[s.at], other = %ids[other], "inpainted key missing; normal features");
        }
        let f = self.features.views(scan, &ids[s.at])?;
        check_len(&f, self.features.dim(), scan, &ids[s.at])?;
        Ok((f, false))
    }

    /// Places item `i` at `viewpoint` facing `view_index` without recording anything
    /// (MatterSim `newEpisode`).
    pub fn teleport(
        &mut self,
        i: usize,
        viewpoint: &str,
        view_index: usize,
    ) -> Result<(), EnvError> {
        if view_index >= NUM_VIEWS {
            return Err(EnvError::BadView(view_index));
        }
        let s = self.slot_mut(i)?;
        let at = s
            .scene
            .graph
            .index(viewpoint)
            .ok_or_else(|| EnvError::UnknownViewpoint {
                scan: s.episode.scan.clone(),
                viewpoint: viewpoint.to_string(),
            })?;
        s.at = at;
        s.view_index = view_index;
        Ok(())
    }

    /// DUET `make_equiv_action`: appends `path` (the nodes after the current one, ending at the
    /// target) to the trajectory and re-places the agent at the last node facing the view in which
    /// the previous node saw it (`scanvp_cands[prev][target]`).
    pub fn move_along(&mut self, i: usize, path: &[String]) -> Result<(), EnvError> {
        let s = self.slot(i)?;
        let Some(last) = path.last() else {
            return Ok(());
        };
        let g = &s.scene.graph;
        let scan = &s.episode.scan;
        let idx = |vp: &str| {
            g.index(vp).ok_or_else(|| EnvError::UnknownViewpoint {
                scan: scan.clone(),
                viewpoint: vp.to_string(),
            })
        };
        let nodes = path.iter().map(|v| idx(v)).collect::<Result<Vec<_>, _>>()?;
        let target = idx(last)?;
        let prev = if nodes.len() >= 2 {
            nodes[nodes.len() - 2]
        } else {
            s.at
        };
        let view = s
            .scene
            .candidates
            .view_towards(prev, target)
            .ok_or_else(|| EnvError::NotACandidate {
                scan: scan.clone(),
                from: g.id(prev).to_string(),
                to: last.clone(),
            })?;
        let s = self.slot_mut(i)?;
        s.trajectory.extend(nodes);
        s.at = target;
        s.view_index = view;
        Ok(())
    }

    /// Appends `path` to the trajectory without moving the agent (DUET's stop-node back-off).
    pub fn record(&mut self, i: usize, path: &[String]) -> Result<(), EnvError> {
        let s = self.slot(i)?;
        let g = &s.scene.graph;
        let nodes = path
            .iter()
            .map(|v| {
                g.index(v).ok_or_else(|| EnvError::UnknownViewpoint {
                    scan: s.episode.scan.clone(),
                    viewpoint: v.clone(),
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        self.slot_mut(i)?.trajectory.extend(nodes);
        Ok(())
    }

    /// The scene (graph, layout, candidate cache) of item `i`.
    pub fn scene(&self, i: usize) -> Result<&Arc<Scene>, EnvError> {
        Ok(&self.slot(i)?.scene)
    }

    /// The blocked edges of item `i` (canonical index pairs).
    pub fn blocked(&self, i: usize) -> Result<&BlockedEdges, EnvError> {
        Ok(&self.slot(i)?.blocked)
    }

    /// The trajectory of item `i` as viewpoint indices.
    pub fn trajectory_indices(&self, i: usize) -> Result<&[usize], EnvError> {
        Ok(&self.slot(i)?.trajectory)
    }

    /// Current viewpoint id and view index of item `i`.
    pub fn state(&self, i: usize) -> Result<(&str, usize), EnvError> {
        let s = self.slot(i)?;
        Ok((s.scene.layout.ids[s.at].as_str(), s.view_index))
    }

    /// Shortest distance between two viewpoints on item `i`'s current (possibly obstructed) graph;
    /// `f64::INFINITY` if unreachable.
    pub fn distance(&self, i: usize, a: &str, b: &str) -> Result<f64, EnvError> {
        let s = self.slot(i)?;
        let (a, b) = (self.index_in(s, a)?, self.index_in(s, b)?);
        Ok(s.distances.distance(a, b))
    }

    /// The distance table of item `i`'s current graph (index-based).
    pub fn distance_table(&self, i: usize) -> Result<&Arc<DistanceTable>, EnvError> {
        Ok(&self.slot(i)?.distances)
    }

    /// First hop of the shortest path from the current node towards `goal` on the current graph
    /// (`None` at the goal or when unreachable).
    pub fn teacher_next_hop(&self, i: usize, goal: &str) -> Result<Option<String>, EnvError> {
        let s = self.slot(i)?;
        let goal = self.index_in(s, goal)?;
        if goal == s.at {
            return Ok(None);
        }
        let path = s.distances.path(s.at, goal);
        let next = path.iter().copied().find(|&v| v != s.at);
        Ok(next.map(|v| s.scene.layout.ids[v].clone()))
    }

    /// The trajectory so far (start included, every teleported-through node included).
    pub fn trajectory(&self, i: usize) -> Result<Vec<String>, EnvError> {
        let s = self.slot(i)?;
        Ok(s.trajectory
            .iter()
            .map(|&v| s.scene.layout.ids[v].clone())
            .collect())
    }

    /// Trajectory length on the current graph: Σ shortest distance of consecutive nodes (what the
    /// metrics call `trajectory_lengths`).
    pub fn path_length(&self, i: usize) -> Result<f64, EnvError> {
        let s = self.slot(i)?;
        Ok(s.trajectory
            .windows(2)
            .map(|w| s.distances.distance(w[0], w[1]))
            .sum())
    }

    /// `pointId` of `to` as a candidate of `from` in `scan` (DUET `scanvp_cands`).
    pub fn candidate_view(
        &self,
        scan: &str,
        from: &str,
        to: &str,
    ) -> Result<Option<usize>, EnvError> {
        let scene = self.world.scene(scan)?;
        let (Some(a), Some(b)) = (scene.graph.index(from), scene.graph.index(to)) else {
            return Ok(None);
        };
        Ok(scene.candidates.view_towards(a, b))
    }

    fn index_in(&self, s: &Slot, vp: &str) -> Result<usize, EnvError> {
        s.scene
            .graph
            .index(vp)
            .ok_or_else(|| EnvError::UnknownViewpoint {
                scan: s.episode.scan.clone(),
                viewpoint: vp.to_string(),
            })
    }
}

fn check_len(f: &[f32], dim: usize, scan: &str, vp: &str) -> Result<(), EnvError> {
    if f.len() != NUM_VIEWS * dim {
        return Err(EnvError::FeatureShape {
            scan: scan.to_string(),
            viewpoint: vp.to_string(),
            len: f.len(),
            dim,
        });
    }
    Ok(())
}
