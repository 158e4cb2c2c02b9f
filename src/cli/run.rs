//! `driveline run`: the real-time node.

use std::path::PathBuf;

use anyhow::Result;

use driveline_hil::config::{self, Override};
use driveline_hil::node::session::{self, Notice, SessionIo};
use driveline_hil::rt::sched::{RtReport, RtRequest};
use driveline_hil::telemetry::ipc;
use driveline_hil::tools::tcu;

use super::{journal, Level};

/// Arguments of `driveline run`.
#[derive(clap::Args)]
pub struct Args {
    /// Config file (default: the embedded paper baseline).
    #[arg(long)]
    config: Option<PathBuf>,
    /// SocketCAN interface (overrides the config's `node.can`).
    #[arg(long)]
    can: Option<String>,
    /// Instance name (overrides the config's `node.instance`).
    #[arg(long)]
    instance: Option<String>,
    /// Stop after this many seconds (default: the scenario's length in-process, until SIGINT on CAN).
    #[arg(long)]
    duration: Option<f64>,
    /// SCHED_FIFO priority of the loop (0: leave the scheduler alone).
    #[arg(long, default_value_t = 80)]
    priority: i32,
    /// Pin the loop to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Write the timing statistics as JSON.
    #[arg(long)]
    stats_json: Option<PathBuf>,
    /// Record accepted commands and sent frames into this directory (overrides `node.record_dir`).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Override a config field by its dotted path.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<Override>,
    /// Do not publish telemetry over iceoryx2 (overrides `node.telemetry`).
    #[arg(long)]
    no_telemetry: bool,
    /// Also publish every internal solver step, for high-rate logging (overrides `node.telemetry_steps`).
    #[arg(long)]
    telemetry_steps: bool,
}

/// Runs the node, printing clunk events as they open and the statistics at the end.
pub fn run(a: Args) -> Result<()> {
    let mut cfg = config::load_or_embedded(a.config.as_deref(), &a.set)?;
    if let Some(i) = a.instance {
        ipc::check_instance(&i)?;
        cfg.node.instance = i;
    }
    if a.telemetry_steps {
        cfg.node.telemetry_steps = true;
    }
    let can = a.can.or_else(|| cfg.node.can.clone());
    let duration = a.duration.or(if can.is_none() {
        Some(cfg.scenario.duration_s)
    } else {
        None
    });
    let opts = session::RunOptions {
        can: can.clone(),
        duration_s: duration,
        rt: RtRequest {
            priority: (a.priority > 0).then_some(a.priority),
            cpu: a.cpu,
            ..Default::default()
        },
        record_dir: a.record.or_else(|| cfg.node.record_dir.clone()),
        telemetry: cfg.node.telemetry && !a.no_telemetry,
    };
    // Without a CAN interface, the built-in controller plays the scenario.
    let mut io = match can {
        None => tcu::scenario_session(&cfg)?,
        Some(_) => SessionIo::default(),
    };
    io.on_clunk = Some(Box::new({
        let cfg = cfg.clone();
        move |ev| println!("{}", super::clunk_line(&cfg, ev))
    }));
    let stop = super::stop_on_signal()?;
    println!(
        "driveline run: `{}` instance `{}` on {}, {} µs frames of {} steps, {}",
        cfg.name,
        cfg.node.instance,
        can.as_deref()
            .unwrap_or("the in-process bus with the built-in controller"),
        cfg.node.frame_period_s * 1e6,
        cfg.node.steps_per_frame,
        duration.map_or("until SIGINT/SIGTERM".into(), |d| format!("for {d} s"))
    );
    let out = session::run(&cfg, &opts, io, stop, say)?;
    print!("{}", driveline_hil::node::executive::describe(&out.stats));
    if let Some(path) = a.stats_json {
        let mut v = serde_json::to_value(&out.stats)?;
        v["rt"] = serde_json::to_value(&out.rt)?;
        v["telemetry_dropped"] = serde_json::to_value(out.telemetry_dropped)?;
        super::write_json(&path, &v)?;
    }
    Ok(())
}

/// What the session says, on stderr (with journal priorities under systemd).
fn say(n: Notice<'_>) {
    match n {
        Notice::Telemetry { instance, steps } => journal(
            Level::Info,
            &format!(
                "telemetry: iceoryx2 services driveline/{instance}/{{telemetry,clunk,status{}}}",
                if steps { ",steps" } else { "" }
            ),
        ),
        Notice::Map { source, warnings } => {
            journal(Level::Info, &format!("can map: {source}"));
            for w in warnings {
                journal(Level::Warning, &format!("warning: {w}"));
            }
        }
        // Say at start what real time the loop got.
        Notice::Realtime(rt) => match rt.warning() {
            Some(w) => journal(Level::Warning, &format!("warning: {w}")),
            None => journal(Level::Info, &describe_rt(rt)),
        },
        Notice::TelemetryDropped(n) => journal(
            Level::Warning,
            &format!("warning: {n} telemetry samples were dropped"),
        ),
    }
}

/// What real-time setup the loop has, in one line.
fn describe_rt(rt: &RtReport) -> String {
    format!(
        "real-time: {}, {}, memory {}, stack prefaulted {} KiB, cpu_dma_latency {}",
        rt.fifo_priority
            .map_or("normal scheduling".into(), |p| format!("SCHED_FIFO {p}")),
        rt.cpu.map_or("any CPU".into(), |c| format!("CPU {c}")),
        if rt.memory_locked {
            "locked"
        } else {
            "not locked"
        },
        rt.stack_prefaulted_bytes / 1024,
        rt.cpu_dma_latency_us
            .map_or("not held".into(), |us| format!("{us} µs"))
    )
}
