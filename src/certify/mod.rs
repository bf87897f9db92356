//! The certification pipeline (`netlyap certify`): synthesis (untrusted SDP), rounding to
//! exact rationals, the interval proofs of every condition, the exact network LMI, and the
//! certificate. The result is re-checked by the independent checker before it is written.

pub mod certificate;

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::DMatrix;
use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::{One, Signed, ToPrimitive, Zero};
use rayon::prelude::*;

use crate::certify::certificate::*;
use crate::methods::quadratic::{self, FieldData};
use crate::methods::sdp::{AffExpr, AffMat, Sdp, SymMat};
use crate::model::expr::Tape;
use crate::model::network::{self, Gains};
use crate::model::problem::Problem;
use crate::sound::exact::{
    check_positive_definite, format_rational, ldlt_pivots, min_degree_order, round_dyadic,
};
use crate::sound::interval::Interval;
use crate::sound::prover::{self, ProverOptions, Verdict};
use crate::sound::query::{self, node_box, QBox, Query};
use crate::sound::storage::{mat_from_wire, mat_to_wire, QMat, Storage, StorageF64};

/// Read the gains K_i from a certificate about `problem` (for `simulate --gains-from`).
pub fn gains_from_certificate(problem: &Problem, path: &Path) -> Result<Gains, String> {
    let f = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{f}: cannot read: {e}"))?;
    let cert: Certificate =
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
        let k = mat_from_wire(&c.gain).map_err(|e| format!("{f}: node {} gain: {e}", n.name))?;
        let (r, cols) = (n.secondary.len(), n.outputs.len());
        if k.len() != r || k.iter().any(|row| row.len() != cols) {
            return Err(format!("{f}: node {} gain must be {r}x{cols}", n.name));
        }
        let flat: Vec<f64> = k
            .iter()
            .flatten()
            .map(|q| q.to_f64().unwrap_or(0.0))
            .collect();
        out.push(DMatrix::from_row_slice(r, cols, &flat));
    }
    Ok(Some(out))
}

/// The interconnection mode (DESIGN §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Node inputs are the neighbours' outputs: the true network.
    Exact,
    /// The paper's linearised coupling u = My.
    Linearized,
    /// Coupling-term bounds and S-procedure multipliers: the true network.
    Bounded,
}

impl Mode {
    /// The certificate's name of the mode.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Exact => "exact",
            Mode::Linearized => "linearized",
            Mode::Bounded => "bounded",
        }
    }

    /// Parse a mode name.
    pub fn parse(s: &str) -> Option<Mode> {
        Some(match s {
            "exact" => Mode::Exact,
            "linearized" => Mode::Linearized,
            "bounded" => Mode::Bounded,
            _ => return None,
        })
    }
}

/// Options of a certification run.
#[derive(Clone, Debug)]
pub struct CertifyOptions {
    /// Interconnection mode.
    pub mode: Mode,
    /// Random samples per (C2) field in the SDP.
    pub samples: usize,
    /// Seed of every random choice.
    pub seed: u64,
    /// Number of bisection steps of the box-scale search after the first success.
    pub scale_steps: usize,
    /// Smallest scale tried.
    pub min_scale: f64,
    /// Prover limits.
    pub prover: ProverOptions,
    /// Show progress bars.
    pub progress: bool,
}

impl Default for CertifyOptions {
    fn default() -> Self {
        CertifyOptions {
            mode: Mode::Exact,
            samples: 400,
            seed: 1,
            scale_steps: 5,
            min_scale: 1.0 / 1024.0,
            prover: ProverOptions {
                max_leaves: 60_000,
                ..ProverOptions::default()
            },
            progress: false,
        }
    }
}

/// What a run measured (for the summary and docs/results.md).
#[derive(Clone, Debug, Default)]
pub struct Report {
    /// The certified scale s.
    pub scale: f64,
    /// c.
    pub level: f64,
    /// ε.
    pub epsilon: f64,
    /// Scales tried, with success.
    pub tried: Vec<(f64, bool)>,
    /// Leaves per condition: (c2, c3, c4, c6).
    pub leaves: (usize, usize, usize, usize),
    /// Leaf methods over all trees: (natural, centered, taylor2).
    pub methods: (usize, usize, usize),
    /// Seconds in synthesis (SDPs).
    pub t_synth: f64,
    /// Seconds in interval proofs.
    pub t_prove: f64,
    /// Largest inner ball radius of Ω_c (Euclidean, all states).
    pub inner_ball: f64,
}

fn q(x: i64) -> BigRational {
    BigRational::from_integer(BigInt::from(x))
}

fn dyadic(x: f64, bits: u32) -> BigRational {
    round_dyadic(x, bits).unwrap_or_default()
}

/// Round down (toward −∞) to a multiple of 2^-bits.
pub(crate) fn dyadic_down(x: f64, bits: u32) -> BigRational {
    let s = BigRational::from_integer(BigInt::one() << bits);
    let v = BigRational::from_float(x).unwrap_or_default() * &s;
    v.floor() / s
}

/// Round up (toward +∞) to a multiple of 2^-bits.
fn dyadic_up(x: f64, bits: u32) -> BigRational {
    let s = BigRational::from_integer(BigInt::one() << bits);
    let v = BigRational::from_float(x).unwrap_or_default() * &s;
    v.ceil() / s
}

pub(crate) fn round_sym(m: &DMatrix<f64>, bits: u32) -> QMat {
    let n = m.nrows();
    let mut out = vec![vec![BigRational::zero(); n]; n];
    for i in 0..n {
        for j in i..n {
            let v = dyadic((m[(i, j)] + m[(j, i)]) / 2.0, bits);
            out[i][j] = v.clone();
            out[j][i] = v;
        }
    }
    out
}

fn zeros(r: usize, c: usize) -> QMat {
    vec![vec![BigRational::zero(); c]; r]
}

fn f64m(m: &QMat) -> DMatrix<f64> {
    let r = m.len();
    let c = m.first().map_or(0, Vec::len);
    DMatrix::from_fn(r, c, |i, j| m[i][j].to_f64().unwrap_or(f64::NAN))
}

/// The (C2) pieces of node `i` in exact mode: first the own piece (terms reading only `i`,
/// all of the drift), then one piece per set of other nodes read.
pub fn exact_pieces(problem: &Problem, i: usize) -> Vec<(Vec<usize>, BigRational)> {
    let mut groups: Vec<(Vec<usize>, Vec<usize>)> = vec![(vec![], vec![])];
    for t in problem.terms_feeding(i) {
        let others: Vec<usize> = problem.couplings[t]
            .nodes_read()
            .into_iter()
            .filter(|&k| k != i)
            .collect();
        match groups.iter_mut().find(|g| g.0 == others) {
            Some(g) => g.1.push(t),
            None => groups.push((others, vec![t])),
        }
    }
    groups
        .into_iter()
        .enumerate()
        .map(|(k, (_, terms))| (terms, if k == 0 { q(1) } else { q(0) }))
        .collect()
}

/// Global y positions of the coordinates of an exact-mode piece of node `i`.
pub(crate) fn piece_sel(problem: &Problem, i: usize, terms: &[usize]) -> Vec<usize> {
    let mut sel = Vec::new();
    for k in query::piece_neighbours(problem, i, terms) {
        let off = problem.state_offset(k);
        sel.extend(off..off + problem.nodes[k].states.len());
    }
    let off = problem.state_offset(i);
    sel.extend(off..off + problem.nodes[i].states.len());
    sel
}

/// Global y positions of [u_i; x_i] in exact mode (u_i = states of N(i)).
pub(crate) fn node_sel(problem: &Problem, i: usize) -> Vec<usize> {
    let mut sel = Vec::new();
    for k in problem.neighbours(i) {
        let off = problem.state_offset(k);
        sel.extend(off..off + problem.nodes[k].states.len());
    }
    let off = problem.state_offset(i);
    sel.extend(off..off + problem.nodes[i].states.len());
    sel
}

/// Float design of one synthesis.
pub(crate) struct Design {
    pub(crate) p: Vec<DMatrix<f64>>,
    /// Exact mode: Q per piece; other modes: one entry per node (R_i).
    pub(crate) q: Vec<Vec<DMatrix<f64>>>,
    tau: Vec<f64>,
    pub(crate) eps: f64,
    pub(crate) mu: f64,
}

/// Per-mode data fixed before synthesis.
pub(crate) struct Setup {
    mode: Mode,
    pub(crate) scale: BigRational,
    /// Exact mode: per node, its pieces (terms, drift).
    pub(crate) pieces: Vec<Vec<(Vec<usize>, BigRational)>>,
    /// Per node, per piece (or the single free-input field): the field data.
    pub(crate) fields: Vec<Vec<FieldData>>,
    /// Linearized/bounded: U_i.
    input_boxes: Vec<QBox>,
    /// Linearized/bounded: M (rational).
    m: Option<QMat>,
    /// Bounded: per term (J_k, γ_k).
    bounded: Vec<(Vec<BigRational>, BigRational)>,
}

fn interval_of(b: &[BigRational; 2]) -> Interval {
    Interval::new(
        Interval::from_rational(&b[0]).lo(),
        Interval::from_rational(&b[1]).hi(),
    )
}

/// Upper bound of `g` over `bx` by interval evaluation on a uniform grid of sub-boxes
/// (`cells` per coordinate).
fn grid_sup(tape: &Tape, out: usize, bx: &[[f64; 2]], cells: usize) -> f64 {
    let n = bx.len();
    let total = cells.pow(n as u32);
    let mut best = f64::NEG_INFINITY;
    let mut x = vec![Interval::ZERO; n];
    for idx in 0..total {
        let mut r = idx;
        for j in 0..n {
            let c = r % cells;
            r /= cells;
            let (lo, hi) = (bx[j][0], bx[j][1]);
            let w = (hi - lo) / cells as f64;
            let a = if c == 0 { lo } else { lo + w * c as f64 };
            let b = if c + 1 == cells {
                hi
            } else {
                lo + w * (c + 1) as f64
            };
            x[j] = Interval::new(a.next_down().max(lo.min(a)), b.next_up().min(hi.max(b)));
        }
        let v = tape.eval_interval(&x)[out];
        best = best.max(v.hi());
    }
    best
}

/// The exact-mode setup for given pieces (per node: (terms, drift weight), the weights
/// summing to 1); `taylor`: the data of the taylor2-aimed design instead of samples.
pub(crate) fn exact_setup(
    problem: &Problem,
    pieces: Vec<Vec<(Vec<usize>, BigRational)>>,
    scale: &BigRational,
    opts: &CertifyOptions,
    extra: &[Vec<Vec<Vec<f64>>>],
    taylor: bool,
) -> Result<Setup, String> {
    let extra_for = |i: usize, p: usize| -> Vec<Vec<f64>> {
        extra
            .get(i)
            .and_then(|e| e.get(p))
            .cloned()
            .unwrap_or_default()
    };
    let mut fields = Vec::new();
    for (i, ps) in pieces.iter().enumerate() {
        let gain = zeros(
            problem.nodes[i].secondary.len(),
            problem.nodes[i].states.len(),
        );
        let mut fs = Vec::new();
        for (k, (terms, drift)) in ps.iter().enumerate() {
            let f = query::piece_field(problem, i, &gain, terms, drift, scale)?;
            let mut fd = if taylor {
                // The taylor2 design needs no samples.
                FieldData::new(&f, 0, 0, &[])
            } else {
                let seed = quadratic::seed_for(opts.seed, &format!("{} {i} {k}", problem.name));
                FieldData::new(&f, opts.samples, seed, &extra_for(i, k))
            };
            if taylor {
                let b = quadratic::box_f64(&f.bx);
                fd.taylor = quadratic::taylor_boxes(&f, &quadratic::orthant_boxes(&b));
            }
            fs.push(fd);
        }
        fields.push(fs);
    }
    Ok(Setup {
        mode: Mode::Exact,
        scale: scale.clone(),
        pieces,
        fields,
        input_boxes: vec![],
        m: None,
        bounded: vec![],
    })
}

pub(crate) fn make_setup(
    problem: &Problem,
    mode: Mode,
    scale: &BigRational,
    opts: &CertifyOptions,
    extra: &[Vec<Vec<Vec<f64>>>],
    taylor: bool,
) -> Result<Setup, String> {
    let n = problem.nodes.len();
    let zero_gain = |i: usize| {
        zeros(
            problem.nodes[i].secondary.len(),
            problem.nodes[i].states.len(),
        )
    };
    let extra_for = |i: usize, p: usize| -> Vec<Vec<f64>> {
        extra
            .get(i)
            .and_then(|e| e.get(p))
            .cloned()
            .unwrap_or_default()
    };
    match mode {
        Mode::Exact => exact_setup(
            problem,
            (0..n).map(|i| exact_pieces(problem, i)).collect(),
            scale,
            opts,
            extra,
            taylor,
        ),
        Mode::Linearized | Mode::Bounded => {
            let (mq, bounded) = if mode == Mode::Linearized {
                let m = network::coupling_jacobian(problem);
                let mq: QMat = (0..m.nrows())
                    .map(|r| (0..m.ncols()).map(|c| dyadic(m[(r, c)], 40)).collect())
                    .collect();
                (mq, vec![])
            } else {
                let mut bounded = Vec::new();
                let mut mq = zeros(problem.n_inputs(), problem.n_outputs());
                for (t, c) in problem.couplings.iter().enumerate() {
                    // J_k: midpoint of the interval Jacobian over W_k; γ_k from a grid bound.
                    let mut pool = problem.pool.clone();
                    let grads: Vec<_> = c
                        .args
                        .iter()
                        .map(|a| pool.deriv(c.phi_args, a.var))
                        .collect();
                    let tape = Tape::new(&pool, &grads);
                    let nv = problem.vars.len();
                    let mut x = vec![Interval::ZERO; nv];
                    for a in &c.args {
                        x[a.var as usize] =
                            interval_of(&node_box(problem, a.output.0, scale)[a.output.1]);
                    }
                    let g = tape.eval_interval(&x);
                    let j: Vec<BigRational> = g.iter().map(|iv| dyadic(iv.mid(), 30)).collect();
                    let row = problem.input_offset(c.feeds.0) + c.feeds.1;
                    for (a, jv) in c.args.iter().zip(&j) {
                        let col = problem.output_offset(a.output.0) + a.output.1;
                        mq[row][col] += jv;
                    }
                    let probe = query::c6_term(problem, t, &j, &q(0), scale)?;
                    // sup of Σ(∂φ − J)² = −G with γ = 0.
                    let mut pp = probe.pool.clone();
                    let neg = pp.neg(probe.g);
                    let tp = Tape::new(&pp, &[neg]);
                    let bxf = quadratic::box_f64(&probe.bx);
                    let cells = if bxf.len() <= 2 { 24 } else { 6 };
                    let sup = grid_sup(&tp, 0, &bxf, cells).max(0.0);
                    let gamma = dyadic_up(sup.sqrt() * 1.02 + 1e-9, 20);
                    bounded.push((j, gamma));
                }
                (mq, bounded)
            };
            // U_i.
            let mut input_boxes = Vec::new();
            for i in 0..n {
                let mut ub = QBox::new();
                for jn in 0..problem.nodes[i].inputs.len() {
                    let row = problem.input_offset(i) + jn;
                    let (lo, hi) = if mode == Mode::Linearized {
                        // Exact range of M_row · y over the box.
                        let (mut lo, mut hi) = (BigRational::zero(), BigRational::zero());
                        for (k, nd) in problem.nodes.iter().enumerate() {
                            let bxk = node_box(problem, k, scale);
                            for o in 0..nd.outputs.len() {
                                let mv = &mq[row][problem.output_offset(k) + o];
                                let (a, b) = (mv * &bxk[o][0], mv * &bxk[o][1]);
                                let (mn, mx) = if a < b { (a, b) } else { (b, a) };
                                lo += mn;
                                hi += mx;
                            }
                        }
                        (lo.to_f64().unwrap_or(0.0), hi.to_f64().unwrap_or(0.0))
                    } else {
                        let up = query::c4_bound(problem, i, jn, true, &q(0), scale)?;
                        let mut pp = up.pool.clone();
                        let neg = pp.neg(up.g);
                        let t = Tape::new(&pp, &[up.g, neg]);
                        let bxf = quadratic::box_f64(&up.bx);
                        let cells = if bxf.len() <= 2 { 24 } else { 5 };
                        // G = −c for bound 0 (upper query): sup(−G) = sup c; sup(G) = −inf c.
                        let sup_c = grid_sup(&t, 1, &bxf, cells);
                        let inf_c = -grid_sup(&t, 0, &bxf, cells);
                        (inf_c, sup_c)
                    };
                    let w = (hi - lo).abs().max(1e-6);
                    ub.push([
                        dyadic_down(lo - w / 32.0 - 1e-6, 16),
                        dyadic_up(hi + w / 32.0 + 1e-6, 16),
                    ]);
                }
                input_boxes.push(ub);
            }
            let mut fields = Vec::new();
            for i in 0..n {
                let f = query::free_input_field(problem, i, &zero_gain(i), &input_boxes[i], scale)?;
                let seed = quadratic::seed_for(opts.seed, &format!("{} {i} 0", problem.name));
                fields.push(vec![FieldData::new(
                    &f,
                    opts.samples,
                    seed,
                    &extra_for(i, 0),
                )]);
            }
            Ok(Setup {
                mode,
                scale: scale.clone(),
                pieces: vec![],
                fields,
                input_boxes,
                m: Some(mq),
                bounded,
            })
        }
    }
}

/// What the synthesis SDP aims for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Aim {
    /// Largest margin μ: Q − L(P) ⪰ μI at the origin and G(z_s) ≥ μ|z_s|² at samples.
    Margin,
    /// The `taylor2` leaf test on every orthant of every piece's box, with the largest
    /// margin relative to the piece's Hessian variation ([`quadratic::add_taylor_design`]);
    /// such a design needs only `taylor2` leaves. Exact mode only.
    Taylor,
}

pub(crate) fn solve_design(
    problem: &Problem,
    s: &Setup,
    aim: Aim,
) -> Result<Option<Design>, String> {
    let n = problem.nodes.len();
    let ny = problem.n_outputs();
    let mut sdp = Sdp::new();
    let mu = AffExpr::from(sdp.var());
    let eps_v = sdp.var();
    let eps = AffExpr::from(eps_v);
    let ps: Vec<SymMat> = (0..n)
        .map(|i| sdp.sym_matrix(problem.nodes[i].states.len()))
        .collect();
    for p in &ps {
        quadratic::add_storage_bounds(&mut sdp, p, 100.0)?;
    }
    // The taylor2 design bounds the Hessian variation by Σ |P_ab| R_ab: variables
    // t_ab ≥ |P_ab| off the diagonal (P_aa > 0 itself on it).
    let mut abs_ps = Vec::new();
    if aim == Aim::Taylor {
        for p in &ps {
            let d = p.n();
            let mut a = AffMat::zeros(d, d);
            for r in 0..d {
                a.set(r, r, p.as_mat()[(r, r)].clone());
                for c in r + 1..d {
                    let t = AffExpr::from(sdp.var());
                    let prc = p.as_mat()[(r, c)].clone();
                    sdp.nonneg(t.clone() - prc.clone())
                        .map_err(|e| e.to_string())?;
                    sdp.nonneg(t.clone() + prc).map_err(|e| e.to_string())?;
                    a.set(r, c, t.clone());
                    a.set(c, r, t);
                }
            }
            abs_ps.push(a);
        }
    }
    let mut qs: Vec<Vec<SymMat>> = Vec::new();
    let mut phi = AffMat::zeros(ny, ny);
    for i in 0..n {
        let mut qi = Vec::new();
        for (k, fd) in s.fields[i].iter().enumerate() {
            let dim = fd.jac.ncols();
            let qm = sdp.sym_matrix(dim);
            match aim {
                Aim::Margin => {
                    quadratic::add_dissipation(&mut sdp, fd, ps[i].as_mat(), qm.as_mat(), &mu)?
                }
                Aim::Taylor => quadratic::add_taylor_design(
                    &mut sdp,
                    &fd.taylor,
                    ps[i].as_mat(),
                    &abs_ps[i],
                    qm.as_mat(),
                    &mu,
                )?,
            }
            if s.mode == Mode::Exact {
                let sel = piece_sel(problem, i, &s.pieces[i][k].0);
                for a in 0..dim {
                    for b in 0..dim {
                        let v = phi[(sel[a], sel[b])].clone() + qm[(a, b)].clone();
                        phi.set(sel[a], sel[b], v);
                    }
                }
            }
            qi.push(qm);
        }
        qs.push(qi);
    }
    let mut taus = Vec::new();
    match s.mode {
        Mode::Exact => {
            let mut a = -phi;
            for j in 0..ny {
                let v = a[(j, j)].clone() - eps.clone();
                a.set(j, j, v);
            }
            sdp.psd(&a).map_err(|e| e.to_string())?;
        }
        Mode::Linearized | Mode::Bounded => {
            let m = f64m(s.m.as_ref().expect("M"));
            let mut phi = AffMat::zeros(ny, ny);
            for i in 0..n {
                let t = node_map(problem, i, &m);
                let c = qs[i][0]
                    .as_mat()
                    .congruence(&t)
                    .map_err(|e| e.to_string())?;
                phi = phi.try_add(&c).map_err(|e| e.to_string())?;
            }
            if s.mode == Mode::Linearized {
                let mut a = -phi;
                for j in 0..ny {
                    let v = a[(j, j)].clone() - eps.clone();
                    a.set(j, j, v);
                }
                sdp.psd(&a).map_err(|e| e.to_string())?;
            } else {
                let kt = problem.couplings.len();
                let tau: Vec<_> = (0..kt).map(|_| sdp.var()).collect();
                for &t in &tau {
                    sdp.nonneg(AffExpr::from(t)).map_err(|e| e.to_string())?;
                }
                let l = bounded_lmi(
                    problem,
                    s,
                    &qs.iter().map(|v| v[0].as_mat().clone()).collect::<Vec<_>>(),
                    &phi,
                    &tau.iter().map(|&t| AffExpr::from(t)).collect::<Vec<_>>(),
                    &eps,
                )?;
                let mut a = -l;
                let dim = a.nrows();
                for j in 0..dim {
                    let v = a[(j, j)].clone() - AffExpr::constant(1e-7);
                    a.set(j, j, v);
                }
                sdp.psd(&a).map_err(|e| e.to_string())?;
                taus = tau;
            }
        }
    }
    sdp.nonneg(eps.clone() - AffExpr::constant(1e-3))
        .map_err(|e| e.to_string())?;
    sdp.nonneg(AffExpr::constant(1.0) - eps.clone())
        .map_err(|e| e.to_string())?;
    sdp.minimize(-mu.clone() - eps.clone() * 0.1)
        .map_err(|e| e.to_string())?;
    let sol = sdp.solve(&quadratic::solve_options());
    if std::env::var_os("NETLYAP_DEBUG").is_some() {
        eprintln!(
            "sdp ({aim:?}) at scale {}: {:?}, mu = {:e}, eps = {:e}",
            s.scale,
            sol.status,
            sol.value(&mu),
            sol.value(&eps)
        );
    }
    if !sol.status.is_solved() {
        return Ok(None);
    }
    let muv = sol.value(&mu);
    Ok(Some(Design {
        p: ps.iter().map(|p| sol.matrix(p.as_mat())).collect(),
        q: qs
            .iter()
            .map(|v| v.iter().map(|m| sol.matrix(m.as_mat())).collect())
            .collect(),
        tau: taus
            .iter()
            .map(|&t| sol.value(&AffExpr::from(t)).max(0.0))
            .collect(),
        eps: sol.value(&eps),
        mu: muv,
    }))
}

/// [M_i; E_i] (rows: u_i then x_i; columns: y) for the free-input modes.
fn node_map(problem: &Problem, i: usize, m: &DMatrix<f64>) -> DMatrix<f64> {
    let nu = problem.nodes[i].inputs.len();
    let d = problem.nodes[i].states.len();
    let ny = problem.n_outputs();
    let (ro, yo) = (problem.input_offset(i), problem.output_offset(i));
    DMatrix::from_fn(nu + d, ny, |r, c| {
        if r < nu {
            m[(ro + r, c)]
        } else if c == yo + (r - nu) {
            1.0
        } else {
            0.0
        }
    })
}

/// The bounded-mode S-procedure matrix L(R, τ, ε) (certificates/README.md) as an affine
/// matrix.
fn bounded_lmi(
    problem: &Problem,
    s: &Setup,
    r: &[AffMat],
    phi: &AffMat,
    tau: &[AffExpr],
    eps: &AffExpr,
) -> Result<AffMat, String> {
    let (nu, ny, kt) = (
        problem.n_inputs(),
        problem.n_outputs(),
        problem.couplings.len(),
    );
    let m = f64m(s.m.as_ref().expect("M"));
    let mut r11 = AffMat::zeros(nu, nu);
    let mut r12 = AffMat::zeros(nu, ny);
    for (i, node) in problem.nodes.iter().enumerate() {
        let (ni, d) = (node.inputs.len(), node.states.len());
        let (ro, yo) = (problem.input_offset(i), problem.output_offset(i));
        for a in 0..ni {
            for b in 0..ni {
                r11.set(ro + a, ro + b, r[i][(a, b)].clone());
            }
            for b in 0..d {
                r12.set(ro + a, yo + b, r[i][(a, ni + b)].clone());
            }
        }
    }
    let bm = DMatrix::from_fn(nu, kt, |row, k| {
        let c = &problem.couplings[k];
        if problem.input_offset(c.feeds.0) + c.feeds.1 == row {
            1.0
        } else {
            0.0
        }
    });
    let mut tl = phi.clone();
    for j in 0..ny {
        let v = tl[(j, j)].clone() + eps.clone();
        tl.set(j, j, v);
    }
    for (k, c) in problem.couplings.iter().enumerate() {
        let g2 = s.bounded[k].1.to_f64().unwrap_or(0.0).powi(2);
        for a in &c.args {
            let col = problem.output_offset(a.output.0) + a.output.1;
            let v = tl[(col, col)].clone() + tau[k].clone() * g2;
            tl.set(col, col, v);
        }
    }
    let rm = r11
        .postmul(&m)
        .map_err(|e| e.to_string())?
        .try_add(&r12)
        .map_err(|e| e.to_string())?;
    let tr = rm.transpose().postmul(&bm).map_err(|e| e.to_string())?;
    let mut br = r11.congruence(&bm).map_err(|e| e.to_string())?;
    for k in 0..kt {
        let v = br[(k, k)].clone() - tau[k].clone();
        br.set(k, k, v);
    }
    AffMat::blocks(&[vec![tl, tr.clone()], vec![tr.transpose(), br]]).map_err(|e| e.to_string())
}

/// Rounded, exact design and its queries.
pub(crate) struct Exact {
    pub(crate) storage: Vec<Storage>,
    /// Per node, per piece: Q (exact) — or R_i for the free-input modes.
    pub(crate) q: Vec<Vec<QMat>>,
    pub(crate) tau: Vec<BigRational>,
    pub(crate) eps: BigRational,
    /// Per node: the secondary gain K_i (v_i = K_i x_i; zero for quadratic designs).
    pub(crate) gains: Vec<QMat>,
}

fn round_design(problem: &Problem, d: &Design) -> Exact {
    let bits = 24;
    Exact {
        storage: d
            .p
            .iter()
            .map(|p| Storage::Quadratic {
                p: round_sym(p, bits),
            })
            .collect(),
        q: d.q
            .iter()
            .map(|v| v.iter().map(|m| round_sym(m, bits)).collect())
            .collect(),
        tau: d
            .tau
            .iter()
            .map(|&t| dyadic_down(t, bits).max(BigRational::zero()))
            .collect(),
        eps: dyadic_down(d.eps / 2.0, bits),
        gains: problem
            .nodes
            .iter()
            .map(|n| zeros(n.secondary.len(), n.states.len()))
            .collect(),
    }
}

pub(crate) fn c2_queries(problem: &Problem, s: &Setup, e: &Exact) -> Result<Vec<Query>, String> {
    let mut qs = Vec::new();
    for i in 0..problem.nodes.len() {
        let gain = &e.gains[i];
        match s.mode {
            Mode::Exact => {
                for (k, (terms, drift)) in s.pieces[i].iter().enumerate() {
                    qs.push(query::c2_exact_piece(
                        problem,
                        i,
                        k,
                        &e.storage[i],
                        gain,
                        terms,
                        drift,
                        &e.q[i][k],
                        &s.scale,
                    )?);
                }
            }
            _ => qs.push(query::c2_free_input(
                problem,
                i,
                &e.storage[i],
                gain,
                &e.q[i][0],
                &s.input_boxes[i],
                &s.scale,
            )?),
        }
    }
    Ok(qs)
}

/// Representative points of unproved or refuted leaves, per query.
pub(crate) fn counterexamples(v: &Verdict) -> Vec<Vec<f64>> {
    match v {
        Verdict::Certified(_) => vec![],
        Verdict::Refuted { point, .. } => vec![point.clone()],
        Verdict::Inconclusive { unproved, .. } => unproved
            .iter()
            .take(50)
            .map(|b| b.0.iter().map(|[l, h]| 0.5 * (l + h)).collect())
            .collect(),
    }
}

pub(crate) fn progress(n: u64, msg: &str, on: bool) -> ProgressBar {
    if !on {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(n);
    pb.set_style(
        ProgressStyle::with_template("{msg:>28} [{bar:30}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_message(msg.to_string());
    pb
}

pub(crate) fn prove_many(qs: &[Query], opts: &ProverOptions, pb: &ProgressBar) -> Vec<Verdict> {
    let v: Vec<Verdict> = qs
        .par_iter()
        .map(|q| {
            let r = prover::prove(q, opts);
            pb.inc(1);
            r
        })
        .collect();
    v
}

/// The prover limits of the (C2) proofs inside a scale search: every leaf tried (the
/// unproved ones give counterexamples), at most 20 000 leaves per query.
pub(crate) fn search_prover(base: &ProverOptions) -> ProverOptions {
    ProverOptions {
        fail_fast: false,
        max_leaves: base.max_leaves.min(20_000),
        ..base.clone()
    }
}

/// Like [`prove_many`], but once a query hits a search limit (`Inconclusive`), the queries
/// not yet started are skipped (`Inconclusive`, "skipped"). Which ones are skipped may
/// depend on the number of threads; the caller only uses the verdicts when none is
/// `Inconclusive`, and then every query was proved, so its results do not.
fn prove_until_limit(qs: &[Query], opts: &ProverOptions, pb: &ProgressBar) -> Vec<Verdict> {
    let stop = AtomicBool::new(false);
    qs.par_iter()
        .map(|q| {
            if stop.load(Ordering::Relaxed) {
                return Verdict::Inconclusive {
                    unproved: vec![],
                    reason: "skipped after a search limit elsewhere".into(),
                };
            }
            let r = prover::prove(q, opts);
            if matches!(r, Verdict::Inconclusive { .. }) {
                stop.store(true, Ordering::Relaxed);
            }
            pb.inc(1);
            r
        })
        .collect()
}

/// Try to certify at one scale: the margin design with up to three counterexample rounds
/// (stopping at the first search limit: more samples hardly change such a design); in
/// exact mode, if that fails, the design aimed at `taylor2` leaves.
fn attempt(
    problem: &Problem,
    mode: Mode,
    scale: &BigRational,
    opts: &CertifyOptions,
    report: &mut Report,
) -> Result<Option<(Setup, Exact, Vec<Verdict>)>, String> {
    if let Some(r) = attempt_margin(problem, mode, scale, opts, report)? {
        return Ok(Some(r));
    }
    if mode != Mode::Exact {
        return Ok(None);
    }
    attempt_taylor(problem, scale, opts, report)
}

/// The exact-mode fallback: one SDP (no samples) asking every piece to pass the `taylor2`
/// test on each orthant of its box, with the largest margin relative to its Hessian
/// variation. It succeeds on small boxes of stiff networks (IEEE 123), where the margin
/// design's pieces have badly conditioned Hessians and need too many leaves.
fn attempt_taylor(
    problem: &Problem,
    scale: &BigRational,
    opts: &CertifyOptions,
    report: &mut Report,
) -> Result<Option<(Setup, Exact, Vec<Verdict>)>, String> {
    let t0 = Instant::now();
    let setup = make_setup(problem, Mode::Exact, scale, opts, &[], true)?;
    let design = solve_design(problem, &setup, Aim::Taylor)?;
    report.t_synth += t0.elapsed().as_secs_f64();
    let Some(design) = design.filter(|d| d.mu > 0.0) else {
        return Ok(None);
    };
    let ex = round_design(problem, &design);
    let qs = c2_queries(problem, &setup, &ex)?;
    let t1 = Instant::now();
    let po = search_prover(&opts.prover);
    let pb = progress(
        qs.len() as u64,
        &format!("c2 (taylor2) at scale {:.4}", scale.to_f64().unwrap_or(0.0)),
        opts.progress,
    );
    let verdicts = prove_until_limit(&qs, &po, &pb);
    pb.finish_and_clear();
    report.t_prove += t1.elapsed().as_secs_f64();
    if std::env::var_os("NETLYAP_DEBUG").is_some() {
        for (q, v) in qs.iter().zip(&verdicts) {
            eprintln!("  {} (taylor2 design): {}", q.label, describe(v));
        }
    }
    if verdicts.iter().all(Verdict::is_certified) {
        return Ok(Some((setup, ex, verdicts)));
    }
    Ok(None)
}

/// The margin design at one scale, with up to three counterexample rounds.
fn attempt_margin(
    problem: &Problem,
    mode: Mode,
    scale: &BigRational,
    opts: &CertifyOptions,
    report: &mut Report,
) -> Result<Option<(Setup, Exact, Vec<Verdict>)>, String> {
    let mut extra: Vec<Vec<Vec<Vec<f64>>>> = Vec::new();
    for _round in 0..3 {
        let t0 = Instant::now();
        let setup = make_setup(problem, mode, scale, opts, &extra, false)?;
        let design = solve_design(problem, &setup, Aim::Margin)?;
        report.t_synth += t0.elapsed().as_secs_f64();
        let Some(design) = design else {
            return Ok(None);
        };
        if design.mu <= 0.0 {
            return Ok(None);
        }
        let ex = round_design(problem, &design);
        let qs = c2_queries(problem, &setup, &ex)?;
        let t1 = Instant::now();
        let po = search_prover(&opts.prover);
        let pb = progress(
            qs.len() as u64,
            &format!("c2 at scale {:.4}", scale.to_f64().unwrap_or(0.0)),
            opts.progress,
        );
        // Exact mode stops at the first search limit (see below); the other modes keep
        // every verdict for the next round's counterexamples.
        let verdicts = if mode == Mode::Exact {
            prove_until_limit(&qs, &po, &pb)
        } else {
            prove_many(&qs, &po, &pb)
        };
        pb.finish_and_clear();
        report.t_prove += t1.elapsed().as_secs_f64();
        if std::env::var_os("NETLYAP_DEBUG").is_some() {
            for (q, v) in qs.iter().zip(&verdicts) {
                if !v.is_certified() {
                    eprintln!("  {}: {}", q.label, describe(v));
                    debug_query(q, v);
                }
            }
        }
        if std::env::var_os("NETLYAP_DEBUG").is_some() {
            for (q, v) in qs.iter().zip(&verdicts) {
                if let Verdict::Certified(t) = v {
                    eprintln!(
                        "  {}: {} leaves {:?}",
                        q.label,
                        t.leaves(),
                        t.method_counts()
                    );
                }
            }
        }
        if verdicts.iter().all(Verdict::is_certified) {
            return Ok(Some((setup, ex, verdicts)));
        }
        if mode == Mode::Exact
            && verdicts
                .iter()
                .any(|v| matches!(v, Verdict::Inconclusive { .. }))
        {
            // A search limit: the design's pieces are too hard for the prover, and more
            // samples hardly change that; the taylor2 design is tried next.
            return Ok(None);
        }
        // Counterexamples join the samples of their field.
        if extra.is_empty() {
            extra = setup.fields.iter().map(|f| vec![vec![]; f.len()]).collect();
        }
        let mut k = 0;
        for (i, f) in setup.fields.iter().enumerate() {
            for p in 0..f.len() {
                extra[i][p].extend(counterexamples(&verdicts[k]));
                k += 1;
            }
        }
    }
    Ok(None)
}

/// Certify `problem` with quadratic storage functions. Returns the certificate and what was
/// measured.
pub fn certify_quadratic(
    problem: &Problem,
    opts: &CertifyOptions,
) -> Result<(Certificate, Report), String> {
    problem.check_identity_outputs()?;
    let mut report = Report::default();
    let mode = opts.mode;
    // Scale search: halve until success, then bisect.
    let mut best: Option<(BigRational, Setup, Exact, Vec<Verdict>)>;
    let mut fail_hi: Option<BigRational> = None;
    let mut s = q(1);
    let min_s = opts.min_scale;
    loop {
        let r = attempt(problem, mode, &s, opts, &mut report)?;
        let ok = r.is_some();
        report.tried.push((s.to_f64().unwrap_or(0.0), ok));
        if let Some((a, b, c)) = r {
            best = Some((s.clone(), a, b, c));
            break;
        }
        fail_hi = Some(s.clone());
        s = &s / q(2);
        if s.to_f64().unwrap_or(0.0) < min_s {
            return Err(format!(
                "not proved: no scale down to {min_s} could be certified (tried {:?})",
                report.tried
            ));
        }
    }
    if let Some(mut hi) = fail_hi {
        for _ in 0..opts.scale_steps {
            let lo = best.as_ref().map(|b| b.0.clone()).unwrap_or_default();
            let mid = (&lo + &hi) / q(2);
            let r = attempt(problem, mode, &mid, opts, &mut report)?;
            report
                .tried
                .push((mid.to_f64().unwrap_or(0.0), r.is_some()));
            match r {
                Some((a, b, c)) => best = Some((mid, a, b, c)),
                None => hi = mid,
            }
        }
    }
    let (scale, setup, ex, c2v) = best.expect("a scale was certified");
    let meta = serde_json::json!({
        "producer": format!("netlyap {}", env!("CARGO_PKG_VERSION")),
        "method": "quadratic",
        "seed": opts.seed,
        "samples": opts.samples,
    });
    finish(problem, mode, &scale, &setup, &ex, c2v, opts, report, meta)
}

/// Candidate levels c for (C3), largest first: each is at most a bound of min V_i over
/// every face of X_i (the proofs decide). Quadratic storage: min over the face's hyperplane
/// of xᵀPx = b²/(P⁻¹)_jj, shaved by 2%. Neural storage (V ≥ xᵀPx): the face minimum sampled on
/// a grid, shaved by 3%, then the quadratic-part bound.
fn level_candidates(
    problem: &Problem,
    ex: &Exact,
    scale: &BigRational,
) -> Result<Vec<BigRational>, String> {
    let n = problem.nodes.len();
    let mut cmin = f64::INFINITY;
    let mut smin = f64::INFINITY;
    for i in 0..n {
        let p = f64m(ex.storage[i].p());
        let pinv = p.clone().try_inverse().ok_or("singular P")?;
        let bx = quadratic::box_f64(&node_box(problem, i, scale));
        let vf = ex.storage[i].to_f64();
        for (j, b) in bx.iter().enumerate() {
            for &bound in b {
                cmin = cmin.min(bound.powi(2) / pinv[(j, j)]);
                if matches!(ex.storage[i], Storage::Neural { .. }) {
                    smin = smin.min(face_min_sampled(&vf, &bx, j, bound));
                }
            }
        }
    }
    let mut out = Vec::new();
    if smin.is_finite() && smin * 0.97 > cmin * 0.98 {
        out.push(dyadic_down(smin * 0.97, 24));
    }
    out.push(dyadic_down(cmin * 0.98, 24));
    out.retain(|c| c.is_positive());
    if out.is_empty() {
        return Err("not proved: the level c would not be positive".into());
    }
    Ok(out)
}

/// min of V over a grid on the face x_j = `at` of the box (at most ~4096 points).
fn face_min_sampled(v: &StorageF64, bx: &[[f64; 2]], j: usize, at: f64) -> f64 {
    let d = bx.len();
    let per = if d <= 1 {
        1
    } else {
        (4096f64.powf(1.0 / (d - 1) as f64) as usize).clamp(2, 257)
    };
    let total = per.pow(d.saturating_sub(1) as u32);
    let mut best = f64::INFINITY;
    let mut x = vec![0.0; d];
    for idx in 0..total {
        let mut r = idx;
        for k in 0..d {
            if k == j {
                x[k] = at;
                continue;
            }
            let c = r % per;
            r /= per;
            x[k] = bx[k][0] + (bx[k][1] - bx[k][0]) * c as f64 / (per - 1) as f64;
        }
        best = best.min(v.eval(&x));
    }
    best
}

/// The network-part bound of V: |W2 tanh(W1x)|² ≤ (‖W2‖₂‖W1‖₂)²|x|² (|tanh s| ≤ |s|), so
/// V(x) ≤ (λ_max(P) + this)|x|².
fn storage_growth(st: &Storage) -> f64 {
    let lp = f64m(st.p()).symmetric_eigenvalues().max();
    match st {
        Storage::Quadratic { .. } => lp,
        Storage::Neural { w1, w2, .. } => {
            let norm2 = |m: &QMat| f64m(m).singular_values().max();
            lp + (norm2(w1) * norm2(w2)).powi(2)
        }
    }
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn finish(
    problem: &Problem,
    mode: Mode,
    scale: &BigRational,
    setup: &Setup,
    ex: &Exact,
    c2v: Vec<Verdict>,
    opts: &CertifyOptions,
    mut report: Report,
    meta: serde_json::Value,
) -> Result<(Certificate, Report), String> {
    let n = problem.nodes.len();
    let candidates = level_candidates(problem, ex, scale)?;
    let mut c4q = Vec::new();
    if mode == Mode::Bounded {
        for i in 0..n {
            for j in 0..problem.nodes[i].inputs.len() {
                c4q.push(query::c4_bound(
                    problem,
                    i,
                    j,
                    true,
                    &setup.input_boxes[i][j][1],
                    scale,
                )?);
                c4q.push(query::c4_bound(
                    problem,
                    i,
                    j,
                    false,
                    &setup.input_boxes[i][j][0],
                    scale,
                )?);
            }
        }
    }
    let mut c6q = Vec::new();
    if mode == Mode::Bounded {
        for (t, (j, g)) in setup.bounded.iter().enumerate() {
            c6q.push(query::c6_term(problem, t, j, g, scale)?);
        }
    }
    let t1 = Instant::now();
    // (C3) with the largest candidate level that proves; then (C4), (C6).
    let mut chosen = None;
    for (k, level) in candidates.iter().enumerate() {
        let mut c3q = Vec::new();
        for i in 0..n {
            for j in 0..problem.nodes[i].states.len() {
                for upper in [false, true] {
                    c3q.push(query::c3_face(
                        problem,
                        i,
                        j,
                        upper,
                        &ex.storage[i],
                        level,
                        scale,
                    ));
                }
            }
        }
        let pb = progress(c3q.len() as u64, "c3", opts.progress);
        let v3 = prove_many(&c3q, &opts.prover, &pb);
        pb.finish_and_clear();
        match c3q.iter().zip(&v3).find(|(_, v)| !v.is_certified()) {
            None => {
                chosen = Some((level.clone(), c3q, v3));
                break;
            }
            Some((qq, vv)) if k + 1 == candidates.len() => {
                return Err(format!("not proved: {} ({})", qq.label, describe(vv)));
            }
            Some(_) => {}
        }
    }
    let (level, c3q, mut v) = chosen.ok_or("not proved: no candidate level c")?;
    let rest: Vec<Query> = c4q.iter().chain(&c6q).cloned().collect();
    let pb = progress(rest.len() as u64, "c4, c6", opts.progress);
    v.extend(prove_many(&rest, &opts.prover, &pb));
    pb.finish_and_clear();
    report.t_prove += t1.elapsed().as_secs_f64();
    for (qq, vv) in rest.iter().zip(&v[c3q.len()..]) {
        if !vv.is_certified() {
            return Err(format!("not proved: {} ({})", qq.label, describe(vv)));
        }
    }
    let tree = |v: &Verdict| match v {
        Verdict::Certified(t) => t.clone(),
        _ => unreachable!("checked above"),
    };
    // C1: α = λ_min(P)/2, checked exactly.
    let mut alphas = Vec::new();
    for st in &ex.storage {
        let p = f64m(st.p());
        let lmin = p.symmetric_eigenvalues().min();
        let a = dyadic_down(lmin / 2.0, 24);
        let mut pm = st.p().clone();
        for (j, row) in pm.iter_mut().enumerate() {
            row[j] -= &a;
        }
        let order: Vec<usize> = (0..pm.len()).collect();
        if !a.is_positive() || check_positive_definite(&pm, &order).is_err() {
            return Err("not proved: P − αI is not positive definite".into());
        }
        alphas.push(a);
    }
    // Supply rates R_i and the exact LMI.
    let supplies: Vec<QMat> = (0..n)
        .map(|i| match mode {
            Mode::Exact => {
                let sel = node_sel(problem, i);
                let mut r = zeros(sel.len(), sel.len());
                for (k, (terms, _)) in setup.pieces[i].iter().enumerate() {
                    let ps = piece_sel(problem, i, terms);
                    let pos: Vec<usize> = ps
                        .iter()
                        .map(|g| sel.iter().position(|x| x == g).expect("piece ⊆ node"))
                        .collect();
                    for a in 0..ps.len() {
                        for b in 0..ps.len() {
                            r[pos[a]][pos[b]] += &ex.q[i][k][a][b];
                        }
                    }
                }
                r
            }
            _ => ex.q[i][0].clone(),
        })
        .collect();
    let a = lmi_matrix(problem, mode, setup, &supplies, &ex.tau, &ex.eps);
    let order = min_degree_order(&a);
    let pivots = ldlt_pivots(&a, &order).map_err(|e| format!("not proved: network LMI: {e:?}"))?;
    if let Some((k, p)) = pivots.iter().enumerate().find(|(_, p)| !p.is_positive()) {
        return Err(format!(
            "not proved: network LMI pivot {k} is {} ≤ 0",
            format_rational(p)
        ));
    }
    // Assemble.
    let mut c3_iter = v[..c3q.len()].iter();
    let mut c4_iter = v[c3q.len()..c3q.len() + c4q.len()].iter();
    let c6v = &v[c3q.len() + c4q.len()..];
    let mut c2_iter = c2v.iter();
    let wbox = |b: &QBox| -> WireBox {
        b.iter()
            .map(|[l, h]| [format_rational(l), format_rational(h)])
            .collect()
    };
    let mut nodes = Vec::new();
    let mut q2_iter_idx = 0usize;
    let c2q = c2_queries(problem, setup, ex)?;
    for i in 0..n {
        let node = &problem.nodes[i];
        let mut c2 = Vec::new();
        match mode {
            Mode::Exact => {
                for (k, (terms, drift)) in setup.pieces[i].iter().enumerate() {
                    let t = tree(c2_iter.next().expect("c2 verdict"));
                    c2.push(PieceCert {
                        terms: terms
                            .iter()
                            .map(|&t| problem.couplings[t].name.clone())
                            .collect(),
                        drift: format_rational(drift),
                        q: mat_to_wire(&ex.q[i][k]),
                        bx: wbox(&c2q[q2_iter_idx].bx),
                        tree: t.to_wire(),
                    });
                    q2_iter_idx += 1;
                }
            }
            _ => {
                let t = tree(c2_iter.next().expect("c2 verdict"));
                c2.push(PieceCert {
                    terms: problem
                        .terms_feeding(i)
                        .iter()
                        .map(|&t| problem.couplings[t].name.clone())
                        .collect(),
                    drift: "1".into(),
                    q: mat_to_wire(&supplies[i]),
                    bx: wbox(&c2q[q2_iter_idx].bx),
                    tree: t.to_wire(),
                });
                q2_iter_idx += 1;
            }
        }
        let mut c3 = Vec::new();
        for k in 0..2 * node.states.len() {
            let t = tree(c3_iter.next().expect("c3 verdict"));
            c3.push(ProofCert {
                bx: wbox(
                    &c3q[c3.len()
                        + c3q
                            .iter()
                            .take_while(|qq| !qq.label.starts_with(&format!("node {} ", node.name)))
                            .count()]
                    .bx,
                ),
                tree: t.to_wire(),
            });
            let _ = k;
        }
        let mut c4 = Vec::new();
        if mode == Mode::Bounded {
            let base = c4q
                .iter()
                .take_while(|qq| !qq.label.starts_with(&format!("node {} ", node.name)))
                .count();
            for k in 0..2 * node.inputs.len() {
                let t = tree(c4_iter.next().expect("c4 verdict"));
                c4.push(ProofCert {
                    bx: wbox(&c4q[base + k].bx),
                    tree: t.to_wire(),
                });
            }
        }
        nodes.push(NodeCert {
            name: node.name.clone(),
            storage: ex.storage[i].to_wire(),
            alpha: format_rational(&alphas[i]),
            gain: mat_to_wire(&ex.gains[i]),
            supply: mat_to_wire(&supplies[i]),
            input_box: (mode != Mode::Exact).then(|| wbox(&setup.input_boxes[i])),
            c2,
            c3,
            c4,
        });
    }
    let linearized = (mode == Mode::Linearized).then(|| LinearizedCert {
        m: mat_to_wire(setup.m.as_ref().expect("M")),
    });
    let bounded = (mode == Mode::Bounded).then(|| BoundedCert {
        terms: problem
            .couplings
            .iter()
            .enumerate()
            .map(|(t, c)| BoundedTermCert {
                name: c.name.clone(),
                j: setup.bounded[t].0.iter().map(format_rational).collect(),
                gamma: format_rational(&setup.bounded[t].1),
                tau: format_rational(&ex.tau[t]),
                bx: wbox(&c6q[t].bx),
                tree: tree(&c6v[t]).to_wire(),
            })
            .collect(),
    });
    // Report.
    let count = |vs: &[Verdict]| {
        vs.iter()
            .map(|v| {
                if let Verdict::Certified(t) = v {
                    t.leaves()
                } else {
                    0
                }
            })
            .sum::<usize>()
    };
    report.leaves = (
        count(&c2v),
        count(&v[..c3q.len()]),
        count(&v[c3q.len()..c3q.len() + c4q.len()]),
        count(c6v),
    );
    for vv in c2v.iter().chain(&v) {
        if let Verdict::Certified(t) = vv {
            let (a, b, c) = t.method_counts();
            report.methods.0 += a;
            report.methods.1 += b;
            report.methods.2 += c;
        }
    }
    report.scale = scale.to_f64().unwrap_or(0.0);
    report.level = level.to_f64().unwrap_or(0.0);
    report.epsilon = ex.eps.to_f64().unwrap_or(0.0);
    let lmax = ex.storage.iter().map(storage_growth).fold(0.0, f64::max);
    let mut r = (report.level / lmax).sqrt();
    for i in 0..n {
        for b in node_box(problem, i, scale) {
            r = r
                .min(b[0].abs().to_f64().unwrap_or(0.0))
                .min(b[1].to_f64().unwrap_or(0.0));
        }
    }
    report.inner_ball = r;
    let cert = Certificate {
        format_version: FORMAT_VERSION,
        problem: ProblemRef {
            name: problem.name.clone(),
            sha256: problem.sha256.clone(),
        },
        mode: mode.name().into(),
        scale: format_rational(scale),
        level: format_rational(&level),
        epsilon: format_rational(&ex.eps),
        nodes,
        linearized,
        bounded,
        lmi: LmiCert {
            order,
            pivots: pivots.iter().map(format_rational).collect(),
        },
        meta,
    };
    Ok((cert, report))
}

fn debug_query(q: &Query, v: &Verdict) {
    let mut pool = q.pool.clone();
    let n = q.dim();
    let h = pool.hessian(q.g, n as u32);
    let ids: Vec<_> = h.iter().flatten().copied().collect();
    let t = Tape::new(&pool, &ids);
    let hv = t.eval_f64(&vec![0.0; n]);
    let hm = DMatrix::from_row_slice(n, n, &hv);
    let e = hm.clone().symmetric_eigen();
    eprintln!(
        "    names {:?} box {:?}",
        q.names,
        quadratic::box_f64(&q.bx)
    );
    eprintln!("    hess(0) eig {:?}", e.eigenvalues.as_slice());
    eprintln!("    hess(0) {}", hm);
    let half: Vec<f64> = quadratic::box_f64(&q.bx)
        .iter()
        .map(|[l, h]| (h - l) / 2.0)
        .collect();
    if let Verdict::Inconclusive { unproved, .. } = v {
        for (b, g) in unproved.iter().take(8) {
            let c: Vec<String> = b
                .iter()
                .zip(&half)
                .map(|([l, h], w)| format!("{:+.3}±{:.4}", (l + h) / 2.0 / w, (h - l) / 2.0 / w))
                .collect();
            eprintln!(
                "    leaf {} G in [{:.3e}, {:.3e}]",
                c.join(" "),
                g.lo(),
                g.hi()
            );
        }
    }
}

pub(crate) fn describe(v: &Verdict) -> String {
    match v {
        Verdict::Certified(_) => "certified".into(),
        Verdict::Refuted { point, value } => {
            format!("refuted at {point:?}, G ∈ [{}, {}]", value.lo(), value.hi())
        }
        Verdict::Inconclusive { unproved, reason } => {
            format!("{} unproved leaves, {reason}", unproved.len())
        }
    }
}

/// The exact matrix A whose positive definiteness is the network LMI (certificates/README.md).
fn lmi_matrix(
    problem: &Problem,
    mode: Mode,
    setup: &Setup,
    supplies: &[QMat],
    tau: &[BigRational],
    eps: &BigRational,
) -> QMat {
    let ny = problem.n_outputs();
    let n = problem.nodes.len();
    let mut phi = zeros(ny, ny);
    // Φ = Σ_i T_iᵀ R_i T_i with T_i = [M_i; E_i].
    let maps: Vec<QMat> = (0..n)
        .map(|i| match mode {
            Mode::Exact => {
                let sel = node_sel(problem, i);
                let mut t = zeros(sel.len(), ny);
                for (a, &g) in sel.iter().enumerate() {
                    t[a][g] = q(1);
                }
                t
            }
            _ => {
                let m = setup.m.as_ref().expect("M");
                let nu = problem.nodes[i].inputs.len();
                let d = problem.nodes[i].states.len();
                let (ro, yo) = (problem.input_offset(i), problem.output_offset(i));
                let mut t = zeros(nu + d, ny);
                for r in 0..nu {
                    t[r].clone_from(&m[ro + r]);
                }
                for r in 0..d {
                    t[nu + r][yo + r] = q(1);
                }
                t
            }
        })
        .collect();
    for i in 0..n {
        congruence_add(&mut phi, &supplies[i], &maps[i]);
    }
    if mode != Mode::Bounded {
        let mut a = zeros(ny, ny);
        for r in 0..ny {
            for c in 0..ny {
                a[r][c] = -phi[r][c].clone();
            }
            a[r][r] -= eps;
        }
        return a;
    }
    let (nu, kt) = (problem.n_inputs(), problem.couplings.len());
    let m = setup.m.as_ref().expect("M");
    let mut r11 = zeros(nu, nu);
    let mut r12 = zeros(nu, ny);
    for (i, node) in problem.nodes.iter().enumerate() {
        let (ni, d) = (node.inputs.len(), node.states.len());
        let (ro, yo) = (problem.input_offset(i), problem.output_offset(i));
        for a in 0..ni {
            for b in 0..ni {
                r11[ro + a][ro + b] = supplies[i][a][b].clone();
            }
            for b in 0..d {
                r12[ro + a][yo + b] = supplies[i][a][ni + b].clone();
            }
        }
    }
    let dim = ny + kt;
    let mut l = zeros(dim, dim);
    for r in 0..ny {
        for c in 0..ny {
            l[r][c] = phi[r][c].clone();
        }
        l[r][r] += eps;
    }
    let inp: Vec<usize> = problem
        .couplings
        .iter()
        .map(|c| problem.input_offset(c.feeds.0) + c.feeds.1)
        .collect();
    for (k, c) in problem.couplings.iter().enumerate() {
        let g2 = &setup.bounded[k].1 * &setup.bounded[k].1;
        for a in &c.args {
            let col = problem.output_offset(a.output.0) + a.output.1;
            l[col][col] += &tau[k] * &g2;
        }
    }
    // X = R¹¹M + R¹² (nu × ny); top-right = Xᵀ B: entry (r, k) = X[inp_k][r].
    let mut x = r12.clone();
    for a in 0..nu {
        for b in 0..nu {
            if r11[a][b].is_zero() {
                continue;
            }
            for c in 0..ny {
                if !m[b][c].is_zero() {
                    x[a][c] += &r11[a][b] * &m[b][c];
                }
            }
        }
    }
    for k in 0..kt {
        for r in 0..ny {
            l[r][ny + k] = x[inp[k]][r].clone();
            l[ny + k][r] = x[inp[k]][r].clone();
        }
        for k2 in 0..kt {
            l[ny + k][ny + k2] = r11[inp[k]][inp[k2]].clone();
        }
        l[ny + k][ny + k] -= &tau[k];
    }
    l.iter()
        .map(|row| row.iter().map(|v| -v.clone()).collect())
        .collect()
}

fn congruence_add(acc: &mut QMat, r: &QMat, t: &QMat) {
    // acc += Tᵀ R T.
    let (rows, cols) = (t.len(), acc.len());
    let mut rt = zeros(rows, cols);
    for a in 0..rows {
        for b in 0..rows {
            if r[a][b].is_zero() {
                continue;
            }
            for c in 0..cols {
                if !t[b][c].is_zero() {
                    rt[a][c] += &r[a][b] * &t[b][c];
                }
            }
        }
    }
    for a in 0..rows {
        for c in 0..cols {
            if t[a][c].is_zero() {
                continue;
            }
            for d in 0..cols {
                if !rt[a][d].is_zero() {
                    acc[c][d] += &t[a][c] * &rt[a][d];
                }
            }
        }
    }
}
