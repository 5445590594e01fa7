//! The HAMT policy on the environment's hand-made scan (see `obvln-env`'s
//! `tests/common::write_toy`; expected values derived by hand from its poses), HAMT's rewards
//! and the A2C loss on hand-computed sequences.

#[path = "../../env/tests/common/mod.rs"]
mod common;

use burn::tensor::{Device, Tensor, TensorData};
use common::*;
use obvln_agent::hamt::{LeftNode, observation_tokens};
use obvln_agent::{
    A2cSettings, Feedback, HamtAgentConfig, HamtPolicy, Normalize, Policy, RlTrace,
    RolloutSettings, StepAction, TeacherStep, a2c_loss, discounted_returns, rollout, step_reward,
};
use obvln_env::{EnvConfig, NavEnv};
use obvln_hamt::HamtConfig;
use rand::SeedableRng;

static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

#[test]
fn observation_tokens_are_candidates_stop_then_the_unused_views() {
    let (_d, world) = toy_world();
    let mut env = NavEnv::new(world, toy_features(), None, EnvConfig::default());
    // heading 1.0 rad → view 14; candidates B, E, C, G, D at views 12, 13, 15, 15, 6
    let obs = env.reset(vec![episode("A", 1.0, "F", &[])]).unwrap();
    let t = observation_tokens(&obs[0]);
    assert_eq!(t.n_cand, 5);
    // 5 candidates, STOP, the 32 views not in {6, 12, 13, 15}
    assert_eq!(t.len(), 38);
    assert_eq!(t.nav_types[..6], [1, 1, 1, 1, 1, 2]);
    assert!(t.nav_types[6..].iter().all(|&n| n == 0));
    assert_eq!(
        t.views[..6],
        [Some(12), Some(13), Some(15), Some(15), Some(6), None]
    );
    let rest: Vec<usize> = t.views[6..].iter().map(|v| v.unwrap()).collect();
    let want: Vec<usize> = (0..36).filter(|v| ![6, 12, 13, 15].contains(v)).collect();
    assert_eq!(rest, want);
    // features: [node tag, view index]; STOP is zero
    assert_eq!(&t.img[..4], &[0.0, 12.0, 0.0, 13.0]);
    assert_eq!(&t.img[8..10], &[0.0, 6.0]);
    assert_eq!(&t.img[10..12], &[0.0, 0.0]); // STOP
    assert_eq!(&t.img[12..14], &[0.0, 0.0]); // view 0 of A: tag 0, index 0
    assert_eq!(&t.img[14..16], &[0.0, 1.0]);
    // C lies at heading 90°, i.e. 30° right of view 14 (60°), level
    assert!(close4(t.angles[2], af(30.0 * DEG, 0.0)));
    assert_eq!(t.angles[5], [0.0; 4]);
    // view 0: heading 0 − 60°, elevation −30°
    assert!(close4(t.angles[6], af(-60.0 * DEG, -30.0 * DEG)));
}

#[test]
fn view_angles_keep_the_elevation_absolute_after_looking_down() {
    let (_d, world) = toy_world();
    let mut env = NavEnv::new(world, toy_features(), None, EnvConfig::default());
    let obs = env.reset(vec![episode("A", 1.0, "D", &[])]).unwrap();
    // D is below A: its best view is 6 (heading 180°, elevation −30°)
    env.move_along(0, &["D".to_string()]).unwrap();
    let ob = env.observations().unwrap().remove(0);
    assert_eq!(ob.view_index, 6);
    let t = observation_tokens(&ob);
    // view 30 (heading 180°, elevation +30°) relative to view 6: heading 0, elevation +30°
    // absolute (DUET would give +60°)
    let k = t.views.iter().position(|&v| v == Some(30)).unwrap();
    assert!(
        close4(t.angles[k], af(0.0, 30.0 * DEG)),
        "{:?}",
        t.angles[k]
    );
    drop(obs);
}

#[test]
fn history_inputs_are_the_facing_view_the_taken_angle_and_the_panorama() {
    let (_d, world) = toy_world();
    let mut env = NavEnv::new(world, toy_features(), None, EnvConfig::default());
    let obs = env.reset(vec![episode("A", 1.0, "F", &[])]).unwrap();
    let left = LeftNode::at(&obs[0]);
    let step = left.clone().into_step("C", 0);
    // facing view 14 of A
    assert_eq!(step.img, vec![0.0, 14.0]);
    assert!(close4(step.angle, af(30.0 * DEG, 0.0)));
    assert_eq!(step.pano.len(), 72);
    assert_eq!(&step.pano[2 * 35..], &[0.0, 35.0]);
    assert!(close4(step.pano_angles[0], af(-60.0 * DEG, -30.0 * DEG)));
    assert_eq!(step.step, 0);
    // stopping (no candidate reached) gives a zero angle
    assert_eq!(left.into_step("A", 3).angle, [0.0; 4]);
}

#[test]
fn the_teacher_follows_the_path_by_step_index() {
    let _serial = serial();
    let (_d, world) = toy_world();
    let mut env = NavEnv::new(world, toy_features(), None, EnvConfig::default());
    let mut ep = episode("A", 1.0, "F", &[]);
    ep.path = vec!["A".into(), "C".into(), "F".into()];
    let obs = env.reset(vec![ep.clone()]).unwrap();
    let device = Device::flex();
    let model = HamtConfig::tiny().with_image_feat_size(2).init(&device);
    let policy = HamtPolicy {
        model: &model,
        config: HamtAgentConfig::default(),
        device,
    };
    let state = policy.start(&obs[0]);
    let d = |_: &str, _: &str| 1.0;
    let imitation = |t| TeacherStep { t, imitation: true };
    // C is candidate 2
    assert_eq!(policy.teacher(&state, &obs[0], &ep, imitation(0), &d), 2);
    // past the path's end: STOP = the number of candidates
    assert_eq!(policy.teacher(&state, &obs[0], &ep, imitation(2), &d), 5);
}

#[test]
fn rewards_match_the_reference_shaping() {
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    // stop within 3 m: 2 + 2·nDTW; outside: −2
    assert!(close(
        step_reward(StepAction::Stop, 2.5, 4.0, 0.5, 0.4),
        3.0
    ));
    assert!(close(
        step_reward(StepAction::Stop, 3.0, 4.0, 0.5, 0.4),
        -2.0
    ));
    // closer: 1 + ΔnDTW; farther: −1 + ΔnDTW
    assert!(close(
        step_reward(StepAction::Move, 4.0, 5.0, 0.6, 0.5),
        1.1
    ));
    assert!(close(
        step_reward(StepAction::Move, 5.0, 4.0, 0.4, 0.5),
        -1.1
    ));
    // no distance change (the reference raises): ΔnDTW only
    assert!(close(
        step_reward(StepAction::Move, 4.0, 4.0, 0.7, 0.5),
        0.2
    ));
    // leaving a goal it was within 1 m of: −2·(1 − last_dist) more
    assert!(close(
        step_reward(StepAction::Move, 2.0, 0.5, 0.3, 0.5),
        -1.0 - 0.2 - 1.0
    ));
    // moving away from 1.5 m: no overshoot penalty
    assert!(close(
        step_reward(StepAction::Move, 2.0, 1.5, 0.5, 0.5),
        -1.0
    ));
}

#[test]
fn discounted_returns_bootstrap_from_the_last_value() {
    let r = discounted_returns(&[vec![1.0, 0.0], vec![2.0, -1.0]], &[10.0, 0.0], 0.9);
    let close = |a: f32, b: f32| (a - b).abs() < 1e-5;
    assert!(close(r[1][0], 11.0) && close(r[0][0], 10.9), "{r:?}");
    assert!(close(r[1][1], -1.0) && close(r[0][1], -0.9), "{r:?}");
}

#[test]
fn a2c_loss_matches_a_hand_computation() {
    let device = Device::flex();
    let v1 = |x: f32| Tensor::<1>::from_data(TensorData::new(vec![x], [1]), &device);
    let s2 = |x: f32| Tensor::<2>::from_data(TensorData::new(vec![x], [1, 1]), &device);
    let trace = RlTrace {
        log_probs: vec![v1(-1.0), v1(-2.0)],
        entropies: vec![Some(v1(0.5)), Some(v1(0.25))],
        states: vec![s2(1.0), s2(2.0)],
        rewards: vec![vec![1.0], vec![2.0]],
        masks: vec![vec![1.0], vec![1.0]],
        last_states: Some(s2(3.0)),
        ended: vec![false],
        last_dist: vec![0.0],
        last_ndtw: vec![0.0],
    };
    // value(s) = s: R1 = 0.9·3 + 2 = 4.7, R0 = 0.9·4.7 + 1 = 5.23; advantages 2.7, 4.23
    let value = |s: Tensor<2>| s.reshape([1]);
    let loss: f32 = a2c_loss(&trace, &value, A2cSettings::default(), &device)
        .unwrap()
        .into_scalar();
    let policy = 4.23 + 2.0 * 2.7;
    let critic = 0.5 * (4.23f64.powi(2) + 2.7f64.powi(2));
    let entropy = -0.01 * 0.75;
    let want = (policy + critic + entropy) / 2.0;
    assert!((loss as f64 - want).abs() < 1e-4, "{loss} vs {want}");
    // an ended item bootstraps from 0; batch normalisation divides by B = 1
    let ended = RlTrace {
        ended: vec![true],
        ..trace
    };
    let s = A2cSettings {
        normalize: Normalize::Batch,
        ..A2cSettings::default()
    };
    let loss: f32 = a2c_loss(&ended, &value, s, &device).unwrap().into_scalar();
    let (r1, r0) = (2.0f64, 0.9 * 2.0 + 1.0);
    let want =
        (r0 - 1.0) + 2.0 * (r1 - 2.0) + 0.5 * ((r0 - 1.0).powi(2) + (r1 - 2.0).powi(2)) - 0.0075;
    assert!((loss as f64 - want).abs() < 1e-4, "{loss} vs {want}");
}

#[test]
fn hamt_rollouts_teacher_force_the_path_and_record_the_a2c_trace() {
    let _serial = serial();
    let (_d, world) = toy_world();
    let mut env = NavEnv::new(world, toy_features(), None, EnvConfig::default());
    let mut ep = episode("A", 1.0, "F", &[]);
    ep.path = vec!["A".into(), "C".into(), "F".into()];
    let mut other = episode("A", 0.0, "D", &[]);
    other.instr_id = "8_0".into();
    let device = Device::flex().autodiff();
    device.seed(1);
    let c = HamtConfig::tiny().with_image_feat_size(2);
    let model = c.init(&device);
    let critic = c.init_critic(&device);
    let policy = HamtPolicy {
        model: &model,
        config: HamtAgentConfig::default(),
        device: device.clone(),
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let teacher = RolloutSettings {
        feedback: Feedback::Teacher,
        train_ml: true,
        max_action_len: 15,
        train_rl: false,
    };
    let out = rollout(
        &policy,
        &mut env,
        vec![ep.clone(), other.clone()],
        teacher,
        &mut rng,
    )
    .unwrap();
    let walked: Vec<String> = out.paths[0].iter().flatten().cloned().collect();
    assert_eq!(walked, ["A", "C", "F"]);
    let walked: Vec<String> = out.paths[1].iter().flatten().cloned().collect();
    assert_eq!(walked, ["A", "D"]);
    // two moves and a stop for item 0, a move and a stop for item 1
    assert_eq!(out.steps, 3);
    let ml: f32 = out.ml_loss.unwrap().into_scalar();
    assert!(ml.is_finite() && ml > 0.0);

    let sample = RolloutSettings {
        feedback: Feedback::Sample,
        train_ml: false,
        max_action_len: 4,
        train_rl: true,
    };
    let out = rollout(&policy, &mut env, vec![ep, other], sample, &mut rng).unwrap();
    let rl = out.rl.expect("trace");
    assert_eq!(rl.log_probs.len(), out.steps);
    assert_eq!(rl.rewards.len(), out.steps);
    assert!(rl.masks[0].iter().all(|&m| m == 1.0));
    assert!(rl.last_states.is_some());
    let loss = a2c_loss(&rl, &|s| critic.forward(s), A2cSettings::default(), &device).unwrap();
    let v: f32 = loss.clone().into_scalar();
    assert!(v.is_finite());
    let grads = loss.backward();
    assert!(model.next_action.net.l0.weight.grad(&grads).is_some());
    assert!(critic.state2value.l0.weight.grad(&grads).is_some());
}

/// Rewards recorded along a teacher-forced walk A → C → F → stop on the toy scan (d(A, F) = 4 via
/// B or C, d(C, F) = 2), with the nDTW of each prefix against the path [A, C, F] (margin 3 m):
/// [A] → e^(−6/9), [A, C] → e^(−2/9), [A, C, F] → 1.
#[test]
fn rollout_rewards_follow_the_walk_on_the_toy_scan() {
    let _serial = serial();
    let (_d, world) = toy_world();
    let mut env = NavEnv::new(world, toy_features(), None, EnvConfig::default());
    let mut ep = episode("A", 1.0, "F", &[]);
    ep.path = vec!["A".into(), "C".into(), "F".into()];
    let device = Device::flex();
    device.seed(2);
    let model = HamtConfig::tiny().with_image_feat_size(2).init(&device);
    let policy = HamtPolicy {
        model: &model,
        config: HamtAgentConfig::default(),
        device: device.clone(),
    };
    let settings = RolloutSettings {
        feedback: Feedback::Teacher,
        train_ml: false,
        max_action_len: 15,
        train_rl: true,
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let out = rollout(&policy, &mut env, vec![ep], settings, &mut rng).unwrap();
    let rl = out.rl.unwrap();
    let r: Vec<f64> = rl.rewards.iter().map(|r| r[0] as f64).collect();
    let (n0, n1) = ((-6.0f64 / 9.0).exp(), (-2.0f64 / 9.0).exp());
    let want = [1.0 + n1 - n0, 1.0 + 1.0 - n1, 2.0 + 2.0 * 1.0];
    assert_eq!(r.len(), 3, "{r:?}");
    for (g, w) in r.iter().zip(want) {
        assert!((g - w).abs() < 1e-5, "{r:?} vs {want:?}");
    }
    assert!(rl.masks.iter().all(|m| m[0] == 1.0));
    assert_eq!(rl.ended, vec![true]);
    assert!(rl.entropies.iter().all(Option::is_none));
}
