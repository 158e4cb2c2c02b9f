//! CAN frames — classic and CAN FD, 11-bit and 29-bit ids — and their
//! candump text forms.
//!
//! A [`CanFrame`] is a small `Copy` value: a standard (11-bit) or extended
//! (29-bit) id, a kind (classic, or CAN FD with its BRS and ESI bits), a
//! length (0…8 classic; 0…8, 12, 16, 20, 24, 32, 48 or 64 FD) and 64 data
//! bytes, the bytes past the length always zero (so two frames with the same
//! id, kind and payload compare equal). It is what the codec produces and
//! consumes (the node's own messages are classic frames with standard ids);
//! the buses ([`crate::can::bus`], [`crate::can::socket`]) carry every kind
//! to and from the kernel unchanged.
//!
//! Text enters through [`CanFrame::parse_candump`] and [`CandumpLine::parse`]
//! (a `candump -l` log line, `(1436509052.249713) vcan0 123#DEADBEEF`), and
//! leaves through their `Display` impls, or [`CanFrame::candump`] for a
//! stack-only rendering on the real-time path. The syntax is can-utils'
//! (`cansend`, `candump -l`, its `lib.c`):
//!
//! | text | frame |
//! |---|---|
//! | `123#DEADBEEF` | classic, standard id (3 hex digits) |
//! | `1234ABCD#DEADBEEF` | classic, extended id (8 hex digits) |
//! | `123##1DEADBEEF` | CAN FD: `##`, one hex digit of flags (BRS = 1, ESI = 2; FDF = 4 is accepted and implied), the data |
//! | `1234ABCD##0…` | CAN FD, extended id |
//!
//! Parsing never panics; every error names the byte offset where the input
//! went wrong. A remote frame (`123#R`), an error frame (an 8-digit id with
//! can-utils' `CAN_ERR_FLAG`, `2…`) and an FD payload that is not an FD
//! length are typed errors, never a silent truncation or padding.

use std::fmt;
use std::str::FromStr;

/// The largest 11-bit (standard) CAN id.
pub const MAX_STANDARD_ID: u16 = 0x7FF;

/// The largest 29-bit (extended) CAN id.
pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;

/// The most data bytes a classic CAN frame carries.
pub const MAX_DATA_LEN: usize = 8;

/// The most data bytes a CAN FD frame carries.
pub const MAX_FD_DATA_LEN: usize = 64;

/// The payload length of each CAN FD data length code (the index).
pub const FD_LENGTHS: [u8; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// can-utils writes an error frame as an 8-digit id with this bit
/// (`CAN_ERR_FLAG`) set; it is no 29-bit id.
const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// The shortest CAN FD length that holds `len` bytes (the length to pad a
/// payload to), or `None` past 64. `fd_len_for(9) == Some(12)`.
pub const fn fd_len_for(len: usize) -> Option<u8> {
    let mut i = 0;
    while i < FD_LENGTHS.len() {
        if FD_LENGTHS[i] as usize >= len {
            return Some(FD_LENGTHS[i]);
        }
        i += 1;
    }
    None
}

/// Whether `len` bytes is a CAN FD payload length (0…8, 12, 16, 20, 24, 32, 48, 64).
pub const fn is_fd_len(len: usize) -> bool {
    matches!(fd_len_for(len), Some(l) if l as usize == len)
}

/// A CAN identifier: standard (11-bit) or extended (29-bit). The two are
/// different identifiers on the bus even with the same number: `0x100` and
/// extended `0x00000100` are two messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CanId {
    /// An 11-bit id, at most [`MAX_STANDARD_ID`].
    Standard(u16),
    /// A 29-bit id, at most [`MAX_EXTENDED_ID`].
    Extended(u32),
}

impl CanId {
    /// The id's number, without a format flag.
    pub const fn raw(self) -> u32 {
        match self {
            CanId::Standard(id) => id as u32,
            CanId::Extended(id) => id,
        }
    }

    /// Whether this is a 29-bit id.
    pub const fn is_extended(self) -> bool {
        matches!(self, CanId::Extended(_))
    }

    /// The id if it is in range for its format.
    const fn checked(self) -> Result<Self, FrameError> {
        match self {
            CanId::Standard(id) if id > MAX_STANDARD_ID => {
                Err(FrameError::IdOutOfRange { id: id as u32 })
            }
            CanId::Extended(id) if id > MAX_EXTENDED_ID => {
                Err(FrameError::ExtendedIdOutOfRange { id })
            }
            ok => Ok(ok),
        }
    }
}

impl fmt::Display for CanId {
    /// candump's id: 3 hex digits standard, 8 extended.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            CanId::Standard(id) => write!(f, "{id:03X}"),
            CanId::Extended(id) => write!(f, "{id:08X}"),
        }
    }
}

// `flags` bits. BRS and ESI are the kernel's own `canfd_frame.flags` bits
// (CANFD_BRS, CANFD_ESI), so they print as candump's flags digit unchanged.
/// CAN FD: bit rate switch.
const FLAG_BRS: u8 = 0x01;
/// CAN FD: error state indicator of the transmitter.
const FLAG_ESI: u8 = 0x02;
/// A CAN FD frame (the kernel's CANFD_FDF).
const FLAG_FD: u8 = 0x04;
/// A 29-bit id.
const FLAG_EXTENDED: u8 = 0x80;

/// A CAN frame: classic or CAN FD, with an 11-bit or 29-bit id.
///
/// Invariants, kept by every constructor: the id fits its format (11 or 29
/// bits); a classic frame has `len <= 8` and no BRS/ESI; an FD frame's `len`
/// is an FD length ([`is_fd_len`]); the data bytes at and past `len` are
/// zero. So the derived equality and hash are those of the frame on the bus.
///
/// `size_of::<CanFrame>()` is 72 bytes (12 while it was classic-only): a
/// 4-byte id, length and flag bytes, and the 64 data bytes, copied by value
/// like the kernel's own `canfd_frame` (also 72). Asserted at compile time
/// below, so this line stays true.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: u32,
    len: u8,
    flags: u8,
    data: [u8; MAX_FD_DATA_LEN],
}

const _: () = assert!(std::mem::size_of::<CanFrame>() == 72);

/// Why a frame could not be built from an id and data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// A standard id that needs more than 11 bits.
    #[error("CAN id {id:#x} does not fit in 11 bits (max 0x7FF)")]
    IdOutOfRange {
        /// The id given.
        id: u32,
    },
    /// An extended id that needs more than 29 bits.
    #[error("extended CAN id {id:#x} does not fit in 29 bits (max 0x1FFFFFFF)")]
    ExtendedIdOutOfRange {
        /// The id given.
        id: u32,
    },
    /// More than eight data bytes for a classic frame.
    #[error("{len} data bytes; a classic CAN frame carries at most 8")]
    TooLong {
        /// The number of bytes given.
        len: usize,
    },
    /// A CAN FD payload whose length is none of FD's (pad it to
    /// [`fd_len_for`] first).
    #[error("{len} data bytes is no CAN FD length (0..=8, 12, 16, 20, 24, 32, 48, 64)")]
    FdLength {
        /// The number of bytes given.
        len: usize,
    },
}

/// Why a candump text could not be parsed. Every `at` is a byte offset
/// (0-based) into the text handed to the parser: the frame text for
/// [`CanFrame::parse_candump`], the whole line for [`CandumpLine::parse`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CandumpParseError {
    /// No `#` between the id and the data.
    #[error("no '#' separating the CAN id from the data (frame starts at byte {at})")]
    MissingSeparator {
        /// Where the frame text starts.
        at: usize,
    },
    /// A character that should be a hex digit is not one.
    #[error("{found:?} at byte {at} is not a hex digit")]
    NotHex {
        /// Where the character is.
        at: usize,
        /// The character found.
        found: char,
    },
    /// The id has neither 3 digits (standard) nor 8 (extended).
    #[error("CAN id at byte {at} has {digits} hex digits; a standard id has 3, an extended id 8")]
    IdDigits {
        /// Where the id starts.
        at: usize,
        /// How many digits it has.
        digits: usize,
    },
    /// A 3-digit id above 0x7FF, or an 8-digit one above 0x1FFFFFFF.
    #[error(
        "CAN id {id:#X} at byte {at} is out of range \
         (3 digits: 11 bits, max 0x7FF; 8 digits: 29 bits, max 0x1FFFFFFF)"
    )]
    IdOutOfRange {
        /// Where the id starts.
        at: usize,
        /// The id read.
        id: u32,
    },
    /// An 8-digit id with can-utils' error-frame bit (`CAN_ERR_FLAG`,
    /// 0x20000000): an error frame, as `candump -l` logs them.
    #[error("error frame at byte {at} (CAN_ERR_FLAG in the id); only data frames are supported")]
    ErrorFrame {
        /// Where the id starts.
        at: usize,
    },
    /// A remote transmission request (`123#R`).
    #[error("remote frame at byte {at}; only data frames are supported")]
    RemoteFrame {
        /// Where the `R` is.
        at: usize,
    },
    /// `##` (CAN FD) with nothing after it: the flags digit is missing.
    #[error("CAN FD frame without its flags digit at byte {at}")]
    MissingFdFlags {
        /// Where the flags digit should be.
        at: usize,
    },
    /// A CAN FD flags digit with a bit no flag has (0x8).
    #[error("CAN FD flags {flags:X} at byte {at}: only BRS (1), ESI (2) and FDF (4) exist")]
    UnknownFdFlags {
        /// Where the flags digit is.
        at: usize,
        /// Its value.
        flags: u8,
    },
    /// A CAN FD payload whose length is none of FD's.
    #[error(
        "CAN FD data starting at byte {at} has {len} bytes; \
         FD carries 0..=8, 12, 16, 20, 24, 32, 48 or 64"
    )]
    FdLength {
        /// Where the data starts.
        at: usize,
        /// How many bytes it has.
        len: usize,
    },
    /// A data byte with only one hex digit.
    #[error("data byte at byte {at} has a single hex digit")]
    HalfByte {
        /// Where the lone digit is.
        at: usize,
    },
    /// More data bytes than the frame carries (9 classic, 65 FD).
    #[error("more data bytes than the frame carries (8 classic, 64 FD); the extra one starts at byte {at}")]
    TooManyBytes {
        /// Where the first extra byte starts.
        at: usize,
    },
    /// A log line that does not start with `(`.
    #[error("log line does not start with a '(' timestamp (byte {at})")]
    MissingTimestamp {
        /// Where the `(` was expected.
        at: usize,
    },
    /// A timestamp that is not `seconds.microseconds` with six fraction digits.
    #[error("bad timestamp at byte {at}: expected (seconds.microseconds) with 6 fraction digits")]
    BadTimestamp {
        /// Where the timestamp went wrong.
        at: usize,
    },
    /// A log line without an interface name between timestamp and frame.
    #[error("missing interface name at byte {at}")]
    MissingInterface {
        /// Where the name was expected.
        at: usize,
    },
    /// Something after a complete frame.
    #[error("unexpected {found:?} at byte {at} after the frame")]
    TrailingInput {
        /// Where it is.
        at: usize,
        /// The first unexpected character.
        found: char,
    },
}

impl CanFrame {
    /// A classic frame with a standard `id` (11 bits) and `data` (at most 8 bytes).
    pub fn new(id: u16, data: &[u8]) -> Result<Self, FrameError> {
        Self::new_classic(CanId::Standard(id), data)
    }

    /// A classic frame with an extended `id` (29 bits) and `data` (at most 8 bytes).
    pub fn new_extended(id: u32, data: &[u8]) -> Result<Self, FrameError> {
        Self::new_classic(CanId::Extended(id), data)
    }

    /// A classic frame with either kind of id and `data` (at most 8 bytes).
    pub fn new_classic(id: CanId, data: &[u8]) -> Result<Self, FrameError> {
        let id = id.checked()?;
        if data.len() > MAX_DATA_LEN {
            return Err(FrameError::TooLong { len: data.len() });
        }
        Ok(Self::filled(id, data, 0))
    }

    /// A CAN FD frame with `data` of an FD length (0…8, 12, 16, 20, 24, 32,
    /// 48 or 64 bytes; [`fd_len_for`] gives the length to pad to), sent with
    /// the bit rate switch when `brs`.
    pub fn new_fd(id: CanId, data: &[u8], brs: bool) -> Result<Self, FrameError> {
        let id = id.checked()?;
        if !is_fd_len(data.len()) {
            return Err(FrameError::FdLength { len: data.len() });
        }
        let brs = if brs { FLAG_BRS } else { 0 };
        Ok(Self::filled(id, data, FLAG_FD | brs))
    }

    /// This frame with the FD error state indicator set or cleared (what a
    /// received frame reports of its transmitter). A classic frame has no
    /// ESI bit and is returned unchanged.
    pub const fn with_esi(mut self, esi: bool) -> Self {
        if self.flags & FLAG_FD != 0 {
            self.flags = if esi {
                self.flags | FLAG_ESI
            } else {
                self.flags & !FLAG_ESI
            };
        }
        self
    }

    /// A frame of a checked id and a payload whose length the caller checked
    /// for the kind in `flags`.
    fn filled(id: CanId, data: &[u8], flags: u8) -> Self {
        let mut bytes = [0u8; MAX_FD_DATA_LEN];
        let len = data.len().min(MAX_FD_DATA_LEN);
        bytes[..len].copy_from_slice(&data[..len]);
        let ext = if id.is_extended() { FLAG_EXTENDED } else { 0 };
        Self {
            id: id.raw(),
            len: len as u8,
            flags: flags | ext,
            data: bytes,
        }
    }

    /// A frame of a compiled message (its id and length checked when the map
    /// was compiled): FD when `fd`, else classic; total, never failing in the
    /// loop — an id out of range is masked, a payload too long cut.
    pub(crate) fn from_compiled(id: CanId, data: &[u8], fd: bool) -> Self {
        let id = match id {
            CanId::Standard(v) => CanId::Standard(v & MAX_STANDARD_ID),
            CanId::Extended(v) => CanId::Extended(v & MAX_EXTENDED_ID),
        };
        if fd {
            Self::filled(id, data, FLAG_FD | FLAG_BRS)
        } else {
            Self::filled(id, &data[..data.len().min(MAX_DATA_LEN)], 0)
        }
    }

    /// A classic standard-id frame from an id, a length and a full 8-byte
    /// buffer; bytes at and past `len` are cleared to keep the invariant.
    pub fn from_parts(id: u16, len: u8, data: [u8; MAX_DATA_LEN]) -> Result<Self, FrameError> {
        if id > MAX_STANDARD_ID {
            return Err(FrameError::IdOutOfRange { id: u32::from(id) });
        }
        if usize::from(len) > MAX_DATA_LEN {
            return Err(FrameError::TooLong {
                len: usize::from(len),
            });
        }
        Ok(Self::from_checked_parts(id, len, data))
    }

    /// A classic standard-id frame from parts the caller has already checked
    /// (a compiled message layout); masks and clamps rather than fail, to stay total.
    pub(crate) fn from_checked_parts(id: u16, len: u8, data: [u8; MAX_DATA_LEN]) -> Self {
        let len = len.min(MAX_DATA_LEN as u8);
        let mut bytes = [0u8; MAX_FD_DATA_LEN];
        bytes[..usize::from(len)].copy_from_slice(&data[..usize::from(len)]);
        Self {
            id: u32::from(id & MAX_STANDARD_ID),
            len,
            flags: 0,
            data: bytes,
        }
    }

    /// The id's number (11 or 29 bits; [`CanFrame::is_extended`] says which).
    /// Compare a frame with a message by [`CanFrame::can_id`] or
    /// [`CanFrame::standard_id`]: extended `0x100` is not standard `0x100`.
    pub const fn id(&self) -> u32 {
        self.id
    }

    /// The id with its format.
    pub const fn can_id(&self) -> CanId {
        if self.is_extended() {
            CanId::Extended(self.id)
        } else {
            CanId::Standard(self.id as u16)
        }
    }

    /// The 11-bit id, or `None` for an extended one.
    pub const fn standard_id(&self) -> Option<u16> {
        if self.is_extended() {
            None
        } else {
            Some(self.id as u16)
        }
    }

    /// Whether the id is a 29-bit one.
    pub const fn is_extended(&self) -> bool {
        self.flags & FLAG_EXTENDED != 0
    }

    /// Whether this is a CAN FD frame.
    pub const fn is_fd(&self) -> bool {
        self.flags & FLAG_FD != 0
    }

    /// CAN FD bit rate switch (always false for a classic frame).
    pub const fn is_brs(&self) -> bool {
        self.flags & FLAG_BRS != 0
    }

    /// CAN FD error state indicator (always false for a classic frame).
    pub const fn is_esi(&self) -> bool {
        self.flags & FLAG_ESI != 0
    }

    /// The data length code: the number of data bytes for a classic frame
    /// (0…8), the FD code (0…15, e.g. 9 for 12 bytes) for an FD frame. For a
    /// byte count use [`CanFrame::data_len`].
    pub const fn dlc(&self) -> u8 {
        let mut code = 0;
        while code < FD_LENGTHS.len() {
            if FD_LENGTHS[code] >= self.len {
                return code as u8;
            }
            code += 1;
        }
        0
    }

    /// The number of data bytes (0…8 classic, up to 64 FD).
    pub const fn data_len(&self) -> u8 {
        self.len
    }

    /// The data bytes, `data_len()` of them.
    pub fn data(&self) -> &[u8] {
        // `len <= 64` is an invariant; `get` keeps this panic-free regardless.
        self.data.get(..usize::from(self.len)).unwrap_or(&[])
    }

    /// The first eight data bytes, zero past `data_len()`: a classic frame's
    /// whole payload, the view the classic codec reads.
    pub const fn padded_data(&self) -> &[u8; MAX_DATA_LEN] {
        match self.data.first_chunk::<MAX_DATA_LEN>() {
            Some(head) => head,
            // 64 >= 8: never taken.
            None => &[0; MAX_DATA_LEN],
        }
    }

    /// All 64 data bytes, zero past `data_len()`.
    pub const fn padded_data_fd(&self) -> &[u8; MAX_FD_DATA_LEN] {
        &self.data
    }

    /// Parses candump / cansend frame text: `123#DEADBEEF`, `123#` (no data),
    /// `123#DE.AD.BE.EF` (cansend's optional dots between bytes),
    /// `1234ABCD#…` (extended id), `123##1…` (CAN FD, flags digit then
    /// data). Hex digits may be upper or lower case.
    pub fn parse_candump(text: &str) -> Result<Self, CandumpParseError> {
        parse_frame(text, 0)
    }

    /// The candump text (`123#DEADBEEF`, `1234ABCD##1…`, upper-case hex) in
    /// a stack buffer, for logging on the real-time path without allocation.
    pub fn candump(&self) -> CandumpText {
        let mut out = CandumpText {
            bytes: [0; CandumpText::CAPACITY],
            len: 0,
        };
        let digits = if self.is_extended() { 8 } else { 3 };
        for shift in (0..digits).rev() {
            out.push_hex_digit((self.id >> (4 * shift)) as u8);
        }
        out.push(b'#');
        if self.is_fd() {
            out.push(b'#');
            out.push_hex_digit(self.fd_flags_digit());
        }
        for &b in self.data() {
            out.push_hex_digit(b >> 4);
            out.push_hex_digit(b);
        }
        out
    }

    /// candump's FD flags digit: BRS and ESI; FDF is what `##` already says.
    const fn fd_flags_digit(&self) -> u8 {
        self.flags & (FLAG_BRS | FLAG_ESI)
    }
}

impl fmt::Display for CanFrame {
    /// candump text, `123#DEADBEEF`, `1234ABCD#…`, `123##1…`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}#", self.can_id())?;
        if self.is_fd() {
            write!(f, "#{:X}", self.fd_flags_digit())?;
        }
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "CanFrame({self})")
    }
}

impl FromStr for CanFrame {
    type Err = CandumpParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::parse_candump(s)
    }
}

/// candump text of one frame held on the stack: at most an 8-digit id,
/// `##`, the flags digit and 64 bytes in hex (139 bytes).
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct CandumpText {
    bytes: [u8; CandumpText::CAPACITY],
    len: u8,
}

impl CandumpText {
    const CAPACITY: usize = 8 + 2 + 1 + 2 * MAX_FD_DATA_LEN;

    fn push(&mut self, b: u8) {
        if let Some(slot) = self.bytes.get_mut(usize::from(self.len)) {
            *slot = b;
            self.len += 1;
        }
    }

    fn push_hex_digit(&mut self, nibble: u8) {
        const DIGITS: &[u8; 16] = b"0123456789ABCDEF";
        self.push(DIGITS[usize::from(nibble & 0xF)]);
    }

    /// The text.
    pub fn as_str(&self) -> &str {
        // Only ASCII hex digits and '#' are ever pushed.
        std::str::from_utf8(self.bytes.get(..usize::from(self.len)).unwrap_or(&[])).unwrap_or("")
    }
}

impl fmt::Display for CandumpText {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl fmt::Debug for CandumpText {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
}

/// One `candump -l` log line: `(1436509052.249713) vcan0 123#DEADBEEF`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CandumpLine<'a> {
    /// Reception time since the Unix epoch, µs (candump logs microseconds).
    pub timestamp_us: u64,
    /// The interface name, e.g. `vcan0`.
    pub interface: &'a str,
    /// The frame.
    pub frame: CanFrame,
}

impl<'a> CandumpLine<'a> {
    /// Parses one log line; a trailing newline or other whitespace is allowed.
    pub fn parse(line: &'a str) -> Result<Self, CandumpParseError> {
        let bytes = line.as_bytes();
        if bytes.first() != Some(&b'(') {
            return Err(CandumpParseError::MissingTimestamp { at: 0 });
        }
        let close = bytes
            .iter()
            .position(|&b| b == b')')
            .ok_or(CandumpParseError::BadTimestamp { at: 1 })?;
        let timestamp_us = parse_timestamp(bytes.get(1..close).unwrap_or(&[]), 1)?;

        // One or more spaces, the interface name, one or more spaces, the frame.
        let mut pos = close + 1;
        let spaces = count_while(bytes, pos, |b| b == b' ' || b == b'\t');
        if spaces == 0 {
            return Err(CandumpParseError::MissingInterface { at: pos });
        }
        pos += spaces;
        let name_len = count_while(bytes, pos, |b| !b.is_ascii_whitespace());
        let after_name = pos + name_len;
        let gap = count_while(bytes, after_name, |b| b == b' ' || b == b'\t');
        if name_len == 0 || gap == 0 {
            return Err(CandumpParseError::MissingInterface { at: pos });
        }
        // `pos` and `after_name` border ASCII bytes, so these are char boundaries.
        let interface = line.get(pos..after_name).unwrap_or("");
        let frame_start = after_name + gap;
        let frame_len = count_while(bytes, frame_start, |b| !b.is_ascii_whitespace());
        let frame_end = frame_start + frame_len;
        let frame = parse_frame(line.get(frame_start..frame_end).unwrap_or(""), frame_start)?;
        let rest = count_while(bytes, frame_end, |b| b.is_ascii_whitespace());
        if frame_end + rest != bytes.len() {
            let at = frame_end + rest;
            return Err(CandumpParseError::TrailingInput {
                at,
                found: char_at(line, at),
            });
        }
        Ok(Self {
            timestamp_us,
            interface,
            frame,
        })
    }
}

impl fmt::Display for CandumpLine<'_> {
    /// `(1436509052.249713) vcan0 123#DEADBEEF`, without a newline.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "({}.{:06}) {} {}",
            self.timestamp_us / 1_000_000,
            self.timestamp_us % 1_000_000,
            self.interface,
            self.frame
        )
    }
}

/// `seconds.micros` (digits only, exactly six after the dot) → µs.
fn parse_timestamp(text: &[u8], base: usize) -> Result<u64, CandumpParseError> {
    let dot = text
        .iter()
        .position(|&b| b == b'.')
        .ok_or(CandumpParseError::BadTimestamp { at: base })?;
    let (secs, micros) = (
        text.get(..dot).unwrap_or(&[]),
        text.get(dot + 1..).unwrap_or(&[]),
    );
    if secs.is_empty() {
        return Err(CandumpParseError::BadTimestamp { at: base });
    }
    if micros.len() != 6 {
        return Err(CandumpParseError::BadTimestamp { at: base + dot + 1 });
    }
    let mut value: u64 = 0;
    for (i, &b) in secs.iter().chain(micros).enumerate() {
        let at = if i < secs.len() {
            base + i
        } else {
            base + i + 1
        };
        if !b.is_ascii_digit() {
            return Err(CandumpParseError::BadTimestamp { at });
        }
        value = value
            .checked_mul(10)
            .and_then(|v| v.checked_add(u64::from(b - b'0')))
            .ok_or(CandumpParseError::BadTimestamp { at: base })?;
    }
    Ok(value)
}

/// Parses frame text; `base` is added to every reported offset.
fn parse_frame(text: &str, base: usize) -> Result<CanFrame, CandumpParseError> {
    let bytes = text.as_bytes();
    let id_len = count_while(bytes, 0, |b| b.is_ascii_hexdigit());
    match bytes.get(id_len) {
        Some(b'#') => {}
        Some(_) => {
            return Err(CandumpParseError::NotHex {
                at: base + id_len,
                found: char_at(text, id_len),
            })
        }
        None => return Err(CandumpParseError::MissingSeparator { at: base }),
    }
    // 3 or 8 digits were just counted, so the fold fits in a u32.
    let raw = || {
        bytes
            .iter()
            .take(id_len)
            .fold(0u32, |acc, &b| (acc << 4) | u32::from(hex_value(b)))
    };
    let id = match id_len {
        3 => {
            let id = raw();
            if id > u32::from(MAX_STANDARD_ID) {
                return Err(CandumpParseError::IdOutOfRange { at: base, id });
            }
            CanId::Standard(id as u16)
        }
        8 => {
            let id = raw();
            // can-utils reads an 8-digit id with this bit as an error frame.
            if id & CAN_ERR_FLAG != 0 {
                return Err(CandumpParseError::ErrorFrame { at: base });
            }
            if id > MAX_EXTENDED_ID {
                return Err(CandumpParseError::IdOutOfRange { at: base, id });
            }
            CanId::Extended(id)
        }
        digits => return Err(CandumpParseError::IdDigits { at: base, digits }),
    };

    let mut pos = id_len + 1;
    let mut flags = 0u8;
    match bytes.get(pos) {
        Some(b'#') => {
            pos += 1;
            if pos == bytes.len() {
                return Err(CandumpParseError::MissingFdFlags { at: base + pos });
            }
            let digit = digit_at(text, pos, base)?;
            if digit & !(FLAG_BRS | FLAG_ESI | FLAG_FD) != 0 {
                return Err(CandumpParseError::UnknownFdFlags {
                    at: base + pos,
                    flags: digit,
                });
            }
            // FDF (4) in the digit repeats what `##` says: newer kernels set
            // it on every FD frame and some tools print it.
            flags = FLAG_FD | (digit & (FLAG_BRS | FLAG_ESI));
            pos += 1;
        }
        Some(b'R' | b'r') => return Err(CandumpParseError::RemoteFrame { at: base + pos }),
        _ => {}
    }
    let fd = flags & FLAG_FD != 0;
    let max = if fd { MAX_FD_DATA_LEN } else { MAX_DATA_LEN };
    let data_start = pos;
    let mut data = [0u8; MAX_FD_DATA_LEN];
    let mut len = 0usize;
    while pos < bytes.len() {
        // cansend allows a dot between two bytes, never mid-byte or leading.
        if len > 0 && bytes.get(pos) == Some(&b'.') {
            pos += 1;
            if pos == bytes.len() {
                return Err(CandumpParseError::TrailingInput {
                    at: base + pos - 1,
                    found: '.',
                });
            }
        }
        let hi = digit_at(text, pos, base)?;
        let lo = match bytes.get(pos + 1) {
            None => return Err(CandumpParseError::HalfByte { at: base + pos }),
            Some(b'.') => return Err(CandumpParseError::HalfByte { at: base + pos }),
            Some(_) => digit_at(text, pos + 1, base)?,
        };
        let Some(slot) = data.get_mut(len).filter(|_| len < max) else {
            return Err(CandumpParseError::TooManyBytes { at: base + pos });
        };
        *slot = (hi << 4) | lo;
        len += 1;
        pos += 2;
    }
    // cansend pads an FD payload up to the next FD length; a log never
    // holds one that needs it, so a text that does is refused, not changed.
    if fd && !is_fd_len(len) {
        return Err(CandumpParseError::FdLength {
            at: base + data_start,
            len,
        });
    }
    let ext = if id.is_extended() { FLAG_EXTENDED } else { 0 };
    Ok(CanFrame {
        id: id.raw(),
        len: len as u8,
        flags: flags | ext,
        data,
    })
}

/// The hex digit at byte `pos` of `text`, or a `NotHex` error naming it.
fn digit_at(text: &str, pos: usize, base: usize) -> Result<u8, CandumpParseError> {
    match text.as_bytes().get(pos) {
        Some(&b) if b.is_ascii_hexdigit() => Ok(hex_value(b)),
        _ => Err(CandumpParseError::NotHex {
            at: base + pos,
            found: char_at(text, pos),
        }),
    }
}

fn hex_value(b: u8) -> u8 {
    match b {
        b'0'..=b'9' => b - b'0',
        b'a'..=b'f' => b - b'a' + 10,
        b'A'..=b'F' => b - b'A' + 10,
        _ => 0,
    }
}

fn count_while(bytes: &[u8], from: usize, pred: impl Fn(u8) -> bool) -> usize {
    bytes
        .get(from..)
        .map_or(0, |rest| rest.iter().take_while(|&&b| pred(b)).count())
}

/// The character starting at byte `at` (U+FFFD if `at` is not a char boundary
/// or past the end), for error messages.
fn char_at(text: &str, at: usize) -> char {
    text.get(at..)
        .and_then(|s| s.chars().next())
        .unwrap_or(char::REPLACEMENT_CHARACTER)
}
