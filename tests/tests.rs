//! The one integration-test binary of netlyap. Each module is one topic:
//!
//! - `problem_errors`: bad problem files give a one-line `FILE:LINE:COL` error and exit 2 (issue 2).
//! - `cli`: progress lines in a log, `--time-limit`, simulate's partial CSV, linearize's verdict, the
//!   zero-coupling warning (issue 13).
//! - `cases`: the committed case-study problem files, their generators and derived set points (issue 2).
//! - `network`: linearisation against finite differences, simulation of case I (issue 2).
//! - `certificates`: every committed certificate is VALID in the independent checker (issue 3).
//! - `prover`: the branch-and-bound prover on queries with known answers (issue 3).
//! - `mutation`: single-field mutations of every committed certificate (issue 5).
//! - `adversarial`: certificates replayed against changed problems (issue 5).
//! - `agreement`: the producer's leaves pass the checker as they are, on random networks with
//!   self-reading coupling terms (issue 12); the producer's rounded LMI elimination agrees
//!   with the oracle's (issue 10).
//! - `malformed`: bad problem files and bad certificates, messages and exit codes (issue 5).
//! - `fuzz_corpus`: replays the committed fuzz corpus on stable (issue 5).
//! - `neural`: the DNL/DNCL pipeline end to end on case I, small budget (issue 4).
//! - `regions`: points sampled in every committed certified region converge (issue 11).
//! - `report`: every region drawn in docs/results/ is a committed VALID certificate; the
//!   command end to end on a small budget (issue 9).
//! - `tutorial`: docs/tutorial.md's commands print what the page says (issue 13).

mod adversarial;
mod agreement;
mod cases;
mod certificates;
mod cli;
mod common;
mod fuzz_corpus;
mod malformed;
mod mutation;
mod network;
mod neural;
/// The independent exact reading of the certificate rules shared with the fuzz targets
/// (fuzz/fuzz_targets/oracle.rs), used by `mutation` and `fuzz_corpus`.
#[path = "../fuzz/fuzz_targets/oracle.rs"]
mod oracle;
mod problem_errors;
mod prover;
mod regions;
mod report;
mod tutorial;
