//! The DUET policy (`GMapNavAgent` of
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/r2r/agent.py>, ObVLN additions of
//! honghd16/ObstructedVLN @93a593c): a graph map per episode; per step panorama → map update →
//! navigation over the map's nodes; an action walks the map's shortest path to the chosen node.

pub mod graph_map;
pub mod panorama;
pub mod teacher;

use std::collections::HashMap;

use burn::tensor::{Bool, Device, Int, Tensor, TensorData};
use obvln_duet::{
    GlocalTextPathNavCMT, LanguageInput, NavigationInput, PanoramaInput, PanoramaOutput,
    TextContext,
};
use obvln_env::{Episode, Observation};
use serde::{Deserialize, Serialize};

use crate::AgentError;
use crate::policy::{Move, Policy, Scores, TeacherStep};
use crate::rollout::Feedback;
use crate::timing;
use graph_map::{Embed, GraphMap, MapCandidate, SeenNode, UNREACHABLE};
use panorama::PanoramaBatch;
use teacher::{TeacherInput, teacher_action};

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

/// DUET agent settings.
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

/// One episode's state: the graph map, and the map slots of the current step.
pub struct DuetState {
    pub map: GraphMap<TensorEmbed>,
    /// Node id per global slot (index 0 = stop = `None`), as last scored.
    slots: Vec<Option<String>>,
    /// Visited flag per global slot.
    visited: Vec<bool>,
    /// No unvisited (reachable, with masking) node is left: the episode ends.
    no_vp_left: bool,
}

/// The batch's instructions: text embeddings, mask and the cross-attention keys/values.
pub struct DuetInstructions {
    txt_embeds: Tensor<3>,
    txt_masks: Tensor<2, Bool>,
    text_context: TextContext,
}

/// DUET as a [`Policy`].
pub struct DuetPolicy<'a> {
    pub model: &'a GlocalTextPathNavCMT,
    pub config: AgentConfig,
    pub device: Device,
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

/// The global (map) branch inputs of one step.
struct GlobalInputs {
    lg: usize,
    img_embeds: Tensor<3>,
    step_ids: Vec<i64>,
    pos_fts: Vec<f32>,
    pair_dists: Vec<f32>,
    masks: Vec<bool>,
    visited: Vec<bool>,
    unreachable: Vec<bool>,
}

/// The local (current viewpoint) branch inputs of one step.
struct LocalInputs {
    lv: usize,
    pos_fts: Vec<f32>,
    masks: Vec<bool>,
    nav_masks: Vec<bool>,
}

impl DuetPolicy<'_> {
    fn masked(&self) -> bool {
        self.config.graph != GraphMode::Vanilla
    }

    /// Panorama encoding of the batch's observations.
    fn panorama(&self, pano: &PanoramaBatch) -> Result<PanoramaOutput, AgentError> {
        let (b, lp, dim) = (pano.batch, pano.max_len, pano.feature_dim);
        let device = &self.device;
        let input = PanoramaInput {
            view_img_fts: tensor3(pano.img_fts.clone(), [b, lp, dim], device),
            loc_fts: tensor3(pano.loc_fts.clone(), [b, lp, 7], device),
            nav_types: int2(
                pano.nav_types.iter().map(|&x| x as i64).collect(),
                [b, lp],
                device,
            ),
            view_lens: pano.lens.clone(),
        };
        Ok(timing::model(device, || self.model.panorama(input))?)
    }

    /// The map's node embeddings: the current node gets the panorama average, unvisited
    /// candidates and seen nodes their token (items that have not ended).
    fn update_node_embeds(
        &self,
        states: &mut [DuetState],
        obs: &[Observation],
        ended: &[bool],
        pano: &PanoramaBatch,
        pout: &PanoramaOutput,
    ) {
        let b = states.len();
        let pano_embeds = &pout.pano_embeds;
        let d = pano_embeds.dims()[2];
        let pm = pout.pano_masks.clone().float().unsqueeze_dim::<3>(2);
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
        for i in 0..b {
            if ended[i] {
                continue;
            }
            let g = &mut states[i].map;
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
            for s in map_seen(&obs[i], self.config.graph) {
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
    }

    /// Each item's map slots (stop, visited, unvisited), stored in its state, and the padded
    /// global-branch inputs.
    fn global_inputs(
        &self,
        states: &mut [DuetState],
        obs: &[Observation],
        d: usize,
    ) -> GlobalInputs {
        let b = states.len();
        let masked = self.masked();
        let mut unreachable: Vec<Vec<bool>> = Vec::with_capacity(b);
        for (st, ob) in states.iter_mut().zip(obs) {
            let g = &st.map;
            let cur = &ob.viewpoint;
            let (vis, unvis) = g.split_visited();
            let unr: Vec<bool> = unvis
                .iter()
                .map(|k| g.graph.distance(cur, k) >= UNREACHABLE)
                .collect();
            st.no_vp_left = if masked {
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
            st.slots = vp;
            st.visited = vm;
            unreachable.push(um);
        }
        let lg = states.iter().map(|s| s.slots.len()).max().unwrap_or(1);
        let device = &self.device;
        let zeros_d = Tensor::<1>::zeros([d], device);
        let mut img_rows: Vec<Tensor<2>> = Vec::with_capacity(b);
        let mut step_ids = vec![0i64; b * lg];
        let mut pos_fts = vec![0f32; b * lg * 7];
        let mut pair_dists = vec![0f32; b * lg * lg];
        let mut masks = vec![false; b * lg];
        let mut visited = vec![false; b * lg];
        let mut unreachable_mask = vec![false; b * lg];
        for i in 0..b {
            let g = &states[i].map;
            let vp = &states[i].slots;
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
                masks[i * lg + j] = true;
                visited[i * lg + j] = states[i].visited[j];
                unreachable_mask[i * lg + j] = unreachable[i][j];
            }
            for j in 1..n {
                for k in (j + 1)..n {
                    let dd = g.graph.distance(
                        vp[j].as_deref().unwrap_or(""),
                        vp[k].as_deref().unwrap_or(""),
                    ) as f32;
                    pair_dists[i * lg * lg + j * lg + k] = dd;
                    pair_dists[i * lg * lg + k * lg + j] = dd;
                }
            }
        }
        GlobalInputs {
            lg,
            img_embeds: Tensor::stack(img_rows, 0),
            step_ids,
            pos_fts,
            pair_dists,
            masks,
            visited,
            unreachable: unreachable_mask,
        }
    }

    /// The padded local-branch inputs (start and candidate position features, masks).
    fn local_inputs(
        &self,
        states: &[DuetState],
        obs: &[Observation],
        pano: &PanoramaBatch,
    ) -> LocalInputs {
        let b = states.len();
        let lp = pano.max_len;
        let lv = lp + 1;
        let mut inp = LocalInputs {
            lv,
            pos_fts: vec![0f32; b * lv * 14],
            masks: vec![false; b * lv],
            nav_masks: vec![false; b * lv],
        };
        for i in 0..b {
            let g = &states[i].map;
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
                inp.pos_fts[o..o + 7].copy_from_slice(&start);
                if r >= 1 && r <= cf.len() {
                    inp.pos_fts[o + 7..o + 14].copy_from_slice(&cf[r - 1]);
                }
                inp.masks[i * lv + r] = r < pano.lens[i] + 1;
                inp.nav_masks[i * lv + r] = r == 0 || pano.nav_types[i * lp + r - 1] == 1;
            }
        }
        inp
    }
}

impl Policy for DuetPolicy<'_> {
    type State = DuetState;
    type Instructions = DuetInstructions;

    fn start(&self, ob: &Observation) -> DuetState {
        let mut map = GraphMap::new(&ob.viewpoint);
        map.theta = self.config.theta;
        map.virtual_merge = self.config.graph == GraphMode::Virtual;
        update_map(&mut map, ob, self.config.graph);
        DuetState {
            map,
            slots: Vec::new(),
            visited: Vec::new(),
            no_vp_left: false,
        }
    }

    /// Mode `language` once per rollout, and the text's cross-attention keys/values.
    fn encode_instructions(&self, eps: &[Episode]) -> Result<DuetInstructions, AgentError> {
        let (txt_ids, txt_masks) =
            crate::policy::instruction_batch(eps, self.config.max_instr_len, &self.device);
        let (txt_embeds, text_context) = timing::model(&self.device, || {
            let txt_embeds = self.model.language(LanguageInput {
                txt_ids,
                txt_masks: txt_masks.clone(),
            });
            let text_context = self.model.text_context(txt_embeds.clone());
            (txt_embeds, text_context)
        });
        Ok(DuetInstructions {
            txt_embeds,
            txt_masks,
            text_context,
        })
    }

    /// Panorama → map update → global and local inputs → navigation; logits over map slots
    /// (unreachable virtual nodes masked).
    fn score(
        &self,
        instructions: &DuetInstructions,
        states: &mut [DuetState],
        obs: &[Observation],
        ended: &[bool],
        t: usize,
        _with_states: bool,
    ) -> Result<Scores, AgentError> {
        let b = states.len();
        let device = &self.device;
        for i in 0..b {
            if !ended[i] {
                states[i].map.set_step_id(&obs[i].viewpoint, t + 1);
            }
        }
        let pano = PanoramaBatch::from_observations(obs);
        let pout = self.panorama(&pano)?;
        self.update_node_embeds(states, obs, ended, &pano, &pout);
        let d = pout.pano_embeds.dims()[2];
        let global = self.global_inputs(states, obs, d);
        let local = self.local_inputs(states, obs, &pano);

        let mut node_ids = Ids::default();
        let vp_cands: Vec<Vec<Option<i64>>> = pano
            .cand_vpids
            .iter()
            .map(|cands| {
                std::iter::once(None)
                    .chain(cands.iter().map(|v| Some(node_ids.get(v))))
                    .collect()
            })
            .collect();
        let gmap_vpids: Vec<Vec<Option<i64>>> = states
            .iter()
            .map(|s| {
                s.slots
                    .iter()
                    .map(|v| v.as_deref().map(|s| node_ids.get(s)))
                    .collect()
            })
            .collect();
        let vp_img_embeds = Tensor::cat(
            vec![Tensor::<3>::zeros([b, 1, d], device), pout.pano_embeds],
            1,
        );
        let (lg, lv) = (global.lg, local.lv);
        let input = NavigationInput {
            txt_embeds: instructions.txt_embeds.clone(),
            txt_masks: instructions.txt_masks.clone(),
            text_context: Some(instructions.text_context.clone()),
            gmap_img_embeds: global.img_embeds,
            gmap_step_ids: int2(global.step_ids, [b, lg], device),
            gmap_pos_fts: tensor3(global.pos_fts, [b, lg, 7], device),
            gmap_masks: bool2(global.masks, [b, lg], device),
            gmap_pair_dists: tensor3(global.pair_dists, [b, lg, lg], device),
            gmap_visited_masks: bool2(global.visited.clone(), [b, lg], device),
            gmap_visited_host: Some(global.visited),
            gmap_vpids,
            vp_img_embeds,
            vp_pos_fts: tensor3(local.pos_fts, [b, lv, 14], device),
            vp_masks: bool2(local.masks, [b, lv], device),
            vp_nav_masks: bool2(local.nav_masks, [b, lv], device),
            vp_cand_vpids: vp_cands,
        };
        let nav = timing::model(device, || self.model.navigation(input))?;
        let mut logits = nav.fused_logits;
        if self.masked() {
            logits = logits.mask_fill(
                bool2(global.unreachable, [b, lg], device),
                f32::NEG_INFINITY,
            );
        }
        Ok(Scores::logits(logits))
    }

    fn observe_probs(&self, state: &mut DuetState, ob: &Observation, probs: &[f32]) {
        state.map.set_stop_score(&ob.viewpoint, probs[0] as f64);
    }

    fn teacher(
        &self,
        state: &DuetState,
        ob: &Observation,
        ep: &Episode,
        step: TeacherStep,
        env_distance: &dyn Fn(&str, &str) -> f64,
    ) -> i64 {
        let goal = match self.config.expert_goal {
            ExpertGoal::PathEnd => ep.path.last().cloned().unwrap_or_default(),
            ExpertGoal::Endpoint => ep.endpoint.clone(),
        };
        let inp = TeacherInput {
            ended: false,
            imitation: step.imitation,
            t: step.t,
            cur: &ob.viewpoint,
            gt_path: &ep.path,
            goal: &goal,
            vpids: &state.slots,
            visited: &state.visited,
        };
        teacher_action(&inp, env_distance, |x, y| state.map.graph.distance(x, y))
    }

    /// Teacher and sample feedback stop at the end of the episode path, argmax at slot 0; an
    /// action walks the map's shortest path to its node.
    fn decide(
        &self,
        state: &DuetState,
        ob: &Observation,
        ep: &Episode,
        feedback: Feedback,
        a: usize,
    ) -> Move {
        let stop = match feedback {
            Feedback::Teacher | Feedback::Sample => ep.path.last() == Some(&ob.viewpoint),
            Feedback::Argmax => a == 0,
        };
        if stop || state.no_vp_left {
            return Move::Stop;
        }
        match state.slots.get(a).cloned().flatten() {
            Some(node) => Move::Walk(state.map.graph.path(&ob.viewpoint, &node)),
            None => Move::Stop,
        }
    }

    /// Back to the visited node with the highest stop probability.
    fn final_walk(&self, state: &DuetState, ob: &Observation) -> Option<Vec<String>> {
        let stop_node = state.map.best_stop_node()?;
        (stop_node != ob.viewpoint).then(|| state.map.graph.path(&ob.viewpoint, stop_node))
    }

    fn update(&self, state: &mut DuetState, ob: &Observation) {
        update_map(&mut state.map, ob, self.config.graph);
    }
}
