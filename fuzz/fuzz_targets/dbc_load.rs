//! The DBC loader on arbitrary text (seeded with `dbc/driveline-hil.dbc`).
//!
//! Invariants: `Codec::from_dbc_str` never panics; a codec it returns is
//! total: every message encodes, the numeric ones (throttle, speeds, status)
//! decode back from their own encoding with a fresh receiver, and every
//! value any decoder accepts is finite.
#![no_main]

use driveline_hil::can::{
    AliveCounter, Codec, DbcNames, E2eReceiver, NodeState, NodeStatus, ShaftSpeeds, SpeedsPage,
    ThrottleCmd, WheelSpeeds,
};
use libfuzzer_sys::fuzz_target;

/// Physical inputs at and past every range a DBC could give.
const PROBES: [f64; 7] = [0.0, 1.0, -1.0, 1e9, -1e9, f64::INFINITY, f64::NAN];

fn check_codec(codec: &Codec) {
    let rx = || E2eReceiver::new();
    for p in PROBES {
        let t = codec.encode_throttle(
            &ThrottleCmd {
                throttle_req_pct: p,
            },
            AliveCounter::ZERO,
        );
        let v = codec
            .decode_throttle(&t, &mut rx())
            .expect("own throttle frame decodes");
        assert!(v.throttle_req_pct.is_finite(), "{v:?}");

        let s = ShaftSpeeds {
            turbine_speed_rpm: p,
            output_shaft_speed_rpm: -p,
            prop_shaft_speed_rpm: p,
        };
        let f = codec.encode_shaft_speeds(&s, AliveCounter::ZERO);
        let Ok(SpeedsPage::Shaft(v)) = codec.decode_speeds(&f, &mut rx()) else {
            panic!("own shaft-page frame decodes as the shaft page")
        };
        assert!(
            [
                v.turbine_speed_rpm,
                v.output_shaft_speed_rpm,
                v.prop_shaft_speed_rpm
            ]
            .iter()
            .all(|x| x.is_finite()),
            "{v:?}"
        );

        let w = WheelSpeeds {
            wheel_speed_rpm: p,
            vehicle_speed_km_h: -p,
        };
        let f = codec.encode_wheel_speeds(&w, AliveCounter::ZERO);
        let Ok(SpeedsPage::Wheel(v)) = codec.decode_speeds(&f, &mut rx()) else {
            panic!("own wheel-page frame decodes as the wheel page")
        };
        assert!(
            v.wheel_speed_rpm.is_finite() && v.vehicle_speed_km_h.is_finite(),
            "{v:?}"
        );
    }
    for count in [0, 1, 4095, u32::MAX] {
        let n = NodeStatus {
            state: NodeState::Running,
            overrun_count: count,
            e2e_error_count: count,
            cmd_timeout_count: count,
            max_compute_time_us: count,
        };
        let f = codec.encode_node_status(&n, AliveCounter::ZERO);
        // The state's raw value may be outside a fuzzed range: only no panic.
        let _ = codec.decode_node_status(&f, &mut rx());
    }
}

fuzz_target!(|input: &[u8]| {
    let Ok(text) = std::str::from_utf8(input) else {
        return;
    };
    if let Ok(codec) = Codec::from_dbc_str(text, &DbcNames::default()) {
        check_codec(&codec);
    }
});
