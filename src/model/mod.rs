//! The model: problem files, expressions, built-in cases, MATPOWER import, network assembly.

pub mod cases;
pub mod expr;
pub mod generate;
pub mod matpower;
pub mod network;
pub mod parse;
pub mod problem;
