//! Signal maps (`src/can/map`): our own interface as a map gives the codec's
//! frames bit for bit, and a map with mistakes lists every one of them, each
//! with its map line and DBC name.

#[path = "support/can_fixtures.rs"]
mod can_fixtures;
#[path = "support/counting_alloc.rs"]
mod counting_alloc;

use can_fixtures::{codec, counter};
use driveline_hil::can::dbc::parse_dbc;
use driveline_hil::can::map::compile::{compile_text, VehicleContext};
use driveline_hil::can::map::{CompiledMap, MessageId, RxState, TxTrigger};
use driveline_hil::can::signal::MAX_PAYLOAD_LEN;
use driveline_hil::can::*;
use driveline_hil::quantity::{Command, CommandValues, Quantity, QuantityValues};
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;

const VEHICLE: VehicleContext = VehicleContext {
    tyre_radius_m: 0.31,
};
const RPM: f64 = std::f64::consts::PI / 30.0;

fn builtin() -> CompiledMap {
    let c = CompiledMap::builtin(VEHICLE).unwrap_or_else(|e| panic!("{e}"));
    assert!(c.warnings.is_empty(), "{:?}", c.warnings);
    c.map
}

fn tx<'m>(map: &'m CompiledMap, name: &str) -> &'m map::TxMessage {
    map.tx.iter().find(|m| m.name == name).expect(name)
}

fn frame_of(m: &map::TxMessage, page: usize, v: &QuantityValues, counter: u32) -> CanFrame {
    let mut data = [0u8; MAX_PAYLOAD_LEN];
    let len = m.encode(page, v, counter, &mut data);
    CanFrame::new(m.id.id as u16, &data[..usize::from(len)]).unwrap()
}

#[test]
fn the_builtin_map_compiles_to_our_interface() {
    let map = builtin();
    assert_eq!(map.rx.len(), 4);
    let rx = &map.rx[0];
    assert_eq!(
        (rx.name.as_str(), rx.id.id, rx.len, rx.optional),
        ("TCU_ThrottleCmd", 0x100, 4, false)
    );
    assert_eq!(rx.timeout_ms, 100.0, "GenSigTimeoutTime of ThrottleReq");
    // The clutch capacity from the controller: optional, held on a timeout.
    let clutch = &map.rx[1];
    assert_eq!(
        (
            clutch.name.as_str(),
            clutch.id.id,
            clutch.len,
            clutch.optional
        ),
        ("TCU_ClutchCmd", 0x102, 4, true)
    );
    assert_eq!(
        clutch.timeout_ms, 100.0,
        "GenSigTimeoutTime of ClutchCapacity"
    );
    assert_eq!(clutch.on_timeout, map::TimeoutReaction::Hold);
    // The gear request from the controller: optional, held on a timeout.
    let gear = &map.rx[2];
    assert_eq!(
        (gear.name.as_str(), gear.id.id, gear.len, gear.optional),
        ("TCU_GearCmd", 0x103, 4, true)
    );
    assert_eq!(gear.timeout_ms, 100.0, "GenSigTimeoutTime of GearRequest");
    assert_eq!(gear.on_timeout, map::TimeoutReaction::Hold);
    // The loads from a test automation: optional, held on a timeout.
    let loads = &map.rx[3];
    assert_eq!(
        (loads.name.as_str(), loads.id.id, loads.len, loads.optional),
        ("HIL_LoadCmd", 0x110, 6, true)
    );
    assert_eq!(loads.timeout_ms, 1000.0, "GenSigTimeoutTime of BrakeTorque");
    assert_eq!(loads.on_timeout, map::TimeoutReaction::Hold);
    let names: Vec<_> = map
        .tx
        .iter()
        .map(|m| (m.name.as_str(), m.cycle_ms, m.trigger, m.pages.len()))
        .collect();
    assert_eq!(
        names,
        [
            ("HIL_ShaftSpeeds", 10.0, TxTrigger::Cycle, 2),
            ("HIL_ClunkEvent", 0.0, TxTrigger::Clunk, 1),
            ("HIL_NodeStatus", 100.0, TxTrigger::Cycle, 1),
        ]
    );
    assert!(map
        .tx
        .iter()
        .all(|m| m.counter.map(|c| c.modulus) == Some(15)));
}

#[test]
fn the_builtin_map_sends_the_codecs_frames_bit_for_bit() {
    let (map, codec) = (builtin(), codec());
    let mut rng = ChaCha8Rng::seed_from_u64(0x3A9_0001);
    let speeds = tx(&map, "HIL_ShaftSpeeds");
    let clunk = tx(&map, "HIL_ClunkEvent");
    let status = tx(&map, "HIL_NodeStatus");
    for i in 0..2000u32 {
        // Random values away from exact rounding ties: the map goes through
        // rad/s, so a tie in rpm may land one ulp either side of it.
        let shaft = ShaftSpeeds {
            turbine_speed_rpm: rng.gen_range(-8300.0..8300.0),
            output_shaft_speed_rpm: rng.gen_range(-100.0..5000.0),
            prop_shaft_speed_rpm: rng.gen_range(-100.0..5000.0),
        };
        let wheel = WheelSpeeds {
            wheel_speed_rpm: rng.gen_range(-4200.0..4200.0),
            vehicle_speed_km_h: rng.gen_range(-330.0..330.0),
        };
        let mut v = QuantityValues::default();
        v.set(Quantity::TurbineSpeed, shaft.turbine_speed_rpm * RPM);
        v.set(
            Quantity::OutputShaftSpeed,
            shaft.output_shaft_speed_rpm * RPM,
        );
        v.set(Quantity::PropShaftSpeed, shaft.prop_shaft_speed_rpm * RPM);
        v.set(Quantity::WheelSpeed, wheel.wheel_speed_rpm * RPM);
        v.set(Quantity::VehicleSpeed, wheel.vehicle_speed_km_h / 3.6);
        let c = i % 15;
        assert_eq!(
            frame_of(speeds, 0, &v, c),
            codec.encode_shaft_speeds(&shaft, counter(c as u8)),
            "{shaft:?}"
        );
        assert_eq!(
            frame_of(speeds, 1, &v, c + 1),
            codec.encode_wheel_speeds(&wheel, counter(((c + 1) % 15) as u8)),
            "{wheel:?}"
        );

        let ev = ClunkEventMsg {
            mesh: ClunkMesh::ALL[rng.gen_range(0..2)],
            flank: ClunkFlank::ALL[rng.gen_range(0..2)],
            sided: ClunkSided::ALL[rng.gen_range(0..2)],
            event_counter: rng.gen(),
            impact_velocity_m_s: rng.gen_range(0.0..7.0),
            severity_j: rng.gen_range(0.0..2.2),
            manoeuvre: rng.gen_range(0..4),
        };
        v.set(Quantity::ClunkMesh, f64::from(ev.mesh.raw_value()));
        v.set(Quantity::ClunkFlank, f64::from(ev.flank.raw_value()));
        v.set(Quantity::ClunkSided, f64::from(ev.sided.raw_value()));
        v.set(Quantity::ClunkCounter, f64::from(ev.event_counter));
        v.set(Quantity::ClunkImpactVelocity, ev.impact_velocity_m_s);
        v.set(Quantity::ClunkSeverity, ev.severity_j);
        v.set(Quantity::ClunkManoeuvre, f64::from(ev.manoeuvre));
        assert_eq!(
            frame_of(clunk, 0, &v, c),
            codec.encode_clunk_event(&ev, counter(c as u8)),
            "{ev:?}"
        );

        let st = NodeStatus {
            state: NodeState::ALL[rng.gen_range(0..4)],
            overrun_count: rng.gen_range(0..5000),
            e2e_error_count: rng.gen_range(0..5000),
            cmd_timeout_count: rng.gen_range(0..300),
            max_compute_time_us: rng.gen_range(0..70_000),
        };
        v.set(Quantity::NodeState, f64::from(st.state.raw_value()));
        v.set(Quantity::OverrunCount, f64::from(st.overrun_count));
        v.set(Quantity::E2eErrorCount, f64::from(st.e2e_error_count));
        v.set(Quantity::CmdTimeoutCount, f64::from(st.cmd_timeout_count));
        v.set(
            Quantity::MaxComputeTime,
            f64::from(st.max_compute_time_us) * 1e-6,
        );
        assert_eq!(
            frame_of(status, 0, &v, c),
            codec.encode_node_status(&st, counter(c as u8)),
            "{st:?}"
        );
    }
}

#[test]
fn the_builtin_map_takes_and_refuses_what_the_codec_does() {
    let (map, codec) = (builtin(), codec());
    let rx = &map.rx[0];
    assert_eq!(
        map.rx_index(MessageId {
            id: 0x100,
            extended: false
        }),
        Some(0)
    );
    let mut rng = ChaCha8Rng::seed_from_u64(0x3A9_0002);
    let (mut state, mut e2e) = (RxState::default(), E2eReceiver::new());
    for i in 0..3000u32 {
        // Mostly good frames, then each fault the codec knows.
        let good = codec.encode_throttle(
            &ThrottleCmd {
                throttle_req_pct: rng.gen_range(0.0..100.0),
            },
            counter((i % 15) as u8),
        );
        let mut bytes = good.data().to_vec();
        match rng.gen_range(0..10) {
            0 => bytes[2] ^= 1 << rng.gen_range(0..8), // bad CRC
            1 => bytes.truncate(3),                    // wrong length
            _ => {}
        }
        let f = CanFrame::new(0x100, &bytes).unwrap();
        let want = codec.decode_throttle(&f, &mut e2e);
        let mut out = CommandValues::default();
        let got = rx.decode(f.data(), &mut state, &mut out);
        match want {
            Ok(cmd) => {
                assert_eq!(got, Ok(()));
                assert_eq!(out.get(Command::ThrottlePct), Some(cmd.throttle_req_pct));
            }
            Err(kind) => {
                assert_eq!(got, Err(kind), "frame {f}");
                assert_eq!(out.get(Command::ThrottlePct), None);
            }
        }
    }
    // Out of range (raw 1001 = 100.1 %), repeated and skipped counters.
    let over = codec.encode_throttle_out_of_range(counter(3)).unwrap();
    let mut s = RxState::default();
    let mut out = CommandValues::default();
    assert_eq!(
        rx.decode(over.data(), &mut s, &mut out),
        Err(RejectKind::OutOfRange)
    );
    let f = |c| {
        codec.encode_throttle(
            &ThrottleCmd {
                throttle_req_pct: 5.0,
            },
            counter(c),
        )
    };
    let mut s = RxState::default();
    assert_eq!(rx.decode(f(4).data(), &mut s, &mut out), Ok(()));
    assert_eq!(
        rx.decode(f(4).data(), &mut s, &mut out),
        Err(RejectKind::RepeatedCounter)
    );
    assert_eq!(
        rx.decode(f(6).data(), &mut s, &mut out),
        Err(RejectKind::SkippedCounter)
    );
    assert_eq!(rx.decode(f(7).data(), &mut s, &mut out), Ok(()));
}

/// A small DBC with what OEM matrices have: Motorola signals, an extended
/// id, a CAN FD frame, signals without units, start values.
const OEM_DBC: &str = r#"VERSION ""

NS_ :

BS_:

BU_: ENGINE BRAKE TCU

BO_ 291 ENGINE_1: 8 ENGINE
 SG_ CHECKSUM : 63|8@0+ (1,0) [0|255] "" TCU
 SG_ COUNTER : 11|4@0+ (1,0) [0|15] "" TCU
 SG_ ENGINE_SPEED : 23|16@0+ (0.25,0) [0|16383.75] "rpm" TCU
 SG_ ENGINE_TORQUE : 39|12@0- (0.5,0) [-1024|1023.5] "" TCU
 SG_ STATUS : 43|3@0+ (1,0) [0|7] "" TCU
 SG_ LOW_RANGE_SPEED : 55|8@0+ (10,0) [0|2550] "rpm" TCU

BO_ 2566844926 BRAKE_WHEELS: 8 BRAKE
 SG_ WHEEL_FL : 0|16@1+ (0.01,0) [0|655.35] "kph" TCU
 SG_ WHEEL_FR : 16|16@1+ (0.01,0) [0|655.35] "Unit_KiloMeterPerHour" TCU
 SG_ CRC16 : 48|16@1+ (1,0) [0|65535] "" TCU

BO_ 512 TCU_REQ: 8 TCU
 SG_ CHECKSUM : 63|8@0+ (1,0) [0|255] "" ENGINE
 SG_ COUNTER : 11|4@0+ (1,0) [0|15] "" ENGINE
 SG_ TORQUE_REQ : 23|16@0- (0.1,0) [-3276.8|3276.7] "Nm" ENGINE
 SG_ REQ_ACTIVE : 32|2@1+ (1,0) [0|3] "" ENGINE
 SG_ SPARE : 40|8@1+ (1,0) [0|255] "" ENGINE

BO_ 1024 BIG_FD: 64 ENGINE
 SG_ FD_SPEED : 500|12@1+ (1,0) [0|4095] "rpm" TCU

BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;
BA_DEF_ SG_ "GenSigStartValue" INT 0 65535;
BA_DEF_DEF_ "GenMsgCycleTime" 0;
BA_DEF_DEF_ "GenSigStartValue" 0;
BA_ "GenMsgCycleTime" BO_ 291 10;
BA_ "GenMsgCycleTime" BO_ 512 20;
BA_ "GenSigStartValue" SG_ 291 STATUS 5;
"#;

fn oem() -> can_dbc::Dbc {
    parse_dbc(OEM_DBC).unwrap()
}

#[test]
fn a_map_binds_motorola_signals_units_and_start_values() {
    let text = r#"
dbc = "oem.dbc"
stand_in_for = ["ENGINE", "BRAKE"]
[torque]
driver = "profile"
intervention = "limit"

[[receive]]
message = "TCU_REQ"
timeout_ms = 60
on_timeout = { reaction = "ramp", value = 0.0, rate_per_s = 500.0 }
counter = "COUNTER"
checksum = { signal = "CHECKSUM", algorithm = "toyota" }
commands.torque_request = { signal = "TORQUE_REQ", min = -200.0, max = 600.0 }
commands.request_active = { signal = "REQ_ACTIVE", active = [1, 2] }

[[send]]
message = "ENGINE_1"
counter = "COUNTER"
checksum = { signal = "CHECKSUM", algorithm = "toyota" }
signals.ENGINE_SPEED = "engine_speed"
signals.ENGINE_TORQUE = { quantity = "engine_torque", unit = "Nm" }
signals.LOW_RANGE_SPEED = { value = 120.0 }

[[send]]
message = "BRAKE_WHEELS"
cycle_ms = 20
signals.WHEEL_FL = "wheel_speed_fl"
signals.WHEEL_FR = "wheel_speed_fr"
signals.CRC16 = { value = 0 }
"#;
    let c = compile_text(text, "map.toml", &oem(), "oem.dbc", VEHICLE)
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(c.warnings.is_empty(), "{:?}", c.warnings);
    let map = c.map;
    let engine = tx(&map, "ENGINE_1");
    let mut v = QuantityValues::default();
    v.set(Quantity::EngineSpeed, 2500.0 * RPM);
    v.set(Quantity::EngineTorque, -37.5);
    let mut data = [0u8; MAX_PAYLOAD_LEN];
    assert_eq!(engine.encode(0, &v, 21, &mut data), 8);
    // Motorola: ENGINE_SPEED MSB at bit 23 → bytes 2-3 big-endian = 10000.
    assert_eq!(u16::from_be_bytes([data[2], data[3]]), 10_000);
    // ENGINE_TORQUE: 12 bits signed from bit 39: -75 raw.
    let raw = (u16::from_be_bytes([data[4], data[5]]) >> 4) as i16;
    assert_eq!((raw << 4) >> 4, -75);
    assert_eq!(
        data[5] & 0x0E,
        5 << 1,
        "STATUS keeps its GenSigStartValue 5"
    );
    assert_eq!(data[6], 12, "the constant 120 rpm at 10 rpm a bit");
    assert_eq!(data[1] & 0x0F, 21 % 16, "COUNTER, modulus 16 by its width");
    // Toyota: sum of id bytes, length and payload, low byte.
    let sum =
        (291u32 >> 8) + (291 & 0xFF) + 8 + data[..7].iter().map(|&b| u32::from(b)).sum::<u32>();
    assert_eq!(data[7], (sum & 0xFF) as u8);

    let brake = tx(&map, "BRAKE_WHEELS");
    assert!(brake.id.extended);
    v.set(Quantity::WheelSpeedFrontLeft, 10.0); // rad/s on a 0.31 m tyre: 11.16 km/h
    v.set(Quantity::WheelSpeedFrontRight, 0.0);
    brake.encode(0, &v, 0, &mut data);
    assert_eq!(u16::from_le_bytes([data[0], data[1]]), 1116);

    // The controller's request: Toyota checksum, counter, Motorola signed torque.
    let rx = &map.rx[0];
    assert_eq!(rx.timeout_ms, 60.0);
    let req = |torque_raw: i16, active: u8, counter: u8| {
        let mut d = [0u8; 8];
        d[1] = counter & 0x0F;
        d[2..4].copy_from_slice(&torque_raw.to_be_bytes());
        d[4] = active;
        let sum = 2 + 8 + d[..7].iter().map(|&b| u32::from(b)).sum::<u32>();
        d[7] = (sum & 0xFF) as u8;
        d
    };
    let mut state = RxState::default();
    let mut out = CommandValues::default();
    assert_eq!(rx.decode(&req(-1234, 2, 7), &mut state, &mut out), Ok(()));
    assert_eq!(out.get(Command::TorqueRequestNm), Some(-1234.0 * 0.1));
    assert_eq!(out.get(Command::RequestActive), Some(1.0));
    assert_eq!(rx.decode(&req(500, 3, 8), &mut state, &mut out), Ok(()));
    assert_eq!(
        out.get(Command::RequestActive),
        Some(0.0),
        "3 is not in `active`"
    );
    // Beyond the map's limits (600 N·m): rejected whole, the table keeps 50 N·m.
    assert_eq!(
        rx.decode(&req(6001, 1, 9), &mut state, &mut out),
        Err(RejectKind::OutOfRange)
    );
    assert_eq!(out.get(Command::TorqueRequestNm), Some(50.0));
    let mut bad = req(100, 1, 10);
    bad[7] ^= 0x40;
    assert_eq!(
        rx.decode(&bad, &mut state, &mut out),
        Err(RejectKind::BadCrc)
    );
}

#[test]
fn a_map_with_mistakes_lists_every_one_with_its_line() {
    let text = r#"dbc = "oem.dbc"
bus = "classic"
stand_in_for = ["ENGINE", "BREAK"]
[torque]
driver = "profile"

[[receive]]
message = "TCU_REQUEST"
commands.torque_request = { signal = "TORQUE_REQ" }

[[receive]]
message = "ENGINE_1"
commands.torque_request = { signal = "ENGINE_TORQUE", unit = "Nm" }

[[receive]]
message = "TCU_REQ"
checksum = { signal = "CHECKSUM", algorithm = "honda" }
counter = { signal = "COUNTER", modulus = 32 }
commands.torque_request = { signal = "TORQUE_RQ" }
commands.throttle = { signal = "REQ_ACTIVE", unit = "furlong" }

[[send]]
message = "ENGINE_1"
signals.ENGINE_SPEED = { quantity = "engine_speed", unit = "km/h" }
signals.ENGINE_TORQUE = "engine_torq"

[[send]]
message = "BRAKE_WHEELS"
signals.WHEEL_FL = "wheel_speed_fl"

[[send]]
message = "BIG_FD"
cycle_ms = 10
signals.FD_SPEED = "engine_speed"

[[send]]
message = "ENGINE_1"
cycle_ms = 10
"#;
    let e =
        compile_text(text, "bad.toml", &oem(), "oem.dbc", VEHICLE).expect_err("the map is wrong");
    let list: Vec<String> = e.errors.iter().map(|e| e.to_string()).collect();
    let has = |line: usize, object: &str, words: &str| {
        assert!(
            e.errors
                .iter()
                .any(|x| x.line == Some(line) && x.object == object && x.reason.contains(words)),
            "no error at line {line} on {object} saying {words:?}; got:\n{}",
            list.join("\n")
        );
    };
    has(3, "BREAK", "nearest: \"BRAKE\"");
    has(8, "TCU_REQUEST", "nearest: \"TCU_REQ\"");
    has(12, "ENGINE_1", "sent by ENGINE");
    has(17, "TCU_REQ.CHECKSUM", "honda gives 4 bits");
    has(18, "TCU_REQ.COUNTER", "modulus 32 does not fit its 4 bits");
    has(19, "TCU_REQ.TORQUE_RQ", "nearest: \"TORQUE_REQ\"");
    has(20, "TCU_REQ.REQ_ACTIVE", "unknown unit \"furlong\"");
    has(24, "ENGINE_1.ENGINE_SPEED", "without a radius");
    has(
        25,
        "ENGINE_1.ENGINE_TORQUE",
        "no such quantity \"engine_torq\"",
    );
    has(23, "ENGINE_1", "shares CAN id 0x123 with ENGINE_1");
    has(28, "BRAKE_WHEELS", "which the node does not stand in for");
    has(28, "BRAKE_WHEELS", "no cycle time");
    has(32, "BIG_FD", "longer than classic CAN");
    has(37, "ENGINE_1", "shares CAN id 0x123 with ENGINE_1");
    assert_eq!(e.errors.len(), 14, "{}", list.join("\n"));
}

#[test]
fn a_map_without_commands_or_start_values_is_refused() {
    // No GenSigStartValue default: every unmapped sent signal needs a value.
    let dbc = parse_dbc(&OEM_DBC.replace("BA_DEF_DEF_ \"GenSigStartValue\" 0;\n", "")).unwrap();
    let text = r#"dbc = "oem.dbc"
[[send]]
message = "ENGINE_1"
signals.ENGINE_SPEED = "engine_speed"
"#;
    let e = compile_text(text, "m.toml", &dbc, "oem.dbc", VEHICLE).expect_err("no commands");
    let got: Vec<(Option<usize>, &str)> = e
        .errors
        .iter()
        .map(|e| (e.line, e.object.as_str()))
        .collect();
    assert_eq!(
        got,
        [
            // Not declared as counter and checksum, so plain signals too.
            (Some(3), "ENGINE_1.CHECKSUM"),
            (Some(3), "ENGINE_1.COUNTER"),
            (Some(3), "ENGINE_1.ENGINE_TORQUE"),
            (Some(3), "ENGINE_1.LOW_RANGE_SPEED"),
            (None, "receive"),
        ],
        "{e}"
    );
    assert!(e.errors[0].reason.contains("GenSigStartValue"), "{e}");
    assert!(e.errors[4].reason.contains("no command is mapped"), "{e}");
}

#[test]
fn a_signal_that_cannot_hold_the_operating_range_warns() {
    let text = r#"dbc = "oem.dbc"
[torque]
driver = "profile"
[[receive]]
message = "TCU_REQ"
commands.torque_request = { signal = "TORQUE_REQ" }
[[send]]
message = "ENGINE_1"
signals.LOW_RANGE_SPEED = "engine_speed"
signals.ENGINE_SPEED = "turbine_speed"
"#;
    let c =
        compile_text(text, "w.toml", &oem(), "oem.dbc", VEHICLE).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(c.warnings.len(), 1, "{:?}", c.warnings);
    let w = &c.warnings[0];
    assert_eq!(
        (w.line, w.object.as_str()),
        (Some(9), "ENGINE_1.LOW_RANGE_SPEED")
    );
    assert!(w.reason.contains("saturate"), "{w}");
}

#[test]
fn compiled_maps_encode_and_decode_without_allocating() {
    // Our map, and the OEM-like one: Motorola, Toyota checksum, extended id.
    let builtin = builtin();
    let oem_text = r#"
dbc = "oem.dbc"
stand_in_for = ["ENGINE", "BRAKE"]
[torque]
driver = "profile"
[[receive]]
message = "TCU_REQ"
timeout_ms = 60
counter = "COUNTER"
checksum = { signal = "CHECKSUM", algorithm = "toyota" }
commands.torque_request = { signal = "TORQUE_REQ" }
commands.request_active = { signal = "REQ_ACTIVE" }
[[send]]
message = "ENGINE_1"
counter = "COUNTER"
checksum = { signal = "CHECKSUM", algorithm = "toyota" }
signals.ENGINE_SPEED = "engine_speed"
signals.ENGINE_TORQUE = { quantity = "engine_torque", unit = "Nm" }
[[send]]
message = "BRAKE_WHEELS"
cycle_ms = 20
signals.WHEEL_FL = "wheel_speed_fl"
"#;
    let oem = compile_text(oem_text, "m.toml", &oem(), "oem.dbc", VEHICLE)
        .unwrap_or_else(|e| panic!("{e}"))
        .map;
    let mut values = QuantityValues::default();
    values.set(Quantity::EngineSpeed, 300.0);
    values.set(Quantity::TurbineSpeed, 290.0);
    let mut commands = CommandValues::default();
    commands.set(Command::ThrottlePct, 40.0);
    commands.set(Command::TorqueRequestNm, 80.0);
    commands.set(Command::RequestActive, 1.0);
    let mut states = [RxState::default(); 2];
    let mut sum = 0u64;
    let ((), allocations) = counting_alloc::allocations_in(|| {
        for c in 0..200u32 {
            for (map, state) in [&builtin, &oem].into_iter().zip(states.iter_mut()) {
                let mut data = [0u8; MAX_PAYLOAD_LEN];
                for m in &map.tx {
                    for page in 0..m.pages.len() {
                        let len = m.encode(page, &values, c, &mut data);
                        sum += u64::from(data[usize::from(len) - 1]);
                    }
                }
                // One received message in each map.
                let m = &map.rx[0];
                let len = usize::from(m.encode(&commands, c, &mut data));
                let mut out = CommandValues::default();
                assert_eq!(m.decode(&data[..len], state, &mut out), Ok(()));
            }
        }
    });
    assert_eq!(allocations, 0, "allocations in map encode/decode");
    std::hint::black_box(sum);
}

#[test]
fn a_multiplexed_signal_without_a_multiplexor_is_an_error_not_a_silent_drop() {
    let dbc =
        parse_dbc(&OEM_DBC.replace(" SG_ WHEEL_FR : 16|16@1+", " SG_ WHEEL_FR m0 : 16|16@1+"))
            .unwrap();
    let text = r#"dbc = "oem.dbc"
[torque]
driver = "profile"
[[receive]]
message = "BRAKE_WHEELS"
timeout_ms = 50
commands.gear_request = { signal = "WHEEL_FR" }
[[send]]
message = "BRAKE_WHEELS"
cycle_ms = 20
signals.WHEEL_FR = "wheel_speed_fr"
"#;
    let e = compile_text(text, "m.toml", &dbc, "oem.dbc", VEHICLE).expect_err("no multiplexor");
    let no_mux: Vec<_> = e
        .errors
        .iter()
        .filter(|x| x.reason.contains("no multiplexor"))
        .map(|x| (x.line, x.object.as_str()))
        .collect();
    assert_eq!(
        no_mux,
        [(Some(5), "BRAKE_WHEELS"), (Some(9), "BRAKE_WHEELS")],
        "{e}"
    );
}

/// A bench without the body and gateway ECUs: their messages, for the restbus.
const RESTBUS_DBC: &str = r#"VERSION ""

NS_ :

BS_:

BU_: ENGINE BODY GATEWAY TCU

BO_ 256 ENGINE_1: 8 ENGINE
 SG_ ENGINE_SPEED : 0|16@1+ (0.25,0) [0|16383.75] "rpm" TCU

BO_ 512 TCU_REQ: 8 TCU
 SG_ THROTTLE : 0|8@1+ (0.5,0) [0|100] "%" ENGINE

BO_ 768 BODY_1: 8 BODY
 SG_ CHECKSUM : 0|8@1+ (1,0) [0|255] "" TCU
 SG_ COUNTER : 8|4@1+ (1,0) [0|15] "" TCU
 SG_ DOORS : 16|8@1+ (1,0) [0|255] "" TCU

BO_ 769 BODY_2: 4 BODY
 SG_ BODY_2_CS : 0|8@1+ (1,0) [0|255] "" TCU
 SG_ BODY_2_BZ : 8|4@1+ (1,0) [0|15] "" TCU
 SG_ LIGHTS : 16|8@1+ (1,0) [0|255] "" TCU

BO_ 770 BODY_MUX: 8 BODY
 SG_ PAGE M : 0|8@1+ (1,0) [0|255] "" TCU
 SG_ A m0 : 8|8@1+ (1,0) [0|255] "" TCU
 SG_ B m1 : 8|8@1+ (1,0) [0|255] "" TCU

BO_ 1024 GW_1: 8 GATEWAY
 SG_ IGNITION : 0|2@1+ (1,0) [0|3] "" TCU

BO_ 1025 GW_2: 8 GATEWAY
 SG_ CLOCK : 0|8@1+ (1,0) [0|255] "" TCU

BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;
BA_DEF_ SG_ "GenSigStartValue" INT 0 65535;
BA_DEF_DEF_ "GenMsgCycleTime" 0;
BA_DEF_DEF_ "GenSigStartValue" 0;
BA_ "GenMsgCycleTime" BO_ 256 10;
BA_ "GenMsgCycleTime" BO_ 512 10;
BA_ "GenMsgCycleTime" BO_ 768 100;
BA_ "GenSigStartValue" SG_ 768 DOORS 3;
BA_ "GenSigStartValue" SG_ 1024 IGNITION 2;
"#;

fn restbus_map(restbus: &str) -> Result<CompiledMap, map::MapErrors> {
    let text = format!(
        r#"
dbc = "restbus.dbc"
stand_in_for = ["ENGINE"]
unmapped = "zero"

[[receive]]
message = "TCU_REQ"
commands.throttle = {{ signal = "THROTTLE" }}

[[send]]
message = "ENGINE_1"
signals.ENGINE_SPEED = "engine_speed"

{restbus}
"#
    );
    let dbc = parse_dbc(RESTBUS_DBC).unwrap();
    compile_text(&text, "restbus.toml", &dbc, "restbus.dbc", VEHICLE).map(|c| c.map)
}

#[test]
fn the_restbus_sends_the_absent_ecus_messages_with_start_values_counters_and_checksums() {
    let map = restbus_map(
        r#"
[restbus]
senders = ["BODY"]
messages = ["GW_1"]
cycle_ms = 50
counter_signals = ["COUNTER", "{message}_BZ"]
checksum = { signal = "CHECKSUM", algorithm = "xor(checksum_byte=0)" }
checksum_signals = ["{message}_CS"]
"#,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let names: Vec<(&str, bool, f64)> = map
        .tx
        .iter()
        .map(|m| (m.name.as_str(), m.restbus, m.cycle_ms))
        .collect();
    // The mapped message first; the restbus after it, by sender then by
    // list; the DBC's cycle where it has one, else the restbus's; the
    // other gateway message is not asked for.
    assert_eq!(
        names,
        [
            ("ENGINE_1", false, 10.0),
            ("BODY_1", true, 100.0),
            ("BODY_2", true, 50.0),
            ("BODY_MUX", true, 50.0),
            ("GW_1", true, 50.0),
        ]
    );
    let body1 = tx(&map, "BODY_1");
    assert!(body1.counter.is_some() && body1.checksum.is_some());
    // BODY_2's own names, through `{message}`.
    let body2 = tx(&map, "BODY_2");
    assert!(body2.counter.is_some() && body2.checksum.is_some());
    assert!(tx(&map, "GW_1").counter.is_none());
    // Both pages of the multiplexed one, in turn.
    assert_eq!(tx(&map, "BODY_MUX").pages.len(), 2);
    let v = QuantityValues::default();
    let mut data = [0u8; MAX_PAYLOAD_LEN];
    for k in 0..20u32 {
        let len = usize::from(body1.encode(0, &v, k, &mut data));
        let f = &data[..len];
        assert_eq!(u32::from(f[1] & 0x0F), k % 16, "counter at {k}");
        assert_eq!(f[2], 3, "DOORS sends its GenSigStartValue");
        let k_sum = body1.checksum.unwrap();
        assert!(k_sum.verify(body1.id.id, f, len, k % 16), "checksum at {k}");
    }
    let gw = tx(&map, "GW_1");
    gw.encode(0, &v, 0, &mut data);
    assert_eq!(data[0] & 0x03, 2, "IGNITION sends its start value");
    let mux = tx(&map, "BODY_MUX");
    for page in 0..2 {
        mux.encode(page, &v, 0, &mut data);
        assert_eq!(data[0], page as u8, "page {page}'s multiplexor");
    }
    // Excluded messages stay off the bus.
    let map = restbus_map(
        r#"
[restbus]
senders = ["BODY"]
exclude = ["BODY_2", "BODY_MUX"]
"#,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let restbus: Vec<&str> = map
        .tx
        .iter()
        .filter(|m| m.restbus)
        .map(|m| m.name.as_str())
        .collect();
    assert_eq!(restbus, ["BODY_1"]);
}

#[test]
fn a_restbus_with_mistakes_lists_every_one() {
    let err = restbus_map(
        r#"
[restbus]
senders = ["BODDY", "BODY"]
messages = ["GW_3"]
exclude = ["BODY_9"]
"#,
    )
    .unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("BODDY") && text.contains("no such node"),
        "{text}"
    );
    assert!(text.contains("nearest: \"BODY\""), "{text}");
    assert!(
        text.contains("GW_3") && text.contains("no such message"),
        "{text}"
    );
    assert!(text.contains("BODY_9"), "{text}");
    // BODY_2 and BODY_MUX have no cycle time and the restbus gives none.
    assert!(
        text.contains("BODY_2") && text.contains("restbus message without a cycle time"),
        "{text}"
    );
    assert!(
        text.contains("restbus.toml:"),
        "every error names the map line: {text}"
    );
}
