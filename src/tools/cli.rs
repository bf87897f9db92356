//! The subcommands of the `netlyap` binary, as library functions (so that tests can call
//! them). Every failure is a [`CliError`] with the exit code: 2 for bad input (a problem
//! file, a certificate, an argument), 1 for a failed run.

use std::io::Write as _;
use std::path::Path;

use nalgebra::DMatrix;
use num_rational::BigRational;

use crate::certify::measure::log_domain_share;
use crate::certify::method::Method;
use crate::certify::{Certified, CertifyOptions, Mode};
use crate::methods::MethodArgs;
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

/// The deadline `--time-limit SECONDS` sets for a run started at `t0` (`None`: no limit);
/// a limit that is not a positive finite number of seconds is an input error.
pub fn deadline_after(
    t0: std::time::Instant,
    limit: Option<f64>,
) -> Result<Option<std::time::Instant>, CliError> {
    match limit {
        None => Ok(None),
        // A limit too far away to represent is no limit.
        Some(t) if t.is_finite() && t > 0.0 => Ok(std::time::Duration::try_from_secs_f64(t)
            .ok()
            .and_then(|d| t0.checked_add(d))),
        Some(t) => Err(CliError::input(format!(
            "--time-limit {t}: expected a positive number of seconds"
        ))),
    }
}

/// Write `text` to `output` atomically, or to stdout.
pub fn emit(output: Option<&Path>, text: &str) -> R {
    match output {
        Some(p) => crate::certify::output::write_atomic(p, text.as_bytes())
            .map_err(|e| CliError::failed(format!("cannot write {}: {e}", p.display()))),
        None => {
            let mut out = std::io::stdout().lock();
            out.write_all(text.as_bytes())
                .and_then(|_| out.flush())
                .map_err(|e| CliError::failed(format!("cannot write to stdout: {e}")))
        }
    }
}

/// `netlyap generate feeder`: the problem text of `nodes` subsystems of `kind` (`droop` or
/// `vdp`) on a synthetic network ([`crate::model::generate`]).
pub fn generate_feeder(
    nodes: usize,
    seed: u64,
    topology: Option<&str>,
    kind: &str,
    form: Option<&str>,
) -> Result<String, String> {
    use crate::model::generate;
    match kind {
        "droop" => {
            let t = topology.unwrap_or("radial").parse::<generate::Topology>()?;
            let f = match form.unwrap_or("bus") {
                "bus" => cases::Form::Bus,
                "lines" => cases::Form::Lines,
                other => return Err(format!("--form {other}: expected bus or lines")),
            };
            generate::droop_feeder(nodes, seed, t, f)
        }
        "vdp" => match (topology, form) {
            (Some(t), _) => Err(format!(
                "--topology {t}: --kind vdp is a ring (of reversed Van der Pol oscillators); \
                 --topology applies to --kind droop"
            )),
            (None, Some(f)) => Err(format!(
                "--form {f}: --kind vdp has no power flows; --form applies to --kind droop"
            )),
            (None, None) => generate::vdp_ring(nodes, "1", "0.1"),
        },
        other => Err(format!("--kind {other}: expected droop or vdp")),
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
    opts: &cases::ImportOptions,
    droop: Option<&Path>,
    name: &str,
    output: Option<&Path>,
) -> R {
    let (load_shunts, boxes) = (
        opts.load_shunts,
        (opts.boxes.0.as_str(), opts.boxes.1.as_str()),
    );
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
    if opts.form == cases::Form::Bus {
        cmd.push_str(" --form bus");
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
    let text =
        cases::import_text(&case, &ids, opts, &params, name, &cmd).map_err(CliError::input)?;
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

/// `netlyap linearize PROBLEM [--matrices]`: the verdict first (the spectral abscissa
/// α(A) = max Re λ of A = ∂ẋ/∂x(0): locally exponentially stable iff α(A) < 0), then, on
/// request, M, A and the eigenvalues.
pub fn linearize(path: &Path, matrices: bool) -> R {
    let p = Problem::from_file(path)?;
    let m = network::coupling_jacobian(&p);
    let net = Network::new(&p, &None, &Coupling::True).map_err(CliError::failed)?;
    let a = net.jacobian_at_origin();
    let eig = a.complex_eigenvalues();
    let abscissa = eig.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
    let slowest = eig
        .iter()
        .filter(|z| z.re == abscissa)
        .map(|z| format!("{:.6}{:+.6}i", z.re, z.im))
        .next()
        .unwrap_or_default();
    let verdict = if abscissa < 0.0 {
        "locally exponentially stable (every eigenvalue of A has a negative real part; a numerical verdict, not a certificate)"
    } else if abscissa > 0.0 {
        "NOT locally stable: A has an eigenvalue with a positive real part (no certificate can exist)"
    } else {
        "undecided by the linearisation (an eigenvalue on the imaginary axis)"
    };
    let mut s = format!(
        "{}: {} states; spectral abscissa max Re λ(A) = {abscissa:.6} (at λ = {slowest}): {verdict}\n",
        p.name,
        a.nrows()
    );
    if !matrices {
        s += "(netlyap linearize --matrices prints M = dc/dy(0), A = dF/dx(0) and every eigenvalue)\n";
        return emit(None, &s);
    }
    s += &format!(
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

/// Read the gains K_i from a certificate about `problem` (for `simulate --gains-from`).
pub fn gains_from_certificate(problem: &Problem, path: &Path) -> Result<network::Gains, String> {
    let f = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{f}: cannot read: {e}"))?;
    let cert: crate::certify::certificate::Certificate =
        serde_json::from_str(&text).map_err(|e| format!("{f}:{}:{}: {e}", e.line(), e.column()))?;
    if cert.nodes.len() != problem.nodes.len() {
        return Err(format!(
            "{f}: the certificate has {} nodes, the problem {}",
            cert.nodes.len(),
            problem.nodes.len()
        ));
    }
    let mut out = Vec::new();
    for (n, c) in problem.nodes.iter().zip(&cert.nodes) {
        let k = crate::certify::certificate::mat_from_wire(&c.gain)
            .map_err(|e| format!("{f}: node {} gain: {e}", n.name))?;
        let (r, cols) = (n.secondary.len(), n.outputs.len());
        if k.len() != r || k.iter().any(|row| row.len() != cols) {
            return Err(format!("{f}: node {} gain must be {r}x{cols}", n.name));
        }
        let flat: Vec<f64> = k
            .iter()
            .flatten()
            .map(|q| num_traits::ToPrimitive::to_f64(q).unwrap_or(0.0))
            .collect();
        out.push(DMatrix::from_row_slice(r, cols, &flat));
    }
    Ok(Some(out))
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
        Some(c) => gains_from_certificate(&p, c).map_err(CliError::input)?,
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
    // What was computed up to a failure is kept (and said so): a trajectory that leaves the
    // basin is most interesting up to its blow-up.
    let (traj, failure) = simulate::simulate_partial(|_t, x, dx| net.eval(x, dx), &x0, &opts);
    if traj.is_empty() {
        if let Some(e) = failure {
            return Err(CliError::failed(format!("simulation failed: {e}")));
        }
    }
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
    if let Some(e) = failure {
        let last = traj.t.last().copied().unwrap_or(0.0);
        let kept = match (output, plot) {
            (Some(o), _) => format!("the trajectory up to t = {last} is in {}", o.display()),
            (None, Some(st)) => format!(
                "the trajectory up to t = {last} is plotted in {}.svg",
                st.display()
            ),
            (None, None) => format!("the trajectory up to t = {last} was written above"),
        };
        return Err(CliError::failed(format!(
            "simulation stopped early: {e}; {kept} ({} points)",
            traj.len()
        )));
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
    /// dnl/dncl: the network part's initial shape (`None`: the method's default).
    pub shape: Option<f64>,
    /// Level-search attempts (`None`: the method's default).
    pub level_steps: Option<usize>,
    /// quadratic: the box scale the box search starts at (`None`: 1).
    pub scale_start: Option<f64>,
    /// Seconds after which the run ends without a certificate (exit code 3).
    pub time_limit: Option<f64>,
    /// No progress bars or lines.
    pub quiet: bool,
}

/// The method of a run, with the flags that concern it.
fn method_of(p: &Problem, a: &CertifyArgs) -> Result<Box<dyn Method>, CliError> {
    let neural = match a.method.as_str() {
        "quadratic" => false,
        m if crate::methods::neural::Kind::parse(m).is_some() => true,
        m => {
            return Err(CliError::input(format!(
                "--method {m}: expected quadratic, dnl, dncl, ql, qcl, cnl or cncl"
            )))
        }
    };
    match (neural, a.storage.as_deref()) {
        (false, None | Some("quadratic")) | (true, None | Some("neural")) => {}
        (false, Some(s)) => return Err(CliError::input(format!(
            "--storage {s}: --method quadratic takes --storage quadratic (neural storage functions come with --method dnl|dncl)"
        ))),
        (true, Some(s)) => return Err(CliError::input(format!(
            "--storage {s}: --method {} learns neural storage functions (--storage neural)",
            a.method
        ))),
    }
    let scale_start = match (a.scale_start, neural) {
        (None, _) => None,
        (Some(_), true) => {
            return Err(CliError::input(format!(
                "--scale-start: --method {} starts from its warm start's scale (only --method quadratic takes a start scale)",
                a.method
            )))
        }
        (Some(s), false) if s > 0.0 && s <= 1.0 => BigRational::from_float(s),
        (Some(s), false) => {
            return Err(CliError::input(format!(
                "--scale-start {s}: expected a box scale in (0, 1]"
            )))
        }
    };
    if let Some(k) = a.shape.filter(|k| !(k.is_finite() && *k >= 0.0)) {
        return Err(CliError::input(format!(
            "--shape {k}: expected a finite K ≥ 0 (0: no shape)"
        )));
    }
    let args = MethodArgs {
        scale_start,
        hidden: a.hidden,
        outputs: a.outputs,
        samples: a.samples,
        epochs: a.epochs,
        admm_iters: a.admm_iters,
        shape: a.shape,
        level_steps: a.level_steps,
    };
    crate::methods::by_name(&a.method, &args, p.n_outputs())
        .ok_or_else(|| CliError::input(format!("--method {}: unknown", a.method)))
}

/// Four significant digits, in scientific notation below 0.01.
pub(crate) fn sig(x: f64) -> String {
    if x != 0.0 && x.abs() < 0.01 {
        format!("{x:.3e}")
    } else {
        format!("{x:.4}")
    }
}

/// The summary lines of a run: the method's figures, its stage times and the region, with
/// the warm start's for comparison.
fn summary(p: &Problem, c: &Certified) -> String {
    let r = &c.report;
    let mut s = String::new();
    if !r.design.is_empty() {
        let figs: Vec<String> = r
            .design
            .iter()
            .map(|(k, v)| match v {
                serde_json::Value::String(t) => format!("{k} {t}"),
                serde_json::Value::Number(x) if !x.is_i64() && !x.is_u64() => {
                    format!("{k} {}", sig(x.as_f64().unwrap_or(f64::NAN)))
                }
                v => format!("{k} {v}"),
            })
            .collect();
        s += &format!("design: {}\n", figs.join(", "));
    }
    let mut times = Vec::new();
    if let Some(w) = &c.warm {
        times.push(format!("warm start {:.2}s", w.report.t_total));
    }
    times.extend(r.times.iter().map(|(k, t)| format!("{k} {t:.2}s")));
    times.push(format!("proofs {:.2}s", r.t_prove));
    let tried: Vec<String> = r.tried.iter().map(|t| t.to_string()).collect();
    s += &format!(
        "time: {}; regions tried: {}\n",
        times.join(", "),
        tried.join(", ")
    );
    let region = |c: &Certified| {
        let ln_vol = log_domain_share(p, &c.cert).unwrap_or(f64::NAN);
        // Below f64's range (a share of a 2000-dimensional region) as a power of ten.
        let vol = if ln_vol < -700.0 && ln_vol.is_finite() {
            format!("10^{:.1}", ln_vol / std::f64::consts::LN_10)
        } else {
            sig(ln_vol.exp())
        };
        format!(
            "scale {:.4}, c = {}, inner ball {}, volume {vol} of the domain",
            c.report.scale,
            sig(c.report.level),
            sig(c.report.inner_ball),
        )
    };
    // The paper's model with a zero row of M (a coupling without a Jacobian at 0, such as
    // m·x_i·x_j) certifies the node uncoupled: say so (issue 13).
    if let Some(l) = &c.cert.linearized {
        let rows = l.m.zero_rows();
        if !rows.is_empty() {
            let inputs: Vec<String> = p
                .nodes
                .iter()
                .flat_map(|n| n.inputs.iter().map(move |&v| (n, v)))
                .map(|(n, v)| format!("{}.{}", n.name, p.vars[v as usize].name))
                .collect();
            let names: Vec<String> = rows
                .iter()
                .filter_map(|&k| inputs.get(k).cloned())
                .collect();
            if rows.len() == l.m.rows() {
                s += "WARNING: M = 0: the certified (linearised) model has no coupling at all; the claim says nothing about the coupled network\n";
            } else {
                s += &format!(
                    "WARNING: the rows of M for {} are 0: in the certified (linearised) model those inputs are uncoupled\n",
                    names.join(", ")
                );
            }
        }
    }
    s += &format!("region: {}", region(c));
    if let Some(w) = &c.warm {
        let name = w
            .cert
            .meta
            .get("method")
            .and_then(|m| m.as_str())
            .unwrap_or("?");
        s += &format!("; warm start ({name}): {}", region(w));
    }
    s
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
    if let Some(kind) = crate::certify::central::Kind::parse(&a.method) {
        if crate::dist::rank_size().1 > 1 {
            return Err(CliError::input(format!(
                "--method {}: a central certificate has no per-node stages to distribute; run it without mpirun",
                a.method
            )));
        }
        return certify_central(path, &p, kind, m, a, output);
    }
    let method = method_of(&p, a)?;
    let t0 = std::time::Instant::now();
    let mut opts = CertifyOptions {
        mode: m,
        seed: a.seed,
        progress: !a.quiet && crate::dist::is_root(),
        ..Default::default()
    };
    opts.prover.deadline = deadline_after(t0, a.time_limit)?;
    let c = crate::certify::run(&p, &*method, &opts).map_err(|e| {
        if e.contains(crate::certify::search::TIME_LIMIT) {
            CliError {
                code: 3,
                message: format!(
                    "{e} (--time-limit {}s; no certificate written)",
                    a.time_limit.unwrap_or(0.0)
                ),
            }
        } else {
            CliError::failed(e)
        }
    })?;
    let out = match output {
        Some(o) => o.to_path_buf(),
        None => {
            let dir = path.parent().unwrap_or(Path::new("."));
            let suffix = if m == Mode::Exact {
                String::new()
            } else {
                format!("-{}", m.name())
            };
            dir.join(format!("{}{suffix}.cert.json", a.method))
        }
    };
    // Under MPI, rank 0 alone self-checks, writes and reports.
    let (rank, ranks) = crate::dist::rank_size();
    if rank != 0 {
        return Ok(());
    }
    // Self-check with the independent checker before anything is written. Why the repairs
    // of refuted leaves (stage 7½) did not make the checker accept it, if they did not:
    if let Some(why) = &c.report.self_check {
        eprintln!("netlyap: self-check: {why}");
    }
    let bytes = std::fs::read(path).map_err(|e| CliError::input(e.to_string()))?;
    let t_check = crate::certify::output::check_and_write(&p.file, &bytes, &c.cert.to_json(), &out)
        .map_err(CliError::failed)?;
    eprintln!("checker: VALID in {t_check:.2}s");
    eprintln!("{}", summary(&p, &c));
    let rep = &c.report;
    eprintln!(
        "certified {} ({}, {} mode): scale {}, c = {}, eps = {:.3e}, inner ball {}; leaves c2 {} c3 {} c4 {} c6 {}; leaf methods N/C/T/O {:?}{}; synthesis {:.2}s, proofs {:.2}s, total {:.2}s; wrote {}",
        p.name, a.method, m.name(), rep.scale, sig(rep.level), rep.epsilon, sig(rep.inner_ball),
        rep.leaves.0, rep.leaves.1, rep.leaves.2, rep.leaves.3, rep.methods,
        if rep.repairs > 0 { format!(", {} leaves repaired after the checker refuted them", rep.repairs) } else { String::new() },
        rep.t_synth, rep.t_prove, t0.elapsed().as_secs_f64(), out.display()
    );
    if ranks > 1 {
        eprintln!(
            "mpi: {ranks} ranks (per-node stages split by node; Z-update and exact LMI on rank 0)"
        );
    }
    Ok(())
}

/// `netlyap certify PROBLEM --method ql|qcl|cnl|cncl`: a central certificate (the paper's
/// baselines).
fn certify_central(
    path: &Path,
    p: &Problem,
    kind: crate::certify::central::Kind,
    mode: Mode,
    a: &CertifyArgs,
    output: Option<&Path>,
) -> R {
    use crate::certify::central;
    let form = if kind.is_neural() {
        "neural"
    } else {
        "quadratic"
    };
    if a.storage.as_deref().is_some_and(|s| s != form) {
        return Err(CliError::input(format!(
            "--storage {}: --method {} is {form}",
            a.storage.as_deref().unwrap_or(""),
            kind.name()
        )));
    }
    if a.scale_start.is_some() {
        return Err(CliError::input(format!(
            "--scale-start: --method {} certifies the whole domain and searches its level (only --method quadratic takes a start scale)",
            kind.name()
        )));
    }
    let t0 = std::time::Instant::now();
    let mut opts = central::CentralOptions {
        mode,
        progress: !a.quiet,
        ..central::CentralOptions::for_kind(kind)
    };
    opts.prover.deadline = deadline_after(t0, a.time_limit)?;
    let c = central::run(p, kind, &opts).map_err(|e| {
        if e.contains("time limit") {
            CliError {
                code: 3,
                message: format!(
                    "{e} (--time-limit {}s; no certificate written)",
                    a.time_limit.unwrap_or(0.0)
                ),
            }
        } else {
            CliError::failed(e)
        }
    })?;
    let out = match output {
        Some(o) => o.to_path_buf(),
        None => {
            let dir = path.parent().unwrap_or(Path::new("."));
            let suffix = if mode == Mode::Exact {
                String::new()
            } else {
                format!("-{}", mode.name())
            };
            dir.join(format!("{}{suffix}.cert.json", kind.name()))
        }
    };
    let r = &c.report;
    let tried: Vec<String> = r
        .tried
        .iter()
        .map(|(c, ok)| format!("{} {}", sig(*c), if *ok { "✓" } else { "✗" }))
        .collect();
    eprintln!(
        "proved {} ({}, {} mode, central): c = {} (face bound {}), eps = {:.3e}, inner ball {}, volume {} of the domain; |K| = {}; leaves {} (N/C/T/O {:?}); levels tried: {}; design {:.2}s, proofs {:.2}s",
        p.name, kind.name(), mode.name(), sig(r.level), sig(r.face_level), r.epsilon, sig(r.inner_ball), sig(r.share),
        sig(r.gain_norm), r.leaves, r.methods, tried.join(", "), r.t_design, r.t_prove
    );
    // Self-check with the independent checker before anything is written.
    let bytes = std::fs::read(path).map_err(|e| CliError::input(e.to_string()))?;
    let t_check = crate::certify::output::check_and_write(&p.file, &bytes, &c.cert.to_json(), &out)
        .map_err(CliError::failed)?;
    eprintln!(
        "checker: VALID in {t_check:.2}s; total {:.2}s; wrote {}",
        t0.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}
