//! A transmission-controller stand-in on any signal map: the map's command
//! messages (`TCU_ThrottleCmd` on our own) with valid counters and
//! checksums along a throttle profile and torque requests, with switches to
//! inject faults; and a check of every frame the node sends, by the same map.
//!
//! The embedded default (`driveline run` without CAN) and `driveline tcu` both
//! use it; it is pure (time in, frame out), so tests drive it directly.
//! [`crate::tools::live_sweep`] plays the offline tip-in-rate sweep against a live node
//! (`driveline tcu --sweep-rate`).

use crate::can::map::{CompiledMap, MessageId, RxState, TxTrigger};
use crate::can::signal::MAX_PAYLOAD_LEN;
use crate::can::{CanFrame, ClunkFlank, ClunkMesh, ClunkSided, NodeState};
use crate::config::RunConfig;
use crate::plant::model::forcing::PiecewiseLinear;
use crate::quantity::{Command, CommandValues, Quantity, QuantityValues};

/// A closed time window `[from_s, to_s]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Start, s.
    pub from_s: f64,
    /// End, s.
    pub to_s: f64,
}

impl Window {
    fn contains(&self, t: f64) -> bool {
        t >= self.from_s && t <= self.to_s
    }
}

impl std::str::FromStr for Window {
    type Err = String;
    /// `FROM:TO` in seconds.
    fn from_str(s: &str) -> Result<Self, String> {
        let (a, b) = s
            .split_once(':')
            .ok_or_else(|| format!("`{s}` is not FROM:TO (seconds)"))?;
        let parse = |x: &str| x.trim().parse::<f64>().map_err(|e| format!("`{x}`: {e}"));
        let w = Window {
            from_s: parse(a)?,
            to_s: parse(b)?,
        };
        if !(w.from_s.is_finite() && w.to_s.is_finite() && w.from_s <= w.to_s) {
            return Err(format!("`{s}`: FROM must be ≤ TO, both finite"));
        }
        Ok(w)
    }
}

/// Faults to inject, each over time windows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaultPlan {
    /// Corrupt the CRC.
    pub bad_crc: Vec<Window>,
    /// Repeat the previous counter.
    pub frozen_counter: Vec<Window>,
    /// Jump the counter by two.
    pub skipped_counter: Vec<Window>,
    /// Send one byte short.
    pub wrong_length: Vec<Window>,
    /// Send nothing.
    pub silence: Vec<Window>,
    /// Send a throttle request beyond the DBC range (valid counter and CRC).
    pub out_of_range: Vec<Window>,
}

fn any(ws: &[Window], t: f64) -> bool {
    ws.iter().any(|w| w.contains(t))
}

/// A torque request the stand-in makes over a time window: the
/// controller's intervention (a limit during a shift, say).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueRequest {
    /// When.
    pub window: Window,
    /// The torque asked for, N·m.
    pub torque_nm: f64,
}

impl std::str::FromStr for TorqueRequest {
    type Err = String;
    /// `FROM:TO:NM`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (w, nm) = s
            .rsplit_once(':')
            .ok_or_else(|| format!("`{s}` is not FROM:TO:NM (seconds, seconds, N·m)"))?;
        let torque_nm: f64 = nm.trim().parse().map_err(|e| format!("`{nm}`: {e}"))?;
        if !torque_nm.is_finite() {
            return Err(format!("`{s}`: NM must be finite"));
        }
        Ok(Self {
            window: w.parse()?,
            torque_nm,
        })
    }
}

/// The stand-in: the command messages of a signal map along a throttle
/// profile and torque requests, with their counters and checksums, and
/// faults injected the way a broken sender of that matrix would show them.
#[derive(Debug, Clone)]
pub struct TcuStandIn {
    map: CompiledMap,
    /// Per command message: the next counter value and when it is due, s.
    counters: Vec<u32>,
    due_s: Vec<f64>,
    profile: PiecewiseLinear,
    requests: Vec<TorqueRequest>,
    /// Gear requests `(from t_s, gear)` in time order (none: no gear command sent).
    gears: Vec<(f64, u8)>,
    /// The commanded clutch's capacity over time, N·m (none: no clutch command sent).
    clutch: Option<PiecewiseLinear>,
    faults: FaultPlan,
    sent: u64,
}

/// The stand-in's send period: the shortest cycle of the map's command
/// messages (10 ms for one without a cycle).
pub fn command_period_s(map: &CompiledMap) -> f64 {
    let shortest = map
        .rx
        .iter()
        .map(|m| m.cycle_ms)
        .filter(|c| *c > 0.0)
        .fold(f64::INFINITY, f64::min);
    if shortest.is_finite() {
        shortest * 1e-3
    } else {
        0.01
    }
}

impl TcuStandIn {
    /// A controller sending `map`'s command messages: the throttle along
    /// `profile` (throttle % over time, s), no torque request.
    pub fn new(map: CompiledMap, profile: PiecewiseLinear, faults: FaultPlan) -> Self {
        let n = map.rx.len();
        Self {
            map,
            counters: vec![0; n],
            due_s: vec![0.0; n],
            profile,
            requests: Vec::new(),
            gears: Vec::new(),
            clutch: None,
            faults,
            sent: 0,
        }
    }

    /// The same, requesting gears: `(from t_s, gear)` in time order (a map
    /// with a gear request, whose message this sends although it is optional).
    pub fn with_gears(mut self, gears: Vec<(f64, u8)>) -> Self {
        self.gears = gears;
        self
    }

    /// The same, commanding the clutch capacity along `profile` (N·m over
    /// time, s; a map with a clutch command, whose message this sends
    /// although it is optional).
    pub fn with_clutch_capacity(mut self, profile: PiecewiseLinear) -> Self {
        self.clutch = Some(profile);
        self
    }

    /// Whether the stand-in sends command message `i`: every one that is
    /// not optional, and an optional one that carries a gear request or a
    /// clutch capacity it has.
    fn sends(&self, i: usize) -> bool {
        let m = &self.map.rx[i];
        let carries = |c: Command| m.signals.iter().any(|s| s.command == c);
        !m.optional
            || (!self.gears.is_empty() && carries(Command::GearRequest))
            || (self.clutch.is_some() && carries(Command::ClutchCapacityNm))
    }

    /// The same, asking for `requests` as well (a map with a torque request).
    pub fn with_requests(mut self, requests: Vec<TorqueRequest>) -> Self {
        self.requests = requests;
        self
    }

    /// The map it speaks.
    pub fn map(&self) -> &CompiledMap {
        &self.map
    }

    /// The throttle asked for at `t_s`, %.
    pub fn throttle_at(&self, t_s: f64) -> f64 {
        self.profile.at(t_s).clamp(0.0, 100.0)
    }

    /// The commands at `t_s`: the throttle, and a torque request if one is
    /// active then (else a request of 0 N·m, not active).
    pub fn commands_at(&self, t_s: f64) -> CommandValues {
        let mut v = CommandValues::default();
        v.set(Command::ThrottlePct, self.throttle_at(t_s));
        let request = self.requests.iter().find(|r| r.window.contains(t_s));
        let nm = request.map_or(0.0, |r| r.torque_nm);
        v.set(Command::TorqueRequestNm, nm);
        if let Some(reference) = self.map.torque.reference_nm {
            v.set(Command::TorqueRequestPct, nm / reference * 100.0);
        }
        v.set(
            Command::RequestActive,
            f64::from(u8::from(request.is_some())),
        );
        // The last gear asked for by then; 0 (no request) before the first.
        let gear = self.gears.iter().rev().find(|g| g.0 <= t_s + 5e-4);
        v.set(Command::GearRequest, f64::from(gear.map_or(0, |g| g.1)));
        if let Some(p) = &self.clutch {
            v.set(Command::ClutchCapacityNm, p.at(t_s).max(0.0));
        }
        v
    }

    /// The first command message's frame at `t_s`, or `None` when silenced
    /// (the whole interface of a map with one command message; see
    /// [`TcuStandIn::frames_at`] for every message on its own cycle).
    pub fn frame_at(&mut self, t_s: f64) -> Option<CanFrame> {
        if self.map.rx.is_empty() {
            return None;
        }
        self.message_frame(0, t_s)
    }

    /// Every command message due at `t_s` (each on its own cycle), in map order.
    pub fn frames_at(&mut self, t_s: f64, send: &mut dyn FnMut(CanFrame)) {
        for i in 0..self.map.rx.len() {
            // Half a millisecond early counts as due: the caller's clock ticks
            // on the shortest cycle, and float sums drift.
            // An optional message (loads from the test automation) is not the controller's.
            if t_s + 5e-4 < self.due_s[i] || !self.sends(i) {
                continue;
            }
            let cycle_s = match self.map.rx[i].cycle_ms {
                c if c > 0.0 => c * 1e-3,
                _ => command_period_s(&self.map),
            };
            self.due_s[i] +=
                cycle_s * ((t_s + 5e-4 - self.due_s[i]) / cycle_s).floor().max(0.0) + cycle_s;
            if let Some(f) = self.message_frame(i, t_s) {
                send(f);
            }
        }
    }

    fn message_frame(&mut self, i: usize, t_s: f64) -> Option<CanFrame> {
        if any(&self.faults.silence, t_s) {
            return None;
        }
        let m = &self.map.rx[i];
        let modulus = m.modulus();
        if any(&self.faults.skipped_counter, t_s) {
            self.counters[i] = (self.counters[i] + 1) % modulus;
        }
        let counter = self.counters[i];
        let values = self.commands_at(t_s);
        let mut data = [0u8; MAX_PAYLOAD_LEN];
        let len = usize::from(m.encode(&values, counter, &mut data));
        if any(&self.faults.out_of_range, t_s) {
            // The first command signal whose DBC range leaves raw values
            // unused gets one of them, under a valid counter and checksum;
            // a message whose ranges fill their bits is sent valid.
            let beyond = m.signals.iter().find_map(|s| {
                let l = &s.layout;
                let top = if l.is_signed() {
                    (1i128 << (l.bit_len() - 1)) - 1
                } else {
                    (1i128 << l.bit_len()) - 1
                };
                (l.raw_max() < top).then_some((l, l.raw_max() + 1))
            });
            if let Some((l, raw)) = beyond {
                l.write_bits(&mut data, raw as u64);
                if let Some(k) = &m.checksum {
                    k.seal(m.id.id, &mut data, len, counter);
                }
            }
        }
        if !any(&self.faults.frozen_counter, t_s) {
            self.counters[i] = (counter + 1) % modulus;
        }
        if any(&self.faults.bad_crc, t_s) {
            // The checksum's lowest bit flipped: what a corrupted frame or a
            // sender with the wrong data id shows. Without a checksum field,
            // a payload bit (which nothing then catches: the CLI warns).
            match &m.checksum {
                Some(k) => {
                    let c = k.layout.read_bits(&data);
                    k.layout.write_bits(&mut data, c ^ 1);
                }
                None => data[len.saturating_sub(1)] ^= 0x01,
            }
        }
        let len = if any(&self.faults.wrong_length, t_s) {
            len.saturating_sub(1)
        } else {
            len
        };
        self.sent += 1;
        let id = m.id.can_id();
        Some(if m.fd {
            CanFrame::new_fd(
                id,
                &data[..crate::can::fd_len_for(len).map_or(len, usize::from)],
                true,
            )
            .ok()?
        } else {
            CanFrame::new_classic(id, &data[..len]).ok()?
        })
    }

    /// Frames sent so far.
    pub fn sent(&self) -> u64 {
        self.sent
    }
}

/// The throttle that reproduces a config's offline scenario through its
/// throttle map: each profile point's torque mapped back to a throttle.
/// Points the map cannot reach are clamped to its ends.
pub fn scenario_throttle(cfg: &RunConfig) -> PiecewiseLinear {
    let map = &cfg.throttle;
    let pts = cfg
        .scenario
        .mean_torque
        .points()
        .iter()
        .map(|&(t, nm)| {
            let thr = map.throttle_for_torque(nm).unwrap_or_else(|| {
                let p = map.map.points();
                if nm <= p.first().map_or(0.0, |q| q.1) {
                    p.first().map_or(0.0, |q| q.0)
                } else {
                    p.last().map_or(100.0, |q| q.0)
                }
            });
            (t, thr)
        })
        .collect();
    PiecewiseLinear::new(pts)
}

/// What the controller saw of the node.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct TcuSummary {
    /// Command frames sent.
    pub commands_sent: u64,
    /// Node frames received, valid.
    pub frames_received: u64,
    /// Node frames rejected by the map's checks (checksum, counter, length, range).
    pub frames_rejected: u64,
    /// Clunk events received, in order.
    pub clunks: Vec<ClunkSeen>,
    /// Last speeds: turbine, output shaft, propshaft, wheel (rpm), vehicle (km/h).
    pub last_speeds: Option<[f64; 5]>,
    /// Speed cycles received: `HIL_ShaftSpeeds` page 0 frames accepted (each
    /// cycle also brings a page 1 frame, counted in `frames_received`).
    pub speed_frames: u64,
    /// Last node status: state, overruns, E2E errors, command timeouts, max compute µs.
    pub last_status: Option<StatusSeen>,
    /// The last node status received by the end of our last command's period:
    /// what the node said while commanded (`last_status` may come from the
    /// linger, after the node's command timeout).
    pub status_at_last_command: Option<StatusSeen>,
    /// Longest gap between our own sends, ms (tells a stalled controller from a node fault).
    pub max_send_gap_ms: f64,
    /// Our bus's counters at the end: failed sends (each one still moved the
    /// alive counter, so the node sees a gap) and frames the kernel dropped
    /// before we read them.
    pub bus: crate::can::BusCounters,
    /// Per message the node sends (in map order): frames accepted and
    /// rejected, and the gaps between its cycles as received.
    pub messages: Vec<MessageSeen>,
    /// The last value of every quantity the node's frames carry, by its
    /// map name, SI units.
    pub last_values: std::collections::BTreeMap<String, f64>,
}

/// What arrived of one message of the node's.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct MessageSeen {
    /// DBC name.
    pub name: String,
    /// Its cycle, ms (`None`: sent on events).
    pub cycle_ms: Option<f64>,
    /// Frames accepted.
    pub frames: u64,
    /// Frames refused (length, checksum, counter, range).
    pub rejected: u64,
    /// Shortest gap between two cycles (first pages), ms, as received.
    pub min_gap_ms: Option<f64>,
    /// Longest gap, ms.
    pub max_gap_ms: Option<f64>,
}

/// One clunk frame as received.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ClunkSeen {
    /// Controller time of arrival, s.
    pub t_s: f64,
    /// Mesh label.
    pub mesh: String,
    /// Flank label.
    pub flank: String,
    /// Sided label.
    pub sided: String,
    /// Impact velocity, m/s.
    pub impact_velocity_m_s: f64,
    /// Severity, J.
    pub severity_j: f64,
    /// Event counter (mod 256).
    pub event_counter: u8,
}

/// A quantity that holds a raw enum value or a count, as the value it is.
fn raw_u8(v: &QuantityValues, q: Quantity) -> u8 {
    v.get(q).round().clamp(0.0, 255.0) as u8
}

fn count_u32(v: &QuantityValues, q: Quantity) -> u32 {
    v.get(q).round().clamp(0.0, f64::from(u32::MAX)) as u32
}

impl ClunkSeen {
    /// The clunk event a frame carried, from the quantities it decoded to
    /// (labels of raw values the node's tables do not name say so).
    pub fn from_quantities(t_s: f64, v: &QuantityValues) -> Self {
        let mesh = raw_u8(v, Quantity::ClunkMesh);
        Self {
            t_s,
            mesh: ClunkMesh::from_raw_value(mesh)
                .map_or_else(|| format!("mesh {mesh}"), |x| x.label().to_owned()),
            flank: ClunkFlank::from_raw_value(raw_u8(v, Quantity::ClunkFlank))
                .map_or("?", |x| x.label())
                .to_owned(),
            sided: ClunkSided::from_raw_value(raw_u8(v, Quantity::ClunkSided))
                .map_or("?", |x| x.label())
                .to_owned(),
            impact_velocity_m_s: v.get(Quantity::ClunkImpactVelocity),
            severity_j: v.get(Quantity::ClunkSeverity),
            event_counter: (v.get(Quantity::ClunkCounter).round() as i64).rem_euclid(256) as u8,
        }
    }
}

impl StatusSeen {
    /// The node's status a frame carried, from the quantities it decoded to.
    pub fn from_quantities(v: &QuantityValues) -> Self {
        Self {
            state: NodeState::from_raw_value(raw_u8(v, Quantity::NodeState))
                .map_or("?", |x| x.label())
                .to_owned(),
            overrun_count: count_u32(v, Quantity::OverrunCount),
            e2e_error_count: count_u32(v, Quantity::E2eErrorCount),
            cmd_timeout_count: count_u32(v, Quantity::CmdTimeoutCount),
            max_compute_time_us: (v.get(Quantity::MaxComputeTime) * 1e6)
                .round()
                .clamp(0.0, f64::from(u32::MAX)) as u32,
        }
    }
}

/// A node status frame as received.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StatusSeen {
    /// State label.
    pub state: String,
    /// Overruns.
    pub overrun_count: u32,
    /// E2E errors.
    pub e2e_error_count: u32,
    /// Command timeouts.
    pub cmd_timeout_count: u32,
    /// Max compute time, µs.
    pub max_compute_time_us: u32,
}

/// When the stand-in sends and how long it goes on listening.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// One command per this many seconds (the DBC's cycle time).
    pub period_s: f64,
    /// Commands from t = 0 to this time, s.
    pub duration_s: f64,
    /// After the last command, go on receiving the node's frames this long,
    /// s, or until stopped: a test that stops the node in this time sees every
    /// frame the node sent, the ones of its command timeout included.
    pub linger_s: f64,
}

/// Checks what the node sends, by the map: per message its counter
/// sequence and checksum, and the quantities its frames carry.
struct NodeFrames {
    map: CompiledMap,
    /// One receiver per sent message: the pages of one share its sequence.
    rx: Vec<RxState>,
    /// The latest value of every quantity the node's frames carried.
    seen: QuantityValues,
    carried: Vec<Quantity>,
    /// The first cyclic message carrying a speed: its page-0 frames count
    /// as speed cycles.
    speeds_message: Option<usize>,
    /// Controller time of each message's last frame, s.
    last_t: Vec<Option<f64>>,
}

/// The quantities of `HIL_ShaftSpeeds` in [`TcuSummary::last_speeds`]'s order.
const SPEEDS: [Quantity; 5] = [
    Quantity::TurbineSpeed,
    Quantity::OutputShaftSpeed,
    Quantity::PropShaftSpeed,
    Quantity::WheelSpeed,
    Quantity::VehicleSpeed,
];

impl NodeFrames {
    fn new(map: CompiledMap, s: &mut TcuSummary) -> Self {
        let carries = |m: &crate::can::map::TxMessage, q: Quantity| {
            m.pages
                .iter()
                .any(|p| p.signals.iter().any(|x| x.quantity == q))
        };
        let mut carried: Vec<Quantity> = Quantity::ALL
            .iter()
            .copied()
            .filter(|q| map.tx.iter().any(|m| carries(m, *q)))
            .collect();
        carried.dedup();
        let speeds_message = map.tx.iter().position(|m| {
            m.trigger == TxTrigger::Cycle
                && m.pages[0]
                    .signals
                    .iter()
                    .any(|x| x.quantity.dimension() == crate::quantity::Dimension::AngularSpeed)
        });
        s.messages = map
            .tx
            .iter()
            .map(|m| MessageSeen {
                name: m.name.clone(),
                cycle_ms: (m.trigger == TxTrigger::Cycle).then_some(m.cycle_ms),
                ..MessageSeen::default()
            })
            .collect();
        Self {
            rx: vec![RxState::default(); map.tx.len()],
            last_t: vec![None; map.tx.len()],
            map,
            seen: QuantityValues::default(),
            carried,
            speeds_message,
        }
    }

    fn carries(&self, q: Quantity) -> bool {
        self.carried.contains(&q)
    }

    /// Reads every frame waiting on `bus`; `t_rx` is the controller's time, s.
    /// Returns how many it read.
    fn drain(
        &mut self,
        bus: &mut impl crate::can::Bus,
        t_rx: f64,
        s: &mut TcuSummary,
        on_clunk: &mut impl FnMut(&ClunkSeen),
    ) -> usize {
        let mut read = 0;
        while let Some(f) = bus.recv() {
            read += 1;
            let Some(i) = self.map.tx_index(MessageId::of(&f)) else {
                continue;
            };
            let m = &self.map.tx[i];
            let stats = &mut s.messages[i];
            let page = if f.is_fd() != m.fd {
                Err(crate::can::RejectKind::WrongLength)
            } else {
                m.decode(f.data(), &mut self.rx[i], &mut self.seen)
            };
            let Ok(page) = page else {
                s.frames_rejected += 1;
                stats.rejected += 1;
                continue;
            };
            s.frames_received += 1;
            stats.frames += 1;
            // The gap between cycles: the first page of each.
            if page == 0 {
                if let Some(t0) = self.last_t[i] {
                    let gap_ms = (t_rx - t0) * 1e3;
                    stats.min_gap_ms = Some(stats.min_gap_ms.map_or(gap_ms, |g| g.min(gap_ms)));
                    stats.max_gap_ms = Some(stats.max_gap_ms.map_or(gap_ms, |g| g.max(gap_ms)));
                }
                self.last_t[i] = Some(t_rx);
            }
            if Some(i) == self.speeds_message && page == 0 {
                s.speed_frames += 1;
            }
            let v = &self.seen;
            if m.trigger == TxTrigger::Clunk {
                let c = ClunkSeen::from_quantities(t_rx, v);
                on_clunk(&c);
                s.clunks.push(c);
            }
            if m.pages[page]
                .signals
                .iter()
                .any(|x| x.quantity == Quantity::NodeState)
            {
                s.last_status = Some(StatusSeen::from_quantities(v));
            }
            if SPEEDS.iter().any(|q| self.carries(*q)) {
                let rpm = 30.0 / std::f64::consts::PI;
                s.last_speeds = Some([
                    v.get(SPEEDS[0]) * rpm,
                    v.get(SPEEDS[1]) * rpm,
                    v.get(SPEEDS[2]) * rpm,
                    v.get(SPEEDS[3]) * rpm,
                    v.get(SPEEDS[4]) * 3.6,
                ]);
            }
        }
        read
    }

    /// The last value of every carried quantity, by name (SI units).
    fn values(&self) -> std::collections::BTreeMap<String, f64> {
        self.carried
            .iter()
            .map(|q| (q.name(), self.seen.get(*q)))
            .collect()
    }
}

/// Plays the stand-in on `bus` along `schedule` (or until `stop`), decoding
/// everything the node sends. `on_last_command` is called once the last
/// command is sent (also when `stop` cut the run short), before the linger.
/// When stopped, it reads what is already waiting before it returns: a node
/// stopped first has all its frames counted.
pub fn run_on_bus(
    tcu: &mut TcuStandIn,
    bus: &mut impl crate::can::Bus,
    schedule: &Schedule,
    stop: &std::sync::atomic::AtomicBool,
    mut on_clunk: impl FnMut(&ClunkSeen),
    on_last_command: impl FnOnce(&TcuSummary),
) -> TcuSummary {
    use crate::rt::{Clock, MonotonicClock, Nanos};
    use std::sync::atomic::Ordering;
    let mut s = TcuSummary::default();
    let mut node = NodeFrames::new(tcu.map.clone(), &mut s);
    let mut clock = MonotonicClock;
    let start = clock.now();
    let period = Nanos::from_secs_f64(schedule.period_s);
    let elapsed = |clock: &mut MonotonicClock| clock.now().saturating_sub(start).as_secs_f64();
    let mut last_send = start;
    let mut k = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let t = k as f64 * schedule.period_s;
        if t > schedule.duration_s {
            break;
        }
        let now = clock.now();
        s.max_send_gap_ms = s
            .max_send_gap_ms
            .max(now.saturating_sub(last_send).as_secs_f64() * 1e3);
        last_send = now;
        tcu.frames_at(t, &mut |f| {
            if bus.send(&f).is_ok() {
                s.commands_sent += 1;
            }
        });
        node.drain(bus, elapsed(&mut clock), &mut s, &mut on_clunk);
        k += 1;
        clock.sleep_until(Nanos(start.0 + k * period.0));
    }
    s.status_at_last_command = s.last_status.clone();
    on_last_command(&s);
    let linger_end = clock.now().0 + Nanos::from_secs_f64(schedule.linger_s.max(0.0)).0;
    while !stop.load(Ordering::Relaxed) && clock.now().0 < linger_end {
        node.drain(bus, elapsed(&mut clock), &mut s, &mut on_clunk);
        k += 1;
        clock.sleep_until(Nanos((start.0 + k * period.0).min(linger_end)));
    }
    node.drain(bus, elapsed(&mut clock), &mut s, &mut on_clunk);
    if stop.load(Ordering::Relaxed) {
        // Interrupted, typically once the node has been stopped: also what
        // is still on its way (vcan hands frames over through the kernel's
        // per-CPU queues, which a loaded machine may work off a little after
        // the sender has exited), until 30 ms pass without a frame. At most
        // 0.5 s: a node still running never falls quiet.
        let (limit, quiet) = (Nanos::from_secs_f64(0.5), Nanos::from_secs_f64(0.03));
        let (begun, mut last_frame) = (clock.now(), clock.now());
        while clock.now().saturating_sub(last_frame) < quiet
            && clock.now().saturating_sub(begun) < limit
        {
            std::thread::sleep(std::time::Duration::from_millis(2));
            if node.drain(bus, elapsed(&mut clock), &mut s, &mut on_clunk) > 0 {
                last_frame = clock.now();
            }
        }
    }
    s.bus = bus.counters();
    s.last_values = node.values();
    s
}

/// Errors of a profile argument.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    /// Not one of the forms.
    #[error(
        "profile `{0}`: expected scenario, tip:FROM:TO:AT:RATE:HOLD, step:FROM:TO:AT, random:SEED:LENGTH or csv:FILE"
    )]
    Form(String),
    /// A number did not parse or is out of range.
    #[error("profile `{text}`: {reason}")]
    Value {
        /// The argument.
        text: String,
        /// What is wrong.
        reason: String,
    },
    /// The CSV file could not be read.
    #[error("{path}: {reason}")]
    Csv {
        /// File.
        path: String,
        /// What is wrong (with the line).
        reason: String,
    },
}

/// Parses `--profile` into throttle % over time.
pub fn parse_profile(text: &str, cfg: &RunConfig) -> Result<PiecewiseLinear, ProfileError> {
    let nums = |rest: &str, n: usize| -> Result<Vec<f64>, ProfileError> {
        let v: Result<Vec<f64>, _> = rest.split(':').map(|x| x.trim().parse::<f64>()).collect();
        let v = v.map_err(|e| ProfileError::Value {
            text: text.into(),
            reason: e.to_string(),
        })?;
        if v.len() != n || v.iter().any(|x| !x.is_finite()) {
            return Err(ProfileError::Form(text.into()));
        }
        Ok(v)
    };
    let pct = |x: f64| -> Result<f64, ProfileError> {
        if (0.0..=100.0).contains(&x) {
            Ok(x)
        } else {
            Err(ProfileError::Value {
                text: text.into(),
                reason: format!("throttle {x} % is outside 0..100"),
            })
        }
    };
    if text == "scenario" {
        return Ok(scenario_throttle(cfg));
    }
    if let Some(rest) = text.strip_prefix("tip:") {
        let v = nums(rest, 5)?;
        let (from, to, at, rate, hold) = (pct(v[0])?, pct(v[1])?, v[2], v[3], v[4]);
        if rate <= 0.0 || at < 0.0 || hold < 0.0 {
            return Err(ProfileError::Value {
                text: text.into(),
                reason: "AT and HOLD must be ≥ 0 and RATE > 0".into(),
            });
        }
        let ramp = (to - from).abs() / rate;
        return Ok(PiecewiseLinear::new(vec![
            (0.0, from),
            (at, from),
            (at + ramp.max(1e-9), to),
            (at + ramp.max(1e-9) + hold, to),
            (at + 2.0 * ramp.max(1e-9) + hold, from),
        ]));
    }
    if let Some(rest) = text.strip_prefix("step:") {
        let v = nums(rest, 3)?;
        let (from, to, at) = (pct(v[0])?, pct(v[1])?, v[2].max(0.0));
        return Ok(PiecewiseLinear::new(vec![
            (0.0, from),
            (at, from),
            (at + 1e-9, to),
        ]));
    }
    if let Some(rest) = text.strip_prefix("random:") {
        let (seed, length) = rest
            .split_once(':')
            .ok_or_else(|| ProfileError::Form(text.into()))?;
        let seed: u64 = seed.trim().parse().map_err(|e| ProfileError::Value {
            text: text.into(),
            reason: format!("SEED: {e}"),
        })?;
        let length: f64 = length.trim().parse().map_err(|e| ProfileError::Value {
            text: text.into(),
            reason: format!("LENGTH: {e}"),
        })?;
        if !(length.is_finite() && length > 0.0) {
            return Err(ProfileError::Value {
                text: text.into(),
                reason: "LENGTH must be a finite number of seconds > 0".into(),
            });
        }
        return Ok(random_profile(seed, length));
    }
    if let Some(path) = text.strip_prefix("csv:") {
        let err = |reason: String| ProfileError::Csv {
            path: path.into(),
            reason,
        };
        let body = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        let mut pts: Vec<(f64, f64)> = Vec::new();
        for (i, line) in body.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') || line.starts_with("t_s") {
                continue;
            }
            let (a, b) = line
                .split_once(',')
                .ok_or_else(|| err(format!("line {}: expected t_s,throttle_pct", i + 1)))?;
            let t: f64 = a
                .trim()
                .parse()
                .map_err(|e| err(format!("line {}: {e}", i + 1)))?;
            let p: f64 = b
                .trim()
                .parse()
                .map_err(|e| err(format!("line {}: {e}", i + 1)))?;
            if !t.is_finite() || !(0.0..=100.0).contains(&p) {
                return Err(err(format!(
                    "line {}: time must be finite and throttle within 0..100",
                    i + 1
                )));
            }
            if pts.last().is_some_and(|q| t <= q.0) {
                return Err(err(format!("line {}: times must ascend", i + 1)));
            }
            pts.push((t, p));
        }
        if pts.is_empty() {
            return Err(err("no rows".into()));
        }
        return Ok(PiecewiseLinear::new(pts));
    }
    Err(ProfileError::Form(text.into()))
}

/// A random but seeded throttle stream over `length_s` seconds: holds of
/// 0.3–2.5 s, alternately at a drive level (25–100 %) and a coast level
/// (0–12 %, below the 20 % that holds cruise), joined by ramps of
/// 20–600 %/s; so every cycle reverses the drive torque and crosses the lash
/// both ways, gently or hard, many times a minute. The last 2 s are a hold at
/// the level reached: a run that stops at `length_s` ends with no clunk burst
/// still open.
///
/// ChaCha8 is value-stable across `rand_chacha` releases, so a seed names
/// the same stream on every machine and in every later build: a soak that
/// found something can be run again exactly.
pub fn random_profile(seed: u64, length_s: f64) -> PiecewiseLinear {
    use rand::{Rng as _, SeedableRng as _};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let end = (length_s - 2.0).max(0.0);
    let mut drive = rng.gen_bool(0.5);
    let mut level: f64 = 0.0;
    let mut t = 0.0;
    let mut pts = vec![(0.0, level)];
    while t < end {
        t = (t + rng.gen_range(0.3..2.5)).min(end);
        pts.push((t, level));
        if t >= end {
            break;
        }
        let to: f64 = if drive {
            rng.gen_range(25.0..=100.0)
        } else {
            rng.gen_range(0.0..=12.0)
        };
        drive = !drive;
        let rate: f64 = rng.gen_range(20.0..600.0);
        let ramp = ((to - level).abs() / rate).max(1e-3);
        let from_t = t;
        t = (t + ramp).min(end);
        // A ramp cut by the end stops part-way, on the line it was on.
        level += (to - level) * ((t - from_t) / ramp).min(1.0);
        pts.push((t, level));
    }
    pts.push((length_s.max(t + 1e-3), level));
    pts.dedup_by(|b, a| b.0 <= a.0);
    PiecewiseLinear::new(pts)
}

/// A human summary.
pub fn describe(s: &TcuSummary) -> String {
    let mut out = format!(
        "commands sent {}; node frames received {} (rejected {}), speed frames {}, clunk events {}; longest send gap {:.1} ms",
        s.commands_sent,
        s.frames_received,
        s.frames_rejected,
        s.speed_frames,
        s.clunks.len(),
        s.max_send_gap_ms
    );
    if let Some(v) = s.last_speeds {
        out += &format!(
            "\nlast speeds: turbine {:.2} rpm, output {:.2} rpm, propshaft {:.2} rpm, wheel {:.3} rpm, vehicle {:.2} km/h",
            v[0], v[1], v[2], v[3], v[4]
        );
    }
    if s.last_speeds.is_none() && !s.last_values.is_empty() {
        let v: Vec<String> = s
            .last_values
            .iter()
            .map(|(k, v)| format!("{k} {v:.4}"))
            .collect();
        out += &format!("\nlast values (SI): {}", v.join(", "));
    }
    for m in &s.messages {
        out += &format!("\n  {:<20} {:>6} frames", m.name, m.frames);
        if m.rejected > 0 {
            out += &format!(", {} rejected", m.rejected);
        }
        if let (Some(c), Some(lo), Some(hi)) = (m.cycle_ms, m.min_gap_ms, m.max_gap_ms) {
            out += &format!(", cycle {c} ms: gaps {lo:.1}–{hi:.1} ms");
        }
    }
    if let Some(st) = &s.last_status {
        out += &format!(
            "\nnode status: {} overruns {} e2e-errors {} timeouts {} max-compute {} µs",
            st.state,
            st.overrun_count,
            st.e2e_error_count,
            st.cmd_timeout_count,
            st.max_compute_time_us
        );
    }
    out
}

impl crate::node::session::InProcessController for TcuStandIn {
    fn frames_at(&mut self, t_s: f64, send: &mut dyn FnMut(CanFrame)) {
        TcuStandIn::frames_at(self, t_s, send);
    }

    fn period_s(&self) -> f64 {
        command_period_s(&self.map)
    }
}

/// The controller of `driveline run` without CAN, on the config's map: the
/// config's tip-in and tip-out as throttle commands (a map whose driver's
/// demand is the node's own profile gets them too, and no torque request),
/// its gear requests and its commanded clutch's capacity, with no faults.
pub fn scenario_stand_in(cfg: &RunConfig, map: CompiledMap) -> TcuStandIn {
    // The scenario's gear requests too (its torque interventions are
    // offline only), and its capacity profile of the clutch the node's
    // `clutch_capacity` command drives, so that the node runs what `sim` runs.
    let gears = cfg
        .scenario
        .shifts
        .iter()
        .map(|s| (s.at_s, s.gear))
        .collect();
    let tcu = TcuStandIn::new(map, scenario_throttle(cfg), FaultPlan::default()).with_gears(gears);
    let clutch = cfg
        .node
        .commanded_clutch
        .and_then(|i| cfg.scenario.clutch_capacity.get(i).cloned().flatten());
    match clutch {
        Some(p) => tcu.with_clutch_capacity(p),
        None => tcu,
    }
}

/// What a session needs to run on the in-process bus against
/// [`scenario_stand_in`] (no clunk callback: add one to print events).
pub fn scenario_session(
    cfg: &RunConfig,
) -> Result<crate::node::session::SessionIo, crate::can::map::MapErrors> {
    let map = CompiledMap::for_config(cfg)?.map;
    Ok(crate::node::session::SessionIo {
        controller: Some(Box::new(scenario_stand_in(cfg, map))),
        on_clunk: None,
    })
}
