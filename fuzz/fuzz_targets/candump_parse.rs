//! The candump text parsers: `CanFrame::parse_candump` (`123#DEADBEEF`) and
//! `CandumpLine::parse` (`(1436509052.249713) vcan0 123#DEADBEEF`), the line
//! parser behind `node::record::read_candump_log`.
//!
//! The input is taken whole and line by line. Invariants: nothing panics;
//! every error's byte offset lies within the text; whatever parses prints
//! back to text that parses to the same value.
#![no_main]

use driveline_hil::can::{CanFrame, CandumpLine, CandumpParseError};
use libfuzzer_sys::fuzz_target;

fn offset(e: &CandumpParseError) -> usize {
    use CandumpParseError::*;
    match *e {
        MissingSeparator { at }
        | NotHex { at, .. }
        | IdDigits { at, .. }
        | IdOutOfRange { at, .. }
        | ErrorFrame { at }
        | RemoteFrame { at }
        | MissingFdFlags { at }
        | UnknownFdFlags { at, .. }
        | FdLength { at, .. }
        | HalfByte { at }
        | TooManyBytes { at }
        | MissingTimestamp { at }
        | BadTimestamp { at }
        | MissingInterface { at }
        | TrailingInput { at, .. } => at,
    }
}

fn check(text: &str) {
    match CanFrame::parse_candump(text) {
        Ok(frame) => {
            let printed = frame.to_string();
            assert_eq!(CanFrame::parse_candump(&printed), Ok(frame), "{text:?}");
            assert_eq!(frame.candump().as_str(), printed);
        }
        Err(e) => {
            assert!(offset(&e) <= text.len(), "{e:?} past the end of {text:?}");
            let _ = e.to_string();
        }
    }
    match CandumpLine::parse(text) {
        Ok(line) => {
            let printed = line.to_string();
            assert_eq!(CandumpLine::parse(&printed), Ok(line), "{text:?}");
        }
        Err(e) => {
            assert!(offset(&e) <= text.len(), "{e:?} past the end of {text:?}");
            let _ = e.to_string();
        }
    }
}

fuzz_target!(|input: &[u8]| {
    let text = String::from_utf8_lossy(input);
    check(&text);
    for line in text.lines() {
        check(line);
    }
});
