//! Structure-aware: a committed certificate under a fuzzer-chosen sequence of mutations
//! (replace a number, delete an array entry, duplicate a tree entry, change a method, swap
//! entries, change a split variable). The checker must never panic and never say VALID when
//! the independent exact reading (oracle.rs) says the result must be rejected.
//! The body is in cases.rs, shared with the stable corpus replay (tests/fuzz_corpus.rs).
#![no_main]

#[allow(dead_code)]
mod cases;
#[allow(dead_code)]
mod oracle;

libfuzzer_sys::fuzz_target!(|data: &[u8]| cases::check_mutate(data));
