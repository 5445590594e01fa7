//! Procedural buildings: rooms on a grid (optionally around a corridor), doors, viewpoints,
//! navigable edges, objects, and what each of the 36 discrete views sees.

use std::collections::BTreeMap;
use std::f64::consts::{PI, TAU};

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::rng;
use crate::vocab::{self, DOOR, HALLWAY, OBJECTS, ROOM_TYPES};

/// Horizontal half field of view of a discrete view (MatterSim camera 640×480, vfov 60°).
pub const HALF_HFOV: f64 = 40.0 * PI / 180.0;
/// Vertical half field of view.
pub const HALF_VFOV: f64 = 30.0 * PI / 180.0;
/// Camera height above the floor (m), before per-viewpoint jitter.
pub const CAMERA_HEIGHT: f64 = 1.5;
const STEP: f64 = PI / 6.0;
const WALL_MARGIN: f64 = 0.7;
const DOOR_HALF_WIDTH: f64 = 0.45;

/// Something a view can see: an object type or a room type (indices into the vocab tables).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Concept {
    Object(usize),
    Room(usize),
}

impl Concept {
    /// The words naming this concept.
    pub fn name(self) -> &'static str {
        match self {
            Concept::Object(k) => OBJECTS[k],
            Concept::Room(k) => ROOM_TYPES[k],
        }
    }
}

/// An axis-aligned room in building-local coordinates.
#[derive(Clone, Debug)]
pub struct Room {
    /// Index into [`ROOM_TYPES`].
    pub kind: usize,
    /// `[x0, y0, x1, y1]` in local metres.
    pub rect: [f64; 4],
}

/// A door opening in the wall shared by two rooms; a viewpoint stands in it.
#[derive(Clone, Debug)]
pub struct Door {
    pub rooms: [usize; 2],
    pub centre: [f64; 2],
    /// Unit vector along the wall.
    pub tangent: [f64; 2],
    /// Unit normal pointing from `rooms[0]` into `rooms[1]`.
    pub normal: [f64; 2],
    pub viewpoint: usize,
}

#[derive(Clone, Debug)]
pub struct Viewpoint {
    /// 32 hex characters, like Matterport panorama ids.
    pub id: String,
    pub local: [f64; 2],
    /// World position of the camera (x, y, z), z up.
    pub position: [f64; 3],
    /// Camera yaw of the pose (heading of its forward axis), radians.
    pub yaw: f64,
    /// Camera height above the floor.
    pub height: f64,
    /// Rooms the viewpoint belongs to (two for a viewpoint in a door).
    pub rooms: Vec<usize>,
    pub door: Option<usize>,
}

#[derive(Clone, Debug)]
pub struct Object {
    /// Index into [`OBJECTS`].
    pub kind: usize,
    pub local: [f64; 2],
    pub position: [f64; 3],
    pub rooms: Vec<usize>,
}

/// One procedural building (one "scan").
#[derive(Clone, Debug)]
pub struct Building {
    pub scan: String,
    pub rooms: Vec<Room>,
    pub doors: Vec<Door>,
    pub viewpoints: Vec<Viewpoint>,
    pub objects: Vec<Object>,
    /// Sorted neighbour lists (undirected, symmetric).
    pub neighbors: Vec<Vec<usize>>,
    pub rotation: f64,
    pub offset: [f64; 2],
    pub floor_z: f64,
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn segments_cross(p: [f64; 2], q: [f64; 2], a: [f64; 2], b: [f64; 2]) -> bool {
    let r = sub(q, p);
    let s = sub(b, a);
    let den = cross(r, s);
    if den.abs() < 1e-12 {
        return false;
    }
    let t = cross(sub(a, p), s) / den;
    let u = cross(sub(a, p), r) / den;
    (0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u)
}

/// Wraps an angle into (−π, π].
pub fn wrap(a: f64) -> f64 {
    let mut x = a.rem_euclid(TAU);
    if x > PI {
        x -= TAU;
    }
    x
}

/// MatterSim heading (0 = +y, clockwise towards +x) and elevation from `a` to `b`: the graph
/// crate's implementation, so synthetic and real candidates use the same angle math.
pub use obvln_graph::heading_elevation;

/// The discrete view (`k + 12 r`) a target at (heading, elevation) falls in — the closed form of
/// the `pointId` that `R2RNavBatch.make_candidate` of
/// <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/r2r/env.py> picks.
pub fn view_index(heading: f64, elevation: f64) -> usize {
    let k = ((heading / STEP).round() as i64).rem_euclid(12) as usize;
    let deg15 = 15.0 * PI / 180.0;
    let r = if elevation < -deg15 {
        0
    } else if elevation > deg15 {
        2
    } else {
        1
    };
    k + 12 * r
}

/// Centre heading and elevation of view `ix`.
pub fn view_centre(ix: usize) -> (f64, f64) {
    ((ix % 12) as f64 * STEP, ((ix / 12) as f64 - 1.0) * STEP)
}

/// Angular width (radians) of the Gaussian saliency profile of a view.
pub const SALIENCY_WIDTH: f64 = 25.0 * PI / 180.0;

/// How strongly view `ix` sees a target at (heading, elevation): exp(−(Δh² + Δe²)/w²) with
/// w = 25° (1 at the view centre, 0.24 one view step away), `None` outside the field of view.
pub fn view_falloff(ix: usize, heading: f64, elevation: f64) -> Option<f64> {
    let (h, e) = view_centre(ix);
    let dh = wrap(heading - h).abs();
    let de = (elevation - e).abs();
    (dh <= HALF_HFOV && de <= HALF_VFOV)
        .then(|| (-(dh * dh + de * de) / (SALIENCY_WIDTH * SALIENCY_WIDTH)).exp())
}

fn round_to(x: f64, decimals: i32) -> f64 {
    let m = 10f64.powi(decimals);
    (x * m).round() / m
}

impl Building {
    /// Local (x, y) → world (x, y).
    fn to_world(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.rotation.sin_cos();
        [
            c * p[0] - s * p[1] + self.offset[0],
            s * p[0] + c * p[1] + self.offset[1],
        ]
    }

    /// Line of sight between two local points in the given rooms: same room, or through a door
    /// opening between the two rooms.
    pub fn sees(&self, p: [f64; 2], rp: &[usize], q: [f64; 2], rq: &[usize]) -> bool {
        if rp.iter().any(|r| rq.contains(r)) {
            return true;
        }
        self.doors.iter().any(|d| {
            let joins = (rp.contains(&d.rooms[0]) && rq.contains(&d.rooms[1]))
                || (rp.contains(&d.rooms[1]) && rq.contains(&d.rooms[0]));
            joins && {
                let a = [
                    d.centre[0] - DOOR_HALF_WIDTH * d.tangent[0],
                    d.centre[1] - DOOR_HALF_WIDTH * d.tangent[1],
                ];
                let b = [
                    d.centre[0] + DOOR_HALF_WIDTH * d.tangent[0],
                    d.centre[1] + DOOR_HALF_WIDTH * d.tangent[1],
                ];
                segments_cross(p, q, a, b)
            }
        })
    }

    /// Index of a viewpoint id.
    pub fn viewpoint_index(&self, id: &str) -> Option<usize> {
        self.viewpoints.iter().position(|v| v.id == id)
    }

    /// Euclidean distance between two viewpoints (the graph's edge weight).
    pub fn distance(&self, a: usize, b: usize) -> f64 {
        let (p, q) = (self.viewpoints[a].position, self.viewpoints[b].position);
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    }

    /// View index at `a` of the candidate `b` (MatterSim pointId, closed form).
    pub fn candidate_view(&self, a: usize, b: usize) -> usize {
        let (h, e) = heading_elevation(self.viewpoints[a].position, self.viewpoints[b].position);
        view_index(h, e)
    }

    /// The concepts view `ix` of viewpoint `v` sees, with weights, sorted by concept.
    ///
    /// Objects: weight falloff / max(distance, 0.7) for every visible object in the view's field
    /// of view. Rooms: 0.5 for the viewpoint's own room in every view, plus the room beyond each
    /// door of that room in the views that see the door; for a viewpoint standing in a door, each
    /// of its two rooms weighs 0.2 + 0.8·exp(−(angle to the room's side / 35°)²).
    pub fn view_concepts(&self, v: usize, ix: usize) -> Vec<(Concept, f64)> {
        self.view_concepts_with(v, ix, None)
    }

    /// As [`Self::view_concepts`], with an optional obstruction object at a world position:
    /// it adds `Object(kind)` with weight 1.2·falloff/max(distance,0.7) and hides the other
    /// objects of the views that see it by 60 % of its falloff.
    pub fn view_concepts_with(
        &self,
        v: usize,
        ix: usize,
        obstacle: Option<(usize, [f64; 3])>,
    ) -> Vec<(Concept, f64)> {
        let vp = &self.viewpoints[v];
        let p = vp.position;
        let mut acc: BTreeMap<Concept, f64> = BTreeMap::new();
        let occlusion = obstacle.and_then(|(_, pos)| {
            let (h, e) = heading_elevation(p, pos);
            view_falloff(ix, h, e).map(|f| (f, pos))
        });
        let keep = 1.0 - 0.6 * occlusion.map_or(0.0, |(f, _)| f);
        for o in &self.objects {
            let d = [
                o.position[0] - p[0],
                o.position[1] - p[1],
                o.position[2] - p[2],
            ];
            let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            if dist < 0.3 || !self.sees(vp.local, &vp.rooms, o.local, &o.rooms) {
                continue;
            }
            let (h, e) = heading_elevation(p, o.position);
            if let Some(f) = view_falloff(ix, h, e) {
                *acc.entry(Concept::Object(o.kind)).or_default() += keep * f / dist.max(0.7);
            }
        }
        if let (Some((kind, pos)), Some((f, _))) = (obstacle, occlusion) {
            let d = [pos[0] - p[0], pos[1] - p[1], pos[2] - p[2]];
            let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            *acc.entry(Concept::Object(kind)).or_default() += 1.2 * f / dist.max(0.7);
        }
        let (hc, _) = view_centre(ix);
        match vp.door {
            None => {
                let own = vp.rooms[0];
                *acc.entry(Concept::Room(self.rooms[own].kind)).or_default() += 0.5;
                for d in &self.doors {
                    let other = if d.rooms[0] == own {
                        d.rooms[1]
                    } else if d.rooms[1] == own {
                        d.rooms[0]
                    } else {
                        continue;
                    };
                    let c = self.to_world(d.centre);
                    let target = [c[0], c[1], self.floor_z + 1.0];
                    let (h, e) = heading_elevation(p, target);
                    if let Some(f) = view_falloff(ix, h, e) {
                        let dist = self.distance_to(v, target);
                        *acc.entry(Concept::Room(self.rooms[other].kind))
                            .or_default() += f * (1.5 / dist).min(1.0);
                    }
                }
            }
            Some(di) => {
                let d = &self.doors[di];
                for (side, &room) in d.rooms.iter().enumerate() {
                    let sign = if side == 1 { 1.0 } else { -1.0 };
                    let n = [sign * d.normal[0], sign * d.normal[1]];
                    let (s, c) = self.rotation.sin_cos();
                    let nw = [c * n[0] - s * n[1], s * n[0] + c * n[1]];
                    let h = nw[0].atan2(nw[1]);
                    let dh = wrap(h - hc) / (1.4 * SALIENCY_WIDTH);
                    *acc.entry(Concept::Room(self.rooms[room].kind)).or_default() +=
                        0.2 + 0.8 * (-dh * dh).exp();
                }
            }
        }
        acc.into_iter().collect()
    }

    fn distance_to(&self, v: usize, t: [f64; 3]) -> f64 {
        let p = self.viewpoints[v].position;
        ((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2) + (p[2] - t[2]).powi(2)).sqrt()
    }

    /// Number of undirected edges.
    pub fn num_edges(&self) -> usize {
        self.neighbors.iter().map(Vec::len).sum::<usize>() / 2
    }

    /// Matterport-style connectivity JSON (array of panoramas).
    pub fn connectivity_json(&self) -> serde_json::Value {
        let n = self.viewpoints.len();
        let items: Vec<serde_json::Value> = (0..n)
            .map(|i| {
                let vp = &self.viewpoints[i];
                let (s, c) = vp.yaw.sin_cos();
                // Columns: camera x = right, y = down, z = forward (horizontal), as in Matterport.
                let pose = [
                    round_to(c, 6),
                    0.0,
                    round_to(s, 6),
                    vp.position[0],
                    round_to(-s, 6),
                    0.0,
                    round_to(c, 6),
                    vp.position[1],
                    0.0,
                    -1.0,
                    0.0,
                    vp.position[2],
                    0.0,
                    0.0,
                    0.0,
                    1.0,
                ];
                let unobstructed: Vec<bool> =
                    (0..n).map(|j| self.neighbors[i].contains(&j)).collect();
                let visible: Vec<bool> = (0..n)
                    .map(|j| {
                        j != i && {
                            let w = &self.viewpoints[j];
                            self.sees(vp.local, &vp.rooms, w.local, &w.rooms)
                        }
                    })
                    .collect();
                serde_json::json!({
                    "image_id": vp.id,
                    "pose": pose,
                    "included": true,
                    "visible": visible,
                    "unobstructed": unobstructed,
                    "height": vp.height,
                })
            })
            .collect();
        serde_json::Value::Array(items)
    }
}

fn axis_points(lo: f64, hi: f64) -> Vec<f64> {
    let len = hi - lo;
    if len < 1.2 {
        return vec![(lo + hi) / 2.0];
    }
    let n = (len / 2.3).ceil() as usize + 1;
    (0..n)
        .map(|i| lo + len * i as f64 / (n - 1) as f64)
        .collect()
}

fn find(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}

/// Generates building `index` of a world with `seed`.
///
/// Everything is drawn from one random stream, step by step in this order (the order is part of
/// the output: reordering the steps changes every world).
pub fn generate_building(seed: u64, index: usize, taken_scans: &[String]) -> Building {
    let mut rng = rng::stream(seed, "building", index as u64, 0);
    let scan = draw_scan_id(&mut rng, taken_scans);
    let layout = lay_out_rooms(&mut rng);
    let rooms = assign_room_kinds(&mut rng, &layout);
    let walls = candidate_door_walls(&rooms);
    let door_walls = choose_door_walls(&mut rng, walls, rooms.len());
    let mut b = place_building(&mut rng, scan, rooms);
    let (room_vps, mut edges) = b.add_grid_viewpoints(&mut rng);
    b.add_door_viewpoints(&mut rng, door_walls, &room_vps, &mut edges);
    b.assign_ids_and_poses(&mut rng);
    b.connect(edges);
    b.add_room_objects(&mut rng);
    b.add_door_objects();
    b
}

/// A fresh 11-character scan id, redrawn until it differs from the `taken` ones.
fn draw_scan_id(rng: &mut ChaCha8Rng, taken: &[String]) -> String {
    let mut scan = rng::scan_id(rng, 11);
    while taken.contains(&scan) {
        scan = rng::scan_id(rng, 11);
    }
    scan
}

/// Room rectangles in local metres, before room kinds are assigned.
struct Layout {
    rects: Vec<[f64; 4]>,
    /// Whether a 2 m corridor spans the building between the two rows.
    corridor: bool,
    /// Total width (x extent) of the building.
    width: f64,
}

/// Layout: two rows of 2–3 rooms (widths 3.2–5.2 m, row depths 3.2–5.0 m), optionally with a
/// full-width 2 m corridor between the rows; rectangles row by row, the corridor after row 0.
fn lay_out_rooms(rng: &mut ChaCha8Rng) -> Layout {
    let cols = rng.random_range(2..=3usize);
    let corridor = rng.random_bool(0.5);
    let widths: Vec<f64> = (0..cols).map(|_| rng::uniform(rng, 3.2, 5.2)).collect();
    let depths: Vec<f64> = (0..2).map(|_| rng::uniform(rng, 3.2, 5.0)).collect();
    let mut xs = vec![0.0];
    for w in &widths {
        xs.push(xs.last().copied().unwrap_or(0.0) + w);
    }
    let mut rects = Vec::new();
    let mut y = 0.0;
    for (r, d) in depths.iter().enumerate() {
        for c in 0..cols {
            rects.push([xs[c], y, xs[c + 1], y + d]);
        }
        y += d;
        if r == 0 && corridor {
            rects.push([0.0, y, xs[cols], y + 2.0]);
            y += 2.0;
        }
    }
    Layout {
        rects,
        corridor,
        width: xs[cols],
    }
}

/// Room kinds: the corridor is a hallway; the other rooms take the room types in a shuffled
/// order (hallway excluded when there is a corridor), cycling if there are more rooms than types.
fn assign_room_kinds(rng: &mut ChaCha8Rng, layout: &Layout) -> Vec<Room> {
    let corridor = layout.corridor;
    let mut kinds: Vec<usize> = (0..ROOM_TYPES.len())
        .filter(|&k| !(corridor && k == HALLWAY))
        .collect();
    rng::shuffle(rng, &mut kinds);
    let mut rooms = Vec::new();
    let mut next_kind = 0;
    for &rect in &layout.rects {
        let is_corridor = corridor
            && rect[2] - rect[0] > layout.width - 1e-9
            && (rect[3] - rect[1] - 2.0).abs() < 1e-9;
        let kind = if is_corridor {
            HALLWAY
        } else {
            next_kind += 1;
            kinds[(next_kind - 1) % kinds.len()]
        };
        rooms.push(Room { kind, rect });
    }
    rooms
}

/// A wall segment shared by rooms `rooms[0]` and `rooms[1]`, long enough for a door.
#[derive(Clone, Copy, Debug)]
struct Wall {
    rooms: [usize; 2],
    start: [f64; 2],
    end: [f64; 2],
    /// Unit normal pointing from `rooms[0]` into `rooms[1]`.
    normal: [f64; 2],
}

/// Candidate doors: every wall shared by two rooms over at least 1.6 m, for room pairs `i < j`
/// in order (vertical walls of a pair before horizontal ones). Draws nothing.
fn candidate_door_walls(rooms: &[Room]) -> Vec<Wall> {
    let mut walls = Vec::new();
    for i in 0..rooms.len() {
        for j in i + 1..rooms.len() {
            let (a, b) = (rooms[i].rect, rooms[j].rect);
            for (x, flip) in [(a[2], false), (a[0], true)] {
                let other = if flip { b[2] } else { b[0] };
                if (x - other).abs() < 1e-9 {
                    let (lo, hi) = (a[1].max(b[1]), a[3].min(b[3]));
                    if hi - lo >= 1.6 {
                        // Vertical wall at x; normal from i into j.
                        walls.push(Wall {
                            rooms: [i, j],
                            start: [x, lo],
                            end: [x, hi],
                            normal: if flip { [-1.0, 0.0] } else { [1.0, 0.0] },
                        });
                    }
                }
            }
            for (yw, flip) in [(a[3], false), (a[1], true)] {
                let other = if flip { b[3] } else { b[1] };
                if (yw - other).abs() < 1e-9 {
                    let (lo, hi) = (a[0].max(b[0]), a[2].min(b[2]));
                    if hi - lo >= 1.6 {
                        walls.push(Wall {
                            rooms: [i, j],
                            start: [lo, yw],
                            end: [hi, yw],
                            normal: if flip { [0.0, -1.0] } else { [0.0, 1.0] },
                        });
                    }
                }
            }
        }
    }
    walls
}

/// The walls that get a door: in shuffled order, every wall joining two not yet connected parts
/// (a random spanning tree of the rooms, union–find), each other wall with probability 0.4;
/// returned sorted by room pair (stable).
fn choose_door_walls(rng: &mut ChaCha8Rng, mut walls: Vec<Wall>, num_rooms: usize) -> Vec<Wall> {
    rng::shuffle(rng, &mut walls);
    let mut parent: Vec<usize> = (0..num_rooms).collect();
    let mut chosen = Vec::new();
    for w in walls {
        let (ri, rj) = (find(&mut parent, w.rooms[0]), find(&mut parent, w.rooms[1]));
        if ri != rj {
            parent[ri] = rj;
            chosen.push(w);
        } else if rng.random_bool(0.4) {
            chosen.push(w);
        }
    }
    chosen.sort_by_key(|w| (w.rooms[0], w.rooms[1]));
    chosen
}

/// The building with its rooms and a random world pose (rotation, offset within ±15 m, floor
/// height within ±0.5 m); no doors, viewpoints or objects yet.
fn place_building(rng: &mut ChaCha8Rng, scan: String, rooms: Vec<Room>) -> Building {
    let rotation = rng::uniform(rng, 0.0, TAU);
    let offset = [
        rng::uniform(rng, -15.0, 15.0),
        rng::uniform(rng, -15.0, 15.0),
    ];
    let floor_z = round_to(rng::uniform(rng, -0.5, 0.5), 3);
    Building {
        scan,
        rooms,
        doors: Vec::new(),
        viewpoints: Vec::new(),
        objects: Vec::new(),
        neighbors: Vec::new(),
        rotation,
        offset,
        floor_z,
    }
}

impl Building {
    /// Viewpoints: a jittered (±0.2 m) grid in every room, 0.7 m from the walls, with
    /// 4-neighbour edges plus each diagonal with probability 0.35. Returns the viewpoints of each
    /// room and the edges (ids and poses come later, in [`Self::assign_ids_and_poses`]).
    fn add_grid_viewpoints(
        &mut self,
        rng: &mut ChaCha8Rng,
    ) -> (Vec<Vec<usize>>, Vec<(usize, usize)>) {
        let mut edges: Vec<(usize, usize)> = Vec::new();
        let mut room_vps: Vec<Vec<usize>> = vec![Vec::new(); self.rooms.len()];
        for (ri, room) in self.rooms.iter().enumerate() {
            let [x0, y0, x1, y1] = room.rect;
            let gx = axis_points(x0 + WALL_MARGIN, x1 - WALL_MARGIN);
            let gy = axis_points(y0 + WALL_MARGIN, y1 - WALL_MARGIN);
            let base = self.viewpoints.len();
            for (iy, &py) in gy.iter().enumerate() {
                for (ix, &px) in gx.iter().enumerate() {
                    let local = [
                        px + rng::uniform(rng, -0.2, 0.2),
                        py + rng::uniform(rng, -0.2, 0.2),
                    ];
                    let id = base + iy * gx.len() + ix;
                    room_vps[ri].push(id);
                    self.viewpoints.push(Viewpoint {
                        id: String::new(),
                        local,
                        position: [0.0; 3],
                        yaw: 0.0,
                        height: 0.0,
                        rooms: vec![ri],
                        door: None,
                    });
                    if ix > 0 {
                        edges.push((id - 1, id));
                    }
                    if iy > 0 {
                        edges.push((id - gx.len(), id));
                        if ix > 0 && rng.random_bool(0.35) {
                            edges.push((id - gx.len() - 1, id));
                        }
                        if ix + 1 < gx.len() && rng.random_bool(0.35) {
                            edges.push((id - gx.len() + 1, id));
                        }
                    }
                }
            }
        }
        (room_vps, edges)
    }

    /// Doors: one per chosen wall, at a random point at least 0.7 m from its ends, with a
    /// viewpoint standing in it; that viewpoint is joined, on each side, to the nearest grid
    /// viewpoint of the room and to the second nearest if within 2.6 m (edges appended).
    fn add_door_viewpoints(
        &mut self,
        rng: &mut ChaCha8Rng,
        walls: Vec<Wall>,
        room_vps: &[Vec<usize>],
        edges: &mut Vec<(usize, usize)>,
    ) {
        for Wall {
            rooms: [i, j],
            start: a,
            end: c,
            normal,
        } in walls
        {
            let len = ((c[0] - a[0]).powi(2) + (c[1] - a[1]).powi(2)).sqrt();
            let tangent = [(c[0] - a[0]) / len, (c[1] - a[1]) / len];
            let t = rng::uniform(rng, 0.7, len - 0.7);
            let centre = [a[0] + t * tangent[0], a[1] + t * tangent[1]];
            let vp = self.viewpoints.len();
            self.viewpoints.push(Viewpoint {
                id: String::new(),
                local: centre,
                position: [0.0; 3],
                yaw: 0.0,
                height: 0.0,
                rooms: vec![i, j],
                door: Some(self.doors.len()),
            });
            for r in [i, j] {
                let mut near: Vec<(f64, usize)> = room_vps[r]
                    .iter()
                    .map(|&u| {
                        let d = sub(self.viewpoints[u].local, centre);
                        ((d[0] * d[0] + d[1] * d[1]).sqrt(), u)
                    })
                    .collect();
                near.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
                for (k, &(d, u)) in near.iter().enumerate().take(2) {
                    if k == 0 || d <= 2.6 {
                        edges.push((u.min(vp), u.max(vp)));
                    }
                }
            }
            self.doors.push(Door {
                rooms: [i, j],
                centre,
                tangent,
                normal,
                viewpoint: vp,
            });
        }
    }

    /// World poses (rounded the way Matterport files print them) and ids: first the 32-hex ids
    /// of all viewpoints, then per viewpoint its camera height (1.5 ± 0.06 m) and yaw.
    fn assign_ids_and_poses(&mut self, rng: &mut ChaCha8Rng) {
        let ids: Vec<String> = (0..self.viewpoints.len())
            .map(|_| rng::hex_id(rng, 32))
            .collect();
        for (i, id) in ids.into_iter().enumerate() {
            let w = self.to_world(self.viewpoints[i].local);
            let height = round_to(CAMERA_HEIGHT + rng::uniform(rng, -0.06, 0.06), 6);
            let floor_z = self.floor_z;
            let vp = &mut self.viewpoints[i];
            vp.id = id;
            vp.height = height;
            vp.position = [
                round_to(w[0], 5),
                round_to(w[1], 5),
                round_to(floor_z + height, 5),
            ];
            vp.yaw = rng::uniform(rng, 0.0, TAU);
        }
    }

    /// Neighbour lists from the edges: undirected, self-loops and duplicates dropped, sorted.
    /// Draws nothing.
    fn connect(&mut self, edges: Vec<(usize, usize)>) {
        self.neighbors = vec![Vec::new(); self.viewpoints.len()];
        for (u, v) in edges {
            if u != v && !self.neighbors[u].contains(&v) {
                self.neighbors[u].push(v);
                self.neighbors[v].push(u);
            }
        }
        for l in &mut self.neighbors {
            l.sort_unstable();
        }
    }

    /// Objects: 3–5 per room from its pool (shuffled), each at a random spot 0.35 m from the
    /// walls, redrawn up to 20 times to stay 0.6 m away from every viewpoint (the last draw is
    /// kept otherwise).
    fn add_room_objects(&mut self, rng: &mut ChaCha8Rng) {
        for ri in 0..self.rooms.len() {
            let room = self.rooms[ri].clone();
            let mut pool: Vec<&str> = vocab::room_pool(room.kind).to_vec();
            rng::shuffle(rng, &mut pool);
            let k = rng.random_range(3..=5usize).min(pool.len());
            for name in pool.into_iter().take(k) {
                let [x0, y0, x1, y1] = room.rect;
                let mut local = [0.0; 2];
                for _ in 0..20 {
                    local = [
                        rng::uniform(rng, x0 + 0.35, x1 - 0.35),
                        rng::uniform(rng, y0 + 0.35, y1 - 0.35),
                    ];
                    let clear = self.viewpoints.iter().all(|v| {
                        let d = sub(v.local, local);
                        d[0] * d[0] + d[1] * d[1] > 0.6 * 0.6
                    });
                    if clear {
                        break;
                    }
                }
                let kind = vocab::object_index(name).unwrap_or(0);
                self.objects.push(self.make_object(kind, local, vec![ri]));
            }
        }
    }

    /// A door object at the centre of every door, in both of its rooms. Draws nothing.
    fn add_door_objects(&mut self) {
        for di in 0..self.doors.len() {
            let d = self.doors[di].clone();
            self.objects
                .push(self.make_object(DOOR, d.centre, d.rooms.to_vec()));
        }
    }

    fn make_object(&self, kind: usize, local: [f64; 2], rooms: Vec<usize>) -> Object {
        let w = self.to_world(local);
        let z = self.floor_z + vocab::object_height(OBJECTS[kind]);
        Object {
            kind,
            local,
            position: [round_to(w[0], 4), round_to(w[1], 4), round_to(z, 4)],
            rooms,
        }
    }

    /// World position `ahead` metres from viewpoint `a` towards `b`, at `z_above_floor`.
    pub fn point_towards(&self, a: usize, b: usize, ahead: f64, z_above_floor: f64) -> [f64; 3] {
        let (p, q) = (self.viewpoints[a].position, self.viewpoints[b].position);
        let d = [q[0] - p[0], q[1] - p[1]];
        let n = (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-9);
        [
            p[0] + ahead * d[0] / n,
            p[1] + ahead * d[1] / n,
            self.floor_z + z_above_floor,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn view_index_matches_hand_values() {
        // +y is heading 0; +x is heading 90° (view 3 in the level row).
        assert_eq!(view_index(0.0, 0.0), 12);
        assert_eq!(view_index(PI / 2.0, 0.0), 15);
        assert_eq!(view_index(TAU - 0.1, 0.0), 12);
        assert_eq!(view_index(0.0, -0.5), 0);
        assert_eq!(view_index(0.0, 0.5), 24);
        let (h, e) = heading_elevation([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]);
        assert!((h - PI / 2.0).abs() < 1e-12 && e.abs() < 1e-12);
    }

    #[test]
    fn buildings_are_connected_and_symmetric() {
        for i in 0..6 {
            let b = generate_building(7, i, &[]);
            let n = b.viewpoints.len();
            for u in 0..n {
                for &v in &b.neighbors[u] {
                    assert!(b.neighbors[v].contains(&u));
                }
            }
            let mut seen = vec![false; n];
            let mut stack = vec![0];
            seen[0] = true;
            while let Some(u) = stack.pop() {
                for &v in &b.neighbors[u] {
                    if !seen[v] {
                        seen[v] = true;
                        stack.push(v);
                    }
                }
            }
            assert!(seen.iter().all(|&s| s), "building {i} disconnected");
        }
    }

    /// Two 4 m × 4 m rooms side by side (kitchen | bedroom), a door at local (4, 2), one sofa.
    fn two_rooms() -> Building {
        let vp = |local: [f64; 2], rooms: Vec<usize>, door: Option<usize>| Viewpoint {
            id: String::new(),
            local,
            position: [local[0], local[1], 1.5],
            yaw: 0.0,
            height: 1.5,
            rooms,
            door,
        };
        Building {
            scan: "test".into(),
            rooms: vec![
                Room {
                    kind: 0,
                    rect: [0.0, 0.0, 4.0, 4.0],
                },
                Room {
                    kind: 1,
                    rect: [4.0, 0.0, 8.0, 4.0],
                },
            ],
            doors: vec![Door {
                rooms: [0, 1],
                centre: [4.0, 2.0],
                tangent: [0.0, 1.0],
                normal: [1.0, 0.0],
                viewpoint: 1,
            }],
            viewpoints: vec![
                vp([2.0, 1.0], vec![0], None),
                vp([4.0, 2.0], vec![0, 1], Some(0)),
            ],
            objects: vec![Object {
                kind: 0,
                local: [2.0, 3.0],
                position: [2.0, 3.0, 0.5],
                rooms: vec![0],
            }],
            neighbors: vec![vec![1], vec![0]],
            rotation: 0.0,
            offset: [0.0, 0.0],
            floor_z: 0.0,
        }
    }

    #[test]
    fn walls_block_sight_and_doors_let_it_through() {
        let b = two_rooms();
        assert!(b.sees([3.0, 2.0], &[0], [5.0, 2.0], &[1]));
        // Crosses the wall x = 4 at y = 0.5, outside the opening y ∈ [1.55, 2.45].
        assert!(!b.sees([3.0, 0.5], &[0], [5.0, 0.5], &[1]));
        // Crosses at y = 2.0, through the opening.
        assert!(b.sees([3.0, 3.5], &[0], [5.0, 0.5], &[1]));
        assert!(b.sees([1.0, 0.5], &[0], [3.0, 3.5], &[0]));
    }

    #[test]
    fn view_concepts_follow_the_saliency_formula() {
        let b = two_rooms();
        // Sofa seen from (2, 1, 1.5) at (2, 3, 0.5): heading 0, elevation −26.565°, distance √5.
        let sofa = |ix: usize| {
            b.view_concepts(0, ix)
                .iter()
                .find(|c| c.0 == Concept::Object(0))
                .map_or(0.0, |c| c.1)
        };
        // View 12 (0°, 0°): exp(−(26.565/25)²)/√5 = 0.144592.
        assert!((sofa(12) - 0.144592).abs() < 1e-5, "{}", sofa(12));
        // View 0 (0°, −30°): exp(−(3.435/25)²)/√5 = 0.438850.
        assert!((sofa(0) - 0.438850).abs() < 1e-5, "{}", sofa(0));
        // View 13 (30°, 0°): exp(−(30² + 26.565²)/25²)/√5 = 0.034258.
        assert!((sofa(13) - 0.034258).abs() < 1e-5, "{}", sofa(13));
        // View 18 (180°) does not see it; the own room (kitchen) weighs 0.5 in every view.
        assert_eq!(sofa(18), 0.0);
        let room = |ix: usize, k: usize| {
            b.view_concepts(0, ix)
                .iter()
                .find(|c| c.0 == Concept::Room(k))
                .map_or(0.0, |c| c.1)
        };
        assert_eq!(room(18, 0), 0.5);
        // Door centre (4, 2, 1.0) from (2, 1, 1.5): heading 63.435°, elevation −12.604°, distance
        // 2.29129; in view 14 (60°, 0°) the bedroom weighs exp(−(3.435² + 12.604²)/25²)·1.5/2.29129
        // = 0.498217.
        assert!((room(14, 1) - 0.498217).abs() < 1e-5, "{}", room(14, 1));
        assert_eq!(room(18, 1), 0.0);
    }
}
