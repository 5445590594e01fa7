//! Hand-made connectivity files: loading rules, errors, orders, BFS/Dijkstra worked by hand.

use obvln_graph::{AdjOrder, BlockedEdges, GraphError, ScanGraph, heading_elevation};
use serde_json::{Value, json};

/// A connectivity array from ids, positions, included flags and undirected edges.
fn conn(ids: &[&str], pos: &[[f64; 3]], included: &[bool], edges: &[(usize, usize)]) -> Value {
    let n = ids.len();
    let mut m = vec![vec![false; n]; n];
    for &(a, b) in edges {
        m[a][b] = true;
        m[b][a] = true;
    }
    Value::Array(
        (0..n)
            .map(|i| {
                let p = pos[i];
                json!({
                    "image_id": ids[i],
                    "pose": [1, 0, 0, p[0], 0, 1, 0, p[1], 0, 0, 1, p[2], 0, 0, 0, 1],
                    "included": included[i],
                    "visible": vec![false; n],
                    "unobstructed": m[i],
                    "height": 1.5
                })
            })
            .collect(),
    )
}

fn graph(v: &Value) -> ScanGraph {
    ScanGraph::from_json_str("toy", &v.to_string(), "toy_connectivity.json").unwrap()
}

#[test]
fn load_rules_included_isolated_weights() {
    // 0-1-2 chain, 3 excluded but flagged to 2, 4 included with only an excluded neighbour (3).
    let v = conn(
        &["a", "b", "c", "x", "iso"],
        &[
            [0.0, 0.0, 0.0],
            [3.0, 4.0, 0.0],
            [3.0, 4.0, 2.0],
            [9.0, 9.0, 9.0],
            [1.0, 1.0, 1.0],
        ],
        &[true, true, true, false, true],
        &[(0, 1), (1, 2), (2, 3), (3, 4)],
    );
    let g = graph(&v);
    assert_eq!(g.scan(), "toy");
    assert_eq!(g.len(), 5);
    assert_eq!(g.num_nodes(), 3);
    assert_eq!(g.num_edges(), 2);
    assert!(g.is_node(0) && g.is_node(2) && !g.is_node(3) && !g.is_node(4));
    assert!(g.is_included(4) && !g.is_included(3));
    assert_eq!(g.index("iso"), Some(4));
    assert_eq!(g.id(2), "c");
    assert_eq!(g.position(1), [3.0, 4.0, 0.0]);
    assert_eq!(g.position_f32(2), [3.0f32, 4.0, 2.0]);
    assert_eq!(g.neighbors(1), &[(0, 5.0), (2, 2.0)]);
    assert!(g.neighbors(4).is_empty() && g.neighbors(3).is_empty());
    assert!(g.has_edge(1, 0) && !g.has_edge(0, 2) && !g.has_edge(2, 3));
    assert_eq!(g.path_length(&[0, 1, 2]), Some(7.0));
    assert_eq!(g.path_length(&[0, 2]), None);
    assert!(!g.has_path(0, 4, &BlockedEdges::none()));
    assert_eq!(g.bfs_path(0, 4, &BlockedEdges::none()), None);
    assert_eq!(g.to_petgraph().edge_count(), 2);
}

#[test]
fn unknown_viewpoint_names_scan_and_id() {
    let g = graph(&conn(
        &["a", "b"],
        &[[0.0; 3], [1.0, 0.0, 0.0]],
        &[true, true],
        &[(0, 1)],
    ));
    let e = g.index_of("zzz").unwrap_err();
    assert!(
        matches!(&e, GraphError::UnknownViewpoint { scan, id } if scan == "toy" && id == "zzz")
    );
    assert_eq!(e.to_string(), "scan toy: unknown viewpoint zzz");
    assert!(g.indices_of(&["a", "nope"]).is_err());
    assert_eq!(
        g.blocked_from_ids(&[("b", "a")]).unwrap(),
        BlockedEdges::from_pairs([(0, 1)])
    );
    assert!(g.blocked_from_ids(&[("b", "x")]).is_err());
    assert_eq!(g.indices_of(&["b", "a"]).unwrap(), vec![1, 0]);
}

fn load_err(v: &str) -> GraphError {
    ScanGraph::from_json_str("toy", v, "dir/toy_connectivity.json").unwrap_err()
}

#[test]
fn malformed_json_errors_name_file_index_field() {
    let e = load_err("[{\"image_id\": \"a\", ");
    assert!(matches!(e, GraphError::Json { .. }), "{e}");
    assert!(
        e.to_string()
            .starts_with("dir/toy_connectivity.json: invalid connectivity JSON"),
        "{e}"
    );

    let mut v = conn(
        &["a", "b"],
        &[[0.0; 3], [1.0, 0.0, 0.0]],
        &[true, true],
        &[(0, 1)],
    );
    v[1]["included"] = json!("yes");
    let e = load_err(&v.to_string());
    match &e {
        GraphError::Json {
            file, index, field, ..
        } => {
            assert_eq!(file, "dir/toy_connectivity.json");
            assert_eq!(*index, Some(1));
            assert_eq!(field.as_deref(), Some("included"));
        }
        other => panic!("{other}"),
    }
    assert!(
        e.to_string().contains("at viewpoint 1, field `included`"),
        "{e}"
    );

    let mut v = conn(
        &["a", "b"],
        &[[0.0; 3], [1.0, 0.0, 0.0]],
        &[true, true],
        &[(0, 1)],
    );
    v[0]["pose"][5] = json!(null);
    assert!(
        matches!(load_err(&v.to_string()), GraphError::Json { index: Some(0), field: Some(f), .. } if f == "pose")
    );

    let mut v = conn(
        &["a", "b"],
        &[[0.0; 3], [1.0, 0.0, 0.0]],
        &[true, true],
        &[(0, 1)],
    );
    v[1]["image_id"] = json!(7);
    assert!(
        matches!(load_err(&v.to_string()), GraphError::Json { index: Some(1), field: Some(f), .. } if f == "image_id")
    );

    let mut v = conn(
        &["a", "b"],
        &[[0.0; 3], [1.0, 0.0, 0.0]],
        &[true, true],
        &[(0, 1)],
    );
    v[1].as_object_mut().unwrap().remove("unobstructed");
    let e = load_err(&v.to_string());
    assert!(
        matches!(&e, GraphError::Json { index: Some(1), field: Some(f), .. } if f == "unobstructed"),
        "{e}"
    );
    assert!(e.to_string().contains("missing field"), "{e}");

    let e = load_err("{\"image_id\": \"a\"}");
    assert!(matches!(e, GraphError::Json { index: None, .. }), "{e}");
    let e = load_err("[1]");
    assert!(
        matches!(
            e,
            GraphError::Json {
                index: Some(0),
                field: None,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn wrong_lengths_duplicates_self_loops() {
    let mut v = conn(
        &["a", "b"],
        &[[0.0; 3], [1.0, 0.0, 0.0]],
        &[true, true],
        &[(0, 1)],
    );
    v[1]["pose"] = json!([1, 2, 3]);
    let e = load_err(&v.to_string());
    assert!(
        matches!(
            e,
            GraphError::WrongLength {
                index: 1,
                field: "pose",
                found: 3,
                expected: 16,
                ..
            }
        ),
        "{e}"
    );

    let mut v = conn(
        &["a", "b"],
        &[[0.0; 3], [1.0, 0.0, 0.0]],
        &[true, true],
        &[(0, 1)],
    );
    v[0]["unobstructed"] = json!([false, true, false]);
    let e = load_err(&v.to_string());
    assert!(matches!(
        e,
        GraphError::WrongLength {
            index: 0,
            field: "unobstructed",
            found: 3,
            expected: 2,
            ..
        }
    ));
    assert!(e.to_string().contains("viewpoint 0 (a)"), "{e}");

    let v = conn(
        &["a", "a"],
        &[[0.0; 3], [1.0, 0.0, 0.0]],
        &[true, true],
        &[(0, 1)],
    );
    assert!(matches!(
        load_err(&v.to_string()),
        GraphError::DuplicateViewpoint {
            first: 0,
            second: 1,
            ..
        }
    ));

    let mut v = conn(
        &["a", "b"],
        &[[0.0; 3], [1.0, 0.0, 0.0]],
        &[true, true],
        &[(0, 1)],
    );
    v[1]["unobstructed"][1] = json!(true);
    assert!(matches!(
        load_err(&v.to_string()),
        GraphError::SelfLoop { index: 1, .. }
    ));
}

#[test]
fn asymmetric_matrix_is_rejected_with_indices() {
    let mut v = conn(
        &["a", "b", "c"],
        &[[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
        &[true; 3],
        &[(0, 1)],
    );
    v[1]["unobstructed"][2] = json!(true); // 1 -> 2 but not 2 -> 1
    let e = load_err(&v.to_string());
    assert!(
        matches!(&e, GraphError::Asymmetric { i: 1, j: 2, id_i, id_j, .. } if id_i == "b" && id_j == "c"),
        "{e}"
    );
    assert!(e.to_string().contains("dir/toy_connectivity.json"), "{e}");
    // As in load_nav_graphs, flags towards / from excluded viewpoints are not checked.
    let mut v = conn(
        &["a", "b", "c"],
        &[[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
        &[true, true, false],
        &[(0, 1)],
    );
    v[1]["unobstructed"][2] = json!(true);
    assert_eq!(graph(&v).num_edges(), 1);
}

#[test]
fn file_loading_and_bad_names() {
    let dir = tempfile::tempdir().unwrap();
    let v = conn(
        &["a", "b"],
        &[[0.0; 3], [1.0, 0.0, 0.0]],
        &[true, true],
        &[(0, 1)],
    );
    std::fs::write(dir.path().join("s1_connectivity.json"), v.to_string()).unwrap();
    std::fs::write(dir.path().join("s2_connectivity.json"), v.to_string()).unwrap();
    let g = ScanGraph::load(&dir.path().join("s1_connectivity.json")).unwrap();
    assert_eq!(g.scan(), "s1");
    let all = obvln_graph::load_all(dir.path()).unwrap();
    assert_eq!(all.keys().collect::<Vec<_>>(), vec!["s1", "s2"]);
    std::fs::write(dir.path().join("scans.txt"), "s2\n\n").unwrap();
    assert_eq!(obvln_graph::load_all(dir.path()).unwrap().len(), 1);
    let e = ScanGraph::load(&dir.path().join("s1.json")).unwrap_err();
    assert!(matches!(e, GraphError::BadFileName { .. }));
    let e = ScanGraph::load_scan(dir.path(), "missing").unwrap_err();
    assert!(
        matches!(e, GraphError::Io { .. }) && e.to_string().contains("missing_connectivity.json"),
        "{e}"
    );
    std::fs::write(dir.path().join("scans.txt"), "s2\nmissing\n").unwrap();
    assert!(obvln_graph::load_all(dir.path()).is_err());
}

/// 0:A 1:B 2:C 3:D 4:S with edges A-D, B-C, C-D, B-D, B-S, D-S. networkx node order (first
/// appearance in add_edge calls): A, D, B, C, S. After G.copy() the neighbours of C are [D, B]
/// (D precedes C in node order, B too: sorted by node order) instead of the loaded [B, D]; S gets
/// [D, B] instead of [B, D].
fn copy_order_graph() -> ScanGraph {
    graph(&conn(
        &["A", "B", "C", "D", "S"],
        &[
            [0.0; 3],
            [1.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [3.0, 0.0, 0.0],
            [4.0, 0.0, 0.0],
        ],
        &[true; 5],
        &[(0, 3), (1, 2), (2, 3), (1, 3), (1, 4), (3, 4)],
    ))
}

#[test]
fn networkx_node_and_copy_orders() {
    let g = copy_order_graph();
    assert_eq!(g.nx_node_order(), &[0, 3, 1, 2, 4]);
    assert_eq!(g.neighbors_in(AdjOrder::Loaded, 2), &[1, 3]);
    assert_eq!(g.neighbors_in(AdjOrder::Copied, 2), &[3, 1]);
    assert_eq!(g.neighbors_in(AdjOrder::Copied, 4), &[3, 1]);
    assert_eq!(g.neighbors_in(AdjOrder::Copied, 1), &[3, 2, 4]); // D before B; C, S after
    assert_eq!(g.neighbors_in(AdjOrder::Copied, 3), &[0, 1, 2, 4]);
}

#[test]
fn bfs_tie_break_follows_adjacency_order() {
    let g = copy_order_graph();
    let none = BlockedEdges::none();
    // S -> C: forward expands S (fringes 1 <= 1) to {B, D}; then the reverse fringe {C} is smaller:
    // expanding C meets its first neighbour already in pred: B when loaded, D when copied.
    assert_eq!(g.bfs_path(4, 2, &none), Some(vec![4, 1, 2]));
    assert_eq!(
        g.bfs_path_in(AdjOrder::Copied, 4, 2, &none),
        Some(vec![4, 3, 2])
    );
    // Blocking B-C forces the D route in both orders.
    let b = BlockedEdges::from_pairs([(2, 1)]);
    assert_eq!(g.bfs_path(4, 2, &b), Some(vec![4, 3, 2]));
    assert_eq!(g.bfs_path(2, 2, &b), Some(vec![2]));
    assert!(g.has_path(0, 4, &b));
    // Cutting D off everything but A isolates A+D from the rest.
    let cut = BlockedEdges::from_pairs([(3, 1), (3, 2), (3, 4)]);
    assert_eq!(g.bfs_path(0, 4, &cut), None);
    assert!(!g.has_path(0, 4, &cut) && g.has_path(0, 3, &cut));
    assert_eq!(g.components(&cut), vec![0, 1, 1, 0, 1]);
}

#[test]
fn bfs_meets_in_the_middle_with_smaller_fringe() {
    // Path 0 - 1 - 2 - 3 - 4 with a shortcut-free hub: 0 also links 5, 6, 7 (dead ends).
    // Forward expands 0 -> fringe {1,5,6,7} (4 > 1), so the reverse side expands 4 -> {3},
    // then 3 -> {2} (1 <= 4 still reverse? no: forward is used only when len(fwd) <= len(rev)),
    // reverse again: 2 -> {1}: 1 is in pred -> meet at 1. Path 0,1,2,3,4 either way; check the
    // alternation via a tie: add 2-8-4 ... see below for a case where the meeting order matters.
    let pos: Vec<[f64; 3]> = (0..9).map(|i| [i as f64, 0.0, 0.0]).collect();
    let g = graph(&conn(
        &["0", "1", "2", "3", "4", "5", "6", "7", "8"],
        &pos,
        &[true; 9],
        &[
            (0, 1),
            (1, 2),
            (2, 3),
            (3, 4),
            (0, 5),
            (0, 6),
            (0, 7),
            (2, 8),
            (8, 4),
        ],
    ));
    // 0 -> 4: fwd {1,5,6,7}; rev expands 4: nbrs [3, 8] -> rev {3, 8}; 4 > 2: rev expands 3 -> 2
    // (succ[2]=3, pred? no), 8 -> 2 already in succ; rev {2}; 4 > 1: rev expands 2: nbrs [1,3,8]:
    // 1 in pred -> meet at 1 with succ[2]=3: path 0,1,2,3,4 (the 3 route, seen first from 4).
    assert_eq!(
        g.bfs_path(0, 4, &BlockedEdges::none()),
        Some(vec![0, 1, 2, 3, 4])
    );
    // Reverse direction: 4 -> 0: fwd {4} vs rev {0}: fwd expands 4 -> {3, 8}; 2 > 1: rev expands 0
    // -> {1,5,6,7}; 2 <= 4: fwd expands 3 -> 2 (pred[2]=3), 8 -> 2 seen; fwd {2}; 1 <= 4: expand 2:
    // nbrs [1, ...]: 1 in succ -> meet: 4,3,2,1,0.
    assert_eq!(
        g.bfs_path(4, 0, &BlockedEdges::none()),
        Some(vec![4, 3, 2, 1, 0])
    );
    // Blocking 2-3 leaves 2-8-4.
    assert_eq!(
        g.bfs_path(0, 4, &BlockedEdges::from_pairs([(2, 3)])),
        Some(vec![0, 1, 2, 8, 4])
    );
}

#[test]
fn dijkstra_distances_paths_and_cache() {
    // Square 0(0,0) 1(1,0) 2(1,1) 3(0,1) plus diagonal 0-2 (sqrt 2) and a tail 3-4 (4 at (0,3)).
    let g = graph(&conn(
        &["a", "b", "c", "d", "e"],
        &[
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 3.0, 0.0],
        ],
        &[true; 5],
        &[(0, 1), (1, 2), (2, 3), (3, 0), (0, 2), (3, 4)],
    ));
    let none = BlockedEdges::none();
    let t = g.distances(&none);
    assert_eq!(t.distance(0, 2), 2f64.sqrt());
    assert_eq!(t.path(0, 2), vec![0, 2]);
    assert_eq!(t.distance(1, 4), 4.0); // 1-0-3-4 = 1+1+2 = 1-2-3-4
    // Tie 1-0-3 vs 1-2-3 (both 2.0): from 1, neighbours scanned ascending: 0 (d=1, counter 1) and
    // 2 (d=1, counter 2) are pushed; 0 pops first and sets pred[3] = 0; 2's offer (2.0) is not
    // strictly better, so the path goes through 0.
    assert_eq!(t.path(1, 4), vec![1, 0, 3, 4]);
    assert_eq!(t.distance(2, 2), 0.0);
    assert_eq!(t.path(2, 2), vec![2]);
    let blocked = BlockedEdges::from_pairs([(3, 0), (2, 0)]);
    let tb = g.distances(&blocked);
    assert_eq!(tb.distance(0, 3), 3.0);
    assert_eq!(tb.path(0, 3), vec![0, 1, 2, 3]);
    let cut = BlockedEdges::from_pairs([(3, 4)]);
    assert_eq!(g.distances(&cut).distance(0, 4), f64::INFINITY);
    assert!(g.distances(&cut).path(0, 4).is_empty());
    // cache returns the same table for an equal set
    assert!(std::sync::Arc::ptr_eq(
        &tb,
        &g.distances(&BlockedEdges::from_pairs([(0, 2), (0, 3)]))
    ));
    let sp = g.shortest_from(1, &none);
    assert_eq!(sp.distance(4), 4.0);
    assert_eq!(sp.path_to(4), vec![1, 0, 3, 4]);
    assert_eq!(
        g.dijkstra_path(0, 3, &blocked),
        Some((3.0, vec![0, 1, 2, 3]))
    );
    assert_eq!(g.dijkstra_path(0, 4, &cut), None);
    g.set_cache_capacity(0);
    assert!(!std::sync::Arc::ptr_eq(
        &g.distances(&none),
        &g.distances(&none)
    ));
}

#[test]
fn heading_between_viewpoints() {
    let g = copy_order_graph();
    let (h, e) = heading_elevation(g.position(0), g.position(1)); // +x
    assert!((h - std::f64::consts::FRAC_PI_2).abs() < 1e-12 && e.abs() < 1e-12);
}
