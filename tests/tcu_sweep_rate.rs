//! `driveline tcu --sweep-rate` against the node in lock-step under a mock
//! clock: its table, written and read back through the sweep's own table
//! format, equals the offline sweep's for the same config and rates, on our
//! own interface and on a foreign matrix (Motorola signals, an extended-id
//! command, a generic CRC-8); lost clunk frames are found from the event
//! counter; bad ranges and maps the sweep cannot play are refused.

use driveline_hil::can::map::{CompiledMap, MessageId, RxState, TxTrigger};
use driveline_hil::can::{Bus, BusCounters, CanFrame, InProcessBus, TxError};
use driveline_hil::config::{load_embedded, Override};
use driveline_hil::node::executive::{ExecSettings, Executive, Outgoing};
use driveline_hil::node::NodeCore;
use driveline_hil::offline::calibrate::grid::{Grid, Shard};
use driveline_hil::offline::calibrate::sweep::{self, SweepTable};
use driveline_hil::quantity::{Quantity, QuantityValues};
use driveline_hil::rt::{MockClock, Nanos};

use driveline_hil::tools::live_sweep::{
    differences, parse_rate_range, plan, write_outcome, RateSweep, RateSweepError, RateSweepOutcome,
};

use crossbeam::queue::ArrayQueue;
use std::sync::atomic::AtomicBool;

fn set(name: &str, value: &str) -> Override {
    Override {
        name: name.into(),
        value: value.into(),
    }
}

/// The baseline without what a live run cannot reproduce: the throttle lag
/// (the offline scenario has none) and the engine harmonics (their phase at
/// tip-in is not the controller's to choose).
fn like_for_like() -> Vec<Override> {
    vec![
        set("engine.throttle.lag_s", "0.0"),
        set("engine.harmonics.0.amplitude", "0.0"),
        set("engine.harmonics.1.amplitude", "0.0"),
        set("engine.harmonics.2.amplitude", "0.0"),
    ]
}

/// The node's side of an in-process bus whose other end is the sweep: at the
/// start of every wake-up (the first `recv`), the sweep takes its tick at
/// that wake-up's time, so controller and node advance in lock-step.
struct LockStep {
    node: InProcessBus,
    tcu: InProcessBus,
    sweep: RateSweep,
    wake: u64,
    ticked: bool,
    period_s: f64,
    /// Clunk frames with these event counters never reach the controller.
    drop_events: Vec<u8>,
    map: CompiledMap,
    dropped: u32,
}

impl Bus for LockStep {
    fn recv(&mut self) -> Option<CanFrame> {
        if !self.ticked {
            self.ticked = true;
            self.sweep
                .step(self.wake as f64 * self.period_s, &mut self.tcu);
        }
        let f = self.node.recv();
        if f.is_none() {
            self.wake += 1;
            self.ticked = false;
        }
        f
    }
    fn send(&mut self, frame: &CanFrame) -> Result<(), TxError> {
        let clunk = self
            .map
            .tx
            .iter()
            .find(|m| m.trigger == TxTrigger::Clunk && m.id == MessageId::of(frame));
        if let (false, Some(m)) = (self.drop_events.is_empty(), clunk) {
            let mut v = QuantityValues::default();
            if m.decode(frame.data(), &mut RxState::default(), &mut v)
                .is_ok()
            {
                let counter = v.get(Quantity::ClunkCounter) as u8;
                if self.drop_events.contains(&counter) {
                    self.dropped += 1;
                    return Ok(());
                }
            }
        }
        self.node.send(frame)
    }
    fn counters(&self) -> BusCounters {
        self.node.counters()
    }
    fn name(&self) -> &str {
        "lock-step"
    }
}

/// The live sweep of `range` against a node of the same config, lock-step.
fn live(range: &str, settle: Option<f64>, drop_events: Vec<u8>) -> (RateSweepOutcome, u32) {
    live_with(range, settle, drop_events, &[])
}

/// [`live`], with `extra` overrides on both sides (a map, say).
fn live_with(
    range: &str,
    settle: Option<f64>,
    drop_events: Vec<u8>,
    extra: &[Override],
) -> (RateSweepOutcome, u32) {
    let mut overrides = like_for_like();
    overrides.extend_from_slice(extra);
    let cfg = driveline_hil::config::load_or_embedded(None, &overrides).unwrap();
    let map = CompiledMap::for_config(&cfg)
        .unwrap_or_else(|e| panic!("{e}"))
        .map;
    let p = plan(None, &overrides, &parse_rate_range(range).unwrap(), settle).unwrap();
    let period_s = cfg.node.frame_period_s;
    let sweep = RateSweep::new(p, map.clone(), period_s).unwrap();
    let frames = (sweep.end_s() / period_s).ceil() as u64 + 2;
    let (node, tcu) = InProcessBus::pair(4096);
    let mut bus = LockStep {
        node,
        tcu,
        sweep,
        wake: 0,
        ticked: false,
        period_s,
        drop_events,
        map: map.clone(),
        dropped: 0,
    };
    let mut core = NodeCore::new(&cfg, map).unwrap();
    let mut exec = Executive::new(ExecSettings {
        period: Nanos::from_secs_f64(period_s),
        duration_frames: Some(frames),
        ..ExecSettings::default()
    });
    // The outbox is the logger's; nobody drains it here, and a full one only counts.
    let outbox: ArrayQueue<Outgoing> = ArrayQueue::new(16);
    let mut clock = MockClock::new(Nanos(0));
    exec.run(
        &mut clock,
        &mut bus,
        &mut core,
        &outbox,
        &AtomicBool::new(false),
    );
    let dropped = bus.dropped;
    (bus.sweep.finish("lock-step").unwrap(), dropped)
}

fn offline(range: &str) -> SweepTable {
    let g = Grid::new(vec![format!("scenario.tip.rise_rate_nm_per_s={range}")
        .parse()
        .unwrap()])
    .unwrap();
    sweep::run_sweep(None, &like_for_like(), &g, Shard::ALL, &|| {}).unwrap()
}

#[test]
fn live_sweep_table_equals_the_offline_sweep_table() {
    // Slow to fast tip-ins, all but the first after another run.
    let range = "500:12000:4";
    let (out, _) = live(range, None, vec![]);
    let dir = tempfile::tempdir().unwrap();
    write_outcome(&dir.path().join("live"), &out).unwrap();
    let off = offline(range);
    sweep::write_table(&dir.path().join("offline"), &off).unwrap();
    // Both through the one table format: header, manifest and rows read back.
    let live_t = sweep::read_table(&dir.path().join("live")).unwrap();
    let off_t = sweep::read_table(&dir.path().join("offline")).unwrap();
    let header = |d: &str| {
        std::fs::read_to_string(dir.path().join(d).join("sweep.csv"))
            .unwrap()
            .lines()
            .next()
            .unwrap()
            .to_owned()
    };
    assert_eq!(header("live"), header("offline"));
    assert_eq!(live_t.manifest, off_t.manifest);
    for (o, l) in off_t.rows.iter().zip(&live_t.rows) {
        println!(
            "{:>7} N·m/s  offline {:?} v {:.5} s {:.4e}   live {:?} v {:.5} s {:.4e}",
            o.values[0],
            o.metrics.per_mesh,
            o.metrics.max_impact_velocity_m_s,
            o.metrics.max_severity_j,
            l.metrics.per_mesh,
            l.metrics.max_impact_velocity_m_s,
            l.metrics.max_severity_j
        );
        // What the bus cannot carry is empty, not made up.
        assert!(l.metrics.per_mesh.iter().all(|m| m.2.is_none()));
        assert!(l.metrics.shuffle_p2p_rad_s.is_none() && l.metrics.max_jerk_m_s3.is_none());
        assert!(o.metrics.events > 0, "the comparison needs clunks");
    }
    // Counts equal by mesh and kind; largest velocity and severity within
    // 0.1 % (measured: 2e-4; the node holds each command for a 1 ms frame, the
    // bus carries 0.1 % throttle steps and 1e-4 m/s velocity steps).
    let diff = differences(&off_t, &live_t, 1e-3);
    assert!(diff.is_empty(), "live and offline differ: {diff:#?}");
    let r = &out.report;
    assert_eq!(r.lost_clunk_frames, 0);
    assert_eq!(r.node_timeouts, 0);
    assert_eq!(r.node_overruns, 0, "the mock clock is always on time");
    assert_eq!(r.clunks_before_first_run, 0, "the lead-in holds cruise");
    assert!(r.runs.iter().all(|run| run.after_scenario == 0));
}

#[test]
fn default_settle_follows_from_the_slowest_modal_damping() {
    let p = plan(
        None,
        &like_for_like(),
        &parse_rate_range("1000:2000:2").unwrap(),
        None,
    )
    .unwrap();
    let b = p.settle_basis.clone().unwrap();
    // Baseline: the shuffle mode, 5.006 Hz at ζ = 5 %, decays slowest:
    // τ = 1/(ζ ω_n) = 0.636 s; ln(1e4) · τ = 5.86 s, of which the scenario's
    // quiet tail after the tip-out at the slower rate
    // (1.93 − 0.1 − 0.11 − 0.5 − 0.065 = 1.155 s) already passes inside the run.
    assert_eq!(b.mode, 1);
    assert!((b.envelope_time_constant_s - 0.636).abs() < 0.002, "{b:?}");
    assert!((b.scenario_tail_s - 1.155).abs() < 1e-9, "{b:?}");
    let want = 1e4f64.ln() * b.envelope_time_constant_s - 1.155;
    assert!((p.settle_s - want).abs() < 1e-9, "{} vs {want}", p.settle_s);
    assert!((p.lead_in_s - (want + 1.155)).abs() < 1e-9);
    // A heavily damped shuffle mode: the second mode (30.5 Hz, 2 %) decays slowest now.
    let mut o = like_for_like();
    o.push(set("damping.first_mode", "0.15"));
    let q = plan(None, &o, &parse_rate_range("1000:2000:2").unwrap(), None).unwrap();
    let qb = q.settle_basis.clone().unwrap();
    assert_eq!(qb.mode, 2, "{qb:?}");
    assert!(
        q.settle_s < p.settle_s / 2.0,
        "{} vs {}",
        q.settle_s,
        p.settle_s
    );
    // An undamped model gives no default.
    let mut u = like_for_like();
    u.push(set("damping.other_modes", "0.0"));
    assert!(matches!(
        plan(None, &u, &parse_rate_range("1000:2000:2").unwrap(), None),
        Err(RateSweepError::NoSettleFromModes)
    ));
    // The lag and harmonics of the plain baseline are warned about.
    let w = plan(
        None,
        &[],
        &parse_rate_range("1000:1000:1").unwrap(),
        Some(1.0),
    )
    .unwrap()
    .warnings;
    assert!(w.iter().any(|s| s.contains("lag_s")), "{w:?}");
    assert!(w.iter().any(|s| s.contains("harmonics")), "{w:?}");
}

#[test]
fn lost_clunk_frames_are_counted_from_event_counter_gaps() {
    let off = offline("500:8000:2");
    let n0 = off.rows[0].metrics.events;
    assert!(
        n0 >= 5,
        "the first run needs events around the dropped ones"
    );
    // The node's event counter starts at 0 in the first run (none in the
    // lead-in): drop two of its frames and the second of the next run's.
    let drop = vec![2, 3, n0 as u8 + 1];
    let (out, dropped) = live("500:8000:2", Some(0.5), drop);
    assert_eq!(dropped, 3);
    let runs = &out.report.runs;
    assert_eq!(runs[0].lost_clunk_frames, 2);
    assert_eq!(runs[1].lost_clunk_frames, 1);
    assert_eq!(out.report.lost_clunk_frames, 3);
    for (run, row) in runs.iter().zip(&off.rows) {
        assert_eq!(run.events() + run.lost_clunk_frames, row.metrics.events);
    }
    assert!(out.report.warnings.iter().any(|w| w.contains("lost")));
}

#[test]
fn bad_rate_ranges_and_settles_are_refused_before_anything_runs() {
    for (text, why) in [
        ("500:100:3", "ascending"),
        ("500:1000:0", "STEPS"),
        ("500:1000:1", "STEPS"),
        ("nan:1000:3", "finite"),
        ("500:inf:3", "finite"),
        ("0:1000:3", "> 0"),
        ("-5:1000:3", "> 0"),
        ("500:1000", "START:STOP:STEPS"),
    ] {
        let e = parse_rate_range(text).unwrap_err().to_string();
        assert!(e.contains(why), "{text}: {e}");
    }
    let r = parse_rate_range("500:1000:2").unwrap();
    for s in [-1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            plan(None, &[], &r, Some(s)),
            Err(RateSweepError::Settle(_))
        ));
    }
    // So slow that the tip-out ends after the scenario: refused, not truncated.
    let e = plan(
        None,
        &[],
        &parse_rate_range("50:1000:2").unwrap(),
        Some(1.0),
    )
    .unwrap_err();
    assert!(matches!(e, RateSweepError::NotBackAtCruise { .. }), "{e}");
    // A tip beyond the throttle map's reach.
    let o = [set("scenario.tip.peak_torque_nm", "200.0")];
    let e = plan(None, &o, &r, Some(1.0)).unwrap_err();
    assert!(matches!(e, RateSweepError::Unreachable { .. }), "{e}");
}

#[test]
fn a_silent_bus_is_an_error_not_an_empty_table() {
    let cfg = load_embedded(&[]).unwrap();
    let p = plan(
        None,
        &[],
        &parse_rate_range("1000:1000:1").unwrap(),
        Some(0.0),
    )
    .unwrap();
    let map = CompiledMap::for_config(&cfg).unwrap().map;
    let mut s = RateSweep::new(p, map, 1e-3).unwrap();
    let (mut a, _b) = InProcessBus::pair(8);
    s.step(0.0, &mut a);
    assert!(matches!(
        s.finish("nobody"),
        Err(RateSweepError::NodeSilent(_))
    ));
}

#[test]
fn an_unmeasured_cell_reads_back_empty() {
    let (out, _) = live("2000:2000:1", Some(0.2), vec![]);
    let dir = tempfile::tempdir().unwrap();
    write_outcome(dir.path(), &out).unwrap();
    let csv = std::fs::read_to_string(dir.path().join("sweep.csv")).unwrap();
    let row = csv.lines().nth(1).unwrap();
    assert!(row.ends_with(",,"), "shuffle and jerk empty: {row}");
    assert_eq!(sweep::read_table(dir.path()).unwrap().rows, out.table.rows);
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.iter().all(|n| !n.contains("partial")),
        "scratch left behind: {names:?}"
    );
}

/// Another vehicle's matrix with what the live sweep needs: a pedal command
/// (an extended id), clunk events and a status, Motorola signals, the
/// AUTOSAR CRC-8H2F as a generic CRC over bytes 1…, 4-bit counters.
const FOREIGN_DBC: &str = r#"VERSION ""

NS_ :

BS_:

BU_: CTRL SIM

BO_ 2566848513 REQ_PEDAL: 8 CTRL
 SG_ CRC : 7|8@0+ (1,0) [0|255] "" SIM
 SG_ COUNTER : 11|4@0+ (1,0) [0|15] "" SIM
 SG_ PEDAL : 23|16@0+ (0.01,0) [0|100] "%" SIM

BO_ 1282 ENG_SPEED: 8 SIM
 SG_ CRC : 7|8@0+ (1,0) [0|255] "" CTRL
 SG_ COUNTER : 11|4@0+ (1,0) [0|15] "" CTRL
 SG_ RPM : 23|16@0+ (0.25,0) [0|16383.75] "rpm" CTRL

BO_ 1280 ENG_CLUNK: 8 SIM
 SG_ CRC : 7|8@0+ (1,0) [0|255] "" CTRL
 SG_ COUNTER : 11|4@0+ (1,0) [0|15] "" CTRL
 SG_ MESH : 15|2@0+ (1,0) [0|3] "" CTRL
 SG_ FLANK : 13|1@0+ (1,0) [0|1] "" CTRL
 SG_ SIDED : 12|1@0+ (1,0) [0|1] "" CTRL
 SG_ EVENT : 23|8@0+ (1,0) [0|255] "" CTRL
 SG_ IMPACT : 31|16@0+ (0.0001,0) [0|6.5535] "m/s" CTRL
 SG_ SEVERITY : 47|24@0+ (1e-06,0) [0|16.777215] "J" CTRL

BO_ 1281 ENG_STATUS: 8 SIM
 SG_ CRC : 7|8@0+ (1,0) [0|255] "" CTRL
 SG_ COUNTER : 11|4@0+ (1,0) [0|15] "" CTRL
 SG_ STATE : 15|4@0+ (1,0) [0|15] "" CTRL
 SG_ OVERRUNS : 23|16@0+ (1,0) [0|65535] "" CTRL
 SG_ ERRORS : 39|16@0+ (1,0) [0|65535] "" CTRL
 SG_ TIMEOUTS : 55|8@0+ (1,0) [0|255] "" CTRL
 SG_ COMPUTE : 63|8@0+ (10,0) [0|2550] "us" CTRL
"#;

const FOREIGN_MAP: &str = r#"
dbc = "foreign.dbc"
stand_in_for = ["SIM"]

[torque]
driver = "throttle"

[[receive]]
message = "REQ_PEDAL"
timeout_ms = 100
counter = "COUNTER"
checksum = { signal = "CRC", algorithm = "crc8(poly=0x2F, init=0xFF, xorout=0xFF, bytes=1..)" }
commands.throttle = { signal = "PEDAL" }

[[send]]
message = "ENG_SPEED"
cycle_ms = 10
counter = "COUNTER"
checksum = { signal = "CRC", algorithm = "crc8(poly=0x2F, init=0xFF, xorout=0xFF, bytes=1..)" }
signals.RPM = "engine_speed"

[[send]]
message = "ENG_CLUNK"
trigger = "clunk"
counter = "COUNTER"
checksum = { signal = "CRC", algorithm = "crc8(poly=0x2F, init=0xFF, xorout=0xFF, bytes=1..)" }
signals.MESH = "clunk_mesh"
signals.FLANK = "clunk_flank"
signals.SIDED = "clunk_sided"
signals.EVENT = "clunk_counter"
signals.IMPACT = "clunk_impact_velocity"
signals.SEVERITY = "clunk_severity"

[[send]]
message = "ENG_STATUS"
cycle_ms = 100
counter = "COUNTER"
checksum = { signal = "CRC", algorithm = "crc8(poly=0x2F, init=0xFF, xorout=0xFF, bytes=1..)" }
signals.STATE = "node_state"
signals.OVERRUNS = "overrun_count"
signals.ERRORS = "e2e_error_count"
signals.TIMEOUTS = "cmd_timeout_count"
signals.COMPUTE = "max_compute_time"
"#;

#[test]
fn the_live_sweep_plays_on_another_matrix_to_the_same_table() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("foreign.dbc"), FOREIGN_DBC).unwrap();
    let map = dir.path().join("foreign.toml");
    std::fs::write(&map, FOREIGN_MAP).unwrap();
    let on_map = [set("node.can_map", map.to_str().unwrap())];
    let range = "1000:6000:2";
    // The default settle: a shorter one leaves the last run's shuffle in the
    // next (SETTLE_DECAY), which the offline runs, each from rest, do not have.
    let (ours, _) = live(range, None, vec![]);
    let (theirs, _) = live_with(range, None, vec![], &on_map);
    // The same clunks, run by run; velocities and severities on the same
    // resolution (the pedal's 0.01 % steps are finer than our 0.1 %: within
    // 0.1 %), and both equal to the offline sweep.
    let diff = differences(&ours.table, &theirs.table, 1e-3);
    assert!(
        diff.is_empty(),
        "our interface and the foreign one differ: {diff:#?}"
    );
    let diff = differences(&offline(range), &theirs.table, 1e-3);
    assert!(
        diff.is_empty(),
        "the foreign live sweep and the offline one differ: {diff:#?}"
    );
    assert!(theirs.table.rows.iter().all(|r| r.metrics.events > 0));
    let r = &theirs.report;
    assert_eq!(
        (r.frames_rejected, r.lost_clunk_frames, r.node_timeouts),
        (0, 0, 0)
    );
    assert_eq!(
        r.last_status.as_ref().unwrap().state,
        "running",
        "the status came through"
    );

    // A map whose controller sends no throttle, or whose node sends no
    // clunk events, is refused before anything runs.
    let no_clunk = FOREIGN_MAP.replace("trigger = \"clunk\"", "cycle_ms = 10");
    std::fs::write(&map, no_clunk).unwrap();
    let cfg = driveline_hil::config::load_embedded(&on_map).unwrap();
    let p = plan(
        None,
        &on_map,
        &parse_rate_range("1000:1000:1").unwrap(),
        Some(0.0),
    )
    .unwrap();
    let e = RateSweep::new(p, CompiledMap::for_config(&cfg).unwrap().map, 1e-3).unwrap_err();
    assert!(matches!(e, RateSweepError::NoClunkMessage(_)), "{e}");
}
