//! The tools around the pipeline: the command line, benchmarks, simulation, figures.

pub mod basin;
pub mod bench;
pub mod cli;
pub mod plot;
pub mod region;
pub mod report;
pub mod simulate;
