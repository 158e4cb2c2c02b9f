//! The torque converter's fluid path (issue 15 item 2): its stall point in
//! closed form, and the converter vehicle against the diffsol reference.

#[path = "support/reference.rs"]
mod reference;

use std::path::Path;

use driveline_hil::config;
use driveline_hil::offline::sim::{self, SimOptions};

fn converter_config(extra: &[(&str, &str)]) -> driveline_hil::config::RunConfig {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs/vehicle/torque-converter.toml");
    let overrides: Vec<config::Override> = extra
        .iter()
        .map(|(n, v)| config::Override {
            name: (*n).into(),
            value: (*v).into(),
        })
        .collect();
    config::load(&path, &overrides).unwrap_or_else(|e| panic!("{e}"))
}

/// At stall (turbine held) the engine runs up until the pump absorbs its
/// torque: `N = K(0) √T`. With 100 N·m and `K(0) = 140 rpm/√(N·m)` that is
/// 1 400 rpm, whatever speed the engine starts from.
#[test]
fn the_engine_runs_up_to_the_stall_speed_of_the_capacity_factor() {
    // The turbine made immovable (a huge inertia), so that it stays at rest.
    let cfg = converter_config(&[
        ("coordinates.turbine.inertia_kg_m2", "1e12"),
        ("initial.engine_speed_rpm", "1000.0"),
        ("initial.clutch_slip_rpm.lockup", "1000.0"),
        ("scenario.duration_s", "3.0"),
    ]);
    let mut cfg = cfg;
    cfg.model.powertrain.harmonics.clear();
    cfg.scenario.mean_torque =
        driveline_hil::plant::model::forcing::PiecewiseLinear::new(vec![(0.0, 100.0)]);
    let r = sim::run(&cfg, SimOptions { decimate: 1000 }).unwrap();
    let tr = r.trace.as_ref().unwrap();
    let e = cfg.model.powertrain.coordinate_index("engine").unwrap();
    let rpm = tr.omega_of(e).last().unwrap() * 30.0 / std::f64::consts::PI;
    let sr = *tr.converter_sr.last().unwrap();
    assert!(sr < 1e-6, "speed ratio {sr}");
    assert!(
        (rpm - 1400.0).abs() < 1e-6 * 1400.0,
        "engine at {rpm} rpm, stall 1 400 rpm"
    );
    // The turbine gets the stall torque ratio: 2 × 100 N·m.
    let tt = *tr.converter_turbine_nm.last().unwrap();
    assert!((tt - 200.0).abs() < 1e-4, "turbine torque {tt} N·m");
}

/// The converter vehicle through the paper's tip-in and tip-out, open lock-up:
/// the fixed-step run against the reference, which evaluates the fluid
/// torques in its right-hand side with their exact Jacobian.
#[test]
fn the_open_converter_matches_the_reference() {
    let cfg = converter_config(&[]);
    let settings = reference::ReferenceSettings::default();
    let refr = reference::run(&cfg, &settings).expect("reference run");
    let decimate = reference::decimation_for(cfg.solver.step_s, settings.sample_dt_s);
    let run = sim::run(&cfg, SimOptions { decimate }).unwrap();
    let p = &cfg.model.powertrain;
    let speeds = [
        p.coordinate_index("engine").unwrap(),
        p.coordinate_index("turbine").unwrap(),
        p.coordinate_index("wheel_hub").unwrap(),
    ];
    let c = reference::compare(
        &reference::RunView::of_sim(&run),
        &reference::RunView::of_reference(&refr),
        &speeds,
    );
    eprintln!(
        "events {} (reference {}), speed errors engine/turbine/wheel hub {:.2e}/{:.2e}/{:.2e} rad/s, reference {:?}",
        run.events.len(),
        refr.events.len(),
        c.max_speed_err_rad_s[0],
        c.max_speed_err_rad_s[1],
        c.max_speed_err_rad_s[2],
        refr.counts
    );
    assert!(c.counts_equal, "{c:?}");
    assert!(run.clutch_transitions.is_empty() && refr.clutch_transitions.is_empty());
    assert!(c.max_speed_err_rad_s.iter().all(|&e| e < 2.5e-3), "{c:?}");
}
