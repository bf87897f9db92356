//! `netlyap report CASE`: the comparison of the seed paper (Jena et al., §IV) redone for one
//! built-in case and written to `docs/results/CASE.md` with its figures beside it.
//!
//! For every method (the paper's DNL and DNCL, the quadratic compositional certificate, and
//! the central baselines QL and QCL) and both models (`linearized`: the paper's model with
//! the coupling u = My; `exact`: the true network), the report
//!
//! 1. certifies afresh under a time budget (so every time in the table is measured by this
//!    command), replays the certificate with the checker, and compares its bytes with the
//!    committed certificate `certificates/CASE/NAME.cert.json` (NAME = method, with
//!    `-linearized` for the paper's model);
//! 2. draws the **committed** certificates, each replayed by the checker first (a region
//!    that does not check is not drawn), on the paper's projection plane, with the basin of
//!    the uncontrolled network on that plane (simulated) underneath;
//! 3. redraws the paper's Fig. 3 (V and V̇ of DNCL and DNL on the plane, V̇ along the true
//!    network) and its trajectory figures 8 and 9 (DNL against DNCL from the paper's initial
//!    states), and
//! 4. states the paper's claims for the case, each with one sentence: reproduced, exceeded,
//!    or not reproduced and why, from the measured figures.
//!
//! Nothing here is a claim of its own: the claims are the certificates'; the basin, the
//! shares and the trajectories are measurements (see `basin.rs`).

use std::fmt::Write as _;
use std::path::PathBuf;

use rayon::prelude::*;

use crate::certify::Mode;
use crate::model::cases;
use crate::model::network::{Coupling, Gains, Network};
use crate::model::problem::Problem;
use crate::tools::basin::{read_any_certificate, Fate, RegionF64, Simulator};
use crate::tools::bench::{run_one, BenchOk};
use crate::tools::cli::{sig, CliError};
use crate::tools::plot::{self, HeatPanel, RegionGrid};
use crate::tools::simulate::{self, SimOptions, Trajectory};

/// The methods of the report, in the table's order.
pub const METHODS: [&str; 7] = ["dncl", "dnl", "quadratic", "cncl", "cnl", "qcl", "ql"];

/// Options of `netlyap report`.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// Methods (a subset of [`METHODS`]).
    pub methods: Vec<String>,
    /// Budget of each certify run, seconds.
    pub time_limit: f64,
    /// Uniform samples of the domain for each closed loop's basin estimate.
    pub basin_samples: usize,
    /// Grid points per axis of the figures.
    pub grid: usize,
    /// Where the committed certificates are (default `certificates/CASE`).
    pub cert_dir: PathBuf,
    /// Where the report and its figures go (default `docs/results`).
    pub out_dir: PathBuf,
}

/// What the paper says about one case (§IV), for the comparison.
struct Paper {
    /// Section and figure of the region comparison.
    where_: &'static str,
    /// The projection plane (state names of the problem) and how the paper writes it.
    plane: (&'static str, &'static str, &'static str),
    /// The paper's outer ADMM iterations (η = 10⁻⁶) and training samples.
    admm_iterations: usize,
    /// The paper's verification set (SMT): the annulus ε_l ≤ |x|² ≤ ε_u of its model.
    annulus: (f64, f64),
    samples: usize,
    /// The paper's region claims: (text, kind).
    claims: &'static [(&'static str, Claim)],
    /// The trajectory figure: (figure, x(0), noise).
    trajectory: Option<(&'static str, &'static [f64], bool)>,
    /// Table IV training times (DNL, DNCL), seconds.
    table_iv: Option<(f64, f64)>,
}

/// A claim of the paper about certified regions, checked against the measured shares.
#[derive(Clone, Copy)]
enum Claim {
    /// Every method of the first list has a larger region than every one of the second.
    Larger(&'static [&'static str], &'static [&'static str]),
    /// The two regions are comparable (within a factor 1.5 in volume).
    Comparable(&'static str, &'static str),
    /// The paper's verification of these methods did not converge: reproduced if they do
    /// not certify here within the budget, exceeded if they do.
    NoConvergence(&'static [&'static str]),
}

fn paper(case: &str) -> Option<Paper> {
    Some(match case {
        "mg3" => Paper {
            where_: "§IV-A, Fig. 4",
            plane: ("d1", "d2", "Δδ₁–Δδ₂ with Δδ₃ = 0"),
            admm_iterations: 3,
            annulus: (0.05, 0.8),
            samples: 2000,
            claims: &[
                (
                    "(i) the RoAs of DNCL and DNL are significantly larger than those of QCL and QL",
                    Claim::Larger(&["dncl", "dnl"], &["qcl", "ql"]),
                ),
                (
                    "(ii) the RoA of DNCL is slightly larger than that of DNL",
                    Claim::Larger(&["dncl"], &["dnl"]),
                ),
                (
                    "the RoAs of DNCL and DNL are smaller than those of the centralised CNCL and CNL",
                    Claim::Larger(&["cncl", "cnl"], &["dncl", "dnl"]),
                ),
            ],
            trajectory: None,
            table_iv: None,
        },
        "mg4" => Paper {
            where_: "§IV-B, Fig. 5",
            plane: ("e1", "e3", "ΔE₁–ΔE₃ with ΔE₂ = ΔE₄ = 0"),
            admm_iterations: 4,
            annulus: (0.06, 0.7),
            samples: 2000,
            claims: &[
                (
                    "(i) DNCL has a larger RoA than QCL and QL",
                    Claim::Larger(&["dncl"], &["qcl", "ql"]),
                ),
                (
                    "(ii) DNL's RoA is larger than QL's",
                    Claim::Larger(&["dnl"], &["ql"]),
                ),
                (
                    "(ii) DNL's RoA is comparable with QCL's",
                    Claim::Comparable("dnl", "qcl"),
                ),
                (
                    "(iii) DNCL has a larger RoA than DNL",
                    Claim::Larger(&["dncl"], &["dnl"]),
                ),
                (
                    "the SMT verification of CNL and CNCL did not converge",
                    Claim::NoConvergence(&["cnl", "cncl"]),
                ),
            ],
            trajectory: Some(("Fig. 9", &[0.35, -0.35, 0.25, -0.25], true)),
            table_iv: None,
        },
        "ieee123" => Paper {
            where_: "§IV-C, Fig. 7",
            plane: ("dl3", "e5", "Δδ₃–ΔE₅ with the other states 0"),
            admm_iterations: 4,
            annulus: (0.06, 0.6),
            samples: 4000,
            claims: &[
                (
                    "the RoA of DNCL is larger than that of DNL",
                    Claim::Larger(&["dncl"], &["dnl"]),
                ),
                (
                    "the RoAs of QCL and QL are significantly smaller (barely visible) than those of DNCL and DNL",
                    Claim::Larger(&["dncl", "dnl"], &["qcl", "ql"]),
                ),
                (
                    "the SMT verification of CNCL and CNL failed to converge even after a long time",
                    Claim::NoConvergence(&["cncl", "cnl"]),
                ),
            ],
            trajectory: Some((
                "Fig. 8",
                &[0.65, -0.65, -0.6, 0.3, -0.5, 0.65, 0.2, -0.2, 0.7, 0.4],
                false,
            )),
            table_iv: Some((1679.0, 1383.42)),
        },
        _ => return None,
    })
}

/// The committed certificate's file name of a method in a mode.
fn cert_name(method: &str, mode: Mode) -> String {
    match mode {
        Mode::Exact => format!("{method}.cert.json"),
        m => format!("{method}-{}.cert.json", m.name()),
    }
}

/// One (method, model) of the report.
struct Row {
    method: String,
    mode: Mode,
    /// The fresh run: its figures, or why it did not prove.
    fresh: Result<BenchOk, String>,
    /// Seconds of the fresh run.
    secs: f64,
    /// The committed certificate: its path (relative to the repository) and, if present,
    /// whether the fresh one has the same bytes and whether the checker accepts it.
    committed: PathBuf,
    committed_state: Committed,
    /// The committed region (drawn), when it checks.
    region: Option<RegionF64>,
}

#[derive(Clone, Debug, PartialEq)]
enum Committed {
    Absent,
    /// Checked VALID; the fresh certificate has the same bytes (or not).
    Valid {
        identical: bool,
    },
    /// The checker rejects it (its message).
    Rejected(String),
}

impl Row {
    /// The share of D of the committed region (or of the fresh run's), for the claims.
    fn share(&self) -> Option<f64> {
        match (&self.fresh, &self.committed_state) {
            (Ok(o), _) => Some(o.vol),
            (Err(_), Committed::Valid { .. }) => None,
            _ => None,
        }
    }
}

/// `netlyap report CASE`.
pub fn report(case: &str, o: &ReportOptions) -> Result<(), CliError> {
    let text =
        cases::builtin(case).ok_or_else(|| CliError::input(format!("unknown case `{case}`")))?;
    let paper = paper(case).ok_or_else(|| {
        CliError::input(format!(
            "`{case}`: the report covers the paper's cases mg3, mg4 and ieee123"
        ))
    })?;
    for m in &o.methods {
        if !METHODS.contains(&m.as_str()) {
            return Err(CliError::input(format!(
                "--methods: unknown method `{m}` (expected {})",
                METHODS.join(", ")
            )));
        }
    }
    let p = Problem::from_str(&text, case)?;
    let committed_problem = o.cert_dir.join("problem.toml");
    match std::fs::read_to_string(&committed_problem) {
        Ok(t) if t == text => {}
        Ok(_) => {
            return Err(CliError::input(format!(
                "{}: differs from the built-in case {case} (the committed certificates are about another problem)",
                committed_problem.display()
            )))
        }
        Err(e) => {
            return Err(CliError::input(format!(
                "{}: {e}",
                committed_problem.display()
            )))
        }
    }
    std::fs::create_dir_all(&o.out_dir)
        .map_err(|e| CliError::failed(format!("cannot create {}: {e}", o.out_dir.display())))?;
    let t_all = std::time::Instant::now();
    let mut basins: Vec<(String, Gains, f64)> = Vec::new();
    let mut rows = Vec::new();
    for mode in [Mode::Linearized, Mode::Exact] {
        for method in METHODS.iter().filter(|m| o.methods.iter().any(|x| x == *m)) {
            eprintln!("report: {case} {} {method} ...", mode.name());
            let t0 = std::time::Instant::now();
            let fresh = run_one(
                case,
                &p,
                &text,
                mode,
                method,
                Some(o.time_limit),
                &mut basins,
                o.basin_samples,
                &crate::methods::MethodArgs::default(),
            )?;
            let secs = t0.elapsed().as_secs_f64();
            let committed = o.cert_dir.join(cert_name(method, mode));
            let (state, region) = match std::fs::read_to_string(&committed) {
                Err(_) => (Committed::Absent, None),
                Ok(json) => {
                    match crate::certify::output::self_check(case, text.as_bytes(), &json) {
                        Err(e) => (Committed::Rejected(e), None),
                        Ok(_) => {
                            let cert = read_any_certificate(&committed).map_err(CliError::input)?;
                            let r = RegionF64::of_any(&p, &cert).map_err(CliError::input)?;
                            let identical = fresh.as_ref().is_ok_and(|f| f.json == json);
                            (Committed::Valid { identical }, Some(r))
                        }
                    }
                }
            };
            rows.push(Row {
                method: method.to_string(),
                mode,
                fresh,
                secs,
                committed,
                committed_state: state,
                region,
            });
        }
    }
    let (ix, iy) = plane_indices(&p, paper.plane)?;
    let mut md = String::new();
    let fig_regions = draw_regions(case, &p, &paper, &rows, (ix, iy), o)?;
    let fig_lyap = draw_lyapunov(case, &p, &paper, &rows, (ix, iy), o)?;
    let traj = draw_trajectories(case, &p, &paper, &rows, o)?;
    write_markdown(
        &mut md,
        case,
        &p,
        &paper,
        &rows,
        &basins,
        o,
        &fig_regions,
        fig_lyap.as_deref(),
        traj.as_ref(),
    );
    let _ = writeln!(
        md,
        "\n*Written by `netlyap report {case}` in {:.0} s.*",
        t_all.elapsed().as_secs_f64()
    );
    let out = o.out_dir.join(format!("{case}.md"));
    crate::tools::cli::emit(Some(&out), &md)?;
    eprintln!("wrote {}", out.display());
    Ok(())
}

fn plane_indices(p: &Problem, plane: (&str, &str, &str)) -> Result<(usize, usize), CliError> {
    let names = p.state_names();
    let find = |n: &str| {
        names
            .iter()
            .position(|s| s == n)
            .ok_or_else(|| CliError::failed(format!("the case has no state {n}")))
    };
    Ok((find(plane.0)?, find(plane.1)?))
}

/// The domain D's interval of stacked state k.
fn domain_of(p: &Problem, k: usize) -> (f64, f64) {
    let mut off = 0;
    for nd in &p.nodes {
        if k < off + nd.states.len() {
            let [l, h] = &nd.domain[k - off];
            return (
                num_traits::ToPrimitive::to_f64(l).unwrap_or(-1.0),
                num_traits::ToPrimitive::to_f64(h).unwrap_or(1.0),
            );
        }
        off += nd.states.len();
    }
    (-1.0, 1.0)
}

fn axis(lo: f64, hi: f64, g: usize) -> Vec<f64> {
    (0..g)
        .map(|k| lo + (hi - lo) * k as f64 / (g - 1) as f64)
        .collect()
}

/// The figures of the certified regions, one per model: returns the (model, stem, drawn
/// certificates) of each figure written.
fn draw_regions(
    case: &str,
    p: &Problem,
    paper: &Paper,
    rows: &[Row],
    (ix, iy): (usize, usize),
    o: &ReportOptions,
) -> Result<Vec<(Mode, String, Vec<PathBuf>)>, CliError> {
    let n = p.n_states();
    let ((xl, xh), (yl, yh)) = (domain_of(p, ix), domain_of(p, iy));
    let g = o.grid.clamp(10, 400);
    let (xs, ys) = (axis(xl, xh, g), axis(yl, yh, g));
    let point = |a: f64, b: f64| {
        let mut x = vec![0.0; n];
        x[ix] = a;
        x[iy] = b;
        x
    };
    let mut out = Vec::new();
    for mode in [Mode::Linearized, Mode::Exact] {
        let drawn: Vec<&Row> = rows
            .iter()
            .filter(|r| r.mode == mode && r.region.is_some())
            .collect();
        if drawn.is_empty() {
            continue;
        }
        // The basin underneath: the uncontrolled network (K = 0) of the model, simulated
        // from every grid point of the plane.
        let coupling = match mode {
            Mode::Linearized => match drawn.iter().find_map(|r| r.region.as_ref()?.model()) {
                Some(m) => Coupling::Linear(m.clone()),
                None => Coupling::True,
            },
            _ => Coupling::True,
        };
        eprintln!(
            "report: {case}: basin on the plane ({g}×{g} simulations, {}) ...",
            mode.name()
        );
        let sim = Simulator::with_coupling(p, &None, &coupling).map_err(CliError::failed)?;
        let inside: Vec<Vec<bool>> = xs
            .par_iter()
            .map(|&a| {
                ys.iter()
                    .map(|&b| matches!(sim.run(&point(a, b), &[], None).0, Fate::Converged(_)))
                    .collect()
            })
            .collect();
        let share = inside.iter().flatten().filter(|b| **b).count() as f64 / (g * g) as f64;
        let grid = RegionGrid {
            x: xs.clone(),
            y: ys.clone(),
            inside,
        };
        let rmax = 2.0 * (xh - xl).max(yh - yl);
        let contours: Vec<(String, Vec<(f64, f64)>)> = drawn
            .iter()
            .map(|r| {
                let reg = r.region.as_ref().expect("filtered");
                (r.method.to_uppercase(), reg.boundary(p, ix, iy, rmax))
            })
            .collect();
        let stem = format!("{case}-regions-{}", mode.name());
        let model = match mode {
            Mode::Linearized => "the paper's linearised model",
            _ => "the true network",
        };
        let title = format!(
            "{case}: certified regions on {}, {model}",
            paper.plane.2.split(" with").next().unwrap_or("")
        );
        plot::plot_region(
            &o.out_dir.join(&stem),
            &title,
            paper.plane.0,
            paper.plane.1,
            &grid,
            &format!(
                "converges (K = 0, simulated): {:.0}% of the plane",
                100.0 * share
            ),
            Some([xl, xh, yl, yh]),
            &contours,
        )
        .map_err(|e| CliError::failed(format!("cannot plot: {e}")))?;
        out.push((
            mode,
            stem,
            drawn.iter().map(|r| r.committed.clone()).collect(),
        ));
    }
    Ok(out)
}

/// Fig. 3 of the paper: V and V̇ (along the true network with the certificate's gains) of
/// DNCL and DNL on the plane, from the committed true-network certificates.
fn draw_lyapunov(
    case: &str,
    p: &Problem,
    paper: &Paper,
    rows: &[Row],
    (ix, iy): (usize, usize),
    o: &ReportOptions,
) -> Result<Option<String>, CliError> {
    let pick = |m: &str| {
        rows.iter()
            .find(|r| r.method == m && r.mode == Mode::Exact)
            .and_then(|r| r.region.as_ref())
    };
    let (Some(dncl), Some(dnl)) = (pick("dncl"), pick("dnl")) else {
        return Ok(None);
    };
    let n = p.n_states();
    let ((xl, xh), (yl, yh)) = (domain_of(p, ix), domain_of(p, iy));
    let g = o.grid.clamp(10, 400);
    let (xs, ys) = (axis(xl, xh, g), axis(yl, yh, g));
    let mut panels = Vec::new();
    for (name, r) in [("DNCL", dncl), ("DNL", dnl)] {
        let net = Network::new(p, r.gains(), &Coupling::True).map_err(CliError::failed)?;
        let v = |x: &[f64]| r.value(p, x);
        let vdot = |x: &[f64]| {
            let mut f = vec![0.0; n];
            net.eval(x, &mut f);
            let mut d = 0.0;
            for k in 0..n {
                let h = 1e-6 * (1.0 + x[k].abs());
                let (mut a, mut b) = (x.to_vec(), x.to_vec());
                a[k] += h;
                b[k] -= h;
                d += (v(&a) - v(&b)) / (2.0 * h) * f[k];
            }
            d
        };
        let point = |a: f64, b: f64| {
            let mut x = vec![0.0; n];
            x[ix] = a;
            x[iy] = b;
            x
        };
        let zv: Vec<Vec<f64>> = xs
            .iter()
            .map(|&a| ys.iter().map(|&b| v(&point(a, b))).collect())
            .collect();
        let zd: Vec<Vec<f64>> = xs
            .iter()
            .map(|&a| ys.iter().map(|&b| vdot(&point(a, b))).collect())
            .collect();
        panels.push((name, zv, zd));
    }
    let mut hp = Vec::new();
    // The paper's order: (a) V of DNCL, (b) V of DNL, (c) V̇ of DNCL, (d) V̇ of DNL.
    for (k, (name, zv, _)) in panels.iter().enumerate() {
        hp.push(HeatPanel {
            title: format!("({}) V of {name}", ['a', 'b'][k]),
            x: xs.clone(),
            y: ys.clone(),
            z: zv.clone(),
        });
    }
    for (k, (name, _, zd)) in panels.iter().enumerate() {
        hp.push(HeatPanel {
            title: format!("({}) dV/dt of {name}, true network", ['c', 'd'][k]),
            x: xs.clone(),
            y: ys.clone(),
            z: zd.clone(),
        });
    }
    let stem = format!("{case}-lyapunov");
    plot::plot_heatmaps(
        &o.out_dir.join(&stem),
        &format!("{case}: V and dV/dt on {}", paper.plane.2),
        paper.plane.0,
        paper.plane.1,
        &hp,
    )
    .map_err(|e| CliError::failed(format!("cannot plot: {e}")))?;
    Ok(Some(stem))
}

/// The trajectory figure: its stem, the DNCL certificate whose gains were used, and the
/// settling times (DNL, DNCL; `None`: not settled by the end).
struct TrajFig {
    stem: String,
    figure: &'static str,
    gains_from: PathBuf,
    settle: (Option<f64>, Option<f64>),
    t_end: f64,
    noise: bool,
}

/// A deterministic perturbation: uniform in ±a per state, from a small LCG.
fn noise(seed: &mut u64, n: usize, a: f64) -> Vec<f64> {
    (0..n)
        .map(|_| {
            *seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let u = (*seed >> 11) as f64 / (1u64 << 53) as f64;
            a * (2.0 * u - 1.0)
        })
        .collect()
}

/// Simulate the true network with `gains` from `x0` to `t_end`; with `kicks`, the state is
/// perturbed by the same noise every second up to t_end/2.
fn trajectory(
    p: &Problem,
    gains: &Gains,
    x0: &[f64],
    t_end: f64,
    kicks: bool,
) -> Result<Trajectory, String> {
    let net = Network::new(p, gains, &Coupling::True)?;
    let dt = 0.01;
    let rhs = |_t: f64, x: &[f64], dx: &mut [f64]| net.eval(x, dx);
    if !kicks {
        let o = SimOptions {
            t_end,
            output_dt: dt,
            ..SimOptions::default()
        };
        return simulate::simulate(rhs, x0, &o).map_err(|e| e.to_string());
    }
    let mut seed = 1u64;
    let mut all = Trajectory {
        t: vec![],
        x: vec![],
    };
    let mut x = x0.to_vec();
    let mut t0 = 0.0;
    let seg = 1.0f64;
    while t0 < t_end - 1e-9 {
        let o = SimOptions {
            t_end: seg.min(t_end - t0),
            output_dt: dt,
            ..SimOptions::default()
        };
        let tr = simulate::simulate(rhs, &x, &o).map_err(|e| e.to_string())?;
        let skip = usize::from(!all.t.is_empty());
        for (t, xs) in tr.t.iter().zip(&tr.x).skip(skip) {
            all.t.push(t0 + t);
            all.x.push(xs.clone());
        }
        x = tr.x.last().cloned().unwrap_or(x);
        t0 += o.t_end;
        if t0 <= 0.5 * t_end {
            for (v, e) in x.iter_mut().zip(noise(&mut seed, x0.len(), 0.02)) {
                *v += e;
            }
            // The kick shows as a jump at the same time.
            all.t.push(t0);
            all.x.push(x.clone());
        }
    }
    Ok(all)
}

/// The last time |x|∞ exceeds 2% of |x(0)|∞ (None: it still does at the end).
fn settling_time(tr: &Trajectory) -> Option<f64> {
    let n0 = tr.x.first()?.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let tol = 0.02 * n0;
    let last =
        tr.x.iter()
            .rposition(|x| x.iter().any(|v| !v.is_finite() || v.abs() > tol))?;
    if last + 1 == tr.x.len() {
        None
    } else {
        Some(tr.t[last])
    }
}

fn draw_trajectories(
    case: &str,
    p: &Problem,
    paper: &Paper,
    rows: &[Row],
    o: &ReportOptions,
) -> Result<Option<TrajFig>, CliError> {
    let Some((figure, x0, kicks)) = paper.trajectory else {
        return Ok(None);
    };
    // DNCL's gains: the true-network certificate if there is one, else the paper's model's.
    let dncl = [Mode::Exact, Mode::Linearized].iter().find_map(|&m| {
        rows.iter()
            .find(|r| r.method == "dncl" && r.mode == m && r.region.is_some())
    });
    let Some(dncl) = dncl else {
        return Ok(None);
    };
    let gains = dncl.region.as_ref().expect("found").gains().clone();
    let t_end = if kicks { 10.0 } else { 20.0 };
    let a = trajectory(p, &None, x0, t_end, kicks).map_err(CliError::failed)?;
    let b = trajectory(p, &gains, x0, t_end, kicks).map_err(CliError::failed)?;
    let stem = format!("{case}-trajectories");
    let names = p.state_names();
    plot::plot_trajectory_panels(
        &o.out_dir.join(&stem),
        &format!(
            "{case}: true network from the paper's x(0){}",
            if kicks { ", perturbed every 1 s" } else { "" }
        ),
        &names,
        &[
            ("DNL (no secondary control)".to_string(), &a),
            (
                format!(
                    "DNCL (gains of {})",
                    dncl.committed
                        .file_name()
                        .map_or(String::new(), |f| f.to_string_lossy().into_owned())
                ),
                &b,
            ),
        ],
    )
    .map_err(|e| CliError::failed(format!("cannot plot: {e}")))?;
    Ok(Some(TrajFig {
        stem,
        figure,
        gains_from: dncl.committed.clone(),
        settle: (settling_time(&a), settling_time(&b)),
        t_end,
        noise: kicks,
    }))
}

/// The verdict on one region claim in one model.
fn verdict(rows: &[Row], mode: Mode, claim: Claim) -> String {
    let share = |m: &str| {
        rows.iter()
            .find(|r| r.method == m && r.mode == mode)
            .map(|r| (r.share(), r.fresh.as_ref().err().cloned()))
    };
    let show = |m: &str| match share(m) {
        Some((Some(s), _)) => format!("{} {}", m.to_uppercase(), sig(s)),
        Some((None, _)) => format!("{} not certified", m.to_uppercase()),
        None => format!("{} not run", m.to_uppercase()),
    };
    match claim {
        Claim::NoConvergence(ms) => {
            let figures: Vec<String> = ms.iter().map(|m| show(m)).collect();
            let certified = ms.iter().any(|m| share(m).is_some_and(|s| s.0.is_some()));
            let run = ms.iter().all(|m| share(m).is_some());
            match (run, certified) {
                (false, _) => format!("not checked: {}", figures.join(", ")),
                (true, true) => format!(
                    "exceeded: the same prover certifies here ({}; the budget is per run, see the table)",
                    figures.join(", ")
                ),
                (true, false) => format!(
                    "reproduced: not certified within the budget here either ({})",
                    figures.join(", ")
                ),
            }
        }
        Claim::Larger(a, b) => {
            let get = |m: &str| share(m).and_then(|s| s.0);
            let all: Vec<String> = a.iter().chain(b.iter()).map(|m| show(m)).collect();
            let figures = all.join(", ");
            if a.iter().any(|m| get(m).is_none()) {
                return format!("not reproduced: {figures}");
            }
            let lo_a = a
                .iter()
                .filter_map(|m| get(m))
                .fold(f64::INFINITY, f64::min);
            let hi_b = b.iter().filter_map(|m| get(m)).fold(0.0f64, f64::max);
            if lo_a > hi_b {
                let f = if hi_b > 0.0 {
                    lo_a / hi_b
                } else {
                    f64::INFINITY
                };
                if f.is_finite() {
                    format!("reproduced ({figures}; ×{f:.2})")
                } else {
                    format!("reproduced ({figures})")
                }
            } else {
                format!("not reproduced ({figures})")
            }
        }
        Claim::Comparable(a, b) => match (share(a).and_then(|s| s.0), share(b).and_then(|s| s.0)) {
            (Some(x), Some(y)) => {
                let r = x / y;
                if (1.0 / 1.5..=1.5).contains(&r) {
                    format!("reproduced ({}, {}; ratio {r:.2})", show(a), show(b))
                } else if r > 1.5 {
                    format!("exceeded ({}, {}; ratio {r:.2})", show(a), show(b))
                } else {
                    format!("not reproduced ({}, {}; ratio {r:.2})", show(a), show(b))
                }
            }
            _ => format!("not reproduced: {}, {}", show(a), show(b)),
        },
    }
}

#[allow(clippy::too_many_arguments)]
fn write_markdown(
    md: &mut String,
    case: &str,
    p: &Problem,
    paper: &Paper,
    rows: &[Row],
    basins: &[(String, Gains, f64)],
    o: &ReportOptions,
    regions: &[(Mode, String, Vec<PathBuf>)],
    lyap: Option<&str>,
    traj: Option<&TrajFig>,
) {
    let _ = writeln!(md, "# {case}: the paper's comparison ({})\n", paper.where_);
    let _ = writeln!(
        md,
        "{}. Every method is certified afresh by this command in both models (the paper's \
         linearised coupling u = My, and the true network), under a budget of {} s per run, \
         replayed by the independent checker, and compared with the committed certificate. \
         D = ΠD_i is the problem's domain; \"share of D\" is vol(Ω_c)/vol(D) (Monte Carlo in \
         an ellipsoid containing Ω_c for the compositional certificates, exact for the \
         central ones); the basin of each closed loop (K = 0, or the certificate's gains) is \
         the share of {} uniform points of D from which the true network converges in \
         simulation (`netlyap basin`).\n",
        p.description.trim_end_matches('.'),
        o.time_limit,
        o.basin_samples
    );
    let _ = writeln!(
        md,
        "| method | model | certified | share of D | share of the basin | inner ball | c | ε | leaves | ADMM it. (residual, η = 1e-6 reached) | time s | checker s | committed certificate |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for r in rows {
        let model = match r.mode {
            Mode::Exact => "true network",
            _ => "linearised (paper)",
        };
        let file = r
            .committed
            .file_name()
            .map_or(String::new(), |f| f.to_string_lossy().into_owned());
        let committed = match &r.committed_state {
            Committed::Absent => "none".to_string(),
            Committed::Valid { identical: true } => {
                format!("`{file}`: VALID, reproduced byte for byte")
            }
            Committed::Valid { identical: false } => {
                format!("`{file}`: VALID, **not reproduced** by this run")
            }
            Committed::Rejected(e) => format!("`{file}`: **rejected**: {}", e.replace('|', "/")),
        };
        match &r.fresh {
            Ok(b) => {
                let of_basin = if b.basin.is_nan() {
                    "–".to_string()
                } else {
                    sig(b.vol / b.basin.max(1e-300))
                };
                let admm = if b.admm == "–" {
                    "–".to_string()
                } else {
                    format!("{} ({})", b.admm, b.admm_detail)
                };
                let _ = writeln!(
                    md,
                    "| {} | {model} | yes | {} | {of_basin} | {} | {} | {:.2e} | {} | {admm} | {:.1} | {:.2} | {committed} |",
                    r.method.to_uppercase(),
                    sig(b.vol),
                    sig(b.inner_ball),
                    sig(b.level),
                    b.epsilon,
                    b.leaves,
                    b.total,
                    b.check,
                );
            }
            Err(e) => {
                let why = e
                    .strip_prefix("not proved: ")
                    .unwrap_or(e)
                    .replace('|', "/");
                let _ = writeln!(
                    md,
                    "| {} | {model} | **no**: {why} (budget {} s) |  |  |  |  |  |  |  | {:.1} |  | {committed} |",
                    r.method.to_uppercase(),
                    o.time_limit,
                    r.secs
                );
            }
        }
    }
    let mut bs: Vec<String> = Vec::new();
    for r in rows {
        let Some(reg) = &r.region else { continue };
        let Some((_, _, b)) = basins.iter().find(|(_, g, _)| g == reg.gains()) else {
            continue;
        };
        let who = if reg.gains().is_none() {
            "K = 0".to_string()
        } else {
            format!(
                "the gains of {} ({})",
                r.method.to_uppercase(),
                r.mode.name()
            )
        };
        let item = format!("{who}: {b:.4}");
        if !bs.contains(&item) {
            bs.push(item);
        }
    }
    if !bs.is_empty() {
        let _ = writeln!(
            md,
            "\nBasin estimates (share of D from which the true network converges), per closed loop: {}.",
            bs.join("; ")
        );
    }
    let _ = writeln!(
        md,
        "\nCNL and CNCL: one neural V = |W2 tanh(W1 x)|² + xᵀPx for the whole network \
         (h = {}, m = {}), trained centrally on the paper's sample count (plus a fifth near the \
         origin) to decrease on its target set, exceed its level on the faces of D and stay \
         below it inside; CNCL trains a gain v = Kx with it, from the LQR gain. Proved by the \
         same prover: one (Z2) tree over D and one (Z3') tree per face of D. The paper reports \
         them larger than DNL/DNCL on case I and not converging on cases II and III.\n",
        crate::certify::cnl::HIDDEN,
        crate::certify::cnl::OUTPUTS
    );
    // Figures.
    let _ = writeln!(md, "## Certified regions on the paper's plane\n");
    let _ = writeln!(
        md,
        "Projection on {} (the paper's plane). Filled: the points of the plane from which the \
         uncontrolled network of the model converges in simulation (the basin underneath); \
         lines: the boundary of each committed certificate's Ω_c on the plane; rectangle: D.\n",
        paper.plane.2
    );
    for (mode, stem, drawn) in regions {
        let model = match mode {
            Mode::Exact => "true network",
            _ => "the paper's linearised model",
        };
        let _ = writeln!(
            md,
            "![{case} regions, {model}]({stem}.png) ([SVG]({stem}.svg))\n"
        );
        let list: Vec<String> = drawn.iter().map(|d| format!("`{}`", d.display())).collect();
        let _ = writeln!(md, "Regions drawn from: {}\n", list.join(", "));
    }
    if regions.is_empty() {
        let _ = writeln!(md, "No committed certificate checks: nothing is drawn.\n");
    }
    if let Some(stem) = lyap {
        let _ = writeln!(
            md,
            "## V and V̇ (the paper's Fig. 3)\n\n![{case} V and dV/dt]({stem}.png) ([SVG]({stem}.svg))\n\n\
             From the committed true-network certificates `dncl.cert.json` and `dnl.cert.json`; \
             V̇ = ∇V·F along the true network with the certificate's gains (central \
             differences, f64: a picture, not a proof). The paper shows the same on case I and \
             says V > 0, V̇ < 0 over the domain; here V̇ < 0 is proved on Ω_c only (the \
             certificate), and the panels show where it holds beyond.\n"
        );
    }
    if let Some(t) = traj {
        let _ = writeln!(
            md,
            "## Trajectories (the paper's {})\n\n![{case} trajectories]({}.png) ([SVG]({}.svg))\n",
            t.figure, t.stem, t.stem
        );
        let s = |v: Option<f64>| {
            v.map_or(format!("not settled by t = {}", t.t_end), |v| {
                format!("{v:.2} s")
            })
        };
        let _ = writeln!(
            md,
            "The true network from the paper's x(0) (stacked as x = [x₁ᵀ, …, x_nᵀ]ᵀ){}; DNCL \
             uses the gains of `{}`. Settling time (|x|∞ ≤ 2 % of |x(0)|∞ from then on): DNL \
             {}, DNCL {}.\n",
            if t.noise {
                ", kicked by the same uniform noise of ±0.02 per state every second up to t = 5 s"
            } else {
                ""
            },
            t.gains_from.display(),
            s(t.settle.0),
            s(t.settle.1)
        );
    }
    // Claims.
    let _ = writeln!(md, "## The paper's claims\n");
    let _ = writeln!(
        md,
        "The paper's regions are claims about its linearised model; each claim is read \
         against both models.\n"
    );
    for (text, claim) in paper.claims {
        let _ = writeln!(
            md,
            "- *{text}.* Linearised model: {}. True network: {}.",
            verdict(rows, Mode::Linearized, *claim),
            verdict(rows, Mode::Exact, *claim)
        );
    }
    let admm: Vec<String> = rows
        .iter()
        .filter_map(|r| {
            let b = r.fresh.as_ref().ok()?;
            (b.admm != "–").then(|| {
                let samples = serde_json::from_str::<serde_json::Value>(&b.json)
                    .ok()
                    .and_then(|v| v["meta"]["samples"].as_u64())
                    .map_or(String::new(), |n| format!(", {n} samples per piece"));
                format!(
                    "{} ({}): {} ({}{samples})",
                    r.method.to_uppercase(),
                    r.mode.name(),
                    b.admm,
                    b.admm_detail
                )
            })
        })
        .collect();
    let _ = writeln!(
        md,
        "- *The algorithm converged in {} outer iterations (η = 10⁻⁶), with {} training samples.* \
         Here, ADMM iterations (final residual, η reached): {}. Our ADMM stops at η = 10⁻⁶ or at \
         its budget of 8 iterations (or earlier when the residual stalls); the η rule on \
         Σ‖R_i − Z_i‖_F is the paper's, but our R_i live on the prover's samples of each piece, \
         so the residual scale differs from the paper's.",
        paper.admm_iterations,
        paper.samples,
        if admm.is_empty() {
            "no neural run proved".to_string()
        } else {
            admm.join("; ")
        }
    );
    let (lo, hi) = paper.annulus;
    let mut per_model = Vec::new();
    for mode in [Mode::Linearized, Mode::Exact] {
        let best = rows
            .iter()
            .filter(|r| r.mode == mode && (r.method == "dnl" || r.method == "dncl"))
            .filter_map(|r| Some((r.method.to_uppercase(), r.fresh.as_ref().ok()?.inner_ball)))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        let model = match mode {
            Mode::Exact => "True network",
            _ => "Linearised model",
        };
        per_model.push(match best {
            Some((m, r)) if r * r >= hi => format!(
                "{model}: exceeded ({m}'s Ω_c contains the ball |x|² ≤ {}, origin included)",
                sig(r * r)
            ),
            Some((m, r)) => format!(
                "{model}: not reached ({m}'s Ω_c contains the ball |x|² ≤ {} only)",
                sig(r * r)
            ),
            None => format!("{model}: not reproduced (no DNL/DNCL certificate)"),
        });
    }
    let _ = writeln!(
        md,
        "- *The paper verifies its V on the annulus {lo} ≤ |x|² ≤ {hi} of its linearised model \
         (SMT, the origin excluded).* {}.",
        per_model.join(". ")
    );
    if let Some(t) = traj {
        let v = match t.settle {
            (Some(a), Some(b)) if b < a => format!("reproduced (DNCL {b:.2} s, DNL {a:.2} s)"),
            (None, Some(b)) => format!("reproduced (DNCL {b:.2} s, DNL not settled)"),
            (Some(a), Some(b)) => format!("not reproduced (DNCL {b:.2} s, DNL {a:.2} s)"),
            _ => "not reproduced (DNCL not settled)".to_string(),
        };
        let _ = writeln!(
            md,
            "- *{}: the secondary controller (DNCL) {}.* {v}.",
            t.figure,
            if t.noise {
                "suppresses the disturbance, a smoother trajectory"
            } else {
                "stabilises the system faster than DNL"
            }
        );
    }
    if let Some((dnl, dncl)) = paper.table_iv {
        let ours = |m: &str| {
            rows.iter()
                .filter(|r| r.method == m)
                .map(|r| {
                    format!(
                        "{} {:.1} s{}",
                        r.mode.name(),
                        r.secs,
                        if r.fresh.is_ok() { "" } else { " (not proved)" }
                    )
                })
                .collect::<Vec<_>>()
                .join(", ")
        };
        let _ = writeln!(
            md,
            "- *Table IV: training time DNL {dnl} s, DNCL {dncl} s; CNL and CNCL did not \
             finish.* Here, end to end (synthesis, proofs, exact LMI): DNL {}; DNCL {}. \
             Times are not comparable one to one (the paper's is training with SMT \
             verification on its hardware, ours the whole certificate on 2 cores).",
            ours("dnl"),
            ours("dncl")
        );
    }
}
