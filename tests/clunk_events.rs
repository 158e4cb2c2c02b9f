//! Clunk classification on constructed trajectories: a free-flying gear pair
//! whose impacts have exact times, and synthetic impact streams for the merging rules.

use driveline_hil::plant::clunk::{ClunkDetector, ClunkEvent, ClunkNotice, ClunkSettings, Sided};
use driveline_hil::plant::model::{Coordinate, Mesh, Model, Powertrain};
use driveline_hil::plant::solver::{
    Contact, RawImpact, Scheme, SolverSettings, StepReport, Stepper,
};

const LASH: f64 = 0.002;

/// Two gears and one mesh, nothing else: between contacts the teeth fly freely.
fn gear_pair() -> Model {
    Model::new(Powertrain {
        coordinates: vec![
            Coordinate {
                name: "pinion".into(),
                inertia_kg_m2: 0.004,
            },
            Coordinate {
                name: "wheel".into(),
                inertia_kg_m2: 0.12,
            },
        ],
        shafts: vec![],
        meshes: vec![Mesh {
            name: "mesh".into(),
            driving: 0,
            driven: 1,
            r_driving_m: 0.05,
            r_driven_m: 0.17,
            stiffness_n_per_m: 5e8,
            lash_m: LASH,
            contact_damping_n_s_per_m: 0.0,
            transmission_error: None,
        }],
        clutches: vec![],
        converters: vec![],
        damping_ratios: vec![0.0],
        engine_coordinate: 0,
        harmonics: vec![],
        road_load_coordinate: 1,
        road_load_nm: 0.0,
        loads: Default::default(),
        gearbox: None,
        gear_state: None,
    })
    .unwrap()
}

/// Runs the pair from the centre of the lash with pinion speed `w0` (wheel still), for `t_end`.
fn fly(
    scheme: Scheme,
    w0: f64,
    t_end: f64,
    settings: ClunkSettings,
) -> (Vec<RawImpact>, Vec<ClunkEvent>) {
    let model = gear_pair();
    let h = 1e-5;
    let mut st = Stepper::new(
        &model,
        SolverSettings {
            scheme,
            step_s: h,
            ..Default::default()
        },
    )
    .unwrap();
    st.set_state(&[0.0, 0.0], &[w0, 0.0], 0.0, 0).unwrap();
    let mut det = ClunkDetector::new(&model, settings);
    let (mut raw, mut events) = (Vec::new(), Vec::new());
    for _ in 0..(t_end / h) as usize {
        let rep = st.step(0.0);
        raw.extend(rep.impacts.iter().flatten().copied());
        det.process(&rep, st.time_s(), |n| {
            if let ClunkNotice::Closed(e) = n {
                events.push(e)
            }
        });
    }
    det.finish(|n| {
        if let ClunkNotice::Closed(e) = n {
            events.push(e)
        }
    });
    (raw, events)
}

#[test]
fn first_impact_time_and_velocity_are_exact_for_free_flight() {
    for scheme in Scheme::ALL {
        for &w0 in &[3.0, -3.0, 0.77] {
            let v = 0.05 * w0;
            let (raw, _) = fly(scheme, w0, 0.05, ClunkSettings::default());
            let first = raw.first().expect("an impact");
            let t_exact = 0.5 * LASH / v.abs();
            assert!(
                (first.t_s - t_exact).abs() < 1e-8,
                "{scheme:?} w0 {w0}: t {} vs {t_exact}",
                first.t_s
            );
            assert!(
                (first.velocity_m_s - v.abs()).abs() < 1e-3 * v.abs(),
                "{scheme:?} {}",
                first.velocity_m_s
            );
            let flank = if v > 0.0 {
                Contact::Drive
            } else {
                Contact::Coast
            };
            assert_eq!(first.flank, flank);
            // Starting inside the lash counts as having left the drive flank.
            assert_eq!(first.left, Contact::Drive);
        }
    }
}

#[test]
fn an_elastic_rebound_crosses_the_lash_and_hits_the_opposite_flank() {
    // No damping and no load: the teeth bounce between the flanks, each impact double-sided after the first.
    let (raw, events) = fly(Scheme::Trapezoidal, 3.0, 0.1, ClunkSettings::default());
    assert!(raw.len() >= 6, "{} impacts", raw.len());
    for pair in raw.windows(2) {
        assert_ne!(pair[0].flank, pair[1].flank, "flanks must alternate");
        assert_eq!(pair[1].left, pair[0].flank);
        // Energy conserved: the same speed every time (trapezoidal has no numerical damping).
        assert!((pair[1].velocity_m_s - pair[0].velocity_m_s).abs() < 0.02 * pair[0].velocity_m_s);
    }
    // Flight time between impacts is lash / v (plus the short contact).
    let gap = raw[2].t_s - raw[1].t_s;
    let flight = LASH / 0.15;
    assert!(
        gap > flight && gap < flight * 1.2,
        "gap {gap} vs flight {flight}"
    );
    // 27 ms between impacts on the same flank: beyond the 20 ms window, so each is an event.
    assert_eq!(events.len(), raw.len());
    assert!(events.iter().skip(1).all(|e| e.sided == Sided::Double));
    // A 30 ms window merges them per flank into two events.
    let (_, events) = fly(
        Scheme::Trapezoidal,
        3.0,
        0.1,
        ClunkSettings {
            merge_window_s: 0.03,
            ..Default::default()
        },
    );
    assert_eq!(events.len(), 2);
    assert_eq!(events[0].flank, Contact::Drive);
    assert_eq!(events[0].sided, Sided::Single);
    assert_eq!(events[1].flank, Contact::Coast);
    assert_eq!(events[1].sided, Sided::Double);
    assert_eq!(
        events
            .iter()
            .map(|e| e.rebounds as usize + 1)
            .sum::<usize>(),
        raw.len()
    );
    // Severity: ½ m_red v².
    let m_red = 1.0 / (0.05f64.powi(2) / 0.004 + 0.17f64.powi(2) / 0.12);
    let e = &events[0];
    assert!((e.severity_j - 0.5 * m_red * e.impact_velocity_m_s.powi(2)).abs() < 1e-12);
}

fn impact(t_s: f64, flank: Contact, left: Contact, v: f64) -> StepReport {
    let mut r = StepReport {
        switched: true,
        ..StepReport::default()
    };
    r.impacts[0] = Some(RawImpact {
        mesh: 0,
        t_s,
        flank,
        left,
        velocity_m_s: v,
    });
    r
}

#[test]
fn bursts_merge_slow_impacts_drop_and_events_close_after_the_window() {
    let model = gear_pair();
    let mut det = ClunkDetector::new(&model, ClunkSettings::default());
    let mut log = Vec::new();
    let mut feed =
        |det: &mut ClunkDetector, r: StepReport, t: f64| det.process(&r, t, |n| log.push(n));
    use Contact::{Coast, Drive};
    // A double-sided clunk on the coast flank with three rebounds 0.3 ms apart.
    feed(&mut det, impact(0.100, Coast, Drive, 0.2), 0.100);
    for k in 1..=3 {
        let t = 0.100 + 3e-4 * k as f64;
        feed(&mut det, impact(t, Coast, Coast, 0.05), t);
    }
    // Too slow to be a clunk: dropped, but counted raw.
    feed(&mut det, impact(0.105, Drive, Coast, 0.001), 0.105);
    // Window passes: the event closes.
    feed(&mut det, StepReport::default(), 0.13);
    // A single-sided clunk later.
    feed(&mut det, impact(0.2, Coast, Coast, 0.08), 0.2);
    det.finish(|n| log.push(n));
    let opened: Vec<_> = log
        .iter()
        .filter(|n| matches!(n, ClunkNotice::Opened(_)))
        .collect();
    let closed: Vec<ClunkEvent> = log
        .iter()
        .filter_map(|n| {
            if let ClunkNotice::Closed(e) = n {
                Some(*e)
            } else {
                None
            }
        })
        .collect();
    assert_eq!(opened.len(), 2);
    assert_eq!(closed.len(), 2);
    assert_eq!(closed[0].rebounds, 3);
    assert_eq!(closed[0].sided, Sided::Double);
    assert_eq!(closed[0].impact_velocity_m_s, 0.2);
    assert!((closed[0].last_impact_t_s - 0.1009).abs() < 1e-12);
    assert_eq!(closed[1].sided, Sided::Single);
    assert_eq!(closed[1].rebounds, 0);
    assert_eq!((closed[0].index, closed[1].index), (0, 1));
    assert_eq!(det.raw_impacts(), &[6]);
    // The close of the first came before the second opened.
    let pos_close = log
        .iter()
        .position(|n| matches!(n, ClunkNotice::Closed(_)))
        .unwrap();
    let pos_open2 = log
        .iter()
        .rposition(|n| matches!(n, ClunkNotice::Opened(_)))
        .unwrap();
    assert!(pos_close < pos_open2);
}

/// Contact damping (a Kelvin–Voigt contact) gives the classic coefficient of
/// restitution `e = exp(−ζπ/√(1−ζ²))`, `ζ = c / (2√(k m_red))`: the teeth leave
/// the flank at `e` times the speed they hit it with; without it the
/// trapezoidal rule returns them at the same speed.
#[test]
fn contact_damping_gives_the_kelvin_voigt_restitution() {
    let rebound = |zeta: f64| -> (f64, f64, f64) {
        let mut model = gear_pair();
        let me = model.powertrain.meshes[0].clone();
        let m_red = me.reduced_mass_kg(&model.powertrain.coordinates);
        let c = 2.0 * zeta * (me.stiffness_n_per_m * m_red).sqrt();
        model.powertrain.meshes[0].contact_damping_n_s_per_m = c;
        let model = Model::new(model.powertrain).unwrap();
        let h = 1e-6;
        let mut st = Stepper::new(
            &model,
            SolverSettings {
                scheme: Scheme::Trapezoidal,
                step_s: h,
                ..Default::default()
            },
        )
        .unwrap();
        // Pinion at 2 rad/s from the lash's centre: 0.1 m/s towards the drive flank.
        st.set_state(&[0.0, 0.0], &[2.0, 0.0], 0.0, 0).unwrap();
        let v_in = st.v_rel_m_s(0);
        let mut touched = false;
        for _ in 0..20_000 {
            st.step(0.0);
            if st.contact()[0] == Contact::Drive {
                touched = true;
            } else if touched {
                // Flying freely again: the relative speed is constant now.
                st.step(0.0);
                return (v_in, st.v_rel_m_s(0), zeta);
            }
        }
        panic!("no rebound within 20 ms");
    };
    // The contact's own frequency √(k/m_red), for the error bound below.
    let me = gear_pair().powertrain.meshes[0].clone();
    let w_c =
        (me.stiffness_n_per_m / me.reduced_mass_kg(&gear_pair().powertrain.coordinates)).sqrt();
    for zeta in [0.0, 0.05, 0.1, 0.3] {
        let (v_in, v_out, z) = rebound(zeta);
        let e = (-z * std::f64::consts::PI / (1.0 - z * z).sqrt()).exp();
        let got = -v_out / v_in;
        // The damping force `c v` drops to zero at separation, inside a step:
        // an error of order `2ζ ω_c h` of the rebound (the spring's force is
        // continuous there and costs only the scheme's second order).
        let bound = 1e-3 + 2.0 * zeta * w_c * 1e-6;
        assert!(
            (got - e).abs() < bound * e,
            "ζ = {zeta}: restitution {got}, Kelvin–Voigt {e}"
        );
    }
}
