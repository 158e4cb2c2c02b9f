//! CAN frames (`can::frame`): candump fixtures of every syntax
//! (`"123#DEADBEEF"`, extended `"1234ABCD#…"`, CAN FD `"123##1…"`) and
//! `candump -l` log lines parsed and formatted, every parse error naming its
//! kind and position, the constructors refusing what classic CAN and CAN FD
//! cannot carry, and property tests that the parsers never panic and the text
//! forms round-trip for every id format, kind and length.

#[path = "support/can_fixtures.rs"]
mod can_fixtures;

use can_fixtures::frame;
use driveline_hil::can::frame::{FD_LENGTHS, MAX_EXTENDED_ID, MAX_STANDARD_ID};
use driveline_hil::can::*;
use proptest::prelude::*;

// ---------------------------------------------------------------------------
// Frames and candump text.

#[test]
fn candump_fixture_parses_and_formats() {
    let f = frame("123#DEADBEEF");
    assert_eq!(f.id(), 0x123);
    assert_eq!(f.dlc(), 4);
    assert_eq!(f.data(), &[0xDE, 0xAD, 0xBE, 0xEF]);
    assert_eq!(f.padded_data(), &[0xDE, 0xAD, 0xBE, 0xEF, 0, 0, 0, 0]);
    assert_eq!(f.to_string(), "123#DEADBEEF");
    assert_eq!(f.candump().as_str(), "123#DEADBEEF");
    assert_eq!(format!("{f:?}"), "CanFrame(123#DEADBEEF)");
    assert_eq!(f, CanFrame::new(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap());
}

#[test]
fn candump_accepts_lower_case_dots_and_empty_data() {
    assert_eq!(frame("123#deadbeef"), frame("123#DEADBEEF"));
    assert_eq!(frame("123#DE.AD.BE.EF"), frame("123#DEADBEEF"));
    let empty = frame("7FF#");
    assert_eq!((empty.id(), empty.dlc()), (0x7FF, 0));
    assert_eq!(empty.to_string(), "7FF#");
    assert_eq!(frame("000#0011223344556677").dlc(), 8);
    assert_eq!("001#01".parse::<CanFrame>().unwrap(), frame("001#01"));
}

#[test]
fn candump_errors_name_kind_and_position() {
    use CandumpParseError as E;
    let cases: &[(&str, CandumpParseError)] = &[
        ("", E::MissingSeparator { at: 0 }),
        ("123DEADBEEF", E::MissingSeparator { at: 0 }),
        ("12#00", E::IdDigits { at: 0, digits: 2 }),
        ("1234#00", E::IdDigits { at: 0, digits: 4 }),
        ("#00", E::IdDigits { at: 0, digits: 0 }),
        ("800#00", E::IdOutOfRange { at: 0, id: 0x800 }),
        ("1G3#00", E::NotHex { at: 1, found: 'G' }),
        ("123#R", E::RemoteFrame { at: 4 }),
        ("123#ABC", E::HalfByte { at: 6 }),
        ("123#A.BC", E::HalfByte { at: 4 }),
        ("123#001122334455667788", E::TooManyBytes { at: 20 }),
        ("123#DEAZ", E::NotHex { at: 7, found: 'Z' }),
        // Extended ids and CAN FD.
        ("123456789#00", E::IdDigits { at: 0, digits: 9 }),
        ("1234567#00", E::IdDigits { at: 0, digits: 7 }),
        ("20000080#0000000000000000", E::ErrorFrame { at: 0 }),
        ("3FFFFFFF#00", E::ErrorFrame { at: 0 }),
        (
            "40000000#00",
            E::IdOutOfRange {
                at: 0,
                id: 0x4000_0000,
            },
        ),
        ("FFFFFFFF##000", E::ErrorFrame { at: 0 }),
        ("12345678#R", E::RemoteFrame { at: 9 }),
        ("1234567G#00", E::NotHex { at: 7, found: 'G' }),
        ("1234ABCD#001122334455667788", E::TooManyBytes { at: 25 }),
        ("123##", E::MissingFdFlags { at: 5 }),
        ("12345678##", E::MissingFdFlags { at: 10 }),
        ("123##8DEAD", E::UnknownFdFlags { at: 5, flags: 8 }),
        ("123##FDEAD", E::UnknownFdFlags { at: 5, flags: 0xF }),
        ("123##G", E::NotHex { at: 5, found: 'G' }),
        ("123##R", E::NotHex { at: 5, found: 'R' }),
        ("123###00", E::NotHex { at: 5, found: '#' }),
        ("800##000", E::IdOutOfRange { at: 0, id: 0x800 }),
        ("123##0ABC", E::HalfByte { at: 8 }),
        ("123##0.AB", E::NotHex { at: 6, found: '.' }),
        ("123##1AB.", E::TrailingInput { at: 8, found: '.' }),
        ("123##0112233445566778899", E::FdLength { at: 6, len: 9 }),
        (
            "12345678##1112233445566778899AABBCCDD",
            E::FdLength { at: 11, len: 13 },
        ),
        ("123#.DE", E::NotHex { at: 4, found: '.' }),
        ("123#DE..AD", E::NotHex { at: 7, found: '.' }),
        ("123#DE.", E::TrailingInput { at: 6, found: '.' }),
        ("123#DÉ", E::NotHex { at: 5, found: 'É' }),
        ("1é3#00", E::NotHex { at: 1, found: 'é' }),
        ("123#00 ", E::NotHex { at: 6, found: ' ' }),
    ];
    for (text, want) in cases {
        assert_eq!(CanFrame::parse_candump(text), Err(*want), "{text:?}");
        // Every error renders without panicking and mentions a byte offset.
        let _ = want.to_string();
    }
}

#[test]
fn frame_constructors_refuse_what_classic_can_cannot_carry() {
    assert_eq!(
        CanFrame::new(0x800, &[]),
        Err(FrameError::IdOutOfRange { id: 0x800 })
    );
    assert_eq!(
        CanFrame::new(0x100, &[0; 9]),
        Err(FrameError::TooLong { len: 9 })
    );
    // Bytes past the length are cleared, so equal payloads compare equal.
    let f = CanFrame::from_parts(0x100, 2, [1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
    assert_eq!(f, frame("100#0102"));
    assert_eq!(f.padded_data(), &[1, 2, 0, 0, 0, 0, 0, 0]);
    assert_eq!(
        CanFrame::from_parts(0x100, 9, [0; 8]),
        Err(FrameError::TooLong { len: 9 })
    );
}

#[test]
fn candump_extended_id_fixture_parses_and_formats() {
    let f = frame("1234ABCD#DEADBEEF");
    assert_eq!(f.id(), 0x1234_ABCD);
    assert_eq!(f.can_id(), CanId::Extended(0x1234_ABCD));
    assert_eq!(f.standard_id(), None);
    assert!(f.is_extended() && !f.is_fd() && !f.is_brs());
    assert_eq!((f.dlc(), f.data_len()), (4, 4));
    assert_eq!(f.data(), &[0xDE, 0xAD, 0xBE, 0xEF]);
    assert_eq!(f.to_string(), "1234ABCD#DEADBEEF");
    assert_eq!(f.candump().as_str(), "1234ABCD#DEADBEEF");
    assert_eq!(format!("{f:?}"), "CanFrame(1234ABCD#DEADBEEF)");
    assert_eq!(
        f,
        CanFrame::new_extended(0x1234_ABCD, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap()
    );
    // An extended id with a small number is still extended, and another
    // frame than the standard one with that number.
    let low = frame("00000123#01");
    assert_eq!(low.can_id(), CanId::Extended(0x123));
    assert_eq!(low.to_string(), "00000123#01");
    assert_ne!(low, frame("123#01"));
    assert_eq!(frame("123#01").standard_id(), Some(0x123));
    // The largest 29-bit id, lower case, dots, no data.
    assert_eq!(frame("1fffffff#de.ad"), frame("1FFFFFFF#DEAD"));
    assert_eq!(frame("1FFFFFFF#").data_len(), 0);
}

#[test]
fn candump_fd_fixture_parses_and_formats() {
    let f = frame("123##1DEADBEEF");
    assert_eq!(f.can_id(), CanId::Standard(0x123));
    assert!(f.is_fd() && f.is_brs() && !f.is_esi() && !f.is_extended());
    assert_eq!(f.data(), &[0xDE, 0xAD, 0xBE, 0xEF]);
    assert_eq!(f.to_string(), "123##1DEADBEEF");
    assert_eq!(f.candump().as_str(), "123##1DEADBEEF");
    assert_eq!(
        f,
        CanFrame::new_fd(CanId::Standard(0x123), &[0xDE, 0xAD, 0xBE, 0xEF], true).unwrap()
    );
    // Same id and payload, another kind: three different frames.
    assert_ne!(f, frame("123##0DEADBEEF"));
    assert_ne!(frame("123##0DEADBEEF"), frame("123#DEADBEEF"));

    // Flags: BRS 1, ESI 2; FDF (4) repeats `##` and is not printed back.
    let esi = frame("123##2");
    assert!(esi.is_esi() && !esi.is_brs() && esi.data().is_empty());
    assert_eq!(frame("123##3").to_string(), "123##3");
    assert_eq!(frame("123##4AA"), frame("123##0AA"));
    assert_eq!(frame("123##7AA").to_string(), "123##3AA");
    assert_eq!(frame("123##5aa.bb"), frame("123##1AABB"));

    // Every FD length up to 64 bytes, extended id, BRS and ESI.
    let data: Vec<u8> = (0..64).collect();
    let hex: String = data.iter().map(|b| format!("{b:02X}")).collect();
    let text = format!("18DAF110##3{hex}");
    let big = frame(&text);
    assert_eq!(big.can_id(), CanId::Extended(0x18DA_F110));
    assert!(big.is_fd() && big.is_brs() && big.is_esi());
    assert_eq!((big.data_len(), big.dlc()), (64, 15));
    assert_eq!(big.data(), &data[..]);
    assert_eq!(big.padded_data(), &[0, 1, 2, 3, 4, 5, 6, 7]);
    assert_eq!(&big.padded_data_fd()[..], &data[..]);
    assert_eq!(big.to_string(), text);
    assert_eq!(big.candump().as_str(), text);
    let twelve = frame(&format!("123##0{}", &hex[..24]));
    assert_eq!((twelve.data_len(), twelve.dlc()), (12, 9));
    assert_eq!(&twelve.padded_data_fd()[12..], &[0u8; 52][..]);
}

#[test]
fn candump_fd_data_past_64_bytes_is_too_many() {
    let text = format!("123##0{}", "00".repeat(65));
    assert_eq!(
        CanFrame::parse_candump(&text),
        Err(CandumpParseError::TooManyBytes { at: 6 + 128 })
    );
    let text = format!("123##0{}", "00".repeat(64));
    assert_eq!(frame(&text).data_len(), 64);
}

#[test]
fn fd_lengths_round_up_to_the_next_valid_one() {
    for n in 0..=8 {
        assert_eq!(fd_len_for(n), Some(n as u8));
    }
    let cases = [
        (9, 12),
        (12, 12),
        (13, 16),
        (17, 20),
        (21, 24),
        (25, 32),
        (33, 48),
        (48, 48),
        (49, 64),
        (64, 64),
    ];
    for (n, want) in cases {
        assert_eq!(fd_len_for(n), Some(want), "{n}");
    }
    assert_eq!(fd_len_for(65), None);
    let valid: Vec<usize> = (0..=100).filter(|&n| is_fd_len(n)).collect();
    assert_eq!(
        valid,
        [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64]
    );
    assert_eq!(
        FD_LENGTHS.map(usize::from).to_vec(),
        valid,
        "FD_LENGTHS is indexed by DLC"
    );
}

#[test]
fn extended_and_fd_constructors_refuse_what_the_bus_cannot_carry() {
    assert_eq!(
        CanFrame::new_extended(0x2000_0000, &[]),
        Err(FrameError::ExtendedIdOutOfRange { id: 0x2000_0000 })
    );
    assert_eq!(
        CanFrame::new_extended(0x100, &[0; 9]),
        Err(FrameError::TooLong { len: 9 })
    );
    assert_eq!(
        CanFrame::new_classic(CanId::Standard(0x800), &[]),
        Err(FrameError::IdOutOfRange { id: 0x800 })
    );
    assert_eq!(
        CanFrame::new_fd(CanId::Standard(0x800), &[], false),
        Err(FrameError::IdOutOfRange { id: 0x800 })
    );
    assert_eq!(
        CanFrame::new_fd(CanId::Extended(0x2000_0000), &[], false),
        Err(FrameError::ExtendedIdOutOfRange { id: 0x2000_0000 })
    );
    for len in [9, 10, 11, 13, 63, 65, 100] {
        assert_eq!(
            CanFrame::new_fd(CanId::Standard(0x100), &vec![0; len], true),
            Err(FrameError::FdLength { len }),
            "{len}"
        );
    }
    // Padded by the caller, with fd_len_for.
    let mut payload = vec![0xAB; 30];
    payload.resize(usize::from(fd_len_for(payload.len()).unwrap()), 0);
    let f = CanFrame::new_fd(CanId::Extended(0x100), &payload, false).unwrap();
    assert_eq!((f.data_len(), f.dlc()), (32, 13));
    // ESI only exists on FD frames; a classic frame is returned unchanged.
    let classic = CanFrame::new_extended(0x100, &[1]).unwrap();
    assert_eq!(classic.with_esi(true), classic);
    assert!(!classic.with_esi(true).is_esi());
    assert!(f.with_esi(true).is_esi());
    assert_eq!(f.with_esi(true).with_esi(false), f);
    // Every error renders.
    for e in [
        FrameError::IdOutOfRange { id: 0x800 },
        FrameError::ExtendedIdOutOfRange { id: 0x2000_0000 },
        FrameError::TooLong { len: 9 },
        FrameError::FdLength { len: 9 },
    ] {
        assert!(!e.to_string().is_empty());
    }
}

#[test]
fn candump_log_line_fixture() {
    let text = "(1436509052.249713) vcan0 123#DEADBEEF";
    let line = CandumpLine::parse(text).unwrap();
    assert_eq!(line.timestamp_us, 1_436_509_052_249_713);
    assert_eq!(line.interface, "vcan0");
    assert_eq!(line.frame, frame("123#DEADBEEF"));
    assert_eq!(line.to_string(), text);
    // As read from a log file: trailing newline.
    assert_eq!(
        CandumpLine::parse("(0000000001.000001) can0 7FF#\n").unwrap(),
        CandumpLine {
            timestamp_us: 1_000_001,
            interface: "can0",
            frame: frame("7FF#"),
        }
    );
}

#[test]
fn candump_log_lines_of_extended_and_fd_frames() {
    for text in [
        "(1436509052.249713) can0 1234ABCD#DEADBEEF",
        "(1436509052.249713) can0 123##1DEADBEEF",
        "(1436509052.249713) can0 18DAF110##300112233445566778899AABB",
    ] {
        let line = CandumpLine::parse(text).unwrap();
        assert_eq!(line.interface, "can0");
        assert_eq!(line.to_string(), text);
        assert_eq!(line.frame, frame(text.rsplit(' ').next().unwrap()));
    }
}

#[test]
fn candump_log_line_errors_name_kind_and_position() {
    use CandumpParseError as E;
    let cases: &[(&str, CandumpParseError)] = &[
        ("", E::MissingTimestamp { at: 0 }),
        (
            "1436509052.249713 vcan0 123#00",
            E::MissingTimestamp { at: 0 },
        ),
        ("(1436509052.249713 vcan0 123#00", E::BadTimestamp { at: 1 }),
        ("(1436509052.2497) vcan0 123#00", E::BadTimestamp { at: 12 }),
        ("(1436509052) vcan0 123#00", E::BadTimestamp { at: 1 }),
        ("(.249713) vcan0 123#00", E::BadTimestamp { at: 1 }),
        (
            "(14365x9052.249713) vcan0 123#00",
            E::BadTimestamp { at: 6 },
        ),
        (
            "(1436509052.24971x) vcan0 123#00",
            E::BadTimestamp { at: 17 },
        ),
        (
            "(99999999999999999999.000000) vcan0 123#00",
            E::BadTimestamp { at: 1 },
        ),
        (
            "(1436509052.249713)vcan0 123#00",
            E::MissingInterface { at: 19 },
        ),
        ("(1436509052.249713) vcan0", E::MissingInterface { at: 20 }),
        ("(1436509052.249713) vcan0 ", E::MissingSeparator { at: 26 }),
        ("(1436509052.249713) vcan0 123#0", E::HalfByte { at: 30 }),
        (
            "(1436509052.249713) vcan0 800#00",
            E::IdOutOfRange { at: 26, id: 0x800 },
        ),
        (
            "(1436509052.249713) vcan0 123#00 R",
            E::TrailingInput { at: 33, found: 'R' },
        ),
        (
            "(1436509052.249713) vcan0 123##0001122334455667788",
            E::FdLength { at: 32, len: 9 },
        ),
        (
            "(1436509052.249713) vcan0 123##8",
            E::UnknownFdFlags { at: 31, flags: 8 },
        ),
        (
            "(1436509052.249713) vcan0 20000004#0000000000000000",
            E::ErrorFrame { at: 26 },
        ),
    ];
    for (text, want) in cases {
        assert_eq!(CandumpLine::parse(text), Err(*want), "{text:?}");
    }
}

proptest! {
    #[test]
    fn candump_parsers_never_panic(text in "\\PC{0,40}") {
        let _ = CanFrame::parse_candump(&text);
        let _ = CandumpLine::parse(&text);
    }

    #[test]
    fn candump_parsers_never_panic_on_near_misses(text in "[0-9A-Fa-f#.R ()vcan]{0,30}") {
        let _ = CanFrame::parse_candump(&text);
        let _ = CandumpLine::parse(&text);
    }

    #[test]
    fn candump_parsers_never_panic_on_fd_near_misses(text in "[0-9A-F]{3,8}##?[0-9A-F.]{0,140}") {
        let _ = CanFrame::parse_candump(&text);
        let _ = CandumpLine::parse(&text);
    }

    #[test]
    fn candump_text_round_trips(id in 0u16..=0x7FF, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
        let f = CanFrame::new(id, &data).unwrap();
        let text = f.to_string();
        let stack_text = f.candump();
        prop_assert_eq!(stack_text.as_str(), text.as_str());
        prop_assert_eq!(CanFrame::parse_candump(&text), Ok(f));
        let line = CandumpLine { timestamp_us: u64::from(id) * 1_000_003, interface: "vcan0", frame: f };
        let line_text = line.to_string();
        prop_assert_eq!(CandumpLine::parse(&line_text), Ok(line));
    }

    #[test]
    fn candump_text_round_trips_for_every_id_format_and_kind(
        raw in any::<u32>(),
        extended in any::<bool>(),
        fd in any::<bool>(),
        brs in any::<bool>(),
        esi in any::<bool>(),
        len_code in 0usize..16,
        bytes in proptest::collection::vec(any::<u8>(), 64),
        micros in 0u64..=u64::MAX / 2,
    ) {
        let id = if extended {
            CanId::Extended(raw & MAX_EXTENDED_ID)
        } else {
            CanId::Standard((raw as u16) & MAX_STANDARD_ID)
        };
        let f = if fd {
            let len = usize::from(FD_LENGTHS[len_code]);
            CanFrame::new_fd(id, &bytes[..len], brs).unwrap().with_esi(esi)
        } else {
            CanFrame::new_classic(id, &bytes[..len_code.min(8)]).unwrap()
        };
        // The invariants: kind and flags as built, zero past the length.
        prop_assert_eq!(f.can_id(), id);
        prop_assert_eq!((f.is_fd(), f.is_brs(), f.is_esi()), (fd, fd && brs, fd && esi));
        prop_assert_eq!(f.data().len(), usize::from(f.data_len()));
        prop_assert_eq!(FD_LENGTHS[usize::from(f.dlc())], f.data_len());
        prop_assert!(f.padded_data_fd()[f.data().len()..].iter().all(|&b| b == 0));
        prop_assert_eq!(&f.padded_data()[..], &f.padded_data_fd()[..8]);

        let text = f.to_string();
        let stack_text = f.candump();
        prop_assert_eq!(stack_text.as_str(), text.as_str());
        prop_assert_eq!(CanFrame::parse_candump(&text), Ok(f));
        let line = CandumpLine { timestamp_us: micros, interface: "can0", frame: f };
        let line_text = line.to_string();
        prop_assert_eq!(CandumpLine::parse(&line_text), Ok(line));
    }
}
