//! The compiled codec (`can::codec`): the encoder's bytes against hand-checked
//! candump fixtures, the multiplexed speed pages, round trips within half a
//! step, saturation instead of wrapping, signal layouts, values outside the
//! DBC's tables rejected, and encode and decode allocating nothing.

#[path = "support/can_fixtures.rs"]
mod can_fixtures;
#[path = "support/counting_alloc.rs"]
mod counting_alloc;

use can_fixtures::{codec, counter, crc8_bitwise, frame, with_good_crc};
use counting_alloc::allocations_in;
use driveline_hil::can::codec::{LayoutError, SignalSpec};
use driveline_hil::can::signal::ByteOrder;
use driveline_hil::can::*;

// ---------------------------------------------------------------------------
// Fixtures: the encoder's bytes, hand-checked (CRC from an independent
// bitwise implementation).

#[test]
fn throttle_fixture() {
    let codec = codec();
    let cmd = ThrottleCmd {
        throttle_req_pct: 50.0,
    };
    // ThrottleReq raw 500 = 0x01F4 at bytes 2..3, counter 0, CRC 0x36.
    let f = codec.encode_throttle(&cmd, counter(0));
    assert_eq!(f, frame("100#3600F401"));
    assert_eq!(
        f.data()[0],
        crc8_bitwise(&[0x01, 0x1A, 0x00, 0xF4, 0x01]),
        "CRC over data id 0x1A01 (low, high) and bytes 1..3"
    );
    let mut rx = E2eReceiver::new();
    assert_eq!(
        codec.decode_throttle(&frame("100#3600F401"), &mut rx),
        Ok(cmd)
    );
}

#[test]
fn shaft_speeds_fixture() {
    let codec = codec();
    let speeds = ShaftSpeeds {
        turbine_speed_rpm: 1500.0,      // raw 6000 = 0x1770
        output_shaft_speed_rpm: 1000.0, // raw 4000 = 0x0FA0
        prop_shaft_speed_rpm: -2.5,     // raw -10 = 0xFFF6
    };
    // SpeedPage 0 (bits 12..15) and counter 5 share byte 1.
    let f = codec.encode_shaft_speeds(&speeds, counter(5));
    assert_eq!(f, frame("210#50057017A00FF6FF"));
    let mut rx = E2eReceiver::new();
    assert_eq!(
        codec.decode_speeds(&f, &mut rx),
        Ok(SpeedsPage::Shaft(speeds))
    );
}

#[test]
fn wheel_speeds_fixture_is_page_1_of_shaft_speeds() {
    let codec = codec();
    let speeds = WheelSpeeds {
        wheel_speed_rpm: 300.0,   // raw 2400 = 0x0960
        vehicle_speed_km_h: 35.0, // raw 3500 = 0x0DAC
    };
    // Same id as page 0, 8 bytes; byte 1 = SpeedPage 1 << 4 | counter 6.
    let f = codec.encode_wheel_speeds(&speeds, counter(6));
    assert_eq!(f, frame("210#A0166009AC0D0000"));
    assert_eq!(
        f.data()[0],
        crc8_bitwise(&[0x10, 0x1A, 0x16, 0x60, 0x09, 0xAC, 0x0D, 0x00, 0x00]),
        "CRC over the message's data id 0x1A10 (low, high) and bytes 1..7"
    );
    let mut rx = E2eReceiver::new();
    assert_eq!(
        codec.decode_speeds(&f, &mut rx),
        Ok(SpeedsPage::Wheel(speeds))
    );
    assert_eq!(codec.speeds_page_kind(&f), Some(SpeedsPageKind::Wheel));
}

#[test]
fn speed_pages_share_one_counter_sequence_and_one_receiver() {
    let codec = codec();
    let shaft = ShaftSpeeds {
        turbine_speed_rpm: 1500.0,
        output_shaft_speed_rpm: 1000.0,
        prop_shaft_speed_rpm: 2.5,
    };
    let wheel = WheelSpeeds {
        wheel_speed_rpm: 300.0,
        vehicle_speed_km_h: 35.0,
    };
    // As the node sends them: page 0 then page 1 each cycle, counters
    // consecutive across the pages, through the 14 → 0 wrap.
    let mut rx = E2eReceiver::new();
    let mut c = counter(9);
    for _ in 0..20 {
        let f0 = codec.encode_shaft_speeds(&shaft, c);
        let f1 = codec.encode_wheel_speeds(&wheel, c.next());
        assert_eq!(f0.id(), f1.id());
        assert_eq!(codec.kind_of_frame(&f1), Some(MessageKind::ShaftSpeeds));
        assert_eq!(codec.speeds_page_kind(&f0), Some(SpeedsPageKind::Shaft));
        assert_eq!(
            codec.decode_speeds(&f0, &mut rx),
            Ok(SpeedsPage::Shaft(shaft))
        );
        assert_eq!(
            codec.decode_speeds(&f1, &mut rx),
            Ok(SpeedsPage::Wheel(wheel))
        );
        c = c.next().next();
    }
    assert_eq!((rx.accepted(), rx.rejects().total()), (40, 0));

    // Both pages with one counter: the second is a repeat, whatever its page.
    let f0 = codec.encode_shaft_speeds(&shaft, c);
    let f1 = codec.encode_wheel_speeds(&wheel, c);
    assert!(codec.decode_speeds(&f0, &mut rx).is_ok());
    assert_eq!(
        codec.decode_speeds(&f1, &mut rx),
        Err(RejectKind::RepeatedCounter)
    );
    // A lost page 1 shows as a skipped counter on the next page 0.
    c = c.next();
    let f0 = codec.encode_shaft_speeds(&shaft, c.next());
    assert_eq!(
        codec.decode_speeds(&f0, &mut rx),
        Err(RejectKind::SkippedCounter)
    );
}

#[test]
fn a_speed_page_outside_its_value_table_is_out_of_range() {
    let codec = codec();
    let mut rx = E2eReceiver::new();
    // SpeedPage 2, counter 7, right CRC (fixture from Python).
    let page2 = with_good_crc(
        &codec,
        MessageKind::ShaftSpeeds,
        vec![0, 0x27, 0, 0, 0, 0, 0, 0],
    );
    assert_eq!(page2, frame("210#6627000000000000"));
    assert_eq!(codec.speeds_page_kind(&page2), None);
    assert_eq!(
        codec.decode_speeds(&page2, &mut rx),
        Err(RejectKind::OutOfRange)
    );
    // Every value of the nibble but the table's two.
    for page in 2u8..16 {
        let f = with_good_crc(
            &codec,
            MessageKind::ShaftSpeeds,
            vec![0, page << 4, 0, 0, 0, 0, 0, 0],
        );
        assert_eq!(
            codec.decode_speeds(&f, &mut E2eReceiver::new()),
            Err(RejectKind::OutOfRange),
            "page {page}"
        );
    }
    // The counter of the rejected frame was consumed (as for any range reject).
    let f = codec.encode_wheel_speeds(
        &WheelSpeeds {
            wheel_speed_rpm: 1.0,
            vehicle_speed_km_h: 0.1,
        },
        counter(8),
    );
    assert!(codec.decode_speeds(&f, &mut rx).is_ok());
    // A page frame one byte short is the wrong length, not another page.
    let short = CanFrame::new(f.standard_id().unwrap(), &f.data()[..6]).unwrap();
    assert_eq!(codec.speeds_page_kind(&short), None);
    assert_eq!(
        codec.decode_speeds(&short, &mut rx),
        Err(RejectKind::WrongLength)
    );
}

// ---------------------------------------------------------------------------
// Round trips and saturation.

#[test]
fn every_message_round_trips_within_half_a_step() {
    let codec = codec();
    let c = counter(3);

    let s = ShaftSpeeds {
        turbine_speed_rpm: 1623.37,
        output_shaft_speed_rpm: -12.6,
        prop_shaft_speed_rpm: 8000.1,
    };
    let Ok(SpeedsPage::Shaft(got)) =
        codec.decode_speeds(&codec.encode_shaft_speeds(&s, c), &mut E2eReceiver::new())
    else {
        panic!("page 0 decodes as shaft speeds");
    };
    assert!((got.turbine_speed_rpm - s.turbine_speed_rpm).abs() <= 0.125);
    assert!((got.output_shaft_speed_rpm - s.output_shaft_speed_rpm).abs() <= 0.125);
    assert!((got.prop_shaft_speed_rpm - s.prop_shaft_speed_rpm).abs() <= 0.125);

    let w = WheelSpeeds {
        wheel_speed_rpm: 301.23,
        vehicle_speed_km_h: -3.217,
    };
    let Ok(SpeedsPage::Wheel(got)) =
        codec.decode_speeds(&codec.encode_wheel_speeds(&w, c), &mut E2eReceiver::new())
    else {
        panic!("page 1 decodes as wheel speeds");
    };
    assert!((got.wheel_speed_rpm - w.wheel_speed_rpm).abs() <= 0.0625);
    assert!((got.vehicle_speed_km_h - w.vehicle_speed_km_h).abs() <= 0.005);

    for &mesh in ClunkMesh::ALL {
        for &flank in ClunkFlank::ALL {
            for &sided in ClunkSided::ALL {
                let e = ClunkEventMsg {
                    mesh,
                    flank,
                    sided,
                    event_counter: 201,
                    impact_velocity_m_s: 0.2133285,
                    severity_j: 0.025833638,
                    manoeuvre: 1,
                };
                let f = codec.encode_clunk_event(&e, c);
                let got = codec
                    .decode_clunk_event(&f, &mut E2eReceiver::new())
                    .unwrap();
                assert_eq!((got.mesh, got.flank, got.sided), (mesh, flank, sided));
                assert_eq!(got.event_counter, 201);
                assert!((got.impact_velocity_m_s - e.impact_velocity_m_s).abs() <= 0.00005);
                assert!((got.severity_j - e.severity_j).abs() <= 0.5e-6);
                assert_eq!(got.manoeuvre, 1);
            }
        }
    }

    for &state in NodeState::ALL {
        let n = NodeStatus {
            state,
            overrun_count: 17,
            e2e_error_count: 4000,
            cmd_timeout_count: 3,
            max_compute_time_us: 612,
        };
        let f = codec.encode_node_status(&n, c);
        assert_eq!(codec.decode_node_status(&f, &mut E2eReceiver::new()), Ok(n));
    }
}

#[test]
fn encode_saturates_instead_of_wrapping() {
    let codec = codec();
    let mut rx = E2eReceiver::new();
    let mut c = AliveCounter::ZERO;
    let mut throttle = |pct: f64| {
        let f = codec.encode_throttle(
            &ThrottleCmd {
                throttle_req_pct: pct,
            },
            c,
        );
        c = c.next();
        codec.decode_throttle(&f, &mut rx).unwrap().throttle_req_pct
    };
    assert_eq!(throttle(150.0), 100.0);
    assert_eq!(throttle(-5.0), 0.0);
    assert_eq!(throttle(f64::INFINITY), 100.0);
    assert_eq!(throttle(f64::NAN), 0.0);
    assert_eq!(throttle(33.34), 33.300000000000004); // raw 333 · 0.1

    let s = codec.encode_shaft_speeds(
        &ShaftSpeeds {
            turbine_speed_rpm: 1e9,
            output_shaft_speed_rpm: -1e9,
            prop_shaft_speed_rpm: f64::NAN,
        },
        AliveCounter::ZERO,
    );
    let Ok(SpeedsPage::Shaft(got)) = codec.decode_speeds(&s, &mut E2eReceiver::new()) else {
        panic!("page 0 decodes as shaft speeds");
    };
    assert_eq!(got.turbine_speed_rpm, 8191.75);
    assert_eq!(got.output_shaft_speed_rpm, -8192.0);
    assert_eq!(got.prop_shaft_speed_rpm, 0.0);

    let n = codec.encode_node_status(
        &NodeStatus {
            state: NodeState::Running,
            overrun_count: 1_000_000,
            e2e_error_count: u32::MAX,
            cmd_timeout_count: 256,
            max_compute_time_us: 70_000,
        },
        AliveCounter::ZERO,
    );
    let got = codec
        .decode_node_status(&n, &mut E2eReceiver::new())
        .unwrap();
    assert_eq!(
        (
            got.overrun_count,
            got.e2e_error_count,
            got.cmd_timeout_count,
            got.max_compute_time_us
        ),
        (4095, 4095, 255, 65535)
    );
}

#[test]
fn signal_layout_rounds_half_to_even_like_python() {
    let sig = SignalLayout::new(
        &SignalSpec {
            start_bit: 16,
            bit_len: 16,
            byte_order: ByteOrder::Intel,
            signed: true,
            factor: 0.25,
            offset: 0.0,
            min: -8192.0,
            max: 8191.75,
        },
        8,
    )
    .unwrap();
    assert_eq!(sig.raw_from_physical(0.125), 0);
    assert_eq!(sig.raw_from_physical(0.375), 2);
    assert_eq!(sig.raw_from_physical(-0.125), 0);
    assert_eq!(sig.raw_from_physical(-0.375), -2);
    assert_eq!((sig.raw_min(), sig.raw_max()), (-32768, 32767));
}

#[test]
fn signal_layout_refuses_what_it_cannot_encode() {
    let spec = SignalSpec {
        start_bit: 0,
        bit_len: 8,
        byte_order: ByteOrder::Intel,
        signed: false,
        factor: 1.0,
        offset: 0.0,
        min: 0.0,
        max: 0.0,
    };
    assert_eq!(
        SignalLayout::new(&SignalSpec { bit_len: 0, ..spec }, 8),
        Err(LayoutError::BadLength { bit_len: 0 })
    );
    assert_eq!(
        SignalLayout::new(
            &SignalSpec {
                bit_len: 65,
                ..spec
            },
            8
        ),
        Err(LayoutError::BadLength { bit_len: 65 })
    );
    assert_eq!(
        SignalLayout::new(
            &SignalSpec {
                start_bit: 60,
                ..spec
            },
            8
        ),
        Err(LayoutError::OutOfFrame {
            start_bit: 60,
            end: 68,
            frame_len: 8
        })
    );
    assert_eq!(
        SignalLayout::new(
            &SignalSpec {
                start_bit: 28,
                ..spec
            },
            4
        ),
        Err(LayoutError::OutOfFrame {
            start_bit: 28,
            end: 36,
            frame_len: 4
        })
    );
    assert!(matches!(
        SignalLayout::new(
            &SignalSpec {
                factor: 0.0,
                ..spec
            },
            8
        ),
        Err(LayoutError::BadScaling { .. })
    ));
    assert!(matches!(
        SignalLayout::new(
            &SignalSpec {
                min: 300.0,
                max: 400.0,
                ..spec
            },
            8
        ),
        Err(LayoutError::EmptyRange { .. })
    ));
    // min == max == 0: the raw type's whole range.
    let full = SignalLayout::new(&spec, 8).unwrap();
    assert_eq!((full.raw_min(), full.raw_max()), (0, 255));
}

// ---------------------------------------------------------------------------
// Raw values outside the DBC's value tables.

#[test]
fn out_of_range_enum_values_are_rejected() {
    let codec = codec();
    let e = ClunkEventMsg {
        mesh: ClunkMesh::FinalDrive,
        flank: ClunkFlank::Coast,
        sided: ClunkSided::Double,
        event_counter: 9,
        impact_velocity_m_s: 0.1,
        severity_j: 0.01,
        manoeuvre: 2,
    };
    let f = codec.encode_clunk_event(&e, counter(0));
    // Mesh (bits 12..13) = 2: no such mesh.
    let mut bytes = f.data().to_vec();
    bytes[1] = (bytes[1] & !0x30) | 0x20;
    let bad_mesh = with_good_crc(&codec, MessageKind::ClunkEvent, bytes);
    let mut rx = E2eReceiver::new();
    assert_eq!(
        codec.decode_clunk_event(&bad_mesh, &mut rx),
        Err(RejectKind::OutOfRange)
    );

    // State (bits 12..15) = 9: no such state.
    let s = codec.encode_node_status(
        &NodeStatus {
            state: NodeState::Fault,
            overrun_count: 0,
            e2e_error_count: 0,
            cmd_timeout_count: 0,
            max_compute_time_us: 0,
        },
        counter(0),
    );
    let mut bytes = s.data().to_vec();
    bytes[1] = (bytes[1] & 0x0F) | 0x90;
    let bad_state = with_good_crc(&codec, MessageKind::NodeStatus, bytes);
    assert_eq!(
        codec.decode_node_status(&bad_state, &mut E2eReceiver::new()),
        Err(RejectKind::OutOfRange)
    );
}

// ---------------------------------------------------------------------------
// The real-time path allocates nothing.

#[test]
fn encode_and_decode_allocate_nothing() {
    let codec = codec();
    let mut rx = E2eReceiver::new();
    let mut tcu_counter = AliveCounter::ZERO;
    let mut tx_counter = AliveCounter::ZERO;
    let mut sink = 0u64;
    let ((), allocations) = allocations_in(|| {
        for k in 0..10_000u32 {
            let x = f64::from(k);
            let cmd = codec.encode_throttle(
                &ThrottleCmd {
                    throttle_req_pct: x % 100.0,
                },
                tcu_counter,
            );
            tcu_counter = tcu_counter.next();
            if let Ok(c) = codec.decode_throttle(&cmd, &mut rx) {
                sink += c.throttle_req_pct as u64;
            }
            let frames = [
                codec.encode_shaft_speeds(
                    &ShaftSpeeds {
                        turbine_speed_rpm: 1500.0 + x,
                        output_shaft_speed_rpm: 1000.0,
                        prop_shaft_speed_rpm: -1.0,
                    },
                    tx_counter,
                ),
                codec.encode_wheel_speeds(
                    &WheelSpeeds {
                        wheel_speed_rpm: 300.0,
                        vehicle_speed_km_h: 35.0,
                    },
                    tx_counter,
                ),
                codec.encode_clunk_event(
                    &ClunkEventMsg {
                        mesh: ClunkMesh::Transmission,
                        flank: ClunkFlank::Drive,
                        sided: ClunkSided::Single,
                        event_counter: k as u8,
                        impact_velocity_m_s: 0.1,
                        severity_j: 0.003,
                        manoeuvre: 0,
                    },
                    tx_counter,
                ),
                codec.encode_node_status(
                    &NodeStatus {
                        state: NodeState::Running,
                        overrun_count: k,
                        e2e_error_count: rx.rejects().total() as u32,
                        cmd_timeout_count: 0,
                        max_compute_time_us: 250,
                    },
                    tx_counter,
                ),
            ];
            tx_counter = tx_counter.next();
            for f in &frames {
                sink += u64::from(f.data()[0]);
                sink += f.candump().as_str().len() as u64;
                sink += u64::from(codec.kind_of_frame(f).is_some());
            }
            // A rejected frame costs nothing either.
            let _ = codec.decode_throttle(&frames[0], &mut rx);
        }
    });
    assert_eq!(allocations, 0, "allocations on the real-time path");
    // The counter does count: one box is one allocation.
    let (boxed, boxes) = allocations_in(|| std::hint::black_box(Box::new(sink)));
    assert_eq!(boxes, 1);
    drop(boxed);
    assert!(sink > 0);
    assert_eq!(rx.accepted(), 10_000);
    assert_eq!(rx.rejects().get(RejectKind::WrongId), 10_000);
}
