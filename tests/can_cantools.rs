//! The codec against cantools (PyPI): cantools encodes the same physical
//! values from the same DBC file, Python's own CRC-8 seals the frames, and
//! our decoder takes what Python sent.

#[path = "support/can_fixtures.rs"]
mod can_fixtures;
#[path = "support/python_venv.rs"]
mod python_venv;

use can_fixtures::{codec, dbc_path, frame};
use driveline_hil::can::*;
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;

// ---------------------------------------------------------------------------
// Against cantools (PyPI).

/// One case: what Rust encoded, and what to ask cantools for.
struct Case {
    rust: CanFrame,
    message: &'static str,
    counter: u8,
    signals: serde_json::Map<String, serde_json::Value>,
    /// For `HIL_ShaftSpeeds`, the page our decoder must find.
    page: Option<SpeedsPageKind>,
}

fn signals(pairs: &[(&str, f64)]) -> serde_json::Map<String, serde_json::Value> {
    pairs
        .iter()
        .map(|&(k, v)| (k.to_owned(), serde_json::json!(v)))
        .collect()
}

fn comparison_cases(codec: &Codec) -> Vec<Case> {
    // ChaCha8 is value-stable across rand_chacha releases: one seed, one set of cases.
    let mut rng = ChaCha8Rng::seed_from_u64(0x5EED_CAFE);
    let mut cases = Vec::new();
    let mut c = AliveCounter::ZERO;
    let mut next_counter = || {
        let now = c;
        c = c.next();
        now
    };

    // Edges and exact ties (x.5 raw: both sides round half to even), then random values.
    let mut throttle = vec![0.0, 100.0, 0.05, 0.15, 50.0, 33.3];
    throttle.extend((0..60).map(|_| rng.gen_range(0.0..=100.0)));
    for pct in throttle {
        let n = next_counter();
        cases.push(Case {
            rust: codec.encode_throttle(
                &ThrottleCmd {
                    throttle_req_pct: pct,
                },
                n,
            ),
            message: "TCU_ThrottleCmd",
            counter: n.get(),
            signals: signals(&[("ThrottleReq", pct)]),
            page: None,
        });
    }

    let mut shafts = vec![
        [0.0, 0.0, 0.0],
        [-8192.0, 8191.75, 0.125],
        [0.375, -0.125, -0.375],
        [1500.0, 1000.0, -2.5],
    ];
    shafts.extend((0..80).map(|_| {
        [
            rng.gen_range(-8192.0..=8191.75),
            rng.gen_range(-500.0..=8000.0),
            rng.gen_range(-50.0..=50.0),
        ]
    }));
    // The multiplexed HIL_ShaftSpeeds: cantools is given the page
    // (SpeedPage) and encodes that page's signals.
    let pages = DbcNames::default().shaft_speeds;
    for [t, o, p] in shafts {
        let n = next_counter();
        let v = ShaftSpeeds {
            turbine_speed_rpm: t,
            output_shaft_speed_rpm: o,
            prop_shaft_speed_rpm: p,
        };
        cases.push(Case {
            rust: codec.encode_shaft_speeds(&v, n),
            message: "HIL_ShaftSpeeds",
            counter: n.get(),
            signals: signals(&[
                ("SpeedPage", f64::from(pages.shaft_page)),
                ("TurbineSpeed", t),
                ("OutputShaftSpeed", o),
                ("PropShaftSpeed", p),
            ]),
            page: Some(SpeedsPageKind::Shaft),
        });
    }

    let mut wheels = vec![
        [0.0, 0.0],
        [-4096.0, 327.67],
        [4095.875, -327.68],
        [0.0625, 0.005],
    ];
    wheels.extend((0..80).map(|_| {
        [
            rng.gen_range(-4096.0..=4095.875),
            rng.gen_range(-327.68..=327.67),
        ]
    }));
    for [w, v] in wheels {
        let n = next_counter();
        let s = WheelSpeeds {
            wheel_speed_rpm: w,
            vehicle_speed_km_h: v,
        };
        cases.push(Case {
            rust: codec.encode_wheel_speeds(&s, n),
            message: "HIL_ShaftSpeeds",
            counter: n.get(),
            signals: signals(&[
                ("SpeedPage", f64::from(pages.wheel_page)),
                ("WheelSpeed", w),
                ("VehicleSpeed", v),
            ]),
            page: Some(SpeedsPageKind::Wheel),
        });
    }

    for k in 0..80u64 {
        let n = next_counter();
        let e = ClunkEventMsg {
            mesh: ClunkMesh::ALL[rng.gen_range(0..2usize)],
            flank: ClunkFlank::ALL[rng.gen_range(0..2usize)],
            sided: ClunkSided::ALL[rng.gen_range(0..2usize)],
            event_counter: (k * 37 % 256) as u8,
            impact_velocity_m_s: if k == 0 {
                6.5535
            } else {
                rng.gen_range(0.0..=1.0)
            },
            severity_j: if k == 0 {
                2.097151
            } else {
                rng.gen_range(0.0..=0.5)
            },
            manoeuvre: (k % 4) as u8,
        };
        cases.push(Case {
            rust: codec.encode_clunk_event(&e, n),
            message: "HIL_ClunkEvent",
            counter: n.get(),
            signals: signals(&[
                ("Mesh", f64::from(e.mesh.raw_value())),
                ("Flank", f64::from(e.flank.raw_value())),
                ("Sided", f64::from(e.sided.raw_value())),
                ("EventCounter", f64::from(e.event_counter)),
                ("ImpactVelocity", e.impact_velocity_m_s),
                ("Severity", e.severity_j),
                ("Manoeuvre", f64::from(e.manoeuvre)),
            ]),
            page: None,
        });
    }

    for k in 0..40u64 {
        let n = next_counter();
        let s = NodeStatus {
            state: NodeState::ALL[(k % 4) as usize],
            overrun_count: rng.gen_range(0..4096u32),
            e2e_error_count: if k == 0 {
                4095
            } else {
                rng.gen_range(0..4096u32)
            },
            cmd_timeout_count: rng.gen_range(0..256u32),
            max_compute_time_us: if k == 0 {
                65535
            } else {
                rng.gen_range(0..65536u32)
            },
        };
        cases.push(Case {
            rust: codec.encode_node_status(&s, n),
            message: "HIL_NodeStatus",
            counter: n.get(),
            signals: signals(&[
                ("State", f64::from(s.state.raw_value())),
                ("OverrunCount", f64::from(s.overrun_count)),
                ("E2EErrorCount", f64::from(s.e2e_error_count)),
                ("CmdTimeoutCount", f64::from(s.cmd_timeout_count)),
                ("MaxComputeTime", f64::from(s.max_compute_time_us)),
            ]),
            page: None,
        });
    }
    cases
}

#[test]
fn codec_matches_cantools_and_an_independent_python_crc() {
    let Some(python) = python_venv::venv_python("cantools") else {
        return;
    };
    let codec = codec();
    let cases = comparison_cases(&codec);
    let request = serde_json::json!({
        "dbc": dbc_path(),
        "cases": cases.iter().map(|c| serde_json::json!({
            "message": c.message,
            "counter": c.counter,
            "signals": c.signals,
        })).collect::<Vec<_>>(),
    });
    let out = python_venv::run_script(
        &python,
        "cantools/encode.py",
        &[],
        request.to_string().as_bytes(),
    );
    let reference: Vec<serde_json::Value> = serde_json::from_slice(&out).unwrap();
    assert_eq!(reference.len(), cases.len());

    for (case, r) in cases.iter().zip(&reference) {
        let what = format!("{} {:?}", case.message, case.signals);
        let layout = codec.message(codec.kind_of_frame(&case.rust).unwrap());
        let e2e = layout.e2e();

        // Signal bytes: cantools' with CRC and counter 0, against ours with
        // the CRC byte and counter nibble cleared.
        let cantools_signals = frame(r["signals_only"].as_str().unwrap());
        let mut ours = *case.rust.padded_data();
        ours[usize::from(e2e.crc_byte)] = 0;
        let nibble = e2e.counter_start_bit;
        let word = u64::from_le_bytes(ours) & !(0xF_u64 << nibble);
        let ours = CanFrame::from_parts(
            case.rust.standard_id().unwrap(),
            case.rust.dlc(),
            word.to_le_bytes(),
        )
        .unwrap();
        assert_eq!(ours, cantools_signals, "signal bytes, {what}");

        // Whole frame: counter by cantools, CRC by Python's own CRC-8.
        let python_frame = frame(r["frame"].as_str().unwrap());
        assert_eq!(case.rust, python_frame, "sealed frame, {what}");

        // And our decoder takes Python's frame.
        let mut rx = E2eReceiver::new();
        let ok = match codec.kind_of_frame(&python_frame).unwrap() {
            MessageKind::ThrottleCmd => codec.decode_throttle(&python_frame, &mut rx).is_ok(),
            MessageKind::ShaftSpeeds => {
                let got = codec.decode_speeds(&python_frame, &mut rx);
                got.map(|p| Some(p.kind())) == Ok(case.page)
            }
            MessageKind::ClunkEvent => codec.decode_clunk_event(&python_frame, &mut rx).is_ok(),
            MessageKind::NodeStatus => codec.decode_node_status(&python_frame, &mut rx).is_ok(),
        };
        assert!(ok, "decode of cantools' frame, {what}");
    }
    let pages = |k| cases.iter().filter(|c| c.page == Some(k)).count();
    assert!(pages(SpeedsPageKind::Shaft) > 0 && pages(SpeedsPageKind::Wheel) > 0);
    eprintln!(
        "cantools agrees on {} frames ({} shaft-page and {} wheel-page HIL_ShaftSpeeds)",
        cases.len(),
        pages(SpeedsPageKind::Shaft),
        pages(SpeedsPageKind::Wheel)
    );
}
