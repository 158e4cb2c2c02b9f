//! Offline re-run of a recorded bench run: the same commands at the same frame
//! indices through the same [`NodeCore`], so the same clunk events and the same
//! frames come out, bit for bit.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use super::record::CommandLog;
use crate::can::map::CompiledMap;
use crate::can::{CanFrame, CanId};
use crate::config::RunConfig;
use crate::node::{NodeCore, NodeError, NodeSink};
use crate::plant::clunk::{ClunkEvent, ClunkNotice};

/// Errors of a replay.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The node could not be prepared.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// The record was made with other settings than this config's.
    #[error("the record was made with {field} = {recorded}, the config has {config}")]
    Mismatch {
        /// Which setting.
        field: &'static str,
        /// Value in the record.
        recorded: String,
        /// Value in the config.
        config: String,
    },
    /// A recorded command does not decode any more (a different DBC?).
    #[error("recorded command at frame {frame} is rejected now: {kind}")]
    Rejected {
        /// Frame index.
        frame: u64,
        /// Why.
        kind: crate::can::RejectKind,
    },
    /// The record has no `# end` trailer, so its length is unknown.
    #[error("the record has no `# end frames` trailer (the run did not stop cleanly); give the frame count")]
    NoLength,
}

/// What a replay produced.
#[derive(Debug, Clone, Default)]
pub struct ReplayOutput {
    /// Every frame sent, with the index of the frame in which it was sent.
    pub sent: Vec<(u64, CanFrame)>,
    /// Clunk events (closed, with rebounds).
    pub events: Vec<ClunkEvent>,
    /// Frames computed.
    pub frames: u64,
}

struct Collect<'a> {
    out: &'a mut ReplayOutput,
    frame: u64,
}

impl NodeSink for Collect<'_> {
    fn send(&mut self, frame: CanFrame) {
        self.out.sent.push((self.frame, frame));
    }
    fn clunk(&mut self, notice: ClunkNotice) {
        if let ClunkNotice::Closed(ev) = notice {
            self.out.events.push(ev);
        }
    }
}

/// Re-runs `log` with `cfg` (for `frames` frames, or the record's own length).
pub fn replay(
    cfg: &RunConfig,
    map: CompiledMap,
    log: &CommandLog,
    frames: Option<u64>,
) -> Result<ReplayOutput, ReplayError> {
    replay_observed(cfg, map, log, frames, |_, _| {})
}

/// [`replay`], calling `on_frame(k, core)` after every frame `k` (for a
/// per-frame trace to compare with the live run's telemetry).
pub fn replay_observed(
    cfg: &RunConfig,
    map: CompiledMap,
    log: &CommandLog,
    frames: Option<u64>,
    mut on_frame: impl FnMut(u64, &NodeCore),
) -> Result<ReplayOutput, ReplayError> {
    let h = &log.header;
    let checks: [(&'static str, String, String); 3] = [
        (
            "steps_per_frame",
            h.steps_per_frame.to_string(),
            cfg.node.steps_per_frame.to_string(),
        ),
        (
            "step_s",
            h.step_s.to_string(),
            cfg.solver.step_s.to_string(),
        ),
        (
            "scheme",
            h.scheme.clone(),
            cfg.solver.scheme.name().to_owned(),
        ),
    ];
    for (field, recorded, config) in checks {
        if recorded != config {
            return Err(ReplayError::Mismatch {
                field,
                recorded,
                config,
            });
        }
    }
    let total = frames.or(log.frames).ok_or(ReplayError::NoLength)?;
    let mut core = NodeCore::new(cfg, map)?;
    let mut out = ReplayOutput::default();
    let mut next = 0;
    let quiet: std::collections::BTreeSet<u64> = log.quiet.iter().copied().collect();
    // The catch-up of the wake-up that computed frame k first: the run of quiet frames from k.
    let extra_from = |k: u64| (k..).take_while(|q| quiet.contains(q)).count() as u64;
    for k in 0..total {
        let mut extra = None;
        while let Some(&(idx, frame)) = log.commands.get(next) {
            if idx != k {
                break;
            }
            let e = *extra.get_or_insert_with(|| extra_from(k));
            core.receive_recorded(&frame, e)
                .map_err(|kind| ReplayError::Rejected { frame: k, kind })?;
            next += 1;
        }
        let periodic = !quiet.contains(&k);
        let mut sink = Collect {
            out: &mut out,
            frame: k,
        };
        core.run_frame(periodic, &mut sink);
        on_frame(k, &core);
    }
    let mut sink = Collect {
        out: &mut out,
        frame: total,
    };
    core.finish(&mut sink);
    out.frames = total;
    Ok(out)
}

/// Compares a live run's sent frames with a replay's, `(time, frame)` each,
/// leaving out the messages in `wall_clock` (a status's overrun count and
/// compute time are wall-clock measurements no replay can reproduce;
/// [`CompiledMap::wall_clock_ids`]). Returns how many frames matched.
pub fn compare(
    live: &[(f64, CanFrame)],
    replayed: &[(f64, CanFrame)],
    wall_clock: &[CanId],
) -> Result<usize, String> {
    let keep = |v: &[(f64, CanFrame)]| -> Vec<(f64, CanFrame)> {
        v.iter()
            .copied()
            .filter(|(_, f)| !wall_clock.contains(&f.can_id()))
            .collect()
    };
    let (a, b) = (keep(live), keep(replayed));
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        if x.1 != y.1 || (x.0 - y.0).abs() > 1e-6 {
            return Err(format!(
                "frame {} differs: live ({:.6}) {} vs replay ({:.6}) {}",
                i + 1,
                x.0,
                x.1,
                y.0,
                y.1
            ));
        }
    }
    if a.len() != b.len() {
        return Err(format!(
            "live sent {} frames, the replay {}",
            a.len(),
            b.len()
        ));
    }
    Ok(a.len())
}

/// Errors of [`replay_record`].
#[derive(Debug, thiserror::Error)]
pub enum ReplayFilesError {
    /// The record (or the live run's `tx.log`) could not be read.
    #[error(transparent)]
    Record(#[from] super::record::RecordError),
    /// The config's signal map (or DBC) could not be compiled.
    #[error(transparent)]
    Map(#[from] crate::can::map::MapErrors),
    /// The replay itself failed.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// An output file could not be written.
    #[error("writing {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
}

/// The files a replay writes beside its report.
#[derive(Debug, Clone, Copy, Default)]
pub struct ReplayFiles<'a> {
    /// The replay's frames as a candump log.
    pub frames: Option<&'a Path>,
    /// A per-frame trace (frame index, time, every speed and mesh
    /// displacement) as CSV, to compare with the live run's telemetry log.
    pub trace: Option<&'a Path>,
}

/// What [`replay_record`] found.
#[derive(Debug, Clone)]
pub struct ReplayReport {
    /// The replay's frames and events.
    pub output: ReplayOutput,
    /// Commands in the record.
    pub commands: usize,
    /// The live run's `tx.log` beside the record, and how the replay compares
    /// with it ([`compare`]); `None` without one.
    pub live: Option<(PathBuf, Result<usize, String>)>,
    /// The sent messages left out of the comparison (they carry wall-clock
    /// timing or reject counts: [`CompiledMap::wall_clock_ids`]).
    pub not_compared: Vec<String>,
}

/// Re-runs the record at `log` (its directory or its `commands.log`) with
/// `cfg`, writes the [`ReplayFiles`] asked for, and compares the replay with
/// the live run's `tx.log` if the record has one.
pub fn replay_record(
    cfg: &RunConfig,
    log: &Path,
    files: ReplayFiles<'_>,
) -> Result<ReplayReport, ReplayFilesError> {
    let record = super::record::read_command_log(log)?;
    let map = CompiledMap::for_config(cfg)?.map;
    let wall_clock = map.wall_clock_ids();
    let not_compared = map
        .tx
        .iter()
        .filter(|m| wall_clock.contains(&m.id.can_id()))
        .map(|m| m.name.clone())
        .collect();
    let period_s = cfg.node.frame_period_s;
    let mut trace = match files.trace {
        Some(path) => Some(TraceWriter::create(path, cfg)?),
        None => None,
    };
    let output = replay_observed(cfg, map, &record, None, |k, core| {
        if let Some(t) = trace.as_mut() {
            t.row(k, core);
        }
    })?;
    if let Some(t) = trace {
        t.finish()?;
    }
    let at = |k: u64| (k + 1) as f64 * period_s;
    if let Some(path) = files.frames {
        let mut text = String::new();
        for (k, f) in &output.sent {
            text.push_str(&super::record::candump_log_line(at(*k), "replay", f));
            text.push('\n');
        }
        std::fs::write(path, text).map_err(|source| ReplayFilesError::Write {
            path: path.to_path_buf(),
            source,
        })?;
    }
    let tx = if log.is_dir() {
        log.join("tx.log")
    } else {
        log.with_file_name("tx.log")
    };
    let live = if tx.exists() {
        let live: Vec<(f64, CanFrame)> = super::record::read_candump_log(&tx)?
            .into_iter()
            .map(|(t, _, f)| (t, f))
            .collect();
        let replayed: Vec<(f64, CanFrame)> = output.sent.iter().map(|&(k, f)| (at(k), f)).collect();
        let cmp = compare(&live, &replayed, &wall_clock);
        Some((tx, cmp))
    } else {
        None
    };
    Ok(ReplayReport {
        output,
        commands: record.commands.len(),
        live,
        not_compared,
    })
}

/// The per-frame trace of [`ReplayFiles::trace`]: values written with `ryu`
/// into one reused line, the first write error kept for [`TraceWriter::finish`].
struct TraceWriter {
    path: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
    coordinates: usize,
    meshes: usize,
    line: String,
    error: Option<std::io::Error>,
}

impl TraceWriter {
    fn create(path: &Path, cfg: &RunConfig) -> Result<Self, ReplayFilesError> {
        let fail = |source| ReplayFilesError::Write {
            path: path.to_path_buf(),
            source,
        };
        let pt = &cfg.model.powertrain;
        let file = std::fs::File::create(path).map_err(fail)?;
        let mut out = std::io::BufWriter::new(file);
        let mut header = vec!["frame_index".to_owned(), "sim_time_s".to_owned()];
        header.extend(pt.coordinates.iter().map(|c| format!("omega_{}", c.name)));
        header.extend(pt.meshes.iter().map(|m| format!("x_rel_{}", m.name)));
        writeln!(out, "{}", header.join(",")).map_err(fail)?;
        Ok(Self {
            path: path.to_path_buf(),
            out,
            coordinates: pt.coordinates.len(),
            meshes: pt.meshes.len(),
            line: String::new(),
            error: None,
        })
    }

    fn row(&mut self, k: u64, core: &NodeCore) {
        if self.error.is_some() {
            return;
        }
        let st = core.stepper();
        self.line.clear();
        self.line.push_str(itoa::Buffer::new().format(k));
        let mut field = |v: f64| {
            self.line.push(',');
            self.line.push_str(ryu::Buffer::new().format(v));
        };
        field(st.time_s());
        for i in 0..self.coordinates {
            field(st.omega(i));
        }
        for m in 0..self.meshes {
            field(st.x_rel_m(m));
        }
        self.line.push('\n');
        if let Err(e) = self.out.write_all(self.line.as_bytes()) {
            self.error = Some(e);
        }
    }

    fn finish(mut self) -> Result<(), ReplayFilesError> {
        let result = match self.error.take() {
            Some(e) => Err(e),
            None => self.out.flush(),
        };
        result.map_err(|source| ReplayFilesError::Write {
            path: self.path,
            source,
        })
    }
}
