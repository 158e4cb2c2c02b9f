//! The config loader, `config::load_str`, on arbitrary TOML text (seeded with
//! the files of `hil-configs/`).
//!
//! Lines `#set NAME=VALUE` (TOML comments) are also applied as `--set`
//! overrides, so overrides are fuzzed together with the document.
//!
//! Invariants: it never panics; every error names the file, except an
//! override's, which names the override; a config it accepts has a frame
//! period that is a whole number of solver steps.
#![no_main]

use std::path::Path;

use driveline_hil::config::{load_str, ConfigError, Override};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    let text = String::from_utf8_lossy(input);
    let overrides: Vec<Override> = text
        .lines()
        .filter_map(|l| l.strip_prefix("#set "))
        .filter_map(|o| o.parse().ok())
        .collect();
    let name = Path::new("fuzz.toml");
    match load_str(&text, name, &overrides) {
        Ok(cfg) => {
            assert_eq!(cfg.source, name);
            assert!(cfg.node.steps_per_frame >= 1, "{:?}", cfg.node);
        }
        Err(ConfigError::Override { name, reason }) => {
            assert!(overrides.iter().any(|o| o.name == name), "{name}: {reason}");
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.starts_with("fuzz.toml: "), "{msg}");
        }
    }
});
