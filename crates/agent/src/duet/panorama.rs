//! DUET's panorama tokens (`_panorama_feature_variable` of
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/r2r/agent.py>, with ObVLN's seen
//! nodes after the candidates) and their padded batch.

use obvln_data::features::NUM_VIEWS;
use obvln_env::Observation;

/// One panorama token.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PanoToken {
    /// View whose feature the token carries.
    pub view: usize,
    /// 4 angle dims (candidate / seen-node / view angle).
    pub angle: [f32; 4],
    /// 1 = candidate or seen node, 0 = plain view.
    pub nav_type: u8,
}

impl PanoToken {
    /// DUET `loc_fts`: `[4 angle dims, 1, 1, 1]`.
    pub fn loc_fts(&self) -> [f32; 7] {
        let a = self.angle;
        [a[0], a[1], a[2], a[3], 1.0, 1.0, 1.0]
    }
}

/// Candidates in order (nav type 1), seen nodes (nav type 1), then every view not used by
/// either, ascending (nav type 0).
pub fn panorama_tokens(ob: &Observation) -> Vec<PanoToken> {
    let mut used = [false; NUM_VIEWS];
    let mut out = Vec::with_capacity(NUM_VIEWS + ob.candidates.len() + ob.seen_nodes.len());
    for c in &ob.candidates {
        used[c.point_id] = true;
        out.push(PanoToken {
            view: c.point_id,
            angle: c.angle,
            nav_type: 1,
        });
    }
    for s in &ob.seen_nodes {
        used[s.point_id] = true;
        out.push(PanoToken {
            view: s.point_id,
            angle: s.angle,
            nav_type: 1,
        });
    }
    for (ix, a) in ob.view_angles.iter().enumerate() {
        if !used[ix] {
            out.push(PanoToken {
                view: ix,
                angle: *a,
                nav_type: 0,
            });
        }
    }
    out
}

/// A padded batch of panorama tokens (row-major, zero padding, nav type 0 on padding).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PanoramaBatch {
    pub batch: usize,
    /// Longest token list in the batch.
    pub max_len: usize,
    pub feature_dim: usize,
    /// batch × max_len × feature_dim
    pub img_fts: Vec<f32>,
    /// batch × max_len × 7
    pub loc_fts: Vec<f32>,
    /// batch × max_len
    pub nav_types: Vec<u8>,
    /// Number of real tokens per item (`view_lens`).
    pub lens: Vec<usize>,
    /// Candidate viewpoint ids per item (`cand_vpids`).
    pub cand_vpids: Vec<Vec<String>>,
    /// Seen-node ids per item (`seen_vpids`).
    pub seen_vpids: Vec<Vec<String>>,
}

impl PanoramaBatch {
    /// Builds the padded batch of [`panorama_tokens`].
    pub fn from_observations(obs: &[Observation]) -> Self {
        let tokens: Vec<Vec<PanoToken>> = obs.iter().map(panorama_tokens).collect();
        let max_len = tokens.iter().map(Vec::len).max().unwrap_or(0);
        let dim = obs.first().map(|o| o.feature_dim).unwrap_or(0);
        let b = obs.len();
        let mut img = vec![0f32; b * max_len * dim];
        let mut loc = vec![0f32; b * max_len * 7];
        let mut nav = vec![0u8; b * max_len];
        for (i, (o, toks)) in obs.iter().zip(&tokens).enumerate() {
            for (t, tok) in toks.iter().enumerate() {
                let r = i * max_len + t;
                img[r * dim..(r + 1) * dim].copy_from_slice(&o.view_feature(tok.view)[..dim]);
                loc[r * 7..(r + 1) * 7].copy_from_slice(&tok.loc_fts());
                nav[r] = tok.nav_type;
            }
        }
        Self {
            batch: b,
            max_len,
            feature_dim: dim,
            img_fts: img,
            loc_fts: loc,
            nav_types: nav,
            lens: tokens.iter().map(Vec::len).collect(),
            cand_vpids: obs
                .iter()
                .map(|o| o.candidates.iter().map(|c| c.viewpoint.clone()).collect())
                .collect(),
            seen_vpids: obs
                .iter()
                .map(|o| o.seen_nodes.iter().map(|s| s.id.clone()).collect())
                .collect(),
        }
    }
}
