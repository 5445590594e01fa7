//! End-to-end checks of a generated synthetic data root: determinism, Matterport/R2R formats as
//! the real loaders read them, splits, features, tokenizer, and learnability.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use obvln_graph::{BlockedEdges, ScanGraph};
use obvln_synth::{Concept, SynthConfig, World, generate, paths, vocab};
use safetensors::SafeTensors;
use serde_json::Value;

fn read_json(p: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

fn tiny(seed: u64) -> SynthConfig {
    SynthConfig {
        dim: 32,
        ..SynthConfig::tiny(seed)
    }
}

#[test]
fn same_seed_same_bytes_other_seed_differs() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    let sa = generate(&tiny(5), &a).unwrap();
    let sb = generate(&tiny(5), &b).unwrap();
    let sc = generate(&tiny(6), &c).unwrap();
    assert_eq!(sa.files, sb.files);
    assert_eq!(
        std::fs::read(a.join("manifest.json")).unwrap(),
        std::fs::read(b.join("manifest.json")).unwrap()
    );
    for rel in sa.files.keys() {
        assert_eq!(
            std::fs::read(a.join(rel)).unwrap(),
            std::fs::read(b.join(rel)).unwrap(),
            "{rel}"
        );
    }
    let differ = [
        "features/views.safetensors",
        "R2R/R2R_train.json",
        "connectivity/scans.txt",
    ];
    for rel in differ {
        assert_ne!(sa.files.get(rel), sc.files.get(rel), "{rel}");
    }
    // The manifest's checksums are those of the files.
    let m = read_json(&a.join("manifest.json"));
    assert_eq!(m["sha256"].as_object().unwrap().len(), sa.files.len());
    assert_eq!(m["seed"], 5);
}

#[test]
fn output_replaces_root_atomically_and_bad_target_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("synthetic");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("stale.txt"), "old").unwrap();
    generate(&tiny(1), &out).unwrap();
    assert!(!out.join("stale.txt").exists());
    assert!(out.join("manifest.json").is_file());
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into())
        .collect();
    assert_eq!(names, ["synthetic"]);
    // A parent that is a file: error naming the path, nothing left behind.
    let blocker = dir.path().join("file");
    std::fs::write(&blocker, "x").unwrap();
    let err = generate(&tiny(1), &blocker.join("out")).unwrap_err();
    assert!(err.to_string().contains("file"), "{err}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    // Invalid configs are refused before writing anything.
    let bad = SynthConfig {
        val_unseen_buildings: 12,
        ..tiny(1)
    };
    assert!(
        generate(&bad, &dir.path().join("x"))
            .unwrap_err()
            .to_string()
            .contains("val_unseen_buildings")
    );
    assert!(!dir.path().join("x").exists());
}

struct Root {
    _dir: tempfile::TempDir,
    path: std::path::PathBuf,
    cfg: SynthConfig,
}

fn root(seed: u64) -> Root {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("synthetic");
    let cfg = tiny(seed);
    generate(&cfg, &path).unwrap();
    Root {
        _dir: dir,
        path,
        cfg,
    }
}

fn load_graphs(root: &Path) -> BTreeMap<String, ScanGraph> {
    let scans = std::fs::read_to_string(root.join("connectivity/scans.txt")).unwrap();
    scans
        .lines()
        .map(|s| {
            (
                s.to_string(),
                ScanGraph::load(&root.join(format!("connectivity/{s}_connectivity.json"))).unwrap(),
            )
        })
        .collect()
}

#[test]
fn connectivity_loads_connected_with_real_looking_poses() {
    let r = root(2);
    let graphs = load_graphs(&r.path);
    assert_eq!(graphs.len(), r.cfg.buildings);
    for (scan, g) in &graphs {
        assert_eq!(scan.len(), 11);
        assert_eq!(g.num_nodes(), g.len(), "{scan}: every viewpoint is a node");
        let d = g.distances(&BlockedEdges::none());
        for i in 0..g.len() {
            assert_eq!(g.id(i).len(), 32);
            assert!(g.id(i).chars().all(|c| c.is_ascii_hexdigit()));
            assert!(d.distance(0, i).is_finite(), "{scan}: {i} unreachable");
            for &(j, w) in g.neighbors(i) {
                assert!((0.3..=3.5).contains(&w), "{scan}: edge {i}-{j} of {w} m");
            }
        }
    }
    // Pose: orthonormal rotation with the camera y axis pointing down, translation = position.
    let scan = graphs.keys().next().unwrap();
    let items = read_json(
        &r.path
            .join(format!("connectivity/{scan}_connectivity.json")),
    );
    for it in items.as_array().unwrap() {
        let p: Vec<f64> = it["pose"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(p.len(), 16);
        assert_eq!(&p[12..], &[0.0, 0.0, 0.0, 1.0]);
        assert_eq!([p[1], p[5], p[9]], [0.0, 0.0, -1.0]);
        assert!((p[0] * p[0] + p[4] * p[4] - 1.0).abs() < 1e-5);
        let h = it["height"].as_f64().unwrap();
        assert!((1.4..1.6).contains(&h));
        let n = items.as_array().unwrap().len();
        assert_eq!(it["unobstructed"].as_array().unwrap().len(), n);
        assert_eq!(it["visible"].as_array().unwrap().len(), n);
    }
}

#[test]
fn r2r_splits_are_shortest_paths_with_unique_ids() {
    let r = root(3);
    let graphs = load_graphs(&r.path);
    let mut ids = BTreeSet::new();
    let mut scans_of: BTreeMap<&str, BTreeSet<String>> = BTreeMap::new();
    let mut seen_paths = BTreeSet::new();
    for split in ["train", "val_seen", "val_unseen"] {
        let data = read_json(&r.path.join(format!("R2R/R2R_{split}.json")));
        let items = data.as_array().unwrap();
        assert!(!items.is_empty(), "{split}");
        for it in items {
            let scan = it["scan"].as_str().unwrap().to_string();
            let g = &graphs[&scan];
            assert!(
                ids.insert(it["path_id"].as_u64().unwrap()),
                "duplicate path_id"
            );
            let path: Vec<&str> = it["path"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_str().unwrap())
                .collect();
            assert!((4..=7).contains(&path.len()), "{path:?}");
            let idx = g.indices_of(&path).unwrap();
            let len = g
                .path_length(&idx)
                .expect("consecutive viewpoints are edges");
            let d = g.distances(&BlockedEdges::none());
            assert!(
                (len - d.distance(idx[0], idx[idx.len() - 1])).abs() < 1e-9,
                "not a shortest path"
            );
            assert!((5.0..=20.0).contains(&len));
            assert!((it["distance"].as_f64().unwrap() - len).abs() <= 0.005 + 1e-9);
            let heading = it["heading"].as_f64().unwrap();
            assert!((0.0..std::f64::consts::TAU).contains(&heading));
            assert_eq!(it["instructions"].as_array().unwrap().len(), 3);
            assert!(
                seen_paths.insert((scan.clone(), path.join(","))),
                "path repeated"
            );
            scans_of.entry(split).or_default().insert(scan);
        }
    }
    assert!(scans_of["val_seen"].is_subset(&scans_of["train"]));
    assert!(scans_of["val_unseen"].is_disjoint(&scans_of["train"]));
    assert_eq!(scans_of["val_unseen"].len(), r.cfg.val_unseen_buildings);
}

#[test]
fn features_tokenizer_and_block_lists_match_the_annotations() {
    let r = root(4);
    let graphs = load_graphs(&r.path);
    let dim = r.cfg.dim;
    let views = std::fs::read(r.path.join("features/views.safetensors")).unwrap();
    let views = SafeTensors::deserialize(&views).unwrap();
    let total: usize = graphs.values().map(|g| g.len()).sum();
    assert_eq!(views.len(), total);
    for (scan, g) in &graphs {
        for i in 0..g.len() {
            let t = views.tensor(&format!("{scan}_{}", g.id(i))).unwrap();
            assert_eq!(t.shape(), [36, dim]);
            assert_eq!(t.dtype(), safetensors::Dtype::F32);
        }
    }
    // Every blockable edge of block_edge_list.json has inpainted views in both directions, which
    // differ from the normal views only in some views.
    let blocks = read_json(&r.path.join("R2R-UNO/block_edge_list.json"));
    let inpaint = std::fs::read(r.path.join("features/inpaint.safetensors")).unwrap();
    let inpaint = SafeTensors::deserialize(&inpaint).unwrap();
    let mut expected = 0;
    for (scan, per_path) in blocks.as_object().unwrap() {
        let g = &graphs[scan];
        for (pid, edges) in per_path.as_object().unwrap() {
            for e in edges.as_array().unwrap() {
                let (a, b) = (e[0].as_str().unwrap(), e[1].as_str().unwrap());
                let (ia, ib) = (g.index_of(a).unwrap(), g.index_of(b).unwrap());
                assert!(g.has_edge(ia, ib));
                let mut blocked = BlockedEdges::none();
                blocked.insert(ia, ib);
                assert!(
                    g.has_path(ia, ib, &blocked),
                    "blockable edge must have a detour"
                );
                for (here, other) in [(a, b), (b, a)] {
                    let t = inpaint
                        .tensor(&format!("{scan}_{pid}_{here}_{other}"))
                        .unwrap();
                    assert_eq!(t.shape(), [36, dim]);
                    let normal = views.tensor(&format!("{scan}_{here}")).unwrap();
                    let changed = (0..36)
                        .filter(|ix| {
                            t.data()[ix * dim * 4..(ix + 1) * dim * 4]
                                != normal.data()[ix * dim * 4..(ix + 1) * dim * 4]
                        })
                        .count();
                    assert!((1..=12).contains(&changed), "{changed} views changed");
                    expected += 1;
                }
            }
        }
    }
    assert_eq!(inpaint.len(), expected);
    // The files open in obvln-data's memory-mapped store, as the environment reads them.
    use obvln_data::features::{FeatureStore, InpaintStore, SafetensorsFeatureStore};
    let store = SafetensorsFeatureStore::open(&r.path.join("features/views.safetensors")).unwrap();
    assert_eq!(FeatureStore::dim(&store), dim);
    let (scan, g) = graphs.iter().next().unwrap();
    let v = store.views(scan, g.id(0)).unwrap();
    let raw = views.tensor(&format!("{scan}_{}", g.id(0))).unwrap();
    assert_eq!(
        v[5 * dim + 3].to_le_bytes(),
        raw.data()[(5 * dim + 3) * 4..(5 * dim + 4) * 4]
    );
    let ip = SafetensorsFeatureStore::open(&r.path.join("features/inpaint.safetensors")).unwrap();
    let (scan, per_path) = blocks.as_object().unwrap().iter().next().unwrap();
    let (pid, edges) = per_path.as_object().unwrap().iter().next().unwrap();
    let (a, b) = (edges[0][0].as_str().unwrap(), edges[0][1].as_str().unwrap());
    assert!(ip.inpainted(scan, pid, b, a).unwrap().is_some());
    assert!(ip.inpainted(scan, pid, a, a).unwrap().is_none());
    // obvln-uno's step00 list agrees with the generator's own blockable-edge search.
    let world = World::build(&r.cfg).unwrap();
    for e in &world.episodes {
        let b = &world.buildings[e.building];
        let mine: Vec<Value> = world
            .blockable_edges(e.building, &e.path)
            .iter()
            .map(|&(x, y)| serde_json::json!([b.viewpoints[x].id, b.viewpoints[y].id]))
            .collect();
        let theirs = &blocks[&b.scan][e.path_id.to_string()];
        if mine.is_empty() {
            assert!(theirs.is_null());
        } else {
            assert_eq!(theirs.as_array().unwrap(), &mine);
        }
    }
    // obvln-data's annotation loaders read the R2R splits (unique path_ids) and the block lists.
    let ann = obvln_data::annotations::load_splits(
        &r.path.join("R2R"),
        &["train", "val_seen", "val_unseen"],
    )
    .unwrap();
    assert_eq!(ann.len(), world.episodes.len());
    obvln_data::annotations::load_redundant_edges(&r.path.join("R2R-UNO/block_edge_list.json"))
        .unwrap();
    for n in 1..=3 {
        let f = r
            .path
            .join("R2R-UNO")
            .join(obvln_data::annotations::block_file_name(n));
        obvln_data::annotations::load_block_set(&f, Some(n)).unwrap();
    }
    // Block-1/2/3 sets: every R2R path has a key; entries are [comb, new_path, original, detailed].
    for n in 1..=3 {
        let set = read_json(&r.path.join(format!("R2R-UNO/block_{n}_edge_list.json")));
        let keys: usize = set
            .as_object()
            .unwrap()
            .values()
            .map(|m| m.as_object().unwrap().len())
            .sum();
        assert_eq!(keys, world.episodes.len());
        let entries: usize = set
            .as_object()
            .unwrap()
            .values()
            .flat_map(|m| m.as_object().unwrap().values())
            .map(|l| {
                for entry in l.as_array().unwrap() {
                    assert_eq!(entry.as_array().unwrap().len(), 4);
                    assert_eq!(entry[0].as_array().unwrap().len(), n);
                }
                l.as_array().unwrap().len()
            })
            .sum();
        assert!(entries > 0, "block_{n} is empty");
    }
    // The tokenizer knows every instruction word.
    let tok =
        obvln_data::tokenizer::BertTokenizer::from_file(&r.path.join("tokenizer/tokenizer.json"))
            .unwrap();
    let unk = tok.token_to_id("[UNK]").unwrap();
    for split in ["train", "val_seen", "val_unseen"] {
        for it in read_json(&r.path.join(format!("R2R/R2R_{split}.json")))
            .as_array()
            .unwrap()
        {
            for ins in it["instructions"].as_array().unwrap() {
                let ids = tok.encode(ins.as_str().unwrap()).unwrap();
                assert!(!ids.contains(&unk), "{ins}");
                assert_eq!(ids[0], tok.cls_id());
                assert_eq!(*ids.last().unwrap(), tok.sep_id());
            }
        }
    }
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Learnability: a scripted policy that reads the landmark words of the instruction in order and
/// moves, for each, to the neighbour whose candidate view feature best matches the landmark's
/// embedding, then stops — against a random walk of the same number of steps. Success: the final
/// viewpoint within 3 m (shortest-path distance) of the goal, on val_unseen.
#[test]
fn scripted_policy_beats_random_walk_on_val_unseen() {
    let cfg = SynthConfig {
        val_unseen_paths_per_building: 20,
        ..SynthConfig::tiny(11)
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("synthetic");
    generate(&cfg, &out).unwrap();
    let world = World::build(&cfg).unwrap();
    let graphs = load_graphs(&out);
    let feats = std::fs::read(out.join("features/views.safetensors")).unwrap();
    let feats = SafeTensors::deserialize(&feats).unwrap();
    let tok =
        obvln_data::tokenizer::BertTokenizer::from_file(&out.join("tokenizer/tokenizer.json"))
            .unwrap();
    let dim = cfg.dim;
    let view = |scan: &str, vp: &str, ix: usize| -> Vec<f32> {
        let t = feats.tensor(&format!("{scan}_{vp}")).unwrap();
        t.data()[ix * dim * 4..(ix + 1) * dim * 4]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let mut rng_state = 0x1234_5678_9abc_def0u64;
    let mut next_rand = |n: usize| {
        rng_state ^= rng_state << 13;
        rng_state ^= rng_state >> 7;
        rng_state ^= rng_state << 17;
        (rng_state % n as u64) as usize
    };
    let (mut scripted_ok, mut random_ok, mut n) = (0, 0, 0);
    for it in read_json(&out.join("R2R/R2R_val_unseen.json"))
        .as_array()
        .unwrap()
    {
        let scan = it["scan"].as_str().unwrap();
        let g = &graphs[scan];
        let d = g.distances(&BlockedEdges::none());
        let path: Vec<&str> = it["path"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        let (start, goal) = (
            g.index_of(path[0]).unwrap(),
            g.index_of(path[path.len() - 1]).unwrap(),
        );
        for ins in it["instructions"].as_array().unwrap() {
            let words: Vec<String> = tok.tokens(ins.as_str().unwrap()).unwrap();
            let (moves, _goal) = paths::parse_instruction(&words);
            assert!(!moves.is_empty(), "{ins}");
            let mut cur = start;
            for m in &moves {
                let target: &[f32] = world.embeddings.concept(*m);
                let best = g
                    .neighbors(cur)
                    .iter()
                    .map(|&(nb, _)| {
                        let (h, e) =
                            obvln_graph::heading_elevation(g.position(cur), g.position(nb));
                        let ix = obvln_synth::view_index(h, e);
                        (dot(&view(scan, g.id(cur), ix), target), nb)
                    })
                    .fold(
                        (f32::NEG_INFINITY, cur),
                        |acc, x| if x.0 > acc.0 { x } else { acc },
                    );
                cur = best.1;
            }
            scripted_ok += usize::from(d.distance(cur, goal) < 3.0);
            let mut cur = start;
            for _ in 0..moves.len() {
                let nbs = g.neighbors(cur);
                cur = nbs[next_rand(nbs.len())].0;
            }
            random_ok += usize::from(d.distance(cur, goal) < 3.0);
            n += 1;
        }
    }
    let (sr, rr) = (scripted_ok as f64 / n as f64, random_ok as f64 / n as f64);
    eprintln!("val_unseen instructions {n}: scripted SR {sr:.3}, random-walk SR {rr:.3}");
    assert!(n >= 100, "{n}");
    assert!(sr >= 0.7, "scripted SR {sr}");
    assert!(sr >= rr + 0.35, "scripted {sr} vs random {rr}");
}

#[test]
fn in_memory_world_matches_files_and_vocab() {
    let cfg = tiny(8);
    let world = World::build(&cfg).unwrap();
    let b = &world.buildings[0];
    let vp = &b.viewpoints[0];
    let seen = world.visible(&b.scan, &vp.id, 12).unwrap();
    assert!(seen.iter().any(|(c, _)| matches!(c, Concept::Room(_))));
    // Embeddings are unit vectors of the configured dimension.
    for e in world
        .embeddings
        .objects
        .iter()
        .chain(&world.embeddings.rooms)
    {
        assert_eq!(e.len(), cfg.dim);
        assert!((dot(e, e) - 1.0).abs() < 1e-4);
    }
    assert_eq!(world.embeddings.objects.len(), vocab::OBJECTS.len());
    // Every instruction word is in the vocabulary, and each names at least one move.
    let words: BTreeSet<String> = vocab::vocabulary().into_iter().collect();
    for e in &world.episodes {
        for ins in &e.instructions {
            let ws = vocab::words(ins);
            for w in &ws {
                assert!(words.contains(w), "{w} in {ins}");
            }
            let (moves, goal) = paths::parse_instruction(&ws);
            assert_eq!(moves.len(), e.path.len() - 1, "{ins}");
            assert!(goal.is_some(), "{ins}");
        }
    }
}
