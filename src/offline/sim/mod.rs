//! Offline runs: a config's scenario through the stepper and the clunk detector,
//! as a library call (for studies, sweeps and calibration) and as files.
//!
//! Data enters as a [`RunConfig`]; it leaves as a [`SimResult`] (events, counts,
//! an optional decimated [`Trace`]) which [`output`] writes as CSV/JSON and
//! [`crate::offline::plot::run_figures`] as PNG figures.

pub mod batch;
pub mod mesh_order;
pub mod output;

use std::time::Instant;

use crate::config::RunConfig;
use crate::plant::clunk::{ClunkDetector, ClunkEvent, ClunkNotice, Sided};
use crate::plant::drivetrain::{Drivetrain, DrivetrainError, GearReport, ShiftRecord};
use crate::plant::limits::MAX_COORDS;
use crate::plant::manoeuvre::{with_window, Manoeuvre, ManoeuvreKind, ManoeuvreWindow};
use crate::plant::model::Model;
use crate::plant::solver::{ClutchTransition, LaneStepper, SolverCounts, SolverError, StepReport};
use mesh_order::{MeshOrderContent, MeshOrderTracker};

pub use batch::run_many;

/// Errors of an offline run.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The stepper could not be prepared.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// The model's operating point could not be found.
    #[error(transparent)]
    Model(#[from] crate::plant::model::ModelError),
    /// A gear state's stepper could not be prepared.
    #[error(transparent)]
    Drivetrain(#[from] DrivetrainError),
    /// The state became non-finite (a run-away configuration).
    #[error("the state became non-finite at t = {t_s} s")]
    NonFinite {
        /// Time of the first non-finite state, s.
        t_s: f64,
    },
}

/// What to keep from a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimOptions {
    /// Keep a trace row every `decimate` steps (0: no trace).
    pub decimate: usize,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self { decimate: 10 }
    }
}

/// A decimated time history, one row per kept step (the initial state first).
#[derive(Debug, Clone, Default)]
pub struct Trace {
    /// Coordinate names.
    pub coordinates: Vec<String>,
    /// Mesh names.
    pub meshes: Vec<String>,
    /// Time of each row, s.
    pub t_s: Vec<f64>,
    /// Engine torque with harmonics, N·m.
    pub engine_torque_nm: Vec<f64>,
    /// Mean engine torque, N·m.
    pub mean_torque_nm: Vec<f64>,
    /// Absolute angles, row-major (rows × coordinates), rad.
    pub theta_rad: Vec<f64>,
    /// Speeds, row-major, rad/s.
    pub omega_rad_s: Vec<f64>,
    /// Mesh relative displacement, row-major (rows × meshes), m.
    pub x_rel_m: Vec<f64>,
    /// Mesh contact codes (−1 coast, 0 free, 1 drive), row-major.
    pub contact: Vec<i8>,
    /// Clutch names.
    pub clutches: Vec<String>,
    /// Clutch slip speeds (driving less driven), row-major (rows × clutches), rad/s.
    pub clutch_slip_rad_s: Vec<f64>,
    /// Clutch torques, row-major, N·m.
    pub clutch_torque_nm: Vec<f64>,
    /// Clutch state codes (0 stuck, 1 slipping forward, −1 slipping backward), row-major.
    pub clutch_state: Vec<i8>,
    /// The torque converter's name, when the model has one.
    pub converter: Option<String>,
    /// Its speed ratio (turbine over pump), pump torque and turbine torque, N·m, one row each.
    pub converter_sr: Vec<f64>,
    /// With a gearbox: the gear engaged (the off-going one in a shift) and
    /// the shift phase code ([`crate::plant::drivetrain::ShiftPhase::code`]), per row.
    pub gear: Vec<u8>,
    /// See [`Trace::gear`].
    pub shift_phase: Vec<u8>,
    /// Pump torque (negative: absorbed), N·m.
    pub converter_pump_nm: Vec<f64>,
    /// Turbine torque, N·m.
    pub converter_turbine_nm: Vec<f64>,
}

impl Trace {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// True when no row was kept.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Speed of coordinate `c` in every row, rad/s.
    pub fn omega_of(&self, c: usize) -> impl Iterator<Item = f64> + '_ {
        let n = self.coordinates.len();
        self.omega_rad_s.iter().skip(c).step_by(n).copied()
    }

    /// Angle of coordinate `c` in every row, rad.
    pub fn theta_of(&self, c: usize) -> impl Iterator<Item = f64> + '_ {
        let n = self.coordinates.len();
        self.theta_rad.iter().skip(c).step_by(n).copied()
    }

    /// Relative displacement of mesh `m` in every row, m.
    pub fn x_rel_of(&self, m: usize) -> impl Iterator<Item = f64> + '_ {
        let k = self.meshes.len();
        self.x_rel_m.iter().skip(m).step_by(k).copied()
    }

    /// An empty trace of a run of `steps` steps keeping every `decimate`-th, sized for it.
    fn for_run(model: &Model, clutches: Vec<String>, steps: u64, decimate: usize) -> Self {
        let rows = steps as usize / decimate + 2;
        let n = model.dof();
        let m = model.powertrain.meshes.len();
        let nc = clutches.len();
        Trace {
            coordinates: model
                .powertrain
                .coordinates
                .iter()
                .map(|c| c.name.clone())
                .collect(),
            meshes: model
                .powertrain
                .meshes
                .iter()
                .map(|c| c.name.clone())
                .collect(),
            t_s: Vec::with_capacity(rows),
            engine_torque_nm: Vec::with_capacity(rows),
            mean_torque_nm: Vec::with_capacity(rows),
            theta_rad: Vec::with_capacity(rows * n),
            omega_rad_s: Vec::with_capacity(rows * n),
            x_rel_m: Vec::with_capacity(rows * m),
            contact: Vec::with_capacity(rows * m),
            clutches,
            clutch_slip_rad_s: Vec::with_capacity(rows * nc),
            clutch_torque_nm: Vec::with_capacity(rows * nc),
            clutch_state: Vec::with_capacity(rows * nc),
            converter: model.powertrain.converters.first().map(|c| c.name.clone()),
            converter_sr: Vec::new(),
            converter_pump_nm: Vec::new(),
            converter_turbine_nm: Vec::new(),
            gear: Vec::new(),
            shift_phase: Vec::new(),
        }
    }

    /// [`Trace::push`] from lane `l` of a batch (a model without clutches,
    /// converter or gearbox: the same values as from its drivetrain), with
    /// the batch's [`LaneStepper::states`] in `theta` and `omega`.
    fn push_lane<const L: usize>(
        &mut self,
        ls: &LaneStepper<L>,
        l: usize,
        theta: &[[f64; L]],
        omega: &[[f64; L]],
    ) {
        self.t_s.push(ls.time_s());
        self.engine_torque_nm.push(ls.engine_torque_nm(l));
        self.mean_torque_nm.push(ls.mean_torque_nm(l));
        for (th, om) in theta.iter().zip(omega).take(ls.dof()) {
            self.theta_rad.push(th[l]);
            self.omega_rad_s.push(om[l]);
        }
        for m in 0..ls.meshes() {
            self.x_rel_m.push(ls.x_rel_m(l, m));
            self.contact.push(ls.contact(l, m).code());
        }
    }

    fn push(&mut self, st: &Drivetrain) {
        self.t_s.push(st.time_s());
        self.engine_torque_nm.push(st.engine_torque_nm());
        self.mean_torque_nm.push(st.mean_torque_nm());
        let n = st.dof();
        let (mut theta, mut omega) = ([0.0; MAX_COORDS], [0.0; MAX_COORDS]);
        st.state_abs_into(&mut theta[..n], &mut omega[..n]);
        self.theta_rad.extend_from_slice(&theta[..n]);
        self.omega_rad_s.extend_from_slice(&omega[..n]);
        for (m, c) in st.contact().iter().enumerate() {
            self.x_rel_m.push(st.x_rel_m(m));
            self.contact.push(c.code());
        }
        for c in 0..st.clutch_count() {
            self.clutch_slip_rad_s.push(st.clutch_slip_rad_s(c));
            self.clutch_torque_nm.push(st.clutch_torque_nm(c));
            self.clutch_state.push(st.clutch_state(c).code());
        }
        if let Some(t) = st.converter_torques() {
            self.converter_sr.push(t.speed_ratio);
            self.converter_pump_nm.push(t.pump_nm);
            self.converter_turbine_nm.push(t.turbine_nm);
        }
        if st.gearbox().is_some() {
            self.gear.push(st.gear());
            self.shift_phase.push(st.shift_phase().code());
        }
    }
}

/// Clunk events of one mesh by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ImpactCounts {
    /// Single-sided events.
    pub single: u32,
    /// Double-sided events.
    pub double: u32,
}

impl ImpactCounts {
    /// All events.
    pub fn total(&self) -> u32 {
        self.single + self.double
    }
}

/// The outcome of an offline run.
#[derive(Debug, Clone)]
pub struct SimResult {
    /// Config name.
    pub name: String,
    /// Mesh names, in mesh index order.
    pub mesh_names: Vec<String>,
    /// Clunk events in order of their first impact.
    pub events: Vec<ClunkEvent>,
    /// Raw contact re-entries per mesh.
    pub raw_impacts: Vec<u64>,
    /// Clutch names, in clutch index order.
    pub clutch_names: Vec<String>,
    /// Every clutch lock-up and break-away, in time order.
    pub clutch_transitions: Vec<ClutchTransition>,
    /// Every shift, in time order (the last one unfinished when the run ended in it).
    pub shifts: Vec<ShiftRecord>,
    /// Solver work counts.
    pub counts: SolverCounts,
    /// Simulated time, s.
    pub simulated_time_s: f64,
    /// Wall-clock time of the stepping loop, s.
    pub wall_time_s: f64,
    /// The decimated trace, when asked for.
    pub trace: Option<Trace>,
    /// The scenario's manoeuvre windows (what `events` are attributed to).
    pub manoeuvres: Vec<ManoeuvreWindow>,
    /// Shuffle amplitude: peak-to-peak, after the first change of the mean torque,
    /// of the engine speed less the vehicle speed referred to the engine
    /// (the driveline's wind-up rate, in which the rigid-body acceleration cancels), rad/s.
    /// With the engine behind a clutch (a lock-up clutch), the speed of the
    /// clutch's other side (the turbine) stands for the engine's, so that a
    /// slip is not counted as shuffle. With a gearbox, at the gear engaged,
    /// and not while a shift runs (its speed change is not a wind-up).
    pub shuffle_peak_to_peak_rad_s: f64,
    /// Each mesh with a transmission error: the driven gear's speed at its
    /// tooth-mesh orders over the run ([`mesh_order`]).
    pub mesh_orders: Vec<MeshOrderContent>,
}

impl SimResult {
    /// Keeps only the events of one kind of manoeuvre (`sweep`/`calibrate
    /// --manoeuvre`); the raw re-entries, solver counts and shuffle stay those
    /// of the whole run.
    pub fn retain_manoeuvre(&mut self, kind: ManoeuvreKind) {
        self.events.retain(|e| e.manoeuvre.kind == kind);
    }

    /// Events per manoeuvre window, in window order.
    pub fn events_per_manoeuvre(&self) -> Vec<(ManoeuvreWindow, Vec<&ClunkEvent>)> {
        self.manoeuvres
            .iter()
            .map(|w| {
                let evs = self
                    .events
                    .iter()
                    .filter(|e| {
                        e.manoeuvre.kind == w.manoeuvre.kind
                            && e.manoeuvre.start_s == w.manoeuvre.start_s
                    })
                    .collect();
                (*w, evs)
            })
            .collect()
    }

    /// Clunk events per mesh and kind.
    pub fn impacts_per_mesh(&self) -> Vec<ImpactCounts> {
        let mut out = vec![ImpactCounts::default(); self.mesh_names.len()];
        for ev in &self.events {
            match ev.sided {
                Sided::Single => out[ev.mesh].single += 1,
                Sided::Double => out[ev.mesh].double += 1,
            }
        }
        out
    }

    /// Largest impact velocity over all events, m/s (0 without events).
    pub fn max_impact_velocity_m_s(&self) -> f64 {
        self.events
            .iter()
            .map(|e| e.impact_velocity_m_s)
            .fold(0.0, f64::max)
    }

    /// Largest severity over all events, J (0 without events).
    pub fn max_severity_j(&self) -> f64 {
        self.events.iter().map(|e| e.severity_j).fold(0.0, f64::max)
    }

    /// Time of the first event, s.
    pub fn first_impact_s(&self) -> Option<f64> {
        self.events.first().map(|e| e.t_s)
    }

    /// Simulated time per wall-clock time.
    pub fn realtime_factor(&self) -> f64 {
        if self.wall_time_s > 0.0 {
            self.simulated_time_s / self.wall_time_s
        } else {
            f64::INFINITY
        }
    }
}

/// Runs a config's scenario offline.
pub fn run(cfg: &RunConfig, opts: SimOptions) -> Result<SimResult, SimError> {
    run_observed(cfg, opts, &mut |_| {})
}

/// [`run`], calling `on_row` with the trace after each row it keeps (the
/// first at t = 0): `driveline sim` writes `trace.csv` from it while the run
/// goes on ([`output::TraceStreamer`]).
pub fn run_observed(
    cfg: &RunConfig,
    opts: SimOptions,
    on_row: &mut dyn FnMut(&Trace),
) -> Result<SimResult, SimError> {
    let model = &cfg.model;
    let profile = &cfg.scenario.mean_torque;
    let mut run = ScenarioRun::new(cfg)?;
    let mut clutch_transitions = Vec::new();
    let steps = step_count(cfg);
    let mut trace = (opts.decimate > 0)
        .then(|| Trace::for_run(model, run.st.clutch_names().to_vec(), steps, opts.decimate));
    if let Some(tr) = trace.as_mut() {
        tr.push(&run.st);
        on_row(tr);
    }
    let mut events = Vec::new();
    let mut collect = |n: ClunkNotice| {
        if let ClunkNotice::Closed(ev) = n {
            events.push(ev);
        }
    };
    let e = shuffle_coordinate(model);
    let road = model.powertrain.road_load_coordinate;
    let projected = shuffle_speeds_projected(model);
    let ratio = |st: &Drivetrain| st.stepper().rigid_ratio(road) / st.stepper().rigid_ratio(e);
    let mut road_ratio = ratio(&run.st);
    let mut shifts: Vec<ShiftRecord> = Vec::new();
    let shuffle_from = shuffle_from_s(cfg);
    let (mut w_min, mut w_max) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut orders = MeshOrderTracker::new(model, steps);
    let started = Instant::now();
    for k in 1..=steps {
        let t_end = run.next_end_s(cfg);
        let gear = run.step(cfg, profile.at(t_end), &mut collect)?;
        let st = &run.st;
        if let Some(s) = gear.shift_started {
            shifts.push(s);
        }
        if let Some(s) = gear.shift_ended {
            if let Some(last) = shifts.last_mut() {
                *last = s;
            }
            road_ratio = ratio(st);
        }
        clutch_transitions.extend(run.report.clutches.iter().flatten());
        // Not during a shift: the engine then changes its speed to the
        // vehicle's, which is the shift and not a wind-up.
        if t_end >= shuffle_from && st.shift().is_none() {
            let (w_e, w_road) = if projected {
                st.engine_and_road_speeds()
            } else {
                st.omega_pair(e, road)
            };
            let w = w_e - w_road / road_ratio;
            w_min = w_min.min(w);
            w_max = w_max.max(w);
        }
        if let Some(tr) = trace.as_mut() {
            if (k as usize).is_multiple_of(opts.decimate) {
                tr.push(st);
                on_row(tr);
            }
        }
        if let Some(o) = orders.as_mut() {
            o.add(k, st);
        }
    }
    let wall_time_s = started.elapsed().as_secs_f64();
    run.finish(&mut collect);
    let ScenarioRun { st, det, .. } = run;
    events.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    let windows = &cfg.scenario.manoeuvres;
    let manoeuvres = shifts.iter().fold(windows.clone(), |w, s| {
        let end = s.end_s.unwrap_or(cfg.scenario.duration_s);
        with_window(&w, ManoeuvreKind::Shift, s.start_s, end)
    });
    Ok(SimResult {
        name: cfg.name.clone(),
        mesh_names: model
            .powertrain
            .meshes
            .iter()
            .map(|m| m.name.clone())
            .collect(),
        events,
        raw_impacts: det.raw_impacts().to_vec(),
        clutch_names: st.clutch_names().to_vec(),
        clutch_transitions,
        shifts,
        counts: st.counts(),
        simulated_time_s: st.time_s(),
        wall_time_s,
        trace,
        manoeuvres,
        shuffle_peak_to_peak_rad_s: peak_to_peak(w_min, w_max),
        mesh_orders: orders.map(|o| o.finish()).unwrap_or_default(),
    })
}

/// From when a run takes the shuffle's speed range: the mean-torque
/// profile's second point, where the first manoeuvre starts (0 for a
/// profile of one point).
fn shuffle_from_s(cfg: &RunConfig) -> f64 {
    cfg.scenario
        .mean_torque
        .points()
        .get(1)
        .map_or(0.0, |p| p.0)
}

/// The shuffle's peak-to-peak speed from its range (0 when no speed was
/// taken).
fn peak_to_peak(w_min: f64, w_max: f64) -> f64 {
    if w_max >= w_min {
        w_max - w_min
    } else {
        0.0
    }
}

/// A config's scenario stepping in place, one solver step a call: what
/// [`run_observed`] loops over, and what an FMU instance holds between
/// communication points.
///
/// It holds only the run's dynamic state; the config comes with every call,
/// so that the holder can own both. Each step applies what the scenario
/// drives at that step (manoeuvre windows, load inputs, clutch capacities,
/// gear requests) exactly as a whole run does; the mean torque is the
/// caller's (the scenario's own is `scenario.mean_torque.at(next_end_s)`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct ScenarioRun {
    st: Drivetrain,
    det: ClunkDetector,
    /// The manoeuvre window of the last step's start.
    window: usize,
    /// The next of the scenario's gear requests.
    next_shift: usize,
    /// Steps done.
    k: u64,
    drives_loads: bool,
    drives_clutches: bool,
    /// What the last step did, lent out by [`ScenarioRun::report`]: some
    /// 330 bytes, which returned by value through the layers cost three
    /// copies a step (about 140 instructions of a 1 700-instruction step).
    #[serde(skip)]
    report: StepReport,
}

impl ScenarioRun {
    /// The run at t = 0: the steady state of the scenario's start, each
    /// clutch at its capacity then, and the first manoeuvre window.
    pub fn new(cfg: &RunConfig) -> Result<Self, SimError> {
        let model = &cfg.model;
        let mut st = Drivetrain::new(model, cfg.solver)?;
        let profile = &cfg.scenario.mean_torque;
        let inputs0 = cfg.scenario.load_inputs_at(&model.powertrain.loads, 0.0);
        let (theta, omega) =
            model.steady_state_with(profile.at(0.0), cfg.initial_engine_speed_rad_s, &inputs0)?;
        // The scenario drives the clutch elements; a gear's clutches belong to its shifts.
        let clutches = model.powertrain.element_clutches();
        cfg.scenario.set_clutch_capacities(clutches, 0.0, &mut st);
        st.set_state(&theta, &omega, profile.at(0.0), 0)?;
        st.set_load_inputs(&inputs0);
        let mut det = ClunkDetector::new(model, cfg.clunk);
        if let Some(w) = cfg.scenario.manoeuvres.first() {
            det.set_manoeuvre(w.manoeuvre);
        }
        Ok(Self {
            st,
            det,
            window: 0,
            next_shift: 0,
            k: 0,
            drives_loads: cfg.scenario.drives_loads(),
            drives_clutches: cfg.scenario.drives_clutches(),
            report: StepReport::default(),
        })
    }

    /// Steps done since t = 0.
    pub fn steps_done(&self) -> u64 {
        self.k
    }

    /// The end time of the next step, s (`k · h`, not a running sum, so
    /// that it does not drift over a long run).
    pub fn next_end_s(&self, cfg: &RunConfig) -> f64 {
        step_end_s(self.k + 1, cfg.solver.step_s)
    }

    /// The drivetrain after the last step.
    pub fn drivetrain(&self) -> &Drivetrain {
        &self.st
    }

    /// The clunk detector after the last step.
    pub fn detector(&self) -> &ClunkDetector {
        &self.det
    }

    /// One solver step to [`ScenarioRun::next_end_s`] with `mean_torque_nm`
    /// at its end; clunk notices go to `notify`. A non-finite state is an
    /// error (the run cannot go on). Returns the step's gear changes; what
    /// else it did is [`ScenarioRun::report`].
    pub fn step(
        &mut self,
        cfg: &RunConfig,
        mean_torque_nm: f64,
        notify: &mut impl FnMut(ClunkNotice),
    ) -> Result<GearReport, SimError> {
        let h = cfg.solver.step_s;
        let t_end = self.next_end_s(cfg);
        let windows = &cfg.scenario.manoeuvres;
        let loads = &cfg.model.powertrain.loads;
        let st = &mut self.st;
        let det = &mut self.det;
        // The window of the step's start (window ends lie on profile points or
        // are given; a step straddling one is attributed to the earlier).
        let t_start = t_end - h;
        while self.window + 1 < windows.len() && t_start >= windows[self.window].end_s {
            self.window += 1;
            // A shift under way stays the manoeuvre.
            if st.shift().is_none() {
                det.set_manoeuvre(windows[self.window].manoeuvre);
            }
        }
        if self.drives_loads {
            // Held over the step from its start, as the loads themselves are.
            st.set_load_inputs(&cfg.scenario.load_inputs_at(loads, t_start));
        }
        if self.drives_clutches {
            // At the step's end, as the mean torque: the step ramps between.
            let clutches = cfg.model.powertrain.element_clutches();
            cfg.scenario.set_clutch_capacities(clutches, t_end, st);
        }
        // A gear request acts from the first step starting at or after it
        // (within half a step, so that a request on a step boundary is not
        // lost to rounding).
        while let Some(sh) = cfg.scenario.shifts.get(self.next_shift) {
            if sh.at_s > t_start + 0.5 * h {
                break;
            }
            st.request_gear(sh.gear, sh.intervention)?;
            self.next_shift += 1;
        }
        let gear = st.step_into(mean_torque_nm, &mut self.report);
        self.k += 1;
        // A shift is the manoeuvre from its start to its end, as in the node;
        // what ran before it resumes after it (`with_window`).
        if let Some(s) = gear.shift_started {
            det.set_manoeuvre(Manoeuvre {
                kind: ManoeuvreKind::Shift,
                start_s: s.start_s,
            });
        }
        det.process(&self.report, st.time_s(), &mut *notify);
        // The step that ends a shift is the shift's; what follows resumes.
        if gear.shift_ended.is_some() {
            det.set_manoeuvre(Manoeuvre {
                kind: windows[self.window].manoeuvre.kind,
                start_s: t_end,
            });
        }
        if !st.is_finite() {
            return Err(SimError::NonFinite { t_s: t_end });
        }
        Ok(gear)
    }

    /// What the last step did: contact changes, raw impacts and clutch
    /// transitions (the default before the first step).
    pub fn report(&self) -> &StepReport {
        &self.report
    }

    /// The run at t = 0 taken apart into its one stepper and its detector:
    /// what a batch in lanes starts each lane from ([`batch`]); `None` for
    /// a model with a gearbox.
    pub(crate) fn into_start(self) -> Option<(crate::plant::solver::Stepper, ClunkDetector)> {
        Some((self.st.into_stepper()?, self.det))
    }

    /// Closes the event still open at the end of the run.
    pub fn finish(&mut self, notify: &mut impl FnMut(ClunkNotice)) {
        self.det.finish(&mut *notify);
    }
}

/// The end of step `k` (from 1) at step `h`, s: `k · h`, through i64,
/// one instruction on x86-64 where a u64 takes a dozen (the same value: a
/// step count stays far below 2⁶³). A run alone and a batch share it.
fn step_end_s(k: u64, h: f64) -> f64 {
    (k as i64) as f64 * h
}

/// The steps of a config's scenario.
fn step_count(cfg: &RunConfig) -> u64 {
    (cfg.scenario.duration_s / cfg.solver.step_s).round() as u64
}

/// Whether the shuffle's two speeds are the step's own projections
/// ([`Stepper::engine_and_road_speeds`](crate::plant::solver::Stepper::engine_and_road_speeds)):
/// the engine's, and a road load on one coordinate. The step keeps them
/// anyway, where two more sums over the modes every step were a tenth of
/// the instructions of a run alone and of a batch (callgrind: the
/// baseline's `run_observed` 280 → 253 M, a batch of eight 499 → 454 M).
/// Otherwise (a turbine standing for the engine, a road load shared by two
/// wheels) the two coordinates' speeds.
fn shuffle_speeds_projected(model: &crate::plant::model::Model) -> bool {
    let p = &model.powertrain;
    shuffle_coordinate(model) == p.engine_coordinate && p.loads.road_shared_with.is_empty()
}

/// The coordinate whose wind-up against the vehicle measures the shuffle:
/// the engine, or, when a clutch's free side holds the engine, that
/// clutch's other side (see [`SimResult::shuffle_peak_to_peak_rad_s`]).
fn shuffle_coordinate(model: &crate::plant::model::Model) -> usize {
    let p = &model.powertrain;
    let e = p.engine_coordinate;
    // A gear's clutch does not count: behind it the engine is the input's.
    for (c, u) in p.element_clutches().iter().zip(&model.clutch_slip_shapes) {
        if let Some(u) = u {
            if u[e] != 0.0 {
                return if u[c.driving] != 0.0 {
                    c.driven
                } else {
                    c.driving
                };
            }
        }
    }
    e
}

/// A short human summary of a run: events and speed.
pub fn describe(r: &SimResult) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: {:.3} s simulated in {:.3} s ({:.0}x real time), {} steps, {} contact switches",
        r.name,
        r.simulated_time_s,
        r.wall_time_s,
        r.realtime_factor(),
        r.counts.steps,
        r.counts.contact_switches
    );
    for ((m, c), raw) in r
        .mesh_names
        .iter()
        .zip(r.impacts_per_mesh())
        .zip(&r.raw_impacts)
    {
        let _ = writeln!(
            s,
            "  {m}: {} clunk events ({} single, {} double), {raw} raw re-entries",
            c.total(),
            c.single,
            c.double
        );
    }
    for o in &r.mesh_orders {
        let _ = writeln!(
            s,
            "  {}: driven gear at the mesh order ({} teeth) {:.4} rpm, at twice it {:.4} rpm",
            o.mesh, o.teeth, o.driven_speed_rpm[0], o.driven_speed_rpm[1]
        );
    }
    let per: Vec<String> = r
        .events_per_manoeuvre()
        .iter()
        .map(|(w, evs)| {
            format!(
                "{} {:.3}-{:.3} s: {}",
                w.manoeuvre.kind,
                w.manoeuvre.start_s,
                w.end_s,
                evs.len()
            )
        })
        .collect();
    for (i, name) in r.clutch_names.iter().enumerate() {
        let mine = || r.clutch_transitions.iter().filter(move |c| c.clutch == i);
        let locks = mine().filter(|c| c.is_lock_up()).count();
        let _ = writeln!(
            s,
            "  {name}: {locks} lock-ups, {} break-aways{}",
            mine().count() - locks,
            mine()
                .map(|c| format!(" | {} at {:.5} s ({:.1} N·m)", c.kind(), c.t_s, c.torque_nm))
                .take(6)
                .collect::<String>()
        );
    }
    for sh in &r.shifts {
        let at = |t: Option<f64>| t.map_or_else(|| "not yet".to_owned(), |t| format!("{t:.5} s"));
        let _ = writeln!(
            s,
            "  shift {}→{} at {:.5} s: on-coming clutch engaged {}, shift ended {}",
            sh.from,
            sh.to,
            sh.start_s,
            at(sh.engaged_s),
            at(sh.end_s)
        );
    }
    let _ = writeln!(s, "  events by manoeuvre: {}", per.join(", "));
    for ev in &r.events {
        let _ = writeln!(
            s,
            "  t = {:.5} s  {:<13} {:<5} {:<6} v = {:.4} m/s  rebounds {:>3}  severity {:.3e} J  {}",
            ev.t_s,
            r.mesh_names[ev.mesh],
            ev.flank.name(),
            ev.sided.name(),
            ev.impact_velocity_m_s,
            ev.rebounds,
            ev.severity_j,
            ev.manoeuvre.kind
        );
    }
    s
}
