//! Fixed-step, low-order implicit integration of eq. (1) with exact contact states.
//!
//! Data enters as an assembled [`crate::model::Model`] and, per step, the mean
//! engine torque at the end of the step; it leaves as the state after the step
//! and a [`StepReport`] of contact changes and raw impacts. The solver knows
//! nothing about scenarios, clunk events, CAN or files.
//!
//! # Schemes
//! All three schemes share one form. With `θ_end = θ̂ + β ω_end` the step
//! solves `S(c) ω_end = a + β (T_end − K_s θ̂) − β Σ_m g_m F_m(x̂_m)` where
//! `S(c) = I + βC + β²K(c)`, `K(c)` holds the shafts and the meshes in contact
//! (`c`), and `F_m(x̂)` is mesh m's dead-zone force linearised on the flank it
//! is assumed to be on:
//!
//! | scheme | β | θ̂ | a |
//! |---|---|---|---|
//! | implicit Euler | h | θₙ | I ωₙ |
//! | BDF2 | 2h/3 | (4θₙ − θₙ₋₁)/3 | I (4ωₙ − ωₙ₋₁)/3 |
//! | trapezoidal | h/2 | θₙ + h/2 ωₙ | I ωₙ + h/2 R(θₙ, ωₙ) |
//!
//! # Exact contact states
//! Every `S(c)` (one per subset of meshes in contact, per β) is inverted once in
//! [`Stepper::new`]. A step then runs an active-set iteration: guess each mesh's
//! state (drive flank, free, coast flank), compute the end-of-step mesh
//! displacements through the small precomputed projections `G S(c)⁻¹` and
//! `G S(c)⁻¹ Gᵀ` (a few dozen multiplications), reclassify, and repeat until the
//! guess reproduces itself. The step's equation is the gradient of a strictly
//! convex piecewise-quadratic function (the dead-zone energy is convex), so the
//! consistent state is unique; if the iteration has not found it within the
//! configured number of iterations, an exhaustive pass over all 3^M states does
//! (counted as a fallback). No factorisation or allocation happens per step.
//!
//! # Long runs
//! Shifting every angle by the rigid-body shape (each coordinate's geared
//! ratio) changes no twist and no mesh displacement, and shifting it by whole
//! engine turns changes no harmonic. The stepper does exactly that whenever the
//! engine angle passes a full turn, and counts the turns, so its working angles
//! stay small and a mesh displacement is as precise after ten hours as after
//! ten seconds. [`Stepper::theta_abs`] adds the turns back for output.

mod contact;

pub use contact::{Contact, RawImpact};

use crate::model::forcing::engine_torque_nm;
use crate::model::{Harmonic, Model};
use contact::{free_flight_crossing, hermite_crossing};

/// Largest number of meshes a model may have (all per-step buffers are fixed arrays of this size).
pub const MAX_MESHES: usize = 4;

const TWO_PI: f64 = 2.0 * std::f64::consts::PI;

/// The integration scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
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
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverSettings {
    /// Integration scheme.
    pub scheme: Scheme,
    /// Fixed step, s.
    pub step_s: f64,
    /// Active-set iterations before the exhaustive fallback.
    pub max_active_set_iterations: u32,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            scheme: Scheme::DEFAULT,
            step_s: 1e-5,
            max_active_set_iterations: 8,
        }
    }
}

/// Errors while preparing a stepper.
#[derive(Debug, thiserror::Error)]
pub enum SolverError {
    /// More meshes than the fixed per-step buffers hold.
    #[error("the model has {0} meshes; the solver supports at most {MAX_MESHES}")]
    TooManyMeshes(usize),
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
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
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
}

/// What one step did, as a small `Copy` value.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepReport {
    /// A mesh changed its contact state in this step.
    pub switched: bool,
    /// Contact re-entries in this step, at most one per mesh.
    pub impacts: [Option<RawImpact>; MAX_MESHES],
}

#[derive(Debug, Clone, Copy)]
struct MeshK {
    i: usize,
    j: usize,
    ri: f64,
    rj: f64,
    k: f64,
    half_lash: f64,
}

impl MeshK {
    #[inline]
    fn x(&self, theta: &[f64]) -> f64 {
        self.ri * theta[self.i] - self.rj * theta[self.j]
    }
    /// Force linearised on contact state `s`: `k |s| (x − s·lash/2)`.
    #[inline]
    fn force_lin(&self, s: Contact, x: f64) -> f64 {
        match s {
            Contact::Free => 0.0,
            Contact::Drive => self.k * (x - self.half_lash),
            Contact::Coast => self.k * (x + self.half_lash),
        }
    }
    #[inline]
    fn classify(&self, x: f64) -> Contact {
        if x >= self.half_lash {
            Contact::Drive
        } else if x <= -self.half_lash {
            Contact::Coast
        } else {
            Contact::Free
        }
    }
}

/// `S(c)⁻¹` and its projections on the mesh directions, for one β and one contact set.
#[derive(Debug, Clone)]
struct StepSystem {
    /// `S⁻¹`, row-major n×n.
    s_inv: Vec<f64>,
    /// `G S⁻¹`, row-major m×n.
    p: Vec<f64>,
    /// `G S⁻¹ Gᵀ`, m×m.
    q: [[f64; MAX_MESHES]; MAX_MESHES],
}

/// The fixed-step integrator with its state. Sized entirely in [`Stepper::new`].
#[derive(Debug, Clone)]
pub struct Stepper {
    settings: SolverSettings,
    n: usize,
    meshes: Vec<MeshK>,
    inertia: Vec<f64>,
    c: Vec<f64>,
    shafts: Vec<(usize, usize, f64)>,
    harmonics: Vec<Harmonic>,
    engine: usize,
    road: usize,
    road_nm: f64,
    rigid_shape: Vec<f64>,
    /// Systems indexed `variant * 2^M + contact bits`; variant 0 is β = h (or h/2), 1 is BDF2's 2h/3.
    systems: Vec<StepSystem>,
    betas: [f64; 2],
    // State.
    theta: Vec<f64>,
    omega: Vec<f64>,
    theta_prev: Vec<f64>,
    omega_prev: Vec<f64>,
    have_history: bool,
    contact: [Contact; MAX_MESHES],
    left_flank: [Contact; MAX_MESHES],
    /// Mesh relative velocity at the start of the previous step, and whether that step started free.
    v_rel_prev: [f64; MAX_MESHES],
    prev_started_free: [bool; MAX_MESHES],
    step_index: u64,
    turns: i64,
    mean_torque_nm: f64,
    // Scratch, sized once.
    theta_hat: Vec<f64>,
    base: Vec<f64>,
    rhs: Vec<f64>,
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
        let meshes: Vec<MeshK> = p
            .meshes
            .iter()
            .map(|me| MeshK {
                i: me.driving,
                j: me.driven,
                ri: me.r_driving_m,
                rj: me.r_driven_m,
                k: me.stiffness_n_per_m,
                half_lash: 0.5 * me.lash_m,
            })
            .collect();
        let h = settings.step_s;
        let betas = match settings.scheme {
            Scheme::ImplicitEuler => [h, h],
            Scheme::Bdf2 => [h, 2.0 * h / 3.0],
            Scheme::Trapezoidal => [0.5 * h, 0.5 * h],
        };
        let variants = if settings.scheme == Scheme::Bdf2 {
            2
        } else {
            1
        };
        let mut systems = Vec::with_capacity(variants << m);
        for &beta in &betas[..variants] {
            for bits in 0..(1usize << m) {
                let mut k = model.k_shafts.clone();
                for (im, me) in p.meshes.iter().enumerate() {
                    if bits & (1 << im) != 0 {
                        crate::model::assembly::add_mesh_stiffness(&mut k, me, 1.0);
                    }
                }
                let mut s = &model.damping * beta + k * (beta * beta);
                for i in 0..n {
                    s[(i, i)] += model.inertia[i];
                }
                let s_inv = s
                    .cholesky()
                    .ok_or(SolverError::NotPositiveDefinite(bits))?
                    .inverse();
                let mut pm = vec![0.0; m * n];
                for (im, me) in meshes.iter().enumerate() {
                    for c in 0..n {
                        pm[im * n + c] = me.ri * s_inv[(me.i, c)] - me.rj * s_inv[(me.j, c)];
                    }
                }
                let mut q = [[0.0; MAX_MESHES]; MAX_MESHES];
                for a in 0..m {
                    for (b, mb) in meshes.iter().enumerate() {
                        q[a][b] = mb.ri * pm[a * n + mb.i] - mb.rj * pm[a * n + mb.j];
                    }
                }
                systems.push(StepSystem {
                    s_inv: s_inv.transpose().as_slice().to_vec(),
                    p: pm,
                    q,
                });
            }
        }
        let c = model.damping.transpose().as_slice().to_vec();
        Ok(Self {
            settings,
            n,
            meshes,
            inertia: model.inertia.as_slice().to_vec(),
            c,
            shafts: p
                .shafts
                .iter()
                .map(|s| (s.a, s.b, s.stiffness_nm_per_rad))
                .collect(),
            harmonics: p.harmonics.clone(),
            engine: p.engine_coordinate,
            road: p.road_load_coordinate,
            road_nm: p.road_load_nm,
            rigid_shape: model.rigid_shape.as_slice().to_vec(),
            systems,
            betas,
            theta: vec![0.0; n],
            omega: vec![0.0; n],
            theta_prev: vec![0.0; n],
            omega_prev: vec![0.0; n],
            have_history: false,
            contact: [Contact::Free; MAX_MESHES],
            left_flank: [Contact::Drive; MAX_MESHES],
            v_rel_prev: [0.0; MAX_MESHES],
            prev_started_free: [false; MAX_MESHES],
            step_index: 0,
            turns: 0,
            mean_torque_nm: 0.0,
            theta_hat: vec![0.0; n],
            base: vec![0.0; n],
            rhs: vec![0.0; n],
            counts: SolverCounts::default(),
        })
    }

    /// Sets the state at step `step_index` (time `step_index · h`) with the mean torque acting then.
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
        for len in [theta.len(), omega.len()] {
            if len != self.n {
                return Err(SolverError::StateLength {
                    expected: self.n,
                    got: len,
                });
            }
        }
        self.theta.copy_from_slice(theta);
        self.omega.copy_from_slice(omega);
        self.turns = 0;
        self.rebase();
        self.have_history = false;
        self.prev_started_free = [false; MAX_MESHES];
        self.step_index = step_index;
        self.mean_torque_nm = mean_torque_nm;
        for (im, me) in self.meshes.iter().enumerate() {
            self.contact[im] = me.classify(me.x(&self.theta));
            self.left_flank[im] = match self.contact[im] {
                Contact::Free => Contact::Drive,
                s => s,
            };
        }
        Ok(())
    }

    /// Advances one step with the mean engine torque `mean_torque_nm` at the end of the step.
    pub fn step(&mut self, mean_torque_nm: f64) -> StepReport {
        let n = self.n;
        let m = self.meshes.len();
        let h = self.settings.step_s;
        let t0 = self.time_s();
        let bdf2_full = self.settings.scheme == Scheme::Bdf2 && self.have_history;
        let variant = usize::from(bdf2_full);
        let beta = self.betas[variant];
        if self.settings.scheme == Scheme::Bdf2 && !bdf2_full {
            self.counts.order_one_steps += 1;
        }

        // Engine torque at the end of the step: harmonics at the predicted engine angle,
        // so that the forcing keeps the scheme's order.
        let theta_e_end = self.theta[self.engine] + h * self.omega[self.engine];
        let road_t = -crate::model::assembly::signum0(self.omega[self.road]) * self.road_nm;
        let te_end = engine_torque_nm(&self.harmonics, mean_torque_nm, theta_e_end);

        // a, θ̂ and base = a + β (T_end − K_s θ̂).
        match (self.settings.scheme, bdf2_full) {
            (Scheme::Bdf2, true) => {
                for i in 0..n {
                    self.theta_hat[i] = (4.0 * self.theta[i] - self.theta_prev[i]) / 3.0;
                    self.base[i] =
                        self.inertia[i] * (4.0 * self.omega[i] - self.omega_prev[i]) / 3.0;
                }
            }
            (Scheme::Trapezoidal, _) => {
                // a = I ωₙ + h/2 R(θₙ, ωₙ), R = T − C ω − K_s θ − Σ g F(x).
                let te0 = engine_torque_nm(
                    &self.harmonics,
                    self.mean_torque_nm,
                    self.theta[self.engine],
                );
                for i in 0..n {
                    let row = &self.c[i * n..(i + 1) * n];
                    let cw: f64 = row.iter().zip(&self.omega).map(|(a, b)| a * b).sum();
                    self.rhs[i] = -cw;
                }
                self.rhs[self.engine] += te0;
                self.rhs[self.road] += road_t;
                Self::sub_shafts(&self.shafts, &self.theta, &mut self.rhs);
                for me in &self.meshes {
                    let f = me.force_lin(me.classify(me.x(&self.theta)), me.x(&self.theta));
                    self.rhs[me.i] -= me.ri * f;
                    self.rhs[me.j] += me.rj * f;
                }
                for i in 0..n {
                    self.base[i] = self.inertia[i] * self.omega[i] + 0.5 * h * self.rhs[i];
                    self.theta_hat[i] = self.theta[i] + 0.5 * h * self.omega[i];
                }
            }
            _ => {
                for i in 0..n {
                    self.theta_hat[i] = self.theta[i];
                    self.base[i] = self.inertia[i] * self.omega[i];
                }
            }
        }
        // T_end − K_s θ̂, scaled by β, into base.
        self.rhs.iter_mut().for_each(|r| *r = 0.0);
        self.rhs[self.engine] += te_end;
        self.rhs[self.road] += road_t;
        Self::sub_shafts(&self.shafts, &self.theta_hat, &mut self.rhs);
        for i in 0..n {
            self.base[i] += beta * self.rhs[i];
        }

        // Active-set iteration on the end-of-step contact states.
        let mut x_hat = [0.0; MAX_MESHES];
        let mut guess = [Contact::Free; MAX_MESHES];
        for (im, me) in self.meshes.iter().enumerate() {
            x_hat[im] = me.x(&self.theta_hat);
            let x_pred =
                me.x(&self.theta) + h * (me.ri * self.omega[me.i] - me.rj * self.omega[me.j]);
            guess[im] = me.classify(x_pred);
        }
        let mut settled = false;
        for _ in 0..self.settings.max_active_set_iterations.max(1) {
            self.counts.active_set_iterations += 1;
            let next = self.classify_end(variant, &guess, &x_hat, beta);
            if next[..m] == guess[..m] {
                settled = true;
                break;
            }
            guess = next;
        }
        if !settled {
            self.counts.active_set_fallbacks += 1;
            guess = self.exhaustive(variant, &x_hat, beta).unwrap_or(guess);
        }

        // The end state for the consistent contact set.
        let sys = &self.systems[(variant << m) | Self::bits(&guess, m)];
        self.rhs.copy_from_slice(&self.base);
        for (im, me) in self.meshes.iter().enumerate() {
            let f = me.force_lin(guess[im], x_hat[im]);
            self.rhs[me.i] -= beta * me.ri * f;
            self.rhs[me.j] += beta * me.rj * f;
        }
        // x₀ and v₀ of each mesh before the state moves on, for impact interpolation.
        let mut x0 = [0.0; MAX_MESHES];
        let mut v0 = [0.0; MAX_MESHES];
        for (im, me) in self.meshes.iter().enumerate() {
            x0[im] = me.x(&self.theta);
            v0[im] = me.x(&self.omega);
        }
        std::mem::swap(&mut self.theta, &mut self.theta_prev);
        std::mem::swap(&mut self.omega, &mut self.omega_prev);
        for i in 0..n {
            let row = &sys.s_inv[i * n..(i + 1) * n];
            let w: f64 = row.iter().zip(&self.rhs).map(|(a, b)| a * b).sum();
            self.omega[i] = w;
            self.theta[i] = self.theta_hat[i] + beta * w;
        }
        self.step_index += 1;
        self.counts.steps += 1;
        self.mean_torque_nm = mean_torque_nm;

        // Contact changes and raw impacts.
        let mut report = StepReport::default();
        for (im, me) in self.meshes.iter().enumerate() {
            let (old, new) = (self.contact[im], guess[im]);
            // Free-flight acceleration of the teeth, from the previous step when it too was free.
            let a0 = if self.prev_started_free[im] && old == Contact::Free {
                (v0[im] - self.v_rel_prev[im]) / h
            } else {
                0.0
            };
            self.v_rel_prev[im] = v0[im];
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
                let edge = new.sign() * me.half_lash;
                let (tau, v) = if old == Contact::Free {
                    free_flight_crossing(x0[im], v0[im], a0, h, edge)
                } else {
                    None
                }
                .unwrap_or_else(|| {
                    let (x1, v1) = (me.x(&self.theta), me.x(&self.omega));
                    hermite_crossing(x0[im], v0[im], x1, v1, h, edge)
                });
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
        // BDF2 lowers its order right after a contact change: the history spans a kink.
        self.have_history = self.settings.scheme == Scheme::Bdf2 && !report.switched;
        self.rebase();
        report
    }

    /// End-of-step contact states implied by a guess, through the precomputed projections.
    #[inline]
    fn classify_end(
        &self,
        variant: usize,
        guess: &[Contact; MAX_MESHES],
        x_hat: &[f64; MAX_MESHES],
        beta: f64,
    ) -> [Contact; MAX_MESHES] {
        let n = self.n;
        let m = self.meshes.len();
        let sys = &self.systems[(variant << m) | Self::bits(guess, m)];
        let mut f = [0.0; MAX_MESHES];
        for (im, me) in self.meshes.iter().enumerate() {
            f[im] = me.force_lin(guess[im], x_hat[im]);
        }
        let mut out = [Contact::Free; MAX_MESHES];
        for (im, me) in self.meshes.iter().enumerate() {
            let row = &sys.p[im * n..(im + 1) * n];
            let mut y: f64 = row.iter().zip(&self.base).map(|(a, b)| a * b).sum();
            for (jm, fj) in f.iter().enumerate().take(m) {
                y -= beta * sys.q[im][jm] * fj;
            }
            out[im] = me.classify(x_hat[im] + beta * y);
        }
        out
    }

    /// The unique self-consistent contact set, by trying all 3^M.
    fn exhaustive(
        &self,
        variant: usize,
        x_hat: &[f64; MAX_MESHES],
        beta: f64,
    ) -> Option<[Contact; MAX_MESHES]> {
        let m = self.meshes.len();
        let total = 3usize.pow(m as u32);
        (0..total).find_map(|mut code| {
            let mut g = [Contact::Free; MAX_MESHES];
            for gi in g.iter_mut().take(m) {
                *gi = [Contact::Coast, Contact::Free, Contact::Drive][code % 3];
                code /= 3;
            }
            let next = self.classify_end(variant, &g, x_hat, beta);
            (next[..m] == g[..m]).then_some(g)
        })
    }

    #[inline]
    fn bits(s: &[Contact; MAX_MESHES], m: usize) -> usize {
        (0..m)
            .filter(|&i| s[i] != Contact::Free)
            .fold(0, |acc, i| acc | (1 << i))
    }

    #[inline]
    fn sub_shafts(shafts: &[(usize, usize, f64)], theta: &[f64], out: &mut [f64]) {
        for &(a, b, k) in shafts {
            let t = k * (theta[a] - theta[b]);
            out[a] -= t;
            out[b] += t;
        }
    }

    /// Removes whole engine turns along the rigid-body shape (see the module docs).
    fn rebase(&mut self) {
        let turns = (self.theta[self.engine] / TWO_PI).floor();
        if turns != 0.0 {
            for i in 0..self.n {
                let d = TWO_PI * turns * self.rigid_shape[i];
                self.theta[i] -= d;
                self.theta_prev[i] -= d;
            }
            self.turns += turns as i64;
        }
    }

    /// Simulated time, s (step index × step, so it never accumulates rounding).
    #[inline]
    pub fn time_s(&self) -> f64 {
        self.step_index as f64 * self.settings.step_s
    }

    /// Steps taken since time zero (including any start offset).
    pub fn step_index(&self) -> u64 {
        self.step_index
    }

    /// Working angles, rad: the absolute angles less whole engine turns along the rigid-body shape.
    pub fn theta(&self) -> &[f64] {
        &self.theta
    }

    /// Absolute angle of coordinate `i`, rad.
    pub fn theta_abs(&self, i: usize) -> f64 {
        self.theta[i] + TWO_PI * self.turns as f64 * self.rigid_shape[i]
    }

    /// Speeds, rad/s.
    pub fn omega(&self) -> &[f64] {
        &self.omega
    }

    /// Current contact state of each mesh.
    pub fn contact(&self) -> &[Contact] {
        &self.contact[..self.meshes.len()]
    }

    /// Mesh relative displacement, m.
    pub fn x_rel_m(&self, mesh: usize) -> f64 {
        self.meshes[mesh].x(&self.theta)
    }

    /// Mesh relative velocity, m/s.
    pub fn v_rel_m_s(&self, mesh: usize) -> f64 {
        self.meshes[mesh].x(&self.omega)
    }

    /// Mean engine torque of the last step, N·m.
    pub fn mean_torque_nm(&self) -> f64 {
        self.mean_torque_nm
    }

    /// Engine torque with harmonics at the current state, N·m.
    pub fn engine_torque_nm(&self) -> f64 {
        engine_torque_nm(
            &self.harmonics,
            self.mean_torque_nm,
            self.theta[self.engine],
        )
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

    /// True when every coordinate's angle and speed is finite.
    pub fn is_finite(&self) -> bool {
        self.theta.iter().chain(&self.omega).all(|v| v.is_finite())
    }
}
