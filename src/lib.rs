//! netlyap: compositional, certified stability of networks of nonlinear subsystems.
//!
//! **Trust boundary.** Nothing in this crate is trusted. Learning, ADMM, the float SDP and
//! even the verifier here are producers of certificates; the independent crate
//! `netlyap-check` (in `checker/`, sharing no code with this one) replays every certificate
//! against the problem file and is the only judge. If anything here is wrong, certification
//! fails; it must never produce a certificate the checker accepts for a false claim.
//!
//! Layout: [`problem`] reads problem files into expressions ([`expr`], [`parse`]);
//! [`network`] assembles the closed loop; [`interval`] and [`exact`] are the sound
//! arithmetic; [`query`] and [`prover`] are the interval branch and bound; [`certify`]
//! drives the pipeline and writes [`certificate`]s;
//! [`learn`] and [`neural`] are the paper's DNL/DNCL learning around the same verifier.

// Index loops over matrices and boxes are the clearest form for this numeric code.
#![allow(clippy::needless_range_loop)]

pub mod cases;
pub mod certificate;
pub mod certify;
pub mod cli;
pub mod exact;
pub mod expr;
pub mod interval;
pub mod learn;
pub mod matpower;
pub mod network;
pub mod neural;
pub mod parse;
pub mod plot;
pub mod problem;
pub mod prover;
pub mod query;
pub mod sdp;
pub mod simulate;
pub mod storage;
pub mod synth;
