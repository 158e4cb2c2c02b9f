//! The node on OEM matrices over a kernel bus: the shipped Volkswagen MQB
//! and Toyota benches (`hil-configs/bench/vw_mqb.toml`,
//! `toyota_prius.toml`; opendbc's DBCs named through `DRIVELINE_DBC_PATH`,
//! as a user's would be) against a peer built on opendbc's own packer and
//! parser, and MQB against `driveline tcu` on the same map.
//!
//! What "decoded values against the offline run of the same commands"
//! comes to here: the frames the peer received are the start of the node's
//! `tx.log`, frame for frame (nothing lost or changed on the bus), and the node's
//! record of the commands it accepted replays offline to that `tx.log` bit
//! for bit; opendbc and cantools then decode the received frames to the
//! same values.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use crate::harness::{
    finish_node, n, replay_matches, repo, scratch_dir_extending, start_node_with, ReadyPeer,
    DRIVELINE,
};
use crate::{Outcome, Report};

/// The Python of tests/opendbc/requirements.txt (set by the host side).
pub const OPENDBC_PYTHON: &str = "DRIVELINE_OPENDBC_PYTHON";

/// A bench (`hil-configs/bench/NAME`) as the guest runs it: on vcan0, with
/// the guest's step, and a command timeout of 5 s, so that the node waits
/// for its controller without timing out before the first frame (and a
/// guest freeze longer than the map's 100 ms is no timeout: the offline
/// test covers those). In the config, not a `--set`, so that the replay
/// runs with it too.
fn bench_dir(name: &str, bench: &str) -> PathBuf {
    scratch_dir_extending(
        name,
        &format!("hil-configs/bench/{bench}"),
        &format!(
            "{}[node]\ncan = \"vcan0\"\ncommand_timeout_s = 5.0\n",
            crate::harness::GUEST_OVERRIDES
        ),
    )
}

fn python(var: &str) -> Result<String, String> {
    std::env::var(var).map_err(|_| format!("{var} not set (the host side sets it)"))
}

/// The node's sent frames from its `tx.log`: `(id, payload)`.
fn tx_log(dir: &Path) -> Result<Vec<(u32, Vec<u8>)>, String> {
    let frames = driveline_hil::node::record::read_candump_log(&dir.join("rec/tx.log"))
        .map_err(|e| e.to_string())?;
    Ok(frames
        .into_iter()
        .map(|(_, _, f)| (f.id(), f.data().to_vec()))
        .collect())
}

/// What the opendbc peer case checks, per vehicle.
struct PeerCase {
    /// The bench config and opendbc's name of its DBC.
    bench: &'static str,
    dbc: &'static str,
    /// The peer's command (see tests/vcan/opendbc_peer.py).
    command: serde_json::Value,
    /// The node counter the corrupted command must be counted under.
    rejected_as: &'static str,
    /// Whether the frame after the corrupted one is refused too (its
    /// counter skips the refused one's).
    skips_after: bool,
}

/// A run of the opendbc peer against the node: every frame of the node
/// carries opendbc's checksum and an unbroken counter at its cycle (median
/// gap within ±20 %), the corrupted command is counted and survived,
/// nothing is lost while the peer listens, the record replays to what the
/// node sent, and cantools decodes the frames to opendbc's values. Returns
/// opendbc's decoding of the frames.
fn opendbc_peer_run(case: &PeerCase, r: &mut Report) -> Result<Vec<serde_json::Value>, String> {
    let py = python(OPENDBC_PYTHON)?;
    let dir = bench_dir(&format!("opendbc-{}", case.dbc), case.bench);
    let frames_out = dir.join("peer-frames.txt");
    let peer = ReadyPeer::spawn(
        Command::new(&py)
            .arg(repo().join("tests/vcan/opendbc_peer.py"))
            .args([case.dbc, "vcan0", "2.0", &case.command.to_string()])
            .arg(&frames_out),
        "opendbc peer",
    )?;
    let rec = dir.join("rec").to_string_lossy().into_owned();
    let node = match start_node_with(&dir, "vcan0", &["--record", &rec]) {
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
        "opendbc peer: {} sent (corrupted {}), {} received, {} s to the node's first frame; \
         node accepted {}, {} {}, {} frames, {} overruns, {} skipped",
        p["sent"],
        p["corrupted"],
        p["received"],
        p["waited_for_node_s"],
        stats["node"]["commands_accepted"],
        case.rejected_as,
        stats["node"][case.rejected_as],
        stats["frames"],
        stats["overruns"],
        stats["skipped_frames"]
    ));
    let by = p["by_message"]
        .as_object()
        .ok_or("the peer saw no message of the node")?;
    for (name, m) in by {
        r.say(format!(
            "  {name:<18} {} frames, checksums checked {} (bad {}), counter breaks {}, gaps {}",
            m["frames"], m["checked_checksum"], m["bad_checksum"], m["bad_counter"], m["gap_ms"]
        ));
    }

    // Every message of the map arrived, with opendbc's checksum, an unbroken
    // counter and its cycle.
    let cfg = driveline_hil::config::load(&crate::harness::config(&dir), &[])
        .map_err(|e| e.to_string())?;
    let map = driveline_hil::can::map::CompiledMap::for_config(&cfg)
        .map_err(|e| e.to_string())?
        .map;
    let mut checked = 0.0;
    for m in &map.tx {
        let seen = &by[&m.name];
        if n(seen, &["frames"]) < 10.0 {
            return Err(format!(
                "{}: {} frames reached the peer",
                m.name, seen["frames"]
            ));
        }
        if n(seen, &["bad_checksum"]) != 0.0 || n(seen, &["bad_counter"]) != 0.0 {
            return Err(format!(
                "{}: opendbc finds bad checksums or counters: {seen}",
                m.name
            ));
        }
        checked += n(seen, &["checked_checksum"]);
        let median = n(seen, &["gap_ms", "median"]);
        if (median - m.cycle_ms).abs() > 0.2 * m.cycle_ms {
            return Err(format!(
                "{}: median gap {median} ms, cycle {} ms (±20 %)",
                m.name, m.cycle_ms
            ));
        }
    }
    if checked < 100.0 {
        return Err(format!("opendbc checked only {checked} checksums"));
    }
    // The corrupted command counted, the rest accepted; no timeout.
    if n(&stats, &["node", case.rejected_as]) != 1.0 || p["corrupted"].is_null() {
        return Err(format!("the corrupted command: {}", stats["node"]));
    }
    let refused = 1.0 + f64::from(u8::from(case.skips_after));
    let sent = n(&p, &["sent"]);
    if sent < 100.0 || n(&stats, &["node", "commands_accepted"]) < 0.9 * (sent - refused) {
        return Err(format!("{sent} sent, node: {}", stats["node"]));
    }
    // Nothing lost or changed while the peer listened: its frames are the
    // node's tx.log, frame for frame. The node goes on sending after the
    // peer stops listening, until it is stopped: the peer's frames are the
    // start of its tx.log.
    let peer_frames: Vec<(u32, Vec<u8>)> = std::fs::read_to_string(&frames_out)
        .map_err(|e| e.to_string())?
        .lines()
        .map(|l| {
            let mut f = l.split(' ').skip(1);
            let id = u32::from_str_radix(f.next().unwrap_or(""), 16).unwrap_or(u32::MAX);
            let hex = f.next().unwrap_or("");
            let data = (0..hex.len())
                .step_by(2)
                .filter_map(|i| u8::from_str_radix(&hex[i..i + 2], 16).ok())
                .collect();
            (id, data)
        })
        .collect();
    let node_frames = tx_log(&dir)?;
    if peer_frames.len() > node_frames.len() || peer_frames[..] != node_frames[..peer_frames.len()]
    {
        let first = peer_frames
            .iter()
            .zip(&node_frames)
            .position(|(a, b)| a != b);
        return Err(format!(
            "the peer received {} frames, the node sent {}; first difference at {first:?} (none: the peer has more)",
            peer_frames.len(),
            node_frames.len()
        ));
    }
    replay_matches(&dir, r)?;
    decoders_agree(case.dbc, &frames_out, r)
}

/// opendbc's packer and parser as the DSG controller on the MQB bench: its
/// Getriebe_11 limits the torque to 20 N·m over 0.3–0.6 s (below the
/// cruise's 30: the node's profile runs from its own start, which comes
/// before the peer's by the peer's wait for the node's first frame, so only
/// a limit below the cruise binds whatever the phase), and one frame has a
/// payload bit flipped after packing (a bad Volkswagen CRC, and the next
/// frame's counter skips it). The limit must reach the engine's Motor_11.
pub fn opendbc_peer_drives_the_node_on_vw_mqb(r: &mut Report) -> Outcome {
    let decoded = opendbc_peer_run(
        &PeerCase {
            bench: "vw_mqb.toml",
            dbc: "vw_mqb",
            command: serde_json::json!({
                "message": "Getriebe_11",
                "counter": "COUNTER_DISABLED",
                "default": {"GE_MMom_Soll_02": 0.0, "GE_MMom_Status_02": 0},
                "windows": [{"from": 0.3, "to": 0.6,
                             "signals": {"GE_MMom_Soll_02": 20.0, "GE_MMom_Status_02": 1}}],
                "corrupt": {"at": 1.0, "byte": 3, "xor": 16},
            }),
            rejected_as: "rejected_bad_crc",
            skips_after: true,
        },
        r,
    )?;
    // Motor_11's actual torque, in opendbc's reading, held the cruise's
    // 30 N·m and the limit's 20 N·m (each for many frames: the lag settles
    // in 0.1 s, the limit lasts 0.3 s).
    let torques: Vec<f64> = decoded
        .iter()
        .filter(|d| d["message"] == "Motor_11")
        .filter_map(|d| d["signals"]["MO_Mom_Ist_Summe"].as_f64())
        .collect();
    let near = |nm: f64| torques.iter().filter(|t| (*t - nm).abs() <= 0.5).count();
    r.say(format!(
        "Motor_11: {} frames at the 30 N·m cruise, {} at the 20 N·m limit",
        near(30.0),
        near(20.0)
    ));
    if near(30.0) < 5 || near(20.0) < 5 {
        return Err("the engine torque never held the cruise and the limit".into());
    }
    Ok(())
}

/// The same on the Toyota bench: the pedal (GAS_PEDAL, packed by opendbc)
/// tips in from 20 % to 80 % over 0.3–0.8 s, and one frame carries a pedal
/// of raw 255, beyond the DBC's [0|1] (GAS_PEDAL has no checksum in this
/// matrix: a range error is what a corrupted frame can show). The tip-in
/// must show in POWERTRAIN's engine speed.
pub fn opendbc_peer_drives_the_node_on_toyota(r: &mut Report) -> Outcome {
    let decoded = opendbc_peer_run(
        &PeerCase {
            bench: "toyota_prius.toml",
            dbc: "toyota_prius_2010_pt",
            command: serde_json::json!({
                "message": "GAS_PEDAL",
                "counter": null,
                "default": {"GAS_PEDAL": 0.2},
                "windows": [{"from": 0.3, "to": 0.8, "signals": {"GAS_PEDAL": 0.8}}],
                "corrupt": {"at": 1.2, "byte": 2, "set": 255},
            }),
            rejected_as: "rejected_out_of_range",
            skips_after: false,
        },
        r,
    )?;
    let rpm: Vec<f64> = decoded
        .iter()
        .filter(|d| d["message"] == "POWERTRAIN")
        .filter_map(|d| d["signals"]["ENGINE_RPM"].as_f64())
        .collect();
    let (lo, hi) = rpm
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(*v), b.max(*v))
        });
    r.say(format!(
        "POWERTRAIN: {} frames, engine {lo}–{hi} rpm",
        rpm.len()
    ));
    // 0.5 s at 112.5 N·m instead of the cruise's 30 accelerates the car.
    if rpm.is_empty() || hi - lo < 20.0 {
        return Err(format!(
            "the tip-in does not show in the engine speed: {lo}–{hi} rpm"
        ));
    }
    Ok(())
}

/// opendbc's parser and cantools decode the received frames to the same
/// values; returns opendbc's decoding.
fn decoders_agree(
    dbc_name: &str,
    frames: &Path,
    r: &mut Report,
) -> Result<Vec<serde_json::Value>, String> {
    let opendbc = python(OPENDBC_PYTHON)?;
    let cantools = python("DRIVELINE_PEER_PYTHON")?;
    let text = std::fs::read_to_string(frames).map_err(|e| e.to_string())?;
    let lines: String = text
        .lines()
        .filter_map(|l| {
            let mut f = l.split(' ').skip(1);
            Some(format!("{}\t{}\n", f.next()?, f.next()?))
        })
        .collect();
    let run = |py: &str, script: &str, args: &[&str], input: &[u8]| -> Result<Vec<u8>, String> {
        let mut child = Command::new(py)
            .arg(repo().join("tests").join(script))
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("{script}: {e}"))?;
        child
            .stdin
            .take()
            .expect("piped")
            .write_all(input)
            .map_err(|e| e.to_string())?;
        let out = child.wait_with_output().map_err(|e| e.to_string())?;
        if !out.status.success() {
            return Err(format!(
                "{script}: {}",
                String::from_utf8_lossy(&out.stderr)
            ));
        }
        Ok(out.stdout)
    };
    let ours = run(&opendbc, "opendbc/decode.py", &[dbc_name], lines.as_bytes())?;
    let ours: Vec<serde_json::Value> = String::from_utf8_lossy(&ours)
        .lines()
        .map(|l| serde_json::from_str(l).map_err(|e| e.to_string()))
        .collect::<Result<_, _>>()?;
    let dbc = std::env::var("DRIVELINE_DBC_PATH").map_err(|e| e.to_string())?;
    let request = serde_json::json!({
        "dbc": Path::new(&dbc).join(format!("{dbc_name}.dbc")),
        "frames": lines.lines().map(|l| l.replace('\t', "#")).collect::<Vec<_>>(),
    });
    let theirs = run(
        &cantools,
        "cantools/decode.py",
        &[],
        request.to_string().as_bytes(),
    )?;
    let theirs: Vec<serde_json::Value> =
        serde_json::from_slice(&theirs).map_err(|e| e.to_string())?;
    if ours.len() != theirs.len() {
        return Err(format!(
            "opendbc decoded {}, cantools {}",
            ours.len(),
            theirs.len()
        ));
    }
    let mut values = 0;
    for (i, (a, b)) in ours.iter().zip(&theirs).enumerate() {
        let (sa, sb) = (a["signals"].as_object(), b["signals"].as_object());
        let (Some(sa), Some(sb)) = (sa, sb) else {
            return Err(format!("frame {i}: no signals"));
        };
        for (name, v) in sb {
            let (x, y) = (
                sa[name].as_f64().unwrap_or(f64::NAN),
                v.as_f64().unwrap_or(f64::NAN),
            );
            if (x - y).abs() > 1e-9 * x.abs().max(1.0) {
                return Err(format!(
                    "frame {i} {}.{name}: opendbc {x}, cantools {y}",
                    a["message"]
                ));
            }
            values += 1;
        }
    }
    r.say(format!(
        "opendbc and cantools agree on {values} values of {} frames",
        ours.len()
    ));
    Ok(ours)
}

/// `driveline tcu` on the MQB map: its Getriebe_11 with a torque request
/// and one bad CRC the Volkswagen way; every node frame passes its checks
/// by the same map, at its cycle.
pub fn driveline_tcu_speaks_the_mqb_map(r: &mut Report) -> Outcome {
    let dir = bench_dir("tcu-mqb", "vw_mqb.toml");
    let rec = dir.join("rec").to_string_lossy().into_owned();
    let node = start_node_with(&dir, "vcan0", &["--record", &rec])?;
    let config = crate::harness::config(&dir);
    let out = Command::new(DRIVELINE)
        .args([
            "tcu",
            "--can",
            "vcan0",
            "--json",
            "--duration",
            "2",
            "--linger",
            "0.3",
        ])
        .arg("--config")
        .arg(&config)
        .args(["--torque-request", "0.3:0.6:20", "--bad-crc", "1.0:1.0"])
        .output()
        .map_err(|e| format!("cannot run driveline tcu: {e}"));
    let stats = finish_node(node, &dir)?;
    let out = out?;
    if !out.status.success() {
        return Err(format!(
            "driveline tcu failed: {}",
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let s: serde_json::Value =
        serde_json::from_slice(&out.stdout).map_err(|e| format!("tcu JSON: {e}"))?;
    r.say(format!(
        "tcu: {} sent, {} node frames received ({} rejected); node accepted {}, rejected CRC {}",
        s["commands_sent"],
        s["frames_received"],
        s["frames_rejected"],
        stats["node"]["commands_accepted"],
        stats["node"]["rejected_bad_crc"]
    ));
    let messages = s["messages"]
        .as_array()
        .ok_or("no messages in the summary")?;
    for m in messages {
        r.say(format!(
            "  {:<18} {} frames, {} rejected, gaps {}–{} ms",
            m["name"].as_str().unwrap_or("?"),
            m["frames"],
            m["rejected"],
            m["min_gap_ms"],
            m["max_gap_ms"]
        ));
        if n(m, &["frames"]) < 10.0 || n(m, &["rejected"]) != 0.0 {
            return Err(format!("node message as the tcu saw it: {m}"));
        }
    }
    if n(&s, &["frames_rejected"]) != 0.0 {
        return Err("the tcu refused node frames".into());
    }
    if n(&stats, &["node", "rejected_bad_crc"]) != 1.0 {
        return Err(format!("the bad CRC: {}", stats["node"]));
    }
    if n(&s, &["last_values", "engine_torque"]).is_nan() {
        return Err(format!("no engine torque: {}", s["last_values"]));
    }
    replay_matches(&dir, r)
}
