//! `driveline sweep`: one offline run per grid point, on all cores, into
//! `sweep.csv` and `sweep.json` (the manifest that `merge` checks shards against).
//!
//! Data enters as a config (path and `--set` overrides) and a [`Grid`]; each
//! point's values are applied as further overrides, so a row is reproduced by
//! `driveline sim --set NAME=VALUE …` with the same values.
//!
//! The config is read and parsed once ([`config::Prepared`]) and every
//! point's [`RunConfig`] is built from it before any run (points that leave
//! the powertrain alone share one assembled model); the runs then go through
//! [`sim::run_many`] in chunks of consecutive points, which steps scenarios
//! together where it can, and the rows come back in point order.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::grid::{format_value, Grid, Point, Shard};
use super::CalibrateError;
use crate::config::{self, Override, Prepared, RunConfig};
use crate::offline::sim::{self, batch, SimOptions, SimResult};
use crate::plant::manoeuvre::ManoeuvreKind;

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
    /// The manoeuvre whose events the table counts (`None`: every event).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub manoeuvre: Option<String>,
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

/// Loads the config with `base` overrides and then `extra` (once: many
/// points of one config load through [`Prepared`] and [`load_all`]).
pub fn load_with(
    config: Option<&Path>,
    base: &[Override],
    extra: &[Override],
) -> Result<RunConfig, CalibrateError> {
    let all: Vec<Override> = base.iter().chain(extra).cloned().collect();
    Ok(config::load_or_embedded(config, &all)?)
}

/// The options a sweep runs a config with: a trace row every
/// [`JERK_SAMPLE_S`] (the step rounded, at least every step) for the jerk metric.
pub fn sweep_options(cfg: &RunConfig) -> SimOptions {
    let decimate = ((JERK_SAMPLE_S / cfg.solver.step_s).round() as usize).max(1);
    SimOptions { decimate }
}

/// Runs one configuration as a sweep does (trace at [`JERK_SAMPLE_S`] for the jerk metric).
pub fn run_config(cfg: &RunConfig) -> Result<SimResult, CalibrateError> {
    sim::run(cfg, sweep_options(cfg)).map_err(sim_error(cfg))
}

fn sim_error(cfg: &RunConfig) -> impl FnOnce(sim::SimError) -> CalibrateError + '_ {
    move |source| CalibrateError::Sim {
        what: cfg.name.clone(),
        source,
    }
}

/// The config under `base` and then each of `sets`, on all cores, in the
/// order of `sets`; the first set (in that order) that does not load is the error.
pub fn load_all(
    prepared: &Prepared,
    base: &[Override],
    sets: &[Vec<Override>],
) -> Result<Vec<RunConfig>, CalibrateError> {
    let loaded: Vec<_> = sets
        .par_iter()
        .map(|extra| {
            let all: Vec<Override> = base.iter().chain(extra).cloned().collect();
            prepared.load(&all)
        })
        .collect();
    Ok(loaded.into_iter().collect::<Result<Vec<_>, _>>()?)
}

/// Runs `cfgs` through one [`sim::run_many`] call; the results in the order
/// of `cfgs`, the first failed run (in that order) the error.
pub fn run_batch(cfgs: &[RunConfig], opts: SimOptions) -> Result<Vec<SimResult>, CalibrateError> {
    sim::run_many(cfgs, opts)
        .into_iter()
        .zip(cfgs)
        .map(|(r, cfg)| r.map_err(sim_error(cfg)))
        .collect()
}

/// How many points a sweep hands [`sim::run_many`] at once: a few times what
/// it keeps busy, so that it can group scenarios and no core waits long for
/// the chunk's last run, yet the progress bar moves.
pub fn chunk_len() -> usize {
    4 * batch::capacity()
}

/// Runs every config as a sweep does ([`sweep_options`]), in chunks of
/// consecutive configs with the same options, calling `progress` once per
/// finished run; the results in the order of `cfgs`. The first chunk with a
/// failed run stops the rest.
pub fn run_configs(
    cfgs: &[RunConfig],
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<SimResult>, CalibrateError> {
    let mut out = Vec::with_capacity(cfgs.len());
    let mut rest = cfgs;
    while let Some(first) = rest.first() {
        let opts = sweep_options(first);
        let len = rest
            .iter()
            .take(chunk_len())
            .take_while(|c| sweep_options(c) == opts)
            .count();
        let (chunk, tail) = rest.split_at(len);
        out.extend(run_batch(chunk, opts)?);
        chunk.iter().for_each(|_| progress());
        rest = tail;
    }
    Ok(out)
}

/// Loads and runs one grid point.
pub fn run_point(
    config: Option<&Path>,
    base: &[Override],
    grid: &Grid,
    point: &Point,
    manoeuvre: Option<ManoeuvreKind>,
) -> Result<(SweepRow, Vec<String>), CalibrateError> {
    let cfg = load_with(config, base, &point.overrides(grid))?;
    let r = run_config(&cfg)?;
    Ok(row_of(point, &cfg, r, manoeuvre))
}

/// A point's row (and the run's mesh names) from its run.
fn row_of(
    point: &Point,
    cfg: &RunConfig,
    mut r: SimResult,
    manoeuvre: Option<ManoeuvreKind>,
) -> (SweepRow, Vec<String>) {
    if let Some(kind) = manoeuvre {
        r.retain_manoeuvre(kind);
    }
    (
        SweepRow {
            point: point.index,
            values: point.values.clone(),
            metrics: metrics(&r, cfg),
        },
        r.mesh_names,
    )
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
    run_sweep_of(config, base, grid, shard, None, progress)
}

/// [`run_sweep`], counting only the events of one manoeuvre when `manoeuvre` is given.
pub fn run_sweep_of(
    config: Option<&Path>,
    base: &[Override],
    grid: &Grid,
    shard: Shard,
    manoeuvre: Option<ManoeuvreKind>,
    progress: &(dyn Fn() + Sync),
) -> Result<SweepTable, CalibrateError> {
    let points = grid.shard_points(shard);
    let prepared = Prepared::read_or_embedded(config)?;
    let base_cfg = prepared.load(base)?;
    // Every point's config before any run: a bad value anywhere stops here.
    let sets: Vec<Vec<Override>> = points.iter().map(|p| p.overrides(grid)).collect();
    let cfgs = load_all(&prepared, base, &sets)?;
    let results = run_configs(&cfgs, progress)?;
    let rows: Vec<(SweepRow, Vec<String>)> = points
        .iter()
        .zip(&cfgs)
        .zip(results)
        .map(|((p, cfg), r)| row_of(p, cfg, r, manoeuvre))
        .collect();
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
            manoeuvre: manoeuvre.map(|k| k.name().to_owned()),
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

/// Where in `sweep.csv` a [`TableProblem`] is.
///
/// Rows count from 1 after the header. The writer writes one row per line and
/// the reader takes every line as a row (a blank one too), so row `r` is line
/// `r + 1`; messages give both, the row for the table and the line for an editor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TablePlace {
    /// The header, line 1.
    Header,
    /// A data row as a whole.
    Row {
        /// Row number, from 1.
        row: usize,
    },
    /// One cell of a data row.
    Cell {
        /// Row number, from 1.
        row: usize,
        /// The column's name in the header.
        column: String,
    },
}

impl TablePlace {
    /// The line of the file, from 1.
    pub fn line(&self) -> usize {
        match self {
            Self::Header => 1,
            Self::Row { row } | Self::Cell { row, .. } => row + 1,
        }
    }
}

impl std::fmt::Display for TablePlace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Header => write!(f, "line 1 (header)"),
            Self::Row { row } => write!(f, "row {row} (line {})", self.line()),
            Self::Cell { row, column } => {
                write!(f, "row {row} (line {}), column {column}", self.line())
            }
        }
    }
}

/// What is wrong at a [`TablePlace`] of `sweep.csv`: something the writer
/// cannot have written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TableProblem {
    /// No bytes at all: the writer writes the header first.
    Empty,
    /// The file ends inside this line, without its line end.
    Truncated,
    /// The header's columns are not those of `sweep.json`'s grid and meshes.
    Columns {
        /// The header's.
        got: Vec<String>,
        /// `sweep.json`'s.
        want: Vec<String>,
    },
    /// A row with another number of cells than the header.
    Fields {
        /// The row's.
        got: usize,
        /// The header's.
        want: usize,
    },
    /// Bytes that are not UTF-8.
    NotUtf8,
    /// An empty cell in a column that always has a value (only what the
    /// table's source could not measure may be empty).
    Missing,
    /// Not a number.
    NotANumber(String),
    /// Not a whole number from 0 to the column's largest value.
    NotAWholeNumber {
        /// The cell.
        text: String,
        /// The largest the column holds.
        max: u64,
    },
    /// NaN, an infinity, or a number beyond `f64`'s range: a sweep table
    /// holds finite numbers only, so the writer refuses them too.
    NotFinite(String),
}

impl std::fmt::Display for TableProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Empty => write!(f, "the file is empty (a sweep writes the header first)"),
            Self::Truncated => write!(
                f,
                "the file ends inside this line (no line end): a sweep stopped while \
                 writing, or a copy cut short"
            ),
            Self::Columns { got, want } => write!(
                f,
                "columns {got:?} do not match sweep.json's grid and meshes {want:?}"
            ),
            Self::Fields { got, want } => write!(
                f,
                "{got} field{}, the header has {want}",
                if *got == 1 { "" } else { "s" }
            ),
            Self::NotUtf8 => write!(f, "not UTF-8"),
            Self::Missing => write!(f, "empty, but this column always has a value"),
            Self::NotANumber(s) => write!(f, "`{s}` is not a number"),
            Self::NotAWholeNumber { text, max } => {
                write!(f, "`{text}` is not a whole number from 0 to {max}")
            }
            Self::NotFinite(s) => write!(
                f,
                "`{s}` is not a finite number (a sweep table holds finite numbers only)"
            ),
        }
    }
}

/// A cell of `sweep.csv`: the value, or empty where it was not measured.
fn cell<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or_else(String::new, |v| v.to_string())
}

/// The first value of `t` that is not finite, as the error [`read_table`]
/// would give for it. The writer checks before it creates any file, so it
/// never leaves a `NaN` or `inf` that its reader refuses: the offline runs and
/// the live node's decoded frames give finite figures, and a value that is not
/// is a fault to report where it arises, not a table to write.
fn check_finite(path: &Path, t: &SweepTable) -> Result<(), CalibrateError> {
    let columns = header(&t.manifest);
    for (i, r) in t.rows.iter().enumerate() {
        let m = &r.metrics;
        let c = 1 + r.values.len() + 3 * m.per_mesh.len();
        let cells = r.values.iter().enumerate().map(|(k, &v)| (1 + k, Some(v)));
        let cells = cells.chain([
            (c + 1, Some(m.max_impact_velocity_m_s)),
            (c + 2, Some(m.max_severity_j)),
            (c + 3, m.shuffle_p2p_rad_s),
            (c + 4, m.max_jerk_m_s3),
        ]);
        for (k, v) in cells.filter_map(|(k, v)| Some((k, v?))) {
            if !v.is_finite() {
                return Err(CalibrateError::Table {
                    path: path.to_owned(),
                    at: TablePlace::Cell {
                        row: i + 1,
                        // A row longer than the header has no name for its cell.
                        column: columns
                            .get(k)
                            .cloned()
                            .unwrap_or_else(|| format!("#{}", k + 1)),
                    },
                    problem: TableProblem::NotFinite(format_value(v)),
                });
            }
        }
    }
    Ok(())
}

/// Writes `dir/sweep.csv` and `dir/sweep.json` (an empty cell: not measured).
///
/// Every row ends with a line end, the last one too: that is how
/// [`read_table`] tells a whole table from one cut inside its last row.
pub fn write_table(dir: &Path, t: &SweepTable) -> Result<(), CalibrateError> {
    let path = dir.join("sweep.csv");
    check_finite(&path, t)?;
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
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

/// How a line of `sweep.csv` ended.
enum Line {
    /// With its line end.
    Whole,
    /// At the end of the file, without a line end.
    Cut,
    /// No line: the end of the file.
    End,
}

/// Reads the next line into `buf` without its line end: `\n`, or `\r\n` as a
/// copy through a tool that writes CR LF leaves it.
fn read_line(input: &mut impl std::io::BufRead, buf: &mut Vec<u8>) -> std::io::Result<Line> {
    buf.clear();
    if input.read_until(b'\n', buf)? == 0 {
        return Ok(Line::End);
    }
    if buf.pop() != Some(b'\n') {
        return Ok(Line::Cut);
    }
    if buf.last() == Some(&b'\r') {
        buf.pop();
    }
    Ok(Line::Whole)
}

/// The header's column names. The writer quotes a name with a comma or a
/// quote in it (mesh names are the config's), so the line is read as CSV.
fn header_cells(line: &[u8]) -> Result<Vec<String>, TableProblem> {
    let mut rd = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(line);
    let mut rec = csv::ByteRecord::new();
    // Bytes in memory do not fail to read; a blank line is a header of no columns.
    if !rd.read_byte_record(&mut rec).unwrap_or(false) {
        return Ok(Vec::new());
    }
    rec.iter()
        .map(|c| {
            std::str::from_utf8(c)
                .map(str::to_owned)
                .map_err(|_| TableProblem::NotUtf8)
        })
        .collect()
}

/// The cells of one data row, checked as the writer writes them.
///
/// The writer writes numbers and empty cells only, never a quote, so a row is
/// its line split at the commas; a quote or anything else in a cell is
/// refused by that cell's check.
struct RowCells<'a> {
    row: usize,
    cells: Vec<&'a [u8]>,
    columns: &'a [String],
}

impl<'a> RowCells<'a> {
    fn new(
        line: &'a [u8],
        row: usize,
        columns: &'a [String],
    ) -> Result<Self, (TablePlace, TableProblem)> {
        let cells: Vec<&[u8]> = line.split(|&b| b == b',').collect();
        if cells.len() != columns.len() {
            return Err((
                TablePlace::Row { row },
                TableProblem::Fields {
                    got: cells.len(),
                    want: columns.len(),
                },
            ));
        }
        Ok(Self {
            row,
            cells,
            columns,
        })
    }

    fn fail(&self, i: usize, problem: TableProblem) -> (TablePlace, TableProblem) {
        let at = TablePlace::Cell {
            row: self.row,
            column: self.columns[i].clone(),
        };
        (at, problem)
    }

    fn text(&self, i: usize) -> Result<&'a str, (TablePlace, TableProblem)> {
        std::str::from_utf8(self.cells[i]).map_err(|_| self.fail(i, TableProblem::NotUtf8))
    }

    /// A finite number, or `None` for an empty cell (not measured).
    fn opt_num(&self, i: usize) -> Result<Option<f64>, (TablePlace, TableProblem)> {
        let s = self.text(i)?;
        if s.is_empty() {
            return Ok(None);
        }
        let v: f64 = s
            .parse()
            .map_err(|_| self.fail(i, TableProblem::NotANumber(s.to_owned())))?;
        // Rust reads `NaN`, `inf` and `1e400` as numbers; the writer writes none of them.
        if !v.is_finite() {
            return Err(self.fail(i, TableProblem::NotFinite(s.to_owned())));
        }
        Ok(Some(v))
    }

    fn num(&self, i: usize) -> Result<f64, (TablePlace, TableProblem)> {
        self.opt_num(i)?
            .ok_or_else(|| self.fail(i, TableProblem::Missing))
    }

    /// A whole number from 0 to `max` (the column's type: a larger count must
    /// not wrap), or `None` for an empty cell (not measured).
    fn opt_whole(&self, i: usize, max: u64) -> Result<Option<u64>, (TablePlace, TableProblem)> {
        let s = self.text(i)?;
        if s.is_empty() {
            return Ok(None);
        }
        match s.parse::<u64>() {
            Ok(v) if v <= max => Ok(Some(v)),
            _ => Err(self.fail(
                i,
                TableProblem::NotAWholeNumber {
                    text: s.to_owned(),
                    max,
                },
            )),
        }
    }

    fn whole(&self, i: usize, max: u64) -> Result<u64, (TablePlace, TableProblem)> {
        self.opt_whole(i, max)?
            .ok_or_else(|| self.fail(i, TableProblem::Missing))
    }

    fn count(&self, i: usize) -> Result<u32, (TablePlace, TableProblem)> {
        // Within u32::MAX, so the cast is exact.
        Ok(self.whole(i, u32::MAX.into())? as u32)
    }

    /// The row, for a table of `np` parameters and `nm` meshes.
    fn parse(&self, np: usize, nm: usize) -> Result<SweepRow, (TablePlace, TableProblem)> {
        // Within usize::MAX, so the cast is exact.
        let point = self.whole(0, usize::MAX as u64)? as usize;
        let values = (0..np)
            .map(|i| self.num(1 + i))
            .collect::<Result<Vec<_>, _>>()?;
        let mut per_mesh = Vec::with_capacity(nm);
        for m in 0..nm {
            let c = 1 + np + 3 * m;
            per_mesh.push((
                self.count(c)?,
                self.count(c + 1)?,
                self.opt_whole(c + 2, u64::MAX)?,
            ));
        }
        let c = 1 + np + 3 * nm;
        Ok(SweepRow {
            point,
            values,
            metrics: Metrics {
                per_mesh,
                events: self.count(c)?,
                max_impact_velocity_m_s: self.num(c + 1)?,
                max_severity_j: self.num(c + 2)?,
                shuffle_p2p_rad_s: self.opt_num(c + 3)?,
                max_jerk_m_s3: self.opt_num(c + 4)?,
            },
        })
    }
}

/// Reads a sweep directory (`sweep.json` and `sweep.csv`) back.
///
/// Whatever the writer cannot have written is an error naming the file and,
/// in `sweep.csv`, the row and column ([`CalibrateError::Table`]); in
/// `sweep.json`, serde_json's line and column. A last line without its line
/// end is an error too, not a shorter row: the writer ends every row with
/// one, and a row cut short (a sweep killed while writing, a copy cut short)
/// may still parse, with the last digits of a number or an empty cell lost.
/// A file cut at a line end is a table of fewer rows; which points are
/// missing is [`merge`]'s question, which knows the grid.
pub fn read_table(dir: &Path) -> Result<SweepTable, CalibrateError> {
    let path = dir.join("sweep.json");
    // From bytes, not a String: serde_json then gives a byte that is not UTF-8
    // its line and column, which `read_to_string`'s error does not.
    let bytes = std::fs::read(&path).map_err(io_err(&path))?;
    let manifest: Manifest = serde_json::from_slice(&bytes).map_err(|e| CalibrateError::Parse {
        path: path.clone(),
        reason: e.to_string(),
    })?;
    let path = dir.join("sweep.csv");
    let file = std::fs::File::open(&path).map_err(io_err(&path))?;
    let mut input = std::io::BufReader::new(file);
    let bad = |(at, problem): (TablePlace, TableProblem)| CalibrateError::Table {
        path: path.clone(),
        at,
        problem,
    };
    let want = header(&manifest);
    let mut line = Vec::new();
    match read_line(&mut input, &mut line).map_err(io_err(&path))? {
        Line::Whole => {}
        Line::Cut => return Err(bad((TablePlace::Header, TableProblem::Truncated))),
        Line::End => return Err(bad((TablePlace::Header, TableProblem::Empty))),
    }
    let got = header_cells(&line).map_err(|p| bad((TablePlace::Header, p)))?;
    if got != want {
        return Err(bad((
            TablePlace::Header,
            TableProblem::Columns { got, want },
        )));
    }
    let np = manifest.grid.params.len();
    let nm = manifest.meshes.len();
    let mut rows = Vec::new();
    loop {
        let row = rows.len() + 1;
        match read_line(&mut input, &mut line).map_err(io_err(&path))? {
            Line::Whole => {}
            Line::Cut => return Err(bad((TablePlace::Row { row }, TableProblem::Truncated))),
            Line::End => break,
        }
        let r = RowCells::new(&line, row, &want).and_then(|c| c.parse(np, nm));
        rows.push(r.map_err(bad)?);
    }
    Ok(SweepTable { manifest, rows })
}

/// Joins shard directories into one table of the whole grid.
///
/// The parts must come from the same config, overrides, grid, meshes and
/// manoeuvre, and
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
            ("--manoeuvre", a.manoeuvre != b.manoeuvre),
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
