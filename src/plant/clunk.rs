//! Clunk events: bursts of raw gear impacts merged into one event each.
//!
//! Each impact is followed by a burst of elastic rebounds (tens of contact
//! re-entries well under 1 ms apart, `docs/paper.md`), because modal damping is all
//! the contact has; counted raw, one clunk looks like dozens. The detector
//! therefore merges the raw impacts of the stepper ([`crate::plant::solver::RawImpact`])
//! into **clunk events**:
//!
//! - an impact slower than `velocity_threshold_m_s` is not a clunk and is dropped
//!   (it is still in the raw count);
//! - an impact on a mesh and flank with an open event, within `merge_window_s` of
//!   that event's latest impact, is a rebound of it;
//! - otherwise it opens a new event, which takes its time, flank, kind
//!   (single-sided: the teeth hit the flank they left; double-sided: they crossed
//!   the whole lash) and velocity;
//! - an event closes once `merge_window_s` passes without a rebound.
//!
//! **Severity** is the kinetic energy of the relative tooth motion at the first
//! impact, `½ m_red v²` in joules, with `1/m_red = r₁²/I₁ + r₂²/I₂` the reduced
//! mass of the two gears along the line of action: the energy the flank must
//! absorb, which grows with the square of the velocity and weighs a light
//! pinion less than a heavy ring gear.
//!
//! Each event carries the manoeuvre (tip-in, tip-out, shift) it belongs to,
//! as its caller sets it ([`ClunkDetector::set_manoeuvre`]).
//!
//! The detector is allocation-free: it holds one open-event slot per mesh and
//! flank, and hands opened and closed events to a callback, so the real-time
//! loop can send a CAN frame at the first impact and the offline run can write
//! the finished event.

use crate::plant::manoeuvre::Manoeuvre;
use crate::plant::model::Model;
use crate::plant::solver::{Contact, StepReport, MAX_MESHES};

/// Thresholds of the clunk detector.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClunkSettings {
    /// Impacts on one mesh and flank within this time of the burst's latest impact merge, s.
    /// Default 20 ms: longer than any rebound burst of this model, shorter than the 200 ms shuffle period.
    pub merge_window_s: f64,
    /// Impacts slower than this are dropped, m/s. Default 0.01 m/s.
    pub velocity_threshold_m_s: f64,
    /// How far, N·m, the driver's demand must move from its last extreme
    /// before the node starts a new manoeuvre (the online rule of
    /// [`crate::plant::manoeuvre::ManoeuvreTracker`]). Default 2 N·m: above a
    /// throttle signal's quantisation noise, far below any tip-in.
    pub manoeuvre_threshold_nm: f64,
}

impl Default for ClunkSettings {
    fn default() -> Self {
        Self {
            merge_window_s: 0.020,
            velocity_threshold_m_s: 0.01,
            manoeuvre_threshold_nm: 2.0,
        }
    }
}

/// Single- or double-sided impact.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sided {
    /// The teeth left a flank and hit the same flank again.
    Single,
    /// The teeth crossed the whole lash and hit the opposite flank.
    Double,
}

impl Sided {
    /// `single` or `double`.
    pub fn name(self) -> &'static str {
        match self {
            Sided::Single => "single",
            Sided::Double => "double",
        }
    }
}

/// One clunk event.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClunkEvent {
    /// Running number of the event (0, 1, …) over all meshes.
    pub index: u32,
    /// Mesh index.
    pub mesh: usize,
    /// Time of the first impact, s.
    pub t_s: f64,
    /// Flank hit.
    pub flank: Contact,
    /// Single- or double-sided.
    pub sided: Sided,
    /// Relative tooth velocity at the first impact, m/s.
    pub impact_velocity_m_s: f64,
    /// Rebounds merged into the event (impacts after the first).
    pub rebounds: u32,
    /// Kinetic energy of the relative motion at the first impact, J.
    pub severity_j: f64,
    /// Time of the latest merged impact, s.
    pub last_impact_t_s: f64,
    /// The manoeuvre in force at the first impact.
    pub manoeuvre: Manoeuvre,
}

/// What the detector tells its callback.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClunkNotice {
    /// A new event at its first impact (rebounds still 0).
    Opened(ClunkEvent),
    /// An event whose burst is over, with its rebounds counted.
    Closed(ClunkEvent),
}

/// The burst-merging detector.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct ClunkDetector {
    settings: ClunkSettings,
    meshes: usize,
    reduced_mass_kg: [f64; MAX_MESHES],
    /// Open event per mesh, index 0 drive flank, 1 coast flank.
    open: [[Option<ClunkEvent>; 2]; MAX_MESHES],
    raw_impacts: [u64; MAX_MESHES],
    next_index: u32,
    manoeuvre: Manoeuvre,
}

impl ClunkDetector {
    /// A detector for the meshes of `model`.
    pub fn new(model: &Model, settings: ClunkSettings) -> Self {
        let p = &model.powertrain;
        let mut reduced_mass_kg = [0.0; MAX_MESHES];
        for (slot, m) in reduced_mass_kg.iter_mut().zip(&p.meshes) {
            *slot = m.reduced_mass_kg(&p.coordinates);
        }
        Self {
            settings,
            meshes: p.meshes.len().min(MAX_MESHES),
            reduced_mass_kg,
            open: [[None; 2]; MAX_MESHES],
            raw_impacts: [0; MAX_MESHES],
            next_index: 0,
            manoeuvre: Manoeuvre::default(),
        }
    }

    /// Feeds one step's report at time `t_now_s`; calls `notify` for every opened and closed event.
    pub fn process(
        &mut self,
        report: &StepReport,
        t_now_s: f64,
        mut notify: impl FnMut(ClunkNotice),
    ) {
        self.close_older_than(t_now_s, &mut notify);
        for imp in report.impacts.iter().take(self.meshes).flatten() {
            self.raw_impacts[imp.mesh] += 1;
            if imp.velocity_m_s < self.settings.velocity_threshold_m_s {
                continue;
            }
            let slot = &mut self.open[imp.mesh][flank_slot(imp.flank)];
            match slot {
                Some(ev) if imp.t_s - ev.last_impact_t_s <= self.settings.merge_window_s => {
                    ev.rebounds += 1;
                    ev.last_impact_t_s = imp.t_s;
                }
                _ => {
                    if let Some(done) = slot.take() {
                        notify(ClunkNotice::Closed(done));
                    }
                    let v = imp.velocity_m_s;
                    let ev = ClunkEvent {
                        index: self.next_index,
                        mesh: imp.mesh,
                        t_s: imp.t_s,
                        flank: imp.flank,
                        sided: if imp.left == imp.flank {
                            Sided::Single
                        } else {
                            Sided::Double
                        },
                        impact_velocity_m_s: v,
                        rebounds: 0,
                        severity_j: 0.5 * self.reduced_mass_kg[imp.mesh] * v * v,
                        last_impact_t_s: imp.t_s,
                        manoeuvre: self.manoeuvre,
                    };
                    self.next_index = self.next_index.wrapping_add(1);
                    *slot = Some(ev);
                    notify(ClunkNotice::Opened(ev));
                }
            }
        }
    }

    /// The latest impact of the open event that closes first, s (`None`
    /// when no event is open): until `t_now − it > merge_window_s`,
    /// [`ClunkDetector::process`] of a step without impacts changes nothing.
    pub fn oldest_open_impact_s(&self) -> Option<f64> {
        self.open[..self.meshes]
            .iter()
            .flatten()
            .flatten()
            .map(|ev| ev.last_impact_t_s)
            .reduce(f64::min)
    }

    /// The manoeuvre that events opened from now on belong to.
    pub fn set_manoeuvre(&mut self, manoeuvre: Manoeuvre) {
        self.manoeuvre = manoeuvre;
    }

    /// Closes every event whose window has passed at `t_now_s`.
    fn close_older_than(&mut self, t_now_s: f64, notify: &mut impl FnMut(ClunkNotice)) {
        for mesh in self.open.iter_mut().take(self.meshes) {
            for slot in mesh.iter_mut() {
                if slot
                    .is_some_and(|ev| t_now_s - ev.last_impact_t_s > self.settings.merge_window_s)
                {
                    if let Some(ev) = slot.take() {
                        notify(ClunkNotice::Closed(ev));
                    }
                }
            }
        }
    }

    /// Closes every open event (end of a run), oldest first.
    pub fn finish(&mut self, mut notify: impl FnMut(ClunkNotice)) {
        let mut open: [Option<ClunkEvent>; 2 * MAX_MESHES] = [None; 2 * MAX_MESHES];
        for (k, ev) in self
            .open
            .iter_mut()
            .flatten()
            .filter_map(Option::take)
            .enumerate()
        {
            open[k] = Some(ev);
        }
        open.sort_by(|a, b| match (a, b) {
            (Some(a), Some(b)) => a.index.cmp(&b.index),
            (Some(_), None) => std::cmp::Ordering::Less,
            (None, Some(_)) => std::cmp::Ordering::Greater,
            (None, None) => std::cmp::Ordering::Equal,
        });
        open.into_iter()
            .flatten()
            .for_each(|ev| notify(ClunkNotice::Closed(ev)));
    }

    /// Raw contact re-entries per mesh, including those below the velocity threshold.
    pub fn raw_impacts(&self) -> &[u64] {
        &self.raw_impacts[..self.meshes]
    }
}

fn flank_slot(flank: Contact) -> usize {
    usize::from(flank == Contact::Coast)
}
