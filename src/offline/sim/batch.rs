//! Many offline runs at once: configs that share a model's structure step
//! together, one scenario per SIMD lane ([`LaneStepper`]), and the rest run
//! alone.
//!
//! Data enters as run-ready [`RunConfig`]s; it leaves as one [`SimResult`]
//! per config, in the order given, each what [`super::run`] returns for it:
//! events, raw re-entries, counts, shuffle and trace the same bit for bit
//! (`tests/batch_runs.rs`); only `wall_time_s`, which then covers the whole
//! batch, differs.
//!
//! A config steps in lanes when its run is the fused trapezoidal step of a
//! model without gearbox, clutches, converter or transmission errors, and its
//! scenario drives no loads, clutches or shifts over time ([`lane_ready`]).
//! Such configs are grouped by structure (coordinates, meshes, step,
//! duration, trace spacing), [`LANES`] to a batch, or [`HALF_LANES`] where
//! that is all a batch holds or where there are fewer batches than worker
//! threads ([`plan`]); a batch that is not full is filled up with copies of
//! its last config (their results are dropped), a single config runs alone,
//! as does every other config.

use std::time::Instant;

use rayon::prelude::*;

use super::{
    run, shuffle_coordinate, step_count, ScenarioRun, SimError, SimOptions, SimResult, Trace,
};
use crate::config::RunConfig;
use crate::plant::clunk::{ClunkDetector, ClunkNotice};
use crate::plant::model::forcing::PiecewiseLinearLanes;
use crate::plant::solver::{
    fused_step_available, Kernel, LaneStep, LaneStepper, Scheme, StepReport,
};

/// Scenarios one call of the lane kernel steps together: two AVX2 vectors
/// per value, so that two independent chains of each operation are in flight.
pub const LANES: usize = 8;

/// The smaller batch: one AVX2 vector per value. A scenario-step costs more
/// than in [`LANES`] (one chain of each operation in flight, not two), but a
/// batch of half the lanes takes about 0.7 of the time, so that two of them
/// on two cores finish sooner than one full batch on one.
pub const HALF_LANES: usize = LANES / 2;

/// How many runs [`run_in_lanes`] keeps busy at once on this machine: the lanes
/// of a batch times the worker threads (what a caller probing in rounds,
/// as `calibrate` does, should ask for per round).
pub fn capacity() -> usize {
    LANES * rayon::current_num_threads().max(1)
}

/// [`capacity`] in half batches ([`HALF_LANES`] a thread): a round of that
/// many runs or fewer takes about 0.7 of a full round's time.
pub fn half_capacity() -> usize {
    HALF_LANES * rayon::current_num_threads().max(1)
}

/// Whether `cfg`'s run can step in lanes (see the module docs).
pub fn lane_ready(cfg: &RunConfig) -> bool {
    let p = &cfg.model.powertrain;
    fused_step_available()
        && cfg.solver.scheme == Scheme::Trapezoidal
        && cfg.solver.kernel == Kernel::Auto
        && p.gearbox.is_none()
        && p.element_clutch_count() == 0
        && p.converters.is_empty()
        && p.meshes.iter().all(|m| m.transmission_error.is_none())
        && !cfg.scenario.drives_loads()
        && !cfg.scenario.drives_clutches()
        && cfg.scenario.shifts.is_empty()
}

/// What must agree for configs to share a batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct Shape {
    dof: usize,
    meshes: usize,
    step_bits: u64,
    steps: u64,
    iterations: u32,
}

impl Shape {
    fn of(cfg: &RunConfig) -> Self {
        Self {
            dof: cfg.model.dof(),
            meshes: cfg.model.powertrain.meshes.len(),
            step_bits: cfg.solver.step_s.to_bits(),
            steps: step_count(cfg),
            iterations: cfg.solver.max_active_set_iterations,
        }
    }
}

/// A unit of work: configs (by index) stepped as one batch, or one alone.
enum Job {
    Lanes(Vec<usize>),
    Alone(usize),
}

/// Runs every config, on all cores; the results in the order of `cfgs`:
/// the lane-ready ones in batches of lanes ([`run_in_lanes`]), the others
/// alone.
pub fn run_many(cfgs: &[RunConfig], opts: SimOptions) -> Vec<Result<SimResult, SimError>> {
    run_in_lanes(cfgs, opts)
}

/// Every config alone ([`super::run`]) on all cores, the results in the
/// order of `cfgs`: what [`run_many`] is measured against.
pub fn run_each_alone(cfgs: &[RunConfig], opts: SimOptions) -> Vec<Result<SimResult, SimError>> {
    cfgs.par_iter().map(|c| run(c, opts)).collect()
}

/// The lane-ready configs stepped in lanes (batches by [`plan`], see the
/// module docs), the others alone; the same results bit for bit.
pub fn run_in_lanes(cfgs: &[RunConfig], opts: SimOptions) -> Vec<Result<SimResult, SimError>> {
    let mut jobs = Vec::new();
    let mut groups: Vec<(Shape, Vec<usize>)> = Vec::new();
    for (i, c) in cfgs.iter().enumerate() {
        if !lane_ready(c) {
            jobs.push(Job::Alone(i));
            continue;
        }
        let shape = Shape::of(c);
        match groups.iter_mut().find(|g| g.0 == shape) {
            Some(g) => g.1.push(i),
            None => groups.push((shape, vec![i])),
        }
    }
    let groups: Vec<Vec<usize>> = groups.into_iter().map(|g| g.1).collect();
    for chunk in plan(&groups, jobs.len(), rayon::current_num_threads()) {
        if chunk.len() == 1 {
            jobs.push(Job::Alone(chunk[0]));
        } else {
            jobs.push(Job::Lanes(chunk));
        }
    }
    let done: Vec<Vec<(usize, Result<SimResult, SimError>)>> = jobs
        .par_iter()
        .map(|job| match job {
            Job::Alone(i) => vec![(*i, run(&cfgs[*i], opts))],
            Job::Lanes(idx) if idx.len() <= HALF_LANES => lanes_job::<HALF_LANES>(cfgs, idx, opts),
            Job::Lanes(idx) => lanes_job::<LANES>(cfgs, idx, opts),
        })
        .collect();
    let mut out: Vec<Option<Result<SimResult, SimError>>> = (0..cfgs.len()).map(|_| None).collect();
    for (i, r) in done.into_iter().flatten() {
        out[i] = Some(r);
    }
    out.into_iter()
        .map(|r| r.expect("every config is in one job"))
        .collect()
}

/// The batches of each group of configs that step together (indices into
/// the configs; a batch of one runs alone), with `others` jobs beside them
/// and `threads` worker threads: [`LANES`] to a batch, a group's last batch
/// of at most [`HALF_LANES`] as a half batch, and full batches halved, the
/// first ones first, while there are fewer jobs than threads.
pub fn plan(groups: &[Vec<usize>], others: usize, threads: usize) -> Vec<Vec<usize>> {
    let mut batches: Vec<Vec<usize>> = groups
        .iter()
        .flat_map(|g| g.chunks(LANES).map(<[usize]>::to_vec))
        .collect();
    let mut i = 0;
    while others + batches.len() < threads && i < batches.len() {
        if batches[i].len() > HALF_LANES {
            let rest = batches[i].split_off(HALF_LANES);
            batches.insert(i + 1, rest);
        }
        i += 1;
    }
    batches
}

/// One batch of `idx.len() ≤ L` configs in `L` lanes (filled up with copies
/// of the last), or each alone where they cannot step together after all
/// (the steppers' own check).
fn lanes_job<const L: usize>(
    cfgs: &[RunConfig],
    idx: &[usize],
    opts: SimOptions,
) -> Vec<(usize, Result<SimResult, SimError>)> {
    let batch: Vec<&RunConfig> = (0..L).map(|l| &cfgs[idx[l.min(idx.len() - 1)]]).collect();
    match run_batch::<L>(&batch, opts) {
        Some(results) => idx.iter().copied().zip(results).collect(),
        None => idx.iter().map(|&i| (i, run(&cfgs[i], opts))).collect(),
    }
}

/// One lane's run around the stepper: what [`super::run_observed`] keeps per run.
struct LaneRun<'a> {
    cfg: &'a RunConfig,
    det: ClunkDetector,
    window: usize,
    events: Vec<crate::plant::clunk::ClunkEvent>,
    e: usize,
    road: usize,
    trace: Option<Trace>,
    failed: Option<SimError>,
    /// The latest impact of the open event that closes first
    /// ([`ClunkDetector::oldest_open_impact_s`], ∞ when none is open):
    /// until a step ends more than the merge window after it, the detector
    /// has nothing to do in a step without impacts.
    oldest_open_s: f64,
}

/// A batch step's arithmetic in every lane, compiled for AVX2 (four lanes
/// a vector, where the batch loop itself is compiled for the baseline's
/// two): the same operations lane by lane, so the same values.
mod side_by_side {
    use crate::plant::model::forcing::PiecewiseLinearLanes;

    /// Every lane's mean torque at `t_s` ([`PiecewiseLinearLanes::at`]).
    #[inline]
    pub fn mean<const L: usize>(p: &mut PiecewiseLinearLanes<'_, L>, t_s: f64) -> [f64; L] {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: batches are of `lane_ready` configs only, which
            // `fused_step_available` (AVX2 and FMA) admits.
            unsafe { mean_avx2(p, t_s) }
        }
        #[cfg(not(target_arch = "x86_64"))]
        p.at(t_s)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn mean_avx2<const L: usize>(p: &mut PiecewiseLinearLanes<'_, L>, t_s: f64) -> [f64; L] {
        p.at(t_s)
    }

    /// The shuffle's speed range in every lane: the speed `w_e − w_road /
    /// ratio` from `from` on (what a run alone keeps).
    pub struct ShuffleRange<const L: usize> {
        ratio: [f64; L],
        from: [f64; L],
        pub min: [f64; L],
        pub max: [f64; L],
    }

    impl<const L: usize> ShuffleRange<L> {
        /// No speed yet, with each lane's road-to-engine ratio and start.
        pub fn new(ratio: [f64; L], from: [f64; L]) -> Self {
            Self {
                ratio,
                from,
                min: [f64::INFINITY; L],
                max: [f64::NEG_INFINITY; L],
            }
        }

        /// Takes the watched speeds at `t_s` into the range.
        #[inline]
        pub fn add(&mut self, w_e: &[f64; L], w_road: &[f64; L], t_s: f64) {
            #[cfg(target_arch = "x86_64")]
            {
                // SAFETY: as in `mean`.
                unsafe { self.add_avx2(w_e, w_road, t_s) }
            }
            #[cfg(not(target_arch = "x86_64"))]
            self.add_lanes(w_e, w_road, t_s)
        }

        /// [`ShuffleRange::add_lanes`] four lanes a vector. LLVM left the
        /// lane loop scalar (a branch per lane); here `f64::min(a, b)` is
        /// what LLVM makes of it on x86-64, `vminpd(b, a)` with `b` where
        /// `a` is NaN (`max` alike), so that the range is the loop's to the
        /// bit, signed zeros included.
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        fn add_avx2(&mut self, w_e: &[f64; L], w_road: &[f64; L], t_s: f64) {
            use std::arch::x86_64::*;
            if !L.is_multiple_of(4) {
                return self.add_lanes(w_e, w_road, t_s);
            }
            let ld = |a: &[f64; L], c: usize| {
                let a = &a[c..c + 4];
                // SAFETY: four readable f64 (unaligned loads are allowed).
                unsafe { _mm256_loadu_pd(a.as_ptr()) }
            };
            let t = _mm256_set1_pd(t_s);
            for c in (0..L).step_by(4) {
                let w = _mm256_sub_pd(ld(w_e, c), _mm256_div_pd(ld(w_road, c), ld(&self.ratio, c)));
                let on = _mm256_cmp_pd::<_CMP_GE_OQ>(t, ld(&self.from, c));
                let (lo, hi) = (ld(&self.min, c), ld(&self.max, c));
                let lo_nan = _mm256_cmp_pd::<_CMP_UNORD_Q>(lo, lo);
                let hi_nan = _mm256_cmp_pd::<_CMP_UNORD_Q>(hi, hi);
                let new_lo = _mm256_blendv_pd(_mm256_min_pd(w, lo), w, lo_nan);
                let new_hi = _mm256_blendv_pd(_mm256_max_pd(w, hi), w, hi_nan);
                let (lo_out, hi_out) = (&mut self.min[c..c + 4], &mut self.max[c..c + 4]);
                // SAFETY: four writable f64.
                unsafe {
                    _mm256_storeu_pd(lo_out.as_mut_ptr(), _mm256_blendv_pd(lo, new_lo, on));
                    _mm256_storeu_pd(hi_out.as_mut_ptr(), _mm256_blendv_pd(hi, new_hi, on));
                }
            }
        }

        /// Lane by lane: the fallback, and the operations the vector path
        /// matches.
        #[inline(always)]
        fn add_lanes(&mut self, w_e: &[f64; L], w_road: &[f64; L], t_s: f64) {
            for l in 0..L {
                let w = w_e[l] - w_road[l] / self.ratio[l];
                let on = t_s >= self.from[l];
                self.min[l] = if on { self.min[l].min(w) } else { self.min[l] };
                self.max[l] = if on { self.max[l].max(w) } else { self.max[l] };
            }
        }
    }
}

/// The earliest end of a lane's manoeuvre window that is followed by another.
fn next_window(runs: &[LaneRun]) -> f64 {
    runs.iter()
        .filter_map(|r| {
            let w = &r.cfg.scenario.manoeuvres;
            (r.window + 1 < w.len()).then(|| w[r.window].end_s)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Runs `L` configs as one batch of lanes, the results in their order;
/// `None` when they cannot step together (a config not [`lane_ready`], a
/// structure that differs, a start that fails).
pub fn run_batch<const L: usize>(
    cfgs: &[&RunConfig],
    opts: SimOptions,
) -> Option<Vec<Result<SimResult, SimError>>> {
    if cfgs.len() != L
        || !cfgs
            .iter()
            .all(|c| lane_ready(c) && Shape::of(c) == Shape::of(cfgs[0]))
    {
        return None;
    }
    let mut steppers = Vec::with_capacity(L);
    let mut detectors = Vec::with_capacity(L);
    for cfg in cfgs {
        // Each lane starts as a run alone does. A config whose start fails
        // (rare) gets its own error from a run alone.
        let (st, det) = ScenarioRun::new(cfg).ok()?.into_start()?;
        steppers.push(st);
        detectors.push(det);
    }
    let mut lanes = LaneStepper::<L>::new(steppers).ok()?;
    let mut runs: Vec<LaneRun> = Vec::with_capacity(L);
    // Every lane's angles and speeds for a trace row ([`LaneStepper::states`]).
    let (mut theta, mut omega) = (vec![[0.0; L]; lanes.dof()], vec![[0.0; L]; lanes.dof()]);
    for ((l, cfg), det) in cfgs.iter().enumerate().zip(detectors) {
        let model = &cfg.model;
        let e = shuffle_coordinate(model);
        let road = model.powertrain.road_load_coordinate;
        let mut trace = (opts.decimate > 0)
            .then(|| Trace::for_run(model, Vec::new(), step_count(cfg), opts.decimate));
        if let Some(tr) = trace.as_mut() {
            if l == 0 {
                lanes.states(&mut theta, &mut omega);
            }
            tr.push_lane(&lanes, l, &theta, &omega);
        }
        runs.push(LaneRun {
            cfg,
            det,
            window: 0,
            events: Vec::new(),
            e,
            road,
            trace,
            failed: None,
            oldest_open_s: f64::INFINITY,
        });
    }
    // The shuffle's speeds: the step's own projections where a run alone
    // takes them ([`super::shuffle_speeds_projected`]), else the watched
    // coordinates' (only in a batch that has such a lane).
    let projected: [bool; L] =
        std::array::from_fn(|l| super::shuffle_speeds_projected(&cfgs[l].model));
    let watching = !projected.iter().all(|&p| p);
    if watching {
        lanes.watch(
            &std::array::from_fn(|l| runs[l].e),
            &std::array::from_fn(|l| runs[l].road),
        );
    }
    let mut profiles =
        PiecewiseLinearLanes::new(std::array::from_fn(|l| &cfgs[l].scenario.mean_torque));
    let h = cfgs[0].solver.step_s;
    let steps = step_count(cfgs[0]);
    let empty = StepReport::default();
    let mut out = [LaneStep::default(); L];
    let started = Instant::now();
    // What every step does for each lane, side by side: the next manoeuvre
    // window's start over all lanes, and the shuffle's speed range.
    let mut next_window_s = next_window(&runs);
    let mut shuffle = side_by_side::ShuffleRange::new(
        std::array::from_fn(|l| {
            let (e, road) = (runs[l].e, runs[l].road);
            lanes.rigid_ratio(l, road) / lanes.rigid_ratio(l, e)
        }),
        std::array::from_fn(|l| super::shuffle_from_s(cfgs[l])),
    );
    let shortest_window_s = cfgs
        .iter()
        .map(|c| c.clunk.merge_window_s)
        .fold(f64::INFINITY, f64::min);
    // The least of the lanes' `oldest_open_s`.
    let mut oldest_open_s = f64::INFINITY;
    for k in 1..=steps {
        let t_end = super::step_end_s(k, h);
        let t_start = t_end - h;
        if t_start >= next_window_s {
            for r in runs.iter_mut() {
                let windows = &r.cfg.scenario.manoeuvres;
                while r.window + 1 < windows.len() && t_start >= windows[r.window].end_s {
                    r.window += 1;
                    r.det.set_manoeuvre(windows[r.window].manoeuvre);
                }
            }
            next_window_s = next_window(&runs);
        }
        let mean = side_by_side::mean(&mut profiles, t_end);
        let eventful = lanes.step(&mean, &mut out);
        let t_now = lanes.time_s();
        let [w_e, w_road] = if watching {
            let (mut w, p) = (lanes.watched_omegas(), lanes.engine_and_road_speeds());
            for l in (0..L).filter(|&l| projected[l]) {
                w[0][l] = p[0][l];
                w[1][l] = p[1][l];
            }
            w
        } else {
            lanes.engine_and_road_speeds()
        };
        // A failed lane's range is updated too, and never read.
        shuffle.add(&w_e, &w_road, t_end);
        let keep = (k as usize).is_multiple_of(opts.decimate);
        // No lane's event closes while the one that closes first does not
        // at the shortest merge window.
        let one_may_close = t_now - oldest_open_s > shortest_window_s;
        if !keep && !one_may_close && !eventful {
            // No lane has anything to record this step.
            continue;
        }
        if keep {
            lanes.states(&mut theta, &mut omega);
        }
        for (l, r) in runs.iter_mut().enumerate() {
            if r.failed.is_some() {
                continue;
            }
            let events = &mut r.events;
            let collect = |n: ClunkNotice| {
                if let ClunkNotice::Closed(ev) = n {
                    events.push(ev);
                }
            };
            if out[l].any {
                let report = StepReport {
                    impacts: out[l].impacts,
                    ..StepReport::default()
                };
                r.det.process(&report, t_now, collect);
                r.oldest_open_s = r.det.oldest_open_impact_s().unwrap_or(f64::INFINITY);
            } else if t_now - r.oldest_open_s > r.cfg.clunk.merge_window_s {
                // An impact-free step only closes events, which the run
                // alone tries every step: here only in a step where one
                // closes (the one that closes first does), with the same
                // result.
                r.det.process(&empty, t_now, collect);
                r.oldest_open_s = r.det.oldest_open_impact_s().unwrap_or(f64::INFINITY);
            }
            if !lanes.is_finite(l) {
                r.failed = Some(SimError::NonFinite { t_s: t_end });
                r.oldest_open_s = f64::INFINITY;
                continue;
            }
            if keep {
                if let Some(tr) = r.trace.as_mut() {
                    tr.push_lane(&lanes, l, &theta, &omega);
                }
            }
        }
        oldest_open_s = runs
            .iter()
            .map(|r| r.oldest_open_s)
            .fold(f64::INFINITY, f64::min);
    }
    let wall_time_s = started.elapsed().as_secs_f64();
    Some(
        runs.into_iter()
            .enumerate()
            .map(|(l, mut r)| {
                if let Some(e) = r.failed {
                    return Err(e);
                }
                let events = &mut r.events;
                r.det.finish(|n: ClunkNotice| {
                    if let ClunkNotice::Closed(ev) = n {
                        events.push(ev);
                    }
                });
                r.events.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
                let cfg = r.cfg;
                Ok(SimResult {
                    name: cfg.name.clone(),
                    mesh_names: cfg
                        .model
                        .powertrain
                        .meshes
                        .iter()
                        .map(|m| m.name.clone())
                        .collect(),
                    events: r.events,
                    raw_impacts: r.det.raw_impacts().to_vec(),
                    clutch_names: Vec::new(),
                    clutch_transitions: Vec::new(),
                    shifts: Vec::new(),
                    counts: lanes.counts(l),
                    simulated_time_s: lanes.time_s(),
                    wall_time_s,
                    trace: r.trace,
                    manoeuvres: cfg.scenario.manoeuvres.clone(),
                    shuffle_peak_to_peak_rad_s: super::peak_to_peak(shuffle.min[l], shuffle.max[l]),
                    mesh_orders: Vec::new(),
                })
            })
            .collect(),
    )
}
