//! A flood of received frames faster than any CAN bus: the loop reads a
//! bounded number per period, keeps its deadlines and its controller, and
//! counts every frame it read.

use std::sync::atomic::AtomicBool;

use crossbeam::queue::ArrayQueue;
use driveline_hil::can::{Bus, BusCounters, CanFrame, NodeState, TxError};
use driveline_hil::config::load_embedded;
use driveline_hil::node::executive::{ExecSettings, Executive};
use driveline_hil::node::NodeCore;
use driveline_hil::rt::{MockClock, Nanos};

use driveline_hil::tools::tcu::{FaultPlan, TcuStandIn};

/// Never empty: after the node has sent (its speed pages, every 10 ms) one
/// controller command waits at the head of the queue; behind it, unknown ids
/// for ever.
struct Flood {
    tcu: TcuStandIn,
    t_s: f64,
    /// A command waits at the head of the receive queue.
    command_due: bool,
    counters: BusCounters,
    unknown_sent: u64,
    commands_sent: u64,
}

impl Bus for Flood {
    fn recv(&mut self) -> Option<CanFrame> {
        self.counters.rx_frames += 1;
        if self.command_due {
            self.command_due = false;
            self.commands_sent += 1;
            return self.tcu.frame_at(self.t_s);
        }
        self.unknown_sent += 1;
        // 0x7A5 is in no DBC message of the node.
        Some(CanFrame::from_parts(0x7A5, 8, [0xA5; 8]).unwrap())
    }
    fn send(&mut self, _: &CanFrame) -> Result<(), TxError> {
        // The controller answers on the node's cycle, ahead of the flood.
        self.counters.tx_frames += 1;
        self.t_s += 1e-3;
        self.command_due = true;
        Ok(())
    }
    fn counters(&self) -> BusCounters {
        self.counters
    }
    fn name(&self) -> &str {
        "flood"
    }
}

#[test]
fn a_flood_beyond_any_bus_is_read_within_budget_and_the_loop_keeps_its_frames() {
    let cfg = load_embedded(&[]).unwrap();
    let mut core = NodeCore::new(
        &cfg,
        driveline_hil::can::map::CompiledMap::for_config(&cfg)
            .unwrap()
            .map,
    )
    .unwrap();
    let thr = driveline_hil::plant::model::forcing::PiecewiseLinear::new(vec![(0.0, 30.0)]);
    let mut bus = Flood {
        tcu: TcuStandIn::new(
            driveline_hil::can::map::CompiledMap::for_config(&cfg)
                .unwrap()
                .map,
            thr,
            FaultPlan::default(),
        ),
        t_s: 0.0,
        command_due: true,
        counters: BusCounters::default(),
        unknown_sent: 0,
        commands_sent: 0,
    };
    let period = Nanos::from_micros(1000);
    let budget = ExecSettings::rx_budget_for(period);
    // One stall of 3 periods: that wake-up covers 3 periods and reads 3 budgets.
    let mut late = vec![Nanos(0); 1000];
    late[100] = Nanos(3_000_000);
    let mut clock = MockClock::new(Nanos(0)).with_lateness(late);
    let outbox = ArrayQueue::new(1 << 16);
    let frames = 500;
    let stats = Executive::new(ExecSettings {
        period,
        duration_frames: Some(frames),
        ..ExecSettings::default()
    })
    .run(
        &mut clock,
        &mut bus,
        &mut core,
        &outbox,
        &AtomicBool::new(false),
    );
    // Left unbounded, `run` would never return: every recv has a frame.
    let wakes = frames - stats.overruns;
    assert_eq!(stats.overruns, 3, "{stats:?}");
    assert_eq!(stats.frames, frames, "no frame skipped: {stats:?}");
    assert_eq!(
        stats.rx_budget_hits, wakes,
        "every wake-up reads its whole budget"
    );
    // What was read was counted, one by one: reads = budget per period covered.
    let read = budget * frames;
    assert_eq!(bus.unknown_sent + bus.commands_sent, read);
    assert_eq!(stats.node.ignored_unknown_id, bus.unknown_sent);
    assert_eq!(stats.node.commands_accepted, bus.commands_sent);
    assert!(stats.node.commands_accepted >= 40, "{stats:?}");
    assert_eq!(stats.node.command_timeouts, 0, "{stats:?}");
    assert_eq!(core.state(), NodeState::Running);
}

#[test]
fn the_receive_budget_covers_a_full_one_megabit_bus() {
    // 1 Mbit/s, shortest frame 47 bits: 21.3 frames per ms; twice, rounded up.
    assert_eq!(ExecSettings::rx_budget_for(Nanos::from_micros(1000)), 44);
    assert_eq!(ExecSettings::rx_budget_for(Nanos::from_micros(10_000)), 426);
    // Never below 8, however short the period.
    assert_eq!(ExecSettings::rx_budget_for(Nanos::from_micros(10)), 8);
}
