//! The friction clutch element (issue 15 item 1) against closed-form solutions.
//!
//! Two rigid inertias joined only by a clutch: the engine `J₁` under a
//! constant torque `T₁`, the load `J₂` under a constant road torque `T_L`.
//! While the clutch slips it carries its capacity `T_c(t)`, so
//! `J₁ω₁' = T₁ − T_c`, `J₂ω₂' = T_c − T_L` exactly; while it is stuck both
//! turn together and the momentum `J₁ω₁ + J₂ω₂` grows at `T₁ − T_L` whatever
//! the clutch's spring does. With no modal damping and no viscous term these
//! are the whole dynamics, and the fixed-step trapezoidal rule integrates
//! constant and linearly varying torques exactly: so the slip phase, the
//! lock-up time and the break-away time are checked to near rounding, not to
//! a loose tolerance.

#[path = "support/reference.rs"]
mod reference;

use std::path::Path;

use driveline_hil::config::{self, RunConfig};
use driveline_hil::offline::sim::{self, SimOptions};
use driveline_hil::plant::solver::ClutchState;

const J1: f64 = 0.2;
const J2: f64 = 1.0;
const T1: f64 = 50.0;
const TL: f64 = 20.0;
const K: f64 = 2.0e4;
const RPM: f64 = std::f64::consts::PI / 30.0;

/// The two-inertia clutch with `extra` TOML (scenario tables, initial slip, overrides).
fn two_inertia(capacity_nm: f64, extra: &str) -> RunConfig {
    config::load_str(
        &two_inertia_text(capacity_nm, extra),
        Path::new("two-inertia.toml"),
        &[],
    )
    .unwrap_or_else(|e| panic!("{e}"))
}

fn two_inertia_text(capacity_nm: f64, extra: &str) -> String {
    // Its stuck ringing damped at 5 % of critical by the clutch alone: no
    // modal damping, which would also act on the slip.
    let c_stuck = 2.0 * 0.05 * (K * J1 * J2 / (J1 + J2)).sqrt();
    format!(
        r#"
name = "two-inertia clutch"
[coordinates.engine]
inertia_kg_m2 = {J1}
[coordinates.load]
inertia_kg_m2 = {J2}
[elements.clutch]
kind = "clutch"
between = ["engine", "load"]
stiffness_nm_per_rad = {K}
capacity_nm = {capacity_nm}
stuck_damping_nm_s_per_rad = {c_stuck}
[damping]
first_mode = 0.0
other_modes = 0.0
[engine]
coordinate = "engine"
throttle = {{ map = [[0.0, 0.0], [100.0, 100.0]], lag_s = 0.0 }}
[road_load]
coordinate = "load"
torque_nm = {TL}
[node.speeds]
turbine = "engine"
output_shaft = "load"
propshaft = "load"
wheel = "load"
vehicle = "load"
{extra}
"#
    )
}

#[test]
fn a_slipping_clutch_locks_up_when_the_closed_form_says() {
    // Engine at 2000 rpm, load 1000 rpm slower; 150 N·m of capacity.
    let tc = 150.0;
    let cfg = two_inertia(
        tc,
        r#"
[initial]
engine_speed_rpm = 2000.0
clutch_slip_rpm = { clutch = 1000.0 }
[scenario]
duration_s = 0.4
mean_torque_nm = [[0.0, 50.0]]
"#,
    );
    let r = sim::run(&cfg, SimOptions { decimate: 1 }).unwrap();
    let (w10, w20) = (2000.0 * RPM, 1000.0 * RPM);
    let (a1, a2) = ((T1 - tc) / J1, (tc - TL) / J2);
    let t_lock = (w10 - w20) / (a2 - a1);
    assert_eq!(r.clutch_transitions.len(), 1, "{:?}", r.clutch_transitions);
    let lock = r.clutch_transitions[0];
    assert_eq!(
        (lock.from, lock.to),
        (ClutchState::SlipForward, ClutchState::Stuck)
    );
    assert!(
        (lock.t_s - t_lock).abs() < 1e-9,
        "lock-up at {} s, closed form {t_lock} s",
        lock.t_s
    );
    assert!((lock.torque_nm - tc).abs() < 1e-9, "{}", lock.torque_nm);
    let tr = r.trace.as_ref().unwrap();
    let (w1, w2): (Vec<f64>, Vec<f64>) = (tr.omega_of(0).collect(), tr.omega_of(1).collect());
    let mut worst_slip: f64 = 0.0;
    let mut worst_momentum: f64 = 0.0;
    let p0 = J1 * w10 + J2 * w20;
    for (row, &t) in tr.t_s.iter().enumerate() {
        // The momentum is exact in every state.
        let p = J1 * w1[row] + J2 * w2[row];
        worst_momentum = worst_momentum.max((p - (p0 + (T1 - TL) * t)).abs() / p0);
        // Each speed on its own line up to the lock-up's step.
        if t + 1e-5 <= t_lock {
            worst_slip = worst_slip
                .max((w1[row] - (w10 + a1 * t)).abs())
                .max((w2[row] - (w20 + a2 * t)).abs());
            assert_eq!(tr.clutch_state[row], ClutchState::SlipForward.code());
        }
    }
    assert!(worst_slip < 1e-9, "slip phase off by {worst_slip} rad/s");
    assert!(worst_momentum < 1e-10, "momentum off by {worst_momentum}");
    // Stuck from then on: the spring starts at the capacity (150 N·m) and
    // rings, decaying, about the torque that gives both sides the same
    // acceleration (45 N·m), so it never reaches the capacity again.
    let last = tr.len() - 1;
    assert_eq!(tr.clutch_state[last], ClutchState::Stuck.code());
    let needed = T1 - J1 * (T1 - TL) / (J1 + J2);
    let after = &tr.clutch_torque_nm[(t_lock / 1e-5) as usize + 2..];
    let (lo, hi) = after
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    assert!(
        hi < tc && lo > 2.0 * needed - tc - 1.0,
        "stuck torque rings between {lo} and {hi} N·m, expected within {} to {tc}",
        2.0 * needed - tc
    );
    assert!(
        (tr.clutch_torque_nm[last] - needed).abs() < 2.0,
        "{} N·m at the end, {needed} to hold both together",
        tr.clutch_torque_nm[last]
    );
}

#[test]
fn a_stuck_clutch_breaks_away_when_its_capacity_falls_below_the_torque_it_carries() {
    // Stuck at the operating point (45 N·m through the clutch), the capacity
    // ramps from 100 N·m at 0 s to 0 at 1 s: it reaches 45 N·m at 0.55 s.
    let cfg = two_inertia(
        100.0,
        r#"
[initial]
engine_speed_rpm = 2000.0
[scenario]
duration_s = 0.8
mean_torque_nm = [[0.0, 50.0]]
clutch_capacity_nm = { clutch = [[0.0, 100.0], [1.0, 0.0]] }
"#,
    );
    let r = sim::run(&cfg, SimOptions { decimate: 1 }).unwrap();
    let needed = T1 - J1 * (T1 - TL) / (J1 + J2);
    let t_break = (100.0 - needed) / 100.0;
    assert_eq!(r.clutch_transitions.len(), 1, "{:?}", r.clutch_transitions);
    let b = r.clutch_transitions[0];
    assert_eq!(
        (b.from, b.to),
        (ClutchState::Stuck, ClutchState::SlipForward)
    );
    assert!(
        (b.t_s - t_break).abs() < 1e-9,
        "break-away at {} s, closed form {t_break} s",
        b.t_s
    );
    assert!((b.torque_nm - needed).abs() < 1e-6, "{}", b.torque_nm);
    // After it, each side on its own parabola: ω' = (T₁ − T_c(t))/J₁ with T_c linear.
    let tr = r.trace.as_ref().unwrap();
    let w0 = 2000.0 * RPM;
    let a_common = (T1 - TL) / (J1 + J2);
    let wb = w0 + a_common * t_break;
    let cap = |t: f64| 100.0 * (1.0 - t);
    // ∫ T_c from t_break to t, exactly (T_c linear).
    let int_cap = |t: f64| 0.5 * (cap(t_break) + cap(t)) * (t - t_break);
    let mut worst: f64 = 0.0;
    for (row, &t) in tr.t_s.iter().enumerate() {
        if t < t_break + 2e-5 {
            continue;
        }
        let w1 = wb + (T1 * (t - t_break) - int_cap(t)) / J1;
        let w2 = wb + (int_cap(t) - TL * (t - t_break)) / J2;
        worst = worst
            .max((tr.omega_rad_s[row * 2] - w1).abs())
            .max((tr.omega_rad_s[row * 2 + 1] - w2).abs());
    }
    // The break-away step itself mixes the stuck and slipping laws over one
    // step: a velocity error of order (T jump rate) h², carried unchanged after.
    assert!(worst < 1e-6, "slip phase off by {worst} rad/s");
}

#[test]
fn an_open_clutch_carries_nothing_and_reports_no_transitions() {
    let cfg = two_inertia(
        0.0,
        r#"
[initial]
engine_speed_rpm = 2000.0
clutch_slip_rpm = { clutch = 500.0 }
[scenario]
duration_s = 0.2
mean_torque_nm = [[0.0, 50.0]]
"#,
    );
    let r = sim::run(&cfg, SimOptions { decimate: 100 }).unwrap();
    assert!(r.clutch_transitions.is_empty());
    let tr = r.trace.as_ref().unwrap();
    let t = tr.t_s[tr.len() - 1];
    let w1 = 2000.0 * RPM + T1 / J1 * t;
    let w2 = 1500.0 * RPM - TL / J2 * t;
    assert!((tr.omega_rad_s[(tr.len() - 1) * 2] - w1).abs() < 1e-9);
    assert!((tr.omega_rad_s[(tr.len() - 1) * 2 + 1] - w2).abs() < 1e-9);
}

#[test]
fn a_clutch_named_where_there_is_none_is_refused_with_the_reason() {
    // The two-inertia text with its clutch swapped for a shaft.
    let text = |extra: &str| {
        let cfg = two_inertia_text(100.0, extra)
            .replace("kind = \"clutch\"", "kind = \"shaft\"")
            .replace("capacity_nm = 100\n", "");
        let cut = cfg.find("stuck_damping").unwrap();
        let end = cut + cfg[cut..].find('\n').unwrap() + 1;
        format!("{}{}", &cfg[..cut], &cfg[end..])
    };
    let ok = "[initial]\nengine_speed_rpm = 1000.0\n[scenario]\nduration_s = 0.1\nmean_torque_nm = [[0.0, 50.0]]\n";
    config::load_str(&text(ok), Path::new("x.toml"), &[]).unwrap_or_else(|e| panic!("{e}"));
    for (extra, field) in [
        (
            "[initial]\nengine_speed_rpm = 1000.0\nclutch_slip_rpm = { clutch = 10.0 }\n[scenario]\nduration_s = 0.1\nmean_torque_nm = [[0.0, 50.0]]\n",
            "initial.clutch_slip_rpm.clutch",
        ),
        (
            "[initial]\nengine_speed_rpm = 1000.0\n[scenario]\nduration_s = 0.1\nmean_torque_nm = [[0.0, 50.0]]\nclutch_capacity_nm = { clutch = [[0.0, 1.0]] }\n",
            "scenario.clutch_capacity_nm.clutch",
        ),
    ] {
        let e = config::load_str(&text(extra), Path::new("x.toml"), &[]).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains(field), "{msg}");
        assert!(msg.contains("the config has no clutch elements"), "{msg}");
    }
}

/// The lock-up clutch on the paper's vehicle against the diffsol reference:
/// the same lock-ups and break-aways at the same times, the same clunks.
#[test]
fn the_lock_up_clutch_matches_the_reference() {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs/vehicle/lock-up-clutch.toml");
    let cfg = config::load(&path, &[]).unwrap_or_else(|e| panic!("{e}"));
    let settings = reference::ReferenceSettings::default();
    let refr = reference::run(&cfg, &settings).expect("reference run");
    let decimate = reference::decimation_for(cfg.solver.step_s, settings.sample_dt_s);
    let run = sim::run(&cfg, SimOptions { decimate }).unwrap();
    let engine = cfg.model.powertrain.coordinate_index("engine").unwrap();
    let turbine = cfg.model.powertrain.coordinate_index("turbine").unwrap();
    let c = reference::compare(
        &reference::RunView::of_sim(&run),
        &reference::RunView::of_reference(&refr),
        &[engine, turbine],
    );
    reference::print_transitions(&run.clutch_transitions, &refr.clutch_transitions);
    eprintln!(
        "events equal {}, max event dt {:.3} µs, max dv/v {:.2e}, speed errors engine/turbine {:.2e}/{:.2e} rad/s",
        c.counts_equal,
        c.max_event_dt_s * 1e6,
        c.max_velocity_rel_err,
        c.max_speed_err_rad_s[0],
        c.max_speed_err_rad_s[1]
    );
    // Measured: every transition within 0.44 µs, its torque within 0.003 N·m;
    // the clunks equal, within 0.57 µs and 6.8e-5 in velocity; speeds within
    // 4.4e-4 (engine) and 1.2e-3 rad/s (turbine), as the baseline's.
    reference::assert_transitions(
        &run.clutch_transitions,
        &refr.clutch_transitions,
        2e-6,
        0.05,
    );
    assert!(c.counts_equal, "{c:?}");
    assert!(c.max_event_dt_s < 10e-6, "{c:?}");
    assert!(c.max_velocity_rel_err < 0.0025, "{c:?}");
    assert!(c.max_speed_err_rad_s.iter().all(|&e| e < 2.5e-3), "{c:?}");
    // The reference's clutch handling, checked by another method family:
    // explicit Runge–Kutta with the same hybrid driver.
    let rk = reference::run(
        &cfg,
        &reference::ReferenceSettings {
            method: reference::Method::Tsit45,
            rtol: 1e-11,
            atol: 1e-11,
            ..settings
        },
    )
    .expect("Tsit45 run");
    assert_eq!(rk.clutch_transitions.len(), refr.clutch_transitions.len());
    for (a, b) in rk.clutch_transitions.iter().zip(&refr.clutch_transitions) {
        assert_eq!((a.from, a.to), (b.from, b.to));
        assert!(
            (a.t_s - b.t_s).abs() < 1e-8,
            "Tsit45 {a:?} against BDF {b:?}"
        );
    }
}

struct Quiet;
impl driveline_hil::node::NodeSink for Quiet {
    fn send(&mut self, _: driveline_hil::can::CanFrame) {}
}

/// The clutch capacity from CAN (`TCU_ClutchCmd` of our own interface, the
/// `clutch_capacity` command): the node keeps the capacity at t = 0 (the
/// scenario's, as offline) until the first frame, takes each one at the next
/// frame, and holds the last.
#[test]
fn the_clutch_capacity_from_can_opens_and_closes_the_lock_up_clutch() {
    use driveline_hil::can::map::CompiledMap;
    use driveline_hil::can::NodeState;
    use driveline_hil::node::{NodeCore, RxOutcome};
    use driveline_hil::quantity::{Command, CommandValues};
    use driveline_hil::tools::tcu::{scenario_throttle, FaultPlan, TcuStandIn};

    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs/vehicle/lock-up-clutch.toml");
    let cfg = config::load(&path, &[]).unwrap();
    assert_eq!(cfg.node.commanded_clutch, Some(0));
    let map = || CompiledMap::for_config(&cfg).unwrap().map;
    let msg = map()
        .rx
        .iter()
        .find(|r| r.name == "TCU_ClutchCmd")
        .unwrap()
        .clone();
    let mut core = NodeCore::new(&cfg, map()).unwrap();
    let mut tcu = TcuStandIn::new(map(), scenario_throttle(&cfg), FaultPlan::default());
    let mut values = CommandValues::default();
    let mut counter = 0;
    let mut trace = Vec::new();
    for k in 0..2500u64 {
        if k % 10 == 0 {
            tcu.frames_at(k as f64 * 1e-3, &mut |f| {
                core.receive(&f, &mut Quiet);
            });
            // Open from 0.5 s, closed again from 1.2 s to 2.0 s, then silent.
            let cap = match k {
                500..1200 => Some(0.0),
                1200..2000 => Some(250.0),
                _ => None,
            };
            if let Some(cap) = cap {
                values.set(Command::ClutchCapacityNm, cap);
                let f = msg.frame(&values, counter);
                counter = (counter + 1) % 15;
                assert!(matches!(
                    core.receive(&f, &mut Quiet),
                    RxOutcome::Accepted(_)
                ));
            }
        }
        core.run_frame(true, &mut Quiet);
        let st = core.stepper();
        trace.push((
            core.state(),
            st.clutch_capacity_nm(0),
            st.clutch_state(0),
            st.clutch_slip_rad_s(0),
        ));
    }
    // The scenario's 60 N·m at t = 0 before the first frame: the initial
    // 50 rpm of slip locks up (at 0.016 s, as offline), and it holds the
    // cruise; the tip-in's 140 N·m is beyond it, as the node holds it (the
    // scenario's rise to 300 N·m is offline only).
    let (s, cap, state, _) = trace[90];
    assert_eq!(
        (s, cap, state),
        (NodeState::Running, 60.0, ClutchState::Stuck)
    );
    let (_, cap, state, _) = trace[400];
    assert_eq!((cap, state), (60.0, ClutchState::SlipForward));
    // Open: the engine, with the cruise torque and nothing to drive, runs away from the turbine.
    let (_, cap, state, slip) = trace[1150];
    assert_eq!((cap, state), (0.0, ClutchState::SlipForward));
    assert!(slip > 20.0, "slip {slip} rad/s with the clutch open");
    // Closed again: it locks up.
    let (s, cap, state, _) = trace[1990];
    assert_eq!(
        (s, cap, state),
        (NodeState::Running, 250.0, ClutchState::Stuck)
    );
    // Silent past its timeout (100 ms): command timeout, the last capacity held.
    let (s, cap, state, slip) = trace[2400];
    assert_eq!(s, NodeState::CommandTimeout);
    assert_eq!((cap, state), (250.0, ClutchState::Stuck));
    // Stuck on the damper: what is left is its ringing under the engine orders.
    assert!(slip.abs() < 5.0, "slip {slip} rad/s stuck");
}
