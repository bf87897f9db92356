//! The problem-file parser on arbitrary bytes: it must return Ok or a located error, never
//! panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Err(e) = netlyap::problem::Problem::from_str(text, "fuzz.toml") {
            assert!(e.line >= 1 && e.col >= 1, "error without a position: {e}");
        }
    }
});
