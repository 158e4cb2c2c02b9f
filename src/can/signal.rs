//! One DBC signal, compiled: where its bits are in a payload of up to 64
//! bytes (classic CAN or CAN FD), in either byte order, and how its raw value
//! scales to a physical one.
//!
//! What enters: a [`SignalSpec`] as the DBC states it (start bit, length,
//! `@1` Intel or `@0` Motorola, `+`/`-`, factor, offset, `[min|max]`) and the
//! message length. What leaves: a [`SignalLayout`], plain `Copy` data, whose
//! reads and writes work in place on the caller's payload buffer and never
//! allocate.
//!
//! ## Bit numbering, as the DBC format has it
//! Bit `b` of the payload is bit `b % 8` (LSB 0) of byte `b / 8`.
//! - **Intel** (`@1`): the start bit is the signal's least significant bit;
//!   the signal goes up from there through the payload read as one
//!   little-endian number.
//! - **Motorola** (`@0`): the start bit is the signal's most significant bit;
//!   the signal goes down from there to bit 0 of that byte, then on at bit 7
//!   of the next byte: the payload read as one big-endian number.
//!
//! cantools, python-can and opendbc number bits the same way; the test
//! `tests/can_signal.rs` checks this module against cantools on random
//! signals of both orders.
//!
//! ## Raw and physical values
//! Raw values are `i128`, so that every signal of 1 to 64 bits, signed or
//! unsigned, has its whole raw range exact. `physical = raw · factor +
//! offset`. Encoding computes `raw = (physical − offset) / factor`, rounds
//! half to even (as Python's `round`, so cantools produces the same bytes,
//! ties included) and saturates to the DBC `[min|max]` range and to what the
//! bits hold; NaN encodes as the raw value nearest physical 0. Decoding
//! rejects a raw value outside that range as [`RejectKind::OutOfRange`]; the
//! range test is on integers, so no float tolerance is involved. Beyond 53
//! bits a physical value no longer holds every raw value exactly (an `f64`'s
//! mantissa): such signals (64-bit counters and ids) are read raw.

use super::bits::mask;
use super::e2e::RejectKind;

/// The widest signal, bits.
pub const MAX_SIGNAL_BITS: u8 = 64;

/// The longest payload, bytes (CAN FD).
pub const MAX_PAYLOAD_LEN: usize = 64;

/// A DBC signal's byte order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ByteOrder {
    /// Little-endian, `@1`: the start bit is the LSB.
    Intel,
    /// Big-endian, `@0`: the start bit is the MSB.
    Motorola,
}

/// A signal as a DBC states it, before it is checked and compiled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalSpec {
    /// The DBC start bit: the LSB for Intel, the MSB for Motorola.
    pub start_bit: u64,
    /// Length, bits.
    pub bit_len: u64,
    /// Byte order.
    pub byte_order: ByteOrder,
    /// Two's-complement signed (`-`) or unsigned (`+`).
    pub signed: bool,
    /// Physical units per raw step.
    pub factor: f64,
    /// Physical value of raw 0.
    pub offset: f64,
    /// Smallest physical value; `min == max == 0` means "the raw type's range".
    pub min: f64,
    /// Largest physical value.
    pub max: f64,
}

impl SignalSpec {
    /// A raw unsigned Intel field (factor 1, offset 0, the bits' whole range):
    /// counters, checksums, multiplexors as protocol code sees them.
    pub const fn raw_intel(start_bit: u64, bit_len: u64) -> Self {
        Self {
            start_bit,
            bit_len,
            byte_order: ByteOrder::Intel,
            signed: false,
            factor: 1.0,
            offset: 0.0,
            min: 0.0,
            max: 0.0,
        }
    }
}

/// Why a [`SignalSpec`] cannot be compiled.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum LayoutError {
    /// Zero bits, or more than [`MAX_SIGNAL_BITS`].
    #[error("{bit_len} bits; a signal has 1..=64")]
    BadLength {
        /// The length given.
        bit_len: u64,
    },
    /// The bits reach past the end of the message (for a Motorola signal,
    /// `start_bit` and `end` count in its big-endian bit order).
    #[error("bits {start_bit}..{end} do not fit in a {frame_len}-byte message")]
    OutOfFrame {
        /// The start bit.
        start_bit: u64,
        /// One past the last bit.
        end: u64,
        /// The message length, bytes.
        frame_len: u8,
    },
    /// A factor of zero or a non-finite factor, offset or range, or scaling
    /// that takes a valid raw value past the largest `f64`.
    #[error("factor {factor}, offset {offset}: need a finite non-zero factor and finite offset and range, and finite physical values")]
    BadScaling {
        /// The factor.
        factor: f64,
        /// The offset.
        offset: f64,
    },
    /// No raw value lies in `[min, max]`.
    #[error("no raw value lies in the range [{min}, {max}]")]
    EmptyRange {
        /// The minimum.
        min: f64,
        /// The maximum.
        max: f64,
    },
}

/// The bits of a payload a signal occupies, bit `b` at word `b / 64`, bit
/// `b % 64` (the DBC's numbering): for overlap checks at compile time.
pub type BitSet = [u64; MAX_PAYLOAD_LEN / 8];

/// A compiled signal: where its bits are, how to scale them, which raw values
/// are valid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalLayout {
    start_bit: u16,
    bit_len: u8,
    byte_order: ByteOrder,
    signed: bool,
    /// First payload byte the signal touches.
    first_byte: u8,
    /// Bytes it touches (at most 9: 64 bits not byte-aligned).
    n_bytes: u8,
    /// Right shift of the assembled bytes that puts the LSB at bit 0.
    shift: u8,
    factor: f64,
    offset: f64,
    raw_min: i128,
    raw_max: i128,
}

impl SignalLayout {
    /// Checks `spec` against a `frame_len`-byte message and compiles it.
    pub fn new(spec: &SignalSpec, frame_len: u8) -> Result<Self, LayoutError> {
        let bit_len = match u8::try_from(spec.bit_len) {
            Ok(n) if (1..=MAX_SIGNAL_BITS).contains(&n) => n,
            _ => {
                return Err(LayoutError::BadLength {
                    bit_len: spec.bit_len,
                })
            }
        };
        let len = u64::from(bit_len);
        let frame_bits = 8 * u64::from(frame_len);
        // The signal's bits as an interval of a linear numbering: Intel's is
        // the DBC's own, Motorola's runs MSB-first through the payload.
        let (lo, end) = match spec.byte_order {
            ByteOrder::Intel => (spec.start_bit, spec.start_bit.saturating_add(len)),
            ByteOrder::Motorola => {
                let msb = (spec.start_bit / 8) * 8 + (7 - spec.start_bit % 8);
                (msb, msb.saturating_add(len))
            }
        };
        if end > frame_bits || usize::from(frame_len) > MAX_PAYLOAD_LEN {
            return Err(LayoutError::OutOfFrame {
                start_bit: spec.start_bit,
                end,
                frame_len,
            });
        }
        // end <= 512 was just checked, so every position fits in a u16.
        let (first_byte, last_byte, shift) = match spec.byte_order {
            ByteOrder::Intel => (lo / 8, (end - 1) / 8, lo % 8),
            ByteOrder::Motorola => (lo / 8, (end - 1) / 8, 7 - (end - 1) % 8),
        };
        let finite = spec.offset.is_finite() && spec.min.is_finite() && spec.max.is_finite();
        if spec.factor == 0.0 || !spec.factor.is_finite() || !finite {
            return Err(LayoutError::BadScaling {
                factor: spec.factor,
                offset: spec.offset,
            });
        }
        let (type_min, type_max) = if spec.signed {
            (-(1i128 << (bit_len - 1)), (1i128 << (bit_len - 1)) - 1)
        } else {
            (0, (1i128 << bit_len) - 1)
        };
        let (raw_min, raw_max) = if spec.min == 0.0 && spec.max == 0.0 {
            (type_min, type_max)
        } else {
            if spec.min > spec.max {
                return Err(LayoutError::EmptyRange {
                    min: spec.min,
                    max: spec.max,
                });
            }
            let a = (spec.min - spec.offset) / spec.factor;
            let b = (spec.max - spec.offset) / spec.factor;
            let (lo, hi) = if spec.factor > 0.0 { (a, b) } else { (b, a) };
            let lo = snap(lo, f64::ceil).max(type_min as f64);
            let hi = snap(hi, f64::floor).min(type_max as f64);
            // `as` saturates, and both ends were clamped to the type's range
            // (whose ends, 2^n, are exact in an f64).
            let (lo, hi) = ((lo as i128).max(type_min), (hi as i128).min(type_max));
            // The division above is only an estimate for wide signals: with
            // physical values some 2^40 steps from 0 its f64 error passes
            // snap's 1e-6 and it lands a step inside a bound that a raw
            // value's own physical value meets exactly (a 43-bit signal
            // whose DBC max is raw max · factor lost its raw max: found by
            // tests/can_signal.rs against cantools). So each end is settled
            // by the test cantools makes, on physical values as `decode`
            // computes them, with its tolerance of a millionth of a step.
            let tol = spec.factor.abs() * 1e-6;
            let valid = |raw: i128| {
                let p = raw as f64 * spec.factor + spec.offset;
                p >= spec.min - tol && p <= spec.max + tol
            };
            let types = (type_min, type_max);
            (settle(lo, -1, types, valid), settle(hi, 1, types, valid))
        };
        if raw_min > raw_max {
            return Err(LayoutError::EmptyRange {
                min: spec.min,
                max: spec.max,
            });
        }
        // Physical is linear in raw, so finite ends mean every valid raw value
        // decodes finite; a huge factor over the whole raw range (`[0|0]`)
        // would otherwise hand ±inf to the model (found by fuzz/fuzz_targets/dbc_load.rs).
        let physical = |raw: i128| raw as f64 * spec.factor + spec.offset;
        if !physical(raw_min).is_finite() || !physical(raw_max).is_finite() {
            return Err(LayoutError::BadScaling {
                factor: spec.factor,
                offset: spec.offset,
            });
        }
        Ok(Self {
            start_bit: spec.start_bit as u16,
            bit_len,
            byte_order: spec.byte_order,
            signed: spec.signed,
            first_byte: first_byte as u8,
            n_bytes: (last_byte - first_byte + 1) as u8,
            shift: shift as u8,
            factor: spec.factor,
            offset: spec.offset,
            raw_min,
            raw_max,
        })
    }

    /// The DBC start bit (LSB for Intel, MSB for Motorola).
    pub const fn start_bit(&self) -> u16 {
        self.start_bit
    }

    /// Length, bits.
    pub const fn bit_len(&self) -> u8 {
        self.bit_len
    }

    /// Byte order.
    pub const fn byte_order(&self) -> ByteOrder {
        self.byte_order
    }

    /// Signed raw value.
    pub const fn is_signed(&self) -> bool {
        self.signed
    }

    /// Physical units per raw step.
    pub const fn factor(&self) -> f64 {
        self.factor
    }

    /// Physical value of raw 0.
    pub const fn offset(&self) -> f64 {
        self.offset
    }

    /// Smallest valid raw value.
    pub const fn raw_min(&self) -> i128 {
        self.raw_min
    }

    /// Largest valid raw value.
    pub const fn raw_max(&self) -> i128 {
        self.raw_max
    }

    /// Factor 1, offset 0, unsigned: a raw field (counter, checksum, multiplexor).
    pub fn is_raw_unsigned(&self) -> bool {
        !self.signed && self.factor == 1.0 && self.offset == 0.0
    }

    /// The smallest and largest physical value the signal carries.
    pub fn physical_range(&self) -> (f64, f64) {
        let (a, b) = (
            self.physical_from_raw(self.raw_min),
            self.physical_from_raw(self.raw_max),
        );
        (a.min(b), a.max(b))
    }

    /// The payload bits this signal occupies.
    pub fn bits(&self) -> BitSet {
        let mut set = [0u64; MAX_PAYLOAD_LEN / 8];
        for i in 0..u32::from(self.bit_len) {
            // Position of value bit i (0 = LSB) in the assembled window, then
            // in the payload.
            let window_bit = u32::from(self.shift) + i;
            let byte_in_window = window_bit / 8;
            let byte = match self.byte_order {
                ByteOrder::Intel => u32::from(self.first_byte) + byte_in_window,
                ByteOrder::Motorola => {
                    u32::from(self.first_byte) + u32::from(self.n_bytes) - 1 - byte_in_window
                }
            };
            let b = byte * 8 + window_bit % 8;
            set[(b / 64) as usize] |= 1 << (b % 64);
        }
        set
    }

    /// Whether two signals share a payload bit.
    pub fn overlaps(&self, other: &SignalLayout) -> bool {
        let (a, b) = (self.bits(), other.bits());
        a.iter().zip(b.iter()).any(|(x, y)| x & y != 0)
    }

    /// The raw value for `physical`: rounded half to even, saturated to the
    /// valid raw range; NaN gives the raw value nearest physical 0.
    pub fn raw_from_physical(&self, physical: f64) -> i128 {
        let p = if physical.is_nan() { 0.0 } else { physical };
        let raw = ((p - self.offset) / self.factor).round_ties_even();
        // `as` saturates (and the bounds are exact), so the clamp is on integers.
        (raw as i128).clamp(self.raw_min, self.raw_max)
    }

    /// The raw value for a running count `physical`, wrapped into the
    /// valid raw range (`raw_max` is followed by `raw_min`) instead of
    /// saturated; NaN gives `raw_min`.
    pub fn raw_wrapped(&self, physical: f64) -> i128 {
        if physical.is_nan() {
            return self.raw_min;
        }
        let raw = ((physical - self.offset) / self.factor).round_ties_even() as i128;
        let span = self.raw_max - self.raw_min + 1;
        self.raw_min + (raw - self.raw_min).rem_euclid(span)
    }

    /// The physical value of `raw`.
    pub fn physical_from_raw(&self, raw: i128) -> f64 {
        raw as f64 * self.factor + self.offset
    }

    /// The signal's bits in `data`, unsigned, LSB at bit 0. `data` holds the
    /// message (bytes past its end read as 0).
    pub fn read_bits(&self, data: &[u8]) -> u64 {
        let (first, n) = (usize::from(self.first_byte), usize::from(self.n_bytes));
        let byte = |i: usize| u128::from(data.get(first + i).copied().unwrap_or(0));
        let mut window = 0u128;
        for i in 0..n {
            window = match self.byte_order {
                ByteOrder::Intel => window | byte(i) << (8 * i),
                ByteOrder::Motorola => window << 8 | byte(i),
            };
        }
        (window >> self.shift) as u64 & mask(self.bit_len)
    }

    /// Overwrites the signal's bits in `data` with the low bits of `bits`,
    /// leaving every other bit as it was.
    pub fn write_bits(&self, data: &mut [u8], bits: u64) {
        let (first, n) = (usize::from(self.first_byte), usize::from(self.n_bytes));
        let m = u128::from(mask(self.bit_len)) << self.shift;
        let v = u128::from(bits & mask(self.bit_len)) << self.shift;
        for i in 0..n {
            // Byte i of the payload span is byte `k` of the little-endian window.
            let k = match self.byte_order {
                ByteOrder::Intel => i,
                ByteOrder::Motorola => n - 1 - i,
            };
            if let Some(b) = data.get_mut(first + i) {
                let (bm, bv) = ((m >> (8 * k)) as u8, (v >> (8 * k)) as u8);
                *b = (*b & !bm) | bv;
            }
        }
    }

    /// The raw value in `data`, sign-extended if signed (not range-checked).
    pub fn read_raw(&self, data: &[u8]) -> i128 {
        let bits = self.read_bits(data);
        if self.signed {
            let shift = 64 - u32::from(self.bit_len);
            i128::from(((bits << shift) as i64) >> shift)
        } else {
            i128::from(bits)
        }
    }

    /// Writes `raw`, saturated to the valid raw range, into `data`.
    pub fn write_raw(&self, data: &mut [u8], raw: i128) {
        let raw = raw.clamp(self.raw_min, self.raw_max);
        // Two's complement: the low bit_len bits of the value.
        self.write_bits(data, raw as u64);
    }

    /// Encodes `physical` into `data` (saturating).
    pub fn encode(&self, data: &mut [u8], physical: f64) {
        self.write_raw(data, self.raw_from_physical(physical));
    }

    /// The raw value in `data`, or [`RejectKind::OutOfRange`].
    pub fn decode_raw(&self, data: &[u8]) -> Result<i128, RejectKind> {
        let raw = self.read_raw(data);
        if (self.raw_min..=self.raw_max).contains(&raw) {
            Ok(raw)
        } else {
            Err(RejectKind::OutOfRange)
        }
    }

    /// The physical value in `data`, or [`RejectKind::OutOfRange`].
    pub fn decode(&self, data: &[u8]) -> Result<f64, RejectKind> {
        self.decode_raw(data).map(|raw| self.physical_from_raw(raw))
    }
}

/// How far [`settle`] moves an estimated end of the raw range. The estimate is
/// off by well under a step wherever physical values resolve single steps;
/// beyond that (past 2^52 steps) many raw values share one physical value
/// and no end is exact anyway.
const SETTLE_STEPS: usize = 4;

/// Moves `raw`, an estimated end of the valid raw range (`outward` -1 for
/// the lower end, +1 for the upper), to the last raw value `valid` takes,
/// within the type's range and at most [`SETTLE_STEPS`] steps away.
fn settle(mut raw: i128, outward: i128, types: (i128, i128), valid: impl Fn(i128) -> bool) -> i128 {
    let in_type = |r: i128| (types.0..=types.1).contains(&r);
    if !in_type(raw) {
        return raw;
    }
    for _ in 0..SETTLE_STEPS {
        if in_type(raw + outward) && valid(raw + outward) {
            raw += outward;
        } else if !valid(raw) {
            raw -= outward;
        } else {
            break;
        }
    }
    raw
}

/// Rounds `x` to the nearest integer when it is within 1e-6 of one (the DBC's
/// decimal range bounds rarely divide exactly in binary), else applies `dir`.
fn snap(x: f64, dir: fn(f64) -> f64) -> f64 {
    let r = x.round();
    if (x - r).abs() < 1e-6 {
        r
    } else {
        dir(x)
    }
}
