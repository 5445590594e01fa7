//! Steps 04–05 around the models: the ten object categories, the candidate names, the
//! `Inpainter` and `Scorer` interfaces the generative models plug into (part 2 ports SD-1.5
//! inpainting and CLIP ViT-L/14), implementations that need no weights, and the final choice
//! (<https://github.com/honghd16/ObstructedVLN/blob/93a593c/R2R-UNO/step05_generate_final_list.py>).

use std::path::{Path, PathBuf};

use crate::image::{Gray, Rgb};
use crate::{Fidelity, VisualError};

/// The objects of step 03 (and the paper), in the reference's order.
pub const OBJECTS: [&str; 10] = [
    "chair",
    "table",
    "sofa",
    "potted plant",
    "basket",
    "exercise equipment",
    "vacuum cleaner",
    "suitcase",
    "toy",
    "dog",
];

/// One unit of work: the edge vpA → vpB of a path (only vpA's panorama is edited).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct EntryKey {
    pub scan: String,
    pub path_id: String,
    pub here: String,
    pub other: String,
}

impl EntryKey {
    /// `<scan>/<path_id>/<vpA>/<vpB>`, the folder of the entry in every reference directory.
    pub fn rel_dir(&self) -> PathBuf {
        [&self.scan, &self.path_id, &self.here, &self.other]
            .iter()
            .collect()
    }

    /// `inpaint_features.hdf5` key `"{scan}_{path_id}_{vpA}_{vpB}"`.
    pub fn feature_key(&self) -> String {
        format!(
            "{}_{}_{}_{}",
            self.scan, self.path_id, self.here, self.other
        )
    }

    /// A 64-bit seed of this entry (FNV-1a of the key) for `fixed` fidelity's per-entry choices.
    pub fn seed(&self, base: u64) -> u64 {
        let mut h = 0xcbf2_9ce4_8422_2325u64 ^ base;
        for b in self.feature_key().bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        h
    }
}

/// File name of a candidate, `<pointId>_<obj>.jpg` (names may contain spaces).
pub fn candidate_name(point_id: usize, object: &str) -> String {
    format!("{point_id}_{object}.jpg")
}

/// Step 03's generator: one candidate image of `object` for the masked target view.
pub trait Inpainter {
    fn inpaint(
        &mut self,
        entry: &EntryKey,
        point_id: usize,
        view: &Rgb,
        mask: &Gray,
        object: &str,
    ) -> Result<Rgb, VisualError>;
}

/// Step 04's scorer: how well a candidate shows `category` inside the mask (the reference: CLIP
/// ViT-L/14 `logits_per_image` of the candidate composited on white outside the mask).
pub trait Scorer {
    fn score(
        &mut self,
        entry: &EntryKey,
        point_id: usize,
        candidate: &Rgb,
        mask: &Gray,
        category: &str,
    ) -> Result<f64, VisualError>;
}

/// Candidates made elsewhere (a user's own diffusers run), in the reference layout
/// `<dir>/<scan>/<path_id>/<vpA>/<vpB>/<pointId>_<obj>.jpg` (step 03's `all_inpaint_results`).
#[derive(Debug, Clone)]
pub struct DirectoryInpainter {
    pub dir: PathBuf,
}

impl Inpainter for DirectoryInpainter {
    fn inpaint(
        &mut self,
        entry: &EntryKey,
        point_id: usize,
        _view: &Rgb,
        _mask: &Gray,
        object: &str,
    ) -> Result<Rgb, VisualError> {
        let p = self
            .dir
            .join(entry.rel_dir())
            .join(candidate_name(point_id, object));
        crate::io::read_rgb(&p)
    }
}

/// Scores computed elsewhere: step 04's `inpaint_score.json` (`{image path: score}`), looked up
/// by the path suffix `<scan>/<path_id>/<vpA>/<vpB>/<pointId>_<obj>.jpg`.
#[derive(Debug, Clone)]
pub struct ScoreFile {
    file: PathBuf,
    scores: std::collections::HashMap<String, f64>,
}

impl ScoreFile {
    pub fn load(file: &Path) -> Result<Self, VisualError> {
        let raw: serde_json::Map<String, serde_json::Value> = obvln_io::read_json(file)?;
        let mut scores = std::collections::HashMap::with_capacity(raw.len());
        for (k, v) in raw {
            let s = v
                .as_f64()
                .filter(|s| s.is_finite())
                .ok_or_else(|| VisualError::Data {
                    file: file.to_path_buf(),
                    problem: format!("{k:?}: score {v} is not a finite number"),
                })?;
            // the last four folders and the name identify the candidate
            let parts: Vec<&str> = k.split('/').collect();
            let key = parts[parts.len().saturating_sub(5)..].join("/");
            scores.insert(key, s);
        }
        Ok(ScoreFile {
            file: file.to_path_buf(),
            scores,
        })
    }
}

impl Scorer for ScoreFile {
    fn score(
        &mut self,
        entry: &EntryKey,
        point_id: usize,
        _candidate: &Rgb,
        _mask: &Gray,
        category: &str,
    ) -> Result<f64, VisualError> {
        let key = format!(
            "{}/{}",
            entry.rel_dir().display(),
            candidate_name(point_id, category)
        );
        self.scores
            .get(&key)
            .copied()
            .ok_or_else(|| VisualError::Data {
                file: self.file.clone(),
                problem: format!("no score for {key:?}"),
            })
    }
}

/// A deterministic stand-in for the diffusion model: pastes an object-coloured sprite (an ellipse
/// filling the lower part of the mask's bounding box, its size and shade from the entry seed and
/// the object) into the masked region; the view is kept elsewhere.
#[derive(Debug, Clone, Default)]
pub struct SyntheticInpainter {
    pub seed: u64,
}

/// Colour of object `i` of [`OBJECTS`] in the synthetic world.
fn object_color(object: &str) -> [u8; 3] {
    let i = OBJECTS.iter().position(|o| *o == object).unwrap_or(0) as u32;
    [
        (40 + 53 * i % 200) as u8,
        (200 - 37 * i % 180) as u8,
        (90 + 71 * i % 160) as u8,
    ]
}

impl Inpainter for SyntheticInpainter {
    fn inpaint(
        &mut self,
        entry: &EntryKey,
        _point_id: usize,
        view: &Rgb,
        mask: &Gray,
        object: &str,
    ) -> Result<Rgb, VisualError> {
        let mut out = view.clone();
        let spans = mask.spans();
        let (Some(first), Some(last)) = (spans.first(), spans.last()) else {
            return Ok(out);
        };
        let (y0, y1) = (first[0] as f64, last[0] as f64);
        let x0 = spans.iter().map(|s| s[1]).min().unwrap_or(0) as f64;
        let x1 = spans.iter().map(|s| s[2]).max().unwrap_or(0) as f64;
        let r = entry.seed(self.seed ^ object.len() as u64);
        // size 55–95 % of the box, by entry and object
        let scale = 0.55 + 0.4 * ((r % 1000) as f64 / 1000.0);
        let (cx, cy) = ((x0 + x1) / 2.0, y1 - (y1 - y0) * scale / 2.0);
        let (rx, ry) = (
            ((x1 - x0) * scale / 2.0).max(1.0),
            ((y1 - y0) * scale / 2.0).max(1.0),
        );
        let color = object_color(object);
        for s in spans {
            let y = s[0] as f64;
            for x in s[1]..=s[2] {
                let (dx, dy) = ((x as f64 - cx) / rx, (y - cy) / ry);
                if dx * dx + dy * dy <= 1.0 {
                    out.put(x, s[0], color);
                }
            }
        }
        Ok(out)
    }
}

/// A deterministic stand-in for CLIP: 10 + 25 × the fraction of the mask's pixels that carry the
/// category's colour (a well-placed large sprite scores high, a failed one low), so the GMM sees
/// two populations as it does with real scores.
#[derive(Debug, Clone, Default)]
pub struct MaskOverlapScorer;

impl Scorer for MaskOverlapScorer {
    fn score(
        &mut self,
        _entry: &EntryKey,
        _point_id: usize,
        candidate: &Rgb,
        mask: &Gray,
        category: &str,
    ) -> Result<f64, VisualError> {
        let color = object_color(category);
        let (mut inside, mut hit) = (0usize, 0usize);
        for (i, &m) in mask.data.iter().enumerate() {
            if m != 0 {
                inside += 1;
                if candidate.data[i * 3..i * 3 + 3] == color {
                    hit += 1;
                }
            }
        }
        Ok(if inside == 0 {
            10.0
        } else {
            10.0 + 25.0 * hit as f64 / inside as f64
        })
    }
}

/// `get_top3`: the three objects with the best scores (stable on ties, as Python's
/// `sorted(..., reverse=True)`), for an entry none of whose candidates qualified.
pub fn top3(scores: &[f64; 10]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..10).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
    order.truncate(3);
    order
}

/// Step 05's pick among `candidates` (object indices): the reference draws with Python's unseeded
/// `random.choice`; here `reference` draws from one stream seeded by the run seed, in entry order,
/// and `fixed` from a generator seeded per entry (independent of the order and of other entries).
pub fn choose(
    candidates: &[usize],
    fidelity: Fidelity,
    entry: &EntryKey,
    seed: u64,
    stream: &mut u64,
) -> usize {
    let draw = match fidelity {
        Fidelity::Reference => {
            *stream = splitmix(*stream);
            *stream
        }
        Fidelity::Fixed => splitmix(entry.seed(seed)),
    };
    candidates[(draw % candidates.len() as u64) as usize]
}

fn splitmix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top3_is_stable_descending() {
        let s = [1.0, 5.0, 3.0, 5.0, 0.0, 2.0, 3.0, 4.0, 1.0, 5.0];
        assert_eq!(top3(&s), vec![1, 3, 9]);
        let t = [2.0, 1.0, 9.0, 0.0, 9.0, 8.0, 0.0, 0.0, 0.0, 0.0];
        assert_eq!(top3(&t), vec![2, 4, 5]);
    }

    #[test]
    fn names_and_keys_follow_the_reference_layout() {
        let e = EntryKey {
            scan: "S".into(),
            path_id: "12".into(),
            here: "a".into(),
            other: "b".into(),
        };
        assert_eq!(e.rel_dir(), PathBuf::from("S/12/a/b"));
        assert_eq!(e.feature_key(), "S_12_a_b");
        assert_eq!(candidate_name(13, "potted plant"), "13_potted plant.jpg");
    }
}
