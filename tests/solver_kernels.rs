//! The fused AVX2 + FMA step against the scalar step, its oracle: the same
//! arithmetic regrouped, so every run must give the same clunk events, raw
//! impacts and contact switches. Times, impact
//! velocities and the state differ by rounding, which the impacts amplify
//! (a rattling mesh most): the bounds below are what that leaves, with
//! orders of magnitude to spare against any error of the arithmetic (a
//! wrong coefficient moves an event by microseconds, not attoseconds).
//!
//! On a CPU without AVX2 and FMA both runs take the scalar step; the test
//! then says so and checks nothing (it cannot compare what cannot run).

use std::path::Path;

use driveline_hil::config::{self, Override, RunConfig};
use driveline_hil::offline::sim::{self, SimOptions, SimResult};
use driveline_hil::plant::solver::{fused_step_available, Stepper};

/// Every config the fused step takes (the trapezoidal rule without
/// clutches): the paper's cases, the meshes' errors, contact damping, rattle,
/// brakes on two wheels, and tip-ins from overrun.
const CONFIGS: &[&str] = &[
    "hil-configs/paper/baseline.toml",
    "hil-configs/paper/lash-x2.toml",
    "hil-configs/paper/damping-15.toml",
    "hil-configs/paper/harmonics-x2.toml",
    "hil-configs/vehicle/transmission-error.toml",
    "hil-configs/vehicle/two-wheels.toml",
    "hil-configs/vehicle/tip-in-from-overrun.toml",
    "hil-configs/beyond-paper/mesh-excitation-contact-damping.toml",
    "hil-configs/beyond-paper/mesh-excitation-rattle.toml",
    "hil-configs/beyond-paper/two-wheels-asymmetric-braking.toml",
    "hil-configs/beyond-paper/overrun-tip-in-3000.toml",
];

fn load(path: &str, kernel: &str) -> RunConfig {
    let o = [Override {
        name: "solver.kernel".into(),
        value: kernel.into(),
    }];
    config::load(Path::new(path), &o).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// Relative difference.
fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-300)
}

fn close(a: f64, b: f64, tol: f64, what: &str) {
    assert!(rel(a, b) <= tol, "{what}: {a} vs {b} ({:e})", rel(a, b));
}

/// Checks the runs equal and returns the largest event time difference, s,
/// and the largest relative impact velocity difference.
fn same_run(path: &str, fused: &SimResult, scalar: &SimResult) -> (f64, f64) {
    // The same switches; the active-set iteration starts from a guess made
    // of the start state, which a state on the edge of the lash can take
    // either way at rounding level: a rattling mesh's extra iteration or so.
    let (fc, sc) = (fused.counts, scalar.counts);
    assert_eq!(
        (fc.steps, fc.contact_switches, fc.active_set_fallbacks),
        (sc.steps, sc.contact_switches, sc.active_set_fallbacks),
        "{path}: solver counts"
    );
    assert!(
        fc.active_set_iterations.abs_diff(sc.active_set_iterations) <= 2,
        "{path}: {fc:?} vs {sc:?}"
    );
    assert_eq!(fused.raw_impacts, scalar.raw_impacts, "{path}: raw impacts");
    assert_eq!(fused.events.len(), scalar.events.len(), "{path}: events");
    let (mut dt, mut dv) = (0.0f64, 0.0f64);
    for (k, (a, b)) in fused.events.iter().zip(&scalar.events).enumerate() {
        let at = format!("{path}: event {k}");
        assert_eq!(
            (a.mesh, a.flank, a.sided, a.rebounds, a.manoeuvre.kind),
            (b.mesh, b.flank, b.sided, b.rebounds, b.manoeuvre.kind),
            "{at}"
        );
        // Located inside a 10 µs step by the same interpolation of states
        // that agree to rounding.
        assert!((a.t_s - b.t_s).abs() < 1e-8, "{at}: {} vs {}", a.t_s, b.t_s);
        close(a.impact_velocity_m_s, b.impact_velocity_m_s, 1e-5, &at);
        close(a.severity_j, b.severity_j, 1e-5, &at);
        dt = dt.max((a.t_s - b.t_s).abs());
        dv = dv.max(rel(a.impact_velocity_m_s, b.impact_velocity_m_s));
    }
    close(
        fused.shuffle_peak_to_peak_rad_s,
        scalar.shuffle_peak_to_peak_rad_s,
        1e-9,
        &format!("{path}: shuffle"),
    );
    (dt, dv)
}

#[test]
fn the_fused_step_gives_the_scalar_steps_events_and_counts() {
    if !fused_step_available() {
        eprintln!("SKIPPED: this CPU lacks AVX2 or FMA, so only the scalar step runs here");
        return;
    }
    let mut events = 0;
    for path in CONFIGS {
        let (f, s) = (load(path, "auto"), load(path, "scalar"));
        let kernel = |cfg: &RunConfig| Stepper::new(&cfg.model, cfg.solver).unwrap().kernel_name();
        assert_eq!(kernel(&f), "fused avx2+fma", "{path} takes the fused step");
        assert_eq!(kernel(&s), "scalar");
        let opts = SimOptions { decimate: 0 };
        let (a, b) = (sim::run(&f, opts).unwrap(), sim::run(&s, opts).unwrap());
        events += b.events.len();
        let (dt, dv) = same_run(path, &a, &b);
        println!(
            "{path}: {} events equal; largest differences: time {dt:.1e} s, impact velocity {dv:.1e}",
            a.events.len()
        );
    }
    assert!(
        events > 40,
        "the configs clunk {events} times: too few to compare"
    );
}

/// The end state after a long run (every step's rounding differences
/// accumulate) and after the brakes change sign and torque.
#[test]
fn the_fused_and_scalar_states_agree_after_many_steps() {
    if !fused_step_available() {
        eprintln!("SKIPPED: this CPU lacks AVX2 or FMA, so only the scalar step runs here");
        return;
    }
    let path = "hil-configs/beyond-paper/two-wheels-asymmetric-braking.toml";
    let (f, s) = (load(path, "auto"), load(path, "scalar"));
    let start = |cfg: &RunConfig| {
        let mut st = Stepper::new(&cfg.model, cfg.solver).unwrap();
        let t0 = cfg.scenario.mean_torque.at(0.0);
        let (th, om) = cfg
            .model
            .steady_state(t0, cfg.initial_engine_speed_rad_s)
            .unwrap();
        st.set_state(&th, &om, t0, 0).unwrap();
        st
    };
    let (mut a, mut b) = (start(&f), start(&s));
    let n = a.dof();
    let h = f.solver.step_s;
    for k in 1..=400_000u64 {
        let t = k as f64 * h;
        // A tip-in and tip-out every 0.5 s, braking on and off between.
        let torque = if (t % 0.5) < 0.25 { 140.0 } else { -20.0 };
        if k % 20_000 == 0 {
            let mut inputs = a.load_inputs();
            let brakes = a.loads().brakes.len();
            for t in &mut inputs.brake_nm[..brakes] {
                *t = if (k / 20_000) % 2 == 0 { 150.0 } else { 0.0 };
            }
            a.set_load_inputs(&inputs);
            b.set_load_inputs(&inputs);
        }
        let (ra, rb) = (a.step(torque), b.step(torque));
        assert_eq!(ra.switched, rb.switched, "step {k}");
    }
    assert_eq!(a.counts(), b.counts());
    assert_eq!(a.turns(), b.turns());
    let (mut dth, mut dom, mut dx) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..n {
        dth = dth.max((a.theta(i) - b.theta(i)).abs());
        dom = dom.max((a.omega(i) - b.omega(i)).abs());
    }
    for m in 0..a.contact().len() {
        dx = dx.max((a.x_rel_m(m) - b.x_rel_m(m)).abs());
    }
    println!(
        "after {} steps: {} switches equal; largest differences θ {dth:.1e} rad, ω {dom:.1e} rad/s, mesh x {dx:.1e} m",
        a.counts().steps,
        a.counts().contact_switches
    );
    // Against angles of radians, speeds of 100 rad/s and a lash of 1e-4 m.
    assert!(dth < 1e-6 && dom < 1e-5 && dx < 1e-10, "{dth} {dom} {dx}");
}
