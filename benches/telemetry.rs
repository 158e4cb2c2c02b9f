//! What telemetry costs the real-time loop, and what a logger keeps up with.
//!
//! ```text
//! cargo bench --bench telemetry        # TELEMETRY_SECONDS (default 10) per real-time run
//! ```
//!
//! 1. **Publish cost per frame**, with the injected clock (no sleeping): the
//!    same frames through the executive with no observer and with the
//!    telemetry tap (per frame, and with step blocks), median of 7 runs.
//! 2. **Frame compute time with 0, 1 and 3 subscribers**, side by side in one
//!    run: `driveline run` in real time (in-process bus, SCHED_FIFO 80 if
//!    allowed) with telemetry off, on with no logger, with one and with three
//!    `driveline log` processes writing `.mf4`; compute per wake-up p50 / p99
//!    / max, wake-up latency p99, telemetry samples dropped, frames the
//!    loggers lost.
//! 3. **The high-rate option**: the node with `--telemetry-steps` and one
//!    logger with `--steps` writing `.mf4`: step rows per second written and
//!    lost samples.
//!
//! Under `cargo test --all-targets` (no `--bench`) it runs 1 s of each as a smoke test.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam::queue::ArrayQueue;
use driveline_hil::config::{load_embedded, RunConfig};
use driveline_hil::node::executive::{ExecSettings, Executive, FrameObserver, NoObserver};
use driveline_hil::node::session::{self, RunOptions};
use driveline_hil::node::NodeCore;
use driveline_hil::rt::sched::{RtReport, RtRequest};
use driveline_hil::rt::{MockClock, Nanos};
use driveline_hil::telemetry::{
    TelemetryOptions, TelemetryPublisher, TelemetryQueues, TelemetryTap,
};
use driveline_hil::tools::tcu::scenario_session;

/// A bus with nothing on it (the node runs on its cruise throttle).
struct Quiet(driveline_hil::can::BusCounters);

impl driveline_hil::can::Bus for Quiet {
    fn recv(&mut self) -> Option<driveline_hil::can::CanFrame> {
        None
    }
    fn send(
        &mut self,
        _f: &driveline_hil::can::CanFrame,
    ) -> Result<(), driveline_hil::can::TxError> {
        self.0.tx_frames += 1;
        Ok(())
    }
    fn counters(&self) -> driveline_hil::can::BusCounters {
        self.0
    }
    fn name(&self) -> &str {
        "quiet"
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// ns per frame of `frames` frames through the executive with `observer`,
/// pumping `publisher` (outside the timing) every 100 frames (the step queue holds 128).
fn time_frames<O: FrameObserver>(
    cfg: &RunConfig,
    frames: u64,
    observer: &mut O,
    mut pump: impl FnMut(),
) -> f64 {
    let mut core = NodeCore::new(
        cfg,
        driveline_hil::can::map::CompiledMap::for_config(cfg)
            .unwrap()
            .map,
    )
    .unwrap();
    let mut clock = MockClock::new(Nanos(1_000_000_000));
    let outbox = ArrayQueue::new(1 << 16);
    let stop = AtomicBool::new(false);
    let mut bus = Quiet(Default::default());
    let mut total = Duration::ZERO;
    let mut done = 0;
    while done < frames {
        let n = 100.min(frames - done);
        let mut ex = Executive::new(ExecSettings {
            duration_frames: Some(n),
            ..ExecSettings::default()
        });
        let t = Instant::now();
        ex.run_observed(&mut clock, &mut bus, &mut core, &outbox, observer, &stop);
        total += t.elapsed();
        while outbox.pop().is_some() {}
        pump();
        done += n;
    }
    total.as_nanos() as f64 / frames as f64
}

fn publish_cost(frames: u64) {
    let cfg = load_embedded(&[]).unwrap();
    let inst = format!("bench-{}", std::process::id());
    let mut rows = Vec::new();
    for steps in [false, true] {
        let (mut none, mut tapped) = (Vec::new(), Vec::new());
        let q = Arc::new(TelemetryQueues::new(steps));
        let opts = TelemetryOptions {
            instance: format!("{inst}-{steps}"),
            steps,
            interface: "quiet".into(),
        };
        let mut tap = TelemetryTap::new(&cfg, &opts, &RtReport::default(), q.clone()).unwrap();
        let mut publisher = TelemetryPublisher::create(&opts.instance, q.clone()).unwrap();
        for _ in 0..7 {
            none.push(time_frames(&cfg, frames, &mut NoObserver, || {}));
            tapped.push(time_frames(&cfg, frames, &mut tap, || {
                publisher.pump();
            }));
        }
        let (a, b) = (median(none), median(tapped));
        rows.push((steps, a, b, q.dropped()));
    }
    println!("## Publish cost per frame (injected clock, {frames} frames, median of 7)\n");
    println!("| tap | no observer ns/frame | with tap ns/frame | cost ns/frame | dropped |");
    println!("|---|---|---|---|---|");
    for (steps, a, b, d) in rows {
        println!(
            "| {} | {a:.0} | {b:.0} | {:.0} | {d} |",
            if steps { "frames + steps" } else { "frames" },
            b - a
        );
    }
    println!();
}

fn spawn_logger(instance: &str, out: &Path, steps: bool) -> Child {
    let mut c = Command::new(env!("CARGO_BIN_EXE_driveline"));
    c.args(["log", "--instance", instance, "--out"])
        .arg(out)
        .arg("--summary-json")
        .arg(out.with_extension("json"));
    if steps {
        c.arg("--steps");
    }
    c.stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn stop_logger(c: Child, out: &Path) -> serde_json::Value {
    unsafe { libc::kill(c.id() as i32, libc::SIGINT) };
    let _ = c.wait_with_output();
    let text = std::fs::read_to_string(out.with_extension("json")).unwrap_or_default();
    serde_json::from_str(&text).unwrap_or(serde_json::Value::Null)
}

struct Row {
    label: String,
    compute: (f64, f64, f64),
    wake_p99: f64,
    dropped: Option<u64>,
    lost: Vec<u64>,
    rows: Vec<u64>,
    seconds: f64,
}

fn realtime_run(
    label: &str,
    seconds: u64,
    loggers: usize,
    steps: bool,
    telemetry: bool,
    dir: &Path,
) -> Row {
    let mut cfg = load_embedded(&[]).unwrap();
    let slug: String = label
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    cfg.node.instance = format!("bench-{}-{slug}", std::process::id());
    cfg.node.telemetry_steps = steps;
    let outs: Vec<PathBuf> = (0..loggers)
        .map(|k| dir.join(format!("{}-{k}.mf4", cfg.node.instance)))
        .collect();
    let children: Vec<Child> = outs
        .iter()
        .map(|o| spawn_logger(&cfg.node.instance, o, steps))
        .collect();
    // Let the loggers create their subscribers before the node starts.
    std::thread::sleep(Duration::from_millis(500));
    let opts = RunOptions {
        can: None,
        duration_s: Some(seconds as f64),
        rt: RtRequest {
            priority: Some(80),
            ..Default::default()
        },
        record_dir: None,
        telemetry,
    };
    let out = session::run(
        &cfg,
        &opts,
        scenario_session(&cfg).unwrap(),
        Arc::new(AtomicBool::new(false)),
        |_| {},
    )
    .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let mut lost = Vec::new();
    let mut rows = Vec::new();
    for (c, o) in children.into_iter().zip(&outs) {
        let s = stop_logger(c, o);
        lost.push(s["counts"]["frames"]["lost"].as_u64().unwrap_or(u64::MAX));
        rows.push(s["rows"][if steps { 1 } else { 0 }].as_u64().unwrap_or(0));
    }
    let c = &out.stats.compute_us;
    Row {
        label: label.into(),
        compute: (c.p50, c.p99, c.max),
        wake_p99: out.stats.wake_latency_us.p99,
        dropped: out.telemetry_dropped,
        lost,
        rows,
        seconds: seconds as f64,
    }
}

fn main() {
    let bench = std::env::args().any(|a| a == "--bench");
    let seconds: u64 = std::env::var("TELEMETRY_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(if bench { 10 } else { 1 });
    publish_cost(if bench { 5000 } else { 500 });

    let dir = tempfile::tempdir().unwrap();
    let runs = [
        ("telemetry off", 0, false, false),
        ("0 subscribers", 0, false, true),
        ("1 logger", 1, false, true),
        ("3 loggers", 3, false, true),
        ("steps + 1 logger", 1, true, true),
    ];
    let rows: Vec<Row> = runs
        .iter()
        .map(|&(label, n, steps, on)| realtime_run(label, seconds, n, steps, on, dir.path()))
        .collect();
    println!(
        "## Frame compute with 0, 1 and 3 subscribers ({seconds} s each, real time, one run)\n"
    );
    println!("| run | compute p50 µs | p99 µs | max µs | wake p99 µs | telemetry dropped | frames lost per logger | rows written per logger |");
    println!("|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {:.0} | {:.0} | {:.0} | {:.0} | {} | {:?} | {:?} |",
            r.label,
            r.compute.0,
            r.compute.1,
            r.compute.2,
            r.wake_p99,
            r.dropped.map_or("-".into(), |d| d.to_string()),
            r.lost,
            r.rows
        );
    }
    if let Some(r) = rows.last() {
        if let Some(&n) = r.rows.first() {
            println!(
                "\nhigh-rate logging: {n} step rows in {} s = {:.0} rows/s written to .mf4",
                r.seconds,
                n as f64 / r.seconds
            );
        }
    }
}
