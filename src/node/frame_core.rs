//! The node's deterministic core: one frame of the real-time loop without any I/O.
//!
//! Data enters as received CAN frames ([`NodeCore::receive`]) and leaves through
//! a [`NodeSink`] as frames to send, clunk notices and accepted commands (for the
//! record). [`NodeCore::run_frame`] advances the simulation by one frame of
//! `steps_per_frame` solver steps. Nothing here reads a clock or touches a
//! socket: the executive ([`crate::node::executive`]) does, so the same core runs
//! live, in tests with a mock clock, and in replay, with bit-identical results
//! for the same commands at the same frame indices.
//!
//! # Commands and the safe state
//! - A `TCU_ThrottleCmd` is accepted only if its length, CRC, alive counter
//!   (the next one) and range are right; every reject is counted by kind, and
//!   frames with unknown ids are ignored (counted apart).
//! - The throttle becomes the mean engine torque through the config's map and
//!   a first-order lag (applied every solver step).
//! - The node starts in **starting**, holding the cruise throttle of its
//!   operating point. If no valid command arrives within the timeout (the DBC's
//!   `GenSigTimeoutTime`, or the config's), it enters **command timeout**: the
//!   throttle ramps to zero at `timeout_ramp_pct_per_s` (engine torque then
//!   follows the map's zero-throttle torque through the lag), the E2E counter
//!   check is reset, and the first valid command returns it to **running**.
//! - A non-finite state enters **fault**: the simulation stops, the last finite
//!   speeds keep being sent, status says fault; nothing non-finite is ever sent.

use crate::can::{
    AliveCounter, CanFrame, ClunkEventMsg, ClunkFlank, ClunkMesh, ClunkSided, Codec, E2eReceiver,
    NodeState, NodeStatus, RejectCounts, RejectKind, ShaftSpeeds, ThrottleCmd, WheelSpeeds,
};
use crate::config::RunConfig;
use crate::plant::clunk::{ClunkDetector, ClunkEvent, ClunkNotice, Sided};
use crate::plant::model::ThrottleMap;
use crate::plant::solver::{Contact, SolverError, Stepper};

/// Errors while preparing the node.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The stepper could not be prepared.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// The operating point could not be found.
    #[error(transparent)]
    Model(#[from] crate::plant::model::ModelError),
    /// The throttle map cannot produce the cruise torque.
    #[error("the throttle map never gives the cruise torque of {0} N m")]
    NoCruiseThrottle(f64),
    /// Neither the config nor the DBC gives a command timeout.
    #[error("no command timeout: set node.command_timeout_s or GenSigTimeoutTime in the DBC")]
    NoTimeout,
    /// The model has more meshes than the clunk message can name.
    #[error("mesh {0} has no value in the HIL_ClunkEvent `Mesh` table")]
    MeshNotOnBus(usize),
}

/// Where a frame's outputs go.
pub trait NodeSink {
    /// A frame to send now.
    fn send(&mut self, frame: CanFrame);
    /// A clunk event opened (at its first impact) or closed (burst over).
    fn clunk(&mut self, _notice: ClunkNotice) {}
    /// A command frame accepted, taking effect at `frame_index`.
    fn accepted(&mut self, _frame_index: u64, _frame: &CanFrame) {}
    /// Frame `frame_index` was computed without its periodic frames (catch-up).
    fn quiet(&mut self, _frame_index: u64) {}
    /// Whether [`NodeSink::step`] is wanted (step-level telemetry); asked once per frame.
    fn wants_steps(&self) -> bool {
        false
    }
    /// One internal step done (only when [`NodeSink::wants_steps`]): the stepper after it.
    fn step(&mut self, _stepper: &Stepper) {}
}

/// What became of a received frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RxOutcome {
    /// A valid throttle command, in force from the next frame computed.
    Accepted(ThrottleCmd),
    /// A throttle frame rejected, counted under its kind.
    Rejected(RejectKind),
    /// Not one of the node's input messages.
    Ignored,
}

/// The node's counters, for status frames, stats and telemetry.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct NodeCounters {
    /// Frames simulated.
    pub frames: u64,
    /// Commands accepted.
    pub commands_accepted: u64,
    /// Rejected command frames: wrong length.
    pub rejected_wrong_length: u64,
    /// Rejected: bad CRC.
    pub rejected_bad_crc: u64,
    /// Rejected: repeated counter (including the unused value 15).
    pub rejected_repeated_counter: u64,
    /// Rejected: skipped counter.
    pub rejected_skipped_counter: u64,
    /// Rejected: a signal out of its range.
    pub rejected_out_of_range: u64,
    /// Frames with ids the node does not read.
    pub ignored_unknown_id: u64,
    /// Entries into command timeout.
    pub command_timeouts: u64,
    /// Clunk events opened.
    pub clunk_events: u64,
    /// Frames sent.
    pub frames_sent: u64,
    /// Deadlines missed (set by the executive).
    pub overruns: u64,
}

impl NodeCounters {
    /// Every rejected command frame.
    pub fn e2e_errors(&self) -> u64 {
        self.rejected_wrong_length
            + self.rejected_bad_crc
            + self.rejected_repeated_counter
            + self.rejected_skipped_counter
            + self.rejected_out_of_range
    }

    fn with_rejects(mut self, r: &RejectCounts) -> Self {
        let g = |k| u64::from(r.get(k));
        self.rejected_wrong_length = g(RejectKind::WrongLength);
        self.rejected_bad_crc = g(RejectKind::BadCrc);
        self.rejected_repeated_counter =
            g(RejectKind::RepeatedCounter) + g(RejectKind::InvalidCounter);
        self.rejected_skipped_counter = g(RejectKind::SkippedCounter);
        self.rejected_out_of_range = g(RejectKind::OutOfRange);
        self
    }
}

/// Why the node is in fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum FaultReason {
    /// The simulated state became non-finite (a run-away config or command sequence).
    NonFiniteState,
}

/// Speeds the node reports, in the units of the bus.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Speeds {
    /// Turbine, output shaft, propshaft, wheel speed, rpm.
    pub shaft_rpm: [f64; 4],
    /// Vehicle speed, km/h.
    pub vehicle_km_h: f64,
}

/// The deterministic core of the real-time node.
#[derive(Debug, Clone)]
pub struct NodeCore {
    codec: Codec,
    stepper: Stepper,
    detector: ClunkDetector,
    throttle_map: ThrottleMap,
    steps_per_frame: u32,
    lag_alpha: f64,
    mean_torque_nm: f64,
    throttle_pct: f64,
    state: NodeState,
    fault: Option<FaultReason>,
    frame: u64,
    last_command_frame: u64,
    timeout_frames: u64,
    ramp_pct_per_frame: f64,
    rx: E2eReceiver,
    counters: NodeCounters,
    speeds: Speeds,
    speed_coordinates: [usize; 5],
    tyre_radius_m: f64,
    speeds_cycle_frames: u64,
    status_cycle_frames: u64,
    /// One alive counter per sent CAN id.
    tx_counter: [AliveCounter; 3],
    max_compute_us: u32,
    /// A speeds / status cycle boundary passed during a catch-up burst: send at its end.
    speeds_due: bool,
    status_due: bool,
    /// Frames the current wake-up computes after the next one (its catch-up).
    wake_extra_frames: u64,
}

/// `HIL_ShaftSpeeds`: both of its pages, one counter sequence.
const TX_SPEEDS: usize = 0;
const TX_CLUNK: usize = 1;
const TX_STATUS: usize = 2;

fn cycle_frames(cycle_ms: u32, frame_period_s: f64) -> u64 {
    ((f64::from(cycle_ms) * 1e-3 / frame_period_s).round() as u64).max(1)
}

impl NodeCore {
    /// The node at the config's cruise operating point, frame 0.
    pub fn new(cfg: &RunConfig, codec: Codec) -> Result<Self, NodeError> {
        let model = &cfg.model;
        if model.powertrain.meshes.len() > ClunkMesh::ALL.len() {
            return Err(NodeError::MeshNotOnBus(ClunkMesh::ALL.len()));
        }
        let cruise_nm = cfg.scenario.mean_torque.at(0.0);
        let throttle_pct = cfg
            .throttle
            .throttle_for_torque(cruise_nm)
            .ok_or(NodeError::NoCruiseThrottle(cruise_nm))?;
        let mut stepper = Stepper::new(model, cfg.solver)?;
        let (theta, omega) = model.steady_state(cruise_nm, cfg.initial_engine_speed_rad_s)?;
        stepper.set_state(&theta, &omega, cruise_nm, 0)?;
        let node = &cfg.node;
        let timeout_s = match node.command_timeout_s {
            Some(t) => t,
            None if codec.throttle_timeout_ms() > 0 => {
                f64::from(codec.throttle_timeout_ms()) * 1e-3
            }
            None => return Err(NodeError::NoTimeout),
        };
        let h = cfg.solver.step_s;
        let lag_alpha = if cfg.throttle.lag_s > 0.0 {
            1.0 - (-h / cfg.throttle.lag_s).exp()
        } else {
            1.0
        };
        let mut core = Self {
            speeds_cycle_frames: cycle_frames(
                codec
                    .message(crate::can::MessageKind::ShaftSpeeds)
                    .cycle_time_ms(),
                node.frame_period_s,
            ),
            status_cycle_frames: cycle_frames(
                codec
                    .message(crate::can::MessageKind::NodeStatus)
                    .cycle_time_ms(),
                node.frame_period_s,
            ),
            codec,
            stepper,
            detector: ClunkDetector::new(model, cfg.clunk),
            throttle_map: cfg.throttle.clone(),
            steps_per_frame: node.steps_per_frame,
            lag_alpha,
            mean_torque_nm: cruise_nm,
            throttle_pct,
            state: NodeState::Starting,
            fault: None,
            frame: 0,
            last_command_frame: 0,
            timeout_frames: ((timeout_s / node.frame_period_s).round() as u64).max(1),
            ramp_pct_per_frame: node.timeout_ramp_pct_per_s * node.frame_period_s,
            rx: E2eReceiver::new(),
            counters: NodeCounters::default(),
            speeds: Speeds::default(),
            speed_coordinates: node.speed_coordinates,
            tyre_radius_m: node.tyre_radius_m,
            tx_counter: [AliveCounter::ZERO; 3],
            max_compute_us: 0,
            speeds_due: false,
            status_due: false,
            wake_extra_frames: 0,
        };
        core.speeds = core.measure_speeds();
        Ok(core)
    }

    /// Tells the core that the next wake-up computes `extra` frames after the
    /// next one (a catch-up burst). Commands received in that wake-up take effect
    /// from the burst's first frame, but count as received at its last, the
    /// wall-clock time they were read: a stall of the node itself never looks
    /// like a silent controller.
    pub fn begin_wake(&mut self, extra: u64) {
        self.wake_extra_frames = extra;
    }

    /// Takes one received frame; a valid command is in force from the next frame computed.
    pub fn receive(&mut self, frame: &CanFrame, sink: &mut impl NodeSink) -> RxOutcome {
        // An extended id with the command's number is another message; an
        // FD frame under the command's id goes on to be rejected as
        // `WrongLength` (counted as an E2E error: a controller that sends its
        // command as FD is misconfigured, and should see it counted).
        if !self
            .codec
            .message(crate::can::MessageKind::ThrottleCmd)
            .is_frame_of(frame)
        {
            self.counters.ignored_unknown_id += 1;
            return RxOutcome::Ignored;
        }
        match self.codec.decode_throttle(frame, &mut self.rx) {
            Ok(cmd) => {
                self.apply_command(cmd, self.wake_extra_frames);
                sink.accepted(self.frame, frame);
                RxOutcome::Accepted(cmd)
            }
            Err(kind) => RxOutcome::Rejected(kind),
        }
    }

    /// Replays a recorded, once-accepted command frame: its CRC is checked
    /// again but not its counter (the live stream's rejected frames, which also
    /// moved the counter, are not in the record).
    /// `extra` is the catch-up of the wake-up it was read in (see [`NodeCore::begin_wake`]).
    pub fn receive_recorded(
        &mut self,
        frame: &CanFrame,
        extra: u64,
    ) -> Result<ThrottleCmd, RejectKind> {
        let mut rx = E2eReceiver::new();
        let cmd = self.codec.decode_throttle(frame, &mut rx)?;
        self.apply_command(cmd, extra);
        Ok(cmd)
    }

    fn apply_command(&mut self, cmd: ThrottleCmd, extra: u64) {
        self.counters.commands_accepted += 1;
        self.throttle_pct = cmd.throttle_req_pct;
        self.last_command_frame = self.frame + extra;
        if matches!(self.state, NodeState::Starting | NodeState::CommandTimeout) {
            self.state = NodeState::Running;
        }
    }

    /// Simulates one frame; sends clunk frames at once and periodic frames on
    /// their cycle (when `periodic` is true: the executive suppresses them for
    /// all but the last of a catch-up burst, so the bus gets no stale speeds).
    pub fn run_frame(&mut self, periodic: bool, sink: &mut impl NodeSink) {
        // Command timeout → safe state.
        if matches!(self.state, NodeState::Running | NodeState::Starting)
            && self.frame.saturating_sub(self.last_command_frame) >= self.timeout_frames
        {
            self.state = NodeState::CommandTimeout;
            self.counters.command_timeouts += 1;
            self.rx.reset();
        }
        if self.state == NodeState::CommandTimeout {
            self.throttle_pct = (self.throttle_pct - self.ramp_pct_per_frame).max(0.0);
        }
        if self.state != NodeState::Fault {
            let target = self.throttle_map.torque_nm(self.throttle_pct);
            let steps = sink.wants_steps();
            for _ in 0..self.steps_per_frame {
                self.mean_torque_nm += self.lag_alpha * (target - self.mean_torque_nm);
                let report = self.stepper.step(self.mean_torque_nm);
                let t = self.stepper.time_s();
                let (codec, counters, tx) = (&self.codec, &mut self.counters, &mut self.tx_counter);
                self.detector.process(&report, t, |n| {
                    if let ClunkNotice::Opened(ev) = n {
                        let frame = codec.encode_clunk_event(&clunk_msg(&ev), tx[TX_CLUNK]);
                        tx[TX_CLUNK] = tx[TX_CLUNK].next();
                        counters.clunk_events += 1;
                        counters.frames_sent += 1;
                        sink.send(frame);
                    }
                    sink.clunk(n);
                });
                if steps {
                    sink.step(&self.stepper);
                }
            }
            if self.stepper.is_finite() {
                self.speeds = self.measure_speeds();
            } else {
                self.state = NodeState::Fault;
                self.fault = Some(FaultReason::NonFiniteState);
            }
        }
        self.counters.frames += 1;
        self.speeds_due |= self.frame.is_multiple_of(self.speeds_cycle_frames);
        self.status_due |= self.frame.is_multiple_of(self.status_cycle_frames);
        if !periodic {
            sink.quiet(self.frame);
        } else {
            // At most one of each per wake-up, with the latest values.
            if std::mem::take(&mut self.speeds_due) {
                self.send_speeds(sink);
            }
            if std::mem::take(&mut self.status_due) {
                self.send_status(sink);
                self.max_compute_us = 0;
            }
        }
        self.frame += 1;
    }

    fn send_speeds(&mut self, sink: &mut impl NodeSink) {
        let s = self.speeds;
        let shaft = ShaftSpeeds {
            turbine_speed_rpm: s.shaft_rpm[0],
            output_shaft_speed_rpm: s.shaft_rpm[1],
            prop_shaft_speed_rpm: s.shaft_rpm[2],
        };
        let wheel = WheelSpeeds {
            wheel_speed_rpm: s.shaft_rpm[3],
            vehicle_speed_km_h: s.vehicle_km_h,
        };
        // The two pages of the multiplexed HIL_ShaftSpeeds: one id, so one
        // counter sequence, page 0 first.
        let c = self.tx_counter[TX_SPEEDS];
        let f1 = self.codec.encode_shaft_speeds(&shaft, c);
        let f2 = self.codec.encode_wheel_speeds(&wheel, c.next());
        self.tx_counter[TX_SPEEDS] = c.next().next();
        self.counters.frames_sent += 2;
        sink.send(f1);
        sink.send(f2);
    }

    fn send_status(&mut self, sink: &mut impl NodeSink) {
        let c = self.counters();
        let sat = |v: u64| u32::try_from(v).unwrap_or(u32::MAX);
        let status = NodeStatus {
            state: self.state,
            overrun_count: sat(c.overruns),
            e2e_error_count: sat(c.e2e_errors()),
            cmd_timeout_count: sat(c.command_timeouts),
            max_compute_time_us: self.max_compute_us,
        };
        let f = self
            .codec
            .encode_node_status(&status, self.tx_counter[TX_STATUS]);
        self.tx_counter[TX_STATUS] = self.tx_counter[TX_STATUS].next();
        self.counters.frames_sent += 1;
        sink.send(f);
    }

    fn measure_speeds(&self) -> Speeds {
        let rpm = 30.0 / std::f64::consts::PI;
        let c = self.speed_coordinates;
        Speeds {
            shaft_rpm: [
                self.stepper.omega(c[0]) * rpm,
                self.stepper.omega(c[1]) * rpm,
                self.stepper.omega(c[2]) * rpm,
                self.stepper.omega(c[3]) * rpm,
            ],
            vehicle_km_h: self.stepper.omega(c[4]) * self.tyre_radius_m * 3.6,
        }
    }

    /// The executive's timing figures for the next status frame.
    pub fn note_timing(&mut self, overruns: u64, compute_us: u32) {
        self.counters.overruns = overruns;
        self.max_compute_us = self.max_compute_us.max(compute_us);
    }

    /// Index of the next frame to compute.
    pub fn frame_index(&self) -> u64 {
        self.frame
    }

    /// The state.
    pub fn state(&self) -> NodeState {
        self.state
    }

    /// Why the node is in fault, if it is.
    pub fn fault(&self) -> Option<FaultReason> {
        self.fault
    }

    /// Counters, with the rejects by kind.
    pub fn counters(&self) -> NodeCounters {
        self.counters.with_rejects(self.rx.rejects())
    }

    /// The last finite speeds.
    pub fn speeds(&self) -> Speeds {
        self.speeds
    }

    /// Throttle in force, %.
    pub fn throttle_pct(&self) -> f64 {
        self.throttle_pct
    }

    /// Mean engine torque after the lag, N·m.
    pub fn mean_torque_nm(&self) -> f64 {
        self.mean_torque_nm
    }

    /// Internal solver steps per frame.
    pub fn steps_per_frame(&self) -> u32 {
        self.steps_per_frame
    }

    /// The stepper (read-only), for telemetry.
    pub fn stepper(&self) -> &Stepper {
        &self.stepper
    }

    /// The codec in use.
    pub fn codec(&self) -> &Codec {
        &self.codec
    }

    /// Closes the clunk events still open (end of a run).
    pub fn finish(&mut self, sink: &mut impl NodeSink) {
        self.detector.finish(|n| sink.clunk(n));
    }
}

/// The bus form of a clunk event.
pub fn clunk_msg(ev: &ClunkEvent) -> ClunkEventMsg {
    ClunkEventMsg {
        mesh: if ev.mesh == 0 {
            ClunkMesh::Transmission
        } else {
            ClunkMesh::FinalDrive
        },
        flank: if ev.flank == Contact::Coast {
            ClunkFlank::Coast
        } else {
            ClunkFlank::Drive
        },
        sided: if ev.sided == Sided::Double {
            ClunkSided::Double
        } else {
            ClunkSided::Single
        },
        event_counter: (ev.index % 256) as u8,
        impact_velocity_m_s: ev.impact_velocity_m_s,
        severity_j: ev.severity_j,
    }
}
