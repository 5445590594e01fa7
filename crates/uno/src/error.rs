use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum UnoError {
    #[error(transparent)]
    Io(#[from] obvln_io::IoError),
    #[error(transparent)]
    Graph(#[from] obvln_graph::GraphError),
    #[error("{file}: R2R item {index}: {message}")]
    BadItem {
        file: PathBuf,
        index: usize,
        message: String,
    },
    #[error(
        "path_id {path_id} appears twice ({first} and {second}); R2R-UNO needs unique path_ids across splits"
    )]
    DuplicatePathId {
        path_id: i64,
        first: String,
        second: String,
    },
    #[error("{split} path {path_id}: scan {scan} has no connectivity graph")]
    UnknownScan {
        split: String,
        path_id: i64,
        scan: String,
    },
    #[error("{split} path {path_id} (scan {scan}): viewpoint {vp} is not in the navigation graph")]
    NotANode {
        split: String,
        path_id: i64,
        scan: String,
        vp: String,
    },
    #[error(
        "{split} path {path_id} (scan {scan}): {a} -> {b} is not an edge of the navigation graph"
    )]
    NotAnEdge {
        split: String,
        path_id: i64,
        scan: String,
        a: String,
        b: String,
    },
    #[error(
        "{split} path {path_id} (scan {scan}): edge {a} - {b} is used twice; the reference cannot block it twice"
    )]
    RepeatedEdge {
        split: String,
        path_id: i64,
        scan: String,
        a: String,
        b: String,
    },
    #[error("block count must be >= 1, got {0}")]
    BadBlockCount(usize),
}
