//! The stepped vehicle: the stepper of the gear state it is in, and the
//! shift it is making.
//!
//! Without a gearbox this is one [`Stepper`] and adds a branch per step.
//! With one, every gear state (each gear, each ordered pair of gears) has
//! its own model and stepper, all prepared in [`Drivetrain::new`] before
//! anything runs; a shift moves the state from the off-going gear's stepper
//! to the shift's and, once the on-coming clutch holds, on to the on-coming
//! gear's ([`Stepper::continue_from`]). That keeps every stepper's matrices
//! constant and its Woodbury tables at most `2^rows` (a shift adds one row),
//! so memory grows with the number of gears squared, not exponentially with
//! the clutches (`docs/solver.md`, "Gear shifts").
//!
//! A shift is a clutch-to-clutch handover ([`Gearbox::shift_capacities`]).
//! The on-coming clutch engages once its slip has the sign of the torque the
//! off-going one carried when the shift began, so that it takes that torque
//! over: at once in a power-on upshift or a coasting downshift; after the
//! engine has flared up to it (power-on downshift) or fallen to it (coasting
//! upshift) otherwise. The shift ends when the on-coming clutch is stuck at
//! its full capacity and the off-going one has none left.

use crate::plant::limits::{MAX_CLUTCHES, MAX_GEARS};
use crate::plant::model::{
    ConverterTorques, GearState, Gearbox, LoadInputs, Loads, Model, ModelError,
};
use crate::plant::solver::{
    ClutchState, Contact, SolverCounts, SolverError, SolverSettings, StepReport, Stepper,
};

/// Errors while preparing a drivetrain or asking it for a gear.
#[derive(Debug, thiserror::Error)]
pub enum DrivetrainError {
    /// A gear state's model could not be assembled.
    #[error("gear state {state:?}: {source}")]
    Model {
        /// The state.
        state: GearState,
        /// Cause.
        source: ModelError,
    },
    /// A stepper could not be prepared.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// A gear that the gearbox does not have (or no gearbox at all).
    #[error("no gear {gear}: {reason}")]
    NoGear {
        /// The gear asked for.
        gear: u8,
        /// Why not.
        reason: String,
    },
}

/// `model` reassembled in gear `gear` (for its modal table).
pub fn model_in_gear(model: &Model, gear: u8) -> Result<Model, DrivetrainError> {
    let p = &model.powertrain;
    let Some(gb) = &p.gearbox else {
        return Err(DrivetrainError::NoGear {
            gear,
            reason: "the model has no gearbox (`kind = \"gearbox\"`)".into(),
        });
    };
    let state = GearState::InGear(gear);
    let pt = p.in_state(state).ok_or_else(|| DrivetrainError::NoGear {
        gear,
        reason: format!("the gearbox has gears 1 to {}", gb.gear_count()),
    })?;
    Model::new(pt).map_err(|source| DrivetrainError::Model { state, source })
}

/// A torque intervention over a shift's inertia phase: the mean engine
/// torque is cut by `reduction` from a torque phase after the on-coming
/// clutch engaged until it locks up, ramped in and out over `ramp_s` (a cut
/// in one step would be a tip-out and a tip-in of its own; a ramp-out that
/// outlasts the shift is finished after it).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct TorqueIntervention {
    /// The share of the mean torque cut, 0–1.
    pub reduction: f64,
    /// Ramp in and out, s (0: a step).
    pub ramp_s: f64,
}

impl TorqueIntervention {
    /// No intervention.
    pub const NONE: Self = Self {
        reduction: 0.0,
        ramp_s: 0.0,
    };

    /// The factor on the mean torque `t` seconds after the torque phase
    /// ended, and `since_lock` seconds after the on-coming clutch locked up.
    fn factor(&self, t: f64, since_lock: Option<f64>) -> f64 {
        let ramp = |x: f64| {
            if self.ramp_s > 0.0 {
                (x / self.ramp_s).clamp(0.0, 1.0)
            } else if x > 0.0 {
                1.0
            } else {
                0.0
            }
        };
        let cut = ramp(t) * since_lock.map_or(1.0, |s| 1.0 - ramp(s));
        1.0 - self.reduction * cut
    }
}

/// A shift in progress.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
struct Shift {
    from: u8,
    to: u8,
    start_s: f64,
    /// When the on-coming clutch engaged, s after the start.
    engaged_s: Option<f64>,
    /// The sign of the torque the off-going clutch carried at the start.
    sign: f64,
    intervention: TorqueIntervention,
    /// When the on-coming clutch first locked up, s after the start.
    locked_s: Option<f64>,
}

/// A shift, once done (or the one under way, with `end_s` `None`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ShiftRecord {
    /// Off-going gear.
    pub from: u8,
    /// On-coming gear.
    pub to: u8,
    /// Start, s.
    pub start_s: f64,
    /// When the on-coming clutch engaged, s (`None`: not yet).
    pub engaged_s: Option<f64>,
    /// When the shift ended (the on-coming clutch stuck at its full
    /// capacity, the off-going one at none), s; its lock-up is among the
    /// clutch transitions.
    pub end_s: Option<f64>,
}

/// What a step did to the gear.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GearReport {
    /// A shift began at the step's start.
    pub shift_started: Option<ShiftRecord>,
    /// A shift ended in the step.
    pub shift_ended: Option<ShiftRecord>,
}

/// The phase of a shift, for telemetry and displays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShiftPhase {
    /// In gear.
    #[default]
    None,
    /// Waiting for the on-coming clutch's slip to take the torque's sign.
    Waiting,
    /// The off-going capacity falling, the on-coming one rising.
    Torque,
    /// The on-coming clutch pulling the input to its speed.
    Inertia,
}

impl ShiftPhase {
    /// The code in telemetry and on CAN: 0 none, 1 waiting, 2 torque, 3 inertia.
    pub fn code(self) -> u8 {
        match self {
            ShiftPhase::None => 0,
            ShiftPhase::Waiting => 1,
            ShiftPhase::Torque => 2,
            ShiftPhase::Inertia => 3,
        }
    }
}

/// The stepper of the gear state the vehicle is in (see the module docs).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Drivetrain {
    steppers: Vec<Stepper>,
    /// The gear state of each stepper (`None`: no gearbox, one stepper).
    states: Vec<Option<GearState>>,
    current: usize,
    gearbox: Option<Gearbox>,
    /// Clutches that are elements of their own (the first of every stepper's).
    n_element: usize,
    /// Clutch names: the elements', then each gear's.
    clutch_names: Vec<String>,
    gear: u8,
    requested: u8,
    requested_intervention: TorqueIntervention,
    shift: Option<Shift>,
    /// A finished shift's intervention still ramping out, and when its lock-up was, s.
    ramp_out: Option<(TorqueIntervention, f64)>,
    h: f64,
}

impl Drivetrain {
    /// Prepares a stepper for every gear state of `model` (one without a
    /// gearbox), starting in `model`'s gear.
    pub fn new(model: &Model, settings: SolverSettings) -> Result<Self, DrivetrainError> {
        let p = &model.powertrain;
        let n_element = p.element_clutch_count();
        let mut clutch_names: Vec<String> = p
            .element_clutches()
            .iter()
            .map(|c| c.name.clone())
            .collect();
        let Some(gb) = p.gearbox.clone() else {
            return Ok(Self {
                steppers: vec![Stepper::new(model, settings)?],
                states: vec![None],
                current: 0,
                gearbox: None,
                n_element,
                clutch_names,
                gear: 0,
                requested: 0,
                requested_intervention: TorqueIntervention::NONE,
                shift: None,
                ramp_out: None,
                h: settings.step_s,
            });
        };
        let g = gb.gear_count();
        clutch_names.extend((1..=g).map(|k| gb.clutch_name(k)));
        let mut states = Vec::with_capacity(usize::from(g) * usize::from(g));
        states.extend((1..=g).map(|k| Some(GearState::InGear(k))));
        for from in 1..=g {
            for to in (1..=g).filter(|&to| to != from) {
                states.push(Some(GearState::Shifting { from, to }));
            }
        }
        let mut steppers = Vec::with_capacity(states.len());
        for s in states.iter().flatten() {
            let built = p
                .in_state(*s)
                .ok_or_else(|| DrivetrainError::NoGear {
                    gear: s.gears().max().unwrap_or(0),
                    reason: "not a gear of the gearbox".into(),
                })
                .and_then(|pt| {
                    Model::new(pt).map_err(|source| DrivetrainError::Model { state: *s, source })
                })?;
            steppers.push(Stepper::new(&built, settings)?);
        }
        let gear = match p.gear_state {
            Some(GearState::InGear(k)) => k,
            _ => gb.fitted_gear,
        };
        Ok(Self {
            steppers,
            states,
            current: usize::from(gear) - 1,
            gearbox: Some(gb),
            n_element,
            clutch_names,
            gear,
            requested: gear,
            requested_intervention: TorqueIntervention::NONE,
            shift: None,
            ramp_out: None,
            h: settings.step_s,
        })
    }

    /// The stepper of the state the vehicle is in.
    #[inline]
    pub fn stepper(&self) -> &Stepper {
        &self.steppers[self.current]
    }

    #[inline]
    /// The one stepper of a drivetrain without a gearbox (`None` with one:
    /// a stepper per gear state).
    pub fn into_stepper(mut self) -> Option<Stepper> {
        (self.gearbox.is_none() && self.steppers.len() == 1).then(|| self.steppers.remove(0))
    }

    fn stepper_mut(&mut self) -> &mut Stepper {
        &mut self.steppers[self.current]
    }

    /// The slot of a gear state's stepper.
    fn slot(&self, s: GearState) -> usize {
        let g = self.gearbox.as_ref().map_or(0, Gearbox::gear_count) as usize;
        match s {
            GearState::InGear(k) => usize::from(k) - 1,
            GearState::Shifting { from, to } => {
                let (f, t) = (usize::from(from) - 1, usize::from(to) - 1);
                g + f * (g - 1) + if t > f { t - 1 } else { t }
            }
        }
    }

    /// Sets the state at step `step_index` in the current gear (see [`Stepper::set_state`]).
    pub fn set_state(
        &mut self,
        theta: &[f64],
        omega: &[f64],
        mean_torque_nm: f64,
        step_index: u64,
    ) -> Result<(), SolverError> {
        self.stepper_mut()
            .set_state(theta, omega, mean_torque_nm, step_index)
    }

    /// Requests gear `gear`, with a torque intervention over the shift's
    /// inertia phase ([`TorqueIntervention::NONE`]: none; a controller on
    /// CAN intervenes through its own torque request). A shift begins at the
    /// next step unless one is under way, in which case the request waits for
    /// its end. Asking for the gear engaged cancels a waiting request.
    /// Allocation-free.
    pub fn request_gear(
        &mut self,
        gear: u8,
        intervention: TorqueIntervention,
    ) -> Result<(), DrivetrainError> {
        let Some(gb) = &self.gearbox else {
            return Err(DrivetrainError::NoGear {
                gear,
                reason: "the model has no gearbox".into(),
            });
        };
        if !gb.has_gear(gear) {
            return Err(DrivetrainError::NoGear {
                gear,
                reason: format!("the gearbox has gears 1 to {}", gb.gear_count()),
            });
        }
        self.requested = gear;
        self.requested_intervention = TorqueIntervention {
            reduction: intervention.reduction.clamp(0.0, 1.0),
            ramp_s: intervention.ramp_s.max(0.0),
        };
        Ok(())
    }

    /// Advances one step with the mean engine torque `mean_torque_nm` at its
    /// end (cut by a shift's torque intervention while it acts), starting
    /// or ending a shift as its request and its clutches say. The report's
    /// clutch transitions carry [`Drivetrain::clutch_names`] indices.
    pub fn step(&mut self, mean_torque_nm: f64) -> (StepReport, GearReport) {
        let mut report = StepReport::default();
        let gear = self.step_into(mean_torque_nm, &mut report);
        (report, gear)
    }

    /// [`Drivetrain::step`] with the step's report written into `report`:
    /// the report is some 330 bytes, and an offline run's loop would
    /// otherwise copy it out of the call every step.
    pub fn step_into(&mut self, mean_torque_nm: f64, report: &mut StepReport) -> GearReport {
        if self.gearbox.is_none() {
            self.steppers[0].step_into(mean_torque_nm, report);
            return GearReport::default();
        }
        let mut gear_report = GearReport::default();
        let t0 = self.stepper().time_s();
        let t1 = t0 + self.h;
        let n_el = self.n_element;
        if self.shift.is_none() && self.requested != self.gear {
            let (from, to) = (self.gear, self.requested);
            // The engine's mean torque and drag say which way the drive
            // flows (the off-going clutch's torque would swing with the
            // shuffle and could point the wrong way at this instant).
            let torque = self.stepper().engine_mean_torque_nm();
            let next = self.slot(GearState::Shifting { from, to });
            self.switch(next);
            self.shift = Some(Shift {
                from,
                to,
                start_s: t0,
                engaged_s: None,
                sign: if torque >= 0.0 { 1.0 } else { -1.0 },
                intervention: self.requested_intervention,
                locked_s: None,
            });
            gear_report.shift_started = self.shift.map(|s| s.record(None));
        }
        let mut mean = mean_torque_nm;
        if let (Some(mut sh), Some(gb)) = (self.shift, self.gearbox.as_ref()) {
            let st = &mut self.steppers[self.current];
            // Engaged once its slip has the drive's sign; at the latest both
            // phases after the start, so that every shift ends.
            let late = t0 - sh.start_s >= gb.torque_phase_s + gb.inertia_phase_s;
            if sh.engaged_s.is_none() && (st.clutch_slip_rad_s(n_el + 1) * sh.sign >= 0.0 || late) {
                sh.engaged_s = Some(t0 - sh.start_s);
            }
            let (off, on) = gb.shift_capacities(t1 - sh.start_s, sh.engaged_s);
            st.set_clutch_capacity(n_el, off);
            st.set_clutch_capacity(n_el + 1, on);
            // The inertia phase begins a torque phase after the on-coming
            // clutch engaged (a downshift's flare comes before it, uncut).
            if let Some(e) = sh.engaged_s {
                let since_lock = sh.locked_s.map(|l| t1 - sh.start_s - l);
                mean *= sh
                    .intervention
                    .factor(t1 - sh.start_s - e - gb.torque_phase_s, since_lock);
            }
            self.shift = Some(sh);
        } else if let Some((iv, locked_at)) = self.ramp_out {
            // A shift that ended inside its intervention's ramp-out finishes it.
            let since = t1 - locked_at;
            if since >= iv.ramp_s {
                self.ramp_out = None;
            } else {
                mean *= iv.factor(f64::INFINITY, Some(since));
            }
        }
        self.stepper_mut().step_into(mean, report);
        self.relabel(report);
        if let (Some(sh), Some(gb)) = (self.shift.as_mut(), self.gearbox.as_ref()) {
            // The lock-up that ends the inertia phase: not a brief stick at
            // the engagement, while the capacity is still rising from zero.
            let inertia = sh
                .engaged_s
                .is_some_and(|e| t1 - sh.start_s >= e + gb.torque_phase_s);
            let st = &self.steppers[self.current];
            if sh.locked_s.is_none() && inertia && st.clutch_state(n_el + 1) == ClutchState::Stuck {
                sh.locked_s = Some(t1 - sh.start_s);
            }
        }
        if let Some(sh) = self.shift {
            let st = self.stepper();
            let full = self.gearbox.as_ref().map_or(0.0, |gb| gb.capacity_nm);
            if st.clutch_state(n_el + 1) == ClutchState::Stuck
                && st.clutch_capacity_nm(n_el) == 0.0
                && st.clutch_capacity_nm(n_el + 1) >= full
            {
                let next = self.slot(GearState::InGear(sh.to));
                self.switch(next);
                self.gear = sh.to;
                self.shift = None;
                self.ramp_out = sh
                    .locked_s
                    .filter(|_| sh.intervention.reduction > 0.0)
                    .map(|l| (sh.intervention, sh.start_s + l));
                gear_report.shift_ended = Some(sh.record(Some(t1)));
            }
        }
        gear_report
    }

    /// Moves the state to stepper `next`, carrying every clutch both hold.
    fn switch(&mut self, next: usize) {
        let mut map = [None; MAX_CLUTCHES];
        let (a, b) = (self.states[self.current], self.states[next]);
        let n_el = self.n_element;
        for (j, slot) in map.iter_mut().enumerate() {
            *slot = if j < n_el {
                Some(j)
            } else {
                let gear = b.and_then(|s| s.gears().nth(j - n_el));
                gear.and_then(|g| a.and_then(|s| s.gears().position(|x| x == g)))
                    .map(|k| n_el + k)
            };
        }
        let (lo, hi) = (self.current.min(next), self.current.max(next));
        let (left, right) = self.steppers.split_at_mut(hi);
        let (from, to) = if self.current < next {
            (&left[lo], &mut right[0])
        } else {
            (&right[0], &mut left[lo])
        };
        // The same coordinates and meshes in every state: this cannot fail.
        if to.continue_from(from, &map).is_ok() {
            self.current = next;
        }
    }

    /// Gives the current stepper's clutch transitions the global clutch indices.
    fn relabel(&self, report: &mut StepReport) {
        for tr in report.clutches.iter_mut().flatten() {
            tr.clutch = self.global_clutch(tr.clutch);
        }
    }

    /// The global index of the current stepper's clutch `j`.
    fn global_clutch(&self, j: usize) -> usize {
        if j < self.n_element {
            return j;
        }
        match self.states[self.current] {
            Some(s) => s
                .gears()
                .nth(j - self.n_element)
                .map_or(j, |g| self.n_element + usize::from(g) - 1),
            None => j,
        }
    }

    /// The current stepper's index of global clutch `i` (`None`: a gear's
    /// clutch that is not applied, open at zero torque).
    fn local_clutch(&self, i: usize) -> Option<usize> {
        if i < self.n_element {
            return Some(i);
        }
        let gear = u8::try_from(i - self.n_element + 1).ok()?;
        let s = self.states[self.current]?;
        s.gears()
            .position(|g| g == gear)
            .map(|k| self.n_element + k)
    }

    /// The gear engaged (the off-going one during a shift); 0 without a gearbox.
    pub fn gear(&self) -> u8 {
        self.gear
    }

    /// The gear requested (the on-coming one during a shift).
    pub fn requested_gear(&self) -> u8 {
        self.shift.map_or(self.requested, |s| s.to)
    }

    /// The gear the last request asked for, which a shift under way may
    /// still have to reach (it then waits for the shift's end).
    pub fn pending_gear(&self) -> u8 {
        self.requested
    }

    /// The gearbox, when the vehicle has one.
    pub fn gearbox(&self) -> Option<&Gearbox> {
        self.gearbox.as_ref()
    }

    /// The shift under way.
    pub fn shift(&self) -> Option<ShiftRecord> {
        self.shift.map(|s| s.record(None))
    }

    /// The phase of the shift under way.
    pub fn shift_phase(&self) -> ShiftPhase {
        let (Some(sh), Some(gb)) = (self.shift, self.gearbox.as_ref()) else {
            return ShiftPhase::None;
        };
        match sh.engaged_s {
            None => ShiftPhase::Waiting,
            Some(_) if self.time_s() - sh.start_s <= gb.torque_phase_s => ShiftPhase::Torque,
            Some(_) => ShiftPhase::Inertia,
        }
    }

    /// Every clutch's name: the elements', then each gear's (`<gearbox>.<gear>`).
    pub fn clutch_names(&self) -> &[String] {
        &self.clutch_names
    }

    /// Number of clutches ([`Drivetrain::clutch_names`]).
    pub fn clutch_count(&self) -> usize {
        self.clutch_names.len()
    }

    /// Clutch `i`'s state; a gear's clutch that is not applied slips.
    pub fn clutch_state(&self, i: usize) -> ClutchState {
        match self.local_clutch(i) {
            Some(j) => self.stepper().clutch_state(j),
            None if self.clutch_slip_rad_s(i) < 0.0 => ClutchState::SlipBackward,
            None => ClutchState::SlipForward,
        }
    }

    /// Clutch `i`'s slip speed, rad/s.
    pub fn clutch_slip_rad_s(&self, i: usize) -> f64 {
        match self.local_clutch(i) {
            Some(j) => self.stepper().clutch_slip_rad_s(j),
            None => self.open_slip(i),
        }
    }

    /// Clutch `i`'s torque, N·m (a gear's clutch not applied: its viscous drag).
    pub fn clutch_torque_nm(&self, i: usize) -> f64 {
        match (self.local_clutch(i), self.gearbox.as_ref()) {
            (Some(j), _) => self.stepper().clutch_torque_nm(j),
            (None, Some(gb)) => gb.viscous_nm_s_per_rad * self.open_slip(i),
            (None, None) => 0.0,
        }
    }

    /// Clutch `i`'s capacity, N·m.
    pub fn clutch_capacity_nm(&self, i: usize) -> f64 {
        self.local_clutch(i)
            .map_or(0.0, |j| self.stepper().clutch_capacity_nm(j))
    }

    /// Sets the capacity of clutch element `i` (a gear's clutch belongs to
    /// the shift and is left alone). Allocation-free.
    pub fn set_clutch_capacity(&mut self, i: usize, capacity_nm: f64) {
        if i < self.n_element {
            self.stepper_mut().set_clutch_capacity(i, capacity_nm);
        }
    }

    fn open_slip(&self, i: usize) -> f64 {
        let Some(gb) = self.gearbox.as_ref() else {
            return 0.0;
        };
        let gear = (i - self.n_element + 1) as u8;
        let st = self.stepper();
        st.omega(gb.input) - gb.element_ratio(gear) * st.omega(gb.output)
    }

    /// Work counts of every stepper together.
    pub fn counts(&self) -> SolverCounts {
        self.steppers.iter().fold(SolverCounts::default(), |a, s| {
            let c = s.counts();
            SolverCounts {
                steps: a.steps + c.steps,
                active_set_iterations: a.active_set_iterations + c.active_set_iterations,
                contact_switches: a.contact_switches + c.contact_switches,
                active_set_fallbacks: a.active_set_fallbacks + c.active_set_fallbacks,
                order_one_steps: a.order_one_steps + c.order_one_steps,
                clutch_transitions: a.clutch_transitions + c.clutch_transitions,
            }
        })
    }

    /// Simulated time, s.
    #[inline]
    pub fn time_s(&self) -> f64 {
        self.stepper().time_s()
    }

    /// Steps taken.
    pub fn step_index(&self) -> u64 {
        self.stepper().step_index()
    }

    /// Absolute angle of coordinate `i`, rad.
    pub fn theta_abs(&self, i: usize) -> f64 {
        self.stepper().theta_abs(i)
    }

    /// Speed of coordinate `i`, rad/s.
    #[inline]
    pub fn omega(&self, i: usize) -> f64 {
        self.stepper().omega(i)
    }

    /// Speeds of coordinates `i` and `j` ([`Stepper::omega_pair`]).
    #[inline]
    pub fn omega_pair(&self, i: usize, j: usize) -> (f64, f64) {
        self.stepper().omega_pair(i, j)
    }

    /// The engine's and the road load's speeds ([`Stepper::engine_and_road_speeds`]).
    #[inline]
    pub fn engine_and_road_speeds(&self) -> (f64, f64) {
        self.stepper().engine_and_road_speeds()
    }

    /// Absolute angles and speeds of the first `theta.len()` coordinates,
    /// as [`Drivetrain::theta_abs`] and [`Drivetrain::omega`] give them.
    pub fn state_abs_into(&self, theta: &mut [f64], omega: &mut [f64]) {
        self.stepper().state_abs_into(theta, omega);
    }

    /// Each mesh's contact state.
    pub fn contact(&self) -> &[Contact] {
        self.stepper().contact()
    }

    /// Mesh relative displacement, m.
    pub fn x_rel_m(&self, mesh: usize) -> f64 {
        self.stepper().x_rel_m(mesh)
    }

    /// Mesh `mesh`'s static transmission error at the end of the last step, m (0 for a perfect mesh).
    pub fn mesh_error_m(&self, mesh: usize) -> f64 {
        self.stepper().mesh_error_m(mesh)
    }

    /// Mean engine torque of the last step's end, N·m (after a torque intervention).
    pub fn mean_torque_nm(&self) -> f64 {
        self.stepper().mean_torque_nm()
    }

    /// Engine torque with harmonics, N·m.
    pub fn engine_torque_nm(&self) -> f64 {
        self.stepper().engine_torque_nm()
    }

    /// Sets the load inputs (see [`Stepper::set_load_inputs`]).
    pub fn set_load_inputs(&mut self, inputs: &LoadInputs) {
        self.stepper_mut().set_load_inputs(inputs);
    }

    /// The loads as configured.
    pub fn loads(&self) -> &Loads {
        self.stepper().loads()
    }

    /// The torque converter's torques, when the model has one.
    pub fn converter_torques(&self) -> Option<ConverterTorques> {
        self.stepper().converter_torques()
    }

    /// Number of coordinates.
    pub fn dof(&self) -> usize {
        self.stepper().dof()
    }

    /// True while every state variable is finite.
    pub fn is_finite(&self) -> bool {
        self.stepper().is_finite()
    }
}

impl Shift {
    fn record(&self, end_s: Option<f64>) -> ShiftRecord {
        ShiftRecord {
            from: self.from,
            to: self.to,
            start_s: self.start_s,
            engaged_s: self.engaged_s.map(|e| self.start_s + e),
            end_s,
        }
    }
}

// The gear is a byte on CAN and in telemetry.
const _: () = assert!(MAX_GEARS <= u8::MAX as usize);
