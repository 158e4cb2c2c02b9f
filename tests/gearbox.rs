//! The gearbox with all its gears (issue 15 item 3): a clutch per gear at
//! its ratio, a model per gear state, and clutch-to-clutch shifts.
//!
//! The six-speed car in 2nd is the paper's car, so its run must be the
//! baseline's bit for bit; every gear scales the speeds behind the gearbox
//! by its ratio; a shift hands the torque over, lands in the new gear, and
//! agrees with the diffsol reference integrating the shift's model with the
//! same capacity profiles.

#[path = "support/reference.rs"]
mod reference;

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

use std::path::{Path, PathBuf};

use driveline_hil::config::{self, Override, RunConfig};
use driveline_hil::offline::sim::{self, SimOptions};
use driveline_hil::plant::drivetrain::{model_in_gear, Drivetrain, ShiftPhase, TorqueIntervention};
use driveline_hil::plant::model::forcing::PiecewiseLinear;
use driveline_hil::plant::model::{GearState, Model};
use driveline_hil::plant::solver::ClutchState;

fn path(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

fn load(rel: &str, sets: &[&str]) -> RunConfig {
    let sets: Vec<Override> = sets.iter().map(|s| s.parse().unwrap()).collect();
    config::load(&path(rel), &sets).unwrap_or_else(|e| panic!("{e}"))
}

/// Final drive 0.1759 / 0.05 behind the gearbox's sun-to-ring 1.5 of 2nd.
const FINAL_DRIVE: f64 = 0.1759 / 0.05;
const RATIOS: [f64; 6] = [2.60, 1.50, 1.08, 0.85, 0.70, 0.58];

#[test]
fn the_six_speed_car_in_2nd_is_the_paper_baseline_bit_for_bit() {
    let six = load("hil-configs/vehicle/six-speed.toml", &[]);
    // The same step: a gear's clutch row keeps the six-speed car on the
    // scalar step, which the baseline would leave for the fused one (equal
    // to rounding, `tests/solver_kernels.rs`) where the CPU has it.
    let base = load("hil-configs/paper/baseline.toml", &["solver.kernel=scalar"]);
    assert_eq!(six.initial_gear, Some(2));
    let a = sim::run(&six, SimOptions { decimate: 100 }).unwrap();
    let b = sim::run(&base, SimOptions { decimate: 100 }).unwrap();
    assert_eq!(a.events.len(), 8);
    assert_eq!(a.events.len(), b.events.len());
    for (x, y) in a.events.iter().zip(&b.events) {
        assert_eq!(x.t_s, y.t_s);
        assert_eq!(x.impact_velocity_m_s, y.impact_velocity_m_s);
        assert_eq!((x.mesh, x.flank, x.sided), (y.mesh, y.flank, y.sided));
    }
    let (ta, tb) = (a.trace.unwrap(), b.trace.unwrap());
    assert_eq!(ta.omega_rad_s, tb.omega_rad_s);
    assert_eq!(ta.x_rel_m, tb.x_rel_m);
    assert!(ta.gear.iter().all(|&g| g == 2));
    assert!(a.shifts.is_empty());
    // The gear's modes are the paper's (Table 1 reproduced by the baseline).
    let m2 = model_in_gear(&six.model, 2).unwrap();
    for (x, y) in m2.modes.modes.iter().zip(&base.model.modes.modes) {
        assert!(
            (x.frequency_hz - y.frequency_hz).abs() <= 1e-9 * y.frequency_hz,
            "{} against {}",
            x.frequency_hz,
            y.frequency_hz
        );
    }
}

#[test]
fn each_gear_scales_the_speeds_behind_the_gearbox_and_raises_the_shuffle() {
    let six = load("hil-configs/vehicle/six-speed.toml", &[]);
    let p = &six.model.powertrain;
    let vehicle = p.coordinate_index("vehicle").unwrap();
    let hub = p.coordinate_index("input_hub").unwrap();
    let mut shuffle = Vec::new();
    for (k, &r) in RATIOS.iter().enumerate() {
        let g = k as u8 + 1;
        let m = model_in_gear(&six.model, g).unwrap();
        // The geared speed of the vehicle per engine speed is the overall ratio's inverse.
        let want = 1.0 / (r * FINAL_DRIVE);
        assert!(
            (m.rigid_shape[vehicle] - want).abs() < 1e-12 * want,
            "gear {g}: {} against {want}",
            m.rigid_shape[vehicle]
        );
        assert_eq!(m.rigid_shape[hub], 1.0);
        shuffle.push(m.modes.modes[0].damped_frequency_hz);
    }
    // The vehicle's inertia seen from the engine falls with the ratio squared,
    // so the shuffle mode rises from gear to gear, through the 2–10 Hz band.
    assert!(shuffle.windows(2).all(|w| w[1] > w[0]), "{shuffle:?}");
    assert!(shuffle[0] > 2.0 && shuffle[5] < 10.0, "{shuffle:?}");
    // A run started in 3rd holds 3rd's geared speeds.
    let third = load("hil-configs/vehicle/six-speed.toml", &["initial.gear=3"]);
    let r = sim::run(&third, SimOptions { decimate: 100 }).unwrap();
    let tr = r.trace.unwrap();
    let (w_e, w_v) = (tr.omega_rad_s[0], tr.omega_rad_s[vehicle]);
    assert!(
        (w_e / w_v - 1.08 * FINAL_DRIVE).abs() < 1e-9,
        "{}",
        w_e / w_v
    );
    assert!(tr.gear.iter().all(|&g| g == 3));
}

#[test]
fn a_gear_the_gearbox_lacks_is_refused_clearly() {
    let six = load("hil-configs/vehicle/six-speed.toml", &[]);
    let e = model_in_gear(&six.model, 7).unwrap_err().to_string();
    assert!(e.contains("gears 1 to 6"), "{e}");
    let base = load("hil-configs/paper/baseline.toml", &[]);
    let e = model_in_gear(&base.model, 2).unwrap_err().to_string();
    assert!(e.contains("no gearbox"), "{e}");
    let mut dt = Drivetrain::new(&six.model, six.solver).unwrap();
    assert!(dt.request_gear(0, TorqueIntervention::NONE).is_err());
    assert!(dt.request_gear(7, TorqueIntervention::NONE).is_err());
    assert!(dt.request_gear(3, TorqueIntervention::NONE).is_ok());
    let mut plain = Drivetrain::new(&base.model, base.solver).unwrap();
    assert!(plain.request_gear(2, TorqueIntervention::NONE).is_err());
}

/// The global index of gear `g`'s clutch in a drivetrain without clutch elements.
fn gear_clutch(g: u8) -> usize {
    usize::from(g) - 1
}

#[test]
fn a_power_on_upshift_hands_the_torque_over_and_lands_in_3rd() {
    let cfg = load("hil-configs/vehicle/upshift-2-3.toml", &[]);
    let r = sim::run(&cfg, SimOptions { decimate: 10 }).unwrap();
    assert_eq!(r.shifts.len(), 1, "{:?}", r.shifts);
    let sh = r.shifts[0];
    assert_eq!((sh.from, sh.to), (2, 3));
    assert!((sh.start_s - 0.6).abs() < 1e-9);
    // Power on, the on-coming clutch's slip is forward at once: it engages at the start.
    assert_eq!(sh.engaged_s, Some(sh.start_s));
    // It ends when the on-coming clutch has its full capacity: both phases.
    let end = sh.end_s.expect("the shift ends inside the run");
    assert!((end - (0.6 + 0.1 + 0.3)).abs() < 2e-5, "{end}");
    // The off-going clutch breaks away inside the torque phase: backward,
    // for near the phase's end the on-coming clutch carries more than the
    // input torque and the off-going one holds the difference against it
    // (the overlap's tie-up). The on-coming one locks up once, inside the
    // inertia phase.
    let of = |g: u8| {
        r.clutch_transitions
            .iter()
            .filter(move |t| t.clutch == gear_clutch(g))
    };
    let off: Vec<_> = of(2).collect();
    assert_eq!(off.len(), 1, "{off:?}");
    assert_eq!(
        (off[0].from, off[0].to),
        (ClutchState::Stuck, ClutchState::SlipBackward)
    );
    assert!(off[0].torque_nm < 0.0, "{off:?}");
    assert!(off[0].t_s > 0.6 && off[0].t_s < 0.7, "{off:?}");
    let on: Vec<_> = of(3).collect();
    assert_eq!(on.len(), 1, "{on:?}");
    assert!(on[0].is_lock_up());
    assert!(on[0].t_s > 0.7 && on[0].t_s < end, "{on:?}");
    // Afterwards the car is in 3rd: the trace says so, and the engine turns
    // at 3rd's ratio to the vehicle (within the shuffle that remains).
    let tr = r.trace.unwrap();
    let n = tr.coordinates.len();
    let vehicle = cfg.model.powertrain.coordinate_index("vehicle").unwrap();
    let last = tr.len() - 1;
    assert_eq!(tr.gear[last], 3);
    assert_eq!(tr.shift_phase[last], ShiftPhase::None.code());
    let ratio = tr.omega_rad_s[last * n] / tr.omega_rad_s[last * n + vehicle];
    assert!((ratio / (1.08 * FINAL_DRIVE) - 1.0).abs() < 0.05, "{ratio}");
    // The phases in order while it ran.
    let phases: Vec<u8> = tr
        .t_s
        .iter()
        .zip(&tr.shift_phase)
        .filter(|(t, _)| **t > sh.start_s && **t < end)
        .map(|(_, &p)| p)
        .collect();
    let first_inertia = phases
        .iter()
        .position(|&p| p == ShiftPhase::Inertia.code())
        .unwrap();
    assert!(phases[..first_inertia]
        .iter()
        .all(|&p| p == ShiftPhase::Torque.code()));
    // The shift's torque reversal clunks, and those events are the shift's.
    let in_shift: Vec<_> = r
        .events
        .iter()
        .filter(|e| e.t_s >= 0.6 && e.t_s < 1.0)
        .collect();
    assert!(!in_shift.is_empty());
    assert!(in_shift
        .iter()
        .all(|e| e.manoeuvre.kind == driveline_hil::plant::manoeuvre::ManoeuvreKind::Shift));
}

#[test]
fn a_torque_intervention_cuts_the_mean_torque_over_the_inertia_phase_only() {
    let plain = load("hil-configs/vehicle/upshift-2-3.toml", &[]);
    let cut = load("hil-configs/vehicle/upshift-2-3-intervention.toml", &[]);
    let ramp = cut.scenario.shifts[0].intervention.ramp_s;
    assert_eq!(cut.scenario.shifts[0].intervention.reduction, 0.4);
    let a = sim::run(&plain, SimOptions { decimate: 10 }).unwrap();
    let b = sim::run(&cut, SimOptions { decimate: 10 }).unwrap();
    let lock = |r: &sim::SimResult| {
        r.clutch_transitions
            .iter()
            .find(|t| t.clutch == gear_clutch(3) && t.is_lock_up())
            .unwrap()
            .t_s
    };
    // From the end of the torque phase (0.7 s) the cut ramps in to 40 %,
    // and from the on-coming clutch's lock-up it ramps out again.
    let (t_lock, tr) = (lock(&b), b.trace.as_ref().unwrap());
    assert!(t_lock > 0.7 + ramp, "{t_lock}");
    for (&t, &m) in tr.t_s.iter().zip(&tr.mean_torque_nm) {
        let want = if t <= 0.7 || (t >= t_lock + ramp + 2e-5 && t >= 0.2) {
            100.0
        } else if t >= 0.7 + ramp + 1e-9 && t <= t_lock {
            60.0
        } else {
            continue;
        };
        if t >= 0.2 {
            assert!((m - want).abs() < 1e-9, "t = {t}: {m}");
        }
    }
    // With less torque to hold against, the on-coming clutch pulls the
    // engine down sooner.
    assert!(t_lock < lock(&a), "{t_lock} against {}", lock(&a));
}

#[test]
fn a_power_on_downshift_waits_for_the_engine_to_flare_up_to_the_lower_gear() {
    let cfg = load(
        "hil-configs/vehicle/six-speed.toml",
        &["initial.gear=3", "scenario.duration_s=1.2"],
    );
    let mut cfg = cfg;
    // Hold 3rd's cruise (the road load of 30 N m in 2nd needs 1.5/1.08 of it), then tip in and ask for 2nd.
    let cruise = 30.0 * 1.5 / 1.08;
    cfg.scenario.mean_torque =
        PiecewiseLinear::new(vec![(0.0, cruise), (0.1, cruise), (0.2, 100.0)]);
    cfg.scenario.shifts = vec![config::ScenarioShift {
        at_s: 0.4,
        gear: 2,
        intervention: TorqueIntervention::NONE,
    }];
    let r = sim::run(&cfg, SimOptions { decimate: 10 }).unwrap();
    let sh = r.shifts[0];
    assert_eq!((sh.from, sh.to), (3, 2));
    // The on-coming (lower) gear's clutch is slower than the input at first:
    // it engages only once the released engine has flared up to it.
    let engaged = sh.engaged_s.unwrap();
    assert!(engaged > sh.start_s + 0.01, "{sh:?}");
    let tr = r.trace.unwrap();
    let n = tr.coordinates.len();
    let row = |t: f64| tr.t_s.iter().position(|&x| x >= t).unwrap();
    assert!(tr.omega_rad_s[row(engaged) * n] > tr.omega_rad_s[row(sh.start_s) * n]);
    assert!(sh.end_s.is_some(), "{sh:?}");
    assert_eq!(*tr.gear.last().unwrap(), 2);
}

#[test]
fn the_upshift_matches_the_reference_integrating_the_shift_model() {
    // The drivetrain's run up to the end of the shift: in 2nd's model until
    // 0.6 s, in the shift's from then on. The reference integrates the
    // shift's model from t = 0, the on-coming clutch open (no capacity, no
    // viscous term: nothing) until 0.6 s, with the capacities the shift
    // gives as profiles in time. Both have 2nd's modal damping throughout.
    let mut cfg = load(
        "hil-configs/vehicle/upshift-2-3.toml",
        &["scenario.duration_s=0.999"],
    );
    let run = {
        let decimate = reference::decimation_for(
            cfg.solver.step_s,
            reference::ReferenceSettings::default().sample_dt_s,
        );
        sim::run(&cfg, SimOptions { decimate }).unwrap()
    };
    assert!(
        run.shifts[0].end_s.is_none(),
        "the run stops inside the shift"
    );
    let gb = cfg.model.powertrain.gearbox.clone().unwrap();
    let shift_pt = cfg
        .model
        .powertrain
        .in_state(GearState::Shifting { from: 2, to: 3 })
        .unwrap();
    cfg.model = Model::new(shift_pt).unwrap();
    let (t0, tp, ip) = (0.6, gb.torque_phase_s, gb.inertia_phase_s);
    cfg.scenario.clutch_capacity = vec![
        Some(PiecewiseLinear::new(vec![
            (0.0, gb.capacity_nm),
            (t0, gb.capacity_nm),
            (t0 + tp, 0.0),
        ])),
        Some(PiecewiseLinear::new(vec![
            (0.0, 0.0),
            (t0, 0.0),
            (t0 + tp, gb.shift_capacity_nm),
            (t0 + tp + ip, gb.capacity_nm),
        ])),
    ];
    cfg.scenario.shifts.clear();
    let settings = reference::ReferenceSettings::default();
    let refr = reference::run(&cfg, &settings).expect("reference run");
    let p = &cfg.model.powertrain;
    let coords = ["turbine", "input_hub", "sun", "vehicle"].map(|c| p.coordinate_index(c).unwrap());
    let c = reference::compare(
        &reference::RunView::of_sim(&run),
        &reference::RunView::of_reference(&refr),
        &coords,
    );
    // The stepper's own accuracy on these coordinates, on the paper's run:
    // the sun, a light gear between two stiff elements, rings at 3.6 kHz
    // after every impact, where the trapezoidal rule's phase error is largest.
    let base = load("hil-configs/paper/baseline.toml", &[]);
    let base_c = {
        let refr = reference::run(&base, &settings).expect("reference run");
        let decimate = reference::decimation_for(base.solver.step_s, settings.sample_dt_s);
        let run = sim::run(&base, SimOptions { decimate }).unwrap();
        reference::compare(
            &reference::RunView::of_sim(&run),
            &reference::RunView::of_reference(&refr),
            &coords,
        )
    };
    reference::print_transitions(&run.clutch_transitions, &refr.clutch_transitions);
    eprintln!(
        "events {} / {} equal {}, max event dt {:.3} µs, max dv/v {:.2e}, speed errors {:?} rad/s",
        run.events.len(),
        refr.events.len(),
        c.counts_equal,
        c.max_event_dt_s * 1e6,
        c.max_velocity_rel_err,
        c.max_speed_err_rad_s
    );
    eprintln!(
        "the baseline's speed errors on the same coordinates {:?} rad/s",
        base_c.max_speed_err_rad_s
    );
    reference::assert_transitions(&run.clutch_transitions, &refr.clutch_transitions, 2e-6, 0.5);
    assert!(c.counts_equal, "{c:?}");
    assert!(c.max_event_dt_s < 10e-6, "{c:?}");
    assert!(c.max_velocity_rel_err < 0.0025, "{c:?}");
    // Measured: the break-away within 0.01 µs and the lock-up within 0.6 µs
    // of the reference; the four clunks equal, within 2.2 µs; speed errors
    // 4.4e-4, 9.6e-3, 0.25 and 2.2e-6 rad/s (turbine, input hub, sun,
    // vehicle), below the baseline's own 6.3e-4, 2.6e-2, 0.51 and 3.8e-6.
    for (k, (&e, &b)) in c
        .max_speed_err_rad_s
        .iter()
        .zip(&base_c.max_speed_err_rad_s)
        .enumerate()
    {
        assert!(
            e <= 1.5 * b,
            "coordinate {}: {e} against the baseline's {b}",
            coords[k]
        );
    }
}

/// Collects the node's clunk events.
#[derive(Default)]
struct Events(Vec<driveline_hil::plant::clunk::ClunkEvent>);
impl driveline_hil::node::NodeSink for Events {
    fn send(&mut self, _: driveline_hil::can::CanFrame) {}
    fn clunk(&mut self, n: driveline_hil::plant::clunk::ClunkNotice) {
        if let driveline_hil::plant::clunk::ClunkNotice::Closed(ev) = n {
            self.0.push(ev);
        }
    }
}

/// The gear request over CAN (`TCU_GearCmd` of our own interface, the
/// `gear_request` command): the node stays in its initial gear until the
/// first frame, shifts when the request changes, and the shift's clunks are
/// the shift's on CAN's manoeuvre code as offline.
#[test]
fn the_gear_request_from_can_shifts_the_node() {
    use driveline_hil::can::map::CompiledMap;
    use driveline_hil::plant::manoeuvre::ManoeuvreKind;
    use driveline_hil::quantity::Command;
    use driveline_hil::tools::tcu::scenario_stand_in;

    let cfg = load("hil-configs/vehicle/upshift-2-3.toml", &[]);
    let map = || CompiledMap::for_config(&cfg).unwrap().map;
    assert!(map().receives(Command::GearRequest));
    let mut core = driveline_hil::node::NodeCore::new(&cfg, map()).unwrap();
    // The scenario's controller: its throttle, and 3rd from 0.6 s.
    let mut tcu = scenario_stand_in(&cfg, map());
    let mut sink = Events::default();
    let mut gears = Vec::new();
    for k in 0..1600u64 {
        tcu.frames_at(k as f64 * 1e-3, &mut |f| {
            core.receive(&f, &mut sink);
        });
        core.run_frame(true, &mut sink);
        let d = core.drivetrain();
        gears.push((d.gear(), d.requested_gear(), d.shift()));
    }
    assert!(gears[..600].iter().all(|g| g.0 == 2 && g.2.is_none()));
    // The request of the frame at 0.6 s acts in that frame.
    let start = gears.iter().find_map(|g| g.2).expect("a shift").start_s;
    assert!((start - 0.6).abs() < 1.5e-3, "{start}");
    let last = gears.last().unwrap();
    assert_eq!((last.0, last.1, last.2), (3, 3, None));
    // As offline: the shift's torque reversal clunks, and its events are the shift's.
    let shift_events: Vec<_> = sink
        .0
        .iter()
        .filter(|e| e.manoeuvre.kind == ManoeuvreKind::Shift)
        .collect();
    assert!(!shift_events.is_empty(), "{:?}", sink.0);
    assert!(shift_events.iter().all(|e| e.t_s >= start && e.t_s < 1.1));
}

/// A gear the gearbox lacks, asked for over CAN, is refused and counted
/// once while it is held; the node stays in its gear and takes the next
/// request it knows.
#[test]
fn a_request_for_a_gear_the_gearbox_lacks_is_refused_and_counted() {
    use driveline_hil::can::map::CompiledMap;
    use driveline_hil::tools::tcu::scenario_stand_in;

    let cfg = load("hil-configs/vehicle/upshift-2-3.toml", &[]);
    let map = || CompiledMap::for_config(&cfg).unwrap().map;
    let mut core = driveline_hil::node::NodeCore::new(&cfg, map()).unwrap();
    // 7th (of six) from 0.2 s, held, then 3rd from 0.6 s.
    let mut tcu = scenario_stand_in(&cfg, map()).with_gears(vec![(0.2, 7), (0.6, 3)]);
    let mut sink = Events::default();
    let mut at_half = None;
    for k in 0..1200u64 {
        tcu.frames_at(k as f64 * 1e-3, &mut |f| {
            core.receive(&f, &mut sink);
        });
        core.run_frame(true, &mut sink);
        if k == 500 {
            at_half = Some((
                core.drivetrain().gear(),
                core.counters().gear_requests_refused,
            ));
        }
    }
    assert_eq!(at_half, Some((2, 1)), "7th refused once, still in 2nd");
    assert_eq!(core.drivetrain().gear(), 3);
    assert_eq!(core.counters().gear_requests_refused, 1);
}

/// Issue 15 item 9: the study beyond the paper runs as a user runs it
/// (`driveline study hil-configs/beyond-paper --out DIR`), and shows what
/// `docs/vehicle.md` says it shows.
#[test]
fn the_study_beyond_the_paper_runs_and_shows_what_the_docs_say() {
    use driveline_hil::offline::study::run_study;
    use driveline_hil::plant::manoeuvre::ManoeuvreKind;
    let out = tempfile::tempdir().unwrap();
    let rows = run_study(
        &path("hil-configs/beyond-paper"),
        out.path(),
        SimOptions::default(),
    )
    .unwrap();
    let row = |name: &str| {
        &rows
            .iter()
            .find(|r| r.scenario == name)
            .unwrap_or_else(|| panic!("no {name}"))
            .result
    };
    assert_eq!(rows.len(), 14);
    let md = std::fs::read_to_string(out.path().join("study.md")).unwrap();
    for r in &rows {
        assert!(md.contains(&format!("| {} |", r.scenario)), "{md}");
        assert!(out.path().join(&r.scenario).join("speeds.png").exists());
    }
    // The open converter takes the tip-out's clunks out; locked, it clunks.
    assert_eq!(row("converter-open").events.len(), 0);
    assert!(row("converter-locked").events.len() >= 5);
    // Every shift clunks, and those clunks are the shift's.
    for name in [
        "upshift-2-3",
        "upshift-2-3-intervention",
        "downshift-3-2",
        "downshift-3-2-intervention",
    ] {
        let r = row(name);
        let shift = r
            .events
            .iter()
            .filter(|e| e.manoeuvre.kind == ManoeuvreKind::Shift)
            .count();
        assert!(shift > 0, "{name}");
        assert_eq!(r.shifts.len(), 1, "{name}");
    }
    // The intervention alone, with the on-coming capacity unchanged, makes
    // the upshift's lock-up harsher (docs/vehicle.md, "Gearbox and shifts").
    assert!(
        row("upshift-2-3-intervention").max_impact_velocity_m_s()
            > row("upshift-2-3").max_impact_velocity_m_s()
    );
    // The tip-in from overrun crosses the lash at every rate.
    for rate in [300, 1000, 3000] {
        let r = row(&format!("overrun-tip-in-{rate}"));
        let tip_in = r
            .events
            .iter()
            .filter(|e| e.manoeuvre.kind == ManoeuvreKind::TipIn)
            .count();
        assert!(tip_in > 0, "{rate}");
    }
    // Mesh excitation (docs/vehicle.md, "Static transmission error"): the
    // error puts its orders into the speeds, a hundredfold over what the
    // impacts alone put there; contact damping takes the rebounds out, not
    // the orders; the second harmonic on the output shaft's mode keeps the
    // transmission's teeth rattling through the tip-out.
    let order = |name: &str, mesh: &str, k: usize| {
        row(name)
            .mesh_orders
            .iter()
            .find(|o| o.mesh == mesh)
            .unwrap_or_else(|| panic!("{name}: no {mesh}"))
            .driven_speed_rpm[k]
    };
    let raw = |name: &str| row(name).raw_impacts.iter().sum::<u64>();
    assert!(
        order("mesh-excitation", "transmission", 0)
            > 50.0 * order("mesh-excitation-off", "transmission", 0)
    );
    assert!(
        order("mesh-excitation", "final_drive", 1)
            > 5.0 * order("mesh-excitation-off", "final_drive", 1)
    );
    let damped = order("mesh-excitation-contact-damping", "transmission", 0);
    assert!((damped / order("mesh-excitation", "transmission", 0) - 1.0).abs() < 0.01);
    assert!(2 * raw("mesh-excitation-contact-damping") < raw("mesh-excitation"));
    assert!(
        row("mesh-excitation-rattle").raw_impacts[0] > 2 * row("mesh-excitation").raw_impacts[0]
    );
    assert_eq!(
        row("mesh-excitation").events.len(),
        row("mesh-excitation-off").events.len()
    );
}

/// The node through a shift allocates nothing: before the request the
/// controller sends gear 0 (no request) every 10 ms, then 3rd; the shift
/// moves the state between steppers inside the frame loop.
#[test]
fn the_node_allocates_nothing_through_a_gear_request_and_its_shift() {
    use driveline_hil::can::map::CompiledMap;
    use driveline_hil::tools::tcu::scenario_stand_in;

    let cfg = load("hil-configs/vehicle/converter-upshift.toml", &[]);
    let map = || CompiledMap::for_config(&cfg).unwrap().map;
    let mut core = driveline_hil::node::NodeCore::new(&cfg, map()).unwrap();
    let mut tcu = scenario_stand_in(&cfg, map());
    let mut sink = Events(Vec::with_capacity(1024));
    let mut frames = Vec::with_capacity(16);
    let mut allocations = 0;
    for k in 0..1200u64 {
        frames.clear();
        tcu.frames_at(k as f64 * 1e-3, &mut |f| frames.push(f));
        let ((), n) = counting_alloc::allocations_in(|| {
            for f in &frames {
                core.receive(f, &mut sink);
            }
            core.run_frame(true, &mut sink);
        });
        allocations += n;
    }
    assert_eq!(core.drivetrain().gear(), 3, "the shift happened");
    assert!(!sink.0.is_empty(), "through the shift's clunks");
    assert_eq!(
        allocations, 0,
        "{allocations} allocations in the frame loop"
    );
}

/// A shift's stepper that has been used before (2→3, 3→2, then 2→3 again)
/// gives the same run as a fresh one from the same state: nothing of its
/// last use (the on-coming clutch's capacity, a slip-damping history) leaks.
#[test]
fn a_shift_made_again_is_the_same_as_the_first() {
    let cfg = load("hil-configs/vehicle/upshift-2-3.toml", &[]);
    let torque = 100.0;
    let run_shift = |dt: &mut Drivetrain| -> Vec<f64> {
        dt.request_gear(3, TorqueIntervention::NONE).unwrap();
        let mut w = Vec::new();
        for _ in 0..50_000 {
            dt.step(torque);
            w.push(dt.omega(0));
        }
        assert_eq!(
            dt.gear(),
            3,
            "{:?} {:?}",
            dt.shift(),
            (0..dt.clutch_count())
                .map(|i| (dt.clutch_state(i), dt.clutch_capacity_nm(i)))
                .collect::<Vec<_>>()
        );
        w
    };
    // The state to start both shifts from: 2nd, at 100 N·m, settled a little.
    let mut used = Drivetrain::new(&cfg.model, cfg.solver).unwrap();
    let (th, w) = cfg
        .model
        .steady_state(torque, cfg.initial_engine_speed_rad_s)
        .unwrap();
    used.set_state(&th, &w, torque, 0).unwrap();
    let first = run_shift(&mut used);
    used.request_gear(2, TorqueIntervention::NONE).unwrap();
    for _ in 0..60_000 {
        used.step(torque);
    }
    assert_eq!(used.gear(), 2);
    let n = cfg.model.dof();
    let (mut th2, mut w2) = (vec![0.0; n], vec![0.0; n]);
    used.stepper().state_into(&mut th2, &mut w2);
    let step = used.step_index();
    used.set_state(&th2, &w2, torque, step).unwrap();
    let again = run_shift(&mut used);
    let mut fresh = Drivetrain::new(&cfg.model, cfg.solver).unwrap();
    fresh.set_state(&th2, &w2, torque, step).unwrap();
    let new = run_shift(&mut fresh);
    assert_eq!(again, new, "a reused shift stepper leaks its last use");
    // And the first shift is a real one (the engine pulled down to 3rd).
    assert!(
        first.last().unwrap() < &(0.8 * w[0]),
        "{}",
        first.last().unwrap()
    );
}
