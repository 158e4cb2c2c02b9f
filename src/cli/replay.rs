//! `driveline replay`: a recorded bench run re-run offline and checked against
//! what the node sent.

use std::path::PathBuf;

use anyhow::Result;

use driveline_hil::config::{self, Override};
use driveline_hil::node::replay::{self, ReplayFiles};

/// Arguments of `driveline replay`.
#[derive(clap::Args)]
pub struct Args {
    /// Record directory (or its commands.log).
    log: PathBuf,
    /// Config of the recorded run (default: the embedded paper baseline).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override a config field, as the recorded run did (`driveline run --set …`).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<Override>,
    /// Write the replay's frames as a candump log here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write a per-frame trace (frame index, time, every speed and mesh displacement) as CSV,
    /// to compare with the live run's telemetry log.
    #[arg(long)]
    trace: Option<PathBuf>,
}

/// Replays, prints the events, and fails if the replay differs from the live run.
pub fn run(a: Args) -> Result<()> {
    let cfg = config::load_or_embedded(a.config.as_deref(), &a.set)?;
    let files = ReplayFiles {
        frames: a.out.as_deref(),
        trace: a.trace.as_deref(),
    };
    let r = replay::replay_record(&cfg, &a.log, files)?;
    println!(
        "replayed {} frames, {} commands: {} frames sent, {} clunk events",
        r.output.frames,
        r.commands,
        r.output.sent.len(),
        r.output.events.len()
    );
    for ev in &r.output.events {
        println!("  {}", super::clunk_line(&cfg, ev));
    }
    match r.live {
        Some((tx, Ok(n))) => println!(
            "identical to the live run: {n} frames in {}{}",
            tx.display(),
            if r.not_compared.is_empty() {
                String::new()
            } else {
                format!(
                    " ({} not compared: they carry wall-clock timing or reject counts)",
                    r.not_compared.join(", ")
                )
            }
        ),
        Some((tx, Err(e))) => anyhow::bail!("replay differs from {}: {e}", tx.display()),
        None => {}
    }
    Ok(())
}
