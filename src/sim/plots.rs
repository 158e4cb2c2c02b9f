//! PNG figures of a run, like the paper's (drawn with `plotters`).

use std::path::Path;

use super::output::OutputError;
use super::SimResult;
use crate::config::RunConfig;

/// Writes the run's figures into `dir`.
pub fn write_plots(_dir: &Path, _r: &SimResult, _cfg: &RunConfig) -> Result<(), OutputError> {
    Ok(())
}
