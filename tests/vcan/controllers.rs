//! The node against controllers: `driveline tcu` through the paper's tip-in,
//! an independent python-can + cantools peer, and `driveline tcu
//! --sweep-rate` compared with the offline sweep.

use std::process::Command;

use crate::harness::{
    config, finish_node, n, replay_matches, repo, scratch, start_node, start_node_with,
    stop_node_after, Controller, ReadyPeer, DRIVELINE,
};
use crate::{Outcome, Report};

/// The node and `driveline tcu` through the paper's tip-in and tip-out.
///
/// Speed-independent: every count is checked once the node has read the
/// controller's last command (its own status frames say so), and the guest's
/// node runs a step it keeps up with (harness::GUEST_OVERRIDES). Timing-
/// dependent, reported only: node frames received, overruns, the command-to-
/// response frames (catch-up bursts lengthen them).
pub fn node_and_tcu_through_a_tip_in(r: &mut Report) -> Outcome {
    let dir = scratch("tip");
    let node = start_node(&dir)?;
    let config = config(&dir);
    let controller = Controller::start(
        &dir,
        "vcan0",
        &[],
        &["--config", &config.to_string_lossy()],
        // Margin for a loaded guest whose node falls behind the wall clock.
        6.0,
    )?;
    let (stats, t) = stop_node_after(node, &dir, controller, "vcan0", || {})?;
    let clunks = t["clunks"].as_array().map_or(0, |a| a.len());
    r.say(format!(
        "tcu: {} commands sent, {} node frames, {} rejected, {} clunk frames; node: {} accepted, {} E2E errors, {} clunk events, {} overruns",
        t["commands_sent"], t["frames_received"], t["frames_rejected"], clunks,
        stats["node"]["commands_accepted"], n(&stats, &["node", "rejected_bad_crc"]) + n(&stats, &["node", "rejected_skipped_counter"]) + n(&stats, &["node", "rejected_repeated_counter"]),
        stats["node"]["clunk_events"], stats["overruns"]
    ));
    if n(&t, &["frames_rejected"]) != 0.0 {
        return Err("the controller rejected node frames".into());
    }
    if clunks == 0 || clunks as f64 != n(&stats, &["node", "clunk_events"]) {
        return Err(format!(
            "{clunks} clunk frames received, the node opened {}",
            stats["node"]["clunk_events"]
        ));
    }
    for k in [
        "rejected_bad_crc",
        "rejected_wrong_length",
        "rejected_out_of_range",
    ] {
        if n(&stats, &["node", k]) != 0.0 {
            return Err(format!("node counted {k} on a clean bus"));
        }
    }
    // Speed frames decode to plausible, consistent speeds.
    let s = &t["last_speeds"];
    let (turbine, output, wheel, vehicle) = (
        s[0].as_f64().unwrap_or(0.0),
        s[1].as_f64().unwrap_or(0.0),
        s[3].as_f64().unwrap_or(0.0),
        s[4].as_f64().unwrap_or(0.0),
    );
    if !(1400.0..1900.0).contains(&turbine) || (output - turbine / 1.5).abs() > 60.0 {
        return Err(format!("implausible speeds {s}"));
    }
    let v_from_wheel = wheel * std::f64::consts::PI / 30.0 * 0.31 * 3.6;
    if (vehicle - v_from_wheel).abs() > 0.02 * v_from_wheel {
        return Err(format!("vehicle speed {vehicle} km/h vs wheel {wheel} rpm"));
    }
    if t["status_at_last_command"]["state"] != "running" {
        return Err(format!("node status {}", t["status_at_last_command"]));
    }
    // Command-to-response on vcan, from the node's own record (frames; the TCG
    // guest overruns most frames, so catch-up bursts lengthen it here).
    let rec = dir.join("rec");
    let log = driveline_hil::node::record::read_command_log(&rec).map_err(|e| e.to_string())?;
    let tx = driveline_hil::node::record::read_candump_log(&rec.join("tx.log"))
        .map_err(|e| e.to_string())?;
    let lat = driveline_hil::node::record::command_to_response_frames(&log, &tx, 0x210, 1e-3);
    if lat.is_empty() {
        return Err("no throttle change reached a speed frame".into());
    }
    r.say(format!(
        "command-to-response on vcan: {} throttle changes, median {} frames, max {} frames",
        lat.len(),
        lat[lat.len() / 2],
        lat[lat.len() - 1]
    ));
    replay_matches(&dir, r)
}

/// python-can + cantools as the controller: an independent peer.
///
/// Speed-independent: the peer imports first and says it is ready, the node
/// starts only then (it would otherwise spend the 20-100 s of imports over
/// 9p in command timeout, coasting), the peer plays its tip-in from the
/// node's first frame, without catch-up bursts, and goes on until a clunk
/// arrived (a generous deadline only for a node that sends none). Timing-
/// dependent figures, reported and not checked: frames received, the peer's
/// send gaps, the wait for the node's first frame.
pub fn python_can_and_cantools_drive_the_node(r: &mut Report) -> Outcome {
    let python = std::env::var("DRIVELINE_PEER_PYTHON")
        .map_err(|_| "DRIVELINE_PEER_PYTHON not set (the host side sets it)".to_string())?;
    let dir = scratch("python");
    let peer = ReadyPeer::spawn(
        Command::new(&python)
            .arg(repo().join("tests/vcan/tcu_peer.py"))
            .arg(repo().join("dbc/driveline-hil.dbc"))
            // 2 s of profile (the tip-in and -out are over by 0.73 s), then on
            // until a clunk arrived, within 120 s.
            .args(["vcan0", "2", "120"]),
        "python peer",
    )?;
    let node = match start_node(&dir) {
        Ok(node) => node,
        Err(e) => {
            peer.kill();
            return Err(e);
        }
    };
    let out = peer.go();
    let stats = finish_node(node, &dir)?;
    let out = out?;
    let p: serde_json::Value =
        serde_json::from_slice(&out).map_err(|e| format!("peer JSON: {e}"))?;
    r.say(format!(
        "python peer: {} sent, {} received ({:?}), {} bad CRC, {} bad counter, {} clunks, status {}, \
         longest send gap {} ms, {} s to the node's first frame; node accepted {}, {} frames, {} overruns, {} skipped",
        p["sent"], p["received"], p["by_message"], p["bad_crc"], p["bad_counter"], p["clunks"].as_array().map_or(0, |a| a.len()), p["last_status"],
        p["max_send_gap_ms"], p["waited_for_node_s"], stats["node"]["commands_accepted"], stats["frames"], stats["overruns"], stats["skipped_frames"]
    ));
    if n(&p, &["bad_crc"]) != 0.0 || n(&p, &["bad_counter"]) != 0.0 {
        return Err("the python peer found bad E2E in node frames".into());
    }
    let errors = n(&stats, &["node", "rejected_bad_crc"])
        + n(&stats, &["node", "rejected_wrong_length"])
        + n(&stats, &["node", "rejected_out_of_range"]);
    if errors != 0.0 {
        return Err(format!(
            "the node rejected the python peer's frames: {}",
            stats["node"]
        ));
    }
    // 2 s of profile at one command a 10 ms period, dropping late ones: a
    // peer stuck reading (seen: 1 command in a run) plays no tip-in at all.
    if n(&p, &["sent"]) < 50.0 {
        return Err(format!("the python peer sent {} commands only", p["sent"]));
    }
    if n(&stats, &["node", "commands_accepted"]) < 0.9 * n(&p, &["sent"]) {
        return Err("the node accepted too few of the python commands".into());
    }
    if p["clunks"].as_array().map_or(0, |a| a.len()) == 0 {
        return Err("no clunk events reached the python peer".into());
    }
    // cantools demultiplexed both pages of HIL_ShaftSpeeds, about equally often,
    // and so saw all five speeds.
    let (shaft, wheel) = (
        n(&p, &["speed_pages", "shaft"]),
        n(&p, &["speed_pages", "wheel"]),
    );
    let pages_ok = shaft >= 1.0 && (shaft - wheel).abs() <= 1.0;
    if !pages_ok {
        return Err(format!(
            "speed pages seen by the peer: {}",
            p["speed_pages"]
        ));
    }
    let speeds = p["last_speeds"].as_object().map_or(0, |m| m.len());
    if speeds != 5 {
        return Err(format!(
            "the peer decoded {speeds} speeds: {}",
            p["last_speeds"]
        ));
    }
    Ok(())
}

/// `driveline tcu --sweep-rate` against the node, and `driveline sweep` offline
/// on the same config and rates: the same table format, and the same clunks.
///
/// Speed-independent, always required: the table's manifest equals the
/// offline one, no clunk frame is lost or rejected, the node's record
/// replays to exactly the frames it sent, and the controller's table holds
/// exactly the node's clunk events.
///
/// Timing-dependent: the comparison of each rate's clunks with the offline
/// sweep. The offline sweep gives the node one command per frame; a node that
/// fell behind the controller's wall clock ran catch-up bursts on the newest
/// command, which reshapes the ramps it saw. So the comparison is required
/// only when every frame of the sweep had its own command (the record shows
/// it), and reported otherwise. When required: the double-sided clunks per
/// mesh equal, the single-sided ones within one, and the maximum impact
/// velocity within 15 % when no frame was skipped.
pub fn tcu_sweep_rate_agrees_with_the_offline_sweep(r: &mut Report) -> Outcome {
    let dir = scratch("sweeprate");
    // Like for like: no throttle lag and no engine harmonics (the offline
    // scenario has no lag; the harmonics' phase at tip-in is no controller's
    // to choose). A damped shuffle mode shortens the settling pause (the 2 %
    // second mode sets it then: 1.3 s), and a 5e-5 s step (20 per frame) lets
    // the guest's node keep the wall clock on a loaded host: with 100 steps it
    // skipped a third of its frames there, and a node behind the wall clock
    // holds the tip-in's peak for less simulated time than the controller did.
    let sets = [
        "engine.throttle.lag_s=0.0",
        "engine.harmonics.0.amplitude=0.0",
        "engine.harmonics.1.amplitude=0.0",
        "engine.harmonics.2.amplitude=0.0",
        "damping.first_mode=0.15",
        "solver.step_s=5e-5",
    ];
    let set_args: Vec<&str> = sets.iter().flat_map(|s| ["--set", *s]).collect();
    let config = config(&dir);
    let config = config.to_string_lossy();
    let rates = "800:3000:2";
    // The node waits for the controller without timing out: its command
    // timeout (100 ms) would otherwise ramp the throttle down before the
    // controller's first frame, a tip-out with clunks of its own on a bus the
    // sweep expects clean (seen when the guest started the node quickly).
    let mut node_args = set_args.clone();
    node_args.extend(["--set", "node.command_timeout_s=5"]);
    let rec = dir.join("rec");
    let rec_arg = rec.to_string_lossy().into_owned();
    node_args.extend(["--record", &rec_arg]);
    let node = start_node_with(&dir, "vcan0", &node_args)?;
    let live_dir = dir.join("live");
    let out = Command::new(DRIVELINE)
        .args(["tcu", "--can", "vcan0", "--json", "--config", &config])
        .args(&set_args)
        .args(["--sweep-rate", rates, "--out"])
        .arg(&live_dir)
        .output()
        .map_err(|e| format!("cannot run driveline tcu: {e}"))?;
    let stats = finish_node(node, &dir)?;
    if !out.status.success() {
        return Err(format!(
            "driveline tcu --sweep-rate failed: {}",
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let report: serde_json::Value =
        serde_json::from_slice(&out.stdout).map_err(|e| format!("tcu JSON: {e}"))?;
    let off_dir = dir.join("offline");
    let off = Command::new(DRIVELINE)
        .args(["sweep", "--config", &config])
        .args(&set_args)
        .arg("--param")
        .arg(format!("scenario.tip.rise_rate_nm_per_s={rates}"))
        .arg("--out")
        .arg(&off_dir)
        .output()
        .map_err(|e| format!("cannot run driveline sweep: {e}"))?;
    if !off.status.success() {
        return Err(format!(
            "driveline sweep failed: {}",
            String::from_utf8_lossy(&off.stderr)
        ));
    }
    // What the node did with the commands it got, whatever the guest's speed:
    // its record replays to the frames it sent, and its clunk events are the
    // ones the controller tabulated.
    let replay = Command::new(DRIVELINE)
        .arg("replay")
        .arg(&rec)
        .args(["--config", &config])
        .args(&node_args[..node_args.len() - 2])
        .output()
        .map_err(|e| format!("cannot run driveline replay: {e}"))?;
    let replay_text = String::from_utf8_lossy(&replay.stdout).into_owned();
    if !replay.status.success() || !replay_text.contains("identical to the live run") {
        return Err(format!(
            "the node's record does not replay to what it sent: {replay_text}{}",
            String::from_utf8_lossy(&replay.stderr)
        ));
    }
    let node_events = replay_text
        .lines()
        .next()
        .and_then(|l| l.strip_suffix(" clunk events"))
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|n| n.parse::<u64>().ok())
        .ok_or_else(|| format!("replay summary not understood: {replay_text}"))?;
    // Frames of the sweep that ran on a held command: the node fell behind
    // the controller's wall clock and caught up in bursts, so each burst ran
    // on the newest command and the controller's ramps reached the node
    // reshaped (timing-dependent; 0 when the node keeps up, as on a rig).
    let log = driveline_hil::node::record::read_command_log(&rec).map_err(|e| e.to_string())?;
    let held = match (log.commands.first(), log.commands.last()) {
        (Some(&(first, _)), Some(&(last, _))) => {
            let mut distinct: Vec<u64> = log.commands.iter().map(|&(k, _)| k).collect();
            distinct.dedup();
            (last - first + 1) - distinct.len() as u64
        }
        _ => return Err("the node accepted no command".into()),
    };
    use driveline_hil::offline::calibrate::sweep::read_table;
    // Both read back by the one reader: same columns, manifest and grid.
    let live = read_table(&live_dir).map_err(|e| e.to_string())?;
    let offline = read_table(&off_dir).map_err(|e| e.to_string())?;
    let skipped = n(&stats, &["skipped_frames"]);
    r.say(format!(
        "node: {} frames, {} overruns, {} skipped; controller: {} commands, {} node frames, lost clunk frames {}, warnings {}",
        stats["frames"], stats["overruns"], skipped, report["commands_sent"], report["node_frames"],
        report["lost_clunk_frames"], report["warnings"].as_array().map_or(0, |w| w.len())
    ));
    for (o, l) in offline.rows.iter().zip(&live.rows) {
        let per = |m: &driveline_hil::offline::calibrate::sweep::Metrics| {
            m.per_mesh
                .iter()
                .map(|c| format!("{}/{}", c.0, c.1))
                .collect::<Vec<_>>()
                .join(" ")
        };
        r.say(format!(
            "{} N·m/s: single/double per mesh offline {} live {}; max impact velocity offline {:.4} live {:.4} m/s",
            o.values[0],
            per(&o.metrics),
            per(&l.metrics),
            o.metrics.max_impact_velocity_m_s,
            l.metrics.max_impact_velocity_m_s
        ));
    }
    if live.manifest != offline.manifest {
        return Err(format!(
            "manifests differ: {:?} vs {:?}",
            live.manifest, offline.manifest
        ));
    }
    for k in [
        "lost_clunk_frames",
        "frames_rejected",
        "clunks_before_first_run",
    ] {
        if n(&report, &[k]) != 0.0 {
            return Err(format!("{k} = {} on a clean bus", report[k]));
        }
    }
    let live_events: u64 = live.rows.iter().map(|l| u64::from(l.metrics.events)).sum();
    r.say(format!(
        "node: {node_events} clunk events (replayed), {held} frames on held commands; controller's table: {live_events} events"
    ));
    if live_events != node_events {
        return Err(format!(
            "the controller tabulated {live_events} clunk events, the node made {node_events}"
        ));
    }
    if held > 0 {
        // The offline sweep assumes one command per frame: compared above
        // in the report, required only of a node that kept up.
        r.say(format!(
            "{held} frames ran on held commands: the offline comparison is reported, not required"
        ));
        return Ok(());
    }
    for (o, l) in offline.rows.iter().zip(&live.rows) {
        let rate = o.values[0];
        if o.metrics.events == 0 {
            return Err(format!(
                "{rate} N·m/s: no clunks offline, nothing to compare"
            ));
        }
        if l.metrics.shuffle_p2p_rad_s.is_some() || l.metrics.per_mesh.iter().any(|m| m.2.is_some())
        {
            return Err(format!(
                "{rate} N·m/s: the live table claims unmeasurable figures"
            ));
        }
        // The lash crossings of tip-in and tip-out are the robust events: equal.
        // Single-sided ones are impacts just above the 0.01 m/s threshold, and
        // the guest's node runs most frames late, in catch-up bursts with the
        // newest command, which shifts ramps by a burst; one may come or go.
        let doubles = |m: &driveline_hil::offline::calibrate::sweep::Metrics| {
            m.per_mesh.iter().map(|c| c.1).collect::<Vec<_>>()
        };
        if doubles(&o.metrics) != doubles(&l.metrics) {
            return Err(format!("{rate} N·m/s: double-sided clunks per mesh differ"));
        }
        let singles = |m: &driveline_hil::offline::calibrate::sweep::Metrics| -> i64 {
            m.per_mesh.iter().map(|c| i64::from(c.0)).sum()
        };
        if (singles(&o.metrics) - singles(&l.metrics)).abs() > 1 {
            return Err(format!(
                "{rate} N·m/s: single-sided clunks differ by more than one"
            ));
        }
        let (vo, vl) = (
            o.metrics.max_impact_velocity_m_s,
            l.metrics.max_impact_velocity_m_s,
        );
        // Measured in the guest: 0.5-11 % apart over three runs (in lock-step: 2e-4).
        // A node that skipped frames fell behind the wall clock, and its hold
        // at the peak was shorter than the run's: velocities are then not comparable.
        if skipped == 0.0 && (vo - vl).abs() > 0.15 * vo {
            return Err(format!(
                "{rate} N·m/s: max impact velocity {vl} m/s live vs {vo} offline"
            ));
        }
    }
    if skipped > 0.0 {
        r.say(format!(
            "the node skipped {skipped} frames (fell behind the wall clock): velocities not compared"
        ));
    }
    Ok(())
}
