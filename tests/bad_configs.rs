//! Invalid input gets a clear error naming the file, the field and what is wrong.

use std::path::{Path, PathBuf};

use driveline_hil::config::{self, ConfigError, Override};

fn baseline() -> String {
    config::EMBEDDED_BASELINE.to_owned()
}

/// Writes `text` as `name` into a fresh directory (with the baseline beside it for `extends`).
fn write(name: &str, text: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("baseline.toml"), baseline()).unwrap();
    let p = dir.path().join(name);
    std::fs::write(&p, text).unwrap();
    (dir, p)
}

/// Loads and returns the error message, which must name the file and contain every `needle`.
fn error_of(path: &Path, overrides: &[Override], needles: &[&str]) -> String {
    let err = config::load(path, overrides).expect_err("the config must be rejected");
    let msg = err.to_string();
    if !matches!(err, ConfigError::Override { .. }) {
        assert!(
            msg.contains(&path.display().to_string()),
            "file not named: {msg}"
        );
    }
    for n in needles {
        assert!(msg.contains(n), "`{n}` missing from: {msg}");
    }
    msg
}

fn set(name: &str, value: &str) -> Override {
    Override {
        name: name.into(),
        value: value.into(),
    }
}

#[test]
fn each_out_of_range_field_is_named() {
    let (_d, p) = write("v.toml", "extends = \"baseline.toml\"\n");
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "coordinates.sun.inertia_kg_m2",
            "-1.0",
            &["coordinates.sun.inertia_kg_m2", "> 0"],
        ),
        (
            "coordinates.vehicle.inertia_kg_m2",
            "nan",
            &["coordinates.vehicle.inertia_kg_m2", "finite"],
        ),
        (
            "elements.input_shaft.stiffness_nm_per_rad",
            "0.0",
            &["elements.input_shaft.stiffness_nm_per_rad"],
        ),
        (
            "elements.transmission.lash_m",
            "-0.001",
            &["elements.transmission.lash_m", "≥ 0"],
        ),
        (
            "elements.final_drive.r_driven_m",
            "0.0",
            &["elements.final_drive.r_driven_m"],
        ),
        (
            "elements.final_drive.mesh_stiffness_n_per_m",
            "inf",
            &["mesh_stiffness_n_per_m"],
        ),
        (
            "elements.final_drive.driving",
            "\"nope\"",
            &["elements.final_drive.driving", "no coordinate named `nope`"],
        ),
        (
            "elements.input_shaft.between.1",
            "\"turbine\"",
            &["elements.input_shaft.between", "two different"],
        ),
        (
            "damping.first_mode",
            "1.5",
            &["damping.first_mode", "[0, 1)"],
        ),
        ("damping.other_modes", "-0.1", &["damping.other_modes"]),
        (
            "engine.coordinate",
            "\"gearbox\"",
            &["engine.coordinate", "gearbox"],
        ),
        (
            "engine.harmonics.0.amplitude",
            "nan",
            &["engine.harmonics[0].amplitude"],
        ),
        ("engine.throttle.lag_s", "-1", &["engine.throttle.lag_s"]),
        (
            "engine.throttle.map.1.0",
            "0.0",
            &["engine.throttle.map[1]", "ascending"],
        ),
        (
            "road_load.coordinate",
            "\"moon\"",
            &["road_load.coordinate"],
        ),
        ("road_load.torque_nm", "-5", &["road_load.torque_nm"]),
        (
            "initial.engine_speed_rpm",
            "inf",
            &["initial.engine_speed_rpm"],
        ),
        (
            "solver.scheme",
            "\"rk4\"",
            &["solver.scheme", "rk4", "trapezoidal"],
        ),
        ("solver.step_s", "0", &["solver.step_s"]),
        (
            "solver.step_s",
            "10.0",
            &["solver.step_s", "longer than the scenario"],
        ),
        ("clunk.merge_window_s", "-1", &["clunk.merge_window_s"]),
        (
            "clunk.velocity_threshold_m_s",
            "nan",
            &["clunk.velocity_threshold_m_s"],
        ),
        ("scenario.duration_s", "0", &["scenario.duration_s"]),
        ("scenario.tip.rise_s", "0", &["scenario.tip.rise_s"]),
        ("scenario.tip.hold_s", "-1", &["scenario.tip.hold_s"]),
        (
            "solver.step_s",
            "\"fast\"",
            &["solver.step_s", "invalid type"],
        ),
        (
            "elements.transmission.lash",
            "0.1",
            &["elements.transmission", "unknown field `lash`"],
        ),
        (
            "damping.firstmode",
            "0.1",
            &["damping", "unknown field `firstmode`"],
        ),
    ];
    for (name, value, needles) in cases {
        error_of(&p, &[set(name, value)], needles);
    }
}

#[test]
fn syntax_errors_name_file_and_line() {
    let (_d, p) = write("broken.toml", "name = \"x\"\n[damping\nfirst_mode = 0.1\n");
    error_of(&p, &[], &["not valid TOML", "line 2"]);
}

#[test]
fn missing_sections_are_named() {
    let (_d, p) = write("empty.toml", "name = \"x\"\n");
    error_of(&p, &[], &["missing field"]);
}

#[test]
fn extends_errors_are_clear() {
    let (_d, p) = write("v.toml", "extends = \"nowhere.toml\"\n");
    error_of(&p, &[], &["nowhere.toml", "cannot read"]);
    let (d, p) = write("a.toml", "extends = \"b.toml\"\n");
    std::fs::write(d.path().join("b.toml"), "extends = \"a.toml\"\n").unwrap();
    error_of(&p, &[], &["cycle"]);
    let (_d, p) = write("n.toml", "extends = 3\n");
    error_of(&p, &[], &["extends", "string"]);
}

#[test]
fn structural_errors_are_named() {
    let (_d, p) = write(
        "branch.toml",
        "extends = \"baseline.toml\"\n[elements.extra]\nkind = \"branch\"\nfrom = \"crown\"\nto = [\"wheel_hub\"]\nstiffness_nm_per_rad = [1.0, 2.0]\n",
    );
    error_of(
        &p,
        &[],
        &[
            "elements.extra.stiffness_nm_per_rad",
            "2 stiffnesses for 1 branch legs",
        ],
    );
    let (_d, p) = write(
        "kind.toml",
        "extends = \"baseline.toml\"\n[elements.extra]\nkind = \"belt\"\n",
    );
    error_of(&p, &[], &["elements.extra", "belt"]);
    let (_d, p) = write(
        "island.toml",
        "extends = \"baseline.toml\"\n[coordinates.spare]\ninertia_kg_m2 = 1.0\n",
    );
    error_of(&p, &[], &["spare", "not connected"]);
    let (_d, p) = write(
        "both.toml",
        "extends = \"baseline.toml\"\n[scenario]\nmean_torque_nm = [[0.0, 30.0]]\n[scenario.tip]\nbase_torque_nm = 30.0\npeak_torque_nm = 140.0\nstart_s = 0.1\nrise_s = 0.065\nhold_s = 0.5\nfall_s = 0.065\n",
    );
    // Both in one file; a variation giving one of them replaces the other (below).
    error_of(&p, &[], &["scenario", "not both"]);
    let (_d, p) = write(
        "replaced.toml",
        "extends = \"baseline.toml\"\n[scenario]\nmean_torque_nm = [[0.0, 30.0]]\n",
    );
    let cfg = driveline_hil::config::load(&p, &[]).expect("mean_torque_nm replaces the base's tip");
    assert_eq!(cfg.scenario.mean_torque.points(), &[(0.0, 30.0)]);
    let (_d, p) = write("perm.toml", "extends = \"baseline.toml\"\n[damping]\nper_mode = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]\n");
    error_of(
        &p,
        &[],
        &["damping.per_mode", "10 ratios for 9 flexible modes"],
    );
    let (_d, p) = write(
        "pts.toml",
        "extends = \"baseline.toml\"\n[scenario]\ntip = 3\n",
    );
    error_of(&p, &[], &["scenario.tip"]);
}

#[test]
fn bad_overrides_are_named() {
    let (_d, p) = write("v.toml", "extends = \"baseline.toml\"\n");
    error_of(
        &p,
        &[set("elements", "1")],
        &["override `elements`", "table"],
    );
    error_of(
        &p,
        &[set("engine.harmonics.7.order", "1")],
        &["override", "past the array"],
    );
    error_of(&p, &[set("name.x", "1")], &["override", "inside a scalar"]);
    assert!("noequals".parse::<Override>().is_err());
    assert!("=3".parse::<Override>().is_err());
}

#[test]
fn overrides_take_effect() {
    let cfg = config::load_embedded(&[
        set("elements.transmission.lash_m", "0.002"),
        set("solver.scheme", "bdf2"),
    ])
    .unwrap();
    assert_eq!(cfg.model.powertrain.meshes[0].lash_m, 0.002);
    assert_eq!(
        cfg.solver.scheme,
        driveline_hil::plant::solver::Scheme::Bdf2
    );
}
