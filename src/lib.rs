//! driveline-hil: a real-time hardware-in-the-loop node that simulates a car's
//! driveline (shuffle and clunk) for a transmission controller under test.
//!
//! Data flows one way: [`config`] (TOML) → [`model`] (matrices, modes, forcing)
//! → [`solver`] (fixed-step implicit steps with exact contact states) →
//! [`clunk`] (impact events) → [`sim`] (offline runs, traces, plots, studies).
//! See `docs/architecture.md`.
#![deny(missing_docs)]

pub mod calibrate;
pub mod can;
pub mod clunk;
pub mod config;
pub mod export;
pub mod model;
pub mod node;
pub mod report;
pub mod rt;
pub mod session;
pub mod sim;
pub mod solver;
pub mod tcu;
pub mod telemetry;
