//! The TOML schema, exactly as a user writes it.
//!
//! These are the low-level, unchecked types (ripgrep's "low-level arguments"):
//! `serde` fills them from the merged TOML document and
//! `validate` turns them into a run-ready [`crate::config::RunConfig`].
//! Every table rejects unknown keys so that a typo is an error, not a silently
//! ignored setting.

use indexmap::IndexMap;
use serde::Deserialize;

/// A whole configuration file after `extends` has been merged.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileSpec {
    /// Base file this one overrides (resolved and merged before this type is filled).
    #[serde(default)]
    pub extends: Option<String>,
    /// Human-readable name of the vehicle or scenario.
    pub name: String,
    /// Lumped inertias in the order that defines the coordinate indices.
    pub coordinates: IndexMap<String, CoordinateSpec>,
    /// Torsional elements joining the coordinates, keyed by element name.
    pub elements: IndexMap<String, ElementSpec>,
    /// Modal damping ratios (eq. 4).
    pub damping: DampingSpec,
    /// Engine excitation and throttle map.
    pub engine: EngineSpec,
    /// Vehicle resistance: constant, rolling, aerodynamic, grade.
    pub road_load: RoadLoadSpec,
    /// Brakes at the wheels, keyed by name (a scenario or CAN gives their torque).
    #[serde(default)]
    pub brakes: IndexMap<String, BrakeSpec>,
    /// Initial operating point.
    pub initial: InitialSpec,
    /// Fixed-step solver settings.
    #[serde(default)]
    pub solver: SolverSpec,
    /// Clunk-event detection thresholds.
    #[serde(default)]
    pub clunk: ClunkSpec,
    /// Offline scenario: the mean engine torque over time.
    pub scenario: ScenarioSpec,
    /// The real-time node (frame timing, CAN, which coordinates feed which speed signals).
    #[serde(default)]
    pub node: NodeSpec,
}

/// The real-time node's settings.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NodeSpec {
    /// Instance name: picks the telemetry services and the default record directory.
    pub instance: String,
    /// SocketCAN interface (`vcan0`, `can0`); empty means the in-process bus.
    pub can: String,
    /// Frame period of the real-time loop, s.
    pub frame_period_s: f64,
    /// DBC file (relative to the config file) for our own interface under
    /// other names or ids; empty means the built-in `dbc/driveline-hil.dbc`.
    pub dbc: String,
    /// Signal map (relative to the config file) binding another vehicle's DBC
    /// to the node (`hil-configs/maps/…`, docs/can-matrix.md); empty means
    /// our own map over `dbc`.
    pub can_map: String,
    /// The driven axle, `rear` or `front`: its wheel speeds come from the
    /// wheel coordinate, the other axle's from the vehicle speed.
    pub driven_axle: String,
    /// The clutch a `clutch_capacity` command drives; empty: the model's only clutch.
    pub commanded_clutch: String,
    /// Command timeout, s, for every received message; 0 takes the map's
    /// (its `timeout_ms`, else `GenSigTimeoutTime` of the DBC, else 5 cycles).
    pub command_timeout_s: f64,
    /// Throttle ramp towards zero in command timeout, %/s (the safe behaviour).
    pub timeout_ramp_pct_per_s: f64,
    /// Where the node records accepted commands and sent frames; empty: no recording.
    pub record_dir: String,
    /// Rolling radius of the tyre for the vehicle speed, m.
    pub tyre_radius_m: f64,
    /// Coordinates behind each speed signal.
    pub speeds: SpeedSourcesSpec,
    /// Publish telemetry over iceoryx2 (`driveline/<instance>/…`).
    pub telemetry: bool,
    /// Also publish every internal solver step (`driveline/<instance>/steps`, high-rate logging).
    pub telemetry_steps: bool,
}

impl Default for NodeSpec {
    fn default() -> Self {
        Self {
            instance: "default".into(),
            can: String::new(),
            frame_period_s: 1e-3,
            dbc: String::new(),
            can_map: String::new(),
            driven_axle: "rear".into(),
            commanded_clutch: String::new(),
            command_timeout_s: 0.0,
            timeout_ramp_pct_per_s: 100.0,
            record_dir: String::new(),
            telemetry: true,
            telemetry_steps: false,
            tyre_radius_m: 0.31,
            speeds: SpeedSourcesSpec::default(),
        }
    }
}

/// Which coordinate feeds each speed signal of `HIL_ShaftSpeeds`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpeedSourcesSpec {
    /// `TurbineSpeed`.
    pub turbine: String,
    /// `OutputShaftSpeed`.
    pub output_shaft: String,
    /// `PropShaftSpeed`.
    pub propshaft: String,
    /// `WheelSpeed`.
    pub wheel: String,
    /// `VehicleSpeed` (times the tyre radius).
    pub vehicle: String,
}

impl Default for SpeedSourcesSpec {
    fn default() -> Self {
        Self {
            turbine: "turbine".into(),
            output_shaft: "output_shaft".into(),
            propshaft: "propshaft".into(),
            wheel: "wheel_hub".into(),
            vehicle: "vehicle".into(),
        }
    }
}

/// One lumped inertia.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoordinateSpec {
    /// Rotational inertia, kg·m².
    pub inertia_kg_m2: f64,
    /// Free text: what the coordinate stands for.
    #[serde(default)]
    pub description: Option<String>,
}

/// A torsional element, tagged by `kind`.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ElementSpec {
    /// A straight elastic shaft between two coordinates.
    Shaft {
        /// The two coordinates joined.
        between: [String; 2],
        /// Torsional stiffness, N·m/rad.
        stiffness_nm_per_rad: f64,
    },
    /// Two gears joined by an elastic mesh with backlash.
    GearPair {
        /// Driving gear coordinate.
        driving: String,
        /// Driven gear coordinate.
        driven: String,
        /// Pitch radius of the driving gear, m.
        r_driving_m: f64,
        /// Pitch radius of the driven gear, m.
        r_driven_m: f64,
        /// Mesh stiffness along the line of action, N/m.
        mesh_stiffness_n_per_m: f64,
        /// Total backlash (clearance) along the line of action, m.
        lash_m: f64,
        /// Damping across the mesh while its teeth touch, N·s/m (beside the
        /// modal damping; default 0).
        #[serde(default)]
        contact_damping_n_s_per_m: f64,
        /// Static transmission error, the mesh's excitation (default: none).
        #[serde(default)]
        transmission_error: Option<TransmissionErrorSpec>,
    },
    /// A friction clutch between two coordinates at the same geared speed:
    /// a spring while stuck, its torque capacity against the slip while slipping.
    Clutch {
        /// Input (driving) and output (driven) coordinates.
        between: [String; 2],
        /// Torsional stiffness while stuck (damper springs, pack compliance), N·m/rad.
        stiffness_nm_per_rad: f64,
        /// Torque capacity, N·m (a scenario's `clutch_capacity_nm` or a CAN command replaces it).
        capacity_nm: f64,
        /// Viscous torque across the clutch in every state, N·m·s/rad (default 0).
        #[serde(default)]
        viscous_nm_s_per_rad: f64,
        /// Damping across the clutch while stuck, N·m·s/rad (default 0).
        #[serde(default)]
        stuck_damping_nm_s_per_rad: f64,
    },
    /// A hydrodynamic torque converter: pump to turbine through the fluid,
    /// beside a lock-up clutch element between the same two coordinates.
    TorqueConverter {
        /// Pump (impeller) coordinate, the engine side.
        pump: String,
        /// Turbine coordinate, the transmission input.
        turbine: String,
        /// Capacity factor `K = N_pump / √T_pump` over speed ratio, `[[SR, K], …]`
        /// in rpm/√(N·m), SR strictly ascending in [0, 1].
        capacity_factor: Vec<[f64; 2]>,
        /// Torque ratio `T_turbine / T_pump` over speed ratio, `[[SR, TR], …]`.
        torque_ratio: Vec<[f64; 2]>,
    },
    /// A gearbox with all its gears: a friction clutch per gear between the
    /// same two coordinates, each at its gear's ratio (`docs/vehicle.md`).
    Gearbox {
        /// Input and output coordinates.
        between: [String; 2],
        /// Torsional stiffness of an applied gear (clutch pack and shafts), N·m/rad.
        stiffness_nm_per_rad: f64,
        /// Overall ratio of each gear, 1st first (input speed per output
        /// speed, with the ratios of the elements after it).
        ratios: Vec<f64>,
        /// The gear (1-based) the rest of the model's geometry was fitted in:
        /// in it, the element's own ratio is 1.
        fitted_gear: u8,
        /// Capacity of an applied gear's clutch, N·m.
        capacity_nm: f64,
        /// The on-coming clutch's capacity at the end of a shift's torque phase, N·m.
        shift_capacity_nm: f64,
        /// Torque phase of a shift, s: the off-going capacity falls to zero
        /// and the on-coming one rises to `shift_capacity_nm`.
        torque_phase_s: f64,
        /// Inertia phase of a shift, s: the on-coming capacity rises on to `capacity_nm`.
        inertia_phase_s: f64,
        /// Viscous drag of each gear's clutch, N·m·s/rad (default 0).
        #[serde(default)]
        viscous_nm_s_per_rad: f64,
    },
    /// One coordinate feeding several others through elastic shafts
    /// (e.g. a differential case driving left and right wheels).
    Branch {
        /// The common coordinate.
        from: String,
        /// The coordinates it feeds.
        to: Vec<String>,
        /// One stiffness per entry of `to`, N·m/rad.
        stiffness_nm_per_rad: Vec<f64>,
    },
}

/// Modal damping ratios of the flexible modes, ascending in frequency.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DampingSpec {
    /// Damping ratio of the lowest flexible (shuffle) mode.
    pub first_mode: f64,
    /// Damping ratio of every other flexible mode.
    pub other_modes: f64,
    /// Optional explicit ratios, lowest flexible mode first; overrides the two above where given.
    #[serde(default)]
    pub per_mode: Vec<f64>,
}

/// A gear pair's static transmission error (`docs/vehicle.md`, "Static transmission error").
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransmissionErrorSpec {
    /// Teeth on the driving gear.
    pub teeth: u32,
    /// Harmonics of the tooth-mesh order.
    pub harmonics: Vec<TeHarmonicSpec>,
}

/// One harmonic of a transmission error.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeHarmonicSpec {
    /// Multiple of the tooth-mesh order, 1 to 8.
    pub order: u32,
    /// Amplitude along the line of action, m.
    pub amplitude_m: f64,
    /// Phase at the driving gear's angle zero, rad (default 0).
    #[serde(default)]
    pub phase_rad: f64,
}

/// One engine-order harmonic.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HarmonicSpec {
    /// Engine order (multiple of engine angle).
    pub order: f64,
    /// Amplitude as a fraction of the mean torque.
    pub amplitude: f64,
}

/// Engine excitation.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EngineSpec {
    /// Coordinate the engine torque acts on.
    pub coordinate: String,
    /// Harmonics of engine order on the mean torque.
    #[serde(default)]
    pub harmonics: Vec<HarmonicSpec>,
    /// Throttle → mean torque map for the real-time node.
    pub throttle: ThrottleSpec,
    /// The engine's own drag (friction, pumping) against its rotation; the
    /// mean torques of the throttle map, scenarios and CAN are then the
    /// combustion torque, and 0 N·m is the overrun.
    #[serde(default)]
    pub drag: Option<EngineDragSpec>,
}

/// Engine drag over engine speed.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EngineDragSpec {
    /// Points `[engine_rpm, drag_torque_nm]`, rpm strictly ascending from ≥ 0,
    /// torque ≥ 0; linear between, constant outside.
    pub torque_nm_at_rpm: Vec<[f64; 2]>,
}

/// One brake.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BrakeSpec {
    /// Coordinate the brake acts on (a wheel hub).
    pub coordinate: String,
    /// Share of a total brake torque command; the shares of all brakes sum to 1.
    pub share: f64,
}

/// Throttle map with a first-order lag.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrottleSpec {
    /// Points `[throttle_pct, mean_torque_nm]`, throttle strictly ascending; linear between.
    pub map: Vec<[f64; 2]>,
    /// Time constant of the first-order lag from map output to mean torque, s.
    pub lag_s: f64,
}

/// Road load: `T = sign(ω) (T₀ + C_rr m g r cos α + ½ ρ C_d A r³ ω²) + m g r sin α` against the motion.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoadLoadSpec {
    /// Coordinate it acts on (the wheel/vehicle coordinate).
    pub coordinate: String,
    /// Further coordinates sharing it in equal parts, at their mean speed
    /// (the other wheels of a model with one coordinate per wheel).
    #[serde(default)]
    pub shared_with: Vec<String>,
    /// Constant magnitude `T₀`, N·m, acting against the motion of that coordinate.
    #[serde(default)]
    pub torque_nm: f64,
    /// Vehicle mass, kg (needed by `rolling_resistance` and a grade).
    #[serde(default)]
    pub mass_kg: Option<f64>,
    /// Rolling-resistance coefficient `C_rr`.
    #[serde(default)]
    pub rolling_resistance: f64,
    /// Drag area `C_d A`, m².
    #[serde(default)]
    pub drag_area_m2: f64,
    /// Air density, kg/m³ (default 1.2).
    #[serde(default)]
    pub air_density_kg_m3: Option<f64>,
    /// Road grade, % (uphill positive), when no scenario or signal gives one.
    #[serde(default)]
    pub grade_pct: f64,
    /// Rolling radius of the tyre, m (default: `node.tyre_radius_m`).
    #[serde(default)]
    pub tyre_radius_m: Option<f64>,
}

/// Initial operating point.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSpec {
    /// Engine-coordinate speed at t = 0, rpm; every other coordinate at its geared speed.
    pub engine_speed_rpm: f64,
    /// Clutches slipping at t = 0, by name: slip speed (driving less driven), rpm.
    #[serde(default)]
    pub clutch_slip_rpm: IndexMap<String, f64>,
    /// The gear at t = 0 (default: the gearbox's `fitted_gear`).
    #[serde(default)]
    pub gear: Option<u8>,
}

/// Solver settings.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverSpec {
    /// `implicit_euler`, `bdf2` or `trapezoidal`.
    pub scheme: String,
    /// Fixed internal step, s.
    pub step_s: f64,
    /// Active-set iterations before the exhaustive fallback.
    pub max_active_set_iterations: u32,
    /// `auto` (the fused AVX2 + FMA step where the CPU and the model allow
    /// it) or `scalar` (the scalar step everywhere).
    pub kernel: String,
}

impl Default for SolverSpec {
    fn default() -> Self {
        Self {
            scheme: crate::plant::solver::Scheme::DEFAULT.name().to_owned(),
            step_s: 1e-5,
            max_active_set_iterations: 8,
            kernel: crate::plant::solver::Kernel::Auto.name().to_owned(),
        }
    }
}

/// Clunk detection thresholds.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClunkSpec {
    /// Impacts on one mesh and flank closer than this to the previous one merge into one event, s.
    pub merge_window_s: f64,
    /// Impacts with a relative tooth velocity below this are not clunks, m/s.
    pub velocity_threshold_m_s: f64,
    /// How far the driver's demand must move, N·m, before the node starts a
    /// new manoeuvre (tip-in, tip-out).
    pub manoeuvre_threshold_nm: f64,
}

impl Default for ClunkSpec {
    fn default() -> Self {
        let d = crate::plant::clunk::ClunkSettings::default();
        Self {
            merge_window_s: d.merge_window_s,
            velocity_threshold_m_s: d.velocity_threshold_m_s,
            manoeuvre_threshold_nm: d.manoeuvre_threshold_nm,
        }
    }
}

/// The offline scenario.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Explicit mean-torque profile `[t_s, torque_nm]`, linear between points, constant after the last.
    #[serde(default)]
    pub mean_torque_nm: Option<Vec<[f64; 2]>>,
    /// Parametric tip-in / tip-out (alternative to `mean_torque_nm`).
    #[serde(default)]
    pub tip: Option<TipSpec>,
    /// Brake torque over time: `[[t_s, nm], …]` (the total, split by the
    /// brakes' shares) or a table of such profiles by brake name.
    #[serde(default)]
    pub brake_torque_nm: Option<BrakeProfileSpec>,
    /// Road grade over time, `[[t_s, pct], …]` (replaces `road_load.grade_pct`).
    #[serde(default)]
    pub grade_pct: Option<Vec<[f64; 2]>>,
    /// Clutch torque capacities over time by clutch name, `[[t_s, nm], …]`
    /// (replacing the element's `capacity_nm`).
    #[serde(default)]
    pub clutch_capacity_nm: Option<IndexMap<String, Vec<[f64; 2]>>>,
    /// The manoeuvres' windows; without them, they follow from the mean
    /// torque (a rise starts a tip-in, a fall a tip-out), and each shift is one.
    #[serde(default)]
    pub manoeuvres: Option<Vec<ManoeuvreSpec>>,
    /// Gear requests over time (a model with a gearbox).
    #[serde(default)]
    pub shifts: Vec<ShiftSpec>,
}

/// A gear request of a scenario.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShiftSpec {
    /// When the gear is requested, s.
    pub at_s: f64,
    /// The gear requested.
    pub gear: u8,
    /// Torque intervention: the mean engine torque is cut by this share
    /// while the shift's inertia phase runs (from the end of its torque
    /// phase until the on-coming clutch locks up), % (default 0).
    #[serde(default)]
    pub torque_reduction_pct: f64,
    /// The intervention's ramp in and out, s (default 0.05).
    #[serde(default = "default_reduction_ramp_s")]
    pub torque_reduction_ramp_s: f64,
}

fn default_reduction_ramp_s() -> f64 {
    0.05
}

/// One manoeuvre's window.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManoeuvreSpec {
    /// `tip-in`, `tip-out`, `shift` or `steady`.
    pub kind: String,
    /// Start, s.
    pub start_s: f64,
    /// End, s (the window is `[start_s, end_s)`); default: the next window's start or the end of the run.
    #[serde(default)]
    pub end_s: Option<f64>,
}

/// A scenario's brake torque.
#[derive(Debug, Clone, Deserialize)]
#[serde(try_from = "toml::Value")]
pub enum BrakeProfileSpec {
    /// The total, split by the brakes' shares.
    Total(Vec<[f64; 2]>),
    /// One profile per brake, by name (brakes not named get none).
    PerBrake(IndexMap<String, Vec<[f64; 2]>>),
}

/// A tip-in, hold and tip-out of the mean engine torque.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TipSpec {
    /// Mean torque before the tip-in and after the tip-out, N·m.
    pub base_torque_nm: f64,
    /// Mean torque during the hold, N·m.
    pub peak_torque_nm: f64,
    /// Start of the tip-in, s.
    pub start_s: f64,
    /// Duration of the tip-in ramp, s (or give `rise_rate_nm_per_s`).
    #[serde(default)]
    pub rise_s: Option<f64>,
    /// Tip-in rate of the mean torque, N·m/s: `rise_s = |peak − base| / rate`
    /// (an alternative to `rise_s`).
    #[serde(default)]
    pub rise_rate_nm_per_s: Option<f64>,
    /// Duration of the hold at peak, s.
    pub hold_s: f64,
    /// Duration of the tip-out ramp, s (or give `fall_rate_nm_per_s`).
    #[serde(default)]
    pub fall_s: Option<f64>,
    /// Tip-out rate of the mean torque, N·m/s: `fall_s = |peak − base| / rate`
    /// (an alternative to `fall_s`).
    #[serde(default)]
    pub fall_rate_nm_per_s: Option<f64>,
}

impl TryFrom<toml::Value> for BrakeProfileSpec {
    type Error = String;

    // By hand rather than `#[serde(untagged)]`, whose error says only that no
    // variant matched.
    fn try_from(v: toml::Value) -> Result<Self, String> {
        let what = "expected an array of [t_s, nm] points, or a table of such arrays by brake name";
        match v {
            toml::Value::Array(_) => v
                .try_into()
                .map(BrakeProfileSpec::Total)
                .map_err(|e| format!("invalid type: {what}: {e}")),
            toml::Value::Table(_) => v
                .try_into()
                .map(BrakeProfileSpec::PerBrake)
                .map_err(|e| format!("invalid type: {what}: {e}")),
            other => Err(format!("invalid type: {}, {what}", other.type_str())),
        }
    }
}
