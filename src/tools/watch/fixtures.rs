//! Synthetic samples for the watch's tests: a status, frames of a node
//! with a shuffle and a lash crossing, clunk events, and a state folded
//! from a run of them; and the same node with a locked torque converter
//! and a gearbox, shifting 2→3.

use std::f64::consts::TAU;
use std::time::{Duration, Instant};

use super::state::WatchState;
use crate::telemetry::payload::{
    fixed_names, fixed_text, ClunkSample, FrameSample, StatusSample, CLUTCH_NONE,
    CLUTCH_SLIP_BACKWARD, CLUTCH_SLIP_FORWARD, CLUTCH_STUCK, CONTACT_COAST, CONTACT_DRIVE,
    CONTACT_GAP, FAULT_NONE, GEAR_SLOT, ONCOMING_SLOT,
};
use crate::telemetry::subscriber::Received;

/// The coordinates of the synthetic node.
pub(super) const NAMES: [&str; 4] = ["turbine", "sun", "ring", "wheel_hub"];
/// Its meshes.
pub(super) const MESHES: [&str; 2] = ["transmission", "final_drive"];

/// The status of node `pid` at `frame_index`.
pub(super) fn status(pid: u32, frame_index: u64) -> StatusSample {
    StatusSample {
        frame_index,
        sim_time_s: frame_index as f64 * 1e-3,
        uptime_s: frame_index as f64 * 1e-3,
        frame_period_us: 1000.0,
        wake_latency_max_us: 40.0,
        compute_max_us: 120.0,
        frames: frame_index,
        commands_accepted: 7,
        pid,
        fifo_priority: -1,
        cpu: -1,
        cpu_dma_latency_us: -1,
        node_state: 1,
        fault: FAULT_NONE,
        n_meshes: 2,
        config_name: fixed_text("paper-baseline"),
        interface: fixed_text("in-process"),
        mesh_names: fixed_names(MESHES),
        coord_names: fixed_names(NAMES),
        n_coords: NAMES.len() as u16,
        steps_per_frame: 100,
        step_s: 1e-5,
        ..StatusSample::ZERO
    }
}

/// Frame `k` of a synthetic run: the turbine at 2000 rpm with a 3 Hz
/// shuffle, the wheel at a fifth of it, mesh 0 crossing a 1 mm lash.
pub(super) fn frame(k: u64) -> FrameSample {
    let t = k as f64 * 1e-3;
    let mut f = FrameSample::ZERO;
    f.frame_index = k;
    f.sim_time_s = t;
    f.n_coords = NAMES.len() as u16;
    f.n_meshes = 2;
    let w = 2000.0 / 60.0 * TAU * (1.0 + 0.01 * (TAU * 3.0 * t).sin());
    f.omega_rad_s[0] = w;
    f.omega_rad_s[1] = w;
    f.omega_rad_s[2] = w / 1.5;
    f.omega_rad_s[3] = w / 5.0;
    let x = 0.6e-3 * (TAU * 0.5 * t).sin();
    f.mesh_x_rel_m[0] = x;
    f.mesh_contact[0] = if x >= 0.5e-3 {
        CONTACT_DRIVE
    } else if x <= -0.5e-3 {
        CONTACT_COAST
    } else {
        CONTACT_GAP
    };
    f.mesh_x_rel_m[1] = 0.501e-3;
    f.mesh_contact[1] = CONTACT_DRIVE;
    f.node_state = 1;
    f.wake_latency_us = 10.0 + (k % 7) as f64;
    f.compute_us = 100.0;
    f
}

/// Clunk event `index` of `mesh` at `t_s`.
pub(super) fn clunk(index: u32, mesh: u8, t_s: f64) -> ClunkSample {
    ClunkSample {
        frame_index: (t_s * 1e3) as u64,
        t_s,
        impact_velocity_m_s: 0.123,
        severity_j: 4.5e-3,
        last_impact_t_s: t_s + 0.002,
        index,
        rebounds: 2,
        mesh,
        flank: CONTACT_COAST,
        sided: 2,
        manoeuvre: 2,
        pad: [0; 4],
    }
}

/// A state after `seconds` of synthetic run with status every 100 ms.
pub(super) fn run_for(seconds: f64, t0: Instant) -> WatchState {
    run_of(seconds, t0, status, frame)
}

fn run_of(
    seconds: f64,
    t0: Instant,
    status: fn(u32, u64) -> StatusSample,
    frame: fn(u64) -> FrameSample,
) -> WatchState {
    let mut s = WatchState::new("bench1");
    let n = (seconds * 1e3) as u64;
    for k in 0..n {
        let now = t0 + Duration::from_millis(k);
        if k % 100 == 0 {
            s.fold(Received::Status(&status(42, k)), now);
        }
        s.fold(Received::Frame(&frame(k)), now);
    }
    s.tick(t0 + Duration::from_millis(n), true);
    s
}

/// The status of the synthetic node with a lock-up clutch, a converter and
/// a six-speed gearbox.
pub(super) fn shift_status(pid: u32, frame_index: u64) -> StatusSample {
    StatusSample {
        n_clutches: 3,
        has_converter: 1,
        gear_count: 6,
        clutch_names: fixed_names(["lockup", GEAR_SLOT, ONCOMING_SLOT]),
        ..status(pid, frame_index)
    }
}

/// Frame `k` of the synthetic node shifting 2→3: waiting 0.6–0.65 s,
/// torque phase to 0.7 s, inertia phase to 1.0 s (2nd's clutch slipping at
/// −10 rad/s, 3rd's at +20 rad/s), in 3rd after; the lock-up clutch stuck
/// and the converter at a speed ratio of 0.998 throughout.
pub(super) fn shift_frame(k: u64) -> FrameSample {
    let mut f = frame(k);
    let t = f.sim_time_s;
    f.n_clutches = 3;
    f.converter_speed_ratio = 0.998;
    f.converter_pump_nm = -2.0;
    f.converter_turbine_nm = 2.1;
    f.clutch_state[0] = CLUTCH_STUCK;
    f.clutch_torque_nm[0] = 150.0;
    f.clutch_capacity_nm[0] = 1000.0;
    let (gear, requested, phase) = match t {
        t if t < 0.6 => (2, 2, 0),
        t if t < 0.65 => (2, 3, 1),
        t if t < 0.7 => (2, 3, 2),
        t if t < 1.0 => (2, 3, 3),
        _ => (3, 3, 0),
    };
    f.gear = gear;
    f.requested_gear = requested;
    f.shift_phase = phase;
    if phase == 3 {
        f.clutch_state[1] = CLUTCH_SLIP_BACKWARD;
        f.clutch_slip_rad_s[1] = -10.0;
        f.clutch_state[2] = CLUTCH_SLIP_FORWARD;
        f.clutch_slip_rad_s[2] = 20.0;
    } else {
        f.clutch_state[1] = CLUTCH_STUCK;
        f.clutch_state[2] = if phase == 0 {
            CLUTCH_NONE
        } else {
            CLUTCH_SLIP_FORWARD
        };
    }
    f
}

/// A state after `seconds` of the synthetic shifting run.
pub(super) fn run_shift_for(seconds: f64, t0: Instant) -> WatchState {
    run_of(seconds, t0, shift_status, shift_frame)
}
