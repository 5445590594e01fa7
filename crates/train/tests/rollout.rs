//! Rollout integration on a small synthetic world (tiny untrained model): teacher forcing walks
//! the teacher path, every trajectory is a walk on the (obstructed) graph, losses are finite.

use std::path::Path;

use burn::tensor::Device;
use obvln_agent::{Feedback, GraphMode, rollout};
use obvln_env::{Fidelity, NavEnv};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use train::Config;
use train::data::{block_episode, r2r_episode};

fn setup(tmp: &Path, graph: &str, fidelity: &str) -> (Config, train::data::Data) {
    let root = tmp.join("synthetic");
    if !root.exists() {
        let cfg = obvln_synth::SynthConfig {
            seed: 11,
            buildings: 3,
            val_unseen_buildings: 1,
            paths_per_building: 4,
            val_seen_paths_per_building: 1,
            val_unseen_paths_per_building: 2,
            dim: 16,
            ..obvln_synth::SynthConfig::default()
        };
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

fn is_walk(data: &train::data::Data, ep: &obvln_env::Episode, nodes: &[String]) -> bool {
    let g = &data.world.scene(&ep.scan).unwrap().graph;
    nodes.windows(2).all(|w| {
        let (a, b) = (g.index(&w[0]).unwrap(), g.index(&w[1]).unwrap());
        let blocked = ep
            .blocked
            .iter()
            .any(|[x, y]| (x == &w[0] && y == &w[1]) || (x == &w[1] && y == &w[0]));
        g.has_edge(a, b) && !blocked
    })
}

#[test]
fn rollout_teacher_follows_path_and_all_trajectories_are_walks() {
    let tmp = tempfile::tempdir().unwrap();
    for (graph, fidelity) in [
        ("vanilla", "reference"),
        ("virtual", "paper"),
        ("oracle", "paper"),
    ] {
        let (cfg, data) = setup(tmp.path(), graph, fidelity);
        let device = Device::flex();
        device.seed(0);
        let mcfg = train::model_config(&cfg, data.vocab_size, data.features.dim());
        let model = mcfg.init(&device);
        let agent = train::agent_config(&cfg);
        assert_eq!(
            agent.graph,
            match graph {
                "vanilla" => GraphMode::Vanilla,
                "virtual" => GraphMode::Virtual,
                _ => GraphMode::Oracle,
            }
        );
        let mut env = NavEnv::new(
            data.world.clone(),
            data.features.clone(),
            data.inpaint.clone(),
            train::env_config(&cfg, true),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        // unobstructed and obstructed episodes
        let mut eps = Vec::new();
        for t in data.train.iter().take(4) {
            eps.push(r2r_episode(&t.item, t.item.instr_id.clone()));
            if let Some((x, k, e)) = t.pool.first() {
                eps.push(block_episode(&t.item, *x, *k, e, cfg.fidelity));
            }
        }
        assert!(
            eps.iter().any(|e| !e.blocked.is_empty()),
            "no obstructed episode in the sample"
        );
        for fb in [Feedback::Teacher, Feedback::Sample, Feedback::Argmax] {
            let out = rollout(
                &model,
                &mut env,
                eps.clone(),
                fb,
                fb != Feedback::Argmax,
                &agent,
                &mut rng,
                &device,
            )
            .unwrap();
            if let Some(l) = &out.ml_loss {
                let v: f32 = l.clone().into_scalar();
                assert!(v.is_finite() && v >= 0.0, "{graph} {fb:?}: loss {v}");
            }
            for (ep, segs) in eps.iter().zip(&out.paths) {
                let flat: Vec<String> = segs.concat();
                assert_eq!(flat[0], ep.path[0]);
                assert!(
                    is_walk(&data, ep, &flat),
                    "{graph} {fb:?} {}: not a walk: {flat:?}",
                    ep.instr_id
                );
                let walkable = ep.blocked.is_empty() || cfg.fidelity == Fidelity::Paper;
                if fb == Feedback::Teacher && walkable && ep.path.len() <= agent.max_action_len {
                    assert_eq!(
                        &flat[..ep.path.len()],
                        &ep.path[..],
                        "{graph} teacher {}",
                        ep.instr_id
                    );
                }
            }
        }
    }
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
        assert!(is_walk(&data, ep, traj), "{id}: not a walk: {traj:?}");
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
