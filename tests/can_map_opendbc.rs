//! The shipped Volkswagen MQB map (`hil-configs/maps/vw_mqb.toml`) against
//! opendbc's own DBC and code: the map compiles against `vw_mqb.dbc` from
//! the opendbc package (found through `DRIVELINE_DBC_PATH`, as a user's
//! would be), every frame the node would send decodes in opendbc's parser
//! to the values encoded with opendbc's Volkswagen checksum, and the
//! controller's `Getriebe_11` packed by opendbc's CANPacker decodes to the
//! torque request it carries.

use std::path::Path;

#[path = "support/python_venv.rs"]
mod python_venv;

use driveline_hil::can::map::compile::{VehicleContext, DBC_PATH_ENV};
use driveline_hil::can::map::{CompiledMap, RxState};
use driveline_hil::can::signal::MAX_PAYLOAD_LEN;
use driveline_hil::can::RejectKind;
use driveline_hil::quantity::{Command, CommandValues, Quantity, QuantityValues};
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;

const VEHICLE: VehicleContext = VehicleContext {
    tyre_radius_m: 0.31,
};

fn script(python: &Path, args: &[&str], input: &str) -> String {
    let out = python_venv::run_script(python, "opendbc/decode.py", args, input.as_bytes());
    String::from_utf8(out).expect("utf-8")
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn the_mqb_map_speaks_opendbcs_vw_mqb() {
    let Some(python) = python_venv::venv_python("opendbc") else {
        return;
    };
    // The only test in this binary, so setting the variable races nothing.
    std::env::set_var(DBC_PATH_ENV, python_venv::opendbc_dbc_dir(&python));
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-configs/maps/vw_mqb.toml");
    let compiled = CompiledMap::load(&path, VEHICLE).unwrap_or_else(|e| panic!("{e}"));
    assert!(compiled.warnings.is_empty(), "{:?}", compiled.warnings);
    let map = compiled.map;
    let names = |restbus: bool| -> Vec<&str> {
        map.tx
            .iter()
            .filter(|m| m.restbus == restbus)
            .map(|m| m.name.as_str())
            .collect()
    };
    assert_eq!(
        names(false),
        ["Motor_11", "Motor_12", "Motor_20", "ESP_19", "ESP_21"]
    );
    // The restbus: every message of the absent airbag ECU, then the list.
    assert_eq!(
        names(true),
        [
            "Airbag_01",
            "Airbag_02",
            "Airbag_03",
            "KN_Airbag_01",
            "NMH_Airbag_01",
            "RGS_VL_01",
            "Klemmen_Status_01",
            "ESP_05",
            "Kombi_01"
        ]
    );

    // The node's frames, over 40 counter values and random quantities.
    let mut rng = ChaCha8Rng::seed_from_u64(0x00DB_C0DE);
    let mut lines = String::new();
    let mut expected = Vec::new();
    for c in 0..40u32 {
        let mut v = QuantityValues::default();
        v.set(Quantity::EngineSpeed, rng.gen_range(0.0..700.0));
        v.set(Quantity::EngineTorque, rng.gen_range(-100.0..400.0));
        v.set(Quantity::Throttle, rng.gen_range(0.0..100.0));
        for q in [
            Quantity::WheelSpeedFrontLeft,
            Quantity::WheelSpeedFrontRight,
            Quantity::WheelSpeedRearLeft,
            Quantity::WheelSpeedRearRight,
        ] {
            v.set(q, rng.gen_range(0.0..120.0));
        }
        v.set(Quantity::VehicleSpeed, rng.gen_range(0.0..40.0));
        for m in &map.tx {
            let mut data = [0u8; MAX_PAYLOAD_LEN];
            let len = usize::from(m.encode(0, &v, c, &mut data));
            lines.push_str(&format!("{:X}\t{}\n", m.id.id, hex(&data[..len])));
            expected.push((m, v, c));
        }
    }
    let out = script(&python, &["vw_mqb"], &lines);
    let decoded: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(decoded.len(), expected.len());
    let mut checked_crc = 0;
    for ((m, v, c), d) in expected.iter().zip(&decoded) {
        assert_eq!(d["message"], m.name.as_str());
        let sig = |n: &str| {
            d["signals"][n]
                .as_f64()
                .unwrap_or_else(|| panic!("{} has no {n}", m.name))
        };
        for s in &m.pages[0].signals {
            let want = v.get(s.quantity) * s.from_si;
            let (lo, hi) = s.layout.physical_range();
            let want = want.clamp(lo, hi);
            let name = signal_name(&m.name, s.quantity);
            let got = sig(name);
            assert!(
                (got - want).abs() <= s.layout.factor().abs() / 2.0 + 1e-9,
                "{}.{name}: opendbc decodes {got}, the node encoded {want}",
                m.name
            );
        }
        if let Some(k) = &m.checksum {
            // opendbc checks the checksum of the signals it calls CHECKSUM;
            // the _CRC ones it does not know are checked by can_checksum's
            // comparison of the algorithm itself.
            if d["checksum_ok"].is_boolean() {
                assert_eq!(
                    d["checksum_ok"],
                    true,
                    "{} counter {c}: opendbc refuses our {}",
                    m.name,
                    k.algorithm.name()
                );
                checked_crc += 1;
            }
            let counter_name = ["COUNTER".to_owned(), format!("{}_BZ", m.name)]
                .into_iter()
                .find(|n| d["signals"].get(n).is_some())
                .unwrap_or_else(|| panic!("{}: no counter in opendbc's decode", m.name));
            assert_eq!(sig(&counter_name), f64::from(c % 16), "{}", m.name);
        }
    }
    assert_eq!(
        checked_crc,
        5 * 40,
        "Motor_20, ESP_21 and the restbus's Airbag_01, Klemmen_Status_01 and ESP_05 over 40 counters"
    );

    // The controller's torque request, packed by opendbc's CANPacker.
    let rx = &map.rx[0];
    assert_eq!(rx.name, "Getriebe_11");
    let mut lines = String::new();
    let mut sent = Vec::new();
    for c in 0..48u32 {
        let torque = f64::from(rng.gen_range(-200..400));
        let status = rng.gen_range(0..4);
        lines.push_str(&format!(
            "Getriebe_11\t{{\"GE_MMom_Soll_02\": {torque}, \"GE_MMom_Status_02\": {status}, \"COUNTER_DISABLED\": {}}}\n",
            c % 16
        ));
        sent.push((torque, status));
    }
    let out = script(&python, &["vw_mqb", "pack"], &lines);
    let mut state = RxState::default();
    for (line, (torque, status)) in out.lines().zip(&sent) {
        let (id, payload) = line.split_once('\t').unwrap();
        assert_eq!(u32::from_str_radix(id, 16).unwrap(), rx.id.id);
        let data: Vec<u8> = (0..payload.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&payload[i..i + 2], 16).unwrap())
            .collect();
        let mut out = CommandValues::default();
        assert_eq!(rx.decode(&data, &mut state, &mut out), Ok(()), "{line}");
        assert_eq!(out.get(Command::TorqueRequestNm), Some(*torque));
        assert_eq!(
            out.get(Command::RequestActive),
            Some(f64::from(u8::from(*status != 0)))
        );
        // One flipped payload bit: the Volkswagen CRC catches it.
        let mut bad = data.clone();
        bad[3] ^= 0x10;
        let mut fresh = RxState::default();
        assert_eq!(
            rx.decode(&bad, &mut fresh, &mut out),
            Err(RejectKind::BadCrc)
        );
    }
}

/// The DBC signal a quantity was mapped to in `vw_mqb.toml` (first one).
fn signal_name(message: &str, q: Quantity) -> &'static str {
    match (message, q) {
        ("Motor_11", Quantity::EngineTorque) => "MO_Mom_Ist_Summe",
        ("Motor_12", Quantity::EngineSpeed) => "MO_Drehzahl_01",
        ("Motor_20", Quantity::Throttle) => "MO_Fahrpedalrohwert_01",
        ("ESP_19", Quantity::WheelSpeedFrontLeft) => "ESP_VL_Radgeschw_02",
        ("ESP_19", Quantity::WheelSpeedFrontRight) => "ESP_VR_Radgeschw_02",
        ("ESP_19", Quantity::WheelSpeedRearLeft) => "ESP_HL_Radgeschw_02",
        ("ESP_19", Quantity::WheelSpeedRearRight) => "ESP_HR_Radgeschw_02",
        ("ESP_21", Quantity::VehicleSpeed) => "ESP_v_Signal",
        other => panic!("no signal for {other:?}"),
    }
}
