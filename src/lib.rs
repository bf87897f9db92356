//! netlyap: compositional, certified stability of networks of nonlinear subsystems.
//!
//! **Trust boundary.** Nothing in this crate is trusted. Learning, ADMM, the float SDP and
//! even the verifier here are producers of certificates; the independent crate
//! `netlyap-check` (in `checker/`, sharing no code with this one) replays every certificate
//! against the problem file and is the only judge. If anything here is wrong, certification
//! fails; it must never produce a certificate the checker accepts for a false claim.
//!
//! Layout: [`model`] (what a problem is), [`sound`] (the producer's own sound arithmetic and
//! prover), [`methods`] (candidate design), [`certify`] (the pipeline), [`dist`] (the
//! per-node stages over MPI ranks) and [`tools`]. The last four need the default feature
//! `pipeline`; without it the crate is [`model`] and [`sound`] (what the fuzz targets link).

// Index loops over matrices and boxes are the clearest form for this numeric code.
#![allow(clippy::needless_range_loop)]

#[cfg(feature = "pipeline")]
pub mod certify;
#[cfg(feature = "pipeline")]
pub mod dist;
#[cfg(feature = "pipeline")]
pub mod methods;
pub mod model;
pub mod sound;
#[cfg(feature = "pipeline")]
pub mod tools;
