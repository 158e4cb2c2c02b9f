//! The node under faults: injected E2E and range errors with a silence, its
//! interface taken down and up, a full transmit queue, a killed telemetry
//! logger.

use std::time::Duration;

use crate::harness::{
    config, finish_node, n, replay_matches, scratch, start_logger, start_node, start_node_on,
    start_node_telemetry, tcu, tcu_on, wait_for_two_timeouts,
};
use crate::{Outcome, Report};

/// Every injected fault counted and survived; silence → timeout → recovery.
///
/// Speed-independent: the faults are counted as the node reads them (every
/// command frame is read, however late), and the silence is not a wall-clock
/// window (400 ms of it were fewer than the 100 frames of the command
/// timeout for a node running behind, and its recovery came after the
/// controller's end: seen failing with the last status `command_timeout`):
/// the first controller stops after the faults, the case waits until the
/// node's own status frames say `command_timeout`, and a second controller
/// then brings it back to running. Timing-dependent, reported and not
/// checked beyond "at least the silence's": how many more timeouts there
/// are. The node's start, before the first controller's first command, may
/// time out; so may a controller frozen in the TCG guest for longer than
/// the 100 ms command timeout, and the frames a node running behind still
/// computes after the second controller's last command (seen: 4 timeouts
/// with 4 558 overruns in 5 826 frames, on a clean-clone CI run).
pub fn node_counts_and_survives_injected_faults(r: &mut Report) -> Outcome {
    let dir = scratch("faults");
    let node = start_node(&dir)?;
    let faults = tcu(
        &[
            "--profile",
            "step:20:60:0.2",
            "--bad-crc",
            "0.5:0.53",
            "--frozen-counter",
            "0.8:0.83",
            "--skip-counter",
            "1.0:1.0",
            "--wrong-length",
            "1.2:1.23",
            "--out-of-range",
            "1.3:1.33",
        ],
        1.5,
    );
    // The silence, as long as the node takes to time out.
    let silence = faults.and_then(|_| wait_for_two_timeouts("vcan0"));
    let t = silence.and_then(|()| tcu(&["--profile", "step:20:60:0.2"], 1.0));
    let stats = finish_node(node, &dir)?;
    let t = t?;
    let c = &stats["node"];
    r.say(format!("node counters: {c}"));
    for k in [
        "rejected_bad_crc",
        "rejected_repeated_counter",
        "rejected_skipped_counter",
        "rejected_wrong_length",
        "rejected_out_of_range",
    ] {
        if n(&stats, &["node", k]) < 1.0 {
            return Err(format!("{k} not counted"));
        }
    }
    // The silence ends in a timeout (its wait saw it in the node's own
    // status frames); more are timing-dependent (see above).
    let timeouts = n(&stats, &["node", "command_timeouts"]);
    r.say(format!("command timeouts: {timeouts} (the silence's, plus any of the start, guest freezes and the run's end)"));
    if timeouts < 1.0 {
        return Err(format!("expected the silence's timeout, got {timeouts}"));
    }
    if t["last_status"]["state"] != "running" {
        return Err(format!("node did not recover: {}", t["last_status"]));
    }
    if n(&t, &["last_status", "e2e_error_count"]) < 5.0 {
        return Err(format!("status frame E2EErrorCount {}", t["last_status"]));
    }
    replay_matches(&dir, r)
}

/// vcan1 taken down for half a second under a running node, then brought back.
///
/// The outage is half a second of the wall clock; whether it is a command
/// timeout is the node's to say in its own frames: the timeout is required
/// when its record shows the commands' gap across the outage was longer than
/// the timeout, in frames it computed (a node far behind the wall clock may
/// compute fewer; the gap is reported). The outage and the reconnection are
/// counted however fast the node runs.
pub fn node_survives_interface_down_and_up(r: &mut Report) -> Outcome {
    let dir = scratch("down");
    crate::ensure_vcan("vcan1")?;
    let node = start_node_on(&dir, "vcan1")?;
    let controller = std::thread::spawn(|| tcu_on("vcan1", &["--profile", "step:20:40:0.2"], 3.0));
    std::thread::sleep(Duration::from_millis(1000));
    crate::ip(&["link", "set", "dev", "vcan1", "down"])?;
    r.say("vcan1 down");
    std::thread::sleep(Duration::from_millis(500));
    crate::ip(&["link", "set", "dev", "vcan1", "up"])?;
    r.say("vcan1 up");
    let t = controller
        .join()
        .map_err(|_| "controller thread panicked".to_string())??;
    let stats = finish_node(node, &dir)?;
    let b = &stats["bus"];
    r.say(format!(
        "node bus counters: {b}; timeouts {}; controller saw status {}",
        stats["node"]["command_timeouts"], t["last_status"]
    ));
    if n(&stats, &["bus", "interface_down"]) < 1.0 || n(&stats, &["bus", "reconnects"]) < 1.0 {
        return Err("the outage was not counted, or the node did not reconnect".into());
    }
    // The longest gap between accepted commands, in the node's frames.
    let cfg = driveline_hil::config::load(&config(&dir), &[]).map_err(|e| e.to_string())?;
    let codec = driveline_hil::can::Codec::for_config(&cfg).map_err(|e| e.to_string())?;
    let timeout_frames = f64::from(codec.throttle_timeout_ms()) * 1e-3 / cfg.node.frame_period_s;
    let log = driveline_hil::node::record::read_command_log(&dir.join("rec"))
        .map_err(|e| e.to_string())?;
    let gap = log
        .commands
        .windows(2)
        .map(|w| w[1].0 - w[0].0)
        .max()
        .unwrap_or(0) as f64;
    r.say(format!(
        "longest gap between accepted commands: {gap} frames (timeout: {timeout_frames} frames)"
    ));
    if gap > timeout_frames && n(&stats, &["node", "command_timeouts"]) < 1.0 {
        return Err(format!(
            "{gap} frames without commands must time out (half a second of the wall clock)"
        ));
    }
    if t["last_status"]["state"] != "running" {
        return Err(format!(
            "node did not come back to running: {}",
            t["last_status"]
        ));
    }
    Ok(())
}

/// A shaped, overflowing transmit queue: ENOBUFS counted, the loop never blocks.
pub fn node_counts_a_full_transmit_queue(r: &mut Report) -> Outcome {
    let dir = scratch("enobufs");
    crate::ensure_vcan("vcan1")?;
    // About 8 frames/s get through (1 kbit/s of 16-byte CAN buffers, a burst
    // of 10); the node sends tens per second even when the guest overruns.
    crate::tc(&[
        "qdisc", "add", "dev", "vcan1", "root", "tbf", "rate", "1kbit", "burst", "160", "limit",
        "64",
    ])?;
    let _restore = crate::Qdisc("vcan1");
    let node = start_node_on(&dir, "vcan1")?;
    // Until the node has tried to send 220 frames (what got through and what
    // the qdisc dropped): 2 speed frames a 10 ms cycle at most, so at least
    // 1 000 frames computed, however fast the guest runs it (a wall-clock
    // 2 s were fewer than the 500 checked below for a node far behind).
    let attempts = wait_for_qdisc_packets("vcan1", 220);
    let stats = finish_node(node, &dir)?;
    r.say(format!("the node tried to send {} frames", attempts?));
    let b = &stats["bus"];
    r.say(format!(
        "node bus counters: {b}; frames {}",
        stats["frames"]
    ));
    if n(&stats, &["bus", "tx_queue_full"]) < 10.0 {
        return Err("a full transmit queue was not counted".into());
    }
    if n(&stats, &["frames"]) < 500.0 {
        return Err("the loop did not keep simulating".into());
    }
    Ok(())
}

/// A telemetry logger killed with SIGKILL while the node runs a controller's
/// tip-in: the node goes on, its record replays identically, and a second
/// logger started after the kill follows the node to its end.
///
/// Speed-independent: the node is stopped only after its own status frames
/// say it timed out after the controller's end, so the second logger, ready
/// before that, has frames; the commands are counted as the node read them.
/// Timing-dependent, reported only: frames, telemetry dropped.
pub fn node_survives_a_killed_logger(r: &mut Report) -> Outcome {
    let dir = scratch("logkill");
    let first = start_logger(&dir, "first")?;
    let node = start_node_telemetry(
        &dir,
        "vcan0",
        &["--record", &dir.join("rec").to_string_lossy()],
        true,
    )?;
    let config = config(&dir);
    let controller = std::thread::spawn(move || tcu(&["--config", &config.to_string_lossy()], 6.0));
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: a plain signal to our own child.
    unsafe { libc::kill(first.id() as i32, libc::SIGKILL) };
    let _ = first.wait_with_output();
    let second = start_logger(&dir, "second")?;
    let t = controller
        .join()
        .map_err(|_| "the controller thread panicked".to_string());
    // The node goes on past the controller's end, publishing to the second
    // logger, until its own status frames say it timed out: the second
    // logger has frames to show however late it subscribed (under a slow
    // guest, possibly after the controller's 6 s).
    let waited = t
        .as_ref()
        .map_or(Ok(()), |_| wait_for_two_timeouts("vcan0"));
    let stats = finish_node(node, &dir)?;
    let t = t??;
    waited?;
    // SAFETY: as above.
    unsafe { libc::kill(second.id() as i32, libc::SIGINT) };
    let out = second.wait_with_output().map_err(|e| e.to_string())?;
    if !out.status.success() {
        return Err(format!("the second logger failed: {}", out.status));
    }
    let text = std::fs::read_to_string(dir.join("second.json"))
        .map_err(|e| format!("second logger summary: {e}"))?;
    let log: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    r.say(format!(
        "node: {} frames, {} commands accepted, {} clunk events, telemetry dropped {}; controller sent {}; \
         second logger: {} frames received, {} lost, {} rows",
        stats["frames"],
        stats["node"]["commands_accepted"],
        stats["node"]["clunk_events"],
        stats["telemetry_dropped"],
        t["commands_sent"],
        log["counts"]["frames"]["received"],
        log["counts"]["frames"]["lost"],
        log["rows"][0]
    ));
    if n(&log, &["counts", "frames", "received"]) < 1.0 {
        return Err("the logger started after the kill received nothing".into());
    }
    if !dir.join("second.mf4").exists() || !dir.join("first.mf4").exists() {
        return Err("a logger's .mf4 is missing".into());
    }
    if n(&stats, &["node", "commands_accepted"]) < 0.9 * n(&t, &["commands_sent"]) {
        return Err("the node accepted too few commands".into());
    }
    // What the node records is whole: the replay is bit for bit the live run.
    replay_matches(&dir, r)
}

/// Polls `tc -s qdisc show dev IFACE` until its root qdisc has seen `want`
/// packets (sent plus dropped), for up to 120 s; returns the count.
fn wait_for_qdisc_packets(iface: &str, want: u64) -> Result<u64, String> {
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    loop {
        let out = std::process::Command::new("tc")
            .args(["-s", "qdisc", "show", "dev", iface])
            .output()
            .map_err(|e| format!("cannot run tc: {e}"))?;
        let text = String::from_utf8_lossy(&out.stdout);
        // " Sent 1234 bytes 77 pkt (dropped 5, overlimits ..."
        let seen = text.lines().find_map(|l| {
            let l = l.trim();
            let rest = l.strip_prefix("Sent ")?;
            let f: Vec<&str> = rest.split_whitespace().collect();
            match f[..] {
                [_, "bytes", pkt, "pkt", "(dropped", dropped, ..] => Some(
                    pkt.parse::<u64>().ok()? + dropped.trim_end_matches(',').parse::<u64>().ok()?,
                ),
                _ => None,
            }
        });
        match seen {
            Some(n) if n >= want => return Ok(n),
            _ if std::time::Instant::now() > deadline => {
                return Err(format!(
                    "{iface}'s qdisc saw {seen:?} packets in 120 s, not {want}: {text}"
                ))
            }
            _ => std::thread::sleep(Duration::from_millis(100)),
        }
    }
}
