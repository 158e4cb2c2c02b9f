//! A transmission-controller stand-in: `TCU_ThrottleCmd` frames with valid E2E
//! along a throttle profile, with switches to inject faults.
//!
//! The embedded default (`driveline run` without CAN) and `driveline tcu` both
//! use it; it is pure (time in, frame out), so tests drive it directly.

use crate::can::{AliveCounter, CanFrame, Codec, ThrottleCmd};
use crate::config::RunConfig;
use crate::model::forcing::PiecewiseLinear;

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
        let mut frame = self.codec.encode_throttle(&cmd, self.counter);
        if !any(&self.faults.frozen_counter, t_s) {
            self.counter = self.counter.next();
        }
        if any(&self.faults.bad_crc, t_s) {
            let mut data = *frame.padded_data();
            data[0] ^= 0x5A;
            frame = CanFrame::from_parts(frame.id(), frame.dlc(), data).unwrap_or(frame);
        }
        if any(&self.faults.wrong_length, t_s) {
            frame = CanFrame::from_parts(
                frame.id(),
                frame.dlc().saturating_sub(1),
                *frame.padded_data(),
            )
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
