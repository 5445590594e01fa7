//! R2R-UNO obstructed path-set generation (Block-1/2/3).
//!
//! Reproduces `R2R-UNO/step00_block_edge.py` ([`block_edge_list`]) and
//! `VLN-DUET/preprocess/get_block_data.py --nums x` ([`generate`] with [`Fidelity::Reference`])
//! of honghd16/ObstructedVLN entry for entry, and offers the paper's definition
//! ([`Fidelity::Paper`]). Output files: [`write_edge_list_json`], [`write_block_json`] (byte-identical
//! to the reference's `json.dump(..., indent=4, sort_keys=True)`); statistics: [`block_stats`], [`table1`].
//!
//! Counts on the real R2R train + val_seen + val_unseen (5,798 paths):
//!
//! | set | Reference: entries, mean/min/max real-path nodes | Paper: entries, mean/min/max |
//! |---|---|---|
//! | Block-1 | 22,981, 8.14 / 5 / 44 (98.8% of paths) | 22,250, 7.50 / 5 / 15 (98.4%) |
//! | Block-2 | 37,895, 9.67 / 6 / 61 (94.6%) | 36,907, 9.09 / 6 / 20 (93.8%) |
//! | Block-3 | 33,589, 11.14 / 7 / 52 (83.7%) | 32,759, 10.56 / 7 / 25 (83.0%) |
//!
//! `block_edge_list.json`: 5,727 paths, 22,981 edges (both modes). The paper's Table 1
//! (22,982 / 37,900 / 33,599; means 8.15 / 9.67 / 11.13) is the Reference behaviour.
//!
//! Reference details that matter for parity: detours are `nx.shortest_path(G, a, b)` without
//! weights on `G.copy()`, whose adjacency order differs from the loaded graph's
//! ([`obvln_graph::AdjOrder::Copied`]); path_id keys are sorted numerically in the file.
mod bench;
mod error;
mod generate;
mod input;
mod output;

pub use bench::{BenchReport, bench};
pub use error::UnoError;
pub use generate::{
    BlockSet, Entry, Fidelity, block_edge_list, generate, generate_with_progress, length_limit,
    path_entries_of,
};
pub use input::{IndexedPath, R2rPath, SPLITS, UnoInput, read_r2r_paths};
pub use output::{
    BlockStats, KeyOrder, block_json_bytes, block_json_canonical, block_stats,
    edge_list_json_bytes, edge_list_json_canonical, table1, write_block_json, write_edge_list_json,
};
