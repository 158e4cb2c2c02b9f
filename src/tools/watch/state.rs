//! The model of the view: every received sample folded into one value.
//!
//! Samples enter through [`WatchState::fold`] (a frame, a clunk event or a
//! status, with the instant it was received) and the clock through
//! [`WatchState::tick`]; what leaves is read through the state's methods —
//! speeds and history, mesh views, the clutches and the gear, the clunk
//! list, presence and health — by the drawing and the text snapshot.
//! Nothing here draws or touches a terminal.

use std::collections::VecDeque;
use std::f64::consts::TAU;
use std::time::{Duration, Instant};

use super::{HISTORY_DT_S, HISTORY_S, MAX_CLUNKS, RESTART_NOTICE, STALE_AFTER, WARN_FOR};
use crate::telemetry::payload::{
    fault_name, text_of, ClunkSample, FrameSample, StatusSample, CLUTCH_NONE, CONTACT_GAP,
    FAULT_NONE, MAX_CLUTCHES, MAX_COORDS, MAX_MESHES,
};
use crate::telemetry::subscriber::{Received, StreamCount};

/// rad/s to rpm.
pub fn rpm(omega_rad_s: f64) -> f64 {
    omega_rad_s * 60.0 / TAU
}

/// What the watch knows about the node's presence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Link {
    /// Nothing received yet.
    NoNode,
    /// Samples arriving.
    Live,
    /// Samples arrived once but stopped (or the node left the service).
    Stopped,
    /// Samples arriving from a node that restarted a moment ago.
    Restarted,
}

/// The health the header shows, worst first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Health {
    /// The node is gone, faulted, or not there.
    Bad(String),
    /// Running, but something went up recently (overruns, lost frames, …).
    Warn(String),
    /// Running cleanly.
    Good,
}

/// One point of history (every [`HISTORY_DT_S`] of simulated time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistPoint {
    /// Simulated time, s.
    pub t_s: f64,
    /// Speed of every coordinate, rpm.
    pub rpm: [f64; MAX_COORDS],
    /// Relative displacement of each mesh, mm.
    pub x_mm: [f64; MAX_MESHES],
}

/// What the watch knows of one mesh.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MeshView {
    /// Contact state code (gap, drive, coast).
    pub contact: u8,
    /// Simulated time the current contact state began, s.
    pub since_t_s: f64,
    /// The state was already on when this watch's first frame came, so it
    /// began at or before [`MeshView::since_t_s`].
    pub since_before_watch: bool,
    /// Relative displacement, mm.
    pub x_mm: f64,
    /// Relative velocity, m/s.
    pub v_m_s: f64,
    /// Largest |x| seen in the gap, mm: half the lash is at least this.
    pub max_gap_mm: f64,
    /// Smallest |x| seen on a flank, mm: half the lash is at most this
    /// (the solver puts a flank at |x| ≥ lash/2), so it is the edge the lash
    /// bar is drawn to. The config is not needed to watch a node.
    pub min_contact_mm: Option<f64>,
    /// Clunk events of this mesh.
    pub clunks: u64,
}

impl MeshView {
    /// Half the lash as seen so far, mm (the smallest flank position).
    pub fn half_lash_mm(&self) -> Option<f64> {
        self.min_contact_mm
    }
    /// Where the teeth are in the lash: −1 on the coast flank, +1 on the drive flank.
    pub fn lash_position(&self) -> Option<f64> {
        self.half_lash_mm()
            .filter(|h| *h > 0.0)
            .map(|h| (self.x_mm / h).clamp(-1.0, 1.0))
    }
}

/// One clutch as the watch shows it (from the newest frame).
#[derive(Debug, Clone, PartialEq)]
pub struct ClutchView {
    /// The clutch element's name, or `gear N clutch` for the gearbox's slots
    /// (a person wants the gear, not the slot).
    pub label: String,
    /// State code (`CLUTCH_STUCK`, `CLUTCH_SLIP_FORWARD`, `CLUTCH_SLIP_BACKWARD`).
    pub state: u8,
    /// Slip speed, rpm.
    pub slip_rpm: f64,
}

/// The gear and the shift under way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GearView {
    /// Gear engaged (the off-going one during a shift).
    pub gear: u8,
    /// Gear requested (the on-coming one during a shift).
    pub requested: u8,
    /// Shift phase code (0 none, 1 waiting, 2 torque phase, 3 inertia phase).
    pub phase: u8,
}

/// What the watch shows of the clutches, the torque converter and the gear.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DriveView {
    /// The gear, with a gearbox.
    pub gear: Option<GearView>,
    /// The converter's speed ratio (turbine over pump), with a converter.
    pub converter_speed_ratio: Option<f64>,
    /// The clutches, elements first; the on-coming gear's only during a shift.
    pub clutches: Vec<ClutchView>,
}

/// A clunk event in the list, with the run (restarts before it) it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClunkRow {
    /// Node restarts seen before this event arrived.
    pub run: u64,
    /// The event.
    pub sample: ClunkSample,
}

/// The model of the view: every received sample folded in, nothing drawn.
#[derive(Debug, Clone)]
pub struct WatchState {
    instance: String,
    status: Option<StatusSample>,
    frame: Option<FrameSample>,
    history: VecDeque<HistPoint>,
    meshes: [MeshView; MAX_MESHES],
    clunks: VecDeque<ClunkRow>,
    frames: StreamCount,
    clunk_stream: StreamCount,
    restarts: u64,
    // A restart seen in one stream is the same restart when the other stream
    // shows it next (a new pid in the status, the frame index going back):
    // these say which stream still has to catch up, so it is counted once.
    frames_catch_up: bool,
    pid_catch_up: bool,
    last_seen: Option<Instant>,
    restarted_at: Option<Instant>,
    warning: Option<(Instant, &'static str)>,
    worst_wake_us: f64,
    worst_compute_us: f64,
    present: bool,
    link: Link,
    silent_for: Option<Duration>,
    now: Option<Instant>,
    scroll: usize,
}

impl WatchState {
    /// An empty state for `instance`.
    pub fn new(instance: &str) -> Self {
        Self {
            instance: instance.to_owned(),
            status: None,
            frame: None,
            history: VecDeque::with_capacity((HISTORY_S / HISTORY_DT_S) as usize + 2),
            meshes: [MeshView::default(); MAX_MESHES],
            clunks: VecDeque::with_capacity(MAX_CLUNKS),
            frames: StreamCount::default(),
            clunk_stream: StreamCount::default(),
            restarts: 0,
            frames_catch_up: false,
            pid_catch_up: false,
            last_seen: None,
            restarted_at: None,
            warning: None,
            worst_wake_us: 0.0,
            worst_compute_us: 0.0,
            present: false,
            link: Link::NoNode,
            silent_for: None,
            now: None,
            scroll: 0,
        }
    }

    /// Folds one received sample, received at `now`.
    pub fn fold(&mut self, r: Received<'_>, now: Instant) {
        match r {
            Received::Frame(f) => self.fold_frame(f, now),
            Received::Clunk(c) => self.fold_clunk(c, now),
            Received::Status(s) => self.fold_status(s, now),
            // The watch does not subscribe to step blocks: frames are enough
            // for a person's eye.
            Received::Steps(_) => {}
        }
    }

    fn warn(&mut self, now: Instant, what: &'static str) {
        self.warning = Some((now, what));
    }

    fn restart(&mut self, now: Instant) {
        self.restarts += 1;
        self.restarted_at = Some(now);
        // The old run's curves would be drawn against a clock that went back.
        self.history.clear();
        for m in &mut self.meshes {
            *m = MeshView {
                clunks: m.clunks,
                ..MeshView::default()
            };
        }
        self.worst_wake_us = 0.0;
        self.worst_compute_us = 0.0;
        self.frame = None;
    }

    /// Folds a frame.
    pub fn fold_frame(&mut self, f: &FrameSample, now: Instant) {
        if let Some(prev) = &self.frame {
            if f.frame_index < prev.frame_index {
                if self.frames_catch_up {
                    self.frames_catch_up = false;
                } else {
                    self.restart(now);
                    self.pid_catch_up = true;
                }
            }
        } else if self.frames_catch_up {
            // The first frame after a restart seen in the status.
            self.frames_catch_up = false;
        }
        if self.frames.see(f.frame_index) > 0 {
            self.warn(now, "watch lost frames");
        }
        let t = f.sim_time_s;
        let n_meshes = usize::from(f.n_meshes).min(MAX_MESHES);
        let first = self.frame.is_none();
        for (i, m) in self.meshes.iter_mut().enumerate().take(n_meshes) {
            let contact = f.mesh_contact[i];
            if first || contact != m.contact {
                m.since_t_s = t;
                m.since_before_watch = first;
            }
            m.contact = contact;
            m.x_mm = f.mesh_x_rel_m[i] * 1e3;
            m.v_m_s = f.mesh_v_rel_m_s[i];
            let ax = m.x_mm.abs();
            if contact == CONTACT_GAP {
                m.max_gap_mm = m.max_gap_mm.max(ax);
            } else {
                m.min_contact_mm = Some(m.min_contact_mm.map_or(ax, |v| v.min(ax)));
            }
        }
        if self
            .history
            .back()
            .is_none_or(|p| t >= p.t_s + HISTORY_DT_S * (1.0 - 1e-6))
        {
            let mut p = HistPoint {
                t_s: t,
                rpm: [0.0; MAX_COORDS],
                x_mm: [0.0; MAX_MESHES],
            };
            for (o, w) in p.rpm.iter_mut().zip(&f.omega_rad_s) {
                *o = rpm(*w);
            }
            for (o, x) in p.x_mm.iter_mut().zip(&f.mesh_x_rel_m) {
                *o = x * 1e3;
            }
            self.history.push_back(p);
            while self.history.front().is_some_and(|p| p.t_s < t - HISTORY_S) {
                self.history.pop_front();
            }
        }
        self.worst_wake_us = self.worst_wake_us.max(f.wake_latency_us);
        self.worst_compute_us = self.worst_compute_us.max(f.compute_us);
        self.frame = Some(*f);
        self.last_seen = Some(now);
    }

    /// Folds a clunk event.
    pub fn fold_clunk(&mut self, c: &ClunkSample, now: Instant) {
        if self.clunk_stream.see(u64::from(c.index)) > 0 {
            self.warn(now, "watch lost clunk events");
        }
        if let Some(m) = self.meshes.get_mut(usize::from(c.mesh)) {
            m.clunks += 1;
        }
        if self.clunks.len() == MAX_CLUNKS {
            self.clunks.pop_front();
        }
        self.clunks.push_back(ClunkRow {
            run: self.restarts,
            sample: *c,
        });
        // A person who scrolled back keeps looking at the same rows.
        if self.scroll > 0 {
            self.scroll = (self.scroll + 1).min(self.clunks.len().saturating_sub(1));
        }
    }

    /// Folds a status sample.
    pub fn fold_status(&mut self, s: &StatusSample, now: Instant) {
        if let Some(prev) = self.status {
            if s.pid != prev.pid || s.frame_index < prev.frame_index {
                if self.pid_catch_up {
                    self.pid_catch_up = false;
                } else {
                    // Frames of the old run were seen: the frame index
                    // will go back too, and that is this same restart.
                    self.frames_catch_up = self.frames.received > 0;
                    self.restart(now);
                }
            } else {
                let went_up = |a: u64, b: u64| a > b;
                if went_up(s.overruns, prev.overruns) {
                    self.warn(now, "deadline overruns");
                }
                if went_up(s.skipped_frames, prev.skipped_frames) {
                    self.warn(now, "frames skipped");
                }
                if went_up(s.telemetry_dropped, prev.telemetry_dropped)
                    || went_up(s.outbox_dropped, prev.outbox_dropped)
                {
                    self.warn(now, "node dropped samples");
                }
                if went_up(s.commands_rejected, prev.commands_rejected) {
                    self.warn(now, "commands rejected");
                }
                if went_up(
                    s.bus_tx_errors + s.bus_error_frames + s.bus_tx_queue_full + s.bus_rx_dropped,
                    prev.bus_tx_errors
                        + prev.bus_error_frames
                        + prev.bus_tx_queue_full
                        + prev.bus_rx_dropped,
                ) || went_up(s.bus_interface_down, prev.bus_interface_down)
                {
                    self.warn(now, "bus errors");
                }
            }
        } else {
            self.pid_catch_up = false;
        }
        self.status = Some(*s);
        self.last_seen = Some(now);
    }

    /// Brings the presence up to `now`; `present` is whether a node is
    /// connected to the instance's services at all.
    pub fn tick(&mut self, now: Instant, present: bool) {
        self.now = Some(now);
        self.present = present;
        self.silent_for = self.last_seen.map(|t| now.saturating_duration_since(t));
        self.link = match self.silent_for {
            None => Link::NoNode,
            Some(d) if d > STALE_AFTER || !present => Link::Stopped,
            Some(_) => match self.restarted_at {
                Some(t) if now.saturating_duration_since(t) < RESTART_NOTICE => Link::Restarted,
                _ => Link::Live,
            },
        };
    }

    /// The instance watched.
    pub fn instance(&self) -> &str {
        &self.instance
    }
    /// The newest status, if any arrived.
    pub fn status(&self) -> Option<&StatusSample> {
        self.status.as_ref()
    }
    /// The newest frame of the current run, if any arrived.
    pub fn frame(&self) -> Option<&FrameSample> {
        self.frame.as_ref()
    }
    /// Presence as of the last [`WatchState::tick`].
    pub fn link(&self) -> Link {
        self.link
    }
    /// Time since the last sample, as of the last tick.
    pub fn silent_for(&self) -> Option<Duration> {
        self.silent_for
    }
    /// Node restarts seen.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }
    /// Frames received and lost (gaps in the frame index) by this watch.
    pub fn frame_count(&self) -> StreamCount {
        self.frames
    }
    /// Clunk events received and lost by this watch.
    pub fn clunk_count(&self) -> StreamCount {
        self.clunk_stream
    }
    /// The history, oldest first, at most [`HISTORY_S`] long.
    pub fn history(&self) -> &VecDeque<HistPoint> {
        &self.history
    }
    /// The clunk events kept, oldest first.
    pub fn clunks(&self) -> &VecDeque<ClunkRow> {
        &self.clunks
    }
    /// Largest wake-up latency and compute time of one frame seen in this run, µs.
    pub fn worst_us(&self) -> (f64, f64) {
        (self.worst_wake_us, self.worst_compute_us)
    }
    /// Clunk rows hidden above the list's top (0: following the newest).
    pub fn scroll(&self) -> usize {
        self.scroll
    }
    /// Scrolls the clunk list back (positive) or forward (negative).
    pub fn scroll_by(&mut self, rows: isize) {
        let max = self.clunks.len().saturating_sub(1);
        self.scroll = self.scroll.saturating_add_signed(rows).min(max);
    }
    /// Follows the newest clunk event again.
    pub fn follow(&mut self) {
        self.scroll = 0;
    }

    /// Coordinates in use, with their names (from the status, else numbered).
    pub fn coordinates(&self) -> Vec<String> {
        let n = self
            .frame
            .map(|f| usize::from(f.n_coords))
            .or(self.status.map(|s| usize::from(s.n_coords)))
            .unwrap_or(0)
            .min(MAX_COORDS);
        (0..n)
            .map(|i| match &self.status {
                Some(s) if i < usize::from(s.n_coords) => text_of(&s.coord_names[i]),
                _ => format!("coord {i}"),
            })
            .collect()
    }

    /// Meshes in use, with their names.
    pub fn mesh_names(&self) -> Vec<String> {
        let n = self
            .frame
            .map(|f| usize::from(f.n_meshes))
            .or(self.status.map(|s| usize::from(s.n_meshes)))
            .unwrap_or(0)
            .min(MAX_MESHES);
        (0..n).map(|i| self.mesh_name(i)).collect()
    }

    /// The name of mesh `i` (from the status, else numbered).
    pub(super) fn mesh_name(&self, i: usize) -> String {
        match &self.status {
            Some(s) if i < usize::from(s.n_meshes) && i < MAX_MESHES => text_of(&s.mesh_names[i]),
            _ => format!("mesh {i}"),
        }
    }

    /// What is known of mesh `i`.
    pub fn mesh(&self, i: usize) -> Option<&MeshView> {
        self.meshes.get(i)
    }

    /// What is known of every mesh slot, in use or not.
    pub(super) fn meshes(&self) -> &[MeshView] {
        &self.meshes
    }

    /// The clutches, the converter and the gear of the newest frame; `None`
    /// without a frame, or for a model that has none of them.
    pub fn drive(&self) -> Option<DriveView> {
        let f = self.frame.as_ref()?;
        let st = self.status.as_ref();
        let n = usize::from(f.n_clutches).min(MAX_CLUTCHES);
        // Without a status yet: a gearbox's gear is never 0.
        let gearbox = st.map_or(f.gear > 0, |s| s.has_gearbox());
        let converter = st.is_some_and(|s| s.has_converter());
        // With a gearbox, its two slots come after the clutch elements'.
        let n_element = if gearbox { n.saturating_sub(2) } else { n };
        let clutches = (0..n)
            .filter(|&k| f.clutch_state[k] != CLUTCH_NONE)
            .map(|k| {
                let label = if k >= n_element {
                    let gear = if k == n_element {
                        f.gear
                    } else {
                        f.requested_gear
                    };
                    format!("gear {gear} clutch")
                } else {
                    match st {
                        Some(s) if k < usize::from(s.n_clutches) => text_of(&s.clutch_names[k]),
                        _ => format!("clutch {k}"),
                    }
                };
                ClutchView {
                    label,
                    state: f.clutch_state[k],
                    slip_rpm: rpm(f.clutch_slip_rad_s[k]),
                }
            })
            .collect();
        let view = DriveView {
            gear: gearbox.then_some(GearView {
                gear: f.gear,
                requested: f.requested_gear,
                phase: f.shift_phase,
            }),
            converter_speed_ratio: converter.then_some(f.converter_speed_ratio),
            clutches,
        };
        (view.gear.is_some() || view.converter_speed_ratio.is_some() || !view.clutches.is_empty())
            .then_some(view)
    }

    /// The two coordinates charted: the turbine (engine side) and the wheel
    /// (road side) show the shuffle best; by name, else the first and last.
    pub fn chart_coords(&self) -> Vec<usize> {
        let names = self.coordinates();
        if names.is_empty() {
            return Vec::new();
        }
        let find = |key: &str, fallback: usize| {
            names
                .iter()
                .position(|n| n.to_lowercase().contains(key))
                .unwrap_or(fallback)
        };
        let a = find("turbine", 0);
        let b = find("wheel", names.len() - 1);
        if a == b {
            vec![a]
        } else {
            vec![a, b]
        }
    }

    /// Lowest and highest rpm of coordinate `i` over the history and the
    /// newest frame (which the decimated history may not hold yet).
    pub fn rpm_range(&self, i: usize) -> Option<(f64, f64)> {
        let newest = self.frame.map(|f| rpm(f.omega_rad_s[i]));
        range(self.history.iter().map(|p| p.rpm[i]).chain(newest))
    }

    /// The health the header shows.
    pub fn health(&self) -> Health {
        match self.link {
            Link::NoNode => return Health::Bad("no node".into()),
            Link::Stopped => return Health::Bad("node stopped".into()),
            _ => {}
        }
        let (state, fault) = match (&self.frame, &self.status) {
            (Some(f), _) => (f.node_state, f.fault),
            (None, Some(s)) => (s.node_state, s.fault),
            (None, None) => (0, FAULT_NONE),
        };
        if fault != FAULT_NONE || state == 3 {
            return Health::Bad(format!("fault: {}", fault_name(fault)));
        }
        if state == 2 {
            return Health::Warn("command timeout".into());
        }
        if self.link == Link::Restarted {
            return Health::Warn("node restarted".into());
        }
        if let (Some((at, what)), Some(now)) = (self.warning, self.now) {
            if now.saturating_duration_since(at) < WARN_FOR {
                return Health::Warn(what.into());
            }
        }
        Health::Good
    }

    /// The node state code in force (newest frame, else status).
    pub fn node_state(&self) -> Option<u8> {
        self.frame
            .map(|f| f.node_state)
            .or(self.status.map(|s| s.node_state))
    }
}

/// Lowest and highest of `values`; `None` without any.
pub(super) fn range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{clunk, frame, run_for, run_shift_for, status, MESHES, NAMES};
    use super::super::headline;
    use super::*;
    use crate::telemetry::payload::CONTACT_DRIVE;

    #[test]
    fn speeds_are_folded_in_rpm_with_the_status_names() {
        let t0 = Instant::now();
        let s = run_for(1.0, t0);
        assert_eq!(s.coordinates(), NAMES);
        assert_eq!(s.mesh_names(), MESHES);
        let f = s.frame().unwrap();
        assert_eq!(f.frame_index, 999);
        assert!((rpm(f.omega_rad_s[3]) * 5.0 - rpm(f.omega_rad_s[0])).abs() < 1e-9);
        let (lo, hi) = s.rpm_range(0).unwrap();
        // 1 % shuffle around 2000 rpm: the range brackets it.
        assert!(
            lo < 1985.0 && hi > 2015.0 && lo > 1970.0 && hi < 2030.0,
            "{lo} {hi}"
        );
        assert_eq!(s.chart_coords(), vec![0, 3]);
        assert_eq!(s.link(), Link::Live);
        assert_eq!(s.health(), Health::Good);
    }

    #[test]
    fn the_drive_view_follows_the_gear_the_shift_and_the_clutches() {
        use crate::telemetry::payload::{CLUTCH_SLIP_BACKWARD, CLUTCH_SLIP_FORWARD, CLUTCH_STUCK};
        let t0 = Instant::now();
        // The paper car has no clutch, converter or gearbox: nothing to show.
        assert_eq!(run_for(0.5, t0).drive(), None);
        // In 2nd before the shift: the lock-up and 2nd's clutch, both stuck.
        let d = run_shift_for(0.5, t0).drive().unwrap();
        assert_eq!(
            d.gear,
            Some(GearView {
                gear: 2,
                requested: 2,
                phase: 0
            })
        );
        assert_eq!(d.converter_speed_ratio, Some(0.998));
        let labels: Vec<&str> = d.clutches.iter().map(|c| c.label.as_str()).collect();
        assert_eq!(labels, ["lockup", "gear 2 clutch"]);
        assert!(d.clutches.iter().all(|c| c.state == CLUTCH_STUCK));
        // In the inertia phase: 3rd's clutch slips, and shows up.
        let d = run_shift_for(0.85, t0).drive().unwrap();
        assert_eq!(
            d.gear,
            Some(GearView {
                gear: 2,
                requested: 3,
                phase: 3
            })
        );
        let labels: Vec<&str> = d.clutches.iter().map(|c| c.label.as_str()).collect();
        assert_eq!(labels, ["lockup", "gear 2 clutch", "gear 3 clutch"]);
        assert_eq!(d.clutches[1].state, CLUTCH_SLIP_BACKWARD);
        assert_eq!(d.clutches[2].state, CLUTCH_SLIP_FORWARD);
        assert!((d.clutches[2].slip_rpm - rpm(20.0)).abs() < 1e-9);
        // After it: 3rd, and the on-coming slot empty again.
        let d = run_shift_for(1.5, t0).drive().unwrap();
        assert_eq!(d.gear.map(|g| (g.gear, g.phase)), Some((3, 0)));
        assert_eq!(d.clutches.len(), 2);
        assert_eq!(d.clutches[1].label, "gear 3 clutch");
    }

    #[test]
    fn the_speed_range_includes_the_newest_frame() {
        // A rising speed: the history keeps frames 0 and 10 only, the newest
        // (15) is the fastest, and a snapshot prints it within its range.
        let mut s = WatchState::new("x");
        let t0 = Instant::now();
        for k in 0..=15 {
            let mut f = frame(k);
            f.omega_rad_s[0] = k as f64;
            s.fold_frame(&f, t0);
        }
        assert_eq!(s.history().len(), 2);
        assert_eq!(s.rpm_range(0), Some((0.0, rpm(15.0))));
    }

    #[test]
    fn history_keeps_the_last_seconds_at_its_own_rate() {
        let s = run_for(8.0, Instant::now());
        let h = s.history();
        let span = h.back().unwrap().t_s - h.front().unwrap().t_s;
        assert!(
            span <= HISTORY_S && span > HISTORY_S - 2.0 * HISTORY_DT_S,
            "{span}"
        );
        // One point per 10 ms of 1 ms frames.
        assert!(
            (h.len() as f64 - HISTORY_S / HISTORY_DT_S).abs() <= 2.0,
            "{}",
            h.len()
        );
        assert!(h.iter().zip(h.iter().skip(1)).all(|(a, b)| b.t_s > a.t_s));
    }

    #[test]
    fn mesh_states_and_lash_edges_follow_the_frames() {
        let s = run_for(2.0, Instant::now());
        // Mesh 0 has been through the drive flank (0.5 s at 0.5 Hz: x peaks
        // at 0.6 mm), so the edge is bracketed by what was seen.
        let m0 = s.mesh(0).unwrap();
        let h = m0.half_lash_mm().unwrap();
        assert!(
            m0.max_gap_mm < 0.5 && m0.max_gap_mm > 0.49,
            "{}",
            m0.max_gap_mm
        );
        assert!((0.5..0.502).contains(&h), "{h}");
        // At t = 1.999 s, x = 0.6 sin(2π·0.5·1.999) is just below zero: in the gap.
        assert_eq!(m0.contact, CONTACT_GAP);
        let p = m0.lash_position().unwrap();
        assert!(p.abs() < 0.05, "{p}");
        // The gap began when the coast flank was left, at t = 2 − asin(5/6)/π s.
        let left_coast = 2.0 - (0.5_f64 / 0.6).asin() / std::f64::consts::PI;
        assert!((m0.since_t_s - left_coast).abs() < 2e-3, "{}", m0.since_t_s);
        let m1 = s.mesh(1).unwrap();
        assert!(!m0.since_before_watch, "seen entering the gap");
        assert_eq!(m1.contact, CONTACT_DRIVE);
        assert_eq!(m1.since_t_s, 0.0);
        // On the drive flank since the first frame seen: maybe longer.
        assert!(m1.since_before_watch);
        assert_eq!(m1.lash_position(), Some(1.0));
    }

    #[test]
    fn gaps_in_the_frame_index_are_lost_frames_and_a_warning() {
        let t0 = Instant::now();
        let mut s = run_for(0.5, t0);
        let now = t0 + Duration::from_millis(600);
        s.fold_frame(&frame(520), now);
        s.tick(now, true);
        assert_eq!(s.frame_count().lost, 20);
        assert_eq!(s.health(), Health::Warn("watch lost frames".into()));
        // The warning fades once nothing more is lost.
        s.tick(now + WARN_FOR + Duration::from_millis(1), true);
        // ...but by then the node is silent, so it is stopped, not healthy.
        assert_eq!(s.link(), Link::Stopped);
    }

    #[test]
    fn counters_that_go_up_in_the_status_warn() {
        let t0 = Instant::now();
        let mut s = run_for(0.5, t0);
        let mut st = status(42, 500);
        st.overruns = 3;
        let now = t0 + Duration::from_millis(500);
        s.fold_status(&st, now);
        s.tick(now, true);
        assert_eq!(s.health(), Health::Warn("deadline overruns".into()));
        st.fault = crate::telemetry::payload::FAULT_NON_FINITE;
        st.node_state = 3;
        s.fold_status(&st, now);
        s.frame = None; // the status alone says fault
        assert_eq!(s.health(), Health::Bad("fault: non_finite_state".into()));
    }

    #[test]
    fn silence_and_absence_mean_stopped_and_nothing_means_no_node() {
        let t0 = Instant::now();
        let mut s = WatchState::new("x");
        s.tick(t0, false);
        assert_eq!(s.link(), Link::NoNode);
        assert_eq!(s.health(), Health::Bad("no node".into()));
        s.fold_status(&status(1, 0), t0);
        s.tick(t0 + Duration::from_millis(100), true);
        assert_eq!(s.link(), Link::Live);
        s.tick(t0 + Duration::from_millis(100), false);
        assert_eq!(s.link(), Link::Stopped);
        s.tick(t0 + STALE_AFTER + Duration::from_millis(1), true);
        assert_eq!(s.link(), Link::Stopped);
        assert_eq!(headline(&s), "NODE STOPPED");
    }

    #[test]
    fn a_restart_is_counted_once_whichever_stream_shows_it_first() {
        let t0 = Instant::now();
        // Status first (new pid), then frames from 0 again.
        let mut s = run_for(1.0, t0);
        let now = t0 + Duration::from_millis(1500);
        s.fold_status(&status(43, 0), now);
        s.fold_frame(&frame(0), now);
        s.fold_frame(&frame(1), now);
        s.fold_status(&status(43, 100), now);
        s.tick(now, true);
        assert_eq!(s.restarts(), 1);
        assert_eq!(s.link(), Link::Restarted);
        assert_eq!(s.history().len(), 1);
        assert_eq!(s.frame_count().lost, 0);
        assert!(headline(&s).starts_with("NODE RESTARTED"));
        s.tick(now + RESTART_NOTICE, true);
        assert_eq!(s.link(), Link::Stopped, "silent since `now`");

        // Frames first, then the new pid.
        let mut s = run_for(1.0, t0);
        s.fold_frame(&frame(0), now);
        s.fold_status(&status(43, 10), now);
        s.fold_status(&status(43, 110), now);
        s.tick(now, true);
        assert_eq!(s.restarts(), 1);
        // A second, real restart still counts.
        s.fold_status(&status(44, 0), now);
        assert_eq!(s.restarts(), 2);
    }

    #[test]
    fn clunks_are_listed_newest_last_capped_and_counted_per_mesh() {
        let t0 = Instant::now();
        let mut s = run_for(0.1, t0);
        for i in 0..(MAX_CLUNKS as u32 + 10) {
            s.fold_clunk(&clunk(i, (i % 2) as u8, f64::from(i) * 0.01), t0);
        }
        assert_eq!(s.clunks().len(), MAX_CLUNKS);
        assert_eq!(
            s.clunks().back().unwrap().sample.index,
            MAX_CLUNKS as u32 + 9
        );
        assert_eq!(s.clunks().front().unwrap().sample.index, 10);
        assert_eq!(s.mesh(0).unwrap().clunks, (MAX_CLUNKS as u64 + 10) / 2);
        assert_eq!(s.clunk_count().lost, 0);
        s.scroll_by(3);
        assert_eq!(s.scroll(), 3);
        // A new event keeps the rows in view where they were.
        s.fold_clunk(&clunk(MAX_CLUNKS as u32 + 12, 0, 9.0), t0);
        assert_eq!(s.scroll(), 4);
        assert_eq!(s.clunk_count().lost, 2);
        s.scroll_by(-100);
        assert_eq!(s.scroll(), 0);
        s.scroll_by(10_000);
        assert_eq!(s.scroll(), MAX_CLUNKS - 1);
        s.follow();
        assert_eq!(s.scroll(), 0);
    }
}
