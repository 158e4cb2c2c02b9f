//! Runs stepped together in SIMD lanes (`sim::batch::run_in_lanes`) against the same
//! runs alone (`sim::run`): every lane performs the single fused step's
//! operations in its order, so events, raw re-entries, solver counts, the
//! shuffle and the trace must be equal bit for bit, not within a tolerance.
//! Compared through `Debug`, which prints every `f64` so that it reads back
//! to the same bits.
//!
//! On a CPU without AVX2 and FMA no config is lane-ready: the batch then
//! runs each config alone and the test says so.

use std::path::Path;

use driveline_hil::config::{self, Override, RunConfig};
use driveline_hil::offline::sim::{self, batch, SimOptions, SimResult};

fn load(path: &str, sets: &[(&str, String)]) -> RunConfig {
    let o: Vec<Override> = sets
        .iter()
        .map(|(n, v)| Override {
            name: (*n).into(),
            value: v.clone(),
        })
        .collect();
    config::load(Path::new(path), &o).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// Everything of a result but the wall-clock times.
fn fingerprint(r: &SimResult) -> String {
    format!(
        "{} {:?} {:?} {:?} {:?} {:?} {:?} {:?}",
        r.name,
        r.events,
        r.raw_impacts,
        r.counts,
        r.simulated_time_s.to_bits(),
        r.shuffle_peak_to_peak_rad_s.to_bits(),
        r.manoeuvres,
        r.trace
    )
}

fn check(cfgs: &[RunConfig], opts: SimOptions) -> usize {
    let together = batch::run_in_lanes(cfgs, opts);
    // The call the sweeps go through gives the same.
    let many = sim::run_many(cfgs, opts);
    assert_eq!(many.len(), cfgs.len());
    let mut events = 0;
    for ((cfg, got), via_many) in cfgs.iter().zip(&together).zip(&many) {
        let alone = sim::run(cfg, opts).expect("runs alone");
        let got = got.as_ref().expect("runs in the batch");
        assert!(
            fingerprint(got) == fingerprint(&alone),
            "{}: the batched run differs from the run alone\n batched: {} events {:?}\n alone:   {} events {:?}",
            cfg.name,
            got.events.len(),
            got.counts,
            alone.events.len(),
            alone.counts
        );
        let via_many = via_many.as_ref().expect("runs through run_many");
        assert!(
            fingerprint(via_many) == fingerprint(&alone),
            "{}: run_many differs from the run alone",
            cfg.name
        );
        events += alone.events.len();
    }
    events
}

#[test]
fn a_tip_in_rate_sweep_in_lanes_is_each_run_alone_bit_for_bit() {
    let cfgs: Vec<RunConfig> = (0..19)
        .map(|i| {
            let rate = 500.0 + 350.0 * i as f64;
            load(
                "hil-configs/paper/baseline.toml",
                &[("scenario.tip.rise_rate_nm_per_s", format!("{rate}"))],
            )
        })
        .collect();
    if !cfgs.iter().any(batch::lane_ready) {
        println!("SKIPPED: no AVX2 + FMA here, so no config steps in lanes");
        return;
    }
    // 19 points: two full batches and a filled-up one of three.
    let opts = SimOptions { decimate: 100 };
    let events = check(&cfgs, opts);
    // And one batch called directly, so that a batch that fell back to runs
    // alone could not pass unseen.
    let eight: Vec<&RunConfig> = cfgs[..batch::LANES].iter().collect();
    let direct = batch::run_batch::<{ batch::LANES }>(&eight, opts)
        .expect("eight tip-in rates of the baseline step together");
    for (cfg, got) in eight.iter().zip(&direct) {
        let alone = sim::run(cfg, opts).expect("runs alone");
        assert!(fingerprint(got.as_ref().expect("runs")) == fingerprint(&alone));
    }
    // And a half batch, which `plan` makes of a small or last batch.
    let four: Vec<&RunConfig> = cfgs[8..8 + batch::HALF_LANES].iter().collect();
    let direct = batch::run_batch::<{ batch::HALF_LANES }>(&four, opts)
        .expect("four tip-in rates of the baseline step together");
    for (cfg, got) in four.iter().zip(&direct) {
        let alone = sim::run(cfg, opts).expect("runs alone");
        assert!(fingerprint(got.as_ref().expect("runs")) == fingerprint(&alone));
    }
    assert!(events > 19, "the sweep should clunk: {events} events");
}

#[test]
fn batches_are_full_unless_a_thread_would_wait() {
    let sizes = |groups: &[usize], others: usize, threads: usize| -> Vec<usize> {
        let mut next = 0;
        let groups: Vec<Vec<usize>> = groups
            .iter()
            .map(|&n| {
                next += n;
                (next - n..next).collect()
            })
            .collect();
        let batches = batch::plan(&groups, others, threads);
        // Every config in exactly one batch, in its group's order.
        let flat: Vec<usize> = batches.iter().flatten().copied().collect();
        assert_eq!(flat, (0..next).collect::<Vec<_>>());
        batches.iter().map(Vec::len).collect()
    };
    assert_eq!(batch::LANES, 8);
    // A sweep's chunk: full batches and a last one, halved where it is small.
    assert_eq!(sizes(&[64], 0, 2), [8; 8]);
    assert_eq!(sizes(&[36], 0, 2), [8, 8, 8, 8, 4]);
    assert_eq!(sizes(&[19], 0, 2), [8, 8, 3]);
    // A calibration round: fewer batches than threads are halved.
    assert_eq!(sizes(&[8], 0, 2), [4, 4]);
    assert_eq!(sizes(&[12], 0, 2), [8, 4]);
    assert_eq!(sizes(&[16], 0, 2), [8, 8]);
    assert_eq!(sizes(&[5], 0, 2), [4, 1]);
    assert_eq!(sizes(&[8], 0, 4), [4, 4]);
    assert_eq!(sizes(&[16], 0, 4), [4, 4, 4, 4]);
    assert_eq!(sizes(&[8], 0, 1), [8]);
    // Jobs beside the batches (configs that run alone) count as busy threads.
    assert_eq!(sizes(&[8], 1, 2), [8]);
    assert_eq!(sizes(&[8, 3], 0, 3), [4, 4, 3]);
    assert_eq!(sizes(&[], 0, 2), Vec::<usize>::new());
}

#[test]
fn different_models_share_a_batch_and_stay_each_run_alone() {
    // Lash, damping, harmonics and stiffness differ lane by lane; the paper's
    // variants and a rattling mesh without its excitation.
    let mut cfgs: Vec<RunConfig> = [
        "hil-configs/paper/baseline.toml",
        "hil-configs/paper/lash-x2.toml",
        "hil-configs/paper/lash-half.toml",
        "hil-configs/paper/damping-15.toml",
        "hil-configs/paper/harmonics-x2.toml",
        "hil-configs/paper/harmonics-0.toml",
        "hil-configs/paper/tip-period-x2.toml",
        "hil-configs/beyond-paper/overrun-tip-in-3000.toml",
    ]
    .iter()
    .map(|p| load(p, &[]))
    .collect();
    for rate in ["2500", "6000"] {
        cfgs.push(load(
            "hil-configs/paper/baseline.toml",
            &[("scenario.tip.rise_rate_nm_per_s", rate.into())],
        ));
    }
    if !cfgs.iter().any(batch::lane_ready) {
        println!("SKIPPED: no AVX2 + FMA here, so no config steps in lanes");
        return;
    }
    let opts = SimOptions { decimate: 10 };
    check(&cfgs, opts);
    // A batch must share the step count: the longer tip-in period runs longer.
    let mismatched: Vec<&RunConfig> = cfgs[..batch::LANES].iter().collect();
    assert!(batch::run_batch::<{ batch::LANES }>(&mismatched, opts).is_none());
    let eight: Vec<&RunConfig> = cfgs
        .iter()
        .filter(|c| c.scenario.duration_s == cfgs[0].scenario.duration_s)
        .take(batch::LANES)
        .collect();
    let direct = batch::run_batch::<{ batch::LANES }>(&eight, opts)
        .expect("the paper's variants of one duration step together");
    for (cfg, got) in eight.iter().zip(&direct) {
        let alone = sim::run(cfg, opts).expect("runs alone");
        assert!(
            fingerprint(got.as_ref().expect("runs")) == fingerprint(&alone),
            "{}",
            cfg.name
        );
    }
}

#[test]
fn configs_the_lanes_do_not_model_run_alone_in_the_same_call() {
    // A gearbox, clutches, a converter and a transmission error: each alone.
    let cfgs: Vec<RunConfig> = [
        "hil-configs/paper/baseline.toml",
        "hil-configs/vehicle/transmission-error.toml",
        "hil-configs/vehicle/lock-up-clutch.toml",
        "hil-configs/paper/lash-x2.toml",
    ]
    .iter()
    .map(|p| load(p, &[]))
    .collect();
    assert!(!batch::lane_ready(&cfgs[1]) && !batch::lane_ready(&cfgs[2]));
    check(&cfgs, SimOptions { decimate: 0 });
}

#[test]
fn a_road_load_shared_by_two_wheels_watches_its_coordinates_in_lanes() {
    // Its shuffle takes the road-load coordinate's own speed, not the step's
    // mean over both wheels: the batch then watches that coordinate, and
    // must still give each run alone's range bit for bit. Without the
    // scenario's braking, which the lanes do not model.
    let cfgs: Vec<RunConfig> = (0..batch::LANES)
        .map(|i| {
            let mut c = load(
                "hil-configs/vehicle/two-wheels.toml",
                &[(
                    "elements.transmission.lash_m",
                    format!("{}", 0.0008 + 0.0002 * i as f64),
                )],
            );
            c.scenario.brake = None;
            c
        })
        .collect();
    assert!(!cfgs[0].model.powertrain.loads.road_shared_with.is_empty());
    if !batch::lane_ready(&cfgs[0]) {
        println!("SKIPPED: no AVX2 + FMA here, so no config steps in lanes");
        return;
    }
    let opts = SimOptions { decimate: 0 };
    let lanes: Vec<&RunConfig> = cfgs.iter().collect();
    let direct = batch::run_batch::<{ batch::LANES }>(&lanes, opts)
        .expect("the two-wheel vehicle's lash variants step together");
    for (cfg, got) in cfgs.iter().zip(&direct) {
        let alone = sim::run(cfg, opts).expect("runs alone");
        let got = got.as_ref().expect("runs");
        assert!(alone.shuffle_peak_to_peak_rad_s > 0.0);
        assert!(fingerprint(got) == fingerprint(&alone), "{}", cfg.name);
    }
}

#[test]
fn a_lane_that_runs_away_fails_as_alone_and_leaves_the_others_be() {
    // A torque near f64's limit: the state overflows during the tip-in, at a
    // step the run alone reports; the other lanes run on as alone.
    let cfgs: Vec<RunConfig> = (0..batch::LANES)
        .map(|i| {
            let mut sets = vec![(
                "scenario.tip.rise_rate_nm_per_s",
                format!("{}", 1000.0 + 500.0 * i as f64),
            )];
            if i == 3 {
                sets = vec![("scenario.tip.peak_torque_nm", "1.7e308".to_owned())];
            }
            load("hil-configs/paper/baseline.toml", &sets)
        })
        .collect();
    if !batch::lane_ready(&cfgs[0]) {
        println!("SKIPPED: no AVX2 + FMA here, so no config steps in lanes");
        return;
    }
    let opts = SimOptions { decimate: 0 };
    let lanes: Vec<&RunConfig> = cfgs.iter().collect();
    let direct =
        batch::run_batch::<{ batch::LANES }>(&lanes, opts).expect("the lanes step together");
    for (i, (cfg, got)) in cfgs.iter().zip(&direct).enumerate() {
        match (got, sim::run(cfg, opts)) {
            (Err(got), Err(alone)) => {
                assert_eq!(i, 3, "only the run-away lane fails");
                assert_eq!(format!("{got:?}"), format!("{alone:?}"), "the same failure");
                assert!(matches!(got, sim::SimError::NonFinite { .. }), "{got}");
            }
            (Ok(got), Ok(alone)) => {
                assert_ne!(i, 3, "the run-away lane fails");
                assert!(fingerprint(got) == fingerprint(&alone), "lane {i}");
            }
            (got, alone) => panic!("lane {i}: batch {got:?}, alone {alone:?}"),
        }
    }
}
