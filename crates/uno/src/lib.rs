//! R2R-UNO obstructed path-set generation (Block-1/2/3).
//!
//! Reproduces `R2R-UNO/step00_block_edge.py` ([`block_edge_list`]) and
//! `VLN-DUET/preprocess/get_block_data.py --nums x` ([`generate`] with [`Fidelity::Reference`])
//! of honghd16/ObstructedVLN entry for entry, and offers the paper's definition
//! ([`Fidelity::Paper`]). Output files: [`write_edge_list_json`], [`write_block_json`] (byte-identical
//! to the reference's `json.dump(..., indent=4, sort_keys=True)`); statistics: [`block_stats`], [`table1`].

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
