//! Telemetry over real iceoryx2 shared memory, in one process with an
//! injected clock: every frame reaches a subscriber with the core's own
//! values, step blocks and clunk events and status agree with the node, a
//! subscriber that never reads costs the loop nothing but its own old
//! samples, and publishing allocates nothing in the loop.

use std::sync::atomic::AtomicBool;

use crossbeam::queue::ArrayQueue;
use driveline_hil::can::{Bus, BusCounters, CanFrame, TxError};
use driveline_hil::config::{load_embedded, Override, RunConfig};
use driveline_hil::node::executive::{ExecSettings, Executive, Outgoing};
use driveline_hil::node::NodeCore;
use driveline_hil::plant::clunk::ClunkNotice;
use driveline_hil::rt::sched::RtReport;
use driveline_hil::rt::{MockClock, Nanos};

use driveline_hil::telemetry::payload::{state_code, CONTACT_COAST, CONTACT_DRIVE, CONTACT_GAP};
use driveline_hil::telemetry::subscriber::Streams;
use driveline_hil::telemetry::{
    ClunkSample, FrameSample, Received, StatusSample, TelemetryOptions, TelemetryPublisher,
    TelemetryQueues, TelemetrySubscriber, TelemetryTap,
};
use driveline_hil::tools::tcu::{scenario_throttle, FaultPlan, TcuStandIn};
use std::sync::Arc;

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

/// The controller stand-in every 10 wake-ups; sent frames are only counted.
struct TcuBus {
    tcu: TcuStandIn,
    wake: u64,
    delivered: bool,
    counters: BusCounters,
}

impl TcuBus {
    fn new(cfg: &RunConfig) -> Self {
        Self {
            tcu: TcuStandIn::new(
                driveline_hil::can::map::CompiledMap::for_config(cfg)
                    .unwrap()
                    .map,
                scenario_throttle(cfg),
                FaultPlan::default(),
            ),
            wake: 0,
            delivered: false,
            counters: BusCounters::default(),
        }
    }
}

impl Bus for TcuBus {
    fn recv(&mut self) -> Option<CanFrame> {
        if !self.delivered {
            self.delivered = true;
            if self.wake.is_multiple_of(10) {
                if let Some(f) = self.tcu.frame_at(self.wake as f64 * 1e-3) {
                    self.counters.rx_frames += 1;
                    return Some(f);
                }
            }
        }
        self.wake += 1;
        self.delivered = false;
        None
    }
    fn send(&mut self, _frame: &CanFrame) -> Result<(), TxError> {
        self.counters.tx_frames += 1;
        Ok(())
    }
    fn counters(&self) -> BusCounters {
        self.counters
    }
    fn name(&self) -> &str {
        "tcu"
    }
}

fn instance(name: &str) -> String {
    format!("test-{}-{name}", std::process::id())
}

struct Bench {
    cfg: RunConfig,
    core: NodeCore,
    bus: TcuBus,
    clock: MockClock,
    outbox: ArrayQueue<Outgoing>,
    tap: TelemetryTap,
    queues: Arc<TelemetryQueues>,
    publisher: TelemetryPublisher,
    closed: Vec<driveline_hil::plant::clunk::ClunkEvent>,
}

impl Bench {
    fn new(name: &str, steps: bool) -> Self {
        Self::with(name, steps, &[])
    }

    /// A bench whose config has `overrides`.
    fn with(name: &str, steps: bool, overrides: &[Override]) -> Self {
        let cfg = load_embedded(overrides).unwrap();
        let core = NodeCore::new(
            &cfg,
            driveline_hil::can::map::CompiledMap::for_config(&cfg)
                .unwrap()
                .map,
        )
        .unwrap();
        let queues = Arc::new(TelemetryQueues::new(steps));
        let tap = TelemetryTap::new(
            &cfg,
            &TelemetryOptions {
                instance: instance(name),
                steps,
                interface: "tcu".into(),
            },
            &RtReport::default(),
            queues.clone(),
        )
        .unwrap();
        // The publisher thread's half, pumped here between runs.
        let publisher = TelemetryPublisher::create(&instance(name), queues.clone()).unwrap();
        Self {
            bus: TcuBus::new(&cfg),
            cfg,
            core,
            clock: MockClock::new(Nanos(1_000_000_000)),
            outbox: ArrayQueue::new(1 << 16),
            tap,
            queues,
            publisher,
            closed: Vec::new(),
        }
    }

    /// Runs `frames` more frames.
    fn run(&mut self, frames: u64) {
        self.run_counting(frames);
    }

    /// Runs `frames` more frames; returns the allocations in the loop (the
    /// publisher's pump after it is not counted).
    fn run_counting(&mut self, frames: u64) -> u64 {
        let mut ex = Executive::new(ExecSettings {
            period: Nanos::from_micros(1000),
            duration_frames: Some(frames),
            ..ExecSettings::default()
        });
        let stop = AtomicBool::new(false);
        let (_, allocs) = counting_alloc::allocations_in(|| {
            ex.run_observed(
                &mut self.clock,
                &mut self.bus,
                &mut self.core,
                &self.outbox,
                &mut self.tap,
                &stop,
            )
        });
        self.publisher.pump();
        while let Some(item) = self.outbox.pop() {
            if let Outgoing::Clunk(ClunkNotice::Closed(ev)) = item {
                self.closed.push(ev);
            }
        }
        allocs
    }
}

#[derive(Default)]
struct Got {
    frames: Vec<FrameSample>,
    step_rows: Vec<(u64, u32, f64, f64)>,
    clunk: Vec<ClunkSample>,
    status: Vec<StatusSample>,
}

fn drain(sub: &mut TelemetrySubscriber, got: &mut Got) {
    sub.drain(|r| match r {
        Received::Frame(f) => got.frames.push(*f),
        Received::Steps(b) => {
            let last = (b.n_steps as usize).saturating_sub(1);
            got.step_rows.push((
                b.frame_index,
                b.n_steps,
                b.rows[last].t_s,
                b.rows[last].omega_rad_s[0],
            ));
        }
        Received::Clunk(c) => got.clunk.push(*c),
        Received::Status(s) => got.status.push(*s),
    })
    .unwrap();
}

#[test]
fn every_frame_step_event_and_status_reaches_a_subscriber() {
    let mut bench = Bench::new("all", true);
    let mut sub = TelemetrySubscriber::create(
        &instance("all"),
        "test",
        Streams {
            steps: true,
            ..Streams::DEFAULT
        },
    )
    .unwrap();
    let mut got = Got::default();
    // Through the tip-out and its clunks (0.73–1.1 s), reading every 100 frames.
    for _ in 0..13 {
        bench.run(100);
        drain(&mut sub, &mut got);
    }
    let counts = sub.counts();
    assert_eq!(counts.frames.received, 1300);
    assert_eq!(counts.frames.lost, 0);
    let indices: Vec<u64> = got.frames.iter().map(|f| f.frame_index).collect();
    assert_eq!(indices, (0..1300).collect::<Vec<_>>());

    // The newest sample is the core's own state.
    let last = got.frames.last().unwrap();
    let st = bench.core.stepper();
    assert_eq!(last.sim_time_s, st.time_s());
    let n = bench.cfg.model.powertrain.coordinates.len();
    assert_eq!(usize::from(last.n_coords), n);
    for i in 0..n {
        assert_eq!(last.omega_rad_s[i], st.omega(i));
        assert_eq!(last.theta_rad[i], st.theta_abs(i));
    }
    assert_eq!(last.mean_torque_nm, bench.core.mean_torque_nm());
    assert_eq!(last.node_state, state_code(bench.core.state()));
    for (m, c) in st.contact().iter().enumerate() {
        assert_eq!(last.mesh_x_rel_m[m], st.x_rel_m(m));
        assert!([CONTACT_GAP, CONTACT_DRIVE, CONTACT_COAST].contains(&last.mesh_contact[m]));
        let _ = c;
    }
    // Every frame's steps, 100 of them, ending at the frame's own time and speed.
    assert_eq!(got.step_rows.len(), 1300);
    for (row, frame) in got.step_rows.iter().zip(&got.frames) {
        assert_eq!(row.0, frame.frame_index);
        assert_eq!(row.1, 100);
        assert_eq!(row.2, frame.sim_time_s);
        assert_eq!(row.3, frame.omega_rad_s[0]);
    }
    // Every closed clunk event, with the node's values.
    assert!(
        !bench.closed.is_empty(),
        "the run must pass the tip-out clunks"
    );
    assert_eq!(got.clunk.len(), bench.closed.len());
    for (s, ev) in got.clunk.iter().zip(&bench.closed) {
        assert_eq!(s.index, ev.index);
        assert_eq!(s.t_s, ev.t_s);
        assert_eq!(s.impact_velocity_m_s, ev.impact_velocity_m_s);
        assert_eq!(s.rebounds, ev.rebounds);
        assert_eq!(usize::from(s.mesh), ev.mesh);
    }
    // Status at 10 Hz (frames 0, 100, …, 1200), and one more as each of the
    // 13 runs stops, at its last frame, with the counters it ends on.
    assert_eq!(got.status.len(), 26);
    let s = got.status.last().unwrap();
    assert_eq!(s.frame_index, 1299);
    assert_eq!(s.frames, bench.core.counters().frames);
    assert_eq!(s.commands_accepted, bench.core.counters().commands_accepted);
    assert_eq!(s.clunk_events, bench.core.counters().clunk_events);
    assert_eq!(s.meshes(), vec!["transmission", "final_drive"]);
    assert_eq!(s.coordinates().len(), n);
    // The paper's car: no clutch, converter or gearbox, so no slot in use and
    // none of their channels for a logger (tests/telemetry_clutches.rs has a car with all three).
    assert!(s.clutches().is_empty());
    assert!(!s.has_converter() && !s.has_gearbox());
    assert_eq!(
        (
            last.n_clutches,
            last.gear,
            last.requested_gear,
            last.shift_phase
        ),
        (0, 0, 0, 0)
    );
    assert_eq!(last.converter_speed_ratio, 0.0);
    assert_eq!(s.telemetry_dropped, 0);
    assert!(s.commands_accepted >= 120, "{}", s.commands_accepted);
    assert_eq!(bench.queues.dropped(), 0);
}

#[test]
fn a_subscriber_that_never_reads_loses_only_its_own_oldest_samples() {
    let mut bench = Bench::new("stalled", false);
    let mut stalled =
        TelemetrySubscriber::create(&instance("stalled"), "stalled", Streams::DEFAULT).unwrap();
    // Three times its buffer, never read during the run: the loop neither
    // blocks nor fails to publish.
    for _ in 0..30 {
        bench.run(100);
    }
    assert_eq!(bench.queues.dropped(), 0);
    assert_eq!(bench.core.frame_index(), 3000);
    let mut got = Got::default();
    drain(&mut stalled, &mut got);
    let buffer = driveline_hil::telemetry::ipc::FRAME_BUFFER as u64;
    assert_eq!(got.frames.len() as u64, buffer);
    // What it kept is the newest second, in order.
    assert_eq!(got.frames.first().unwrap().frame_index, 3000 - buffer);
    assert_eq!(got.frames.last().unwrap().frame_index, 2999);
    // A later sample after the gap is counted as such.
    bench.run(10);
    drain(&mut stalled, &mut got);
    assert_eq!(stalled.counts().frames.lost, 0);
    assert_eq!(got.frames.last().unwrap().frame_index, 3009);
}

#[test]
fn publishing_allocates_nothing_in_the_loop() {
    let mut bench = Bench::new("alloc", true);
    let mut sub = TelemetrySubscriber::create(
        &instance("alloc"),
        "test",
        Streams {
            steps: true,
            ..Streams::DEFAULT
        },
    )
    .unwrap();
    let mut got = Got::default();
    // The loop's half (the tap) must not allocate; the publisher pumps outside
    // the counted region, as its own thread does in a session.
    bench.run(50);
    drain(&mut sub, &mut got);
    let mut allocs = 0;
    for _ in 0..5 {
        allocs += bench.run_counting(250);
        drain(&mut sub, &mut got);
    }
    assert!(
        !bench.closed.is_empty(),
        "the run must pass the tip-out clunks"
    );
    assert_eq!(got.clunk.len(), bench.closed.len());
    assert_eq!(sub.counts().frames.received, 1300);
    assert_eq!(allocs, 0, "{allocs} allocations in 1250 published frames");
}

/// Every floating-point field of every sample a subscriber can get.
fn all_finite(got: &AllGot) -> Result<(), String> {
    let bad = |what: &str, i: u64, v: f64| Err(format!("{what} {i}: {v}"));
    for f in &got.frames {
        let vals = f
            .theta_rad
            .iter()
            .chain(&f.omega_rad_s)
            .chain(&f.shaft_twist_rad)
            .chain(&f.mesh_x_rel_m)
            .chain(&f.mesh_v_rel_m_s)
            .chain(&f.clutch_slip_rad_s)
            .chain(&f.clutch_torque_nm)
            .chain(&f.clutch_capacity_nm)
            .chain([
                &f.sim_time_s,
                &f.engine_torque_nm,
                &f.mean_torque_nm,
                &f.throttle_pct,
                &f.wake_latency_us,
                &f.compute_us,
                &f.converter_speed_ratio,
                &f.converter_pump_nm,
                &f.converter_turbine_nm,
            ]);
        for &v in vals {
            if !v.is_finite() {
                return bad("frame", f.frame_index, v);
            }
        }
    }
    for b in &got.blocks {
        for row in &b.rows[..b.n_steps as usize] {
            for &v in row
                .omega_rad_s
                .iter()
                .chain(&row.mesh_x_rel_m)
                .chain([&row.t_s, &row.engine_torque_nm])
            {
                if !v.is_finite() {
                    return bad("step block of frame", b.frame_index, v);
                }
            }
        }
    }
    for c in &got.clunk {
        for v in [
            c.t_s,
            c.impact_velocity_m_s,
            c.severity_j,
            c.last_impact_t_s,
        ] {
            if !v.is_finite() {
                return bad("clunk event", u64::from(c.index), v);
            }
        }
    }
    for st in &got.status {
        for v in [
            st.sim_time_s,
            st.uptime_s,
            st.wake_latency_max_us,
            st.compute_max_us,
        ] {
            if !v.is_finite() {
                return bad("status of frame", st.frame_index, v);
            }
        }
    }
    Ok(())
}

/// Whole samples, step blocks included.
#[derive(Default)]
struct AllGot {
    frames: Vec<FrameSample>,
    blocks: Vec<Box<driveline_hil::telemetry::payload::StepBlock>>,
    clunk: Vec<ClunkSample>,
    status: Vec<StatusSample>,
}

#[test]
fn a_run_away_state_is_published_as_a_fault_and_never_as_a_nan() {
    // A throttle map with an absurd torque: the scenario's tip-in drives the
    // state to infinity (tests/node_loop.rs has the same on the bus side).
    let runaway = [Override {
        name: "engine.throttle.map.2.1".into(),
        value: "1.7e308".into(),
    }];
    let mut bench = Bench::with("runaway", true, &runaway);
    // Full throttle from the start: the absurd end of the map.
    bench.bus.tcu = TcuStandIn::new(
        driveline_hil::can::map::CompiledMap::for_config(&bench.cfg)
            .unwrap()
            .map,
        driveline_hil::plant::model::forcing::PiecewiseLinear::new(vec![(0.0, 100.0)]),
        FaultPlan::default(),
    );
    let mut sub = TelemetrySubscriber::create(
        &instance("runaway"),
        "test",
        Streams {
            steps: true,
            ..Streams::DEFAULT
        },
    )
    .unwrap();
    let mut got = AllGot::default();
    for _ in 0..13 {
        bench.run(100);
        sub.drain(|r| match r {
            Received::Frame(f) => got.frames.push(*f),
            Received::Steps(b) => got.blocks.push(Box::new(*b)),
            Received::Clunk(c) => got.clunk.push(*c),
            Received::Status(s) => got.status.push(*s),
        })
        .unwrap();
    }
    assert_eq!(
        bench.core.state(),
        driveline_hil::can::NodeState::Fault,
        "the override must make the state run away"
    );
    // The frame that found the state non-finite says so itself: caught
    // within that frame, and every frame after it says fault too.
    let first = got
        .frames
        .iter()
        .position(|f| f.fault != 0)
        .expect("a frame sample with the fault");
    assert!(first > 0, "the run must start healthy");
    assert!(got.frames[first..]
        .iter()
        .all(|f| f.fault != 0 && f.node_state == state_code(driveline_hil::can::NodeState::Fault)));
    let last = got.status.last().unwrap();
    assert_ne!(last.fault, 0, "the status names the fault");
    all_finite(&got).unwrap();
}
