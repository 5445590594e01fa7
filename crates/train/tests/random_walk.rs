//! The random-walk baseline on a small synthetic world: walks of the obstructed graph, one move
//! per path hop, seeded.

use std::path::Path;

use train::Config;

fn setup(tmp: &Path, graph: &str, fidelity: &str) -> (Config, train::data::Data) {
    let root = tmp.join("synthetic");
    if !root.exists() {
        let cfg = obvln_synth::SynthConfig::small(11);
        obvln_synth::generate(&cfg, &root).unwrap();
    }
    let text = format!(
        "name = \"r\"\nfidelity = \"{fidelity}\"\n[data]\nroot = \"{}\"\ntrain_blocks = [1, 2, 3]\neval_blocks = [1]\n\
         eval_splits = [\"val_unseen\"]\nmax_instr_len = 40\n[model]\npreset = \"tiny\"\n[agent]\n\
         max_action_len = 12\ngraph = \"{graph}\"\n",
        root.display()
    );
    let cfg = Config::from_toml(&text, Path::new("t.toml")).unwrap();
    let data = train::data::load(&cfg, true).unwrap();
    (cfg, data)
}

#[test]
fn random_walk_baseline_walks_the_obstructed_graph_for_the_path_hop_count() {
    let tmp = tempfile::tempdir().unwrap();
    let (cfg, data) = setup(tmp.path(), "vanilla", "reference");
    let eps: Vec<obvln_env::Episode> = data
        .eval
        .values()
        .flat_map(|sets| sets.values().flatten().cloned())
        .collect();
    assert!(
        eps.iter().any(|e| !e.blocked.is_empty()),
        "no obstructed episode"
    );
    let a = train::eval::random_walk_episodes(&data, &cfg, &eps, 7).unwrap();
    assert_eq!(a.len(), eps.len());
    for (ep, (id, traj, m)) in eps.iter().zip(&a) {
        assert_eq!(id, &ep.instr_id);
        assert_eq!(traj[0], ep.path[0]);
        assert_eq!(traj.len(), ep.r2r_path.len(), "{id}: one move per path hop");
        assert!(data.world.is_walk(ep, traj), "{id}: not a walk: {traj:?}");
        assert!(
            m.trajectory_lengths > 0.0 && m.nav_error.is_finite(),
            "{id}: {m:?}"
        );
    }
    // seeded: the same seed gives the same walks, another seed other walks
    let b = train::eval::random_walk_episodes(&data, &cfg, &eps, 7).unwrap();
    assert!(a.iter().zip(&b).all(|(x, y)| x.1 == y.1));
    let c = train::eval::random_walk_episodes(&data, &cfg, &eps, 8).unwrap();
    assert!(a.iter().zip(&c).any(|(x, y)| x.1 != y.1));
}
