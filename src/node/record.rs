//! The record of a bench run, and reading it back for replay.
//!
//! A record directory holds two text files, written by a recorder thread from
//! a queue the loop fills without blocking:
//! - `commands.log`: a header, then every accepted command frame with the frame
//!   index at which it took effect: `<frame> <frame text>`, the frame in
//!   candump text (`100#9D00C800`; an extended id or a CAN FD frame in
//!   can-utils' forms, `18DAF110#…`, `123##1…`, see [`crate::can::frame`]); a trailer
//!   `# end frames <N>` says how many frames the run computed; `<frame> quiet`
//!   marks a frame computed in a catch-up burst without its periodic frames.
//!   This is what `driveline replay` re-runs.
//! - `tx.log`: every frame the node sent, in candump log format with the
//!   *simulated* time as the timestamp (`(0.010000) vcan0 210#…`), so a replay's
//!   output compares with it line for line, and candump tools can read it.
//!
//! Both formats only grew when frames did: a record written while frames were
//! classic-only reads unchanged (a test reads such a recorded run's files).

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::can::{CanFrame, CandumpLine};

/// Errors reading or writing a record.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// File I/O.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A line that is not what the format says.
    #[error("{path}:{line}: {reason}")]
    Malformed {
        /// File.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}

/// The header of `commands.log`: what a replay must match.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordHeader {
    /// Config name.
    pub config: String,
    /// Solver steps per frame.
    pub steps_per_frame: u32,
    /// Frame period, s.
    pub frame_period_s: f64,
    /// Solver step, s.
    pub step_s: f64,
    /// Scheme name.
    pub scheme: String,
}

impl RecordHeader {
    fn line(&self) -> String {
        format!(
            "# driveline-hil commands v1 config={} steps_per_frame={} frame_period_s={} step_s={} scheme={}",
            self.config, self.steps_per_frame, self.frame_period_s, self.step_s, self.scheme
        )
    }

    fn parse(text: &str) -> Option<Self> {
        let rest = text.strip_prefix("# driveline-hil commands v1 ")?;
        let mut h = RecordHeader {
            config: String::new(),
            steps_per_frame: 0,
            frame_period_s: 0.0,
            step_s: 0.0,
            scheme: String::new(),
        };
        for kv in rest.split_whitespace() {
            let (k, v) = kv.split_once('=')?;
            match k {
                "config" => h.config = v.to_owned(),
                "steps_per_frame" => h.steps_per_frame = v.parse().ok()?,
                "frame_period_s" => h.frame_period_s = v.parse().ok()?,
                "step_s" => h.step_s = v.parse().ok()?,
                "scheme" => h.scheme = v.to_owned(),
                _ => return None,
            }
        }
        (h.steps_per_frame > 0 && h.frame_period_s > 0.0).then_some(h)
    }
}

/// A recorded run's commands.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandLog {
    /// The header.
    pub header: RecordHeader,
    /// `(frame index, frame)`, frame indices non-decreasing.
    pub commands: Vec<(u64, CanFrame)>,
    /// Frames computed without their periodic frames, ascending.
    pub quiet: Vec<u64>,
    /// Frames the run computed (from the trailer), if it ended cleanly.
    pub frames: Option<u64>,
}

fn malformed(path: &Path, line: usize, reason: impl Into<String>) -> RecordError {
    RecordError::Malformed {
        path: path.to_owned(),
        line,
        reason: reason.into(),
    }
}

/// The file's text, or where it stops being UTF-8 (line and byte).
fn utf8_text(bytes: Vec<u8>, path: &Path) -> Result<String, RecordError> {
    String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let line = e.as_bytes()[..at].iter().filter(|&&b| b == b'\n').count() + 1;
        malformed(path, line, format!("not UTF-8 text at byte {at}: corrupt"))
    })
}

/// Both logs are written a whole line at a time, so a last line without its
/// end of line is the mark of a truncated file (a crash, a full disk, a
/// partial copy): its content cannot be trusted, and a trailer cut short
/// (`# end frames 1` of `10`) would even parse.
fn check_complete(text: &str, path: &Path) -> Result<(), RecordError> {
    if text.is_empty() || text.ends_with('\n') {
        return Ok(());
    }
    Err(malformed(
        path,
        text.lines().count(),
        format!(
            "truncated at byte {}: the last line has no end of line",
            text.len()
        ),
    ))
}

/// Parses a `commands.log` from text (`path` names it in errors).
pub fn parse_command_log(text: &str, path: &Path) -> Result<CommandLog, RecordError> {
    check_complete(text, path)?;
    let mut lines = text.lines().enumerate();
    let header = match lines.next() {
        Some((_, l)) => RecordHeader::parse(l)
            .ok_or_else(|| malformed(path, 1, "not a driveline-hil commands v1 header"))?,
        None => return Err(malformed(path, 1, "empty file: no header")),
    };
    let mut commands = Vec::new();
    let mut quiet: Vec<u64> = Vec::new();
    let mut frames = None;
    for (i, l) in lines {
        let n = i + 1;
        if frames.is_some() {
            return Err(malformed(path, n, "text after the `# end` trailer"));
        }
        if let Some(rest) = l.strip_prefix("# end frames ") {
            frames = Some(
                rest.trim()
                    .parse::<u64>()
                    .map_err(|e| malformed(path, n, format!("frame count: {e}")))?,
            );
            continue;
        }
        if l.starts_with('#') || l.trim().is_empty() {
            continue;
        }
        let (idx, frame) = l
            .split_once(' ')
            .ok_or_else(|| malformed(path, n, "expected `<frame> <id>#<data>`"))?;
        let idx: u64 = idx
            .parse()
            .map_err(|e| malformed(path, n, format!("frame index: {e}")))?;
        if frame.trim() == "quiet" {
            if quiet.last().is_some_and(|&q| idx <= q) {
                return Err(malformed(
                    path,
                    n,
                    format!("quiet frame {idx} not ascending"),
                ));
            }
            quiet.push(idx);
            continue;
        }
        let frame =
            CanFrame::parse_candump(frame.trim()).map_err(|e| malformed(path, n, e.to_string()))?;
        if commands.last().is_some_and(|&(last, _)| idx < last) {
            return Err(malformed(
                path,
                n,
                format!("frame index {idx} goes backwards"),
            ));
        }
        commands.push((idx, frame));
    }
    if let Some(total) = frames {
        if commands.last().is_some_and(|&(last, _)| last >= total) {
            return Err(malformed(
                path,
                text.lines().count(),
                "a command after the last frame",
            ));
        }
    }
    Ok(CommandLog {
        header,
        commands,
        quiet,
        frames,
    })
}

/// Reads `commands.log` from a record directory (or the file itself).
pub fn read_command_log(path: &Path) -> Result<CommandLog, RecordError> {
    let file = if path.is_dir() {
        path.join("commands.log")
    } else {
        path.to_owned()
    };
    let bytes = std::fs::read(&file).map_err(|source| RecordError::Io {
        path: file.clone(),
        source,
    })?;
    parse_command_log(&utf8_text(bytes, &file)?, &file)
}

/// Reads a candump log (`(time) iface id#data` per line) into `(time, iface, frame)`.
pub fn read_candump_log(path: &Path) -> Result<Vec<(f64, String, CanFrame)>, RecordError> {
    let bytes = std::fs::read(path).map_err(|source| RecordError::Io {
        path: path.to_owned(),
        source,
    })?;
    let text = utf8_text(bytes, path)?;
    check_complete(&text, path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() || line.starts_with('#') {
            continue;
        }
        let c = CandumpLine::parse(line).map_err(|e| malformed(path, i + 1, e.to_string()))?;
        out.push((
            c.timestamp_us as f64 * 1e-6,
            c.interface.to_owned(),
            c.frame,
        ));
    }
    Ok(out)
}

/// Command-to-response latencies of a recorded run, in frame periods: for each
/// command that changed the requested value, the worst case from its arrival
/// to the first frame with id `speed_id` computed with it in force.
///
/// A command that takes effect in frame `k` was read at the wake-up that
/// computes frame `k`, and arrived at worst just after the wake-up before it:
/// one period of waiting. A speed frame of frame `s ≥ k` leaves at the end
/// of wake-up `s`, `s − k` periods after the one that read the command (plus
/// that wake-up's compute time, which the executive's statistics give). So
/// the latency is `s − k + 1`: 1 when the command's own wake-up answers it.
/// `tx` is `tx.log` as read by [`read_candump_log`].
pub fn command_to_response_frames(
    log: &CommandLog,
    tx: &[(f64, String, CanFrame)],
    speed_id: u16,
    frame_period_s: f64,
) -> Vec<u64> {
    let speed_frames: Vec<u64> = tx
        .iter()
        .filter(|t| t.2.standard_id() == Some(speed_id))
        .map(|t| ((t.0 / frame_period_s).round() as u64).saturating_sub(1))
        .collect();
    let mut last: Option<&[u8]> = None;
    let mut out = Vec::new();
    for (k, f) in &log.commands {
        // The payload without the E2E header (CRC, counter): the requested value.
        let value = f.data().get(2..).unwrap_or(&[]);
        if last.is_some_and(|l| l != value) {
            if let Some(&sf) = speed_frames.iter().find(|&&sf| sf >= *k) {
                out.push(sf - k + 1);
            }
        }
        last = Some(value);
    }
    out.sort_unstable();
    out
}

/// Formats one candump log line with a simulated timestamp.
pub fn candump_log_line(time_s: f64, iface: &str, frame: &CanFrame) -> String {
    CandumpLine {
        timestamp_us: (time_s * 1e6).round() as u64,
        interface: iface,
        frame: *frame,
    }
    .to_string()
}

/// The writing side of a record directory (used off the real-time path).
#[derive(Debug)]
pub struct RecordWriter {
    dir: PathBuf,
    commands: std::io::BufWriter<std::fs::File>,
    tx: std::io::BufWriter<std::fs::File>,
    iface: String,
    frame_period_s: f64,
}

impl RecordWriter {
    /// Creates `dir` (and parents) and both files, writing the header.
    pub fn create(dir: &Path, header: &RecordHeader, iface: &str) -> Result<Self, RecordError> {
        let io = |path: &Path| {
            let path = path.to_owned();
            move |source| RecordError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let cpath = dir.join("commands.log");
        let tpath = dir.join("tx.log");
        let mut commands =
            std::io::BufWriter::new(std::fs::File::create(&cpath).map_err(io(&cpath))?);
        let tx = std::io::BufWriter::new(std::fs::File::create(&tpath).map_err(io(&tpath))?);
        writeln!(commands, "{}", header.line()).map_err(io(&cpath))?;
        Ok(Self {
            dir: dir.to_owned(),
            commands,
            tx,
            iface: iface.to_owned(),
            frame_period_s: header.frame_period_s,
        })
    }

    fn io_err(&self, name: &str) -> impl FnOnce(std::io::Error) -> RecordError {
        let path = self.dir.join(name);
        move |source| RecordError::Io { path, source }
    }

    /// Appends an accepted command.
    pub fn command(&mut self, frame_index: u64, frame: &CanFrame) -> Result<(), RecordError> {
        let e = self.io_err("commands.log");
        writeln!(self.commands, "{frame_index} {}", frame.candump().as_str()).map_err(e)
    }

    /// Marks a frame computed without its periodic frames.
    pub fn quiet(&mut self, frame_index: u64) -> Result<(), RecordError> {
        let e = self.io_err("commands.log");
        writeln!(self.commands, "{frame_index} quiet").map_err(e)
    }

    /// Appends a sent frame, stamped with the simulated end time of its frame.
    pub fn sent(&mut self, frame_index: u64, frame: &CanFrame) -> Result<(), RecordError> {
        let e = self.io_err("tx.log");
        let t = (frame_index + 1) as f64 * self.frame_period_s;
        writeln!(self.tx, "{}", candump_log_line(t, &self.iface, frame)).map_err(e)
    }

    /// Writes the trailer and flushes both files.
    pub fn finish(mut self, frames: u64) -> Result<(), RecordError> {
        let e = self.io_err("commands.log");
        writeln!(self.commands, "# end frames {frames}").map_err(e)?;
        let e = self.io_err("commands.log");
        self.commands.flush().map_err(e)?;
        let e = self.io_err("tx.log");
        self.tx.flush().map_err(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> RecordHeader {
        RecordHeader {
            config: "x".into(),
            steps_per_frame: 100,
            frame_period_s: 0.001,
            step_s: 1e-5,
            scheme: "trapezoidal".into(),
        }
    }

    #[test]
    fn command_to_response_counts_from_the_worst_case_arrival() {
        let f = |text: &str| text.parse::<CanFrame>().unwrap();
        let log = CommandLog {
            header: header(),
            // Value changes at frames 10 (answered by its own wake-up's speed
            // frame) and 13 (answered by the next cycle's, at frame 20); the
            // repeat at 30 is no change.
            commands: vec![
                (0, f("100#0000C800")),
                (10, f("100#1101C900")),
                (13, f("100#2202CA00")),
                (30, f("100#3303CA00")),
            ],
            quiet: vec![],
            frames: Some(40),
        };
        // tx.log stamps a frame at its end: frame k at (k + 1) periods.
        let tx: Vec<_> = [0u64, 10, 20, 30]
            .iter()
            .map(|&k| ((k + 1) as f64 * 1e-3, "x".to_owned(), f("210#00")))
            .chain([(0.0115, "x".to_owned(), f("230#00"))])
            .collect();
        assert_eq!(
            command_to_response_frames(&log, &tx, 0x210, 1e-3),
            vec![1, 8]
        );
    }

    #[test]
    fn command_log_round_trips_and_reports_positions() {
        let p = Path::new("commands.log");
        let text = format!(
            "{}\n3 100#AB01C800\n4 quiet\n7 100#CD02C800\n# end frames 10\n",
            header().line()
        );
        let log = parse_command_log(&text, p).unwrap();
        assert_eq!(log.header, header());
        assert_eq!(log.commands.len(), 2);
        assert_eq!(log.commands[1].0, 7);
        assert_eq!(log.frames, Some(10));
        assert_eq!(log.quiet, vec![4]);
        for (bad, line) in [
            ("garbage\n", 1),
            (&*format!("{}\n3 100#AB0\n", header().line()), 2),
            (&*format!("{}\n9 100#AB\n3 100#AB\n", header().line()), 3),
            (&*format!("{}\nx 100#AB\n", header().line()), 2),
            (
                &*format!("{}\n# end frames 2\n3 100#AB\n", header().line()),
                3,
            ),
            (
                &*format!("{}\n5 100#AB\n# end frames 2\n", header().line()),
                3,
            ),
        ] {
            match parse_command_log(bad, p) {
                Err(RecordError::Malformed { line: l, .. }) => assert_eq!(l, line, "{bad}"),
                other => panic!("{bad:?}: {other:?}"),
            }
        }
        assert!(parse_command_log("", p).is_err());
    }

    /// A real run's record from before frames grew extended ids and CAN FD
    /// (the fuzz seed corpus keeps one): every line reads as the classic
    /// standard-id frame it was, and prints back byte for byte.
    #[test]
    fn a_classic_only_record_reads_unchanged() {
        let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
        let commands = corpus.join("command_log/recorded-run.commands.log");
        let log = read_command_log(&commands).unwrap();
        let text = std::fs::read_to_string(&commands).unwrap();
        let lines: Vec<&str> = text
            .lines()
            .filter(|l| !l.starts_with('#') && !l.ends_with(" quiet"))
            .collect();
        assert!(!log.quiet.is_empty());
        assert_eq!(log.commands.len(), lines.len());
        for ((k, f), line) in log.commands.iter().zip(&lines) {
            assert!(!f.is_extended() && !f.is_fd(), "{line}");
            assert_eq!(format!("{k} {}", f.candump()), *line);
        }

        let tx = corpus.join("candump_parse/recorded-run.tx.log");
        let frames = read_candump_log(&tx).unwrap();
        let text = std::fs::read_to_string(&tx).unwrap();
        assert_eq!(frames.len(), text.lines().count());
        for ((t, iface, f), line) in frames.iter().zip(text.lines()) {
            assert!(!f.is_extended() && !f.is_fd(), "{line}");
            assert_eq!(candump_log_line(*t, iface, f), line);
        }
    }

    /// Extended ids and FD frames go into both files and come back equal,
    /// beside classic ones, written as can-utils writes them.
    #[test]
    fn a_record_holds_extended_and_fd_frames() {
        use crate::can::CanId;
        let dir = tempfile::tempdir().unwrap();
        let frames = [
            CanFrame::parse_candump("100#AB01C800").unwrap(),
            CanFrame::new_extended(0x18DA_F110, &[1, 2, 3]).unwrap(),
            CanFrame::new_fd(CanId::Standard(0x123), &[0xAA; 12], true).unwrap(),
            CanFrame::new_fd(CanId::Extended(0x1234_ABCD), &[0x55; 64], false)
                .unwrap()
                .with_esi(true),
        ];
        let mut w = RecordWriter::create(dir.path(), &header(), "vcan0").unwrap();
        for (k, f) in frames.iter().enumerate() {
            w.command(k as u64, f).unwrap();
            w.sent(k as u64, f).unwrap();
        }
        w.finish(10).unwrap();

        let log = read_command_log(dir.path()).unwrap();
        let want: Vec<(u64, CanFrame)> = (0..).zip(frames).collect();
        assert_eq!(log.commands, want);
        let tx = read_candump_log(&dir.path().join("tx.log")).unwrap();
        let got: Vec<CanFrame> = tx.iter().map(|t| t.2).collect();
        assert_eq!(got, frames);

        let commands = std::fs::read_to_string(dir.path().join("commands.log")).unwrap();
        assert_eq!(commands.lines().nth(2), Some("1 18DAF110#010203"));
        assert_eq!(
            commands.lines().nth(3),
            Some(&*format!("2 123##1{}", "AA".repeat(12)))
        );
        let tx = std::fs::read_to_string(dir.path().join("tx.log")).unwrap();
        assert_eq!(
            tx.lines().nth(3),
            Some(&*format!("(0.004000) vcan0 1234ABCD##2{}", "55".repeat(64)))
        );
    }
}
