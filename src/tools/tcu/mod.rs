//! A transmission-controller stand-in: `TCU_ThrottleCmd` frames with valid E2E
//! along a throttle profile, with switches to inject faults.
//!
//! The embedded default (`driveline run` without CAN) and `driveline tcu` both
//! use it; it is pure (time in, frame out), so tests drive it directly.
//! [`crate::tools::live_sweep`] plays the offline tip-in-rate sweep against a live node
//! (`driveline tcu --sweep-rate`).

use crate::can::{AliveCounter, CanFrame, Codec, ThrottleCmd};
use crate::config::RunConfig;
use crate::plant::model::forcing::PiecewiseLinear;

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

/// The stand-in.
#[derive(Debug, Clone)]
pub struct TcuStandIn {
    codec: Codec,
    counter: AliveCounter,
    profile: PiecewiseLinear,
    faults: FaultPlan,
    sent: u64,
}

impl TcuStandIn {
    /// A controller playing `profile` (throttle % over time, s).
    pub fn new(codec: Codec, profile: PiecewiseLinear, faults: FaultPlan) -> Self {
        Self {
            codec,
            counter: AliveCounter::ZERO,
            profile,
            faults,
            sent: 0,
        }
    }

    /// The throttle asked for at `t_s`, %.
    pub fn throttle_at(&self, t_s: f64) -> f64 {
        self.profile.at(t_s).clamp(0.0, 100.0)
    }

    /// The frame to send at `t_s`, or `None` when silenced.
    pub fn frame_at(&mut self, t_s: f64) -> Option<CanFrame> {
        if any(&self.faults.silence, t_s) {
            return None;
        }
        if any(&self.faults.skipped_counter, t_s) {
            self.counter = self.counter.next();
        }
        let cmd = ThrottleCmd {
            throttle_req_pct: self.throttle_at(t_s),
        };
        let mut frame = if any(&self.faults.out_of_range, t_s) {
            // A DBC whose range fills the signal's bits has no out-of-range
            // value: the request is then sent valid.
            self.codec
                .encode_throttle_out_of_range(self.counter)
                .unwrap_or_else(|| self.codec.encode_throttle(&cmd, self.counter))
        } else {
            self.codec.encode_throttle(&cmd, self.counter)
        };
        if !any(&self.faults.frozen_counter, t_s) {
            self.counter = self.counter.next();
        }
        // The codec's command frames are classic with a standard id.
        let id = self
            .codec
            .message(crate::can::MessageKind::ThrottleCmd)
            .id();
        if any(&self.faults.bad_crc, t_s) {
            let mut data = *frame.padded_data();
            data[0] ^= 0x5A;
            frame = CanFrame::from_parts(id, frame.data_len(), data).unwrap_or(frame);
        }
        if any(&self.faults.wrong_length, t_s) {
            frame =
                CanFrame::from_parts(id, frame.data_len().saturating_sub(1), *frame.padded_data())
                    .unwrap_or(frame);
        }
        self.sent += 1;
        Some(frame)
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
    /// Node frames rejected by our E2E checks (CRC, counter, length, range).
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

/// Decodes what the node sends into a [`TcuSummary`].
struct NodeFrames {
    codec: Codec,
    // One receiver per node id: both speed pages share one counter sequence.
    rx: [crate::can::E2eReceiver; 3],
    ids: [u16; 3],
    speeds: [f64; 5],
}

impl NodeFrames {
    fn new(codec: Codec) -> Self {
        use crate::can::MessageKind;
        let ids = [
            codec.message(MessageKind::ShaftSpeeds).id(),
            codec.message(MessageKind::ClunkEvent).id(),
            codec.message(MessageKind::NodeStatus).id(),
        ];
        Self {
            codec,
            rx: [crate::can::E2eReceiver::new(); 3],
            ids,
            speeds: [0.0; 5],
        }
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
        use crate::can::SpeedsPage;
        let [speeds_id, clunk, status] = self.ids;
        let mut read = 0;
        while let Some(f) = bus.recv() {
            read += 1;
            let id = f.standard_id();
            let ok = if id == Some(speeds_id) {
                let speeds = &mut self.speeds;
                self.codec.decode_speeds(&f, &mut self.rx[0]).map(|page| {
                    match page {
                        SpeedsPage::Shaft(v) => {
                            speeds[0] = v.turbine_speed_rpm;
                            speeds[1] = v.output_shaft_speed_rpm;
                            speeds[2] = v.prop_shaft_speed_rpm;
                            s.speed_frames += 1;
                        }
                        SpeedsPage::Wheel(v) => {
                            speeds[3] = v.wheel_speed_rpm;
                            speeds[4] = v.vehicle_speed_km_h;
                        }
                    }
                    s.last_speeds = Some(*speeds);
                })
            } else if id == Some(clunk) {
                self.codec.decode_clunk_event(&f, &mut self.rx[1]).map(|v| {
                    let c = ClunkSeen {
                        t_s: t_rx,
                        mesh: v.mesh.label().to_owned(),
                        flank: v.flank.label().to_owned(),
                        sided: v.sided.label().to_owned(),
                        impact_velocity_m_s: v.impact_velocity_m_s,
                        severity_j: v.severity_j,
                        event_counter: v.event_counter,
                    };
                    on_clunk(&c);
                    s.clunks.push(c);
                })
            } else if id == Some(status) {
                self.codec.decode_node_status(&f, &mut self.rx[2]).map(|v| {
                    s.last_status = Some(StatusSeen {
                        state: v.state.label().to_owned(),
                        overrun_count: v.overrun_count,
                        e2e_error_count: v.e2e_error_count,
                        cmd_timeout_count: v.cmd_timeout_count,
                        max_compute_time_us: v.max_compute_time_us,
                    });
                })
            } else {
                continue;
            };
            match ok {
                Ok(()) => s.frames_received += 1,
                Err(_) => s.frames_rejected += 1,
            }
        }
        read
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
    let mut node = NodeFrames::new(tcu.codec.clone());
    let mut s = TcuSummary::default();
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
        if let Some(f) = tcu.frame_at(t) {
            if bus.send(&f).is_ok() {
                s.commands_sent += 1;
            }
        }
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
    fn frame_at(&mut self, t_s: f64) -> Option<CanFrame> {
        TcuStandIn::frame_at(self, t_s)
    }
}

/// The controller of `driveline run` without CAN: the config's tip-in and
/// tip-out as throttle commands, with no faults.
pub fn scenario_stand_in(cfg: &RunConfig, codec: Codec) -> TcuStandIn {
    TcuStandIn::new(codec, scenario_throttle(cfg), FaultPlan::default())
}

/// What a session needs to run on the in-process bus against
/// [`scenario_stand_in`] (no clunk callback: add one to print events).
pub fn scenario_session(
    cfg: &RunConfig,
) -> Result<crate::node::session::SessionIo, crate::can::DbcLoadError> {
    Ok(crate::node::session::SessionIo {
        controller: Some(Box::new(scenario_stand_in(cfg, Codec::for_config(cfg)?))),
        on_clunk: None,
    })
}
