//! `netlyap bench`: certify built-in cases with each method in each mode, replay every
//! certificate with the independent checker, and write a Markdown table of what was
//! measured (wall times on this machine).

use std::path::Path;

use crate::certify::measure::volume_fraction;
use crate::certify::output::self_check;
use crate::certify::{Certified, CertifyOptions, Mode};
use crate::methods::MethodArgs;
use crate::model::cases;
use crate::model::problem::Problem;
use crate::tools::cli::{emit, sig, CliError};

/// What one bench run measured: the result, total and checker seconds, certificate bytes,
/// the region's volume fraction.
type BenchOk = (Certified, f64, f64, usize, f64);

/// One row of `netlyap bench`.
struct BenchRow {
    case: String,
    mode: &'static str,
    method: String,
    outcome: Result<BenchOk, String>,
}

/// `netlyap bench --cases … --modes … --methods …`.
pub fn bench(
    case_names: &[String],
    modes: &[String],
    methods: &[String],
    output: Option<&Path>,
) -> Result<(), CliError> {
    let mut rows = Vec::new();
    for case in case_names {
        let text = cases::builtin(case)
            .ok_or_else(|| CliError::input(format!("unknown case `{case}`")))?;
        let p = Problem::from_str(&text, case)?;
        for m in modes {
            let mode =
                Mode::parse(m).ok_or_else(|| CliError::input(format!("unknown mode `{m}`")))?;
            for name in methods {
                let method = crate::methods::by_name(name, &MethodArgs::default(), p.n_outputs())
                    .ok_or_else(|| CliError::input(format!("unknown method `{name}`")))?;
                eprintln!("bench: {case} {m} {name} ...");
                let opts = CertifyOptions {
                    mode,
                    progress: true,
                    ..Default::default()
                };
                let t0 = std::time::Instant::now();
                let outcome = crate::certify::run(&p, &*method, &opts).and_then(|c| {
                    let total = t0.elapsed().as_secs_f64();
                    let tc = self_check(case, text.as_bytes(), &c.cert)
                        .map_err(|e| format!("checker: {e}"))?;
                    let bytes = c.cert.to_json().len();
                    let vol = volume_fraction(&p, &c.cert, 200_000)?;
                    Ok((c, total, tc, bytes, vol))
                });
                rows.push(BenchRow {
                    case: case.clone(),
                    mode: mode.name(),
                    method: name.clone(),
                    outcome,
                });
            }
        }
    }
    let mut s = String::from(
        "| case | mode | method | scale s | c | ε | inner ball | volume | leaves (c2/c3/c4/c6) | ADMM it. | synthesis s | proofs s | total s | checker s | certificate |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in &rows {
        match &r.outcome {
            Ok((c, total, tc, bytes, vol)) => {
                let rep = &c.report;
                let admm = rep
                    .design
                    .get("admm_iterations")
                    .map_or("–".to_string(), |v| v.to_string());
                s += &format!(
                    "| {} | {} | {} | {:.4} | {} | {:.2e} | {} | {} | {}/{}/{}/{} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {} kB |\n",
                    r.case,
                    r.mode,
                    r.method,
                    rep.scale,
                    sig(rep.level),
                    rep.epsilon,
                    sig(rep.inner_ball),
                    sig(*vol),
                    rep.leaves.0,
                    rep.leaves.1,
                    rep.leaves.2,
                    rep.leaves.3,
                    admm,
                    rep.t_synth,
                    rep.t_prove,
                    total,
                    tc,
                    bytes / 1000
                )
            }
            Err(e) => {
                s += &format!(
                    "| {} | {} | {} | not proved: {} ||||||||||||\n",
                    r.case,
                    r.mode,
                    r.method,
                    e.replace('|', "/")
                )
            }
        }
    }
    emit(output, &s)
}
