//! The readers' side of telemetry: subscribes to an instance's services and
//! hands every received sample, by reference into the shared memory, to a
//! callback; tracks gaps (lost samples) and node restarts per stream.
//!
//! A subscriber may start before the node (it creates the services, which
//! the node then opens), survive the node's death and restart (it reconnects
//! to the new publisher by itself), and die at any time without the node
//! noticing.

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::ipc::Service as Ipc;

use super::ipc::{self, IpcError, Services, Topic};
use super::payload::{ClunkSample, FrameSample, StatusSample, StepBlock};

/// One received sample, borrowed from shared memory for the callback.
#[derive(Debug, Clone, Copy)]
pub enum Received<'a> {
    /// A frame.
    Frame(&'a FrameSample),
    /// The steps of a frame.
    Steps(&'a StepBlock),
    /// A clunk event.
    Clunk(&'a ClunkSample),
    /// The node's status.
    Status(&'a StatusSample),
}

/// Gap and restart tracking of one indexed stream.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct StreamCount {
    /// Samples received.
    pub received: u64,
    /// Samples missing between received ones (gaps in the index).
    pub lost: u64,
    /// Times the index went back (the node restarted).
    pub restarts: u64,
    /// Index expected next.
    #[serde(skip)]
    next: Option<u64>,
}

impl StreamCount {
    /// Counts a sample with index `index`; returns how many were lost just before it.
    pub fn see(&mut self, index: u64) -> u64 {
        self.received += 1;
        let lost = match self.next {
            Some(next) if index > next => index - next,
            Some(next) if index < next => {
                self.restarts += 1;
                0
            }
            _ => 0,
        };
        self.lost += lost;
        self.next = Some(index + 1);
        lost
    }
}

/// What a subscriber counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SubscriberCounts {
    /// Frames.
    pub frames: StreamCount,
    /// Step blocks.
    pub steps: StreamCount,
    /// Clunk events.
    pub clunk: StreamCount,
    /// Status samples received.
    pub status: u64,
}

type Sub<T> = Subscriber<Ipc, T, ()>;

/// Which streams to subscribe to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Streams {
    /// Per-frame samples.
    pub frames: bool,
    /// Per-step blocks.
    pub steps: bool,
    /// Clunk events.
    pub clunk: bool,
    /// Status.
    pub status: bool,
}

impl Streams {
    /// Frames, clunk events and status.
    pub const DEFAULT: Self = Self {
        frames: true,
        steps: false,
        clunk: true,
        status: true,
    };
    /// Status only.
    pub const STATUS: Self = Self {
        frames: false,
        steps: false,
        clunk: false,
        status: true,
    };
}

/// Subscribes to an instance's telemetry.
pub struct TelemetrySubscriber {
    frames: Option<Sub<FrameSample>>,
    steps: Option<Sub<StepBlock>>,
    clunk: Option<Sub<ClunkSample>>,
    status: Option<Sub<StatusSample>>,
    _services: Services,
    node: Node<Ipc>,
    counts: SubscriberCounts,
    instance: String,
}

impl std::fmt::Debug for TelemetrySubscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TelemetrySubscriber")
            .field("instance", &self.instance)
            .field("counts", &self.counts)
            .finish_non_exhaustive()
    }
}

fn subscriber<T: std::fmt::Debug + ZeroCopySend>(
    service: &ipc::PubSub<T>,
    instance: &str,
    topic: Topic,
    buffer: usize,
) -> Result<Sub<T>, IpcError> {
    service
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| IpcError::Port {
            kind: "subscriber",
            service: ipc::service_name(instance, topic),
            reason: format!("{e:?}"),
        })
}

impl TelemetrySubscriber {
    /// Subscribes to `streams` of `instance`; `role` names this process's
    /// iceoryx2 node (`log`, `watch`, `status`).
    pub fn create(instance: &str, role: &str, streams: Streams) -> Result<Self, IpcError> {
        ipc::check_instance(instance)?;
        let node = ipc::open_node(&format!(
            "driveline-{role}-{instance}-{}",
            std::process::id()
        ))?;
        let services = ipc::open_services(&node, instance, streams.steps)?;
        let frames = if streams.frames {
            Some(subscriber(
                &services.telemetry,
                instance,
                Topic::Telemetry,
                ipc::FRAME_BUFFER,
            )?)
        } else {
            None
        };
        let steps = match (&services.steps, streams.steps) {
            (Some(s), true) => Some(subscriber(s, instance, Topic::Steps, ipc::STEP_BUFFER)?),
            _ => None,
        };
        let clunk = if streams.clunk {
            Some(subscriber(
                &services.clunk,
                instance,
                Topic::Clunk,
                ipc::CLUNK_BUFFER,
            )?)
        } else {
            None
        };
        let status = if streams.status {
            Some(subscriber(
                &services.status,
                instance,
                Topic::Status,
                ipc::STATUS_BUFFER,
            )?)
        } else {
            None
        };
        Ok(Self {
            frames,
            steps,
            clunk,
            status,
            _services: services,
            node,
            counts: SubscriberCounts::default(),
            instance: instance.to_owned(),
        })
    }

    /// Receives everything waiting, in the order status, clunk, steps, frames
    /// (so a frame's row is written after the events it closed); returns how
    /// many samples were handed to `f`.
    pub fn drain(&mut self, mut f: impl FnMut(Received<'_>)) -> Result<usize, IpcError> {
        let mut n = 0;
        let instance = self.instance.as_str();
        let err = |topic: Topic, e: &dyn std::fmt::Debug| IpcError::Receive {
            service: ipc::service_name(instance, topic),
            reason: format!("{e:?}"),
        };
        if let Some(s) = &self.status {
            while let Some(sample) = s.receive().map_err(|e| err(Topic::Status, &e))? {
                self.counts.status += 1;
                f(Received::Status(sample.payload()));
                n += 1;
            }
        }
        if let Some(s) = &self.clunk {
            while let Some(sample) = s.receive().map_err(|e| err(Topic::Clunk, &e))? {
                self.counts.clunk.see(u64::from(sample.payload().index));
                f(Received::Clunk(sample.payload()));
                n += 1;
            }
        }
        if let Some(s) = &self.steps {
            while let Some(sample) = s.receive().map_err(|e| err(Topic::Steps, &e))? {
                self.counts.steps.see(sample.payload().frame_index);
                f(Received::Steps(sample.payload()));
                n += 1;
            }
        }
        if let Some(s) = &self.frames {
            while let Some(sample) = s.receive().map_err(|e| err(Topic::Telemetry, &e))? {
                self.counts.frames.see(sample.payload().frame_index);
                f(Received::Frame(sample.payload()));
                n += 1;
            }
        }
        Ok(n)
    }

    /// Waits up to `d` (iceoryx2's node wait; returns early on nothing).
    pub fn wait(&self, d: std::time::Duration) {
        let _ = self.node.wait(d);
    }

    /// What was counted so far.
    pub fn counts(&self) -> SubscriberCounts {
        self.counts
    }

    /// Whether a publisher (the node) is connected to the frames or status service now.
    pub fn node_present(&self) -> bool {
        self._services
            .status
            .dynamic_config()
            .number_of_publishers()
            > 0
    }
}

#[cfg(test)]
mod tests {
    use super::StreamCount;

    #[test]
    fn gaps_and_restarts_are_counted() {
        let mut c = StreamCount::default();
        assert_eq!(c.see(5), 0); // the first sample seen is never a gap
        assert_eq!(c.see(6), 0);
        assert_eq!(c.see(9), 2);
        assert_eq!(c.see(0), 0); // back to 0: the node restarted
        assert_eq!(c.see(1), 0);
        assert_eq!((c.received, c.lost, c.restarts), (5, 2, 1));
    }
}
