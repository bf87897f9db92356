//! Tools around the pipeline.

pub mod cli;
pub mod plot;
pub mod simulate;
