//! Many offline runs at once: configs that share a model's structure step
//! together, one scenario per SIMD lane, and the rest run alone.
//!
//! Data enters as run-ready [`RunConfig`]s; it leaves as one [`SimResult`]
//! per config, in the order given, each what [`super::run`] returns for it
//! (events, raw re-entries, counts, shuffle and trace the same; only
//! `wall_time_s`, which then covers the batch, differs).

use rayon::prelude::*;

use super::{run, SimError, SimOptions, SimResult};
use crate::config::RunConfig;

/// Scenarios one call of the lane kernel steps together.
pub const LANES: usize = 4;

/// How many runs [`run_many`] keeps busy at once on this machine: the lanes
/// of a batch times the worker threads (what a caller probing in rounds,
/// as `calibrate` does, should ask for per round).
pub fn capacity() -> usize {
    LANES * rayon::current_num_threads().max(1)
}

/// Runs every config, on all cores; the results in the order of `cfgs`.
pub fn run_many(cfgs: &[RunConfig], opts: SimOptions) -> Vec<Result<SimResult, SimError>> {
    cfgs.par_iter().map(|c| run(c, opts)).collect()
}
