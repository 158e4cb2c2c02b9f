//! The node's side of telemetry, in two halves:
//!
//! - [`TelemetryTap`], a [`FrameObserver`] in the real-time loop: it builds
//!   each frame's, step block's, clunk event's and status sample in
//!   preallocated memory and pushes it into fixed-capacity lock-free queues
//!   ([`TelemetryQueues`]). A full queue drops the sample and counts it;
//!   nothing waits, allocates or makes a system call.
//! - [`TelemetryPublisher`], on its own ordinary thread ([`spawn`]): it owns
//!   the iceoryx2 node and publishers, drains the queues and publishes every
//!   sample (loan, write in place, send).
//!
//! Why not publish from the loop itself: iceoryx2 0.10 allocates a small
//! reference-counted state on the heap for every loaned sample (measured: two
//! allocations per frame, `tests/telemetry_ipc.rs`), and connects a new
//! subscriber inside `send` (opening its shared memory). Both are fine on a
//! logging thread and not on a loop that must never allocate or block. The
//! hop costs one copy of a 648-byte sample per frame (23 KiB with steps) into
//! memory sized before the loop; the subscribers still read the publisher's
//! shared memory without a copy.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use crossbeam::queue::ArrayQueue;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::ipc::Service as Ipc;

use super::ipc::{self, IpcError, Services};
use super::payload::{
    clutch_code, contact_code, fixed_names, fixed_text, state_code, ClunkSample, FrameSample,
    StatusSample, StepBlock, StepRow, CLUTCH_NONE, FAULT_NONE, FAULT_NON_FINITE, GEAR_SLOT,
    MAX_CLUTCHES, MAX_SHAFTS, MAX_STEPS_PER_FRAME, ONCOMING_SLOT,
};
use crate::config::RunConfig;
use crate::node::executive::{FrameInfo, FrameObserver};
use crate::node::{FaultReason, NodeCore};
use crate::plant::drivetrain::Drivetrain;
use crate::plant::solver::Stepper;
use crate::rt::sched::RtReport;

/// Errors creating the telemetry.
#[derive(Debug, thiserror::Error)]
pub enum PublisherError {
    /// iceoryx2 refused.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The model does not fit the fixed-size samples.
    #[error("telemetry: {0}")]
    TooLarge(#[from] crate::plant::limits::TooLarge),
    /// The publisher thread could not be started or died at start.
    #[error("cannot start the telemetry thread: {0}")]
    Thread(String),
}

/// Telemetry options.
#[derive(Debug, Clone, Default)]
pub struct TelemetryOptions {
    /// The instance whose services are published.
    pub instance: String,
    /// Also publish every internal step (`driveline/<instance>/steps`).
    pub steps: bool,
    /// The CAN interface name, for the status.
    pub interface: String,
}

/// Frames the loop can get ahead of the publisher thread: one second.
pub const FRAME_QUEUE: usize = 1024;
/// Step blocks the loop can get ahead (0.128 s; 3 MiB).
pub const STEP_QUEUE: usize = 128;
/// Clunk events queued.
pub const CLUNK_QUEUE: usize = 256;
/// Status samples queued.
pub const STATUS_QUEUE: usize = 16;

/// The lock-free hand-over from the loop to the publisher thread, sized at creation.
#[derive(Debug)]
pub struct TelemetryQueues {
    frames: ArrayQueue<FrameSample>,
    steps: Option<ArrayQueue<StepBlock>>,
    clunk: ArrayQueue<ClunkSample>,
    status: ArrayQueue<StatusSample>,
    /// Samples lost: queue full (loop side) or no sample to loan (publisher side).
    dropped: AtomicU64,
}

impl TelemetryQueues {
    /// Queues for a node with or without step blocks.
    pub fn new(steps: bool) -> Self {
        Self {
            frames: ArrayQueue::new(FRAME_QUEUE),
            steps: steps.then(|| ArrayQueue::new(STEP_QUEUE)),
            clunk: ArrayQueue::new(CLUNK_QUEUE),
            status: ArrayQueue::new(STATUS_QUEUE),
            dropped: AtomicU64::new(0),
        }
    }

    /// Samples lost so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Takes the oldest queued frame sample, as the publisher thread does:
    /// for a reader in the same process (a test) that needs no iceoryx2.
    pub fn pop_frame(&self) -> Option<FrameSample> {
        self.frames.pop()
    }

    /// Takes the oldest queued status sample (see [`TelemetryQueues::pop_frame`]).
    pub fn pop_status(&self) -> Option<StatusSample> {
        self.status.pop()
    }

    fn push<T>(&self, q: &ArrayQueue<T>, v: T) {
        if q.push(v).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The in-loop half: builds samples, hands them to the queues.
pub struct TelemetryTap {
    q: Arc<TelemetryQueues>,
    shafts: [(u16, u16); MAX_SHAFTS],
    n_coords: usize,
    n_shafts: usize,
    n_meshes: usize,
    /// Clutch elements: slots `0..n_element_clutches` are theirs.
    n_element_clutches: usize,
    /// With a gearbox, two slots follow: the engaged gear's clutch and the
    /// on-coming gear's.
    has_gearbox: bool,
    /// Slots in use.
    n_clutches: usize,
    status_every_frames: u64,
    status_template: StatusSample,
    block: Box<StepBlock>,
    block_len: usize,
    block_first_step: u64,
    window_wake_max_ns: u64,
    window_compute_max_ns: u64,
}

impl std::fmt::Debug for TelemetryTap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TelemetryTap")
            .field("steps", &self.q.steps.is_some())
            .field("dropped", &self.q.dropped())
            .finish_non_exhaustive()
    }
}

impl TelemetryTap {
    /// Records the real-time settings the loop got, for the status samples
    /// (the tap is made before they are applied, see [`spawn`]).
    pub fn set_rt(&mut self, rt: &RtReport) {
        let t = &mut self.status_template;
        t.fifo_priority = rt.fifo_priority.unwrap_or(-1);
        t.cpu = rt.cpu.map_or(-1, |c| c as i32);
        t.cpu_dma_latency_us = rt.cpu_dma_latency_us.unwrap_or(-1);
        t.memory_locked = u8::from(rt.memory_locked);
    }

    /// Sizes everything for `cfg` (before the loop); `q` are the queues the publisher drains.
    pub fn new(
        cfg: &RunConfig,
        opts: &TelemetryOptions,
        rt: &RtReport,
        q: Arc<TelemetryQueues>,
    ) -> Result<Self, PublisherError> {
        let pt = &cfg.model.powertrain;
        crate::plant::limits::check_sizes(
            pt.coordinates.len(),
            pt.shafts.len(),
            pt.meshes.len(),
            opts.steps.then_some(cfg.node.steps_per_frame as usize),
        )?;
        ipc::check_instance(&opts.instance)?;
        let n_element_clutches = pt.element_clutch_count();
        let has_gearbox = pt.gearbox.is_some();
        let n_clutches = n_element_clutches + if has_gearbox { 2 } else { 0 };
        // The config refuses more already; a model built another way is
        // refused here rather than cut short in the loop.
        if n_clutches > MAX_CLUTCHES {
            return Err(crate::plant::limits::TooLarge {
                what: "clutch slots (clutch elements, and 2 for a gearbox)",
                n: n_clutches,
                max: MAX_CLUTCHES,
            }
            .into());
        }
        let mut clutch_names: Vec<String> = pt.clutches[..n_element_clutches]
            .iter()
            .map(|c| c.name.clone())
            .collect();
        if let Some(gb) = &pt.gearbox {
            for slot in [GEAR_SLOT, ONCOMING_SLOT] {
                // Loggers name channels after the slots: an element of the
                // same name gets the gearbox's name before the slot's.
                let name = if clutch_names.iter().any(|n| n == slot) {
                    format!("{}.{slot}", gb.name)
                } else {
                    slot.to_owned()
                };
                clutch_names.push(name);
            }
        }
        let mut shafts = [(0u16, 0u16); MAX_SHAFTS];
        for (slot, s) in shafts.iter_mut().zip(&pt.shafts) {
            *slot = (s.a as u16, s.b as u16);
        }
        let status_template = StatusSample {
            frame_period_us: cfg.node.frame_period_s * 1e6,
            pid: std::process::id(),
            fault: FAULT_NONE,
            steps_published: u8::from(opts.steps),
            n_meshes: pt.meshes.len() as u8,
            n_clutches: n_clutches as u8,
            has_converter: u8::from(!pt.converters.is_empty()),
            gear_count: pt.gearbox.as_ref().map_or(0, |g| g.gear_count()),
            config_name: fixed_text(&cfg.name),
            interface: fixed_text(&opts.interface),
            mesh_names: fixed_names(pt.meshes.iter().map(|m| m.name.as_str())),
            coord_names: fixed_names(pt.coordinates.iter().map(|c| c.name.as_str())),
            shaft_names: fixed_names(pt.shafts.iter().map(|s| s.name.as_str())),
            clutch_names: fixed_names(clutch_names.iter().map(String::as_str)),
            n_coords: pt.coordinates.len() as u16,
            n_shafts: pt.shafts.len() as u16,
            steps_per_frame: cfg.node.steps_per_frame,
            step_s: cfg.solver.step_s,
            ..StatusSample::ZERO
        };
        let mut tap = Self {
            q,
            shafts,
            n_coords: pt.coordinates.len(),
            n_shafts: pt.shafts.len(),
            n_meshes: pt.meshes.len(),
            n_element_clutches,
            has_gearbox,
            n_clutches,
            status_every_frames: ((0.1 / cfg.node.frame_period_s).round() as u64).max(1),
            status_template,
            block: Box::new(StepBlock {
                frame_index: 0,
                first_step_index: 0,
                n_steps: 0,
                n_coords: pt.coordinates.len() as u16,
                n_meshes: pt.meshes.len() as u16,
                rows: [StepRow::ZERO; MAX_STEPS_PER_FRAME],
            }),
            block_len: 0,
            block_first_step: 0,
            window_wake_max_ns: 0,
            window_compute_max_ns: 0,
        };
        tap.set_rt(rt);
        Ok(tap)
    }

    fn frame_sample(&self, core: &NodeCore, info: &FrameInfo) -> FrameSample {
        let st = core.stepper();
        let mut s = FrameSample::ZERO;
        s.frame_index = info.frame_index;
        s.sim_time_s = st.time_s();
        for i in 0..self.n_coords {
            s.theta_rad[i] = st.theta_abs(i);
            s.omega_rad_s[i] = st.omega(i);
        }
        for (k, &(a, b)) in self.shafts[..self.n_shafts].iter().enumerate() {
            // Working angles: whole turns cancel, so the twist keeps its digits.
            s.shaft_twist_rad[k] = st.theta(a as usize) - st.theta(b as usize);
        }
        for (m, &c) in st.contact().iter().enumerate().take(self.n_meshes) {
            s.mesh_x_rel_m[m] = st.x_rel_m(m);
            s.mesh_v_rel_m_s[m] = st.v_rel_m_s(m);
            s.mesh_contact[m] = contact_code(c);
        }
        self.fill_clutches(&mut s, core.drivetrain());
        s.engine_torque_nm = st.engine_torque_nm();
        s.mean_torque_nm = core.mean_torque_nm();
        s.throttle_pct = core.throttle_pct();
        s.wake_latency_us = info.wake_latency_ns as f64 * 1e-3;
        s.compute_us = info.compute_ns as f64 * 1e-3;
        s.catch_up_remaining = u32::try_from(info.catch_up_remaining).unwrap_or(u32::MAX);
        s.n_coords = self.n_coords as u16;
        s.n_shafts = self.n_shafts as u16;
        s.n_meshes = self.n_meshes as u16;
        s.node_state = state_code(core.state());
        s.fault = fault_code(core.fault());
        // Never publish a NaN: a faulted node's state is frozen at its last
        // finite values by the core; anything non-finite left is zeroed here.
        if core.fault().is_some() {
            sanitize(&mut s);
        }
        s
    }

    /// The clutch slots, the converter and the gear (see
    /// [`FrameSample::clutch_slip_rad_s`] for the slots).
    fn fill_clutches(&self, s: &mut FrameSample, d: &Drivetrain) {
        s.n_clutches = self.n_clutches as u8;
        let n_el = self.n_element_clutches;
        for k in 0..n_el {
            clutch_slot(s, k, d, Some(k));
        }
        if self.has_gearbox {
            // Gear g's clutch is global clutch n_el + g − 1 (Drivetrain::clutch_names).
            let global = |gear: u8| usize::from(gear).checked_sub(1).map(|g| n_el + g);
            clutch_slot(s, n_el, d, global(d.gear()));
            clutch_slot(s, n_el + 1, d, d.shift().and_then(|sh| global(sh.to)));
            s.gear = d.gear();
            s.requested_gear = d.requested_gear();
            s.shift_phase = d.shift_phase().code();
        }
        if let Some(c) = d.converter_torques() {
            s.converter_speed_ratio = c.speed_ratio;
            s.converter_pump_nm = c.pump_nm;
            s.converter_turbine_nm = c.turbine_nm;
        }
    }

    fn status_sample(&self, core: &NodeCore, info: &FrameInfo) -> StatusSample {
        let c = core.counters();
        let mut s = self.status_template;
        s.frame_index = info.frame_index;
        s.sim_time_s = core.stepper().time_s();
        s.uptime_s = info.now.0.saturating_sub(info.started.0) as f64 * 1e-9;
        // A vDSO read, no system call: cheap enough at 10 Hz.
        s.unix_time_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        s.wake_latency_max_us = self.window_wake_max_ns as f64 * 1e-3;
        s.compute_max_us = self.window_compute_max_ns as f64 * 1e-3;
        s.frames = c.frames;
        s.overruns = info.overruns;
        s.skipped_frames = info.skipped_frames;
        s.outbox_dropped = info.outbox_dropped;
        s.telemetry_dropped = self.q.dropped();
        s.commands_accepted = c.commands_accepted;
        s.commands_rejected = c.e2e_errors();
        s.ignored_unknown_id = c.ignored_unknown_id;
        s.command_timeouts = c.command_timeouts;
        s.clunk_events = c.clunk_events;
        s.frames_sent = c.frames_sent;
        s.bus_rx_frames = info.bus.rx_frames;
        s.bus_tx_frames = info.bus.tx_frames;
        s.bus_tx_queue_full = info.bus.tx_queue_full;
        s.bus_tx_errors = info.bus.tx_errors;
        s.bus_error_frames = info.bus.error_frames;
        s.bus_interface_down = info.bus.interface_down;
        s.bus_reconnects = info.bus.reconnects;
        s.bus_rx_dropped = info.bus.rx_dropped;
        s.node_state = state_code(core.state());
        s.fault = fault_code(core.fault());
        if !s.sim_time_s.is_finite() {
            s.sim_time_s = 0.0;
        }
        s
    }
}

type Pub<T> = Publisher<Ipc, T, ()>;

fn publisher<T: std::fmt::Debug + ZeroCopySend>(
    service: &ipc::PubSub<T>,
    instance: &str,
    topic: ipc::Topic,
) -> Result<Pub<T>, IpcError> {
    service
        .publisher_builder()
        // Two chunks in flight at most: one being written, one spare.
        .max_loaned_samples(2)
        // Never wait for a subscriber (safe overflow makes this moot; say it anyway).
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| IpcError::Port {
            kind: "publisher",
            service: ipc::service_name(instance, topic),
            reason: format!("{e:?}"),
        })
}

/// The publishing half: iceoryx2 ports, fed from the queues.
pub struct TelemetryPublisher {
    // Fields drop in declaration order: the ports before their services and
    // the services before the iceoryx2 node they belong to.
    frames: Pub<FrameSample>,
    steps: Option<Pub<StepBlock>>,
    clunk: Pub<ClunkSample>,
    status: Pub<StatusSample>,
    _services: Services,
    _node: Node<Ipc>,
    q: Arc<TelemetryQueues>,
}

impl std::fmt::Debug for TelemetryPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TelemetryPublisher")
            .field("steps", &self.steps.is_some())
            .finish_non_exhaustive()
    }
}

impl TelemetryPublisher {
    /// Opens the services of `instance` and creates the publishers (removing
    /// the resources of dead nodes first). iceoryx2 ports are not `Send`:
    /// create this on the thread that pumps it.
    pub fn create(instance: &str, q: Arc<TelemetryQueues>) -> Result<Self, PublisherError> {
        ipc::check_instance(instance)?;
        let node = ipc::open_node(&format!("driveline-node-{instance}"))?;
        let services = ipc::open_services(&node, instance, q.steps.is_some())?;
        let frames = publisher(&services.telemetry, instance, ipc::Topic::Telemetry)?;
        let steps = match &services.steps {
            Some(s) => Some(publisher(s, instance, ipc::Topic::Steps)?),
            None => None,
        };
        let clunk = publisher(&services.clunk, instance, ipc::Topic::Clunk)?;
        let status = publisher(&services.status, instance, ipc::Topic::Status)?;
        Ok(Self {
            frames,
            steps,
            clunk,
            status,
            _services: services,
            _node: node,
            q,
        })
    }

    fn send<T: std::fmt::Debug + ZeroCopySend>(&self, publisher: &Pub<T>, value: T) {
        let sent = match publisher.loan_uninit() {
            Ok(sample) => sample.write_payload(value).send().is_ok(),
            Err(_) => false,
        };
        if !sent {
            self.q.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Publishes everything queued (clunk events and status before frames, so
    /// a reader's frame rows come after the events they closed); returns how many.
    pub fn pump(&mut self) -> usize {
        let mut n = 0;
        while let Some(s) = self.q.status.pop() {
            self.send(&self.status, s);
            // iceoryx2 hands a new subscriber the history only when the
            // publisher updates its connections, which otherwise only a send
            // does: without this, a viewer started after the last clunk
            // would not get the recent events until the next one. A failure
            // only delays that history, so it is not counted as a drop.
            let _ = self.clunk.update_connections();
            n += 1;
        }
        while let Some(c) = self.q.clunk.pop() {
            self.send(&self.clunk, c);
            n += 1;
        }
        if let (Some(q), Some(p)) = (&self.q.steps, &self.steps) {
            while let Some(b) = q.pop() {
                self.send(p, b);
                n += 1;
            }
        }
        while let Some(f) = self.q.frames.pop() {
            self.send(&self.frames, f);
            n += 1;
        }
        n
    }
}

/// The publisher thread, and how to stop it.
#[derive(Debug)]
pub struct PublisherThread {
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<()>>,
    q: Arc<TelemetryQueues>,
}

impl PublisherThread {
    /// Publishes what is still queued, then stops the thread.
    pub fn finish(mut self) -> u64 {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
        self.q.dropped()
    }
}

impl Drop for PublisherThread {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// Creates the tap for the loop and starts the publisher thread (which opens
/// the iceoryx2 services; its errors come back here, before the loop starts).
///
/// Call it before the real-time settings are applied to the calling thread:
/// threads inherit the scheduling policy, and the publisher must run as an
/// ordinary thread, never at the loop's SCHED_FIFO priority (seen in the VM
/// test before this was so). Then give the tap the settings with
/// [`TelemetryTap::set_rt`].
pub fn spawn(
    cfg: &RunConfig,
    opts: &TelemetryOptions,
    rt: &RtReport,
) -> Result<(TelemetryTap, PublisherThread), PublisherError> {
    let q = Arc::new(TelemetryQueues::new(opts.steps));
    let tap = TelemetryTap::new(cfg, opts, rt, q.clone())?;
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel();
    let handle = {
        let (q, stop, instance) = (q.clone(), stop.clone(), opts.instance.clone());
        std::thread::Builder::new()
            .name("driveline-telemetry".into())
            .spawn(move || {
                let mut p = match TelemetryPublisher::create(&instance, q) {
                    Ok(p) => {
                        let _ = tx.send(Ok(()));
                        p
                    }
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        return;
                    }
                };
                loop {
                    let done = stop.load(Ordering::Acquire);
                    let n = p.pump();
                    if done && n == 0 {
                        break;
                    }
                    if n == 0 {
                        // A frame is 1 ms: polling at 1 ms keeps readers about a frame behind.
                        std::thread::sleep(std::time::Duration::from_millis(1));
                    }
                }
            })
            .map_err(|e| PublisherError::Thread(e.to_string()))?
    };
    match rx.recv() {
        Ok(Ok(())) => Ok((
            tap,
            PublisherThread {
                stop,
                handle: Some(handle),
                q,
            },
        )),
        Ok(Err(e)) => {
            let _ = handle.join();
            Err(e)
        }
        Err(_) => Err(PublisherError::Thread("the telemetry thread died".into())),
    }
}

/// Fills slot `k` with the drivetrain's clutch `global`; `None` (or an index
/// the drivetrain does not have) leaves the slot empty: zeros, [`CLUTCH_NONE`].
fn clutch_slot(s: &mut FrameSample, k: usize, d: &Drivetrain, global: Option<usize>) {
    match global.filter(|&i| i < d.clutch_count()) {
        Some(i) => {
            s.clutch_slip_rad_s[k] = d.clutch_slip_rad_s(i);
            s.clutch_torque_nm[k] = d.clutch_torque_nm(i);
            s.clutch_capacity_nm[k] = d.clutch_capacity_nm(i);
            s.clutch_state[k] = clutch_code(d.clutch_state(i));
        }
        None => {
            s.clutch_slip_rad_s[k] = 0.0;
            s.clutch_torque_nm[k] = 0.0;
            s.clutch_capacity_nm[k] = 0.0;
            s.clutch_state[k] = CLUTCH_NONE;
        }
    }
}

fn fault_code(f: Option<FaultReason>) -> u8 {
    match f {
        None => FAULT_NONE,
        Some(FaultReason::NonFiniteState) => FAULT_NON_FINITE,
    }
}

fn row_is_finite(r: &StepRow) -> bool {
    r.t_s.is_finite()
        && r.engine_torque_nm.is_finite()
        && r.omega_rad_s.iter().all(|v| v.is_finite())
        && r.mesh_x_rel_m.iter().all(|v| v.is_finite())
}

fn sanitize(s: &mut FrameSample) {
    let fix = |v: &mut f64| {
        if !v.is_finite() {
            *v = 0.0;
        }
    };
    s.theta_rad.iter_mut().for_each(fix);
    s.omega_rad_s.iter_mut().for_each(fix);
    s.shaft_twist_rad.iter_mut().for_each(fix);
    s.mesh_x_rel_m.iter_mut().for_each(fix);
    s.mesh_v_rel_m_s.iter_mut().for_each(fix);
    s.clutch_slip_rad_s.iter_mut().for_each(fix);
    s.clutch_torque_nm.iter_mut().for_each(fix);
    s.clutch_capacity_nm.iter_mut().for_each(fix);
    fix(&mut s.sim_time_s);
    fix(&mut s.engine_torque_nm);
    fix(&mut s.mean_torque_nm);
    fix(&mut s.throttle_pct);
    fix(&mut s.converter_speed_ratio);
    fix(&mut s.converter_pump_nm);
    fix(&mut s.converter_turbine_nm);
}

impl FrameObserver for TelemetryTap {
    fn wants_steps(&self) -> bool {
        self.q.steps.is_some()
    }

    fn step(&mut self, st: &Stepper) {
        if self.block_len == 0 {
            self.block_first_step = st.step_index().saturating_sub(1);
        }
        let Some(row) = self.block.rows.get_mut(self.block_len) else {
            return;
        };
        row.t_s = st.time_s();
        for i in 0..self.n_coords {
            row.omega_rad_s[i] = st.omega(i);
        }
        for (m, &c) in st.contact().iter().enumerate().take(self.n_meshes) {
            row.mesh_x_rel_m[m] = st.x_rel_m(m);
            row.mesh_contact[m] = contact_code(c);
        }
        row.engine_torque_nm = st.engine_torque_nm();
        self.block_len += 1;
    }

    fn clunk_closed(&mut self, event: &crate::plant::clunk::ClunkEvent, frame_index: u64) {
        self.q
            .push(&self.q.clunk, ClunkSample::from_event(event, frame_index));
    }

    fn frame(&mut self, core: &NodeCore, info: &FrameInfo) {
        let sample = self.frame_sample(core, info);
        self.q.push(&self.q.frames, sample);
        if let Some(steps) = &self.q.steps {
            let mut n = self.block_len;
            if core.fault().is_some() {
                // The frame that ran away: its steps are real up to the first
                // that is not finite, and the block ends there (never a NaN,
                // nor zeros that look like a state).
                n = self.block.rows[..n]
                    .iter()
                    .position(|r| !row_is_finite(r))
                    .unwrap_or(n);
            }
            self.block.frame_index = info.frame_index;
            self.block.first_step_index = self.block_first_step;
            self.block.n_steps = n as u32;
            // Rows past this frame's steps are zero (a frame of a faulted node has none).
            for row in &mut self.block.rows[n..] {
                *row = StepRow::ZERO;
            }
            self.q.push(steps, *self.block);
            self.block_len = 0;
        }
        // The status window: the largest wake-up latency and frame compute time.
        self.window_wake_max_ns = self.window_wake_max_ns.max(info.wake_latency_ns);
        self.window_compute_max_ns = self.window_compute_max_ns.max(info.compute_ns);
        if info.frame_index.is_multiple_of(self.status_every_frames) {
            let status = self.status_sample(core, info);
            self.q.push(&self.q.status, status);
            self.window_wake_max_ns = 0;
            self.window_compute_max_ns = 0;
        }
    }

    fn stopped(&mut self, core: &NodeCore, last: &FrameInfo) {
        // The 10 Hz status would leave a logger up to 100 ms behind the
        // counters the node ends on (and prints in its statistics); one more
        // sample makes the last status row of every log the final count.
        let status = self.status_sample(core, last);
        self.q.push(&self.q.status, status);
    }
}
