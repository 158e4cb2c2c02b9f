//! Telemetry: what the node simulates, published over iceoryx2 (zero-copy
//! shared memory) for any number of loggers, viewers and status readers,
//! without touching the real-time loop.
//!
//! - [`payload`]: the fixed-size `#[repr(C)]` samples, shared by both sides;
//! - [`ipc`]: service names, quality of service, node creation and clean-up;
//! - [`publisher`]: the node's side, a [`crate::rt::executive::FrameObserver`];
//! - [`subscriber`]: the readers' side (`driveline log`, `watch`, `status`);
//! - [`status`]: `driveline status`;
//! - [`watch`]: `driveline watch`, the live terminal view.

pub mod ipc;
pub mod payload;
pub mod publisher;
pub mod status;
pub mod subscriber;
pub mod watch;

pub use ipc::{IpcError, Topic, IPC_ROOT_ENV};
pub use payload::{ClunkSample, FrameSample, StatusSample, StepBlock, StepRow};
pub use publisher::{PublisherError, TelemetryOptions, TelemetryPublisher};
pub use subscriber::{Received, TelemetrySubscriber};
