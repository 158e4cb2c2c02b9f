//! Words and numbers as the view prints them, shared by the drawing and the
//! text snapshot so that both say the same thing the same way.
//!
//! Values of the state (contact codes, energies, displacements, clutches and
//! gears, the link and node state) enter; short strings and display-ready
//! numbers leave.

use super::state::{ClutchView, DriveView, GearView, Link, WatchState};
use crate::telemetry::payload::{
    clutch_state_name, shift_phase_name, state_name, CONTACT_COAST, CONTACT_DRIVE,
};

/// `v`, or +0 if it prints as zero with `decimals` (so that a mesh at rest
/// does not flicker between `+0.000` and `-0.000`).
pub(super) fn no_negative_zero(v: f64, decimals: i32) -> f64 {
    if v.abs() < 0.5 * 10f64.powi(-decimals) {
        0.0
    } else {
        v
    }
}

/// `drive`, `coast` or `gap`.
pub fn contact_name(code: u8) -> &'static str {
    match code {
        CONTACT_DRIVE => "drive",
        CONTACT_COAST => "coast",
        _ => "gap",
    }
}

/// An energy with a prefix a person reads at once (µJ, mJ, J).
pub fn fmt_energy(j: f64) -> String {
    let a = j.abs();
    if a >= 1.0 {
        format!("{j:.2} J")
    } else if a >= 1e-3 {
        format!("{:.2} mJ", j * 1e3)
    } else {
        format!("{:.1} µJ", j * 1e6)
    }
}

/// The headline of the link and node state, e.g. `RUNNING`, `NODE STOPPED`.
pub fn headline(s: &WatchState) -> String {
    match s.link() {
        Link::NoNode => "NO NODE".into(),
        Link::Stopped => "NODE STOPPED".into(),
        Link::Restarted => format!(
            "NODE RESTARTED · {}",
            state_name(s.node_state().unwrap_or(0)).to_uppercase()
        ),
        Link::Live => state_name(s.node_state().unwrap_or(0)).to_uppercase(),
    }
}

/// `gear 2`, or `gear 2 → 3, inertia phase` during a shift.
pub(super) fn gear_text(g: &GearView) -> String {
    if g.phase == 0 {
        format!("gear {}", g.gear)
    } else {
        format!(
            "gear {} → {}, {}",
            g.gear,
            g.requested,
            shift_phase_name(g.phase)
        )
    }
}

/// `converter speed ratio 0.998`.
pub(super) fn converter_text(speed_ratio: f64) -> String {
    format!("converter speed ratio {speed_ratio:.3}")
}

/// `stuck`, `slip+` or `slip-`.
pub(super) fn clutch_state_word(c: &ClutchView) -> &'static str {
    clutch_state_name(c.state)
}

/// The slip, e.g. `+120.5 rpm`.
pub(super) fn slip_text(c: &ClutchView) -> String {
    format!("{:+.1} rpm", no_negative_zero(c.slip_rpm, 1))
}

/// The drive on one line, as the snapshot prints it: `gear 2 → 3, inertia
/// phase · converter speed ratio 0.998 · lockup stuck +0.0 rpm, gear 2
/// clutch slip- -95.5 rpm, …`.
pub fn drive_text(d: &DriveView) -> String {
    let mut parts = Vec::new();
    if let Some(g) = &d.gear {
        parts.push(gear_text(g));
    }
    if let Some(sr) = d.converter_speed_ratio {
        parts.push(converter_text(sr));
    }
    if !d.clutches.is_empty() {
        let clutches: Vec<String> = d
            .clutches
            .iter()
            .map(|c| format!("{} {} {}", c.label, clutch_state_word(c), slip_text(c)))
            .collect();
        parts.push(format!("clutches {}", clutches.join(", ")));
    }
    parts.join(" · ")
}
