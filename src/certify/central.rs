//! Central certificates: the paper's baselines QL and QCL (§IV). One quadratic Lyapunov
//! function V(x) = xᵀPx of the whole network, from the Lyapunov equation of the linearised
//! network (QCL: closed by an LQR gain v = Kx on the secondary inputs), certified on the true
//! network (or the linearised model) by the same interval prover: the decrease query (Z2)
//! over the whole domain D with `outside` leaves at the level c, containment (Z3) exactly.
//! certificates/README.md, "Central certificates", is the normative form.
//!
//! The level search: c starts just below the face bound min_j b_j²/(P⁻¹)_jj (the largest
//! level whose ellipsoid stays in D), halves after each failure and, after the first
//! success, bisects (geometrically) between the best proved and the lowest failed level.

use std::time::Instant;

use nalgebra::DMatrix;
use num_rational::BigRational;

use super::certificate::{
    mat_to_wire, CentralCertificate, DecreaseCert, LinearizedCert, ProblemRef, ProofCert,
    StorageCert, WireM, FORMAT_VERSION,
};
use super::round::dyadic;
use super::Mode;
use crate::model::expr::{Id, Tape};
use crate::model::network;
use crate::model::problem::{sha256_hex, Problem};
use crate::sound::exact::format_rational;
use crate::sound::prover::{self, ProverOptions, Tree, Verdict};
use crate::sound::query::{self, Field};
use crate::sound::storage::QMat;

/// Which baseline.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// One quadratic Lyapunov function of the linearised network, no controller.
    Ql,
    /// The same with an LQR secondary controller v = Kx (Q = I, R = I).
    Qcl,
    /// One neural Lyapunov function of the whole network, trained centrally, no controller.
    Cnl,
    /// The same with a linear controller v = Kx trained with it (from the LQR gain).
    Cncl,
}

impl Kind {
    /// Parse a method name (`ql`, `qcl`).
    pub fn parse(s: &str) -> Option<Kind> {
        match s {
            "ql" => Some(Kind::Ql),
            "qcl" => Some(Kind::Qcl),
            "cnl" => Some(Kind::Cnl),
            "cncl" => Some(Kind::Cncl),
            _ => None,
        }
    }

    /// The method name.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Ql => "ql",
            Kind::Qcl => "qcl",
            Kind::Cnl => "cnl",
            Kind::Cncl => "cncl",
        }
    }

    /// A neural V (CNL, CNCL) rather than a quadratic one.
    pub fn is_neural(self) -> bool {
        matches!(self, Kind::Cnl | Kind::Cncl)
    }

    /// With a secondary controller (QCL, CNCL).
    pub fn has_gain(self) -> bool {
        matches!(self, Kind::Qcl | Kind::Cncl)
    }
}

/// Options of a central run.
#[derive(Clone, Debug)]
pub struct CentralOptions {
    /// Exact (the true network) or linearized (the paper's model).
    pub mode: Mode,
    /// Prover limits of each attempt (and the deadline).
    pub prover: ProverOptions,
    /// Bisection steps after the first proved level.
    pub refine: usize,
    /// Print progress lines on stderr.
    pub progress: bool,
}

impl CentralOptions {
    /// The defaults for `kind`: a neural V's decrease tree needs more leaves than a
    /// quadratic one's (250 000 against 60 000 per attempt).
    pub fn for_kind(kind: Kind) -> CentralOptions {
        let mut o = CentralOptions::default();
        if kind.is_neural() {
            o.prover.max_leaves = 250_000;
        }
        o
    }
}

impl Default for CentralOptions {
    fn default() -> Self {
        CentralOptions {
            mode: Mode::Exact,
            prover: ProverOptions {
                max_leaves: 60_000,
                ..ProverOptions::default()
            },
            refine: 4,
            progress: false,
        }
    }
}

/// What a central run measured.
#[derive(Clone, Debug, Default)]
pub struct CentralReport {
    /// c.
    pub level: f64,
    /// The face bound of c (the largest level inside D).
    pub face_level: f64,
    /// ε.
    pub epsilon: f64,
    /// Largest Euclidean ball in Ω_c.
    pub inner_ball: f64,
    /// vol(Ω_c)/vol(D) (exact formula: Ω_c is an ellipsoid inside D).
    pub share: f64,
    /// Leaves of the decrease tree, and per method (natural, centered, taylor2, outside).
    pub leaves: usize,
    /// Leaf methods (natural, centered, taylor2 family, outside).
    pub methods: (usize, usize, usize, usize),
    /// Levels tried, with the outcome.
    pub tried: Vec<(f64, bool)>,
    /// Seconds in the design (linearisation, Riccati, Lyapunov).
    pub t_design: f64,
    /// Seconds in the proofs.
    pub t_prove: f64,
    /// ‖K‖_F (QCL).
    pub gain_norm: f64,
}

/// A certified central result.
#[derive(Clone, Debug)]
pub struct CentralCertified {
    /// The certificate (not yet self-checked or written).
    pub cert: CentralCertificate,
    /// What was measured.
    pub report: CentralReport,
}

/// ∂F/∂(variables 0..cols) at 0, rows = components of F, in f64.
pub(super) fn jacobian(field: &Field, cols: usize) -> DMatrix<f64> {
    let mut pool = field.pool.clone();
    let ids: Vec<Id> = field
        .f
        .iter()
        .flat_map(|&f| (0..cols as u32).map(move |k| (f, k)))
        .collect::<Vec<_>>()
        .into_iter()
        .map(|(f, k)| pool.deriv(f, k))
        .collect();
    let v = Tape::new(&pool, &ids).eval_f64(&vec![0.0; cols]);
    DMatrix::from_row_slice(field.f.len(), cols, &v)
}

/// Largest state dimension solved in Kronecker form (an n² × n² LU, O(n⁶): 3600 unknowns
/// took 13 s at n = 60, n = 200 would need 13 GB); above it, [`lyapunov_smith`] (O(n³) per
/// doubling). Every committed central certificate (n ≤ 10) keeps the Kronecker solve and its
/// bytes.
pub const KRONECKER_MAX_DIM: usize = 24;

/// The solution P of AᵀP + PA + Q = 0, symmetrised: in Kronecker form (column-major vec) up
/// to [`KRONECKER_MAX_DIM`] states, `None` if that system is singular (A has eigenvalues
/// λ, μ with λ + μ = 0); above, by [`lyapunov_smith`], `None` unless A is Hurwitz.
pub fn lyapunov(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    if a.nrows() > KRONECKER_MAX_DIM {
        return lyapunov_smith(a, q);
    }
    lyapunov_kronecker(a, q)
}

/// AᵀP + PA + Q = 0 as the n² × n² linear system (column-major vec), symmetrised.
fn lyapunov_kronecker(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let at = a.transpose();
    let mut k = DMatrix::<f64>::zeros(n * n, n * n);
    // vec(AᵀP) = (I ⊗ Aᵀ) vec(P), vec(PA) = (Aᵀ ⊗ I) vec(P).
    for j in 0..n {
        for r in 0..n {
            for c in 0..n {
                k[(j * n + r, j * n + c)] += at[(r, c)];
                k[(r * n + j, c * n + j)] += at[(r, c)];
            }
        }
    }
    let rhs = DMatrix::from_iterator(n * n, 1, q.iter().map(|v| -v));
    let sol = k.lu().solve(&rhs)?;
    let p = DMatrix::from_column_slice(n, n, sol.as_slice());
    Some((&p + p.transpose()) * 0.5)
}

/// AᵀP + PA + Q = 0 by the Cayley transform and Smith's doubling: with U = (hI − A)⁻¹ and
/// A_d = U(hI + A), the equation is the Stein equation P − A_dᵀPA_d = 2h·UᵀQU (multiply
/// out (hI − A)ᵀ(P − A_dᵀPA_d)(hI − A) = −2h(AᵀP + PA)), whose solution is
/// Σ_k (A_dᵀ)ᵏ Q_d A_dᵏ; doubling sums 2ᵏ terms in k steps (X ← X + BᵀXB, B ← B²). A
/// Hurwitz ⟺ ρ(A_d) < 1 for h > 0; h is a shift in the middle of A's scales, the geometric
/// mean of max |A_jk| and the smallest |A_jj| (at least 10⁻³ of the former). `None` if A is
/// not Hurwitz (the doubling does not converge in 60 steps) or U is singular.
/// O(n³) per step: an untrusted design (the prover checks what it gives).
pub fn lyapunov_smith(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let d: Vec<f64> = (0..n).map(|j| a[(j, j)].abs()).collect();
    let dmax = a.amax().max(1e-300);
    let dmin = d
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min)
        .max(1e-3 * dmax);
    let h = (dmax * dmin).sqrt();
    let id = DMatrix::<f64>::identity(n, n);
    let u = (&id * h - a).lu().try_inverse()?;
    let mut b = &u * (&id * h + a);
    let mut x = u.transpose() * q * &u * (2.0 * h);
    for _ in 0..60 {
        let step = b.transpose() * &x * &b;
        let (sn, xn) = (step.norm(), x.norm());
        x += step;
        if !xn.is_finite() || !sn.is_finite() {
            return None;
        }
        if sn <= 1e-15 * xn {
            return Some((&x + x.transpose()) * 0.5);
        }
        b = &b * &b;
    }
    None
}

/// The LQR gain K (v = Kx) of ẋ = Ax + Bv with cost ∫ xᵀx + vᵀv, by Newton–Kleinman from
/// K = 0 (A must be Hurwitz, which `certify` checks through the Lyapunov equation).
pub fn lqr(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let mut k = DMatrix::<f64>::zeros(b.ncols(), n);
    for _ in 0..50 {
        let acl = a + b * &k;
        let q = DMatrix::<f64>::identity(n, n) + k.transpose() * &k;
        let x = lyapunov(&acl, &q)?;
        let next = -(b.transpose() * &x);
        let step = (&next - &k).norm();
        k = next;
        if step <= 1e-12 * (1.0 + k.norm()) {
            break;
        }
    }
    k.iter().all(|v| v.is_finite()).then_some(k)
}

/// A short dyadic rational at most `x` (12 significant bits).
pub(super) fn short_below(x: f64) -> BigRational {
    let e = x.log2().floor() as i32 - 12;
    let u = 2f64.powi(e);
    BigRational::from_float((x / u).floor() * u).unwrap_or_default()
}

pub(super) fn q_f64(q: &BigRational) -> f64 {
    use num_traits::ToPrimitive;
    q.to_f64().unwrap_or(f64::NAN)
}

pub(super) fn say(opts: &CentralOptions, msg: &str) {
    if opts.progress {
        eprintln!("{msg}");
    }
}

/// What a central certificate records, as the producer holds it.
pub(super) struct Parts<'a> {
    pub level: &'a BigRational,
    pub epsilon: &'a BigRational,
    pub storage: &'a crate::sound::storage::Storage,
    pub alpha: &'a BigRational,
    pub gain: &'a QMat,
    pub m: Option<&'a QMat>,
    /// D (the decrease box).
    pub bx: &'a [[BigRational; 2]],
    pub decrease: &'a Tree,
    pub basis: Option<&'a QMat>,
    /// (Z3') trees in face order (neural V only).
    pub containment: Option<&'a [Tree]>,
}

/// The central certificate of `kind` about `problem` (every central method writes it
/// here); `meta` gets the producer and the method, then `extra`.
pub(super) fn assemble(
    problem: &Problem,
    kind: Kind,
    mode: Mode,
    c: Parts,
    extra: Vec<(&str, serde_json::Value)>,
) -> CentralCertificate {
    let wbox = |bx: &[[BigRational; 2]]| -> Vec<[String; 2]> {
        bx.iter()
            .map(|[l, h]| [format_rational(l), format_rational(h)])
            .collect()
    };
    let mut meta = serde_json::Map::new();
    meta.insert(
        "producer".into(),
        format!("netlyap {}", env!("CARGO_PKG_VERSION")).into(),
    );
    meta.insert("method".into(), kind.name().into());
    for (k, v) in extra {
        meta.insert(k.into(), v);
    }
    let n = c.bx.len();
    let containment = c.containment.map(|trees| {
        (0..n)
            .flat_map(|j| [false, true].map(|u| (j, u)))
            .zip(trees)
            .map(|((j, upper), t)| {
                let mut fb = c.bx.to_vec();
                let b = fb[j][usize::from(upper)].clone();
                fb[j] = [b.clone(), b];
                ProofCert {
                    bx: wbox(&fb),
                    tree: t.to_wire(),
                }
            })
            .collect()
    });
    CentralCertificate {
        format_version: FORMAT_VERSION,
        kind: "central".into(),
        problem: ProblemRef {
            name: problem.name.clone(),
            sha256: sha256_hex(problem.text.as_bytes()),
        },
        mode: mode.name().into(),
        level: format_rational(c.level),
        epsilon: format_rational(c.epsilon),
        storage: StorageCert::from(c.storage),
        alpha: format_rational(c.alpha),
        gain: mat_to_wire(c.gain),
        linearized: c.m.map(|m| LinearizedCert {
            m: WireM::sparse_of(m, c.bx.len()),
        }),
        decrease: DecreaseCert {
            bx: wbox(c.bx),
            tree: c.decrease.to_wire(),
            basis: c.basis.map(mat_to_wire),
        },
        containment,
        meta: serde_json::Value::Object(meta),
    }
}

/// Whether the prover's deadline has passed.
pub(super) fn deadline_passed(opts: &CentralOptions) -> bool {
    opts.prover.deadline.is_some_and(|d| Instant::now() >= d)
}

/// The level search of every central method: from `start`, ×`shrink` after each failure
/// while `go(c)` holds (and the deadline has not passed), then, after the first success
/// and if a level failed, `opts.refine` geometric bisections between the best proved and
/// the lowest failed level. Each level tried is rounded down to a short dyadic
/// ([`short_below`]) and recorded in `report.tried`. Returns the best proved level and
/// what `attempt` proved there, or `None`.
pub(super) fn level_search<T>(
    opts: &CentralOptions,
    kind: Kind,
    start: f64,
    shrink: f64,
    go: &mut dyn FnMut(f64) -> bool,
    report: &mut CentralReport,
    attempt: &mut dyn FnMut(&BigRational) -> Result<Option<T>, String>,
) -> Result<Option<(BigRational, T)>, String> {
    let mut tried =
        |c: f64, report: &mut CentralReport| -> Result<(BigRational, Option<T>), String> {
            let cq = short_below(c);
            let ok = attempt(&cq)?;
            let what = if ok.is_some() { "proved" } else { "not proved" };
            say(
                opts,
                &format!("{}: level {:.4e}: {what}", kind.name(), q_f64(&cq)),
            );
            report.tried.push((q_f64(&cq), ok.is_some()));
            Ok((cq, ok))
        };
    let mut best: Option<(BigRational, T)> = None;
    let mut failed: Option<f64> = None;
    let mut c = start;
    while best.is_none() && go(c) && !deadline_passed(opts) {
        match tried(c, report)? {
            (cq, Some(t)) => best = Some((cq, t)),
            (_, None) => {
                failed = Some(c);
                c *= shrink;
            }
        }
    }
    let Some(mut best) = best else {
        return Ok(None);
    };
    let mut lo = q_f64(&best.0);
    if let Some(mut hi) = failed {
        for _ in 0..opts.refine {
            if deadline_passed(opts) {
                break;
            }
            let mid = (lo * hi).sqrt();
            match tried(mid, report)? {
                (cq, Some(t)) => {
                    lo = mid;
                    best = (cq, t);
                }
                (_, None) => hi = mid,
            }
        }
    }
    Ok(Some(best))
}

/// The linearised coupling M (linearized mode; dyadic, 40 fractional bits) or `None`
/// (exact mode); bounded mode is refused.
pub(super) fn model_m(problem: &Problem, mode: Mode) -> Result<Option<QMat>, String> {
    match mode {
        Mode::Exact => Ok(None),
        Mode::Linearized => {
            let m = network::coupling_jacobian(problem);
            Ok(Some(
                (0..m.nrows())
                    .map(|r| (0..m.ncols()).map(|c| dyadic(m[(r, c)], 40)).collect())
                    .collect(),
            ))
        }
        Mode::Bounded => Err("central certificates take --mode exact or linearized".into()),
    }
}

/// Certify `problem` with the central baseline `kind`: the design, the level search, and
/// the certificate (not yet checked or written: [`super::output::check_and_write`]).
pub fn run(
    problem: &Problem,
    kind: Kind,
    opts: &CentralOptions,
) -> Result<CentralCertified, String> {
    if kind.is_neural() {
        return super::cnl::run(problem, kind, opts);
    }
    problem.check_identity_outputs()?;
    let t0 = Instant::now();
    let mq = model_m(problem, opts.mode)?;
    let n = problem.n_states();
    let nv: usize = problem.nodes.iter().map(|nd| nd.secondary.len()).sum();
    let free = query::network_field(problem, None, mq.as_ref())?;
    let jac = jacobian(&free, n + nv);
    let a = jac.columns(0, n).into_owned();
    let b = jac.columns(n, nv).into_owned();
    let k = match kind {
        Kind::Ql | Kind::Cnl => DMatrix::zeros(nv, n),
        Kind::Qcl | Kind::Cncl => {
            if nv == 0 {
                return Err(format!(
                    "{} needs secondary inputs (the problem has none)",
                    kind.name()
                ));
            }
            lqr(&a, &b).ok_or("the Riccati iteration failed (is the linearisation Hurwitz?)")?
        }
    };
    let kq: QMat = (0..nv)
        .map(|r| (0..n).map(|c| dyadic(k[(r, c)], 20)).collect())
        .collect();
    let kf = DMatrix::from_fn(nv, n, |r, c| q_f64(&kq[r][c]));
    let acl = &a + &b * &kf;
    let qw = DMatrix::<f64>::identity(n, n) + kf.transpose() * &kf;
    let p = lyapunov(&acl, &qw).ok_or(
        "the Lyapunov equation has no solution (singular, or the linearised network is not Hurwitz)",
    )?;
    let chol = p.clone().cholesky().ok_or(
        "the Lyapunov equation's P is not positive definite: the linearised network is not Hurwitz",
    )?;
    let pmax = p.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let bits = (40.0 - pmax.log2().ceil()).clamp(8.0, 60.0) as u32;
    let rows: Vec<Vec<f64>> = (0..n)
        .map(|r| (0..n).map(|c| p[(r, c)]).collect())
        .collect();
    let pq = crate::sound::exact::round_symmetric_dyadic(&rows, bits)
        .map_err(|e| format!("P: {e:?}"))?;
    let pf = crate::sound::storage::qmat_f64(&pq);
    let eig = pf.clone().symmetric_eigen();
    let (lmin, lmax) = eig
        .eigenvalues
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &l| (a.min(l), b.max(l)));
    let alpha = short_below(0.5 * lmin);
    let epsilon = BigRational::new(1.into(), 256.into());
    let pinv = chol.inverse();
    let field = query::network_field(problem, Some(&kq), mq.as_ref())?;
    let face_level = field
        .bx
        .iter()
        .enumerate()
        .flat_map(|(j, [lo, hi])| [q_f64(lo), q_f64(hi)].map(move |b| (j, b)))
        .map(|(j, b)| b * b / pinv[(j, j)])
        .fold(f64::INFINITY, f64::min);
    let mut report = CentralReport {
        face_level,
        epsilon: q_f64(&epsilon),
        t_design: t0.elapsed().as_secs_f64(),
        gain_norm: kf.norm(),
        ..Default::default()
    };
    let search = ProverOptions {
        fail_fast: true,
        ..opts.prover.clone()
    };
    let t1 = Instant::now();
    let last_reason = std::cell::RefCell::new(String::new());
    let attempt = &mut |c: &BigRational| -> Result<Option<(Tree, Option<QMat>)>, String> {
        let storage = crate::sound::storage::Storage::Quadratic { p: pq.clone() };
        let mut q = query::central_decrease(&field, &storage, &epsilon, c)?;
        q.basis = query::choose_basis_until(&q, opts.prover.deadline);
        let basis = q.basis.clone();
        Ok(match prover::prove(&q, &search) {
            Verdict::Certified(t) => Some((t, basis)),
            v => {
                *last_reason.borrow_mut() = super::prove::describe(&v);
                None
            }
        })
    };
    let found = level_search(
        opts,
        kind,
        0.98 * face_level,
        0.25,
        &mut |c| c > 1e-12 * face_level,
        &mut report,
        attempt,
    )?;
    let Some((level, (tree, basis))) = found else {
        report.t_prove = t1.elapsed().as_secs_f64();
        return Err(format!(
            "{}: no level proved (face bound {face_level:.4e}, cond(P) = {:.3e}; levels tried {:?}; the last: {}){}",
            kind.name(),
            lmax / lmin,
            report.tried.iter().map(|t| t.0).collect::<Vec<_>>(),
            last_reason.borrow(),
            if deadline_passed(opts) { "; time limit reached" } else { "" }
        ));
    };
    report.t_prove = t1.elapsed().as_secs_f64();
    report.level = q_f64(&level);
    report.inner_ball = (report.level / lmax).sqrt();
    let log_ball =
        0.5 * n as f64 * std::f64::consts::PI.ln() - super::measure::ln_gamma(0.5 * n as f64 + 1.0);
    let log_det = eig.eigenvalues.iter().map(|l| l.ln()).sum::<f64>();
    let log_box: f64 = field
        .bx
        .iter()
        .map(|[l, h]| (q_f64(h) - q_f64(l)).ln())
        .sum();
    report.share = (log_ball + 0.5 * n as f64 * report.level.ln() - 0.5 * log_det - log_box).exp();
    report.leaves = tree.leaves();
    report.methods = tree.method_counts();
    let cert = assemble(
        problem,
        kind,
        opts.mode,
        Parts {
            level: &level,
            epsilon: &epsilon,
            storage: &crate::sound::storage::Storage::Quadratic { p: pq },
            alpha: &alpha,
            gain: &kq,
            m: mq.as_ref(),
            bx: &field.bx,
            decrease: &tree,
            basis: basis.as_ref(),
            containment: None,
        },
        vec![("face_level", format!("{face_level:.6e}").into())],
    );
    Ok(CentralCertified { cert, report })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A Hurwitz matrix with time scales from 10⁻² to 10² (as a stiff network's) and a
    /// non-normal coupling.
    fn stiff_hurwitz(n: usize, seed: u64) -> DMatrix<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut a = DMatrix::from_fn(n, n, |_, _| rng.gen_range(-0.3..0.3));
        for j in 0..n {
            a[(j, j)] = -(10f64).powf(-2.0 + 4.0 * j as f64 / (n - 1) as f64) - 1.0;
        }
        a
    }

    fn residual(a: &DMatrix<f64>, q: &DMatrix<f64>, p: &DMatrix<f64>) -> f64 {
        (a.transpose() * p + p * a + q).norm() / q.norm()
    }

    #[test]
    fn smith_doubling_solves_what_the_kronecker_form_solves() {
        for seed in 0..3 {
            let a = stiff_hurwitz(30, seed);
            let q = DMatrix::<f64>::identity(30, 30);
            let ps = lyapunov_smith(&a, &q).expect("A is Hurwitz");
            let pk = lyapunov_kronecker(&a, &q).expect("not singular");
            assert!(
                residual(&a, &q, &ps) < 1e-10,
                "Smith residual {}",
                residual(&a, &q, &ps)
            );
            let rel = (&ps - &pk).norm() / pk.norm();
            assert!(
                rel < 1e-9,
                "seed {seed}: Smith and Kronecker differ by {rel}"
            );
            // Above the Kronecker limit, `lyapunov` is Smith's.
            assert_eq!(lyapunov(&a, &q), Some(ps));
        }
    }

    #[test]
    fn smith_doubling_refuses_a_matrix_that_is_not_hurwitz() {
        // Row 4 = 50·e₄ᵀ: e₄ is a left eigenvector with eigenvalue 50.
        let mut a = stiff_hurwitz(30, 7);
        for j in 0..30 {
            a[(4, j)] = if j == 4 { 50.0 } else { 0.0 };
        }
        assert!(lyapunov_smith(&a, &DMatrix::identity(30, 30)).is_none());
    }
}
