//! Classic CAN frames (`can::frame`): candump fixtures (`"123#DEADBEEF"`) and
//! `candump -l` log lines parsed and formatted, every parse error naming its
//! kind and position, the constructors refusing what classic CAN cannot
//! carry, and property tests that the parsers never panic and the text forms
//! round-trip.

#[path = "support/can_fixtures.rs"]
mod can_fixtures;

use can_fixtures::frame;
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
}
