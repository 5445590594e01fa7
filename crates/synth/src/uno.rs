//! R2R-UNO block sets of the synthetic world, via obvln-uno.

use std::path::Path;

use crate::SynthError;

/// Writes `R2R-UNO/block_{1,2,3}_edge_list.json` for the data root being written at `root`.
pub fn write_block_sets(_root: &Path) -> Result<(), SynthError> {
    // TODO(h6): call obvln-uno once its library lands.
    Ok(())
}
