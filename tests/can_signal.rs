//! One compiled DBC signal (`can::signal`): where its bits are in frames of
//! 8 to 64 bytes in either byte order, its raw range, and its scaling.
//!
//! Two kinds of test. Fixed vectors worked out by hand from the DBC bit
//! numbering (Motorola signals in known frames, 64-bit signals, the last byte
//! of a CAN FD frame, signed extremes, rounding, saturation, NaN, overlaps,
//! every `LayoutError`), which need nothing but Rust. And a few hundred
//! random signals of both byte orders (fixed seed) against cantools (PyPI,
//! `tests/cantools/signals.py`), which reads the same signals from a DBC
//! file we write: raw bits both ways, the signal's bit mask, the range check,
//! the physical value and the raw value for a physical one.

use std::fmt::Write as _;

#[path = "support/python_venv.rs"]
mod python_venv;

use driveline_hil::can::signal::{BitSet, ByteOrder, LayoutError, SignalLayout, SignalSpec};
use driveline_hil::can::RejectKind;
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;

fn hex(text: &str) -> Vec<u8> {
    (0..text.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&text[i..i + 2], 16).expect("hex"))
        .collect()
}

fn to_hex(bytes: &[u8]) -> String {
    bytes.iter().fold(String::new(), |mut s, b| {
        write!(s, "{b:02x}").unwrap();
        s
    })
}

/// `n` zero bytes as hex, to pad the fixtures of long frames.
fn zeros(n: usize) -> String {
    "00".repeat(n)
}

/// An unsigned signal, factor 1, offset 0, `[0|0]`.
fn spec(start_bit: u64, bit_len: u64, byte_order: ByteOrder) -> SignalSpec {
    SignalSpec {
        byte_order,
        ..SignalSpec::raw_intel(start_bit, bit_len)
    }
}

/// A signal with scaling and range.
fn scaled(bit_len: u64, signed: bool, factor: f64, offset: f64, min: f64, max: f64) -> SignalSpec {
    SignalSpec {
        signed,
        factor,
        offset,
        min,
        max,
        ..SignalSpec::raw_intel(0, bit_len)
    }
}

fn layout(spec: &SignalSpec, frame_len: u8) -> SignalLayout {
    SignalLayout::new(spec, frame_len)
        .unwrap_or_else(|e| panic!("{spec:?} in {frame_len} bytes: {e}"))
}

/// `bits()` as payload bytes (bit `b` at byte `b / 8`, bit `b % 8`).
fn mask_bytes(bits: &BitSet, frame_len: usize) -> Vec<u8> {
    (0..frame_len)
        .map(|i| (bits[i / 8] >> (8 * (i % 8))) as u8)
        .collect()
}

// ---------------------------------------------------------------------------
// Fixed vectors: where the bits go.

/// Writes `raw` into a zero payload and checks the bytes and `bits()`
/// against hand-made fixtures, and that both read back as `raw`.
#[track_caller]
fn check_vector(l: &SignalLayout, frame_len: usize, raw: i128, bytes: &str, mask: &str) {
    let mut data = vec![0u8; frame_len];
    l.write_raw(&mut data, raw);
    assert_eq!(to_hex(&data), bytes, "payload of raw {raw:#x}");
    assert_eq!(to_hex(&mask_bytes(&l.bits(), frame_len)), mask, "bits()");
    assert_eq!(l.read_raw(&data), raw, "raw read back");
    assert_eq!(l.read_raw(&hex(bytes)), raw, "raw read from the fixture");
}

#[test]
fn motorola_12_bits_from_start_bit_7_fill_byte_0_and_the_top_of_byte_1() {
    // MSB at bit 7 of byte 0, down through byte 0, then bits 7..4 of byte 1.
    let l = layout(&spec(7, 12, ByteOrder::Motorola), 8);
    check_vector(&l, 8, 0xABC, "abc0000000000000", "fff0000000000000");
    check_vector(&l, 8, 0x801, "8010000000000000", "fff0000000000000");
}

#[test]
fn motorola_16_bits_from_start_bit_23_are_bytes_2_and_3_big_endian() {
    let l = layout(&spec(23, 16, ByteOrder::Motorola), 8);
    check_vector(&l, 8, 0x1234, "0000123400000000", "0000ffff00000000");
}

#[test]
fn motorola_10_bits_from_start_bit_3_take_the_low_nibble_then_the_top_six_bits() {
    // 0x2AB = 0b1010_101011: 1010 into bits 3..0 of byte 0, 101011 into
    // bits 7..2 of byte 1.
    let l = layout(&spec(3, 10, ByteOrder::Motorola), 8);
    check_vector(&l, 8, 0x2AB, "0aac000000000000", "0ffc000000000000");
}

#[test]
fn intel_12_bits_from_start_bit_4_are_the_top_of_byte_0_then_byte_1() {
    let l = layout(&spec(4, 12, ByteOrder::Intel), 8);
    check_vector(&l, 8, 0xABC, "c0ab000000000000", "f0ff000000000000");
}

#[test]
fn sixty_four_bit_signals_fill_an_8_byte_frame_in_either_order() {
    let raw = 0x0123_4567_89AB_CDEF;
    let intel = layout(&spec(0, 64, ByteOrder::Intel), 8);
    check_vector(&intel, 8, raw, "efcdab8967452301", "ffffffffffffffff");
    let motorola = layout(&spec(7, 64, ByteOrder::Motorola), 8);
    check_vector(&motorola, 8, raw, "0123456789abcdef", "ffffffffffffffff");
}

#[test]
fn sixty_four_bit_signals_off_a_byte_boundary_span_nine_bytes() {
    let raw = 0xF123_4567_89AB_CDEF;
    // Intel from bit 4: the value shifted up a nibble, little-endian.
    let intel = layout(&spec(4, 64, ByteOrder::Intel), 16);
    check_vector(
        &intel,
        16,
        raw,
        &format!("f0debc9a785634120f{}", zeros(7)),
        &format!("f0ffffffffffffff0f{}", zeros(7)),
    );
    // Motorola with its MSB at bit 3: the value big-endian, a nibble in.
    let motorola = layout(&spec(3, 64, ByteOrder::Motorola), 16);
    check_vector(
        &motorola,
        16,
        raw,
        &format!("0f123456789abcdef0{}", zeros(7)),
        &format!("0ffffffffffffffff0{}", zeros(7)),
    );
}

#[test]
fn signals_in_the_last_bytes_of_a_64_byte_fd_frame() {
    let last = |b: &str| format!("{}{b}", zeros(64 - b.len() / 2));
    let intel = layout(&spec(504, 8, ByteOrder::Intel), 64);
    check_vector(&intel, 64, 0xA5, &last("a5"), &last("ff"));
    let motorola = layout(&spec(511, 8, ByteOrder::Motorola), 64);
    check_vector(&motorola, 64, 0xA5, &last("a5"), &last("ff"));
    // Motorola ending at the frame's last bit: bits 3..0 of byte 63...
    let nibble = layout(&spec(507, 4, ByteOrder::Motorola), 64);
    check_vector(&nibble, 64, 0xA, &last("0a"), &last("0f"));
    // ...and from bit 3 of byte 62 through byte 63.
    let twelve = layout(&spec(499, 12, ByteOrder::Motorola), 64);
    check_vector(&twelve, 64, 0xABC, &last("0abc"), &last("0fff"));
    let wide = layout(&spec(448, 64, ByteOrder::Intel), 64);
    check_vector(
        &wide,
        64,
        0x0123_4567_89AB_CDEF,
        &last("efcdab8967452301"),
        &last("ffffffffffffffff"),
    );
}

#[test]
fn a_write_leaves_every_other_bit_of_the_payload_as_it_was() {
    let l = layout(&spec(3, 10, ByteOrder::Motorola), 8);
    let mut data = hex("ffffffffffffffff");
    l.write_raw(&mut data, 0);
    assert_eq!(to_hex(&data), "f003ffffffffffff");
    l.write_bits(&mut data, u64::MAX); // bits above the length are dropped
    assert_eq!(to_hex(&data), "ffffffffffffffff");
}

#[test]
fn a_short_buffer_reads_as_zeros_past_its_end_and_is_written_only_where_it_exists() {
    let l = layout(&spec(7, 16, ByteOrder::Motorola), 8);
    assert_eq!(l.read_bits(&[0xAB]), 0xAB00);
    let mut one = [0u8; 1];
    l.write_bits(&mut one, 0x1234);
    assert_eq!(one, [0x12]);
}

// ---------------------------------------------------------------------------
// Fixed vectors: raw values.

#[test]
fn signed_extremes_sign_extend_in_either_order() {
    let i8_ = layout(
        &SignalSpec {
            signed: true,
            ..spec(8, 8, ByteOrder::Intel)
        },
        8,
    );
    assert_eq!((i8_.raw_min(), i8_.raw_max()), (-128, 127));
    check_vector(&i8_, 8, -128, "0080000000000000", "00ff000000000000");
    check_vector(&i8_, 8, 127, "007f000000000000", "00ff000000000000");
    check_vector(&i8_, 8, -1, "00ff000000000000", "00ff000000000000");

    let m12 = layout(
        &SignalSpec {
            signed: true,
            ..spec(7, 12, ByteOrder::Motorola)
        },
        8,
    );
    assert_eq!((m12.raw_min(), m12.raw_max()), (-2048, 2047));
    check_vector(&m12, 8, -2048, "8000000000000000", "fff0000000000000");
    check_vector(&m12, 8, 2047, "7ff0000000000000", "fff0000000000000");
    check_vector(&m12, 8, -1, "fff0000000000000", "fff0000000000000");

    let i64_ = layout(
        &SignalSpec {
            signed: true,
            ..spec(0, 64, ByteOrder::Intel)
        },
        8,
    );
    assert_eq!(i64_.raw_min(), i128::from(i64::MIN));
    assert_eq!(i64_.raw_max(), i128::from(i64::MAX));
    let mask = "ffffffffffffffff";
    check_vector(&i64_, 8, i64::MIN.into(), "0000000000000080", mask);
    check_vector(&i64_, 8, i64::MAX.into(), "ffffffffffffff7f", mask);
    check_vector(&i64_, 8, -1, "ffffffffffffffff", mask);

    let bit = layout(
        &SignalSpec {
            signed: true,
            ..spec(5, 1, ByteOrder::Motorola)
        },
        8,
    );
    assert_eq!((bit.raw_min(), bit.raw_max()), (-1, 0));
    check_vector(&bit, 8, -1, "2000000000000000", "2000000000000000");

    // Writes saturate to what the bits hold.
    let mut data = [0u8; 8];
    i8_.write_raw(&mut data, -129);
    assert_eq!(i8_.read_raw(&data), -128);
    i8_.write_raw(&mut data, 1000);
    assert_eq!(i8_.read_raw(&data), 127);
}

#[test]
fn the_64_bit_unsigned_maximum_survives_a_round_trip() {
    let max = i128::from(u64::MAX);
    for (s, frame_len) in [
        (spec(0, 64, ByteOrder::Intel), 8),
        (spec(7, 64, ByteOrder::Motorola), 8),
        (spec(3, 64, ByteOrder::Motorola), 16),
        (spec(448, 64, ByteOrder::Intel), 64),
    ] {
        let l = layout(&s, frame_len);
        assert_eq!((l.raw_min(), l.raw_max()), (0, max), "{s:?}");
        let mut data = vec![0u8; usize::from(frame_len)];
        l.write_raw(&mut data, max);
        assert_eq!(l.read_bits(&data), u64::MAX, "{s:?}");
        assert_eq!(l.read_raw(&data), max, "{s:?}");
        assert_eq!(l.decode_raw(&data), Ok(max), "{s:?}");
        // 2^64 - 1 is 2^64 as an f64; back to raw it saturates to the maximum.
        let physical = l.physical_from_raw(max);
        assert_eq!(physical, 18_446_744_073_709_551_616.0);
        assert_eq!(l.raw_from_physical(physical), max);
        assert_eq!(l.raw_from_physical(f64::INFINITY), max);
        l.write_raw(&mut data, max + 1);
        assert_eq!(l.read_raw(&data), max, "{s:?} saturates");
        assert_eq!(l.raw_from_physical(-1.0), 0);
    }
}

#[test]
fn physical_to_raw_rounds_half_to_even() {
    let quarter = layout(&scaled(16, true, 0.25, 0.0, 0.0, 0.0), 8);
    for (physical, raw) in [
        (0.125, 0), // 0.5
        (0.375, 2), // 1.5
        (0.625, 2), // 2.5
        (0.875, 4), // 3.5
        (-0.125, 0),
        (-0.375, -2),
        (-0.625, -2),
        (0.6, 2), // 2.4
        (0.7, 3), // 2.8
    ] {
        assert_eq!(quarter.raw_from_physical(physical), raw, "{physical}");
        let mut data = [0u8; 8];
        quarter.encode(&mut data, physical);
        assert_eq!(quarter.read_raw(&data), raw, "encode({physical})");
    }
    let offset = layout(&scaled(8, false, 0.5, 10.0, 0.0, 0.0), 8);
    assert_eq!(offset.raw_from_physical(10.25), 0); // 0.5
    assert_eq!(offset.raw_from_physical(10.75), 2); // 1.5
    assert_eq!(offset.raw_from_physical(11.25), 2); // 2.5
}

#[test]
fn physical_to_raw_saturates_at_the_dbc_range_and_decode_rejects_outside_it() {
    // 0.5 per bit from -10: [0|100] is raw 20..=220.
    let l = layout(&scaled(8, false, 0.5, -10.0, 0.0, 100.0), 8);
    assert_eq!((l.raw_min(), l.raw_max()), (20, 220));
    assert_eq!(l.physical_range(), (0.0, 100.0));
    assert_eq!(l.raw_from_physical(-50.0), 20);
    assert_eq!(l.raw_from_physical(1000.0), 220);
    assert_eq!(l.raw_from_physical(f64::NEG_INFINITY), 20);
    assert_eq!(l.raw_from_physical(f64::INFINITY), 220);
    let mut data = [0u8; 8];
    for (write, read) in [(300, 220), (-5, 20), (100, 100)] {
        l.write_raw(&mut data, write);
        assert_eq!(l.read_raw(&data), read, "write_raw({write})");
    }
    for (raw, want) in [
        (19, Err(RejectKind::OutOfRange)),
        (20, Ok(0.0)),
        (220, Ok(100.0)),
        (221, Err(RejectKind::OutOfRange)),
    ] {
        l.write_bits(&mut data, raw);
        assert_eq!(l.decode(&data), want, "raw {raw}");
    }

    // Without a range, the bits' own range.
    let i8_ = layout(&scaled(8, true, 1.0, 0.0, 0.0, 0.0), 8);
    assert_eq!(i8_.raw_from_physical(1e9), 127);
    assert_eq!(i8_.raw_from_physical(-1e9), -128);

    // A negative factor turns the range around.
    let neg = layout(&scaled(8, false, -0.5, 0.0, 0.0, 0.0), 8);
    assert_eq!(neg.physical_range(), (-127.5, 0.0));
    assert_eq!(neg.raw_from_physical(-200.0), 255);
    assert_eq!(neg.raw_from_physical(5.0), 0);
    let neg = layout(&scaled(8, false, -0.5, 0.0, -50.0, -10.0), 8);
    assert_eq!((neg.raw_min(), neg.raw_max()), (20, 100));
    assert_eq!(neg.raw_from_physical(0.0), 20);
    assert_eq!(neg.raw_from_physical(-60.0), 100);
}

#[test]
fn wide_signals_keep_the_raw_values_their_dbc_bounds_name() {
    // Raw values some 2^40 steps out: (bound - offset) / factor misses the
    // raw value whose physical value is the bound by more than 1e-6 of a step
    // (1099511627.583 / 0.001 is 1099511627582.9999 in f64), and once cost
    // those raw values their validity (found against cantools).
    let (lo43, hi43) = (-(1i128 << 42), (1i128 << 42) - 1);
    let f = 48.8613;
    let cases = [
        (
            scaled(43, true, f, 0.0, lo43 as f64 * f, hi43 as f64 * f),
            lo43,
            hi43,
        ),
        (
            scaled(40, false, 0.001, 0.0, 0.0, 1_099_511_627.583),
            0,
            1_099_511_627_583,
        ),
        (
            scaled(40, false, 0.001, 0.0, 1_099_511_627.581, 1_099_511_627.583),
            1_099_511_627_581,
            1_099_511_627_583,
        ),
    ];
    for (s, raw_min, raw_max) in cases {
        let l = layout(&s, 8);
        assert_eq!((l.raw_min(), l.raw_max()), (raw_min, raw_max), "{s:?}");
        let mut data = [0u8; 8];
        l.write_raw(&mut data, raw_max);
        assert_eq!(l.decode(&data), Ok(s.max), "{s:?}");
        l.write_raw(&mut data, raw_min);
        assert_eq!(l.decode(&data), Ok(s.min), "{s:?}");
        let (type_min, type_max) = type_range(s.signed, s.bit_len);
        for outside in [raw_min - 1, raw_max + 1] {
            if (type_min..=type_max).contains(&outside) {
                l.write_bits(&mut data, outside as u64);
                assert_eq!(l.decode(&data), Err(RejectKind::OutOfRange), "{s:?}");
            }
        }
    }
}

#[test]
fn nan_encodes_as_the_valid_raw_value_nearest_physical_zero() {
    let cases = [
        (scaled(8, false, 0.5, -10.0, 0.0, 0.0), 20), // raw 20 is physical 0
        (scaled(8, false, 0.5, -10.0, 5.0, 100.0), 30), // 0 is below the range
        (scaled(8, true, 1.0, 0.3, 0.0, 0.0), 0),     // -0.3 rounds to 0
        (scaled(8, false, 1.0, 5.0, 0.0, 0.0), 0),    // -5 saturates to 0
    ];
    for (s, raw) in cases {
        let l = layout(&s, 8);
        assert_eq!(l.raw_from_physical(f64::NAN), raw, "{s:?}");
        let mut data = [0xFFu8; 8];
        l.encode(&mut data, f64::NAN);
        assert_eq!(l.read_raw(&data), raw, "encode, {s:?}");
    }
}

// ---------------------------------------------------------------------------
// Fixed vectors: overlaps and errors.

#[test]
fn overlaps_compares_bits_whatever_the_byte_order() {
    let i = |start, len| layout(&spec(start, len, ByteOrder::Intel), 64);
    let m = |start, len| layout(&spec(start, len, ByteOrder::Motorola), 64);
    let cases = [
        (i(0, 8), i(8, 8), false),
        (i(0, 9), i(8, 8), true),
        // Motorola 7|12 is byte 0 and bits 7..4 of byte 1.
        (m(7, 12), i(8, 4), false),
        (m(7, 12), i(12, 4), true),
        (m(7, 12), i(0, 1), true),
        (m(7, 8), m(15, 8), false),
        (m(7, 9), m(15, 8), true),
        // Motorola 3|10 is bits 3..0 of byte 0 and 7..2 of byte 1.
        (m(3, 10), i(4, 4), false),
        (m(3, 10), i(8, 2), false),
        (m(3, 10), i(9, 2), true),
        // The last byte of a 64-byte frame, both orders.
        (i(504, 8), m(511, 8), true),
        (i(496, 8), m(511, 8), false),
        (i(448, 64), m(507, 4), true),
        (i(0, 64), i(64, 64), false),
    ];
    for (a, b, want) in cases {
        assert_eq!(a.overlaps(&b), want, "{a:?} / {b:?}");
        assert_eq!(b.overlaps(&a), want, "{b:?} / {a:?}");
        assert!(a.overlaps(&a) && b.overlaps(&b));
    }
}

#[test]
fn every_layout_error() {
    let err = |s: SignalSpec, frame_len| SignalLayout::new(&s, frame_len).unwrap_err();
    let intel = |start, len| spec(start, len, ByteOrder::Intel);
    let motorola = |start, len| spec(start, len, ByteOrder::Motorola);

    for bit_len in [0, 65, 256, u64::MAX] {
        assert_eq!(
            err(intel(0, bit_len), 8),
            LayoutError::BadLength { bit_len },
            "{bit_len} bits"
        );
    }

    let out = |start_bit, end, frame_len| LayoutError::OutOfFrame {
        start_bit,
        end,
        frame_len,
    };
    assert_eq!(err(intel(60, 8), 8), out(60, 68, 8));
    assert_eq!(err(intel(505, 8), 64), out(505, 513, 64));
    assert_eq!(err(intel(u64::MAX, 8), 64), out(u64::MAX, u64::MAX, 64));
    // Motorola at the frame's end: from bit 0 of the last byte, a second bit
    // would be past the end (it is bit 7 of a ninth byte).
    assert_eq!(err(motorola(56, 2), 8), out(56, 65, 8));
    assert_eq!(err(motorola(63, 9), 8), out(63, 65, 8));
    assert_eq!(err(motorola(504, 2), 64), out(504, 513, 64));
    assert_eq!(err(motorola(0, 58), 8), out(0, 65, 8));
    // No message is longer than 64 bytes, even where the bits would fit.
    assert_eq!(err(intel(0, 8), 65), out(0, 8, 65));
    // Exactly at the end is fine.
    for s in [
        intel(56, 8),
        motorola(56, 1),
        motorola(0, 57),
        motorola(7, 64),
    ] {
        assert!(SignalLayout::new(&s, 8).is_ok(), "{s:?}");
    }

    let bad = |factor, offset| LayoutError::BadScaling { factor, offset };
    let with = |factor, offset, min, max| scaled(8, false, factor, offset, min, max);
    assert_eq!(err(with(0.0, 0.0, 0.0, 0.0), 8), bad(0.0, 0.0));
    assert_eq!(
        err(with(f64::INFINITY, 0.0, 0.0, 0.0), 8),
        bad(f64::INFINITY, 0.0)
    );
    assert_eq!(
        err(with(1.0, f64::INFINITY, 0.0, 0.0), 8),
        bad(1.0, f64::INFINITY)
    );
    assert_eq!(
        err(with(1.0, 0.0, f64::NEG_INFINITY, 1.0), 8),
        bad(1.0, 0.0)
    );
    assert_eq!(err(with(1.0, 0.0, 0.0, f64::NAN), 8), bad(1.0, 0.0));
    assert!(matches!(
        err(with(f64::NAN, 0.0, 0.0, 0.0), 8),
        LayoutError::BadScaling { factor, .. } if factor.is_nan()
    ));
    // Finite scaling that makes a valid raw value infinite.
    assert_eq!(
        err(scaled(64, false, 1e300, 0.0, 0.0, 0.0), 8),
        bad(1e300, 0.0)
    );

    let empty = |min, max| LayoutError::EmptyRange { min, max };
    assert_eq!(err(with(1.0, 0.0, 10.0, 5.0), 8), empty(10.0, 5.0));
    assert_eq!(err(with(1.0, 0.0, 0.2, 0.8), 8), empty(0.2, 0.8)); // between raw 0 and 1
    assert_eq!(err(with(1.0, 0.0, 300.0, 400.0), 8), empty(300.0, 400.0)); // beyond 8 bits
    assert_eq!(err(with(-1.0, 0.0, 1.0, 2.0), 8), empty(1.0, 2.0)); // raw -2..=-1, unsigned
}

// ---------------------------------------------------------------------------
// Random signals.

/// ChaCha8 is value-stable across rand_chacha releases: one seed, one set of
/// signals.
const SEED: u64 = 0x0051_6A7A_1DBC;
const N_SIGNALS: usize = 400;
const FD_LENGTHS: [u8; 7] = [12, 16, 20, 24, 32, 48, 64];
/// Lengths where something changes: a byte, the f64 mantissa, 64 bits.
const EDGE_LENGTHS: [u64; 16] = [1, 2, 7, 8, 9, 15, 16, 17, 31, 32, 33, 52, 53, 54, 63, 64];

struct RandomSignal {
    /// Frame id, and the number in the message's and signal's names.
    id: u32,
    spec: SignalSpec,
    frame_len: u8,
    layout: SignalLayout,
    /// Raw values, each with the random payload it is written over.
    values: Vec<(i128, Vec<u8>)>,
}

fn pick<T: Copy>(rng: &mut ChaCha8Rng, xs: &[T]) -> T {
    xs[rng.gen_range(0..xs.len())]
}

/// `x` to `n` decimals, as a DBC file would write it. `+ 0.0` makes -0 into
/// 0: the DBC text "-0" is not "0" to cantools' `[0|0]` test.
fn decimals(x: f64, n: usize) -> f64 {
    format!("{x:.n$}").parse::<f64>().unwrap() + 0.0
}

fn type_range(signed: bool, bit_len: u64) -> (i128, i128) {
    if signed {
        (-(1i128 << (bit_len - 1)), (1i128 << (bit_len - 1)) - 1)
    } else {
        (0, (1i128 << bit_len) - 1)
    }
}

fn random_factor(rng: &mut ChaCha8Rng) -> f64 {
    match rng.gen_range(0..3) {
        0 => pick(
            rng,
            &[
                1.0, 1.0, 1.0, 2.0, 3.0, 5.0, 10.0, 100.0, 1000.0, -1.0, -2.0, -10.0,
            ],
        ),
        1 => pick(
            rng,
            &[
                0.1, 0.01, 0.001, 1e-6, 0.5, 0.25, 0.125, 0.0625, 0.0078125, 0.05, 0.2, 0.3, 2.5,
                -0.1, -0.5, -0.25, -0.01,
            ],
        ),
        _ => {
            // Six significant digits, 1e-5 to 1e3.
            let x = 10f64.powf(rng.gen_range(-5.0..3.0));
            let x: f64 = format!("{x:.5e}").parse().unwrap();
            if rng.gen_bool(0.2) {
                -x
            } else {
                x
            }
        }
    }
}

fn random_offset(rng: &mut ChaCha8Rng) -> f64 {
    match rng.gen_range(0..10) {
        0..=3 => 0.0,
        4..=6 => rng.gen_range(-5000..=5000).into(),
        7 => pick(
            rng,
            &[-40.5, 0.5, -273.15, 0.001, -0.125, 1000.25, 1e9, -2.5e12],
        ),
        _ => decimals(rng.gen_range(-1e4..1e4), 3),
    }
}

fn random_spec(rng: &mut ChaCha8Rng) -> (SignalSpec, u8) {
    let frame_len = if rng.gen_bool(0.5) {
        8
    } else {
        pick(rng, &FD_LENGTHS)
    };
    let bit_len = if rng.gen_bool(0.3) {
        pick(rng, &EDGE_LENGTHS)
    } else {
        rng.gen_range(1..=64)
    };
    let byte_order = if rng.gen_bool(0.5) {
        ByteOrder::Intel
    } else {
        ByteOrder::Motorola
    };
    let signed = rng.gen_bool(0.5);
    // Where the signal starts in a linear numbering (Intel: LSB first
    // through the little-endian payload; Motorola: MSB first through the
    // big-endian payload), often right at either end of the frame.
    let last = 8 * u64::from(frame_len) - bit_len;
    let pos = match rng.gen_range(0..8) {
        0 => 0,
        1 => last,
        _ => rng.gen_range(0..=last),
    };
    let start_bit = match byte_order {
        ByteOrder::Intel => pos,
        // The DBC names a Motorola signal by its MSB's bit in byte order.
        ByteOrder::Motorola => pos / 8 * 8 + 7 - pos % 8,
    };
    let factor = random_factor(rng);
    let offset = random_offset(rng);
    let (min, max) = match rng.gen_range(0..4) {
        0 | 1 => (0.0, 0.0),
        k => {
            let (lo, hi) = type_range(signed, bit_len);
            let mut r = [rng.gen_range(lo..=hi), rng.gen_range(lo..=hi)];
            r.sort_unstable();
            if rng.gen_bool(0.2) {
                r[0] = lo;
            }
            if rng.gen_bool(0.2) {
                r[1] = hi;
            }
            let physical = |raw: i128| raw as f64 * factor + offset + 0.0;
            let (a, b) = (physical(r[0]), physical(r[1]));
            let (a, b) = (a.min(b), a.max(b));
            // Either a raw value's exact physical value, or rounded to three
            // decimals as DBC files are written.
            if k == 2 {
                (a, b)
            } else {
                (decimals(a, 3), decimals(b, 3))
            }
        }
    };
    let spec = SignalSpec {
        start_bit,
        bit_len,
        byte_order,
        signed,
        factor,
        offset,
        min,
        max,
    };
    (spec, frame_len)
}

/// The random signals, each with its raw values: both ends of its range, 0
/// and -1 where valid (the negative extremes of a signed signal are its raw
/// minimum and -1), and three more at random.
fn random_signals() -> Vec<RandomSignal> {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let mut out = Vec::with_capacity(N_SIGNALS);
    while out.len() < N_SIGNALS {
        let (spec, frame_len) = random_spec(&mut rng);
        let layout = match SignalLayout::new(&spec, frame_len) {
            Ok(l) => l,
            // Three-decimal rounding can leave no raw value in the range.
            Err(LayoutError::EmptyRange { .. }) => continue,
            Err(e) => panic!("the generator made {spec:?} in {frame_len} bytes: {e}"),
        };
        let (lo, hi) = (layout.raw_min(), layout.raw_max());
        let mut raws = vec![lo, hi];
        raws.extend([0, -1].into_iter().filter(|r| (lo..=hi).contains(r)));
        raws.extend((0..3).map(|_| rng.gen_range(lo..=hi)));
        raws.sort_unstable();
        raws.dedup();
        let values = raws
            .into_iter()
            .map(|raw| {
                let fill = (0..frame_len).map(|_| rng.gen()).collect();
                (raw, fill)
            })
            .collect();
        out.push(RandomSignal {
            id: out.len() as u32 + 1,
            spec,
            frame_len,
            layout,
            values,
        });
    }
    out
}

#[test]
fn random_signals_write_only_their_own_bits() {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED ^ 1);
    for s in random_signals() {
        let (l, n) = (&s.layout, usize::from(s.frame_len));
        let what = format!("{:?} in {n} bytes", s.spec);
        let mask = mask_bytes(&l.bits(), n);
        let count = |bytes: &[u8]| bytes.iter().map(|b| b.count_ones()).sum::<u32>();
        let in_set = l.bits().iter().map(|w| w.count_ones()).sum::<u32>();
        assert_eq!(in_set, u32::from(l.bit_len()), "bits(), {what}");
        assert_eq!(count(&mask), in_set, "bits() inside the frame, {what}");
        // bits() is what a write of all ones sets and a write of zeros clears.
        let mut ones = vec![0u8; n];
        l.write_bits(&mut ones, u64::MAX);
        assert_eq!(ones, mask, "all ones, {what}");
        let mut cleared = vec![0xFFu8; n];
        l.write_bits(&mut cleared, 0);
        assert_eq!(
            cleared,
            mask.iter().map(|b| !b).collect::<Vec<_>>(),
            "{what}"
        );

        for (raw, fill) in &s.values {
            let mut data = fill.clone();
            l.write_raw(&mut data, *raw);
            for i in 0..n {
                assert_eq!(data[i] & !mask[i], fill[i] & !mask[i], "byte {i}, {what}");
            }
            assert_eq!(l.read_raw(&data), *raw, "{what}");
            assert_eq!(l.decode_raw(&data), Ok(*raw), "{what}");
            let bits: u64 = rng.gen();
            l.write_bits(&mut data, bits);
            let m = if l.bit_len() == 64 {
                u64::MAX
            } else {
                (1 << l.bit_len()) - 1
            };
            assert_eq!(l.read_bits(&data), bits & m, "{what}");
        }
    }
}

/// The DBC text of the random signals, one message each.
fn dbc_text(signals: &[RandomSignal]) -> String {
    let mut t = String::from("VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: HIL\n\n");
    for s in signals {
        let p = &s.spec;
        let order = match p.byte_order {
            ByteOrder::Intel => 1,
            ByteOrder::Motorola => 0,
        };
        let sign = if p.signed { '-' } else { '+' };
        // Rust's `{}` for f64 is the shortest text that reads back as the
        // same f64, never in exponent form: what cantools reads is what we hold.
        writeln!(t, "BO_ {id} M{id}: {} HIL", s.frame_len, id = s.id).unwrap();
        writeln!(
            t,
            " SG_ S{} : {}|{}@{order}{sign} ({},{}) [{}|{}] \"\" Vector__XXX\n",
            s.id, p.start_bit, p.bit_len, p.factor, p.offset, p.min, p.max
        )
        .unwrap();
    }
    t
}

fn f64_hex(x: f64) -> String {
    format!("{:016x}", x.to_bits())
}

fn f64_from_hex(v: &serde_json::Value) -> f64 {
    f64::from_bits(u64::from_str_radix(v.as_str().unwrap(), 16).unwrap())
}

fn int(v: &serde_json::Value) -> i128 {
    v.as_str().unwrap().parse().unwrap()
}

/// Whether decoding and re-encoding every raw value is exact in f64: the
/// physical values are at least 2^48 times finer than the largest one (the
/// three roundings of `raw · factor + offset` and two of `(p − offset) /
/// factor` then stay below a quarter of a raw step), and below 2^53, so that
/// an integer in the DBC text is the same number to cantools (a Python int,
/// exact) as to us (an f64). Coarser signals (raw values past 2^48 steps, a
/// large offset over a small factor, physical values past 2^53) lose raw
/// values to the mantissa; on those cantools is compared only where both
/// compute the same f64 operations.
fn fine_grained(l: &SignalLayout) -> bool {
    let largest = [
        l.physical_from_raw(l.raw_min()),
        l.physical_from_raw(l.raw_max()),
        l.offset(),
    ]
    .map(f64::abs)
    .into_iter()
    .fold(0.0, f64::max);
    largest / l.factor().abs() < 2f64.powi(48) && largest < 2f64.powi(53)
}

/// The gap from `x` to the next f64 away from zero.
fn ulp(x: f64) -> f64 {
    let x = x.abs();
    f64::from_bits(x.to_bits() + 1) - x
}

#[derive(Default)]
struct Tally {
    values: usize,
    physical_exact: usize,
    physical_within_bound: usize,
    max_ulps: u64,
    round_trips: usize,
    to_raw: usize,
    probes: usize,
}

/// Checks one case of one signal against cantools' answer `r`.
fn check_case(s: &RandomSignal, raw: i128, fill: &[u8], r: &serde_json::Value, t: &mut Tally) {
    let (l, n) = (&s.layout, usize::from(s.frame_len));
    let what = format!("S{} {:?} in {n} bytes, raw {raw}", s.id, s.spec);
    let mask = mask_bytes(&l.bits(), n);
    let mut data = fill.to_vec();
    l.write_raw(&mut data, raw);

    // (a) Raw, both ways: cantools reads what we wrote over random fill...
    assert_eq!(int(&r["decoded_raw"]), raw, "cantools' raw, {what}");
    // ...and writes exactly the bits we do, inside bits() and nowhere else.
    let encoded = hex(r["encoded"].as_str().unwrap());
    assert_eq!(encoded.len(), n, "{what}");
    for i in 0..n {
        assert_eq!(
            encoded[i] & !mask[i],
            0,
            "cantools wrote outside bits(), byte {i}, {what}"
        );
        assert_eq!(encoded[i] & mask[i], data[i] & mask[i], "byte {i}, {what}");
    }
    assert_eq!(
        l.read_raw(&encoded),
        raw,
        "our read of cantools' bytes, {what}"
    );
    // cantools' range check takes every raw value we call valid (on coarse
    // signals it compares rounded physical values; see fine_grained).
    let ranged = !(s.spec.min == 0.0 && s.spec.max == 0.0);
    if !ranged || fine_grained(l) {
        assert_eq!(r["encodable"], true, "cantools' range check, {what}");
    }

    // (b) Physical. Ours is raw as f64 · factor + offset, in f64.
    let ours = l.decode(&data).unwrap_or_else(|e| panic!("{e:?}, {what}"));
    assert_eq!(ours.to_bits(), l.physical_from_raw(raw).to_bits(), "{what}");
    let theirs = f64_from_hex(&r["physical"]);
    t.values += 1;
    if ours.to_bits() == theirs.to_bits() {
        t.physical_exact += 1;
    } else {
        // cantools multiplies in Python integers when the DBC's factor is an
        // integer (and adds in them when the offset is one too): its product
        // is exact, ours two roundings from it (raw to f64, then the
        // product), so past 2^53 the two can differ. Each rounding is at most
        // half an ulp, and the sums round once more on each side.
        let Some(exact) = r["product_exact"].as_str() else {
            panic!("physical {ours} vs {theirs} with a non-integer factor, {what}");
        };
        let exact: i128 = exact.parse().unwrap();
        assert!(
            exact.unsigned_abs() > 1 << 53 || raw.unsigned_abs() > 1 << 53,
            "physical {ours} vs {theirs} below 2^53, {what}"
        );
        let (f, raw_f) = (l.factor(), raw as f64);
        let product = raw_f * f;
        assert_eq!(product.fract(), 0.0, "{what}");
        let product_off = (product as i128 - exact).unsigned_abs() as f64;
        let product_bound = f.abs() * ulp(raw_f) / 2.0 + ulp(product) / 2.0;
        assert!(
            product_off <= product_bound,
            "product {product} is {product_off} from cantools' exact {exact}, \
             more than {product_bound}, {what}"
        );
        let off = (ours - theirs).abs();
        let bound = product_off + ulp(ours) / 2.0 + ulp(theirs) / 2.0;
        assert!(
            off <= bound,
            "physical {ours} is {off} from cantools' {theirs} (exact {}), more than {bound}, {what}",
            r["physical_exact"]
        );
        t.physical_within_bound += 1;
        t.max_ulps = t.max_ulps.max(ours.to_bits().abs_diff(theirs.to_bits()));
    }

    // Back to raw: ours saturates where cantools does not, and otherwise
    // both compute round_half_even((p - offset) / factor) in f64.
    let clamp = |x: i128| x.clamp(l.raw_min(), l.raw_max());
    let back = l.raw_from_physical(theirs);
    assert_eq!(back, clamp(int(&r["raw_back"])), "raw of {theirs}, {what}");
    if fine_grained(l) {
        assert_eq!(back, raw, "round trip through {theirs}, {what}");
        t.round_trips += 1;
    }
}

/// What cantools is asked about one signal.
fn request(s: &RandomSignal) -> serde_json::Value {
    let l = &s.layout;
    let (lo, hi) = type_range(s.spec.signed, s.spec.bit_len);
    let ranged = !(s.spec.min == 0.0 && s.spec.max == 0.0);
    let probe: Vec<String> = if ranged && fine_grained(l) {
        [l.raw_min() - 1, l.raw_max() + 1]
            .into_iter()
            .filter(|r| (lo..=hi).contains(r))
            .map(|r| r.to_string())
            .collect()
    } else {
        Vec::new()
    };
    serde_json::json!({
        "frame_id": s.id,
        "message": format!("M{}", s.id),
        "signal": format!("S{}", s.id),
        "cases": s.values.iter().map(|(raw, fill)| {
            let mut data = fill.clone();
            l.write_raw(&mut data, *raw);
            serde_json::json!({"data": to_hex(&data), "raw": raw.to_string()})
        }).collect::<Vec<_>>(),
        "to_raw": to_raw_inputs(s).iter().map(|&p| f64_hex(p)).collect::<Vec<_>>(),
        "probe": probe,
    })
}

/// Physical values to convert to raw: each raw value's, halfway to the next
/// (a tie where the factor is a power of two), and 2.5 steps past either end.
fn to_raw_inputs(s: &RandomSignal) -> Vec<f64> {
    let l = &s.layout;
    let f = l.factor();
    let mut p: Vec<f64> = s
        .values
        .iter()
        .flat_map(|&(raw, _)| {
            let x = l.physical_from_raw(raw);
            [x, x + f / 2.0]
        })
        .collect();
    p.push(l.physical_from_raw(l.raw_min()) - 2.5 * f);
    p.push(l.physical_from_raw(l.raw_max()) + 2.5 * f);
    p
}

#[test]
fn random_signals_match_cantools_both_ways() {
    let Some(python) = python_venv::venv_python("cantools") else {
        return;
    };
    let signals = random_signals();
    let dir = tempfile::tempdir().unwrap();
    let dbc = dir.path().join("random_signals.dbc");
    std::fs::write(&dbc, dbc_text(&signals)).unwrap();
    let request = serde_json::json!({
        "dbc": dbc,
        "signals": signals.iter().map(request).collect::<Vec<_>>(),
    });
    let out = python_venv::run_script(
        &python,
        "cantools/signals.py",
        &[],
        request.to_string().as_bytes(),
    );
    let reference: Vec<serde_json::Value> = serde_json::from_slice(&out).unwrap();
    assert_eq!(reference.len(), signals.len());

    let mut t = Tally::default();
    for (s, r) in signals.iter().zip(&reference) {
        let n = usize::from(s.frame_len);
        let what = format!("S{} {:?} in {n} bytes", s.id, s.spec);
        assert_eq!(
            r["mask"].as_str().unwrap(),
            to_hex(&mask_bytes(&s.layout.bits(), n)),
            "bits() against cantools' padding, {what}"
        );
        let cases = r["cases"].as_array().unwrap();
        assert_eq!(cases.len(), s.values.len());
        for ((raw, fill), c) in s.values.iter().zip(cases) {
            check_case(s, *raw, fill, c, &mut t);
        }
        let inputs = to_raw_inputs(s);
        let theirs = r["to_raw"].as_array().unwrap();
        assert_eq!(theirs.len(), inputs.len());
        for (&p, raw) in inputs.iter().zip(theirs) {
            let want = int(raw).clamp(s.layout.raw_min(), s.layout.raw_max());
            assert_eq!(s.layout.raw_from_physical(p), want, "raw of {p}, {what}");
            t.to_raw += 1;
        }
        // One raw step outside our range is outside cantools' too.
        for accepted in r["probe"].as_array().unwrap() {
            assert_eq!(
                accepted, false,
                "cantools takes a raw value we reject, {what}"
            );
            t.probes += 1;
        }
    }

    let count = |f: &dyn Fn(&RandomSignal) -> bool| signals.iter().filter(|s| f(s)).count();
    eprintln!(
        "cantools agrees on {} signals ({} Motorola, {} signed, {} CAN FD, {} with a \
         [min|max], {} fine-grained), seed {SEED:#x}: {} raw values both ways, {} physical \
         values ({} bit-exact, {} within the rounding bound of cantools' exact integer \
         products, at most {} ulp from them), {} exact round trips, {} raw-from-physical, {} range probes",
        signals.len(),
        count(&|s| s.spec.byte_order == ByteOrder::Motorola),
        count(&|s| s.spec.signed),
        count(&|s| s.frame_len > 8),
        count(&|s| !(s.spec.min == 0.0 && s.spec.max == 0.0)),
        count(&|s| fine_grained(&s.layout)),
        t.values,
        t.values,
        t.physical_exact,
        t.physical_within_bound,
        t.max_ulps,
        t.round_trips,
        t.to_raw,
        t.probes,
    );
}
