//! Fixed-step, low-order implicit integration of eq. (1) with exact contact states.
//!
//! Data enters as an assembled [`crate::plant::model::Model`] and, per step, the mean
//! engine torque at the end of the step; it leaves as the state after the step
//! and a [`StepReport`] of contact changes and raw impacts. The solver knows
//! nothing about scenarios, clunk events, CAN or files.
//!
//! # Formulation
//! The stepper works in the modal coordinates `q` of the all-in-contact model
//! (`θ = ψ q`, ψ mass-normalised, eq. 3), where **I** is the identity, the modal
//! damping of eq. (4) is exactly `diag(2ξω)` and `K` is `diag(ω²)`. A mesh's
//! dead zone then enters as the *defect* from a linear spring,
//! `f̃(x) = F(x) − k x`, which is the constant `−k·sign·lash/2` on a flank and
//! `−k x` in the lash: a constant or a rank-one term along the mesh direction
//! `ĝ = ψᵀ g` (`x = ĝᵀ q`). The schemes are invariant under this linear change
//! of variables, so this is the same integration as in physical coordinates, at
//! a fraction of the cost: every product is diagonal or along the few `ĝ`.
//!
//! # Schemes
//! All three share one form. With `q_end = q̂ + β ω_end` the step solves
//! `(1 + βd + β²λ) ω_end − β² Σ_free k ĝ ĝᵀ ω_end = a + β (ψᵀT_end − λ q̂) − β Σ_m ĝ f̃ₘ(x̂ₘ)`
//! (`d = 2ξω`, `λ = ω²`, `x̂ = ĝᵀ q̂`, `f̃` linearised on the assumed state):
//!
//! | scheme | β | q̂ | a |
//! |---|---|---|---|
//! | implicit Euler | h | qₙ | ωₙ |
//! | BDF2 | 2h/3 | (4qₙ − qₙ₋₁)/3 | (4ωₙ − ωₙ₋₁)/3 |
//! | trapezoidal | h/2 | qₙ + h/2 ωₙ | ωₙ + h/2 R(qₙ, ωₙ) |
//!
//! # Exact contact states
//! For every β and every subset of free meshes, the Woodbury matrix
//! `W = ((β²k)⁻¹ − ĝᵀD⁻¹ĝ)⁻¹` (|free|×|free|) is inverted once in
//! [`Stepper::new`]. A step runs an active-set iteration: guess each mesh's
//! state (drive flank, free, coast flank), compute the end-of-step mesh
//! displacements through M×M products, reclassify, and repeat until the guess
//! reproduces itself. The step's equation is the gradient of a strictly convex
//! piecewise-quadratic function (the dead-zone energy is convex), so the
//! consistent state is unique; if the iteration has not found it within the
//! configured number of iterations, an exhaustive pass over all 3^M states does
//! (counted as a fallback). No factorisation or allocation happens per step.
//!
//! # Long runs
//! Shifting every angle along the rigid-body mode changes no twist and no mesh
//! displacement. In modal coordinates that shift touches the rigid-body
//! coordinate alone (its damping and stiffness are exactly zero, and the mesh
//! directions are made exactly zero there), so the stepper removes whole engine
//! turns from it whenever the engine passes one, and counts them in an integer:
//! its working angles stay below a turn, and a mesh displacement is as precise
//! after ten hours as after ten seconds. Everything else that grows is kept the
//! same way:
//! - the harmonics see the working engine angle; integer orders cannot see the
//!   removed turns, and non-integer ones (a four-stroke engine's 0.5) get the
//!   phase of the removed turns from the integer count
//!   ([`EngineHarmonics::set_whole_turns`]);
//! - time is the integer step index times the step ([`Stepper::time_s`]), never
//!   a running sum; at ten hours its f64 value is within 7e-12 s (2⁻³⁷ s, the
//!   spacing of f64 there) of the exact time, a millionth of a step, and impact
//!   times inside a step inherit that;
//! - [`Stepper::set_state`] takes whole turns out of absolute angles before
//!   projecting them, and [`Stepper::set_state_with_turns`] restores a
//!   ([`Stepper::theta`], [`Stepper::turns`]) snapshot exactly.
//!
//! [`Stepper::theta_abs`] adds the turns back for output (as an f64 it then
//! carries the absolute angle's own ~1e-9 rad spacing at ten hours).
//! `tests/long_run_precision.rs` checks all of this at t = 36 000 s.

// Index loops over coordinates and meshes mirror the equations they implement;
// iterator chains over three parallel arrays would hide them.
#![allow(clippy::needless_range_loop)]

mod clutch;
mod contact;
mod excitation;
mod fused;
mod lanes;

pub use clutch::{ClutchState, ClutchTransition};
pub use contact::{Contact, RawImpact};
pub use lanes::{LaneError, LaneStep, LaneStepper};

use crate::plant::limits::{MAX_BRAKES, MAX_CLUTCHES};
use crate::plant::model::forcing::{EngineHarmonics, SinCosTracker};
use crate::plant::model::loads::{LoadInputs, Loads, RoadTorque};
use crate::plant::model::Model;
use clutch::zero_crossing;
use contact::{free_flight_crossing, hermite_crossing};
use excitation::{ErrorSpan, MeshErrorK};
use fused::Fused;

pub use crate::plant::limits::MAX_MESHES;

/// Rows of the piecewise-linear elements: the meshes, then the clutches.
const MAX_ROWS: usize = MAX_MESHES + MAX_CLUTCHES;

const TWO_PI: f64 = 2.0 * std::f64::consts::PI;

/// The integration scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Scheme {
    /// Backward (implicit) Euler, order 1, L-stable.
    ImplicitEuler,
    /// Second-order backward differentiation, order lowered to 1 at the start and after contact changes.
    Bdf2,
    /// Trapezoidal rule, order 2, A-stable, no numerical damping.
    Trapezoidal,
}

impl Scheme {
    /// The default scheme, chosen from the accuracy study in `docs/solver.md`.
    pub const DEFAULT: Scheme = Scheme::Trapezoidal;
    /// Every scheme, for harnesses and benchmarks.
    pub const ALL: [Scheme; 3] = [Scheme::ImplicitEuler, Scheme::Bdf2, Scheme::Trapezoidal];

    /// The name used in configs and reports.
    pub fn name(self) -> &'static str {
        match self {
            Scheme::ImplicitEuler => "implicit_euler",
            Scheme::Bdf2 => "bdf2",
            Scheme::Trapezoidal => "trapezoidal",
        }
    }

    /// Parses a config name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }
}

/// Checked solver settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolverSettings {
    /// Integration scheme.
    pub scheme: Scheme,
    /// Fixed step, s.
    pub step_s: f64,
    /// Active-set iterations before the exhaustive fallback.
    pub max_active_set_iterations: u32,
    /// Which implementation of the step may run.
    pub kernel: Kernel,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            scheme: Scheme::DEFAULT,
            step_s: 1e-5,
            max_active_set_iterations: 8,
            kernel: Kernel::Auto,
        }
    }
}

/// Which implementation of the step runs (`solver.kernel` in a config).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
pub enum Kernel {
    /// The fused AVX2 + FMA step (`fused.rs`) where the CPU has both and the
    /// model allows it (the trapezoidal rule without clutches), the scalar
    /// step elsewhere.
    #[default]
    Auto,
    /// The scalar step everywhere: the fallback, and the oracle the fused
    /// step is tested against.
    Scalar,
}

impl Kernel {
    /// Every kernel setting.
    pub const ALL: [Kernel; 2] = [Kernel::Auto, Kernel::Scalar];

    /// The name used in configs.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Auto => "auto",
            Kernel::Scalar => "scalar",
        }
    }

    /// Parses a config name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// Whether this CPU runs the fused step (AVX2 and FMA, detected at run time:
/// the shipped build targets plain x86-64).
pub fn fused_step_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Reads a snapshot's fused coefficients, refusing them on a CPU without
/// AVX2 and FMA: `step` runs the fused passes whenever they are there (its
/// `unsafe` relies on `new` building them only where `fused_step_available`),
/// so a snapshot taken on a newer CPU must not bring them to an older one.
/// Dropping them instead would change the arithmetic and break the
/// bit-identical continuation a snapshot promises.
fn fused_for_this_cpu<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<Fused>, D::Error> {
    let fused = <Option<Fused> as serde::Deserialize>::deserialize(d)?;
    if fused.is_some() && !fused_step_available() {
        return Err(serde::de::Error::custom(
            "the snapshot was taken with the fused AVX2 + FMA step, which this CPU lacks",
        ));
    }
    Ok(fused)
}

/// Errors while preparing a stepper.
#[derive(Debug, thiserror::Error)]
pub enum SolverError {
    /// More meshes than the fixed per-step buffers hold.
    #[error("the model has {0} meshes; the solver supports at most {MAX_MESHES}")]
    TooManyMeshes(usize),
    /// More than one torque converter, or one without a clutch beside it.
    #[error(
        "the model has {0} torque converters; the solver applies one, beside a lock-up clutch"
    )]
    Converters(usize),
    /// More clutches than the fixed per-step buffers hold.
    #[error("the model has {0} clutches; the solver supports at most {MAX_CLUTCHES}")]
    TooManyClutches(usize),
    /// A step matrix was not positive definite (a negative inertia or stiffness slipped through).
    #[error("step matrix for contact set {0:#b} is not positive definite")]
    NotPositiveDefinite(usize),
    /// The initial state has the wrong length.
    #[error("state has {got} coordinates, the model {expected}")]
    StateLength {
        /// Model coordinates.
        expected: usize,
        /// Given.
        got: usize,
    },
}

/// Work counts, pinned by tests so that cost regressions fail.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SolverCounts {
    /// Steps taken.
    pub steps: u64,
    /// Active-set iterations (at least one per step).
    pub active_set_iterations: u64,
    /// Mesh contact-state changes.
    pub contact_switches: u64,
    /// Steps whose iteration did not settle and needed the exhaustive pass.
    pub active_set_fallbacks: u64,
    /// Steps taken at order 1 by BDF2 (start and after contact changes).
    pub order_one_steps: u64,
    /// Clutch lock-ups and break-aways.
    pub clutch_transitions: u64,
}

/// What one step did, as a small `Copy` value.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepReport {
    /// A mesh changed its contact state, or a clutch its stick/slip state, in this step.
    pub switched: bool,
    /// Contact re-entries in this step, at most one per mesh.
    pub impacts: [Option<RawImpact>; MAX_MESHES],
    /// Clutch lock-ups and break-aways in this step, at most one per clutch.
    pub clutches: [Option<ClutchTransition>; MAX_CLUTCHES],
}

/// One piecewise-linear element row: a mesh or a clutch.
///
/// Both are a spring along their direction `ĝ` in the base model. Each row
/// has three states, classified from its end-of-step displacement against the
/// band `[lo, hi]`: `Coast` below, `Free` inside, `Drive` above. For a mesh
/// the band is the lash, and the spring is engaged outside it; for a clutch
/// the band is where the spring's torque `k (x − rest)` is within the
/// capacity, and the spring is engaged inside it (`Free` = stuck, `Drive` =
/// slipping forward, `Coast` = slipping backward).
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
struct RowK {
    k: f64,
    half_lash: f64,
    /// Mesh: `r` on the drive and the coast flank, `k (e ± lash/2) + c ė`
    /// (`e` the transmission error at the end of the step, 0 for a perfect
    /// mesh: the contact's spring and damper act on `x − e`).
    r_drive: f64,
    r_coast: f64,
    /// Mesh: contact damping while touching; clutch: viscous term in every state (0: none).
    c: f64,
    /// Clutch: damping while stuck (0: none).
    c_stuck: f64,
    clutch: bool,
    /// Clutch: capacity at the end of the step and at its start, N·m.
    cap: f64,
    cap0: f64,
    /// Clutch: the spring's rest displacement (where it stuck), rad.
    rest: f64,
    lo: f64,
    hi: f64,
    /// Whether the base model's stiffness holds the spring (every mesh; a
    /// clutch but a shift's on-coming one). Outside it, the engaged spring is
    /// what the Woodbury tables add, and the forcing carries its whole force.
    base: bool,
}

impl RowK {
    fn mesh(k: f64, lash: f64, c: f64) -> Self {
        let half_lash = 0.5 * lash;
        Self {
            k,
            half_lash,
            r_drive: k * half_lash,
            r_coast: -k * half_lash,
            c,
            c_stuck: 0.0,
            clutch: false,
            cap: 0.0,
            cap0: 0.0,
            rest: 0.0,
            lo: -half_lash,
            hi: half_lash,
            base: true,
        }
    }

    fn clutch(k: f64, capacity: f64, c: f64, c_stuck: f64, base: bool) -> Self {
        Self {
            k,
            half_lash: 0.0,
            r_drive: 0.0,
            r_coast: 0.0,
            c,
            c_stuck,
            clutch: true,
            cap: capacity,
            cap0: capacity,
            rest: 0.0,
            lo: -capacity / k,
            hi: capacity / k,
            base,
        }
    }

    #[inline]
    fn classify(&self, x: f64) -> Contact {
        if x >= self.hi {
            Contact::Drive
        } else if x <= self.lo {
            Contact::Coast
        } else {
            Contact::Free
        }
    }

    /// `r` of the step equation: `−f̃` for the state's linearisation, with a
    /// disengaged spring's `k x̂` part (its `−k β ĝᵀω` part is in the Woodbury matrix).
    /// `CLUTCHES = false` says the row is certainly a mesh.
    #[inline]
    fn r<const CLUTCHES: bool>(&self, s: Contact, x_hat: f64) -> f64 {
        if CLUTCHES && self.clutch {
            let r = match s {
                Contact::Free => self.k * self.rest,
                Contact::Drive => self.k * x_hat - self.cap,
                Contact::Coast => self.k * x_hat + self.cap,
            };
            // Outside the base the spring's `k x` is not in the matrix to take out.
            return if self.base { r } else { r - self.k * x_hat };
        }
        match s {
            Contact::Free => self.k * x_hat,
            Contact::Drive => self.r_drive,
            Contact::Coast => self.r_coast,
        }
    }

    /// A mesh's band and flank offsets for the transmission error `e` moving
    /// at `rate`: the flanks at `e ± lash/2`, the force
    /// `k (x − e ∓ lash/2) + c (ẋ − ė)` on them (the `c ẋ` part is the
    /// Woodbury matrices').
    #[inline]
    fn set_mesh_error(&mut self, e: f64, rate: f64) {
        self.lo = e - self.half_lash;
        self.hi = e + self.half_lash;
        self.r_drive = self.k * (e + self.half_lash) + self.c * rate;
        self.r_coast = self.k * (e - self.half_lash) + self.c * rate;
    }

    /// The defect `f̃(x) = F(x) − k x` of a mesh at the actual displacement.
    #[inline]
    fn defect(&self, x: f64) -> f64 {
        -self.r::<false>(self.classify(x), x)
    }

    /// A clutch's defect at the start of the step, from its state then and the
    /// capacity it had (its torque is the one the last step ended with).
    #[inline]
    fn clutch_defect0(&self, s: Contact, x0: f64) -> f64 {
        let d = match s {
            Contact::Free => -self.k * self.rest,
            Contact::Drive => self.cap0 - self.k * x0,
            Contact::Coast => -self.cap0 - self.k * x0,
        };
        if self.base {
            d
        } else {
            d + self.k * x0
        }
    }

    /// A clutch's band for the coming step from its state and displacement at
    /// the start: stuck, around the rest; slipping, with the slider where the
    /// motion has carried it (the spring at the new capacity), so that the
    /// clutch goes on slipping while the relative motion goes on.
    #[inline]
    fn set_clutch_band(&mut self, s: Contact, x0: f64) {
        let span = self.cap / self.k;
        match s {
            Contact::Free => {}
            Contact::Drive => self.rest = x0 - span,
            Contact::Coast => self.rest = x0 + span,
        }
        match s {
            Contact::Free => {
                self.lo = self.rest - span;
                self.hi = self.rest + span;
            }
            Contact::Drive => {
                self.lo = x0 - 2.0 * span;
                self.hi = x0;
            }
            Contact::Coast => {
                self.lo = x0;
                self.hi = x0 + 2.0 * span;
            }
        }
    }

    /// A clutch's torque at displacement `x` and relative speed `v` in state `s`, N·m.
    #[inline]
    fn clutch_torque(&self, s: Contact, x: f64, v: f64, cap: f64) -> f64 {
        let spring = match s {
            Contact::Free => self.k * (x - self.rest) + self.c_stuck * v,
            Contact::Drive => cap,
            Contact::Coast => -cap,
        };
        spring + self.c * v
    }

    /// The damping coefficient across the row with its spring engaged or
    /// not: a mesh's contact damping while touching; a clutch's viscous term
    /// always, and its stuck damping while stuck.
    #[inline]
    fn damping(&self, engaged: bool) -> f64 {
        match (self.clutch, engaged) {
            (true, true) => self.c + self.c_stuck,
            (true, false) | (false, true) => self.c,
            (false, false) => 0.0,
        }
    }
}

/// A torque converter as the stepper applies it: its tables and ψ's pump and turbine rows.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct ConverterK {
    tc: crate::plant::model::TorqueConverter,
    pump_row: Vec<Block>,
    turbine_row: Vec<Block>,
    /// Pump and turbine speeds at the start of the last step (for the extrapolation).
    w_prev: (f64, f64),
}

/// What keeps the modal damping off a clutch's slip.
///
/// The modal damping is a fixed matrix `C` of the base model (clutches
/// stuck), so it would damp a slipping clutch's slip like a damper across
/// it. While the clutch slips the damping is `C' = QᵀCQ` instead, with
/// `Q = 1 − u g̃ᵀ`: `u` the slip motion (the free side's rotation), `g` the
/// clutch's direction, `g̃ = g/(gᵀu)`. `Qω` is the motion with the slip taken
/// out (the free side turning with the other), and `Qᵀ` moves the free
/// side's share of the damping force across the clutch: the slip is not
/// damped, a rigid rotation still is not, and a motion without slip is
/// damped as by `C`. The difference `C' − C = −(g̃aᵀ + ag̃ᵀ) + s g̃g̃ᵀ`
/// (`a = Cu`, `s = uᵀCu`) is rank two and acts on the slip speed and on
/// `aᵀω`, both small; it enters as a forcing from the speeds, like the
/// converter's torques (`docs/solver.md`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct SlipDampingK {
    /// `D ψᵀ I u`: modal `ψᵀ C u`.
    du_tilde: Vec<Block>,
    /// `gᵀu`: the slip speed per unit of the free side's speed.
    gu: f64,
    /// `uᵀ C u`.
    s: f64,
    /// `(aᵀω, g̃ᵀω)` now, extrapolated to the step's end, and at the last step's start.
    now: (f64, f64),
    end: (f64, f64),
    prev: (f64, f64),
    was_slipping: bool,
}

/// The public name of a clutch row's state.
fn clutch_state(s: Contact) -> ClutchState {
    match s {
        Contact::Free => ClutchState::Stuck,
        Contact::Drive => ClutchState::SlipForward,
        Contact::Coast => ClutchState::SlipBackward,
    }
}

/// What one β needs: `D⁻¹`, `H = ĝᵀD⁻¹ĝ`, and the Woodbury matrix per free set.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Variant {
    beta: f64,
    /// In blocks, zero in the padding.
    inv_d: Vec<Block>,
    h: [[f64; MAX_ROWS]; MAX_ROWS],
    /// Per spring-bit pattern (bit set = the row's spring engaged): W over the
    /// rows the pattern changes, zero elsewhere.
    w: Vec<[[f64; MAX_ROWS]; MAX_ROWS]>,
}

/// `Σ a b` with four independent partial sums (a single sum is one long dependency chain).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// `(dot(a, c), dot(b, c))` bit for bit, in one pass over `c`.
fn dot2(a: &[f64], b: &[f64], c: &[f64]) -> (f64, f64) {
    let (mut acc_a, mut acc_b) = ([0.0; 4], [0.0; 4]);
    let (ca, cb, cc) = (a.chunks_exact(4), b.chunks_exact(4), c.chunks_exact(4));
    // The tails as `dot` sums them (`Sum` has its own start value).
    let tail = |r: &[f64]| -> f64 { r.iter().zip(cc.remainder()).map(|(x, z)| x * z).sum() };
    let (tail_a, tail_b) = (tail(ca.remainder()), tail(cb.remainder()));
    for ((x, y), z) in ca.zip(cb).zip(cc) {
        for k in 0..4 {
            acc_a[k] += x[k] * z[k];
            acc_b[k] += y[k] * z[k];
        }
    }
    (
        (acc_a[0] + acc_a[1]) + (acc_a[2] + acc_a[3]) + tail_a,
        (acc_b[0] + acc_b[1]) + (acc_b[2] + acc_b[3]) + tail_b,
    )
}

/// Per-coordinate vectors are stored in blocks of [`LANES`] coordinates, the
/// last block padded with zeros (a padded coordinate has zero state, damping,
/// stiffness, `D⁻¹` and projections, so it stays zero and adds nothing). Fixed-length
/// blocks let the compiler vectorise the coordinate loops (SSE2 pairs) without
/// bounds checks or a remainder loop, and the reductions over coordinates keep
/// one partial sum per lane instead of one long dependency chain.
const LANES: usize = 2;
type Block = [f64; LANES];

/// `v` in blocks of [`LANES`], zero-padded to a whole number of the fused
/// step's vectors ([`fused::V`] coordinates).
fn blocks(v: &[f64]) -> Vec<Block> {
    let mut b: Vec<Block> = v
        .chunks(LANES)
        .map(|c| {
            let mut b = [0.0; LANES];
            b[..c.len()].copy_from_slice(c);
            b
        })
        .collect();
    b.resize(
        v.len().div_ceil(fused::V) * (fused::V / LANES),
        [0.0; LANES],
    );
    b
}

/// Sum of a block's lanes.
#[inline(always)]
fn lane_sum(b: &Block) -> f64 {
    b[0] + b[1]
}

/// Rows of the projection matrix: the meshes and clutches, then the engine and road coordinates.
const PROJ: usize = MAX_ROWS + 2;
/// Coordinates [`Stepper::state_abs_into`] sums side by side.
const STATE_GROUP: usize = 4;
const ROW_ENGINE: usize = MAX_ROWS;
const ROW_ROAD: usize = MAX_ROWS + 1;

/// The fixed-step integrator with its state. Sized entirely in [`Stepper::new`].
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Stepper {
    settings: SolverSettings,
    n: usize,
    /// The meshes' rows, then the clutches'.
    rows: Vec<RowK>,
    n_meshes: usize,
    /// Each clutch's driving and driven coordinate, and its ratio.
    clutch_coords: Vec<(usize, usize, f64)>,
    /// The clutch rows' bits (see [`Stepper::bits`]).
    clutch_bits: usize,
    /// The meshes with a transmission error, and each mesh's error over the
    /// current step (zero for a perfect mesh).
    mesh_errors: Vec<MeshErrorK>,
    error_span: [ErrorSpan; MAX_MESHES],
    /// The torque converter, when the model has one.
    converter: Option<ConverterK>,
    /// Per clutch, what keeps the modal damping off its slip (`None`: a clutch in a loop).
    slip_damping: Vec<Option<SlipDampingK>>,
    /// Modal forcing of the converter and the brakes at the start and end of the step.
    xf0: Vec<Block>,
    xf1: Vec<Block>,
    /// ψ, row-major (row i: coordinate i's participation in every mode).
    psi: Vec<f64>,
    /// ψ by groups of [`STATE_GROUP`] coordinates, mode by mode within a
    /// group, for [`Stepper::state_abs_into`].
    psi_groups: Vec<[f64; STATE_GROUP]>,
    /// `ψᵀ I` row-major (modal projection of a physical state).
    psi_inv: Vec<f64>,
    /// Number of [`Block`]s per coordinate vector (padded to whole [`fused::V`]s).
    nb: usize,
    /// The fused step's coefficients, when it runs (see [`Kernel`]).
    #[serde(deserialize_with = "fused_for_this_cpu")]
    fused: Option<Fused>,
    /// The fused step's dot products of the state (its part of `z`), taken
    /// as the last step wrote it, and whether the state is still that one.
    zd: [f64; MAX_MESHES],
    zd_valid: bool,
    /// Steps since the state was set (the fused step's resynchronisation).
    since_set: u64,
    /// Modal damping `2ξω` and stiffness `ω²`.
    d: Vec<Block>,
    lambda: Vec<Block>,
    /// The mesh and clutch directions `ĝ`, row `r` at blocks `r·nb..(r+1)·nb` (zero rows where none).
    g_rows: Vec<Block>,
    /// ψ's engine and road rows (the engine angle and the road speed in modal coordinates).
    engine_row: Vec<Block>,
    road_row: Vec<Block>,
    variants: Vec<Variant>,
    harmonics: EngineHarmonics,
    /// `(sin, cos)` of the predicted engine angle, carried from step to step.
    engine_angle: SinCosTracker,
    /// The loads as configured, and the road load at the current grade.
    loads: Loads,
    road_constant_nm: f64,
    road: RoadTorque,
    /// ψ's row of each brake's coordinate (flat, `n` values each).
    brake_rows: Vec<f64>,
    /// Brake torques and the sign of each braked coordinate's speed they were applied with.
    brake_nm: [f64; MAX_BRAKES],
    brake_sign: [f64; MAX_BRAKES],
    /// The brakes' modal forcing `Σ −sign(ω_b) T_b ψ_b`, recomputed only when a
    /// torque or a sign changes (zero without braking, and then adds nothing).
    brake_force: Vec<Block>,
    braking: bool,
    brake_dirty: bool,
    grade_pct: f64,
    /// The engine coordinate.
    engine: usize,
    /// Physical rigid-body shape (geared ratios, engine = 1).
    rigid_shape: Vec<f64>,
    /// Index of the rigid-body mode and the modal shift of one engine turn.
    rigid_mode: usize,
    turn_q: f64,
    // State (modal), in blocks.
    q: Vec<Block>,
    w: Vec<Block>,
    q_prev: Vec<Block>,
    w_prev: Vec<Block>,
    have_history: bool,
    contact: [Contact; MAX_ROWS],
    left_flank: [Contact; MAX_ROWS],
    /// Mesh relative velocity at the start of the previous step, and whether that step started free.
    v_rel_prev: [f64; MAX_ROWS],
    prev_started_free: [bool; MAX_ROWS],
    step_index: u64,
    turns: i64,
    mean_torque_nm: f64,
    /// Engine torque the last step used at its end, N·m.
    engine_torque_end_nm: f64,
    /// Projections of the current state on the rows (`ĝ`, engine, road; road only for ω), and of the previous `q`.
    pq: [f64; PROJ],
    pw: [f64; PROJ],
    pq_prev: [f64; PROJ],
    // Scratch, sized once.
    q_hat: Vec<Block>,
    y: Vec<Block>,
    counts: SolverCounts,
}

impl Stepper {
    /// Prepares every step matrix for `model` and starts at the model at rest
    /// (call [`Stepper::set_state`] before stepping).
    pub fn new(model: &Model, settings: SolverSettings) -> Result<Self, SolverError> {
        let p = &model.powertrain;
        let n = model.dof();
        let m = p.meshes.len();
        if m > MAX_MESHES {
            return Err(SolverError::TooManyMeshes(m));
        }
        if p.clutches.len() > MAX_CLUTCHES {
            return Err(SolverError::TooManyClutches(p.clutches.len()));
        }
        if p.converters.len() > 1 || (!p.converters.is_empty() && p.clutches.is_empty()) {
            return Err(SolverError::Converters(p.converters.len()));
        }
        let n_meshes = m;
        // From here on `m` counts rows: the meshes, then the clutches.
        let m = m + p.clutches.len();
        let mut psi_m = model.modes.shapes(&model.inertia);
        let omega = model.modes.omega_rad_s();
        let rigid = model.modes.rigid_body_modes;
        if rigid == 1 {
            exact_rigid_mode(&mut psi_m, &model.inertia, &model.rigid_shape);
        }
        let mut d = vec![0.0; n];
        for (k, &xi) in p.damping_ratios.iter().enumerate() {
            d[rigid + k] = 2.0 * xi * omega[rigid + k];
        }
        let lambda: Vec<f64> = omega.iter().map(|w| w * w).collect();
        let psi: Vec<f64> = (0..n * n).map(|k| psi_m[(k / n, k % n)]).collect();
        // Group g, mode j at g·n + j: the participations of coordinates
        // g·G .. g·G + G (zero past the last) in mode j.
        let psi_groups: Vec<[f64; STATE_GROUP]> = (0..n.div_ceil(STATE_GROUP) * n)
            .map(|gj| {
                let (g, j) = (gj / n, gj % n);
                std::array::from_fn(|k| {
                    let i = g * STATE_GROUP + k;
                    if i < n {
                        psi_m[(i, j)]
                    } else {
                        0.0
                    }
                })
            })
            .collect();
        // ψ⁻¹ = ψᵀ I.
        let psi_inv: Vec<f64> = (0..n * n)
            .map(|k| psi_m[(k % n, k / n)] * model.inertia[k % n])
            .collect();
        let meshes: Vec<RowK> = p
            .meshes
            .iter()
            .map(|me| {
                RowK::mesh(
                    me.stiffness_n_per_m,
                    me.lash_m,
                    me.contact_damping_n_s_per_m,
                )
            })
            .chain(p.clutches.iter().map(|c| {
                RowK::clutch(
                    c.stiffness_nm_per_rad,
                    c.capacity_nm,
                    c.viscous_nm_s_per_rad,
                    c.stuck_damping_nm_s_per_rad,
                    c.in_base,
                )
            }))
            .collect();
        let rigid_mode = 0;
        let mut g = vec![0.0; m * n];
        for (im, me) in p.meshes.iter().enumerate() {
            for c in 0..n {
                g[im * n + c] =
                    me.r_driving_m * psi_m[(me.driving, c)] - me.r_driven_m * psi_m[(me.driven, c)];
            }
        }
        for (ic, cl) in p.clutches.iter().enumerate() {
            let r = n_meshes + ic;
            for c in 0..n {
                g[r * n + c] = psi_m[(cl.driving, c)] - cl.ratio * psi_m[(cl.driven, c)];
            }
        }
        for r in 0..m {
            // Rigid motion moves no mesh (r₁u₁ = r₂u₂) and slips no stuck clutch
            // of the base; make that exact rather than 1e-17, so that removing
            // engine turns leaves every such row's displacement bit for bit. A
            // clutch outside the base slips with the base's rigid motion (a
            // shift's on-coming clutch): its row keeps the rigid part, and
            // `rebase` moves its displacement and rest together.
            if meshes[r].base {
                g[r * n + rigid_mode] = 0.0;
            }
        }
        // Whole vectors of the fused step: the scalar loops run over the
        // padding too, whose zeros add nothing.
        let nb = n.div_ceil(fused::V) * (fused::V / LANES);
        let mut g_rows = vec![[0.0; LANES]; MAX_ROWS * nb];
        for im in 0..m {
            g_rows[im * nb..(im + 1) * nb].copy_from_slice(&blocks(&g[im * n..(im + 1) * n]));
        }
        let row = |c: usize| blocks(&(0..n).map(|k| psi_m[(c, k)]).collect::<Vec<_>>());
        let engine_row = row(p.engine_coordinate);
        // The road load's row: the mean of its coordinates' rows (the mean
        // speed for the load law, equal parts of its torque on each).
        let road_row = {
            let cs = p.road_coordinates();
            let share = 1.0 / cs.len() as f64;
            blocks(
                &(0..n)
                    .map(|k| cs.iter().map(|&c| psi_m[(c, k)]).sum::<f64>() * share)
                    .collect::<Vec<_>>(),
            )
        };
        let h = settings.step_s;
        let betas: &[f64] = match settings.scheme {
            Scheme::ImplicitEuler => &[h],
            Scheme::Bdf2 => &[h, 2.0 * h / 3.0],
            Scheme::Trapezoidal => &[0.5 * h],
        };
        let mut variants = Vec::with_capacity(betas.len());
        for &beta in betas {
            let inv_d: Vec<f64> = (0..n)
                .map(|i| 1.0 / (1.0 + beta * d[i] + beta * beta * lambda[i]))
                .collect();
            let mut u = vec![0.0; m * n];
            for k in 0..m * n {
                u[k] = inv_d[k % n] * g[k];
            }
            let mut hm = [[0.0; MAX_ROWS]; MAX_ROWS];
            for a in 0..m {
                for b in 0..m {
                    hm[a][b] = dot(&g[a * n..(a + 1) * n], &u[b * n..(b + 1) * n]);
                }
            }
            let mut w = Vec::with_capacity(1 << m);
            for bits in 0..(1usize << m) {
                // Rows whose spring the pattern removes: free meshes, slipping clutches.
                let free: Vec<usize> = (0..m).filter(|&i| bits & (1 << i) == 0).collect();
                let f = free.len();
                let mut out = [[0.0; MAX_ROWS]; MAX_ROWS];
                // Meshes in contact with contact damping, and clutches with a
                // viscous term in any state, add `β c ĝĝᵀ` to the step
                // matrix, as removed springs add `−β² k ĝĝᵀ`: one Woodbury
                // correction over all of them, `W = −(S⁻¹ + H)⁻¹` with `S`
                // their coefficients (for removed springs alone this is the
                // positive definite `((β²k)⁻¹ − H)⁻¹` below, kept as it was).
                let damping = |i: usize| meshes[i].damping(bits & (1 << i) != 0);
                // A spring outside the base, engaged, adds `+β² k ĝĝᵀ`.
                let s_coef = |i: usize| {
                    let engaged = bits & (1 << i) != 0;
                    let spring = match (engaged, meshes[i].base) {
                        (true, true) | (false, false) => 0.0,
                        (false, true) => -beta * beta * meshes[i].k,
                        (true, false) => beta * beta * meshes[i].k,
                    };
                    beta * damping(i) + spring
                };
                let general = (0..m).any(|i| damping(i) > 0.0 || !meshes[i].base);
                if general {
                    let active: Vec<usize> = (0..m).filter(|&i| s_coef(i) != 0.0).collect();
                    let a = active.len();
                    let s_inv = |i: usize| 1.0 / s_coef(i);
                    let mat = nalgebra::DMatrix::from_fn(a, a, |r, c| {
                        let diag = if r == c { s_inv(active[r]) } else { 0.0 };
                        diag + hm[active[r]][active[c]]
                    });
                    let inv = mat
                        .try_inverse()
                        .ok_or(SolverError::NotPositiveDefinite(bits))?;
                    for r in 0..a {
                        for c in 0..a {
                            out[active[r]][active[c]] = -inv[(r, c)];
                        }
                    }
                } else if f > 0 {
                    let a = nalgebra::DMatrix::from_fn(f, f, |r, c| {
                        let diag = if r == c {
                            1.0 / (beta * beta * meshes[free[r]].k)
                        } else {
                            0.0
                        };
                        diag - hm[free[r]][free[c]]
                    });
                    let inv = a
                        .cholesky()
                        .ok_or(SolverError::NotPositiveDefinite(bits))?
                        .inverse();
                    for r in 0..f {
                        for c in 0..f {
                            out[free[r]][free[c]] = inv[(r, c)];
                        }
                    }
                }
                w.push(out);
            }
            variants.push(Variant {
                beta,
                inv_d: blocks(&inv_d),
                h: hm,
                w,
            });
        }
        let engine = p.engine_coordinate;
        // The rigid-body mode: ψ₀ ∝ u, so one engine turn is 2π / ψ(engine, 0) in q₀.
        let turn_q = TWO_PI / psi_m[(engine, 0)];
        let (d_blocks, lambda_blocks) = (blocks(&d), blocks(&lambda));
        let fused = (settings.kernel == Kernel::Auto
            && settings.scheme == Scheme::Trapezoidal
            && p.clutches.is_empty()
            && fused_step_available())
        .then(|| {
            Fused::new(
                h,
                variants[0].beta,
                &variants[0].h,
                n_meshes,
                &d_blocks,
                &lambda_blocks,
                &variants[0].inv_d,
                &engine_row,
                &road_row,
                &g_rows,
            )
        });
        Ok(Self {
            settings,
            n,
            rows: meshes,
            n_meshes,
            clutch_coords: p
                .clutches
                .iter()
                .map(|c| (c.driving, c.driven, c.ratio))
                .collect(),
            clutch_bits: ((1usize << m) - 1) & !((1usize << n_meshes) - 1),
            mesh_errors: p
                .meshes
                .iter()
                .enumerate()
                .filter_map(|(im, me)| {
                    let te = me.transmission_error.as_ref()?;
                    let psi_row: Vec<f64> = (0..n).map(|k| psi_m[(me.driving, k)]).collect();
                    Some(MeshErrorK::new(
                        im,
                        me.driving,
                        blocks(&psi_row),
                        model.rigid_shape[me.driving],
                        te,
                    ))
                })
                .collect(),
            error_span: [ErrorSpan::default(); MAX_MESHES],
            converter: p.converters.first().map(|tc| {
                let row = |c: usize| blocks(&(0..n).map(|k| psi_m[(c, k)]).collect::<Vec<_>>());
                ConverterK {
                    pump_row: row(tc.pump),
                    turbine_row: row(tc.turbine),
                    tc: tc.clone(),
                    w_prev: (0.0, 0.0),
                }
            }),
            slip_damping: model
                .clutch_slip_shapes
                .iter()
                .zip(&p.clutches)
                .map(|(u, cl)| {
                    let u = u.as_ref()?;
                    // ũ = ψᵀIu, Dũ, gᵀu, s = uᵀCu = ũᵀDũ.
                    let u_tilde: Vec<f64> = (0..n)
                        .map(|k| {
                            (0..n)
                                .map(|i| psi_m[(i, k)] * model.inertia[i] * u[i])
                                .sum()
                        })
                        .collect();
                    let du: Vec<f64> = (0..n).map(|k| d[k] * u_tilde[k]).collect();
                    Some(SlipDampingK {
                        du_tilde: blocks(&du),
                        gu: u[cl.driving] - cl.ratio * u[cl.driven],
                        s: (0..n).map(|k| u_tilde[k] * du[k]).sum(),
                        now: (0.0, 0.0),
                        end: (0.0, 0.0),
                        prev: (0.0, 0.0),
                        was_slipping: false,
                    })
                })
                .collect(),
            xf0: vec![[0.0; LANES]; nb],
            xf1: vec![[0.0; LANES]; nb],
            psi,
            psi_groups,
            psi_inv,
            nb,
            fused,
            zd: [0.0; MAX_MESHES],
            zd_valid: false,
            since_set: 0,
            d: d_blocks,
            lambda: lambda_blocks,
            g_rows,
            engine_row,
            road_row,
            variants,
            harmonics: EngineHarmonics::new(&p.harmonics),
            engine_angle: SinCosTracker::new(),
            road: p.loads.road(p.road_load_nm, p.loads.grade_pct),
            road_constant_nm: p.road_load_nm,
            loads: p.loads.clone(),
            brake_rows: p
                .loads
                .brakes
                .iter()
                .flat_map(|b| (0..n).map(move |k| (b.coordinate, k)))
                .map(|(c, k)| psi_m[(c, k)])
                .collect(),
            brake_nm: [0.0; MAX_BRAKES],
            brake_sign: [0.0; MAX_BRAKES],
            brake_force: vec![[0.0; LANES]; nb],
            braking: false,
            brake_dirty: false,
            grade_pct: p.loads.grade_pct,
            engine,
            rigid_shape: model.rigid_shape.as_slice().to_vec(),
            rigid_mode,
            turn_q,
            q: vec![[0.0; LANES]; nb],
            w: vec![[0.0; LANES]; nb],
            q_prev: vec![[0.0; LANES]; nb],
            w_prev: vec![[0.0; LANES]; nb],
            have_history: false,
            contact: [Contact::Free; MAX_ROWS],
            left_flank: [Contact::Drive; MAX_ROWS],
            v_rel_prev: [0.0; MAX_ROWS],
            prev_started_free: [false; MAX_ROWS],
            step_index: 0,
            turns: 0,
            mean_torque_nm: 0.0,
            engine_torque_end_nm: 0.0,
            pq: [0.0; PROJ],
            pw: [0.0; PROJ],
            pq_prev: [0.0; PROJ],
            q_hat: vec![[0.0; LANES]; nb],
            y: vec![[0.0; LANES]; nb],
            counts: SolverCounts::default(),
        })
    }

    /// Sets the state at step `step_index` (time `step_index · h`) with the mean torque acting then.
    ///
    /// `theta` are absolute angles. Whole engine turns are taken out of them
    /// along the rigid-body shape *before* the modal projection, so a state
    /// given at ten hours' worth of angle (5·10⁶ rad at 1500 rpm) is projected
    /// from angles of less than a turn: projecting the large angles directly
    /// would cancel their common rigid part in the flexible coordinates and
    /// leave ~1e-8 m of rounding in every mesh displacement. What remains is the
    /// representation error of the given angles themselves (half an ulp, ~5e-10
    /// rad at 5·10⁶ rad); for a state without it, give working angles and the
    /// turn count to [`Stepper::set_state_with_turns`].
    ///
    /// Contact states follow from the angles; a mesh starting in its lash is
    /// taken to have left the drive flank. BDF2 restarts at order 1.
    pub fn set_state(
        &mut self,
        theta: &[f64],
        omega: &[f64],
        mean_torque_nm: f64,
        step_index: u64,
    ) -> Result<(), SolverError> {
        let turns = theta
            .get(self.engine)
            .map(|&th| (th / TWO_PI).floor())
            .filter(|t| t.is_finite() && t.abs() < 2f64.powi(53))
            .unwrap_or(0.0);
        self.set_state_shifted(theta, omega, turns, 0, mean_torque_nm, step_index)
    }

    /// Sets the state from working angles `theta` (absolute angles less
    /// `turns` whole engine turns along the rigid-body shape, as
    /// [`Stepper::theta`] gives them) and the turn count (as
    /// [`Stepper::turns`] gives it), at step `step_index`.
    ///
    /// Nothing is lost whatever the turn count: this is how a state snapshot of
    /// a long run is restored exactly. Otherwise as [`Stepper::set_state`].
    pub fn set_state_with_turns(
        &mut self,
        theta: &[f64],
        omega: &[f64],
        turns: i64,
        mean_torque_nm: f64,
        step_index: u64,
    ) -> Result<(), SolverError> {
        // The working angles are kept as given; only the count of removed turns changes.
        self.set_state_shifted(theta, omega, 0.0, turns, mean_torque_nm, step_index)
    }

    /// Sets the state from `theta − 2π·shift_turns·u` (u the rigid-body shape),
    /// counting the shift and `more_turns` removed before.
    fn set_state_shifted(
        &mut self,
        theta: &[f64],
        omega: &[f64],
        shift_turns: f64,
        more_turns: i64,
        mean_torque_nm: f64,
        step_index: u64,
    ) -> Result<(), SolverError> {
        let n = self.n;
        for len in [theta.len(), omega.len()] {
            if len != n {
                return Err(SolverError::StateLength {
                    expected: n,
                    got: len,
                });
            }
        }
        let shift_rad = TWO_PI * shift_turns;
        for i in 0..n {
            let row = &self.psi_inv[i * n..(i + 1) * n];
            // θⱼ − shift·uⱼ with one rounding (FMA): the working angle as exactly as
            // the given absolute angle allows.
            let mut qi = 0.0;
            for j in 0..n {
                qi += row[j] * (-shift_rad).mul_add(self.rigid_shape[j], theta[j]);
            }
            self.q[i / LANES][i % LANES] = qi;
            self.w[i / LANES][i % LANES] = dot(row, omega);
        }
        self.zd_valid = false;
        self.since_set = 0;
        self.engine_angle.reset();
        self.turns = shift_turns as i64 + more_turns;
        self.harmonics.set_whole_turns(self.turns);
        self.project();
        self.rebase();
        self.start_mesh_errors();
        self.pq_prev = self.pq;
        self.have_history = false;
        self.prev_started_free = [false; MAX_ROWS];
        self.step_index = step_index;
        self.mean_torque_nm = mean_torque_nm;
        self.engine_torque_end_nm = self.engine_torque_nm();
        self.brake_sign = [0.0; MAX_BRAKES];
        self.brake_dirty = true;
        for im in 0..self.n_meshes {
            let me = self.rows[im];
            self.contact[im] = me.classify(self.x_rel_m(im));
            self.left_flank[im] = match self.contact[im] {
                Contact::Free => Contact::Drive,
                s => s,
            };
        }
        // A clutch whose sides turn at different speeds slips that way; one
        // whose sides turn together is stuck with its spring at rest at zero
        // twist (the operating point's twist then carries the torque), unless
        // that torque is beyond the capacity.
        // A clutch outside the base has no twist in the operating point: its
        // spring rests where it stands.
        for (ic, &(a, b, ratio)) in self.clutch_coords.iter().enumerate() {
            let r = self.n_meshes + ic;
            let x = self.pq[r];
            let row = &mut self.rows[r];
            row.cap0 = row.cap;
            row.rest = if row.base { 0.0 } else { x };
            row.set_clutch_band(Contact::Free, x);
            let slip = omega[a] - ratio * omega[b];
            self.contact[r] = if slip > 0.0 {
                Contact::Drive
            } else if slip < 0.0 {
                Contact::Coast
            } else {
                row.classify(x)
            };
            row.set_clutch_band(self.contact[r], x);
            self.v_rel_prev[r] = self.pw[r];
        }
        if let Some(cv) = self.converter.as_mut() {
            cv.w_prev = (omega[cv.tc.pump], omega[cv.tc.turbine]);
        }
        Ok(())
    }

    /// Takes over the state of `from`, a stepper of a model with the same
    /// coordinates and meshes in another gear state (`docs/solver.md`, "Gear
    /// shifts"): the angles and speeds, the turn count, every mesh's contact
    /// and impact history, the loads, the converter's history, the time and
    /// the engine torque. Clutch `j` of this stepper continues clutch
    /// `clutch_from[j]` of `from` (its stick/slip state, its spring's twist,
    /// its capacity); a clutch without one starts as [`Stepper::set_state`]
    /// starts a clutch outside the base, with no capacity: slipping the way
    /// its sides' speeds differ, its spring untwisted.
    ///
    /// The working angles differ by the models' rigid-body shapes (the
    /// coordinates behind a gearbox turn at another ratio per engine turn):
    /// `θ_new = θ_old + 2π·turns·(u_old − u_new)`, which no row's twist sees.
    /// Allocation-free: the step's scratch vectors hold the state meanwhile.
    pub fn continue_from(
        &mut self,
        from: &Stepper,
        clutch_from: &[Option<usize>],
    ) -> Result<(), SolverError> {
        let n = self.n;
        if from.n != n || from.n_meshes != self.n_meshes {
            return Err(SolverError::StateLength {
                expected: n,
                got: from.n,
            });
        }
        // A clutch that continues none starts open: a stepper used before
        // (a shift made twice) must not start it at its old capacity.
        for j in 0..self.clutch_count() {
            if clutch_from.get(j).copied().flatten().is_none() {
                self.rows[self.n_meshes + j].cap = 0.0;
            }
        }
        let (mut theta, mut omega) = (std::mem::take(&mut self.q_hat), std::mem::take(&mut self.y));
        let turn_rad = TWO_PI * from.turns as f64;
        {
            let (th, om) = (theta.as_flattened_mut(), omega.as_flattened_mut());
            for i in 0..n {
                th[i] = turn_rad.mul_add(from.rigid_shape[i] - self.rigid_shape[i], from.theta(i));
                om[i] = from.omega(i);
            }
        }
        let set = self.set_state_shifted(
            &theta.as_flattened()[..n],
            &omega.as_flattened()[..n],
            0.0,
            from.turns,
            from.mean_torque_nm,
            from.step_index,
        );
        self.q_hat = theta;
        self.y = omega;
        set?;
        self.engine_torque_end_nm = from.engine_torque_end_nm;
        for im in 0..self.n_meshes {
            self.contact[im] = from.contact[im];
            self.left_flank[im] = from.left_flank[im];
            self.v_rel_prev[im] = from.v_rel_prev[im];
            self.prev_started_free[im] = from.prev_started_free[im];
        }
        for (j, src) in clutch_from.iter().enumerate().take(self.clutch_count()) {
            let Some(&k) = src.as_ref() else { continue };
            let (r, rf) = (self.n_meshes + j, from.n_meshes + k);
            // The same twist `x − rest` in this model's working angles.
            let dx = self.pq[r] - from.pq[rf];
            let old = from.rows[rf];
            let row = &mut self.rows[r];
            row.rest = old.rest + dx;
            row.lo = old.lo + dx;
            row.hi = old.hi + dx;
            row.cap = old.cap;
            row.cap0 = old.cap0;
            self.contact[r] = from.contact[rf];
            self.v_rel_prev[r] = from.v_rel_prev[rf];
            // The slip-damping correction starts afresh (first order for a
            // step): its history is of the other model's damping matrix.
            if let Some(sd) = self.slip_damping[j].as_mut() {
                sd.was_slipping = false;
            }
        }
        if let (Some(cv), Some(cf)) = (self.converter.as_mut(), from.converter.as_ref()) {
            cv.w_prev = cf.w_prev;
        }
        self.set_load_inputs(&from.load_inputs());
        Ok(())
    }

    /// Evaluates every transmission error afresh at the state's angles (a set
    /// state, not a continued one) and moves its mesh's band there.
    fn start_mesh_errors(&mut self) {
        for te in &mut self.mesh_errors {
            let (theta, omega) = te.angle_and_speed(&self.q, &self.w);
            te.reset();
            te.set_turns(self.turns);
            te.evaluate(theta);
            te.omega_prev = omega;
            let (row, e, rate) = (te.row, te.e, te.slope * omega);
            self.rows[row].set_mesh_error(e, rate);
            self.error_span[row] = ErrorSpan::default();
        }
    }

    /// Each transmission error over the coming step: at its start the value
    /// the last step ended with, at its end the value at the driving gear's
    /// predicted angle `θ + h ω`. The bands stay at the start's until
    /// [`Stepper::move_mesh_bands`].
    fn advance_mesh_errors(&mut self, h: f64) {
        for te in &mut self.mesh_errors {
            let (theta, omega) = te.angle_and_speed(&self.q, &self.w);
            let (e0, slope0) = (te.e, te.slope);
            te.evaluate(theta + h * omega);
            // The speed at the end by linear extrapolation (second order),
            // for the contact damping's `c ė`.
            let omega_end = 2.0 * omega - te.omega_prev;
            te.omega_prev = omega;
            self.error_span[te.row] = ErrorSpan {
                e0,
                rate0: slope0 * omega,
                e1: te.e,
                slope1: te.slope,
                rate1: te.slope * omega_end,
            };
        }
    }

    /// Moves each erring mesh's band to its error at the end of the step.
    fn move_mesh_bands(&mut self) {
        for te in &self.mesh_errors {
            let rate = self.error_span[te.row].rate1;
            self.rows[te.row].set_mesh_error(te.e, rate);
        }
    }

    /// Mesh `mesh`'s transmission error, if it has one.
    fn mesh_error(&self, mesh: usize) -> Option<&MeshErrorK> {
        self.mesh_errors.iter().find(|te| te.row == mesh)
    }

    /// Mesh `mesh`'s static transmission error at the end of the last step, m (0 for a perfect mesh).
    pub fn mesh_error_m(&self, mesh: usize) -> f64 {
        self.mesh_error(mesh).map_or(0.0, |te| te.e)
    }

    /// Recomputes `pq` and `pw` from the state.
    fn project(&mut self) {
        let nb = self.nb;
        // Over whole blocks of `LANES`, not the padding to whole vectors:
        // `dot`'s partial sums then fall as they did before that padding.
        let n = self.n.div_ceil(LANES) * LANES;
        let (q, w) = (&self.q.as_flattened()[..n], &self.w.as_flattened()[..n]);
        for r in 0..PROJ {
            let row = match r {
                ROW_ENGINE => &self.engine_row,
                ROW_ROAD => &self.road_row,
                _ => &self.g_rows[r * nb..(r + 1) * nb],
            };
            let row = &row.as_flattened()[..n];
            self.pq[r] = dot(row, q);
            self.pw[r] = dot(row, w);
        }
    }

    #[inline]
    fn psi_row(&self, i: usize) -> &[f64] {
        &self.psi[i * self.n..(i + 1) * self.n]
    }

    /// Advances one step with the mean engine torque `mean_torque_nm` at the end of the step.
    ///
    /// Two passes over the coordinates: one builds the right-hand side (and its
    /// mesh projections), one writes the end state (and its projections); the
    /// active-set iteration between them works on M-vectors alone.
    pub fn step(&mut self, mean_torque_nm: f64) -> StepReport {
        let mut report = StepReport::default();
        self.step_into(mean_torque_nm, &mut report);
        report
    }

    /// [`Stepper::step`] with the report written into `report` (a loop
    /// that keeps it in place saves copying its some 330 bytes out of every
    /// step). Never inlined: it is far too large to gain from it, and the
    /// solver bench counts a step's instructions as this function's.
    #[inline(never)]
    pub fn step_into(&mut self, mean_torque_nm: f64, report: &mut StepReport) {
        #[cfg(target_arch = "x86_64")]
        if self.fused.is_some() {
            // SAFETY: `fused` is built only where `fused_step_available`
            // found AVX2 and FMA on this CPU.
            return unsafe { self.step_fused(mean_torque_nm, report) };
        }
        self.step_scalar(mean_torque_nm, report);
    }

    /// [`Stepper::step_into`] without the fused passes. A function of its
    /// own, so that the dispatch above is a few instructions: with this
    /// inlined, the fused step paid this path's frame (its saved registers
    /// and stack) every step.
    #[inline(never)]
    fn step_scalar(&mut self, mean_torque_nm: f64, report: &mut StepReport) {
        // Monomorphised per mesh count, so that every per-coordinate loop over
        // the meshes has its exact, constant length.
        // Without clutches every row is a mesh, and the row loops keep their
        // constant length (`CLUTCHES = false` compiles the clutch code out).
        match (self.rows.len(), self.n_meshes == self.rows.len()) {
            (0, _) => self.step_m::<0, false, false>(mean_torque_nm, report),
            (1, true) => self.step_m::<1, false, false>(mean_torque_nm, report),
            (2, true) => self.step_m::<2, false, false>(mean_torque_nm, report),
            (3, true) => self.step_m::<3, false, false>(mean_torque_nm, report),
            (_, true) => self.step_m::<MAX_MESHES, false, false>(mean_torque_nm, report),
            (1, false) => self.step_m::<1, true, false>(mean_torque_nm, report),
            (2, false) => self.step_m::<2, true, false>(mean_torque_nm, report),
            (3, false) => self.step_m::<3, true, false>(mean_torque_nm, report),
            (4, false) => self.step_m::<4, true, false>(mean_torque_nm, report),
            (5, false) => self.step_m::<5, true, false>(mean_torque_nm, report),
            (6, false) => self.step_m::<6, true, false>(mean_torque_nm, report),
            (_, false) => self.step_m::<MAX_ROWS, true, false>(mean_torque_nm, report),
        }
    }

    /// [`Stepper::step`] with the fused passes (`fused.rs`), compiled for AVX2
    /// and FMA: the whole step is inlined here, so its lane loops become
    /// AVX2 vectors and `mul_add` the FMA instruction.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn step_fused(&mut self, mean_torque_nm: f64, report: &mut StepReport) {
        match self.rows.len() {
            0 => self.step_m::<0, false, true>(mean_torque_nm, report),
            1 => self.step_m::<1, false, true>(mean_torque_nm, report),
            2 => self.step_m::<2, false, true>(mean_torque_nm, report),
            3 => self.step_m::<3, false, true>(mean_torque_nm, report),
            _ => self.step_m::<MAX_MESHES, false, true>(mean_torque_nm, report),
        }
    }

    /// One step over `M` rows; `FUSED`: with the fused passes (only for the
    /// trapezoidal rule without clutches, from [`Stepper::step_fused`]).
    #[inline(always)]
    fn step_m<const M: usize, const CLUTCHES: bool, const FUSED: bool>(
        &mut self,
        mean_torque_nm: f64,
        report: &mut StepReport,
    ) {
        let nb = self.nb;
        let m = M;
        let h = self.settings.step_s;
        // The fused step is built for the trapezoidal rule only: known here,
        // the other schemes' branches drop out of it.
        let scheme = if FUSED {
            Scheme::Trapezoidal
        } else {
            self.settings.scheme
        };
        debug_assert_eq!(scheme, self.settings.scheme);
        let bdf2_full = scheme == Scheme::Bdf2 && self.have_history;
        let vi = usize::from(bdf2_full);
        let beta = self.variants[vi].beta;
        if scheme == Scheme::Bdf2 && !bdf2_full {
            self.counts.order_one_steps += 1;
        }

        if self.braking || self.brake_dirty {
            self.update_brake_force();
        }
        let braking = self.braking;
        let extra = CLUTCHES && self.update_extra_force();
        // Start of the step, from the projections kept from the last one.
        let (x0, v0) = (self.pq, self.pw);
        let n_meshes = if CLUTCHES { self.n_meshes } else { M };
        for r in n_meshes..m {
            self.rows[r].set_clutch_band(self.contact[r], x0[r]);
        }
        let erring = !self.mesh_errors.is_empty();
        if erring {
            self.advance_mesh_errors(h);
        }
        // Cut once to the constant length, so that the mesh loops carry no bounds checks.
        let meshes = &self.rows[..M];
        let theta_e = self.pq[ROW_ENGINE];
        let road_t = self.road.at(self.pw[ROW_ROAD]);
        // Engine torque at the end: harmonics at the predicted engine angle, so
        // that the forcing keeps the scheme's order. The angle moves little per
        // step, so its sine and cosine are carried from the last step's.
        let te_end = self.harmonics.torque_nm_tracked_with::<FUSED>(
            &mut self.engine_angle,
            mean_torque_nm,
            theta_e + h * self.pw[ROW_ENGINE],
        ) + self.loads.engine_drag_nm(self.pw[ROW_ENGINE]);
        // x̂ = ĝᵀ q̂, exactly linear in the kept projections.
        let mut x_hat = [0.0; MAX_ROWS];
        for im in 0..m {
            x_hat[im] = match (scheme, bdf2_full) {
                (Scheme::Bdf2, true) => (4.0 * x0[im] - self.pq_prev[im]) / 3.0,
                (Scheme::Trapezoidal, _) => x0[im] + 0.5 * h * v0[im],
                _ => x0[im],
            };
        }

        // Every per-coordinate slice cut to `nb` blocks once, so that the loops
        // below index blocks without bounds checks.
        let g: [&[Block]; M] = std::array::from_fn(|r| &self.g_rows[r * nb..(r + 1) * nb]);
        let (pe, pr) = (&self.engine_row[..nb], &self.road_row[..nb]);

        // Trapezoidal: R(qₙ, ωₙ) needs the engine torque now and each mesh's defect f̃(x₀).
        // The torque now is the one the last step used at its end (harmonics at the
        // predicted angle, which differs from the reached one by O(h²)): one
        // harmonic evaluation per step instead of two, and the order is kept.
        let te0 = self.engine_torque_end_nm;
        let mut defect = [0.0; MAX_ROWS];
        for im in 0..m {
            let row = &meshes[im];
            if CLUTCHES && row.clutch {
                // A clutch's torque at the start is the one the last step ended with.
                let s0 = self.contact[im];
                let stuck = s0 == Contact::Free;
                defect[im] = row.clutch_defect0(s0, x0[im]) + row.damping(stuck) * v0[im];
                continue;
            }
            defect[im] = row.defect(x0[im]);
            // The contact damping's force at the start, `c v₀` while
            // touching (classified again only for a damped mesh).
            if row.c > 0.0 && row.classify(x0[im]) != Contact::Free {
                defect[im] += row.c * v0[im];
            }
        }
        // The fused step's per-step scalars: the engine's and the road's
        // weights in `y` (see `fused.rs`).
        let hh = 0.5 * h;
        let (s_e, s_r) = (hh * te0 + beta * te_end, (hh + beta) * road_t);

        // Pass 1: q̂, a, and y = D⁻¹ (a + β (ψᵀT_end − λ q̂)), with z = ĝᵀ y.
        let mut z = [0.0; MAX_ROWS];
        if FUSED {
            // z from the state's dot products and constants; no y.
            let f = self
                .fused
                .as_ref()
                .expect("the fused step has its coefficients");
            #[cfg(target_arch = "x86_64")]
            let zd: [f64; M] = if self.zd_valid {
                std::array::from_fn(|r| self.zd[r])
            } else {
                // SAFETY: `FUSED` steps run only inside `step_fused`, compiled
                // for AVX2 and FMA, which `fused_step_available` found.
                unsafe { f.z_dots::<M>(fused::v4(&self.w), fused::v4(&self.q)) }
            };
            #[cfg(not(target_arch = "x86_64"))]
            let zd: [f64; M] = unreachable!("the fused step runs on x86-64 only");
            for r in 0..M {
                let mut zr = zd[r] + s_r * f.hr[r];
                for k in 0..M {
                    zr -= f.hh_h[r][k] * defect[k];
                }
                if braking {
                    zr += f.gbf[r];
                }
                // The engine torque last: its harmonics end the longest chain
                // of the step (the angle from the last step's end state).
                z[r] = zr + s_e * f.he[r];
            }
        } else {
            let var = &self.variants[vi];
            let (q, w, qp, wp) = (
                &self.q[..nb],
                &self.w[..nb],
                &self.q_prev[..nb],
                &self.w_prev[..nb],
            );
            let (q_hat, y) = (&mut self.q_hat[..nb], &mut self.y[..nb]);
            let (d, lambda, inv_d) = (&self.d[..nb], &self.lambda[..nb], &var.inv_d[..nb]);
            let bf = &self.brake_force[..nb];
            // One loop per scheme (the branch outside it), each ending in the
            // shared `y = D⁻¹ (a + β t)` and its mesh projections; `a_qh` gives
            // coordinate (block c, lane l)'s `a` and `q̂`.
            let (be, te, rt) = (beta, te_end, road_t);
            let mut zl = [[0.0; LANES]; M];
            // A macro rather than a closure taking a closure, so that each scheme's
            // loop is compiled (and vectorised) with its `a_qh` inlined.
            macro_rules! pass1 {
                (|$c:ident, $l:ident| $a_qh:expr, $bf:expr) => {
                    for $c in 0..nb {
                        let (mut yb, mut qhb) = ([0.0; LANES], [0.0; LANES]);
                        for $l in 0..LANES {
                            let (a, qh) = $a_qh;
                            let t = te * pe[$c][$l] + rt * pr[$c][$l] + $bf - lambda[$c][$l] * qh;
                            yb[$l] = inv_d[$c][$l] * (a + be * t);
                            qhb[$l] = qh;
                        }
                        for r in 0..M {
                            for l in 0..LANES {
                                zl[r][l] += g[r][$c][l] * yb[l];
                            }
                        }
                        q_hat[$c] = qhb;
                        y[$c] = yb;
                    }
                };
            }
            // Each scheme's loop once with the brakes' forcing and once without,
            // where the term is `−0.0` (`x + (−0.0)` is `x` for every `x`, so the
            // compiler drops it): the unbraked path does not pay for the brakes.
            macro_rules! schemes {
                (|$c:ident, $l:ident| $bf0:expr, $bf:expr) => {
                    match (scheme, bdf2_full) {
                        (Scheme::Bdf2, true) => pass1!(
                            |$c, $l| {
                                (
                                    (4.0 * w[$c][$l] - wp[$c][$l]) / 3.0,
                                    (4.0 * q[$c][$l] - qp[$c][$l]) / 3.0,
                                )
                            },
                            $bf
                        ),
                        (Scheme::Trapezoidal, _) => pass1!(
                            |$c, $l| {
                                let mut mesh = 0.0;
                                for r in 0..M {
                                    mesh += g[r][$c][$l] * defect[r];
                                }
                                let r = te0 * pe[$c][$l] + rt * pr[$c][$l] + $bf0
                                    - d[$c][$l] * w[$c][$l]
                                    - lambda[$c][$l] * q[$c][$l]
                                    - mesh;
                                (w[$c][$l] + hh * r, q[$c][$l] + hh * w[$c][$l])
                            },
                            $bf
                        ),
                        _ => pass1!(|$c, $l| (w[$c][$l], q[$c][$l]), $bf),
                    }
                };
            }
            if extra {
                // The converter's forcing and the slip-damping corrections
                // differ at the start and the end of the step (both with the
                // brakes' in them).
                let (xf0, xf1) = (&self.xf0[..nb], &self.xf1[..nb]);
                schemes!(|c, l| xf0[c][l], xf1[c][l]);
            } else if braking {
                schemes!(|c, l| bf[c][l], bf[c][l]);
            } else {
                schemes!(|c, l| -0.0, -0.0);
            }
            for r in 0..M {
                z[r] = lane_sum(&zl[r]);
            }
        }

        // The start's defects are in `z`: the erring meshes' bands move to the step's end.
        if erring {
            self.move_mesh_bands();
        }
        let meshes = &self.rows[..M];
        // Active-set iteration on the end-of-step contact states.
        let mut guess = [Contact::Free; MAX_ROWS];
        for im in 0..m {
            guess[im] = meshes[im].classify(x0[im] + h * v0[im]);
        }
        let mut settled = false;
        let mut end = EndState::default();
        for _ in 0..self.settings.max_active_set_iterations.max(1) {
            self.counts.active_set_iterations += 1;
            end = self.end_state::<M, CLUTCHES>(vi, &guess, &x_hat, &z);
            if end.next[..m] == guess[..m] {
                settled = true;
                break;
            }
            guess = end.next;
        }
        if !settled {
            self.counts.active_set_fallbacks += 1;
            if let Some((g, e)) = self.exhaustive::<M, CLUTCHES>(vi, &x_hat, &z) {
                guess = g;
                end = e;
            } else {
                end = self.end_state::<M, CLUTCHES>(vi, &guess, &x_hat, &z);
            }
        }

        // Pass 2: ω_end = y + D⁻¹ Σ ĝ coef, q_end = q̂ + β ω_end, and their projections.
        std::mem::swap(&mut self.q, &mut self.q_prev);
        std::mem::swap(&mut self.w, &mut self.w_prev);
        // Only BDF2's predictor reads the last projections.
        if scheme == Scheme::Bdf2 {
            self.pq_prev = self.pq;
        }
        if FUSED {
            let f = self
                .fused
                .as_ref()
                .expect("the fused step has its coefficients");
            let forcing = fused::Forcing::<M> {
                s_e,
                s_r,
                u: std::array::from_fn(|r| end.coef[r] - hh * defect[r]),
            };
            let (w0, q0) = (fused::v4(&self.w_prev), fused::v4(&self.q_prev));
            let (w1, q1) = (fused::v4_mut(&mut self.w), fused::v4_mut(&mut self.q));
            // Counted from the state's setting, not from t = 0: a run set
            // at ten hours then does what one set at ten seconds does.
            let resync = self.since_set.is_multiple_of(fused::RESYNC_STEPS);
            self.since_set += 1;
            // SAFETY: as for `z_dots` above.
            #[cfg(target_arch = "x86_64")]
            let p = unsafe {
                match (braking, resync) {
                    (true, true) => f.advance::<M, true, true>(w0, q0, w1, q1, &forcing),
                    (true, false) => f.advance::<M, true, false>(w0, q0, w1, q1, &forcing),
                    (false, true) => f.advance::<M, false, true>(w0, q0, w1, q1, &forcing),
                    (false, false) => f.advance::<M, false, false>(w0, q0, w1, q1, &forcing),
                }
            };
            #[cfg(not(target_arch = "x86_64"))]
            let p: fused::Projections<M> = unreachable!("the fused step runs on x86-64 only");
            self.zd[..M].copy_from_slice(&p.zd);
            self.zd_valid = true;
            if resync {
                self.pq[..M].copy_from_slice(&p.pq);
                self.pw[..M].copy_from_slice(&p.pw);
            } else {
                self.pq[..M].copy_from_slice(&end.x[..M]);
                self.pw[..M].copy_from_slice(&end.v[..M]);
            }
            self.pq[ROW_ENGINE] = p.qe;
            self.pw[ROW_ENGINE] = p.we;
            self.pw[ROW_ROAD] = p.wr;
        } else {
            let var = &self.variants[vi];
            let g: [&[Block]; M] = std::array::from_fn(|r| &self.g_rows[r * nb..(r + 1) * nb]);
            let (pe, pr) = (&self.engine_row[..nb], &self.road_row[..nb]);
            let (q, w) = (&mut self.q[..nb], &mut self.w[..nb]);
            let (q_hat, y, inv_d) = (&self.q_hat[..nb], &self.y[..nb], &var.inv_d[..nb]);
            // One partial sum per lane for every projection.
            let (mut pql, mut pwl) = ([[0.0; LANES]; M], [[0.0; LANES]; M]);
            let (mut qe, mut we, mut wr) = ([0.0; LANES], [0.0; LANES], [0.0; LANES]);
            for c in 0..nb {
                let (mut wb, mut qb) = ([0.0; LANES], [0.0; LANES]);
                for l in 0..LANES {
                    let mut mesh = 0.0;
                    for r in 0..M {
                        mesh += g[r][c][l] * end.coef[r];
                    }
                    wb[l] = y[c][l] + inv_d[c][l] * mesh;
                    qb[l] = q_hat[c][l] + beta * wb[l];
                }
                for l in 0..LANES {
                    for r in 0..M {
                        pql[r][l] += g[r][c][l] * qb[l];
                        pwl[r][l] += g[r][c][l] * wb[l];
                    }
                    qe[l] += pe[c][l] * qb[l];
                    we[l] += pe[c][l] * wb[l];
                    wr[l] += pr[c][l] * wb[l];
                }
                w[c] = wb;
                q[c] = qb;
            }
            let (mut pq, mut pw) = ([0.0; PROJ], [0.0; PROJ]);
            for r in 0..M {
                pq[r] = lane_sum(&pql[r]);
                pw[r] = lane_sum(&pwl[r]);
            }
            pq[ROW_ENGINE] = lane_sum(&qe);
            pw[ROW_ENGINE] = lane_sum(&we);
            pw[ROW_ROAD] = lane_sum(&wr);
            self.pq = pq;
            self.pw = pw;
        }
        // The start time, for impacts only.
        let t0 = self.time_s();
        self.step_index += 1;
        self.counts.steps += 1;
        self.mean_torque_nm = mean_torque_nm;
        self.engine_torque_end_nm = te_end;

        // Contact changes and raw impacts.
        *report = StepReport::default();
        for im in 0..n_meshes {
            let (old, new) = (self.contact[im], guess[im]);
            // Whether the previous step, too, started free (then the free-flight
            // acceleration of the teeth follows from its start velocity).
            let prev_free = self.prev_started_free[im];
            let v_prev = self.v_rel_prev[im];
            // The teeth's motion relative to the flanks, `y = x − e` (`x`
            // itself for a perfect mesh, whose error span is zero).
            let yv0 = v0[im] - self.error_span[im].rate0;
            self.v_rel_prev[im] = yv0;
            self.prev_started_free[im] = old == Contact::Free;
            if old == new {
                continue;
            }
            report.switched = true;
            self.counts.contact_switches += 1;
            if new == Contact::Free {
                self.left_flank[im] = old;
            } else {
                let left = if old == Contact::Free {
                    self.left_flank[im]
                } else {
                    old
                };
                let edge = new.sign() * self.rows[im].half_lash;
                let sp = self.error_span[im];
                let (y0, y1) = (x0[im] - sp.e0, self.pq[im] - sp.e1);
                let yv1 = match self.mesh_error(im) {
                    Some(te) if sp.slope1 != 0.0 => {
                        self.pw[im] - sp.slope1 * self.omega(te.driving)
                    }
                    _ => self.pw[im],
                };
                let (tau, v) = if old == Contact::Free {
                    let a0 = if prev_free { (yv0 - v_prev) / h } else { 0.0 };
                    free_flight_crossing(y0, yv0, a0, h, edge)
                } else {
                    None
                }
                .unwrap_or_else(|| hermite_crossing(y0, yv0, y1, yv1, h, edge));
                report.impacts[im] = Some(RawImpact {
                    mesh: im,
                    t_s: t0 + tau * h,
                    flank: new,
                    left,
                    velocity_m_s: v.abs(),
                });
                self.left_flank[im] = new;
            }
            self.contact[im] = new;
        }
        // Clutch lock-ups and break-aways, located inside the step.
        for r in n_meshes..m {
            let (old, new) = (self.contact[r], guess[r]);
            let row = self.rows[r];
            self.rows[r].cap0 = row.cap;
            let v_prev = self.v_rel_prev[r];
            self.v_rel_prev[r] = v0[r];
            if old == new {
                continue;
            }
            report.switched = true;
            self.contact[r] = new;
            // A direct reversal (an open clutch, or one slipping at almost no
            // capacity) passes no stuck state: not a transition.
            if old != Contact::Free && new != Contact::Free {
                continue;
            }
            let tau = if old == Contact::Free {
                // Break-away: the spring's torque reaches the capacity, both
                // taken linear over the step.
                let sign = new.sign();
                let g0 = sign * row.k * (x0[r] - row.rest) - row.cap0;
                let g1 = sign * row.k * (self.pq[r] - row.rest) - row.cap;
                zero_crossing(g0, g1)
            } else if old.sign() * v0[r] > 0.0 {
                // Lock-up: the slip speed reaches zero in this step.
                zero_crossing(v0[r], self.pw[r])
            } else {
                // The slider goes on while the step's mean slip is forward, so
                // a slip speed that reached zero late in the last step locks
                // up in this one: the crossing lies in the last step.
                zero_crossing(v_prev, v0[r]) - 1.0
            };
            let torque = row.cap0 + tau * (row.cap - row.cap0);
            self.counts.clutch_transitions += 1;
            report.clutches[r - n_meshes] = Some(ClutchTransition {
                clutch: r - n_meshes,
                t_s: t0 + tau * h,
                from: clutch_state(old),
                to: clutch_state(new),
                torque_nm: if old == Contact::Free {
                    new.sign()
                } else {
                    old.sign()
                } * torque,
            });
        }
        // BDF2 lowers its order right after a contact change: the history spans a kink.
        self.have_history = scheme == Scheme::Bdf2 && !report.switched;
        self.rebase();
    }

    /// End-of-step mesh states implied by a guess, with M×M products only.
    #[inline(always)]
    fn end_state<const M: usize, const CLUTCHES: bool>(
        &self,
        vi: usize,
        guess: &[Contact; MAX_ROWS],
        x_hat: &[f64; MAX_ROWS],
        z: &[f64; MAX_ROWS],
    ) -> EndState {
        let m = M;
        let var = &self.variants[vi];
        let beta = var.beta;
        let w = &var.w[self.bits(guess, m)];
        // Cut once to the constant length, so that the mesh loops carry no bounds checks.
        let meshes = &self.rows[..M];
        let mut br = [0.0; MAX_ROWS];
        for im in 0..m {
            br[im] = beta * meshes[im].r::<CLUTCHES>(guess[im], x_hat[im]);
        }
        // v = ĝᵀ D⁻¹ RHS = z + H β r.
        let mut v = [0.0; MAX_ROWS];
        for a in 0..m {
            v[a] = z[a];
            for b in 0..m {
                v[a] += var.h[a][b] * br[b];
            }
        }
        // Woodbury correction over the free meshes: ω = D⁻¹RHS + U W v (W is zero off the free set).
        let mut out = EndState::default();
        for a in 0..m {
            let mut wa = 0.0;
            for b in 0..m {
                wa += w[a][b] * v[b];
            }
            out.coef[a] = br[a] + wa;
        }
        for a in 0..m {
            let mut gw = v[a];
            for b in 0..m {
                gw += var.h[a][b] * (out.coef[b] - br[b]);
            }
            out.v[a] = gw;
            out.x[a] = x_hat[a] + beta * gw;
            out.next[a] = meshes[a].classify(out.x[a]);
        }
        out
    }

    /// The unique self-consistent contact set, by trying all 3^M.
    fn exhaustive<const M: usize, const CLUTCHES: bool>(
        &self,
        vi: usize,
        x_hat: &[f64; MAX_ROWS],
        z: &[f64; MAX_ROWS],
    ) -> Option<([Contact; MAX_ROWS], EndState)> {
        let m = M;
        let total = 3usize.pow(m as u32);
        (0..total).find_map(|mut code| {
            let mut g = [Contact::Free; MAX_ROWS];
            for gi in g.iter_mut().take(m) {
                *gi = [Contact::Coast, Contact::Free, Contact::Drive][code % 3];
                code /= 3;
            }
            let e = self.end_state::<M, CLUTCHES>(vi, &g, x_hat, z);
            (e.next[..m] == g[..m]).then_some((g, e))
        })
    }

    /// The spring-bit pattern of a set of states (bit set = the row's spring
    /// engaged): a bit per row off its middle state, with the clutches' bits
    /// flipped (a clutch's spring acts in its middle state, stuck).
    #[inline]
    fn bits(&self, s: &[Contact; MAX_ROWS], m: usize) -> usize {
        (0..m)
            .filter(|&i| s[i] != Contact::Free)
            .fold(0, |acc, i| acc | (1 << i))
            ^ self.clutch_bits
    }

    /// Removes whole engine turns from the rigid-body coordinate (see the module docs).
    #[inline(always)]
    fn rebase(&mut self) {
        // Inside [0, 0.99·2π) the quotient's floor is certainly zero: a compare
        // per step, inlined, instead of a call, a division and a floor (NaN
        // takes the full path).
        if !(0.0..0.99 * TWO_PI).contains(&self.pq[ROW_ENGINE]) {
            self.rebase_turns();
        }
    }

    #[cold]
    #[inline(never)]
    fn rebase_turns(&mut self) {
        // The rigid coordinate moves: the fused step's dot products are
        // taken afresh (its coefficient there is zero, but a model whose
        // first mode were not rigid would not keep that).
        self.zd_valid = false;
        let turns = (self.pq[ROW_ENGINE] / TWO_PI).floor();
        if turns != 0.0 {
            let r = self.rigid_mode;
            let (rb, rl) = (r / LANES, r % LANES);
            let dq = turns * self.turn_q;
            self.q[rb][rl] -= dq;
            self.q_prev[rb][rl] -= dq;
            // Only the engine row sees the rigid coordinate (the mesh rows are
            // exactly zero there), and the rows outside the base, whose
            // displacement, rest and band move together (no twist changes).
            let de = self.engine_row[rb][rl] * dq;
            self.pq[ROW_ENGINE] -= de;
            self.pq_prev[ROW_ENGINE] -= de;
            for r in self.n_meshes..self.rows.len() {
                if !self.rows[r].base {
                    let dx = self.g_rows[r * self.nb + rb][rl] * dq;
                    self.pq[r] -= dx;
                    self.pq_prev[r] -= dx;
                    let row = &mut self.rows[r];
                    row.rest -= dx;
                    row.lo -= dx;
                    row.hi -= dx;
                }
            }
            self.turns += turns as i64;
            // A non-integer engine order sees whole turns (a half order changes sign).
            self.harmonics.set_whole_turns(self.turns);
            // So does a mesh angle (a turn is not a whole number of teeth).
            for te in &mut self.mesh_errors {
                te.set_turns(self.turns);
            }
        }
    }

    /// Simulated time, s (step index × step, so it never accumulates rounding).
    #[inline]
    pub fn time_s(&self) -> f64 {
        // Through i64 (exact below 2⁶³ steps): SSE2 converts signed integers in one
        // instruction, unsigned ones in a branchy sequence.
        (self.step_index as i64) as f64 * self.settings.step_s
    }

    /// Steps taken since time zero (including any start offset).
    pub fn step_index(&self) -> u64 {
        self.step_index
    }

    /// Whole engine turns removed from the working angles so far (see the module docs).
    pub fn turns(&self) -> i64 {
        self.turns
    }

    /// Working angle of coordinate `i`, rad: the absolute angle less whole engine turns along the rigid-body shape.
    #[inline]
    pub fn theta(&self, i: usize) -> f64 {
        dot(self.psi_row(i), &self.q.as_flattened()[..self.n])
    }

    /// Absolute angle of coordinate `i`, rad.
    pub fn theta_abs(&self, i: usize) -> f64 {
        self.theta(i) + TWO_PI * self.turns as f64 * self.rigid_shape[i]
    }

    /// Coordinate `i`'s geared speed per unit engine speed (the rigid-body shape).
    pub fn rigid_ratio(&self, i: usize) -> f64 {
        self.rigid_shape[i]
    }

    /// Speed of coordinate `i`, rad/s.
    #[inline]
    pub fn omega(&self, i: usize) -> f64 {
        dot(self.psi_row(i), &self.w.as_flattened()[..self.n])
    }

    /// Speeds of coordinates `i` and `j`, rad/s: [`Stepper::omega`]'s, bit
    /// for bit, in one pass over the modal speeds (an offline run watches
    /// two coordinates every step for the shuffle).
    #[inline]
    pub fn omega_pair(&self, i: usize, j: usize) -> (f64, f64) {
        dot2(
            self.psi_row(i),
            self.psi_row(j),
            &self.w.as_flattened()[..self.n],
        )
    }

    /// The engine's speed and the road load's, rad/s, as the step keeps
    /// them for its forcing and road load (no sum over the modes: the
    /// fused step's own four-way sums, the other kernels' dot products). The
    /// road load's is the mean over its coordinates.
    #[inline]
    pub fn engine_and_road_speeds(&self) -> (f64, f64) {
        (self.pw[ROW_ENGINE], self.pw[ROW_ROAD])
    }

    /// Absolute angles and speeds of the first `theta.len()` coordinates
    /// (at most [`Stepper::dof`]), written in place: each value is
    /// [`Stepper::theta_abs`]'s and [`Stepper::omega`]'s, bit for bit, at a
    /// fraction of the calls' cost (a trace row takes every coordinate).
    pub fn state_abs_into(&self, theta: &mut [f64], omega: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if self.fused.is_some() {
            // SAFETY: a fused step is built only where `fused_step_available`
            // found AVX2 and FMA.
            return unsafe { self.state_abs_into_avx2(theta, omega) };
        }
        self.state_abs_sums(theta, omega);
    }

    /// [`Stepper::state_abs_into`] compiled for AVX2 (a group of coordinates
    /// a register): the same operations, so the same bits.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn state_abs_into_avx2(&self, theta: &mut [f64], omega: &mut [f64]) {
        self.state_abs_sums(theta, omega);
    }

    #[inline(always)]
    fn state_abs_sums(&self, theta: &mut [f64], omega: &mut [f64]) {
        let n = self.n;
        let (q, w) = (&self.q.as_flattened()[..n], &self.w.as_flattened()[..n]);
        let (qc, qr) = q.as_chunks::<4>();
        let (wc, wr) = w.as_chunks::<4>();
        let count = n.min(theta.len()).min(omega.len());
        // `theta_abs`'s `TWO_PI * turns * shape` is `(TWO_PI * turns) * shape`.
        let turns = TWO_PI * self.turns as f64;
        // `dot`'s sums for `STATE_GROUP` coordinates side by side, mode by
        // mode: partial sum `j mod 4` over whole chunks of four modes from
        // +0, the remainder from −0 (as `Sum`), then `(a₀ + a₁) + (a₂ + a₃) +
        // tail`. The same products added in the same order, so the same
        // bits; a trace row of the baseline costs 752 instructions so, where
        // a `dot` per coordinate and value had cost 1 484 (callgrind).
        // Only the groups that hold one of the first `count` coordinates.
        let groups = self.psi_groups.chunks_exact(n.max(1));
        for (g, cols) in groups.take(count.div_ceil(STATE_GROUP)).enumerate() {
            let (cc, cr) = cols.as_chunks::<4>();
            let (mut aq, mut aw) = ([[0.0; STATE_GROUP]; 4], [[0.0; STATE_GROUP]; 4]);
            for ((c4, q4), w4) in cc.iter().zip(qc).zip(wc) {
                for p in 0..4 {
                    for k in 0..STATE_GROUP {
                        aq[p][k] += c4[p][k] * q4[p];
                        aw[p][k] += c4[p][k] * w4[p];
                    }
                }
            }
            let (mut tq, mut tw) = ([-0.0; STATE_GROUP], [-0.0; STATE_GROUP]);
            for ((c, &qj), &wj) in cr.iter().zip(qr).zip(wr) {
                for k in 0..STATE_GROUP {
                    tq[k] += c[k] * qj;
                    tw[k] += c[k] * wj;
                }
            }
            let i0 = g * STATE_GROUP;
            for k in 0..STATE_GROUP.min(count - i0) {
                let i = i0 + k;
                let sum = |a: &[[f64; STATE_GROUP]; 4], t: &[f64; STATE_GROUP]| {
                    (a[0][k] + a[1][k]) + (a[2][k] + a[3][k]) + t[k]
                };
                theta[i] = sum(&aq, &tq) + turns * self.rigid_shape[i];
                omega[i] = sum(&aw, &tw);
            }
        }
    }

    /// Working angles and speeds of every coordinate, written in place (no allocation).
    pub fn state_into(&self, theta: &mut [f64], omega: &mut [f64]) {
        for i in 0..self.n.min(theta.len()).min(omega.len()) {
            theta[i] = self.theta(i);
            omega[i] = self.omega(i);
        }
    }

    /// Current contact state of each mesh.
    pub fn contact(&self) -> &[Contact] {
        &self.contact[..self.n_meshes]
    }

    /// Number of clutches.
    pub fn clutch_count(&self) -> usize {
        self.rows.len() - self.n_meshes
    }

    /// Clutch `i`'s state.
    pub fn clutch_state(&self, i: usize) -> ClutchState {
        clutch_state(self.contact[self.n_meshes + i])
    }

    /// Clutch `i`'s slip speed, driving less driven, rad/s.
    pub fn clutch_slip_rad_s(&self, i: usize) -> f64 {
        self.pw[self.n_meshes + i]
    }

    /// The torque clutch `i` carries, N·m (positive from driving to driven).
    pub fn clutch_torque_nm(&self, i: usize) -> f64 {
        let r = self.n_meshes + i;
        let row = &self.rows[r];
        row.clutch_torque(self.contact[r], self.pq[r], self.pw[r], row.cap0)
    }

    /// Clutch `i`'s torque capacity in force, N·m.
    pub fn clutch_capacity_nm(&self, i: usize) -> f64 {
        self.rows[self.n_meshes + i].cap
    }

    /// Sets clutch `i`'s torque capacity at the end of the next step (and on,
    /// until set again), N·m; the step ramps from the capacity at its start.
    /// Negative values count as 0. Allocation-free; no matrix changes.
    pub fn set_clutch_capacity(&mut self, i: usize, capacity_nm: f64) {
        self.rows[self.n_meshes + i].cap = capacity_nm.max(0.0);
    }

    /// Mesh relative displacement, m.
    pub fn x_rel_m(&self, mesh: usize) -> f64 {
        self.pq[mesh]
    }

    /// Mesh relative velocity, m/s.
    pub fn v_rel_m_s(&self, mesh: usize) -> f64 {
        self.pw[mesh]
    }

    /// Mean engine torque of the last step, N·m.
    pub fn mean_torque_nm(&self) -> f64 {
        self.mean_torque_nm
    }

    /// The engine's mean torque and its drag at the end of the last step
    /// (what it drives with, without its orders), N·m.
    pub fn engine_mean_torque_nm(&self) -> f64 {
        self.mean_torque_nm + self.loads.engine_drag_nm(self.pw[ROW_ENGINE])
    }

    /// Engine torque with harmonics (and the engine's drag) at the current state, N·m.
    pub fn engine_torque_nm(&self) -> f64 {
        self.harmonics
            .torque_nm(self.mean_torque_nm, self.pq[ROW_ENGINE])
            + self.loads.engine_drag_nm(self.pw[ROW_ENGINE])
    }

    /// Sets the brake torques and the grade from now on (they hold until set again).
    ///
    /// Allocation-free: the road load is re-prepared for the grade only when
    /// the grade changes, the brakes' forcing when a torque changes.
    pub fn set_load_inputs(&mut self, inputs: &LoadInputs) {
        if inputs.grade_pct != self.grade_pct {
            self.road = self.loads.road(self.road_constant_nm, inputs.grade_pct);
            self.grade_pct = inputs.grade_pct;
        }
        let nbk = self.loads.brakes.len();
        if inputs.brake_nm[..nbk] != self.brake_nm[..nbk] {
            self.brake_nm[..nbk].copy_from_slice(&inputs.brake_nm[..nbk]);
            self.braking = self.brake_nm[..nbk].iter().any(|&t| t != 0.0);
            self.brake_dirty = true;
        }
    }

    /// The loads as configured (brake shares, default grade, drag).
    pub fn loads(&self) -> &Loads {
        &self.loads
    }

    /// The load inputs in force.
    pub fn load_inputs(&self) -> LoadInputs {
        LoadInputs {
            brake_nm: self.brake_nm,
            grade_pct: self.grade_pct,
        }
    }

    /// The forcings evaluated from the speeds, at the start of the step
    /// (from the speeds now) and at its end (from speeds extrapolated
    /// linearly from the last step, second order like the harmonics'
    /// predicted angle), with the brakes' added: the converter's torques, and
    /// for each slipping clutch the correction that keeps the modal damping
    /// off its slip. Returns whether there is any (else the step takes the
    /// brakes' forcing alone). Allocation-free.
    fn update_extra_force(&mut self) -> bool {
        let n = self.n;
        let nb = self.nb;
        let w = &self.w.as_flattened()[..n];
        let mut any = false;
        for (ic, sd) in self.slip_damping.iter_mut().enumerate() {
            let Some(sd) = sd.as_mut() else { continue };
            let slipping = self.contact[self.n_meshes + ic] != Contact::Free;
            if !slipping {
                sd.was_slipping = false;
                continue;
            }
            let now = (
                dot(&sd.du_tilde.as_flattened()[..n], w),
                self.pw[self.n_meshes + ic] / sd.gu,
            );
            if !sd.was_slipping {
                sd.prev = now;
            }
            sd.end = (2.0 * now.0 - sd.prev.0, 2.0 * now.1 - sd.prev.1);
            sd.now = now;
            sd.prev = now;
            sd.was_slipping = true;
            any = true;
        }
        if self.converter.is_none() && !any {
            return false;
        }
        // Every term as (modal direction, coefficient at the start, at the
        // end), then one fused pass over the coordinates.
        const TERMS: usize = 2 + 2 * MAX_CLUTCHES;
        let empty: &[Block] = &[];
        let mut terms: [(&[Block], f64, f64); TERMS] = [(empty, 0.0, 0.0); TERMS];
        let mut k = 0;
        if let Some(cv) = self.converter.as_mut() {
            let (wp, wt) = (
                dot(&cv.pump_row.as_flattened()[..n], w),
                dot(&cv.turbine_row.as_flattened()[..n], w),
            );
            let (wp_prev, wt_prev) = cv.w_prev;
            cv.w_prev = (wp, wt);
            let t0 = cv.tc.torques(wp, wt);
            let t1 = cv.tc.torques(2.0 * wp - wp_prev, 2.0 * wt - wt_prev);
            terms[0] = (&cv.pump_row[..nb], t0.pump_nm, t1.pump_nm);
            terms[1] = (&cv.turbine_row[..nb], t0.turbine_nm, t1.turbine_nm);
            k = 2;
        }
        for (ic, sd) in self.slip_damping.iter().enumerate() {
            let Some(sd) = sd.as_ref().filter(|sd| sd.was_slipping) else {
                continue;
            };
            // −ΔC ω = g̃ aᵀω + a g̃ᵀω − s g̃ g̃ᵀω (a = C u), in modal coordinates,
            // with g̃'s coefficient divided by gᵀu to use the row's own ĝ.
            let coef = |(pa, pg): (f64, f64)| ((pa - sd.s * pg) / sd.gu, pg);
            let ((cg0, ca0), (cg1, ca1)) = (coef(sd.now), coef(sd.end));
            let r = self.n_meshes + ic;
            terms[k] = (&self.g_rows[r * nb..(r + 1) * nb], cg0, cg1);
            terms[k + 1] = (&sd.du_tilde[..nb], ca0, ca1);
            k += 2;
        }
        let terms = &terms[..k];
        let bf = &self.brake_force[..nb];
        let (xf0, xf1) = (&mut self.xf0[..nb], &mut self.xf1[..nb]);
        for c in 0..nb {
            let (mut a0, mut a1) = (bf[c], bf[c]);
            for &(row, c0, c1) in terms {
                for l in 0..LANES {
                    a0[l] += c0 * row[c][l];
                    a1[l] += c1 * row[c][l];
                }
            }
            xf0[c] = a0;
            xf1[c] = a1;
        }
        true
    }

    /// The converter's torques and speed ratio at the current state (`None` without one).
    pub fn converter_torques(&self) -> Option<crate::plant::model::ConverterTorques> {
        let tc = &self.converter.as_ref()?.tc;
        Some(tc.torques(self.omega(tc.pump), self.omega(tc.turbine)))
    }

    /// Recomputes the brakes' modal forcing when a torque or the sign of a
    /// braked coordinate's speed changed (the sign flips only around a standstill).
    fn update_brake_force(&mut self) {
        let n = self.n;
        let w = &self.w.as_flattened()[..n];
        let mut changed = self.brake_dirty;
        for b in 0..self.loads.brakes.len() {
            let speed = dot(&self.brake_rows[b * n..(b + 1) * n], w);
            let sign = crate::plant::model::assembly::signum0(speed);
            if sign != self.brake_sign[b] {
                self.brake_sign[b] = sign;
                changed = true;
            }
        }
        if !changed {
            return;
        }
        self.brake_dirty = false;
        let bf = self.brake_force.as_flattened_mut();
        bf.iter_mut().for_each(|v| *v = 0.0);
        for b in 0..self.loads.brakes.len() {
            let t = -self.brake_sign[b] * self.brake_nm[b];
            if t == 0.0 {
                continue;
            }
            for (v, r) in bf.iter_mut().zip(&self.brake_rows[b * n..(b + 1) * n]) {
                *v += t * r;
            }
        }
        if let Some(f) = &mut self.fused {
            f.set_brake_force(&self.brake_force, &self.variants[0].inv_d);
        }
    }

    /// The step that runs: `fused avx2+fma` or `scalar` (see [`Kernel`]).
    pub fn kernel_name(&self) -> &'static str {
        if self.fused.is_some() {
            "fused avx2+fma"
        } else {
            "scalar"
        }
    }

    /// Work counts so far.
    pub fn counts(&self) -> SolverCounts {
        self.counts
    }

    /// The settings in force.
    pub fn settings(&self) -> SolverSettings {
        self.settings
    }

    /// Number of coordinates.
    pub fn dof(&self) -> usize {
        self.n
    }

    /// True when every modal angle and speed is finite (then so is every physical one).
    pub fn is_finite(&self) -> bool {
        // Read from the engine's angle and speed, which every step keeps for
        // its forcing: each modal value enters them with a finite weight, and
        // `x · c` is NaN or infinite for a NaN or infinite `x` whatever `c`
        // (0 included), as is every sum it enters. So they are finite exactly
        // when every modal value is, short of the sum itself overflowing
        // (which would fail the next step anyway). A pass over the state had
        // cost a run alone 48 instructions a step (callgrind).
        self.pq[ROW_ENGINE] * 0.0 + self.pw[ROW_ENGINE] * 0.0 == 0.0
    }
}

/// Replaces the eigensolver's rigid-body column of the mass-normalised `ψ` by
/// the exact geared shape `u / √(uᵀIu)` and makes the flexible columns
/// I-orthogonal to it again.
///
/// The eigensolver's rigid vector is off by ~ε·λ_max/λ_shuffle (~1e-12 here),
/// so the mean engine torque and the road load, balanced exactly along `u`,
/// left a modal force on the rigid coordinate: a spurious acceleration of
/// ~1.5e-11 rad/s² that never decays, 5e-7 rad/s of engine speed and 0.01 rad
/// of engine phase after ten hours of cruise. Along the exact `u` the balance
/// holds to the rounding of the ratios themselves.
fn exact_rigid_mode(
    psi: &mut nalgebra::DMatrix<f64>,
    inertia: &nalgebra::DVector<f64>,
    u: &nalgebra::DVector<f64>,
) {
    let n = psi.nrows();
    let norm = (0..n).map(|i| inertia[i] * u[i] * u[i]).sum::<f64>().sqrt();
    // Keep the eigensolver's orientation.
    let along: f64 = (0..n).map(|i| psi[(i, 0)] * inertia[i] * u[i]).sum();
    let sign = if along < 0.0 { -1.0 } else { 1.0 };
    for i in 0..n {
        psi[(i, 0)] = sign * u[i] / norm;
    }
    for c in 1..n {
        let proj: f64 = (0..n).map(|i| psi[(i, 0)] * inertia[i] * psi[(i, c)]).sum();
        for i in 0..n {
            psi[(i, c)] -= proj * psi[(i, 0)];
        }
    }
}

/// The end of a step under one contact guess.
#[derive(Debug, Clone, Copy, Default)]
struct EndState {
    /// Weight of `U_m` in ω_end.
    coef: [f64; MAX_ROWS],
    /// Mesh displacement and velocity at the end.
    x: [f64; MAX_ROWS],
    v: [f64; MAX_ROWS],
    /// Contact states they imply.
    next: [Contact; MAX_ROWS],
}

#[cfg(test)]
mod tests {
    use super::{dot, dot2};

    /// `dot2` is two `dot`s bit for bit, whatever the length's remainder
    /// modulo four, for signed zeros too (a sum's start value shows there).
    #[test]
    fn dot2_is_two_dots_bit_for_bit() {
        let mut seed = 0x2545_f491_u64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for n in 0..=13 {
            for zeros in [false, true] {
                let mut v = |z: f64| -> Vec<f64> {
                    (0..n)
                        .map(|_| if zeros { z } else { next() * 1e3 })
                        .collect()
                };
                let (a, b, c) = (v(-0.0), v(0.0), v(-0.0));
                let (x, y) = dot2(&a, &b, &c);
                assert_eq!(x.to_bits(), dot(&a, &c).to_bits(), "n = {n}");
                assert_eq!(y.to_bits(), dot(&b, &c).to_bits(), "n = {n}");
            }
        }
    }
}

#[cfg(test)]
mod state {
    use super::{Kernel, Stepper, LANES};

    /// `state_abs_into` is `theta_abs` and `omega` bit for bit, for three
    /// model sizes (whole groups of coordinates and remainders), with the
    /// fused and the scalar kernel, for a prefix of the coordinates too, and
    /// after whole turns were taken out.
    #[test]
    fn state_abs_into_is_theta_abs_and_omega_bit_for_bit() {
        let configs = [
            None,
            Some("hil-configs/vehicle/two-wheels.toml"),
            Some("hil-configs/vehicle/torque-converter.toml"),
        ];
        let mut sizes = Vec::new();
        for path in configs {
            let path = path.map(|p| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(p));
            // The fused kernel's stepper sums compiled for AVX2, the scalar's not.
            for kernel in [Kernel::Auto, Kernel::Scalar] {
                let mut cfg =
                    crate::config::load_or_embedded(path.as_deref(), &[]).expect("a config");
                cfg.solver.kernel = kernel;
                // Started as a run starts, at the scenario's engine speed.
                let (mut st, _) = crate::offline::sim::ScenarioRun::new(&cfg)
                    .expect("its run")
                    .into_start()
                    .expect("no gearbox");
                let n = st.dof();
                sizes.push(n);
                for k in 0..20_000 {
                    st.step(if k < 10_000 { 40.0 } else { 160.0 });
                    if k % 5000 != 4999 {
                        continue;
                    }
                    for len in [n, n - 1, 1] {
                        let (mut theta, mut omega) = (vec![f64::NAN; len], vec![f64::NAN; len]);
                        st.state_abs_into(&mut theta, &mut omega);
                        for i in 0..len {
                            let at = format!("{kernel:?}, coordinate {i} of {n}");
                            assert_eq!(theta[i].to_bits(), st.theta_abs(i).to_bits(), "θ: {at}");
                            assert_eq!(omega[i].to_bits(), st.omega(i).to_bits(), "ω: {at}");
                        }
                    }
                }
                assert!(
                    st.turns() != 0,
                    "{n} coordinates: the engine should have turned"
                );
            }
        }
        sizes.sort_unstable();
        sizes.dedup();
        assert_eq!(sizes.len(), 3, "three sizes: {sizes:?}");
    }

    /// One NaN or infinite modal angle or speed, wherever it is and whatever
    /// its weight in the engine's projections, makes the state non-finite
    /// (as read after the step that made it).
    #[test]
    fn one_non_finite_modal_value_is_seen() {
        let cfg = crate::config::load_or_embedded(None, &[]).expect("the embedded baseline");
        for kernel in [Kernel::Auto, Kernel::Scalar] {
            let settings = super::SolverSettings {
                kernel,
                ..cfg.solver
            };
            let fresh = Stepper::new(&cfg.model, settings).expect("the baseline's stepper");
            assert!(fresh.is_finite());
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                for (speed, j) in (0..fresh.dof()).flat_map(|j| [(false, j), (true, j)]) {
                    let mut st = fresh.clone();
                    let v = if speed { &mut st.w } else { &mut st.q };
                    v[j / LANES][j % LANES] = bad;
                    st.zd_valid = false;
                    st.step(50.0);
                    assert!(
                        !st.is_finite(),
                        "{kernel:?}: {bad} in mode {j}'s {} was not seen",
                        if speed { "speed" } else { "angle" }
                    );
                }
            }
        }
    }
}
