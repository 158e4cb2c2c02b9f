//! The torsional lumped-mass powertrain: elements, assembly, modes and forcing.
//!
//! Data enters as a checked [`Powertrain`] (built by [`crate::config`]) and
//! leaves as an assembled [`Model`]: the diagonal inertia **I** and symmetric
//! stiffness **K** of eq. (1)–(2), the modal analysis of eq. (3), the modal
//! damping matrix of eq. (4), and the dead-zone mesh description of
//! eq. (5)–(8). The solver reads the `Model`; nothing here knows about steps,
//! CAN or files.

pub mod assembly;
pub mod converter;
pub mod forcing;
pub mod gearbox;
pub mod loads;
pub mod modes;
pub mod transmission_error;

pub use assembly::{Model, ModelError};
pub use converter::{ConverterTorques, TorqueConverter};
pub use forcing::{Harmonic, MeanTorqueProfile, ThrottleMap};
pub use gearbox::{GearState, Gearbox};
pub use loads::{Brake, LoadInputs, Loads};
pub use modes::{ModalAnalysis, Mode};
pub use transmission_error::{TeHarmonic, TransmissionError};

/// One lumped inertia.
#[derive(Debug, Clone, PartialEq)]
pub struct Coordinate {
    /// Name used in configs, traces and exports.
    pub name: String,
    /// Rotational inertia, kg·m².
    pub inertia_kg_m2: f64,
}

/// A straight elastic shaft between two coordinates (also what a branch element expands into).
#[derive(Debug, Clone, PartialEq)]
pub struct Shaft {
    /// Element name (branch legs are named `<branch>.<to>`).
    pub name: String,
    /// First coordinate index.
    pub a: usize,
    /// Second coordinate index.
    pub b: usize,
    /// Torsional stiffness, N·m/rad.
    pub stiffness_nm_per_rad: f64,
}

/// An elastic gear mesh with backlash (dead zone), eq. (5)–(8).
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    /// Element name.
    pub name: String,
    /// Driving gear coordinate index.
    pub driving: usize,
    /// Driven gear coordinate index.
    pub driven: usize,
    /// Driving gear pitch radius, m.
    pub r_driving_m: f64,
    /// Driven gear pitch radius, m.
    pub r_driven_m: f64,
    /// Mesh stiffness, N/m.
    pub stiffness_n_per_m: f64,
    /// Total backlash, m.
    pub lash_m: f64,
    /// Damping across the mesh while the teeth touch, N·s/m: `c v_rel` on
    /// either flank, none in the lash (beside the modal damping).
    pub contact_damping_n_s_per_m: f64,
    /// Static transmission error entering the force as a displacement (none: a perfect mesh).
    pub transmission_error: Option<TransmissionError>,
}

impl Mesh {
    /// Relative displacement along the line of action, eq. (6): `x_rel = r_driving θ_driving − r_driven θ_driven`.
    #[inline]
    pub fn x_rel_m(&self, theta: &[f64]) -> f64 {
        self.r_driving_m * theta[self.driving] - self.r_driven_m * theta[self.driven]
    }

    /// Relative velocity of the teeth, m/s.
    #[inline]
    pub fn v_rel_m_s(&self, omega: &[f64]) -> f64 {
        self.r_driving_m * omega[self.driving] - self.r_driven_m * omega[self.driven]
    }

    /// Continuous dead-zone mesh force of a perfect mesh, N (a transmission
    /// error shifts `x_rel_m` by [`Mesh::error_m`]).
    ///
    /// `docs/paper.md` notes that the printed signs of eq. (7)–(8) contradict
    /// eq. (5)–(6) (the force would jump by `k·lash` at the edge); this is the
    /// continuous form `F = k (x − sign(x) lash/2)` for `|x| ≥ lash/2`, else 0.
    #[inline]
    pub fn force_n(&self, x_rel_m: f64) -> f64 {
        let half = 0.5 * self.lash_m;
        if x_rel_m >= half {
            self.stiffness_n_per_m * (x_rel_m - half)
        } else if x_rel_m <= -half {
            self.stiffness_n_per_m * (x_rel_m + half)
        } else {
            0.0
        }
    }

    /// The transmission error at the driving gear's angle in `theta`, m (0 for a perfect mesh).
    #[inline]
    pub fn error_m(&self, theta: &[f64]) -> f64 {
        self.transmission_error
            .as_ref()
            .map_or(0.0, |te| te.error_m(theta[self.driving]))
    }

    /// Reduced mass of the relative tooth motion, kg: `1/m = r₁²/I₁ + r₂²/I₂`.
    pub fn reduced_mass_kg(&self, coordinates: &[Coordinate]) -> f64 {
        let a = self.r_driving_m.powi(2) / coordinates[self.driving].inertia_kg_m2;
        let b = self.r_driven_m.powi(2) / coordinates[self.driven].inertia_kg_m2;
        1.0 / (a + b)
    }
}

/// A friction clutch between two coordinates at the same geared speed.
///
/// Stuck, it is a torsional spring (the clutch's damper springs and the
/// compliance of the engaged pack) whose rest angle is set where it stuck;
/// slipping, it carries its torque capacity against the slip. That is a
/// spring in series with a Coulomb slider: the spring's torque never exceeds
/// the capacity, and the slider moves while it is at the capacity (see
/// `docs/solver.md`, "Friction clutches"). The torque acts as
/// `+T` on `driven` and `−T` on `driving`, positive when `driving` is faster.
#[derive(Debug, Clone, PartialEq)]
pub struct Clutch {
    /// Element name.
    pub name: String,
    /// Input-side coordinate index.
    pub driving: usize,
    /// Output-side coordinate index.
    pub driven: usize,
    /// Torsional stiffness while stuck, N·m/rad.
    pub stiffness_nm_per_rad: f64,
    /// Torque capacity when no scenario or command gives one, N·m.
    pub capacity_nm: f64,
    /// Viscous torque across the clutch in every state (oil shear), N·m·s/rad.
    pub viscous_nm_s_per_rad: f64,
    /// Damping across the clutch while stuck (its damper's friction), N·m·s/rad.
    ///
    /// The modal damping acts across a slipping clutch too, as a damper on
    /// the slip speed: give the modes that twist a clutch little modal
    /// damping and damp its stuck ringing here instead (`docs/solver.md`).
    pub stuck_damping_nm_s_per_rad: f64,
    /// Slip speed at t = 0, driving less driven, rad/s (0: stuck at the operating point).
    pub initial_slip_rad_s: f64,
    /// Speed of `driving` per speed of `driven` while stuck: 1 for a clutch
    /// between two shafts at the same speed, a gear's ratio for a gearbox's
    /// clutch (the slip is `ω_driving − ratio · ω_driven`).
    pub ratio: f64,
    /// Whether the base model (its stiffness, modes and modal damping)
    /// includes this clutch's spring. A shift's on-coming clutch is not in
    /// it: with both gears' springs the gearbox would be locked, and the
    /// modes those of no gear (`docs/solver.md`, "Gear shifts").
    pub in_base: bool,
}

impl Clutch {
    /// Relative angle, driving less `ratio` × driven, rad.
    #[inline]
    pub fn x_rel_rad(&self, theta: &[f64]) -> f64 {
        theta[self.driving] - self.ratio * theta[self.driven]
    }

    /// Slip speed, driving less `ratio` × driven, rad/s.
    #[inline]
    pub fn slip_rad_s(&self, omega: &[f64]) -> f64 {
        omega[self.driving] - self.ratio * omega[self.driven]
    }
}

/// A checked powertrain description, ready to assemble.
#[derive(Debug, Clone, PartialEq)]
pub struct Powertrain {
    /// Coordinates in index order.
    pub coordinates: Vec<Coordinate>,
    /// Straight shafts (branch legs included).
    pub shafts: Vec<Shaft>,
    /// Gear meshes with backlash.
    pub meshes: Vec<Mesh>,
    /// Friction clutches (in the assembled stiffness while stuck).
    pub clutches: Vec<Clutch>,
    /// Torque converters (a forcing from the speeds; each beside a lock-up clutch).
    pub converters: Vec<TorqueConverter>,
    /// Damping ratio of each flexible mode, ascending in frequency.
    pub damping_ratios: Vec<f64>,
    /// Coordinate the engine torque acts on.
    pub engine_coordinate: usize,
    /// Engine-order harmonics on the mean torque.
    pub harmonics: Vec<Harmonic>,
    /// Coordinate the road load acts on.
    pub road_load_coordinate: usize,
    /// Constant road-load magnitude, N·m, against the motion.
    pub road_load_nm: f64,
    /// The other loads: rolling resistance, aerodynamic drag and grade at the
    /// road-load coordinate, the brakes, the engine's drag.
    pub loads: Loads,
    /// The gearbox, when the vehicle has one; its clutches for
    /// [`Powertrain::gear_state`] are the last of [`Powertrain::clutches`].
    pub gearbox: Option<Gearbox>,
    /// The gear state the clutches are for (`None` without a gearbox).
    pub gear_state: Option<GearState>,
}

impl Powertrain {
    /// Number of coordinates (degrees of freedom).
    pub fn dof(&self) -> usize {
        self.coordinates.len()
    }

    /// The coordinates the road load acts on in equal parts: the road-load
    /// coordinate and those sharing it.
    pub fn road_coordinates(&self) -> Vec<usize> {
        std::iter::once(self.road_load_coordinate)
            .chain(self.loads.road_shared_with.iter().copied())
            .collect()
    }

    /// Index of a coordinate by name.
    pub fn coordinate_index(&self, name: &str) -> Option<usize> {
        self.coordinates.iter().position(|c| c.name == name)
    }

    /// The number of clutches that are elements of their own (not a gear's).
    pub fn element_clutch_count(&self) -> usize {
        let gears = self.gear_state.map_or(0, |s| s.gears().count());
        self.clutches.len() - gears
    }

    /// The clutches that are elements of their own, the first of
    /// [`Powertrain::clutches`] (a scenario and the CAN command drive them; a
    /// gear's clutches belong to its shifts).
    pub fn element_clutches(&self) -> &[Clutch] {
        &self.clutches[..self.element_clutch_count()]
    }

    /// The same powertrain with the gearbox's clutches of gear state `state`;
    /// `None` without a gearbox or for a gear it does not have.
    pub fn in_state(&self, state: GearState) -> Option<Powertrain> {
        let gb = self.gearbox.as_ref()?;
        if !state.gears().all(|g| gb.has_gear(g)) {
            return None;
        }
        let mut p = self.clone();
        p.clutches.truncate(self.element_clutch_count());
        for (i, g) in state.gears().enumerate() {
            p.clutches.push(gb.clutch(g, i == 0));
        }
        p.gear_state = Some(state);
        Some(p)
    }
}
