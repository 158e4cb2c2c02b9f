//! Assembly of the elements into **I**, **K** and **C** (eq. 1–4), and the steady operating point.

use nalgebra::{DMatrix, DVector};

use super::loads::{brake_torque_nm, LoadInputs};
use super::modes::ModalAnalysis;
use super::{Clutch, Mesh, Powertrain};

/// Errors while assembling a model from a powertrain.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A coordinate is not joined to the engine coordinate by any chain of elements.
    #[error("coordinate `{0}` is not connected to the engine coordinate by any element")]
    NotConnected(String),
    /// A closed loop of elements implies two different geared speeds for one coordinate.
    #[error(
        "coordinate `{0}` gets two different geared speed ratios through a closed loop of elements"
    )]
    InconsistentRatios(String),
    /// The number of damping ratios does not match the number of flexible modes.
    #[error("{given} damping ratios given for {flexible} flexible modes")]
    DampingCount {
        /// Ratios given in `damping.per_mode`.
        given: usize,
        /// Flexible modes of the model.
        flexible: usize,
    },
    /// The stiffness matrix has other than one rigid-body mode.
    #[error("the model has {0} rigid-body modes; a free driveline has exactly one")]
    RigidModes(usize),
    /// The steady state asked for does not load a mesh on a flank.
    #[error("mesh `{0}` is inside its lash in the requested steady state (no torque through it)")]
    SteadyStateInLash(String),
    /// The steady-state linear system could not be solved.
    #[error("the steady-state stiffness system is singular")]
    SingularSteadyState,
}

/// An assembled powertrain model: the matrices of eq. (1)–(4) and what the solver needs.
#[derive(Debug, Clone)]
pub struct Model {
    /// The checked description it was built from.
    pub powertrain: Powertrain,
    /// Diagonal of **I**, kg·m².
    pub inertia: DVector<f64>,
    /// Stiffness of the shafts alone (meshes excluded), N·m/rad.
    pub k_shafts: DMatrix<f64>,
    /// Stiffness with every mesh in contact and every clutch stuck, N·m/rad (eq. 2).
    pub k_full: DMatrix<f64>,
    /// Modal damping matrix **C** = I ψ diag(2ξω) ψ⁻¹ (eq. 4), N·m·s/rad.
    pub damping: DMatrix<f64>,
    /// Modal analysis of the all-in-contact model (eq. 3).
    pub modes: ModalAnalysis,
    /// Rigid-body shape: each coordinate's geared speed per unit engine speed.
    pub rigid_shape: DVector<f64>,
    /// Per clutch, the motion its slip is: the geared rigid rotation of the
    /// side that does not carry the road load (the engine side of a lock-up
    /// clutch), zero elsewhere; `None` when both sides reach the road (a
    /// clutch in a closed loop). The solver keeps the modal damping from
    /// acting on this motion while the clutch slips.
    pub clutch_slip_shapes: Vec<Option<DVector<f64>>>,
}

impl Model {
    /// Assembles **I**, **K**, the modes and **C** from a checked powertrain.
    pub fn new(powertrain: Powertrain) -> Result<Self, ModelError> {
        let n = powertrain.dof();
        let inertia =
            DVector::from_iterator(n, powertrain.coordinates.iter().map(|c| c.inertia_kg_m2));
        let mut k_shafts = DMatrix::zeros(n, n);
        for s in &powertrain.shafts {
            let k = s.stiffness_nm_per_rad;
            k_shafts[(s.a, s.a)] += k;
            k_shafts[(s.b, s.b)] += k;
            k_shafts[(s.a, s.b)] -= k;
            k_shafts[(s.b, s.a)] -= k;
        }
        let mut k_full = k_shafts.clone();
        for m in &powertrain.meshes {
            add_mesh_stiffness(&mut k_full, m, 1.0);
        }
        for c in powertrain.clutches.iter().filter(|c| c.in_base) {
            add_clutch_stiffness(&mut k_full, c, 1.0);
        }
        let rigid_shape = rigid_shape(&powertrain)?;
        let modes = ModalAnalysis::new(&inertia, &k_full)?;
        if modes.rigid_body_modes != 1 {
            return Err(ModelError::RigidModes(modes.rigid_body_modes));
        }
        let flexible = modes.modes.len();
        if powertrain.damping_ratios.len() != flexible {
            return Err(ModelError::DampingCount {
                given: powertrain.damping_ratios.len(),
                flexible,
            });
        }
        let damping = modes.damping_matrix(&inertia, &powertrain.damping_ratios);
        let modes = modes.with_damping(&inertia, &k_full, &damping);
        let clutch_slip_shapes = (0..powertrain.clutches.len())
            .map(|i| slip_shape(&powertrain, i, &rigid_shape))
            .collect();
        Ok(Self {
            powertrain,
            inertia,
            k_shafts,
            k_full,
            damping,
            modes,
            rigid_shape,
            clutch_slip_shapes,
        })
    }

    /// Number of coordinates.
    pub fn dof(&self) -> usize {
        self.inertia.len()
    }

    /// The forcing vector of the mean torque (no harmonics) and the loads at
    /// the speeds `omega`, N·m.
    fn mean_forcing(
        &self,
        mean_torque_nm: f64,
        omega: &[f64],
        inputs: &LoadInputs,
    ) -> DVector<f64> {
        let p = &self.powertrain;
        let l = &p.loads;
        let mut t = DVector::zeros(self.dof());
        let e = p.engine_coordinate;
        t[e] += mean_torque_nm + l.engine_drag_nm(omega[e]);
        // The road load at the mean speed of its coordinates, in equal parts.
        let road = p.road_coordinates();
        let share = 1.0 / road.len() as f64;
        let speed = road.iter().map(|&c| omega[c]).sum::<f64>() * share;
        let torque = l.road(p.road_load_nm, inputs.grade_pct).at(speed);
        for &c in &road {
            t[c] += share * torque;
        }
        for (b, &nm) in l.brakes.iter().zip(&inputs.brake_nm) {
            t[b.coordinate] += brake_torque_nm(nm, omega[b.coordinate]);
        }
        t
    }

    /// The quasi-steady operating point at a mean engine torque and engine
    /// speed, with the loads' default inputs (no braking, the config's grade).
    ///
    /// Every coordinate runs at its geared speed; the shafts and meshes are
    /// deflected by the torque they carry, with each mesh on the flank its
    /// torque loads (the drive flank for a positive drive torque, the coast
    /// flank on the engine's drag). If engine and loads do not balance, the
    /// deflection is the one that carries the common rigid-body acceleration.
    /// The engine angle is zero. Returns `(theta_rad, omega_rad_s)`.
    pub fn steady_state(
        &self,
        mean_torque_nm: f64,
        engine_speed_rad_s: f64,
    ) -> Result<(Vec<f64>, Vec<f64>), ModelError> {
        let inputs = self.powertrain.loads.default_inputs();
        self.steady_state_with(mean_torque_nm, engine_speed_rad_s, &inputs)
    }

    /// [`Model::steady_state`] with given load inputs (a scenario's brake torque and grade at t = 0).
    pub fn steady_state_with(
        &self,
        mean_torque_nm: f64,
        engine_speed_rad_s: f64,
        inputs: &LoadInputs,
    ) -> Result<(Vec<f64>, Vec<f64>), ModelError> {
        let p = &self.powertrain;
        let u = &self.rigid_shape;
        let omega = self.initial_speeds(engine_speed_rad_s)?;
        let t = self.mean_forcing(mean_torque_nm, &omega, inputs);
        let iu = self.inertia.component_mul(u);
        let accel = u.dot(&t) / u.dot(&iu);
        let t_eff = &t - &iu * accel;
        // Flank of each mesh from the sign of its force in the lash-free solution.
        let theta0 = solve_pinned(&self.k_full, &t_eff, p.engine_coordinate)?;
        let erring = p.meshes.iter().any(|m| m.transmission_error.is_some());
        let with_offsets = |at: &nalgebra::DVector<f64>| {
            let mut rhs = t_eff.clone();
            for m in &p.meshes {
                let x = m.x_rel_m(theta0.as_slice());
                let s = if x >= 0.0 { 1.0 } else { -1.0 };
                // Offsets of eq. (7)–(8) in their continuous form (see `Mesh::force_n`).
                let mut f = s * m.stiffness_n_per_m * 0.5 * m.lash_m;
                // A transmission error shifts the flank by e(θ) at the angles `at`.
                if m.transmission_error.is_some() {
                    f += m.stiffness_n_per_m * m.error_m(at.as_slice());
                }
                add_mesh_force(&mut rhs, m, f);
            }
            solve_pinned(&self.k_full, &rhs, p.engine_coordinate)
        };
        let mut theta = with_offsets(&theta0)?;
        // The error's angle moves by the twist the offsets add: once more at
        // the solved angles (its phase then moves by microradians).
        if erring {
            theta = with_offsets(&theta)?;
        }
        for m in &p.meshes {
            let x = m.x_rel_m(theta.as_slice()) - m.error_m(theta.as_slice());
            if x.abs() < 0.5 * m.lash_m {
                return Err(ModelError::SteadyStateInLash(m.name.clone()));
            }
        }
        let mut omega = omega;
        // A transmission error moves with the gears: the operating point is
        // periodic, not static. Start on its quasi-static path, the speeds
        // the static offsets' rates add (`K θ̇ = Σ g k ė`), so that the teeth
        // do not start with the error's whole rate against the flank.
        if erring {
            let mut rhs = nalgebra::DVector::zeros(self.dof());
            for m in &p.meshes {
                let Some(te) = m.transmission_error.as_ref() else {
                    continue;
                };
                let rate = te.slope_m_per_rad(theta[m.driving]) * omega[m.driving];
                add_mesh_force(&mut rhs, m, m.stiffness_n_per_m * rate);
            }
            let theta_dot = solve_pinned(&self.k_full, &rhs, p.engine_coordinate)?;
            for (w, d) in omega.iter_mut().zip(theta_dot.iter()) {
                *w += d;
            }
        }
        Ok((theta.as_slice().to_vec(), omega))
    }
}

impl Model {
    /// Every coordinate's speed for an engine speed: its geared speed, less
    /// the initial slip of every clutch between it and the engine, rad/s.
    ///
    /// The angles of [`Model::steady_state`] stay those of the stuck
    /// operating point: a clutch that starts slipping carries its capacity
    /// from the first step, and the shafts settle to it.
    pub fn initial_speeds(&self, engine_speed_rad_s: f64) -> Result<Vec<f64>, ModelError> {
        let p = &self.powertrain;
        let u = &self.rigid_shape;
        if p.clutches.iter().all(|c| c.initial_slip_rad_s == 0.0) {
            return Ok((0..self.dof()).map(|i| u[i] * engine_speed_rad_s).collect());
        }
        // Each coordinate's speed as `ratio · ω_engine + offset`: the walk of
        // `rigid_shape`, a slipping clutch adding its slip (a speed in rad/s,
        // so the consistency test is relative to at least 1 rad/s).
        let w = walk(p, engine_speed_rad_s, true, 1.0)?;
        Ok(w.into_iter().map(|v| v.unwrap_or(0.0)).collect())
    }
}

/// One directed edge of the element graph: `ω_to = ratio · ω_from + offset`.
struct Edge {
    from: usize,
    to: usize,
    ratio: f64,
    /// A slipping clutch's initial slip (driving less driven), signed for the direction walked.
    offset: f64,
}

/// Every element as a pair of directed edges.
fn graph_edges(p: &Powertrain) -> Vec<Edge> {
    let mut edges = Vec::new();
    let mut both = |a: usize, b: usize, ratio: f64, offset: f64| {
        edges.push(Edge {
            from: a,
            to: b,
            ratio,
            offset,
        });
        edges.push(Edge {
            from: b,
            to: a,
            ratio: 1.0 / ratio,
            offset: -offset / ratio,
        });
    };
    for s in &p.shafts {
        both(s.a, s.b, 1.0, 0.0);
    }
    for m in &p.meshes {
        both(m.driving, m.driven, m.r_driving_m / m.r_driven_m, 0.0);
    }
    // A clutch outside the base model joins no speeds: its slip is free.
    for c in p.clutches.iter().filter(|c| c.in_base) {
        // ω_driven = (ω_driving − slip) / ratio.
        both(
            c.driving,
            c.driven,
            1.0 / c.ratio,
            -c.initial_slip_rad_s / c.ratio,
        );
    }
    edges
}

/// The slip motion of clutch `i` (see [`Model::clutch_slip_shapes`]).
fn slip_shape(p: &Powertrain, i: usize, u: &DVector<f64>) -> Option<DVector<f64>> {
    let c = &p.clutches[i];
    if !c.in_base {
        // The base model's damping does not act across it (its spring is not in the base).
        return None;
    }
    // Every stiff element of the base but this clutch (a converter is no stiffness).
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); p.dof()];
    let mut join = |a: usize, b: usize| {
        adj[a].push(b);
        adj[b].push(a);
    };
    for s in &p.shafts {
        join(s.a, s.b);
    }
    for m in &p.meshes {
        join(m.driving, m.driven);
    }
    for (k, o) in p.clutches.iter().enumerate() {
        if k != i && o.in_base {
            join(o.driving, o.driven);
        }
    }
    let side = |start: usize| {
        let mut seen = vec![false; p.dof()];
        let mut stack = vec![start];
        seen[start] = true;
        while let Some(a) = stack.pop() {
            for &b in &adj[a] {
                if !seen[b] {
                    seen[b] = true;
                    stack.push(b);
                }
            }
        }
        seen
    };
    let road = p.road_coordinates();
    let carries_road = |s: &[bool]| road.iter().any(|&r| s[r]);
    let (a, b) = (side(c.driving), side(c.driven));
    let free = if !carries_road(&a) {
        a
    } else if !carries_road(&b) {
        b
    } else {
        return None;
    };
    Some(DVector::from_fn(
        p.dof(),
        |k, _| if free[k] { u[k] } else { 0.0 },
    ))
}

/// Adds `scale · k [1, −ρ; −ρ, ρ²]` of one stuck clutch of ratio ρ to a stiffness matrix.
pub(crate) fn add_clutch_stiffness(k: &mut DMatrix<f64>, c: &Clutch, scale: f64) {
    let kc = scale * c.stiffness_nm_per_rad;
    let (i, j) = (c.driving, c.driven);
    let r = c.ratio;
    k[(i, i)] += kc;
    k[(j, j)] += kc * r * r;
    k[(i, j)] -= kc * r;
    k[(j, i)] -= kc * r;
}

/// `sign(x)` with `sign(0) = 0`.
pub(crate) fn signum0(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Adds `scale · k [r₁², −r₁r₂; −r₁r₂, r₂²]` of one mesh to a stiffness matrix.
pub(crate) fn add_mesh_stiffness(k: &mut DMatrix<f64>, m: &Mesh, scale: f64) {
    let km = scale * m.stiffness_n_per_m;
    let (i, j) = (m.driving, m.driven);
    let (ri, rj) = (m.r_driving_m, m.r_driven_m);
    k[(i, i)] += km * ri * ri;
    k[(j, j)] += km * rj * rj;
    k[(i, j)] -= km * ri * rj;
    k[(j, i)] -= km * ri * rj;
}

/// Solves the singular free-chain system `K θ = f` with `θ[pin] = 0`.
/// Adds a mesh force `f` (N, along the line of action) to the torques `rhs`:
/// `+r_driving f` on the driving and `−r_driven f` on the driven coordinate
/// (the right-hand side of `K θ = …` for the mesh's offset).
fn add_mesh_force(rhs: &mut DVector<f64>, m: &Mesh, f: f64) {
    rhs[m.driving] += m.r_driving_m * f;
    rhs[m.driven] -= m.r_driven_m * f;
}

fn solve_pinned(
    k: &DMatrix<f64>,
    f: &DVector<f64>,
    pin: usize,
) -> Result<DVector<f64>, ModelError> {
    let n = k.nrows();
    let keep: Vec<usize> = (0..n).filter(|&i| i != pin).collect();
    let kr = DMatrix::from_fn(n - 1, n - 1, |r, c| k[(keep[r], keep[c])]);
    let fr = DVector::from_fn(n - 1, |r, _| f[keep[r]]);
    let xr = kr.lu().solve(&fr).ok_or(ModelError::SingularSteadyState)?;
    let mut x = DVector::zeros(n);
    for (r, &i) in keep.iter().enumerate() {
        x[i] = xr[r];
    }
    Ok(x)
}

/// Every coordinate's speed reached from the engine's (`None`: not reached)
/// by walking the element graph: `ω_to = ratio · ω_from`, plus a clutch's
/// initial slip with `slips`. Two paths to one coordinate must agree to 1e-9
/// of the larger speed, or of `floor`.
fn walk(
    p: &Powertrain,
    engine_speed: f64,
    slips: bool,
    floor: f64,
) -> Result<Vec<Option<f64>>, ModelError> {
    let edges = graph_edges(p);
    let mut w: Vec<Option<f64>> = vec![None; p.dof()];
    w[p.engine_coordinate] = Some(engine_speed);
    let mut stack = vec![p.engine_coordinate];
    while let Some(a) = stack.pop() {
        let wa = w[a].unwrap_or(engine_speed);
        for e in edges.iter().filter(|e| e.from == a) {
            let want = wa * e.ratio + if slips { e.offset } else { 0.0 };
            match w[e.to] {
                None => {
                    w[e.to] = Some(want);
                    stack.push(e.to);
                }
                Some(have)
                    if (have - want).abs() > 1e-9 * have.abs().max(want.abs()).max(floor) =>
                {
                    return Err(ModelError::InconsistentRatios(
                        p.coordinates[e.to].name.clone(),
                    ));
                }
                Some(_) => {}
            }
        }
    }
    Ok(w)
}

/// Geared speed of every coordinate per unit engine speed, by walking the element graph.
fn rigid_shape(p: &Powertrain) -> Result<DVector<f64>, ModelError> {
    let n = p.dof();
    let u = walk(p, 1.0, false, 0.0)?;
    let mut out = DVector::zeros(n);
    for (i, ui) in u.iter().enumerate() {
        out[i] = ui.ok_or_else(|| ModelError::NotConnected(p.coordinates[i].name.clone()))?;
    }
    Ok(out)
}
