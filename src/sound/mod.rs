//! The producer's own sound arithmetic and prover.

pub mod exact;
pub mod interval;
pub mod prover;
pub mod query;
pub mod storage;
