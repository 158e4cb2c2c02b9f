//! End-to-end protection (`can::e2e`): CRC-8/SAE-J1850 against known vectors
//! and an independent bitwise implementation, what the E2E CRC covers, the
//! alive counter's 0…14 wrap, and the receiver classifying and counting
//! every reject kind, its reset and its maximum counter delta.

#[path = "support/can_fixtures.rs"]
mod can_fixtures;

use can_fixtures::{codec, counter, crc8_bitwise, frame, with_good_crc};
use driveline_hil::can::e2e::{crc8_sae_j1850, e2e_crc};
use driveline_hil::can::*;

// ---------------------------------------------------------------------------
// CRC and alive counter.

#[test]
fn crc8_sae_j1850_known_vectors() {
    // The catalogue check value, then AUTOSAR's CRC library test vectors.
    let vectors: &[(&[u8], u8)] = &[
        (b"123456789", 0x4B),
        (&[0x00, 0x00, 0x00, 0x00], 0x59),
        (&[0xF2, 0x01, 0x83], 0x37),
        (&[0x0F, 0xAA, 0x00, 0x55], 0x79),
        (&[0x00, 0xFF, 0x55, 0x11], 0xB8),
        (
            &[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF],
            0xCB,
        ),
        (&[0x92, 0x6B, 0x55], 0x8C),
        (&[0xFF, 0xFF, 0xFF, 0xFF], 0x74),
    ];
    for (bytes, want) in vectors {
        assert_eq!(crc8_sae_j1850(bytes), *want, "{bytes:02X?}");
        assert_eq!(crc8_bitwise(bytes), *want, "{bytes:02X?}");
    }
}

#[test]
fn e2e_crc_covers_data_id_low_high_then_payload_without_crc_byte() {
    let payload = [0xAA, 0x05, 0x70, 0x17, 0xA0, 0x0F, 0xF6, 0xFF];
    let data_id: u16 = 0x1A10;
    let want = crc8_bitwise(&[0x10, 0x1A, 0x05, 0x70, 0x17, 0xA0, 0x0F, 0xF6, 0xFF]);
    assert_eq!(e2e_crc(data_id, &payload, 0), want);
    // The CRC byte's own value does not matter.
    let mut other = payload;
    other[0] = 0x00;
    assert_eq!(e2e_crc(data_id, &other, 0), want);
    // A CRC byte elsewhere is skipped there.
    let want_mid = crc8_bitwise(&[0x10, 0x1A, 0xAA, 0x05, 0x17, 0xA0, 0x0F, 0xF6, 0xFF]);
    assert_eq!(e2e_crc(data_id, &payload, 2), want_mid);
}

#[test]
fn alive_counter_runs_0_to_14_and_wraps() {
    assert_eq!(AliveCounter::new(15), None);
    assert_eq!(AliveCounter::new(14).map(AliveCounter::get), Some(14));
    assert_eq!(counter(14).next(), AliveCounter::ZERO);
    assert_eq!(counter(0).delta_from(counter(14)), 1);
    assert_eq!(counter(1).delta_from(counter(14)), 2);
    assert_eq!(counter(5).delta_from(counter(5)), 0);
    let mut c = AliveCounter::ZERO;
    let mut seen = Vec::new();
    for _ in 0..16 {
        seen.push(c.get());
        c = c.next();
    }
    assert_eq!(seen, [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 0]);
}

#[test]
fn reject_kinds_index_their_counts() {
    for (i, kind) in RejectKind::ALL.iter().enumerate() {
        assert_eq!(kind.index(), i, "{}", kind.name());
    }
    let mut counts = RejectCounts::default();
    counts.record(RejectKind::BadCrc);
    counts.record(RejectKind::BadCrc);
    counts.record(RejectKind::OutOfRange);
    assert_eq!(counts.get(RejectKind::BadCrc), 2);
    assert_eq!(counts.get(RejectKind::WrongId), 0);
    assert_eq!(counts.total(), 3);
}

#[test]
fn counter_wrap_14_to_0_is_accepted_on_receive() {
    let codec = codec();
    let mut rx = E2eReceiver::new();
    let mut c = counter(10);
    for k in 0..40 {
        let cmd = ThrottleCmd {
            throttle_req_pct: f64::from(k),
        };
        let f = codec.encode_throttle(&cmd, c);
        assert_eq!(
            codec.decode_throttle(&f, &mut rx),
            Ok(cmd),
            "frame {k}, counter {c}"
        );
        c = c.next();
    }
    assert_eq!(rx.accepted(), 40);
    assert_eq!(rx.rejects().total(), 0);
}

// ---------------------------------------------------------------------------
// Every reject kind, counted per kind.

#[test]
fn every_reject_kind_is_classified_and_counted() {
    let codec = codec();
    let mut rx = E2eReceiver::new();
    let cmd = |pct| ThrottleCmd {
        throttle_req_pct: pct,
    };
    let good = |pct, n| codec.encode_throttle(&cmd(pct), counter(n));

    // First frame: any counter.
    assert_eq!(
        codec.decode_throttle(&good(10.0, 7), &mut rx),
        Ok(cmd(10.0))
    );

    // Wrong id: a shaft-speeds frame on the throttle decoder.
    let shaft = codec.encode_shaft_speeds(
        &ShaftSpeeds {
            turbine_speed_rpm: 0.0,
            output_shaft_speed_rpm: 0.0,
            prop_shaft_speed_rpm: 0.0,
        },
        counter(8),
    );
    assert_eq!(
        codec.decode_throttle(&shaft, &mut rx),
        Err(RejectKind::WrongId)
    );

    // Wrong length: the right id, one byte short and padded to 8.
    let f = good(10.0, 8);
    let short = CanFrame::new(f.standard_id().unwrap(), &f.data()[..3]).unwrap();
    assert_eq!(
        codec.decode_throttle(&short, &mut rx),
        Err(RejectKind::WrongLength)
    );
    let long = CanFrame::from_parts(f.standard_id().unwrap(), 8, *f.padded_data()).unwrap();
    assert_eq!(
        codec.decode_throttle(&long, &mut rx),
        Err(RejectKind::WrongLength)
    );

    // Bad CRC: one flipped payload bit, and a wrong CRC byte.
    let mut bytes = f.data().to_vec();
    bytes[2] ^= 0x01;
    let flipped = CanFrame::new(f.standard_id().unwrap(), &bytes).unwrap();
    assert_eq!(
        codec.decode_throttle(&flipped, &mut rx),
        Err(RejectKind::BadCrc)
    );
    let mut bytes = f.data().to_vec();
    bytes[0] = bytes[0].wrapping_add(1);
    let bad_crc = CanFrame::new(f.standard_id().unwrap(), &bytes).unwrap();
    assert_eq!(
        codec.decode_throttle(&bad_crc, &mut rx),
        Err(RejectKind::BadCrc)
    );
    // Same data id matters: a frame sealed for another message fails.
    let m = codec.message(MessageKind::ThrottleCmd);
    let mut bytes = f.data().to_vec();
    bytes[0] = e2e_crc(m.e2e().data_id ^ 0x0100, &bytes, 0);
    let other_id = CanFrame::new(f.standard_id().unwrap(), &bytes).unwrap();
    assert_eq!(
        codec.decode_throttle(&other_id, &mut rx),
        Err(RejectKind::BadCrc)
    );

    // Invalid counter: 15, with a correct CRC (fixture from Python).
    let fifteen = with_good_crc(&codec, MessageKind::ThrottleCmd, vec![0, 0x0F, 0xF4, 0x01]);
    assert_eq!(fifteen, frame("100#B00FF401"));
    assert_eq!(
        codec.decode_throttle(&fifteen, &mut rx),
        Err(RejectKind::InvalidCounter)
    );

    // None of the above moved the counter: 8 is still the next one.
    assert_eq!(
        codec.decode_throttle(&good(20.0, 8), &mut rx),
        Ok(cmd(20.0))
    );

    // Repeated counter.
    assert_eq!(
        codec.decode_throttle(&good(20.0, 8), &mut rx),
        Err(RejectKind::RepeatedCounter)
    );

    // Skipped counter: 8 → 10 loses one frame; the stream resynchronises at 10.
    assert_eq!(
        codec.decode_throttle(&good(30.0, 10), &mut rx),
        Err(RejectKind::SkippedCounter)
    );
    assert_eq!(
        codec.decode_throttle(&good(40.0, 11), &mut rx),
        Ok(cmd(40.0))
    );

    // Out of range: raw 1001 (100.1 %) with a correct CRC and the next counter
    // (fixture from Python).
    let over = with_good_crc(&codec, MessageKind::ThrottleCmd, vec![0, 12, 0xE9, 0x03]);
    assert_eq!(
        codec.decode_throttle(&over, &mut rx),
        Err(RejectKind::OutOfRange)
    );
    // Its counter (12) was consumed, as in P11: 13 is next.
    assert_eq!(
        codec.decode_throttle(&good(50.0, 13), &mut rx),
        Ok(cmd(50.0))
    );

    let counts = rx.rejects();
    for (kind, want) in [
        (RejectKind::WrongId, 1),
        (RejectKind::WrongLength, 2),
        (RejectKind::BadCrc, 3),
        (RejectKind::InvalidCounter, 1),
        (RejectKind::RepeatedCounter, 1),
        (RejectKind::SkippedCounter, 1),
        (RejectKind::OutOfRange, 1),
    ] {
        assert_eq!(counts.get(kind), want, "{}", kind.name());
    }
    assert_eq!(counts.total(), 10);
    assert_eq!(rx.accepted(), 4);
}

#[test]
fn receiver_reset_and_max_delta() {
    let codec = codec();
    let g = |n| {
        codec.encode_throttle(
            &ThrottleCmd {
                throttle_req_pct: 1.0,
            },
            counter(n),
        )
    };
    let mut rx = E2eReceiver::new();
    assert!(codec.decode_throttle(&g(3), &mut rx).is_ok());
    assert_eq!(rx.last_counter(), Some(counter(3)));
    // After a timeout the node resets the stream: any counter is taken.
    rx.reset();
    assert_eq!(rx.last_counter(), None);
    assert!(codec.decode_throttle(&g(9), &mut rx).is_ok());
    assert_eq!(rx.accepted(), 2);

    // Max delta 2 tolerates one lost frame, not two.
    let mut rx = E2eReceiver::with_max_delta(2);
    assert_eq!(rx.max_delta(), 2);
    assert!(codec.decode_throttle(&g(13), &mut rx).is_ok());
    assert!(codec.decode_throttle(&g(0), &mut rx).is_ok()); // 13 → 0 skips 14
    assert_eq!(
        codec.decode_throttle(&g(3), &mut rx),
        Err(RejectKind::SkippedCounter)
    );
    assert_eq!(E2eReceiver::with_max_delta(0).max_delta(), 1);
    assert_eq!(E2eReceiver::with_max_delta(200).max_delta(), 14);
}

/// The node's messages are classic frames with standard ids. An extended id
/// with a message's number is another message (`WrongId`, and no message of
/// ours by `kind_of_frame`); an FD frame under a message's id is not the
/// DBC's frame (`WrongLength`, whatever its payload). Neither moves the
/// alive counter.
#[test]
fn extended_and_fd_frames_with_a_message_id_are_not_that_message() {
    let codec = codec();
    let mut rx = E2eReceiver::new();
    let cmd = ThrottleCmd {
        throttle_req_pct: 42.0,
    };
    let good = codec.encode_throttle(&cmd, counter(3));
    let id = good.standard_id().unwrap();

    let extended = CanFrame::new_extended(u32::from(id), good.data()).unwrap();
    assert_eq!(codec.kind_of_frame(&extended), None);
    assert_eq!(
        codec.decode_throttle(&extended, &mut rx),
        Err(RejectKind::WrongId)
    );
    // FD frames with the same bytes, and padded to 8, with and without BRS.
    let fd_same = CanFrame::new_fd(CanId::Standard(id), good.data(), false).unwrap();
    let fd_padded = CanFrame::new_fd(CanId::Standard(id), good.padded_data(), true).unwrap();
    for fd in [fd_same, fd_padded] {
        assert_eq!(codec.kind_of_frame(&fd), Some(MessageKind::ThrottleCmd));
        assert_eq!(
            codec.decode_throttle(&fd, &mut rx),
            Err(RejectKind::WrongLength),
            "{fd}"
        );
    }
    // Not a speeds page either, in sorting.
    let speeds = codec.encode_shaft_speeds(
        &ShaftSpeeds {
            turbine_speed_rpm: 0.0,
            output_shaft_speed_rpm: 0.0,
            prop_shaft_speed_rpm: 0.0,
        },
        counter(0),
    );
    let speeds_id = speeds.standard_id().unwrap();
    assert!(codec.speeds_page_kind(&speeds).is_some());
    let as_fd = CanFrame::new_fd(CanId::Standard(speeds_id), speeds.data(), false).unwrap();
    let as_ext = CanFrame::new_extended(u32::from(speeds_id), speeds.data()).unwrap();
    assert_eq!(codec.speeds_page_kind(&as_fd), None);
    assert_eq!(codec.speeds_page_kind(&as_ext), None);

    // The counter did not move: the genuine frame is still accepted.
    assert!(codec.decode_throttle(&good, &mut rx).is_ok());
    assert_eq!(rx.rejects().total(), 3);
}
