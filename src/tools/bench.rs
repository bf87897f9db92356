//! `netlyap bench`: certify built-in cases with each method in each mode, replay every
//! certificate with the independent checker, and write a Markdown table of what was
//! measured (wall times on this machine).

use std::path::Path;

use crate::certify::central;
use crate::certify::measure::log_domain_share;
use crate::certify::output::self_check;
use crate::certify::peak;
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
    /// Its natural logarithm, computed as such (the share of a 2000-dimensional region
    /// underflows f64).
    pub(crate) ln_vol: f64,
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
    /// Peak resident memory (MB) that certify needed above what was resident when it
    /// began (`None` where the platform does not say: see [`peak`]). The checker's replay
    /// runs in the same process after it, where the allocator serves it from what certify
    /// freed, so its own peak is measured as a separate process (docs/benchmarks.md).
    pub(crate) mem: Option<f64>,
    /// Peak resident memory (MB above the run's start) of each stage of certify:
    /// synthesis, proofs, LMI, other ([`peak::boundary`]); empty for central certificates.
    pub(crate) stage_mem: Vec<(&'static str, f64)>,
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
    margs: &MethodArgs,
) -> Result<Result<BenchOk, String>, CliError> {
    let t0 = std::time::Instant::now();
    let deadline = deadline_after(t0, time_limit)?;
    let outcome = if let Some(kind) = central::Kind::parse(name) {
        let mut opts = central::CentralOptions {
            mode,
            progress: true,
            ..central::CentralOptions::for_kind(kind)
        };
        opts.prover.deadline = deadline;
        let base = peak::reset();
        central::run(p, kind, &opts).and_then(|c| {
            let total = t0.elapsed().as_secs_f64();
            let mem = peak::above(base);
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
                ln_vol: r.share.ln(),
                basin: basin_of(basins, case, p, &region, basin_samples)?,
                leaves: format!("{} (Z2)", r.leaves),
                admm: "–".into(),
                admm_detail: "–".into(),
                synth: r.t_design,
                prove: r.t_prove,
                total,
                check: tc,
                mem,
                stage_mem: Vec::new(),
                bytes: json.len(),
                json,
            })
        })
    } else {
        let method = crate::methods::by_name(name, margs, p.n_outputs())
            .ok_or_else(|| CliError::input(format!("unknown method `{name}`")))?;
        let mut opts = CertifyOptions {
            mode,
            progress: true,
            ..Default::default()
        };
        opts.prover.deadline = deadline;
        peak::begin_run();
        let run = crate::certify::run(p, &*method, &opts);
        let (mem, stage_mem) = match peak::end_run() {
            Some((m, st)) => (Some(m), st),
            None => (None, Vec::new()),
        };
        run.and_then(|c| {
            let total = t0.elapsed().as_secs_f64();
            let json = c.cert.to_json();
            let tc =
                self_check(case, text.as_bytes(), &json).map_err(|e| format!("checker: {e}"))?;
            let region = RegionF64::of(p, &c.cert)?;
            let rep = &c.report;
            let ln_vol = log_domain_share(p, &c.cert)?;
            Ok(BenchOk {
                scale: format!("{:.4}", rep.scale),
                level: rep.level,
                epsilon: rep.epsilon,
                inner_ball: rep.inner_ball,
                vol: ln_vol.exp(),
                ln_vol,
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
                mem,
                stage_mem,
                bytes: json.len(),
                json,
            })
        })
    };
    Ok(outcome)
}

/// The second table: each certified run's peak resident memory by stage (MB above what was
/// resident when certify began, [`peak::boundary`]). Empty when no run has stage figures.
/// (Not the checker's: replayed in-process after certify, it is served from memory certify
/// freed; docs/benchmarks.md measures it as a process of its own.)
fn stage_memory_table(rows: &[BenchRow]) -> String {
    const STAGES: [&str; 4] = ["synthesis", "proofs", "LMI", "other"];
    let mut t = String::new();
    for r in rows {
        let Ok(o) = &r.outcome else { continue };
        if o.stage_mem.is_empty() {
            continue;
        }
        let get = |n: &str| o.stage_mem.iter().find(|(s, _)| *s == n).map(|(_, m)| *m);
        let cells: Vec<String> = STAGES.iter().map(|n| peak::show(get(n))).collect();
        t += &format!(
            "| {} | {} | {} | {} | {} |\n",
            r.case,
            r.mode,
            r.method,
            cells.join(" | "),
            peak::show(o.mem),
        );
    }
    if t.is_empty() {
        return t;
    }
    format!(
        "\nPeak resident memory by stage (MB above what was resident when certify began; \"other\": target set-up, rounding, the certificate and its self-check):\n\n| case | mode | method | synthesis | proofs | LMI | other | certify |\n|---|---|---|---|---|---|---|---|\n{t}"
    )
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
    margs: &MethodArgs,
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
                        "unknown case `{case}` (built-in: {}; or feederN[-radial|-meshed][-sSEED][-lines|-bus])",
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
                    margs,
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
        "| case | mode | method | scale s | c | ε | inner ball | share of D | ln share | basin share of D | share of basin | leaves (c2/c3/c4/c6) | ADMM it. | synthesis s | proofs s | total s | checker s | certify peak MB | certificate |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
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
                    "| {} | {} | {} | {} | {} | {:.2e} | {} | {} | {:.2} | {} | {} | {} | {} | {:.2} | {:.2} | {:.3} | {:.3} | {} | {} kB |\n",
                    r.case,
                    r.mode,
                    r.method,
                    o.scale,
                    sig(o.level),
                    o.epsilon,
                    sig(o.inner_ball),
                    sig(o.vol),
                    o.ln_vol,
                    bs,
                    of_basin,
                    o.leaves,
                    o.admm,
                    o.synth,
                    o.prove,
                    o.total,
                    o.check,
                    peak::show(o.mem),
                    o.bytes / 1000
                )
            }
            Err(e)
                if e.starts_with(crate::certify::search::TIME_LIMIT)
                    || e.ends_with("time limit reached") =>
            {
                s += &format!(
                "| {} | {} | {} | not proved: time limit of {}s reached |||||||||||| {:.2} ||||\n",
                r.case,
                r.mode,
                r.method,
                time_limit.unwrap_or(0.0),
                r.secs
            )
            }
            Err(e) => {
                s += &format!(
                    "| {} | {} | {} | not proved: {} |||||||||||| {:.2} ||||\n",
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
    s += &stage_memory_table(&rows);
    emit(output, &s)
}
