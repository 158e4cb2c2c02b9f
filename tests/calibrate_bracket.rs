//! A calibration's final bracket keeps its contract with k-section rounds
//! of `batch::capacity()` probes (the last one possibly of
//! `batch::half_capacity()`): the low end within the limit, the high end
//! beyond it, the relative width within the tolerance, the first crossing
//! kept (conservative), and no more rounds than k-fold narrowing needs.

use driveline_hil::config::{self, Override};
use driveline_hil::offline::calibrate::bisect::{self, CalibrateSpec, Calibration};
use driveline_hil::offline::calibrate::sweep;
use driveline_hil::offline::sim::batch;

fn check_contract(spec: &CalibrateSpec, c: &Calibration) {
    let (b, a) = (&c.below, &c.above);
    assert!(b.within && b.impacts <= spec.max_impacts, "{b:?}");
    assert!(!a.within, "{a:?}");
    if spec.max_severity_j.is_none() {
        assert!(a.impacts > spec.max_impacts, "{a:?}");
    }
    assert!(b.value < a.value);
    assert!(
        (a.value - b.value) <= spec.rel_tol * b.value.abs(),
        "{} .. {} wider than {}",
        b.value,
        a.value,
        spec.rel_tol
    );
    assert_eq!(c.relative_width, (a.value - b.value) / b.value.abs());

    // Every round probes as many values as a batch keeps busy, the last one
    // possibly the half batches' worth (when that closes the bracket).
    let per_round = batch::capacity();
    let evidence_rounds = usize::from(c.evidence.is_some());
    let k_rounds = c.rounds - 1 - evidence_rounds;
    if k_rounds > 0 {
        let last = c.bisection.len() - (k_rounds - 1) * per_round;
        assert!(
            last == per_round || last == batch::half_capacity(),
            "{} probes in {k_rounds} rounds",
            c.bisection.len()
        );
    } else {
        assert!(c.bisection.is_empty());
    }
    assert_eq!(
        c.runs,
        spec.scan_points + c.bisection.len() + 2 * evidence_rounds
    );

    // Conservative: every value tried at or below the result stays within the
    // limit (the scan up to its first crossing, and every round's probes
    // before its first one beyond the limit).
    for p in c.scan.iter().chain(&c.bisection) {
        if p.value <= b.value {
            assert!(p.within, "{p:?} is at or below the result {b:?}");
        }
    }
    let first_fail = c.scan.iter().position(|p| !p.within).unwrap();
    let (s_lo, s_hi) = (c.scan[first_fail - 1].value, c.scan[first_fail].value);
    assert!(
        s_lo <= b.value && a.value <= s_hi,
        "inside the scan's first crossing"
    );

    // Each round narrows the bracket k-fold (k − 1 probes), so the rounds
    // are at most those that take the scan's bracket to the tolerance.
    let k = (per_round + 1) as f64;
    let need = ((s_hi - s_lo) / (spec.rel_tol * s_lo)).ln() / k.ln();
    assert!(
        k_rounds as f64 <= need.ceil().max(0.0),
        "{k_rounds} rounds, {need} needed"
    );
}

#[test]
fn the_bracket_meets_its_contract_with_a_batch_per_round() {
    for rel_tol in [0.05, 0.01] {
        let mut spec = CalibrateSpec::new(bisect::DEFAULT_PARAM, 200.0, 20000.0, 10);
        spec.rel_tol = rel_tol;
        let c = bisect::calibrate(None, &[], &spec).unwrap();
        check_contract(&spec, &c);

        // The evidence is the two ends again with the sweep's trace: the same counts.
        let ev = c.evidence.as_ref().expect("asked for by default");
        for (r, p) in [(&ev.0, &c.below), (&ev.1, &c.above)] {
            assert_eq!(r.events.len() as u32, p.impacts);
            assert!(r.trace.as_ref().is_some_and(|t| !t.is_empty()));
            let cfg = config::load_embedded(&[Override {
                name: spec.param.clone(),
                value: driveline_hil::offline::calibrate::grid::format_value(p.value),
            }])
            .unwrap();
            let want = sweep::run_config(&cfg).unwrap();
            assert_eq!(r.trace.as_ref().unwrap().len(), want.trace.unwrap().len());
        }

        // Without the evidence: the same bracket, one batch fewer.
        spec.evidence = false;
        let d = bisect::calibrate(None, &[], &spec).unwrap();
        check_contract(&spec, &d);
        assert!(d.evidence.is_none());
        assert_eq!(
            (d.below.value, d.above.value),
            (c.below.value, c.above.value)
        );
        assert_eq!(d.rounds + 1, c.rounds);
        assert_eq!(d.runs + 2, c.runs);
    }
}

#[test]
fn a_severity_limit_on_a_short_scenario_meets_the_contract() {
    let mut spec = CalibrateSpec::new(bisect::DEFAULT_PARAM, 300.0, 20000.0, 1000);
    spec.max_severity_j = Some(0.03);
    spec.rel_tol = 0.02;
    spec.evidence = false;
    let short = [Override {
        name: "scenario.duration_s".into(),
        value: "1.0".into(),
    }];
    let c = bisect::calibrate(None, &short, &spec).unwrap();
    check_contract(&spec, &c);
    assert!(c.below.max_severity_j <= 0.03 && c.above.max_severity_j > 0.03);
}
