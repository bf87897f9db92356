//! The subcommands of the `netlyap` binary, as library functions (so that tests can call
//! them). Every failure is a [`CliError`] with the exit code: 2 for bad input (a problem
//! file, a certificate, an argument), 1 for a failed run.

use std::io::Write as _;
use std::path::Path;

use nalgebra::DMatrix;

use crate::model::cases;
use crate::model::matpower;
use crate::model::network::{self, Coupling, Network};
use crate::model::problem::Problem;
use crate::tools::simulate::{self, SimOptions};

/// A failed command: exit code and one-line message.
#[derive(Debug)]
pub struct CliError {
    /// Process exit code.
    pub code: u8,
    /// The message (one line).
    pub message: String,
}

impl CliError {
    /// Bad input (exit code 2).
    pub fn input(m: impl Into<String>) -> Self {
        CliError {
            code: 2,
            message: m.into(),
        }
    }
    /// A failed run (exit code 1).
    pub fn failed(m: impl Into<String>) -> Self {
        CliError {
            code: 1,
            message: m.into(),
        }
    }
}

impl From<crate::model::problem::ProblemError> for CliError {
    fn from(e: crate::model::problem::ProblemError) -> Self {
        CliError::input(e.to_string())
    }
}

type R = Result<(), CliError>;

/// Write `text` to `output` atomically, or to stdout.
pub fn emit(output: Option<&Path>, text: &str) -> R {
    match output {
        Some(p) => simulate::write_atomic(p, text.as_bytes())
            .map_err(|e| CliError::failed(format!("cannot write {}: {e}", p.display()))),
        None => {
            let mut out = std::io::stdout().lock();
            out.write_all(text.as_bytes())
                .and_then(|_| out.flush())
                .map_err(|e| CliError::failed(format!("cannot write to stdout: {e}")))
        }
    }
}

/// `netlyap case NAME`.
pub fn case(name: &str, output: Option<&Path>) -> R {
    let text = match name {
        "mg3" => cases::mg3(),
        "mg4" => cases::mg4(),
        "ieee123" => cases::ieee123().map_err(CliError::failed)?,
        other => {
            return Err(CliError::input(format!(
                "unknown case `{other}` (built-in cases: {})",
                cases::BUILTIN.join(", ")
            )))
        }
    };
    emit(output, &text)
}

/// Resolve a PCC argument: a MATPOWER bus number or `ieee:NAME`.
fn pcc_id(s: &str) -> Result<u32, CliError> {
    if let Some(name) = s.strip_prefix("ieee:") {
        return matpower::ieee_name_to_bus(name).ok_or_else(|| {
            CliError::input(format!("--pcc {s}: unknown IEEE 123 node name `{name}`"))
        });
    }
    s.parse::<u32>().map_err(|_| {
        CliError::input(format!(
            "--pcc {s}: expected a MATPOWER bus number or ieee:NAME"
        ))
    })
}

/// `netlyap import matpower CASE --pcc ...`.
pub fn import_matpower(
    case_path: &Path,
    pcc: &[String],
    load_shunts: bool,
    droop: Option<&Path>,
    name: &str,
    boxes: (&str, &str),
    output: Option<&Path>,
) -> R {
    let file = case_path.display().to_string();
    let text = std::fs::read_to_string(case_path)
        .map_err(|e| CliError::input(format!("{file}: cannot read: {e}")))?;
    let case = matpower::parse_case(&text, &file).map_err(|e| CliError::input(e.to_string()))?;
    let ids = pcc
        .iter()
        .map(|s| pcc_id(s))
        .collect::<Result<Vec<_>, _>>()?;
    let params: Vec<cases::DroopParams> = match droop {
        Some(p) => {
            let f = p.display().to_string();
            let t = std::fs::read_to_string(p)
                .map_err(|e| CliError::input(format!("{f}: cannot read: {e}")))?;
            let d: cases::DroopFile = toml::from_str(&t).map_err(|e| {
                let (line, col) = e.span().map_or((0, 0), |s| line_col(&t, s.start));
                CliError::input(format!("{f}:{line}:{col}: {}", e.message().trim()))
            })?;
            if d.mg.len() != ids.len() {
                return Err(CliError::input(format!(
                    "{f}: {} [[mg]] tables for {} PCC buses",
                    d.mg.len(),
                    ids.len()
                )));
            }
            d.mg
        }
        None => ids
            .iter()
            .map(|_| cases::DroopParams {
                j_delta: "1".into(),
                j_e: "1".into(),
                d_delta: "1".into(),
                d_e: "1".into(),
                delta_deg: "0".into(),
                e: "1".into(),
            })
            .collect(),
    };
    for b in [boxes.0, boxes.1] {
        crate::sound::exact::parse_rational(b)
            .map_err(|e| CliError::input(format!("box half-width `{b}`: {e}")))?;
    }
    let mut cmd = format!("netlyap import matpower {file} --pcc {}", pcc.join(" "));
    if load_shunts {
        cmd.push_str(" --load-shunts");
    }
    if let Some(d) = droop {
        cmd.push_str(&format!(" --droop {}", d.display()));
    }
    cmd.push_str(&format!(" --name {name}"));
    if boxes != ("1", "0.5") {
        cmd.push_str(&format!(
            " --angle-box {} --voltage-box {}",
            boxes.0, boxes.1
        ));
    }
    let text = cases::import_text(&case, &ids, load_shunts, &params, name, boxes, &cmd)
        .map_err(CliError::input)?;
    // Validate what we wrote before emitting it.
    Problem::from_str(&text, "<generated>").map_err(|e| {
        CliError::failed(format!(
            "internal error: the generated problem is invalid: {e}"
        ))
    })?;
    emit(output, &text)
}

fn line_col(text: &str, off: usize) -> (usize, usize) {
    let before = &text[..off.min(text.len())];
    (
        before.matches('\n').count() + 1,
        before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1,
    )
}

/// `netlyap info PROBLEM`.
pub fn info(path: &Path) -> R {
    let p = Problem::from_file(path)?;
    let mut s = String::new();
    s += &format!("problem {} (sha256 {})\n", p.name, p.sha256);
    if !p.description.is_empty() {
        s += &format!("  {}\n", p.description);
    }
    let sp = network::set_point_inputs(&p);
    for (i, n) in p.nodes.iter().enumerate() {
        let names = |v: &[u32]| {
            v.iter()
                .map(|&k| p.vars[k as usize].name.clone())
                .collect::<Vec<_>>()
                .join(", ")
        };
        s += &format!(
            "node {} : states [{}], inputs [{}], secondary [{}], neighbours [{}]\n",
            n.name,
            names(&n.states),
            names(&n.inputs),
            names(&n.secondary),
            p.neighbours(i)
                .iter()
                .map(|&k| p.nodes[k].name.clone())
                .collect::<Vec<_>>()
                .join(", ")
        );
        for (j, &v) in n.inputs.iter().enumerate() {
            s += &format!(
                "  set point of {} = {:.6}\n",
                p.vars[v as usize].name,
                sp[p.input_offset(i) + j]
            );
        }
    }
    s += &format!(
        "{} coupling terms; origin is an exact equilibrium\n",
        p.couplings.len()
    );
    emit(None, &s)
}

fn fmt_matrix(m: &DMatrix<f64>) -> String {
    let mut s = String::new();
    for r in 0..m.nrows() {
        let row: Vec<String> = (0..m.ncols())
            .map(|c| format!("{:>12.6}", m[(r, c)]))
            .collect();
        s += &format!("  [{}]\n", row.join(" "));
    }
    s
}

/// `netlyap linearize PROBLEM`.
pub fn linearize(path: &Path) -> R {
    let p = Problem::from_file(path)?;
    let m = network::coupling_jacobian(&p);
    let net = Network::new(&p, &None, &Coupling::True).map_err(CliError::failed)?;
    let a = net.jacobian_at_origin();
    let eig = a.complex_eigenvalues();
    let mut s = format!(
        "coupling Jacobian M = dc/dy(0) ({}x{}):\n",
        m.nrows(),
        m.ncols()
    );
    s += &fmt_matrix(&m);
    s += &format!(
        "linearised network A = dF/dx(0) ({}x{}):\n",
        a.nrows(),
        a.ncols()
    );
    s += &fmt_matrix(&a);
    let mut ev: Vec<String> = eig
        .iter()
        .map(|z| format!("{:.6}{:+.6}i", z.re, z.im))
        .collect();
    ev.sort();
    s += &format!("eigenvalues of A: {}\n", ev.join(", "));
    emit(None, &s)
}

/// Parse `NODE=K11,K12;K21,K22` gain arguments into per-node matrices.
pub fn parse_gains(p: &Problem, args: &[String]) -> Result<network::Gains, CliError> {
    if args.is_empty() {
        return Ok(None);
    }
    let mut g: Vec<DMatrix<f64>> = p
        .nodes
        .iter()
        .map(|n| DMatrix::zeros(n.secondary.len(), n.outputs.len()))
        .collect();
    for a in args {
        let (node, rest) = a
            .split_once('=')
            .ok_or_else(|| CliError::input(format!("--gain {a}: expected NODE=K11,K12;K21,...")))?;
        let i = p
            .node_index(node)
            .ok_or_else(|| CliError::input(format!("--gain {a}: no node `{node}`")))?;
        let rows: Vec<&str> = rest.split(';').collect();
        let (nr, nc) = (g[i].nrows(), g[i].ncols());
        if rows.len() != nr {
            return Err(CliError::input(format!(
                "--gain {a}: node {node} needs {nr} rows of {nc}"
            )));
        }
        for (r, row) in rows.iter().enumerate() {
            let vals: Vec<&str> = row.split(',').collect();
            if vals.len() != nc {
                return Err(CliError::input(format!(
                    "--gain {a}: row {} needs {nc} entries",
                    r + 1
                )));
            }
            for (c, v) in vals.iter().enumerate() {
                g[i][(r, c)] = v
                    .trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| CliError::input(format!("--gain {a}: `{v}` is not a number")))?;
            }
        }
    }
    Ok(Some(g))
}

/// `netlyap simulate PROBLEM --x0 ... --t-end ...`.
#[allow(clippy::too_many_arguments)]
pub fn simulate(
    path: &Path,
    x0: &str,
    t_end: f64,
    gain: &[String],
    gains_from: Option<&Path>,
    output: Option<&Path>,
    plot: Option<&Path>,
    dt: f64,
) -> R {
    let p = Problem::from_file(path)?;
    let gains = match gains_from {
        Some(c) => crate::certify::gains_from_certificate(&p, c).map_err(CliError::input)?,
        None => parse_gains(&p, gain)?,
    };
    let net = Network::new(&p, &gains, &Coupling::True).map_err(CliError::failed)?;
    let x0: Vec<f64> = x0
        .split(',')
        .map(|s| s.trim().parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| CliError::input(format!("--x0 {x0}: expected comma-separated numbers")))?;
    if x0.len() != net.dim() {
        return Err(CliError::input(format!(
            "--x0 has {} values; the network has {} states ({})",
            x0.len(),
            net.dim(),
            net.names.join(", ")
        )));
    }
    let opts = SimOptions {
        t_end,
        output_dt: dt,
        ..SimOptions::default()
    };
    let traj = simulate::simulate(|_t, x, dx| net.eval(x, dx), &x0, &opts)
        .map_err(|e| CliError::failed(format!("simulation failed: {e}")))?;
    match output {
        Some(o) => simulate::write_csv(o, &net.names, &traj)
            .map_err(|e| CliError::failed(format!("cannot write {}: {e}", o.display())))?,
        None => {
            let mut s = format!("t,{}\n", net.names.join(","));
            for (t, x) in traj.t.iter().zip(&traj.x) {
                let row: Vec<String> = x.iter().map(|v| v.to_string()).collect();
                s += &format!("{t},{}\n", row.join(","));
            }
            emit(None, &s)?;
        }
    }
    if let Some(stem) = plot {
        crate::tools::plot::plot_trajectories(
            stem,
            &format!("{}: simulation", p.name),
            &net.names,
            &traj,
        )
        .map_err(|e| CliError::failed(format!("cannot plot: {e}")))?;
    }
    Ok(())
}

/// Arguments of `netlyap certify`.
#[derive(Clone, Debug)]
pub struct CertifyArgs {
    /// quadratic, dnl or dncl.
    pub method: String,
    /// quadratic or neural (must agree with the method).
    pub storage: Option<String>,
    /// exact, linearized or bounded.
    pub mode: String,
    /// Seed of every random choice.
    pub seed: u64,
    /// dnl/dncl: hidden width.
    pub hidden: usize,
    /// dnl/dncl: output width.
    pub outputs: usize,
    /// dnl/dncl: samples per piece (`None`: the paper's 2000, or 4000 above 8 states).
    pub samples: Option<usize>,
    /// dnl/dncl: epochs per retraining.
    pub epochs: usize,
    /// dnl/dncl: ADMM iterations per scale.
    pub admm_iters: usize,
}

/// The method of a run: quadratic (`None`) or a neural one.
fn parse_method(a: &CertifyArgs) -> Result<Option<crate::methods::neural::Method>, CliError> {
    let method = match a.method.as_str() {
        "quadratic" => None,
        m => Some(crate::methods::neural::Method::parse(m).ok_or_else(|| {
            CliError::input(format!("--method {m}: expected quadratic, dnl or dncl"))
        })?),
    };
    match (method, a.storage.as_deref()) {
        (None, None | Some("quadratic")) | (Some(_), None | Some("neural")) => Ok(method),
        (None, Some(s)) => Err(CliError::input(format!(
            "--storage {s}: --method quadratic takes --storage quadratic (neural storage functions come with --method dnl|dncl)"
        ))),
        (Some(m), Some(s)) => Err(CliError::input(format!(
            "--storage {s}: --method {} learns neural storage functions (--storage neural)",
            m.name()
        ))),
    }
}

/// One certification run with any method: the certificate, the common report and, for the
/// neural methods, their report.
type Run = (
    crate::certify::certificate::Certificate,
    crate::certify::Report,
    Option<crate::methods::neural::NeuralReport>,
);

fn run_method(
    p: &Problem,
    method: Option<crate::methods::neural::Method>,
    base: crate::certify::CertifyOptions,
    a: &CertifyArgs,
) -> Result<Run, String> {
    match method {
        None => crate::certify::certify_quadratic(p, &base).map(|(c, r)| (c, r, None)),
        Some(m) => {
            let opts = crate::methods::neural::NeuralOptions {
                base,
                hidden: a.hidden,
                outputs: a.outputs,
                samples: a
                    .samples
                    .unwrap_or(if p.n_outputs() > 8 { 4000 } else { 2000 }),
                epochs: a.epochs,
                admm_iters: a.admm_iters,
                ..Default::default()
            };
            crate::methods::neural::certify_neural(p, &opts, m)
                .map(|(c, nr)| (c, nr.report.clone(), Some(nr)))
        }
    }
}

/// The summary lines of a neural run.
fn neural_summary(
    p: &Problem,
    cert: &crate::certify::certificate::Certificate,
    nr: &crate::methods::neural::NeuralReport,
) -> String {
    let vol = crate::methods::neural::volume_fraction(p, cert, 200_000).unwrap_or(f64::NAN);
    let qvol = nr
        .quadratic_cert
        .as_ref()
        .and_then(|q| crate::methods::neural::volume_fraction(p, q, 200_000).ok())
        .unwrap_or(f64::NAN);
    let q = &nr.quadratic;
    format!(
        "ADMM: {} iterations, residual Σ‖R_i − Z_i‖_F = {:.2e} ({}), counterexample rounds {}; scales tried {:?}\n\
         time: quadratic warm start {:.2}s, setup {:.2}s, R-updates (training) {:.2}s, Z-updates {:.2}s, fits {:.2}s, proofs {:.2}s\n\
         region: scale {:.4}, c = {:.6}, inner ball {:.4}, volume {:.4} of the domain; quadratic warm start: scale {:.4}, c = {:.6}, inner ball {:.4}, volume {:.4}",
        nr.admm_iters,
        nr.residual,
        if nr.converged { "converged" } else { "budget spent" },
        nr.cex_rounds,
        nr.tried,
        nr.t_warm,
        nr.t_setup,
        nr.t_r,
        nr.t_z,
        nr.t_fit,
        nr.report.t_prove,
        nr.report.scale,
        nr.report.level,
        nr.report.inner_ball,
        vol,
        q.scale,
        q.level,
        q.inner_ball,
        qvol
    )
}

/// `netlyap certify PROBLEM [--method quadratic|dnl|dncl] [--mode M]`.
pub fn certify(path: &Path, a: &CertifyArgs, output: Option<&Path>) -> R {
    let p = Problem::from_file(path)?;
    let m = crate::certify::Mode::parse(&a.mode).ok_or_else(|| {
        CliError::input(format!(
            "--mode {}: expected exact, linearized or bounded",
            a.mode
        ))
    })?;
    let method = parse_method(a)?;
    let base = crate::certify::CertifyOptions {
        mode: m,
        seed: a.seed,
        progress: true,
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let (cert, rep, neural) = run_method(&p, method, base, a).map_err(CliError::failed)?;
    let out = match output {
        Some(o) => o.to_path_buf(),
        None => {
            let dir = path.parent().unwrap_or(Path::new("."));
            let suffix = if m == crate::certify::Mode::Exact {
                String::new()
            } else {
                format!("-{}", m.name())
            };
            dir.join(format!("{}{suffix}.cert.json", a.method))
        }
    };
    let json = cert.to_json();
    // Self-check with the independent checker before anything is written.
    let t1 = std::time::Instant::now();
    let verdict = netlyap_check::check_bytes(
        &p.file,
        &std::fs::read(path).map_err(|e| CliError::input(e.to_string()))?,
        "certificate",
        json.as_bytes(),
    );
    if verdict.exit_code() != 0 {
        return Err(CliError::failed(format!(
            "not written: the independent checker rejects the certificate: {}{}",
            verdict.stdout().trim(),
            verdict.stderr().trim()
        )));
    }
    let t_check = t1.elapsed().as_secs_f64();
    emit(Some(&out), &json)?;
    eprintln!("checker: VALID in {t_check:.2}s");
    if let Some(nr) = &neural {
        eprintln!("{}", neural_summary(&p, &cert, nr));
    }
    eprintln!(
        "certified {} ({}, {} mode): scale {} , c = {:.6}, eps = {:.3e}, inner ball {:.4}; leaves c2 {} c3 {} c4 {} c6 {}; methods N/C/T {:?}; synthesis {:.2}s, proofs {:.2}s, total {:.2}s; wrote {}",
        p.name, a.method, m.name(), rep.scale, rep.level, rep.epsilon, rep.inner_ball,
        rep.leaves.0, rep.leaves.1, rep.leaves.2, rep.leaves.3, rep.methods,
        rep.t_synth, rep.t_prove, t0.elapsed().as_secs_f64(), out.display()
    );
    Ok(())
}

/// What one bench run measured: the report, total and checker seconds, certificate bytes,
/// the region's volume fraction, and the neural report.
type BenchOk = (
    crate::certify::Report,
    f64,
    f64,
    usize,
    f64,
    Option<crate::methods::neural::NeuralReport>,
);

/// Four significant digits, in scientific notation below 0.01.
fn sig(x: f64) -> String {
    if x != 0.0 && x.abs() < 0.01 {
        format!("{x:.3e}")
    } else {
        format!("{x:.4}")
    }
}

/// One row of `netlyap bench`.
struct BenchRow {
    case: String,
    mode: &'static str,
    method: String,
    outcome: Result<BenchOk, String>,
}

/// `netlyap bench`: certify each case with each method in each mode, replay with the
/// checker, and write a Markdown table of what was measured (wall times on this machine).
pub fn bench(cases: &[String], modes: &[String], methods: &[String], output: Option<&Path>) -> R {
    let mut rows = Vec::new();
    for case in cases {
        let text = cases::builtin(case)
            .ok_or_else(|| CliError::input(format!("unknown case `{case}`")))?;
        let p = Problem::from_str(&text, case)?;
        for m in modes {
            let mode = crate::certify::Mode::parse(m)
                .ok_or_else(|| CliError::input(format!("unknown mode `{m}`")))?;
            for method in methods {
                let a = CertifyArgs {
                    method: method.clone(),
                    storage: None,
                    mode: m.clone(),
                    seed: 1,
                    hidden: 6,
                    outputs: 3,
                    samples: None,
                    epochs: 300,
                    admm_iters: 8,
                };
                let meth = parse_method(&a)?;
                eprintln!("bench: {case} {m} {method} ...");
                let base = crate::certify::CertifyOptions {
                    mode,
                    progress: true,
                    ..Default::default()
                };
                let t0 = std::time::Instant::now();
                let outcome = run_method(&p, meth, base, &a).and_then(|(cert, rep, nr)| {
                    let total = t0.elapsed().as_secs_f64();
                    let json = cert.to_json();
                    let t1 = std::time::Instant::now();
                    let v = netlyap_check::check_bytes(
                        case,
                        text.as_bytes(),
                        "certificate",
                        json.as_bytes(),
                    );
                    let tc = t1.elapsed().as_secs_f64();
                    if v.exit_code() != 0 {
                        return Err(format!(
                            "checker: {}{}",
                            v.stdout().trim(),
                            v.stderr().trim()
                        ));
                    }
                    let vol = crate::methods::neural::volume_fraction(&p, &cert, 200_000)?;
                    Ok((rep, total, tc, json.len(), vol, nr))
                });
                rows.push(BenchRow {
                    case: case.clone(),
                    mode: mode.name(),
                    method: method.clone(),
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
            Ok((rep, total, tc, bytes, vol, nr)) => {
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
                    nr.as_ref().map_or("–".to_string(), |n| n.admm_iters.to_string()),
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

/// A certificate's region Ω_c = {x ∈ X : Σ V_i(x_i) ≤ c}, evaluated in f64 (for figures
/// only; the claim itself is the checker's).
struct Region {
    label: String,
    storages: Vec<crate::sound::storage::StorageF64>,
    boxes: Vec<Vec<[f64; 2]>>,
    level: f64,
}

impl Region {
    fn load(p: &Problem, path: &Path) -> Result<Region, CliError> {
        let f = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| CliError::input(format!("{f}: cannot read: {e}")))?;
        let cert: crate::certify::certificate::Certificate = serde_json::from_str(&text)
            .map_err(|e| CliError::input(format!("{f}:{}:{}: {e}", e.line(), e.column())))?;
        let num = |s: &str| -> Result<f64, CliError> {
            crate::sound::exact::parse_rational(s)
                .map(|q| num_traits::ToPrimitive::to_f64(&q).unwrap_or(f64::NAN))
                .map_err(|e| CliError::input(format!("{f}: {e}")))
        };
        let scale = num(&cert.scale)?;
        let level = num(&cert.level)?;
        let storages = cert
            .nodes
            .iter()
            .map(|n| {
                crate::sound::storage::Storage::from_wire(&n.storage)
                    .map(|s| s.to_f64())
                    .map_err(|e| CliError::input(format!("{f}: {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let boxes = p
            .nodes
            .iter()
            .map(|n| {
                n.domain
                    .iter()
                    .map(|[l, h]| {
                        let v = |q: &num_rational::BigRational| {
                            num_traits::ToPrimitive::to_f64(q).unwrap_or(0.0) * scale
                        };
                        [v(l), v(h)]
                    })
                    .collect()
            })
            .collect();
        Ok(Region {
            label: format!(
                "{} ({})",
                cert.mode,
                path.file_name()
                    .map_or(f.clone(), |n| n.to_string_lossy().into_owned())
            ),
            storages,
            boxes,
            level,
        })
    }

    fn contains(&self, p: &Problem, x: &[f64]) -> bool {
        let mut v = 0.0;
        for (i, n) in p.nodes.iter().enumerate() {
            let off = p.state_offset(i);
            let xi = &x[off..off + n.states.len()];
            for (j, b) in self.boxes[i].iter().enumerate() {
                if xi[j] < b[0] || xi[j] > b[1] {
                    return false;
                }
            }
            v += self.storages[i].eval(xi);
        }
        v <= self.level
    }
}

/// `netlyap region PROBLEM CERT... --x NAME --y NAME -o STEM`: the projection of the
/// certified regions on a plane through the origin (other states 0), with a simulated
/// trajectory from near the first region's boundary. Writes STEM.svg and STEM.png.
pub fn region(
    path: &Path,
    certs: &[std::path::PathBuf],
    xname: &str,
    yname: &str,
    grid: usize,
    stem: &Path,
) -> R {
    let p = Problem::from_file(path)?;
    let names = p.state_names();
    let ix = names.iter().position(|n| n == xname).ok_or_else(|| {
        CliError::input(format!("--x {xname}: no such state ({})", names.join(", ")))
    })?;
    let iy = names
        .iter()
        .position(|n| n == yname)
        .ok_or_else(|| CliError::input(format!("--y {yname}: no such state")))?;
    if certs.is_empty() {
        return Err(CliError::input("give at least one certificate"));
    }
    let regions = certs
        .iter()
        .map(|c| Region::load(&p, c))
        .collect::<Result<Vec<_>, _>>()?;
    let n = p.n_states();
    let dom = |k: usize| {
        let (node, j) = p
            .nodes
            .iter()
            .enumerate()
            .flat_map(|(i, nd)| (0..nd.states.len()).map(move |j| (i, j)))
            .nth(k)
            .unwrap_or((0, 0));
        let [l, h] = &p.nodes[node].domain[j];
        (
            num_traits::ToPrimitive::to_f64(l).unwrap_or(-1.0),
            num_traits::ToPrimitive::to_f64(h).unwrap_or(1.0),
        )
    };
    let ((xl, xh), (yl, yh)) = (dom(ix), dom(iy));
    let g = grid.clamp(10, 1000);
    let xs: Vec<f64> = (0..g)
        .map(|k| xl + (xh - xl) * k as f64 / (g - 1) as f64)
        .collect();
    let ys: Vec<f64> = (0..g)
        .map(|k| yl + (yh - yl) * k as f64 / (g - 1) as f64)
        .collect();
    let point = |a: f64, b: f64| {
        let mut x = vec![0.0; n];
        x[ix] = a;
        x[iy] = b;
        x
    };
    let inside: Vec<Vec<bool>> = xs
        .iter()
        .map(|&a| {
            ys.iter()
                .map(|&b| regions[0].contains(&p, &point(a, b)))
                .collect()
        })
        .collect();
    let grid = crate::tools::plot::RegionGrid {
        x: xs,
        y: ys,
        inside,
    };
    // Boundaries by bisection along rays.
    let mut contours = Vec::new();
    for r in &regions {
        let mut poly = Vec::new();
        for k in 0..=360 {
            let th = k as f64 * std::f64::consts::PI / 180.0;
            let (c, s) = (th.cos(), th.sin());
            let (mut lo, mut hi) = (0.0, 10.0 * (xh - xl).max(yh - yl));
            for _ in 0..50 {
                let m = 0.5 * (lo + hi);
                if r.contains(&p, &point(m * c, m * s)) {
                    lo = m;
                } else {
                    hi = m;
                }
            }
            poly.push((lo * c, lo * s));
        }
        contours.push((format!("boundary of Omega_c, {}", r.label), poly));
    }
    // A trajectory of the true network from 95% of the first region's boundary at 45°.
    let net = Network::new(&p, &None, &Coupling::True).map_err(CliError::failed)?;
    let (bx, by) = contours[0].1[45];
    let x0 = point(0.95 * bx, 0.95 * by);
    if let Ok(traj) = simulate::simulate(
        |_t, x, dx| net.eval(x, dx),
        &x0,
        &SimOptions {
            t_end: 30.0,
            ..SimOptions::default()
        },
    ) {
        contours.push((
            "trajectory of the true network".into(),
            traj.x.iter().map(|x| (x[ix], x[iy])).collect(),
        ));
    }
    let outline = regions[0]
        .boxes
        .iter()
        .flatten()
        .copied()
        .collect::<Vec<_>>();
    let bx_of = |k: usize| outline[k];
    let outline = Some([bx_of(ix)[0], bx_of(ix)[1], bx_of(iy)[0], bx_of(iy)[1]]);
    let title = format!(
        "{}: certified region, projection on ({xname}, {yname}), other states 0",
        p.name
    );
    crate::tools::plot::plot_region(stem, &title, xname, yname, &grid, outline, &contours)
        .map_err(|e| CliError::failed(format!("cannot plot: {e}")))?;
    eprintln!("wrote {}.svg and {}.png", stem.display(), stem.display());
    Ok(())
}
