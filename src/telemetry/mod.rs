//! Telemetry: log writers for what the node simulates.
//!
//! [`columns`] says what a log holds (groups of named, typed channels with
//! units); [`mf4`] and [`csv_log`] stream rows of those groups to ASAM MDF 4
//! and CSV files.

pub mod columns;
pub mod csv_log;
pub mod mf4;
