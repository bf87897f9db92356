//! The checker on arbitrary bytes as the certificate, against the committed mg3 problem: no
//! panic, the output contract, and VALID only when the exact rules of the format hold.
//! The body is in cases.rs, shared with the stable corpus replay (tests/fuzz_corpus.rs).
#![no_main]

#[allow(dead_code)]
mod cases;
#[allow(dead_code)]
mod oracle;

libfuzzer_sys::fuzz_target!(|data: &[u8]| cases::check_bytes(data));
