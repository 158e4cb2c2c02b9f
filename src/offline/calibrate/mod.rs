//! Parameter sweeps and calibration over config fields, offline.
//!
//! Parameters are config fields by their dotted paths, exactly as for
//! `driveline sim --set NAME=VALUE` (e.g. `scenario.tip.rise_rate_nm_per_s`,
//! `elements.transmission.lash_m`, `damping.first_mode`), so any point of a
//! sweep or calibration is reproduced by `driveline sim` with the same `--set`s.
//!
//! - [`grid`]: `NAME=START:STOP:STEPS` ranges, their point list and `K/N` shards;
//! - [`sweep`]: one run per point, the points' configs built from one parse
//!   and run in batches ([`crate::offline::sim::run_many`]) → `sweep.csv` +
//!   `sweep.json`, and the merge of shard directories;
//! - [`crate::offline::plot::sweep_figures`]: the sweep's figures;
//! - [`bisect`]: the highest value of one parameter whose clunk events stay
//!   within a limit (coarse scan for monotonicity, then k-section, a batch of
//!   runs per round).
//!
//! Data enters as a config path with overrides, leaves as tables, JSON and PNG files.
//! See `docs/calibration.md`.

pub mod bisect;
pub mod grid;
pub mod sweep;

use std::path::PathBuf;

/// Errors of sweeps, merges and calibrations.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    /// A `--param`, `--shard` or range string is invalid.
    #[error(transparent)]
    Grid(#[from] grid::GridError),
    /// A point's config does not load (e.g. a value out of range).
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A run failed.
    #[error("{what}: {source}")]
    Sim {
        /// The config or point.
        what: String,
        /// Cause.
        source: crate::offline::sim::SimError,
    },
    /// A run's outputs could not be written.
    #[error(transparent)]
    Output(#[from] crate::offline::sim::output::OutputError),
    /// A file or directory could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A sweep file is not what a sweep writes.
    #[error("{path}: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// `sweep.csv` holds what the writer cannot have written (or a table to be
    /// written holds what the reader would refuse), at a known place: typed,
    /// so that callers and tests see the row and column, not only the message.
    #[error("{path}: {at}: {problem}")]
    Table {
        /// The file.
        path: PathBuf,
        /// Where in it.
        at: sweep::TablePlace,
        /// What is wrong.
        problem: sweep::TableProblem,
    },
    /// Shard directories do not make one sweep.
    #[error("merge: {0}")]
    Merge(String),
    /// A figure could not be drawn.
    #[error("{path}: plotting failed: {message}")]
    Plot {
        /// The file.
        path: PathBuf,
        /// The backend's message.
        message: String,
    },
    /// The calibration's range does not bracket the limit.
    #[error("{0}")]
    NotBracketed(String),
    /// A calibration setting is invalid.
    #[error("{0}")]
    Invalid(String),
}
