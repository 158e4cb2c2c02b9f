//! Configuration: TOML files under `hil-configs/` → a checked, run-ready [`RunConfig`].
//!
//! Loading happens in three stages, each with errors that name the file and the field:
//! 1. **read and merge**: a file may say `extends = "baseline.toml"` (relative to
//!    itself); the base is loaded first and the file's tables are merged into it
//!    key by key, so a variation states only what it changes (arrays are
//!    replaced whole). `--set NAME=VALUE` overrides are applied last, by the same
//!    dotted paths (`elements.transmission.lash_m`). Where two fields are
//!    alternatives ([`ALTERNATIVES`]: `scenario.tip` or `scenario.mean_torque_nm`,
//!    `scenario.tip.rise_s` or `scenario.tip.rise_rate_nm_per_s`), setting one
//!    replaces the other.
//! 2. **parse** into the schema of [`schema`], rejecting unknown keys;
//! 3. **validate** into [`RunConfig`], whose [`Model`] is already assembled.
//!
//! What enters: a file path (or the embedded baseline) and overrides. What
//! leaves: a [`RunConfig`], or a [`ConfigError`] naming the file, the field and
//! the reason. This layer uses only [`crate::plant`].
//!
//! Many override sets on one file (the points of a sweep or a calibration):
//! [`Prepared`] does stage 1 once and stages 2–3 per set, assembling the
//! model once per distinct powertrain; [`load`] and its siblings are one
//! [`Prepared`] used once.

mod prepared;
pub mod schema;
mod validate;

pub use prepared::{Prepared, MODEL_CACHE_CAPACITY};

use std::path::{Path, PathBuf};

use crate::plant::clunk::ClunkSettings;
use crate::plant::drivetrain::Drivetrain;
use crate::plant::manoeuvre::ManoeuvreWindow;
use crate::plant::model::forcing::PiecewiseLinear;
use crate::plant::model::{Clutch, LoadInputs, Loads, MeanTorqueProfile, Model, ThrottleMap};
use crate::plant::solver::SolverSettings;

/// The paper's baseline vehicle and scenario, embedded so that the binary runs without any file.
pub const EMBEDDED_BASELINE: &str = include_str!("../../hil-configs/paper/baseline.toml");
/// The name under which the embedded baseline reports itself.
pub const EMBEDDED_NAME: &str = "<embedded hil-configs/paper/baseline.toml>";

/// Errors while loading a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// File.
        file: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The file is not valid TOML.
    #[error("{file}: not valid TOML: {message}")]
    Syntax {
        /// File.
        file: PathBuf,
        /// The parser's message, with line and column.
        message: String,
    },
    /// `extends` chains back to a file already being loaded.
    #[error("{file}: `extends` forms a cycle")]
    ExtendsCycle {
        /// File.
        file: PathBuf,
    },
    /// A field is missing, mistyped, unknown or out of range.
    #[error("{file}: field `{field}`: {reason}")]
    Field {
        /// File (the top of the `extends` chain).
        file: PathBuf,
        /// Dotted path of the field.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A `--set NAME=VALUE` override cannot be applied.
    #[error("override `{name}`: {reason}")]
    Override {
        /// The dotted path given.
        name: String,
        /// What is wrong.
        reason: String,
    },
}

/// The offline scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Mean engine torque over time.
    pub mean_torque: MeanTorqueProfile,
    /// Brake torque over time; `None`: no braking.
    pub brake: Option<BrakeProfile>,
    /// Grade over time, %; `None`: the config's `road_load.grade_pct`.
    pub grade_pct: Option<PiecewiseLinear>,
    /// Each clutch's torque capacity over time (clutch order; empty or `None`:
    /// the element's constant `capacity_nm`).
    pub clutch_capacity: Vec<Option<PiecewiseLinear>>,
    /// The manoeuvres' windows, tiling `[0, duration_s)` in time order.
    pub manoeuvres: Vec<ManoeuvreWindow>,
    /// Gear requests in time order.
    pub shifts: Vec<ScenarioShift>,
}

/// A scenario's gear request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScenarioShift {
    /// When, s.
    pub at_s: f64,
    /// The gear requested.
    pub gear: u8,
    /// The torque intervention over the shift's inertia phase.
    pub intervention: crate::plant::drivetrain::TorqueIntervention,
}

/// A scenario's brake torque over time.
#[derive(Debug, Clone, PartialEq)]
pub enum BrakeProfile {
    /// The total, split by the brakes' shares.
    Total(PiecewiseLinear),
    /// One profile per brake (in the config's brake order); `None`: that brake stays off.
    PerBrake(Vec<Option<PiecewiseLinear>>),
}

impl Scenario {
    /// True when the scenario changes a load input over time (brakes or grade).
    pub fn drives_loads(&self) -> bool {
        self.brake.is_some() || self.grade_pct.is_some()
    }

    /// True when the scenario gives a clutch's capacity over time.
    pub fn drives_clutches(&self) -> bool {
        self.clutch_capacity.iter().any(Option::is_some)
    }

    /// Clutch `i`'s torque capacity at `t_s`, N·m (its profile, else its constant).
    pub fn clutch_capacity_at(&self, clutch: &Clutch, i: usize, t_s: f64) -> f64 {
        match self.clutch_capacity.get(i) {
            Some(Some(p)) => p.at(t_s),
            _ => clutch.capacity_nm,
        }
    }

    /// Sets each of the model's clutch elements (`clutches`,
    /// [`Powertrain::element_clutches`]) on `dt` to its capacity at `t_s`;
    /// allocation-free.
    ///
    /// [`Powertrain::element_clutches`]: crate::plant::model::Powertrain::element_clutches
    pub fn set_clutch_capacities(&self, clutches: &[Clutch], t_s: f64, dt: &mut Drivetrain) {
        for (i, c) in clutches.iter().enumerate() {
            dt.set_clutch_capacity(i, self.clutch_capacity_at(c, i, t_s));
        }
    }

    /// The load inputs at time `t_s`; allocation-free.
    pub fn load_inputs_at(&self, loads: &Loads, t_s: f64) -> LoadInputs {
        let mut inputs = loads.default_inputs();
        match &self.brake {
            None => {}
            Some(BrakeProfile::Total(p)) => inputs.brake_nm = loads.split_brake(p.at(t_s)),
            Some(BrakeProfile::PerBrake(per)) => {
                for (slot, p) in inputs.brake_nm.iter_mut().zip(per) {
                    *slot = p.as_ref().map_or(0.0, |p| p.at(t_s));
                }
            }
        }
        if let Some(g) = &self.grade_pct {
            inputs.grade_pct = g.at(t_s);
        }
        inputs
    }
}

/// A checked configuration with its assembled model.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// The config's `name`.
    pub name: String,
    /// Where it came from (a path, or [`EMBEDDED_NAME`]).
    pub source: PathBuf,
    /// The assembled model.
    pub model: Model,
    /// Solver settings.
    pub solver: SolverSettings,
    /// Clunk detector thresholds.
    pub clunk: ClunkSettings,
    /// The offline scenario.
    pub scenario: Scenario,
    /// Throttle map and lag for the real-time node.
    pub throttle: ThrottleMap,
    /// Engine speed at t = 0, rad/s.
    pub initial_engine_speed_rad_s: f64,
    /// The gear at t = 0 (`None` without a gearbox); [`RunConfig::model`] is assembled in it.
    pub initial_gear: Option<u8>,
    /// The real-time node's settings.
    pub node: NodeSettings,
}

/// Checked settings of the real-time node.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSettings {
    /// Instance name (letters, digits, `_`, `-`).
    pub instance: String,
    /// SocketCAN interface; `None` runs on the in-process bus.
    pub can: Option<String>,
    /// Frame period, s.
    pub frame_period_s: f64,
    /// Solver steps per frame (`frame_period_s / solver.step_s`, a whole number).
    pub steps_per_frame: u32,
    /// DBC file, resolved against the config's directory; `None`: the built-in DBC.
    pub dbc: Option<PathBuf>,
    /// Signal map, resolved against the config's directory; `None`: our own
    /// map over [`NodeSettings::dbc`].
    pub can_map: Option<PathBuf>,
    /// The driven axle.
    pub driven_axle: Axle,
    /// The clutch a `clutch_capacity` command drives (an index into the
    /// model's clutches); `None` without clutches.
    pub commanded_clutch: Option<usize>,
    /// Command timeout, s, for every received message; `None`: the map's.
    pub command_timeout_s: Option<f64>,
    /// Throttle ramp to zero in command timeout, %/s.
    pub timeout_ramp_pct_per_s: f64,
    /// Record directory, resolved against the working directory; `None`: no recording.
    pub record_dir: Option<PathBuf>,
    /// Tyre rolling radius, m.
    pub tyre_radius_m: f64,
    /// Coordinate indices behind TurbineSpeed, OutputShaftSpeed, PropShaftSpeed, WheelSpeed, VehicleSpeed.
    pub speed_coordinates: [usize; 5],
    /// Publish telemetry over iceoryx2.
    pub telemetry: bool,
    /// Also publish every internal step.
    pub telemetry_steps: bool,
}

/// An axle of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axle {
    /// The front axle.
    Front,
    /// The rear axle.
    Rear,
}

/// One `NAME=VALUE` override.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// Dotted path, e.g. `elements.transmission.lash_m`.
    pub name: String,
    /// The value as written; parsed as a TOML value, else taken as a string.
    pub value: String,
}

impl std::str::FromStr for Override {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (name, value) = s
            .split_once('=')
            .ok_or_else(|| format!("`{s}` is not NAME=VALUE"))?;
        if name.trim().is_empty() {
            return Err(format!("`{s}` has an empty NAME"));
        }
        Ok(Self {
            name: name.trim().to_owned(),
            value: value.trim().to_owned(),
        })
    }
}

/// Loads, merges, overrides and validates a config file.
pub fn load(path: &Path, overrides: &[Override]) -> Result<RunConfig, ConfigError> {
    Prepared::read(path)?.load(overrides)
}

/// Parses, overrides and validates config text that is not read from a file
/// (a fuzzer's input, a config held in memory); `name` stands for the file in
/// every error.
///
/// There is no directory to resolve `extends` against, so a document that has
/// one is refused with a [`ConfigError::Field`] on `extends` rather than
/// silently loaded without its base; use [`load`] for a file that extends
/// another. A relative `node.dbc` is resolved against `name`'s directory, as
/// [`load`] does.
pub fn load_str(text: &str, name: &Path, overrides: &[Override]) -> Result<RunConfig, ConfigError> {
    Prepared::from_text(text, name)?.load(overrides)
}

/// Loads the embedded baseline (with overrides).
pub fn load_embedded(overrides: &[Override]) -> Result<RunConfig, ConfigError> {
    Prepared::embedded()?.load(overrides)
}

/// Loads `path`, or the embedded baseline when `None`.
pub fn load_or_embedded(
    path: Option<&Path>,
    overrides: &[Override],
) -> Result<RunConfig, ConfigError> {
    match path {
        Some(p) => load(p, overrides),
        None => load_embedded(overrides),
    }
}

fn parse_toml(text: &str, file: &Path) -> Result<toml::Value, ConfigError> {
    text.parse::<toml::Table>()
        .map(toml::Value::Table)
        .map_err(|e| ConfigError::Syntax {
            file: file.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })
}

fn read_merged(path: &Path, chain: &mut Vec<PathBuf>) -> Result<toml::Value, ConfigError> {
    let canonical = path.canonicalize().map_err(|source| ConfigError::Io {
        file: path.to_owned(),
        source,
    })?;
    if chain.contains(&canonical) {
        return Err(ConfigError::ExtendsCycle {
            file: path.to_owned(),
        });
    }
    chain.push(canonical);
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        file: path.to_owned(),
        source,
    })?;
    let mut doc = parse_toml(&text, path)?;
    let extends = match doc.get("extends") {
        None => None,
        Some(toml::Value::String(s)) => Some(s.clone()),
        Some(other) => {
            return Err(ConfigError::Field {
                file: path.to_owned(),
                field: "extends".into(),
                reason: format!("expected a file name string, found {}", other.type_str()),
            })
        }
    };
    if let Some(base_name) = extends {
        let base_path = path.parent().unwrap_or(Path::new(".")).join(&base_name);
        let mut base = read_merged(&base_path, chain).map_err(|e| match e {
            ConfigError::Io { file, source } => ConfigError::Field {
                file: path.to_owned(),
                field: "extends".into(),
                reason: format!("cannot read {}: {source}", file.display()),
            },
            other => other,
        })?;
        if let Some(t) = doc.as_table_mut() {
            t.remove("extends");
        }
        rebase_paths(&mut base, Path::new(&base_name).parent());
        clear_alternatives(&mut base, &doc);
        merge(&mut base, doc);
        doc = base;
    }
    Ok(doc)
}

/// The fields that name files relative to the config that gives them.
const FILE_FIELDS: [&str; 2] = ["dbc", "can_map"];

/// Makes the relative file names of a base config (`node.dbc`,
/// `node.can_map`) relative to the file that extends it, whose directory
/// they are finally resolved against: `dir` is the base's directory as the
/// extending file names it.
fn rebase_paths(base: &mut toml::Value, dir: Option<&Path>) {
    let Some(dir) = dir.filter(|d| !d.as_os_str().is_empty()) else {
        return;
    };
    let Some(node) = table_at_mut(base, "node") else {
        return;
    };
    for key in FILE_FIELDS {
        if let Some(toml::Value::String(f)) = node.get_mut(key) {
            if !f.is_empty() && Path::new(f.as_str()).is_relative() {
                *f = dir.join(f.as_str()).to_string_lossy().into_owned();
            }
        }
    }
}

/// Fields that are alternatives to each other: `(table, one, other)`. A file may
/// give one of them; giving one in a variation (or by `--set`) replaces the
/// other inherited from a base file, and giving both in one file is an error.
pub const ALTERNATIVES: [(&str, &str, &str); 3] = [
    ("scenario", "tip", "mean_torque_nm"),
    ("scenario.tip", "rise_s", "rise_rate_nm_per_s"),
    ("scenario.tip", "fall_s", "fall_rate_nm_per_s"),
];

fn table_at_mut<'v>(doc: &'v mut toml::Value, dotted: &str) -> Option<&'v mut toml::Table> {
    let mut cur = doc.as_table_mut()?;
    for seg in dotted.split('.') {
        cur = cur.get_mut(seg)?.as_table_mut()?;
    }
    Some(cur)
}

fn table_at<'v>(doc: &'v toml::Value, dotted: &str) -> Option<&'v toml::Table> {
    let mut cur = doc.as_table()?;
    for seg in dotted.split('.') {
        cur = cur.get(seg)?.as_table()?;
    }
    Some(cur)
}

/// Removes from `base` each alternative that `over` replaces with its counterpart.
fn clear_alternatives(base: &mut toml::Value, over: &toml::Value) {
    for (table, a, b) in ALTERNATIVES {
        let Some(o) = table_at(over, table) else {
            continue;
        };
        let drop = match (o.contains_key(a), o.contains_key(b)) {
            (true, false) => b,
            (false, true) => a,
            _ => continue,
        };
        if let Some(t) = table_at_mut(base, table) {
            t.remove(drop);
        }
    }
}

/// Merges `over` into `base`: tables key by key, everything else replaced.
fn merge(base: &mut toml::Value, over: toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

/// Applies `--set` overrides by dotted path (numeric segments index arrays).
pub fn apply_overrides(doc: &mut toml::Value, overrides: &[Override]) -> Result<(), ConfigError> {
    for o in overrides {
        let value = parse_scalar(&o.value);
        for (table, a, b) in ALTERNATIVES {
            let drop = if o.name == format!("{table}.{a}") {
                b
            } else if o.name == format!("{table}.{b}") {
                a
            } else {
                continue;
            };
            if let Some(t) = table_at_mut(doc, table) {
                t.remove(drop);
            }
        }
        let err = |reason: String| ConfigError::Override {
            name: o.name.clone(),
            reason,
        };
        let segments: Vec<&str> = o.name.split('.').collect();
        let mut cur = &mut *doc;
        for (k, seg) in segments.iter().enumerate() {
            let last = k + 1 == segments.len();
            cur = match cur {
                toml::Value::Table(t) => {
                    if last {
                        if let Some(existing) = t.get(*seg) {
                            if existing.is_table() || existing.is_array() {
                                return Err(err(format!(
                                    "`{seg}` is a table or array, not a scalar"
                                )));
                            }
                        }
                        t.insert((*seg).to_owned(), value.clone());
                        break;
                    }
                    t.entry((*seg).to_owned())
                        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                }
                toml::Value::Array(a) => {
                    let i: usize = seg.parse().map_err(|_| {
                        err(format!("`{seg}` indexes an array and must be a number"))
                    })?;
                    let len = a.len();
                    let slot = a.get_mut(i).ok_or_else(|| {
                        err(format!("index {i} is past the array's {len} entries"))
                    })?;
                    if last {
                        *slot = value.clone();
                        break;
                    }
                    slot
                }
                _ => return Err(err(format!("`{seg}` is inside a scalar"))),
            };
        }
    }
    Ok(())
}

fn parse_scalar(text: &str) -> toml::Value {
    format!("v = {text}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_owned()))
}

/// Longest instance name: it becomes part of iceoryx2 service names and of a
/// systemd unit's instance (`driveline-hil@NAME.service`).
pub const INSTANCE_NAME_MAX: usize = 64;

/// Whether `name` can name a node instance: 1 to [`INSTANCE_NAME_MAX`] ASCII
/// letters, digits, `_` and `-`. One rule for the config's `node.instance`,
/// the `--instance` flags and the telemetry services, so a name the config
/// accepts is never refused later by the services, nor the other way round.
pub fn is_valid_instance_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= INSTANCE_NAME_MAX
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn load_str_validates_text_and_names_it_in_errors() {
        let name = Path::new("in-memory.toml");
        let cfg = load_str(EMBEDDED_BASELINE, name, &[]).expect("the baseline loads from text");
        assert_eq!(cfg.source, name);

        let err = load_str("name = [", name, &[]).unwrap_err();
        assert!(matches!(err, ConfigError::Syntax { .. }), "{err}");
        assert!(err.to_string().starts_with("in-memory.toml: "), "{err}");

        let err = load_str("extends = \"baseline.toml\"\n", name, &[]).unwrap_err();
        assert!(
            matches!(&err, ConfigError::Field { field, .. } if field == "extends"),
            "{err}"
        );
        assert!(err.to_string().starts_with("in-memory.toml: "), "{err}");
    }
}
