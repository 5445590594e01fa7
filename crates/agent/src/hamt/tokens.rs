//! HAMT's per-step inputs from an [`Observation`] (`_cand_pano_feature_variable` and
//! `_history_variable` of
//! <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/r2r/agent_cmt.py>).

use obvln_env::Observation;

/// Views of a panorama.
pub const VIEWS: usize = 36;

/// The observation tokens of one item, unpadded: the candidates in env order (nav type 1, the
/// feature of the candidate's best view, its HAMT angle), STOP (zeros, nav type 2), then the
/// views no candidate points at, by increasing index (nav type 0, the view feature and HAMT view
/// angle relative to the current view).
#[derive(Debug, Clone, PartialEq)]
pub struct ObTokens {
    /// `len × F` features.
    pub img: Vec<f32>,
    pub angles: Vec<[f32; 4]>,
    pub nav_types: Vec<i64>,
    /// Number of candidates (= the STOP index).
    pub n_cand: usize,
    /// The view index of each token (`None` for STOP).
    pub views: Vec<Option<usize>>,
}

impl ObTokens {
    pub fn len(&self) -> usize {
        self.nav_types.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nav_types.is_empty()
    }
}

pub fn observation_tokens(ob: &Observation) -> ObTokens {
    let f = ob.feature_dim;
    let view_angles = ob.hamt_view_angles();
    let n_cand = ob.candidates.len();
    let mut t = ObTokens {
        img: Vec::with_capacity((n_cand + 1 + VIEWS) * f),
        angles: Vec::new(),
        nav_types: Vec::new(),
        n_cand,
        views: Vec::new(),
    };
    let mut used = [false; VIEWS];
    for c in &ob.candidates {
        t.img.extend_from_slice(ob.view_feature(c.point_id));
        t.angles.push(c.hamt_angle);
        t.nav_types.push(1);
        t.views.push(Some(c.point_id));
        used[c.point_id] = true;
    }
    t.img.extend(std::iter::repeat_n(0.0, f));
    t.angles.push([0.0; 4]);
    t.nav_types.push(2);
    t.views.push(None);
    for (ix, &u) in used.iter().enumerate() {
        if !u {
            t.img.extend_from_slice(ob.view_feature(ix));
            t.angles.push(view_angles[ix]);
            t.nav_types.push(0);
            t.views.push(Some(ix));
        }
    }
    t
}

/// What a history token needs from the node where a decision was taken.
#[derive(Debug, Clone, PartialEq)]
pub struct LeftNode {
    /// Feature of the view the agent faces (`feature[viewIndex]`).
    pub img: Vec<f32>,
    /// All 36 view features.
    pub pano: Vec<f32>,
    /// HAMT view angles relative to the current view.
    pub pano_angles: [[f32; 4]; VIEWS],
    /// (viewpoint, HAMT angle) of each candidate.
    pub candidates: Vec<(String, [f32; 4])>,
}

/// The inputs of one history token.
#[derive(Debug, Clone, PartialEq)]
pub struct PendingStep {
    pub img: Vec<f32>,
    /// The taken candidate's angle (zeros if none matches).
    pub angle: [f32; 4],
    pub pano: Vec<f32>,
    pub pano_angles: [[f32; 4]; VIEWS],
    /// Position id.
    pub step: usize,
}

impl LeftNode {
    pub fn at(ob: &Observation) -> Self {
        Self {
            img: ob.view_feature(ob.view_index).to_vec(),
            pano: ob.features.to_vec(),
            pano_angles: ob.hamt_view_angles(),
            candidates: ob
                .candidates
                .iter()
                .map(|c| (c.viewpoint.clone(), c.hamt_angle))
                .collect(),
        }
    }

    /// The token inputs once the agent moved to `arrived` as its `step`-th move.
    pub fn into_step(self, arrived: &str, step: usize) -> PendingStep {
        let angle = self
            .candidates
            .iter()
            .find(|(v, _)| v == arrived)
            .map(|(_, a)| *a)
            .unwrap_or([0.0; 4]);
        PendingStep {
            img: self.img,
            angle,
            pano: self.pano,
            pano_angles: self.pano_angles,
            step,
        }
    }
}
