//! The producer's problem-file parser on arbitrary bytes: it must return Ok or a located error,
//! never panic.
//! The body is in cases.rs, shared with the stable corpus replay (tests/fuzz_corpus.rs).
#![no_main]

#[allow(dead_code)]
mod cases;
#[allow(dead_code)]
mod oracle;

libfuzzer_sys::fuzz_target!(|data: &[u8]| cases::problem_parser(data));
