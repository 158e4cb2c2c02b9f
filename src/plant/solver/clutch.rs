//! Stick/slip states of a friction clutch and the transitions found between steps.
//!
//! The stepper treats a clutch as one more row beside the meshes (see the
//! module docs of [`crate::plant::solver`]): a spring with a rest angle while
//! stuck, its capacity against the slip while slipping. This module holds the
//! public names of those states and what a step reports when one changes.

/// What a friction clutch is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ClutchState {
    /// Both sides turn together; the clutch's spring carries less than the capacity.
    #[default]
    Stuck,
    /// The driving side is faster; the clutch carries its capacity forward.
    SlipForward,
    /// The driven side is faster; the clutch carries its capacity backward.
    SlipBackward,
}

impl ClutchState {
    /// Code used in traces and telemetry: 0 stuck, 1 slipping forward, −1 slipping backward.
    pub fn code(self) -> i8 {
        match self {
            ClutchState::Stuck => 0,
            ClutchState::SlipForward => 1,
            ClutchState::SlipBackward => -1,
        }
    }

    /// Name as written in reports.
    pub fn name(self) -> &'static str {
        match self {
            ClutchState::Stuck => "stuck",
            ClutchState::SlipForward => "slip_forward",
            ClutchState::SlipBackward => "slip_backward",
        }
    }

    /// True while slipping either way.
    pub fn is_slipping(self) -> bool {
        self != ClutchState::Stuck
    }
}

impl std::fmt::Display for ClutchState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One change between stuck and slipping (a lock-up or a break-away), found by the stepper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClutchTransition {
    /// Clutch index.
    pub clutch: usize,
    /// Time of the transition, interpolated inside the step, s.
    pub t_s: f64,
    /// State before.
    pub from: ClutchState,
    /// State after.
    pub to: ClutchState,
    /// Torque the clutch carried at the transition (its capacity then), N·m.
    pub torque_nm: f64,
}

impl ClutchTransition {
    /// True for a lock-up (slipping → stuck), false for a break-away.
    pub fn is_lock_up(&self) -> bool {
        self.to == ClutchState::Stuck
    }

    /// `lock-up` (slipping → stuck) or `break-away` (stuck → slipping).
    pub fn kind(&self) -> &'static str {
        if self.is_lock_up() {
            "lock-up"
        } else {
            "break-away"
        }
    }
}

/// Where inside a step a linear quantity going from `g0` to `g1` crosses zero,
/// as a step fraction in `[0, 1]`.
///
/// Used for both transitions: the slip speed at a lock-up, and the spring's
/// torque less the capacity at a break-away. The clutch's torque is
/// continuous across either (the spring is stretched to the capacity at the
/// lock-up, and reaches it at the break-away), so the relative motion is smooth
/// and linear interpolation is second order in the step.
#[inline]
pub fn zero_crossing(g0: f64, g1: f64) -> f64 {
    if g0 == g1 {
        return 1.0;
    }
    (g0 / (g0 - g1)).clamp(0.0, 1.0)
}
