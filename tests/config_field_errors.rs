//! Every field of the config schema, given a wrong value, is refused with a
//! message naming the file, the field's dotted path and the reason.
//!
//! The list of fields is not written here: it is read from the schema itself.
//! Every table of the embedded baseline (plus a branch element, which the
//! baseline lacks) is given an unknown key, and the schema's refusal lists the
//! fields that table accepts ("expected one of `a`, `b`, …"). Every such field
//! must have a case in [`cases`], so a field added to the schema without a case
//! fails [`every_schema_field_has_a_case`]; every case must name a real field.
//! On top of each case's own wrong value, every numeric field gets a string and
//! NaN/inf, and every string field a number, automatically.

use std::collections::BTreeSet;
use std::path::Path;

use driveline_hil::config::{self, ConfigError, EMBEDDED_BASELINE};

/// The tables whose keys are names (coordinates, elements), not fields.
const NAME_MAPS: [&str; 2] = ["coordinates", "elements"];

fn baseline_doc() -> toml::Value {
    let mut doc: toml::Value = toml::Value::Table(EMBEDDED_BASELINE.parse().unwrap());
    // The baseline has no branch element; one that feeds nothing new (crown →
    // wheel_hub beside the driveshafts) keeps the model valid.
    let branch: toml::Table = "kind = \"branch\"\nfrom = \"crown\"\nto = [\"wheel_hub\"]\nstiffness_nm_per_rad = [1000.0]\n"
        .parse()
        .unwrap();
    doc["elements"]
        .as_table_mut()
        .unwrap()
        .insert("spare_branch".into(), toml::Value::Table(branch));
    // Nor a clutch; one beside the input shaft that never slips keeps it valid.
    let clutch: toml::Table = "kind = \"clutch\"\nbetween = [\"turbine\", \"input_hub\"]\nstiffness_nm_per_rad = 1000.0\ncapacity_nm = 1e6\n"
        .parse()
        .unwrap();
    doc["elements"]
        .as_table_mut()
        .unwrap()
        .insert("spare_clutch".into(), toml::Value::Table(clutch));
    // And a converter beside it (at equal speeds it carries nothing).
    let converter: toml::Table = "kind = \"torque_converter\"\npump = \"turbine\"\nturbine = \"input_hub\"\ncapacity_factor = [[0.0, 140.0], [0.9, 230.0]]\ntorque_ratio = [[0.0, 2.0], [0.85, 1.0]]\n"
        .parse()
        .unwrap();
    doc["elements"]
        .as_table_mut()
        .unwrap()
        .insert("spare_converter".into(), toml::Value::Table(converter));
    // Nor a gearbox: the input shaft to the sun becomes a two-speed one, in
    // 2nd (the paper's), with a request for 1st near the end.
    let gearbox: toml::Table = "kind = \"gearbox\"\nbetween = [\"input_hub\", \"sun\"]\nstiffness_nm_per_rad = 79550.0\nratios = [2.6, 1.5]\nfitted_gear = 2\ncapacity_nm = 500.0\nshift_capacity_nm = 200.0\ntorque_phase_s = 0.1\ninertia_phase_s = 0.3\n"
        .parse()
        .unwrap();
    doc["elements"]
        .as_table_mut()
        .unwrap()
        .insert("hub_to_sun".into(), toml::Value::Table(gearbox));
    // Nor a transmission error: the transmission's mesh gets one.
    let te: toml::Table =
        "teeth = 36\nharmonics = [{ order = 1, amplitude_m = 1.0e-6, phase_rad = 0.0 }]\n"
            .parse()
            .unwrap();
    doc["elements"]["transmission"]
        .as_table_mut()
        .unwrap()
        .insert("transmission_error".into(), toml::Value::Table(te));
    let shift: toml::Table = "at_s = 1.5\ngear = 1\n".parse().unwrap();
    doc["scenario"].as_table_mut().unwrap().insert(
        "shifts".into(),
        toml::Value::Array(vec![toml::Value::Table(shift)]),
    );
    doc
}

/// The schema-level name of a concrete dotted table path: map entries become
/// `*` (elements by their kind), array entries `[]`.
fn pattern(doc: &toml::Value, path: &[String]) -> String {
    let mut out = Vec::new();
    let mut cur = doc;
    for (i, seg) in path.iter().enumerate() {
        let parent_is_map = i > 0 && NAME_MAPS.contains(&path[i - 1].as_str()) && i == 1;
        cur = match cur {
            toml::Value::Table(t) => &t[seg.as_str()],
            toml::Value::Array(a) => &a[seg.parse::<usize>().unwrap()],
            _ => unreachable!(),
        };
        if parent_is_map {
            let kind = cur.get("kind").and_then(|k| k.as_str());
            out.push(kind.map_or("*".to_owned(), |k| format!("<{k}>")));
        } else if seg.parse::<usize>().is_ok() {
            let last = out.pop().unwrap_or_default();
            out.push(format!("{last}[]"));
        } else {
            out.push(seg.clone());
        }
    }
    out.join(".")
}

/// Every table in `doc` (arrays of tables included), as concrete paths.
fn tables(doc: &toml::Value, path: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    match doc {
        toml::Value::Table(t) => {
            let is_map = path.len() == 1 && NAME_MAPS.contains(&path[0].as_str());
            if !is_map {
                out.push(path.clone());
            }
            for (k, v) in t {
                path.push(k.clone());
                tables(v, path, out);
                path.pop();
            }
        }
        toml::Value::Array(a) if a.iter().all(|v| v.is_table()) => {
            for (i, v) in a.iter().enumerate() {
                path.push(i.to_string());
                tables(v, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

fn at_mut<'a>(doc: &'a mut toml::Value, path: &[&str]) -> &'a mut toml::Value {
    path.iter().fold(doc, |cur, seg| match cur {
        toml::Value::Array(a) => &mut a[seg.parse::<usize>().unwrap()],
        toml::Value::Table(t) => t
            .entry(seg.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new())),
        other => panic!("`{seg}` inside {other:?}"),
    })
}

fn parse_value(text: &str) -> toml::Value {
    let mut t: toml::Table = format!("v = {text}").parse().unwrap();
    t.remove("v").unwrap()
}

/// The schema's fields per table pattern, from its unknown-field refusals.
fn schema_fields() -> BTreeSet<String> {
    let doc = baseline_doc();
    let mut paths = Vec::new();
    tables(&doc, &mut Vec::new(), &mut paths);
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("probe.toml");
    let mut fields = BTreeSet::new();
    for p in &paths {
        let mut d = doc.clone();
        let segs: Vec<&str> = p.iter().map(String::as_str).collect();
        at_mut(&mut d, &segs)
            .as_table_mut()
            .unwrap()
            .insert("zz_not_a_field".into(), toml::Value::Integer(1));
        std::fs::write(&file, toml::to_string(&d).unwrap()).unwrap();
        let msg = config::load(&file, &[]).unwrap_err().to_string();
        assert!(
            msg.contains("unknown field `zz_not_a_field`"),
            "{p:?}: {msg}"
        );
        let expected = msg
            .split_once("expected")
            .unwrap_or_else(|| panic!("{p:?}: no field list in {msg}"))
            .1;
        let pat = pattern(&doc, p);
        for name in expected.split('`').skip(1).step_by(2) {
            // The tag of an element is a field of every kind.
            fields.insert(if pat.is_empty() {
                name.to_owned()
            } else {
                format!("{pat}.{name}")
            });
        }
        // An element's own table (not one inside it) is tagged by its kind.
        if pat.starts_with("elements.<") && pat.matches('.').count() == 1 {
            fields.insert(format!("{pat}.kind"));
        }
    }
    fields
}

/// One wrong value: the schema field it is for, the concrete dotted path to
/// set, the value (TOML text), the field the message must name and a reason it
/// must contain.
struct Case {
    field: &'static str,
    path: &'static str,
    value: &'static str,
    named: &'static str,
    reason: &'static str,
}

const fn case(
    field: &'static str,
    path: &'static str,
    value: &'static str,
    named: &'static str,
    reason: &'static str,
) -> Case {
    Case {
        field,
        path,
        value,
        named,
        reason,
    }
}

/// A field that takes any value of its type (free text, a file name resolved
/// later): only its type can be wrong, which the automatic cases check.
const fn any_of_type(field: &'static str, path: &'static str, value: &'static str) -> Case {
    Case {
        field,
        path,
        value,
        named: "",
        reason: "",
    }
}

fn cases() -> Vec<Case> {
    vec![
        any_of_type("name", "name", "\"x\""),
        case(
            "extends",
            "extends",
            "3",
            "extends",
            "expected a file name string",
        ),
        case(
            "coordinates",
            "coordinates",
            "{}",
            "coordinates",
            "at least one coordinate",
        ),
        case("elements", "elements", "3", "elements", "invalid type"),
        case("damping", "damping", "3", "damping", "invalid type"),
        case("engine", "engine", "3", "engine", "invalid type"),
        case("road_load", "road_load", "3", "road_load", "invalid type"),
        case("initial", "initial", "3", "initial", "invalid type"),
        case("solver", "solver", "3", "solver", "invalid type"),
        case("clunk", "clunk", "3", "clunk", "invalid type"),
        case("scenario", "scenario", "3", "scenario", "invalid type"),
        case("node", "node", "3", "node", "invalid type"),
        case(
            "coordinates.*.inertia_kg_m2",
            "coordinates.sun.inertia_kg_m2",
            "-1.0",
            "coordinates.sun.inertia_kg_m2",
            "> 0",
        ),
        any_of_type(
            "coordinates.*.description",
            "coordinates.sun.description",
            "\"x\"",
        ),
        case(
            "elements.<shaft>.kind",
            "elements.input_shaft.kind",
            "\"belt\"",
            "elements.input_shaft.kind",
            "unknown variant `belt`",
        ),
        case(
            "elements.<shaft>.between",
            "elements.input_shaft.between",
            "[\"turbine\", \"turbine\"]",
            "elements.input_shaft.between",
            "two different coordinates",
        ),
        case(
            "elements.<shaft>.between",
            "elements.input_shaft.between",
            "[\"turbine\"]",
            "elements.input_shaft.between",
            "invalid length 1",
        ),
        case(
            "elements.<shaft>.stiffness_nm_per_rad",
            "elements.input_shaft.stiffness_nm_per_rad",
            "0.0",
            "elements.input_shaft.stiffness_nm_per_rad",
            "> 0",
        ),
        case(
            "elements.<gear_pair>.kind",
            "elements.transmission.kind",
            "3",
            "elements.transmission.kind",
            "invalid type",
        ),
        case(
            "elements.<gear_pair>.driving",
            "elements.transmission.driving",
            "\"nope\"",
            "elements.transmission.driving",
            "no coordinate named `nope`",
        ),
        case(
            "elements.<gear_pair>.driven",
            "elements.transmission.driven",
            "\"sun\"",
            "elements.transmission.driven",
            "must differ from the driving gear",
        ),
        case(
            "elements.<gear_pair>.r_driving_m",
            "elements.transmission.r_driving_m",
            "-0.04",
            "elements.transmission.r_driving_m",
            "> 0",
        ),
        case(
            "elements.<gear_pair>.r_driven_m",
            "elements.transmission.r_driven_m",
            "0.0",
            "elements.transmission.r_driven_m",
            "> 0",
        ),
        case(
            "elements.<gear_pair>.mesh_stiffness_n_per_m",
            "elements.transmission.mesh_stiffness_n_per_m",
            "-5e8",
            "elements.transmission.mesh_stiffness_n_per_m",
            "> 0",
        ),
        case(
            "elements.<gear_pair>.lash_m",
            "elements.transmission.lash_m",
            "-0.001",
            "elements.transmission.lash_m",
            "≥ 0",
        ),
        case(
            "elements.<gear_pair>.contact_damping_n_s_per_m",
            "elements.transmission.contact_damping_n_s_per_m",
            "-1.0",
            "elements.transmission.contact_damping_n_s_per_m",
            "≥ 0",
        ),
        case(
            "elements.<gear_pair>.transmission_error",
            "elements.transmission.transmission_error",
            "3",
            "elements.transmission.transmission_error",
            "invalid type",
        ),
        case(
            "elements.<gear_pair>.transmission_error.teeth",
            "elements.transmission.transmission_error.teeth",
            "0",
            "elements.transmission.transmission_error.teeth",
            "at least one tooth",
        ),
        case(
            "elements.<gear_pair>.transmission_error.teeth",
            "elements.transmission.transmission_error.teeth",
            "-3",
            "elements.transmission.transmission_error.teeth",
            "invalid value",
        ),
        case(
            "elements.<gear_pair>.transmission_error.harmonics",
            "elements.transmission.transmission_error.harmonics",
            "[]",
            "elements.transmission.transmission_error.harmonics",
            "at least one harmonic",
        ),
        case(
            "elements.<gear_pair>.transmission_error.harmonics[].order",
            "elements.transmission.transmission_error.harmonics.0.order",
            "9",
            "elements.transmission.transmission_error.harmonics[0].order",
            "from 1 to 8",
        ),
        case(
            "elements.<gear_pair>.transmission_error.harmonics[].order",
            "elements.transmission.transmission_error.harmonics",
            "[{ order = 2, amplitude_m = 1e-6 }, { order = 2, amplitude_m = 2e-6 }]",
            "elements.transmission.transmission_error.harmonics[1].order",
            "given twice",
        ),
        case(
            "elements.<gear_pair>.transmission_error.harmonics[].amplitude_m",
            "elements.transmission.transmission_error.harmonics.0.amplitude_m",
            "-1e-6",
            "elements.transmission.transmission_error.harmonics[0].amplitude_m",
            "≥ 0",
        ),
        case(
            "elements.<gear_pair>.transmission_error.harmonics[].amplitude_m",
            "elements.transmission.transmission_error.harmonics.0.amplitude_m",
            "5.0",
            "elements.transmission.transmission_error.harmonics[0].amplitude_m",
            "of microns",
        ),
        any_of_type(
            "elements.<gear_pair>.transmission_error.harmonics[].phase_rad",
            "elements.transmission.transmission_error.harmonics.0.phase_rad",
            "-2.0",
        ),
        case(
            "elements.<clutch>.kind",
            "elements.spare_clutch.kind",
            "\"\"",
            "elements.spare_clutch.kind",
            "unknown variant",
        ),
        case(
            "elements.<clutch>.between",
            "elements.spare_clutch.between",
            "[\"turbine\", \"nowhere\"]",
            "elements.spare_clutch.between",
            "no coordinate named `nowhere`",
        ),
        case(
            "elements.<clutch>.stiffness_nm_per_rad",
            "elements.spare_clutch.stiffness_nm_per_rad",
            "0.0",
            "elements.spare_clutch.stiffness_nm_per_rad",
            "> 0",
        ),
        case(
            "elements.<clutch>.capacity_nm",
            "elements.spare_clutch.capacity_nm",
            "-1.0",
            "elements.spare_clutch.capacity_nm",
            "≥ 0",
        ),
        case(
            "elements.<clutch>.viscous_nm_s_per_rad",
            "elements.spare_clutch.viscous_nm_s_per_rad",
            "-1.0",
            "elements.spare_clutch.viscous_nm_s_per_rad",
            "≥ 0",
        ),
        case(
            "elements.<clutch>.stuck_damping_nm_s_per_rad",
            "elements.spare_clutch.stuck_damping_nm_s_per_rad",
            "-1.0",
            "elements.spare_clutch.stuck_damping_nm_s_per_rad",
            "≥ 0",
        ),
        case(
            "elements.<torque_converter>.kind",
            "elements.spare_converter.kind",
            "\"\"",
            "elements.spare_converter.kind",
            "unknown variant",
        ),
        case(
            "elements.<torque_converter>.pump",
            "elements.spare_converter.pump",
            "\"nowhere\"",
            "elements.spare_converter.pump",
            "no coordinate named `nowhere`",
        ),
        case(
            "elements.<torque_converter>.turbine",
            "elements.spare_converter.turbine",
            "\"turbine\"",
            "elements.spare_converter.turbine",
            "must differ from the pump",
        ),
        case(
            "elements.<torque_converter>.capacity_factor",
            "elements.spare_converter.capacity_factor",
            "[[0.0, 140.0], [1.5, 230.0]]",
            "elements.spare_converter.capacity_factor[1]",
            "speed ratio in [0, 1]",
        ),
        case(
            "elements.<torque_converter>.torque_ratio",
            "elements.spare_converter.torque_ratio",
            "[[0.0, -2.0]]",
            "elements.spare_converter.torque_ratio[0]",
            "torque ratio > 0",
        ),
        case(
            "node.commanded_clutch",
            "node.commanded_clutch",
            "\"nope\"",
            "node.commanded_clutch",
            "no clutch named `nope` (known: spare_clutch)",
        ),
        case(
            "elements.<gearbox>.kind",
            "elements.hub_to_sun.kind",
            "\"\"",
            "elements.hub_to_sun.kind",
            "unknown variant",
        ),
        case(
            "elements.<gearbox>.between",
            "elements.hub_to_sun.between",
            "[\"sun\", \"sun\"]",
            "elements.hub_to_sun.between",
            "two different coordinates",
        ),
        case(
            "elements.<gearbox>.stiffness_nm_per_rad",
            "elements.hub_to_sun.stiffness_nm_per_rad",
            "0.0",
            "elements.hub_to_sun.stiffness_nm_per_rad",
            "> 0",
        ),
        case(
            "elements.<gearbox>.ratios",
            "elements.hub_to_sun.ratios",
            "[2.6, -1.5]",
            "elements.hub_to_sun.ratios[1]",
            "> 0",
        ),
        case(
            "elements.<gearbox>.fitted_gear",
            "elements.hub_to_sun.fitted_gear",
            "3",
            "elements.hub_to_sun.fitted_gear",
            "1 to 2",
        ),
        case(
            "elements.<gearbox>.capacity_nm",
            "elements.hub_to_sun.capacity_nm",
            "0.0",
            "elements.hub_to_sun.capacity_nm",
            "> 0",
        ),
        case(
            "elements.<gearbox>.shift_capacity_nm",
            "elements.hub_to_sun.shift_capacity_nm",
            "600.0",
            "elements.hub_to_sun.shift_capacity_nm",
            "must not exceed `capacity_nm`",
        ),
        case(
            "elements.<gearbox>.torque_phase_s",
            "elements.hub_to_sun.torque_phase_s",
            "0.0",
            "elements.hub_to_sun.torque_phase_s",
            "> 0",
        ),
        case(
            "elements.<gearbox>.inertia_phase_s",
            "elements.hub_to_sun.inertia_phase_s",
            "-0.3",
            "elements.hub_to_sun.inertia_phase_s",
            "> 0",
        ),
        case(
            "elements.<gearbox>.viscous_nm_s_per_rad",
            "elements.hub_to_sun.viscous_nm_s_per_rad",
            "-1.0",
            "elements.hub_to_sun.viscous_nm_s_per_rad",
            "≥ 0",
        ),
        case(
            "initial.gear",
            "initial.gear",
            "9",
            "initial.gear",
            "gears 1 to 2, got 9",
        ),
        case(
            "scenario.shifts",
            "scenario.shifts",
            "[{ at_s = 0.5, gear = 1 }, { at_s = 0.4, gear = 2 }]",
            "scenario.shifts[1].at_s",
            "time order",
        ),
        case(
            "scenario.shifts[].at_s",
            "scenario.shifts.0.at_s",
            "5.0",
            "scenario.shifts[0].at_s",
            "inside the run",
        ),
        case(
            "scenario.shifts[].gear",
            "scenario.shifts.0.gear",
            "7",
            "scenario.shifts[0].gear",
            "gears 1 to 2, got 7",
        ),
        case(
            "scenario.shifts[].gear",
            "scenario.shifts.0.gear",
            "2",
            "scenario.shifts[0].gear",
            "already engaged or asked for",
        ),
        case(
            "scenario.shifts[].torque_reduction_pct",
            "scenario.shifts.0.torque_reduction_pct",
            "120.0",
            "scenario.shifts[0].torque_reduction_pct",
            "[0, 100]",
        ),
        case(
            "scenario.shifts[].torque_reduction_ramp_s",
            "scenario.shifts.0.torque_reduction_ramp_s",
            "-0.05",
            "scenario.shifts[0].torque_reduction_ramp_s",
            "≥ 0",
        ),
        case(
            "initial.clutch_slip_rpm",
            "initial.clutch_slip_rpm",
            "{ nope = 1.0 }",
            "initial.clutch_slip_rpm.nope",
            "no clutch named `nope` (known: spare_clutch)",
        ),
        case(
            "scenario.clutch_capacity_nm",
            "scenario.clutch_capacity_nm",
            "{ spare_clutch = [[0.0, -5.0]] }",
            "scenario.clutch_capacity_nm.spare_clutch[0]",
            "≥ 0",
        ),
        case(
            "elements.<branch>.kind",
            "elements.spare_branch.kind",
            "\"\"",
            "elements.spare_branch.kind",
            "unknown variant",
        ),
        case(
            "elements.<branch>.from",
            "elements.spare_branch.from",
            "\"nope\"",
            "elements.spare_branch.from",
            "no coordinate named `nope`",
        ),
        case(
            "elements.<branch>.to",
            "elements.spare_branch.to",
            "[\"crown\"]",
            "elements.spare_branch.to[0]",
            "must end elsewhere",
        ),
        case(
            "elements.<branch>.to",
            "elements.spare_branch.to",
            "[]",
            "elements.spare_branch.to",
            "at least one",
        ),
        case(
            "elements.<branch>.stiffness_nm_per_rad",
            "elements.spare_branch.stiffness_nm_per_rad",
            "[-1.0]",
            "elements.spare_branch.stiffness_nm_per_rad[0]",
            "> 0",
        ),
        case(
            "elements.<branch>.stiffness_nm_per_rad",
            "elements.spare_branch.stiffness_nm_per_rad",
            "[1.0, 2.0]",
            "elements.spare_branch.stiffness_nm_per_rad",
            "2 stiffnesses for 1 branch legs",
        ),
        case(
            "damping.first_mode",
            "damping.first_mode",
            "1.0",
            "damping.first_mode",
            "[0, 1)",
        ),
        case(
            "damping.other_modes",
            "damping.other_modes",
            "-0.01",
            "damping.other_modes",
            "[0, 1)",
        ),
        case(
            "damping.per_mode",
            "damping.per_mode",
            "[0.05, 1.5]",
            "damping.per_mode[1]",
            "[0, 1)",
        ),
        case(
            "damping.per_mode",
            "damping.per_mode",
            "[0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]",
            "damping.per_mode",
            "10 ratios for 9 flexible modes",
        ),
        case(
            "engine.coordinate",
            "engine.coordinate",
            "\"flywheel\"",
            "engine.coordinate",
            "no coordinate named `flywheel`",
        ),
        case(
            "engine.harmonics",
            "engine.harmonics",
            "[1.0]",
            "engine.harmonics[0]",
            "invalid type",
        ),
        case(
            "engine.harmonics[].order",
            "engine.harmonics.0.order",
            "nan",
            "engine.harmonics[0].order",
            "finite",
        ),
        case(
            "engine.harmonics[].amplitude",
            "engine.harmonics.2.amplitude",
            "-inf",
            "engine.harmonics[2].amplitude",
            "finite",
        ),
        case(
            "engine.throttle",
            "engine.throttle",
            "3",
            "engine.throttle",
            "invalid type",
        ),
        case(
            "engine.throttle.map",
            "engine.throttle.map",
            "[[0.0, 0.0], [0.0, 30.0]]",
            "engine.throttle.map[1]",
            "strictly ascending",
        ),
        case(
            "engine.throttle.map",
            "engine.throttle.map",
            "[]",
            "engine.throttle.map",
            "at least one point",
        ),
        case(
            "engine.throttle.map",
            "engine.throttle.map",
            "[[0.0, 0.0, 1.0]]",
            "engine.throttle.map[0]",
            "invalid length 3",
        ),
        case(
            "engine.throttle.lag_s",
            "engine.throttle.lag_s",
            "-0.02",
            "engine.throttle.lag_s",
            "≥ 0",
        ),
        case(
            "road_load.coordinate",
            "road_load.coordinate",
            "\"road\"",
            "road_load.coordinate",
            "no coordinate named `road`",
        ),
        case(
            "road_load.torque_nm",
            "road_load.torque_nm",
            "-1.0",
            "road_load.torque_nm",
            "≥ 0",
        ),
        case(
            "road_load.mass_kg",
            "road_load.mass_kg",
            "-1.0",
            "road_load.mass_kg",
            "> 0",
        ),
        case(
            "road_load.rolling_resistance",
            "road_load.rolling_resistance",
            "-0.01",
            "road_load.rolling_resistance",
            "≥ 0",
        ),
        case(
            "road_load.drag_area_m2",
            "road_load.drag_area_m2",
            "-0.5",
            "road_load.drag_area_m2",
            "≥ 0",
        ),
        case(
            "road_load.air_density_kg_m3",
            "road_load.air_density_kg_m3",
            "0.0",
            "road_load.air_density_kg_m3",
            "> 0",
        ),
        case(
            "road_load.grade_pct",
            "road_load.grade_pct",
            "150.0",
            "road_load.grade_pct",
            "between -100 and 100",
        ),
        case(
            "road_load.tyre_radius_m",
            "road_load.tyre_radius_m",
            "0.0",
            "road_load.tyre_radius_m",
            "> 0",
        ),
        case(
            "road_load.shared_with",
            "road_load.shared_with",
            "[\"moon\"]",
            "road_load.shared_with[0]",
            "no coordinate named `moon`",
        ),
        case("brakes", "brakes", "3", "brakes", "invalid type"),
        case(
            "engine.drag",
            "engine.drag",
            "3",
            "engine.drag",
            "invalid type",
        ),
        case(
            "scenario.brake_torque_nm",
            "scenario.brake_torque_nm",
            "[[0.0, 10.0]]",
            "scenario.brake_torque_nm",
            "the config has no [brakes]",
        ),
        case(
            "clunk.manoeuvre_threshold_nm",
            "clunk.manoeuvre_threshold_nm",
            "0.0",
            "clunk.manoeuvre_threshold_nm",
            "> 0",
        ),
        case(
            "scenario.manoeuvres",
            "scenario.manoeuvres",
            "3",
            "scenario.manoeuvres",
            "invalid type",
        ),
        case(
            "scenario.grade_pct",
            "scenario.grade_pct",
            "[[0.0, 0.0], [1.0, 200.0]]",
            "scenario.grade_pct[1]",
            "between -100 and 100",
        ),
        case(
            "initial.engine_speed_rpm",
            "initial.engine_speed_rpm",
            "inf",
            "initial.engine_speed_rpm",
            "finite",
        ),
        case(
            "solver.scheme",
            "solver.scheme",
            "\"rk4\"",
            "solver.scheme",
            "unknown scheme `rk4`",
        ),
        case(
            "solver.kernel",
            "solver.kernel",
            "\"avx512\"",
            "solver.kernel",
            "unknown kernel `avx512` (one of: auto, scalar)",
        ),
        case(
            "solver.step_s",
            "solver.step_s",
            "0.0",
            "solver.step_s",
            "> 0",
        ),
        case(
            "solver.step_s",
            "solver.step_s",
            "10.0",
            "solver.step_s",
            "longer than the scenario",
        ),
        case(
            "solver.max_active_set_iterations",
            "solver.max_active_set_iterations",
            "-1",
            "solver.max_active_set_iterations",
            "invalid value",
        ),
        case(
            "solver.max_active_set_iterations",
            "solver.max_active_set_iterations",
            "1.5",
            "solver.max_active_set_iterations",
            "invalid type",
        ),
        case(
            "clunk.merge_window_s",
            "clunk.merge_window_s",
            "-0.02",
            "clunk.merge_window_s",
            "≥ 0",
        ),
        case(
            "clunk.velocity_threshold_m_s",
            "clunk.velocity_threshold_m_s",
            "-0.01",
            "clunk.velocity_threshold_m_s",
            "≥ 0",
        ),
        case(
            "scenario.duration_s",
            "scenario.duration_s",
            "0.0",
            "scenario.duration_s",
            "> 0",
        ),
        case(
            "scenario.mean_torque_nm",
            "scenario.mean_torque_nm",
            "[[0.0, 30.0], [-1.0, 40.0]]",
            "scenario.mean_torque_nm[1]",
            "strictly ascending",
        ),
        case(
            "scenario.tip",
            "scenario.tip",
            "3",
            "scenario.tip",
            "invalid type",
        ),
        case(
            "scenario.tip.base_torque_nm",
            "scenario.tip.base_torque_nm",
            "nan",
            "scenario.tip.base_torque_nm",
            "finite",
        ),
        case(
            "scenario.tip.peak_torque_nm",
            "scenario.tip.peak_torque_nm",
            "inf",
            "scenario.tip.peak_torque_nm",
            "finite",
        ),
        case(
            "scenario.tip.start_s",
            "scenario.tip.start_s",
            "-0.1",
            "scenario.tip.start_s",
            "≥ 0",
        ),
        case(
            "scenario.tip.rise_s",
            "scenario.tip.rise_s",
            "0.0",
            "scenario.tip.rise_s",
            "> 0",
        ),
        case(
            "scenario.tip.rise_rate_nm_per_s",
            "scenario.tip.rise_rate_nm_per_s",
            "-100.0",
            "scenario.tip.rise_rate_nm_per_s",
            "> 0",
        ),
        case(
            "scenario.tip.hold_s",
            "scenario.tip.hold_s",
            "-0.5",
            "scenario.tip.hold_s",
            "≥ 0",
        ),
        case(
            "scenario.tip.fall_s",
            "scenario.tip.fall_s",
            "-0.065",
            "scenario.tip.fall_s",
            "> 0",
        ),
        case(
            "scenario.tip.fall_rate_nm_per_s",
            "scenario.tip.fall_rate_nm_per_s",
            "-100.0",
            "scenario.tip.fall_rate_nm_per_s",
            "> 0",
        ),
        case(
            "node.instance",
            "node.instance",
            "\"a b\"",
            "node.instance",
            "letters, digits",
        ),
        case(
            "node.instance",
            "node.instance",
            "\"xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx\"",
            "node.instance",
            "1 to 64",
        ),
        any_of_type("node.can", "node.can", "\"vcan9\""),
        case(
            "node.frame_period_s",
            "node.frame_period_s",
            "0.0010005",
            "node.frame_period_s",
            "not a whole number",
        ),
        any_of_type("node.dbc", "node.dbc", "\"other.dbc\""),
        // Both set: see `a_config_names_either_a_dbc_or_a_map`.
        any_of_type("node.can_map", "node.can_map", "\"maps/x.toml\""),
        case(
            "node.driven_axle",
            "node.driven_axle",
            "\"middle\"",
            "node.driven_axle",
            "expected `rear` or `front`",
        ),
        case(
            "node.command_timeout_s",
            "node.command_timeout_s",
            "-1.0",
            "node.command_timeout_s",
            "≥ 0",
        ),
        case(
            "node.timeout_ramp_pct_per_s",
            "node.timeout_ramp_pct_per_s",
            "0.0",
            "node.timeout_ramp_pct_per_s",
            "> 0",
        ),
        any_of_type("node.record_dir", "node.record_dir", "\"rec\""),
        any_of_type("node.telemetry", "node.telemetry", "false"),
        // Its range depends on solver.step_s: see
        // `step_level_telemetry_refuses_more_steps_than_a_block_holds`.
        any_of_type("node.telemetry_steps", "node.telemetry_steps", "true"),
        case(
            "node.tyre_radius_m",
            "node.tyre_radius_m",
            "-0.31",
            "node.tyre_radius_m",
            "> 0",
        ),
        case(
            "node.speeds",
            "node.speeds",
            "3",
            "node.speeds",
            "invalid type",
        ),
        case(
            "node.speeds.turbine",
            "node.speeds.turbine",
            "\"x\"",
            "node.speeds.turbine",
            "no coordinate named `x`",
        ),
        case(
            "node.speeds.output_shaft",
            "node.speeds.output_shaft",
            "\"x\"",
            "node.speeds.output_shaft",
            "no coordinate named `x`",
        ),
        case(
            "node.speeds.propshaft",
            "node.speeds.propshaft",
            "\"x\"",
            "node.speeds.propshaft",
            "no coordinate named `x`",
        ),
        case(
            "node.speeds.wheel",
            "node.speeds.wheel",
            "\"x\"",
            "node.speeds.wheel",
            "no coordinate named `x`",
        ),
        case(
            "node.speeds.vehicle",
            "node.speeds.vehicle",
            "\"x\"",
            "node.speeds.vehicle",
            "no coordinate named `x`",
        ),
    ]
}

/// The dotted form of a concrete path, as messages name it (`a.b[0].c`).
fn dotted(path: &str) -> String {
    let mut out = String::new();
    for seg in path.split('.') {
        if seg.parse::<usize>().is_ok() {
            out.push_str(&format!("[{seg}]"));
        } else {
            if !out.is_empty() {
                out.push('.');
            }
            out.push_str(seg);
        }
    }
    out
}

/// Writes the baseline with `path` set to `value` and returns the load error's message.
fn error_for(dir: &Path, path: &str, value: &toml::Value) -> Option<String> {
    let mut doc = baseline_doc();
    let segs: Vec<&str> = path.split('.').collect();
    // Giving one of two alternatives replaces the other, as `--set` and `extends` do.
    for (table, a, b) in config::ALTERNATIVES {
        let other = match path.strip_prefix(table).and_then(|f| f.strip_prefix('.')) {
            Some(f) if f == a => b,
            Some(f) if f == b => a,
            _ => continue,
        };
        let tsegs: Vec<&str> = table.split('.').collect();
        if let Some(t) = at_mut(&mut doc, &tsegs).as_table_mut() {
            t.remove(other);
        }
    }
    *at_mut(&mut doc, &segs) = value.clone();
    let file = dir.join("wrong.toml");
    std::fs::write(&file, toml::to_string(&doc).unwrap()).unwrap();
    let err = config::load(&file, &[]).err()?;
    assert!(
        matches!(err, ConfigError::Field { .. }),
        "{path}: not a field error: {err:?}"
    );
    let msg = err.to_string();
    assert!(
        msg.starts_with(&format!("{}: ", file.display())),
        "{path}: the file is not named first: {msg}"
    );
    Some(msg)
}

#[test]
fn every_schema_field_has_a_case() {
    let fields = schema_fields();
    // Sanity: the probe saw the schema's tables, nested and tagged ones too.
    for f in [
        "node.speeds.wheel",
        "elements.<branch>.to",
        "engine.harmonics[].order",
        "extends",
    ] {
        assert!(fields.contains(f), "{f} not found in {fields:?}");
    }
    let covered: BTreeSet<String> = cases().iter().map(|c| c.field.to_owned()).collect();
    let missing: Vec<&String> = fields.difference(&covered).collect();
    assert!(
        missing.is_empty(),
        "schema fields without a wrong-value case: {missing:?}"
    );
    let stale: Vec<&String> = covered.difference(&fields).collect();
    assert!(
        stale.is_empty(),
        "cases for fields the schema does not have: {stale:?}"
    );
}

#[test]
fn every_wrong_value_names_the_file_the_field_and_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let baseline = baseline_doc();
    for c in cases() {
        let segs: Vec<&str> = c.path.split('.').collect();
        let mut probe = baseline.clone();
        let current = at_mut(&mut probe, &segs).clone();
        if !c.reason.is_empty() {
            let msg = error_for(dir.path(), c.path, &parse_value(c.value))
                .unwrap_or_else(|| panic!("{} = {} was accepted", c.path, c.value));
            assert!(
                msg.contains(&format!("field `{}`", c.named)),
                "{} = {}: field `{}` not named: {msg}",
                c.path,
                c.value,
                c.named
            );
            assert!(
                msg.contains(c.reason),
                "{} = {}: `{}` missing: {msg}",
                c.path,
                c.value,
                c.reason
            );
        } else {
            // A free value of the right type is accepted.
            assert!(
                error_for(dir.path(), c.path, &parse_value(c.value)).is_none(),
                "{} = {} was refused",
                c.path,
                c.value
            );
        }
        // `extends` names a file: its own case is the wrong type; any string is a
        // file name, whose absence bad_configs.rs checks.
        if c.field == "extends" {
            continue;
        }
        // Automatic cases by the type the field has (or is given) in the baseline.
        let like = match current {
            toml::Value::Table(t) if t.is_empty() => parse_value(c.value),
            v => v,
        };
        let wrong: Vec<(&str, &str)> = match like {
            toml::Value::Float(_) => {
                vec![("\"1.0\"", "invalid type"), ("nan", "NaN"), ("inf", "inf")]
            }
            // An integer literal may stand for an f64 field (`order = 1`): only the type is common.
            toml::Value::Integer(_) => vec![("\"1\"", "invalid type")],
            toml::Value::String(_) => vec![("1.5", "")],
            toml::Value::Array(_) => vec![("\"x\"", "invalid type")],
            toml::Value::Table(_) => vec![("\"x\"", "invalid type")],
            _ => vec![],
        };
        for (value, reason) in wrong {
            let msg = error_for(dir.path(), c.path, &parse_value(value))
                .unwrap_or_else(|| panic!("{} = {value} was accepted", c.path));
            let named = dotted(c.path);
            assert!(
                msg.contains(&format!("field `{named}`")),
                "{} = {value}: field `{named}` not named: {msg}",
                c.path
            );
            let reason = if reason.is_empty() {
                "expected"
            } else {
                reason
            };
            assert!(
                msg.contains(reason),
                "{} = {value}: `{reason}` missing: {msg}",
                c.path
            );
        }
    }
}

#[test]
fn step_level_telemetry_refuses_more_steps_than_a_block_holds() {
    let set = |s: &str| s.parse::<driveline_hil::config::Override>().unwrap();
    // 1 ms frames of 1 µs steps: 1000 steps, more than a StepBlock's 128.
    let err = driveline_hil::config::load_embedded(&[
        set("node.telemetry_steps=true"),
        set("solver.step_s=1e-6"),
    ])
    .unwrap_err()
    .to_string();
    assert!(err.contains("node.telemetry_steps"), "{err}");
    assert!(err.contains("at most 128 steps per frame"), "{err}");
    // The same step without step-level telemetry is fine.
    driveline_hil::config::load_embedded(&[set("solver.step_s=1e-6")]).unwrap();
}

#[test]
fn a_config_names_either_a_dbc_or_a_map() {
    let set = |s: &str| s.parse::<driveline_hil::config::Override>().unwrap();
    let err = driveline_hil::config::load_embedded(&[
        set("node.dbc=other.dbc"),
        set("node.can_map=maps/x.toml"),
    ])
    .unwrap_err()
    .to_string();
    assert!(err.contains("node.can_map"), "{err}");
    assert!(err.contains("not both"), "{err}");
}
