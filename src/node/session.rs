//! A bench session: wires a config, a bus, the node core, the executive, the
//! recorder and (on the in-process bus) the controller stand-in, and runs them.
//!
//! Threads: the **loop** (the calling thread, real-time settings applied to it)
//! runs the executive; the **logger** drains the loop's [`crate::node::executive::Outbox`] (records,
//! live clunk lines) and talks to systemd; on the in-process bus, the
//! **controller** (an [`InProcessController`] the caller supplies, e.g. the
//! stand-in of `crate::tools::tcu`) sends its commands every cycle of the
//! command message on its own absolute deadlines. Only the loop is real-time;
//! the others may block and allocate.
//!
//! Nothing here prints: what a session has to say reaches the caller as
//! [`Notice`]s and, from the logging thread, through [`SessionIo::on_clunk`].
//!
//! # systemd
//! Under a `Type=notify` unit the logger sends `READY=1` once the loop has
//! computed its first frame, and pets the watchdog (`WATCHDOG=1`, every half
//! `WatchdogSec`) only while the loop keeps up: the frames it saw in the
//! outbox since the last pet must cover at least half the wall-clock time
//! passed. A hung or stopped loop (a deadlock, SIGSTOP) stops the pets and
//! systemd restarts the service. Outside systemd these calls do nothing.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use crossbeam::queue::ArrayQueue;

use crate::can::map::CompiledMap;
use crate::can::socket::SocketCanBus;
use crate::can::CanFrame;
use crate::can::{Bus, DbcLoadError, InProcessBus};
use crate::config::RunConfig;
use crate::node::executive::{ExecSettings, Executive, Outgoing, RunStats};
use crate::node::record::{RecordError, RecordHeader, RecordWriter};
use crate::node::{NodeCore, NodeError};
use crate::plant::clunk::{ClunkEvent, ClunkNotice};
use crate::rt::sched::{self, RtReport, RtRequest};
use crate::rt::{Clock, MonotonicClock, Nanos};

/// Errors of a session.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The DBC could not be loaded.
    #[error(transparent)]
    Dbc(#[from] DbcLoadError),
    /// The signal map (or the DBC under it) could not be compiled.
    #[error(transparent)]
    Map(#[from] crate::can::map::MapErrors),
    /// The node could not be prepared.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// The CAN interface could not be opened.
    #[error("cannot open CAN interface `{iface}`: {source}")]
    Can {
        /// Interface.
        iface: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The record could not be written.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// A thread could not be started.
    #[error("cannot start the {0} thread: {1}")]
    Thread(&'static str, std::io::Error),
    /// The telemetry publisher could not be created.
    #[error("telemetry: {0}")]
    Telemetry(#[from] crate::telemetry::PublisherError),
    /// The in-process bus was asked for without a controller to put on it.
    #[error("the in-process bus needs a controller (none was given)")]
    NoController,
}

/// A controller on the other end of the in-process bus: a pure function of
/// the time since the session started (the stand-in of `driveline run`
/// without CAN). Its frames are sent on its message's cycle.
pub trait InProcessController: Send {
    /// Sends the frames due at `t_s` (s since start), if any.
    fn frames_at(&mut self, t_s: f64, send: &mut dyn FnMut(CanFrame));
    /// How often it is asked, s.
    fn period_s(&self) -> f64;
}

/// Called on the logging thread for every clunk event as it opens.
pub type ClunkCallback = Box<dyn FnMut(&ClunkEvent) + Send>;

/// What runs beside the node in a session, supplied by the caller.
#[derive(Default)]
pub struct SessionIo {
    /// The controller on the in-process bus (used, and required, when
    /// [`RunOptions::can`] is `None`).
    pub controller: Option<Box<dyn InProcessController>>,
    /// Called on the logging thread for every clunk event as it opens.
    pub on_clunk: Option<ClunkCallback>,
}

/// What a session says as it runs, in order, on the calling thread.
#[derive(Debug, Clone, Copy)]
pub enum Notice<'a> {
    /// The telemetry services are open (before the loop starts).
    Telemetry {
        /// The instance, `driveline/<instance>/…`.
        instance: &'a str,
        /// The `steps` service is open too.
        steps: bool,
    },
    /// The signal map in use and what looks wrong in it (before the loop starts).
    Map {
        /// Where it came from.
        source: &'a str,
        /// Its warnings.
        warnings: &'a [crate::can::map::MapWarning],
    },
    /// The real-time settings the loop got (before the loop starts).
    Realtime(&'a RtReport),
    /// Telemetry dropped this many samples (after the loop).
    TelemetryDropped(u64),
}

/// How to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// SocketCAN interface; `None`: the in-process bus with the controller stand-in.
    pub can: Option<String>,
    /// Stop after this long, s; `None`: until SIGINT/SIGTERM.
    pub duration_s: Option<f64>,
    /// Real-time settings to ask for.
    pub rt: RtRequest,
    /// Record into this directory.
    pub record_dir: Option<PathBuf>,
    /// Publish telemetry over iceoryx2 (the config's `node.telemetry`, unless overridden).
    pub telemetry: bool,
}

/// What a session did.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// Timing and counters.
    pub stats: RunStats,
    /// Real-time settings obtained.
    pub rt: RtReport,
    /// Clunk events opened, in order.
    pub events: Vec<crate::plant::clunk::ClunkEvent>,
    /// Telemetry samples dropped (queue full or no sample to loan); `None` without telemetry.
    pub telemetry_dropped: Option<u64>,
}

/// The record header of a config.
pub fn record_header(cfg: &RunConfig) -> RecordHeader {
    RecordHeader {
        config: cfg.name.clone(),
        steps_per_frame: cfg.node.steps_per_frame,
        frame_period_s: cfg.node.frame_period_s,
        step_s: cfg.solver.step_s,
        scheme: cfg.solver.scheme.name().to_owned(),
    }
}

/// Runs the node until the duration passes or `stop` is set; says what it
/// does through `notice`.
pub fn run(
    cfg: &RunConfig,
    opts: &RunOptions,
    io: SessionIo,
    stop: Arc<AtomicBool>,
    mut notice: impl FnMut(Notice<'_>),
) -> Result<RunOutcome, SessionError> {
    if opts.can.is_none() && io.controller.is_none() {
        return Err(SessionError::NoController);
    }
    let SessionIo {
        controller,
        mut on_clunk,
    } = io;
    let compiled = CompiledMap::for_config(cfg)?;
    notice(Notice::Map {
        source: &compiled.map.source,
        warnings: &compiled.warnings,
    });
    let mut core = NodeCore::new(cfg, compiled.map)?;
    let outbox: Arc<ArrayQueue<Outgoing>> = Arc::new(ArrayQueue::new(1 << 16));
    let period = Nanos::from_secs_f64(cfg.node.frame_period_s);
    let settings = ExecSettings {
        period,
        duration_frames: opts
            .duration_s
            .map(|d| (d / cfg.node.frame_period_s).round() as u64),
        rx_per_period: ExecSettings::rx_budget_for(period),
        ..ExecSettings::default()
    };
    let iface = opts.can.clone().unwrap_or_else(|| "in-process".into());
    let mut recorder = match &opts.record_dir {
        Some(dir) => Some(RecordWriter::create(dir, &record_header(cfg), &iface)?),
        None => None,
    };

    // The logging side: drains the outbox until the loop is done and the outbox empty.
    let loop_done = Arc::new(AtomicBool::new(false));
    let frames_done = Arc::new(AtomicU64::new(0));
    let logger = {
        let outbox = outbox.clone();
        let loop_done = loop_done.clone();
        let frames_done = frames_done.clone();
        let frame_period_s = cfg.node.frame_period_s;
        std::thread::Builder::new()
            .name("driveline-log".into())
            .spawn(
                move || -> Result<Vec<crate::plant::clunk::ClunkEvent>, RecordError> {
                    let mut events = Vec::new();
                    let mut watchdog = Watchdog::new(frame_period_s);
                    loop {
                        let done = loop_done.load(Ordering::Acquire);
                        let mut any = false;
                        while let Some(item) = outbox.pop() {
                            any = true;
                            if let Outgoing::Sent(k, _) | Outgoing::Quiet(k) = item {
                                watchdog.frame(k);
                            }
                            match item {
                                Outgoing::Command(k, f) => {
                                    if let Some(r) = recorder.as_mut() {
                                        r.command(k, &f)?;
                                    }
                                }
                                Outgoing::Sent(k, f) => {
                                    if let Some(r) = recorder.as_mut() {
                                        r.sent(k, &f)?;
                                    }
                                }
                                Outgoing::Quiet(k) => {
                                    if let Some(r) = recorder.as_mut() {
                                        r.quiet(k)?;
                                    }
                                }
                                Outgoing::Clunk(ClunkNotice::Opened(ev)) => {
                                    if let Some(f) = on_clunk.as_mut() {
                                        f(&ev);
                                    }
                                    events.push(ev);
                                }
                                Outgoing::Clunk(ClunkNotice::Closed(_)) => {}
                            }
                        }
                        watchdog.tick();
                        if done && !any {
                            break;
                        }
                        if !any {
                            std::thread::sleep(std::time::Duration::from_millis(2));
                        }
                    }
                    if let Some(r) = recorder {
                        r.finish(frames_done.load(Ordering::Acquire))?;
                    }
                    Ok(events)
                },
            )
            .map_err(|e| SessionError::Thread("logger", e))?
    };

    // Telemetry's publisher thread starts before the real-time settings are
    // applied to this thread, so that it does not inherit SCHED_FIFO.
    let (mut telemetry, telemetry_thread) = if opts.telemetry {
        let t = crate::telemetry::spawn_publisher(
            cfg,
            &crate::telemetry::TelemetryOptions {
                instance: cfg.node.instance.clone(),
                steps: cfg.node.telemetry_steps,
                interface: iface.clone(),
            },
            &RtReport::default(),
        )?;
        notice(Notice::Telemetry {
            instance: &cfg.node.instance,
            steps: cfg.node.telemetry_steps,
        });
        (Some(t.0), Some(t.1))
    } else {
        (None, None)
    };
    let (rt, _rt_guard) = sched::apply(&opts.rt);
    notice(Notice::Realtime(&rt));
    if let Some(t) = telemetry.as_mut() {
        t.set_rt(&rt);
    }
    let mut exec = Executive::new(settings);
    let result = match &opts.can {
        Some(iface) => {
            let mut bus = SocketCanBus::open(iface).map_err(|source| SessionError::Can {
                iface: iface.clone(),
                source,
            })?;
            run_loop(
                &mut exec,
                &mut bus,
                &mut core,
                &outbox,
                telemetry.as_mut(),
                &stop,
            )
        }
        None => {
            let (mut node_bus, tcu_bus) = InProcessBus::pair(4096);
            let tcu_stop = Arc::new(AtomicBool::new(false));
            let controller = controller.ok_or(SessionError::NoController)?;
            let tcu = spawn_controller(controller, tcu_bus, tcu_stop.clone())?;
            let stats = run_loop(
                &mut exec,
                &mut node_bus,
                &mut core,
                &outbox,
                telemetry.as_mut(),
                &stop,
            );
            tcu_stop.store(true, Ordering::Release);
            let _ = tcu.join();
            stats
        }
    };
    if let Some(t) = telemetry.as_mut() {
        // The events still open at the end close now; subscribers get them too.
        let frame = core.frame_index();
        core.finish(&mut ClosingSink {
            outbox: &outbox,
            telemetry: t,
            frame,
        });
    }
    let telemetry_dropped = telemetry_thread.map(|thread| {
        let dropped = thread.finish();
        if dropped > 0 {
            notice(Notice::TelemetryDropped(dropped));
        }
        dropped
    });
    if telemetry.is_none() {
        core.finish(&mut OutboxSink(&outbox));
    }
    frames_done.store(core.frame_index(), Ordering::Release);
    loop_done.store(true, Ordering::Release);
    let events = logger
        .join()
        .map_err(|_| SessionError::Thread("logger", std::io::Error::other("panicked")))??;
    Ok(RunOutcome {
        stats: result,
        rt,
        events,
        telemetry_dropped,
    })
}

fn run_loop<B: Bus>(
    exec: &mut Executive,
    bus: &mut B,
    core: &mut NodeCore,
    outbox: &ArrayQueue<Outgoing>,
    telemetry: Option<&mut crate::telemetry::TelemetryTap>,
    stop: &AtomicBool,
) -> RunStats {
    let mut clock = MonotonicClock;
    match telemetry {
        Some(t) => exec.run_observed(&mut clock, bus, core, outbox, t, stop),
        None => exec.run(&mut clock, bus, core, outbox, stop),
    }
}

/// Closes the open clunk events at the end of a run, for the record and the subscribers.
struct ClosingSink<'a> {
    outbox: &'a ArrayQueue<Outgoing>,
    telemetry: &'a mut crate::telemetry::TelemetryTap,
    frame: u64,
}

impl crate::node::NodeSink for ClosingSink<'_> {
    fn send(&mut self, _frame: crate::can::CanFrame) {}
    fn clunk(&mut self, notice: ClunkNotice) {
        if let ClunkNotice::Closed(ev) = &notice {
            crate::node::executive::FrameObserver::clunk_closed(self.telemetry, ev, self.frame);
        }
        let _ = self.outbox.push(Outgoing::Clunk(notice));
    }
}

struct OutboxSink<'a>(&'a ArrayQueue<Outgoing>);

impl crate::node::NodeSink for OutboxSink<'_> {
    fn send(&mut self, _frame: crate::can::CanFrame) {}
    fn clunk(&mut self, notice: ClunkNotice) {
        let _ = self.0.push(Outgoing::Clunk(notice));
    }
}

/// The in-process controller, on the command message's cycle.
fn spawn_controller(
    mut tcu: Box<dyn InProcessController>,
    mut bus: InProcessBus,
    stop: Arc<AtomicBool>,
) -> Result<std::thread::JoinHandle<()>, SessionError> {
    let period_us = ((tcu.period_s() * 1e6).round() as u64).max(1000);
    std::thread::Builder::new()
        .name("driveline-tcu".into())
        .spawn(move || {
            let mut clock = MonotonicClock;
            let start = clock.now();
            let period = Nanos::from_micros(period_us);
            let mut k = 0u64;
            while !stop.load(Ordering::Acquire) {
                let t = k as f64 * period.as_secs_f64();
                tcu.frames_at(t, &mut |f| {
                    let _ = bus.send(&f);
                });
                // The controller does not read the node's frames here; drain them.
                while bus.recv().is_some() {}
                k += 1;
                clock.sleep_until(Nanos(start.0 + k * period.0));
            }
        })
        .map_err(|e| SessionError::Thread("controller", e))
}

/// systemd readiness and watchdog, driven by the frames the logger sees.
struct Watchdog {
    interval: Option<std::time::Duration>,
    frame_period_s: f64,
    ready: bool,
    last_pet: std::time::Instant,
    frame_at_pet: Option<u64>,
    latest: Option<u64>,
}

impl Watchdog {
    fn new(frame_period_s: f64) -> Self {
        Self {
            interval: sd_notify::watchdog_enabled().map(|d| d / 2),
            frame_period_s,
            ready: false,
            last_pet: std::time::Instant::now(),
            frame_at_pet: None,
            latest: None,
        }
    }

    fn frame(&mut self, k: u64) {
        self.latest = Some(self.latest.map_or(k, |l| l.max(k)));
        if !self.ready {
            self.ready = true;
            let _ = sd_notify::notify(&[
                sd_notify::NotifyState::Ready,
                sd_notify::NotifyState::Status("loop running"),
            ]);
        }
    }

    fn tick(&mut self) {
        let Some(interval) = self.interval else {
            return;
        };
        let elapsed = self.last_pet.elapsed();
        if elapsed < interval {
            return;
        }
        let (Some(now), start) = (self.latest, self.frame_at_pet) else {
            return;
        };
        let advanced = now.saturating_sub(start.unwrap_or(0)) as f64 * self.frame_period_s;
        // Pet only if the loop covered at least half the wall-clock time since the last pet.
        if advanced >= 0.5 * elapsed.as_secs_f64() {
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
        }
        self.last_pet = std::time::Instant::now();
        self.frame_at_pet = Some(now);
    }
}
