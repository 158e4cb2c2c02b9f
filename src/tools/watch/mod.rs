//! `driveline watch`: a live terminal view of one node for a person at the
//! bench — speeds, mesh contact states, clutches, converter and gear, clunk
//! events and the node's health.
//!
//! What enters: telemetry samples (frames, clunk events, status) from a
//! [`TelemetrySubscriber`](crate::telemetry::subscriber::TelemetrySubscriber),
//! folded into a [`WatchState`], the model of the view (`state.rs`). What
//! leaves: a drawn ratatui frame, through [`draw()`], a pure function of that
//! state (`draw.rs`), or the same state as plain text, through [`snapshot()`]
//! (`--once`, or when stdout is not a terminal; [`gather`] collects the state
//! for it, `snapshot.rs`). The terminal loop around the drawing is the
//! command layer's (`src/cli/watch/terminal.rs`); the words both faces print are in `text.rs`.
//! Keeping the model apart from the drawing lets both be tested without a
//! terminal: the folding with synthetic samples, the drawing with ratatui's
//! `TestBackend`.
//!
//! The watch is an ordinary subscriber: it never slows the node (see
//! [`crate::telemetry::ipc`]); if it falls more than a second behind, it loses frames
//! and counts them, as any logger would.

use std::time::Duration;

use crate::telemetry::ipc::IpcError;

mod draw;
#[cfg(test)]
mod fixtures;
mod snapshot;
mod state;
mod text;

pub use draw::draw;
pub use snapshot::{gather, snapshot};
pub use state::{
    rpm, ClunkRow, ClutchView, DriveView, GearView, Health, HistPoint, Link, MeshView, WatchState,
};
pub use text::{contact_name, drive_text, fmt_energy, headline};

/// Seconds of history kept for the charts and sparklines.
pub const HISTORY_S: f64 = 5.0;
/// Simulated time between kept history points, s: 100 Hz resolves the
/// shuffle (a few Hz) and a lash crossing, and 500 points fill a wide chart.
pub const HISTORY_DT_S: f64 = 0.01;
/// Clunk events kept for the list (the oldest go first).
pub const MAX_CLUNKS: usize = 500;
/// No status or frame for this long: the node is taken as stopped. Ten
/// status periods (10 Hz), so a loaded machine does not make it flicker.
pub const STALE_AFTER: Duration = Duration::from_secs(1);
/// How long "node restarted" stays in the header after a restart.
pub const RESTART_NOTICE: Duration = Duration::from_secs(5);
/// How long a counter that went up (overruns, lost frames, …) colours the
/// health as a warning.
pub const WARN_FOR: Duration = Duration::from_secs(5);
/// `--once`: how long frames are gathered after the first status, so the
/// snapshot has speeds and a short history.
pub const SETTLE: Duration = Duration::from_millis(300);
/// Time between screen refreshes (15 Hz): smooth for a person, cheap for
/// the two cores the node shares.
pub const REFRESH: Duration = Duration::from_millis(66);

/// Errors of `driveline watch`.
#[derive(Debug, thiserror::Error)]
pub enum WatchError {
    /// iceoryx2 refused.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The terminal could not be set up, drawn or read.
    #[error("terminal: {0}")]
    Terminal(#[from] std::io::Error),
    /// `--once`: no status arrived in time.
    #[error("no node is publishing as instance `{instance}` (no status within {waited_s} s); is `driveline run --instance {instance}` running, with the same {} as this shell?", crate::telemetry::IPC_ROOT_ENV)]
    NoNode {
        /// The instance asked for.
        instance: String,
        /// How long we waited, s.
        waited_s: f64,
    },
}
