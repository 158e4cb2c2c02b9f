//! Every clunk event says which manoeuvre it belongs to, and sweeps and
//! calibrations can count one manoeuvre only (issue 15 item 7).

use std::path::{Path, PathBuf};

use driveline_hil::config::{self, Override};
use driveline_hil::offline::calibrate::bisect::{self, CalibrateSpec};
use driveline_hil::offline::calibrate::grid::{Grid, ParamRange, Shard};
use driveline_hil::offline::calibrate::sweep;
use driveline_hil::offline::sim::{self, output, SimOptions};
use driveline_hil::plant::manoeuvre::ManoeuvreKind;
use driveline_hil::plant::solver::Contact;

fn overrun() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs/vehicle/tip-in-from-overrun.toml")
}

/// A config's manoeuvre windows as `(kind, start, end)`.
fn windows(cfg: &config::RunConfig) -> Vec<(ManoeuvreKind, f64, f64)> {
    cfg.scenario
        .manoeuvres
        .iter()
        .map(|w| (w.manoeuvre.kind, w.manoeuvre.start_s, w.end_s))
        .collect()
}

fn set(name: &str, value: &str) -> Override {
    Override {
        name: name.into(),
        value: value.into(),
    }
}

#[test]
fn the_baselines_clunks_all_belong_to_its_tip_out() {
    // The finding: the paper's tip-in never leaves the drive flank.
    let cfg = config::load_embedded(&[]).unwrap();
    assert_eq!(
        windows(&cfg),
        vec![
            (ManoeuvreKind::Steady, 0.0, 0.1),
            (ManoeuvreKind::TipIn, 0.1, 0.665),
            (ManoeuvreKind::TipOut, 0.665, 1.93),
        ]
    );
    let r = sim::run(&cfg, SimOptions { decimate: 0 }).unwrap();
    assert!(!r.events.is_empty());
    for ev in &r.events {
        assert_eq!(ev.manoeuvre.kind, ManoeuvreKind::TipOut, "{ev:?}");
        assert_eq!(ev.manoeuvre.start_s, 0.665);
        assert!(ev.t_s >= 0.665);
    }
}

#[test]
fn a_tip_in_from_overrun_clunks_across_the_lash_in_its_tip_in() {
    let cfg = config::load(&overrun(), &[]).unwrap();
    let r = sim::run(&cfg, SimOptions { decimate: 0 }).unwrap();
    let tip_in: Vec<_> = r
        .events
        .iter()
        .filter(|e| e.manoeuvre.kind == ManoeuvreKind::TipIn)
        .collect();
    // One double-sided impact per mesh, coast → drive, right after the torque crosses the drag.
    assert_eq!(tip_in.len(), 2, "{tip_in:?}");
    let mut meshes: Vec<usize> = tip_in.iter().map(|e| e.mesh).collect();
    meshes.sort();
    assert_eq!(meshes, vec![0, 1]);
    for e in &tip_in {
        assert_eq!(e.flank, Contact::Drive);
        assert_eq!(e.sided, driveline_hil::plant::clunk::Sided::Double);
        assert!(e.t_s > 0.3 && e.t_s < 0.4, "{e:?}");
    }
    // Every event lies inside the window it names.
    for e in &r.events {
        let w = r
            .manoeuvres
            .iter()
            .find(|w| w.manoeuvre == e.manoeuvre)
            .expect("the event's window exists");
        assert!(
            e.t_s >= w.manoeuvre.start_s && e.t_s < w.end_s,
            "{e:?} {w:?}"
        );
    }
    // events.csv and summary.json carry it.
    let dir = tempfile::tempdir().unwrap();
    output::write_run(dir.path(), &r, "trapezoidal", 1e-5).unwrap();
    let csv = std::fs::read_to_string(dir.path().join("events.csv")).unwrap();
    let mut lines = csv.lines();
    assert!(lines
        .next()
        .unwrap()
        .ends_with(",manoeuvre,manoeuvre_start_s"));
    assert_eq!(
        lines.filter(|l| l.ends_with(",tip-in,0.3")).count(),
        2,
        "{csv}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    let m = summary["manoeuvres"].as_array().unwrap();
    assert_eq!(m[1]["kind"], "tip-in");
    assert_eq!(m[1]["events"], 2);
    let total: u64 = m.iter().map(|w| w["events"].as_u64().unwrap()).sum();
    assert_eq!(total as usize, r.events.len());
}

#[test]
fn explicit_windows_replace_the_derived_ones_and_bad_ones_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.toml");
    let base = format!("extends = {:?}\n", overrun().display().to_string());
    std::fs::write(
        &p,
        format!(
            "{base}[[scenario.manoeuvres]]\nkind = \"tip-in\"\nstart_s = 0.35\nend_s = 0.5\n\
             [[scenario.manoeuvres]]\nkind = \"shift\"\nstart_s = 1.0\n"
        ),
    )
    .unwrap();
    let cfg = config::load(&p, &[]).unwrap();
    assert_eq!(
        windows(&cfg),
        vec![
            (ManoeuvreKind::Steady, 0.0, 0.35),
            (ManoeuvreKind::TipIn, 0.35, 0.5),
            (ManoeuvreKind::Steady, 0.5, 1.0),
            (ManoeuvreKind::Shift, 1.0, 2.0),
        ]
    );
    // The tip-in's first impact (0.364 s) now falls in the named window; the
    // tip-out's in the "shift" window the config named.
    let r = sim::run(&cfg, SimOptions { decimate: 0 }).unwrap();
    assert!(r
        .events
        .iter()
        .all(|e| e.manoeuvre.kind != ManoeuvreKind::TipOut));
    assert!(r
        .events
        .iter()
        .any(|e| e.manoeuvre.kind == ManoeuvreKind::Shift));
    for (extra, needle) in [
        (
            "[[scenario.manoeuvres]]\nkind = \"launch\"\nstart_s = 0.1\n",
            "unknown manoeuvre `launch`",
        ),
        (
            "[[scenario.manoeuvres]]\nkind = \"tip-in\"\nstart_s = 0.5\nend_s = 0.6\n\
             [[scenario.manoeuvres]]\nkind = \"tip-out\"\nstart_s = 0.55\n",
            "scenario.manoeuvres[1].start_s",
        ),
        (
            "[[scenario.manoeuvres]]\nkind = \"tip-in\"\nstart_s = 0.5\nend_s = 0.4\n",
            "is empty or outside the run",
        ),
    ] {
        std::fs::write(&p, format!("{base}{extra}")).unwrap();
        let err = config::load(&p, &[]).expect_err(extra).to_string();
        assert!(err.contains(needle), "`{needle}` not in {err}");
    }
}

#[test]
fn a_sweep_and_a_calibration_count_one_manoeuvre() {
    let g = Grid::new(vec!["scenario.tip.rise_rate_nm_per_s=500:4000:4"
        .parse::<ParamRange>()
        .unwrap()])
    .unwrap();
    let cfg = Some(overrun());
    let all = sweep::run_sweep(cfg.as_deref(), &[], &g, Shard::ALL, &|| {}).unwrap();
    let tip = sweep::run_sweep_of(
        cfg.as_deref(),
        &[],
        &g,
        Shard::ALL,
        Some(ManoeuvreKind::TipIn),
        &|| {},
    )
    .unwrap();
    assert_eq!(tip.manifest.manoeuvre.as_deref(), Some("tip-in"));
    for (a, t) in all.rows.iter().zip(&tip.rows) {
        // Each point's tip-in events, counted from a full run's events.
        let c = config::load(
            &overrun(),
            &[set(
                "scenario.tip.rise_rate_nm_per_s",
                &a.values[0].to_string(),
            )],
        )
        .unwrap();
        let r = sim::run(&c, SimOptions { decimate: 0 }).unwrap();
        let want: Vec<_> = r
            .events
            .iter()
            .filter(|e| e.manoeuvre.kind == ManoeuvreKind::TipIn)
            .collect();
        assert_eq!(t.metrics.events as usize, want.len());
        assert_eq!(
            t.metrics.max_severity_j,
            want.iter().map(|e| e.severity_j).fold(0.0, f64::max)
        );
        assert!(
            a.metrics.events > t.metrics.events,
            "the tip-out's events are gone"
        );
    }
    // Shards counted for different manoeuvres do not merge.
    let dir = tempfile::tempdir().unwrap();
    let (d1, d2) = (dir.path().join("a"), dir.path().join("b"));
    let half = |k| Shard { k, n: 2 };
    let p1 = sweep::run_sweep_of(
        cfg.as_deref(),
        &[],
        &g,
        half(1),
        Some(ManoeuvreKind::TipIn),
        &|| {},
    )
    .unwrap();
    let p2 = sweep::run_sweep_of(cfg.as_deref(), &[], &g, half(2), None, &|| {}).unwrap();
    sweep::write_table(&d1, &p1).unwrap();
    sweep::write_table(&d2, &p2).unwrap();
    let err = sweep::merge(&[d1, d2]).unwrap_err().to_string();
    assert!(err.contains("--manoeuvre"), "{err}");

    // A severity limit on the tip-in: the calibration brackets it, and the
    // severity's fall at higher rates is reported.
    let mut spec = CalibrateSpec::new(bisect::DEFAULT_PARAM, 200.0, 20000.0, 2);
    spec.max_severity_j = Some(0.02);
    spec.manoeuvre = Some(ManoeuvreKind::TipIn);
    let c = bisect::calibrate(cfg.as_deref(), &[], &spec).unwrap();
    assert!(c.below.within && !c.above.within);
    assert!(c.below.max_severity_j <= 0.02 && c.above.max_severity_j > 0.02);
    assert!(
        c.below.value > 1000.0 && c.below.value < 3000.0,
        "{}",
        c.below.value
    );
    assert!(
        c.non_monotonic
            .iter()
            .any(|r| r.what.contains("max severity falls")),
        "{:?}",
        c.non_monotonic
    );
    // Without --manoeuvre the tip-out's clunks count too, and 2 events are too few anywhere.
    spec.manoeuvre = None;
    assert!(bisect::calibrate(cfg.as_deref(), &[], &spec).is_err());
}

/// Frames and clunk notices of the node.
#[derive(Default)]
struct Collect {
    frames: Vec<driveline_hil::can::CanFrame>,
    closed: Vec<driveline_hil::plant::clunk::ClunkEvent>,
}

impl driveline_hil::node::NodeSink for Collect {
    fn send(&mut self, frame: driveline_hil::can::CanFrame) {
        self.frames.push(frame);
    }
    fn clunk(&mut self, n: driveline_hil::plant::clunk::ClunkNotice) {
        if let driveline_hil::plant::clunk::ClunkNotice::Closed(e) = n {
            self.closed.push(e);
        }
    }
}

#[test]
fn the_node_tells_the_tip_in_from_the_tip_out_on_can_and_in_telemetry() {
    use driveline_hil::can::map::CompiledMap;
    use driveline_hil::can::{Codec, E2eReceiver, MessageKind};
    use driveline_hil::node::NodeCore;
    use driveline_hil::plant::model::forcing::PiecewiseLinear;
    use driveline_hil::telemetry::payload::ClunkSample;
    use driveline_hil::tools::tcu::{FaultPlan, TcuStandIn};

    // The controller coasts at closed throttle, tips in at 0.3 s to the pedal
    // of 100 N·m (70.9 %) over 0.1 s, and lifts off again at 1.2 s.
    let cfg = config::load(&overrun(), &[]).unwrap();
    let pedal = 20.0 + 70.0 * 80.0 / 110.0;
    let throttle = PiecewiseLinear::new(vec![
        (0.0, 0.0),
        (0.3, 0.0),
        (0.4, pedal),
        (1.2, pedal),
        (1.3, 0.0),
    ]);
    let map = || CompiledMap::for_config(&cfg).unwrap().map;
    let mut core = NodeCore::new(&cfg, map()).unwrap();
    let mut tcu = TcuStandIn::new(map(), throttle, FaultPlan::default());
    let mut sink = Collect::default();
    for k in 0..2000u64 {
        if k % 10 == 0 {
            let f = tcu.frame_at(k as f64 * 1e-3).unwrap();
            core.receive(&f, &mut sink);
        }
        core.run_frame(true, &mut sink);
    }
    core.finish(&mut sink);
    let codec = Codec::for_config(&cfg).unwrap();
    let id = codec.message(MessageKind::ClunkEvent).id();
    let mut rx = E2eReceiver::new();
    let on_can: Vec<_> = sink
        .frames
        .iter()
        .filter(|f| f.standard_id() == Some(id))
        .map(|f| codec.decode_clunk_event(f, &mut rx).unwrap())
        .collect();
    assert_eq!(on_can.len(), sink.closed.len());
    let tip_in: Vec<_> = sink
        .closed
        .iter()
        .filter(|e| e.manoeuvre.kind == ManoeuvreKind::TipIn)
        .collect();
    assert_eq!(tip_in.len(), 2, "{:?}", sink.closed);
    for e in &tip_in {
        assert!(e.t_s > 0.3 && e.t_s < 0.45, "{e:?}");
        // Dated back to where the demand turned: the frame of the first rising command.
        assert!((e.manoeuvre.start_s - 0.3).abs() <= 0.011, "{e:?}");
    }
    assert!(sink
        .closed
        .iter()
        .skip(2)
        .all(|e| e.manoeuvre.kind == ManoeuvreKind::TipOut && e.t_s > 1.2));
    // On the wire and in telemetry, the same code per event, in order.
    for (msg, ev) in on_can.iter().zip(&sink.closed) {
        assert_eq!(msg.manoeuvre, ev.manoeuvre.kind.code());
        assert_eq!(
            ClunkSample::from_event(ev, 0).manoeuvre,
            ev.manoeuvre.kind.code()
        );
    }
    assert_eq!(on_can[0].manoeuvre, 1);
}
