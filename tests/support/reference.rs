//! A tight-tolerance reference integration of the driveline equations, independent
//! of the fixed-step solver, and the comparison of a fixed-step run against it.
//!
//! Shared by `tests/accuracy_reference.rs`, `examples/accuracy.rs` and
//! `benches/solver.rs` through `#[path = "..."] mod reference;`, so every user
//! sees the same reference and the same metrics. Data enters as a checked
//! [`RunConfig`]; the equations are taken from [`driveline_hil::offline::export::export`]
//! (the document another tool would re-simulate from), not from the stepper.
//!
//! # Method
//! diffsol's variable-order BDF (the NDF variant of MATLAB's ode15s, the
//! paper's solver) on the first-order form `y = [θ, ω]`,
//! `θ̇ = ω`, `I ω̇ = T(t, θ_e) − C ω − K_shafts θ − Σ_m g_m F_m`, with
//! `g_m` the mesh direction (`+r_driving` on the driving, `−r_driven` on the
//! driven coordinate, eq. (6)) and a **hybrid** treatment of the dead zone
//! (eq. (5), continuous form, `docs/paper.md`):
//!
//! - every mesh carries a discrete contact state (drive flank, free, coast
//!   flank); while it holds, the mesh force is the smooth linear branch
//!   `F = k (x_rel ∓ lash/2)` or 0, so each integration segment is smooth and
//!   the error control sees no kink;
//! - root functions `x_rel ∓ lash/2` (two per mesh) locate every edge crossing
//!   to ~100 ulp in time on the solver's dense output; the state is moved back
//!   to the root, the contact state switched, the Jacobian refreshed, and the
//!   method restarted at order 1;
//! - the solver also stops at every kink of the piecewise-linear mean torque
//!   and restarts there.
//!
//! The Jacobian is given exactly (mesh stiffness of the current branch,
//! derivative of the engine harmonics). The road load `−torque_nm·sign(ω)` is
//! taken as constant: the run fails if the road coordinate's speed changes sign
//! (it does not on any scenario studied; add a root at `ω_road = 0` if one needs it).
//!
//! Each contact re-entry becomes a [`RawImpact`] (time = root, velocity =
//! `|v_rel|` at the root, flank hit, flank last left) in a one-impact
//! [`StepReport`], fed through the crate's own [`ClunkDetector`], so clunk
//! events are formed by exactly the logic the real-time node uses.
//!
//! Friction clutches get the same hybrid treatment: each carries a branch
//! (stuck, slipping forward, slipping backward) and, while stuck, the rest
//! angle of its spring. Stuck, the torque is the spring and its damping; the
//! roots `k (x − rest) ∓ capacity(t)` locate the break-away. Slipping, the
//! torque is `±capacity(t)`; the root `ẋ = 0` locates the lock-up, where the
//! rest is set so that the spring carries the capacity (continuous torque).
//! Each becomes a [`ClutchTransition`] at the root's time, and the solver
//! also stops at every kink of a capacity profile.
//!
//! Explicit Runge–Kutta (diffsol's Tsitouras 5(4)) with the same hybrid driver
//! is available as [`Method::Tsit45`]: an independent method family, used to
//! check the reference itself (BDF and RK agreeing at tight tolerance leaves
//! little room for a shared error).

#![allow(dead_code)] // each user of this shared module needs a different part of it

use std::cell::Cell;

use diffsol::{
    NalgebraLU, NalgebraMat, NalgebraVec, OdeBuilder, OdeEquations, OdeSolverConfig,
    OdeSolverMethod, OdeSolverStopReason, Vector,
};
use driveline_hil::config::RunConfig;
use driveline_hil::offline::sim::SimResult;
use driveline_hil::plant::clunk::{ClunkDetector, ClunkEvent, ClunkNotice, Sided};
use driveline_hil::plant::limits::MAX_CLUTCHES;
use driveline_hil::plant::model::forcing::PiecewiseLinear;
use driveline_hil::plant::model::{Harmonic, TorqueConverter};
use driveline_hil::plant::solver::{
    ClutchState, ClutchTransition, Contact, RawImpact, StepReport, MAX_MESHES,
};

/// Which adaptive method integrates the segments.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// diffsol BDF/NDF, orders 1–5 (the reference).
    Bdf,
    /// diffsol Tsitouras 5(4) explicit Runge–Kutta (a cross-check of the reference).
    Tsit45,
}

impl Method {
    /// Name for tables.
    pub fn name(self) -> &'static str {
        match self {
            Method::Bdf => "diffsol BDF",
            Method::Tsit45 => "diffsol Tsit45",
        }
    }
}

/// Settings of a reference run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceSettings {
    /// Integration method.
    pub method: Method,
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance on every angle (rad) and speed (rad/s).
    pub atol: f64,
    /// Speeds are sampled every this many seconds (0: no samples), s.
    pub sample_dt_s: f64,
}

impl Default for ReferenceSettings {
    /// BDF at `rtol = atol = 1e-12`, sampled every 40 µs (a common multiple of
    /// every step of the accuracy study, so fixed-step traces land on the same times).
    fn default() -> Self {
        Self {
            method: Method::Bdf,
            rtol: 1e-12,
            atol: 1e-12,
            sample_dt_s: 4e-5,
        }
    }
}

/// Speeds of every coordinate on a uniform time grid.
#[derive(Debug, Clone, Default)]
pub struct Samples {
    /// Coordinates per row.
    pub n: usize,
    /// Sample times, s.
    pub t_s: Vec<f64>,
    /// Speeds, row-major (rows × n), rad/s.
    pub omega_rad_s: Vec<f64>,
}

impl Samples {
    /// Speed of coordinate `c` in every row, rad/s.
    pub fn omega_of(&self, c: usize) -> impl Iterator<Item = f64> + '_ {
        self.omega_rad_s.iter().skip(c).step_by(self.n).copied()
    }
}

/// Work counts of a reference run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReferenceCounts {
    /// Accepted adaptive steps (all segments).
    pub steps: usize,
    /// Newton iterations (BDF; 0 for the explicit method).
    pub nonlinear_iterations: usize,
    /// Rejected steps (error test failures).
    pub error_test_failures: usize,
    /// Edge crossings located (contact switches).
    pub roots: usize,
    /// Restarts at kinks of the mean torque.
    pub torque_kinks: usize,
}

/// The outcome of a reference run.
#[derive(Debug, Clone)]
pub struct ReferenceResult {
    /// Mesh names, in mesh index order.
    pub mesh_names: Vec<String>,
    /// Clunk events in order of their first impact.
    pub events: Vec<ClunkEvent>,
    /// Every contact re-entry, in time order.
    pub impacts: Vec<RawImpact>,
    /// Every clutch lock-up and break-away, in time order.
    pub clutch_transitions: Vec<ClutchTransition>,
    /// Raw contact re-entries per mesh (as the detector counts them).
    pub raw_impacts: Vec<u64>,
    /// Sampled speeds.
    pub samples: Samples,
    /// Work counts.
    pub counts: ReferenceCounts,
    /// End time, s.
    pub t_end_s: f64,
}

/// Why a reference run failed.
#[derive(Debug)]
pub enum ReferenceError {
    /// The model could not give its equations.
    Model(driveline_hil::plant::model::ModelError),
    /// diffsol refused or failed.
    Diffsol(diffsol::DiffsolError),
    /// The road coordinate reversed, which the constant road-load branch does not model.
    RoadReversed(f64),
    /// More meshes than the solver's fixed buffers (the detector's too).
    TooManyMeshes(usize),
}

impl std::fmt::Display for ReferenceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReferenceError::Model(e) => write!(f, "model: {e}"),
            ReferenceError::Diffsol(e) => write!(f, "diffsol: {e}"),
            ReferenceError::RoadReversed(t) => {
                write!(f, "the road coordinate reversed at t = {t} s")
            }
            ReferenceError::TooManyMeshes(m) => write!(f, "{m} meshes, at most {MAX_MESHES}"),
        }
    }
}

impl std::error::Error for ReferenceError {}

impl From<diffsol::DiffsolError> for ReferenceError {
    fn from(e: diffsol::DiffsolError) -> Self {
        ReferenceError::Diffsol(e)
    }
}

#[derive(Debug, Clone, Copy)]
struct MeshEq {
    i: usize,
    j: usize,
    ri: f64,
    rj: f64,
    k: f64,
    half: f64,
    /// Transmission error: teeth, and `(order, amplitude, phase)` per
    /// harmonic, the first `n_te` of them (none: a perfect mesh).
    teeth: f64,
    te: [(f64, f64, f64); 8],
    n_te: usize,
}

impl MeshEq {
    fn x(&self, v: &[f64]) -> f64 {
        self.ri * v[self.i] - self.rj * v[self.j]
    }
    /// The transmission error at the driving gear's angle in `theta`, m.
    fn e(&self, theta: &[f64]) -> f64 {
        let phi = self.teeth * theta[self.i];
        self.te[..self.n_te]
            .iter()
            .map(|&(n, a, p)| a * (n * phi + p).sin())
            .sum()
    }
    /// `de/dθ_driving`, m/rad.
    fn slope(&self, theta: &[f64]) -> f64 {
        let phi = self.teeth * theta[self.i];
        self.te[..self.n_te]
            .iter()
            .map(|&(n, a, p)| a * n * self.teeth * (n * phi + p).cos())
            .sum()
    }
    /// The teeth's displacement against the flanks' middle, `y = x − e`.
    fn y(&self, theta: &[f64]) -> f64 {
        self.x(theta) - self.e(theta)
    }
    /// Its rate `ẏ = ẋ − e'(θ) ω_driving`.
    fn y_rate(&self, theta: &[f64], omega: &[f64]) -> f64 {
        self.x(omega) - self.slope(theta) * omega[self.i]
    }
    /// Stiffness of the branch for contact state `s`.
    fn k_of(&self, s: Contact) -> f64 {
        if s == Contact::Free {
            0.0
        } else {
            self.k
        }
    }
    /// Force on the branch for contact state `s` at `y = x − e` (eq. (5), continuous form).
    fn force(&self, s: Contact, y: f64) -> f64 {
        self.k_of(s) * (y - s.sign() * self.half)
    }
}

#[derive(Debug, Clone)]
struct ClutchEq {
    a: usize,
    b: usize,
    ratio: f64,
    in_base: bool,
    k: f64,
    c: f64,
    c_stuck: f64,
    capacity: PiecewiseLinear,
    /// The slip motion `u`, `C u` and `s = uᵀCu` (empty `u`: none).
    u: Vec<f64>,
    cu: Vec<f64>,
    s: f64,
}

impl ClutchEq {
    /// Adds `−(C' − C) v` of this clutch while it slips to `acc`
    /// (`C' = QᵀCQ`, `Q = 1 − u g̃ᵀ`, `g̃ = g/(gᵀu)`: the export's `slip_shape`).
    fn slip_damping(&self, v: &[f64], acc: &mut [f64]) {
        if self.u.is_empty() {
            return;
        }
        let av: f64 = self.cu.iter().zip(v).map(|(a, x)| a * x).sum();
        let gu = self.x(&self.u);
        let gv = self.x(v) / gu;
        let coef_g = av - self.s * gv;
        acc[self.a] += coef_g / gu;
        acc[self.b] -= self.ratio * coef_g / gu;
        for (a, cu) in acc.iter_mut().zip(&self.cu) {
            *a += cu * gv;
        }
    }

    fn new(c: &driveline_hil::offline::export::ClutchExport, cm: &[f64], n: usize) -> Self {
        let u = c.slip_shape.clone();
        let a: Vec<f64> = if u.is_empty() {
            Vec::new()
        } else {
            (0..n)
                .map(|i| (0..n).map(|j| cm[i * n + j] * u[j]).sum())
                .collect()
        };
        let s = u.iter().zip(&a).map(|(x, y)| x * y).sum();
        Self {
            a: c.driving,
            b: c.driven,
            ratio: c.ratio,
            in_base: c.in_base,
            k: c.stiffness_nm_per_rad,
            c: c.viscous_nm_s_per_rad,
            c_stuck: c.stuck_damping_nm_s_per_rad,
            capacity: PiecewiseLinear::new(
                c.capacity_profile_nm.iter().map(|p| (p[0], p[1])).collect(),
            ),
            u,
            cu: a,
            s,
        }
    }

    fn x(&self, v: &[f64]) -> f64 {
        v[self.a] - self.ratio * v[self.b]
    }
    /// Torque in branch `s` (rest `rest`) at time `t`.
    fn torque(&self, s: ClutchState, rest: f64, t: f64, x: f64, v: f64) -> f64 {
        match s {
            ClutchState::Stuck => self.k * (x - rest) + (self.c + self.c_stuck) * v,
            ClutchState::SlipForward => self.capacity.at(t) + self.c * v,
            ClutchState::SlipBackward => -self.capacity.at(t) + self.c * v,
        }
    }
}

/// The discrete state of every piecewise element: the integration branch.
#[derive(Debug, Clone, Copy)]
struct Mode {
    mesh: [Contact; MAX_MESHES],
    clutch: [ClutchState; MAX_CLUTCHES],
    rest: [f64; MAX_CLUTCHES],
}

/// The equations of `export`, in the form the integrator needs.
struct Equations {
    n: usize,
    inv_inertia: Vec<f64>,
    /// C, row-major.
    c: Vec<f64>,
    /// K_shafts (the export's full stiffness less every mesh), row-major.
    k_shafts: Vec<f64>,
    meshes: Vec<MeshEq>,
    clutches: Vec<ClutchEq>,
    converters: Vec<TorqueConverter>,
    harmonics: Vec<Harmonic>,
    engine: usize,
    road: usize,
    road_nm: f64,
    road_sign: f64,
    profile: PiecewiseLinear,
}

impl Equations {
    fn from_export(e: &driveline_hil::offline::export::ModelExport) -> Self {
        let n = e.inertia_kg_m2.len();
        let mut k_shafts: Vec<f64> = e.stiffness_nm_per_rad.iter().flatten().copied().collect();
        let meshes: Vec<MeshEq> = e
            .meshes
            .iter()
            .map(|m| {
                let hs = m
                    .transmission_error
                    .as_ref()
                    .map_or(&[][..], |te| &te.harmonics[..]);
                let mut te = [(0.0, 0.0, 0.0); 8];
                for (t, &(n, a, p)) in te.iter_mut().zip(hs) {
                    *t = (f64::from(n), a, p);
                }
                MeshEq {
                    i: m.driving,
                    j: m.driven,
                    ri: m.r_driving_m,
                    rj: m.r_driven_m,
                    k: m.stiffness_n_per_m,
                    half: 0.5 * m.lash_m,
                    teeth: m
                        .transmission_error
                        .as_ref()
                        .map_or(0.0, |te| f64::from(te.teeth)),
                    te,
                    n_te: hs.len(),
                }
            })
            .collect();
        for m in &meshes {
            k_shafts[m.i * n + m.i] -= m.k * m.ri * m.ri;
            k_shafts[m.j * n + m.j] -= m.k * m.rj * m.rj;
            k_shafts[m.i * n + m.j] += m.k * m.ri * m.rj;
            k_shafts[m.j * n + m.i] += m.k * m.ri * m.rj;
        }
        let cmat: Vec<f64> = e.damping_nms_per_rad.iter().flatten().copied().collect();
        let clutches: Vec<ClutchEq> = e
            .clutches
            .iter()
            .map(|c| ClutchEq::new(c, &cmat, n))
            .collect();
        for c in clutches.iter().filter(|c| c.in_base) {
            let r = c.ratio;
            k_shafts[c.a * n + c.a] -= c.k;
            k_shafts[c.b * n + c.b] -= c.k * r * r;
            k_shafts[c.a * n + c.b] += c.k * r;
            k_shafts[c.b * n + c.a] += c.k * r;
        }
        let road = e.road_load.coordinate;
        let w0 = e.initial_state.omega_rad_s[road];
        Self {
            n,
            inv_inertia: e.inertia_kg_m2.iter().map(|i| 1.0 / i).collect(),
            c: e.damping_nms_per_rad.iter().flatten().copied().collect(),
            k_shafts,
            meshes,
            clutches,
            converters: e
                .torque_converters
                .iter()
                .map(|c| {
                    TorqueConverter::new(
                        c.name.clone(),
                        c.pump,
                        c.turbine,
                        c.capacity_factor.iter().map(|p| (p[0], p[1])).collect(),
                        c.torque_ratio.iter().map(|p| (p[0], p[1])).collect(),
                    )
                })
                .collect(),
            harmonics: e
                .engine
                .harmonics
                .iter()
                .map(|h| Harmonic {
                    order: h.order,
                    amplitude: h.amplitude,
                })
                .collect(),
            engine: e.engine.coordinate,
            road,
            road_nm: e.road_load.torque_nm,
            road_sign: if w0 > 0.0 {
                1.0
            } else if w0 < 0.0 {
                -1.0
            } else {
                0.0
            },
            profile: PiecewiseLinear::new(
                e.mean_torque_profile_nm
                    .iter()
                    .map(|p| (p[0], p[1]))
                    .collect(),
            ),
        }
    }

    /// `ẏ = f(t, y)` with the meshes on the branches `mode`.
    fn rhs(&self, mode: &Mode, t: f64, y: &[f64], dy: &mut [f64]) {
        let n = self.n;
        let (theta, omega) = y.split_at(n);
        dy[..n].copy_from_slice(omega);
        let acc = &mut dy[n..];
        for (i, a) in acc.iter_mut().enumerate() {
            let c = &self.c[i * n..(i + 1) * n];
            let k = &self.k_shafts[i * n..(i + 1) * n];
            let mut s = 0.0;
            for q in 0..n {
                s += c[q] * omega[q] + k[q] * theta[q];
            }
            *a = -s;
        }
        let te = self.profile.at(t)
            * (1.0
                + self
                    .harmonics
                    .iter()
                    .map(|h| h.amplitude * (h.order * theta[self.engine]).sin())
                    .sum::<f64>());
        acc[self.engine] += te;
        acc[self.road] -= self.road_sign * self.road_nm;
        for (m, me) in self.meshes.iter().enumerate() {
            let f = me.force(mode.mesh[m], me.y(theta));
            acc[me.i] -= me.ri * f;
            acc[me.j] += me.rj * f;
        }
        for (k, c) in self.clutches.iter().enumerate() {
            let tq = c.torque(mode.clutch[k], mode.rest[k], t, c.x(theta), c.x(omega));
            acc[c.a] -= tq;
            acc[c.b] += c.ratio * tq;
            if mode.clutch[k] != ClutchState::Stuck {
                c.slip_damping(omega, acc);
            }
        }
        for tc in &self.converters {
            let t = tc.torques(omega[tc.pump], omega[tc.turbine]);
            acc[tc.pump] += t.pump_nm;
            acc[tc.turbine] += t.turbine_nm;
        }
        for (a, ii) in acc.iter_mut().zip(&self.inv_inertia) {
            *a *= ii;
        }
    }

    /// `J v` of [`Self::rhs`].
    fn jac_v(&self, mode: &Mode, t: f64, y: &[f64], v: &[f64], out: &mut [f64]) {
        let n = self.n;
        let theta = &y[..n];
        let (vt, vw) = v.split_at(n);
        out[..n].copy_from_slice(vw);
        let acc = &mut out[n..];
        for (i, a) in acc.iter_mut().enumerate() {
            let c = &self.c[i * n..(i + 1) * n];
            let k = &self.k_shafts[i * n..(i + 1) * n];
            let mut s = 0.0;
            for q in 0..n {
                s += c[q] * vw[q] + k[q] * vt[q];
            }
            *a = -s;
        }
        let dte = self.profile.at(t)
            * self
                .harmonics
                .iter()
                .map(|h| h.amplitude * h.order * (h.order * theta[self.engine]).cos())
                .sum::<f64>();
        acc[self.engine] += dte * vt[self.engine];
        for (m, me) in self.meshes.iter().enumerate() {
            let df = me.k_of(mode.mesh[m]) * (me.x(vt) - me.slope(theta) * vt[me.i]);
            acc[me.i] -= me.ri * df;
            acc[me.j] += me.rj * df;
        }
        for (k, c) in self.clutches.iter().enumerate() {
            let dt = match mode.clutch[k] {
                ClutchState::Stuck => c.k * c.x(vt) + (c.c + c.c_stuck) * c.x(vw),
                _ => c.c * c.x(vw),
            };
            acc[c.a] -= dt;
            acc[c.b] += c.ratio * dt;
            if mode.clutch[k] != ClutchState::Stuck {
                c.slip_damping(vw, acc);
            }
        }
        let omega = &y[n..];
        for tc in &self.converters {
            let j = tc.jacobian(omega[tc.pump], omega[tc.turbine]);
            let (dp, dt) = (vw[tc.pump], vw[tc.turbine]);
            acc[tc.pump] += j[0][0] * dp + j[0][1] * dt;
            acc[tc.turbine] += j[1][0] * dp + j[1][1] * dt;
        }
        for (a, ii) in acc.iter_mut().zip(&self.inv_inertia) {
            *a *= ii;
        }
    }

    /// Two roots per mesh: `x − lash/2` and `x + lash/2`; two per clutch:
    /// stuck, the spring's torque less and plus the capacity; slipping, the
    /// slip speed (and a constant).
    fn roots(&self, mode: &Mode, t: f64, y: &[f64], g: &mut [f64]) {
        for (m, me) in self.meshes.iter().enumerate() {
            let x = me.y(&y[..self.n]);
            g[2 * m] = x - me.half;
            g[2 * m + 1] = x + me.half;
        }
        let base = 2 * self.meshes.len();
        for (k, c) in self.clutches.iter().enumerate() {
            if mode.clutch[k] == ClutchState::Stuck {
                let spring = c.k * (c.x(&y[..self.n]) - mode.rest[k]);
                let cap = c.capacity.at(t);
                g[base + 2 * k] = spring - cap;
                g[base + 2 * k + 1] = spring + cap;
            } else {
                g[base + 2 * k] = c.x(&y[self.n..]);
                g[base + 2 * k + 1] = 1.0;
            }
        }
    }

    /// Contact state from the displacement, as the stepper classifies it.
    fn classify(me: &MeshEq, x: f64) -> Contact {
        if x >= me.half {
            Contact::Drive
        } else if x <= -me.half {
            Contact::Coast
        } else {
            Contact::Free
        }
    }
}

/// Runs the config's scenario with the reference integrator.
pub fn run(cfg: &RunConfig, s: &ReferenceSettings) -> Result<ReferenceResult, ReferenceError> {
    let ex = driveline_hil::offline::export::export(cfg).map_err(ReferenceError::Model)?;
    let eq = Equations::from_export(&ex);
    if eq.meshes.len() > MAX_MESHES {
        return Err(ReferenceError::TooManyMeshes(eq.meshes.len()));
    }
    let n = eq.n;
    let mode = Cell::new(Mode {
        mesh: [Contact::Free; MAX_MESHES],
        clutch: [ClutchState::Stuck; MAX_CLUTCHES],
        rest: [0.0; MAX_CLUTCHES],
    });
    let mut y0: Vec<f64> = ex.initial_state.theta_rad.clone();
    y0.extend_from_slice(&ex.initial_state.omega_rad_s);
    let problem = OdeBuilder::<NalgebraMat<f64>>::new()
        .rtol(s.rtol)
        .atol(vec![s.atol; 2 * n])
        .t0(0.0)
        .h0(1e-7)
        .rhs_implicit(
            |y: &[f64], _p: &[f64], t: f64, dy: &mut [f64]| eq.rhs(&mode.get(), t, y, dy),
            |y: &[f64], _p: &[f64], t: f64, v: &[f64], out: &mut [f64]| {
                eq.jac_v(&mode.get(), t, y, v, out)
            },
        )
        .init(
            |_p: &[f64], _t: f64, y: &mut [f64]| y.copy_from_slice(&y0),
            2 * n,
        )
        .root(
            |y: &[f64], _p: &[f64], t: f64, g: &mut [f64]| eq.roots(&mode.get(), t, y, g),
            2 * eq.meshes.len() + 2 * eq.clutches.len(),
        )
        .build()?;
    let driver = Driver::new(
        cfg,
        &eq,
        &mode,
        &ex.initial_state.theta_rad,
        &ex.initial_state.omega_rad_s,
        s,
    );
    match s.method {
        Method::Bdf => driver.drive(problem.bdf::<NalgebraLU<f64>>()?),
        Method::Tsit45 => driver.drive(problem.tsit45()?),
    }
}

/// The hybrid loop around any diffsol method.
struct Driver<'e> {
    eq: &'e Equations,
    mode: &'e Cell<Mode>,
    left: [Contact; MAX_MESHES],
    clutch_transitions: Vec<ClutchTransition>,
    detector: ClunkDetector,
    mesh_names: Vec<String>,
    t_end: f64,
    kinks: Vec<f64>,
    sample_dt: f64,
    next_sample: usize,
    samples: Samples,
    impacts: Vec<RawImpact>,
    events: Vec<ClunkEvent>,
    counts: ReferenceCounts,
}

impl<'e> Driver<'e> {
    fn new(
        cfg: &RunConfig,
        eq: &'e Equations,
        mode: &'e Cell<Mode>,
        theta0: &[f64],
        omega0: &[f64],
        s: &ReferenceSettings,
    ) -> Self {
        let mut m0 = [Contact::Free; MAX_MESHES];
        let mut left = [Contact::Drive; MAX_MESHES];
        for (m, me) in eq.meshes.iter().enumerate() {
            m0[m] = Equations::classify(me, me.y(theta0));
            // As the stepper: a mesh starting in its lash has left the drive flank.
            if m0[m] != Contact::Free {
                left[m] = m0[m];
            }
        }
        // Clutches as the stepper starts them: slipping the way their sides'
        // speeds differ, else stuck with the spring at rest at zero twist
        // unless the operating point's torque exceeds the capacity.
        let mut clutch = [ClutchState::Stuck; MAX_CLUTCHES];
        let mut rest = [0.0; MAX_CLUTCHES];
        for (k, c) in eq.clutches.iter().enumerate() {
            let slip = c.x(omega0);
            // A clutch outside the base's stiffness rests where it stands.
            rest[k] = if c.in_base { 0.0 } else { c.x(theta0) };
            let spring = c.k * (c.x(theta0) - rest[k]);
            let cap = c.capacity.at(0.0);
            clutch[k] = if slip > 0.0 || (slip == 0.0 && spring >= cap) {
                ClutchState::SlipForward
            } else if slip < 0.0 || (slip == 0.0 && spring <= -cap) {
                ClutchState::SlipBackward
            } else {
                ClutchState::Stuck
            };
        }
        mode.set(Mode {
            mesh: m0,
            clutch,
            rest,
        });
        let t_end = cfg.scenario.duration_s;
        let mut kinks: Vec<f64> = eq
            .profile
            .points()
            .iter()
            .map(|p| p.0)
            .chain(
                eq.clutches
                    .iter()
                    .flat_map(|c| c.capacity.points().iter().map(|p| p.0)),
            )
            .filter(|&t| t > 0.0 && t < t_end)
            .collect();
        kinks.sort_by(f64::total_cmp);
        kinks.dedup();
        Self {
            eq,
            mode,
            left,
            clutch_transitions: Vec::new(),
            detector: ClunkDetector::new(&cfg.model, cfg.clunk),
            mesh_names: cfg
                .model
                .powertrain
                .meshes
                .iter()
                .map(|m| m.name.clone())
                .collect(),
            t_end,
            kinks,
            sample_dt: s.sample_dt_s,
            next_sample: 0,
            samples: Samples {
                n: eq.n,
                ..Samples::default()
            },
            impacts: Vec::new(),
            events: Vec::new(),
            counts: ReferenceCounts::default(),
        }
    }

    /// Interpolates every sample time up to `t` (the solver's dense output covers its last step).
    fn sample_to<'a, E, S>(&mut self, solver: &S, t: f64) -> Result<(), ReferenceError>
    where
        E: OdeEquations<T = f64, V = NalgebraVec<f64>> + 'a,
        S: OdeSolverMethod<'a, E>,
    {
        if self.sample_dt <= 0.0 {
            return Ok(());
        }
        let n = self.eq.n;
        loop {
            let ts = self.next_sample as f64 * self.sample_dt;
            // Grid points a rounding error past the end still belong to the run.
            if ts > t + 1e-9 * self.sample_dt || ts > self.t_end + 1e-9 * self.sample_dt {
                return Ok(());
            }
            let y = solver.interpolate(ts.min(t))?;
            self.samples.t_s.push(ts);
            self.samples.omega_rad_s.extend((0..n).map(|i| y[n + i]));
            self.next_sample += 1;
        }
    }

    fn drive<'a, E, S>(mut self, mut solver: S) -> Result<ReferenceResult, ReferenceError>
    where
        E: OdeEquations<T = f64, V = NalgebraVec<f64>> + 'a,
        S: OdeSolverMethod<'a, E>,
    {
        *solver.config_mut().as_base_mut().maximum_number_timesteps = usize::MAX;
        let mut stops: Vec<f64> = self.kinks.clone();
        stops.push(self.t_end);
        let mut stop = 0;
        solver.set_stop_time(stops[stop])?;
        // t = 0 itself.
        self.sample_to(&solver, 0.0)?;
        let n = self.eq.n;
        loop {
            match solver.step()? {
                OdeSolverStopReason::InternalTimestep => {
                    let t = solver.state().t;
                    self.sample_to(&solver, t)?;
                }
                OdeSolverStopReason::TstopReached => {
                    let t = solver.state().t;
                    self.sample_to(&solver, t)?;
                    stop += 1;
                    if stop == stops.len() {
                        break;
                    }
                    self.counts.torque_kinks += 1;
                    // The forcing has a kink: touching the state makes diffsol restart at order 1.
                    let _ = solver.state_mut();
                    solver.set_stop_time(stops[stop])?;
                }
                OdeSolverStopReason::RootFound(t_root, _) => {
                    self.sample_to(&solver, t_root)?;
                    solver.state_mut_back(t_root)?;
                    let y: Vec<f64> = solver.state().y.clone_as_vec();
                    self.switch(&y, t_root);
                    // Refresh the Jacobian for the new branch; the modified state restarts at order 1.
                    let st = solver.state_clone();
                    solver.set_state(st);
                }
            }
            let w = solver.state().y[n + self.eq.road];
            if w * self.eq.road_sign <= 0.0 {
                return Err(ReferenceError::RoadReversed(solver.state().t));
            }
        }
        let stats = solver.get_statistics();
        self.counts.steps = stats.number_of_steps;
        self.counts.nonlinear_iterations = stats.number_of_nonlinear_solver_iterations;
        self.counts.error_test_failures = stats.number_of_error_test_failures;
        let mut events = std::mem::take(&mut self.events);
        self.detector.finish(|note| {
            if let ClunkNotice::Closed(ev) = note {
                events.push(ev);
            }
        });
        events.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        Ok(ReferenceResult {
            mesh_names: self.mesh_names,
            events,
            impacts: self.impacts,
            clutch_transitions: self.clutch_transitions,
            raw_impacts: self.detector.raw_impacts().to_vec(),
            samples: self.samples,
            counts: self.counts,
            t_end_s: self.t_end,
        })
    }

    /// Contact switches at a located root, with the stepper's bookkeeping of the flank last left.
    fn switch(&mut self, y: &[f64], t: f64) {
        let n = self.eq.n;
        let mut mode = self.mode.get();
        let mut report = StepReport::default();
        for (k, c) in self.eq.clutches.iter().enumerate() {
            let (x, v) = (c.x(&y[..n]), c.x(&y[n..]));
            let cap = c.capacity.at(t);
            let old = mode.clutch[k];
            let new = match old {
                ClutchState::Stuck => {
                    let spring = c.k * (x - mode.rest[k]);
                    if spring >= cap * (1.0 - 1e-9) && v >= 0.0 {
                        ClutchState::SlipForward
                    } else if spring <= -cap * (1.0 - 1e-9) && v <= 0.0 {
                        ClutchState::SlipBackward
                    } else {
                        old
                    }
                }
                ClutchState::SlipForward if v <= 0.0 => ClutchState::Stuck,
                ClutchState::SlipBackward if v >= 0.0 => ClutchState::Stuck,
                s => s,
            };
            if new == old {
                continue;
            }
            self.counts.roots += 1;
            report.switched = true;
            if new == ClutchState::Stuck {
                // The spring takes over the capacity (a hair inside it, so
                // that its own root does not fire at once).
                let sign = if old == ClutchState::SlipForward {
                    1.0
                } else {
                    -1.0
                };
                mode.rest[k] = x - sign * cap * (1.0 - 1e-12) / c.k;
            }
            self.clutch_transitions.push(ClutchTransition {
                clutch: k,
                t_s: t,
                from: old,
                to: new,
                torque_nm: if new == ClutchState::SlipForward || old == ClutchState::SlipForward {
                    cap
                } else {
                    -cap
                },
            });
            mode.clutch[k] = new;
        }
        for (m, me) in self.eq.meshes.iter().enumerate() {
            let x = me.y(&y[..n]);
            let v = me.y_rate(&y[..n], &y[n..]);
            // The root lies a few ulp past the crossing; exactly on the edge, the motion decides.
            let on_edge_moving_in = (x == me.half && v < 0.0) || (x == -me.half && v > 0.0);
            let new = if on_edge_moving_in {
                Contact::Free
            } else {
                Equations::classify(me, x)
            };
            let old = mode.mesh[m];
            if new == old {
                continue;
            }
            self.counts.roots += 1;
            report.switched = true;
            if new == Contact::Free {
                self.left[m] = old;
            } else {
                let left = if old == Contact::Free {
                    self.left[m]
                } else {
                    old
                };
                let imp = RawImpact {
                    mesh: m,
                    t_s: t,
                    flank: new,
                    left,
                    velocity_m_s: v.abs(),
                };
                report.impacts[m] = Some(imp);
                self.impacts.push(imp);
                self.left[m] = new;
            }
            mode.mesh[m] = new;
        }
        self.mode.set(mode);
        let events = &mut self.events;
        self.detector.process(&report, t, |note| {
            if let ClunkNotice::Closed(ev) = note {
                events.push(ev);
            }
        });
    }
}

// ---------------------------------------------------------------------------
// Comparison of a fixed-step run with the reference.

/// Clunk events of one mesh by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct KindCounts {
    /// Single-sided events.
    pub single: u32,
    /// Double-sided events.
    pub double: u32,
}

/// Clunk events per mesh and kind.
pub fn counts_per_mesh(events: &[ClunkEvent], meshes: usize) -> Vec<KindCounts> {
    let mut out = vec![KindCounts::default(); meshes];
    for ev in events {
        match ev.sided {
            Sided::Single => out[ev.mesh].single += 1,
            Sided::Double => out[ev.mesh].double += 1,
        }
    }
    out
}

/// Two events match when they are on the same mesh and flank, of the same kind,
/// and no further apart than this, s (a fifth of the 200 ms shuffle period).
pub const MATCH_WINDOW_S: f64 = 0.040;

/// What a comparison needs of a run: its events, raw counts and sampled speeds.
///
/// Built from a fixed-step [`SimResult`] (its trace) or from a [`ReferenceResult`]
/// (its samples), so a reference at one tolerance compares with another the same way.
#[derive(Debug, Clone, Copy)]
pub struct RunView<'a> {
    /// Clunk events in time order.
    pub events: &'a [ClunkEvent],
    /// Raw re-entries per mesh.
    pub raw_impacts: &'a [u64],
    /// Sample times, s.
    pub t_s: &'a [f64],
    /// Speeds, row-major (rows × n), rad/s.
    pub omega_rad_s: &'a [f64],
    /// Coordinates per row.
    pub n: usize,
}

impl<'a> RunView<'a> {
    /// A fixed-step run; its speeds are its trace (empty without one).
    pub fn of_sim(r: &'a SimResult) -> Self {
        let (t_s, omega_rad_s, n): (&[f64], &[f64], usize) = match r.trace.as_ref() {
            Some(tr) => (&tr.t_s, &tr.omega_rad_s, tr.coordinates.len()),
            None => (&[], &[], 1),
        };
        Self {
            events: &r.events,
            raw_impacts: &r.raw_impacts,
            t_s,
            omega_rad_s,
            n,
        }
    }

    /// A reference run.
    pub fn of_reference(r: &'a ReferenceResult) -> Self {
        Self {
            events: &r.events,
            raw_impacts: &r.raw_impacts,
            t_s: &r.samples.t_s,
            omega_rad_s: &r.samples.omega_rad_s,
            n: r.samples.n,
        }
    }
}

/// How a run compares with the reference.
#[derive(Debug, Clone, Default)]
pub struct Comparison {
    /// Events per mesh and kind equal to the reference's.
    pub counts_equal: bool,
    /// The run's events per mesh and kind.
    pub counts: Vec<KindCounts>,
    /// Reference events without a match.
    pub unmatched_reference: usize,
    /// Run events without a match.
    pub unmatched_run: usize,
    /// First event time, run − reference, s (NaN when either has none).
    pub first_impact_dt_s: f64,
    /// Largest |Δt| over matched events, s.
    pub max_event_dt_s: f64,
    /// Largest |Δv| / v_ref over matched events.
    pub max_velocity_rel_err: f64,
    /// Mean |Δv| / v_ref over matched events.
    pub mean_velocity_rel_err: f64,
    /// Per reference event: (Δt s, Δv/v_ref) of its match, `None` when unmatched.
    pub per_event: Vec<Option<(f64, f64)>>,
    /// Raw re-entries per mesh of the run.
    pub raw_impacts: Vec<u64>,
    /// Largest |Δω| of each asked coordinate over the common sample times, rad/s.
    pub max_speed_err_rad_s: Vec<f64>,
}

/// Compares a run with the reference.
///
/// Events are matched greedily in the reference's time order, each to the
/// nearest unused run event of the same mesh, flank and kind within
/// [`MATCH_WINDOW_S`]. `speed_coordinates` are the coordinates whose speed
/// error is measured, at the times both have (see [`max_speed_error`]).
pub fn compare(run: &RunView, reference: &RunView, speed_coordinates: &[usize]) -> Comparison {
    let meshes = reference.raw_impacts.len();
    let counts = counts_per_mesh(run.events, meshes);
    let counts_equal = counts == counts_per_mesh(reference.events, meshes);
    let mut used = vec![false; run.events.len()];
    let (mut max_dt, mut max_dv, mut sum_dv, mut matched) = (0.0f64, 0.0f64, 0.0, 0usize);
    let mut per_event = Vec::with_capacity(reference.events.len());
    for r in reference.events {
        let best = run
            .events
            .iter()
            .enumerate()
            .filter(|(k, e)| {
                !used[*k]
                    && e.mesh == r.mesh
                    && e.flank == r.flank
                    && e.sided == r.sided
                    && (e.t_s - r.t_s).abs() <= MATCH_WINDOW_S
            })
            .min_by(|a, b| (a.1.t_s - r.t_s).abs().total_cmp(&(b.1.t_s - r.t_s).abs()));
        per_event.push(best.map(|(k, e)| {
            used[k] = true;
            matched += 1;
            let dt = e.t_s - r.t_s;
            let dv = (e.impact_velocity_m_s - r.impact_velocity_m_s) / r.impact_velocity_m_s;
            max_dt = max_dt.max(dt.abs());
            max_dv = max_dv.max(dv.abs());
            sum_dv += dv.abs();
            (dt, dv)
        }));
    }
    let first_impact_dt_s = match (run.events.first(), reference.events.first()) {
        (Some(a), Some(b)) => a.t_s - b.t_s,
        _ => f64::NAN,
    };
    Comparison {
        counts_equal,
        counts,
        unmatched_reference: reference.events.len() - matched,
        unmatched_run: run.events.len() - matched,
        first_impact_dt_s,
        max_event_dt_s: max_dt,
        max_velocity_rel_err: max_dv,
        mean_velocity_rel_err: if matched > 0 {
            sum_dv / matched as f64
        } else {
            0.0
        },
        per_event,
        raw_impacts: run.raw_impacts.to_vec(),
        max_speed_err_rad_s: speed_coordinates
            .iter()
            .map(|&c| max_speed_error(run, reference, c))
            .collect(),
    }
}

/// Largest |ω_run − ω_ref| of coordinate `c` at the times both have, rad/s.
///
/// The reference's samples must be uniform; a run row is compared when its
/// time is on that grid (to 1 % of the spacing), so a trace decimated to the
/// grid (see [`decimation_for`]) compares row by row. NaN when no row matches.
pub fn max_speed_error(run: &RunView, reference: &RunView, c: usize) -> f64 {
    if reference.t_s.len() < 2 {
        return f64::NAN;
    }
    let dt = reference.t_s[1] - reference.t_s[0];
    let mut worst = 0.0f64;
    let mut compared = 0usize;
    for (row, t) in run.t_s.iter().enumerate() {
        let k = (t / dt).round();
        if (t - k * dt).abs() > 0.01 * dt || k as usize >= reference.t_s.len() {
            continue;
        }
        let w = run.omega_rad_s[row * run.n + c];
        let wr = reference.omega_rad_s[k as usize * reference.n + c];
        worst = worst.max((w - wr).abs());
        compared += 1;
    }
    if compared == 0 {
        f64::NAN
    } else {
        worst
    }
}

/// The trace decimation that puts a run of step `h` on the reference's sample grid.
pub fn decimation_for(h: f64, sample_dt_s: f64) -> usize {
    let d = (sample_dt_s / h).round();
    assert!(
        d >= 1.0 && ((d * h - sample_dt_s) / sample_dt_s).abs() < 1e-9,
        "step {h} s does not divide the sample spacing {sample_dt_s} s"
    );
    d as usize
}

/// Prints a run's clutch transitions beside the reference's.
pub fn print_transitions(run: &[ClutchTransition], refr: &[ClutchTransition]) {
    for (a, b) in run.iter().zip(refr) {
        eprintln!(
            "{} {:.7} s (reference {:.7}): dt {:+.3} µs, torque {:.3} N·m (reference {:.3})",
            a.kind(),
            a.t_s,
            b.t_s,
            (a.t_s - b.t_s) * 1e6,
            a.torque_nm,
            b.torque_nm
        );
    }
}

/// Asserts a run's clutch transitions are the reference's: the same ones in
/// order, each within `dt_s` in time and `torque_nm` in torque.
pub fn assert_transitions(
    run: &[ClutchTransition],
    refr: &[ClutchTransition],
    dt_s: f64,
    torque_nm: f64,
) {
    assert_eq!(run.len(), refr.len(), "{run:?} against {refr:?}");
    for (a, b) in run.iter().zip(refr) {
        assert_eq!((a.from, a.to), (b.from, b.to));
        assert!((a.t_s - b.t_s).abs() < dt_s, "{a:?} against {b:?}");
        assert!(
            (a.torque_nm - b.torque_nm).abs() < torque_nm,
            "{a:?} against {b:?}"
        );
    }
}
