//! Matterport3D navigation graphs: loading, shortest paths (Dijkstra, networkx-compatible BFS),
//! MatterSim angles.
//!
//! * [`ScanGraph`]: one scan, built as `load_nav_graphs` does; viewpoints addressed by their index
//!   in the connectivity file.
//! * [`BlockedEdges`]: a set of removed edges; every search takes one.
//! * [`ScanGraph::bfs_path`] / [`ScanGraph::bfs_path_in`]: networkx `shortest_path` (unweighted)
//!   with its exact tie-breaking; [`ScanGraph::distances`]: cached all-pairs Dijkstra.
//! * [`heading_elevation`]: MatterSim angles between two positions.

mod angles;
mod bfs;
mod blocked;
mod dijkstra;
mod error;
mod graph;
mod parse;

pub use angles::{heading_elevation, heading_elevation_f32, py_mod};
pub use bfs::BfsScratch;
pub use blocked::{BlockedEdges, is_blocked};
pub use dijkstra::{DistanceTable, ShortestPaths};
pub use error::GraphError;
pub use graph::{
    AdjOrder, DEFAULT_CACHE_CAPACITY, ScanGraph, Viewpoint, distance, list_scans, load_all,
    load_scans,
};
