//! The node's side of telemetry: a [`FrameObserver`] that publishes every
//! frame, every closed clunk event, the status at 10 Hz and (with the
//! high-rate option) every internal step over iceoryx2.
//!
//! Lifecycle (see the executive): [`TelemetryPublisher::create`] opens the
//! services and creates the publishers before the loop, which preallocates
//! their shared memory; in the loop each publication is one loan from that
//! memory, a write in place and a send — no allocation, no lock, no wait. A
//! failed loan or send (no free chunk) is counted and the sample dropped.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::ipc::Service as Ipc;

use super::ipc::{self, IpcError, Services};
use super::payload::{
    contact_code, fixed_text, state_code, ClunkSample, FrameSample, StatusSample, StepBlock,
    StepRow, FAULT_NONE, FAULT_NON_FINITE, MAX_COORDS, MAX_MESHES, MAX_SHAFTS, MAX_STEPS_PER_FRAME,
};
use crate::config::RunConfig;
use crate::node::{FaultReason, NodeCore};
use crate::rt::executive::{FrameInfo, FrameObserver};
use crate::rt::sched::RtReport;
use crate::solver::Stepper;

/// Errors creating the publisher.
#[derive(Debug, thiserror::Error)]
pub enum PublisherError {
    /// iceoryx2 refused.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The model does not fit the fixed-size samples.
    #[error("the model has {what} {n}, more than the telemetry samples carry ({max})")]
    TooLarge {
        /// What.
        what: &'static str,
        /// How many.
        n: usize,
        /// The capacity.
        max: usize,
    },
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

type Pub<T> = Publisher<Ipc, T, ()>;

/// Publishes the node's telemetry.
pub struct TelemetryPublisher {
    // Fields drop in declaration order: the ports before their services and
    // the services before the iceoryx2 node they belong to.
    frames: Pub<FrameSample>,
    steps: Option<Pub<StepBlock>>,
    clunk: Pub<ClunkSample>,
    status: Pub<StatusSample>,
    _services: Services,
    _node: Node<Ipc>,
    shafts: [(u16, u16); MAX_SHAFTS],
    n_coords: usize,
    n_shafts: usize,
    n_meshes: usize,
    status_every_frames: u64,
    status_template: StatusSample,
    block: Box<StepBlock>,
    block_len: usize,
    block_first_step: u64,
    dropped: u64,
    window_wake_max_ns: u64,
    window_compute_max_ns: u64,
}

impl std::fmt::Debug for TelemetryPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TelemetryPublisher")
            .field("steps", &self.steps.is_some())
            .field("dropped", &self.dropped)
            .finish_non_exhaustive()
    }
}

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

impl TelemetryPublisher {
    /// Opens the services and creates the publishers (before the loop starts).
    pub fn create(
        cfg: &RunConfig,
        opts: &TelemetryOptions,
        rt: &RtReport,
    ) -> Result<Self, PublisherError> {
        let pt = &cfg.model.powertrain;
        let check = |what, n: usize, max: usize| {
            if n > max {
                Err(PublisherError::TooLarge { what, n, max })
            } else {
                Ok(())
            }
        };
        check("coordinates", pt.coordinates.len(), MAX_COORDS)?;
        check("shafts", pt.shafts.len(), MAX_SHAFTS)?;
        check("meshes", pt.meshes.len(), MAX_MESHES)?;
        if opts.steps {
            check(
                "steps per frame",
                cfg.node.steps_per_frame as usize,
                MAX_STEPS_PER_FRAME,
            )?;
        }
        ipc::check_instance(&opts.instance)?;
        let node = ipc::open_node(&format!("driveline-node-{}", opts.instance))?;
        let services = ipc::open_services(&node, &opts.instance, opts.steps)?;
        let i = opts.instance.as_str();
        let frames = publisher(&services.telemetry, i, ipc::Topic::Telemetry)?;
        let steps = match &services.steps {
            Some(s) => Some(publisher(s, i, ipc::Topic::Steps)?),
            None => None,
        };
        let clunk = publisher(&services.clunk, i, ipc::Topic::Clunk)?;
        let status = publisher(&services.status, i, ipc::Topic::Status)?;
        let mut shafts = [(0u16, 0u16); MAX_SHAFTS];
        for (slot, s) in shafts.iter_mut().zip(&pt.shafts) {
            *slot = (s.a as u16, s.b as u16);
        }
        let mut mesh_names = [[0u8; 32]; MAX_MESHES];
        for (slot, m) in mesh_names.iter_mut().zip(&pt.meshes) {
            *slot = fixed_text(&m.name);
        }
        let mut coord_names = [[0u8; 32]; MAX_COORDS];
        for (slot, c) in coord_names.iter_mut().zip(&pt.coordinates) {
            *slot = fixed_text(&c.name);
        }
        let mut shaft_names = [[0u8; 32]; MAX_SHAFTS];
        for (slot, s) in shaft_names.iter_mut().zip(&pt.shafts) {
            *slot = fixed_text(&s.name);
        }
        let status_template = StatusSample {
            frame_index: 0,
            sim_time_s: 0.0,
            uptime_s: 0.0,
            unix_time_s: 0.0,
            frame_period_us: cfg.node.frame_period_s * 1e6,
            wake_latency_max_us: 0.0,
            compute_max_us: 0.0,
            frames: 0,
            overruns: 0,
            skipped_frames: 0,
            outbox_dropped: 0,
            telemetry_dropped: 0,
            commands_accepted: 0,
            commands_rejected: 0,
            ignored_unknown_id: 0,
            command_timeouts: 0,
            clunk_events: 0,
            frames_sent: 0,
            bus_rx_frames: 0,
            bus_tx_frames: 0,
            bus_tx_queue_full: 0,
            bus_tx_errors: 0,
            bus_error_frames: 0,
            bus_interface_down: 0,
            bus_reconnects: 0,
            pid: std::process::id(),
            fifo_priority: rt.fifo_priority.unwrap_or(-1),
            cpu: rt.cpu.map_or(-1, |c| c as i32),
            cpu_dma_latency_us: rt.cpu_dma_latency_us.unwrap_or(-1),
            node_state: 0,
            fault: FAULT_NONE,
            memory_locked: u8::from(rt.memory_locked),
            steps_published: u8::from(opts.steps),
            n_meshes: pt.meshes.len() as u8,
            pad: [0; 3],
            config_name: fixed_text(&cfg.name),
            interface: fixed_text(&opts.interface),
            mesh_names,
            coord_names,
            shaft_names,
            n_coords: pt.coordinates.len() as u16,
            n_shafts: pt.shafts.len() as u16,
            steps_per_frame: cfg.node.steps_per_frame,
            step_s: cfg.solver.step_s,
        };
        Ok(Self {
            frames,
            steps,
            clunk,
            status,
            _services: services,
            _node: node,
            shafts,
            n_coords: pt.coordinates.len(),
            n_shafts: pt.shafts.len(),
            n_meshes: pt.meshes.len(),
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
            dropped: 0,
            window_wake_max_ns: 0,
            window_compute_max_ns: 0,
        })
    }

    /// Samples that could not be published.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    fn send<T: std::fmt::Debug + ZeroCopySend>(publisher: &Pub<T>, value: T, dropped: &mut u64) {
        let sent = match publisher.loan_uninit() {
            Ok(sample) => sample.write_payload(value).send().is_ok(),
            Err(_) => false,
        };
        if !sent {
            *dropped += 1;
        }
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
        s.telemetry_dropped = self.dropped;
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
        s.node_state = state_code(core.state());
        s.fault = fault_code(core.fault());
        if !s.sim_time_s.is_finite() {
            s.sim_time_s = 0.0;
        }
        s
    }
}

fn fault_code(f: Option<FaultReason>) -> u8 {
    match f {
        None => FAULT_NONE,
        Some(FaultReason::NonFiniteState) => FAULT_NON_FINITE,
    }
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
    fix(&mut s.sim_time_s);
    fix(&mut s.engine_torque_nm);
    fix(&mut s.mean_torque_nm);
    fix(&mut s.throttle_pct);
}

impl FrameObserver for TelemetryPublisher {
    fn wants_steps(&self) -> bool {
        self.steps.is_some()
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

    fn clunk_closed(&mut self, event: &crate::clunk::ClunkEvent, frame_index: u64) {
        Self::send(
            &self.clunk,
            ClunkSample::from_event(event, frame_index),
            &mut self.dropped,
        );
    }

    fn frame(&mut self, core: &NodeCore, info: &FrameInfo) {
        let sample = self.frame_sample(core, info);
        Self::send(&self.frames, sample, &mut self.dropped);
        if let Some(steps) = &self.steps {
            let n = self.block_len;
            self.block.frame_index = info.frame_index;
            self.block.first_step_index = self.block_first_step;
            self.block.n_steps = n as u32;
            // Rows past this frame's steps are zero (a frame of a faulted node has none).
            for row in &mut self.block.rows[n..] {
                *row = StepRow::ZERO;
            }
            let sent = match steps.loan_uninit() {
                Ok(sample) => sample.write_payload(*self.block).send().is_ok(),
                Err(_) => false,
            };
            if !sent {
                self.dropped += 1;
            }
            self.block_len = 0;
        }
        // The status window: the largest wake-up latency and frame compute time.
        self.window_wake_max_ns = self.window_wake_max_ns.max(info.wake_latency_ns);
        self.window_compute_max_ns = self.window_compute_max_ns.max(info.compute_ns);
        if info.frame_index.is_multiple_of(self.status_every_frames) {
            let status = self.status_sample(core, info);
            Self::send(&self.status, status, &mut self.dropped);
            // iceoryx2 hands a new subscriber the history only when the
            // publisher updates its connections, which otherwise only a send
            // does: without this, a viewer started after the last clunk
            // would not get the recent events until the next one. A failure
            // only delays that history, so it is not counted as a drop.
            let _ = self.clunk.update_connections();
            self.window_wake_max_ns = 0;
            self.window_compute_max_ns = 0;
        }
    }
}
