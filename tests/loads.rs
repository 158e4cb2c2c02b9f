//! The loads beside the engine (issue 15 item 4): rolling resistance,
//! aerodynamic drag and grade at the road, the brakes, the engine's drag at
//! closed throttle, each checked against an independent solution.
//!
//! The rigid-body speed (momentum-weighted, `Ω = Σ Iᵢuᵢωᵢ / Σ Iᵢuᵢ²`) obeys
//! `J Ω' = Σ uᵢ Tᵢ` whatever the driveline's flexible modes do, because the
//! elastic and damping forces are internal. The test integrates that scalar
//! equation with RK4 from the physical parameters written here (not from the
//! config layer's coefficients), so a wrong coefficient, sign or unit in the
//! config layer or the solver fails it.

use std::path::{Path, PathBuf};

use driveline_hil::config::{self, RunConfig};
use driveline_hil::offline::sim::{self, SimOptions};
use driveline_hil::plant::solver::Contact;

const MASS_KG: f64 = 1400.0;
const C_RR: f64 = 0.011;
const CDA_M2: f64 = 0.66;
const RHO: f64 = 1.2;
const R_M: f64 = 0.31;
const G: f64 = 9.80665;
/// The drag table of hil-configs/vehicle/tip-in-from-overrun.toml, rpm → N·m.
const DRAG: [(f64, f64); 4] = [(0.0, 10.0), (1000.0, 14.0), (3000.0, 26.0), (6000.0, 48.0)];

fn overrun_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs/vehicle/tip-in-from-overrun.toml")
}

/// A config extending the overrun vehicle with `extra` TOML, loaded.
fn variant(extra: &str) -> (tempfile::TempDir, RunConfig) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.toml");
    let text = format!(
        "extends = {:?}\nname = \"loads-test\"\n{extra}",
        overrun_config().display().to_string()
    );
    std::fs::write(&p, text).unwrap();
    let cfg = config::load(&p, &[]).unwrap_or_else(|e| panic!("{e}"));
    (dir, cfg)
}

fn drag_nm(rpm: f64) -> f64 {
    let rpm = rpm.abs();
    let i = DRAG.partition_point(|p| p.0 <= rpm);
    if i == 0 {
        return DRAG[0].1;
    }
    if i == DRAG.len() {
        return DRAG[DRAG.len() - 1].1;
    }
    let ((x0, y0), (x1, y1)) = (DRAG[i - 1], DRAG[i]);
    y0 + (y1 - y0) * (rpm - x0) / (x1 - x0)
}

/// The rigid-body speed (engine-referred) of every trace row, and the model's `J` and road ratio.
fn rigid_speeds(cfg: &RunConfig, r: &sim::SimResult) -> (Vec<f64>, Vec<f64>, f64, f64) {
    let m = &cfg.model;
    let u = &m.rigid_shape;
    let n = m.dof();
    let j: f64 = (0..n).map(|i| m.inertia[i] * u[i] * u[i]).sum();
    let tr = r.trace.as_ref().unwrap();
    let omega: Vec<f64> = (0..tr.len())
        .map(|row| {
            (0..n)
                .map(|i| m.inertia[i] * u[i] * tr.omega_rad_s[row * n + i])
                .sum::<f64>()
                / j
        })
        .collect();
    (
        tr.t_s.clone(),
        omega,
        j,
        u[m.powertrain.road_load_coordinate],
    )
}

/// RK4 of `J Ω' = f(t, Ω)` at the trace's times, from the trace's first speed.
fn rk4(t: &[f64], omega0: f64, j: f64, f: impl Fn(f64, f64) -> f64) -> Vec<f64> {
    let dt: f64 = 1e-4;
    let mut out = vec![omega0];
    let (mut tt, mut w) = (0.0, omega0);
    for &target in &t[1..] {
        while tt < target - 1e-12 {
            let h = dt.min(target - tt);
            let d = |tt: f64, w: f64| f(tt, w) / j;
            let k1 = d(tt, w);
            let k2 = d(tt + h / 2.0, w + h / 2.0 * k1);
            let k3 = d(tt + h / 2.0, w + h / 2.0 * k2);
            let k4 = d(tt + h, w + h * k3);
            w += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            tt += h;
        }
        out.push(w);
    }
    out
}

/// Largest relative difference of two speed histories.
fn worst(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| ((x - y) / y).abs())
        .fold(0.0, f64::max)
}

/// Road torque at the road coordinate's speed `w`, at grade `pct`, N·m.
fn road_nm(w: f64, pct: f64) -> f64 {
    let a = (pct / 100.0).atan();
    let v = w * R_M;
    let resist = C_RR * MASS_KG * G * a.cos() * R_M + 0.5 * RHO * CDA_M2 * v * v * R_M;
    -w.signum() * resist - MASS_KG * G * a.sin() * R_M
}

#[test]
fn coasting_up_a_grade_follows_rolling_aero_grade_and_engine_drag() {
    // Overrun (0 N·m of combustion) at 3 000 rpm up a 4 % grade for 3 s.
    let (_d, cfg) = variant(
        "[road_load]\ngrade_pct = 4.0\n[initial]\nengine_speed_rpm = 3000.0\n\
         [scenario]\nduration_s = 3.0\n[scenario.tip]\npeak_torque_nm = 0.0\nrise_s = 0.1\nfall_s = 0.1\n",
    );
    let r = sim::run(&cfg, SimOptions { decimate: 1000 }).unwrap();
    let (t, got, j, ur) = rigid_speeds(&cfg, &r);
    let rpm = 30.0 / std::f64::consts::PI;
    let want = rk4(&t, got[0], j, |_, w| {
        -drag_nm(w * rpm) + ur * road_nm(ur * w, 4.0)
    });
    let e = worst(&got, &want);
    assert!(e < 1e-6, "worst relative error {e:e}");
    // The car slows by a few %, so the check sees the loads, not a constant.
    let drop = 1.0 - got[got.len() - 1] / got[0];
    assert!(drop > 0.05, "slowed by only {drop}");
    // The engine is dragged by the car: both meshes sit on their coast flanks.
    let tr = r.trace.as_ref().unwrap();
    assert!(tr.contact.iter().all(|&c| c == Contact::Coast.code()));
    assert!(r.events.is_empty(), "{:?}", r.events);
}

#[test]
fn a_brake_ramp_at_the_wheel_hub_slows_the_car_by_its_torque() {
    let brake = "[brakes.rear]\ncoordinate = \"wheel_hub\"\nshare = 1.0\n";
    let scenario = "[scenario]\nduration_s = 2.0\n\
        brake_torque_nm = [[0.0, 0.0], [0.5, 0.0], [0.7, 600.0]]\n\
        [scenario.tip]\npeak_torque_nm = 0.0\nrise_s = 0.1\nfall_s = 0.1\n";
    let (_d, cfg) = variant(&format!("{brake}{scenario}"));
    let r = sim::run(&cfg, SimOptions { decimate: 500 }).unwrap();
    let (t, got, j, ur) = rigid_speeds(&cfg, &r);
    let rpm = 30.0 / std::f64::consts::PI;
    let brake_nm = |t: f64| ((t - 0.5) / 0.2).clamp(0.0, 1.0) * 600.0;
    let want = rk4(&t, got[0], j, |tt, w| {
        -drag_nm(w * rpm) + ur * road_nm(ur * w, 0.0) - ur * brake_nm(tt)
    });
    let e = worst(&got, &want);
    assert!(e < 1e-5, "worst relative error {e:e}");
    // Without the brake the same run ends faster by the brake's impulse.
    let (_d2, free) = variant(&format!(
        "{brake}[scenario]\nduration_s = 2.0\n[scenario.tip]\npeak_torque_nm = 0.0\nrise_s = 0.1\nfall_s = 0.1\n"
    ));
    let rf = sim::run(&free, SimOptions { decimate: 500 }).unwrap();
    let (_, gf, _, _) = rigid_speeds(&free, &rf);
    // ∫ T_b dt = 600 N·m × (0.1 + 1.3) s at the wheel, referred to the engine.
    let impulse = ur * 600.0 * (0.1 + 1.3) / j;
    let lost = gf[gf.len() - 1] - got[got.len() - 1];
    assert!(
        (lost - impulse).abs() < 0.02 * impulse,
        "{lost} vs {impulse}"
    );
}

#[test]
fn per_brake_profiles_and_shares_reach_their_brakes() {
    // Two brakes on one coordinate: a total split 70/30 equals per-brake profiles of 70 % and 30 %.
    let brakes = "[brakes.a]\ncoordinate = \"wheel_hub\"\nshare = 0.7\n\
                  [brakes.b]\ncoordinate = \"vehicle\"\nshare = 0.3\n";
    let tip = "[scenario.tip]\npeak_torque_nm = 0.0\nrise_s = 0.1\nfall_s = 0.1\n";
    let (_d1, total) = variant(&format!(
        "{brakes}[scenario]\nduration_s = 1.0\nbrake_torque_nm = [[0.0, 0.0], [0.2, 400.0]]\n{tip}"
    ));
    let (_d2, per) = variant(&format!(
        "{brakes}[scenario]\nduration_s = 1.0\n{tip}\
         [scenario.brake_torque_nm]\na = [[0.0, 0.0], [0.2, 280.0]]\nb = [[0.0, 0.0], [0.2, 120.0]]\n"
    ));
    let a = sim::run(&total, SimOptions { decimate: 100 }).unwrap();
    let b = sim::run(&per, SimOptions { decimate: 100 }).unwrap();
    let (ta, tb) = (a.trace.unwrap(), b.trace.unwrap());
    let e = worst(&ta.omega_rad_s, &tb.omega_rad_s);
    assert!(e < 1e-12, "{e:e}");
    // And the brakes did something.
    let (_d3, none) = variant(&format!("{brakes}[scenario]\nduration_s = 1.0\n{tip}"));
    let c = sim::run(&none, SimOptions { decimate: 100 }).unwrap();
    let tc = c.trace.unwrap();
    let n = tc.coordinates.len();
    let last = tc.len() - 1;
    assert!(tc.omega_rad_s[last * n] > ta.omega_rad_s[last * n] * 1.01);
}

#[test]
fn bad_load_fields_are_named() {
    let cases: &[(&str, &str)] = &[
        ("[road_load]\nmass_kg = -1.0\n", "road_load.mass_kg"),
        ("[road_load]\ngrade_pct = 120.0\n", "road_load.grade_pct"),
        ("[road_load]\ndrag_area_m2 = -0.5\n", "road_load.drag_area_m2"),
        (
            "[engine.drag]\ntorque_nm_at_rpm = [[0.0, -5.0]]\n",
            "engine.drag.torque_nm_at_rpm[0]",
        ),
        (
            "[brakes.a]\ncoordinate = \"wheel_hub\"\nshare = 0.5\n",
            "shares sum to 0.5",
        ),
        ("[brakes.a]\ncoordinate = \"moon\"\nshare = 1.0\n", "brakes.a.coordinate"),
        (
            "[scenario]\nbrake_torque_nm = [[0.0, 10.0]]\n",
            "the config has no [brakes]",
        ),
        (
            "[brakes.a]\ncoordinate = \"wheel_hub\"\nshare = 1.0\n[scenario.brake_torque_nm]\nb = [[0.0, 1.0]]\n",
            "no brake named `b`",
        ),
        (
            "[brakes.a]\ncoordinate = \"wheel_hub\"\nshare = 1.0\n[scenario]\nbrake_torque_nm = [[0.0, -1.0]]\n",
            "scenario.brake_torque_nm[0]",
        ),
        (
            "[scenario]\ngrade_pct = [[0.0, 0.0], [1.0, 200.0]]\n",
            "scenario.grade_pct[1]",
        ),
    ];
    for (extra, needle) in cases {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.toml");
        std::fs::write(
            &p,
            format!(
                "extends = {:?}\n{extra}",
                overrun_config().display().to_string()
            ),
        )
        .unwrap();
        let err = config::load(&p, &[]).expect_err(extra).to_string();
        assert!(err.contains(needle), "`{needle}` not in: {err}");
    }
    // Rolling resistance without a mass: the paper baseline has none.
    let err = config::load_embedded(&[config::Override {
        name: "road_load.rolling_resistance".into(),
        value: "0.01".into(),
    }])
    .expect_err("no mass")
    .to_string();
    assert!(err.contains("needs road_load.mass_kg"), "{err}");
}

struct Quiet;
impl driveline_hil::node::NodeSink for Quiet {
    fn send(&mut self, _: driveline_hil::can::CanFrame) {}
}

/// Brake torque and grade from CAN (`HIL_LoadCmd` of our own interface): an
/// optional message, so a bench without it is not in command timeout; once
/// seen, its loads reach the brakes by their shares and hold through a silence.
#[test]
fn brake_torque_and_grade_from_can_reach_the_brakes_and_hold() {
    use driveline_hil::can::map::CompiledMap;
    use driveline_hil::can::NodeState;
    use driveline_hil::node::NodeCore;
    use driveline_hil::quantity::{Command, CommandValues};
    use driveline_hil::tools::tcu::{scenario_throttle, FaultPlan, TcuStandIn};

    let cfg = config::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs/vehicle/two-wheels.toml"),
        &[],
    )
    .unwrap();
    let map = || CompiledMap::for_config(&cfg).unwrap().map;
    let m = map();
    let load_msg =
        m.rx.iter()
            .find(|r| r.name == "HIL_LoadCmd")
            .unwrap()
            .clone();
    assert!(load_msg.optional);
    let run = |brake: Option<f64>| {
        let mut core = NodeCore::new(&cfg, map()).unwrap();
        let mut tcu = TcuStandIn::new(map(), scenario_throttle(&cfg), FaultPlan::default());
        let mut values = CommandValues::default();
        let mut counter = 0;
        let mut states = Vec::new();
        for k in 0..3000u64 {
            if k % 10 == 0 {
                tcu.frames_at(k as f64 * 1e-3, &mut |f| {
                    core.receive(&f, &mut Quiet);
                });
            }
            if let Some(b) = brake {
                if k % 100 == 0 && (500..1500).contains(&k) {
                    values.set(Command::BrakeTorqueNm, b);
                    values.set(Command::GradePct, 5.0);
                    let f = load_msg.frame(&values, counter);
                    counter = (counter + 1) % 15;
                    assert!(matches!(
                        core.receive(&f, &mut Quiet),
                        driveline_hil::node::RxOutcome::Accepted(_)
                    ));
                }
            }
            core.run_frame(true, &mut Quiet);
            states.push((core.state(), core.stepper().load_inputs()));
        }
        (core, states)
    };
    // Without the message: running, no brake, the config's grade.
    let (free, states) = run(None);
    assert!(states[100..]
        .iter()
        .all(|(s, l)| *s == NodeState::Running && l.brake_nm == [0.0; 4] && l.grade_pct == 0.0));
    // With it: 400 N·m in halves on the two brakes from frame 500, held after 1400.
    let (braked, states) = run(Some(400.0));
    let (s, l) = states[800];
    assert_eq!(s, NodeState::Running);
    assert_eq!(&l.brake_nm[..2], &[200.0, 200.0]);
    assert_eq!(l.grade_pct, 5.0);
    // 1 s after the last frame (GenSigTimeoutTime): command timeout, loads held.
    let (s, l) = states[2900];
    assert_eq!(s, NodeState::CommandTimeout);
    assert_eq!(&l.brake_nm[..2], &[200.0, 200.0]);
    let v = cfg
        .model
        .powertrain
        .coordinate_index("left_vehicle")
        .unwrap();
    assert!(
        braked.stepper().omega(v) < free.stepper().omega(v) - 1.0,
        "{} vs {}",
        braked.stepper().omega(v),
        free.stepper().omega(v)
    );
}
