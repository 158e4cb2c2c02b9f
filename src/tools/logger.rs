//! `driveline log`: subscribes to an instance's telemetry and writes every
//! sample to ASAM MDF 4 and/or CSV files, until told to stop.
//!
//! Channel names come from the node: the first status sample (the service
//! keeps the newest for late subscribers, and the node publishes one with its
//! very first frame) carries the names of its coordinates, shafts and meshes,
//! and the files are created then. Frames that arrive before it are held.
//!
//! Groups (MF4 channel groups; CSV files `<stem>.csv`, `<stem>.steps.csv`,
//! `<stem>.clunk.csv`, `<stem>.status.csv`):
//! - `frames`: master `sim_time` (s); `frame_index`, `theta_<coordinate>` (rad),
//!   `omega_<coordinate>` (rad/s), `twist_<shaft>` (rad), `x_rel_<mesh>` (m),
//!   `v_rel_<mesh>` (m/s), `contact_<mesh>` (0 gap, 1 drive, 2 coast);
//!   per clutch slot (the clutch elements, then `gear` and `oncoming_gear`
//!   with a gearbox) `clutch_slip_<clutch>` (rad/s), `clutch_torque_<clutch>`
//!   and `clutch_capacity_<clutch>` (N·m), `clutch_state_<clutch>` (0 stuck,
//!   1 slipping forward, 2 slipping backward, 255 no clutch in the slot);
//!   with a torque converter `converter_speed_ratio`, `converter_pump_torque`
//!   and `converter_turbine_torque` (N·m); with a gearbox `gear`,
//!   `requested_gear` and `shift_phase` (0 none, 1 waiting, 2 torque phase,
//!   3 inertia phase); torques (N·m), `throttle` (%), `wake_latency` and
//!   `compute` (µs), `catch_up_remaining`, `node_state`, `fault`;
//! - `steps` (with `--steps`): master `t` (s); `frame_index`, `step_index`,
//!   `omega_<coordinate>`, `x_rel_<mesh>`, `contact_<mesh>`, `engine_torque`;
//! - `clunk`: master `t` (s) (first impact); the fields of `events.csv`;
//! - `status`: master `sim_time` (s); the node's counters and timing.
//!
//! Lost samples (gaps in the frame index, or in the clunk event index) are
//! reported as they are seen and counted in the summary; a node restart (the
//! frame index going back) is reported and logging goes on in the same files.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::logfile::columns::{
    ChannelKind as K, ChannelSpec as Ch, GroupId, GroupSpec, Value as V,
};
use crate::logfile::csv::CsvLog;
use crate::logfile::mf4::Mf4Writer;
use crate::telemetry::ipc::IpcError;
use crate::telemetry::payload::{
    ClunkSample, FrameSample, StatusSample, StepBlock, MAX_CLUTCHES, MAX_COORDS, MAX_MESHES,
    MAX_SHAFTS,
};
use crate::telemetry::subscriber::{Received, Streams, SubscriberCounts, TelemetrySubscriber};

/// Errors of a logger.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// iceoryx2 refused.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// An output path has an extension the logger does not write.
    #[error("`{0}`: the output must end in .mf4 or .csv")]
    Format(PathBuf),
    /// No output was given.
    #[error("give at least one --out FILE (.mf4 or .csv)")]
    NoOutput,
    /// An MF4 file could not be created.
    #[error("cannot create {path}: {source}")]
    Mf4Create {
        /// The file.
        path: PathBuf,
        /// Why.
        source: crate::logfile::mf4::CreateError,
    },
    /// A CSV file could not be created.
    #[error("cannot create CSV files for {path}: {source}")]
    CsvCreate {
        /// The stem.
        path: PathBuf,
        /// Why.
        source: crate::logfile::csv::CreateError,
    },
    /// Writing failed.
    #[error("writing {path}: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// What to log where.
#[derive(Debug, Clone)]
pub struct LogOptions {
    /// Instance whose services to follow.
    pub instance: String,
    /// Output files: `.mf4` and/or `.csv` (one of each at most).
    pub out: Vec<PathBuf>,
    /// Also log every internal step.
    pub steps: bool,
    /// Stop after this long (`None`: until `stop`).
    pub duration: Option<Duration>,
}

/// What a logger notices while it runs (for the caller to show).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogNotice {
    /// Frames lost (a gap in the frame index).
    LostFrames(u64),
    /// Step blocks lost.
    LostSteps(u64),
    /// Clunk events lost.
    LostClunk(u64),
    /// The node restarted (its frame index went back); logging goes on.
    Restarted,
}

impl std::fmt::Display for LogNotice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::LostFrames(n) => write!(f, "lost {n} frames (gap in the frame index)"),
            Self::LostSteps(n) => write!(f, "lost {n} step blocks"),
            Self::LostClunk(n) => write!(f, "lost {n} clunk events"),
            Self::Restarted => write!(f, "the node restarted (frame index went back); logging on"),
        }
    }
}

/// What a logger wrote.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct LogSummary {
    /// Rows written per group (frames, steps, clunk, status).
    pub rows: [u64; 4],
    /// What the subscriber counted (received, lost, restarts per stream).
    pub counts: SubscriberCounts,
    /// Files written.
    pub files: Vec<PathBuf>,
    /// Frames received before the first status, then written.
    pub held_frames: u64,
    /// The node's last status sample, as `driveline status --json` prints
    /// it: a node that stopped cleanly sends one with its final counters.
    pub last_status: Option<serde_json::Value>,
}

const G_FRAMES: GroupId = GroupId(0);
const G_STATUS: GroupId = GroupId(1);
const G_CLUNK: GroupId = GroupId(2);
const G_STEPS: GroupId = GroupId(3);

/// What the frames of a node carry, as its status says: the entries in use
/// of each array, and whether the converter and gear channels exist. Both
/// [`groups`] and [`frame_row`] follow it, so a row always fits its group.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct FrameLayout {
    nc: usize,
    ns: usize,
    nm: usize,
    nk: usize,
    converter: bool,
    gearbox: bool,
}

impl FrameLayout {
    fn of(status: &StatusSample) -> Self {
        Self {
            nc: usize::from(status.n_coords).min(MAX_COORDS),
            ns: usize::from(status.n_shafts).min(MAX_SHAFTS),
            nm: usize::from(status.n_meshes).min(MAX_MESHES),
            nk: usize::from(status.n_clutches).min(MAX_CLUTCHES),
            converter: status.has_converter(),
            gearbox: status.has_gearbox(),
        }
    }
}

/// The comment of the `clutch_state_<clutch>` channels.
const CLUTCH_STATE_CODES: &str =
    "0 stuck, 1 slipping forward, 2 slipping backward, 255 no clutch in the slot";
/// The comment of the `shift_phase` channel.
const SHIFT_PHASE_CODES: &str = "0 none, 1 waiting, 2 torque phase, 3 inertia phase";

/// The groups for a node described by its status sample.
pub fn groups(status: &StatusSample, steps: bool) -> Vec<GroupSpec> {
    let layout = FrameLayout::of(status);
    let coords = status.coordinates();
    let shafts = status.shafts();
    let meshes = status.meshes();
    let clutches = status.clutches();
    let contact = "0 gap (in the lash), 1 drive flank, 2 coast flank";
    let mut frames = vec![Ch::new("frame_index", "", K::U64)];
    frames.extend(
        coords
            .iter()
            .map(|c| Ch::new(format!("theta_{c}"), "rad", K::F64)),
    );
    frames.extend(
        coords
            .iter()
            .map(|c| Ch::new(format!("omega_{c}"), "rad/s", K::F64)),
    );
    frames.extend(
        shafts
            .iter()
            .map(|s| Ch::new(format!("twist_{s}"), "rad", K::F64)),
    );
    frames.extend(
        meshes
            .iter()
            .map(|m| Ch::new(format!("x_rel_{m}"), "m", K::F64)),
    );
    frames.extend(
        meshes
            .iter()
            .map(|m| Ch::new(format!("v_rel_{m}"), "m/s", K::F64)),
    );
    frames.extend(
        meshes
            .iter()
            .map(|m| Ch::new(format!("contact_{m}"), "", K::U8).with_comment(contact)),
    );
    for (prefix, unit, kind) in [
        ("clutch_slip", "rad/s", K::F64),
        ("clutch_torque", "N*m", K::F64),
        ("clutch_capacity", "N*m", K::F64),
        ("clutch_state", "", K::U8),
    ] {
        frames.extend(clutches.iter().map(|c| {
            let ch = Ch::new(format!("{prefix}_{c}"), unit, kind);
            if kind == K::U8 {
                ch.with_comment(CLUTCH_STATE_CODES)
            } else {
                ch
            }
        }));
    }
    if layout.converter {
        frames.extend([
            Ch::new("converter_speed_ratio", "", K::F64)
                .with_comment("turbine speed over pump speed"),
            Ch::new("converter_pump_torque", "N*m", K::F64)
                .with_comment("on the pump, negative while it drives"),
            Ch::new("converter_turbine_torque", "N*m", K::F64),
        ]);
    }
    if layout.gearbox {
        frames.extend([
            Ch::new("gear", "", K::U8)
                .with_comment("gear engaged (the off-going one during a shift)"),
            Ch::new("requested_gear", "", K::U8)
                .with_comment("gear requested (the on-coming one during a shift)"),
            Ch::new("shift_phase", "", K::U8).with_comment(SHIFT_PHASE_CODES),
        ]);
    }
    frames.extend([
        Ch::new("engine_torque", "N*m", K::F64),
        Ch::new("mean_torque", "N*m", K::F64),
        Ch::new("throttle", "%", K::F64),
        Ch::new("wake_latency", "us", K::F64),
        Ch::new("compute", "us", K::F64),
        Ch::new("catch_up_remaining", "", K::U32),
        Ch::new("node_state", "", K::U8)
            .with_comment("0 starting, 1 running, 2 command timeout, 3 fault"),
        Ch::new("fault", "", K::U8).with_comment("0 none, 1 non-finite state"),
    ]);
    let mut frames = GroupSpec::new("frames", frames);
    frames.master = Ch::new("sim_time", "s", K::F64);

    let status_channels = vec![
        Ch::new("frame_index", "", K::U64),
        Ch::new("uptime", "s", K::F64),
        Ch::new("wake_latency_max", "us", K::F64),
        Ch::new("compute_max", "us", K::F64),
        Ch::new("overruns", "", K::U64),
        Ch::new("skipped_frames", "", K::U64),
        Ch::new("outbox_dropped", "", K::U64),
        Ch::new("telemetry_dropped", "", K::U64),
        Ch::new("commands_accepted", "", K::U64),
        Ch::new("commands_rejected", "", K::U64),
        Ch::new("ignored_unknown_id", "", K::U64),
        Ch::new("command_timeouts", "", K::U64),
        Ch::new("clunk_events", "", K::U64),
        Ch::new("frames_sent", "", K::U64),
        Ch::new("bus_rx_frames", "", K::U64),
        Ch::new("bus_tx_frames", "", K::U64),
        Ch::new("bus_tx_queue_full", "", K::U64),
        Ch::new("bus_tx_errors", "", K::U64),
        Ch::new("bus_interface_down", "", K::U64),
        Ch::new("bus_rx_dropped", "", K::U64),
        Ch::new("node_state", "", K::U8),
        Ch::new("fault", "", K::U8),
    ];
    let mut status_g = GroupSpec::new("status", status_channels);
    status_g.master = Ch::new("sim_time", "s", K::F64);

    let mesh_list = meshes
        .iter()
        .enumerate()
        .map(|(i, m)| format!("{i} {m}"))
        .collect::<Vec<_>>()
        .join(", ");
    let mut clunk = GroupSpec::new(
        "clunk",
        vec![
            Ch::new("index", "", K::U32),
            Ch::new("frame_index", "", K::U64),
            Ch::new("mesh", "", K::U8).with_comment(mesh_list),
            Ch::new("flank", "", K::U8).with_comment("1 drive, 2 coast"),
            Ch::new("sided", "", K::U8).with_comment("1 single, 2 double"),
            Ch::new("impact_velocity", "m/s", K::F64),
            Ch::new("severity", "J", K::F64),
            Ch::new("rebounds", "", K::U32),
            Ch::new("last_impact_t", "s", K::F64),
            Ch::new("manoeuvre", "", K::U8).with_comment("0 steady, 1 tip-in, 2 tip-out, 3 shift"),
        ],
    );
    clunk.master = Ch::new("t", "s", K::F64);

    let mut out = vec![frames, status_g, clunk];
    if steps {
        let mut ch = vec![
            Ch::new("frame_index", "", K::U64),
            Ch::new("step_index", "", K::U64),
        ];
        ch.extend(
            coords
                .iter()
                .map(|c| Ch::new(format!("omega_{c}"), "rad/s", K::F64)),
        );
        ch.extend(
            meshes
                .iter()
                .map(|m| Ch::new(format!("x_rel_{m}"), "m", K::F64)),
        );
        ch.extend(
            meshes
                .iter()
                .map(|m| Ch::new(format!("contact_{m}"), "", K::U8).with_comment(contact)),
        );
        ch.push(Ch::new("engine_torque", "N*m", K::F64));
        let mut g = GroupSpec::new("steps", ch);
        g.master = Ch::new("t", "s", K::F64);
        out.push(g);
    }
    out
}

fn frame_row(f: &FrameSample, l: &FrameLayout, row: &mut Vec<V>) {
    let (nc, ns, nm, nk) = (l.nc, l.ns, l.nm, l.nk);
    row.clear();
    row.push(V::U64(f.frame_index));
    row.extend(f.theta_rad[..nc].iter().map(|&v| V::F64(v)));
    row.extend(f.omega_rad_s[..nc].iter().map(|&v| V::F64(v)));
    row.extend(f.shaft_twist_rad[..ns].iter().map(|&v| V::F64(v)));
    row.extend(f.mesh_x_rel_m[..nm].iter().map(|&v| V::F64(v)));
    row.extend(f.mesh_v_rel_m_s[..nm].iter().map(|&v| V::F64(v)));
    row.extend(f.mesh_contact[..nm].iter().map(|&v| V::U8(v)));
    row.extend(f.clutch_slip_rad_s[..nk].iter().map(|&v| V::F64(v)));
    row.extend(f.clutch_torque_nm[..nk].iter().map(|&v| V::F64(v)));
    row.extend(f.clutch_capacity_nm[..nk].iter().map(|&v| V::F64(v)));
    row.extend(f.clutch_state[..nk].iter().map(|&v| V::U8(v)));
    if l.converter {
        row.extend([
            V::F64(f.converter_speed_ratio),
            V::F64(f.converter_pump_nm),
            V::F64(f.converter_turbine_nm),
        ]);
    }
    if l.gearbox {
        row.extend([V::U8(f.gear), V::U8(f.requested_gear), V::U8(f.shift_phase)]);
    }
    row.extend([
        V::F64(f.engine_torque_nm),
        V::F64(f.mean_torque_nm),
        V::F64(f.throttle_pct),
        V::F64(f.wake_latency_us),
        V::F64(f.compute_us),
        V::U32(f.catch_up_remaining),
        V::U8(f.node_state),
        V::U8(f.fault),
    ]);
}

fn status_row(s: &StatusSample, row: &mut Vec<V>) {
    row.clear();
    row.extend([
        V::U64(s.frame_index),
        V::F64(s.uptime_s),
        V::F64(s.wake_latency_max_us),
        V::F64(s.compute_max_us),
        V::U64(s.overruns),
        V::U64(s.skipped_frames),
        V::U64(s.outbox_dropped),
        V::U64(s.telemetry_dropped),
        V::U64(s.commands_accepted),
        V::U64(s.commands_rejected),
        V::U64(s.ignored_unknown_id),
        V::U64(s.command_timeouts),
        V::U64(s.clunk_events),
        V::U64(s.frames_sent),
        V::U64(s.bus_rx_frames),
        V::U64(s.bus_tx_frames),
        V::U64(s.bus_tx_queue_full),
        V::U64(s.bus_tx_errors),
        V::U64(s.bus_interface_down),
        V::U64(s.bus_rx_dropped),
        V::U8(s.node_state),
        V::U8(s.fault),
    ]);
}

fn clunk_row(c: &ClunkSample, row: &mut Vec<V>) {
    row.clear();
    row.extend([
        V::U32(c.index),
        V::U64(c.frame_index),
        V::U8(c.mesh),
        V::U8(c.flank),
        V::U8(c.sided),
        V::F64(c.impact_velocity_m_s),
        V::F64(c.severity_j),
        V::U32(c.rebounds),
        V::F64(c.last_impact_t_s),
        V::U8(c.manoeuvre),
    ]);
}

/// The open files of a log.
struct Writers {
    mf4: Option<(PathBuf, Mf4Writer)>,
    csv: Option<(PathBuf, CsvLog)>,
    layout: FrameLayout,
    row: Vec<V>,
    rows: [u64; 4],
}

impl Writers {
    fn create(opts: &LogOptions, status: &StatusSample) -> Result<Self, LogError> {
        let groups = groups(status, opts.steps);
        let (mut mf4, mut csv) = (None, None);
        for path in &opts.out {
            match path.extension().and_then(|e| e.to_str()) {
                Some("mf4") | Some("MF4") => {
                    let w =
                        Mf4Writer::create(path, &groups).map_err(|source| LogError::Mf4Create {
                            path: path.clone(),
                            source,
                        })?;
                    mf4 = Some((path.clone(), w));
                }
                Some("csv") => {
                    let stem = path.with_extension("");
                    let w =
                        CsvLog::create(&stem, &groups).map_err(|source| LogError::CsvCreate {
                            path: path.clone(),
                            source,
                        })?;
                    csv = Some((path.clone(), w));
                }
                _ => return Err(LogError::Format(path.clone())),
            }
        }
        Ok(Self {
            mf4,
            csv,
            layout: FrameLayout::of(status),
            row: Vec::with_capacity(160),
            rows: [0; 4],
        })
    }

    fn append(&mut self, g: GroupId, master: f64) -> Result<(), LogError> {
        if let Some((path, w)) = &mut self.mf4 {
            w.append(g, master, &self.row)
                .map_err(|e| LogError::Write {
                    path: path.clone(),
                    reason: e.to_string(),
                })?;
        }
        if let Some((path, w)) = &mut self.csv {
            w.append(g, master, &self.row)
                .map_err(|e| LogError::Write {
                    path: path.clone(),
                    reason: e.to_string(),
                })?;
        }
        self.rows[g.0] += 1;
        Ok(())
    }

    fn frame(&mut self, f: &FrameSample) -> Result<(), LogError> {
        frame_row(f, &self.layout, &mut self.row);
        self.append(G_FRAMES, f.sim_time_s)
    }

    fn status(&mut self, s: &StatusSample) -> Result<(), LogError> {
        status_row(s, &mut self.row);
        self.append(G_STATUS, s.sim_time_s)
    }

    fn clunk(&mut self, c: &ClunkSample) -> Result<(), LogError> {
        clunk_row(c, &mut self.row);
        self.append(G_CLUNK, c.t_s)
    }

    fn steps(&mut self, b: &StepBlock) -> Result<(), LogError> {
        let n = (b.n_steps as usize).min(b.rows.len());
        for (k, r) in b.rows[..n].iter().enumerate() {
            self.row.clear();
            self.row.push(V::U64(b.frame_index));
            self.row.push(V::U64(b.first_step_index + k as u64 + 1));
            self.row
                .extend(r.omega_rad_s[..self.layout.nc].iter().map(|&v| V::F64(v)));
            self.row
                .extend(r.mesh_x_rel_m[..self.layout.nm].iter().map(|&v| V::F64(v)));
            self.row
                .extend(r.mesh_contact[..self.layout.nm].iter().map(|&v| V::U8(v)));
            self.row.push(V::F64(r.engine_torque_nm));
            self.append(G_STEPS, r.t_s)?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), LogError> {
        if let Some((path, w)) = &mut self.mf4 {
            w.flush().map_err(|e| LogError::Write {
                path: path.clone(),
                reason: e.to_string(),
            })?;
        }
        if let Some((path, w)) = &mut self.csv {
            w.flush().map_err(|e| LogError::Write {
                path: path.clone(),
                reason: e.to_string(),
            })?;
        }
        Ok(())
    }

    fn finish(self) -> Result<Vec<PathBuf>, LogError> {
        let mut files = Vec::new();
        if let Some((path, w)) = self.mf4 {
            w.finish().map_err(|e| LogError::Write {
                path: path.clone(),
                reason: e.to_string(),
            })?;
            files.push(path);
        }
        if let Some((path, w)) = self.csv {
            let paths = crate::logfile::csv::csv_paths(&path.with_extension(""), w.groups());
            w.finish().map_err(|e| LogError::Write {
                path: path.clone(),
                reason: e.to_string(),
            })?;
            files.extend(paths);
        }
        Ok(files)
    }
}

/// `path` with `-<UTC time>` before its extension (`log.mf4` →
/// `log-20261213T101500Z.mf4`), so that every start of a logger service
/// writes new files instead of overwriting the last run's.
pub fn timestamped(path: &Path, unix_s: u64) -> PathBuf {
    let (days, secs) = (unix_s / 86_400, unix_s % 86_400);
    // Days since 1970-01-01 to a civil date (H. Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    let stamp = format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    );
    let stem = path
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    let name = match path.extension() {
        Some(e) => format!("{stem}-{stamp}.{}", e.to_string_lossy()),
        None => format!("{stem}-{stamp}"),
    };
    path.with_file_name(name)
}

fn check_outputs(out: &[PathBuf]) -> Result<(), LogError> {
    if out.is_empty() {
        return Err(LogError::NoOutput);
    }
    for p in out {
        match p.extension().and_then(|e| e.to_str()) {
            Some("mf4") | Some("MF4") | Some("csv") => {}
            _ => return Err(LogError::Format(p.clone())),
        }
    }
    Ok(())
}

/// Logs until `stop` is set (or the duration passes), then writes the rest
/// and closes the files; lost samples and restarts go to `notice` as they are seen.
pub fn run(
    opts: &LogOptions,
    stop: &AtomicBool,
    mut notice: impl FnMut(LogNotice),
) -> Result<LogSummary, LogError> {
    check_outputs(&opts.out)?;
    // The files are made when the node's first status arrives, maybe much
    // later: make their directories now, so a bad path fails at once.
    for path in &opts.out {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| LogError::Write {
                path: dir.to_path_buf(),
                reason: format!("cannot create the output directory: {e}"),
            })?;
        }
    }
    let mut sub = TelemetrySubscriber::create(
        &opts.instance,
        "log",
        Streams {
            steps: opts.steps,
            ..Streams::DEFAULT
        },
    )?;
    // Subscribed: from here on nothing the node publishes is missed. Under a
    // `Type=notify` unit (or a harness that starts the node only then) this
    // is what "started" means.
    let _ = sd_notify::notify(&[
        sd_notify::NotifyState::Ready,
        sd_notify::NotifyState::Status("subscribed"),
    ]);
    let start = Instant::now();
    let mut writers: Option<Writers> = None;
    // Samples received before the first status names the channels.
    let mut held: Vec<Held> = Vec::new();
    let mut held_frames = 0u64;
    let mut last_flush = Instant::now();
    let mut last_counts = sub.counts();
    let mut failure: Option<LogError> = None;
    let mut last_status: Option<StatusSample> = None;
    loop {
        let stopping =
            stop.load(Ordering::Acquire) || opts.duration.is_some_and(|d| start.elapsed() >= d);
        let n = sub.drain(|r| {
            if failure.is_some() {
                return;
            }
            if let Received::Status(s) = r {
                last_status = Some(*s);
            }
            if writers.is_none() {
                if let Received::Status(s) = r {
                    match Writers::create(opts, s) {
                        Ok(w) => writers = Some(w),
                        Err(e) => {
                            failure = Some(e);
                            return;
                        }
                    }
                    // Write what came before, in order.
                    let w = writers.as_mut().expect("just created");
                    for h in held.drain(..) {
                        let res = match &h {
                            Held::Frame(f) => w.frame(f),
                            Held::Clunk(c) => w.clunk(c),
                            Held::Steps(b) => w.steps(b),
                        };
                        if let Err(e) = res {
                            failure = Some(e);
                            return;
                        }
                    }
                }
            }
            let Some(w) = writers.as_mut() else {
                match r {
                    Received::Frame(f) => {
                        held_frames += 1;
                        held.push(Held::Frame(Box::new(*f)));
                    }
                    Received::Clunk(c) => held.push(Held::Clunk(*c)),
                    Received::Steps(b) => held.push(Held::Steps(Box::new(*b))),
                    Received::Status(_) => {}
                }
                return;
            };
            let res = match r {
                Received::Frame(f) => w.frame(f),
                Received::Steps(b) => w.steps(b),
                Received::Clunk(c) => w.clunk(c),
                Received::Status(s) => w.status(s),
            };
            if let Err(e) = res {
                failure = Some(e);
            }
        })?;
        if let Some(e) = failure.take() {
            return Err(e);
        }
        let counts = sub.counts();
        report_changes(&last_counts, &counts, &mut notice);
        last_counts = counts;
        if let Some(w) = writers.as_mut() {
            if last_flush.elapsed() >= Duration::from_secs(1) {
                w.flush()?;
                last_flush = Instant::now();
            }
        }
        if stopping && n == 0 {
            break;
        }
        if n == 0 {
            sub.wait(Duration::from_millis(5));
        }
    }
    let mut summary = LogSummary {
        counts: sub.counts(),
        held_frames,
        last_status: last_status.map(|s| super::status::to_json(&opts.instance, &s)),
        ..LogSummary::default()
    };
    if let Some(w) = writers {
        summary.rows = [w.rows[0], w.rows[3], w.rows[2], w.rows[1]];
        summary.files = w.finish()?;
    }
    Ok(summary)
}

enum Held {
    Frame(Box<FrameSample>),
    Clunk(ClunkSample),
    Steps(Box<StepBlock>),
}

/// What changed between two counts, as notices.
fn report_changes(
    before: &SubscriberCounts,
    now: &SubscriberCounts,
    notice: &mut impl FnMut(LogNotice),
) {
    let lost = now.frames.lost - before.frames.lost;
    if lost > 0 {
        notice(LogNotice::LostFrames(lost));
    }
    let lost = now.steps.lost - before.steps.lost;
    if lost > 0 {
        notice(LogNotice::LostSteps(lost));
    }
    let lost = now.clunk.lost - before.clunk.lost;
    if lost > 0 {
        notice(LogNotice::LostClunk(lost));
    }
    if now.frames.restarts > before.frames.restarts {
        notice(LogNotice::Restarted);
    }
}

/// One line per group for the end of a log.
pub fn describe(s: &LogSummary, files: &[PathBuf]) -> String {
    let c = &s.counts;
    let mut out = format!(
        "wrote {} frames, {} step rows, {} clunk events, {} status samples\n\
         received {} frames, lost {} (gaps in the frame index), node restarts {}; clunk events lost {}; step blocks lost {}\n",
        s.rows[0],
        s.rows[1],
        s.rows[2],
        s.rows[3],
        c.frames.received,
        c.frames.lost,
        c.frames.restarts,
        c.clunk.lost,
        c.steps.lost
    );
    for f in files {
        out.push_str(&format!("  {}\n", display(f)));
    }
    out
}

fn display(p: &Path) -> String {
    p.display().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::payload::{
        fixed_names, CLUTCH_NONE, CLUTCH_SLIP_FORWARD, CLUTCH_STUCK, GEAR_SLOT, ONCOMING_SLOT,
    };

    /// The status of a converter car with a lock-up clutch and a gearbox.
    fn converter_gearbox_status() -> StatusSample {
        StatusSample {
            n_coords: 2,
            n_shafts: 1,
            n_meshes: 1,
            n_clutches: 3,
            has_converter: 1,
            gear_count: 6,
            coord_names: fixed_names(["pump", "wheel"]),
            shaft_names: fixed_names(["halfshaft"]),
            mesh_names: fixed_names(["final_drive"]),
            clutch_names: fixed_names(["lockup", GEAR_SLOT, ONCOMING_SLOT]),
            ..StatusSample::ZERO
        }
    }

    /// A frame in the middle of a 2→3 shift, every new value distinct.
    fn shifting_frame() -> FrameSample {
        let mut f = FrameSample::ZERO;
        f.frame_index = 650;
        f.clutch_slip_rad_s[..3].copy_from_slice(&[0.0, -12.5, 3.25]);
        f.clutch_torque_nm[..3].copy_from_slice(&[180.0, 40.0, 140.0]);
        f.clutch_capacity_nm[..3].copy_from_slice(&[1000.0, 60.0, 150.0]);
        f.clutch_state[..3].copy_from_slice(&[CLUTCH_STUCK, 2, CLUTCH_SLIP_FORWARD]);
        // A value beyond the slots in use must not be logged.
        f.clutch_state[3] = CLUTCH_NONE;
        f.n_clutches = 3;
        f.converter_speed_ratio = 0.999;
        f.converter_pump_nm = -0.5;
        f.converter_turbine_nm = 0.75;
        f.gear = 2;
        f.requested_gear = 3;
        f.shift_phase = 3;
        f
    }

    fn frames_group(status: &StatusSample) -> GroupSpec {
        groups(status, false).remove(0)
    }

    #[test]
    fn clutch_converter_and_gear_channels_hold_the_frames_values() {
        let status = converter_gearbox_status();
        let g = frames_group(&status);
        let mut row = Vec::new();
        frame_row(&shifting_frame(), &FrameLayout::of(&status), &mut row);
        assert_eq!(row.len(), g.channels.len());
        for (c, v) in g.channels.iter().zip(&row) {
            assert_eq!(c.kind, v.kind(), "{}", c.name);
        }
        let value = |name: &str| {
            let i = g.channels.iter().position(|c| c.name == name);
            let i = i.unwrap_or_else(|| panic!("no channel {name}"));
            (row[i], g.channels[i].unit.as_str())
        };
        for (name, want, unit) in [
            ("clutch_slip_lockup", V::F64(0.0), "rad/s"),
            ("clutch_slip_gear", V::F64(-12.5), "rad/s"),
            ("clutch_slip_oncoming_gear", V::F64(3.25), "rad/s"),
            ("clutch_torque_lockup", V::F64(180.0), "N*m"),
            ("clutch_torque_gear", V::F64(40.0), "N*m"),
            ("clutch_torque_oncoming_gear", V::F64(140.0), "N*m"),
            ("clutch_capacity_lockup", V::F64(1000.0), "N*m"),
            ("clutch_capacity_gear", V::F64(60.0), "N*m"),
            ("clutch_capacity_oncoming_gear", V::F64(150.0), "N*m"),
            ("clutch_state_lockup", V::U8(0), ""),
            ("clutch_state_gear", V::U8(2), ""),
            ("clutch_state_oncoming_gear", V::U8(1), ""),
            ("converter_speed_ratio", V::F64(0.999), ""),
            ("converter_pump_torque", V::F64(-0.5), "N*m"),
            ("converter_turbine_torque", V::F64(0.75), "N*m"),
            ("gear", V::U8(2), ""),
            ("requested_gear", V::U8(3), ""),
            ("shift_phase", V::U8(3), ""),
        ] {
            assert_eq!(value(name), (want, unit), "{name}");
        }
        let comment = |name: &str| {
            g.channels
                .iter()
                .find(|c| c.name == name)
                .and_then(|c| c.comment.clone())
        };
        assert_eq!(
            comment("clutch_state_gear").as_deref(),
            Some(CLUTCH_STATE_CODES)
        );
        assert_eq!(comment("shift_phase").as_deref(), Some(SHIFT_PHASE_CODES));
        // The channels the node had before are where they were relative to each other.
        assert_eq!(g.channels[0].name, "frame_index");
        assert_eq!(g.channels.last().map(|c| c.name.as_str()), Some("fault"));
    }

    #[test]
    fn a_model_without_clutches_converter_or_gearbox_has_none_of_their_channels() {
        let status = StatusSample {
            n_clutches: 0,
            has_converter: 0,
            gear_count: 0,
            clutch_names: [[0; 32]; MAX_CLUTCHES],
            ..converter_gearbox_status()
        };
        let g = frames_group(&status);
        let mut row = Vec::new();
        frame_row(&shifting_frame(), &FrameLayout::of(&status), &mut row);
        assert_eq!(row.len(), g.channels.len());
        for c in &g.channels {
            assert!(
                !c.name.starts_with("clutch_")
                    && !c.name.starts_with("converter_")
                    && !["gear", "requested_gear", "shift_phase"].contains(&c.name.as_str()),
                "{}",
                c.name
            );
        }
        // The converter alone: its three channels, no gear.
        let status = StatusSample {
            has_converter: 1,
            ..status
        };
        let g = frames_group(&status);
        frame_row(&shifting_frame(), &FrameLayout::of(&status), &mut row);
        assert_eq!(row.len(), g.channels.len());
        let names: Vec<&str> = g.channels.iter().map(|c| c.name.as_str()).collect();
        assert!(names.contains(&"converter_speed_ratio"), "{names:?}");
        assert!(!names.contains(&"gear"), "{names:?}");
    }

    #[test]
    fn timestamps_are_utc_civil_time() {
        // 2026-06-13 10:15:00 UTC, as `date -u -d @1781345700` says.
        let p = timestamped(Path::new("/var/log/rig.mf4"), 1_781_345_700);
        assert_eq!(p, Path::new("/var/log/rig-20260613T101500Z.mf4"));
        assert_eq!(
            timestamped(Path::new("a.csv"), 0),
            Path::new("a-19700101T000000Z.csv")
        );
        assert_eq!(
            timestamped(Path::new("b.mf4"), 951_782_400), // 2000-02-29 00:00:00
            Path::new("b-20000229T000000Z.mf4")
        );
    }
}
