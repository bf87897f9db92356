//! `netlyap-check PROBLEM CERT`: prints the claim and `VALID` (exit 0), or
//! `INVALID: <where>: <what>` (exit 1), or one malformed-input line on stderr (exit 2).
#![forbid(unsafe_code)]

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<PathBuf> = std::env::args_os().skip(1).map(PathBuf::from).collect();
    let [problem, cert] = args.as_slice() else {
        eprintln!("usage: netlyap-check PROBLEM CERT");
        return ExitCode::from(2);
    };
    // Defence in depth: a panic is a checker bug and must never look like a verdict.
    let outcome = std::panic::catch_unwind(|| netlyap_check::run(problem, cert));
    match outcome {
        Ok(o) => {
            let _ = std::io::stdout().write_all(o.stdout().as_bytes());
            let _ = std::io::stderr().write_all(o.stderr().as_bytes());
            ExitCode::from(o.exit_code())
        }
        Err(_) => {
            eprintln!("netlyap-check: internal error (a bug in the checker); no verdict");
            ExitCode::from(2)
        }
    }
}
