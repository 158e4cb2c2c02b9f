//! Telemetry: what the node simulates, published over iceoryx2 (zero-copy
//! shared memory) for any number of loggers, viewers and status readers,
//! without touching the real-time loop, and the log writers those use.
//!
//! - [`payload`]: the fixed-size `#[repr(C)]` samples, shared by both sides;
//! - [`ipc`]: service names, quality of service, node creation and clean-up;
//! - [`publisher`]: the node's side, a [`crate::rt::executive::FrameObserver`]
//!   feeding a publisher thread;
//! - [`subscriber`]: the readers' side (`driveline log`, `watch`, `status`);
//! - [`status`]: `driveline status`;
//! - [`logger`]: `driveline log`, over the format-neutral writers:
//!   [`columns`] says what a log holds (groups of named, typed channels with
//!   units); [`mf4`] and [`csv_log`] stream rows of those groups to ASAM MDF 4
//!   and CSV files.
//! - [`watch`]: `driveline watch`, the live terminal view.

pub mod columns;
pub mod csv_log;
pub mod ipc;
pub mod logger;
pub mod mf4;
pub mod payload;
pub mod publisher;
pub mod status;
pub mod subscriber;
pub mod watch;

pub use ipc::{IpcError, Topic, IPC_ROOT_ENV};
pub use payload::{ClunkSample, FrameSample, StatusSample, StepBlock, StepRow};
pub use publisher::{
    spawn as spawn_publisher, PublisherError, PublisherThread, TelemetryOptions,
    TelemetryPublisher, TelemetryQueues, TelemetryTap,
};
pub use subscriber::{Received, TelemetrySubscriber};
