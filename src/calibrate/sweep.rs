//! `driveline sweep`: one offline run per grid point, on all cores, into
//! `sweep.csv` and `sweep.json` (the manifest that `merge` checks shards against).
//!
//! Data enters as a config (path and `--set` overrides) and a [`Grid`]; each
//! point's values are applied as further overrides, so a row is reproduced by
//! `driveline sim --set NAME=VALUE …` with the same values.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::grid::{format_value, Grid, Point, Shard};
use super::CalibrateError;
use crate::config::{self, Override, RunConfig};
use crate::sim::{self, SimOptions, SimResult};

/// Spacing of the samples behind the jerk metric, s.
pub const JERK_SAMPLE_S: f64 = 1e-3;

/// The figures of one run that a sweep keeps.
///
/// The `Option` fields are what only the simulation itself knows: a table
/// measured on the live node over CAN (`driveline tcu --sweep-rate`, which sees
/// clunk frames but no raw contact re-entries, wind-up rate or vehicle jerk)
/// leaves them `None`, written as an empty cell, rather than inventing a value.
#[derive(Debug, Clone, PartialEq)]
pub struct Metrics {
    /// Per mesh: (single-sided events, double-sided events, raw contact re-entries).
    pub per_mesh: Vec<(u32, u32, Option<u64>)>,
    /// All clunk events (the rows of `events.csv`).
    pub events: u32,
    /// Largest impact velocity, m/s.
    pub max_impact_velocity_m_s: f64,
    /// Largest severity, J.
    pub max_severity_j: f64,
    /// Peak-to-peak shuffle (wind-up rate), rad/s.
    pub shuffle_p2p_rad_s: Option<f64>,
    /// Largest |jerk| of the vehicle, m/s³ (see [`vehicle_jerk_peak_m_s3`]).
    pub max_jerk_m_s3: Option<f64>,
}

/// One row of `sweep.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    /// Index of the point in the full grid.
    pub point: usize,
    /// Parameter values, in the grid's order.
    pub values: Vec<f64>,
    /// What the run gave.
    pub metrics: Metrics,
}

/// `sweep.json`: what a sweep directory holds, so that shards can be checked against each other.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The config file (as given), or the embedded baseline's name.
    pub config: String,
    /// Config name.
    pub name: String,
    /// `--set` overrides applied under every point, as `NAME=VALUE`.
    pub overrides: Vec<String>,
    /// The grid.
    pub grid: Grid,
    /// Points in the full grid.
    pub points: usize,
    /// The shard this directory holds (`None`: the whole grid, or a merge).
    pub shard: Option<Shard>,
    /// Mesh names (the per-mesh columns).
    pub meshes: Vec<String>,
}

/// A sweep's rows with what they mean.
#[derive(Debug, Clone)]
pub struct SweepTable {
    /// Manifest.
    pub manifest: Manifest,
    /// Rows in point order.
    pub rows: Vec<SweepRow>,
}

/// Largest |jerk| of the vehicle's longitudinal motion, m/s³.
///
/// The vehicle coordinate's speed (`node.speeds.vehicle`) times the tyre
/// radius, sampled every [`JERK_SAMPLE_S`]; acceleration and jerk by central
/// differences. The 1 ms sampling keeps the shuffle (≈5 Hz) and the clunk's
/// effect on the body and drops solver-step noise. `trace` must be sampled at
/// that spacing (as [`run_point`] does).
pub fn vehicle_jerk_peak_m_s3(r: &SimResult, cfg: &RunConfig) -> f64 {
    let Some(tr) = &r.trace else { return 0.0 };
    let v: Vec<f64> = tr
        .omega_of(cfg.node.speed_coordinates[4])
        .map(|w| w * cfg.node.tyre_radius_m)
        .collect();
    if v.len() < 5 {
        return 0.0;
    }
    let dt = tr.t_s[1] - tr.t_s[0];
    let a: Vec<f64> = v.windows(3).map(|w| (w[2] - w[0]) / (2.0 * dt)).collect();
    a.windows(3)
        .map(|w| ((w[2] - w[0]) / (2.0 * dt)).abs())
        .fold(0.0, f64::max)
}

/// The sweep's figures of a run.
pub fn metrics(r: &SimResult, cfg: &RunConfig) -> Metrics {
    Metrics {
        per_mesh: r
            .impacts_per_mesh()
            .iter()
            .zip(&r.raw_impacts)
            .map(|(c, &raw)| (c.single, c.double, Some(raw)))
            .collect(),
        events: r.events.len() as u32,
        max_impact_velocity_m_s: r.max_impact_velocity_m_s(),
        max_severity_j: r.max_severity_j(),
        shuffle_p2p_rad_s: Some(r.shuffle_peak_to_peak_rad_s),
        max_jerk_m_s3: Some(vehicle_jerk_peak_m_s3(r, cfg)),
    }
}

/// Loads the config with `base` overrides and then `extra`.
pub fn load_with(
    config: Option<&Path>,
    base: &[Override],
    extra: &[Override],
) -> Result<RunConfig, CalibrateError> {
    let all: Vec<Override> = base.iter().chain(extra).cloned().collect();
    Ok(config::load_or_embedded(config, &all)?)
}

/// Runs one configuration as a sweep does (trace at [`JERK_SAMPLE_S`] for the jerk metric).
pub fn run_config(cfg: &RunConfig) -> Result<SimResult, CalibrateError> {
    let decimate = ((JERK_SAMPLE_S / cfg.solver.step_s).round() as usize).max(1);
    sim::run(cfg, SimOptions { decimate }).map_err(|source| CalibrateError::Sim {
        what: cfg.name.clone(),
        source,
    })
}

/// Loads and runs one grid point.
pub fn run_point(
    config: Option<&Path>,
    base: &[Override],
    grid: &Grid,
    point: &Point,
) -> Result<(SweepRow, Vec<String>), CalibrateError> {
    let cfg = load_with(config, base, &point.overrides(grid))?;
    let r = run_config(&cfg)?;
    Ok((
        SweepRow {
            point: point.index,
            values: point.values.clone(),
            metrics: metrics(&r, &cfg),
        },
        r.mesh_names,
    ))
}

/// Runs the points of `shard` on all cores, calling `progress` after each.
///
/// Every point's config is loaded first, so an invalid value anywhere stops
/// the sweep before any run.
pub fn run_sweep(
    config: Option<&Path>,
    base: &[Override],
    grid: &Grid,
    shard: Shard,
    progress: &(dyn Fn() + Sync),
) -> Result<SweepTable, CalibrateError> {
    let points = grid.shard_points(shard);
    // Validate the corners of every parameter before spending time on runs.
    let base_cfg = load_with(config, base, &[])?;
    for p in &points {
        let overrides = p.overrides(grid);
        load_with(config, base, &overrides)?;
    }
    let mut rows = points
        .par_iter()
        .map(|p| {
            let out = run_point(config, base, grid, p);
            progress();
            out
        })
        .collect::<Result<Vec<_>, _>>()?;
    let meshes = rows.first().map_or_else(
        || {
            base_cfg
                .model
                .powertrain
                .meshes
                .iter()
                .map(|m| m.name.clone())
                .collect()
        },
        |r| r.1.clone(),
    );
    rows.sort_by_key(|r| r.0.point);
    Ok(SweepTable {
        manifest: Manifest {
            config: config.map_or_else(
                || config::EMBEDDED_NAME.to_owned(),
                |p| p.display().to_string(),
            ),
            name: base_cfg.name,
            overrides: base
                .iter()
                .map(|o| format!("{}={}", o.name, o.value))
                .collect(),
            grid: grid.clone(),
            points: grid.len(),
            shard: (shard != Shard::ALL).then_some(shard),
            meshes,
        },
        rows: rows.into_iter().map(|r| r.0).collect(),
    })
}

/// The metric columns after the parameters, for the given meshes.
pub fn metric_columns(meshes: &[String]) -> Vec<String> {
    let mut cols = Vec::new();
    for m in meshes {
        cols.push(format!("{m}_single"));
        cols.push(format!("{m}_double"));
        cols.push(format!("{m}_raw"));
    }
    for c in [
        "events",
        "max_impact_velocity_m_s",
        "max_severity_j",
        "shuffle_p2p_rad_s",
        "max_jerk_m_s3",
    ] {
        cols.push(c.to_owned());
    }
    cols
}

/// The header of `sweep.csv`: `point`, the parameter names, the metric columns.
pub fn header(m: &Manifest) -> Vec<String> {
    let mut h = vec!["point".to_owned()];
    h.extend(m.grid.params.iter().map(|p| p.name.clone()));
    h.extend(metric_columns(&m.meshes));
    h
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CalibrateError + '_ {
    move |source| CalibrateError::Io {
        path: path.to_owned(),
        source,
    }
}

fn csv_err(path: &Path) -> impl Fn(csv::Error) -> CalibrateError + '_ {
    move |e| CalibrateError::Parse {
        path: path.to_owned(),
        reason: e.to_string(),
    }
}

/// A cell of `sweep.csv`: the value, or empty where it was not measured.
fn cell<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or_else(String::new, |v| v.to_string())
}

/// Writes `dir/sweep.csv` and `dir/sweep.json` (an empty cell: not measured).
pub fn write_table(dir: &Path, t: &SweepTable) -> Result<(), CalibrateError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let path = dir.join("sweep.csv");
    let mut w = csv::Writer::from_path(&path).map_err(csv_err(&path))?;
    w.write_record(header(&t.manifest))
        .map_err(csv_err(&path))?;
    for r in &t.rows {
        let mut rec = vec![r.point.to_string()];
        rec.extend(r.values.iter().map(|&v| format_value(v)));
        for (s, d, raw) in &r.metrics.per_mesh {
            rec.push(s.to_string());
            rec.push(d.to_string());
            rec.push(cell(*raw));
        }
        let m = &r.metrics;
        rec.push(m.events.to_string());
        rec.push(m.max_impact_velocity_m_s.to_string());
        rec.push(m.max_severity_j.to_string());
        rec.push(cell(m.shuffle_p2p_rad_s));
        rec.push(cell(m.max_jerk_m_s3));
        w.write_record(&rec).map_err(csv_err(&path))?;
    }
    w.flush().map_err(io_err(&path))?;
    let path = dir.join("sweep.json");
    let json = serde_json::to_string_pretty(&t.manifest).expect("manifest serialises");
    std::fs::write(&path, json + "\n").map_err(io_err(&path))?;
    Ok(())
}

/// Reads a sweep directory (`sweep.json` and `sweep.csv`) back.
pub fn read_table(dir: &Path) -> Result<SweepTable, CalibrateError> {
    let path = dir.join("sweep.json");
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    let manifest: Manifest = serde_json::from_str(&text).map_err(|e| CalibrateError::Parse {
        path: path.clone(),
        reason: e.to_string(),
    })?;
    let path = dir.join("sweep.csv");
    let bad = |reason: String| CalibrateError::Parse {
        path: path.clone(),
        reason,
    };
    let mut rd = csv::Reader::from_path(&path).map_err(|e| bad(e.to_string()))?;
    let want = header(&manifest);
    let got: Vec<String> = rd
        .headers()
        .map_err(|e| bad(e.to_string()))?
        .iter()
        .map(str::to_owned)
        .collect();
    if got != want {
        return Err(bad(format!(
            "columns {got:?} do not match sweep.json's grid and meshes {want:?}"
        )));
    }
    let np = manifest.grid.params.len();
    let nm = manifest.meshes.len();
    let mut rows = Vec::new();
    for (line, rec) in rd.records().enumerate() {
        let rec = rec.map_err(|e| bad(e.to_string()))?;
        let field = |i: usize| -> Result<&str, CalibrateError> {
            rec.get(i)
                .ok_or_else(|| bad(format!("row {}: too few fields", line + 1)))
        };
        let num = |i: usize| -> Result<f64, CalibrateError> {
            field(i)?.parse::<f64>().map_err(|_| {
                bad(format!(
                    "row {}, column {}: not a number",
                    line + 1,
                    want[i]
                ))
            })
        };
        let int = |i: usize| -> Result<u64, CalibrateError> {
            field(i)?.parse::<u64>().map_err(|_| {
                bad(format!(
                    "row {}, column {}: not a whole number",
                    line + 1,
                    want[i]
                ))
            })
        };
        // An empty cell is a figure the table's source could not measure.
        let opt_num = |i: usize| -> Result<Option<f64>, CalibrateError> {
            if field(i)?.is_empty() {
                Ok(None)
            } else {
                num(i).map(Some)
            }
        };
        let opt_int = |i: usize| -> Result<Option<u64>, CalibrateError> {
            if field(i)?.is_empty() {
                Ok(None)
            } else {
                int(i).map(Some)
            }
        };
        let point = int(0)? as usize;
        let values = (0..np).map(|i| num(1 + i)).collect::<Result<Vec<_>, _>>()?;
        let mut per_mesh = Vec::with_capacity(nm);
        for m in 0..nm {
            let c = 1 + np + 3 * m;
            per_mesh.push((int(c)? as u32, int(c + 1)? as u32, opt_int(c + 2)?));
        }
        let c = 1 + np + 3 * nm;
        rows.push(SweepRow {
            point,
            values,
            metrics: Metrics {
                per_mesh,
                events: int(c)? as u32,
                max_impact_velocity_m_s: num(c + 1)?,
                max_severity_j: num(c + 2)?,
                shuffle_p2p_rad_s: opt_num(c + 3)?,
                max_jerk_m_s3: opt_num(c + 4)?,
            },
        });
    }
    Ok(SweepTable { manifest, rows })
}

/// Joins shard directories into one table of the whole grid.
///
/// The parts must come from the same config, overrides, grid and meshes, and
/// together hold every point exactly once.
pub fn merge(dirs: &[PathBuf]) -> Result<SweepTable, CalibrateError> {
    let Some(first_dir) = dirs.first() else {
        return Err(CalibrateError::Merge("no sweep directories given".into()));
    };
    let first = read_table(first_dir)?;
    let mut owner: Vec<Option<usize>> = vec![None; first.manifest.points];
    let mut rows = Vec::with_capacity(first.manifest.points);
    for (d, dir) in dirs.iter().enumerate() {
        let t = if d == 0 {
            first.clone()
        } else {
            read_table(dir)?
        };
        let (a, b) = (&first.manifest, &t.manifest);
        let differs = [
            ("config", a.config != b.config),
            ("config name", a.name != b.name),
            ("--set overrides", a.overrides != b.overrides),
            ("grid", a.grid != b.grid || a.points != b.points),
            ("meshes", a.meshes != b.meshes),
        ];
        if let Some((what, _)) = differs.iter().find(|(_, x)| *x) {
            return Err(CalibrateError::Merge(format!(
                "{} and {}: different {what}, not parts of one sweep",
                first_dir.display(),
                dir.display()
            )));
        }
        for r in t.rows {
            let slot = owner.get_mut(r.point).ok_or_else(|| {
                CalibrateError::Merge(format!(
                    "{}: point {} is outside the grid of {} points",
                    dir.display(),
                    r.point,
                    a.points
                ))
            })?;
            if let Some(prev) = slot {
                return Err(CalibrateError::Merge(format!(
                    "point {} is in both {} and {}",
                    r.point,
                    dirs[*prev].display(),
                    dir.display()
                )));
            }
            let expected = a.grid.point(r.point).values;
            if expected
                .iter()
                .zip(&r.values)
                .any(|(e, v)| (e - v).abs() > 1e-9 * e.abs().max(1e-300))
            {
                return Err(CalibrateError::Merge(format!(
                    "{}: point {} has values {:?}, the grid says {:?}",
                    dir.display(),
                    r.point,
                    r.values,
                    expected
                )));
            }
            *slot = Some(d);
            rows.push(r);
        }
    }
    let missing: Vec<usize> = owner
        .iter()
        .enumerate()
        .filter_map(|(i, o)| o.is_none().then_some(i))
        .collect();
    if !missing.is_empty() {
        let shown: Vec<String> = missing.iter().take(10).map(|i| i.to_string()).collect();
        return Err(CalibrateError::Merge(format!(
            "{} of {} points missing (e.g. {}): a shard is absent or incomplete",
            missing.len(),
            first.manifest.points,
            shown.join(", ")
        )));
    }
    rows.sort_by_key(|r| r.point);
    let mut manifest = first.manifest;
    manifest.shard = None;
    Ok(SweepTable { manifest, rows })
}
