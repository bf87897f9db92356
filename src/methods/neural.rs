//! DNL and DNCL certification (`netlyap certify --method dnl|dncl`; the paper's §III and
//! Algorithm 1, DESIGN §7): neural storage functions V_i(x) = |W2 tanh(W1 x)|² + xᵀP_i x
//! (and, for DNCL, secondary gains K_i with v_i = K_i x_i), trained per node against the
//! sampled dissipation loss, coupled through ADMM over the supply rates with the central
//! Z-update an SDP over the network LMI, then rationalised and proved by the interval prover
//! (the falsifier and the final judge), with counterexample rounds.
//!
//! The pipeline, all in `exact` mode (the true network):
//! 1. **Warm start**: the quadratic certificate ([`crate::certify::certify_quadratic`]) gives
//!    the first box scale s and, per node, P_i (the quadratic part of V_i, kept fixed so that
//!    (C1)'s α stays) and R_i (the ADMM's Z⁰).
//! 2. **Per scale**: the pieces' samples (2000 per piece by default, the paper's figure for
//!    cases I and II), [`learn::admm`] with per-node retraining in the R-updates (rayon,
//!    deterministic), [`learn::joint_fit`] for supply rates meeting the local constraints
//!    and the network LMI at once, rounding to dyadic rationals, and the (C2) proofs.
//!    Unproved leaves give counterexamples that join the samples; the nodes are retrained
//!    against their Z_i and refitted (up to `rounds` times).
//! 3. **Region**: an outer search on the box scale above the quadratic one (first 2s, then
//!    bisection), keeping the largest scale that proves; then the largest level c with (C3)
//!    and the exact network LMI ([`crate::certify`]'s common finish).
//!
//! Nothing falls back to another form under the same name: if no neural design proves, the
//! run fails with the measured reason.

use std::time::Instant;

use nalgebra::DMatrix;
use num_rational::BigRational;
use num_traits::{One, ToPrimitive, Zero};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::certify::certificate::Certificate;
use crate::certify::{self, CertifyOptions, Exact, Mode, Report, Setup};
use crate::methods::learn::{
    self, AdmmOptions, NeuralStorage, NodeLearner, PieceData, Sample, TrainOptions,
};
use crate::methods::quadratic;
use crate::model::expr::Tape;
use crate::model::problem::Problem;
use crate::sound::exact::{parse_rational, round_matrix_dyadic};
use crate::sound::prover::Verdict;
use crate::sound::query::{self, node_box, Field};
use crate::sound::storage::{mat_from_wire, Storage, StorageF64};

/// The network-LMI margin ε of the Z-update and the fits (the certificate carries ε/2).
const EPS: f64 = 1e-3;
/// The margin μ of the fits (sampled and linearised) and of Z_i¹¹ ⪰ μI.
const MU: f64 = 1e-3;
/// μ where the scale's quadratic design has no positive margin.
const MU_FALLBACK: f64 = 1e-2;
/// Fraction bits of the rationalised weights, supply rates and gains.
const BITS: u32 = 24;

/// DNL (storage functions only, v = 0) or DNCL (with secondary gains K_i).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Distributed neural Lyapunov functions.
    Dnl,
    /// Distributed neural Lyapunov functions with secondary controllers.
    Dncl,
}

impl Method {
    /// The certificate's name of the method.
    pub fn name(self) -> &'static str {
        match self {
            Method::Dnl => "dnl",
            Method::Dncl => "dncl",
        }
    }

    /// Parse a method name.
    pub fn parse(s: &str) -> Option<Method> {
        match s {
            "dnl" => Some(Method::Dnl),
            "dncl" => Some(Method::Dncl),
            _ => None,
        }
    }
}

/// Options of a DNL/DNCL run.
#[derive(Clone, Debug)]
pub struct NeuralOptions {
    /// Prover limits, seed, progress; the mode must be `exact`.
    pub base: CertifyOptions,
    /// Hidden width h of W1 (h × d).
    pub hidden: usize,
    /// Output width m of W2 (m × h).
    pub outputs: usize,
    /// Random samples per (C2) piece (the paper: 2000 for cases I and II, 4000 for III).
    pub samples: usize,
    /// Adam epochs per retraining.
    pub epochs: usize,
    /// ADMM iteration budget per scale.
    pub admm_iters: usize,
    /// Counterexample rounds per scale.
    pub rounds: usize,
    /// Box-scale attempts above the quadratic certificate's scale.
    pub grow_steps: usize,
}

impl Default for NeuralOptions {
    fn default() -> Self {
        NeuralOptions {
            base: CertifyOptions::default(),
            hidden: 6,
            outputs: 3,
            samples: 2000,
            epochs: 300,
            admm_iters: 8,
            rounds: 3,
            grow_steps: 3,
        }
    }
}

/// What a DNL/DNCL run measured.
#[derive(Clone, Debug, Default)]
pub struct NeuralReport {
    /// The certified result (scale, c, ε, leaves, inner ball; t_prove are all proofs).
    pub report: Report,
    /// The quadratic warm start's result.
    pub quadratic: Report,
    /// Seconds: quadratic warm start (its search, proofs and checks included).
    pub t_warm: f64,
    /// Seconds: setup and the per-scale quadratic SDPs.
    pub t_setup: f64,
    /// Seconds: ADMM R-updates (training and supply fits, in parallel over nodes).
    pub t_r: f64,
    /// Seconds: ADMM Z-updates (the central SDP).
    pub t_z: f64,
    /// Seconds: joint fits and the counterexample retraining.
    pub t_fit: f64,
    /// Seconds: (C2) proofs of the neural designs.
    pub t_prove: f64,
    /// ADMM iterations and the final residual Σ‖R_i − Z_i‖_F at the certified scale.
    pub admm_iters: usize,
    /// See `admm_iters`.
    pub residual: f64,
    /// Whether that ADMM met η.
    pub converged: bool,
    /// Counterexample rounds used at the certified scale.
    pub cex_rounds: usize,
    /// Scales tried by the neural search, with success.
    pub tried: Vec<(f64, bool)>,
    /// The quadratic warm start's certificate (for comparisons).
    pub quadratic_cert: Option<Certificate>,
}

/// The warm start: P_i and R_i per node.
struct Warm {
    p: Vec<DMatrix<f64>>,
    r: Vec<DMatrix<f64>>,
}

fn to_f64(m: &[Vec<BigRational>]) -> DMatrix<f64> {
    let (r, c) = (m.len(), m.first().map_or(0, Vec::len));
    DMatrix::from_fn(r, c, |i, j| m[i][j].to_f64().unwrap_or(f64::NAN))
}

fn warm_from(cert: &Certificate) -> Result<Warm, String> {
    let mut p = Vec::new();
    let mut r = Vec::new();
    for n in &cert.nodes {
        let st = Storage::from_wire(&n.storage)?;
        p.push(to_f64(st.p()));
        r.push(to_f64(&mat_from_wire(&n.supply)?));
    }
    Ok(Warm { p, r })
}

/// F_p(z; v = 0) and B_v = ∂F_p/∂v at z, from one tape over [z; v].
struct PieceTape {
    tape: Tape,
    d: usize,
    /// The secondary inputs among the field's variables (all held at 0 in samples).
    n_free: usize,
    /// Columns of B_v computed (0 for DNL).
    nv: usize,
}

impl PieceTape {
    /// `n_free`: the node's secondary inputs (variables after z in `field`); `nv` of them
    /// (the first) get their B_v column.
    fn new(field: &Field, n_free: usize, nv: usize) -> PieceTape {
        let mut pool = field.pool.clone();
        let n = field.dim() as u32;
        let mut outs = field.f.clone();
        for &fj in &field.f {
            for c in 0..nv as u32 {
                outs.push(pool.deriv(fj, n + c));
            }
        }
        PieceTape {
            tape: Tape::new(&pool, &outs),
            d: field.f.len(),
            n_free,
            nv,
        }
    }

    fn sample(&self, z: &[f64]) -> Sample {
        let mut x = z.to_vec();
        x.resize(z.len() + self.n_free, 0.0);
        let o = self.tape.eval_f64(&x);
        Sample {
            z: z.to_vec(),
            f0: o[..self.d].to_vec(),
            bv: DMatrix::from_row_slice(self.d, self.nv, &o[self.d..]),
        }
    }
}

/// R_i = Σ_p E_pᵀQ_pE_p from per-piece matrices.
fn node_supplies(problem: &Problem, setup: &Setup, q: &[Vec<DMatrix<f64>>]) -> Vec<DMatrix<f64>> {
    (0..problem.nodes.len())
        .map(|i| {
            let sel = certify::node_sel(problem, i);
            let embed: Vec<Vec<usize>> = setup.pieces[i]
                .iter()
                .map(|(terms, _)| {
                    certify::piece_sel(problem, i, terms)
                        .iter()
                        .map(|g| sel.iter().position(|x| x == g).unwrap_or(0))
                        .collect()
                })
                .collect();
            learn::assemble_supply(&q[i], &embed, sel.len())
        })
        .collect()
}

/// Certify `problem` with neural storage functions (DNL) or with neural storage functions
/// and secondary gains (DNCL). Returns the certificate and what was measured.
pub fn certify_neural(
    problem: &Problem,
    opts: &NeuralOptions,
    method: Method,
) -> Result<(Certificate, NeuralReport), String> {
    if opts.base.mode != Mode::Exact {
        return Err(format!(
            "--method {}: only --mode exact (the true network) is implemented for neural storage functions",
            method.name()
        ));
    }
    if opts.hidden == 0 || opts.outputs == 0 {
        return Err("--hidden and --outputs must be at least 1".into());
    }
    problem.check_identity_outputs()?;
    let mut nr = NeuralReport::default();
    let t0 = Instant::now();
    let quiet = CertifyOptions {
        progress: opts.base.progress,
        ..opts.base.clone()
    };
    let (qcert, qrep) = certify::certify_quadratic(problem, &quiet)
        .map_err(|e| format!("the quadratic warm start failed: {e}"))?;
    nr.t_warm = t0.elapsed().as_secs_f64();
    nr.quadratic = qrep;
    let warm = warm_from(&qcert)?;
    nr.quadratic_cert = Some(qcert.clone());
    let s_q = parse_rational(&qcert.scale).map_err(|e| e.to_string())?;
    let mut best = match attempt(problem, &s_q, &warm, opts, method, &mut nr)? {
        Some(r) => (s_q.clone(), r),
        None => {
            return Err(format!(
            "not proved: no {} design proved at the quadratic certificate's scale {} (tried {:?})",
            method.name(),
            s_q,
            nr.tried
        ))
        }
    };
    let one = BigRational::one();
    let two = BigRational::from_integer(2.into());
    let mut lo = s_q.clone();
    let mut hi = (&s_q * &two).min(one);
    let mut cand = hi.clone();
    for _ in 0..opts.grow_steps {
        if cand <= lo {
            break;
        }
        match attempt(problem, &cand, &warm, opts, method, &mut nr)? {
            Some(r) => {
                lo = cand.clone();
                best = (cand.clone(), r);
            }
            None => hi = cand.clone(),
        }
        if lo == hi {
            break;
        }
        cand = (&lo + &hi) / &two;
    }
    let (scale, (setup, ex, verdicts, stats)) = best;
    nr.admm_iters = stats.0;
    nr.residual = stats.1;
    nr.converged = stats.2;
    nr.cex_rounds = stats.3;
    let meta = serde_json::json!({
        "producer": format!("netlyap {}", env!("CARGO_PKG_VERSION")),
        "method": method.name(),
        "seed": opts.base.seed,
        "samples": opts.samples,
        "hidden": opts.hidden,
        "outputs": opts.outputs,
        "epochs": opts.epochs,
        "admm_iterations": stats.0,
        "counterexample_rounds": stats.3,
        "quadratic_scale": qcert.scale,
    });
    let report = Report {
        t_synth: nr.t_setup + nr.t_r + nr.t_z + nr.t_fit,
        t_prove: nr.t_prove,
        tried: nr.tried.clone(),
        ..Report::default()
    };
    let (cert, report) = certify::finish(
        problem,
        Mode::Exact,
        &scale,
        &setup,
        &ex,
        verdicts,
        &opts.base,
        report,
        meta,
    )?;
    nr.t_prove = report.t_prove;
    nr.report = report;
    Ok((cert, nr))
}

/// (ADMM iterations, residual, converged, counterexample rounds).
type Stats = (usize, f64, bool, usize);

/// A scale that proved: its setup, exact design, (C2) verdicts and statistics.
type Proved = (Setup, Exact, Vec<Verdict>, Stats);

/// One scale: learn, fit, round, prove; `None` if it does not prove within the budget.
fn attempt(
    problem: &Problem,
    scale: &BigRational,
    warm: &Warm,
    opts: &NeuralOptions,
    method: Method,
    nr: &mut NeuralReport,
) -> Result<Option<Proved>, String> {
    let r = attempt_inner(problem, scale, warm, opts, method, nr);
    nr.tried
        .push((scale.to_f64().unwrap_or(0.0), matches!(r, Ok(Some(_)))));
    r
}

fn attempt_inner(
    problem: &Problem,
    scale: &BigRational,
    warm: &Warm,
    opts: &NeuralOptions,
    method: Method,
    nr: &mut NeuralReport,
) -> Result<Option<Proved>, String> {
    let n = problem.nodes.len();
    let ny = problem.n_outputs();
    let t0 = Instant::now();
    let co = CertifyOptions {
        samples: opts.samples,
        ..opts.base.clone()
    };
    // The drift f_i(x, 0, v) is spread equally over the pieces: every coupling piece gets its
    // share of the node's own damping, and with DNCL v = K_i x_i enters every piece
    // (B_v = w_p ∂f/∂v), so training K_i acts where the coupling is.
    let pieces: Vec<Vec<(Vec<usize>, BigRational)>> = (0..n)
        .map(|i| {
            let mut ps = certify::exact_pieces(problem, i);
            {
                let w = BigRational::new(1.into(), (ps.len() as i64).into());
                for p in &mut ps {
                    p.1 = w.clone();
                }
            }
            ps
        })
        .collect();
    let setup = certify::exact_setup(problem, pieces, scale, &co, &[], false)?;
    // Warm start at this scale: its own quadratic design if the SDP has a positive margin,
    // else the quadratic certificate's.
    // The fits' margin μ: half the quadratic design's where it has one (room between the
    // samples for the proofs), at least MU.
    let (p0, z0, mu) = match certify::solve_design(problem, &setup, certify::Aim::Margin)? {
        Some(d) if d.mu > 0.0 => {
            let z = node_supplies(problem, &setup, &d.q);
            (d.p, z, (d.mu / 2.0).max(MU))
        }
        _ => (warm.p.clone(), warm.r.clone(), MU_FALLBACK),
    };
    let mut learners = Vec::new();
    let mut tapes: Vec<Vec<PieceTape>> = Vec::new();
    for i in 0..n {
        let node = &problem.nodes[i];
        let d = node.states.len();
        let nv = if method == Method::Dncl {
            node.secondary.len()
        } else {
            0
        };
        let sel = certify::node_sel(problem, i);
        let mut pieces = Vec::new();
        let mut tp = Vec::new();
        for (k, (terms, drift)) in setup.pieces[i].iter().enumerate() {
            let fd = &setup.fields[i][k];
            let field = query::piece_field_free_v(problem, i, terms, drift, scale)?;
            let pt = PieceTape::new(&field, node.secondary.len(), nv);
            let embed = certify::piece_sel(problem, i, terms)
                .iter()
                .map(|g| {
                    sel.iter()
                        .position(|x| x == g)
                        .ok_or("a piece coordinate outside its node")
                })
                .collect::<Result<Vec<_>, _>>()?;
            pieces.push(PieceData {
                x_pos: fd.x_pos.clone(),
                embed,
                jac0: fd.jac.clone(),
                bv0: pt.sample(&vec![0.0; fd.jac.ncols()]).bv,
                samples: fd.samples.iter().map(|(z, _)| pt.sample(z)).collect(),
            });
            tp.push(pt);
        }
        let seed = quadratic::seed_for(opts.base.seed, &format!("{} neural {i}", problem.name));
        learners.push(NodeLearner {
            pieces,
            n_u: sel.len() - d,
            dim: sel.len(),
            storage: NeuralStorage::init(d, opts.hidden, opts.outputs, &p0[i], seed),
            gain: (nv > 0).then(|| DMatrix::zeros(nv, d)),
        });
        tapes.push(tp);
    }
    let maps: Vec<DMatrix<f64>> = (0..n)
        .map(|i| learn::selection_map(&certify::node_sel(problem, i), ny))
        .collect();
    let phi = learn::congruence_phi(maps);
    nr.t_setup += t0.elapsed().as_secs_f64();
    let aopts = AdmmOptions {
        max_iter: opts.admm_iters,
        eps: EPS,
        mu,
        train: Some(TrainOptions {
            epochs: opts.epochs,
            mu,
            train_gain: method == Method::Dncl,
            ..TrainOptions::default()
        }),
        // Retrain a node only when its convex fit stays 0.1% (of the mean ‖Z_i⁰‖_F) away from
        // its target: the fit alone then moves R_i, training moves V_i when it must.
        retrain_tol: 1e-3 * z0.iter().map(|z| z.norm()).sum::<f64>() / n.max(1) as f64,
        seed: opts.base.seed,
        ..AdmmOptions::default()
    };
    let sf = scale.to_f64().unwrap_or(0.0);
    let pb = certify::progress(
        opts.admm_iters as u64,
        &format!("{} ADMM at scale {sf:.4}", method.name()),
        opts.base.progress,
    );
    // Budget: stop when, after 3 iterations, the residual is still above 1% of Σ‖Z_i⁰‖_F and
    // has not halved (the local sets and the network LMI do not meet on these samples).
    let zsum: f64 = z0.iter().map(|z| z.norm()).sum();
    let first = std::sync::Mutex::new(None);
    let res = learn::admm(&mut learners, &z0, &phi, &aopts, &|k, r| {
        pb.set_position(k as u64);
        pb.set_message(format!("ADMM at {sf:.4}, residual {r:.1e}"));
        let mut f = first.lock().unwrap_or_else(|e| e.into_inner());
        let r0 = *f.get_or_insert(r);
        !(k >= 3 && r > 1e-2 * zsum && r > 0.5 * r0)
    })?;
    pb.finish_and_clear();
    for st in &res.stats {
        nr.t_r += st.r_update.as_secs_f64();
        nr.t_z += st.z_update.as_secs_f64();
    }
    let debug = std::env::var_os("NETLYAP_DEBUG").is_some();
    if debug {
        eprintln!(
            "neural at {sf}: mu {mu:e}, ADMM residuals {:?}",
            res.residuals
        );
        for st in &res.stats {
            eprintln!("  train losses {:?}", st.train_loss);
        }
    }
    let iters = res.residuals.len();
    let residual = res.residuals.last().copied().unwrap_or(0.0);
    let targets = res.z;
    for round in 0..=opts.rounds {
        let t1 = Instant::now();
        let fit = learn::joint_fit(&learners, &targets, &phi, EPS, mu);
        nr.t_fit += t1.elapsed().as_secs_f64();
        let Some(qs) = fit else {
            if debug {
                eprintln!("  round {round}: joint fit failed");
            }
            return Ok(None);
        };
        let ex = rationalise(problem, &learners, &qs)?;
        let queries = certify::c2_queries(problem, &setup, &ex)?;
        let t2 = Instant::now();
        let po = certify::search_prover(&opts.base.prover);
        let pb = certify::progress(
            queries.len() as u64,
            &format!("{} c2 at scale {sf:.4} (round {round})", method.name()),
            opts.base.progress,
        );
        let verdicts = certify::prove_many(&queries, &po, &pb);
        pb.finish_and_clear();
        nr.t_prove += t2.elapsed().as_secs_f64();
        if debug {
            eprintln!("  proofs {:.2}s", t2.elapsed().as_secs_f64());
            for (q, v) in queries.iter().zip(&verdicts) {
                eprintln!("  round {round}: {}: {}", q.label, certify::describe(v));
            }
        }
        if verdicts.iter().all(Verdict::is_certified) {
            return Ok(Some((
                setup,
                ex,
                verdicts,
                (iters, residual, res.converged, round),
            )));
        }
        if round == opts.rounds {
            break;
        }
        // Counterexamples join the samples of their piece; retrain towards Z_i and refit.
        let t3 = Instant::now();
        let mut k = 0;
        for (i, l) in learners.iter_mut().enumerate() {
            for (p, piece) in l.pieces.iter_mut().enumerate() {
                for z in certify::counterexamples(&verdicts[k]) {
                    piece.samples.push(tapes[i][p].sample(&z));
                }
                k += 1;
            }
        }
        let seeds: Vec<u64> = (0..n)
            .map(|i| {
                quadratic::seed_for(
                    opts.base.seed,
                    &format!("{} retrain {i} {round}", problem.name),
                )
            })
            .collect();
        learners
            .par_iter_mut()
            .zip(targets.par_iter())
            .zip(seeds.par_iter())
            .map(|((l, t), &s)| l.r_update(t, &aopts, s).map(|_| ()))
            .collect::<Result<Vec<()>, String>>()?;
        nr.t_fit += t3.elapsed().as_secs_f64();
    }
    Ok(None)
}

/// The exact design: rounded weights, supply rates (per piece), gains and ε/2.
fn rationalise(
    problem: &Problem,
    learners: &[NodeLearner],
    qs: &[Vec<DMatrix<f64>>],
) -> Result<Exact, String> {
    let rows = |m: &DMatrix<f64>| -> Vec<Vec<f64>> {
        (0..m.nrows())
            .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
            .collect()
    };
    let mut gains = Vec::new();
    for (node, l) in problem.nodes.iter().zip(learners) {
        gains.push(match &l.gain {
            Some(k) => round_matrix_dyadic(&rows(k), BITS).map_err(|e| e.to_string())?,
            None => vec![vec![BigRational::zero(); node.states.len()]; node.secondary.len()],
        });
    }
    Ok(Exact {
        storage: learners
            .iter()
            .map(|l| l.storage.to_storage(BITS))
            .collect::<Result<_, _>>()?,
        q: qs
            .iter()
            .map(|v| v.iter().map(|m| certify::round_sym(m, BITS)).collect())
            .collect(),
        tau: vec![],
        eps: certify::dyadic_down(EPS / 2.0, BITS),
        gains,
    })
}

/// The fraction of the problem's whole domain ΠD_i inside a certificate's set
/// Ω_c = {x ∈ ΠX_i : Σ V_i(x_i) ≤ c}, by Monte Carlo in f64 with a fixed seed (for
/// comparing regions; not part of any claim).
pub fn volume_fraction(
    problem: &Problem,
    cert: &Certificate,
    samples: usize,
) -> Result<f64, String> {
    let scale = parse_rational(&cert.scale).map_err(|e| e.to_string())?;
    let level = parse_rational(&cert.level)
        .map_err(|e| e.to_string())?
        .to_f64()
        .unwrap_or(0.0);
    let one = BigRational::one();
    let storages: Vec<StorageF64> = cert
        .nodes
        .iter()
        .map(|n| Storage::from_wire(&n.storage).map(|s| s.to_f64()))
        .collect::<Result<_, _>>()?;
    let doms: Vec<Vec<[f64; 2]>> = (0..problem.nodes.len())
        .map(|i| quadratic::box_f64(&node_box(problem, i, &one)))
        .collect();
    let boxes: Vec<Vec<[f64; 2]>> = (0..problem.nodes.len())
        .map(|i| quadratic::box_f64(&node_box(problem, i, &scale)))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(0x766f_6c75_6d65);
    let mut inside = 0usize;
    for _ in 0..samples {
        let mut v = 0.0;
        let mut in_box = true;
        for i in 0..problem.nodes.len() {
            let x: Vec<f64> = doms[i]
                .iter()
                .map(|[l, h]| rng.gen_range(*l..=*h))
                .collect();
            in_box &= x
                .iter()
                .zip(&boxes[i])
                .all(|(xv, [l, h])| l <= xv && xv <= h);
            v += storages[i].eval(&x);
        }
        if in_box && v <= level {
            inside += 1;
        }
    }
    Ok(inside as f64 / samples.max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_names_round_trip() {
        for m in [Method::Dnl, Method::Dncl] {
            assert_eq!(Method::parse(m.name()), Some(m));
        }
        assert_eq!(Method::parse("quadratic"), None);
    }

    #[test]
    fn other_modes_are_refused() {
        let p = Problem::from_str(&crate::model::cases::builtin("mg3").unwrap(), "mg3").unwrap();
        let opts = NeuralOptions {
            base: CertifyOptions {
                mode: Mode::Linearized,
                ..CertifyOptions::default()
            },
            ..NeuralOptions::default()
        };
        let e = certify_neural(&p, &opts, Method::Dnl).unwrap_err();
        assert!(e.contains("only --mode exact"), "{e}");
    }

    #[test]
    fn piece_tape_gives_the_field_and_its_secondary_jacobian() {
        // mg3 node 0, own piece: f = (−D1 d1 − p1 + v1)/J1 with p1 the own terms; ∂f/∂v1 = 1/J1.
        let p = Problem::from_str(&crate::model::cases::builtin("mg3").unwrap(), "mg3").unwrap();
        let pieces = certify::exact_pieces(&p, 0);
        let (terms, drift) = &pieces[0];
        let one = BigRational::one();
        let f = query::piece_field_free_v(&p, 0, terms, drift, &one).unwrap();
        let zero_gain = vec![vec![BigRational::zero(); 1]; 1];
        let g = query::piece_field(&p, 0, &zero_gain, terms, drift, &one).unwrap();
        let pt = PieceTape::new(&f, 1, 1);
        let t = Tape::new(&g.pool, &g.f);
        for z in [0.3, -1.2, 2.5] {
            let s = pt.sample(&[z]);
            let want = t.eval_f64(&[z]);
            assert!(
                (s.f0[0] - want[0]).abs() < 1e-12,
                "{} vs {}",
                s.f0[0],
                want[0]
            );
            assert!((s.bv[(0, 0)] - 1.0 / 1.2).abs() < 1e-12, "{}", s.bv[(0, 0)]);
        }
        // A neighbour piece has drift 0 and no v in its deviation: B_v = 0.
        let (terms, drift) = &pieces[1];
        let f = query::piece_field_free_v(&p, 0, terms, drift, &one).unwrap();
        let s = PieceTape::new(&f, 1, 1).sample(&[0.4, -0.7]);
        assert_eq!(s.bv[(0, 0)], 0.0);
    }

    #[test]
    fn volume_of_a_box_filling_level_is_the_box_share() {
        // With c huge, Ω_c is the whole box X = s·D: the fraction is s^n.
        let p = Problem::from_str(&crate::model::cases::builtin("mg3").unwrap(), "mg3").unwrap();
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/certificates/mg3/quadratic-linearized.cert.json"
        ))
        .unwrap();
        let mut cert: Certificate = serde_json::from_str(&text).unwrap();
        cert.scale = "1/2".into();
        cert.level = "1000000000".into();
        let v = volume_fraction(&p, &cert, 20_000).unwrap();
        assert!((v - 0.125).abs() < 0.01, "{v}");
        cert.level = "0".into();
        assert_eq!(volume_fraction(&p, &cert, 1000).unwrap(), 0.0);
    }
}
