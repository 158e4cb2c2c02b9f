//! `driveline calibrate`: the highest value of one parameter (by default the
//! tip-in rate) whose clunk events stay within a limit.
//!
//! 1. A coarse scan of the range (geometric spacing when the range is positive,
//!    one batch of runs) checks the bracket — the low end within the limit, the
//!    high end beyond it — and finds where the response is not monotonic: a
//!    point beyond the limit followed by one within it, or an event count that
//!    falls as the value rises.
//! 2. The first crossing of the scan (the last point within the limit before
//!    the first beyond it) is then narrowed by k-section until the bracket is
//!    within the relative tolerance of the value within the limit. Each round
//!    probes k − 1 evenly spaced interior values in one batch, k − 1 =
//!    [`batch::capacity`] (the SIMD lanes times the worker threads: as many
//!    runs as a batch keeps busy), so each round narrows the bracket k-fold in
//!    about the time of one run; or k − 1 = [`batch::half_capacity`] where
//!    that many bring the bracket within the tolerance, as half batches take
//!    about 0.7 of that time (a last round, typically).
//! 3. With [`CalibrateSpec::evidence`], the two values of the final bracket
//!    run once more with the sweep's trace (one more batch, of two), for the
//!    evidence files.
//!
//! Data enters as a config path, `--set` overrides and a [`CalibrateSpec`];
//! the config is parsed once ([`Prepared`]) and every probe's config is built
//! from it, sharing the model where the parameter is not the model's. Every
//! batch is one [`crate::offline::sim::run_many`] call; the probes run
//! without a trace (they need only events and severities), so that it can
//! step them together in lanes. It leaves as a [`Calibration`] (and, by
//! [`write_evidence`], files).
//!
//! Taking the first crossing makes the result conservative where the response
//! is not monotonic: every scanned value below it stays within the limit, and
//! in a round the bracket closes at the first probe beyond the limit.

use std::path::Path;

use serde::Serialize;

use super::grid::format_value;
use super::sweep::{load_all, run_batch, run_configs, sweep_options};
use super::CalibrateError;
use crate::config::{Override, Prepared, RunConfig};
use crate::offline::sim::{batch, SimOptions, SimResult};
use crate::plant::manoeuvre::ManoeuvreKind;

/// The tip-in rate parameter, the default of `--param`.
pub const DEFAULT_PARAM: &str = "scenario.tip.rise_rate_nm_per_s";

/// What a calibration looks for.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrateSpec {
    /// Dotted config path of the parameter.
    pub param: String,
    /// Low end of the range (must stay within the limit).
    pub lo: f64,
    /// High end of the range (must exceed the limit).
    pub hi: f64,
    /// Most clunk events (rows of `events.csv`) allowed.
    pub max_impacts: u32,
    /// Largest event severity allowed, J (`None`: no severity limit).
    pub max_severity_j: Option<f64>,
    /// Relative width of the final bracket (0.05: within 5 %).
    pub rel_tol: f64,
    /// Points of the coarse scan, ends included (≥ 2).
    pub scan_points: usize,
    /// Count only the events of this manoeuvre (`None`: every event).
    pub manoeuvre: Option<ManoeuvreKind>,
    /// Run the final bracket's two values again with the sweep's trace, for
    /// [`Calibration::evidence`] (one more batch of runs; `false`: no evidence).
    pub evidence: bool,
}

impl CalibrateSpec {
    /// A spec for `param` over `lo..hi` with the defaults: 5 %, a 12-point
    /// scan and the evidence.
    pub fn new(param: &str, lo: f64, hi: f64, max_impacts: u32) -> Self {
        Self {
            param: param.to_owned(),
            lo,
            hi,
            max_impacts,
            max_severity_j: None,
            rel_tol: 0.05,
            scan_points: 12,
            manoeuvre: None,
            evidence: true,
        }
    }

    fn check(&self) -> Result<(), CalibrateError> {
        let bad = |m: String| Err(CalibrateError::Invalid(m));
        if !(self.lo.is_finite() && self.hi.is_finite() && self.lo < self.hi) {
            return bad(format!(
                "range {}:{} must be finite with LO < HI",
                self.lo, self.hi
            ));
        }
        if !(self.rel_tol.is_finite() && self.rel_tol > 0.0) {
            return bad(format!("tolerance {} must be > 0", self.rel_tol));
        }
        if self.scan_points < 2 {
            return bad("the scan needs at least 2 points".into());
        }
        if let Some(s) = self.max_severity_j {
            if !(s.is_finite() && s >= 0.0) {
                return bad(format!("--max-severity {s} must be a finite number ≥ 0"));
            }
        }
        Ok(())
    }

    /// Whether a run stays within the limit.
    pub fn within(&self, r: &SimResult) -> bool {
        r.events.len() as u64 <= u64::from(self.max_impacts)
            && self.max_severity_j.is_none_or(|s| r.max_severity_j() <= s)
    }
}

/// Parses `LO:HI`.
pub fn parse_range(text: &str) -> Result<(f64, f64), CalibrateError> {
    let bad = || CalibrateError::Invalid(format!("range `{text}`: expected LO:HI, e.g. 300:20000"));
    let (lo, hi) = text.split_once(':').ok_or_else(bad)?;
    let lo: f64 = lo.trim().parse().map_err(|_| bad())?;
    let hi: f64 = hi.trim().parse().map_err(|_| bad())?;
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(bad());
    }
    Ok((lo, hi))
}

/// One run of the calibration.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Probe {
    /// Parameter value.
    pub value: f64,
    /// Clunk events (rows of `events.csv`).
    pub impacts: u32,
    /// Largest severity, J.
    pub max_severity_j: f64,
    /// Whether the run stays within the limit.
    pub within: bool,
}

/// Where the scan found the response not monotonic in the parameter.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Region {
    /// Lower value of the pair.
    pub from: f64,
    /// Higher value of the pair.
    pub to: f64,
    /// What happens between them.
    pub what: String,
}

/// The limit searched for.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Limit {
    /// Most clunk events allowed.
    pub max_impacts: u32,
    /// Largest severity allowed, J.
    pub max_severity_j: Option<f64>,
    /// The manoeuvre whose events count (`None`: every event).
    #[serde(serialize_with = "kind_name")]
    pub manoeuvre: Option<ManoeuvreKind>,
}

fn kind_name<S: serde::Serializer>(k: &Option<ManoeuvreKind>, s: S) -> Result<S::Ok, S::Error> {
    match k {
        Some(k) => s.serialize_some(k.name()),
        None => s.serialize_none(),
    }
}

/// A calibration's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    /// The parameter's dotted path.
    pub parameter: String,
    /// The highest value tried that stays within the limit (the result).
    pub below: Probe,
    /// The lowest value tried above it that exceeds the limit.
    pub above: Probe,
    /// The limit.
    pub limit: Limit,
    /// `(above − below) / |below|`.
    pub relative_width: f64,
    /// The parameter's value in the config itself (the tip-in rate of its
    /// scenario for the default parameter), when known.
    pub config_value: Option<f64>,
    /// `below / config_value − 1`, %: how far the config could go before the limit.
    pub margin_pct: Option<f64>,
    /// The coarse scan.
    pub scan: Vec<Probe>,
    /// The bisection's runs, in order.
    pub bisection: Vec<Probe>,
    /// Non-monotonic regions of the scan (empty: monotonic at the scan's resolution).
    pub non_monotonic: Vec<Region>,
    /// Runs in all (the evidence's two included).
    pub runs: usize,
    /// Batches of runs one after the other (the scan, each k-section round,
    /// the evidence): the critical path, each batch taking about one run's
    /// time while it holds no more runs than [`batch::capacity`] (0.7 of it
    /// for [`batch::half_capacity`]).
    pub rounds: usize,
    /// The runs at `below` and `above` with the sweep's trace (the
    /// evidence; `None` unless [`CalibrateSpec::evidence`]), not serialised.
    #[serde(skip)]
    pub evidence: Option<Box<(SimResult, SimResult)>>,
}

/// The tip-in rate of a config's scenario: the slope of the first change of the mean torque, N·m/s.
pub fn tip_in_rate_nm_per_s(cfg: &RunConfig) -> Option<f64> {
    let pts = cfg.scenario.mean_torque.points();
    pts.windows(2)
        .find(|w| w[1].1 != w[0].1 && w[1].0 > w[0].0)
        .map(|w| ((w[1].1 - w[0].1) / (w[1].0 - w[0].0)).abs())
}

fn scan_values(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| {
            let f = i as f64 / (n - 1) as f64;
            if i + 1 == n {
                hi
            } else if lo > 0.0 {
                lo * (hi / lo).powf(f)
            } else {
                lo + (hi - lo) * f
            }
        })
        .collect()
}

/// Non-monotonic pairs of a scan sorted by value; a falling max severity
/// counts when `severity_limited` (the calibration has a severity limit).
pub fn non_monotonic(scan: &[Probe], severity_limited: bool) -> Vec<Region> {
    let mut out = Vec::new();
    for w in scan.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if !a.within && b.within {
            out.push(Region {
                from: a.value,
                to: b.value,
                what: format!(
                    "beyond the limit at {} ({} events) but within it again at {} ({} events)",
                    a.value, a.impacts, b.value, b.impacts
                ),
            });
        } else if b.impacts < a.impacts {
            out.push(Region {
                from: a.value,
                to: b.value,
                what: format!(
                    "events fall from {} to {} as the value rises",
                    a.impacts, b.impacts
                ),
            });
        } else if severity_limited
            && a.max_severity_j > 0.0
            && b.max_severity_j < SEVERITY_DROP * a.max_severity_j
        {
            out.push(Region {
                from: a.value,
                to: b.value,
                what: format!(
                    "max severity falls from {:.3e} J to {:.3e} J as the value rises",
                    a.max_severity_j, b.max_severity_j
                ),
            });
        }
    }
    out
}

/// A scan step whose max severity falls below this fraction of the previous
/// one's is reported as not monotonic (a severity limit could be met again
/// further up; smaller wiggles are the solver's and the burst detector's noise).
pub const SEVERITY_DROP: f64 = 0.9;

/// Runs the calibration of `spec` on the config (`base` overrides under every run).
pub fn calibrate(
    config: Option<&Path>,
    base: &[Override],
    spec: &CalibrateSpec,
) -> Result<Calibration, CalibrateError> {
    spec.check()?;
    let prepared = Prepared::read_or_embedded(config)?;
    let base_cfg = prepared.load(base)?;
    let set_of = |v: f64| {
        vec![Override {
            name: spec.param.clone(),
            value: format_value(v),
        }]
    };
    let sets_of = |values: &[f64]| values.iter().map(|&v| set_of(v)).collect::<Vec<_>>();
    // One batch: every value's config, then their runs (no trace) together.
    let probe = |values: &[f64]| -> Result<Vec<Probe>, CalibrateError> {
        let cfgs = load_all(&prepared, base, &sets_of(values))?;
        let results = run_batch(&cfgs, SimOptions { decimate: 0 })?;
        Ok(values
            .iter()
            .zip(results)
            .map(|(&value, mut r)| {
                if let Some(kind) = spec.manoeuvre {
                    r.retain_manoeuvre(kind);
                }
                Probe {
                    value,
                    impacts: r.events.len() as u32,
                    max_severity_j: r.max_severity_j(),
                    within: spec.within(&r),
                }
            })
            .collect())
    };
    // Reject a bad value at either end before spending time on runs.
    load_all(&prepared, base, &sets_of(&[spec.lo, spec.hi]))?;
    let scan = probe(&scan_values(spec.lo, spec.hi, spec.scan_points))?;
    let mut runs = scan.len();
    let mut rounds = 1;
    let describe = |p: &Probe| {
        format!(
            "{} = {}: {} events, max severity {:.3e} J",
            spec.param, p.value, p.impacts, p.max_severity_j
        )
    };
    if !scan[0].within {
        return Err(CalibrateError::NotBracketed(format!(
            "the low end already exceeds the limit ({} events{}): {}; lower LO",
            spec.max_impacts,
            spec.max_severity_j
                .map_or(String::new(), |s| format!(", {s} J")),
            describe(&scan[0])
        )));
    }
    let Some(first_fail) = scan.iter().position(|p| !p.within) else {
        return Err(CalibrateError::NotBracketed(format!(
            "the high end stays within the limit ({} events{}): {}; raise HI",
            spec.max_impacts,
            spec.max_severity_j
                .map_or(String::new(), |s| format!(", {s} J")),
            describe(&scan[scan.len() - 1])
        )));
    };
    let mut above = scan[first_fail].clone();
    let mut below = scan[first_fail - 1].clone();
    let (full, half) = (batch::capacity().max(1), batch::half_capacity().max(1));
    let mut bisection = Vec::new();
    loop {
        let (lo, hi) = (below.value, above.value);
        // The values are finite (checked in `check`), so `<=` is the
        // negation of `>`.
        let tol = spec.rel_tol * lo.abs().max(f64::MIN_POSITIVE);
        if hi - lo <= tol {
            break;
        }
        // Half batches when they close the bracket in this round (with a
        // margin for the probes' rounding), else a full batch a thread.
        let k = 1 + if (hi - lo) / (half + 1) as f64 <= 0.99 * tol {
            half
        } else {
            full
        };
        let mids: Vec<f64> = (1..k)
            .map(|i| lo + (hi - lo) * i as f64 / k as f64)
            .collect();
        let probes = probe(&mids)?;
        runs += probes.len();
        rounds += 1;
        bisection.extend(probes.iter().cloned());
        // The first interior point beyond the limit closes the bracket from
        // above; the last one within the limit before it, from below.
        let first_beyond = probes.iter().position(|p| !p.within);
        let within = &probes[..first_beyond.unwrap_or(probes.len())];
        if let Some(b) = within.last() {
            below = b.clone();
        }
        if let Some(a) = first_beyond {
            above = probes[a].clone();
        }
    }
    let evidence = if spec.evidence {
        // Again with the sweep's trace, which the probes went without; the
        // same events, as the trace only watches the run.
        let cfgs = load_all(&prepared, base, &sets_of(&[below.value, above.value]))?;
        let mut both = run_configs(&cfgs, &|| {})?;
        runs += both.len();
        // One batch, or two when the parameter changes the trace's spacing (the step).
        rounds += if sweep_options(&cfgs[0]) == sweep_options(&cfgs[1]) {
            1
        } else {
            2
        };
        if let Some(kind) = spec.manoeuvre {
            both.iter_mut().for_each(|r| r.retain_manoeuvre(kind));
        }
        let a = both.pop();
        let b = both.pop();
        b.zip(a).map(Box::new)
    } else {
        None
    };
    let config_value = (spec.param == DEFAULT_PARAM)
        .then(|| tip_in_rate_nm_per_s(&base_cfg))
        .flatten();
    Ok(Calibration {
        parameter: spec.param.clone(),
        relative_width: (above.value - below.value) / below.value.abs(),
        margin_pct: config_value
            .filter(|c| *c != 0.0)
            .map(|c| (below.value / c - 1.0) * 100.0),
        config_value,
        limit: Limit {
            max_impacts: spec.max_impacts,
            max_severity_j: spec.max_severity_j,
            manoeuvre: spec.manoeuvre,
        },
        non_monotonic: non_monotonic(&scan, spec.max_severity_j.is_some()),
        scan,
        bisection,
        runs,
        rounds,
        below,
        above,
        evidence,
    })
}

/// Writes the evidence: `dir/below/` and `dir/above/` (summary, events, trace) and `dir/calibration.json`.
pub fn write_evidence(dir: &Path, c: &Calibration, cfg: &RunConfig) -> Result<(), CalibrateError> {
    if let Some(ev) = &c.evidence {
        let (scheme, step) = (cfg.solver.scheme.name(), cfg.solver.step_s);
        crate::offline::sim::output::write_run(&dir.join("below"), &ev.0, scheme, step)?;
        crate::offline::sim::output::write_run(&dir.join("above"), &ev.1, scheme, step)?;
    }
    let path = dir.join("calibration.json");
    let json = serde_json::to_string_pretty(c).expect("calibration serialises");
    std::fs::write(&path, json + "\n").map_err(|source| CalibrateError::Io { path, source })
}

/// A human summary: the result, the margin, the bracket, monotonicity warnings.
pub fn describe(c: &Calibration) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let lim = format!(
        "≤ {} clunk events{}{}",
        c.limit.max_impacts,
        c.limit
            .max_severity_j
            .map_or(String::new(), |v| format!(" and severity ≤ {v:.3e} J")),
        c.limit
            .manoeuvre
            .map_or(String::new(), |k| format!(" in the {k}"))
    );
    let _ = writeln!(
        s,
        "{}: highest value within the limit ({lim}): {} ({} events, max severity {:.3e} J)",
        c.parameter, c.below.value, c.below.impacts, c.below.max_severity_j
    );
    let _ = writeln!(
        s,
        "  next value beyond it: {} ({} events, max severity {:.3e} J); bracket {:.1} % wide; {} runs in {} rounds",
        c.above.value,
        c.above.impacts,
        c.above.max_severity_j,
        c.relative_width * 100.0,
        c.runs,
        c.rounds
    );
    let _ = writeln!(
        s,
        "  margin: {} event(s) below the limit at the result",
        c.limit.max_impacts.saturating_sub(c.below.impacts)
    );
    if let (Some(v), Some(m)) = (c.config_value, c.margin_pct) {
        let _ = writeln!(
            s,
            "  the config's own value is {v:.1}: the result is {m:+.1} % from it"
        );
    }
    let scan: Vec<String> = c
        .scan
        .iter()
        .map(|p| format!("{:.4}:{}", p.value, p.impacts))
        .collect();
    let _ = writeln!(s, "  scan (value:events): {}", scan.join(" "));
    if c.non_monotonic.is_empty() {
        let _ = writeln!(s, "  the response is monotonic at the scan's resolution");
    }
    for r in &c.non_monotonic {
        let _ = writeln!(
            s,
            "  warning: not monotonic between {} and {}: {}",
            r.from, r.to, r.what
        );
    }
    s
}
