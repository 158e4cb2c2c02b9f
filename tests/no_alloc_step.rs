//! The step loop allocates nothing: a counting global allocator around many
//! steps of every scheme, with the clunk detector, through real clunks.

use driveline_hil::config::load_embedded;
use driveline_hil::plant::clunk::ClunkDetector;
use driveline_hil::plant::solver::{Scheme, SolverSettings, Stepper};

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

#[test]
fn stepping_through_clunks_allocates_nothing() {
    let cfg = load_embedded(&[]).unwrap();
    let p = &cfg.scenario.mean_torque;
    for scheme in Scheme::ALL {
        let mut st = Stepper::new(
            &cfg.model,
            SolverSettings {
                scheme,
                ..cfg.solver
            },
        )
        .unwrap();
        let (th, w) = cfg
            .model
            .steady_state(p.at(0.0), cfg.initial_engine_speed_rad_s)
            .unwrap();
        st.set_state(&th, &w, p.at(0.0), 0).unwrap();
        let mut det = ClunkDetector::new(&cfg.model, cfg.clunk);
        let mut notices = 0u32;
        let ((), allocations) = counting_alloc::allocations_in(|| {
            // Through the tip-out and its clunks (0.73–1.1 s).
            for k in 1..=110_000u64 {
                let rep = st.step(p.at(k as f64 * 1e-5));
                det.process(&rep, st.time_s(), |_| notices += 1);
            }
        });
        assert!(notices > 0, "{scheme:?}: the run must pass through clunks");
        assert!(st.counts().contact_switches > 0);
        assert_eq!(
            allocations, 0,
            "{scheme:?}: {allocations} allocations in the step loop"
        );
    }
}

/// The same for the clutch and converter vehicles: stick/slip transitions,
/// capacity changes every step, the converter's forcing, the slip-damping
/// correction, all without allocating.
#[test]
fn stepping_clutches_and_the_converter_allocates_nothing() {
    use std::path::Path;
    for file in ["lock-up-clutch.toml", "torque-converter.toml"] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("hil-configs/vehicle")
            .join(file);
        let cfg = driveline_hil::config::load(&path, &[]).unwrap();
        let p = &cfg.scenario.mean_torque;
        let clutch = &cfg.model.powertrain.clutches[0];
        let mut st = Stepper::new(&cfg.model, cfg.solver).unwrap();
        let (th, w) = cfg
            .model
            .steady_state(p.at(0.0), cfg.initial_engine_speed_rad_s)
            .unwrap();
        st.set_clutch_capacity(0, cfg.scenario.clutch_capacity_at(clutch, 0, 0.0));
        st.set_state(&th, &w, p.at(0.0), 0).unwrap();
        let ((), allocations) = counting_alloc::allocations_in(|| {
            for k in 1..=60_000u64 {
                let t = k as f64 * 1e-5;
                st.set_clutch_capacity(0, cfg.scenario.clutch_capacity_at(clutch, 0, t));
                st.step(p.at(t));
            }
        });
        assert!(st.is_finite());
        if file == "lock-up-clutch.toml" {
            assert!(
                st.counts().clutch_transitions >= 2,
                "{file}: the run must pass through lock-ups and break-aways"
            );
        } else {
            assert!(st.converter_torques().is_some());
        }
        assert_eq!(
            allocations, 0,
            "{file}: {allocations} allocations in the step loop"
        );
    }
}

/// A shift allocates nothing either (issue 15 item 8): the converter car with
/// its lock-up clutch and the six-speed gearbox through a 2-3 upshift, where
/// the drivetrain moves the state from 2nd's stepper to the shift's and on
/// to 3rd's, the shift's capacities set every step.
#[test]
fn a_shift_with_the_converter_and_the_lock_up_clutch_allocates_nothing() {
    use driveline_hil::plant::drivetrain::{Drivetrain, TorqueIntervention};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("hil-configs/vehicle/converter-upshift.toml");
    let cfg = driveline_hil::config::load(&path, &[]).unwrap();
    let p = &cfg.scenario.mean_torque;
    let mut dt = Drivetrain::new(&cfg.model, cfg.solver).unwrap();
    let (th, w) = cfg
        .model
        .steady_state(p.at(0.0), cfg.initial_engine_speed_rad_s)
        .unwrap();
    dt.set_clutch_capacity(0, 1000.0);
    dt.set_state(&th, &w, p.at(0.0), 0).unwrap();
    let mut det = ClunkDetector::new(&cfg.model, cfg.clunk);
    let (mut notices, mut started, mut ended) = (0u32, 0u32, 0u32);
    let ((), allocations) = counting_alloc::allocations_in(|| {
        for k in 1..=110_000u64 {
            if k == 60_001 {
                dt.request_gear(3, TorqueIntervention::NONE).unwrap();
            }
            let (rep, gear) = dt.step(p.at(k as f64 * 1e-5));
            det.process(&rep, dt.time_s(), |_| notices += 1);
            started += u32::from(gear.shift_started.is_some());
            ended += u32::from(gear.shift_ended.is_some());
        }
    });
    assert!(dt.is_finite());
    assert_eq!((started, ended, dt.gear()), (1, 1, 3));
    assert!(dt.converter_torques().is_some());
    assert!(notices > 0, "the shift must clunk");
    assert_eq!(
        allocations, 0,
        "{allocations} allocations in the step loop through a shift"
    );
}
