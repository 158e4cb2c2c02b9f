//! The static transmission error of a gear pair (`docs/vehicle.md`, "Static
//! transmission error"): a perfect mesh at zero amplitude bit for bit, the
//! classic forced response of a geared pair, the error locked to the
//! absolute angle through whole-turn rebases and shifts, and the paper's
//! vehicle with errors on both meshes against the reference integrator.

#[path = "support/reference.rs"]
mod reference;

use std::path::Path;

use driveline_hil::config::{self, Override, RunConfig};
use driveline_hil::offline::sim::{self, SimOptions};
use driveline_hil::plant::drivetrain::Drivetrain;
use driveline_hil::plant::model::{
    Coordinate, Mesh, Model, Powertrain, TeHarmonic, TransmissionError,
};
use driveline_hil::plant::solver::{Contact, Scheme, SolverSettings, Stepper};
use reference::{ReferenceSettings, RunView};

const CONFIG: &str = "hil-configs/vehicle/transmission-error.toml";

fn load(path: &str, sets: &[(&str, &str)]) -> RunConfig {
    let overrides: Vec<Override> = sets
        .iter()
        .map(|(n, v)| Override {
            name: (*n).into(),
            value: (*v).into(),
        })
        .collect();
    config::load(Path::new(path), &overrides).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// Every amplitude of the errors zero: the run is the perfect meshes' bit for bit.
#[test]
fn zero_amplitude_is_the_perfect_mesh_bit_for_bit() {
    let zero: Vec<(&str, &str)> = [
        "elements.transmission.transmission_error.harmonics.0.amplitude_m",
        "elements.final_drive.transmission_error.harmonics.0.amplitude_m",
        "elements.final_drive.transmission_error.harmonics.1.amplitude_m",
    ]
    .iter()
    .map(|n| (*n, "0.0"))
    .collect();
    let with = sim::run(&load(CONFIG, &zero), SimOptions { decimate: 10 }).unwrap();
    let without = sim::run(
        &load("hil-configs/paper/baseline.toml", &[]),
        SimOptions { decimate: 10 },
    )
    .unwrap();
    let (a, b) = (
        with.trace.as_ref().unwrap(),
        without.trace.as_ref().unwrap(),
    );
    assert_eq!(a.theta_rad, b.theta_rad);
    assert_eq!(a.omega_rad_s, b.omega_rad_s);
    assert_eq!(a.x_rel_m, b.x_rel_m);
    assert_eq!(with.events.len(), b_events(&without));
    for (x, y) in with.events.iter().zip(&without.events) {
        assert_eq!(
            (x.t_s, x.impact_velocity_m_s, x.rebounds),
            (y.t_s, y.impact_velocity_m_s, y.rebounds)
        );
    }
    assert_eq!(with.counts, without.counts);
    assert_eq!(with.mesh_orders.len(), 2, "both meshes are tracked");
}

fn b_events(r: &sim::SimResult) -> usize {
    assert!(!r.events.is_empty(), "the baseline clunks");
    r.events.len()
}

/// A gear pair with a large driving inertia turning steadily under a
/// preload: the teeth's motion against the flanks `y = x − e` answers the
/// error's acceleration `−ë` as a damped oscillator, so `x` follows `e` with
/// the amplitude ratio of base excitation, `r` the tooth-mesh frequency
/// over the mesh mode's. The contact damping `ζ_c` acts across the contact,
/// on `ẋ − ė` like the spring on `x − e`; the modal damping `ζ_m` on the
/// teeth's motion `ẋ` itself (it damps the mode, not the contact):
/// `|x̃/a| = √(1 + (2ζ_c r)²) / √((1−r²)² + (2(ζ_m + ζ_c) r)²)`.
#[test]
fn a_geared_pair_answers_the_error_as_a_forced_oscillator() {
    let (teeth, amplitude, zeta, preload) = (20u32, 2.0e-6, 0.05, 40.0);
    for (r, zeta_c) in [(0.3, 0.0), (0.6, 0.0), (1.4, 0.0), (0.6, 0.1), (1.4, 0.1)] {
        let mut model = pair(teeth, amplitude, zeta, preload);
        let me = &model.powertrain.meshes[0];
        let m_red = me.reduced_mass_kg(&model.powertrain.coordinates);
        let c = 2.0 * zeta_c * (me.stiffness_n_per_m * m_red).sqrt();
        model.powertrain.meshes[0].contact_damping_n_s_per_m = c;
        let model = Model::new(model.powertrain).unwrap();
        let wn = model.modes.omega_rad_s()[1];
        // The driving gear's speed that puts the tooth-mesh order at r·ω_n.
        let w = r * wn / f64::from(teeth);
        let h = 2e-6;
        let mut st = Stepper::new(
            &model,
            SolverSettings {
                scheme: Scheme::Trapezoidal,
                step_s: h,
                ..Default::default()
            },
        )
        .unwrap();
        let (theta, omega) = model.steady_state(preload, w).unwrap();
        st.set_state(&theta, &omega, preload, 0).unwrap();
        // Settle (the start's transient decays as e^{−ζω_n t}), then fit
        // x − x̄ to sin/cos of the mesh angle over whole periods.
        let settle = (12.0 / (zeta * wn) / h) as usize;
        for _ in 0..settle {
            st.step(preload);
            assert_eq!(st.contact()[0], Contact::Drive, "the preload keeps contact");
        }
        let period = std::f64::consts::TAU / (f64::from(teeth) * w);
        let n = ((20.0 * period) / h) as usize;
        let (mut xs, mut phis) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for _ in 0..n {
            st.step(preload);
            xs.push(st.x_rel_m(0));
            phis.push(f64::from(teeth) * st.theta_abs(0));
        }
        let mean = xs.iter().sum::<f64>() / n as f64;
        let (mut c, mut s) = (0.0, 0.0);
        for (x, p) in xs.iter().zip(&phis) {
            c += (x - mean) * p.cos();
            s += (x - mean) * p.sin();
        }
        let got = 2.0 * c.hypot(s) / n as f64 / amplitude;
        let want = (1.0 + (2.0 * zeta_c * r).powi(2)).sqrt()
            / ((1.0 - r * r).powi(2) + (2.0 * (zeta + zeta_c) * r).powi(2)).sqrt();
        eprintln!("r = {r}, ζ_c = {zeta_c}: |x̃/a| = {got:.5}, base excitation {want:.5}");
        assert!(
            (got - want).abs() < 1e-3 * want,
            "r = {r}, ζ_c = {zeta_c}: |x̃/a| = {got:.4}, base excitation {want:.4}"
        );
    }
}

/// A pinion (driving, 2 kg·m², so that its speed hardly moves) and a wheel on
/// one mesh with an error at the tooth-mesh order alone, its mode damped at
/// `zeta`, `preload` N·m on the pinion against as much at the wheel.
fn pair(teeth: u32, amplitude: f64, zeta: f64, preload: f64) -> Model {
    Model::new(Powertrain {
        coordinates: vec![
            Coordinate {
                name: "pinion".into(),
                inertia_kg_m2: 2.0,
            },
            Coordinate {
                name: "wheel".into(),
                inertia_kg_m2: 0.004,
            },
        ],
        shafts: vec![],
        meshes: vec![Mesh {
            name: "mesh".into(),
            driving: 0,
            driven: 1,
            r_driving_m: 0.05,
            r_driven_m: 0.05,
            stiffness_n_per_m: 1e8,
            lash_m: 1e-4,
            contact_damping_n_s_per_m: 0.0,
            transmission_error: Some(TransmissionError {
                teeth,
                harmonics: vec![TeHarmonic {
                    order: 1,
                    amplitude_m: amplitude,
                    phase_rad: 0.0,
                }],
            }),
        }],
        clutches: vec![],
        converters: vec![],
        damping_ratios: vec![zeta],
        engine_coordinate: 0,
        harmonics: vec![],
        road_load_coordinate: 1,
        road_load_nm: preload,
        loads: Default::default(),
        gearbox: None,
        gear_state: None,
    })
    .unwrap()
}

/// The error the stepper applies is that of the driving gear's absolute
/// angle: through the whole engine turns it takes out of its working angles
/// (which are not whole teeth), from a state given at a large turn count, and
/// through a shift's handover between gear states.
#[test]
fn the_error_follows_the_absolute_angle_through_turns_and_shifts() {
    let te = "{ teeth = 12, harmonics = [{ order = 1, amplitude_m = 3e-6 }, { order = 3, amplitude_m = 1e-6, phase_rad = 0.4 }] }";
    let cfg = load(
        "hil-configs/vehicle/upshift-2-3.toml",
        &[("elements.final_drive.transmission_error", te)],
    );
    let fd = cfg
        .model
        .powertrain
        .meshes
        .iter()
        .position(|m| m.name == "final_drive")
        .unwrap();
    let mesh = &cfg.model.powertrain.meshes[fd];
    let err = mesh.transmission_error.clone().unwrap();
    let mut dt = Drivetrain::new(&cfg.model, cfg.solver).unwrap();
    let profile = &cfg.scenario.mean_torque;
    let (mut theta, omega) = cfg
        .model
        .steady_state(profile.at(0.0), cfg.initial_engine_speed_rad_s)
        .unwrap();
    // Start 20 000 engine turns on: the state's absolute angles are large.
    let turns = 20_000.0 * std::f64::consts::TAU;
    let u = cfg.model.rigid_shape.clone();
    for (t, ui) in theta.iter_mut().zip(u.iter()) {
        *t += turns * ui;
    }
    dt.set_state(&theta, &omega, profile.at(0.0), 0).unwrap();
    let h = cfg.solver.step_s;
    let steps = (cfg.scenario.duration_s / h) as u64;
    let mut worst: f64 = 0.0;
    let mut shifted = false;
    for k in 1..=steps {
        if k == (cfg.scenario.shifts[0].at_s / h) as u64 {
            dt.request_gear(
                cfg.scenario.shifts[0].gear,
                cfg.scenario.shifts[0].intervention,
            )
            .unwrap();
        }
        dt.step(profile.at(k as f64 * h));
        shifted |= dt.shift().is_some();
        // The error applied at the end of a step is at the predicted angle:
        // O(h² θ̈) away from the reached one.
        let want = err.error_m(dt.theta_abs(mesh.driving));
        worst = worst.max((dt.mesh_error_m(fd) - want).abs());
    }
    assert!(shifted, "the run shifts");
    // Measured 2.3e-10 m (an impact's acceleration over a step); a turn's
    // phase lost would be of the amplitude, 4e-6 m.
    assert!(
        worst < 1e-3 * 4e-6,
        "the applied error is {worst:e} m off the error at the absolute angle"
    );
}

/// The paper's vehicle with errors on both meshes, against the reference:
/// the tip-out's clunk events, the impacts' velocities against the moving
/// flanks, and the speeds, at the config's step and at half of it. The
/// scheme stays second order with the error in the force: every error falls
/// about fourfold from one step to the other (measured: event times 9.2 →
/// 1.8 µs, impact velocities 0.91 → 0.18 %, speeds 3.4–5.3×).
#[test]
fn the_paper_vehicle_with_errors_matches_the_reference() {
    let cfg = load(CONFIG, &[]);
    let settings = ReferenceSettings::default();
    let refr = reference::run(&cfg, &settings).expect("reference run");
    let idx = |n: &str| cfg.model.powertrain.coordinate_index(n).unwrap();
    let speeds = [idx("turbine"), idx("ring"), idx("crown")];
    let compare = |h: f64| {
        let mut cfg = cfg.clone();
        cfg.solver.step_s = h;
        let decimate = reference::decimation_for(h, settings.sample_dt_s);
        let run = sim::run(&cfg, SimOptions { decimate }).unwrap();
        let c = reference::compare(
            &RunView::of_sim(&run),
            &RunView::of_reference(&refr),
            &speeds,
        );
        eprintln!(
            "h = {h:e} s: unmatched {} / {}; event times {:.3e} s, velocities {:.3e}; raw {:?} vs {:?}; speeds {:?} rad/s",
            c.unmatched_reference,
            c.unmatched_run,
            c.max_event_dt_s,
            c.max_velocity_rel_err,
            run.raw_impacts,
            refr.raw_impacts,
            c.max_speed_err_rad_s
        );
        assert!(c.counts_equal, "h = {h:e}: events per mesh and kind differ");
        assert_eq!((c.unmatched_reference, c.unmatched_run), (0, 0));
        c
    };
    assert!(!refr.events.is_empty());
    let h = cfg.solver.step_s;
    let (a, b) = (compare(h), compare(0.5 * h));
    assert!(
        a.max_event_dt_s < 20e-6,
        "an event {:e} s off",
        a.max_event_dt_s
    );
    assert!(
        a.max_velocity_rel_err < 0.02,
        "an impact velocity {:.3} % off",
        100.0 * a.max_velocity_rel_err
    );
    for (k, (ea, eb)) in a
        .max_speed_err_rad_s
        .iter()
        .zip(&b.max_speed_err_rad_s)
        .enumerate()
    {
        assert!(
            eb * 3.0 < *ea,
            "coordinate {}: the speed error falls only from {ea:e} to {eb:e} at half the step",
            speeds[k]
        );
    }
    assert!(b.max_event_dt_s * 3.0 < a.max_event_dt_s);
    assert!(b.max_velocity_rel_err * 3.0 < a.max_velocity_rel_err);
}
