//! The replay log reader, `node::record::parse_command_log`, on arbitrary
//! text (seeded with a real `commands.log`).
//!
//! Invariants: it never panics; an error names the file; a log it accepts
//! keeps the promises of `CommandLog`: command frame indices non-decreasing,
//! quiet frames strictly ascending, every command before the trailer's frame
//! count, and a header a replay can run (steps per frame and frame period > 0).
#![no_main]

use std::path::Path;

use driveline_hil::node::record::parse_command_log;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    let text = String::from_utf8_lossy(input);
    let path = Path::new("fuzz/commands.log");
    match parse_command_log(&text, path) {
        Ok(log) => {
            assert!(log.header.steps_per_frame > 0);
            assert!(log.header.frame_period_s > 0.0);
            assert!(log.commands.windows(2).all(|w| w[0].0 <= w[1].0), "{log:?}");
            assert!(log.quiet.windows(2).all(|w| w[0] < w[1]), "{log:?}");
            if let (Some(total), Some(&(last, _))) = (log.frames, log.commands.last()) {
                assert!(last < total, "{log:?}");
            }
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.starts_with("fuzz/commands.log"), "{msg}");
        }
    }
});
