//! `driveline tcu --sweep-rate`: the offline tip-in-rate sweep
//! (`driveline sweep --param scenario.tip.rise_rate_nm_per_s=…`) played
//! against the live node over CAN, into the same `sweep.csv`.
//!
//! Data enters as a config (path and `--set` overrides), a rate range and a
//! settling pause. For each rate, the point's config (the same override the
//! offline sweep applies) gives the scenario's mean-torque profile, which the
//! stand-in turns into throttle through the config's throttle map
//! ([`throttle_profile`]). The runs follow each other on one timeline
//! ([`RateSweep`]): a lead-in at cruise, then for each rate its scenario
//! (relative to the run's own start) and a settling pause at cruise. The clunk
//! frames received in a run's window are that run's events. Data leaves as a
//! [`SweepTable`] with the offline sweep's columns (the figures the bus cannot
//! carry left empty) and a [`LiveReport`] of what was seen on the bus.
//!
//! [`RateSweep::step`] is a pure function of the time given and the frames
//! received, so the same code runs live ([`run_live`], on the wall clock) and
//! in lock-step with a node under a mock clock in tests.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use serde::Serialize;

use crate::can::map::{CompiledMap, MessageId, RxState, TxTrigger};
use crate::can::{Bus, CanFrame, ClunkMesh, ClunkSided, NodeState};
use crate::config::{self, Override, RunConfig};
use crate::offline::calibrate::grid::{format_value, Grid, ParamRange};
use crate::offline::calibrate::sweep::{self, Manifest, Metrics, SweepRow, SweepTable};
use crate::offline::calibrate::CalibrateError;
use crate::plant::model::forcing::PiecewiseLinear;
use crate::plant::model::ThrottleMap;
use crate::quantity::{Command, CommandValues, Quantity, QuantityValues};
use crate::rt::{Clock, Nanos};
use crate::tools::tcu::{ClunkSeen, StatusSeen};

/// The swept field: the tip-in rate of the mean torque, N·m/s, by the name
/// `driveline sweep --param` and `driveline calibrate` use.
pub const RATE_PARAM: &str = crate::offline::calibrate::bisect::DEFAULT_PARAM;

/// The default settling pause lets the slowest modal envelope fall by this
/// factor after the scenario's last torque change. 1 % is not enough: the
/// single-sided clunks are impacts just above the detector's 0.01 m/s
/// threshold, and a lock-step run of the baseline after a slow tip-in
/// (tests/tcu_sweep_rate.rs) still gains one or two of them at fast rates with
/// the envelope at 1 % (1.9 s), and at 0.1 % (3.2 s, some phases); at 0.01 %
/// (4.7 s) every pair of rates tried matches its offline run.
pub const SETTLE_DECAY: f64 = 1e4;

/// Errors of a live rate sweep.
#[derive(Debug, thiserror::Error)]
pub enum RateSweepError {
    /// The range is not `START:STOP:STEPS` with finite rates 0 < START ≤ STOP and STEPS ≥ 1.
    #[error("--sweep-rate `{text}`: {reason}")]
    Range {
        /// The argument.
        text: String,
        /// What is wrong.
        reason: String,
    },
    /// A rate's config does not load (e.g. no `scenario.tip`), or the table could not be written.
    #[error(transparent)]
    Calibrate(#[from] CalibrateError),
    /// The config's signal map (or its DBC) does not compile.
    #[error(transparent)]
    Map(#[from] crate::can::map::MapErrors),
    /// The map's controller sends no throttle: the sweep's tip-ins are throttle profiles.
    #[error("the live sweep plays the tip-ins as throttle commands, and the map {0} receives no `throttle` (its driver's demand is the node's own profile?); sweep this vehicle offline (`driveline sweep`)")]
    NoThrottle(String),
    /// The map sends no clunk events: there is nothing to tabulate.
    #[error("the live sweep tabulates the node's clunk events, and the map {0} sends none (no message with `trigger = \"clunk\"`); add one, or sweep offline (`driveline sweep`)")]
    NoClunkMessage(String),
    /// The settling pause is negative or not finite.
    #[error("--settle {0}: must be a finite number of seconds ≥ 0")]
    Settle(f64),
    /// A flexible mode is undamped (or there is none), so no default settling pause follows from the damping.
    #[error("the model has an undamped flexible mode (or none): no settling pause follows from its damping; give --settle")]
    NoSettleFromModes,
    /// The throttle map cannot give a torque the profile asks for.
    #[error("at {rate_nm_per_s} N·m/s the scenario asks for {torque_nm} N·m, which the throttle map (engine.throttle.map) cannot give")]
    Unreachable {
        /// The rate.
        rate_nm_per_s: f64,
        /// The torque, N·m.
        torque_nm: f64,
    },
    /// The profile is not back at its starting torque within the scenario.
    #[error("at {rate_nm_per_s} N·m/s the mean torque is not back at its cruise value by scenario.duration_s = {duration_s} s (last change at {end_s} s): a live run could not return to cruise without a tip of its own")]
    NotBackAtCruise {
        /// The rate.
        rate_nm_per_s: f64,
        /// Time of the profile's last point, s.
        end_s: f64,
        /// The scenario's length, s.
        duration_s: f64,
    },
    /// Nothing valid came from the node.
    #[error("no valid frame from the node in {0:.1} s: is `driveline run --can IFACE` running on this bus?")]
    NodeSilent(f64),
    /// The node reported fault: its simulation stopped.
    #[error("the node reported fault during the sweep (first seen {0})")]
    NodeFault(String),
    /// Stopped (SIGINT/SIGTERM) before the last run ended.
    #[error("interrupted after {done} of {total} runs: no table written")]
    Interrupted {
        /// Runs whose window had closed.
        done: usize,
        /// Runs planned.
        total: usize,
    },
    /// The report could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
}

/// Parses `START:STOP:STEPS` (N·m/s) into the swept range, with the offline
/// grid's rules (`STEPS` values, ends included; 1 step only when START = STOP)
/// and the rate's own: finite, positive, START ≤ STOP.
pub fn parse_rate_range(text: &str) -> Result<ParamRange, RateSweepError> {
    let bad = |reason: String| RateSweepError::Range {
        text: text.to_owned(),
        reason,
    };
    let r: ParamRange = format!("{RATE_PARAM}={text}")
        .parse()
        .map_err(|e: crate::offline::calibrate::grid::GridError| bad(e.to_string()))?;
    if r.start > r.stop {
        return Err(bad(format!(
            "START {} is above STOP {}: give the rates ascending",
            r.start, r.stop
        )));
    }
    if r.start <= 0.0 {
        return Err(bad(format!(
            "START {} N·m/s: a tip-in rate must be > 0",
            r.start
        )));
    }
    Ok(r)
}

/// A mean-torque profile as throttle through the map's inverse.
///
/// Besides the profile's own points, the map's corners crossed inside a
/// segment become points: the node interpolates nothing (it holds each
/// command for a frame), but the stand-in interpolates the throttle linearly
/// between points, and only within one segment of the map is that linear in
/// torque. `Err(torque)` names a torque the map cannot give.
pub fn throttle_profile(
    map: &ThrottleMap,
    torque: &PiecewiseLinear,
) -> Result<PiecewiseLinear, f64> {
    let inv = |nm: f64| map.throttle_for_torque(nm).ok_or(nm);
    let pts = torque.points();
    let mut out = Vec::with_capacity(pts.len() * 2);
    for (i, &(t, nm)) in pts.iter().enumerate() {
        if i > 0 {
            let (t0, nm0) = pts[i - 1];
            let mut corners: Vec<(f64, f64)> = map
                .map
                .points()
                .iter()
                .filter(|&&(_, y)| (y - nm0) * (y - nm) < 0.0)
                .map(|&(x, y)| (t0 + (t - t0) * (y - nm0) / (nm - nm0), x))
                .collect();
            corners.sort_by(|a, b| a.0.total_cmp(&b.0));
            out.extend(corners);
        }
        out.push((t, inv(nm)?));
    }
    Ok(PiecewiseLinear::new(out))
}

/// One rate's run, as planned.
#[derive(Debug, Clone)]
pub struct RatePlan {
    /// Tip-in rate, N·m/s.
    pub rate_nm_per_s: f64,
    /// Throttle over time since the run's start, %.
    pub throttle: PiecewiseLinear,
    /// The scenario's length, s.
    pub duration_s: f64,
    /// Time of the profile's last change, s.
    pub profile_end_s: f64,
}

/// Where the default settling pause comes from: the flexible mode whose
/// envelope `e^(−ζ ω_n t)` decays slowest (the first, shuffle mode unless its
/// damping is several times the others').
#[derive(Debug, Clone, Serialize)]
pub struct SettleBasis {
    /// The mode, 1 = the lowest flexible mode.
    pub mode: usize,
    /// Its undamped frequency, Hz.
    pub frequency_hz: f64,
    /// Its damping ratio.
    pub damping_ratio: f64,
    /// Time constant of its envelope, `1 / (ζ ω_n)`, s.
    pub envelope_time_constant_s: f64,
    /// Factor the envelope must fall by after the last torque change ([`SETTLE_DECAY`]).
    pub decay_factor: f64,
    /// The shortest quiet tail of a scenario (duration − last change), s.
    pub scenario_tail_s: f64,
}

/// The runs of a live sweep and the table's manifest.
#[derive(Debug, Clone)]
pub struct SweepPlan {
    /// The manifest the table carries (the offline sweep's, for the same config and range).
    pub manifest: Manifest,
    /// One run per rate, in order.
    pub runs: Vec<RatePlan>,
    /// Cruise between runs, s.
    pub settle_s: f64,
    /// How the default settle was derived (also given when `--settle` overrides it).
    pub settle_basis: Option<SettleBasis>,
    /// Cruise before the first run, s: the node may come from anywhere
    /// (command timeout, another controller), so it gets one settling pause
    /// plus the scenario's tail, as long as any run's start has after the run before.
    pub lead_in_s: f64,
    /// Throttle at cruise, %.
    pub cruise_pct: f64,
    /// Mesh names (the node's mesh index is the bus's `Mesh` value).
    pub meshes: Vec<String>,
    /// Why this table may differ from the offline one for this config.
    pub warnings: Vec<String>,
}

/// Plans a live sweep: loads every rate's config (so a bad value stops it
/// before anything is sent), maps each profile to throttle, derives the
/// settling pause from the first mode's damping unless `settle_s` is given.
pub fn plan(
    config: Option<&Path>,
    set: &[Override],
    range: &ParamRange,
    settle_s: Option<f64>,
) -> Result<SweepPlan, RateSweepError> {
    if let Some(s) = settle_s {
        if !(s.is_finite() && s >= 0.0) {
            return Err(RateSweepError::Settle(s));
        }
    }
    let grid = Grid::new(vec![range.clone()]).map_err(CalibrateError::from)?;
    let base = sweep::load_with(config, set, &[])?;
    let mut runs = Vec::with_capacity(grid.len());
    for p in grid.points() {
        let rate = p.values[0];
        let cfg = sweep::load_with(config, set, &p.overrides(&grid))?;
        runs.push(rate_plan(&cfg, rate)?);
    }
    let tail = runs
        .iter()
        .map(|r| r.duration_s - r.profile_end_s)
        .fold(f64::INFINITY, f64::min);
    let sigma =
        |m: &crate::plant::model::Mode| m.damping_ratio * std::f64::consts::TAU * m.frequency_hz;
    let basis = base
        .model
        .modes
        .modes
        .iter()
        .enumerate()
        .min_by(|a, b| sigma(a.1).total_cmp(&sigma(b.1)))
        .filter(|(_, m)| sigma(m) > 0.0 && sigma(m).is_finite())
        .map(|(k, m)| SettleBasis {
            mode: k + 1,
            frequency_hz: m.frequency_hz,
            damping_ratio: m.damping_ratio,
            envelope_time_constant_s: 1.0 / sigma(m),
            decay_factor: SETTLE_DECAY,
            scenario_tail_s: tail,
        });
    let settle_s = match (settle_s, &basis) {
        (Some(s), _) => s,
        // The envelope e^(−ζ ω_n t) falls by SETTLE_DECAY in ln(SETTLE_DECAY)/(ζ ω_n);
        // the scenario's own quiet tail counts towards it.
        (None, Some(b)) => (SETTLE_DECAY.ln() * b.envelope_time_constant_s - tail).max(0.0),
        (None, None) => return Err(RateSweepError::NoSettleFromModes),
    };
    let mut warnings = Vec::new();
    if base.throttle.lag_s > 0.0 {
        warnings.push(format!(
            "engine.throttle.lag_s = {} s: the node's torque lags the throttle, the offline scenario's does not, \
             so fast tip-ins differ from `driveline sweep`; to compare like with like run the node and this \
             with --set engine.throttle.lag_s=0",
            base.throttle.lag_s
        ));
    }
    if base
        .model
        .powertrain
        .harmonics
        .iter()
        .any(|h| h.amplitude != 0.0)
    {
        warnings.push(
            "engine harmonics: clunk counts depend on the engine angle and speed at tip-in, which a live \
             run does not choose (each run also starts faster than the last); expect single-sided counts \
             to differ from the offline sweep by one or two"
                .to_owned(),
        );
    }
    let meshes: Vec<String> = base
        .model
        .powertrain
        .meshes
        .iter()
        .map(|m| m.name.clone())
        .collect();
    let manifest = Manifest {
        config: config.map_or_else(
            || config::EMBEDDED_NAME.to_owned(),
            |p| p.display().to_string(),
        ),
        name: base.name.clone(),
        overrides: set
            .iter()
            .map(|o| format!("{}={}", o.name, o.value))
            .collect(),
        points: grid.len(),
        grid,
        shard: None,
        meshes: meshes.clone(),
        manoeuvre: None,
    };
    let cruise_pct = runs.first().map_or(0.0, |r| r.throttle.at(0.0));
    Ok(SweepPlan {
        manifest,
        runs,
        settle_s,
        settle_basis: basis,
        lead_in_s: settle_s + tail,
        cruise_pct,
        meshes,
        warnings,
    })
}

fn rate_plan(cfg: &RunConfig, rate: f64) -> Result<RatePlan, RateSweepError> {
    let profile = &cfg.scenario.mean_torque;
    let duration_s = cfg.scenario.duration_s;
    let (first, last) = match profile.points() {
        [] => ((0.0, 0.0), (0.0, 0.0)),
        p => (p[0], p[p.len() - 1]),
    };
    if last.0 > duration_s || (last.1 - first.1).abs() > 1e-9 * first.1.abs().max(1.0) {
        return Err(RateSweepError::NotBackAtCruise {
            rate_nm_per_s: rate,
            end_s: last.0,
            duration_s,
        });
    }
    let throttle = throttle_profile(&cfg.throttle, profile).map_err(|torque_nm| {
        RateSweepError::Unreachable {
            rate_nm_per_s: rate,
            torque_nm,
        }
    })?;
    Ok(RatePlan {
        rate_nm_per_s: rate,
        throttle,
        duration_s,
        profile_end_s: last.0,
    })
}

/// What one run saw.
#[derive(Debug, Clone, Serialize)]
pub struct RunTally {
    /// Tip-in rate, N·m/s.
    pub rate_nm_per_s: f64,
    /// Start of the run on the sweep's time line, s.
    pub start_s: f64,
    /// End of its scenario, s.
    pub scenario_end_s: f64,
    /// End of its window (scenario plus settling pause), s.
    pub window_end_s: f64,
    /// Per mesh: single-sided and double-sided events.
    pub per_mesh: Vec<(u32, u32)>,
    /// Largest impact velocity, m/s (0 without events).
    pub max_impact_velocity_m_s: f64,
    /// Largest severity, J (0 without events).
    pub max_severity_j: f64,
    /// Events that arrived in the settling pause, after the scenario's end
    /// (the offline run stops at its end and would not have them).
    pub after_scenario: u32,
    /// Clunk frames the node sent but we did not receive, from gaps in the
    /// event counter (seen at the next frame received, and charged to its run).
    pub lost_clunk_frames: u32,
    /// The clunk frames, in order of arrival.
    pub clunks: Vec<ClunkSeen>,
}

impl RunTally {
    /// Clunk events received.
    pub fn events(&self) -> u32 {
        self.per_mesh.iter().map(|(s, d)| s + d).sum()
    }
}

/// What the controller saw of the node over the whole sweep (`tcu-sweep.json`).
#[derive(Debug, Clone, Serialize)]
pub struct LiveReport {
    /// The bus.
    pub interface: String,
    /// Cruise between runs, s.
    pub settle_s: f64,
    /// How the default settle follows from the first mode.
    pub settle_basis: Option<SettleBasis>,
    /// Cruise before the first run, s.
    pub lead_in_s: f64,
    /// One command per this, s.
    pub command_period_s: f64,
    /// Per run.
    pub runs: Vec<RunTally>,
    /// Clunk frames received before the first run (from the node's own start or the lead-in).
    pub clunks_before_first_run: u32,
    /// Lost clunk frames over all runs.
    pub lost_clunk_frames: u32,
    /// Valid node frames received.
    pub node_frames: u64,
    /// Node frames rejected by our E2E or range checks.
    pub frames_rejected: u64,
    /// Commands sent.
    pub commands_sent: u64,
    /// Commands the bus refused (full queue, interface down).
    pub commands_refused: u64,
    /// Command timeouts the node counted while the sweep ran (status frames).
    pub node_timeouts: u32,
    /// Deadlines the node missed while the sweep ran (status frames; a lower
    /// bound when `node_overruns_saturated`).
    pub node_overruns: u32,
    /// The node's overrun count reached its signal's maximum.
    pub node_overruns_saturated: bool,
    /// The node's last status.
    pub last_status: Option<StatusSeen>,
    /// Why this table may differ from the offline sweep's.
    pub warnings: Vec<String>,
}

/// What a live sweep gives.
#[derive(Debug, Clone)]
pub struct RateSweepOutcome {
    /// `sweep.csv` and `sweep.json`, in the offline sweep's format.
    pub table: SweepTable,
    /// `tcu-sweep.json`.
    pub report: LiveReport,
}

/// The live sweep's time line and what it has received.
#[derive(Debug, Clone)]
pub struct RateSweep {
    plan: SweepPlan,
    map: CompiledMap,
    /// The received message that carries the throttle, and its counter.
    command: usize,
    counter: u32,
    command_period_s: f64,
    starts_s: Vec<f64>,
    end_s: f64,
    /// One receiver per message of the node's. Frames are taken across lost
    /// ones (up to the counter's range): the clunk event counter, not the
    /// message counter, says how many clunk frames were lost, and a frame
    /// after a loss still carries a real event.
    node_rx: Vec<RxState>,
    values: QuantityValues,
    /// Where the overrun count saturates (its signal's top).
    overrun_max: u32,
    last_event_counter: Option<u8>,
    runs: Vec<RunTally>,
    before_first: u32,
    node_frames: u64,
    rejected: u64,
    commands_sent: u64,
    commands_refused: u64,
    timeouts_base: Option<u32>,
    timeouts: u32,
    overruns_base: Option<u32>,
    overruns: u32,
    overruns_saturated: bool,
    fault: Option<String>,
    last_status: Option<StatusSeen>,
}

impl RateSweep {
    /// The time line of `plan`, one command per `command_period_s`, on `map`
    /// (the node's): the throttle goes out in its message that carries one,
    /// the clunk events come in its clunk-triggered messages.
    pub fn new(
        plan: SweepPlan,
        map: CompiledMap,
        command_period_s: f64,
    ) -> Result<Self, RateSweepError> {
        let command = map
            .rx
            .iter()
            .position(|m| m.signals.iter().any(|s| s.command == Command::ThrottlePct))
            .ok_or_else(|| RateSweepError::NoThrottle(map.source.clone()))?;
        if !map.tx.iter().any(|m| m.trigger == TxTrigger::Clunk) {
            return Err(RateSweepError::NoClunkMessage(map.source.clone()));
        }
        let overrun_max = map
            .tx
            .iter()
            .flat_map(|m| m.pages.iter().flat_map(|p| &p.signals))
            .find(|s| s.quantity == Quantity::OverrunCount)
            .map_or(u32::MAX, |s| {
                (s.layout.physical_range().1 / s.from_si).clamp(0.0, f64::from(u32::MAX)) as u32
            });
        let mut t = plan.lead_in_s;
        let mut starts_s = Vec::with_capacity(plan.runs.len());
        let mut runs = Vec::with_capacity(plan.runs.len());
        for r in &plan.runs {
            starts_s.push(t);
            runs.push(RunTally {
                rate_nm_per_s: r.rate_nm_per_s,
                start_s: t,
                scenario_end_s: t + r.duration_s,
                window_end_s: t + r.duration_s + plan.settle_s,
                per_mesh: vec![(0, 0); plan.meshes.len()],
                max_impact_velocity_m_s: 0.0,
                max_severity_j: 0.0,
                after_scenario: 0,
                lost_clunk_frames: 0,
                clunks: Vec::new(),
            });
            t += r.duration_s + plan.settle_s;
        }
        Ok(Self {
            plan,
            node_rx: vec![RxState::default(); map.tx.len()],
            map,
            command,
            counter: 0,
            command_period_s,
            starts_s,
            end_s: t,
            values: QuantityValues::default(),
            overrun_max,
            last_event_counter: None,
            runs,
            before_first: 0,
            node_frames: 0,
            rejected: 0,
            commands_sent: 0,
            commands_refused: 0,
            timeouts_base: None,
            timeouts: 0,
            overruns_base: None,
            overruns: 0,
            overruns_saturated: false,
            fault: None,
            last_status: None,
        })
    }

    /// The plan.
    pub fn plan(&self) -> &SweepPlan {
        &self.plan
    }

    /// End of the last run's window, s.
    pub fn end_s(&self) -> f64 {
        self.end_s
    }

    /// The runs so far.
    pub fn runs(&self) -> &[RunTally] {
        &self.runs
    }

    /// The run whose window holds `t_s`, if any.
    pub fn run_at(&self, t_s: f64) -> Option<usize> {
        let i = self.starts_s.partition_point(|&s| s <= t_s);
        (i > 0 && t_s < self.end_s).then(|| i - 1)
    }

    /// The throttle asked for at `t_s`, %: the run's profile since its start
    /// (cruise again after its last point), cruise before the first and after the last.
    pub fn throttle_at(&self, t_s: f64) -> f64 {
        match self.run_at(t_s) {
            Some(i) => self.plan.runs[i].throttle.at(t_s - self.starts_s[i]),
            None => self.plan.cruise_pct,
        }
        .clamp(0.0, 100.0)
    }

    /// One controller tick at `t_s`: sends the command, then takes every frame waiting.
    pub fn step(&mut self, t_s: f64, bus: &mut impl Bus) {
        let mut cmd = CommandValues::default();
        cmd.set(Command::ThrottlePct, self.throttle_at(t_s));
        let m = &self.map.rx[self.command];
        let f = m.frame(&cmd, self.counter);
        self.counter = (self.counter + 1) % m.modulus();
        if bus.send(&f).is_ok() {
            self.commands_sent += 1;
        } else {
            self.commands_refused += 1;
        }
        self.drain(t_s, bus);
    }

    /// Takes every frame waiting, as received at `t_s`.
    pub fn drain(&mut self, t_s: f64, bus: &mut impl Bus) {
        while let Some(f) = bus.recv() {
            self.receive(t_s, &f);
        }
    }

    /// Takes one frame received at `t_s`.
    pub fn receive(&mut self, t_s: f64, f: &CanFrame) {
        let Some(i) = self.map.tx_index(MessageId::of(f)) else {
            return;
        };
        let m = &self.map.tx[i];
        let max_delta = m.modulus().saturating_sub(1);
        let page = if f.is_fd() != m.fd {
            Err(crate::can::RejectKind::WrongLength)
        } else {
            m.decode_within(f.data(), &mut self.node_rx[i], &mut self.values, max_delta)
        };
        let Ok(page) = page else {
            self.rejected += 1;
            return;
        };
        let carries = |q: Quantity| m.pages[page].signals.iter().any(|s| s.quantity == q);
        let v = self.values;
        let raw = |q: Quantity| v.get(q).round().clamp(0.0, 255.0) as u8;
        if m.trigger == TxTrigger::Clunk {
            let (mesh, sided) = (raw(Quantity::ClunkMesh), raw(Quantity::ClunkSided));
            let (Some(_), Some(sided)) = (
                ClunkMesh::from_raw_value(mesh),
                ClunkSided::from_raw_value(sided),
            ) else {
                self.rejected += 1;
                return;
            };
            if usize::from(mesh) >= self.plan.meshes.len() {
                // A mesh this config does not have: not a frame of this node's model.
                self.rejected += 1;
                return;
            }
            self.node_frames += 1;
            let seen = ClunkSeen::from_quantities(t_s, &v);
            let event_counter = seen.event_counter;
            // Frames between the last one received and this one (mod 256);
            // 255 would be this very event again, which the counter check refuses.
            let lost = self
                .last_event_counter
                .map_or(0, |prev| event_counter.wrapping_sub(prev).wrapping_sub(1));
            self.last_event_counter = Some(event_counter);
            let (impact, severity) = (seen.impact_velocity_m_s, seen.severity_j);
            let Some(i) = self.run_at(t_s) else {
                self.before_first += u32::from(t_s < self.end_s);
                return;
            };
            let run = &mut self.runs[i];
            run.lost_clunk_frames += u32::from(lost);
            let tally = &mut run.per_mesh[usize::from(mesh)];
            match sided {
                ClunkSided::Single => tally.0 += 1,
                ClunkSided::Double => tally.1 += 1,
            }
            run.max_impact_velocity_m_s = run.max_impact_velocity_m_s.max(impact);
            run.max_severity_j = run.max_severity_j.max(severity);
            run.after_scenario += u32::from(t_s >= run.scenario_end_s);
            run.clunks.push(seen);
            return;
        }
        self.node_frames += 1;
        if carries(Quantity::NodeState) {
            let status = StatusSeen::from_quantities(&v);
            let (timeouts, overruns) = (status.cmd_timeout_count, status.overrun_count);
            if t_s >= self.plan.lead_in_s {
                // Timeouts before the first run are the node's start alone.
                let base = *self.timeouts_base.get_or_insert(timeouts);
                self.timeouts = timeouts.saturating_sub(base);
                let base = *self.overruns_base.get_or_insert(overruns);
                self.overruns = overruns.saturating_sub(base);
                // The signal saturates: from there on the count only grows.
                self.overruns_saturated = overruns >= self.overrun_max;
            }
            if status.state == NodeState::Fault.label() && self.fault.is_none() {
                self.fault = Some(match self.run_at(t_s) {
                    Some(i) => format!(
                        "in run {} at {} N·m/s, t = {t_s:.3} s",
                        i + 1,
                        self.runs[i].rate_nm_per_s
                    ),
                    None => format!("at t = {t_s:.3} s"),
                });
            }
            self.last_status = Some(status);
        }
    }

    /// The table and the report; an error when the node was silent or faulted.
    pub fn finish(self, interface: &str) -> Result<RateSweepOutcome, RateSweepError> {
        if self.node_frames == 0 {
            return Err(RateSweepError::NodeSilent(self.end_s));
        }
        if let Some(at) = self.fault {
            return Err(RateSweepError::NodeFault(at));
        }
        let mut warnings = self.plan.warnings.clone();
        let lost: u32 = self.runs.iter().map(|r| r.lost_clunk_frames).sum();
        if lost > 0 {
            let per: Vec<String> = self
                .runs
                .iter()
                .enumerate()
                .filter(|(_, r)| r.lost_clunk_frames > 0)
                .map(|(i, r)| {
                    format!(
                        "run {} ({} N·m/s): {}",
                        i + 1,
                        r.rate_nm_per_s,
                        r.lost_clunk_frames
                    )
                })
                .collect();
            warnings.push(format!(
                "{lost} clunk frame(s) lost on the bus (event counter gaps; those rows undercount): {}",
                per.join(", ")
            ));
        }
        let late: u32 = self.runs.iter().map(|r| r.after_scenario).sum();
        if late > 0 {
            warnings.push(format!(
                "{late} clunk event(s) arrived after their scenario's end, in the settling pause \
                 (counted; the offline run ends with its scenario)"
            ));
        }
        if self.timeouts > 0 {
            warnings.push(format!(
                "the node counted {} command timeout(s) during the sweep: its throttle was not ours throughout",
                self.timeouts
            ));
        }
        if self.overruns > 0 || self.overruns_saturated {
            // Each missed deadline is a catch-up frame computed with the newest
            // command read, so the node applied the profile early by up to the burst.
            warnings.push(format!(
                "the node missed {}{} deadlines during the sweep: its catch-up runs missed frames with the \
                 newest command, which shifts ramps by up to a burst; velocities and threshold-level \
                 single-sided counts may then differ from the offline sweep",
                if self.overruns_saturated { "at least " } else { "" },
                self.overruns
            ));
        }
        if self.rejected > 0 {
            warnings.push(format!(
                "{} node frame(s) failed our E2E or range checks",
                self.rejected
            ));
        }
        let rows = self
            .runs
            .iter()
            .enumerate()
            .map(|(i, r)| SweepRow {
                point: i,
                values: vec![r.rate_nm_per_s],
                metrics: Metrics {
                    per_mesh: r.per_mesh.iter().map(|&(s, d)| (s, d, None)).collect(),
                    events: r.events(),
                    max_impact_velocity_m_s: r.max_impact_velocity_m_s,
                    max_severity_j: r.max_severity_j,
                    shuffle_p2p_rad_s: None,
                    max_jerk_m_s3: None,
                },
            })
            .collect();
        let report = LiveReport {
            interface: interface.to_owned(),
            settle_s: self.plan.settle_s,
            settle_basis: self.plan.settle_basis.clone(),
            lead_in_s: self.plan.lead_in_s,
            command_period_s: self.command_period_s,
            clunks_before_first_run: self.before_first,
            lost_clunk_frames: lost,
            node_frames: self.node_frames,
            frames_rejected: self.rejected,
            commands_sent: self.commands_sent,
            commands_refused: self.commands_refused,
            node_timeouts: self.timeouts,
            node_overruns: self.overruns,
            node_overruns_saturated: self.overruns_saturated,
            last_status: self.last_status,
            warnings,
            runs: self.runs,
        };
        Ok(RateSweepOutcome {
            table: SweepTable {
                manifest: self.plan.manifest,
                rows,
            },
            report,
        })
    }
}

/// Everything `driveline tcu --sweep-rate` checks before it opens the bus:
/// the range, the settle, every rate's config and profile, the DBC.
///
/// Commands go out once per node frame (`node.frame_period_s`), not at the
/// DBC's 10 ms cycle: the node holds each command for a frame, and a 10 ms
/// staircase would turn the baseline's 65 ms ramp into 7 steps and a fast
/// tip-in into one, which the offline scenario's ramp is not.
pub fn prepare(
    config: Option<&Path>,
    set: &[Override],
    range: &str,
    settle_s: Option<f64>,
) -> Result<RateSweep, RateSweepError> {
    let range = parse_rate_range(range)?;
    let p = plan(config, set, &range, settle_s)?;
    let cfg = sweep::load_with(config, set, &[])?;
    let map = CompiledMap::for_config(&cfg)?.map;
    RateSweep::new(p, map, cfg.node.frame_period_s)
}

/// Plays `sweep` on `bus` on the wall clock of `clock`: one command per
/// `command_period_s`, the throttle taken at the time actually reached (a
/// controller that was held up skips the commands it missed instead of
/// sending stale ones, so the profile stays on the clock, as the node's
/// catch-up keeps its simulation on it). Calls `on_run` as each run's window closes.
pub fn run_live(
    sweep: &mut RateSweep,
    bus: &mut impl Bus,
    clock: &mut impl Clock,
    stop: &AtomicBool,
    mut on_run: impl FnMut(usize, &RunTally),
) -> Result<(), RateSweepError> {
    let start = clock.now();
    let period = Nanos::from_secs_f64(sweep.command_period_s).0.max(1);
    let total = sweep.runs.len();
    let mut done = 0;
    let mut k = 0u64;
    loop {
        let elapsed = clock.now().saturating_sub(start);
        let t = elapsed.as_secs_f64();
        while done < total && sweep.runs[done].window_end_s <= t {
            on_run(done, &sweep.runs[done]);
            done += 1;
        }
        if t >= sweep.end_s {
            break;
        }
        if stop.load(Ordering::Relaxed) {
            return Err(RateSweepError::Interrupted { done, total });
        }
        sweep.step(t, bus);
        k = (k + 1).max(elapsed.0 / period + 1);
        clock.sleep_until(Nanos(start.0 + k * period));
    }
    Ok(())
}

/// Writes `dir/sweep.csv`, `dir/sweep.json` (as the offline sweep does) and
/// `dir/tcu-sweep.json`, all or none: they are written into a scratch
/// directory beside and moved in at the end, so a failure leaves no half table.
pub fn write_outcome(dir: &Path, out: &RateSweepOutcome) -> Result<(), RateSweepError> {
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source: std::io::Error| RateSweepError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let scratch = dir.join(format!(".tcu-sweep-{}.partial", std::process::id()));
    let result = (|| -> Result<(), RateSweepError> {
        sweep::write_table(&scratch, &out.table)?;
        let path = scratch.join("tcu-sweep.json");
        let json = serde_json::to_string_pretty(&out.report).expect("report serialises");
        std::fs::write(&path, json + "\n").map_err(io(&path))?;
        for name in ["sweep.json", "tcu-sweep.json", "sweep.csv"] {
            let to = dir.join(name);
            std::fs::rename(scratch.join(name), &to).map_err(io(&to))?;
        }
        Ok(())
    })();
    let _ = std::fs::remove_dir_all(&scratch);
    result
}

/// One line per run, for the command line.
pub fn describe_run(i: usize, total: usize, r: &RunTally, meshes: &[String]) -> String {
    let per: Vec<String> = meshes
        .iter()
        .zip(&r.per_mesh)
        .map(|(m, (s, d))| format!("{m} {s} single {d} double"))
        .collect();
    let mut line = format!(
        "run {}/{total}: {} N·m/s: {} clunk events ({}), max impact velocity {:.4} m/s, max severity {:.3e} J",
        i + 1,
        format_value(r.rate_nm_per_s),
        r.events(),
        per.join(", "),
        r.max_impact_velocity_m_s,
        r.max_severity_j
    );
    if r.lost_clunk_frames > 0 {
        line += &format!("; {} clunk frame(s) LOST", r.lost_clunk_frames);
    }
    line
}

/// Where the offline and the live table differ: per mesh and kind and in all
/// events, the counts must be equal; the largest impact velocity and severity
/// must agree within `rel_tol` (relative) plus the bus's resolution. Raw
/// re-entries, shuffle and jerk are not compared (the bus does not carry them).
pub fn differences(offline: &SweepTable, live: &SweepTable, rel_tol: f64) -> Vec<String> {
    let mut out = Vec::new();
    if offline.manifest.meshes != live.manifest.meshes {
        out.push(format!(
            "meshes {:?} vs {:?}",
            offline.manifest.meshes, live.manifest.meshes
        ));
        return out;
    }
    if offline.rows.len() != live.rows.len() {
        out.push(format!(
            "{} offline rows vs {} live rows",
            offline.rows.len(),
            live.rows.len()
        ));
    }
    // The resolution of ImpactVelocity (1e-4 m/s) and Severity (1e-6 J) in the DBC.
    let close = |a: f64, b: f64, abs: f64| (a - b).abs() <= rel_tol * a.abs().max(b.abs()) + abs;
    for (a, b) in offline.rows.iter().zip(&live.rows) {
        let rate = a.values.first().copied().unwrap_or(f64::NAN);
        if a.values != b.values {
            out.push(format!(
                "point {}: values {:?} vs {:?}",
                a.point, a.values, b.values
            ));
            continue;
        }
        for ((m, oa), ob) in offline
            .manifest
            .meshes
            .iter()
            .zip(&a.metrics.per_mesh)
            .zip(&b.metrics.per_mesh)
        {
            if (oa.0, oa.1) != (ob.0, ob.1) {
                out.push(format!(
                    "{rate} N·m/s: {m} single/double {}/{} offline vs {}/{} live",
                    oa.0, oa.1, ob.0, ob.1
                ));
            }
        }
        if a.metrics.events != b.metrics.events {
            out.push(format!(
                "{rate} N·m/s: {} events offline vs {} live",
                a.metrics.events, b.metrics.events
            ));
        }
        let (va, vb) = (
            a.metrics.max_impact_velocity_m_s,
            b.metrics.max_impact_velocity_m_s,
        );
        if !close(va, vb, 1e-4) {
            out.push(format!(
                "{rate} N·m/s: max impact velocity {va} offline vs {vb} m/s live"
            ));
        }
        let (sa, sb) = (a.metrics.max_severity_j, b.metrics.max_severity_j);
        if !close(sa, sb, 1e-6) {
            out.push(format!(
                "{rate} N·m/s: max severity {sa} offline vs {sb} J live"
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ramp across the map's 30 N·m corner (20 %): with the corner as a
    /// point, the throttle gives the torque ramp at every instant; without it,
    /// throttle linear between the ends would bend the torque at the corner.
    #[test]
    fn throttle_profile_follows_the_torque_across_map_corners() {
        let map = ThrottleMap {
            map: PiecewiseLinear::new(vec![(0.0, 0.0), (20.0, 30.0), (100.0, 140.0)]),
            lag_s: 0.0,
        };
        let torque = PiecewiseLinear::new(vec![(0.0, 10.0), (0.1, 10.0), (0.2, 140.0), (0.3, 5.0)]);
        let thr = throttle_profile(&map, &torque).unwrap();
        assert_eq!(
            thr.points().len(),
            6,
            "one corner each way: {:?}",
            thr.points()
        );
        for k in 0..=3000 {
            let t = k as f64 * 1e-4;
            let got = map.torque_nm(thr.at(t));
            assert!(
                (got - torque.at(t)).abs() < 1e-9,
                "t = {t}: {got} vs {}",
                torque.at(t)
            );
        }
        let too_much = PiecewiseLinear::new(vec![(0.0, 30.0), (0.1, 150.0)]);
        assert_eq!(throttle_profile(&map, &too_much).unwrap_err(), 150.0);
    }

    #[test]
    fn clunks_are_charged_to_the_window_they_arrive_in() {
        let cfg = crate::config::load_embedded(&[]).unwrap();
        let p = plan(
            None,
            &[],
            &parse_rate_range("1000:2000:2").unwrap(),
            Some(0.5),
        )
        .unwrap();
        let map = CompiledMap::for_config(&cfg).unwrap().map;
        let s = RateSweep::new(p, map, 1e-3).unwrap();
        let lead = s.plan().lead_in_s;
        let run = cfg.scenario.duration_s + 0.5;
        assert_eq!(s.run_at(lead - 1e-6), None);
        assert_eq!(s.run_at(lead), Some(0));
        assert_eq!(s.run_at(lead + run - 1e-6), Some(0));
        assert_eq!(s.run_at(lead + run), Some(1));
        assert_eq!(s.run_at(s.end_s()), None);
        // Cruise outside the runs, the profile inside.
        assert_eq!(s.throttle_at(0.0), s.plan().cruise_pct);
        assert!(s.throttle_at(lead + 0.5) > 90.0, "held at the peak");
    }
}
