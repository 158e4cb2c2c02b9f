//! Loading a DBC (`can::dbc`): the built-in DBC is the file in `dbc/` and
//! declares what the node needs, its value tables match the Rust enums, a
//! bench DBC with other names maps by name, every load error names the
//! message or signal, multiplexing is taken in `HIL_ShaftSpeeds` only, and
//! Windows-1252 files load.

use std::path::Path;

#[path = "support/can_fixtures.rs"]
mod can_fixtures;

use can_fixtures::{codec, counter, dbc_path};
use driveline_hil::can::dbc::{ATTR_CYCLE_TIME, ATTR_E2E_DATA_ID, ATTR_SIGNAL_TIMEOUT};
use driveline_hil::can::*;

// ---------------------------------------------------------------------------
// The DBC itself.

#[test]
fn builtin_dbc_is_the_file_in_dbc_dir() {
    let on_disk = std::fs::read_to_string(dbc_path()).unwrap();
    assert_eq!(BUILTIN_DBC, on_disk);
    let from_file = Codec::from_dbc_file(&dbc_path(), &DbcNames::default()).unwrap();
    assert_eq!(from_file, codec());
}

#[test]
fn dbc_loads_with_can_dbc_and_declares_what_the_node_needs() {
    let text = std::fs::read_to_string(dbc_path()).unwrap();
    let dbc = can_dbc::Dbc::try_from(text.as_str()).expect("can-dbc parses the DBC");

    let defined: Vec<&str> = dbc
        .attribute_definitions
        .iter()
        .map(|d| match d {
            can_dbc::AttributeDefinition::Message(n, _)
            | can_dbc::AttributeDefinition::Node(n, _)
            | can_dbc::AttributeDefinition::Signal(n, _)
            | can_dbc::AttributeDefinition::EnvironmentVariable(n, _)
            | can_dbc::AttributeDefinition::Plain(n, _) => n.as_str(),
        })
        .collect();
    for attr in [ATTR_E2E_DATA_ID, ATTR_CYCLE_TIME, ATTR_SIGNAL_TIMEOUT] {
        assert!(defined.contains(&attr), "BA_DEF_ for {attr}");
    }

    let names: Vec<&str> = dbc.messages.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "TCU_ThrottleCmd",
            "TCU_ClutchCmd",
            "TCU_GearCmd",
            "HIL_LoadCmd",
            "HIL_ShaftSpeeds",
            "HIL_ClunkEvent",
            "HIL_NodeStatus"
        ]
    );

    let mut data_ids = Vec::new();
    for m in &dbc.messages {
        let can_dbc::MessageId::Standard(id) = m.id else {
            panic!("{}: extended id", m.name);
        };
        assert!(id <= 0x7FF && m.size <= 8, "{}: classic CAN", m.name);
        // Explicit values, not defaults.
        let data_id = dbc
            .message_attribute(m.id, ATTR_E2E_DATA_ID)
            .unwrap_or_else(|| panic!("{}: no {ATTR_E2E_DATA_ID}", m.name));
        data_ids.push(format!("{data_id:?}"));
        assert!(
            dbc.message_attribute(m.id, ATTR_CYCLE_TIME).is_some(),
            "{}: no {ATTR_CYCLE_TIME}",
            m.name
        );
        let signal_names: Vec<&str> = m.signals.iter().map(|s| s.name.as_str()).collect();
        assert!(signal_names.contains(&"CRC") && signal_names.contains(&"AliveCounter"));
        // Multiplexing in HIL_ShaftSpeeds only; the E2E header plain on every page.
        use can_dbc::MultiplexIndicator as Mux;
        for s in &m.signals {
            let want = match (m.name.as_str(), s.name.as_str()) {
                (_, "CRC" | "AliveCounter") => Mux::Plain,
                ("HIL_ShaftSpeeds", "SpeedPage") => Mux::Multiplexor,
                ("HIL_ShaftSpeeds", "TurbineSpeed" | "OutputShaftSpeed" | "PropShaftSpeed") => {
                    Mux::MultiplexedSignal(0)
                }
                ("HIL_ShaftSpeeds", "WheelSpeed" | "VehicleSpeed") => Mux::MultiplexedSignal(1),
                ("HIL_ShaftSpeeds", other) => panic!("unexpected signal HIL_ShaftSpeeds.{other}"),
                _ => Mux::Plain,
            };
            assert_eq!(s.multiplexer_indicator, want, "{}.{}", m.name, s.name);
        }
        for s in &m.signals {
            assert_eq!(
                s.byte_order,
                can_dbc::ByteOrder::LittleEndian,
                "{}.{}: Intel",
                m.name,
                s.name
            );
            let has_values = dbc.value_descriptions_for_signal(m.id, &s.name).is_some();
            let dimensionless = s.name == "CRC"
                || s.name == "AliveCounter"
                || s.name.ends_with("Counter")
                || s.name.ends_with("Count");
            if !has_values && !dimensionless {
                assert!(
                    !s.unit.is_empty(),
                    "{}.{}: physical signal without unit",
                    m.name,
                    s.name
                );
            }
        }
    }
    let mut unique = data_ids.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), data_ids.len(), "distinct E2E data ids");

    let throttle = dbc
        .messages
        .iter()
        .find(|m| m.name == "TCU_ThrottleCmd")
        .unwrap();
    assert!(
        dbc.signal_attribute(throttle.id, "ThrottleReq", ATTR_SIGNAL_TIMEOUT)
            .is_some(),
        "the command's timeout"
    );

    // The codec's view of the same attributes.
    let codec = codec();
    assert_eq!(codec.throttle_timeout_ms(), 100);
    let cycles: Vec<u32> = MessageKind::ALL
        .iter()
        .map(|&k| codec.message(k).cycle_time_ms())
        .collect();
    assert_eq!(cycles, [10, 10, 0, 100]);
    // The five speeds the node sends (turbine, output shaft, propshaft, wheel,
    // vehicle), all in HIL_ShaftSpeeds.
    let speeds = dbc
        .messages
        .iter()
        .find(|m| m.name == "HIL_ShaftSpeeds")
        .unwrap();
    for name in [
        "TurbineSpeed",
        "OutputShaftSpeed",
        "PropShaftSpeed",
        "WheelSpeed",
        "VehicleSpeed",
    ] {
        assert!(
            speeds.signals.iter().any(|s| s.name == name),
            "HIL_ShaftSpeeds.{name}"
        );
    }
    assert_eq!(speeds.size, 8, "classic CAN");
}

#[test]
fn dbc_value_tables_match_the_rust_enums() {
    let dbc = can_dbc::Dbc::try_from(BUILTIN_DBC).unwrap();
    let id = |name: &str| dbc.messages.iter().find(|m| m.name == name).unwrap().id;
    let table = |msg: &str, sig: &str| -> Vec<(i64, String)> {
        dbc.value_descriptions_for_signal(id(msg), sig)
            .unwrap_or_else(|| panic!("VAL_ for {msg}.{sig}"))
            .iter()
            .map(|v| (v.id, v.description.clone()))
            .collect()
    };
    fn rust<T: Copy>(
        all: &[T],
        raw: fn(T) -> u8,
        label: fn(T) -> &'static str,
    ) -> Vec<(i64, String)> {
        all.iter()
            .map(|&v| (i64::from(raw(v)), label(v).to_owned()))
            .collect()
    }
    assert_eq!(
        table("HIL_ClunkEvent", "Mesh"),
        rust(ClunkMesh::ALL, ClunkMesh::raw_value, ClunkMesh::label)
    );
    assert_eq!(
        table("HIL_ClunkEvent", "Flank"),
        rust(ClunkFlank::ALL, ClunkFlank::raw_value, ClunkFlank::label)
    );
    assert_eq!(
        table("HIL_ClunkEvent", "Sided"),
        rust(ClunkSided::ALL, ClunkSided::raw_value, ClunkSided::label)
    );
    assert_eq!(
        table("HIL_NodeStatus", "State"),
        rust(NodeState::ALL, NodeState::raw_value, NodeState::label)
    );
    let names = DbcNames::default().shaft_speeds;
    assert_eq!(
        table("HIL_ShaftSpeeds", "SpeedPage"),
        [
            (i64::from(names.shaft_page), "shaft".to_owned()),
            (i64::from(names.wheel_page), "wheel".to_owned())
        ]
    );
}

// ---------------------------------------------------------------------------
// Loading other DBCs: names are a parameter, errors name what is missing.

fn load(text: &str, names: &DbcNames) -> Result<Codec, DbcLoadError> {
    Codec::from_dbc_str(text, names)
}

#[test]
fn a_bench_dbc_with_other_names_maps_by_name() {
    let bench = BUILTIN_DBC
        .replace("TCU_ThrottleCmd", "EMS_PedalRequest")
        .replace("ThrottleReq", "PedalPosReq")
        .replace("TurbineSpeed", "TurbSpd")
        .replace("SpeedPage", "SpdMux");
    assert!(matches!(
        load(&bench, &DbcNames::default()),
        Err(DbcLoadError::MissingMessage { message }) if message == "TCU_ThrottleCmd"
    ));
    // The mapping, as a bench config would give it: only what differs.
    let names: DbcNames = toml::from_str(
        r#"
        [throttle_cmd]
        message = "EMS_PedalRequest"
        throttle_req = "PedalPosReq"
        [shaft_speeds]
        turbine_speed = "TurbSpd"
        speed_page = "SpdMux"
        "#,
    )
    .unwrap();
    assert_eq!(names.shaft_speeds.output_shaft_speed, "OutputShaftSpeed");
    assert_eq!(
        (names.shaft_speeds.shaft_page, names.shaft_speeds.wheel_page),
        (0, 1)
    );
    assert_eq!(load(&bench, &names).unwrap(), codec());
}

#[test]
fn dbc_errors_name_the_message_or_signal() {
    let names = DbcNames::default();
    let err = |text: &str| load(text, &names).unwrap_err();

    let e = err(&BUILTIN_DBC.replace("SG_ TurbineSpeed", "SG_ TurbSpd"));
    assert!(
        matches!(&e, DbcLoadError::MissingSignal { message, signal }
            if message == "HIL_ShaftSpeeds" && signal == "TurbineSpeed"),
        "{e}"
    );
    assert_eq!(
        e.to_string(),
        "signal \"TurbineSpeed\" is not in message \"HIL_ShaftSpeeds\""
    );

    let e = err(&BUILTIN_DBC.replace("\"km/h\"", "\"mph\""));
    assert!(
        matches!(&e, DbcLoadError::UnitMismatch { signal, found, expected, .. }
            if signal == "VehicleSpeed" && found == "mph" && *expected == "km/h"),
        "{e}"
    );

    let e = err(&BUILTIN_DBC.replace(
        "SG_ WheelSpeed m1 : 16|16@1-",
        "SG_ WheelSpeed m1 : 23|16@0-",
    ));
    assert!(
        matches!(&e, DbcLoadError::BigEndian { signal, .. } if signal == "WheelSpeed"),
        "{e}"
    );

    let e = err(&BUILTIN_DBC.replace("BA_ \"E2EDataID\" BO_ 544 6688;\n", ""));
    assert!(
        matches!(&e, DbcLoadError::MissingAttribute { object, attribute }
            if object == "HIL_ClunkEvent" && *attribute == ATTR_E2E_DATA_ID),
        "{e}"
    );

    let e = err(&BUILTIN_DBC.replace(
        "BA_ \"E2EDataID\" BO_ 544 6688;",
        "BA_ \"E2EDataID\" BO_ 544 70000;",
    ));
    assert!(matches!(&e, DbcLoadError::BadAttribute { .. }), "{e}");

    let e = err(&BUILTIN_DBC.replace("BA_ \"GenSigTimeoutTime\" SG_ 256 ThrottleReq 100;", ""));
    assert!(
        matches!(&e, DbcLoadError::BadAttribute { object, attribute, .. }
            if object == "TCU_ThrottleCmd.ThrottleReq" && *attribute == ATTR_SIGNAL_TIMEOUT),
        "default 0 is no timeout: {e}"
    );

    let e = err(&BUILTIN_DBC.replace("SG_ Flank : 14|1@1+", "SG_ Flank : 13|1@1+"));
    assert!(
        matches!(&e, DbcLoadError::Overlap { signal, other, .. } if signal == "Flank" && other == "Mesh"),
        "{e}"
    );

    let e = err(&BUILTIN_DBC.replace(
        "SG_ CRC : 0|8@1+ (1,0) [0|255] \"\" HIL",
        "SG_ CRC : 4|8@1+ (1,0) [0|255] \"\" HIL",
    ));
    assert!(
        matches!(&e, DbcLoadError::BadCrcSignal { message, .. } if message == "TCU_ThrottleCmd"),
        "{e}"
    );

    // (Attributes go by id, so the clunk message takes the speeds' ones.)
    let e = err(&BUILTIN_DBC.replace("BO_ 544 HIL_ClunkEvent", "BO_ 528 HIL_ClunkEvent"));
    assert!(
        matches!(&e, DbcLoadError::DuplicateId { id: 0x210, first, second }
            if first == "HIL_ShaftSpeeds" && second == "HIL_ClunkEvent"),
        "{e}"
    );

    let e = err(&BUILTIN_DBC.replace(
        "BO_ 560 HIL_NodeStatus: 8",
        "BO_ 2147484208 HIL_NodeStatus: 8",
    ));
    assert!(
        matches!(&e, DbcLoadError::BadId { message, .. } if message == "HIL_NodeStatus"),
        "{e}"
    );

    assert!(matches!(err("this is not a DBC"), DbcLoadError::Parse(_)));

    let e = Codec::from_dbc_file(Path::new("/nonexistent/x.dbc"), &names).unwrap_err();
    assert!(matches!(e, DbcLoadError::Read { .. }), "{e}");
}

#[test]
fn multiplexing_is_taken_in_shaft_speeds_only_and_checked() {
    let names = DbcNames::default();
    let err = |text: &str| load(text, &names).unwrap_err();

    // Elsewhere a multiplexed signal or a multiplexor is still refused.
    let e = err(&BUILTIN_DBC.replace("SG_ State : 12|4", "SG_ State m0 : 12|4"));
    assert!(
        matches!(&e, DbcLoadError::Multiplexed { message, signal }
            if message == "HIL_NodeStatus" && signal == "State"),
        "{e}"
    );
    let e = err(&BUILTIN_DBC.replace("SG_ ThrottleReq : 16|16", "SG_ ThrottleReq M : 16|16"));
    assert!(
        matches!(&e, DbcLoadError::Multiplexed { message, signal }
            if message == "TCU_ThrottleCmd" && signal == "ThrottleReq"),
        "{e}"
    );
    // The E2E header must be on every page.
    let text = BUILTIN_DBC.replacen(
        "SG_ AliveCounter : 8|4@1+ (1,0) [0|14] \"\" TCU",
        "SG_ AliveCounter m0 : 8|4@1+ (1,0) [0|14] \"\" TCU",
        1,
    );
    let e = err(&text);
    assert!(
        matches!(&e, DbcLoadError::Multiplexed { message, signal }
            if message == "HIL_ShaftSpeeds" && signal == "AliveCounter"),
        "{e}"
    );

    // The multiplexor must be one, and raw unsigned.
    let e = err(&BUILTIN_DBC.replace("SG_ SpeedPage M :", "SG_ SpeedPage :"));
    assert!(
        matches!(&e, DbcLoadError::NotMultiplexor { signal, .. } if signal == "SpeedPage"),
        "{e}"
    );
    let e = err(&BUILTIN_DBC.replace("SG_ SpeedPage M : 12|4@1+", "SG_ SpeedPage M : 12|4@1-"));
    assert!(
        matches!(&e, DbcLoadError::BadMultiplexor { signal, .. } if signal == "SpeedPage"),
        "{e}"
    );
    let e = err(&BUILTIN_DBC.replace("SG_ SpeedPage M : 12|4", "SG_ SpeedPage M : 10|4"));
    assert!(
        matches!(&e, DbcLoadError::Overlap { signal, other, .. }
            if signal == "SpeedPage" && other == "AliveCounter"),
        "{e}"
    );

    // Speeds on the page the node expects.
    let e = err(&BUILTIN_DBC.replace("SG_ WheelSpeed m1 :", "SG_ WheelSpeed m0 :"));
    assert!(
        matches!(&e, DbcLoadError::WrongPage { signal, expected: 1, found: Some(0), .. }
            if signal == "WheelSpeed"),
        "{e}"
    );
    let e = err(&BUILTIN_DBC.replace("SG_ VehicleSpeed m1 :", "SG_ VehicleSpeed :"));
    assert!(
        matches!(&e, DbcLoadError::WrongPage { signal, expected: 1, found: None, .. }
            if signal == "VehicleSpeed"),
        "{e}"
    );
    assert_eq!(
        e.to_string(),
        "signal HIL_ShaftSpeeds.VehicleSpeed must be on page 1 (m1); it is plain"
    );
    // Pages may share bits with each other, never with the header.
    let e = err(&BUILTIN_DBC.replace("SG_ WheelSpeed m1 : 16|16", "SG_ WheelSpeed m1 : 8|16"));
    assert!(
        matches!(&e, DbcLoadError::Overlap { signal, other, .. }
            if signal == "WheelSpeed" && other == "AliveCounter"),
        "{e}"
    );
    let e = err(&BUILTIN_DBC.replace("SG_ VehicleSpeed m1 : 32|16", "SG_ VehicleSpeed m1 : 24|16"));
    assert!(
        matches!(&e, DbcLoadError::Overlap { signal, other, .. }
            if signal == "VehicleSpeed" && other == "WheelSpeed"),
        "{e}"
    );

    // Page values: in range, in the VAL_ table, distinct.
    let page = |shaft_page, wheel_page| {
        let mut n = DbcNames::default();
        n.shaft_speeds.shaft_page = shaft_page;
        n.shaft_speeds.wheel_page = wheel_page;
        n
    };
    let e = load(BUILTIN_DBC, &page(0, 2)).unwrap_err();
    assert!(matches!(&e, DbcLoadError::BadPage { page: 2, .. }), "{e}");
    let wide = BUILTIN_DBC.replace(
        "SG_ SpeedPage M : 12|4@1+ (1,0) [0|1]",
        "SG_ SpeedPage M : 12|4@1+ (1,0) [0|15]",
    );
    let e = load(&wide, &page(0, 2)).unwrap_err();
    assert!(
        matches!(&e, DbcLoadError::BadPage { page: 2, .. }),
        "not in VAL_: {e}"
    );
    let e = load(BUILTIN_DBC, &page(1, 1)).unwrap_err();
    assert!(matches!(&e, DbcLoadError::BadPage { page: 1, .. }), "{e}");
    // Swapped pages, as a bench DBC might number them: the codec follows.
    let swapped = BUILTIN_DBC
        .replace(" m0 : ", " mX : ")
        .replace(" m1 : ", " m0 : ")
        .replace(" mX : ", " m1 : ")
        .replace(
            "VAL_ 528 SpeedPage 0 \"shaft\" 1 \"wheel\" ;",
            "VAL_ 528 SpeedPage 0 \"wheel\" 1 \"shaft\" ;",
        );
    let c = load(&swapped, &page(1, 0)).unwrap();
    let f = c.encode_wheel_speeds(
        &WheelSpeeds {
            wheel_speed_rpm: 300.0,
            vehicle_speed_km_h: 35.0,
        },
        counter(6),
    );
    assert_eq!(f.data()[1], 0x06, "wheel page is 0 here");
    assert_eq!(c.speeds_page_kind(&f), Some(SpeedsPageKind::Wheel));
    // No page table at all: the range alone bounds the pages.
    let untabled = BUILTIN_DBC.replace("VAL_ 528 SpeedPage 0 \"shaft\" 1 \"wheel\" ;\n", "");
    assert_eq!(load(&untabled, &names).unwrap(), codec());

    // Extended multiplexing is refused.
    let extended = format!("{BUILTIN_DBC}SG_MUL_VAL_ 528 WheelSpeed SpeedPage 1-1;\n");
    let e = err(&extended);
    assert!(
        matches!(&e, DbcLoadError::ExtendedMultiplexing { message } if message == "HIL_ShaftSpeeds"),
        "{e}"
    );
}

#[test]
fn windows_1252_dbc_files_load() {
    // DBC editors often write Windows-1252: "µs" is the single byte 0xB5.
    let text = BUILTIN_DBC.replace("\"us\"", "\"\u{b5}s\"");
    let (before, after) = text.split_once('\u{b5}').unwrap();
    let mut bytes = before.as_bytes().to_vec();
    bytes.push(0xB5);
    bytes.extend_from_slice(after.as_bytes());
    assert!(std::str::from_utf8(&bytes).is_err());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cp1252.dbc");
    std::fs::write(&path, &bytes).unwrap();
    assert_eq!(
        Codec::from_dbc_file(&path, &DbcNames::default()).unwrap(),
        codec()
    );
}
