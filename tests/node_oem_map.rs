//! The node on OEM matrices, end to end and offline: the real-time core
//! runs the shipped bench configs `hil-configs/bench/vw_mqb.toml` (the
//! node standing in for the engine and brake ECUs of opendbc's
//! `vw_mqb.dbc`, with the restbus of the absent ones) and
//! `hil-configs/bench/toyota_prius.toml` (`toyota_prius_2010_pt.dbc`:
//! Motorola signals, Toyota checksum), against a controller whose frames
//! opendbc's own CANPacker packs, with the OEM's checksum and counter: on
//! MQB a torque limit, a frame with a corrupted CRC and a silence longer
//! than the timeout; on Toyota a pedal tip-in and a pedal beyond its range.
//!
//! Every frame the node sends is then decoded by opendbc's parser (checksum,
//! counter sequence, cycle time, values against the node's own quantities)
//! and by cantools (the same values from a second, independent parser); the
//! commands must reach the engine, the bad frames must be counted and
//! survived, the silence must put the node in command timeout and back; the
//! loop must not allocate; and the accepted commands must replay to the
//! same frames bit for bit, offline and through `driveline run --record` /
//! `driveline replay` as a user runs them.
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
use driveline_hil::config::RunConfig;
use driveline_hil::node::record::{CommandLog, RecordHeader};
use driveline_hil::node::{replay, NodeCore, NodeCounters, NodeSink};
use driveline_hil::quantity::{Quantity, QuantityValues};

const FRAMES: u64 = 1900;

/// The Pythons and opendbc's DBC directory.
struct Peers {
    opendbc: PathBuf,
    cantools: Option<PathBuf>,
    dbc_dir: PathBuf,
}

fn peers() -> Option<Peers> {
    static SET: std::sync::Once = std::sync::Once::new();
    let opendbc = python_venv::venv_python("opendbc")?;
    let cantools = python_venv::venv_python("cantools");
    let dbc_dir = python_venv::opendbc_dbc_dir(&opendbc);
    // Where a user's shell would name it; set once, before any test reads it.
    SET.call_once(|| std::env::set_var(DBC_PATH_ENV, &dbc_dir));
    Some(Peers {
        opendbc,
        cantools,
        dbc_dir,
    })
}

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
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

/// The bench config and its compiled map.
fn bench(name: &str) -> (RunConfig, CompiledMap) {
    let cfg = driveline_hil::config::load(&root().join("hil-configs/bench").join(name), &[])
        .unwrap_or_else(|e| panic!("{e}"));
    let compiled = CompiledMap::for_config(&cfg).unwrap_or_else(|e| panic!("{e}"));
    assert!(compiled.warnings.is_empty(), "{:?}", compiled.warnings);
    (cfg, compiled.map)
}

/// Packs `(frame index, message, signals as JSON)` with opendbc's CANPacker.
fn pack(p: &Peers, dbc: &str, messages: &[(u64, &str, String)]) -> Vec<(u64, CanFrame)> {
    let lines: String = messages
        .iter()
        .map(|(_, m, json)| format!("{m}\t{json}\n"))
        .collect();
    let out = python_venv::run_script(
        &p.opendbc,
        "opendbc/decode.py",
        &[dbc, "pack"],
        lines.as_bytes(),
    );
    String::from_utf8(out)
        .unwrap()
        .lines()
        .zip(messages)
        .map(|(line, (k, _, _))| {
            let (id, payload) = line.split_once('\t').unwrap();
            let id = u16::from_str_radix(id, 16).unwrap();
            (*k, CanFrame::new(id, &unhex(payload)).unwrap())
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

/// One offline run of the core on `commands`.
struct Run {
    sent: Vec<(u64, CanFrame)>,
    accepted: Vec<(u64, CanFrame)>,
    quantities: Vec<QuantityValues>,
    states: Vec<NodeState>,
    counters: NodeCounters,
}

fn run_core(cfg: &RunConfig, map: &CompiledMap, commands: &[(u64, CanFrame)]) -> Run {
    let mut core = NodeCore::new(cfg, map.clone()).unwrap();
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
    Run {
        sent: sink.sent,
        accepted: sink.accepted,
        quantities,
        states,
        counters: core.counters(),
    }
}

/// Every node frame through opendbc's parser and cantools: checksums, counter
/// sequences, cycles and values. Returns how many checksums opendbc checked.
fn check_node_frames(p: &Peers, dbc: &str, map: &CompiledMap, run: &Run) -> usize {
    let lines: String = run
        .sent
        .iter()
        .map(|(_, f)| format!("{:X}\t{}\n", f.id(), hex(f.data())))
        .collect();
    let out = python_venv::run_script(&p.opendbc, "opendbc/decode.py", &[dbc], lines.as_bytes());
    let decoded: Vec<serde_json::Value> = String::from_utf8(out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(decoded.len(), run.sent.len());
    let mut by_message: BTreeMap<String, Vec<(u64, &serde_json::Value)>> = BTreeMap::new();
    let mut checksums = 0;
    for ((k, _), d) in run.sent.iter().zip(&decoded) {
        let name = d["message"].as_str().unwrap().to_owned();
        if d["checksum_ok"].is_boolean() {
            assert_eq!(
                d["checksum_ok"], true,
                "{name} at frame {k}: opendbc refuses its checksum"
            );
            checksums += 1;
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
        // The counter: consecutive in opendbc's own reading. Every field
        // named like one runs (a frozen counter in a restbus message is what
        // a controller would flag).
        let field = ["COUNTER".to_owned(), format!("{}_BZ", m.name)]
            .into_iter()
            .find(|n| frames[0].1["signals"].get(n).is_some());
        match (&m.counter, field) {
            (Some(c), Some(field)) => {
                for (i, (_, d)) in frames.iter().enumerate() {
                    let got = d["signals"][&field].as_f64().unwrap();
                    let want = (i as u64 % u64::from(c.modulus)) as f64;
                    assert_eq!(got, want, "{}.{field} at its frame {i}", m.name);
                }
            }
            (None, Some(field)) => panic!("{}.{field} is a counter the node does not run", m.name),
            (Some(_), None) => panic!("{}: no counter in opendbc's decode", m.name),
            (None, None) => {}
        }
        // The values: what the node's quantities were at that frame.
        for (k, d) in frames {
            for s in &m.pages[0].signals {
                let (lo, hi) = s.layout.physical_range();
                let want = (run.quantities[*k as usize].get(s.quantity) * s.from_si).clamp(lo, hi);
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
    if let Some(cantools) = &p.cantools {
        let request = serde_json::json!({
            "dbc": p.dbc_dir.join(format!("{dbc}.dbc")),
            "frames": run.sent.iter().map(|(_, f)| format!("{:X}#{}", f.id(), hex(f.data()))).collect::<Vec<_>>(),
        });
        let out = python_venv::run_script(
            cantools,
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
    checksums
}

/// The accepted commands replayed offline: the same frames, bit for bit.
fn check_replay(cfg: &RunConfig, map: &CompiledMap, run: &Run) {
    assert!(
        map.wall_clock_ids().is_empty(),
        "no message of this map carries a wall-clock measurement"
    );
    let log = CommandLog {
        header: RecordHeader {
            config: cfg.name.clone(),
            steps_per_frame: cfg.node.steps_per_frame,
            frame_period_s: cfg.node.frame_period_s,
            step_s: cfg.solver.step_s,
            scheme: cfg.solver.scheme.name().to_owned(),
        },
        commands: run.accepted.clone(),
        quiet: Vec::new(),
        frames: Some(FRAMES),
    };
    let again = replay::replay(cfg, map.clone(), &log, None).unwrap();
    assert_eq!(again.sent.len(), run.sent.len());
    assert!(again.sent == run.sent, "the replay sends other frames");
}

/// As a user runs it: `driveline run` on the bench config (the in-process
/// controller speaks the map too), recorded, then replayed; `map check` on
/// the config. Returns `map check`'s output.
fn check_cli(p: &Peers, config: &str) -> String {
    let bin = env!("CARGO_BIN_EXE_driveline");
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let config = root().join("hil-configs/bench").join(config);
    let run = |args: &[&str]| {
        let out = Process::new(bin)
            .args(args)
            .env(DBC_PATH_ENV, &p.dbc_dir)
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
    let map_name = std::fs::read_to_string(config)
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix("can_map = \"../maps/"))
        .map(|l| l.trim_end_matches('"').to_owned())
        .unwrap();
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
    assert!(text.contains(&map_name), "says which map: {text}");
    assert!(
        text.contains("crc 0 repeated 0 skipped 0 range 0"),
        "{text}"
    );
    assert!(text.contains("timeouts 0"), "{text}");
    let replay = run(&["replay", "--config", config, rec.to_str().unwrap()]);
    assert!(replay.contains("identical to the live run"), "{replay}");
    run(&["map", "check", "--config", config])
}

#[test]
fn the_node_drives_a_dsg_controller_on_vw_mqb() {
    let Some(p) = peers() else {
        return;
    };
    let (cfg, map) = bench("vw_mqb.toml");
    assert!(
        map.tx.iter().any(|m| m.restbus),
        "the bench sends a restbus"
    );

    // The controller: Getriebe_11 every 10 ms, a limit to 80 N·m over
    // 0.3–0.6 s, one frame with a corrupted CRC at 1.0 s, silent over
    // 1.2–1.4 s (longer than the 100 ms timeout).
    const LIMIT_NM: f64 = 80.0;
    let limit = 300..600;
    let silence = 1200..1400;
    let mut messages = Vec::new();
    for k in (0..FRAMES).step_by(10).filter(|k| !silence.contains(k)) {
        let active = limit.contains(&k);
        messages.push((
            k,
            "Getriebe_11",
            format!(
                "{{\"GE_MMom_Soll_02\": {}, \"GE_MMom_Status_02\": {}, \"COUNTER_DISABLED\": {}}}",
                if active { LIMIT_NM } else { 0.0 },
                u8::from(active),
                messages.len() % 16
            ),
        ));
    }
    let mut commands = pack(&p, "vw_mqb", &messages);
    let (_, bad) = commands.iter_mut().find(|(k, _)| *k == 1000).unwrap();
    let mut data = bad.data().to_vec();
    data[3] ^= 0x10;
    *bad = CanFrame::new(bad.id() as u16, &data).unwrap();

    let run = run_core(&cfg, &map, &commands);
    // The corrupted frame refused, and the one after it too (its counter
    // skips the lost one's); every other accepted; one timeout.
    let c = run.counters;
    assert_eq!(c.rejected_bad_crc, 1, "{c:?}");
    assert_eq!(c.rejected_skipped_counter, 1, "{c:?}");
    assert_eq!(c.e2e_errors(), 2, "{c:?}");
    assert_eq!(c.commands_accepted, commands.len() as u64 - 2, "{c:?}");
    assert_eq!(c.command_timeouts, 1, "{c:?}");
    let st = &run.states;
    assert_eq!(st[250], NodeState::Running);
    assert_eq!(st[1005], NodeState::Running, "a bad CRC is survived");
    // The last frame before the silence counts from frame 1190; 100 ms later it times out.
    assert_eq!(st[1289], NodeState::Running);
    assert_eq!(st[1290], NodeState::CommandTimeout);
    assert_eq!(st[1399], NodeState::CommandTimeout);
    assert_eq!(st[1401], NodeState::Running);

    // The torque: the driver's profile (140 N·m held from 0.165 s), limited
    // to 80 N·m while the request is active, the profile again after it.
    let torque = |k: usize| run.quantities[k].get(Quantity::EngineTorque);
    assert!((torque(290) - 140.0).abs() < 0.5, "{}", torque(290));
    assert!((torque(590) - LIMIT_NM).abs() < 0.5, "{}", torque(590));
    assert!(torque(660) > 130.0, "{}", torque(660));
    // Front-wheel drive: front wheels on the wheel coordinate, rear ones roll.
    let q = &run.quantities[500];
    assert_eq!(
        q.get(Quantity::WheelSpeedFrontLeft),
        q.get(Quantity::WheelSpeed)
    );
    let rolling = q.get(Quantity::VehicleSpeed) / cfg.node.tyre_radius_m;
    assert_eq!(q.get(Quantity::WheelSpeedRearRight), rolling);

    // Motor_20, ESP_21 and the restbus's Airbag_01, Klemmen_Status_01 and
    // ESP_05 carry the checksum opendbc checks (the Motor_*_CRC and
    // Airbag_03_CRC fields it does not know are compared as an algorithm in
    // can_checksum).
    let per_cycle = |cycle: u64| FRAMES.div_ceil(cycle) as usize;
    assert_eq!(
        check_node_frames(&p, "vw_mqb", &map, &run),
        2 * per_cycle(20) + 3 * per_cycle(20)
    );
    check_replay(&cfg, &map, &run);
    let check = check_cli(&p, "vw_mqb.toml");
    assert!(check.contains("restbus Airbag_01 040"), "{check}");
    assert!(check.contains("receive Getriebe_11"), "{check}");
}

#[test]
fn the_node_runs_on_a_toyota_pedal_with_toyota_checksums() {
    let Some(p) = peers() else {
        return;
    };
    let (cfg, map) = bench("toyota_prius.toml");

    // The pedal every 10 ms: 20 % (the cruise), a tip-in to 80 % at 0.2 s
    // held to 0.7 s, back to 20 %; one frame beyond the DBC's [0|1] at 1.0 s.
    let pedal = |k: u64| if (200..700).contains(&k) { 0.8 } else { 0.2 };
    let messages: Vec<(u64, &str, String)> = (0..FRAMES)
        .step_by(10)
        .map(|k| (k, "GAS_PEDAL", format!("{{\"GAS_PEDAL\": {}}}", pedal(k))))
        .collect();
    let mut commands = pack(&p, "toyota_prius_2010_pt", &messages);
    let (_, beyond) = commands.iter_mut().find(|(k, _)| *k == 1000).unwrap();
    let mut data = beyond.data().to_vec();
    // GAS_PEDAL is 23|8@0+: byte 2, a raw 255 where 200 is the whole pedal.
    data[2] = 0xFF;
    *beyond = CanFrame::new(beyond.id() as u16, &data).unwrap();

    let run = run_core(&cfg, &map, &commands);
    let c = run.counters;
    assert_eq!(c.rejected_out_of_range, 1, "{c:?}");
    assert_eq!(c.e2e_errors(), 1, "{c:?}");
    assert_eq!(c.commands_accepted, commands.len() as u64 - 1, "{c:?}");
    assert_eq!(c.command_timeouts, 0, "{c:?}");
    assert!(run.states[10..].iter().all(|s| *s == NodeState::Running));
    // The pedal through the throttle map ([0, 20, 100] % → [0, 30, 140] N·m)
    // and its 20 ms lag: 80 % is 112.5 N·m.
    let torque = |k: usize| run.quantities[k].get(Quantity::EngineTorque);
    assert!((torque(190) - 30.0).abs() < 0.5, "{}", torque(190));
    assert!((torque(690) - 112.5).abs() < 0.5, "{}", torque(690));
    assert!(
        (torque(1010) - 30.0).abs() < 0.5,
        "the refused pedal did nothing: {}",
        torque(1010)
    );
    // And it accelerates the car: the engine speed rises by tens of rpm.
    let rpm = |k: usize| run.quantities[k].get(Quantity::EngineSpeed) * 30.0 / std::f64::consts::PI;
    assert!(
        rpm(700) > rpm(190) + 20.0,
        "{} → {} rpm",
        rpm(190),
        rpm(700)
    );

    // POWERTRAIN, SPEED and GEAR_PACKET carry Toyota's checksum, each every 20 ms.
    let per_20 = FRAMES.div_ceil(20) as usize;
    assert_eq!(
        check_node_frames(&p, "toyota_prius_2010_pt", &map, &run),
        3 * per_20
    );
    check_replay(&cfg, &map, &run);
    let check = check_cli(&p, "toyota_prius.toml");
    assert!(check.contains("receive GAS_PEDAL 245"), "{check}");
    assert!(check.contains("checksum toyota"), "{check}");
}
