//! The producer's interval operations against an exact rational reference: for arbitrary
//! finite endpoints and points inside (6 little-endian f64), each of + − × ÷ √ x² must
//! enclose the exact result.
//! The body is in cases.rs, shared with the stable corpus replay (tests/fuzz_corpus.rs).
#![no_main]

#[allow(dead_code)]
mod cases;
#[allow(dead_code)]
mod oracle;

libfuzzer_sys::fuzz_target!(|data: &[u8]| cases::interval_ops(data));
