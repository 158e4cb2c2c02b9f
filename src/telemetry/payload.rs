//! The telemetry payloads: fixed-size `#[repr(C)]` values that travel through
//! iceoryx2's shared memory, defined once here for the node (publisher) and
//! every logger, viewer and status reader (subscribers).
//!
//! Each type carries an explicit, versioned iceoryx2 type name
//! (`driveline_hil::FrameSample.v2`, …). iceoryx2 compares type name, size and
//! alignment when a port opens a service, so a subscriber built from a
//! different layout is refused at `open` instead of reading garbage: change a
//! layout, bump its version.
//!
//! Sizes are fixed by the capacities below (a sample never grows): a model
//! with more coordinates, shafts or meshes, or a frame with more internal
//! steps, is refused when the publisher is created, before the loop starts.
//! Fields are ordered widest first with explicit padding, so every byte of a
//! sample is written and the layout is the same for every compiler.

use iceoryx2::prelude::ZeroCopySend;

pub use crate::plant::limits::{
    MAX_CLUTCHES, MAX_COORDS, MAX_MESHES, MAX_SHAFTS, MAX_STEPS_PER_FRAME,
};
/// Bytes of the text fields of [`StatusSample`].
pub const NAME_BYTES: usize = 64;

/// Contact state of a mesh in a sample: in the lash gap.
pub const CONTACT_GAP: u8 = 0;
/// Contact state: on the drive flank.
pub const CONTACT_DRIVE: u8 = 1;
/// Contact state: on the coast flank.
pub const CONTACT_COAST: u8 = 2;

/// The code of a solver contact state.
pub fn contact_code(c: crate::plant::solver::Contact) -> u8 {
    match c {
        crate::plant::solver::Contact::Free => CONTACT_GAP,
        crate::plant::solver::Contact::Drive => CONTACT_DRIVE,
        crate::plant::solver::Contact::Coast => CONTACT_COAST,
    }
}

/// State of a clutch slot in a sample: stuck (both sides at one speed).
pub const CLUTCH_STUCK: u8 = 0;
/// Clutch state: slipping forward (driving side faster).
pub const CLUTCH_SLIP_FORWARD: u8 = 1;
/// Clutch state: slipping backward (driven side faster).
pub const CLUTCH_SLIP_BACKWARD: u8 = 2;
/// Clutch state: the slot holds no clutch now (the on-coming gear's slot
/// between shifts). Not 0, which would read as "stuck".
pub const CLUTCH_NONE: u8 = 255;

/// The code of a solver clutch state.
pub fn clutch_code(c: crate::plant::solver::ClutchState) -> u8 {
    match c {
        crate::plant::solver::ClutchState::Stuck => CLUTCH_STUCK,
        crate::plant::solver::ClutchState::SlipForward => CLUTCH_SLIP_FORWARD,
        crate::plant::solver::ClutchState::SlipBackward => CLUTCH_SLIP_BACKWARD,
    }
}

/// `stuck`, `slip+`, `slip-` or `none` (`?` for an unknown code).
pub fn clutch_state_name(code: u8) -> &'static str {
    match code {
        CLUTCH_STUCK => "stuck",
        CLUTCH_SLIP_FORWARD => "slip+",
        CLUTCH_SLIP_BACKWARD => "slip-",
        CLUTCH_NONE => "none",
        _ => "?",
    }
}

/// The name of a shift phase code (`plant::drivetrain::ShiftPhase::code`).
pub fn shift_phase_name(code: u8) -> &'static str {
    match code {
        0 => "none",
        1 => "waiting",
        2 => "torque phase",
        3 => "inertia phase",
        _ => "?",
    }
}

/// The status's name of the clutch slot that holds the engaged gear's clutch.
pub const GEAR_SLOT: &str = "gear";
/// The status's name of the clutch slot that holds the on-coming gear's clutch.
pub const ONCOMING_SLOT: &str = "oncoming_gear";

/// Node state codes (as on the bus, `HIL_NodeStatus.NodeState`).
pub fn state_code(s: crate::can::NodeState) -> u8 {
    match s {
        crate::can::NodeState::Starting => 0,
        crate::can::NodeState::Running => 1,
        crate::can::NodeState::CommandTimeout => 2,
        crate::can::NodeState::Fault => 3,
    }
}

/// The name of a node state code.
pub fn state_name(code: u8) -> &'static str {
    match code {
        0 => "starting",
        1 => "running",
        2 => "command_timeout",
        3 => "fault",
        _ => "unknown",
    }
}

/// Fault code: none.
pub const FAULT_NONE: u8 = 0;
/// Fault code: the simulated state became non-finite.
pub const FAULT_NON_FINITE: u8 = 1;

/// The name of a fault code.
pub fn fault_name(code: u8) -> &'static str {
    match code {
        FAULT_NONE => "none",
        FAULT_NON_FINITE => "non_finite_state",
        _ => "unknown",
    }
}

/// One frame of the simulation, published once per computed frame
/// (`driveline/<instance>/telemetry`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("driveline_hil::FrameSample.v2")]
pub struct FrameSample {
    /// Index of the frame (0, 1, …); gaps mean lost samples.
    pub frame_index: u64,
    /// Simulated time at the end of the frame, s.
    pub sim_time_s: f64,
    /// Angle of every coordinate (absolute, whole turns included), rad.
    pub theta_rad: [f64; MAX_COORDS],
    /// Speed of every coordinate, rad/s.
    pub omega_rad_s: [f64; MAX_COORDS],
    /// Twist of every shaft (angle of end `a` − angle of end `b`), rad.
    pub shaft_twist_rad: [f64; MAX_SHAFTS],
    /// Relative displacement of each mesh along its line of action, m.
    pub mesh_x_rel_m: [f64; MAX_MESHES],
    /// Relative velocity of each mesh, m/s.
    pub mesh_v_rel_m_s: [f64; MAX_MESHES],
    /// Slip speed (driving side − driven side) of each clutch slot, rad/s.
    ///
    /// The slots: the clutch elements first, in config order; then, with a
    /// gearbox, the engaged gear's clutch ([`GEAR_SLOT`]) and the on-coming
    /// gear's ([`ONCOMING_SLOT`]), which holds a clutch only during a shift
    /// (else zeros and [`CLUTCH_NONE`]). A gearbox has a clutch per gear
    /// but at most two of them carry torque at once: two slots show every
    /// one that matters at a fixed size. Names: [`StatusSample::clutches`].
    pub clutch_slip_rad_s: [f64; MAX_CLUTCHES],
    /// Torque of each clutch slot, N·m.
    pub clutch_torque_nm: [f64; MAX_CLUTCHES],
    /// Capacity of each clutch slot, N·m.
    pub clutch_capacity_nm: [f64; MAX_CLUTCHES],
    /// Engine torque with its harmonics, N·m.
    pub engine_torque_nm: f64,
    /// Mean engine torque (after the throttle lag), N·m.
    pub mean_torque_nm: f64,
    /// Throttle in force, %.
    pub throttle_pct: f64,
    /// Wake-up latency of the wake-up that computed this frame, µs.
    pub wake_latency_us: f64,
    /// Compute time of this frame alone, µs.
    pub compute_us: f64,
    /// Torque converter speed ratio, turbine over pump (0 without a converter).
    pub converter_speed_ratio: f64,
    /// Torque on the converter's pump, N·m (negative while it drives; 0 without a converter).
    pub converter_pump_nm: f64,
    /// Torque on the converter's turbine, N·m (0 without a converter).
    pub converter_turbine_nm: f64,
    /// Frames computed after this one in the same wake-up (catch-up), 0 normally.
    pub catch_up_remaining: u32,
    /// Coordinates in use (the rest of the arrays is zero).
    pub n_coords: u16,
    /// Shafts in use.
    pub n_shafts: u16,
    /// Meshes in use.
    pub n_meshes: u16,
    /// Contact state of each mesh ([`CONTACT_GAP`], [`CONTACT_DRIVE`], [`CONTACT_COAST`]).
    pub mesh_contact: [u8; MAX_MESHES],
    /// Node state code ([`state_name`]).
    pub node_state: u8,
    /// Fault code ([`fault_name`]).
    pub fault: u8,
    /// State of each clutch slot ([`CLUTCH_STUCK`], [`CLUTCH_SLIP_FORWARD`],
    /// [`CLUTCH_SLIP_BACKWARD`], [`CLUTCH_NONE`]).
    pub clutch_state: [u8; MAX_CLUTCHES],
    /// Clutch slots in use.
    pub n_clutches: u8,
    /// Gear engaged (the off-going one during a shift); 0 without a gearbox.
    pub gear: u8,
    /// Gear requested (the on-coming one during a shift); 0 without a gearbox.
    pub requested_gear: u8,
    /// Phase of the shift under way ([`shift_phase_name`]: 0 none, 1 waiting,
    /// 2 torque phase, 3 inertia phase).
    pub shift_phase: u8,
}

impl FrameSample {
    /// An all-zero sample.
    pub const ZERO: Self = Self {
        frame_index: 0,
        sim_time_s: 0.0,
        theta_rad: [0.0; MAX_COORDS],
        omega_rad_s: [0.0; MAX_COORDS],
        shaft_twist_rad: [0.0; MAX_SHAFTS],
        mesh_x_rel_m: [0.0; MAX_MESHES],
        mesh_v_rel_m_s: [0.0; MAX_MESHES],
        clutch_slip_rad_s: [0.0; MAX_CLUTCHES],
        clutch_torque_nm: [0.0; MAX_CLUTCHES],
        clutch_capacity_nm: [0.0; MAX_CLUTCHES],
        engine_torque_nm: 0.0,
        mean_torque_nm: 0.0,
        throttle_pct: 0.0,
        wake_latency_us: 0.0,
        compute_us: 0.0,
        converter_speed_ratio: 0.0,
        converter_pump_nm: 0.0,
        converter_turbine_nm: 0.0,
        catch_up_remaining: 0,
        n_coords: 0,
        n_shafts: 0,
        n_meshes: 0,
        mesh_contact: [0; MAX_MESHES],
        node_state: 0,
        fault: 0,
        clutch_state: [0; MAX_CLUTCHES],
        n_clutches: 0,
        gear: 0,
        requested_gear: 0,
        shift_phase: 0,
    };
}

/// One internal solver step, a row of a [`StepBlock`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("driveline_hil::StepRow.v1")]
pub struct StepRow {
    /// Simulated time at the end of the step, s.
    pub t_s: f64,
    /// Speed of every coordinate, rad/s.
    pub omega_rad_s: [f64; MAX_COORDS],
    /// Relative displacement of each mesh, m.
    pub mesh_x_rel_m: [f64; MAX_MESHES],
    /// Engine torque with its harmonics, N·m.
    pub engine_torque_nm: f64,
    /// Contact state of each mesh.
    pub mesh_contact: [u8; MAX_MESHES],
    /// Padding to 8 bytes (zero).
    pub pad: [u8; 4],
}

impl StepRow {
    /// An all-zero row.
    pub const ZERO: Self = Self {
        t_s: 0.0,
        omega_rad_s: [0.0; MAX_COORDS],
        mesh_x_rel_m: [0.0; MAX_MESHES],
        engine_torque_nm: 0.0,
        mesh_contact: [0; MAX_MESHES],
        pad: [0; 4],
    };
}

/// Every internal step of one frame (`driveline/<instance>/steps`, only with
/// the high-rate option): the solver's own rate, e.g. 100 rows per 1 ms frame.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("driveline_hil::StepBlock.v1")]
pub struct StepBlock {
    /// The frame these steps make up.
    pub frame_index: u64,
    /// Index of the first step (steps since the start).
    pub first_step_index: u64,
    /// Rows in use.
    pub n_steps: u32,
    /// Coordinates in use in each row.
    pub n_coords: u16,
    /// Meshes in use in each row.
    pub n_meshes: u16,
    /// The steps; rows from `n_steps` on are zero.
    pub rows: [StepRow; MAX_STEPS_PER_FRAME],
}

/// One clunk event, published when its burst is over (the same fields as the
/// offline `events.csv`; `driveline/<instance>/clunk`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("driveline_hil::ClunkSample.v2")]
pub struct ClunkSample {
    /// Frame during which the burst closed.
    pub frame_index: u64,
    /// Time of the first impact, s.
    pub t_s: f64,
    /// Relative tooth velocity at the first impact, m/s.
    pub impact_velocity_m_s: f64,
    /// Kinetic energy of the relative motion at the first impact, J.
    pub severity_j: f64,
    /// Time of the latest merged impact, s.
    pub last_impact_t_s: f64,
    /// Running number of the event over all meshes (0, 1, …); gaps mean lost samples.
    pub index: u32,
    /// Rebounds merged into the event.
    pub rebounds: u32,
    /// Mesh index (its name is in the config and in [`StatusSample::mesh_names`]).
    pub mesh: u8,
    /// Flank hit: [`CONTACT_DRIVE`] or [`CONTACT_COAST`].
    pub flank: u8,
    /// 1 single-sided, 2 double-sided.
    pub sided: u8,
    /// The manoeuvre it belongs to (`plant::manoeuvre::ManoeuvreKind::code`:
    /// 0 steady, 1 tip-in, 2 tip-out, 3 shift).
    pub manoeuvre: u8,
    /// Padding (zero).
    pub pad: [u8; 4],
}

impl ClunkSample {
    /// The sample of a closed event.
    pub fn from_event(ev: &crate::plant::clunk::ClunkEvent, frame_index: u64) -> Self {
        Self {
            frame_index,
            t_s: ev.t_s,
            impact_velocity_m_s: ev.impact_velocity_m_s,
            severity_j: ev.severity_j,
            last_impact_t_s: ev.last_impact_t_s,
            index: ev.index,
            rebounds: ev.rebounds,
            mesh: u8::try_from(ev.mesh).unwrap_or(u8::MAX),
            flank: contact_code(ev.flank),
            sided: match ev.sided {
                crate::plant::clunk::Sided::Single => 1,
                crate::plant::clunk::Sided::Double => 2,
            },
            manoeuvre: ev.manoeuvre.kind.code(),
            pad: [0; 4],
        }
    }

    /// `steady`, `tip-in`, `tip-out`, `shift` (`?` for an unknown code).
    pub fn manoeuvre_name(&self) -> &'static str {
        crate::plant::manoeuvre::ManoeuvreKind::from_code(self.manoeuvre).map_or("?", |k| k.name())
    }

    /// `drive` or `coast`.
    pub fn flank_name(&self) -> &'static str {
        if self.flank == CONTACT_COAST {
            "coast"
        } else {
            "drive"
        }
    }

    /// `single` or `double`.
    pub fn sided_name(&self) -> &'static str {
        if self.sided == 2 {
            "double"
        } else {
            "single"
        }
    }
}

/// The node's health, at a low rate (`driveline/<instance>/status`, 10 Hz).
/// Counters are totals since the node started.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("driveline_hil::StatusSample.v3")]
pub struct StatusSample {
    /// Frame index of the newest frame computed.
    pub frame_index: u64,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Wall-clock time since the loop started, s.
    pub uptime_s: f64,
    /// Wall-clock (UTC) time of this sample, s since 1970 (for its age at a reader).
    pub unix_time_s: f64,
    /// Frame period, µs.
    pub frame_period_us: f64,
    /// Largest wake-up latency since the previous status sample, µs.
    pub wake_latency_max_us: f64,
    /// Largest compute time of one frame since the previous status sample, µs.
    pub compute_max_us: f64,
    /// Frames computed.
    pub frames: u64,
    /// Deadlines missed.
    pub overruns: u64,
    /// Frames skipped by the catch-up limit.
    pub skipped_frames: u64,
    /// Items the record outbox could not take.
    pub outbox_dropped: u64,
    /// Telemetry samples that could not be published (no sample to loan).
    pub telemetry_dropped: u64,
    /// Commands accepted.
    pub commands_accepted: u64,
    /// Command frames rejected (every E2E and range reason).
    pub commands_rejected: u64,
    /// Frames with ids the node does not read.
    pub ignored_unknown_id: u64,
    /// Entries into command timeout.
    pub command_timeouts: u64,
    /// Clunk events opened.
    pub clunk_events: u64,
    /// CAN frames sent by the node.
    pub frames_sent: u64,
    /// Bus: frames received.
    pub bus_rx_frames: u64,
    /// Bus: frames sent.
    pub bus_tx_frames: u64,
    /// Bus: transmit queue full.
    pub bus_tx_queue_full: u64,
    /// Bus: other send failures.
    pub bus_tx_errors: u64,
    /// Bus: error frames received.
    pub bus_error_frames: u64,
    /// Bus: interface found down.
    pub bus_interface_down: u64,
    /// Bus: reconnections.
    pub bus_reconnects: u64,
    /// Bus: frames the kernel dropped from our full receive buffer.
    pub bus_rx_dropped: u64,
    /// Process id of the node.
    pub pid: u32,
    /// SCHED_FIFO priority obtained, or −1 (normal scheduling).
    pub fifo_priority: i32,
    /// CPU the loop is pinned to, or −1.
    pub cpu: i32,
    /// `/dev/cpu_dma_latency` target held, µs, or −1.
    pub cpu_dma_latency_us: i32,
    /// Node state code ([`state_name`]).
    pub node_state: u8,
    /// Fault code ([`fault_name`]).
    pub fault: u8,
    /// 1 if memory is locked.
    pub memory_locked: u8,
    /// 1 if the step-level service is published.
    pub steps_published: u8,
    /// Meshes in use.
    pub n_meshes: u8,
    /// Clutch slots in use ([`FrameSample::clutch_slip_rad_s`]).
    pub n_clutches: u8,
    /// 1 if the model has a torque converter (the frames' converter fields mean something).
    pub has_converter: u8,
    /// Gears of the gearbox; 0 without one (the frames' gear fields are then 0).
    pub gear_count: u8,
    /// The config's name, NUL-padded UTF-8.
    pub config_name: [u8; NAME_BYTES],
    /// The CAN interface (or `in-process`), NUL-padded.
    pub interface: [u8; NAME_BYTES],
    /// Mesh names, NUL-padded, for readers that have no config.
    pub mesh_names: [[u8; 32]; MAX_MESHES],
    /// Coordinate names, NUL-padded.
    pub coord_names: [[u8; 32]; MAX_COORDS],
    /// Shaft names, NUL-padded.
    pub shaft_names: [[u8; 32]; MAX_SHAFTS],
    /// Clutch slot names, NUL-padded: the clutch elements', then
    /// [`GEAR_SLOT`] and [`ONCOMING_SLOT`] with a gearbox.
    pub clutch_names: [[u8; 32]; MAX_CLUTCHES],
    /// Coordinates in use.
    pub n_coords: u16,
    /// Shafts in use.
    pub n_shafts: u16,
    /// Steps per frame.
    pub steps_per_frame: u32,
    /// Solver step, s.
    pub step_s: f64,
}

impl StatusSample {
    /// An all-zero sample.
    pub const ZERO: Self = Self {
        frame_index: 0,
        sim_time_s: 0.0,
        uptime_s: 0.0,
        unix_time_s: 0.0,
        frame_period_us: 0.0,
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
        bus_rx_dropped: 0,
        pid: 0,
        fifo_priority: 0,
        cpu: 0,
        cpu_dma_latency_us: 0,
        node_state: 0,
        fault: 0,
        memory_locked: 0,
        steps_published: 0,
        n_meshes: 0,
        n_clutches: 0,
        has_converter: 0,
        gear_count: 0,
        config_name: [0; NAME_BYTES],
        interface: [0; NAME_BYTES],
        mesh_names: [[0; 32]; MAX_MESHES],
        coord_names: [[0; 32]; MAX_COORDS],
        shaft_names: [[0; 32]; MAX_SHAFTS],
        clutch_names: [[0; 32]; MAX_CLUTCHES],
        n_coords: 0,
        n_shafts: 0,
        steps_per_frame: 0,
        step_s: 0.0,
    };

    /// The names of the coordinates in use.
    pub fn coordinates(&self) -> Vec<String> {
        self.coord_names[..usize::from(self.n_coords).min(MAX_COORDS)]
            .iter()
            .map(|n| text_of(n))
            .collect()
    }
    /// The names of the shafts in use.
    pub fn shafts(&self) -> Vec<String> {
        self.shaft_names[..usize::from(self.n_shafts).min(MAX_SHAFTS)]
            .iter()
            .map(|n| text_of(n))
            .collect()
    }
    /// The names of the meshes in use.
    pub fn meshes(&self) -> Vec<String> {
        self.mesh_names[..usize::from(self.n_meshes).min(MAX_MESHES)]
            .iter()
            .map(|n| text_of(n))
            .collect()
    }
    /// The names of the clutch slots in use.
    pub fn clutches(&self) -> Vec<String> {
        self.clutch_names[..usize::from(self.n_clutches).min(MAX_CLUTCHES)]
            .iter()
            .map(|n| text_of(n))
            .collect()
    }
    /// Whether the frames carry a torque converter's values.
    pub fn has_converter(&self) -> bool {
        self.has_converter != 0
    }
    /// Whether the frames carry a gearbox's gear and shift phase.
    pub fn has_gearbox(&self) -> bool {
        self.gear_count != 0
    }
}

/// Copies `s` into a NUL-padded fixed field, cut at a character boundary if too long.
pub fn fixed_text<const N: usize>(s: &str) -> [u8; N] {
    let mut out = [0u8; N];
    let mut end = s.len().min(N);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    out[..end].copy_from_slice(&s.as_bytes()[..end]);
    out
}

/// A table of NUL-padded names (the rest of the table zero), as the status carries them.
pub fn fixed_names<'a, const N: usize>(names: impl IntoIterator<Item = &'a str>) -> [[u8; 32]; N] {
    let mut out = [[0u8; 32]; N];
    for (slot, name) in out.iter_mut().zip(names) {
        *slot = fixed_text(name);
    }
    out
}

/// The text of a NUL-padded fixed field (invalid UTF-8 is replaced).
pub fn text_of(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_have_no_implicit_padding() {
        // Every field is written, so a subscriber never reads uninitialised
        // bytes: the sizes are the sums of the fields.
        assert_eq!(
            std::mem::size_of::<FrameSample>(),
            8 * (2 + 2 * MAX_COORDS + MAX_SHAFTS + 2 * MAX_MESHES + 3 * MAX_CLUTCHES + 5 + 3)
                + 4
                + 6
                + MAX_MESHES
                + 2
                + MAX_CLUTCHES
                + 4
        );
        assert_eq!(
            std::mem::size_of::<StepRow>(),
            8 * (1 + MAX_COORDS + MAX_MESHES + 1) + MAX_MESHES + 4
        );
        assert_eq!(std::mem::size_of::<ClunkSample>(), 8 * 5 + 4 + 4 + 3 + 5);
        assert_eq!(
            std::mem::size_of::<StatusSample>(),
            8 * 26
                + 4 * 4
                + 5
                + 3
                + 2 * NAME_BYTES
                + 32 * (MAX_MESHES + MAX_COORDS + MAX_SHAFTS + MAX_CLUTCHES)
                + 8
                + 8
        );
    }

    #[test]
    fn fixed_text_cuts_at_a_character_boundary() {
        let t: [u8; 4] = fixed_text("abé");
        assert_eq!(text_of(&t), "abé");
        let t: [u8; 3] = fixed_text("abé");
        assert_eq!(text_of(&t), "ab");
        let t: [u8; 8] = fixed_text("");
        assert_eq!(text_of(&t), "");
    }
}
