//! Errors of the graph crate: every variant names the file (or scan), the index and the problem.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    #[error("{file}: {source}")]
    Io {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Malformed JSON, or a field of the wrong type / missing.
    #[error("{file}: invalid connectivity JSON{}{}: {message}",
        index.map(|i| format!(" at viewpoint {i}")).unwrap_or_default(),
        field.as_ref().map(|f| format!(", field `{f}`")).unwrap_or_default())]
    Json {
        file: String,
        index: Option<usize>,
        field: Option<String>,
        message: String,
    },
    #[error(
        "{file}: viewpoint {index} ({id}): field `{field}` has {found} entries, expected {expected}"
    )]
    WrongLength {
        file: String,
        index: usize,
        id: String,
        field: &'static str,
        found: usize,
        expected: usize,
    },
    #[error(
        "{file}: asymmetric `unobstructed` matrix: unobstructed[{i}][{j}] is true but unobstructed[{j}][{i}] \
         is false ({id_i} -> {id_j}); the graph must be undirected"
    )]
    Asymmetric {
        file: String,
        i: usize,
        j: usize,
        id_i: String,
        id_j: String,
    },
    #[error("{file}: viewpoint {index} ({id}) is marked unobstructed to itself (self-loop)")]
    SelfLoop {
        file: String,
        index: usize,
        id: String,
    },
    #[error("{file}: viewpoint id {id} appears twice (indices {first} and {second})")]
    DuplicateViewpoint {
        file: String,
        id: String,
        first: usize,
        second: usize,
    },
    #[error("scan {scan}: unknown viewpoint {id}")]
    UnknownViewpoint { scan: String, id: String },
    #[error("{file}: file name is not `<scan>_connectivity.json`")]
    BadFileName { file: PathBuf },
    #[error("{dir}: no `*_connectivity.json` files (and no scans.txt)")]
    NoScans { dir: PathBuf },
}
