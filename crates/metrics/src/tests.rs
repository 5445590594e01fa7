//! Hand-computed expectations on small graphs.
//!
//! Graph G (undirected, weights in metres):
//!
//! ```text
//!   A --3-- B --4-- C --2-- D
//!           |      /
//!           1   3.5
//!           |  /
//!           E
//! ```
//!
//! All-pairs shortest distances of G (by hand):
//! A-B 3, A-C 7, A-D 9, A-E 4, B-C 4, B-D 6, B-E 1, C-D 2, C-E 3.5, D-E 5.5.
//! With B-C blocked (G − BC): B-C 4.5 (B-E-C), A-C 7.5, A-D 9.5, B-D 6.5, the rest unchanged.

use super::*;

const NODES: [&str; 5] = ["A", "B", "C", "D", "E"];

fn table(rows: [[f64; 5]; 5]) -> HashMap<String, HashMap<String, f64>> {
    let mut m = HashMap::new();
    for (i, a) in NODES.iter().enumerate() {
        let row: HashMap<String, f64> = NODES
            .iter()
            .enumerate()
            .map(|(j, b)| (b.to_string(), rows[i][j]))
            .collect();
        m.insert(a.to_string(), row);
    }
    m
}

fn plain() -> HashMap<String, HashMap<String, f64>> {
    //      A    B    C    D    E
    table([
        [0.0, 3.0, 7.0, 9.0, 4.0],
        [3.0, 0.0, 4.0, 6.0, 1.0],
        [7.0, 4.0, 0.0, 2.0, 3.5],
        [9.0, 6.0, 2.0, 0.0, 5.5],
        [4.0, 1.0, 3.5, 5.5, 0.0],
    ])
}

fn blocked_bc() -> HashMap<String, HashMap<String, f64>> {
    table([
        [0.0, 3.0, 7.5, 9.5, 4.0],
        [3.0, 0.0, 4.5, 6.5, 1.0],
        [7.5, 4.5, 0.0, 2.0, 3.5],
        [9.5, 6.5, 2.0, 0.0, 5.5],
        [4.0, 1.0, 3.5, 5.5, 0.0],
    ])
}

fn path(s: &str) -> Vec<String> {
    s.chars().map(|c| c.to_string()).collect()
}

fn close(a: f64, b: f64) {
    assert!((a - b).abs() < 1e-12, "{a} != {b}");
}

#[test]
fn success_episode_all_metrics() {
    // P = A B E C, R = A B C D (L_R = 3 + 4 + 2 = 9).
    // TL = 3 + 1 + 3.5 = 7.5; NE = d(C, D) = 2 -> SR 1.
    // oracle: d(·, D) = 9, 6, 5.5, 2 -> OE 2 -> OSR 1. SPL = 9 / max(7.5, 9) = 1.
    // DTW table (rows P, cols R), D[i][j] = c + min(up, left, diag):
    //   A: 0    3    10   19
    //   B: 3    0    4    10
    //   E: 7    1    3.5  9
    //   C: 14   5    1    3     -> DTW 3, nDTW = exp(-3 / 12)
    // CLS: min_p d(r, p) = 0, 0, 0, 2 -> PC = (3 + e^{-2/3}) / 4; EPL = 9 PC;
    //      LS = EPL / (EPL + |EPL - 7.5|); CLS = PC * LS ≈ 0.8783543 * 0.9512430 ≈ 0.835528.
    let m = episode_metrics(&path("ABEC"), &path("ABCD"), &plain()).unwrap();
    assert_eq!(m.trajectory_steps, 3);
    assert_eq!(m.action_steps, 3);
    close(m.trajectory_lengths, 7.5);
    close(m.gt_length, 9.0);
    close(m.nav_error, 2.0);
    close(m.oracle_error, 2.0);
    close(m.success, 1.0);
    close(m.oracle_success, 1.0);
    close(m.spl, 1.0);
    close(m.dtw, 3.0);
    close(m.ndtw, (-0.25f64).exp());
    close(m.sdtw, (-0.25f64).exp());
    let pc = (3.0 + (-2.0f64 / 3.0).exp()) / 4.0;
    let epl = 9.0 * pc;
    close(m.cls, pc * epl / (epl + (epl - 7.5).abs()));
    assert!((m.cls - 0.835528).abs() < 1e-6, "{}", m.cls);
}

#[test]
fn success_threshold_is_strict() {
    // R = C B A, P = C B: NE = d(B, A) = 3.0 exactly -> SR 0; OE = min(7, 3) = 3 -> OSR 0.
    // TL = 4, L_R = 7, SPL 0, SDTW 0.
    let m = episode_metrics(&path("CB"), &path("CBA"), &plain()).unwrap();
    close(m.nav_error, 3.0);
    close(m.oracle_error, 3.0);
    assert_eq!(
        (m.success, m.oracle_success, m.spl, m.sdtw),
        (0.0, 0.0, 0.0, 0.0)
    );
    close(m.trajectory_lengths, 4.0);
    close(m.gt_length, 7.0);
    // DTW rows P = C, B; cols R = C, B, A:
    //   C: 0 4 11 ; B: 4 0 3 -> DTW 3, nDTW = exp(-3/9).
    close(m.dtw, 3.0);
    close(m.ndtw, (-1.0f64 / 3.0).exp());
}

#[test]
fn oracle_uses_closest_node_on_the_way() {
    // R = A B C D, P = A B C B: NE = d(B, D) = 6 (fail), oracle node C: OE = 2 -> OSR 1.
    let m = episode_metrics(&path("ABCB"), &path("ABCD"), &plain()).unwrap();
    close(m.nav_error, 6.0);
    close(m.oracle_error, 2.0);
    assert_eq!((m.success, m.oracle_success), (0.0, 1.0));
    close(m.trajectory_lengths, 3.0 + 4.0 + 4.0);
}

#[test]
fn spl_uses_gt_path_length_not_start_goal_distance() {
    // R = A B E C D is not a shortest path: L_R = 3 + 1 + 3.5 + 2 = 9.5 > d(A, D) = 9.
    // P = A B E B C D: TL = 3 + 1 + 1 + 4 + 2 = 11, NE 0 -> SPL = 9.5 / 11 (the simulator's old
    // d(start, goal) form would give 9 / 11).
    let m = episode_metrics(&path("ABEBCD"), &path("ABECD"), &plain()).unwrap();
    close(m.gt_length, 9.5);
    close(m.trajectory_lengths, 11.0);
    close(m.spl, 9.5 / 11.0);
    // Every gt node is visited: PC = 1, EPL = 9.5, CLS = 9.5 / (9.5 + 1.5).
    close(m.cls, 9.5 / 11.0);
}

#[test]
fn obstructed_graph_distances() {
    // Same episode on G − BC (ObVLN: gt = detailed_path A B E C D):
    // TL = 3 + 1 + 1 + 4.5 + 2 = 11.5, L_R = 9.5, SPL = 9.5 / 11.5.
    // DTW rows P = A B E B C D, cols R = A B E C D (blocked distances):
    //   A: 0    3    7    14.5 24
    //   B: 3    0    1    5.5  12
    //   E: 7    1    0    3.5  9
    //   B: 10   1    1    4.5  10
    //   C: 17.5 5.5  4.5  1    3
    //   D: 27   12   10   3    1   -> DTW 1, nDTW = exp(-1/15)
    // CLS: PC 1, EPL 9.5, LS = 9.5 / (9.5 + 2) -> CLS = 9.5 / 11.5.
    let m = episode_metrics(&path("ABEBCD"), &path("ABECD"), &blocked_bc()).unwrap();
    close(m.trajectory_lengths, 11.5);
    close(m.gt_length, 9.5);
    close(m.spl, 9.5 / 11.5);
    close(m.dtw, 1.0);
    close(m.ndtw, (-1.0f64 / 15.0).exp());
    close(m.sdtw, (-1.0f64 / 15.0).exp());
    close(m.cls, 9.5 / 11.5);
    // The same trajectory on the plain graph: TL = 11 (d(B, C) = 4).
    let p = episode_metrics(&path("ABEBCD"), &path("ABECD"), &plain()).unwrap();
    close(p.trajectory_lengths, 11.0);
}

#[test]
fn index_nodes_and_closure_distance() {
    // A line 0 - 1 - 2 with unit edges: d(i, j) = |i - j|.
    let d = |a: &usize, b: &usize| a.abs_diff(*b) as f64;
    let m = episode_metrics(&[0usize, 1, 2], &[0usize, 1, 2], &d).unwrap();
    close(m.spl, 1.0);
    close(m.ndtw, 1.0);
    close(m.cls, 1.0);
    close(m.dtw, 0.0);
}

#[test]
fn segments_count_decisions() {
    // DUET trajectory [[A], [B, E], [C]]: path A B E C, action_steps 2, trajectory_steps 3.
    let segs = vec![path("A"), path("BE"), path("C")];
    let m = episode_metrics_segments(&segs, &path("ABCD"), &plain()).unwrap();
    assert_eq!((m.action_steps, m.trajectory_steps), (2, 3));
    close(m.trajectory_lengths, 7.5);
}

#[test]
fn single_node_prediction() {
    // P = A, R = A B: TL = 0 (empty sum), NE = 3 -> fail; SPL = 0; DTW = 0 + 3 = 3 -> exp(-3/6).
    let m = episode_metrics(&path("A"), &path("AB"), &plain()).unwrap();
    close(m.trajectory_lengths, 0.0);
    close(m.dtw, 3.0);
    close(m.ndtw, (-0.5f64).exp());
    // CLS: PC = (1 + e^{-1}) / 2, EPL = 3 PC, LS = EPL / (EPL + EPL) = 1/2.
    close(m.cls, (1.0 + (-1.0f64).exp()) / 4.0);
}

#[test]
fn errors_name_the_problem() {
    let d = plain();
    assert_eq!(
        episode_metrics::<String, _>(&[], &path("AB"), &d),
        Err(MetricsError::EmptyPrediction)
    );
    assert_eq!(
        episode_metrics(&path("A"), &[], &d),
        Err(MetricsError::EmptyReference)
    );
    assert!(matches!(
        episode_metrics(&path("BA"), &path("AB"), &d),
        Err(MetricsError::StartMismatch { .. })
    ));
    let err = episode_metrics(&path("AX"), &path("AB"), &d).unwrap_err();
    assert!(err.to_string().contains("\"X\""), "{err}");
}

#[test]
fn aggregate_means_times_100() {
    let d = plain();
    let a = episode_metrics(&path("ABEC"), &path("ABCD"), &d).unwrap(); // success, spl 1
    let b = episode_metrics(&path("CB"), &path("CBA"), &d).unwrap(); // failure
    let agg = Aggregate::from_episodes([&a, &b]).unwrap();
    assert_eq!(agg.episodes, 2);
    close(agg.sr, 50.0);
    close(agg.oracle_sr, 50.0);
    close(agg.spl, 50.0);
    close(agg.lengths, (7.5 + 4.0) / 2.0);
    close(agg.nav_error, (2.0 + 3.0) / 2.0);
    close(agg.steps, (3.0 + 1.0) / 2.0);
    close(
        agg.ndtw,
        ((-0.25f64).exp() + (-1.0f64 / 3.0).exp()) / 2.0 * 100.0,
    );
    close(agg.sdtw, (-0.25f64).exp() / 2.0 * 100.0);
    let json = serde_json::to_value(agg).unwrap();
    for key in [
        "sr",
        "oracle_sr",
        "spl",
        "nDTW",
        "SDTW",
        "CLS",
        "lengths",
        "nav_error",
        "oracle_error",
        "steps",
    ] {
        assert!(json.get(key).is_some(), "missing {key}");
    }
    assert_eq!(
        Aggregate::from_episodes(std::iter::empty()),
        Err(MetricsError::NoEpisodes)
    );
}

#[test]
fn numpy_pairwise_sum() {
    // n < 8: left to right. n = 9: eight accumulators, then the tail.
    close(np_sum(&[]), 0.0);
    close(np_sum(&[1.0, 2.0, 3.0]), 6.0);
    let v: Vec<f64> = (1..=9).map(|i| i as f64 * 0.1).collect();
    let eight = ((v[0] + v[1]) + (v[2] + v[3])) + ((v[4] + v[5]) + (v[6] + v[7]));
    assert_eq!(np_sum(&v), eight + v[8]);
    // 0.1 repeated 10 times: numpy gives 1.0 exactly here, sequential summation 0.9999999999999999.
    assert_eq!(np_sum(&[0.1; 10]), 1.0);
}

#[test]
fn block_count_of_instr_id() {
    assert_eq!(block_count("4332_0_2_5"), Some("2"));
    assert_eq!(block_count("4332_0"), None);
}
