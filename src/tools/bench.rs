//! `netlyap bench`: certify built-in cases with each method in each mode, replay every
//! certificate with the independent checker, and write a Markdown table of what was
//! measured (wall times on this machine).

use std::path::Path;

use crate::certify::central;
use crate::certify::measure::domain_share;
use crate::certify::output::self_check;
use crate::certify::{CertifyOptions, Mode};
use crate::methods::MethodArgs;
use crate::model::cases;
use crate::model::network::Gains;
use crate::model::problem::Problem;
use crate::tools::basin::{basin, BasinOptions, RegionF64};
use crate::tools::cli::{deadline_after, emit, sig, CliError};

/// What one bench run measured, as the table's cells (and the certificate made).
pub(crate) struct BenchOk {
    /// The box scale s (central certificates: "–", the box is D).
    pub(crate) scale: String,
    pub(crate) level: f64,
    pub(crate) epsilon: f64,
    pub(crate) inner_ball: f64,
    /// Share of the domain.
    pub(crate) vol: f64,
    /// Share of the domain that converges in simulation (NaN without `--basin`).
    pub(crate) basin: f64,
    /// Leaves per condition.
    pub(crate) leaves: String,
    pub(crate) admm: String,
    /// The final ADMM residual and whether it reached η ("–" without ADMM).
    pub(crate) admm_detail: String,
    pub(crate) synth: f64,
    pub(crate) prove: f64,
    pub(crate) total: f64,
    pub(crate) check: f64,
    pub(crate) bytes: usize,
    /// The certificate's JSON.
    pub(crate) json: String,
}

/// One row of `netlyap bench`.
struct BenchRow {
    case: String,
    mode: &'static str,
    method: String,
    outcome: Result<BenchOk, String>,
    /// Wall seconds of the run, proved or not.
    secs: f64,
}

/// The basin share of the closed loop of `region`, estimated once per (case, gains).
pub(crate) fn basin_of(
    basins: &mut Vec<(String, Gains, f64)>,
    case: &str,
    p: &Problem,
    region: &RegionF64,
    samples: usize,
) -> Result<f64, String> {
    if samples == 0 {
        return Ok(f64::NAN);
    }
    if let Some((_, _, b)) = basins
        .iter()
        .find(|(k, g, _)| k == case && g == region.gains())
    {
        return Ok(*b);
    }
    eprintln!("bench: {case}: basin estimate ({samples} samples) ...");
    let o = BasinOptions {
        samples,
        inside: 0,
        seed: 1,
    };
    let b = basin(p, region.gains(), &o, &[region])?.share.0;
    basins.push((case.to_string(), region.gains().clone(), b));
    Ok(b)
}

/// One certify run of `bench` (and `report`): the method `name` in `mode` on the built-in
/// case `case` (problem `p`, text `text`), self-checked, measured; `Ok(Err(..))` when it
/// does not prove (the reason), `Err` for an unknown method or a bad time limit.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_one(
    case: &str,
    p: &Problem,
    text: &str,
    mode: Mode,
    name: &str,
    time_limit: Option<f64>,
    basins: &mut Vec<(String, Gains, f64)>,
    basin_samples: usize,
) -> Result<Result<BenchOk, String>, CliError> {
    let t0 = std::time::Instant::now();
    let deadline = deadline_after(t0, time_limit)?;
    let outcome = if let Some(kind) = central::Kind::parse(name) {
        let mut opts = central::CentralOptions {
            mode,
            progress: true,
            ..Default::default()
        };
        opts.prover.deadline = deadline;
        central::run(p, kind, &opts).and_then(|c| {
            let total = t0.elapsed().as_secs_f64();
            let json = c.cert.to_json();
            let tc =
                self_check(case, text.as_bytes(), &json).map_err(|e| format!("checker: {e}"))?;
            let region = RegionF64::of_central(p, &c.cert)?;
            let r = &c.report;
            Ok(BenchOk {
                scale: "–".into(),
                level: r.level,
                epsilon: r.epsilon,
                inner_ball: r.inner_ball,
                vol: r.share,
                basin: basin_of(basins, case, p, &region, basin_samples)?,
                leaves: format!("{} (Z2)", r.leaves),
                admm: "–".into(),
                admm_detail: "–".into(),
                synth: r.t_design,
                prove: r.t_prove,
                total,
                check: tc,
                bytes: json.len(),
                json,
            })
        })
    } else {
        let method = crate::methods::by_name(name, &MethodArgs::default(), p.n_outputs())
            .ok_or_else(|| CliError::input(format!("unknown method `{name}`")))?;
        let mut opts = CertifyOptions {
            mode,
            progress: true,
            ..Default::default()
        };
        opts.prover.deadline = deadline;
        crate::certify::run(p, &*method, &opts).and_then(|c| {
            let total = t0.elapsed().as_secs_f64();
            let json = c.cert.to_json();
            let tc =
                self_check(case, text.as_bytes(), &json).map_err(|e| format!("checker: {e}"))?;
            let region = RegionF64::of(p, &c.cert)?;
            let rep = &c.report;
            Ok(BenchOk {
                scale: format!("{:.4}", rep.scale),
                level: rep.level,
                epsilon: rep.epsilon,
                inner_ball: rep.inner_ball,
                vol: domain_share(p, &c.cert)?,
                basin: basin_of(basins, case, p, &region, basin_samples)?,
                leaves: format!(
                    "{}/{}/{}/{}",
                    rep.leaves.0, rep.leaves.1, rep.leaves.2, rep.leaves.3
                ),
                admm: rep
                    .design
                    .get("admm_iterations")
                    .map_or("–".to_string(), |v| v.to_string()),
                admm_detail: match (
                    rep.design.get("admm_residual").and_then(|v| v.as_f64()),
                    rep.design.get("admm_converged").and_then(|v| v.as_bool()),
                ) {
                    (Some(r), Some(c)) => {
                        format!("{r:.1e}, {}", if c { "reached" } else { "not reached" })
                    }
                    _ => "–".into(),
                },
                synth: rep.t_synth,
                prove: rep.t_prove,
                total,
                check: tc,
                bytes: json.len(),
                json,
            })
        })
    };
    Ok(outcome)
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
        let text = match cases::builtin(case) {
            Some(t) => t,
            None => crate::model::generate::named_feeder(case)
                .ok_or_else(|| {
                    CliError::input(format!(
                        "unknown case `{case}` (built-in: {}; or feederN[-radial|-meshed][-sSEED])",
                        cases::BUILTIN.join(", ")
                    ))
                })?
                .map_err(CliError::input)?,
        };
        let p = Problem::from_str(&text, case)?;
        for m in modes {
            let mode =
                Mode::parse(m).ok_or_else(|| CliError::input(format!("unknown mode `{m}`")))?;
            for name in methods {
                eprintln!("bench: {case} {m} {name} ...");
                let t0 = std::time::Instant::now();
                let outcome = run_one(
                    case,
                    &p,
                    &text,
                    mode,
                    name,
                    time_limit,
                    &mut basins,
                    basin_samples,
                )?;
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
            Ok(o) => {
                let (bs, of_basin) = if o.basin.is_nan() {
                    ("–".to_string(), "–".to_string())
                } else {
                    (format!("{:.4}", o.basin), sig(o.vol / o.basin.max(1e-300)))
                };
                s += &format!(
                    "| {} | {} | {} | {} | {} | {:.2e} | {} | {} | {:.2} | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {} kB |\n",
                    r.case,
                    r.mode,
                    r.method,
                    o.scale,
                    sig(o.level),
                    o.epsilon,
                    sig(o.inner_ball),
                    sig(o.vol),
                    o.vol.ln(),
                    bs,
                    of_basin,
                    o.leaves,
                    o.admm,
                    o.synth,
                    o.prove,
                    o.total,
                    o.check,
                    o.bytes / 1000
                )
            }
            Err(e)
                if e.starts_with(crate::certify::search::TIME_LIMIT)
                    || e.ends_with("time limit reached") =>
            {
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
