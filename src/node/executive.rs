//! The fixed-step real-time executive: absolute deadlines, non-blocking CAN,
//! one [`NodeCore`] frame per deadline, and a documented catch-up policy.
//!
//! # The loop (per deadline)
//! 1. sleep until the absolute deadline (`Clock::sleep_until`); wake-up
//!    latency = wake − deadline goes into a histogram;
//! 2. drain the received frames without blocking (commands take effect in the
//!    frame computed next), up to a budget per period (below);
//! 3. compute the frame(s) (see below), sending clunk frames at once and the
//!    periodic frames on their cycle, through a non-blocking bus;
//! 4. compute time = end − wake goes into a second histogram; the next deadline
//!    is the previous one plus whole periods, so timing never drifts.
//!
//! # Overruns and catch-up
//! A wake-up later than the *next* deadline means deadlines were missed; each
//! is counted as an overrun (never a panic). The simulation stays locked to
//! the wall clock by **catching up**: the missed frames are computed back to
//! back at once (a frame costs a small fraction of a period), with their clunk
//! frames sent, but the periodic speed and status frames sent once, after the
//! last of them, with the latest values, so the controller never gets a burst
//! of stale speeds. Commands read in that wake-up act from the burst's first
//! frame but count, for the command timeout, as read at its last: a stall of
//! the node never looks like a silent controller. If more
//! than `catch_up_max` frames were missed (a stall of the whole machine), only
//! that many are computed and the rest are **skipped**: counted, and the
//! simulation falls behind the wall clock by that much instead of spending
//! seconds catching up. Skipped frames do not change the simulation itself (it
//! still advances one frame per computed frame), so a record replays exactly.
//!
//! # Receive budget
//! A wake-up reads at most `rx_per_period` frames for each period it
//! covers. The default is twice what a classic CAN bus at its top rate of
//! 1 Mbit/s can carry in a period (shortest frame plus interframe space: 47
//! bits), so on any real bus every frame is read at the wake-up after it
//! arrives, and a flood of unknown ids at full bus load is read and counted
//! whole. Only a sender faster than any bus (a process flooding vcan) hits
//! the budget: the loop then keeps its deadlines instead of reading for ever
//! (a reader as fast as the writer never finds the socket empty); the rest
//! waits in the socket's buffer, which the kernel drops from when it is full.
//! Each wake-up that reads its whole budget is counted (`rx_budget_hits`).
//!
//! Nothing in the loop allocates, locks or blocks: the bus is non-blocking,
//! outputs for logging go into a fixed-capacity lock-free queue ([`Outbox`])
//! whose overflow is counted, and the histograms are sized before the loop.
//!
//! # Observers
//! A [`FrameObserver`] (telemetry) sees every computed frame, with its own
//! compute time and the loop's counters, every closed clunk event and, if it
//! asks, every internal step. It is called in the loop, so it must not block
//! or allocate either; [`NoObserver`] is the empty one.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crossbeam::queue::ArrayQueue;
use serde::Serialize;

use crate::can::{Bus, BusCounters, CanFrame};
use crate::node::{NodeCore, NodeCounters, NodeSink};
use crate::plant::clunk::ClunkNotice;
use crate::rt::clock::{Clock, Nanos};
use crate::rt::stats::{Histogram, LatencySummary};

/// Settings of the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExecSettings {
    /// Frame period.
    pub period: Nanos,
    /// Stop after this many deadlines (`None`: until stopped).
    pub duration_frames: Option<u64>,
    /// Most missed frames computed in one catch-up; the rest are skipped.
    pub catch_up_max: u64,
    /// Histogram buckets, µs (cyclictest's `-h`); larger values count as overflow.
    pub histogram_us: usize,
    /// Most frames read per period a wake-up covers (see the module docs).
    pub rx_per_period: u64,
}

impl ExecSettings {
    /// Twice the frames a classic CAN bus at 1 Mbit/s carries in `period`:
    /// its shortest frame with interframe space is 47 bits. At least 8.
    pub fn rx_budget_for(period: Nanos) -> u64 {
        const BUS_BITS_PER_S: u64 = 1_000_000;
        const SHORTEST_FRAME_BITS: u64 = 47;
        let per_period = (period.0 * BUS_BITS_PER_S).div_ceil(SHORTEST_FRAME_BITS * 1_000_000_000);
        (2 * per_period).max(8)
    }
}

impl Default for ExecSettings {
    fn default() -> Self {
        Self {
            period: Nanos::from_micros(1000),
            duration_frames: None,
            catch_up_max: 100,
            histogram_us: 20_000,
            rx_per_period: Self::rx_budget_for(Nanos::from_micros(1000)),
        }
    }
}

/// Something the loop hands to the logging side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outgoing {
    /// A command accepted, taking effect at this frame.
    Command(u64, CanFrame),
    /// A frame sent during this frame.
    Sent(u64, CanFrame),
    /// A clunk event opened or closed.
    Clunk(ClunkNotice),
    /// A frame computed without its periodic frames (catch-up).
    Quiet(u64),
}

/// The fixed-capacity, lock-free queue from the loop to the logging side.
pub type Outbox = Arc<ArrayQueue<Outgoing>>;

/// Timing statistics of a run, in the shape `--stats-json` writes.
#[derive(Debug, Clone, Serialize)]
pub struct RunStats {
    /// Frames computed.
    pub frames: u64,
    /// Deadlines missed.
    pub overruns: u64,
    /// Wake-ups that found one deadline or more already missed (one stall
    /// of the machine is one such wake-up, however many deadlines it cost).
    pub overrun_wakes: u64,
    /// Frames skipped by the catch-up limit.
    pub skipped_frames: u64,
    /// Frame period, µs.
    pub frame_period_us: f64,
    /// Wake-up latency, µs.
    pub wake_latency_us: LatencySummary,
    /// Compute time per wake-up (all frames computed in it), µs.
    pub compute_us: LatencySummary,
    /// Node counters.
    pub node: NodeCounters,
    /// Bus counters.
    pub bus: BusCounters,
    /// Items the outbox could not take (would be lost from the record).
    pub outbox_dropped: u64,
    /// Wake-ups that read their whole receive budget (frames may still be waiting).
    pub rx_budget_hits: u64,
}

/// What the loop tells its observer about one computed frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameInfo {
    /// Index of the frame just computed.
    pub frame_index: u64,
    /// Wake-up latency of the wake-up that computed it, ns.
    pub wake_latency_ns: u64,
    /// Compute time of this frame alone, ns.
    pub compute_ns: u64,
    /// Frames still to compute in this wake-up (catch-up), 0 normally.
    pub catch_up_remaining: u64,
    /// Loop start, on the loop's clock.
    pub started: Nanos,
    /// Now, on the loop's clock.
    pub now: Nanos,
    /// Deadlines missed so far.
    pub overruns: u64,
    /// Frames skipped so far.
    pub skipped_frames: u64,
    /// Outbox items dropped so far.
    pub outbox_dropped: u64,
    /// The bus's counters.
    pub bus: BusCounters,
}

/// Sees what the loop computes (telemetry). Called in the loop: must neither
/// block nor allocate.
pub trait FrameObserver {
    /// Whether [`FrameObserver::step`] is wanted.
    fn wants_steps(&self) -> bool {
        false
    }
    /// One internal step of the frame being computed.
    fn step(&mut self, _stepper: &crate::plant::solver::Stepper) {}
    /// A clunk event closed (its burst is over) during frame `frame_index`.
    fn clunk_closed(&mut self, _event: &crate::plant::clunk::ClunkEvent, _frame_index: u64) {}
    /// A frame was computed.
    fn frame(&mut self, _core: &NodeCore, _info: &FrameInfo) {}
    /// The loop has stopped; `last` is its last computed frame. Called once,
    /// outside the loop: the place for a final status with the counters the
    /// run ends on.
    fn stopped(&mut self, _core: &NodeCore, _last: &FrameInfo) {}
}

/// The observer that observes nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoObserver;

impl FrameObserver for NoObserver {}

struct LoopSink<'a, B: Bus, O: FrameObserver> {
    bus: &'a mut B,
    outbox: &'a ArrayQueue<Outgoing>,
    observer: &'a mut O,
    frame: u64,
    dropped: &'a mut u64,
}

impl<B: Bus, O: FrameObserver> LoopSink<'_, B, O> {
    fn push(&mut self, item: Outgoing) {
        if self.outbox.push(item).is_err() {
            *self.dropped += 1;
        }
    }
}

impl<B: Bus, O: FrameObserver> NodeSink for LoopSink<'_, B, O> {
    fn send(&mut self, frame: CanFrame) {
        // Failures are counted by the bus; the loop never waits for it.
        let _ = self.bus.send(&frame);
        self.push(Outgoing::Sent(self.frame, frame));
    }
    fn clunk(&mut self, notice: ClunkNotice) {
        if let ClunkNotice::Closed(ev) = &notice {
            self.observer.clunk_closed(ev, self.frame);
        }
        self.push(Outgoing::Clunk(notice));
    }
    fn wants_steps(&self) -> bool {
        self.observer.wants_steps()
    }
    fn step(&mut self, stepper: &crate::plant::solver::Stepper) {
        self.observer.step(stepper);
    }
    fn accepted(&mut self, frame_index: u64, frame: &CanFrame) {
        self.push(Outgoing::Command(frame_index, *frame));
    }
    fn quiet(&mut self, frame_index: u64) {
        self.push(Outgoing::Quiet(frame_index));
    }
}

/// The executive: owns the histograms, borrows everything else.
pub struct Executive {
    settings: ExecSettings,
    wake: Histogram,
    compute: Histogram,
    overruns: u64,
    overrun_wakes: u64,
    skipped: u64,
    outbox_dropped: u64,
    rx_budget_hits: u64,
}

impl Executive {
    /// Sizes everything the loop touches.
    pub fn new(settings: ExecSettings) -> Self {
        Self {
            settings,
            wake: Histogram::new(settings.histogram_us),
            compute: Histogram::new(settings.histogram_us),
            overruns: 0,
            overrun_wakes: 0,
            skipped: 0,
            outbox_dropped: 0,
            rx_budget_hits: 0,
        }
    }

    /// Runs until `stop` is set or the duration is reached (checked every frame).
    pub fn run<C: Clock, B: Bus>(
        &mut self,
        clock: &mut C,
        bus: &mut B,
        core: &mut NodeCore,
        outbox: &ArrayQueue<Outgoing>,
        stop: &AtomicBool,
    ) -> RunStats {
        self.run_observed(clock, bus, core, outbox, &mut NoObserver, stop)
    }

    /// [`Executive::run`], with an observer (telemetry) told of every frame.
    pub fn run_observed<C: Clock, B: Bus, O: FrameObserver>(
        &mut self,
        clock: &mut C,
        bus: &mut B,
        core: &mut NodeCore,
        outbox: &ArrayQueue<Outgoing>,
        observer: &mut O,
        stop: &AtomicBool,
    ) -> RunStats {
        let period = self.settings.period.0;
        let started = clock.now();
        let mut deadline = started.0 + period;
        let mut deadlines = 0u64;
        let mut last: Option<FrameInfo> = None;
        while !stop.load(Ordering::Relaxed)
            && self.settings.duration_frames.is_none_or(|d| deadlines < d)
        {
            clock.sleep_until(Nanos(deadline));
            let wake = clock.now().0;
            let late = wake.saturating_sub(deadline);
            self.wake.record_ns(late);
            // Deadlines after this one that have passed as well.
            let missed = late / period;
            self.overruns += missed;
            self.overrun_wakes += u64::from(missed > 0);
            let catch_up = missed.min(self.settings.catch_up_max);
            self.skipped += missed - catch_up;
            let (overruns, skipped) = (self.overruns, self.skipped);
            let mut sink = LoopSink {
                bus,
                outbox,
                observer,
                frame: core.frame_index(),
                dropped: &mut self.outbox_dropped,
            };
            core.begin_wake(catch_up);
            let budget = self.settings.rx_per_period.saturating_mul(1 + catch_up);
            let mut read = 0u64;
            while read < budget {
                let Some(frame) = sink.bus.recv() else { break };
                core.receive(&frame, &mut sink);
                read += 1;
            }
            // Without peeking: a wake-up that read exactly its budget and
            // emptied the socket counts too (no real bus gets near it).
            if read == budget {
                self.rx_budget_hits += 1;
            }
            let mut frame_start = wake;
            for k in 0..=catch_up {
                sink.frame = core.frame_index();
                core.run_frame(k == catch_up, &mut sink);
                let now = clock.now().0;
                let info = FrameInfo {
                    frame_index: sink.frame,
                    wake_latency_ns: late,
                    compute_ns: now.saturating_sub(frame_start),
                    catch_up_remaining: catch_up - k,
                    started,
                    now: Nanos(now),
                    overruns,
                    skipped_frames: skipped,
                    outbox_dropped: *sink.dropped,
                    bus: sink.bus.counters(),
                };
                sink.observer.frame(core, &info);
                last = Some(info);
                frame_start = now;
            }
            let compute_ns = clock.now().0.saturating_sub(wake);
            self.compute.record_ns(compute_ns);
            core.note_timing(
                self.overruns,
                u32::try_from(compute_ns / 1_000).unwrap_or(u32::MAX),
            );
            deadline += period * (1 + missed);
            deadlines += 1 + missed;
        }
        if let Some(info) = last {
            observer.stopped(core, &info);
        }
        self.stats(core, bus)
    }

    /// The statistics so far.
    pub fn stats<B: Bus>(&self, core: &NodeCore, bus: &B) -> RunStats {
        RunStats {
            frames: core.counters().frames,
            overruns: self.overruns,
            overrun_wakes: self.overrun_wakes,
            skipped_frames: self.skipped,
            frame_period_us: self.settings.period.0 as f64 / 1e3,
            wake_latency_us: self.wake.summary(),
            compute_us: self.compute.summary(),
            node: core.counters(),
            bus: bus.counters(),
            outbox_dropped: self.outbox_dropped,
            rx_budget_hits: self.rx_budget_hits,
        }
    }
}

/// The end-of-run report, cyclictest-like.
pub fn describe(s: &RunStats) -> String {
    let w = &s.wake_latency_us;
    let c = &s.compute_us;
    let n = &s.node;
    let b = &s.bus;
    format!(
        "frames {} ({} µs), overruns {} (in {} wake-ups), skipped {}\n\
         wake-up latency µs: min {:.1} avg {:.1} p50 {:.0} p99 {:.0} max {:.1} (overflow {})\n\
         compute per wake-up µs: min {:.1} avg {:.1} p50 {:.0} p99 {:.0} max {:.1}\n\
         commands accepted {}, rejected: length {} crc {} repeated {} skipped {} range {}; unknown ids {}; timeouts {}; gear requests refused {}\n\
         clunk events {}; frames sent {}; bus: rx {} tx {} queue-full {} tx-errors {} error-frames {} bus-off {} down {} reconnects {} rx-dropped {}; rx budget hits {}; log dropped {}\n",
        s.frames,
        s.frame_period_us,
        s.overruns,
        s.overrun_wakes,
        s.skipped_frames,
        w.min,
        w.avg,
        w.p50,
        w.p99,
        w.max,
        w.overflow,
        c.min,
        c.avg,
        c.p50,
        c.p99,
        c.max,
        n.commands_accepted,
        n.rejected_wrong_length,
        n.rejected_bad_crc,
        n.rejected_repeated_counter,
        n.rejected_skipped_counter,
        n.rejected_out_of_range,
        n.ignored_unknown_id,
        n.command_timeouts,
        n.gear_requests_refused,
        n.clunk_events,
        n.frames_sent,
        b.rx_frames,
        b.tx_frames,
        b.tx_queue_full,
        b.tx_errors,
        b.error_frames,
        b.bus_off,
        b.interface_down,
        b.reconnects,
        b.rx_dropped,
        s.rx_budget_hits,
        s.outbox_dropped
    )
}
