//! Reference and Paper modes on small hand-made graphs (expected values worked out by hand from
//! the released get_block_data.py / step00_block_edge.py logic).

use std::collections::BTreeMap;
use std::sync::Arc;

use obvln_graph::ScanGraph;
use obvln_uno::{
    Fidelity, R2rPath, UnoError, UnoInput, block_edge_list, block_json_bytes, block_json_canonical,
    block_stats, generate, read_r2r_paths,
};
use serde_json::{Value, json};

fn conn(ids: &[&str], pos: &[[f64; 2]], edges: &[(&str, &str)]) -> String {
    let n = ids.len();
    let ix = |s: &str| ids.iter().position(|&x| x == s).unwrap();
    let mut m = vec![vec![false; n]; n];
    for &(a, b) in edges {
        m[ix(a)][ix(b)] = true;
        m[ix(b)][ix(a)] = true;
    }
    Value::Array(
        (0..n)
            .map(|i| {
                json!({"image_id": ids[i], "pose": [1,0,0,pos[i][0],0,1,0,pos[i][1],0,0,1,0,0,0,0,1],
                       "included": true, "unobstructed": m[i]})
            })
            .collect(),
    )
    .to_string()
}

/// A-B-C-D-E along x; hop-short detour C-F-G-D far away (11 m), metric-short detour C-J-K-L-D
/// (4 hops, ~1.35 m); D-I-E detour of the last edge.
fn toy() -> ScanGraph {
    let ids = ["A", "B", "C", "D", "E", "F", "G", "I", "J", "K", "L"];
    let pos = [
        [0.0, 0.0],
        [1.0, 0.0],
        [2.0, 0.0],
        [3.0, 0.0],
        [4.0, 0.0],
        [2.0, 5.0],
        [3.0, 5.0],
        [3.5, -0.5],
        [2.2, 0.3],
        [2.5, 0.4],
        [2.8, 0.3],
    ];
    let edges = [
        ("A", "B"),
        ("B", "C"),
        ("C", "D"),
        ("D", "E"),
        ("C", "F"),
        ("F", "G"),
        ("G", "D"),
        ("D", "I"),
        ("I", "E"),
        ("C", "J"),
        ("J", "K"),
        ("K", "L"),
        ("L", "D"),
    ];
    ScanGraph::from_json_str("toy", &conn(&ids, &pos, &edges), "toy").unwrap()
}

fn input_of(g: ScanGraph, paths: &[(i64, &[&str])]) -> UnoInput {
    let mut graphs = BTreeMap::new();
    graphs.insert(g.scan().to_string(), Arc::new(g));
    let paths = paths
        .iter()
        .map(|(id, p)| R2rPath {
            split: "train".into(),
            scan: "toy".into(),
            path_id: *id,
            path: p.iter().map(|s| s.to_string()).collect(),
        })
        .collect();
    UnoInput::new(graphs, paths).unwrap()
}

fn names(input: &UnoInput, v: &[usize]) -> Vec<String> {
    v.iter()
        .map(|&i| input.paths[0].graph.id(i).to_string())
        .collect()
}

const P: &[&str] = &["A", "B", "C", "D", "E"];

#[test]
fn step00_lists_edges_with_a_detour() {
    let input = input_of(toy(), &[(7, P)]);
    let lists = block_edge_list(&input);
    let g = &input.paths[0].graph;
    let got: Vec<(&str, &str)> = lists[0].iter().map(|&(a, b)| (g.id(a), g.id(b))).collect();
    assert_eq!(got, vec![("C", "D"), ("D", "E")]);
}

#[test]
fn reference_block_1_quirks() {
    let input = input_of(toy(), &[(7, P)]);
    let set = generate(&input, 1, Fidelity::Reference).unwrap();
    let e = &set.per_path[0];
    assert_eq!(e.len(), 2); // A-B and B-C have no detour
    // C-D blocked: the hop-shortest detour is C-F-G-D (3 hops, 11 m) not C-J-K-L-D (4 hops).
    // new_path skips D (not adjacent to A, B, C in G - CD) but the detour's nodes put E in reach.
    assert_eq!(names(&input, &e[0].new_path), ["A", "B", "C", "E"]);
    assert_eq!(
        names(&input, &e[0].original_path),
        ["A", "B", "C", "D", "E"]
    );
    assert_eq!(
        names(&input, &e[0].detailed_path),
        ["A", "B", "C", "F", "G", "D", "E"]
    );
    // D-E blocked: detour D-I-E; the goal E is never appended to new_path.
    assert_eq!(names(&input, &e[1].new_path), ["A", "B", "C", "D"]);
    assert_eq!(
        names(&input, &e[1].detailed_path),
        ["A", "B", "C", "D", "I", "E"]
    );
    let st = block_stats(&input, &set);
    assert_eq!(
        (st.num, st.min_len, st.max_len, st.new_path_lacks_goal),
        (2, 6, 7, 1)
    );
    assert!((st.mean_len - 6.5).abs() < 1e-12);
}

#[test]
fn reference_block_2_accumulates_index_shifts() {
    let input = input_of(toy(), &[(7, P)]);
    let set = generate(&input, 2, Fidelity::Reference).unwrap();
    let e = &set.per_path[0];
    assert_eq!(e.len(), 1); // only (C-D, D-E) of the 6 combinations is valid
    assert_eq!(
        names(
            &input,
            &e[0]
                .comb
                .iter()
                .flat_map(|&(a, b)| [a, b])
                .collect::<Vec<_>>()
        ),
        ["C", "D", "D", "E"]
    );
    // C: reach {A,B,C,F}; D unreachable: detour C-F-G-D adds F,G,D (+ neighbours G, I);
    // E unreachable: detour C-F-G-D-I-E, stops at the goal; new_path stays A,B,C.
    assert_eq!(names(&input, &e[0].new_path), ["A", "B", "C"]);
    assert_eq!(
        names(&input, &e[0].detailed_path),
        ["A", "B", "C", "F", "G", "D", "I", "E"]
    );
    assert!(generate(&input, 3, Fidelity::Reference).unwrap().per_path[0].is_empty());
    assert!(generate(&input, 5, Fidelity::Reference).unwrap().per_path[0].is_empty());
    assert!(matches!(
        generate(&input, 0, Fidelity::Reference),
        Err(UnoError::BadBlockCount(0))
    ));
}

#[test]
fn paper_mode_uses_metric_detours_and_walkable_path() {
    let input = input_of(toy(), &[(7, P)]);
    let set = generate(&input, 1, Fidelity::Paper).unwrap();
    let e = &set.per_path[0];
    assert_eq!(e.len(), 2);
    assert_eq!(
        names(&input, &e[0].detailed_path),
        ["A", "B", "C", "J", "K", "L", "D", "E"]
    );
    assert_eq!(e[0].new_path, e[0].detailed_path);
    assert_eq!(names(&input, &e[0].original_path), P);
    assert_eq!(
        names(&input, &e[1].new_path),
        ["A", "B", "C", "D", "I", "E"]
    );
    // Every consecutive pair of the episode path is an unblocked edge.
    for entry in e {
        for w in entry.new_path.windows(2) {
            assert!(input.paths[0].graph.has_edge(w[0], w[1]));
            assert!(
                !entry
                    .comb
                    .iter()
                    .any(|&(a, b)| (a, b) == (w[0], w[1]) || (b, a) == (w[0], w[1]))
            );
        }
    }
    let set2 = generate(&input, 2, Fidelity::Paper).unwrap();
    assert_eq!(
        names(&input, &set2.per_path[0][0].new_path),
        ["A", "B", "C", "J", "K", "L", "D", "I", "E"]
    );
    assert_eq!(block_stats(&input, &set).new_path_lacks_goal, 0);
}

#[test]
fn paper_mode_applies_the_length_limit_to_the_real_path() {
    // Path A-B-C; A-B's only detour is a 13-node chain: real path 16 nodes > 10 + 5.
    let mut ids = vec!["A".to_string(), "B".to_string(), "C".to_string()];
    let mut edges = vec![
        ("A".to_string(), "B".to_string()),
        ("B".to_string(), "C".to_string()),
    ];
    let mut prev = "A".to_string();
    for k in 1..=13 {
        let x = format!("x{k}");
        edges.push((prev.clone(), x.clone()));
        ids.push(x.clone());
        prev = x;
    }
    edges.push((prev, "B".to_string()));
    let pos: Vec<[f64; 2]> = (0..ids.len()).map(|i| [i as f64, (i % 3) as f64]).collect();
    let id_refs: Vec<&str> = ids.iter().map(String::as_str).collect();
    let edge_refs: Vec<(&str, &str)> = edges
        .iter()
        .map(|(a, b)| (a.as_str(), b.as_str()))
        .collect();
    let g = ScanGraph::from_json_str("toy", &conn(&id_refs, &pos, &edge_refs), "toy").unwrap();
    let input = input_of(g, &[(1, &["A", "B", "C"])]);
    let r = generate(&input, 1, Fidelity::Reference).unwrap();
    assert_eq!(r.per_path[0].len(), 1);
    assert_eq!(r.per_path[0][0].detailed_path.len(), 16);
    // Reference: A; B is behind the block; the chain puts C (B's neighbour) in reach.
    assert_eq!(names(&input, &r.per_path[0][0].new_path), ["A", "C"]);
    assert_eq!(block_stats(&input, &r).longer_than_limit, 1);
    assert!(generate(&input, 1, Fidelity::Paper).unwrap().per_path[0].is_empty());
}

#[test]
fn json_layout_matches_python_json_dump() {
    // path_ids 10 and 9: the reference sorts int keys numerically (9 before 10); the canonical
    // (re-loaded, string-key) form sorts them as strings.
    let input = input_of(toy(), &[(10, &["A", "B"]), (9, &["C", "D"])]);
    let set = generate(&input, 1, Fidelity::Reference).unwrap();
    let text = String::from_utf8(block_json_bytes(&input, &set)).unwrap();
    let want = r#"{
    "toy": {
        "9": [
            [
                [
                    [
                        "C",
                        "D"
                    ]
                ],
                [
                    "C"
                ],
                [
                    "C",
                    "D"
                ],
                [
                    "C",
                    "F",
                    "G",
                    "D"
                ]
            ]
        ],
        "10": []
    }
}"#;
    assert_eq!(text, want);
    let canon = String::from_utf8(block_json_canonical(&input, &set)).unwrap();
    assert!(
        canon.starts_with(r#"{"toy":{"10":[],"9":[[[["C","D"]],["C"]"#),
        "{canon}"
    );
}

#[test]
fn input_errors() {
    let mut graphs = BTreeMap::new();
    graphs.insert("toy".to_string(), Arc::new(toy()));
    let p = |id: i64, split: &str, scan: &str, path: &[&str]| R2rPath {
        split: split.into(),
        scan: scan.into(),
        path_id: id,
        path: path.iter().map(|s| s.to_string()).collect(),
    };
    let e = UnoInput::new(
        graphs.clone(),
        vec![p(1, "train", "toy", P), p(1, "val_seen", "toy", P)],
    )
    .unwrap_err();
    assert!(
        matches!(&e, UnoError::DuplicatePathId { path_id: 1, first, second } if first == "train" && second == "val_seen")
    );
    let e = UnoInput::new(graphs.clone(), vec![p(1, "train", "nope", P)]).unwrap_err();
    assert!(matches!(e, UnoError::UnknownScan { .. }), "{e}");
    let e = UnoInput::new(graphs.clone(), vec![p(1, "train", "toy", &["A", "Q"])]).unwrap_err();
    assert!(
        matches!(&e, UnoError::NotANode { vp, .. } if vp == "Q"),
        "{e}"
    );
    let e = UnoInput::new(graphs.clone(), vec![p(1, "train", "toy", &["A", "C"])]).unwrap_err();
    assert!(e.to_string().contains("A -> C is not an edge"), "{e}");
    // A path using the same edge twice cannot have both copies blocked (networkx would raise).
    let input = UnoInput::new(graphs, vec![p(1, "train", "toy", &["C", "D", "C"])]).unwrap();
    assert!(matches!(
        generate(&input, 2, Fidelity::Reference),
        Err(UnoError::RepeatedEdge { .. })
    ));
}

#[test]
fn r2r_reader_names_file_and_item() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("R2R_train.json"),
        r#"[{"scan":"toy","path_id":3,"path":["A","B"],"heading":1.0}]"#,
    )
    .unwrap();
    let got = read_r2r_paths(dir.path(), &["train"]).unwrap();
    assert_eq!(got[0].path_id, 3);
    assert_eq!(got[0].path, ["A", "B"]);
    std::fs::write(
        dir.path().join("R2R_val_seen.json"),
        r#"[{"scan":"toy","path":["A"]}, {}]"#,
    )
    .unwrap();
    let e = read_r2r_paths(dir.path(), &["val_seen"]).unwrap_err();
    assert!(matches!(&e, UnoError::BadItem { index: 0, .. }), "{e}");
    assert!(
        e.to_string().contains("R2R_val_seen.json") && e.to_string().contains("path_id"),
        "{e}"
    );
    assert!(
        read_r2r_paths(dir.path(), &["val_unseen"])
            .unwrap_err()
            .to_string()
            .contains("R2R_val_unseen")
    );
}
