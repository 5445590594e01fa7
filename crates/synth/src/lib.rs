//! The synthetic world: procedural buildings in the Matterport connectivity format, object-based
//! view features, templated R2R instructions a policy can follow, R2R-UNO block sets and
//! inpainted features — the embedded default data root for demos and tests.
//!
//! [`generate`] writes a data root with the layout the real-data loaders read (see
//! [`output`]); [`World::build`] gives the same world in memory (embedding tables, what each view
//! sees) for tests. Everything is a deterministic function of [`SynthConfig`].

pub mod output;
pub mod paths;
pub mod rng;
pub mod tok;
mod uno;
pub mod vocab;
pub mod world;

use std::path::PathBuf;

use rand::Rng;

pub use output::{SynthSummary, generate};
pub use world::{Building, Concept, heading_elevation, view_index};

/// Version string recorded in `manifest.json`; bump when the output for a seed changes.
pub const GENERATOR_VERSION: &str = "obvln-synth 1";

/// Number of discrete views per panorama.
pub const NUM_VIEWS: usize = 36;

/// Weight of the per-view direction code in a view feature.
pub const DIRECTION_WEIGHT: f32 = 0.25;

/// What to generate.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct SynthConfig {
    pub seed: u64,
    /// Buildings in all (the last `val_unseen_buildings` are held out for val_unseen).
    pub buildings: usize,
    pub val_unseen_buildings: usize,
    /// Train paths per seen building.
    pub paths_per_building: usize,
    pub val_seen_paths_per_building: usize,
    pub val_unseen_paths_per_building: usize,
    /// Feature dimension per view (768 like the ViT-B/16 features).
    pub dim: usize,
    /// Norm of the Gaussian noise vector added to every view feature.
    pub noise: f64,
    /// Generate R2R-UNO block sets and inpainted features.
    pub obstructions: bool,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            seed: 0,
            buildings: 12,
            val_unseen_buildings: 3,
            paths_per_building: 8,
            val_seen_paths_per_building: 2,
            val_unseen_paths_per_building: 6,
            dim: 768,
            noise: 0.1,
            obstructions: true,
        }
    }
}

impl SynthConfig {
    /// A small world for unit tests (dim 64, few paths).
    pub fn tiny(seed: u64) -> Self {
        SynthConfig {
            seed,
            dim: 64,
            ..SynthConfig::default()
        }
    }

    /// The world of `cargo xtask demo`: 24 buildings (4 held out), dim 64, about 380 train paths
    /// and 150 val_unseen instructions, so that the demo's numbers are not a handful of episodes.
    pub fn demo(seed: u64) -> Self {
        SynthConfig {
            seed,
            buildings: 24,
            val_unseen_buildings: 4,
            paths_per_building: 20,
            val_seen_paths_per_building: 3,
            val_unseen_paths_per_building: 12,
            dim: 64,
            ..SynthConfig::default()
        }
    }

    /// A world small enough for tests on flex: 3 buildings (1 held out), dim 16, 4 train paths,
    /// 1 val_seen and 2 val_unseen paths per building.
    pub fn small(seed: u64) -> Self {
        SynthConfig {
            seed,
            buildings: 3,
            val_unseen_buildings: 1,
            paths_per_building: 4,
            val_seen_paths_per_building: 1,
            val_unseen_paths_per_building: 2,
            dim: 16,
            ..SynthConfig::default()
        }
    }

    fn validate(&self) -> Result<(), SynthError> {
        let bad = |problem: String| Err(SynthError::Config { problem });
        if self.buildings == 0 {
            return bad("buildings must be at least 1".into());
        }
        if self.val_unseen_buildings >= self.buildings {
            return bad(format!(
                "val_unseen_buildings ({}) must be smaller than buildings ({})",
                self.val_unseen_buildings, self.buildings
            ));
        }
        if self.dim == 0 {
            return bad("dim must be at least 1".into());
        }
        if !(self.noise.is_finite() && self.noise >= 0.0) {
            return bad(format!(
                "noise must be finite and non-negative, got {}",
                self.noise
            ));
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("invalid synthetic-world config: {problem}")]
    Config { problem: String },
    #[error("{path}: {problem}")]
    Output { path: PathBuf, problem: String },
    #[error(transparent)]
    Io(#[from] obvln_io::IoError),
}

/// Split of an episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
pub enum Split {
    Train,
    ValSeen,
    ValUnseen,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::ValSeen, Split::ValUnseen];

    /// Name as in `R2R_<name>.json`.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::ValSeen => "val_seen",
            Split::ValUnseen => "val_unseen",
        }
    }
}

/// One R2R path with its three instructions.
#[derive(Clone, Debug)]
pub struct Episode {
    pub split: Split,
    pub building: usize,
    pub path_id: u64,
    /// Viewpoint indices into the building.
    pub path: Vec<usize>,
    pub heading: f64,
    /// Path length rounded to 2 decimals, as in R2R.
    pub distance: f64,
    pub instructions: Vec<String>,
}

/// Fixed random unit embeddings of every concept and every view direction.
#[derive(Clone, Debug)]
pub struct Embeddings {
    pub dim: usize,
    /// One per [`vocab::OBJECTS`] entry.
    pub objects: Vec<Vec<f32>>,
    /// One per [`vocab::ROOM_TYPES`] entry.
    pub rooms: Vec<Vec<f32>>,
    /// One per view index 0..36.
    pub directions: Vec<Vec<f32>>,
}

impl Embeddings {
    fn new(seed: u64, dim: usize) -> Self {
        let mut r = rng::stream(seed, "embeddings", 0, 0);
        let mut table = |n: usize| {
            (0..n)
                .map(|_| rng::unit_vector(&mut r, dim))
                .collect::<Vec<_>>()
        };
        let objects = table(vocab::OBJECTS.len());
        let rooms = table(vocab::ROOM_TYPES.len());
        let directions = table(NUM_VIEWS);
        Embeddings {
            dim,
            objects,
            rooms,
            directions,
        }
    }

    /// The embedding of a concept.
    pub fn concept(&self, c: Concept) -> &[f32] {
        match c {
            Concept::Object(k) => &self.objects[k],
            Concept::Room(k) => &self.rooms[k],
        }
    }
}

/// The whole synthetic world in memory.
#[derive(Clone, Debug)]
pub struct World {
    pub config: SynthConfig,
    pub buildings: Vec<Building>,
    pub embeddings: Embeddings,
    /// `concepts[b][v][ix]`: what view `ix` of viewpoint `v` of building `b` sees, with weights.
    pub concepts: Vec<Vec<paths::ViewConcepts>>,
    pub episodes: Vec<Episode>,
}

impl World {
    /// Builds the world for `config` (no I/O).
    pub fn build(config: &SynthConfig) -> Result<World, SynthError> {
        config.validate()?;
        let seed = config.seed;
        let mut buildings: Vec<Building> = Vec::with_capacity(config.buildings);
        for i in 0..config.buildings {
            let taken: Vec<String> = buildings.iter().map(|b| b.scan.clone()).collect();
            buildings.push(world::generate_building(seed, i, &taken));
        }
        let concepts: Vec<Vec<paths::ViewConcepts>> = buildings
            .iter()
            .map(|b| {
                (0..b.viewpoints.len())
                    .map(|v| (0..NUM_VIEWS).map(|ix| b.view_concepts(v, ix)).collect())
                    .collect()
            })
            .collect();
        let first_unseen = config.buildings - config.val_unseen_buildings;
        let mut episodes = Vec::new();
        let mut next_id = 1u64;
        for (bi, b) in buildings.iter().enumerate() {
            let mut r = rng::stream(seed, "paths", bi as u64, 0);
            let mut candidates = paths::candidate_paths(b, &mut r);
            candidates.retain(|p| paths::describable(b, &concepts[bi], p));
            let quota: Vec<(Split, usize)> = if bi < first_unseen {
                vec![
                    (Split::Train, config.paths_per_building),
                    (Split::ValSeen, config.val_seen_paths_per_building),
                ]
            } else {
                vec![(Split::ValUnseen, config.val_unseen_paths_per_building)]
            };
            let wanted: usize = quota.iter().map(|q| q.1).sum();
            if candidates.len() < wanted {
                tracing::warn!(scan = %b.scan, found = candidates.len(), wanted, "fewer R2R-like paths than asked for");
            }
            let mut it = candidates.into_iter();
            for (split, n) in quota {
                for path in it.by_ref().take(n) {
                    let mut ir = rng::stream(seed, "instructions", bi as u64, next_id);
                    let heading =
                        (r.random::<f64>() * std::f64::consts::TAU * 1000.0).floor() / 1000.0;
                    let instructions = (0..3)
                        .map(|_| paths::instruction(b, &concepts[bi], &path, &mut ir))
                        .collect();
                    let distance = (paths::path_length(b, &path) * 100.0).round() / 100.0;
                    episodes.push(Episode {
                        split,
                        building: bi,
                        path_id: next_id,
                        path,
                        heading,
                        distance,
                        instructions,
                    });
                    next_id += 1;
                }
            }
        }
        let embeddings = Embeddings::new(seed, config.dim);
        Ok(World {
            config: config.clone(),
            buildings,
            embeddings,
            concepts,
            episodes,
        })
    }

    /// Index of a building by scan id.
    pub fn building_index(&self, scan: &str) -> Option<usize> {
        self.buildings.iter().position(|b| b.scan == scan)
    }

    /// What view `ix` of `(scan, viewpoint)` sees (concept, weight); `None` for unknown ids.
    pub fn visible(&self, scan: &str, viewpoint: &str, ix: usize) -> Option<&[(Concept, f64)]> {
        let b = self.building_index(scan)?;
        let v = self.buildings[b].viewpoint_index(viewpoint)?;
        self.concepts[b][v].get(ix).map(Vec::as_slice)
    }

    fn compose(&self, out: &mut [f32], ix: usize, terms: &[(Concept, f64)]) {
        for (c, w) in terms {
            let e = self.embeddings.concept(*c);
            let w = *w as f32;
            for (o, x) in out.iter_mut().zip(e) {
                *o += w * x;
            }
        }
        for (o, x) in out.iter_mut().zip(&self.embeddings.directions[ix]) {
            *o += DIRECTION_WEIGHT * x;
        }
    }

    fn noise(&self, b: usize, v: usize) -> Vec<f32> {
        let dim = self.config.dim;
        let sigma = self.config.noise / (dim as f64).sqrt();
        let mut r = rng::stream(self.config.seed, "noise", b as u64, v as u64);
        let mut out = vec![0.0; NUM_VIEWS * dim];
        rng::fill_normal(&mut r, &mut out, sigma);
        out
    }

    /// The 36 × dim features of viewpoint `v` of building `b` (row-major, view order).
    pub fn view_features(&self, b: usize, v: usize) -> Vec<f32> {
        let dim = self.config.dim;
        let mut f = self.noise(b, v);
        for ix in 0..NUM_VIEWS {
            self.compose(
                &mut f[ix * dim..(ix + 1) * dim],
                ix,
                &self.concepts[b][v][ix],
            );
        }
        f
    }

    /// The obstruction object placed on the blocked edge `{here, other}` of path `path_id`.
    pub fn obstacle(&self, b: usize, path_id: u64, here: usize, other: usize) -> usize {
        let (lo, hi) = (here.min(other) as u64, here.max(other) as u64);
        let mut r = rng::stream(
            self.config.seed,
            "obstacle",
            b as u64,
            path_id ^ (lo << 20) ^ (hi << 40),
        );
        let name = vocab::OBSTACLES[r.random_range(0..vocab::OBSTACLES.len())];
        vocab::object_index(name).unwrap_or(0)
    }

    /// Inpainted 36 views at `here` with the edge towards `other` blocked: the obstruction object
    /// stands 1 m from `here` along the edge, 0.6 m above the floor; the views that see it mix in
    /// its embedding and lose part of the objects behind it ([`Building::view_concepts_with`]).
    pub fn inpainted_features(
        &self,
        b: usize,
        path_id: u64,
        here: usize,
        other: usize,
    ) -> Vec<f32> {
        let dim = self.config.dim;
        let bld = &self.buildings[b];
        let kind = self.obstacle(b, path_id, here, other);
        let pos = bld.point_towards(here, other, 1.0, 0.6);
        let mut f = self.noise(b, here);
        for ix in 0..NUM_VIEWS {
            let terms = bld.view_concepts_with(here, ix, Some((kind, pos)));
            self.compose(&mut f[ix * dim..(ix + 1) * dim], ix, &terms);
        }
        f
    }

    /// Edges of `path` whose removal keeps their endpoints connected (step00_block_edge.py).
    pub fn blockable_edges(&self, b: usize, path: &[usize]) -> Vec<(usize, usize)> {
        let bld = &self.buildings[b];
        path.windows(2)
            .filter(|w| {
                let (a, z) = (w[0], w[1]);
                let mut seen = vec![false; bld.viewpoints.len()];
                let mut stack = vec![a];
                seen[a] = true;
                while let Some(u) = stack.pop() {
                    for &v in &bld.neighbors[u] {
                        if (u == a && v == z) || (u == z && v == a) || seen[v] {
                            continue;
                        }
                        seen[v] = true;
                        stack.push(v);
                    }
                }
                seen[z]
            })
            .map(|w| (w[0], w[1]))
            .collect()
    }
}
