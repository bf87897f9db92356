//! The one integration-test binary of netlyap. Each module is one topic:
//!
//! - `problem_errors`: bad problem files give a one-line `FILE:LINE:COL` error and exit 2 (issue 2).
//! - `cases`: the committed case-study problem files, their generators and derived set points (issue 2).
//! - `network`: linearisation against finite differences, simulation of case I (issue 2).
//! - `certificates`: every committed certificate is VALID in the independent checker (issue 3).

mod cases;
mod certificates;
mod common;
mod network;
mod problem_errors;
