//! The iceoryx2 side of telemetry: service names, their quality of service
//! (defined once, for the publisher and every subscriber), the iceoryx2 node
//! each process creates, and the clean-up of what a killed process left.
//!
//! # Services of instance `NAME`
//! | service | payload | rate | history |
//! |---|---|---|---|
//! | `driveline/NAME/telemetry` | [`FrameSample`] | every frame | 0 |
//! | `driveline/NAME/steps` | [`StepBlock`] | every frame, only with the high-rate option | 0 |
//! | `driveline/NAME/clunk` | [`ClunkSample`] | each clunk event, when its burst closes | 64 |
//! | `driveline/NAME/status` | [`StatusSample`] | 10 Hz | 1 |
//!
//! # Why a slow subscriber never delays a frame
//! Every service is created with **safe overflow** on: when a subscriber's
//! buffer is full, the publisher replaces that subscriber's oldest sample
//! instead of waiting (iceoryx2's alternative, `RetryUntilDelivered`
//! back-pressure, would block the loop; the publisher also sets
//! `DiscardData` so that a service opened without safe overflow still never
//! blocks it). The subscriber sees a gap in the frame index and reports it as
//! lost. Subscriber buffers hold a second of frames, so a logger that polls
//! every few milliseconds never loses one unless it stalls for that long.
//! The publisher loans at most two samples, preallocated when it is created;
//! if none is free (every chunk held by subscribers), the frame's sample is
//! dropped and counted (`telemetry_dropped` in the status), never waited for.
//!
//! History: a status reader that connects gets the newest status at once, and
//! a viewer started mid-run gets the last clunk events; frames have none (a
//! logger records from when it starts).
//!
//! # Where the files are
//! iceoryx2 keeps its service and node files under a root directory (default
//! `/tmp/iceoryx2/`) and the payload memory in `/dev/shm`. The environment
//! variable `DRIVELINE_IPC_ROOT` moves the root: the systemd units point it at
//! `/run/driveline-hil/ipc/` because they run with a private `/tmp`, which
//! would otherwise hide the node from its loggers and from `driveline status`.
//! Every process of one bench must use the same root.
//!
//! # Killed processes
//! A process killed with SIGKILL leaves its node's files and shared memory
//! behind. Every driveline process removes the resources of dead iceoryx2
//! nodes right after creating its own ([`open_node`]), as iceoryx2 recommends,
//! so a restarted node or logger opens its services again.

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::payload::{ClunkSample, FrameSample, StatusSample, StepBlock};

/// The environment variable that moves iceoryx2's root directory.
pub const IPC_ROOT_ENV: &str = "DRIVELINE_IPC_ROOT";

/// Subscribers (loggers, viewers, status readers) one service supports.
pub const MAX_SUBSCRIBERS: usize = 16;
/// Subscribers of the step-level service (each buffer is large).
pub const MAX_STEP_SUBSCRIBERS: usize = 4;
/// Frames a subscriber buffers: one second at 1 kHz.
pub const FRAME_BUFFER: usize = 1000;
/// Step blocks a subscriber buffers: 0.25 s at 1 kHz (a block is 23 KiB).
pub const STEP_BUFFER: usize = 250;
/// Clunk events a subscriber buffers, and the history a late viewer gets.
pub const CLUNK_BUFFER: usize = 256;
/// Clunk history for late subscribers.
pub const CLUNK_HISTORY: usize = 64;
/// Status samples a subscriber buffers.
pub const STATUS_BUFFER: usize = 16;

/// Errors of the telemetry IPC.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The instance name cannot be part of a service name.
    #[error(
        "instance name `{0}` cannot name an iceoryx2 service (use 1 to 64 letters, digits, `-` and `_`)"
    )]
    BadInstance(String),
    /// `DRIVELINE_IPC_ROOT` is not a usable path.
    #[error("{IPC_ROOT_ENV}=`{0}` is not a usable directory path")]
    BadRoot(String),
    /// The iceoryx2 node could not be created.
    #[error("cannot create the iceoryx2 node: {0}")]
    Node(String),
    /// A service could not be opened or created.
    #[error("cannot open iceoryx2 service `{service}`: {reason}")]
    Service {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// A port could not be created.
    #[error("cannot create a {kind} on `{service}`: {reason} (is another node already publishing as this instance?)")]
    Port {
        /// `publisher` or `subscriber`.
        kind: &'static str,
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// Receiving failed.
    #[error("cannot receive from `{service}`: {reason}")]
    Receive {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
}

/// What a service carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// Per-frame samples.
    Telemetry,
    /// Per-step blocks.
    Steps,
    /// Clunk events.
    Clunk,
    /// Node status.
    Status,
}

impl Topic {
    /// The last part of the service name.
    pub fn name(self) -> &'static str {
        match self {
            Topic::Telemetry => "telemetry",
            Topic::Steps => "steps",
            Topic::Clunk => "clunk",
            Topic::Status => "status",
        }
    }
}

/// `driveline/<instance>/<topic>`.
pub fn service_name(instance: &str, topic: Topic) -> String {
    format!("driveline/{instance}/{}", topic.name())
}

/// Checks that an instance name is fit for service names and file names.
pub fn check_instance(instance: &str) -> Result<(), IpcError> {
    if crate::config::is_valid_instance_name(instance) {
        Ok(())
    } else {
        Err(IpcError::BadInstance(instance.to_owned()))
    }
}

/// The iceoryx2 config of this process: the default, with the root directory
/// from `DRIVELINE_IPC_ROOT` if set.
pub fn ipc_config() -> Result<Config, IpcError> {
    let mut config = Config::default();
    if let Some(root) = std::env::var_os(IPC_ROOT_ENV) {
        let text = root.to_string_lossy().into_owned();
        let mut with_slash = text.clone();
        if !with_slash.ends_with('/') {
            with_slash.push('/');
        }
        let path = Path::new(with_slash.as_bytes()).map_err(|_| IpcError::BadRoot(text))?;
        config.global.set_root_path(&path);
    }
    Ok(config)
}

/// Creates this process's iceoryx2 node (named `name` for `iox2 node list`),
/// with iceoryx2's own signal handling off (the process has its own), and
/// removes the stale resources of dead nodes.
pub fn open_node(name: &str) -> Result<Node<ipc::Service>, IpcError> {
    // iceoryx2 logs at "info" by default, and its warnings dump whole port
    // states (kilobytes per line) into the journal, e.g. for every reader it
    // has no permission to connect to; errors only, unless IOX2_LOG_LEVEL
    // says otherwise.
    set_log_level_from_env_or(LogLevel::Error);
    let config = ipc_config()?;
    let node_name = NodeName::new(name).map_err(|e| IpcError::Node(format!("{e:?}")))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::Node(format!("{e:?}")))?;
    // A node or logger killed with SIGKILL left its resources; remove them so
    // that services it held open can be opened again.
    let _ = node.try_cleanup_dead_nodes();
    Ok(node)
}

/// A publish-subscribe service of fixed-size payloads.
pub type PubSub<T> = PortFactory<ipc::Service, T, ()>;

fn open<T: std::fmt::Debug + ZeroCopySend>(
    node: &Node<ipc::Service>,
    instance: &str,
    topic: Topic,
    subscribers: usize,
    buffer: usize,
    history: usize,
) -> Result<PubSub<T>, IpcError> {
    check_instance(instance)?;
    let service = service_name(instance, topic);
    let name: ServiceName = service
        .as_str()
        .try_into()
        .map_err(|_| IpcError::BadInstance(instance.to_owned()))?;
    node.service_builder(&name)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .max_publishers(1)
        .max_subscribers(subscribers)
        .subscriber_max_buffer_size(buffer)
        .history_size(history)
        .subscriber_max_borrowed_samples(2)
        .open_or_create()
        .map_err(|e| IpcError::Service {
            service,
            reason: format!("{e:?}"),
        })
}

/// The four services of an instance (steps only if asked for).
pub struct Services {
    /// Per-frame samples.
    pub telemetry: PubSub<FrameSample>,
    /// Per-step blocks.
    pub steps: Option<PubSub<StepBlock>>,
    /// Clunk events.
    pub clunk: PubSub<ClunkSample>,
    /// Status.
    pub status: PubSub<StatusSample>,
}

impl std::fmt::Debug for Services {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Services")
            .field("steps", &self.steps.is_some())
            .finish_non_exhaustive()
    }
}

/// Opens (or creates) the services of `instance`.
pub fn open_services(
    node: &Node<ipc::Service>,
    instance: &str,
    steps: bool,
) -> Result<Services, IpcError> {
    Ok(Services {
        telemetry: open(
            node,
            instance,
            Topic::Telemetry,
            MAX_SUBSCRIBERS,
            FRAME_BUFFER,
            0,
        )?,
        steps: if steps {
            Some(open_steps(node, instance)?)
        } else {
            None
        },
        clunk: open(
            node,
            instance,
            Topic::Clunk,
            MAX_SUBSCRIBERS,
            CLUNK_BUFFER,
            CLUNK_HISTORY,
        )?,
        status: open_status(node, instance)?,
    })
}

/// Opens (or creates) the step-level service of `instance`.
pub fn open_steps(
    node: &Node<ipc::Service>,
    instance: &str,
) -> Result<PubSub<StepBlock>, IpcError> {
    open(
        node,
        instance,
        Topic::Steps,
        MAX_STEP_SUBSCRIBERS,
        STEP_BUFFER,
        0,
    )
}

/// Opens (or creates) the status service of `instance`.
pub fn open_status(
    node: &Node<ipc::Service>,
    instance: &str,
) -> Result<PubSub<StatusSample>, IpcError> {
    open(
        node,
        instance,
        Topic::Status,
        MAX_SUBSCRIBERS,
        STATUS_BUFFER,
        1,
    )
}
