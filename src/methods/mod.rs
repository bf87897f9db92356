//! Candidate design.

pub mod learn;
pub mod neural;
pub mod quadratic;
pub mod sdp;
