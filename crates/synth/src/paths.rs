//! Shortest paths on a building, R2R-like path sampling, landmark choice and templated
//! instructions.

use std::cmp::Ordering;
use std::collections::{BTreeMap, BinaryHeap};
use std::f64::consts::PI;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::rng;
use crate::vocab;
use crate::world::{Building, Concept, heading_elevation, wrap};

#[derive(PartialEq)]
struct Item(f64, usize);
impl Eq for Item {}
impl PartialOrd for Item {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Item {
    fn cmp(&self, other: &Self) -> Ordering {
        other.0.total_cmp(&self.0).then(other.1.cmp(&self.1))
    }
}

/// Dijkstra from `src` (edge weight = Euclidean distance): distances and predecessors.
pub fn dijkstra(b: &Building, src: usize) -> (Vec<f64>, Vec<Option<usize>>) {
    let n = b.viewpoints.len();
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![None; n];
    let mut heap = BinaryHeap::new();
    dist[src] = 0.0;
    heap.push(Item(0.0, src));
    while let Some(Item(d, u)) = heap.pop() {
        if d > dist[u] {
            continue;
        }
        for &v in &b.neighbors[u] {
            let nd = d + b.distance(u, v);
            if nd < dist[v] {
                dist[v] = nd;
                prev[v] = Some(u);
                heap.push(Item(nd, v));
            }
        }
    }
    (dist, prev)
}

fn reconstruct(prev: &[Option<usize>], src: usize, dst: usize) -> Vec<usize> {
    let mut path = vec![dst];
    let mut cur = dst;
    while cur != src {
        match prev[cur] {
            Some(p) => {
                path.push(p);
                cur = p;
            }
            None => return Vec::new(),
        }
    }
    path.reverse();
    path
}

/// Paths accepted as R2R-like: 4–7 viewpoints, 5–20 m.
pub const MIN_NODES: usize = 4;
pub const MAX_NODES: usize = 7;
pub const MIN_LENGTH: f64 = 5.0;
pub const MAX_LENGTH: f64 = 20.0;

/// All shortest paths of the building with 4–7 nodes and 5–20 m, one per unordered endpoint
/// pair (the direction drawn at random), in a seeded random order.
pub fn candidate_paths(b: &Building, rng: &mut ChaCha8Rng) -> Vec<Vec<usize>> {
    let n = b.viewpoints.len();
    let mut out = Vec::new();
    for s in 0..n {
        let (dist, prev) = dijkstra(b, s);
        for (g, d) in dist.iter().enumerate().skip(s + 1) {
            if !(MIN_LENGTH..=MAX_LENGTH).contains(d) {
                continue;
            }
            let path = reconstruct(&prev, s, g);
            if (MIN_NODES..=MAX_NODES).contains(&path.len()) {
                out.push(path);
            }
        }
    }
    rng::shuffle(rng, &mut out);
    for p in &mut out {
        if rng.random_bool(0.5) {
            // The reverse of a shortest path is a shortest path too, unless ties differ;
            // recompute it from the other end to stay exactly on Dijkstra's choice.
            let (s, g) = (p[p.len() - 1], p[0]);
            let (_, prev) = dijkstra(b, s);
            let q = reconstruct(&prev, s, g);
            if q.len() == p.len() {
                *p = q;
            }
        }
    }
    out
}

/// Total length of a path.
pub fn path_length(b: &Building, path: &[usize]) -> f64 {
    path.windows(2).map(|w| b.distance(w[0], w[1])).sum()
}

/// Per-view concept weights of a viewpoint, aggregated by concept.
pub type ViewConcepts = Vec<Vec<(Concept, f64)>>;

fn weight(list: &[(Concept, f64)], c: Concept) -> f64 {
    list.iter().find(|(x, _)| *x == c).map_or(0.0, |(_, w)| *w)
}

/// Landmarks for the move `u → v`: concepts of the candidate view towards `v` ranked by
/// contrast (weight there minus the best weight in the views of the other neighbours of `u`).
pub fn landmarks(
    b: &Building,
    concepts: &[ViewConcepts],
    u: usize,
    v: usize,
) -> Vec<(Concept, f64)> {
    let target_view = b.candidate_view(u, v);
    let others: Vec<usize> = b.neighbors[u]
        .iter()
        .filter(|&&n| n != v)
        .map(|&n| b.candidate_view(u, n))
        .collect();
    let own_room = match b.viewpoints[u].door {
        None => Some(Concept::Room(b.rooms[b.viewpoints[u].rooms[0]].kind)),
        Some(_) => None,
    };
    let here = &concepts[u][target_view];
    let mut ranked: Vec<(Concept, f64)> = here
        .iter()
        .filter(|(c, _)| Some(*c) != own_room)
        .map(|&(c, w)| {
            let rival = others
                .iter()
                .map(|&ix| weight(&concepts[u][ix], c))
                .fold(0.0, f64::max);
            (c, w - rival)
        })
        .collect();
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    ranked
}

/// Minimum landmark contrast for a move to count as describable.
pub const MIN_CONTRAST: f64 = 0.12;

/// Whether every move of `path` has a landmark of contrast at least [`MIN_CONTRAST`] (the
/// generator only annotates such paths, as an annotator would only describe what can be seen).
pub fn describable(b: &Building, concepts: &[ViewConcepts], path: &[usize]) -> bool {
    path.windows(2).all(|w| {
        landmarks(b, concepts, w[0], w[1])
            .first()
            .is_some_and(|x| x.1 >= MIN_CONTRAST)
    })
}

/// Turn class at the middle of `a → b → c`: 0 straight, 1 left, 2 right, 3 around.
pub fn turn(b: &Building, a: usize, m: usize, c: usize) -> usize {
    let (h1, _) = heading_elevation(b.viewpoints[a].position, b.viewpoints[m].position);
    let (h2, _) = heading_elevation(b.viewpoints[m].position, b.viewpoints[c].position);
    let d = wrap(h2 - h1);
    let deg = d * 180.0 / PI;
    if deg.abs() < 35.0 {
        0
    } else if deg.abs() > 145.0 {
        3
    } else if deg < 0.0 {
        1
    } else {
        2
    }
}

/// The object type nearest to the goal viewpoint among those it can see.
pub fn goal_object(b: &Building, goal: usize) -> Option<usize> {
    let vp = &b.viewpoints[goal];
    b.objects
        .iter()
        .filter(|o| b.sees(vp.local, &vp.rooms, o.local, &o.rooms))
        .map(|o| {
            let d = [
                o.position[0] - vp.position[0],
                o.position[1] - vp.position[1],
            ];
            ((d[0] * d[0] + d[1] * d[1]).sqrt(), o.kind)
        })
        .filter(|(d, _)| *d >= 0.3)
        .min_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)))
        .map(|(_, k)| k)
}

fn pick<'a>(rng: &mut ChaCha8Rng, xs: &[&'a str]) -> &'a str {
    xs[rng.random_range(0..xs.len())]
}

/// One templated instruction for `path`: optional exit phrase, one clause per move naming its
/// landmark (with the turn word), and a stop phrase naming the object nearest to the goal.
pub fn instruction(
    b: &Building,
    concepts: &[ViewConcepts],
    path: &[usize],
    rng: &mut ChaCha8Rng,
) -> String {
    let mut clauses: Vec<String> = Vec::new();
    let start = &b.viewpoints[path[0]];
    let leaves_start_room = start.door.is_none()
        && path
            .iter()
            .any(|&p| !b.viewpoints[p].rooms.contains(&start.rooms[0]));
    let mut exit = None;
    if leaves_start_room && rng.random_bool(0.7) {
        let room = vocab::ROOM_TYPES[b.rooms[start.rooms[0]].kind];
        exit = Some(pick(rng, vocab::EXIT).replace("{R}", room));
    }
    let mut previous: Option<Concept> = None;
    for i in 1..path.len() {
        let ranked = landmarks(b, concepts, path[i - 1], path[i]);
        let best = ranked.first().map_or(0.0, |x| x.1);
        let good: Vec<Concept> = ranked
            .iter()
            .filter(|(_, c)| *c >= (0.75 * best).max(MIN_CONTRAST))
            .map(|(c, _)| *c)
            .collect();
        let concept = if good.is_empty() {
            // No distinctive landmark: name the least ambiguous one.
            ranked.first().map(|x| x.0)
        } else {
            // Prefer a landmark other than the previous one when there is a choice.
            let fresh: Vec<Concept> = good
                .iter()
                .copied()
                .filter(|c| Some(*c) != previous)
                .collect();
            let pool = if fresh.is_empty() { &good } else { &fresh };
            Some(pool[rng.random_range(0..pool.len())])
        };
        let Some(concept) = concept else { continue };
        previous = Some(concept);
        let t = if i == 1 {
            None
        } else {
            Some(turn(b, path[i - 2], path[i - 1], path[i]))
        };
        let clause = match (concept, t) {
            (Concept::Object(_), None) => {
                pick(rng, vocab::FIRST_OBJECT).replace("{X}", concept.name())
            }
            (Concept::Room(_), None) => pick(rng, vocab::FIRST_ROOM).replace("{R}", concept.name()),
            (Concept::Object(_), Some(t)) => {
                pick(rng, vocab::MOVE_OBJECT[t]).replace("{X}", concept.name())
            }
            (Concept::Room(_), Some(t)) => {
                pick(rng, vocab::MOVE_ROOM[t]).replace("{R}", concept.name())
            }
        };
        clauses.push(clause);
    }
    let mut text = String::new();
    if let Some(e) = exit {
        text.push_str(&e);
        text.push_str(" and ");
    }
    for (i, c) in clauses.iter().enumerate() {
        if i > 0 {
            text.push_str(pick(rng, vocab::JOIN));
        }
        text.push_str(c);
    }
    if let Some(k) = goal_object(b, path[path.len() - 1]) {
        text.push_str(" and ");
        text.push_str(&pick(rng, vocab::STOP).replace("{X}", vocab::OBJECTS[k]));
    }
    text.push('.');
    let mut chars = text.chars();
    match chars.next() {
        Some(f) => f.to_uppercase().collect::<String>() + chars.as_str(),
        None => text,
    }
}

/// Move landmarks and goal object read back from instruction words (the convention the
/// templates follow: a room after "exit/leave/out of the" is the start room, a concept after
/// "stop"/"wait" is the goal, every other concept is one move).
pub fn parse_instruction(words: &[String]) -> (Vec<Concept>, Option<Concept>) {
    let mut names: BTreeMap<Vec<&str>, Concept> = BTreeMap::new();
    for (k, r) in vocab::ROOM_TYPES.iter().enumerate() {
        names.insert(r.split(' ').collect(), Concept::Room(k));
    }
    for (k, o) in vocab::OBJECTS.iter().enumerate() {
        names.insert(vec![*o], Concept::Object(k));
    }
    let mut moves = Vec::new();
    let mut goal = None;
    let mut stopping = false;
    let mut i = 0;
    while i < words.len() {
        if vocab::STOP_WORDS.contains(&words[i].as_str()) {
            stopping = true;
        }
        let mut matched = None;
        for len in [2, 1] {
            if i + len <= words.len() {
                let key: Vec<&str> = words[i..i + len].iter().map(String::as_str).collect();
                if let Some(&c) = names.get(&key) {
                    matched = Some((c, len));
                    break;
                }
            }
        }
        if let Some((c, len)) = matched {
            let exit = i >= 2
                && words[i - 1] == "the"
                && vocab::EXIT_WORDS.contains(&words[i - 2].as_str());
            if stopping {
                goal = Some(c);
            } else if !exit {
                moves.push(c);
            }
            i += len;
        } else {
            i += 1;
        }
    }
    (moves, goal)
}
