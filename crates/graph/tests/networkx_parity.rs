//! Expected values computed by networkx 2.6.3 (the version the reference pins) on small random
//! graphs and two real scans: `nx.shortest_path` on the loaded graph and on `G.copy()` minus some
//! edges, `single_source_dijkstra_path(_length)`, node order and copied adjacency.

use obvln_graph::{AdjOrder, BlockedEdges, ScanGraph};
use serde_json::Value;

/// This package's directory, read at run time (cargo sets it for tests): a test binary reused
/// from a shared target dir built in another checkout must still read this checkout's fixtures.
fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")))
}

fn fixture(name: &str) -> Value {
    let p = manifest_dir().join("tests/fixtures").join(name);
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn ids(g: &ScanGraph, v: &Value) -> Option<Vec<usize>> {
    v.as_array().map(|a| {
        a.iter()
            .map(|x| g.index_of(x.as_str().unwrap()).unwrap())
            .collect()
    })
}

fn blocked(g: &ScanGraph, v: &Value) -> BlockedEdges {
    BlockedEdges::from_pairs(v.as_array().unwrap().iter().map(|e| {
        (
            g.index_of(e[0].as_str().unwrap()).unwrap(),
            g.index_of(e[1].as_str().unwrap()).unwrap(),
        )
    }))
}

#[test]
fn small_random_graphs_match_networkx() {
    let graphs = fixture("nx_small_graphs.json");
    let mut checked = 0;
    for (k, case) in graphs.as_array().unwrap().iter().enumerate() {
        let g =
            ScanGraph::from_json_str("g", &case["connectivity"].to_string(), "fixture").unwrap();
        assert_eq!(
            Some(g.nx_node_order().to_vec()),
            ids(&g, &case["node_order"]),
            "graph {k}"
        );
        for (vp, nbrs) in case["copied_adj"].as_object().unwrap() {
            let i = g.index_of(vp).unwrap();
            let got: Vec<usize> = g
                .neighbors_in(AdjOrder::Copied, i)
                .iter()
                .map(|&j| j as usize)
                .collect();
            assert_eq!(Some(got), ids(&g, nbrs), "graph {k} node {vp}");
        }
        for c in case["cases"].as_array().unwrap() {
            let (a, b) = (
                g.index_of(c["a"].as_str().unwrap()).unwrap(),
                g.index_of(c["b"].as_str().unwrap()).unwrap(),
            );
            let bl = blocked(&g, &c["blocked"]);
            assert_eq!(
                g.bfs_path(a, b, &bl),
                ids(&g, &c["loaded"]),
                "graph {k} {c}"
            );
            assert_eq!(
                g.bfs_path_in(AdjOrder::Copied, a, b, &bl),
                ids(&g, &c["copied"]),
                "graph {k} {c}"
            );
            assert_eq!(g.has_path(a, b, &bl), !c["loaded"].is_null());
            checked += 1;
        }
    }
    assert!(checked > 500, "{checked}");
}

#[test]
#[ignore = "needs VLN_DATA_DIR: the real Matterport3D + R2R data (cargo test -- --include-ignored)"]
fn real_scans_match_networkx() {
    let dir = obvln_io::require_real_data("real_scans_match_networkx");
    let fx = fixture("nx_real_scans.json");
    for (scan, f) in fx.as_object().unwrap() {
        let g = ScanGraph::load_scan(&dir.join("connectivity"), scan).unwrap();
        assert_eq!(g.num_nodes() as u64, f["num_nodes"].as_u64().unwrap());
        assert_eq!(g.num_edges() as u64, f["num_edges"].as_u64().unwrap());
        for c in f["bfs_copied"].as_array().unwrap() {
            let (a, b) = (
                g.index_of(c["a"].as_str().unwrap()).unwrap(),
                g.index_of(c["b"].as_str().unwrap()).unwrap(),
            );
            assert_eq!(
                g.bfs_path_in(AdjOrder::Copied, a, b, &blocked(&g, &c["blocked"])),
                ids(&g, &c["copied"]),
                "{scan} {c}"
            );
        }
        for c in f["dijkstra"].as_array().unwrap() {
            let a = g.index_of(c["a"].as_str().unwrap()).unwrap();
            let bl = blocked(&g, &c["blocked"]);
            let table = g.distances(&bl);
            let sp = g.shortest_from(a, &bl);
            for t in c["targets"].as_array().unwrap() {
                let b = g.index_of(t[0].as_str().unwrap()).unwrap();
                match t[1].as_f64() {
                    // bit-exact: same float operations as networkx
                    Some(d) => {
                        assert_eq!(
                            table.distance(a, b).to_bits(),
                            d.to_bits(),
                            "{scan} {a}->{b}"
                        );
                        assert_eq!(sp.distance(b).to_bits(), d.to_bits());
                        assert_eq!(Some(table.path(a, b)), ids(&g, &t[2]), "{scan} {a}->{b}");
                        assert_eq!(g.dijkstra_path(a, b, &bl).map(|p| p.1), ids(&g, &t[2]));
                    }
                    None => assert_eq!(table.distance(a, b), f64::INFINITY),
                }
            }
        }
    }
}

#[test]
#[ignore = "needs VLN_DATA_DIR: the real Matterport3D + R2R data (cargo test -- --include-ignored)"]
fn all_real_scans_counts() {
    let dir = obvln_io::require_real_data("all_real_scans_counts");
    let all = obvln_graph::load_all(&dir.join("connectivity")).unwrap();
    assert_eq!(all.len(), 90);
    let included: usize = all
        .values()
        .map(|g| g.viewpoints().iter().filter(|v| v.included).count())
        .sum();
    let nodes: usize = all.values().map(|g| g.num_nodes()).sum();
    let edges: usize = all.values().map(|g| g.num_edges()).sum();
    let panos: usize = all.values().map(|g| g.len()).sum();
    assert_eq!(
        (panos, included, nodes, edges),
        (10_800, 10_567, 10_559, 21_468)
    );
}
