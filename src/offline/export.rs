//! `driveline model export`: everything another tool needs to re-simulate the model.
//!
//! The equations implied are exactly those the solver integrates:
//! `I θ̈ + C θ̇ + K_shafts θ = T`, each mesh adding `F = k (y − sign(y) lash/2)`
//! for `|y| ≥ lash/2` (else 0), `y = x_rel − e(θ_driving)` with `e` its static
//! transmission error (0 without one), `x_rel = r_driving θ_driving − r_driven θ_driven`,
//! torque `−r_driving F` on the driving and `+r_driven F` on the driven coordinate;
//! each clutch adds `T = k (x − rest) + (c + c_stuck) ẋ` while stuck (`rest` set
//! where it stuck, `x = θ_driving − θ_driven`) and `T = ±capacity(t) + c ẋ`
//! while slipping, sticking where the slip speed reaches zero and breaking
//! away where `|k (x − rest)|` reaches the capacity, torque `−T` on the
//! driving and `+T` on the driven coordinate, and while it slips the damping
//! matrix is `QᵀCQ` with `Q` the projection off its `slip_shape`;
//! `stiffness_nm_per_rad` is
//! `K_shafts` plus every mesh in contact and every clutch stuck.

use serde::Serialize;

use crate::config::RunConfig;
use crate::plant::model::ModelError;

/// One mesh of the export.
#[derive(Debug, Clone, Serialize)]
pub struct MeshExport {
    /// Name.
    pub name: String,
    /// Driving coordinate, 0-based.
    pub driving: usize,
    /// Driven coordinate, 0-based.
    pub driven: usize,
    /// Driving radius, m.
    pub r_driving_m: f64,
    /// Driven radius, m.
    pub r_driven_m: f64,
    /// Mesh stiffness, N/m.
    pub stiffness_n_per_m: f64,
    /// Total lash, m.
    pub lash_m: f64,
    /// Damping across the mesh while its teeth touch, N·s/m.
    pub contact_damping_n_s_per_m: f64,
    /// Static transmission error `e(θ_driving) = Σ aₙ sin(n·teeth·θ_driving + φₙ)`,
    /// entering the force as `F = k (x_rel − e ∓ lash/2)` in contact (absent: none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub transmission_error: Option<TransmissionErrorExport>,
}

/// A mesh's static transmission error in the export.
#[derive(Debug, Clone, Serialize)]
pub struct TransmissionErrorExport {
    /// Teeth on the driving gear.
    pub teeth: u32,
    /// `[order, amplitude_m, phase_rad]` per harmonic of the tooth-mesh order.
    pub harmonics: Vec<(u32, f64, f64)>,
}

/// One friction clutch of the export.
#[derive(Debug, Clone, Serialize)]
pub struct ClutchExport {
    /// Name.
    pub name: String,
    /// Driving coordinate, 0-based.
    pub driving: usize,
    /// Driven coordinate, 0-based.
    pub driven: usize,
    /// Stiffness while stuck, N·m/rad.
    pub stiffness_nm_per_rad: f64,
    /// Torque capacity over time, `[[t_s, nm], …]`, linear between, constant outside.
    pub capacity_profile_nm: Vec<[f64; 2]>,
    /// Viscous coefficient in every state, N·m·s/rad.
    pub viscous_nm_s_per_rad: f64,
    /// Damping while stuck, N·m·s/rad.
    pub stuck_damping_nm_s_per_rad: f64,
    /// Driving speed per driven speed while stuck (a gear's ratio; 1 for a
    /// clutch between shafts at one speed): the slip is `ω_driving − ratio·ω_driven`,
    /// the spring's twist `θ_driving − ratio·θ_driven − rest`.
    pub ratio: f64,
    /// Whether `stiffness_nm_per_rad` holds its spring (stuck): false for a
    /// shift's on-coming clutch, whose spring rests where it stands at t = 0.
    pub in_base: bool,
    /// The motion `u` its slip is (the geared rotation of the side without
    /// the road load; empty for a clutch in a loop). While the clutch slips
    /// the damping matrix is `QᵀCQ`, `Q = 1 − u gᵀ/(gᵀu)` with `g` the
    /// clutch's direction (+1 driving, −1 driven), so that the modal damping
    /// does not act on the slip.
    pub slip_shape: Vec<f64>,
}

/// One torque converter of the export.
#[derive(Debug, Clone, Serialize)]
pub struct ConverterExport {
    /// Name.
    pub name: String,
    /// Pump coordinate, 0-based.
    pub pump: usize,
    /// Turbine coordinate, 0-based.
    pub turbine: usize,
    /// `[[SR, K], …]`, K in rpm/√(N·m).
    pub capacity_factor: Vec<[f64; 2]>,
    /// `[[SR, TR], …]`.
    pub torque_ratio: Vec<[f64; 2]>,
}

/// One harmonic of the export.
#[derive(Debug, Clone, Serialize)]
pub struct HarmonicExport {
    /// Engine order.
    pub order: f64,
    /// Fraction of the mean torque.
    pub amplitude: f64,
}

/// Engine of the export.
#[derive(Debug, Clone, Serialize)]
pub struct EngineExport {
    /// Coordinate, 0-based.
    pub coordinate: usize,
    /// `T = T_mean (1 + Σ a sin(order θ))`.
    pub harmonics: Vec<HarmonicExport>,
}

/// Road load of the export.
#[derive(Debug, Clone, Serialize)]
pub struct RoadLoadExport {
    /// Coordinate, 0-based.
    pub coordinate: usize,
    /// Further coordinates sharing it in equal parts (at their mean speed), 0-based.
    pub shared_with: Vec<usize>,
    /// Constant magnitude against the motion, N·m.
    pub torque_nm: f64,
    /// Rolling resistance `C_rr m g r` at zero grade, N·m, against the motion (times cos α on a grade).
    pub rolling_nm: f64,
    /// Aerodynamic coefficient `½ ρ C_d A r³`, N·m/(rad/s)²: `c ω²` against the motion.
    pub aero_nm_per_rad2_s2: f64,
    /// Weight torque `m g r`, N·m: a grade α adds `m g r sin α` against forward motion.
    pub weight_nm: f64,
    /// Grade, %, unless the scenario gives one.
    pub grade_pct: f64,
    /// The scenario's grade over time, `[[t_s, pct], …]` (empty: constant `grade_pct`).
    pub grade_profile_pct: Vec<[f64; 2]>,
}

/// A brake of the export.
#[derive(Debug, Clone, Serialize)]
pub struct BrakeExport {
    /// Name.
    pub name: String,
    /// Coordinate, 0-based.
    pub coordinate: usize,
    /// Share of a total brake command.
    pub share: f64,
    /// This brake's torque over time in the scenario, `[[t_s, nm], …]`, against the motion.
    pub torque_profile_nm: Vec<[f64; 2]>,
}

/// Initial state of the export.
#[derive(Debug, Clone, Serialize)]
pub struct InitialStateExport {
    /// Angles, rad.
    pub theta_rad: Vec<f64>,
    /// Speeds, rad/s.
    pub omega_rad_s: Vec<f64>,
}

/// Solver settings of the export.
#[derive(Debug, Clone, Serialize)]
pub struct SolverExport {
    /// Scheme name.
    pub scheme: String,
    /// Step, s.
    pub step_s: f64,
}

/// The whole export document.
#[derive(Debug, Clone, Serialize)]
pub struct ModelExport {
    /// Config name.
    pub name: String,
    /// Coordinate names, in index order.
    pub coordinates: Vec<String>,
    /// Diagonal of I, kg·m².
    pub inertia_kg_m2: Vec<f64>,
    /// Stiffness with every mesh in contact, row-major rows.
    pub stiffness_nm_per_rad: Vec<Vec<f64>>,
    /// Modal damping matrix C, rows.
    pub damping_nms_per_rad: Vec<Vec<f64>>,
    /// Meshes.
    pub meshes: Vec<MeshExport>,
    /// Friction clutches (stuck at t = 0 unless their sides' speeds differ).
    pub clutches: Vec<ClutchExport>,
    /// Torque converters: torque `−T_p` on the pump and `T_t` on the
    /// turbine, `T_p = (N_p/K(SR))²` (`N_p` rpm, `1/K²` linear in SR, 0 at
    /// SR = 1), `T_t = TR(SR) T_p`; a plain coupling with the roles swapped
    /// when the turbine is faster.
    pub torque_converters: Vec<ConverterExport>,
    /// Engine.
    pub engine: EngineExport,
    /// `[[t_s, torque_nm], …]`, linear between points, constant after the last.
    pub mean_torque_profile_nm: Vec<[f64; 2]>,
    /// Road load.
    pub road_load: RoadLoadExport,
    /// Brakes.
    pub brakes: Vec<BrakeExport>,
    /// Engine drag against the engine's rotation, `[[engine_speed_rad_s, nm], …]` (empty: none).
    pub engine_drag_nm: Vec<[f64; 2]>,
    /// State at t = 0.
    pub initial_state: InitialStateExport,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Solver settings.
    pub solver: SolverExport,
}

fn rows(m: &nalgebra::DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|r| m.row(r).iter().copied().collect())
        .collect()
}

/// Builds the export of a checked config.
pub fn export(cfg: &RunConfig) -> Result<ModelExport, ModelError> {
    let m = &cfg.model;
    let p = &m.powertrain;
    let t0 = cfg.scenario.mean_torque.at(0.0);
    let l = &p.loads;
    let inputs0 = cfg.scenario.load_inputs_at(l, 0.0);
    let (theta, omega) = m.steady_state_with(t0, cfg.initial_engine_speed_rad_s, &inputs0)?;
    let pts = |p: &crate::plant::model::forcing::PiecewiseLinear| -> Vec<[f64; 2]> {
        p.points().iter().map(|&(t, v)| [t, v]).collect()
    };
    let brake_profile = |i: usize, share: f64| -> Vec<[f64; 2]> {
        match &cfg.scenario.brake {
            None => Vec::new(),
            Some(crate::config::BrakeProfile::Total(p)) => {
                p.points().iter().map(|&(t, v)| [t, share * v]).collect()
            }
            Some(crate::config::BrakeProfile::PerBrake(per)) => {
                per[i].as_ref().map(pts).unwrap_or_default()
            }
        }
    };
    Ok(ModelExport {
        name: cfg.name.clone(),
        coordinates: p.coordinates.iter().map(|c| c.name.clone()).collect(),
        inertia_kg_m2: m.inertia.iter().copied().collect(),
        stiffness_nm_per_rad: rows(&m.k_full),
        damping_nms_per_rad: rows(&m.damping),
        meshes: p
            .meshes
            .iter()
            .map(|me| MeshExport {
                name: me.name.clone(),
                driving: me.driving,
                driven: me.driven,
                r_driving_m: me.r_driving_m,
                r_driven_m: me.r_driven_m,
                stiffness_n_per_m: me.stiffness_n_per_m,
                lash_m: me.lash_m,
                contact_damping_n_s_per_m: me.contact_damping_n_s_per_m,
                transmission_error: me.transmission_error.as_ref().map(|te| {
                    TransmissionErrorExport {
                        teeth: te.teeth,
                        harmonics: te
                            .harmonics
                            .iter()
                            .map(|h| (h.order, h.amplitude_m, h.phase_rad))
                            .collect(),
                    }
                }),
            })
            .collect(),
        clutches: p
            .clutches
            .iter()
            .enumerate()
            .map(|(i, c)| ClutchExport {
                name: c.name.clone(),
                driving: c.driving,
                driven: c.driven,
                stiffness_nm_per_rad: c.stiffness_nm_per_rad,
                capacity_profile_nm: match cfg.scenario.clutch_capacity.get(i) {
                    Some(Some(p)) => pts(p),
                    _ => vec![[0.0, c.capacity_nm]],
                },
                viscous_nm_s_per_rad: c.viscous_nm_s_per_rad,
                stuck_damping_nm_s_per_rad: c.stuck_damping_nm_s_per_rad,
                ratio: c.ratio,
                in_base: c.in_base,
                slip_shape: m.clutch_slip_shapes[i]
                    .as_ref()
                    .map(|u| u.iter().copied().collect())
                    .unwrap_or_default(),
            })
            .collect(),
        torque_converters: p
            .converters
            .iter()
            .map(|c| ConverterExport {
                name: c.name.clone(),
                pump: c.pump,
                turbine: c.turbine,
                capacity_factor: c.capacity_factor.iter().map(|&(a, b)| [a, b]).collect(),
                torque_ratio: c.torque_ratio_points.iter().map(|&(a, b)| [a, b]).collect(),
            })
            .collect(),
        engine: EngineExport {
            coordinate: p.engine_coordinate,
            harmonics: p
                .harmonics
                .iter()
                .map(|h| HarmonicExport {
                    order: h.order,
                    amplitude: h.amplitude,
                })
                .collect(),
        },
        mean_torque_profile_nm: cfg
            .scenario
            .mean_torque
            .points()
            .iter()
            .map(|&(t, v)| [t, v])
            .collect(),
        road_load: RoadLoadExport {
            coordinate: p.road_load_coordinate,
            shared_with: l.road_shared_with.clone(),
            torque_nm: p.road_load_nm,
            rolling_nm: l.rolling_nm,
            aero_nm_per_rad2_s2: l.aero_nm_per_rad2_s2,
            weight_nm: l.weight_nm,
            grade_pct: l.grade_pct,
            grade_profile_pct: cfg.scenario.grade_pct.as_ref().map(pts).unwrap_or_default(),
        },
        brakes: l
            .brakes
            .iter()
            .enumerate()
            .map(|(i, b)| BrakeExport {
                name: b.name.clone(),
                coordinate: b.coordinate,
                share: b.share,
                torque_profile_nm: brake_profile(i, b.share),
            })
            .collect(),
        engine_drag_nm: l.engine_drag.as_ref().map(pts).unwrap_or_default(),
        initial_state: InitialStateExport {
            theta_rad: theta,
            omega_rad_s: omega,
        },
        duration_s: cfg.scenario.duration_s,
        solver: SolverExport {
            scheme: cfg.solver.scheme.name().to_owned(),
            step_s: cfg.solver.step_s,
        },
    })
}
