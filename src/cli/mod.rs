//! The command layer: each subcommand's arguments, checked, then one library
//! call, and the human output. The only place in the crate that prints.
//!
//! What enters: parsed `clap` arguments. What leaves: text on stdout
//! (results) and stderr (progress, warnings, journal-prefixed lines under
//! systemd), files through the library, and an exit status (`main.rs`).

pub mod calibrate;
pub mod log;
pub mod map;
pub mod model;
pub mod modes;
pub mod replay;
pub mod run;
pub mod sim;
pub mod status;
pub mod study;
pub mod sweep;
pub mod tcu;
pub mod watch;

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{Context, Result};

use driveline_hil::config::{self, RunConfig};
use driveline_hil::plant::clunk::ClunkEvent;

/// The stop flag that SIGINT and SIGTERM (ctrlc's "termination" feature)
/// set: the one handler of the process, installed by the commands that run
/// until stopped. A loop that polls it ends within its period.
pub fn stop_on_signal() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .context("installing the signal handler")?;
    Ok(stop)
}

/// A time in seconds that is finite and not negative (`--duration`, `--linger`).
pub fn non_negative_secs(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        Ok(_) => Err(format!(
            "`{text}` is not a finite, non-negative number of seconds"
        )),
        Err(e) => Err(format!("`{text}`: {e}")),
    }
}

/// `--wait`-style seconds: finite and not negative.
fn check_wait(flag: &str, wait: f64) -> Result<std::time::Duration> {
    anyhow::ensure!(
        wait.is_finite() && wait >= 0.0,
        "{flag} must be a non-negative number of seconds, not {wait}"
    );
    Ok(std::time::Duration::from_secs_f64(wait))
}

/// The instance to follow: the one given, else the embedded config's, so that
/// `driveline log`, `status` and `watch` find a `driveline run` started without options.
pub fn instance_or_embedded(instance: Option<String>) -> Result<String> {
    match instance {
        Some(i) => Ok(i),
        None => Ok(config::load_embedded(&[])?.node.instance),
    }
}

/// Writes `value` as pretty JSON with a final newline.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(value)? + "\n")
        .with_context(|| format!("writing {}", path.display()))
}

/// Journal priorities of the lines a node says on stderr.
#[derive(Debug, Clone, Copy)]
pub enum Level {
    /// `<4>`.
    Warning,
    /// `<6>`.
    Info,
}

/// One line on stderr, with its journal priority prefix when under systemd
/// (`JOURNAL_STREAM` set), so that `journalctl -p warning` finds the warnings.
pub fn journal(level: Level, line: &str) {
    if std::env::var_os("JOURNAL_STREAM").is_some() {
        let p = match level {
            Level::Warning => 4,
            Level::Info => 6,
        };
        eprintln!("<{p}>{line}");
    } else {
        eprintln!("{line}");
    }
}

/// One line for a clunk event opening.
pub fn clunk_line(cfg: &RunConfig, ev: &ClunkEvent) -> String {
    let mesh = cfg
        .model
        .powertrain
        .meshes
        .get(ev.mesh)
        .map_or("?", |m| m.name.as_str());
    format!(
        "t = {:9.5} s  clunk #{:<3} {:<13} {:<5} flank, {:<6}-sided, v = {:.4} m/s, severity {:.3e} J",
        ev.t_s,
        ev.index,
        mesh,
        ev.flank.name(),
        ev.sided.name(),
        ev.impact_velocity_m_s,
        ev.severity_j
    )
}
