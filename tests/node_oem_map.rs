//! The node on an OEM matrix, end to end and offline: the real-time core
//! runs the shipped bench config `hil-configs/bench/vw_mqb.toml` (the
//! paper's vehicle, the node standing in for the engine and brake ECUs of
//! opendbc's `vw_mqb.dbc`, with the restbus of the absent ones) against a
//! DSG controller whose `Getriebe_11` frames opendbc's own CANPacker packs,
//! with its Volkswagen CRC and counter: a torque limit, a frame with a
//! corrupted CRC and a silence longer than the timeout.
//!
//! Every frame the node sends is then decoded by opendbc's parser (checksum,
//! counter sequence, cycle time, values against the node's own quantities)
//! and by cantools (the same values from a second, independent parser); the
//! torque limit must reach the engine, the bad CRC must be counted and
//! survived, the silence must put the node in command timeout and back; the
//! loop must not allocate; and the accepted commands must replay to the
//! same frames bit for bit.
//!
//! The bus is the core's own interface here (no sockets: the vcan suite does
//! the same over a kernel bus), so cycle times are checked exactly, in
//! frames.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command as Process;

#[path = "support/counting_alloc.rs"]
mod counting_alloc;
#[path = "support/python_venv.rs"]
mod python_venv;

use driveline_hil::can::map::compile::DBC_PATH_ENV;
use driveline_hil::can::map::{CompiledMap, TxTrigger};
use driveline_hil::can::{CanFrame, NodeState};
use driveline_hil::node::record::{CommandLog, RecordHeader};
use driveline_hil::node::{replay, NodeCore, NodeSink};
use driveline_hil::quantity::{Quantity, QuantityValues};

const FRAMES: u64 = 1900;
/// The controller's torque limit, N·m, and when it is active (frames).
const LIMIT_NM: f64 = 80.0;
const LIMIT: std::ops::Range<u64> = 300..600;
/// The controller falls silent (longer than Getriebe_11's 100 ms timeout).
const SILENCE: std::ops::Range<u64> = 1200..1400;
/// The command frame whose CRC the bench corrupts.
const BAD_CRC_AT: u64 = 1000;

fn opendbc_dir(python: &Path) -> PathBuf {
    let out = Process::new(python)
        .args([
            "-c",
            "import opendbc, os; print(os.path.join(os.path.dirname(opendbc.__file__), 'dbc'))",
        ])
        .output()
        .expect("python");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(String::from_utf8(out.stdout).unwrap().trim())
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(text: &str) -> Vec<u8> {
    (0..text.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&text[i..i + 2], 16).unwrap())
        .collect()
}

/// The controller's frames, packed by opendbc: `(frame index, frame)`.
fn controller_frames(python: &Path) -> Vec<(u64, CanFrame)> {
    let mut lines = String::new();
    let mut at = Vec::new();
    let mut sent = 0u32;
    for k in (0..FRAMES).step_by(10) {
        if SILENCE.contains(&k) {
            continue;
        }
        let active = LIMIT.contains(&k);
        lines.push_str(&format!(
            "Getriebe_11\t{{\"GE_MMom_Soll_02\": {}, \"GE_MMom_Status_02\": {}, \"COUNTER_DISABLED\": {}}}\n",
            if active { LIMIT_NM } else { 0.0 },
            u8::from(active),
            sent % 16
        ));
        at.push(k);
        sent += 1;
    }
    let out = python_venv::run_script(
        python,
        "opendbc/decode.py",
        &["vw_mqb", "pack"],
        lines.as_bytes(),
    );
    let out = String::from_utf8(out).unwrap();
    out.lines()
        .zip(at)
        .map(|(line, k)| {
            let (id, payload) = line.split_once('\t').unwrap();
            let mut data = unhex(payload);
            if k == BAD_CRC_AT {
                data[3] ^= 0x10;
            }
            let id = u16::from_str_radix(id, 16).unwrap();
            (k, CanFrame::new(id, &data).unwrap())
        })
        .collect()
}

/// Collects what the core sends, into vectors reserved before the loop.
struct Collect {
    frame: u64,
    sent: Vec<(u64, CanFrame)>,
    accepted: Vec<(u64, CanFrame)>,
}

impl NodeSink for Collect {
    fn send(&mut self, frame: CanFrame) {
        self.sent.push((self.frame, frame));
    }
    fn accepted(&mut self, frame_index: u64, frame: &CanFrame) {
        self.accepted.push((frame_index, *frame));
    }
}

#[test]
fn the_node_drives_a_dsg_controller_on_vw_mqb() {
    let Some(opendbc) = python_venv::venv_python("opendbc") else {
        return;
    };
    let cantools = python_venv::venv_python("cantools");
    let dbc_dir = opendbc_dir(&opendbc);
    // The only test in this binary, so setting the variable races nothing.
    std::env::set_var(DBC_PATH_ENV, &dbc_dir);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cfg = driveline_hil::config::load(&root.join("hil-configs/bench/vw_mqb.toml"), &[])
        .unwrap_or_else(|e| panic!("{e}"));
    let compiled = CompiledMap::for_config(&cfg).unwrap_or_else(|e| panic!("{e}"));
    assert!(compiled.warnings.is_empty(), "{:?}", compiled.warnings);
    let map = compiled.map;
    assert!(
        map.tx.iter().any(|m| m.restbus),
        "the bench sends a restbus"
    );
    assert!(
        map.wall_clock_ids().is_empty(),
        "no MQB message carries a wall-clock measurement"
    );

    // The run, allocation-free inside the loop.
    let commands = controller_frames(&opendbc);
    let mut core = NodeCore::new(&cfg, map.clone()).unwrap();
    let mut sink = Collect {
        frame: 0,
        sent: Vec::with_capacity(40 * FRAMES as usize),
        accepted: Vec::with_capacity(commands.len()),
    };
    let mut quantities = vec![QuantityValues::default(); FRAMES as usize];
    let mut states = vec![NodeState::Starting; FRAMES as usize];
    let ((), allocations) = counting_alloc::allocations_in(|| {
        let mut next = 0;
        for k in 0..FRAMES {
            sink.frame = k;
            while let Some((at, f)) = commands.get(next) {
                if *at != k {
                    break;
                }
                core.receive(f, &mut sink);
                next += 1;
            }
            core.run_frame(true, &mut sink);
            quantities[k as usize] = *core.quantities();
            states[k as usize] = core.state();
        }
    });
    assert_eq!(allocations, 0, "the loop allocated {allocations} times");

    // Commands: the corrupted frame refused, and the one after it too (its
    // counter skips the lost one's); every other accepted; one timeout.
    let c = core.counters();
    assert_eq!(c.rejected_bad_crc, 1, "{c:?}");
    assert_eq!(c.rejected_skipped_counter, 1, "{c:?}");
    assert_eq!(c.e2e_errors(), 2, "{c:?}");
    assert_eq!(c.commands_accepted, commands.len() as u64 - 2, "{c:?}");
    assert_eq!(c.command_timeouts, 1, "{c:?}");
    assert_eq!(states[250], NodeState::Running);
    assert_eq!(
        states[BAD_CRC_AT as usize + 5],
        NodeState::Running,
        "a bad CRC is survived"
    );
    // The last frame before the silence counts from frame 1190; 100 ms later it times out.
    assert_eq!(states[1289], NodeState::Running);
    assert_eq!(states[1290], NodeState::CommandTimeout);
    assert_eq!(states[1399], NodeState::CommandTimeout);
    assert_eq!(states[1401], NodeState::Running);

    // The torque: the driver's profile (140 N·m held from 0.165 s), limited
    // to 80 N·m while the request is active, the profile again after it.
    let torque = |k: usize| quantities[k].get(Quantity::EngineTorque);
    assert!((torque(290) - 140.0).abs() < 0.5, "{}", torque(290));
    assert!((torque(590) - LIMIT_NM).abs() < 0.5, "{}", torque(590));
    assert!(torque(660) > 130.0, "{}", torque(660));
    // Front-wheel drive: front wheels on the wheel coordinate, rear ones roll.
    let q = &quantities[500];
    assert_eq!(
        q.get(Quantity::WheelSpeedFrontLeft),
        q.get(Quantity::WheelSpeed)
    );
    let rolling = q.get(Quantity::VehicleSpeed) / cfg.node.tyre_radius_m;
    assert_eq!(q.get(Quantity::WheelSpeedRearRight), rolling);

    // Every node frame through opendbc's parser.
    let lines: String = sink
        .sent
        .iter()
        .map(|(_, f)| format!("{:X}\t{}\n", f.id(), hex(f.data())))
        .collect();
    let out = python_venv::run_script(&opendbc, "opendbc/decode.py", &["vw_mqb"], lines.as_bytes());
    let decoded: Vec<serde_json::Value> = String::from_utf8(out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(decoded.len(), sink.sent.len());
    let mut by_message: BTreeMap<String, Vec<(u64, &serde_json::Value)>> = BTreeMap::new();
    for ((k, _), d) in sink.sent.iter().zip(&decoded) {
        let name = d["message"].as_str().unwrap().to_owned();
        if d["checksum_ok"].is_boolean() {
            assert_eq!(
                d["checksum_ok"], true,
                "{name} at frame {k}: opendbc refuses its CRC"
            );
        }
        by_message.entry(name).or_default().push((*k, d));
    }
    for m in &map.tx {
        assert_eq!(m.trigger, TxTrigger::Cycle);
        let frames = by_message
            .get(&m.name)
            .unwrap_or_else(|| panic!("{} never sent", m.name));
        // The cycle, exactly (in frames of 1 ms), from frame 0.
        let cycle = m.cycle_ms.round() as u64;
        assert_eq!(frames.len() as u64, FRAMES.div_ceil(cycle), "{}", m.name);
        for (i, (k, _)) in frames.iter().enumerate() {
            assert_eq!(*k, i as u64 * cycle, "{} frame {i}", m.name);
        }
        // The counter: consecutive, modulo 16, in opendbc's own reading.
        if m.counter.is_some() {
            let field = ["COUNTER".to_owned(), format!("{}_BZ", m.name)]
                .into_iter()
                .find(|n| frames[0].1["signals"].get(n).is_some())
                .unwrap_or_else(|| panic!("{}: no counter in opendbc's decode", m.name));
            for (i, (_, d)) in frames.iter().enumerate() {
                let got = d["signals"][&field].as_f64().unwrap();
                assert_eq!(got, (i % 16) as f64, "{}.{field} at its frame {i}", m.name);
            }
        }
        // The values: what the node's quantities were at that frame.
        for (k, d) in frames {
            for s in &m.pages[0].signals {
                let (lo, hi) = s.layout.physical_range();
                let want = (quantities[*k as usize].get(s.quantity) * s.from_si).clamp(lo, hi);
                let got = d["signals"][&s.name].as_f64().unwrap();
                assert!(
                    (got - want).abs() <= s.layout.factor().abs() / 2.0 + 1e-9,
                    "{}.{} at frame {k}: opendbc decodes {got}, the node had {want}",
                    m.name,
                    s.name
                );
            }
        }
    }

    // The same frames through cantools: the same values.
    if let Some(cantools) = cantools {
        let request = serde_json::json!({
            "dbc": dbc_dir.join("vw_mqb.dbc"),
            "frames": sink.sent.iter().map(|(_, f)| format!("{:X}#{}", f.id(), hex(f.data()))).collect::<Vec<_>>(),
        });
        let out = python_venv::run_script(
            &cantools,
            "cantools/decode.py",
            &[],
            request.to_string().as_bytes(),
        );
        let theirs: Vec<serde_json::Value> = serde_json::from_slice(&out).unwrap();
        assert_eq!(theirs.len(), decoded.len());
        for (i, (a, b)) in decoded.iter().zip(&theirs).enumerate() {
            assert_eq!(a["message"], b["message"], "frame {i}");
            let (sa, sb) = (
                a["signals"].as_object().unwrap(),
                b["signals"].as_object().unwrap(),
            );
            for (name, v) in sb {
                let (x, y) = (sa[name].as_f64().unwrap(), v.as_f64().unwrap());
                assert!(
                    (x - y).abs() <= 1e-9 * x.abs().max(1.0),
                    "frame {i} {}.{name}: opendbc {x}, cantools {y}",
                    a["message"]
                );
            }
        }
    }

    // Replay of the accepted commands: the same frames, bit for bit.
    let log = CommandLog {
        header: RecordHeader {
            config: cfg.name.clone(),
            steps_per_frame: cfg.node.steps_per_frame,
            frame_period_s: cfg.node.frame_period_s,
            step_s: cfg.solver.step_s,
            scheme: cfg.solver.scheme.name().to_owned(),
        },
        commands: sink.accepted.clone(),
        quiet: Vec::new(),
        frames: Some(FRAMES),
    };
    let again = replay::replay(&cfg, map, &log, None).unwrap();
    assert_eq!(again.sent.len(), sink.sent.len());
    assert!(again.sent == sink.sent, "the replay sends other frames");

    // And as a user runs it: `driveline run` on the bench config (the
    // in-process controller speaks the map too), recorded, then replayed.
    let bin = env!("CARGO_BIN_EXE_driveline");
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let config = root.join("hil-configs/bench/vw_mqb.toml");
    let run = |args: &[&str]| {
        let out = Process::new(bin)
            .args(args)
            .env(DBC_PATH_ENV, &dbc_dir)
            .output()
            .unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.status.success(), "driveline {args:?}: {text}");
        text
    };
    let config = config.to_str().unwrap();
    let text = run(&[
        "run",
        "--config",
        config,
        "--priority",
        "0",
        "--no-telemetry",
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(text.contains("vw_mqb.toml"), "says which map: {text}");
    assert!(
        text.contains("crc 0 repeated 0 skipped 0 range 0"),
        "{text}"
    );
    assert!(text.contains("timeouts 0"), "{text}");
    let replay = run(&["replay", "--config", config, rec.to_str().unwrap()]);
    assert!(replay.contains("identical to the live run"), "{replay}");
    // `map check` on the config lists the restbus with the rest.
    let check = run(&["map", "check", "--config", config]);
    assert!(check.contains("restbus Airbag_01 040"), "{check}");
    assert!(check.contains("receive Getriebe_11"), "{check}");
}
