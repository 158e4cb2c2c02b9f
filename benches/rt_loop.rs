//! The real-time loop against cyclictest, side by side in one run, and the
//! command-to-response latency.
//!
//! ```text
//! cargo bench --bench rt_loop              # 10 s each (RT_LOOP_SECONDS to change)
//! ```
//!
//! 1. `cyclictest -m -p P -i 1000 -D T -h 20000 -q` (Debian `rt-tests`; installed
//!    with apt-get when missing and running as root), then the node's loop
//!    (`driveline run` on the in-process bus with the controller stand-in) at
//!    the same priority, interval and duration: wake-up latency p50 / p99 / max
//!    for both, the node's compute time per frame, and their ratios.
//! 2. Command-to-response latency, from the node's own record: for each
//!    command that changed the throttle, the frame periods from its arrival
//!    (at worst just after the wake-up before the one that read it) to the
//!    first speed frame computed with it in force. 1 means the wake-up that
//!    read the command acted on it and sent the speed frame computed with it,
//!    within its compute time (above).
//!
//! Under `cargo test --all-targets` (no `--bench`) it runs 1 s of each as a smoke test.

use std::process::Command;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use driveline_hil::can::MessageKind;
use driveline_hil::config::load_embedded;
use driveline_hil::node::record::{command_to_response_frames, read_candump_log, read_command_log};
use driveline_hil::node::session::{self, RunOptions};
use driveline_hil::rt::sched::RtRequest;
use driveline_hil::tools::tcu::scenario_session;

fn percentile(hist: &[(u64, u64)], p: f64) -> f64 {
    let total: u64 = hist.iter().map(|h| h.1).sum();
    let rank = ((p * total as f64).ceil() as u64).max(1);
    let mut seen = 0;
    for &(us, n) in hist {
        seen += n;
        if seen >= rank {
            return us as f64;
        }
    }
    f64::NAN
}

/// Runs cyclictest; returns (p50, p99, max) in µs.
fn cyclictest(prio: i32, seconds: u64) -> Option<(f64, f64, f64)> {
    if Command::new("cyclictest").arg("--help").output().is_err() {
        eprintln!("cyclictest missing: installing rt-tests");
        let _ = Command::new("apt-get")
            .args(["install", "-y", "-qq", "rt-tests"])
            .status();
    }
    let out = Command::new("cyclictest")
        .args([
            "-m",
            "-p",
            &prio.to_string(),
            "-i",
            "1000",
            "-D",
            &format!("{seconds}s"),
            "-h",
            "20000",
            "-q",
        ])
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    let mut hist = Vec::new();
    let mut max = f64::NAN;
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("# Max Latencies:") {
            max = rest.split_whitespace().next()?.parse().ok()?;
        } else if !line.starts_with('#') {
            let mut it = line.split_whitespace();
            if let (Some(a), Some(b)) = (it.next(), it.next()) {
                if let (Ok(us), Ok(n)) = (a.parse::<u64>(), b.parse::<u64>()) {
                    if n > 0 {
                        hist.push((us, n));
                    }
                }
            }
        }
    }
    // cyclictest's buckets are 1 µs wide, labelled by their lower edge.
    Some((
        percentile(&hist, 0.5) + 1.0,
        percentile(&hist, 0.99) + 1.0,
        max,
    ))
}

fn main() -> anyhow::Result<()> {
    let bench = std::env::args().any(|a| a == "--bench");
    let seconds: u64 = std::env::var("RT_LOOP_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(if bench { 10 } else { 1 });
    let prio = 80;
    let cfg = load_embedded(&[])?;
    let ct = cyclictest(prio, seconds);

    let dir = tempfile::tempdir()?;
    let rec = dir.path().join("rec");
    let opts = RunOptions {
        can: None,
        duration_s: Some(seconds as f64),
        rt: RtRequest {
            priority: Some(prio),
            cpu: std::env::var("RT_LOOP_CPU")
                .ok()
                .and_then(|c| c.parse().ok()),
            ..Default::default()
        },
        record_dir: Some(rec.clone()),
        telemetry: false,
    };
    let out = session::run(
        &cfg,
        &opts,
        scenario_session(&cfg)?,
        Arc::new(AtomicBool::new(false)),
        |_| {},
    )?;
    let s = &out.stats;
    println!(
        "## Wake-up latency, {seconds} s at 1 ms, SCHED_FIFO {prio} (one run, side by side)\n"
    );
    if let Some(w) = out.rt.warning() {
        println!("(node: {w})\n");
    }
    println!("| | p50 µs | p99 µs | max µs |\n|---|---|---|---|");
    match ct {
        Some((a, b, c)) => println!("| cyclictest | {a:.0} | {b:.0} | {c:.0} |"),
        None => println!("| cyclictest | – | – | – (not available) |"),
    }
    let w = &s.wake_latency_us;
    println!(
        "| driveline loop | {:.0} | {:.0} | {:.0} |",
        w.p50, w.p99, w.max
    );
    if let Some((a, b, c)) = ct {
        println!(
            "| ratio loop / cyclictest | {:.2} | {:.2} | {:.2} |",
            w.p50 / a,
            w.p99 / b,
            w.max / c
        );
    }
    let c = &s.compute_us;
    println!(
        "\nCompute per wake-up (100 steps + CAN + clunks): p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs = p99 {:.1} % of the frame; frames {}, overruns {}, skipped {}",
        c.p50,
        c.p99,
        c.max,
        100.0 * c.p99 / s.frame_period_us,
        s.frames,
        s.overruns,
        s.skipped_frames
    );

    // Command-to-response from the record.
    let log = read_command_log(&rec)?;
    let tx = read_candump_log(&rec.join("tx.log"))?;
    let codec = driveline_hil::can::Codec::for_config(&cfg)?;
    let speed_id = codec.message(MessageKind::ShaftSpeeds).id();
    let lat = command_to_response_frames(&log, &tx, speed_id, cfg.node.frame_period_s);
    if lat.is_empty() {
        println!("\nCommand-to-response: no throttle changes in this run");
    } else {
        println!(
            "\nCommand-to-response (throttle change, from its worst-case arrival to the first speed frame computed with it), {} changes: median {} frames, max {} frames, {} answered by the wake-up that read them (speed frames every {} ms)",
            lat.len(),
            lat[lat.len() / 2],
            lat[lat.len() - 1],
            lat.iter().filter(|&&l| l == 1).count(),
            codec.message(MessageKind::ShaftSpeeds).cycle_time_ms()
        );
    }
    Ok(())
}
