//! R2R-UNO block sets of the synthetic world, via obvln-uno (reference fidelity).

use std::path::Path;

use obvln_uno::{Fidelity, UnoInput};

use crate::SynthError;

/// Per R2R path: scan, path_id and its blockable edges as viewpoint-id pairs.
pub type BlockableEdges = Vec<(String, i64, Vec<(String, String)>)>;

fn uno_err(path: &Path, e: impl std::fmt::Display) -> SynthError {
    SynthError::Output {
        path: path.to_path_buf(),
        problem: format!("R2R-UNO: {e}"),
    }
}

/// Reads back the connectivity and R2R files written under `root`, writes
/// `R2R-UNO/block_edge_list.json` (step00) and `R2R-UNO/block_{1,2,3}_edge_list.json`
/// (`get_block_data.py --nums n`, [`Fidelity::Reference`]), and returns per R2R path (scan,
/// path_id) its blockable edges as viewpoint ids.
pub fn write_block_sets(root: &Path) -> Result<BlockableEdges, SynthError> {
    let input = UnoInput::load(root).map_err(|e| uno_err(root, e))?;
    let dir = root.join("R2R-UNO");
    let lists = obvln_uno::block_edge_list(&input);
    let p = dir.join("block_edge_list.json");
    obvln_uno::write_edge_list_json(&p, &input, &lists).map_err(|e| uno_err(&p, e))?;
    for n in 1..=3 {
        let set =
            obvln_uno::generate(&input, n, Fidelity::Reference).map_err(|e| uno_err(root, e))?;
        let p = dir.join(format!("block_{n}_edge_list.json"));
        obvln_uno::write_block_json(&p, &input, &set).map_err(|e| uno_err(&p, e))?;
    }
    Ok(input
        .paths
        .iter()
        .zip(&lists)
        .map(|(p, edges)| {
            let ids = edges
                .iter()
                .map(|&(a, b)| (p.graph.id(a).to_string(), p.graph.id(b).to_string()))
                .collect();
            (p.scan.clone(), p.path_id, ids)
        })
        .collect())
}
