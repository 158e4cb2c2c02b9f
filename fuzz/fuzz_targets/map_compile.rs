//! The signal-map compiler on an arbitrary map and DBC together (seeded with
//! the shipped maps and the DBCs they compile against).
//!
//! Input: map text, a line `----`, then DBC text (no separator: the whole
//! input is the map, over the built-in DBC).
//!
//! Invariants: compilation never panics; every error names the map file and,
//! with a line, one within the map's text; a map it returns is total: every
//! page of every sent message encodes, also for NaN, ±∞ and huge inputs,
//! within the message's length; every received message decodes its own
//! encoding (fresh counter state) to finite values.
#![no_main]

use driveline_hil::can::dbc::parse_dbc;
use driveline_hil::can::map::compile::{compile_text, VehicleContext};
use driveline_hil::can::map::{CompiledMap, RxState};
use driveline_hil::can::signal::MAX_PAYLOAD_LEN;
use driveline_hil::can::BUILTIN_DBC;
use driveline_hil::quantity::{Command, CommandValues, Quantity, QuantityValues};
use libfuzzer_sys::fuzz_target;

const PROBES: [f64; 6] = [0.0, 1.0, -1e12, 1e12, f64::INFINITY, f64::NAN];

fn check(map: &CompiledMap) {
    for p in PROBES {
        let mut values = QuantityValues::default();
        for q in Quantity::ALL {
            values.set(q, p);
        }
        for m in &map.tx {
            for page in 0..m.pages.len() {
                let mut data = [0u8; MAX_PAYLOAD_LEN];
                let len = m.encode(page, &values, 7, &mut data);
                assert_eq!(len, m.len);
            }
        }
        let mut commands = CommandValues::default();
        for c in Command::ALL {
            commands.set(c, p);
        }
        for m in &map.rx {
            let mut data = [0u8; MAX_PAYLOAD_LEN];
            let len = usize::from(m.encode(&commands, 3, &mut data));
            let mut out = CommandValues::default();
            // The map's limits may refuse the probe; the DBC's range never
            // does, since encoding saturates into it.
            match m.decode(&data[..len], &mut RxState::default(), &mut out) {
                Ok(()) => {
                    for c in Command::ALL {
                        if let Some(v) = out.get(c) {
                            assert!(v.is_finite(), "{c:?} = {v}");
                        }
                    }
                }
                Err(kind) => assert_eq!(
                    kind,
                    driveline_hil::can::RejectKind::OutOfRange,
                    "{}: own frame refused",
                    m.name
                ),
            }
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let (map_text, dbc_text) = text.split_once("\n----\n").unwrap_or((text, BUILTIN_DBC));
    let Ok(dbc) = parse_dbc(dbc_text) else {
        return;
    };
    let vehicle = VehicleContext { tyre_radius_m: 0.31 };
    match compile_text(map_text, "fuzz.toml", &dbc, "fuzz.dbc", vehicle) {
        Ok(c) => check(&c.map),
        Err(e) => {
            let lines = map_text.lines().count() + 1;
            for err in e.errors.iter().chain(&e.warnings) {
                assert_eq!(err.file, "fuzz.toml");
                if let Some(l) = err.line {
                    assert!(l >= 1 && l <= lines, "line {l} of {lines}: {err}");
                }
            }
        }
    }
});
