//! Everything a run reads from the data root: scans, features, instructions, R2R-UNO block sets,
//! and the episodes built from them (`construct_instrs`, `DynamicBatch`, `AugBatch`).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use obvln_data::annotations::{
    BlockEntry, BlockSets, InstructionItem, construct_instrs, load_paths, load_splits, split_file,
};
use obvln_data::features::{FeatureStore, InpaintStore, SafetensorsFeatureStore};
use obvln_data::tokenizer::BertTokenizer;
use obvln_env::{Episode, World, block_episode, r2r_episode};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::config::Config;
use crate::error::{Result, TrainError};
use crate::eval::EvalSet;

/// One training instruction with its pool of obstructed variants (all loaded block sets).
#[derive(Debug, Clone)]
pub struct TrainItem {
    pub item: InstructionItem,
    /// `(x, k, entry)`: entry k of block set x.
    pub pool: Vec<(usize, usize, BlockEntry)>,
}

/// Everything loaded for a run.
pub struct Data {
    pub root: PathBuf,
    pub world: Arc<World>,
    pub features: Arc<dyn FeatureStore>,
    pub inpaint: Option<Arc<dyn InpaintStore>>,
    pub vocab_size: usize,
    pub train: Vec<TrainItem>,
    pub aug: Vec<TrainItem>,
    /// split → set (`r2r`, `block1`, …) → episodes.
    pub eval: BTreeMap<String, BTreeMap<EvalSet, Vec<Episode>>>,
    /// The evaluation splits without ground truth (R2R test: every path holds only its start):
    /// their episodes are rolled out for a submission, never scored.
    pub without_ground_truth: BTreeSet<String>,
}

/// The suffix of the unobstructed evaluation copy of an instruction (`"{path_id}_{k}_0_0"`),
/// beside the R2R-UNO copies `"{path_id}_{k}_{x}_{j}"`.
pub const R2R_COPY_SUFFIX: &str = "_0_0";

/// Whether a split's instructions carry no ground truth: every path is its start alone (the
/// R2R test split; DUET's env keeps no `gt_trajs` for such paths,
/// https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/r2r/env.py `_get_gt_trajs`).
pub fn lacks_ground_truth(items: &[InstructionItem]) -> bool {
    !items.is_empty() && items.iter().all(|it| it.path.len() == 1)
}

/// What a data root lacks (for a clear error before anything is loaded).
pub fn missing_inputs(cfg: &Config, root: &Path, with_train: bool) -> Vec<String> {
    let mut miss = Vec::new();
    if !root.join("connectivity").is_dir() {
        miss.push(format!(
            "{}/connectivity/ (Matterport3D navigation graphs)",
            root.display()
        ));
    }
    let r2r = root.join("R2R");
    let mut splits: Vec<&str> = cfg.data.eval_splits.iter().map(String::as_str).collect();
    if with_train {
        splits.push(&cfg.data.train_split);
    }
    for s in splits {
        if split_file(&r2r, s).is_err() {
            miss.push(format!(
                "{}/R2R_{s}.json (or R2R_{s}_enc.json)",
                r2r.display()
            ));
        }
    }
    if !root.join("tokenizer").join("tokenizer.json").is_file() {
        miss.push(format!("{}/tokenizer/tokenizer.json", root.display()));
    }
    if !root.join(&cfg.data.features).is_file() {
        miss.push(format!(
            "{} (data.features: view features, safetensors [36, dim] per \"scan_vp\")",
            root.join(&cfg.data.features).display()
        ));
    }
    if cfg.data.use_inpaint
        && !cfg.data.inpaint_features.is_empty()
        && !root.join(&cfg.data.inpaint_features).is_file()
    {
        miss.push(format!(
            "{} (data.inpaint_features; set data.use_inpaint = false to train without)",
            root.join(&cfg.data.inpaint_features).display()
        ));
    }
    let mut xs: Vec<usize> = cfg.data.eval_blocks.clone();
    if with_train {
        xs.extend(&cfg.data.train_blocks);
    }
    xs.sort();
    xs.dedup();
    for x in xs {
        let f = root
            .join("R2R-UNO")
            .join(obvln_data::annotations::block_file_name(x));
        if !f.is_file() {
            miss.push(format!("{} (R2R-UNO Block-{x})", f.display()));
        }
    }
    if !cfg.data.aug.is_empty() && !root.join(&cfg.data.aug).is_file() {
        miss.push(format!(
            "{} (data.aug: PREVALENT augmentation; \"\" to train without)",
            root.join(&cfg.data.aug).display()
        ));
    }
    if !cfg.model.checkpoint.is_empty() && !Path::new(&cfg.model.checkpoint).is_file() {
        miss.push(format!(
            "{} (model.checkpoint: official pretrained DUET, e.g. model_step_*.pt)",
            cfg.model.checkpoint
        ));
    }
    miss
}

fn pools(items: Vec<InstructionItem>, blocks: &BlockSets, xs: &[usize]) -> Vec<TrainItem> {
    items
        .into_iter()
        .map(|item| {
            let mut pool = Vec::new();
            for &x in xs {
                for (k, e) in blocks
                    .entries(x, &item.scan, item.path_id)
                    .iter()
                    .enumerate()
                {
                    pool.push((x, k, e.clone()));
                }
            }
            TrainItem { item, pool }
        })
        .collect()
}

/// Loads the data root of `cfg` (training parts only with `with_train`).
pub fn load(cfg: &Config, with_train: bool) -> Result<Data> {
    let root = cfg.data_root().map_err(|problem| TrainError::Data {
        file: PathBuf::from(&cfg.data.root),
        problem,
    })?;
    let miss = missing_inputs(cfg, &root, with_train);
    if !miss.is_empty() {
        return Err(TrainError::Data {
            file: root,
            problem: format!(
                "the data root is incomplete (data.root in the config); missing:\n  - {}",
                miss.join("\n  - ")
            ),
        });
    }
    let tok = BertTokenizer::from_data_dir(&root)?;
    let r2r = root.join("R2R");
    let mut splits: Vec<&str> = cfg.data.eval_splits.iter().map(String::as_str).collect();
    if with_train {
        splits.push(&cfg.data.train_split);
    }
    let mut per_split = BTreeMap::new();
    let mut scans = std::collections::BTreeSet::new();
    for s in &splits {
        let paths = load_splits(&r2r, &[s])?;
        scans.extend(paths.iter().map(|p| p.scan.clone()));
        per_split.insert(
            s.to_string(),
            construct_instrs(&paths, cfg.data.max_instr_len, Some(&tok))?,
        );
    }
    let mut aug_items = Vec::new();
    if with_train && !cfg.data.aug.is_empty() {
        let paths = load_paths(&root.join(&cfg.data.aug))?;
        scans.extend(paths.iter().map(|p| p.scan.clone()));
        aug_items = construct_instrs(&paths, cfg.data.max_instr_len, Some(&tok))?;
    }
    let scans: Vec<String> = scans.into_iter().collect();
    let world = Arc::new(World::load_scans(&root.join("connectivity"), &scans)?);
    let fts = Arc::new(SafetensorsFeatureStore::open(
        &root.join(&cfg.data.features),
    )?);
    let inpaint: Option<Arc<dyn InpaintStore>> =
        if cfg.data.use_inpaint && !cfg.data.inpaint_features.is_empty() {
            Some(Arc::new(SafetensorsFeatureStore::open(
                &root.join(&cfg.data.inpaint_features),
            )?))
        } else {
            None
        };
    let mut xs = cfg.data.eval_blocks.clone();
    xs.extend(&cfg.data.train_blocks);
    xs.sort();
    xs.dedup();
    let blocks = BlockSets::load(&root.join("R2R-UNO"), &xs)?;

    let train = if with_train {
        pools(
            per_split.remove(&cfg.data.train_split).unwrap_or_default(),
            &blocks,
            &cfg.data.train_blocks,
        )
    } else {
        Vec::new()
    };
    let aug = pools(aug_items, &blocks, &[]);

    let mut eval = BTreeMap::new();
    let mut without_ground_truth = BTreeSet::new();
    for s in &cfg.data.eval_splits {
        let items = per_split.get(s).cloned().unwrap_or_default();
        let labelled = !lacks_ground_truth(&items);
        if !labelled {
            tracing::info!(
                split = %s,
                instructions = items.len(),
                "no ground truth (paths hold only the start): predictions only, no metrics"
            );
            without_ground_truth.insert(s.clone());
        }
        let mut sets = BTreeMap::new();
        let r2r: Vec<Episode> = items
            .iter()
            .filter(|it| !labelled || it.path.len() > 1)
            .map(|it| r2r_episode(it, format!("{}{R2R_COPY_SUFFIX}", it.instr_id)))
            .collect();
        sets.insert(
            EvalSet::R2r,
            subset(r2r, cfg.data.max_eval_episodes, cfg.seed),
        );
        for &x in &cfg.data.eval_blocks {
            let mut eps = Vec::new();
            for it in &items {
                for (k, e) in blocks.entries(x, &it.scan, it.path_id).iter().enumerate() {
                    if e.detailed_path.len() > 1 {
                        eps.push(block_episode(it, x, k, e, cfg.fidelity));
                    }
                }
            }
            sets.insert(
                EvalSet::Block(x),
                subset(eps, cfg.data.max_eval_episodes, cfg.seed),
            );
        }
        eval.insert(s.clone(), sets);
    }
    tracing::info!(
        root = %root.display(),
        train = train.len(),
        obstructed_train = train.iter().map(|t| t.pool.len()).sum::<usize>(),
        aug = aug.len(),
        scans = scans.len(),
        "data loaded"
    );
    Ok(Data {
        root,
        world,
        features: fts,
        inpaint,
        vocab_size: tok.vocab_size(),
        train,
        aug,
        eval,
        without_ground_truth,
    })
}

/// A seeded subset of at most `n` episodes (`n = 0`: all), kept in the original order.
fn subset(eps: Vec<Episode>, n: usize, seed: u64) -> Vec<Episode> {
    if n == 0 || eps.len() <= n {
        return eps;
    }
    let mut idx: Vec<usize> = (0..eps.len()).collect();
    idx.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x5eed));
    let mut keep: Vec<usize> = idx[..n].to_vec();
    keep.sort();
    keep.into_iter().map(|i| eps[i].clone()).collect()
}

/// Sequential batches over a list reshuffled every epoch (DUET `_next_minibatch`: a short last
/// batch is topped up from the start of the reshuffled list). Fully determined by
/// `(seed, epoch, ix)`, so a resumed run draws the same batches.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Cursor {
    pub epoch: u64,
    pub ix: usize,
}

/// The order of epoch `epoch`: the identity shuffled by an RNG seeded from `(seed, epoch)`.
pub fn epoch_order(n: usize, seed: u64, epoch: u64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(
        seed.wrapping_mul(1_000_003).wrapping_add(epoch),
    ));
    order
}

/// Cached epoch orders (recomputed only when the epoch or the list length changes).
#[derive(Debug, Clone, Default)]
pub struct OrderCache {
    key: Option<(usize, u64, u64)>,
    pub order: Vec<usize>,
}

impl OrderCache {
    pub fn get(&mut self, n: usize, seed: u64, epoch: u64) -> &mut Vec<usize> {
        if self.key != Some((n, seed, epoch)) {
            self.order = epoch_order(n, seed, epoch);
            self.key = Some((n, seed, epoch));
        }
        &mut self.order
    }
}

impl Cursor {
    /// Indices of the next batch (advances the cursor).
    pub fn next_batch(
        &mut self,
        n: usize,
        batch: usize,
        seed: u64,
        order: &mut Vec<usize>,
    ) -> Vec<usize> {
        if order.len() != n {
            *order = epoch_order(n, seed, self.epoch);
        }
        let end = (self.ix + batch).min(n);
        let mut out: Vec<usize> = order[self.ix..end].to_vec();
        if out.len() < batch {
            self.epoch += 1;
            *order = epoch_order(n, seed, self.epoch);
            let rest = (batch - out.len()).min(n);
            out.extend_from_slice(&order[..rest]);
            self.ix = rest;
        } else {
            self.ix = end;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cursor_epochs_and_resume() {
        let (n, b, seed) = (10, 4, 3);
        let mut c = Cursor { epoch: 0, ix: 0 };
        let mut order = Vec::new();
        let all: Vec<Vec<usize>> = (0..6)
            .map(|_| c.next_batch(n, b, seed, &mut order))
            .collect();
        // the first epoch covers every index once in the first 2.5 batches
        let mut first: Vec<usize> = all[..2].concat();
        first.extend(&all[2][..2]);
        first.sort();
        assert_eq!(first, (0..10).collect::<Vec<_>>());
        // a cursor restored from (epoch, ix) continues identically
        let mut c2 = Cursor { epoch: 0, ix: 0 };
        let mut o2 = Vec::new();
        for _ in 0..3 {
            c2.next_batch(n, b, seed, &mut o2);
        }
        let mut c3 = c2.clone();
        let mut o3 = Vec::new();
        let rest: Vec<Vec<usize>> = (0..3).map(|_| c3.next_batch(n, b, seed, &mut o3)).collect();
        assert_eq!(rest, all[3..].to_vec());
    }
}
