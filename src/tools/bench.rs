//! `netlyap bench`: certify built-in cases with each method in each mode, replay every
//! certificate with the independent checker, and write a Markdown table of what was
//! measured (wall times on this machine).

use std::path::Path;

use crate::certify::measure::domain_share;
use crate::certify::output::self_check;
use crate::certify::{Certified, CertifyOptions, Mode};
use crate::methods::MethodArgs;
use crate::model::cases;
use crate::model::network::Gains;
use crate::model::problem::Problem;
use crate::tools::basin::{basin, BasinOptions, RegionF64};
use crate::tools::cli::{deadline_after, emit, sig, CliError};

/// What one bench run measured: the result, total and checker seconds, certificate bytes,
/// the region's share of the domain, and the share of the domain that converges in
/// simulation (its basin estimate; NaN without `--basin`).
type BenchOk = (Certified, f64, f64, usize, f64, f64);

/// One row of `netlyap bench`.
struct BenchRow {
    case: String,
    mode: &'static str,
    method: String,
    outcome: Result<BenchOk, String>,
    /// Wall seconds of the run, proved or not.
    secs: f64,
}

/// `netlyap bench --cases … --modes … --methods … [--basin N] [--time-limit S]` (each run
/// ends after S seconds, reported as not proved with what was proved so far): with `basin_samples` > 0,
/// the basin of each closed loop (K = 0, or a certificate's gains) is estimated from that
/// many uniform samples of the domain (`netlyap basin`'s estimate), and each region's share
/// of it is reported.
pub fn bench(
    case_names: &[String],
    modes: &[String],
    methods: &[String],
    basin_samples: usize,
    time_limit: Option<f64>,
    output: Option<&Path>,
) -> Result<(), CliError> {
    let mut rows = Vec::new();
    // Basin estimates by (case, gains): each closed loop is simulated once.
    let mut basins: Vec<(String, Gains, f64)> = Vec::new();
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
                let t0 = std::time::Instant::now();
                let mut opts = CertifyOptions {
                    mode,
                    progress: true,
                    ..Default::default()
                };
                opts.prover.deadline = deadline_after(t0, time_limit)?;
                let outcome = crate::certify::run(&p, &*method, &opts).and_then(|c| {
                    let total = t0.elapsed().as_secs_f64();
                    let tc = self_check(case, text.as_bytes(), &c.cert.to_json())
                        .map_err(|e| format!("checker: {e}"))?;
                    let bytes = c.cert.to_json().len();
                    let vol = domain_share(&p, &c.cert)?;
                    let mut basin_share = f64::NAN;
                    if basin_samples > 0 {
                        let region = RegionF64::of(&p, &c.cert)?;
                        let known = basins
                            .iter()
                            .find(|(k, g, _)| k == case && g == region.gains());
                        basin_share = match known {
                            Some((_, _, b)) => *b,
                            None => {
                                eprintln!(
                                    "bench: {case}: basin estimate ({basin_samples} samples) ..."
                                );
                                let o = BasinOptions {
                                    samples: basin_samples,
                                    inside: 0,
                                    seed: 1,
                                };
                                let b = basin(&p, region.gains(), &o, &[&region])?.share.0;
                                basins.push((case.clone(), region.gains().clone(), b));
                                b
                            }
                        };
                    }
                    Ok((c, total, tc, bytes, vol, basin_share))
                });
                rows.push(BenchRow {
                    case: case.clone(),
                    mode: mode.name(),
                    method: name.clone(),
                    outcome,
                    secs: t0.elapsed().as_secs_f64(),
                });
            }
        }
    }
    let mut s = String::from(
        "| case | mode | method | scale s | c | ε | inner ball | share of D | ln share | basin share of D | share of basin | leaves (c2/c3/c4/c6) | ADMM it. | synthesis s | proofs s | total s | checker s | certificate |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in &rows {
        match &r.outcome {
            Ok((c, total, tc, bytes, vol, b)) => {
                let (bs, of_basin) = if b.is_nan() {
                    ("–".to_string(), "–".to_string())
                } else {
                    (format!("{b:.4}"), sig(vol / b.max(1e-300)))
                };
                let rep = &c.report;
                let admm = rep
                    .design
                    .get("admm_iterations")
                    .map_or("–".to_string(), |v| v.to_string());
                s += &format!(
                    "| {} | {} | {} | {:.4} | {} | {:.2e} | {} | {} | {:.2} | {} | {} | {}/{}/{}/{} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {} kB |\n",
                    r.case,
                    r.mode,
                    r.method,
                    rep.scale,
                    sig(rep.level),
                    rep.epsilon,
                    sig(rep.inner_ball),
                    sig(*vol),
                    vol.ln(),
                    bs,
                    of_basin,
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
            Err(e) if e.starts_with(crate::certify::search::TIME_LIMIT) => {
                s += &format!(
                "| {} | {} | {} | not proved: time limit of {}s reached |||||||||||| {:.2} |||\n",
                r.case,
                r.mode,
                r.method,
                time_limit.unwrap_or(0.0),
                r.secs
            )
            }
            Err(e) => {
                s += &format!(
                    "| {} | {} | {} | not proved: {} |||||||||||| {:.2} |||\n",
                    r.case,
                    r.mode,
                    r.method,
                    e.strip_prefix("not proved: ")
                        .unwrap_or(e)
                        .replace('|', "/"),
                    r.secs
                )
            }
        }
    }
    emit(output, &s)
}
