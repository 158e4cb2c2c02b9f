//! The files of an offline run: `trace.csv`, `events.csv` and `summary.json`.

use std::path::Path;

use serde::Serialize;

use super::{ImpactCounts, SimResult, Trace};
use crate::plant::solver::SolverCounts;

/// Errors while writing run outputs.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// A file or directory could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: std::path::PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// CSV writing failed.
    #[error("{path}: {source}")]
    Csv {
        /// The path.
        path: std::path::PathBuf,
        /// Cause.
        source: csv::Error,
    },
    /// A plot could not be drawn.
    #[error("{path}: plotting failed: {message}")]
    Plot {
        /// The path.
        path: std::path::PathBuf,
        /// The plotting backend's message.
        message: String,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_owned(),
        source,
    }
}

fn csv_err(path: &Path) -> impl Fn(csv::Error) -> OutputError + '_ {
    move |source| OutputError::Csv {
        path: path.to_owned(),
        source,
    }
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Config name.
    pub name: String,
    /// Clunk events per mesh and kind.
    pub impacts: indexmap::IndexMap<String, ImpactCounts>,
    /// Raw contact re-entries per mesh.
    pub raw_impacts: indexmap::IndexMap<String, u64>,
    /// Number of clunk events.
    pub events: usize,
    /// Time of the first clunk event, s.
    pub first_impact_s: Option<f64>,
    /// Largest impact velocity, m/s.
    pub max_impact_velocity_m_s: f64,
    /// Largest severity, J.
    pub max_severity_j: f64,
    /// The scenario's manoeuvres with their events.
    pub manoeuvres: Vec<ManoeuvreSummary>,
    /// Lock-ups and break-aways per clutch (absent without clutches).
    #[serde(skip_serializing_if = "indexmap::IndexMap::is_empty")]
    pub clutches: indexmap::IndexMap<String, ClutchSummary>,
    /// Every shift (absent without a gearbox): gears, start, when the
    /// on-coming clutch engaged, and when it held (`null`: the run ended first).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub shifts: Vec<crate::plant::drivetrain::ShiftRecord>,
    /// Shuffle amplitude (peak-to-peak wind-up rate), rad/s.
    pub shuffle_peak_to_peak_rad_s: f64,
    /// Each mesh with a transmission error: its driven gear's speed at 1× and
    /// 2× the tooth-mesh order over the run, rpm (absent without one).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub mesh_orders: Vec<super::mesh_order::MeshOrderContent>,
    /// Simulated time, s.
    pub simulated_time_s: f64,
    /// Wall-clock time of the stepping loop, s.
    pub wall_time_s: f64,
    /// Simulated over wall-clock time.
    pub realtime_factor: f64,
    /// Scheme name.
    pub scheme: String,
    /// Step, s.
    pub step_s: f64,
    /// Solver work counts.
    pub solver: SolverCounts,
}

/// One clutch of `summary.json`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ClutchSummary {
    /// Slipping → stuck transitions.
    pub lock_ups: usize,
    /// Stuck → slipping transitions.
    pub break_aways: usize,
    /// Time of the last lock-up, s.
    pub last_lock_up_s: Option<f64>,
}

/// One manoeuvre of `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct ManoeuvreSummary {
    /// `steady`, `tip-in`, `tip-out` or `shift`.
    pub kind: String,
    /// Window start, s.
    pub start_s: f64,
    /// Window end, s.
    pub end_s: f64,
    /// Clunk events whose first impact falls in the window.
    pub events: usize,
    /// Their largest impact velocity, m/s (0 without events).
    pub max_impact_velocity_m_s: f64,
    /// Their largest severity, J (0 without events).
    pub max_severity_j: f64,
}

impl Summary {
    /// The summary of a run.
    pub fn new(r: &SimResult, scheme: &str, step_s: f64) -> Self {
        let per = r.impacts_per_mesh();
        Self {
            name: r.name.clone(),
            impacts: r.mesh_names.iter().cloned().zip(per).collect(),
            raw_impacts: r
                .mesh_names
                .iter()
                .cloned()
                .zip(r.raw_impacts.iter().copied())
                .collect(),
            events: r.events.len(),
            first_impact_s: r.first_impact_s(),
            max_impact_velocity_m_s: r.max_impact_velocity_m_s(),
            max_severity_j: r.max_severity_j(),
            manoeuvres: r
                .events_per_manoeuvre()
                .into_iter()
                .map(|(w, evs)| ManoeuvreSummary {
                    kind: w.manoeuvre.kind.name().to_owned(),
                    start_s: w.manoeuvre.start_s,
                    end_s: w.end_s,
                    events: evs.len(),
                    max_impact_velocity_m_s: evs
                        .iter()
                        .map(|e| e.impact_velocity_m_s)
                        .fold(0.0, f64::max),
                    max_severity_j: evs.iter().map(|e| e.severity_j).fold(0.0, f64::max),
                })
                .collect(),
            clutches: r
                .clutch_names
                .iter()
                .enumerate()
                .map(|(i, name)| {
                    let mut c = ClutchSummary::default();
                    for t in r.clutch_transitions.iter().filter(|t| t.clutch == i) {
                        if t.is_lock_up() {
                            c.lock_ups += 1;
                            c.last_lock_up_s = Some(t.t_s);
                        } else {
                            c.break_aways += 1;
                        }
                    }
                    (name.clone(), c)
                })
                .collect(),
            shifts: r.shifts.clone(),
            shuffle_peak_to_peak_rad_s: r.shuffle_peak_to_peak_rad_s,
            mesh_orders: r.mesh_orders.clone(),
            simulated_time_s: r.simulated_time_s,
            wall_time_s: r.wall_time_s,
            realtime_factor: r.realtime_factor(),
            scheme: scheme.to_owned(),
            step_s,
            solver: r.counts,
        }
    }
}

/// Writes `trace.csv`, `events.csv`, `clutch_events.csv` (with clutches) and
/// `summary.json` into `dir` (created if missing).
pub fn write_run(dir: &Path, r: &SimResult, scheme: &str, step_s: f64) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    if let Some(tr) = &r.trace {
        write_trace(&dir.join("trace.csv"), tr)?;
    }
    write_events(&dir.join("events.csv"), r)?;
    if !r.clutch_names.is_empty() {
        write_clutch_events(&dir.join("clutch_events.csv"), r)?;
    }
    let path = dir.join("summary.json");
    let json =
        serde_json::to_string_pretty(&Summary::new(r, scheme, step_s)).expect("summary serialises");
    std::fs::write(&path, json + "\n").map_err(io(&path))?;
    Ok(())
}

/// `t_s,engine_torque_nm,mean_torque_nm,theta_<c>_rad…,omega_<c>_rad_s…,xrel_<m>_m,contact_<m>…,`
/// then per clutch `slip_<k>_rad_s,torque_<k>_nm,state_<k>`, then with a converter
/// `sr_<c>,pump_torque_<c>_nm,turbine_torque_<c>_nm`, then with a gearbox
/// `gear,shift_phase`.
pub fn write_trace(path: &Path, tr: &Trace) -> Result<(), OutputError> {
    let mut w = csv::Writer::from_path(path).map_err(csv_err(path))?;
    let mut header = vec![
        "t_s".to_owned(),
        "engine_torque_nm".into(),
        "mean_torque_nm".into(),
    ];
    header.extend(tr.coordinates.iter().map(|c| format!("theta_{c}_rad")));
    header.extend(tr.coordinates.iter().map(|c| format!("omega_{c}_rad_s")));
    for m in &tr.meshes {
        header.push(format!("xrel_{m}_m"));
        header.push(format!("contact_{m}"));
    }
    for c in &tr.clutches {
        header.push(format!("slip_{c}_rad_s"));
        header.push(format!("torque_{c}_nm"));
        header.push(format!("state_{c}"));
    }
    let nc = tr.clutches.len();
    if let Some(c) = &tr.converter {
        header.push(format!("sr_{c}"));
        header.push(format!("pump_torque_{c}_nm"));
        header.push(format!("turbine_torque_{c}_nm"));
    }
    let gears = !tr.gear.is_empty();
    if gears {
        header.push("gear".into());
        header.push("shift_phase".into());
    }
    w.write_record(&header).map_err(csv_err(path))?;
    let (n, k) = (tr.coordinates.len(), tr.meshes.len());
    // Each field formatted into a reused buffer and written as it is: no
    // `String` per field. `ryu` prints the shortest string that round-trips
    // (as `Display` does, but in exponent form for tiny and huge values).
    let (mut fb, mut ib) = (ryu::Buffer::new(), itoa::Buffer::new());
    for row in 0..tr.len() {
        let mut put = |w: &mut csv::Writer<std::fs::File>, v: f64| w.write_field(fb.format(v));
        put(&mut w, tr.t_s[row]).map_err(csv_err(path))?;
        put(&mut w, tr.engine_torque_nm[row]).map_err(csv_err(path))?;
        put(&mut w, tr.mean_torque_nm[row]).map_err(csv_err(path))?;
        for &v in tr.theta_rad[row * n..(row + 1) * n]
            .iter()
            .chain(&tr.omega_rad_s[row * n..(row + 1) * n])
        {
            put(&mut w, v).map_err(csv_err(path))?;
        }
        for m in 0..k {
            put(&mut w, tr.x_rel_m[row * k + m]).map_err(csv_err(path))?;
            w.write_field(ib.format(tr.contact[row * k + m]))
                .map_err(csv_err(path))?;
        }
        for c in 0..nc {
            put(&mut w, tr.clutch_slip_rad_s[row * nc + c]).map_err(csv_err(path))?;
            put(&mut w, tr.clutch_torque_nm[row * nc + c]).map_err(csv_err(path))?;
            w.write_field(ib.format(tr.clutch_state[row * nc + c]))
                .map_err(csv_err(path))?;
        }
        if tr.converter.is_some() {
            put(&mut w, tr.converter_sr[row]).map_err(csv_err(path))?;
            put(&mut w, tr.converter_pump_nm[row]).map_err(csv_err(path))?;
            put(&mut w, tr.converter_turbine_nm[row]).map_err(csv_err(path))?;
        }
        if gears {
            w.write_field(ib.format(tr.gear[row]))
                .map_err(csv_err(path))?;
            w.write_field(ib.format(tr.shift_phase[row]))
                .map_err(csv_err(path))?;
        }
        w.write_record(None::<&[u8]>).map_err(csv_err(path))?;
    }
    w.flush().map_err(io(path))?;
    Ok(())
}

/// `t_s,mesh,flank,sided,impact_velocity_m_s,rebounds,severity,manoeuvre,manoeuvre_start_s`.
pub fn write_events(path: &Path, r: &SimResult) -> Result<(), OutputError> {
    let mut w = csv::Writer::from_path(path).map_err(csv_err(path))?;
    w.write_record([
        "t_s",
        "mesh",
        "flank",
        "sided",
        "impact_velocity_m_s",
        "rebounds",
        "severity",
        "manoeuvre",
        "manoeuvre_start_s",
    ])
    .map_err(csv_err(path))?;
    for ev in &r.events {
        w.write_record([
            format!("{}", ev.t_s),
            r.mesh_names[ev.mesh].clone(),
            ev.flank.name().to_owned(),
            ev.sided.name().to_owned(),
            format!("{}", ev.impact_velocity_m_s),
            ev.rebounds.to_string(),
            format!("{}", ev.severity_j),
            ev.manoeuvre.kind.name().to_owned(),
            format!("{}", ev.manoeuvre.start_s),
        ])
        .map_err(csv_err(path))?;
    }
    w.flush().map_err(io(path))?;
    Ok(())
}

/// `t_s,clutch,kind,from,to,torque_nm`: every lock-up and break-away.
pub fn write_clutch_events(path: &Path, r: &SimResult) -> Result<(), OutputError> {
    let mut w = csv::Writer::from_path(path).map_err(csv_err(path))?;
    w.write_record(["t_s", "clutch", "kind", "from", "to", "torque_nm"])
        .map_err(csv_err(path))?;
    for t in &r.clutch_transitions {
        w.write_record([
            format!("{}", t.t_s),
            r.clutch_names[t.clutch].clone(),
            t.kind().to_owned(),
            t.from.name().to_owned(),
            t.to.name().to_owned(),
            format!("{}", t.torque_nm),
        ])
        .map_err(csv_err(path))?;
    }
    w.flush().map_err(io(path))?;
    Ok(())
}
