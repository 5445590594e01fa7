//! Teacher actions, expert policy "spl": `GMapNavAgent._teacher_action_r4r` of DUET
//! (<https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/r2r/agent.py>), of +OE
//! (<https://github.com/honghd16/ObstructedVLN/blob/93a593c/VLN-DUET/map_nav_src/r2r/agent.py>)
//! and of ObVLN
//! <https://github.com/honghd16/ObstructedVLN/blob/93a593c/VLN-DUET/map_nav_src_obvln/r2r/agent.py>
//! (the same function with the virtual-node rules).

use super::graph_map::UNREACHABLE;
pub use crate::rollout::IGNORE;

/// Everything the teacher needs for one batch item at one step.
pub struct TeacherInput<'a> {
    /// The item's episode has ended: label [`IGNORE`].
    pub ended: bool,
    /// Teacher forcing (imitation): follow `gt_path` by the step index `t`.
    pub imitation: bool,
    pub t: usize,
    pub cur: &'a str,
    /// The path teacher forcing follows; its last node is where a stop is labelled.
    pub gt_path: &'a [String],
    /// The goal of the expert (sample/argmax) branch: `gt_path[-1]` for DUET/+OE, the R2R goal
    /// (`endpoint`) for ObVLN.
    pub goal: &'a str,
    /// gmap node ids; index 0 = stop (`None`).
    pub vpids: &'a [Option<String>],
    pub visited: &'a [bool],
}

/// One teacher label. `env_dist(a, b)`: the episode's true (obstructed) shortest distance;
/// `map_dist(cur, v)`: the agent's map distance (nodes at ≥ 1e7 are skipped, ObVLN rule; DUET's
/// maps never contain such nodes).
pub fn teacher_action(
    inp: &TeacherInput<'_>,
    env_dist: impl Fn(&str, &str) -> f64,
    map_dist: impl Fn(&str, &str) -> f64,
) -> i64 {
    if inp.ended {
        return IGNORE;
    }
    if inp.imitation {
        if inp.t + 1 >= inp.gt_path.len() {
            return 0;
        }
        let next = &inp.gt_path[inp.t + 1];
        return inp
            .vpids
            .iter()
            .position(|v| v.as_deref() == Some(next.as_str()))
            .map_or(0, |j| j as i64);
    }
    if inp.gt_path.last().map(String::as_str) == Some(inp.cur) {
        return 0;
    }
    let (mut best, mut best_d) = (IGNORE, f64::INFINITY);
    for (j, v) in inp.vpids.iter().enumerate() {
        let Some(v) = v else { continue };
        if j == 0 || inp.visited[j] || map_dist(inp.cur, v) >= UNREACHABLE {
            continue;
        }
        let d = env_dist(v, inp.goal) + env_dist(inp.cur, v);
        if d < best_d {
            best_d = d;
            best = j as i64;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    fn ids(v: &[&str]) -> Vec<Option<String>> {
        std::iter::once(None)
            .chain(v.iter().map(|x| Some(x.to_string())))
            .collect()
    }

    /// Line graph A=0, B=1, C=2, D=3 (metres along x), E off-line at 10.
    fn d(a: &str, b: &str) -> f64 {
        let x = |n: &str| -> f64 {
            match n {
                "A" => 0.0,
                "B" => 1.0,
                "C" => 2.0,
                "D" => 3.0,
                _ => 10.0,
            }
        };
        (x(a) - x(b)).abs()
    }

    #[test]
    fn teacher_imitation_follows_gt_path() {
        let gt = s(&["A", "B", "C"]);
        let vp = ids(&["A", "C", "B"]);
        let visited = [false, true, false, false];
        let mk = |t, cur| TeacherInput {
            ended: false,
            imitation: true,
            t,
            cur,
            gt_path: &gt,
            goal: "C",
            vpids: &vp,
            visited: &visited,
        };
        assert_eq!(teacher_action(&mk(0, "A"), d, |_, _| 0.0), 3); // B at index 3
        assert_eq!(teacher_action(&mk(1, "B"), d, |_, _| 0.0), 2);
        assert_eq!(teacher_action(&mk(2, "C"), d, |_, _| 0.0), 0); // last index: stop
        // next node not in the map (new_path quirk): label 0
        let gt2 = s(&["A", "X"]);
        let i = TeacherInput {
            gt_path: &gt2,
            ..mk(0, "A")
        };
        assert_eq!(teacher_action(&i, d, |_, _| 0.0), 0);
        let e = TeacherInput {
            ended: true,
            ..mk(0, "A")
        };
        assert_eq!(teacher_action(&e, d, |_, _| 0.0), IGNORE);
    }

    #[test]
    fn teacher_expert_spl_argmin_skips_visited_and_unreachable() {
        let gt = s(&["A", "B", "D"]);
        let vp = ids(&["A", "E", "C", "B", "V"]);
        let visited = [false, true, false, false, false, false];
        let inp = TeacherInput {
            ended: false,
            imitation: false,
            t: 0,
            cur: "A",
            gt_path: &gt,
            goal: "D",
            vpids: &vp,
            visited: &visited,
        };
        // C: 2+1 = 3 and B: 1+2 = 3 tie -> the first (C, index 3) wins; E: 10+7; V unreachable
        let map = |_: &str, v: &str| if v == "V" { 95959595.0 } else { 1.0 };
        assert_eq!(teacher_action(&inp, d, map), 3);
        // at gt end: stop
        let at = TeacherInput { cur: "D", ..inp };
        assert_eq!(teacher_action(&at, d, map), 0);
        // nothing selectable: ignored
        let vp2 = ids(&["A", "V"]);
        let none = TeacherInput {
            vpids: &vp2,
            visited: &[false, true, false],
            ..inp
        };
        assert_eq!(teacher_action(&none, d, map), IGNORE);
        // goal differs from gt_path end (ObVLN endpoint): at gt end still stop
        let ob = TeacherInput {
            goal: "E",
            cur: "D",
            ..inp
        };
        assert_eq!(teacher_action(&ob, d, map), 0);
        let ob = TeacherInput { goal: "E", ..inp };
        assert_eq!(teacher_action(&ob, d, map), 2); // E (index 2): 0 + 10 ties C: 8 + 2, first wins
    }
}
