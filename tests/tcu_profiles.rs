//! The controller stand-in's throttle profiles: the seeded random stream a
//! soak plays, and the out-of-range fault it can inject.

use driveline_hil::can::{E2eReceiver, RejectKind};
use driveline_hil::config::load_embedded;

use driveline_hil::tools::tcu::{parse_profile, random_profile, FaultPlan, TcuStandIn, Window};

#[test]
fn a_seed_names_one_random_stream() {
    let a = random_profile(7, 120.0);
    let b = random_profile(7, 120.0);
    let c = random_profile(8, 120.0);
    assert_eq!(a.points(), b.points());
    assert_ne!(a.points(), c.points());
    // ChaCha8 is value-stable: this seed's first points are the same in
    // every build. A change here breaks every recorded soak seed.
    let p = a.points();
    assert_eq!(p[0], (0.0, 0.0));
    assert_eq!(p[1], (0.6695765980986226, 0.0));
    assert_eq!(p[2], (0.8458369728278875, 77.82070960273424));
}

#[test]
fn the_random_stream_stays_in_range_crosses_the_cruise_level_and_ends_in_a_hold() {
    let length = 600.0;
    let p = random_profile(2026, length);
    let pts = p.points();
    assert!(pts.windows(2).all(|w| w[1].0 > w[0].0), "times ascend");
    assert!(pts.iter().all(|q| (0.0..=100.0).contains(&q.1)));
    let last = pts[pts.len() - 1];
    assert_eq!(last.0, length);
    // The last 2 s: one level.
    assert_eq!(p.at(length - 2.0), p.at(length));
    // Drive above and coast below the 20 % that holds cruise, again and again.
    let crossings = pts
        .windows(2)
        .filter(|w| (w[0].1 - 20.0).signum() != (w[1].1 - 20.0).signum())
        .count();
    assert!(
        crossings > 100,
        "{crossings} crossings of 20 % in {length} s"
    );
}

#[test]
fn random_profile_arguments_are_checked() {
    let cfg = load_embedded(&[]).unwrap();
    assert_eq!(
        parse_profile("random:5:30", &cfg).unwrap().points(),
        random_profile(5, 30.0).points()
    );
    for bad in [
        "random:5",
        "random:x:30",
        "random:5:-1",
        "random:5:inf",
        "random:5:0",
    ] {
        let e = parse_profile(bad, &cfg).unwrap_err().to_string();
        assert!(e.contains(bad), "{bad}: {e}");
    }
}

#[test]
fn out_of_range_requests_are_well_protected_and_rejected_by_range() {
    let cfg = load_embedded(&[]).unwrap();
    let codec = driveline_hil::can::Codec::for_config(&cfg).unwrap();
    let faults = FaultPlan {
        out_of_range: vec![Window {
            from_s: 1.0,
            to_s: 1.0,
        }],
        ..FaultPlan::default()
    };
    let thr = driveline_hil::plant::model::forcing::PiecewiseLinear::new(vec![(0.0, 40.0)]);
    let mut tcu = TcuStandIn::new(
        driveline_hil::can::map::CompiledMap::for_config(&cfg)
            .unwrap()
            .map,
        thr,
        faults,
    );
    let mut rx = E2eReceiver::new();
    let kinds: Vec<_> = [0.0, 1.0, 2.0]
        .iter()
        .map(|&t| codec.decode_throttle(&tcu.frame_at(t).unwrap(), &mut rx))
        .collect();
    assert!(kinds[0].is_ok());
    // Counter and CRC are valid: only the range test catches it.
    assert_eq!(kinds[1].unwrap_err(), RejectKind::OutOfRange);
    // The next frame is in sequence: the bad one used its counter value.
    assert_eq!(kinds[2].unwrap().throttle_req_pct, 40.0);
}
