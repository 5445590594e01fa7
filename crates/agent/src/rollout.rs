//! One batched rollout of the DUET agent (`GMapNavAgent.rollout`, duet.md §4.5; ObVLN additions
//! of §7.6): language once; per step panorama → map update → navigation → action.

use std::collections::HashMap;

use burn::tensor::activation::{log_softmax, softmax};
use burn::tensor::{Bool, Device, Int, Tensor, TensorData};
use obvln_duet::{GlocalTextPathNavCMT, LanguageInput, NavigationInput, PanoramaInput};
use obvln_env::{Episode, NavEnv, Observation, PanoramaBatch};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::AgentError;
use crate::graph_map::{Embed, GraphMap, MapCandidate, SeenNode, UNREACHABLE};
use crate::teacher::{IGNORE, TeacherInput, teacher_action};

/// How the next action is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feedback {
    /// Teacher forcing along the episode path.
    Teacher,
    /// Sample from the policy (student forcing with exploration).
    Sample,
    /// Greedy (evaluation).
    Argmax,
}

/// The graph-construction variants of the paper's Table 4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum GraphMode {
    /// Blocked neighbours are simply absent (DUET, +OE).
    #[default]
    Vanilla,
    /// ObVLN virtual nodes (estimated position, θ-merge, unreachable masking).
    Virtual,
    /// Blocked neighbours enter the map under their real id and true position (upper bound).
    Oracle,
}

/// Where the expert (sample/argmax) teacher heads to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ExpertGoal {
    /// The end of the episode path (DUET, +OE: `gt_path[-1]`).
    #[default]
    PathEnd,
    /// The R2R goal (`endpoint`, ObVLN's `_teacher_action_r4r`).
    Endpoint,
}

/// Agent settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentConfig {
    pub max_action_len: usize,
    pub max_instr_len: usize,
    pub graph: GraphMode,
    pub theta: f64,
    pub expert_goal: ExpertGoal,
}

impl Default for AgentConfig {
    fn default() -> Self {
        Self {
            max_action_len: 15,
            max_instr_len: 200,
            graph: GraphMode::Vanilla,
            theta: 5.0,
            expert_goal: ExpertGoal::PathEnd,
        }
    }
}

/// A node embedding: a `[D]` tensor (gradients flow through the map).
#[derive(Clone, Debug)]
pub struct TensorEmbed(pub Tensor<1>);

impl Embed for TensorEmbed {
    fn add(&self, other: &Self) -> Self {
        TensorEmbed(self.0.clone() + other.0.clone())
    }
    fn div(&self, count: usize) -> Self {
        TensorEmbed(self.0.clone().div_scalar(count as f32))
    }
}

/// Result of one rollout.
pub struct RolloutOutput {
    /// Σ_t CE_sum(logits, teacher) (not divided by the batch); `None` without `train_ml`.
    pub ml_loss: Option<Tensor<1>>,
    /// Per item: the trajectory as DUET segments (first = `[start]`).
    pub paths: Vec<Vec<Vec<String>>>,
    pub instr_ids: Vec<String>,
    /// Sum over steps of the mean policy entropy (sample feedback only).
    pub entropy: f64,
    /// Decisions taken (batch steps).
    pub steps: usize,
}

fn pos64(p: [f32; 3]) -> [f64; 3] {
    [p[0] as f64, p[1] as f64, p[2] as f64]
}

/// The seen nodes an observation contributes to the map under `mode`.
fn map_seen(ob: &Observation, mode: GraphMode) -> Vec<SeenNode> {
    match mode {
        GraphMode::Vanilla => Vec::new(),
        GraphMode::Virtual => ob
            .seen_nodes
            .iter()
            .map(|s| SeenNode {
                id: s.id.clone(),
                real_id: s.real_viewpoint.clone(),
                position: s.position,
            })
            .collect(),
        GraphMode::Oracle => ob
            .seen_nodes
            .iter()
            .map(|s| SeenNode {
                id: s.real_viewpoint.clone(),
                real_id: s.real_viewpoint.clone(),
                position: pos64(s.real_position),
            })
            .collect(),
    }
}

fn update_map(gm: &mut GraphMap<TensorEmbed>, ob: &Observation, mode: GraphMode) {
    let cands: Vec<MapCandidate> = ob
        .candidates
        .iter()
        .map(|c| MapCandidate {
            id: c.viewpoint.clone(),
            position: pos64(c.position),
        })
        .collect();
    gm.update_graph(
        &ob.viewpoint,
        pos64(ob.position),
        &cands,
        &map_seen(ob, mode),
    );
}

/// Interns node ids into the integers the model's fusion plan compares.
#[derive(Default)]
struct Ids(HashMap<String, i64>);

impl Ids {
    fn get(&mut self, s: &str) -> i64 {
        let n = self.0.len() as i64;
        *self.0.entry(s.to_string()).or_insert(n)
    }
}

fn tensor3(data: Vec<f32>, shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

fn int2(data: Vec<i64>, shape: [usize; 2], device: &Device) -> Tensor<2, Int> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

fn bool2(data: Vec<bool>, shape: [usize; 2], device: &Device) -> Tensor<2, Bool> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

fn host_f32<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, AgentError> {
    t.into_data()
        .try_to_vec::<f32>()
        .map_err(|e| AgentError::Tensor(format!("{e:?}")))
}

/// Sum of cross-entropies with ignore index −100 (`nn.CrossEntropyLoss(reduction='sum')`).
/// Rows labelled −100 contribute nothing (their label is replaced by 0 and weighted 0, so a −inf
/// logit there never produces a NaN).
pub fn ce_sum(logits: Tensor<2>, targets: &[i64], device: &Device) -> Tensor<1> {
    let [b, _] = logits.dims();
    let idx: Vec<i64> = targets
        .iter()
        .map(|&t| if t == IGNORE { 0 } else { t })
        .collect();
    let w: Vec<f32> = targets
        .iter()
        .map(|&t| if t == IGNORE { 0.0 } else { 1.0 })
        .collect();
    let logp = log_softmax(logits, 1).gather(1, int2(idx, [b, 1], device));
    logp.reshape([b])
        .mul(Tensor::from_data(TensorData::new(w, [b]), device))
        .sum()
        .neg()
}

/// Runs one rollout of `episodes` in `env` (DUET `rollout`). With `train_ml` the teacher labels
/// are computed and their summed CE returned; `rng` drives `Sample` feedback.
#[allow(clippy::too_many_arguments)]
pub fn rollout<R: Rng>(
    model: &GlocalTextPathNavCMT,
    env: &mut NavEnv,
    episodes: Vec<Episode>,
    feedback: Feedback,
    train_ml: bool,
    cfg: &AgentConfig,
    rng: &mut R,
    device: &Device,
) -> Result<RolloutOutput, AgentError> {
    let mut obs = env.reset(episodes)?;
    let b = obs.len();
    if b == 0 {
        return Err(AgentError::EmptyBatch);
    }
    let eps: Vec<Episode> = (0..b)
        .map(|i| env.episode(i).cloned())
        .collect::<Result<_, _>>()?;
    let mut gmaps: Vec<GraphMap<TensorEmbed>> = obs
        .iter()
        .map(|ob| {
            let mut g = GraphMap::new(&ob.viewpoint);
            g.theta = cfg.theta;
            g.virtual_merge = cfg.graph == GraphMode::Virtual;
            g
        })
        .collect();
    for (g, ob) in gmaps.iter_mut().zip(&obs) {
        update_map(g, ob, cfg.graph);
    }
    let mut paths: Vec<Vec<Vec<String>>> = obs
        .iter()
        .map(|ob| vec![vec![ob.viewpoint.clone()]])
        .collect();

    // language (once per episode)
    let lt = eps
        .iter()
        .map(|e| e.instr_encoding.len().min(cfg.max_instr_len))
        .max()
        .unwrap_or(1)
        .max(1);
    let mut ids = vec![0i64; b * lt];
    let mut tmask = vec![false; b * lt];
    for (i, e) in eps.iter().enumerate() {
        for (j, &tok) in e.instr_encoding.iter().take(cfg.max_instr_len).enumerate() {
            ids[i * lt + j] = tok as i64;
            tmask[i * lt + j] = true;
        }
    }
    let txt_masks = bool2(tmask, [b, lt], device);
    let txt_embeds = model.language(LanguageInput {
        txt_ids: int2(ids, [b, lt], device),
        txt_masks: txt_masks.clone(),
    });
    // the text's cross-attention keys/values, once per rollout
    let text_context = model.text_context(txt_embeds.clone());

    let mut ended = vec![false; b];
    let mut ml_loss: Option<Tensor<1>> = None;
    let mut entropy = 0.0;
    let mut steps = 0;
    let masked = cfg.graph != GraphMode::Vanilla;

    for t in 0..cfg.max_action_len {
        steps += 1;
        for i in 0..b {
            if !ended[i] {
                gmaps[i].set_step_id(&obs[i].viewpoint, t + 1);
            }
        }

        // 1. panorama
        let pano = PanoramaBatch::from_observations(&obs);
        let lp = pano.max_len;
        let dim = pano.feature_dim;
        let pout = model.panorama(PanoramaInput {
            view_img_fts: tensor3(pano.img_fts.clone(), [b, lp, dim], device),
            loc_fts: tensor3(pano.loc_fts.clone(), [b, lp, 7], device),
            nav_types: int2(
                pano.nav_types.iter().map(|&x| x as i64).collect(),
                [b, lp],
                device,
            ),
            view_lens: pano.lens.clone(),
        })?;
        let pano_embeds = pout.pano_embeds;
        let d = pano_embeds.dims()[2];
        let pm = pout.pano_masks.float().unsqueeze_dim::<3>(2);
        let avg = (pano_embeds.clone() * pm.clone())
            .sum_dim(1)
            .reshape([b, d])
            / pm.sum_dim(1).reshape([b, 1]);
        let token = |i: usize, j: usize| {
            pano_embeds
                .clone()
                .slice([i..i + 1, j..j + 1, 0..d])
                .reshape([d])
        };

        // 2. map update (node embeddings)
        for i in 0..b {
            if ended[i] {
                continue;
            }
            let g = &mut gmaps[i];
            g.clear_slots();
            let cur = obs[i].viewpoint.clone();
            g.update_node_embed(
                &cur,
                TensorEmbed(avg.clone().slice([i..i + 1, 0..d]).reshape([d])),
                true,
                None,
            );
            let n_cand = pano.cand_vpids[i].len();
            for (j, c) in pano.cand_vpids[i].iter().enumerate() {
                if !g.graph.visited(c) {
                    g.update_node_embed(c, TensorEmbed(token(i, j)), false, Some(j as u64));
                }
            }
            for s in map_seen(&obs[i], cfg.graph) {
                if !g.graph.visited(&s.id) {
                    // quirk: every seen node takes the FIRST seen-node token
                    g.update_node_embed(
                        &s.id,
                        TensorEmbed(token(i, n_cand)),
                        false,
                        Some(n_cand as u64),
                    );
                }
            }
        }

        // 3. global (map) inputs
        let mut node_ids = Ids::default();
        let mut gmap_vpids: Vec<Vec<Option<String>>> = Vec::with_capacity(b);
        let mut visited_masks: Vec<Vec<bool>> = Vec::with_capacity(b);
        let mut unreachable: Vec<Vec<bool>> = Vec::with_capacity(b);
        let mut no_vp_left = vec![false; b];
        for i in 0..b {
            let g = &gmaps[i];
            let cur = &obs[i].viewpoint;
            let (vis, unvis) = g.split_visited();
            let unr: Vec<bool> = unvis
                .iter()
                .map(|k| g.graph.distance(cur, k) >= UNREACHABLE)
                .collect();
            no_vp_left[i] = if masked {
                unr.iter().all(|&u| u)
            } else {
                unvis.is_empty()
            };
            let mut vp = vec![None];
            vp.extend(vis.iter().cloned().map(Some));
            vp.extend(unvis.iter().cloned().map(Some));
            let mut vm = vec![false];
            vm.extend(std::iter::repeat_n(true, vis.len()));
            vm.extend(std::iter::repeat_n(false, unvis.len()));
            let mut um = vec![false; 1 + vis.len()];
            um.extend(unr.iter().map(|&u| u && masked));
            gmap_vpids.push(vp);
            visited_masks.push(vm);
            unreachable.push(um);
        }
        let lg = gmap_vpids.iter().map(Vec::len).max().unwrap_or(1);
        let zeros_d = Tensor::<1>::zeros([d], device);
        let mut img_rows: Vec<Tensor<2>> = Vec::with_capacity(b);
        let mut step_ids = vec![0i64; b * lg];
        let mut pos_fts = vec![0f32; b * lg * 7];
        let mut pair = vec![0f32; b * lg * lg];
        let mut gmask = vec![false; b * lg];
        let mut vmask = vec![false; b * lg];
        let mut umask = vec![false; b * lg];
        for i in 0..b {
            let g = &gmaps[i];
            let vp = &gmap_vpids[i];
            let n = vp.len();
            let mut rows = vec![zeros_d.clone()];
            for v in vp.iter().skip(1).flatten() {
                rows.push(
                    g.node_embed(v)
                        .map(|e| e.0)
                        .unwrap_or_else(|| zeros_d.clone()),
                );
            }
            rows.extend(std::iter::repeat_n(zeros_d.clone(), lg - n));
            img_rows.push(Tensor::stack(rows, 0));
            let refs: Vec<Option<&str>> = vp.iter().map(|v| v.as_deref()).collect();
            let pf = g.pos_fts(&obs[i].viewpoint, &refs, obs[i].heading, obs[i].elevation);
            for j in 0..n {
                step_ids[i * lg + j] = vp[j].as_deref().map_or(0, |v| g.step_id(v)) as i64;
                pos_fts[(i * lg + j) * 7..(i * lg + j + 1) * 7].copy_from_slice(&pf[j]);
                gmask[i * lg + j] = true;
                vmask[i * lg + j] = visited_masks[i][j];
                umask[i * lg + j] = unreachable[i][j];
            }
            for j in 1..n {
                for k in (j + 1)..n {
                    let dd = g.graph.distance(
                        vp[j].as_deref().unwrap_or(""),
                        vp[k].as_deref().unwrap_or(""),
                    ) as f32;
                    pair[i * lg * lg + j * lg + k] = dd;
                    pair[i * lg * lg + k * lg + j] = dd;
                }
            }
        }

        // 4. local (viewpoint) inputs
        let lv = lp + 1;
        let mut vp_pos = vec![0f32; b * lv * 14];
        let mut vp_masks = vec![false; b * lv];
        let mut vp_nav = vec![false; b * lv];
        let mut vp_cands: Vec<Vec<Option<i64>>> = Vec::with_capacity(b);
        for i in 0..b {
            let g = &gmaps[i];
            let ob = &obs[i];
            let start = g.pos_fts(
                &ob.viewpoint,
                &[Some(g.start_vp.as_str())],
                ob.heading,
                ob.elevation,
            )[0];
            let crefs: Vec<Option<&str>> = pano.cand_vpids[i]
                .iter()
                .map(|c| Some(c.as_str()))
                .collect();
            let cf = g.pos_fts(&ob.viewpoint, &crefs, ob.heading, ob.elevation);
            for r in 0..lv {
                let o = (i * lv + r) * 14;
                vp_pos[o..o + 7].copy_from_slice(&start);
                if r >= 1 && r <= cf.len() {
                    vp_pos[o + 7..o + 14].copy_from_slice(&cf[r - 1]);
                }
                vp_masks[i * lv + r] = r < pano.lens[i] + 1;
                vp_nav[i * lv + r] = r == 0 || pano.nav_types[i * lp + r - 1] == 1;
            }
            let mut c = vec![None];
            c.extend(pano.cand_vpids[i].iter().map(|v| Some(node_ids.get(v))));
            vp_cands.push(c);
        }
        let gmap_int: Vec<Vec<Option<i64>>> = gmap_vpids
            .iter()
            .map(|vp| {
                vp.iter()
                    .map(|v| v.as_deref().map(|s| node_ids.get(s)))
                    .collect()
            })
            .collect();
        let vp_img_embeds = Tensor::cat(
            vec![Tensor::<3>::zeros([b, 1, d], device), pano_embeds.clone()],
            1,
        );

        let nav = model.navigation(NavigationInput {
            txt_embeds: txt_embeds.clone(),
            txt_masks: txt_masks.clone(),
            text_context: Some(text_context.clone()),
            gmap_img_embeds: Tensor::stack(img_rows, 0),
            gmap_step_ids: int2(step_ids, [b, lg], device),
            gmap_pos_fts: tensor3(pos_fts, [b, lg, 7], device),
            gmap_masks: bool2(gmask, [b, lg], device),
            gmap_pair_dists: tensor3(pair, [b, lg, lg], device),
            gmap_visited_masks: bool2(vmask, [b, lg], device),
            gmap_vpids: gmap_int,
            vp_img_embeds,
            vp_pos_fts: tensor3(vp_pos, [b, lv, 14], device),
            vp_masks: bool2(vp_masks, [b, lv], device),
            vp_nav_masks: bool2(vp_nav, [b, lv], device),
            vp_cand_vpids: vp_cands,
        })?;
        let mut logits = nav.fused_logits;
        if masked {
            logits = logits.mask_fill(bool2(umask, [b, lg], device), f32::NEG_INFINITY);
        }
        let probs = host_f32(softmax(logits.clone(), 1))?;
        for i in 0..b {
            if !ended[i] {
                gmaps[i].set_stop_score(&obs[i].viewpoint, probs[i * lg] as f64);
            }
        }

        // 5. teacher labels and loss
        let mut targets = vec![IGNORE; b];
        let host_logits = host_f32(logits.clone().detach())?;
        if train_ml || feedback == Feedback::Teacher {
            for i in 0..b {
                let goal = match cfg.expert_goal {
                    ExpertGoal::PathEnd => eps[i].path.last().cloned().unwrap_or_default(),
                    ExpertGoal::Endpoint => eps[i].endpoint.clone(),
                };
                let n = gmap_vpids[i].len();
                let inp = TeacherInput {
                    ended: ended[i],
                    imitation: feedback == Feedback::Teacher,
                    t,
                    cur: &obs[i].viewpoint,
                    gt_path: &eps[i].path,
                    goal: &goal,
                    vpids: &gmap_vpids[i],
                    visited: &visited_masks[i][..n],
                };
                let g = &gmaps[i];
                let a = teacher_action(
                    &inp,
                    |x, y| env.distance(i, x, y).unwrap_or(f64::INFINITY),
                    |x, y| g.graph.distance(x, y),
                );
                // a label on a masked (−inf) entry would give an infinite loss: ignore it
                targets[i] = if a >= 0 && host_logits[i * lg + a as usize].is_infinite() {
                    tracing::debug!(
                        item = i,
                        label = a,
                        "teacher label on a masked entry; ignored"
                    );
                    IGNORE
                } else {
                    a
                };
            }
            if train_ml {
                let ce = ce_sum(logits.clone(), &targets, device);
                ml_loss = Some(match ml_loss {
                    Some(l) => l + ce,
                    None => ce,
                });
            }
        }

        // 6. actions
        let mut a_t = vec![0usize; b];
        for i in 0..b {
            let row = &probs[i * lg..(i + 1) * lg];
            a_t[i] = match feedback {
                Feedback::Teacher => targets[i].max(0) as usize,
                Feedback::Argmax => {
                    let lrow = &host_logits[i * lg..(i + 1) * lg];
                    let mut best = 0;
                    for (j, &v) in lrow.iter().enumerate() {
                        if v > lrow[best] {
                            best = j;
                        }
                    }
                    best
                }
                Feedback::Sample => {
                    let h: f64 = row
                        .iter()
                        .filter(|&&p| p > 0.0)
                        .map(|&p| -(p as f64) * (p as f64).ln())
                        .sum();
                    entropy += h / b as f64;
                    let u: f32 = rng.random();
                    let mut acc = 0f32;
                    let mut pick = 0;
                    for (j, &p) in row.iter().enumerate() {
                        if p > 0.0 {
                            pick = j;
                            acc += p;
                            if u < acc {
                                break;
                            }
                        }
                    }
                    pick
                }
            };
        }
        let mut action: Vec<Option<String>> = vec![None; b];
        let mut just_ended = vec![false; b];
        for i in 0..b {
            let stop = match feedback {
                Feedback::Teacher | Feedback::Sample => {
                    eps[i].path.last() == Some(&obs[i].viewpoint)
                }
                Feedback::Argmax => a_t[i] == 0,
            };
            if stop || ended[i] || no_vp_left[i] || t == cfg.max_action_len - 1 {
                just_ended[i] = true;
            } else {
                action[i] = gmap_vpids[i].get(a_t[i]).cloned().flatten();
                if action[i].is_none() {
                    just_ended[i] = true;
                }
            }
        }

        // 7. move (teleport along the map's shortest path), stop-node back-off
        for i in 0..b {
            if let Some(a) = &action[i] {
                let p = gmaps[i].graph.path(&obs[i].viewpoint, a);
                env.move_along(i, &p)?;
                paths[i].push(p);
            }
        }
        for i in 0..b {
            if !ended[i]
                && just_ended[i]
                && let Some(stop_node) = gmaps[i].best_stop_node().map(str::to_string)
                && stop_node != obs[i].viewpoint
            {
                let p = gmaps[i].graph.path(&obs[i].viewpoint, &stop_node);
                env.record(i, &p)?;
                paths[i].push(p);
            }
        }

        // 8. new observations, map update
        obs = env.observations()?;
        for i in 0..b {
            if !ended[i] {
                update_map(&mut gmaps[i], &obs[i], cfg.graph);
            }
        }
        for i in 0..b {
            ended[i] |= action[i].is_none();
        }
        if ended.iter().all(|&e| e) {
            break;
        }
    }

    Ok(RolloutOutput {
        ml_loss,
        paths,
        instr_ids: eps.iter().map(|e| e.instr_id.clone()).collect(),
        entropy,
        steps,
    })
}
