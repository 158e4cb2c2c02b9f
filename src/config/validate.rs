//! Schema → checked [`RunConfig`]: every range and every name reference, with the field's path.

use std::path::{Path, PathBuf};

use super::prepared::ModelCache;
use super::schema::{BrakeProfileSpec, ElementSpec, FileSpec};
use super::{BrakeProfile, ConfigError, NodeSettings, RunConfig, Scenario};
use crate::plant::clunk::ClunkSettings;
use crate::plant::limits::MAX_BRAKES;
use crate::plant::manoeuvre::{windows_from_profile, Manoeuvre, ManoeuvreKind, ManoeuvreWindow};
use crate::plant::model::forcing::PiecewiseLinear;
use crate::plant::model::transmission_error::MAX_TE_ORDER;
use crate::plant::model::{
    Brake, Clutch, Coordinate, GearState, Gearbox, Harmonic, Loads, MeanTorqueProfile, Mesh, Model,
    ModelError, Powertrain, Shaft, TeHarmonic, ThrottleMap, TorqueConverter, TransmissionError,
};
use crate::plant::solver::{Kernel, Scheme, SolverSettings};

struct Check<'a> {
    file: &'a Path,
}

impl Check<'_> {
    fn fail<T>(
        &self,
        field: impl Into<String>,
        reason: impl Into<String>,
    ) -> Result<T, ConfigError> {
        Err(ConfigError::Field {
            file: self.file.to_owned(),
            field: field.into(),
            reason: reason.into(),
        })
    }

    /// One of a fixed set of names (`what`: what the names are, for the
    /// error, which lists them all).
    fn named<T>(
        &self,
        field: &str,
        what: &str,
        name: &str,
        parse: impl Fn(&str) -> Option<T>,
        names: &[&str],
    ) -> Result<T, ConfigError> {
        parse(name).map_or_else(
            || {
                self.fail(
                    field,
                    format!("unknown {what} `{name}` (one of: {})", names.join(", ")),
                )
            },
            Ok,
        )
    }

    fn finite(&self, field: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() {
            Ok(v)
        } else {
            self.fail(field, format!("must be a finite number, got {v}"))
        }
    }

    fn positive(&self, field: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            self.fail(field, format!("must be a finite number > 0, got {v}"))
        }
    }

    fn non_negative(&self, field: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            self.fail(field, format!("must be a finite number ≥ 0, got {v}"))
        }
    }

    fn ratio(&self, field: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && (0.0..1.0).contains(&v) {
            Ok(v)
        } else {
            self.fail(field, format!("a damping ratio must be in [0, 1), got {v}"))
        }
    }

    /// `elements` holds at most `max` elements of a kind (the solver's fixed buffers).
    fn at_most(&self, what: &str, n: usize, max: usize) -> Result<(), ConfigError> {
        if n > max {
            return self.fail(
                "elements",
                format!("{n} {what}; at most {max} are supported"),
            );
        }
        Ok(())
    }

    /// The index of the clutch named `name`, or the field's error naming the known ones.
    fn clutch(&self, field: &str, clutches: &[Clutch], name: &str) -> Result<usize, ConfigError> {
        clutches.iter().position(|c| c.name == name).map_or_else(
            || {
                self.fail(
                    field,
                    format!("no clutch named `{name}`{}", known_clutches(clutches)),
                )
            },
            Ok,
        )
    }

    fn coordinate(
        &self,
        field: &str,
        names: &[Coordinate],
        name: &str,
    ) -> Result<usize, ConfigError> {
        names.iter().position(|c| c.name == name).map_or_else(
            || {
                let known: Vec<&str> = names.iter().map(|c| c.name.as_str()).collect();
                self.fail(
                    field,
                    format!("no coordinate named `{name}` (known: {})", known.join(", ")),
                )
            },
            Ok,
        )
    }

    /// A tip ramp's duration from `<which>_s` or `<which>_rate_nm_per_s` (exactly one), s.
    fn ramp(
        &self,
        which: &str,
        duration_s: Option<f64>,
        rate_nm_per_s: Option<f64>,
        span_nm: f64,
    ) -> Result<f64, ConfigError> {
        let dur_field = format!("scenario.tip.{which}_s");
        let rate_field = format!("scenario.tip.{which}_rate_nm_per_s");
        match (duration_s, rate_nm_per_s) {
            (Some(_), Some(_)) => self.fail(
                rate_field,
                format!("give either `{which}_s` or `{which}_rate_nm_per_s`, not both"),
            ),
            (None, None) => self.fail(
                dur_field,
                format!("missing: give `{which}_s` or `{which}_rate_nm_per_s`"),
            ),
            (Some(d), None) => self.positive(&dur_field, d),
            (None, Some(rate)) => {
                let rate = self.positive(&rate_field, rate)?;
                if span_nm == 0.0 {
                    return self.fail(
                        rate_field,
                        format!(
                            "peak_torque_nm equals base_torque_nm, so a rate gives no ramp; give `{which}_s`"
                        ),
                    );
                }
                Ok(span_nm / rate)
            }
        }
    }

    /// Points with strictly ascending, finite abscissae and finite values.
    fn points(
        &self,
        field: &str,
        pts: &[[f64; 2]],
        what: &str,
    ) -> Result<PiecewiseLinear, ConfigError> {
        if pts.is_empty() {
            return self.fail(field, "needs at least one point");
        }
        for (i, p) in pts.iter().enumerate() {
            if !p[0].is_finite() || !p[1].is_finite() {
                return self.fail(format!("{field}[{i}]"), "must be finite numbers");
            }
            if i > 0 && p[0] <= pts[i - 1][0] {
                return self.fail(
                    format!("{field}[{i}]"),
                    format!("{what} must be strictly ascending"),
                );
            }
        }
        Ok(PiecewiseLinear::new(
            pts.iter().map(|p| (p[0], p[1])).collect(),
        ))
    }
}

/// Each element's fields by kind, for locating a wrong field.
///
/// `ElementSpec` is tagged by `kind` inside its table, so serde buffers the
/// table before it knows the variant and a mistyped field is reported at the
/// element (`elements.input_shaft`), not at the field. Deserialising each
/// element table again as its kind's plain struct names the field. A field
/// added to `ElementSpec` and not here makes every config with that element
/// fail (`deny_unknown_fields`), which `tests/config_files.rs` catches.
mod element_fields {
    use serde::Deserialize;

    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)] // Only deserialised, for the error's path.
    pub struct Shaft {
        kind: String,
        between: [String; 2],
        stiffness_nm_per_rad: f64,
    }

    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    pub struct GearPair {
        kind: String,
        driving: String,
        driven: String,
        r_driving_m: f64,
        r_driven_m: f64,
        mesh_stiffness_n_per_m: f64,
        lash_m: f64,
        #[serde(default)]
        contact_damping_n_s_per_m: f64,
        #[serde(default)]
        transmission_error: Option<crate::config::schema::TransmissionErrorSpec>,
    }

    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    pub struct Clutch {
        kind: String,
        between: [String; 2],
        stiffness_nm_per_rad: f64,
        capacity_nm: f64,
        #[serde(default)]
        viscous_nm_s_per_rad: f64,
        #[serde(default)]
        stuck_damping_nm_s_per_rad: f64,
    }

    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    pub struct TorqueConverter {
        kind: String,
        pump: String,
        turbine: String,
        capacity_factor: Vec<[f64; 2]>,
        torque_ratio: Vec<[f64; 2]>,
    }

    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    pub struct Gearbox {
        kind: String,
        between: [String; 2],
        stiffness_nm_per_rad: f64,
        ratios: Vec<f64>,
        fitted_gear: u8,
        capacity_nm: f64,
        shift_capacity_nm: f64,
        torque_phase_s: f64,
        inertia_phase_s: f64,
        #[serde(default)]
        viscous_nm_s_per_rad: f64,
    }

    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    pub struct Branch {
        kind: String,
        from: String,
        to: Vec<String>,
        stiffness_nm_per_rad: Vec<f64>,
    }
}

/// The field error of a schema mismatch, with the field's dotted path.
fn schema_error<E: std::fmt::Display>(
    file: &Path,
    prefix: &str,
    e: serde_path_to_error::Error<E>,
) -> ConfigError {
    let path = e.path().to_string();
    let field = match (prefix.is_empty(), path == ".") {
        (true, true) => "(top level)".into(),
        (true, false) => path,
        (false, true) => prefix.to_owned(),
        (false, false) => format!("{prefix}.{path}"),
    };
    ConfigError::Field {
        file: file.to_owned(),
        field,
        // The TOML layer appends its own "in `path`" line; the field is named already.
        reason: e
            .into_inner()
            .to_string()
            .lines()
            .filter(|l| !l.starts_with("in `"))
            .collect::<Vec<_>>()
            .join(" "),
    }
}

/// Re-reads each element whose kind is known as its kind's struct (see [`element_fields`]).
fn check_element_fields(doc: &toml::Value, file: &Path) -> Result<(), ConfigError> {
    let Some(elements) = doc.get("elements").and_then(toml::Value::as_table) else {
        return Ok(());
    };
    for (name, el) in elements {
        let prefix = format!("elements.{name}");
        let err = |e| schema_error(file, &prefix, e);
        match el.get("kind").and_then(toml::Value::as_str) {
            Some("shaft") => {
                serde_path_to_error::deserialize::<_, element_fields::Shaft>(el.clone())
                    .map_err(err)?;
            }
            Some("gear_pair") => {
                serde_path_to_error::deserialize::<_, element_fields::GearPair>(el.clone())
                    .map_err(err)?;
            }
            Some("branch") => {
                serde_path_to_error::deserialize::<_, element_fields::Branch>(el.clone())
                    .map_err(err)?;
            }
            Some("clutch") => {
                serde_path_to_error::deserialize::<_, element_fields::Clutch>(el.clone())
                    .map_err(err)?;
            }
            Some("torque_converter") => {
                serde_path_to_error::deserialize::<_, element_fields::TorqueConverter>(el.clone())
                    .map_err(err)?;
            }
            Some("gearbox") => {
                serde_path_to_error::deserialize::<_, element_fields::Gearbox>(el.clone())
                    .map_err(err)?;
            }
            // An unknown or missing kind is the schema's own error to report.
            _ => {}
        }
    }
    Ok(())
}

/// The checked config of a merged, overridden document; its model comes from
/// `models` when an identical powertrain was assembled before.
pub(super) fn from_document(
    doc: toml::Value,
    file: &Path,
    models: &ModelCache,
) -> Result<RunConfig, ConfigError> {
    let spec: Result<FileSpec, _> = serde_path_to_error::deserialize(doc.clone());
    let spec = match spec {
        Ok(spec) => spec,
        Err(e) => {
            // Locate a field inside an element first (the whole-file pass stops at the element).
            check_element_fields(&doc, file)?;
            return Err(schema_error(file, "", e));
        }
    };
    let ck = Check { file };

    if spec.coordinates.is_empty() {
        return ck.fail("coordinates", "at least one coordinate is needed");
    }
    let mut coordinates = Vec::with_capacity(spec.coordinates.len());
    for (name, c) in &spec.coordinates {
        let field = format!("coordinates.{name}.inertia_kg_m2");
        coordinates.push(Coordinate {
            name: name.clone(),
            inertia_kg_m2: ck.positive(&field, c.inertia_kg_m2)?,
        });
    }

    let mut shafts = Vec::new();
    let mut meshes = Vec::new();
    let mut clutches = Vec::new();
    let mut converters = Vec::new();
    let mut gearbox: Option<Gearbox> = None;
    for (name, el) in &spec.elements {
        let f = |k: &str| format!("elements.{name}.{k}");
        match el {
            ElementSpec::Shaft {
                between,
                stiffness_nm_per_rad,
            } => {
                let a = ck.coordinate(&f("between"), &coordinates, &between[0])?;
                let b = ck.coordinate(&f("between"), &coordinates, &between[1])?;
                if a == b {
                    return ck.fail(f("between"), "a shaft must join two different coordinates");
                }
                shafts.push(Shaft {
                    name: name.clone(),
                    a,
                    b,
                    stiffness_nm_per_rad: ck
                        .positive(&f("stiffness_nm_per_rad"), *stiffness_nm_per_rad)?,
                });
            }
            ElementSpec::GearPair {
                driving,
                driven,
                r_driving_m,
                r_driven_m,
                mesh_stiffness_n_per_m,
                lash_m,
                contact_damping_n_s_per_m,
                transmission_error,
            } => {
                let i = ck.coordinate(&f("driving"), &coordinates, driving)?;
                let j = ck.coordinate(&f("driven"), &coordinates, driven)?;
                if i == j {
                    return ck.fail(
                        f("driven"),
                        "the driven gear must differ from the driving gear",
                    );
                }
                meshes.push(Mesh {
                    name: name.clone(),
                    driving: i,
                    driven: j,
                    r_driving_m: ck.positive(&f("r_driving_m"), *r_driving_m)?,
                    r_driven_m: ck.positive(&f("r_driven_m"), *r_driven_m)?,
                    stiffness_n_per_m: ck
                        .positive(&f("mesh_stiffness_n_per_m"), *mesh_stiffness_n_per_m)?,
                    lash_m: ck.non_negative(&f("lash_m"), *lash_m)?,
                    contact_damping_n_s_per_m: ck.non_negative(
                        &f("contact_damping_n_s_per_m"),
                        *contact_damping_n_s_per_m,
                    )?,
                    transmission_error: transmission_error
                        .as_ref()
                        .map(|te| check_transmission_error(&ck, &f("transmission_error"), te))
                        .transpose()?,
                });
            }
            ElementSpec::Clutch {
                between,
                stiffness_nm_per_rad,
                capacity_nm,
                viscous_nm_s_per_rad,
                stuck_damping_nm_s_per_rad,
            } => {
                let a = ck.coordinate(&f("between"), &coordinates, &between[0])?;
                let b = ck.coordinate(&f("between"), &coordinates, &between[1])?;
                if a == b {
                    return ck.fail(f("between"), "a clutch must join two different coordinates");
                }
                clutches.push(Clutch {
                    name: name.clone(),
                    driving: a,
                    driven: b,
                    stiffness_nm_per_rad: ck
                        .positive(&f("stiffness_nm_per_rad"), *stiffness_nm_per_rad)?,
                    capacity_nm: ck.non_negative(&f("capacity_nm"), *capacity_nm)?,
                    viscous_nm_s_per_rad: ck
                        .non_negative(&f("viscous_nm_s_per_rad"), *viscous_nm_s_per_rad)?,
                    stuck_damping_nm_s_per_rad: ck.non_negative(
                        &f("stuck_damping_nm_s_per_rad"),
                        *stuck_damping_nm_s_per_rad,
                    )?,
                    initial_slip_rad_s: 0.0,
                    ratio: 1.0,
                    in_base: true,
                });
            }
            ElementSpec::TorqueConverter {
                pump,
                turbine,
                capacity_factor,
                torque_ratio,
            } => {
                let a = ck.coordinate(&f("pump"), &coordinates, pump)?;
                let b = ck.coordinate(&f("turbine"), &coordinates, turbine)?;
                if a == b {
                    return ck.fail(f("turbine"), "the turbine must differ from the pump");
                }
                let k = ck.points(&f("capacity_factor"), capacity_factor, "speed ratios")?;
                for (i, &(sr, kf)) in k.points().iter().enumerate() {
                    if !(0.0..=1.0).contains(&sr) || kf <= 0.0 {
                        return ck.fail(
                            format!("{}[{i}]", f("capacity_factor")),
                            format!("needs a speed ratio in [0, 1] and K > 0, got [{sr}, {kf}]"),
                        );
                    }
                }
                let tr = ck.points(&f("torque_ratio"), torque_ratio, "speed ratios")?;
                for (i, &(sr, r)) in tr.points().iter().enumerate() {
                    if !(0.0..=1.0).contains(&sr) || r <= 0.0 {
                        return ck.fail(
                            format!("{}[{i}]", f("torque_ratio")),
                            format!(
                                "needs a speed ratio in [0, 1] and a torque ratio > 0, got [{sr}, {r}]"
                            ),
                        );
                    }
                }
                converters.push(TorqueConverter::new(
                    name.clone(),
                    a,
                    b,
                    k.points().to_vec(),
                    tr.points().to_vec(),
                ));
            }
            ElementSpec::Gearbox {
                between,
                stiffness_nm_per_rad,
                ratios,
                fitted_gear,
                capacity_nm,
                shift_capacity_nm,
                torque_phase_s,
                inertia_phase_s,
                viscous_nm_s_per_rad,
            } => {
                if let Some(other) = &gearbox {
                    return ck.fail(
                        format!("elements.{name}"),
                        format!("a model has one gearbox, and `{}` is one", other.name),
                    );
                }
                let a = ck.coordinate(&f("between"), &coordinates, &between[0])?;
                let b = ck.coordinate(&f("between"), &coordinates, &between[1])?;
                if a == b {
                    return ck.fail(
                        f("between"),
                        "a gearbox must join two different coordinates",
                    );
                }
                let max = crate::plant::limits::MAX_GEARS;
                if ratios.is_empty() || ratios.len() > max {
                    return ck.fail(
                        f("ratios"),
                        format!("a gearbox has 1 to {max} gears, got {}", ratios.len()),
                    );
                }
                for (i, &r) in ratios.iter().enumerate() {
                    ck.positive(&format!("{}[{i}]", f("ratios")), r)?;
                }
                if *fitted_gear == 0 || usize::from(*fitted_gear) > ratios.len() {
                    return ck.fail(
                        f("fitted_gear"),
                        format!("must be a gear of the gearbox, 1 to {}", ratios.len()),
                    );
                }
                let capacity_nm = ck.positive(&f("capacity_nm"), *capacity_nm)?;
                let shift_capacity_nm =
                    ck.non_negative(&f("shift_capacity_nm"), *shift_capacity_nm)?;
                if shift_capacity_nm > capacity_nm {
                    return ck.fail(
                        f("shift_capacity_nm"),
                        format!("must not exceed `capacity_nm` ({capacity_nm}), got {shift_capacity_nm}"),
                    );
                }
                gearbox = Some(Gearbox {
                    name: name.clone(),
                    input: a,
                    output: b,
                    stiffness_nm_per_rad: ck
                        .positive(&f("stiffness_nm_per_rad"), *stiffness_nm_per_rad)?,
                    ratios: ratios.clone(),
                    fitted_gear: *fitted_gear,
                    capacity_nm,
                    shift_capacity_nm,
                    torque_phase_s: ck.positive(&f("torque_phase_s"), *torque_phase_s)?,
                    inertia_phase_s: ck.positive(&f("inertia_phase_s"), *inertia_phase_s)?,
                    viscous_nm_s_per_rad: ck
                        .non_negative(&f("viscous_nm_s_per_rad"), *viscous_nm_s_per_rad)?,
                });
            }
            ElementSpec::Branch {
                from,
                to,
                stiffness_nm_per_rad,
            } => {
                let a = ck.coordinate(&f("from"), &coordinates, from)?;
                if to.is_empty() {
                    return ck.fail(f("to"), "a branch needs at least one coordinate to feed");
                }
                if to.len() != stiffness_nm_per_rad.len() {
                    return ck.fail(
                        f("stiffness_nm_per_rad"),
                        format!(
                            "{} stiffnesses for {} branch legs",
                            stiffness_nm_per_rad.len(),
                            to.len()
                        ),
                    );
                }
                for (leg, (target, k)) in to.iter().zip(stiffness_nm_per_rad).enumerate() {
                    let b = ck.coordinate(&format!("{}[{leg}]", f("to")), &coordinates, target)?;
                    if a == b {
                        return ck.fail(
                            format!("{}[{leg}]", f("to")),
                            "a branch leg must end elsewhere",
                        );
                    }
                    shafts.push(Shaft {
                        name: format!("{name}.{target}"),
                        a,
                        b,
                        stiffness_nm_per_rad: ck
                            .positive(&format!("{}[{leg}]", f("stiffness_nm_per_rad")), *k)?,
                    });
                }
            }
        }
    }
    use crate::plant::limits::{MAX_CLUTCHES, MAX_CONVERTERS, MAX_MESHES};
    ck.at_most("gear pairs", meshes.len(), MAX_MESHES)?;
    // A shift holds two gears' clutches beside the elements'.
    let gear_rows = if gearbox.is_some() { 2 } else { 0 };
    let what = if gearbox.is_some() {
        "clutches (a gearbox's shift counting two)"
    } else {
        "clutches"
    };
    ck.at_most(what, clutches.len() + gear_rows, MAX_CLUTCHES)?;
    ck.at_most("torque converters", converters.len(), MAX_CONVERTERS)?;
    for tc in &converters {
        // The base model needs its spring: the converter's fluid path is a
        // forcing, and without a lock-up clutch the engine would be joined
        // to the driveline by no stiffness at all.
        let joined = |c: &Clutch| {
            (c.driving, c.driven) == (tc.pump, tc.turbine)
                || (c.driving, c.driven) == (tc.turbine, tc.pump)
        };
        if !clutches.iter().any(joined) {
            return ck.fail(
                format!("elements.{}", tc.name),
                "a torque converter needs a lock-up clutch element between its pump and turbine (`kind = \"clutch\"`; `capacity_nm = 0` keeps it open)",
            );
        }
    }
    for (name, &rpm) in &spec.initial.clutch_slip_rpm {
        let field = format!("initial.clutch_slip_rpm.{name}");
        let i = ck.clutch(&field, &clutches, name)?;
        clutches[i].initial_slip_rad_s = ck.finite(&field, rpm)? * std::f64::consts::PI / 30.0;
    }

    let flexible = coordinates.len() - 1;
    let d = &spec.damping;
    let first = ck.ratio("damping.first_mode", d.first_mode)?;
    let other = ck.ratio("damping.other_modes", d.other_modes)?;
    if d.per_mode.len() > flexible {
        return ck.fail(
            "damping.per_mode",
            format!("{} ratios for {flexible} flexible modes", d.per_mode.len()),
        );
    }
    let mut damping_ratios: Vec<f64> = (0..flexible)
        .map(|k| if k == 0 { first } else { other })
        .collect();
    for (k, &xi) in d.per_mode.iter().enumerate() {
        damping_ratios[k] = ck.ratio(&format!("damping.per_mode[{k}]"), xi)?;
    }

    let e = &spec.engine;
    let engine_coordinate = ck.coordinate("engine.coordinate", &coordinates, &e.coordinate)?;
    let mut harmonics = Vec::with_capacity(e.harmonics.len());
    for (k, h) in e.harmonics.iter().enumerate() {
        harmonics.push(Harmonic {
            order: ck.finite(&format!("engine.harmonics[{k}].order"), h.order)?,
            amplitude: ck.finite(&format!("engine.harmonics[{k}].amplitude"), h.amplitude)?,
        });
    }
    let throttle = ThrottleMap {
        map: ck.points("engine.throttle.map", &e.throttle.map, "throttle positions")?,
        lag_s: ck.non_negative("engine.throttle.lag_s", e.throttle.lag_s)?,
    };

    let road_load_coordinate = ck.coordinate(
        "road_load.coordinate",
        &coordinates,
        &spec.road_load.coordinate,
    )?;
    let road_load_nm = ck.non_negative("road_load.torque_nm", spec.road_load.torque_nm)?;
    let loads = check_loads(&ck, &spec, &coordinates, road_load_coordinate)?;
    let initial_rpm = ck.finite("initial.engine_speed_rpm", spec.initial.engine_speed_rpm)?;

    let s = &spec.solver;
    let scheme = ck.named(
        "solver.scheme",
        "scheme",
        &s.scheme,
        Scheme::from_name,
        &Scheme::ALL.map(Scheme::name),
    )?;
    let kernel = ck.named(
        "solver.kernel",
        "kernel",
        &s.kernel,
        Kernel::from_name,
        &Kernel::ALL.map(Kernel::name),
    )?;
    let solver = SolverSettings {
        scheme,
        step_s: ck.positive("solver.step_s", s.step_s)?,
        max_active_set_iterations: s.max_active_set_iterations.max(1),
        kernel,
    };
    let clunk = ClunkSettings {
        merge_window_s: ck.non_negative("clunk.merge_window_s", spec.clunk.merge_window_s)?,
        velocity_threshold_m_s: ck.non_negative(
            "clunk.velocity_threshold_m_s",
            spec.clunk.velocity_threshold_m_s,
        )?,
        manoeuvre_threshold_nm: ck.positive(
            "clunk.manoeuvre_threshold_nm",
            spec.clunk.manoeuvre_threshold_nm,
        )?,
    };

    let sc = &spec.scenario;
    let duration_s = ck.positive("scenario.duration_s", sc.duration_s)?;
    if solver.step_s > duration_s {
        return ck.fail(
            "solver.step_s",
            format!("step {} s is longer than the scenario", solver.step_s),
        );
    }
    let mean_torque: MeanTorqueProfile = match (&sc.mean_torque_nm, &sc.tip) {
        (Some(_), Some(_)) => {
            return ck.fail(
                "scenario",
                "give either `mean_torque_nm` points or a `tip` table, not both",
            );
        }
        (None, None) => {
            return ck.fail("scenario", "needs `mean_torque_nm` points or a `tip` table")
        }
        (Some(points), None) => ck.points("scenario.mean_torque_nm", points, "times")?,
        (None, Some(tip)) => {
            let base = ck.finite("scenario.tip.base_torque_nm", tip.base_torque_nm)?;
            let peak = ck.finite("scenario.tip.peak_torque_nm", tip.peak_torque_nm)?;
            let t0 = ck.non_negative("scenario.tip.start_s", tip.start_s)?;
            let span_nm = (peak - base).abs();
            let rise = ck.ramp("rise", tip.rise_s, tip.rise_rate_nm_per_s, span_nm)?;
            let hold = ck.non_negative("scenario.tip.hold_s", tip.hold_s)?;
            let fall = ck.ramp("fall", tip.fall_s, tip.fall_rate_nm_per_s, span_nm)?;
            let mut pts = vec![(0.0, base)];
            if t0 > 0.0 {
                pts.push((t0, base));
            }
            pts.push((t0 + rise, peak));
            if hold > 0.0 {
                pts.push((t0 + rise + hold, peak));
            }
            pts.push((t0 + rise + hold + fall, base));
            PiecewiseLinear::new(pts)
        }
    };
    let brake = match &sc.brake_torque_nm {
        None => None,
        Some(BrakeProfileSpec::Total(points)) => {
            if spec.brakes.is_empty() {
                return ck.fail("scenario.brake_torque_nm", "the config has no [brakes]");
            }
            let p = ck.points("scenario.brake_torque_nm", points, "times")?;
            non_negative_values(&ck, "scenario.brake_torque_nm", &p)?;
            Some(BrakeProfile::Total(p))
        }
        Some(BrakeProfileSpec::PerBrake(by_name)) => {
            let mut per = vec![None; spec.brakes.len()];
            for (name, points) in by_name {
                let field = format!("scenario.brake_torque_nm.{name}");
                let Some(i) = spec.brakes.get_index_of(name) else {
                    let known: Vec<&str> = spec.brakes.keys().map(String::as_str).collect();
                    return ck.fail(
                        field,
                        format!("no brake named `{name}` (known: {})", known.join(", ")),
                    );
                };
                let p = ck.points(&field, points, "times")?;
                non_negative_values(&ck, &field, &p)?;
                per[i] = Some(p);
            }
            Some(BrakeProfile::PerBrake(per))
        }
    };
    let grade_pct = match &sc.grade_pct {
        None => None,
        Some(points) => {
            let p = ck.points("scenario.grade_pct", points, "times")?;
            for (i, &(_, g)) in p.points().iter().enumerate() {
                check_grade(&ck, &format!("scenario.grade_pct[{i}]"), g)?;
            }
            if spec.road_load.mass_kg.is_none() && p.points().iter().any(|q| q.1 != 0.0) {
                return ck.fail("scenario.grade_pct", "a grade needs road_load.mass_kg");
            }
            Some(p)
        }
    };

    let nd = &spec.node;
    if !super::is_valid_instance_name(&nd.instance) {
        return ck.fail(
            "node.instance",
            format!(
                "`{}` must be 1 to {} letters, digits, `_` or `-`",
                nd.instance,
                super::INSTANCE_NAME_MAX
            ),
        );
    }
    let frame_period_s = ck.positive("node.frame_period_s", nd.frame_period_s)?;
    let ratio = frame_period_s / solver.step_s;
    if (ratio - ratio.round()).abs() > 1e-6 * ratio || ratio.round() < 1.0 || ratio.round() > 1e6 {
        return ck.fail(
            "node.frame_period_s",
            format!(
                "{frame_period_s} s is not a whole number (1..1e6) of solver steps of {} s",
                solver.step_s
            ),
        );
    }
    let command_timeout_s = match ck.non_negative("node.command_timeout_s", nd.command_timeout_s)? {
        0.0 => None,
        t => Some(t),
    };
    let sp = &nd.speeds;
    let mut speed_coordinates = [0; 5];
    for (slot, (field, name)) in speed_coordinates.iter_mut().zip([
        ("node.speeds.turbine", &sp.turbine),
        ("node.speeds.output_shaft", &sp.output_shaft),
        ("node.speeds.propshaft", &sp.propshaft),
        ("node.speeds.wheel", &sp.wheel),
        ("node.speeds.vehicle", &sp.vehicle),
    ]) {
        *slot = ck.coordinate(field, &coordinates, name)?;
    }
    let steps_per_frame = ratio.round() as u32;
    let max_steps = crate::plant::limits::MAX_STEPS_PER_FRAME;
    if nd.telemetry_steps && steps_per_frame as usize > max_steps {
        return ck.fail(
            "node.telemetry_steps",
            format!(
                "step-level telemetry carries at most {max_steps} steps per frame; this config has {steps_per_frame}"
            ),
        );
    }
    let base_dir = file
        .parent()
        .filter(|p| !p.as_os_str().is_empty() && p.exists());
    let resolve = |f: &str| base_dir.map_or_else(|| PathBuf::from(f), |d| d.join(f));
    if !nd.dbc.is_empty() && !nd.can_map.is_empty() {
        return ck.fail(
            "node.can_map",
            "set either node.dbc (our interface in another DBC) or node.can_map (whose map names its DBC), not both",
        );
    }
    let driven_axle = match nd.driven_axle.as_str() {
        "rear" => super::Axle::Rear,
        "front" => super::Axle::Front,
        other => {
            return ck.fail(
                "node.driven_axle",
                format!("`{other}`: expected `rear` or `front`"),
            )
        }
    };
    let commanded_clutch = if nd.commanded_clutch.is_empty() {
        match clutches.len() {
            0 => None,
            1 => Some(0),
            _ => {
                return ck.fail(
                    "node.commanded_clutch",
                    format!(
                    "the model has {} clutches: name the one a `clutch_capacity` command drives{}",
                    clutches.len(),
                    known_clutches(&clutches)
                ),
                )
            }
        }
    } else {
        Some(ck.clutch("node.commanded_clutch", &clutches, &nd.commanded_clutch)?)
    };
    let node = NodeSettings {
        instance: nd.instance.clone(),
        can: (!nd.can.is_empty()).then(|| nd.can.clone()),
        frame_period_s,
        steps_per_frame,
        dbc: (!nd.dbc.is_empty()).then(|| resolve(&nd.dbc)),
        can_map: (!nd.can_map.is_empty()).then(|| resolve(&nd.can_map)),
        driven_axle,
        commanded_clutch,
        command_timeout_s,
        timeout_ramp_pct_per_s: ck
            .positive("node.timeout_ramp_pct_per_s", nd.timeout_ramp_pct_per_s)?,
        record_dir: (!nd.record_dir.is_empty()).then(|| PathBuf::from(&nd.record_dir)),
        tyre_radius_m: ck.positive("node.tyre_radius_m", nd.tyre_radius_m)?,
        speed_coordinates,
        telemetry: nd.telemetry,
        telemetry_steps: nd.telemetry_steps,
    };

    let clutch_capacity = match &sc.clutch_capacity_nm {
        None => Vec::new(),
        Some(by_name) => {
            let mut per = vec![None; clutches.len()];
            for (name, points) in by_name {
                let field = format!("scenario.clutch_capacity_nm.{name}");
                let i = ck.clutch(&field, &clutches, name)?;
                let p = ck.points(&field, points, "times")?;
                for (k, &(_, v)) in p.points().iter().enumerate() {
                    if v < 0.0 {
                        return ck.fail(
                            format!("{field}[{k}]"),
                            format!("a torque capacity must be ≥ 0, got {v}"),
                        );
                    }
                }
                per[i] = Some(p);
            }
            per
        }
    };
    let initial_gear = match (&gearbox, spec.initial.gear) {
        (None, None) => None,
        (None, Some(_)) => {
            return ck.fail(
                "initial.gear",
                "the model has no gearbox (`kind = \"gearbox\"`)",
            )
        }
        (Some(gb), None) => Some(gb.fitted_gear),
        (Some(gb), Some(g)) if gb.has_gear(g) => Some(g),
        (Some(gb), Some(g)) => {
            return ck.fail(
                "initial.gear",
                format!("the gearbox has gears 1 to {}, got {g}", gb.gear_count()),
            )
        }
    };
    let shifts = check_shifts(&ck, &sc.shifts, gearbox.as_ref(), initial_gear, duration_s)?;
    let mut powertrain = Powertrain {
        coordinates,
        shafts,
        meshes,
        clutches,
        converters,
        damping_ratios,
        engine_coordinate,
        harmonics,
        road_load_coordinate,
        road_load_nm,
        loads,
        gearbox,
        gear_state: None,
    };
    if let Some(g) = initial_gear {
        powertrain = powertrain
            .in_state(GearState::InGear(g))
            .expect("the initial gear is the gearbox's");
    }
    let model = models.get_or_assemble(powertrain, |p| assemble(&ck, p, initial_gear))?;
    let initial_engine_speed_rad_s = initial_rpm * std::f64::consts::PI / 30.0;
    // The operating point must exist before anything runs.
    let manoeuvres = match &sc.manoeuvres {
        None => windows_from_profile(mean_torque.points(), duration_s),
        Some(list) => check_manoeuvres(&ck, list, duration_s)?,
    };
    let scenario = Scenario {
        duration_s,
        mean_torque,
        brake,
        grade_pct,
        clutch_capacity,
        manoeuvres,
        shifts,
    };
    let inputs0 = scenario.load_inputs_at(&model.powertrain.loads, 0.0);
    model
        .steady_state_with(
            scenario.mean_torque.at(0.0),
            initial_engine_speed_rad_s,
            &inputs0,
        )
        .map_err(|err| ConfigError::Field {
            file: file.to_owned(),
            field: "initial".into(),
            reason: err.to_string(),
        })?;
    Ok(RunConfig {
        name: spec.name,
        source: file.to_owned(),
        model,
        solver,
        clunk,
        scenario,
        throttle,
        initial_engine_speed_rad_s,
        initial_gear,
        node,
    })
}

/// Assembles the model of a checked powertrain and checks that every other
/// gear assembles too (a shift's model is made of two gears' pieces).
fn assemble(
    ck: &Check<'_>,
    powertrain: Powertrain,
    initial_gear: Option<u8>,
) -> Result<Model, ConfigError> {
    let model = Model::new(powertrain).map_err(|err| {
        let field = match &err {
            ModelError::DampingCount { .. } => "damping.per_mode",
            ModelError::SteadyStateInLash(_) => "initial",
            _ => "elements",
        };
        ConfigError::Field {
            file: ck.file.to_owned(),
            field: field.into(),
            reason: err.to_string(),
        }
    })?;
    if let Some(gb) = &model.powertrain.gearbox {
        for g in (1..=gb.gear_count()).filter(|&g| Some(g) != initial_gear) {
            let in_gear = model.powertrain.in_state(GearState::InGear(g));
            if let Some(Err(err)) = in_gear.map(Model::new) {
                return ck.fail(
                    format!("elements.{}", gb.name),
                    format!("in gear {g}: {err}"),
                );
            }
        }
    }
    Ok(model)
}

/// The scenario's gear requests, checked against the gearbox and in time order.
fn check_shifts(
    ck: &Check,
    list: &[super::schema::ShiftSpec],
    gearbox: Option<&Gearbox>,
    initial_gear: Option<u8>,
    duration_s: f64,
) -> Result<Vec<super::ScenarioShift>, ConfigError> {
    let mut out: Vec<super::ScenarioShift> = Vec::with_capacity(list.len());
    // The gear asked for last (the initial one before any request).
    let mut asked = initial_gear;
    for (i, s) in list.iter().enumerate() {
        let field = |k: &str| format!("scenario.shifts[{i}].{k}");
        let Some(gb) = gearbox else {
            return ck.fail(
                format!("scenario.shifts[{i}]"),
                "the model has no gearbox (`kind = \"gearbox\"`) to shift",
            );
        };
        let at_s = ck.non_negative(&field("at_s"), s.at_s)?;
        if at_s >= duration_s {
            return ck.fail(
                field("at_s"),
                format!("must lie inside the run (duration {duration_s} s), got {at_s}"),
            );
        }
        if let Some(prev) = out.last() {
            if at_s <= prev.at_s {
                return ck.fail(field("at_s"), "gear requests must come in time order");
            }
        }
        if !gb.has_gear(s.gear) {
            return ck.fail(
                field("gear"),
                format!(
                    "the gearbox has gears 1 to {}, got {}",
                    gb.gear_count(),
                    s.gear
                ),
            );
        }
        if asked == Some(s.gear) {
            return ck.fail(
                field("gear"),
                format!(
                    "gear {} is the one already engaged or asked for: the request would do nothing",
                    s.gear
                ),
            );
        }
        asked = Some(s.gear);
        let pct = ck.finite(&field("torque_reduction_pct"), s.torque_reduction_pct)?;
        if !(0.0..=100.0).contains(&pct) {
            return ck.fail(
                field("torque_reduction_pct"),
                format!("must lie in [0, 100], got {pct}"),
            );
        }
        let ramp_s =
            ck.non_negative(&field("torque_reduction_ramp_s"), s.torque_reduction_ramp_s)?;
        out.push(super::ScenarioShift {
            at_s,
            gear: s.gear,
            intervention: crate::plant::drivetrain::TorqueIntervention {
                reduction: pct / 100.0,
                ramp_s,
            },
        });
    }
    Ok(out)
}

/// A gear pair's transmission error: teeth, and distinct orders with sane amplitudes.
fn check_transmission_error(
    ck: &Check<'_>,
    field: &str,
    te: &crate::config::schema::TransmissionErrorSpec,
) -> Result<TransmissionError, ConfigError> {
    if te.teeth == 0 {
        return ck.fail(format!("{field}.teeth"), "a gear has at least one tooth");
    }
    if te.harmonics.is_empty() {
        return ck.fail(
            format!("{field}.harmonics"),
            "give at least one harmonic (`{ order = 1, amplitude_m = … }`), or leave the transmission error out",
        );
    }
    let mut harmonics = Vec::with_capacity(te.harmonics.len());
    for (i, h) in te.harmonics.iter().enumerate() {
        let at = |name: &str| format!("{field}.harmonics[{i}].{name}");
        if !(1..=MAX_TE_ORDER).contains(&h.order) {
            return ck.fail(
                at("order"),
                format!(
                    "an order of the tooth-mesh frequency from 1 to {MAX_TE_ORDER}, got {}",
                    h.order
                ),
            );
        }
        if te.harmonics[..i].iter().any(|o| o.order == h.order) {
            return ck.fail(at("order"), format!("order {} is given twice", h.order));
        }
        let a = ck.non_negative(&at("amplitude_m"), h.amplitude_m)?;
        // A transmission error is of microns: a millimetre is a unit slip (µm written as m).
        if a >= 1e-3 {
            return ck.fail(
                at("amplitude_m"),
                format!("a transmission error is of microns (5 µm is 5.0e-6 m), got {a} m"),
            );
        }
        harmonics.push(TeHarmonic {
            order: h.order,
            amplitude_m: a,
            phase_rad: ck.finite(&at("phase_rad"), h.phase_rad)?,
        });
    }
    Ok(TransmissionError {
        teeth: te.teeth,
        harmonics,
    })
}

/// `(known: …)` for an unknown clutch name, or that the config has none.
fn known_clutches(clutches: &[Clutch]) -> String {
    if clutches.is_empty() {
        " (the config has no clutch elements)".into()
    } else {
        let names: Vec<&str> = clutches.iter().map(|c| c.name.as_str()).collect();
        format!(" (known: {})", names.join(", "))
    }
}

/// A grade in %: finite and below 100 % (45°) either way.
fn check_grade(ck: &Check<'_>, field: &str, g: f64) -> Result<f64, ConfigError> {
    if g.is_finite() && g.abs() < 100.0 {
        Ok(g)
    } else {
        ck.fail(
            field,
            format!("a grade must be a finite % between -100 and 100, got {g}"),
        )
    }
}

/// Every value of a profile ≥ 0.
fn non_negative_values(
    ck: &Check<'_>,
    field: &str,
    p: &PiecewiseLinear,
) -> Result<(), ConfigError> {
    for (i, &(_, v)) in p.points().iter().enumerate() {
        if v < 0.0 {
            return ck.fail(
                format!("{field}[{i}]"),
                format!("a brake torque must be ≥ 0, got {v}"),
            );
        }
    }
    Ok(())
}

/// `[road_load]`'s physical terms (`road` is its checked coordinate),
/// `[brakes]` and `[engine.drag]`.
fn check_loads(
    ck: &Check<'_>,
    spec: &FileSpec,
    coordinates: &[Coordinate],
    road: usize,
) -> Result<Loads, ConfigError> {
    let r = &spec.road_load;
    let radius = match r.tyre_radius_m {
        Some(v) => ck.positive("road_load.tyre_radius_m", v)?,
        None => ck.positive("node.tyre_radius_m", spec.node.tyre_radius_m)?,
    };
    let rolling = ck.non_negative("road_load.rolling_resistance", r.rolling_resistance)?;
    let drag_area = ck.non_negative("road_load.drag_area_m2", r.drag_area_m2)?;
    let rho = ck.positive(
        "road_load.air_density_kg_m3",
        r.air_density_kg_m3.unwrap_or(1.2),
    )?;
    let grade_pct = check_grade(ck, "road_load.grade_pct", r.grade_pct)?;
    let mass = match r.mass_kg {
        Some(m) => ck.positive("road_load.mass_kg", m)?,
        None if rolling > 0.0 => {
            return ck.fail("road_load.rolling_resistance", "needs road_load.mass_kg")
        }
        None if grade_pct != 0.0 => {
            return ck.fail("road_load.grade_pct", "needs road_load.mass_kg")
        }
        None => 0.0,
    };
    let g = crate::plant::model::loads::GRAVITY_M_S2;
    let mut road_shared_with = Vec::with_capacity(r.shared_with.len());
    for (i, name) in r.shared_with.iter().enumerate() {
        let c = ck.coordinate(&format!("road_load.shared_with[{i}]"), coordinates, name)?;
        if c == road || road_shared_with.contains(&c) {
            return ck.fail(
                format!("road_load.shared_with[{i}]"),
                format!("`{name}` is named twice for the road load"),
            );
        }
        road_shared_with.push(c);
    }
    if spec.brakes.len() > MAX_BRAKES {
        return ck.fail(
            "brakes",
            format!(
                "{} brakes; at most {MAX_BRAKES} are supported",
                spec.brakes.len()
            ),
        );
    }
    let mut brakes = Vec::with_capacity(spec.brakes.len());
    for (name, b) in &spec.brakes {
        brakes.push(Brake {
            name: name.clone(),
            coordinate: ck.coordinate(
                &format!("brakes.{name}.coordinate"),
                coordinates,
                &b.coordinate,
            )?,
            share: ck.non_negative(&format!("brakes.{name}.share"), b.share)?,
        });
    }
    let shares: f64 = brakes.iter().map(|b| b.share).sum();
    if !brakes.is_empty() && (shares - 1.0).abs() > 1e-9 {
        return ck.fail(
            "brakes",
            format!("the brakes' shares sum to {shares}, not 1"),
        );
    }
    let engine_drag = match &spec.engine.drag {
        None => None,
        Some(d) => {
            let field = "engine.drag.torque_nm_at_rpm";
            let table = ck.points(field, &d.torque_nm_at_rpm, "engine speeds")?;
            for (i, &(rpm, nm)) in table.points().iter().enumerate() {
                if rpm < 0.0 || nm < 0.0 {
                    return ck.fail(
                        format!("{field}[{i}]"),
                        format!("engine speed and drag must be ≥ 0, got [{rpm}, {nm}]"),
                    );
                }
            }
            let rad_s = std::f64::consts::PI / 30.0;
            Some(PiecewiseLinear::new(
                table
                    .points()
                    .iter()
                    .map(|&(rpm, nm)| (rpm * rad_s, nm))
                    .collect(),
            ))
        }
    };
    Ok(Loads {
        road_shared_with,
        rolling_nm: rolling * mass * g * radius,
        aero_nm_per_rad2_s2: 0.5 * rho * drag_area * radius.powi(3),
        weight_nm: mass * g * radius,
        grade_pct,
        brakes,
        engine_drag,
    })
}

/// Explicit manoeuvre windows: known kinds, inside the run, in time order, not
/// overlapping; the gaps between them are steady, so that the windows tile the run.
fn check_manoeuvres(
    ck: &Check<'_>,
    list: &[super::schema::ManoeuvreSpec],
    duration_s: f64,
) -> Result<Vec<ManoeuvreWindow>, ConfigError> {
    let mut out: Vec<ManoeuvreWindow> = Vec::new();
    let mut at = 0.0;
    for (i, m) in list.iter().enumerate() {
        let field = format!("scenario.manoeuvres[{i}]");
        let kind: ManoeuvreKind = m
            .kind
            .parse()
            .or_else(|e: String| ck.fail(format!("{field}.kind"), e))?;
        let start = ck.non_negative(&format!("{field}.start_s"), m.start_s)?;
        let end = match m.end_s {
            Some(e) => ck.finite(&format!("{field}.end_s"), e)?,
            None => list.get(i + 1).map_or(duration_s, |n| n.start_s),
        };
        if start < at {
            return ck.fail(
                format!("{field}.start_s"),
                format!("starts at {start} s, before the previous window ends ({at} s)"),
            );
        }
        if end <= start || start >= duration_s {
            return ck.fail(
                field,
                format!("the window [{start}, {end}) s is empty or outside the run (0 to {duration_s} s)"),
            );
        }
        if start > at {
            out.push(ManoeuvreWindow {
                manoeuvre: Manoeuvre {
                    kind: ManoeuvreKind::Steady,
                    start_s: at,
                },
                end_s: start,
            });
        }
        let end = end.min(duration_s);
        out.push(ManoeuvreWindow {
            manoeuvre: Manoeuvre {
                kind,
                start_s: start,
            },
            end_s: end,
        });
        at = end;
    }
    if at < duration_s {
        out.push(ManoeuvreWindow {
            manoeuvre: Manoeuvre {
                kind: ManoeuvreKind::Steady,
                start_s: at,
            },
            end_s: duration_s,
        });
    }
    Ok(out)
}
