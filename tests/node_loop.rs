//! The real-time loop with an injected clock and a scripted bus: live = replay,
//! the catch-up policy, command rejects, timeout and recovery, faults, and zero
//! allocations over many frames.

use std::sync::atomic::AtomicBool;

use crossbeam::queue::ArrayQueue;
use driveline_hil::can::{Bus, BusCounters, CanFrame, Codec, MessageKind, NodeState, TxError};
use driveline_hil::config::{load_embedded, Override, RunConfig};
use driveline_hil::node::executive::{ExecSettings, Executive, Outgoing};
use driveline_hil::node::record::{CommandLog, RecordHeader};
use driveline_hil::node::session::record_header;
use driveline_hil::node::{replay, NodeCore, NodeSink, RxOutcome};
use driveline_hil::rt::{MockClock, Nanos};
use driveline_hil::tools::tcu::{scenario_throttle, FaultPlan, TcuStandIn};

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

/// A bus whose controller is a [`TcuStandIn`] ticking every 10 wake-ups; sent frames are kept.
struct ScriptedBus {
    tcu: TcuStandIn,
    wake: u64,
    pending: Option<CanFrame>,
    delivered_this_wake: bool,
    sent: Vec<CanFrame>,
    counters: BusCounters,
    /// Extra frames to deliver at given wake-ups (fault injection).
    extra: Vec<(u64, CanFrame)>,
}

impl ScriptedBus {
    fn new(cfg: &RunConfig, faults: FaultPlan) -> Self {
        Self {
            tcu: TcuStandIn::new(
                driveline_hil::can::map::CompiledMap::for_config(cfg)
                    .unwrap()
                    .map,
                scenario_throttle(cfg),
                faults,
            ),
            wake: 0,
            pending: None,
            delivered_this_wake: false,
            sent: Vec::with_capacity(1 << 16),
            counters: BusCounters::default(),
            extra: Vec::new(),
        }
    }
}

impl Bus for ScriptedBus {
    fn recv(&mut self) -> Option<CanFrame> {
        if !self.delivered_this_wake {
            self.delivered_this_wake = true;
            if self.wake.is_multiple_of(10) {
                self.pending = self.tcu.frame_at(self.wake as f64 * 1e-3);
            }
        }
        if let Some(i) = self.extra.iter().position(|e| e.0 == self.wake) {
            return Some(self.extra.swap_remove(i).1);
        }
        if let Some(f) = self.pending.take() {
            return Some(f);
        }
        // End of this wake-up's frames.
        self.wake += 1;
        self.delivered_this_wake = false;
        None
    }
    fn send(&mut self, frame: &CanFrame) -> Result<(), TxError> {
        if self.sent.len() == self.sent.capacity() {
            self.counters.tx_queue_full += 1;
            return Err(TxError::QueueFull);
        }
        self.sent.push(*frame);
        self.counters.tx_frames += 1;
        Ok(())
    }
    fn counters(&self) -> BusCounters {
        self.counters
    }
    fn name(&self) -> &str {
        "scripted"
    }
}

fn exec(frames: u64) -> Executive {
    Executive::new(ExecSettings {
        period: Nanos::from_micros(1000),
        duration_frames: Some(frames),
        catch_up_max: 100,
        histogram_us: 20_000,
        rx_per_period: ExecSettings::rx_budget_for(Nanos::from_micros(1000)),
    })
}

/// Drains an outbox into a command log and the list of sent frames.
type Drained = (
    CommandLog,
    Vec<(u64, CanFrame)>,
    Vec<driveline_hil::plant::clunk::ClunkEvent>,
);

fn drain(outbox: &ArrayQueue<Outgoing>, header: RecordHeader, frames: u64) -> Drained {
    let mut log = CommandLog {
        header,
        commands: Vec::new(),
        quiet: Vec::new(),
        frames: Some(frames),
    };
    let (mut sent, mut events) = (Vec::new(), Vec::new());
    while let Some(item) = outbox.pop() {
        match item {
            Outgoing::Command(k, f) => log.commands.push((k, f)),
            Outgoing::Quiet(k) => log.quiet.push(k),
            Outgoing::Sent(k, f) => sent.push((k, f)),
            Outgoing::Clunk(driveline_hil::plant::clunk::ClunkNotice::Closed(e)) => events.push(e),
            Outgoing::Clunk(_) => {}
        }
    }
    (log, sent, events)
}

/// The node on the config's map (the built-in one here).
fn core_for(cfg: &RunConfig) -> NodeCore {
    NodeCore::new(
        cfg,
        driveline_hil::can::map::CompiledMap::for_config(cfg)
            .unwrap()
            .map,
    )
    .unwrap()
}

fn status_id(codec: &Codec) -> u16 {
    codec.message(MessageKind::NodeStatus).id()
}

#[test]
fn a_live_run_with_overruns_replays_bit_for_bit() {
    let cfg = load_embedded(&[]).unwrap();
    let codec = Codec::for_config(&cfg).unwrap();
    let mut core = core_for(&cfg);
    let mut bus = ScriptedBus::new(&cfg, FaultPlan::default());
    // Mostly on time, with a 4.6 ms and a 12.3 ms stall among them.
    let mut late = vec![Nanos(30_000); 400];
    late[123] = Nanos(4_600_000);
    late[321] = Nanos(12_300_000);
    let mut clock = MockClock::new(Nanos(1_000_000_000))
        .with_lateness(late)
        .with_compute(Nanos(20_000));
    let outbox = ArrayQueue::new(1 << 17);
    let stop = AtomicBool::new(false);
    let mut ex = exec(1500);
    let stats = ex.run(&mut clock, &mut bus, &mut core, &outbox, &stop);
    assert!(stats.overruns >= 16, "{stats:?}");
    assert_eq!(stats.skipped_frames, 0);
    // Catch-up keeps the simulation on the wall clock: one frame per deadline.
    assert_eq!(stats.frames, 1500);
    assert!(
        stats.node.clunk_events > 0,
        "the run must pass the tip-out clunks"
    );
    core.finish(&mut OutboxClunks(&outbox));
    let (log, live_sent, live_events) = drain(&outbox, record_header(&cfg), core.frame_index());
    assert_eq!(log.quiet.len() as u64, stats.overruns);
    assert_eq!(live_sent.len(), bus.sent.len());
    let map = driveline_hil::can::map::CompiledMap::for_config(&cfg)
        .unwrap()
        .map;
    let out = replay::replay(&cfg, map.clone(), &log, None).unwrap();
    let t = |v: &[(u64, CanFrame)]| -> Vec<(f64, CanFrame)> {
        v.iter().map(|&(k, f)| ((k + 1) as f64 * 1e-3, f)).collect()
    };
    let wall_clock = map.wall_clock_ids();
    assert_eq!(
        wall_clock,
        [driveline_hil::can::CanId::Standard(status_id(&codec))]
    );
    let matched = replay::compare(&t(&live_sent), &t(&out.sent), &wall_clock).unwrap();
    assert!(matched > 250, "{matched}");
    // And the clunk events are the same, to the bit.
    assert!(!live_events.is_empty());
    assert_eq!(live_events, out.events);
}

#[test]
fn speed_pages_go_out_shaft_then_wheel_on_one_counter_sequence() {
    use driveline_hil::can::{E2eReceiver, SpeedsPage, SpeedsPageKind};
    let cfg = load_embedded(&[]).unwrap();
    let codec = Codec::for_config(&cfg).unwrap();
    let mut core = core_for(&cfg);
    let mut bus = ScriptedBus::new(&cfg, FaultPlan::default());
    let mut clock = MockClock::new(Nanos(1_000_000_000)).with_compute(Nanos(20_000));
    let outbox = ArrayQueue::new(1 << 16);
    let stop = AtomicBool::new(false);
    let stats = exec(300).run(&mut clock, &mut bus, &mut core, &outbox, &stop);
    assert_eq!(stats.frames, 300);

    let speeds_id = codec.message(MessageKind::ShaftSpeeds).id();
    let frames: Vec<CanFrame> = bus
        .sent
        .iter()
        .copied()
        .filter(|f| f.standard_id() == Some(speeds_id))
        .collect();
    // One controller-side receiver for the id takes every frame of both pages.
    let mut rx = E2eReceiver::new();
    let pages: Vec<SpeedsPage> = frames
        .iter()
        .map(|f| codec.decode_speeds(f, &mut rx).unwrap())
        .collect();
    assert_eq!(rx.rejects().total(), 0);
    let cycles = cfg.node.frame_period_s * 300.0 * 1e3
        / f64::from(codec.message(MessageKind::ShaftSpeeds).cycle_time_ms());
    assert_eq!(
        pages.len() as f64,
        2.0 * cycles.round(),
        "two pages per cycle"
    );
    for (k, pair) in pages.chunks(2).enumerate() {
        assert_eq!(
            [pair[0].kind(), pair[1].kind()],
            [SpeedsPageKind::Shaft, SpeedsPageKind::Wheel],
            "cycle {k}"
        );
    }
    // The pair follow each other on the bus: nothing of the node's between them.
    for (i, f) in bus.sent.iter().enumerate() {
        if codec.speeds_page_kind(f) == Some(SpeedsPageKind::Shaft) {
            assert_eq!(
                bus.sent.get(i + 1).and_then(|g| codec.speeds_page_kind(g)),
                Some(SpeedsPageKind::Wheel)
            );
        }
    }
}

struct OutboxClunks<'a>(&'a ArrayQueue<Outgoing>);
impl NodeSink for OutboxClunks<'_> {
    fn send(&mut self, _: CanFrame) {}
    fn clunk(&mut self, n: driveline_hil::plant::clunk::ClunkNotice) {
        let _ = self.0.push(Outgoing::Clunk(n));
    }
}

#[test]
fn a_stall_beyond_the_catch_up_limit_skips_frames_and_counts_them() {
    let cfg = load_embedded(&[]).unwrap();
    let mut core = core_for(&cfg);
    let mut bus = ScriptedBus::new(&cfg, FaultPlan::default());
    let mut late = vec![Nanos(0); 2000];
    late[10] = Nanos(500_000_000); // a half-second stall of the whole machine
    let mut clock = MockClock::new(Nanos(0)).with_lateness(late);
    let outbox = ArrayQueue::new(1 << 16);
    let stats = exec(1000).run(
        &mut clock,
        &mut bus,
        &mut core,
        &outbox,
        &AtomicBool::new(false),
    );
    assert_eq!(stats.overruns, 500);
    assert_eq!(stats.skipped_frames, 400, "{stats:?}");
    assert_eq!(stats.frames, 1000 - 400);
}

#[test]
fn the_loop_allocates_nothing_over_many_frames_through_clunks() {
    let cfg = load_embedded(&[]).unwrap();
    let mut core = core_for(&cfg);
    let mut bus = ScriptedBus::new(&cfg, FaultPlan::default());
    let mut late = vec![Nanos(10_000); 100];
    late[50] = Nanos(2_500_000);
    let mut clock = MockClock::new(Nanos(0))
        .with_lateness(late)
        .with_compute(Nanos(15_000));
    let outbox = ArrayQueue::new(1 << 17);
    let stop = AtomicBool::new(false);
    let mut ex = exec(1300);
    let (stats, allocs) =
        counting_alloc::allocations_in(|| ex.run(&mut clock, &mut bus, &mut core, &outbox, &stop));
    // `run` builds the returned stats (no heap) after the loop; the loop itself must not allocate.
    assert!(stats.node.clunk_events > 0 && stats.overruns > 0);
    assert_eq!(allocs, 0, "{allocs} allocations");
}

struct Nothing;
impl NodeSink for Nothing {
    fn send(&mut self, _: CanFrame) {}
}

#[test]
fn timeout_ramps_to_the_safe_state_and_valid_commands_recover() {
    let cfg = load_embedded(&[]).unwrap();
    let mut core = core_for(&cfg);
    let mut tcu = TcuStandIn::new(
        driveline_hil::can::map::CompiledMap::for_config(&cfg)
            .unwrap()
            .map,
        driveline_hil::plant::model::forcing::PiecewiseLinear::new(vec![(0.0, 50.0)]),
        FaultPlan::default(),
    );
    let mut s = Nothing;
    assert_eq!(core.state(), NodeState::Starting);
    for k in 0..300u64 {
        if k % 10 == 0 && k < 100 {
            assert!(matches!(
                core.receive(&tcu.frame_at(k as f64 * 1e-3).unwrap(), &mut s),
                RxOutcome::Accepted(_)
            ));
        }
        core.run_frame(true, &mut s);
        if k == 50 {
            assert_eq!(core.state(), NodeState::Running);
            assert_eq!(core.throttle_pct(), 50.0);
        }
    }
    // Silent since frame 90: timeout (100 ms) at frame 190, then 100 %/s down from 50 %.
    assert_eq!(core.state(), NodeState::CommandTimeout);
    assert_eq!(core.counters().command_timeouts, 1);
    assert!(
        core.throttle_pct() < 50.0 && core.throttle_pct() > 30.0,
        "{}",
        core.throttle_pct()
    );
    for _ in 0..1000 {
        core.run_frame(true, &mut s);
    }
    assert_eq!(core.throttle_pct(), 0.0);
    // The controller comes back with whatever counter it has: accepted after the reset.
    for _ in 0..7 {
        tcu.frame_at(0.0);
    }
    assert!(matches!(
        core.receive(&tcu.frame_at(0.0).unwrap(), &mut s),
        RxOutcome::Accepted(_)
    ));
    core.run_frame(true, &mut s);
    assert_eq!(core.state(), NodeState::Running);
    assert_eq!(core.counters().command_timeouts, 1);
}

#[test]
fn every_bad_frame_is_rejected_by_kind_and_unknown_ids_are_ignored() {
    let cfg = load_embedded(&[]).unwrap();
    let codec = Codec::for_config(&cfg).unwrap();
    let mut core = core_for(&cfg);
    let mut s = Nothing;
    let thr = driveline_hil::plant::model::forcing::PiecewiseLinear::new(vec![(0.0, 30.0)]);
    let w = |a: f64, b: f64| vec![driveline_hil::tools::tcu::Window { from_s: a, to_s: b }];
    let faults = FaultPlan {
        bad_crc: w(1.0, 1.0),
        frozen_counter: w(2.0, 2.0),
        skipped_counter: w(3.0, 3.0),
        wrong_length: w(4.0, 4.0),
        silence: vec![],
        out_of_range: vec![],
    };
    let mut tcu = TcuStandIn::new(
        driveline_hil::can::map::CompiledMap::for_config(&cfg)
            .unwrap()
            .map,
        thr,
        faults,
    );
    let mut outcomes = Vec::new();
    for t in [0.0, 1.0, 1.5, 1.6, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 4.6] {
        outcomes.push(core.receive(&tcu.frame_at(t).unwrap(), &mut s));
    }
    // Out of range: raw 1001 (100.1 %) with a valid CRC and the next counter.
    let good = tcu.frame_at(5.0).unwrap();
    let mut data = *good.padded_data();
    data[2] = 0xE9; // 1001 = 0x03E9
    data[3] = 0x03;
    outcomes.push(core.receive(&reseal(&codec, data, good.dlc()), &mut s));
    outcomes.push(core.receive(&CanFrame::new(0x7AB, &[1, 2, 3]).unwrap(), &mut s));
    use driveline_hil::can::RejectKind::*;
    let kinds: Vec<String> = outcomes.iter().map(|o| format!("{o:?}")).collect();
    let accepted = |i: usize| {
        assert!(
            matches!(outcomes[i], RxOutcome::Accepted(_)),
            "{i}: {kinds:?}"
        )
    };
    accepted(0);
    assert_eq!(outcomes[1], RxOutcome::Rejected(BadCrc), "{kinds:?}");
    // Strict P11 (MaxDeltaCounter 1): the frame after a lost one has a skipped
    // counter and is rejected too; the stream resynchronises on the next.
    assert_eq!(
        outcomes[2],
        RxOutcome::Rejected(SkippedCounter),
        "{kinds:?}"
    );
    accepted(3);
    // Frozen: the frame at 2.0 is fine, the one at 2.5 repeats its counter.
    accepted(4);
    assert_eq!(
        outcomes[5],
        RxOutcome::Rejected(RepeatedCounter),
        "{kinds:?}"
    );
    assert_eq!(
        outcomes[6],
        RxOutcome::Rejected(SkippedCounter),
        "{kinds:?}"
    );
    accepted(7);
    assert_eq!(outcomes[8], RxOutcome::Rejected(WrongLength), "{kinds:?}");
    assert_eq!(
        outcomes[9],
        RxOutcome::Rejected(SkippedCounter),
        "{kinds:?}"
    );
    accepted(10);
    assert_eq!(outcomes[11], RxOutcome::Rejected(OutOfRange), "{kinds:?}");
    assert_eq!(outcomes[12], RxOutcome::Ignored);
    let c = core.counters();
    assert_eq!(
        (
            c.rejected_bad_crc,
            c.rejected_repeated_counter,
            c.rejected_skipped_counter,
            c.rejected_wrong_length,
            c.rejected_out_of_range,
            c.ignored_unknown_id
        ),
        (1, 1, 3, 1, 1, 1)
    );
    assert_eq!(c.e2e_errors(), 7);
    assert_eq!(c.commands_accepted, 5);
}

/// The command's id as an extended id is another message: ignored as an
/// unknown id. An FD frame under the command's id (a controller configured
/// for FD) is rejected as the wrong length, counted as an E2E error, so it
/// shows. Neither takes effect, nor uses up the command's alive counter.
#[test]
fn extended_or_fd_frames_with_the_command_id_are_not_commands() {
    use driveline_hil::can::{CanId, RejectKind};
    let cfg = load_embedded(&[]).unwrap();
    let codec = Codec::for_config(&cfg).unwrap();
    let mut core = core_for(&cfg);
    let mut s = Nothing;
    let thr = driveline_hil::plant::model::forcing::PiecewiseLinear::new(vec![(0.0, 30.0)]);
    let mut tcu = TcuStandIn::new(
        driveline_hil::can::map::CompiledMap::for_config(&cfg)
            .unwrap()
            .map,
        thr,
        FaultPlan::default(),
    );
    let good = tcu.frame_at(0.0).unwrap();
    let id = codec.message(MessageKind::ThrottleCmd).id();
    assert_eq!(good.standard_id(), Some(id));

    let extended = CanFrame::new_extended(u32::from(id), good.data()).unwrap();
    assert_eq!(core.receive(&extended, &mut s), RxOutcome::Ignored);
    for brs in [false, true] {
        let fd = CanFrame::new_fd(CanId::Standard(id), good.data(), brs).unwrap();
        assert_eq!(
            core.receive(&fd, &mut s),
            RxOutcome::Rejected(RejectKind::WrongLength)
        );
    }
    let c = core.counters();
    assert_eq!(
        (
            c.ignored_unknown_id,
            c.rejected_wrong_length,
            c.commands_accepted
        ),
        (1, 2, 0)
    );
    assert_eq!(core.state(), NodeState::Starting);
    assert!(matches!(
        core.receive(&good, &mut s),
        RxOutcome::Accepted(_)
    ));
}

/// Recomputes the E2E CRC over changed data (a frame with a valid CRC but a bad value).
fn reseal(codec: &Codec, mut data: [u8; 8], len: u8) -> CanFrame {
    let m = codec.message(MessageKind::ThrottleCmd);
    data[0] = m.e2e().crc(&data[..usize::from(len)]);
    CanFrame::from_parts(m.id(), len, data).unwrap()
}

#[test]
fn a_run_away_state_enters_fault_and_never_sends_a_nan() {
    // A throttle map with an absurd torque makes the state overflow to infinity.
    let cfg = load_embedded(&[Override {
        name: "engine.throttle.map.2.1".into(),
        value: "1.7e308".into(),
    }])
    .unwrap();
    let codec = Codec::for_config(&cfg).unwrap();
    let mut core = core_for(&cfg);
    let mut tcu = TcuStandIn::new(
        driveline_hil::can::map::CompiledMap::for_config(&cfg)
            .unwrap()
            .map,
        driveline_hil::plant::model::forcing::PiecewiseLinear::new(vec![(0.0, 100.0)]),
        FaultPlan::default(),
    );
    struct Frames(Vec<CanFrame>);
    impl NodeSink for Frames {
        fn send(&mut self, f: CanFrame) {
            self.0.push(f);
        }
    }
    let mut s = Frames(Vec::new());
    for k in 0..1000u64 {
        if k % 10 == 0 {
            core.receive(&tcu.frame_at(k as f64 * 1e-3).unwrap(), &mut s);
        }
        core.run_frame(true, &mut s);
    }
    assert_eq!(core.state(), NodeState::Fault);
    assert!(core.speeds().shaft_rpm.iter().all(|v| v.is_finite()));
    // The bus keeps being served: speed and status frames after the fault.
    let mut rx = driveline_hil::can::E2eReceiver::new();
    let status: Vec<_> =
        s.0.iter()
            .filter(|f| f.standard_id() == Some(status_id(&codec)))
            .map(|f| codec.decode_node_status(f, &mut rx).unwrap())
            .collect();
    assert_eq!(status.last().unwrap().state, NodeState::Fault);
}

/// Command to response in one frame: a command read at a wake-up acts in the
/// frame computed at that wake-up, and the speed frame sent at its end is
/// computed with it. Two twins run the same frames; at frame 40 (a speed
/// frame is due) one reads a throttle step, the other the old throttle.
#[test]
fn a_command_read_at_a_wake_up_acts_in_that_frame_and_its_speed_frame_carries_it() {
    use driveline_hil::plant::model::forcing::PiecewiseLinear;
    let cfg = load_embedded(&[]).unwrap();
    let codec = Codec::for_config(&cfg).unwrap();
    let speeds_id = codec.message(MessageKind::ShaftSpeeds).id();
    let map = || {
        driveline_hil::can::map::CompiledMap::for_config(&cfg)
            .unwrap()
            .map
    };
    // Equal up to 39 ms; one steps to full throttle at 40 ms.
    let (mut tcu_a, mut tcu_b) = (
        TcuStandIn::new(
            map(),
            PiecewiseLinear::new(vec![(0.0, 20.0), (0.039, 20.0), (0.04, 100.0)]),
            FaultPlan::default(),
        ),
        TcuStandIn::new(
            map(),
            PiecewiseLinear::new(vec![(0.0, 20.0)]),
            FaultPlan::default(),
        ),
    );
    let (mut a, mut b) = (core_for(&cfg), core_for(&cfg));
    struct Kept(Vec<CanFrame>);
    impl NodeSink for Kept {
        fn send(&mut self, f: CanFrame) {
            self.0.push(f);
        }
    }
    for k in 0..=40u64 {
        let (mut sa, mut sb) = (Kept(Vec::new()), Kept(Vec::new()));
        if k % 10 == 0 {
            let t = k as f64 * 1e-3;
            assert!(matches!(
                a.receive(&tcu_a.frame_at(t).unwrap(), &mut sa),
                RxOutcome::Accepted(_)
            ));
            assert!(matches!(
                b.receive(&tcu_b.frame_at(t).unwrap(), &mut sb),
                RxOutcome::Accepted(_)
            ));
        }
        let before = a.mean_torque_nm();
        a.run_frame(true, &mut sa);
        b.run_frame(true, &mut sb);
        let speeds = |s: &Kept| -> Vec<CanFrame> {
            s.0.iter()
                .copied()
                .filter(|f| f.standard_id() == Some(speeds_id))
                .collect()
        };
        if k < 40 {
            assert_eq!(a.throttle_pct(), b.throttle_pct(), "frame {k}");
            assert_eq!(speeds(&sa), speeds(&sb), "frame {k}");
            continue;
        }
        // The frame that read the step computed with it ...
        assert_eq!(a.throttle_pct(), 100.0);
        assert_eq!(b.throttle_pct(), 20.0);
        assert!(a.mean_torque_nm() > before && a.mean_torque_nm() > b.mean_torque_nm());
        assert!(a.speeds().shaft_rpm[0] > b.speeds().shaft_rpm[0]);
        // ... and its speed frames, sent at its end, are the ones computed with it.
        let (fa, fb) = (speeds(&sa), speeds(&sb));
        assert_eq!(fa.len(), 2, "both speed pages are due at frame 40");
        // A millisecond of the engine's torque lag moves the turbine by less
        // than the signal's 0.25 rpm, so the pages show it as the speeds the
        // core holds after the frame's steps, which differ in the twins.
        let mut rx = driveline_hil::can::E2eReceiver::new();
        let driveline_hil::can::SpeedsPage::Shaft(shaft) =
            codec.decode_speeds(&fa[0], &mut rx).unwrap()
        else {
            panic!("the shaft page goes first")
        };
        let rpm = shaft.turbine_speed_rpm;
        assert!(
            (rpm - a.speeds().shaft_rpm[0]).abs() <= 0.125,
            "the page encodes the speeds after the frame: {rpm} vs {:?}",
            a.speeds()
        );
        assert_ne!(a.speeds().shaft_rpm, b.speeds().shaft_rpm);
        assert_eq!(fb.len(), 2);
    }
}
