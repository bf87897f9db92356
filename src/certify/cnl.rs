//! The paper's centralised neural baselines CNL and CNCL (§IV): one neural Lyapunov function
//! V(x) = |W2 tanh(W1 x)|² + xᵀPx of the whole network, trained centrally on samples of D
//! (CNCL: with a linear controller v = Kx trained with it, from the LQR gain), then proved by
//! the same interval prover as every other certificate: (Z2) over D with `outside` leaves at
//! the level c, and (Z3') one tree per face of D (certificates/README.md, "Central
//! certificates").
//!
//! Design (docs/design.md §8): the warm start is QL's (QCL's) P, normalised so that level 1
//! is the largest ellipsoid inside D, with half of it kept as P and the network part trained
//! to fill the rest ([`crate::methods::learn::train_central`]: decrease on the target set
//! {V ≤ 1}, V ≥ 1 on the faces, V ≤ 1 inside as the pressure that grows the region). The level
//! search starts just below the smallest V seen on dense samples of the faces, multiplies by
//! 0.7 after each failure (a failed face tree or a failed decrease tree) and bisects
//! (geometrically) after the first success.

use std::time::Instant;

use nalgebra::DMatrix;
use num_rational::BigRational;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::central::{
    assemble, deadline_passed, jacobian, level_search, lqr, lyapunov, model_m, q_f64, say,
    short_below, CentralCertified, CentralOptions, CentralReport, Kind, Parts,
};
use super::method::seed_for;
use super::round::dyadic;
use crate::methods::learn::{train_central, CentralSample, CentralTrainOptions, NeuralStorage};
use crate::model::expr::{Id, Tape};
use crate::model::problem::Problem;
use crate::sound::prover::{self, ProverOptions, Tree, Verdict};
use crate::sound::query::{self, Field};
use crate::sound::storage::{QMat, StorageF64};

/// Hidden width h of the central network (measured on mg3: h = 16, m = 8 gave share 0.782
/// against 0.791, 13 % more leaves and a checker about twice as slow, under the same load).
pub const HIDDEN: usize = 8;
/// Output width m of the central network.
pub const OUTPUTS: usize = 4;
/// Share of P̂ kept as the quadratic part of the initial V.
const KEEP_P: f64 = 0.5;
/// Fractional bits of the rationalised weights, P and K.
const FRAC_BITS: u32 = 20;
/// Samples per face of D for the level's starting point (not a proof).
const FACE_PROBE: usize = 2000;

/// F(x; v = 0) and ∂F/∂v at x, in f64.
struct Sampler {
    tape: Tape,
    n: usize,
    nv: usize,
}

impl Sampler {
    fn new(free: &Field, n: usize, nv: usize) -> Sampler {
        let mut pool = free.pool.clone();
        let mut ids: Vec<Id> = free.f.clone();
        for &f in &free.f {
            for c in 0..nv {
                ids.push(pool.deriv(f, (n + c) as u32));
            }
        }
        Sampler {
            tape: Tape::new(&pool, &ids),
            n,
            nv,
        }
    }

    fn sample(&self, x: Vec<f64>) -> CentralSample {
        let mut at = x.clone();
        at.resize(self.n + self.nv, 0.0);
        let out = self.tape.eval_f64(&at);
        let f0 = out[..self.n].to_vec();
        let bv = DMatrix::from_row_slice(self.n, self.nv, &out[self.n..]);
        CentralSample { x, f0, bv }
    }
}

fn uniform(rng: &mut ChaCha8Rng, dbox: &[[f64; 2]], shrink: f64) -> Vec<f64> {
    dbox.iter()
        .map(|[l, h]| shrink * rng.gen_range(*l..*h))
        .collect()
}

/// Points on face (j, upper) of D: `k` uniform ones.
fn face_points(rng: &mut ChaCha8Rng, dbox: &[[f64; 2]], k: usize) -> Vec<Vec<f64>> {
    let mut out = Vec::new();
    for j in 0..dbox.len() {
        for side in 0..2 {
            for _ in 0..k {
                let mut x = uniform(rng, dbox, 1.0);
                x[j] = dbox[j][side];
                out.push(x);
            }
        }
    }
    out
}

/// What one attempt at a level proved.
struct Proved {
    decrease: Tree,
    basis: Option<QMat>,
    faces: Vec<Tree>,
}

/// Train, rationalise and certify (CNL or CNCL).
pub fn run(
    problem: &Problem,
    kind: Kind,
    opts: &CentralOptions,
) -> Result<CentralCertified, String> {
    problem.check_identity_outputs()?;
    let t0 = Instant::now();
    let mq = model_m(problem, opts.mode)?;
    let n = problem.n_states();
    let nv: usize = problem.nodes.iter().map(|nd| nd.secondary.len()).sum();
    if kind.has_gain() && nv == 0 {
        return Err(format!(
            "{} needs secondary inputs (the problem has none)",
            kind.name()
        ));
    }
    let free = query::network_field(problem, None, mq.as_ref())?;
    let jac = jacobian(&free, n + nv);
    let a = jac.columns(0, n).into_owned();
    let b = jac.columns(n, nv).into_owned();
    let k0 = if kind.has_gain() {
        lqr(&a, &b).ok_or("the Riccati iteration failed (is the linearisation Hurwitz?)")?
    } else {
        DMatrix::zeros(nv, n)
    };
    let acl = &a + &b * &k0;
    let qw = DMatrix::<f64>::identity(n, n) + k0.transpose() * &k0;
    let p0 = lyapunov(&acl, &qw).ok_or(
        "the Lyapunov equation has no solution (singular, or the linearised network is not Hurwitz)",
    )?;
    let pinv = p0.clone().cholesky().ok_or(
        "the Lyapunov equation's P is not positive definite: the linearised network is not Hurwitz",
    )?;
    let pinv = pinv.inverse();
    let dbox: Vec<[f64; 2]> = free.bx[..n]
        .iter()
        .map(|[l, h]| [q_f64(l), q_f64(h)])
        .collect();
    let face_level = (0..n)
        .flat_map(|j| dbox[j].map(|b| b * b / pinv[(j, j)]))
        .fold(f64::INFINITY, f64::min);
    let phat = &p0 / face_level;
    // Samples: the paper's 2000 (4000 from ten states on), plus a tenth near the origin at
    // two scales (the decrease is asked relative to |x|², so these carry the linearisation).
    let mut rng = ChaCha8Rng::seed_from_u64(seed_for(0, kind.name()));
    let sampler = Sampler::new(&free, n, nv);
    let ns = if n >= 10 { 4000 } else { 2000 };
    let mut dec = Vec::with_capacity(ns + ns / 5);
    for (count, shrink) in [(ns, 1.0), (ns / 10, 0.1), (ns / 10, 0.01)] {
        for _ in 0..count {
            let x = uniform(&mut rng, &dbox, shrink);
            dec.push(sampler.sample(x));
        }
    }
    let faces = face_points(&mut rng, &dbox, 100);
    let lmin = phat.clone().symmetric_eigen().eigenvalues.min();
    let mut init = NeuralStorage::init(
        n,
        HIDDEN,
        OUTPUTS,
        &(&phat * KEEP_P),
        seed_for(1, kind.name()),
    );
    for (j, [l, h]) in dbox.iter().enumerate() {
        let half = 0.5 * (h - l);
        init.w1.column_mut(j).scale_mut(1.0 / half);
    }
    let eps_f = 1.0 / (256.0 * face_level);
    let epsilon = short_below(eps_f);
    let mut topts = CentralTrainOptions {
        epsilon: q_f64(&epsilon),
        ..CentralTrainOptions::default()
    };
    topts.adam.mu = q_f64(&epsilon);
    topts.adam.p_min = 0.1 * KEEP_P * lmin;
    topts.adam.seed = seed_for(2, kind.name());
    let w2_before = init.w2.norm();
    let mut gain = kind.has_gain().then(|| k0.clone());
    let trained = train_central(&dec, &faces, &init, gain.as_mut(), &topts);
    say(
        opts,
        &format!(
            "{}: trained {} epochs: loss {:.3e}, decrease violated at {} of {} samples, containment at {} of {} face samples, V <= 1 at {:.3} of D's samples; |W2| {:.3} -> {:.3}",
            kind.name(),
            trained.epochs,
            trained.loss,
            trained.decrease_violations,
            dec.len(),
            trained.face_violations,
            faces.len(),
            trained.inside,
            w2_before,
            trained.storage.w2.norm()
        ),
    );
    // The linearised margin at the origin (the `T` leaves there need it > 0):
    // λ_min(−(H̃A + AᵀH̃) − 2εI), H̃ = ∇²V(0)/2, A the closed loop's Jacobian.
    let ht = trained.storage.hessian_at_origin() * 0.5;
    let acl_t = &a + &b * gain.as_ref().unwrap_or(&DMatrix::zeros(nv, n));
    let lin = -(&ht * &acl_t + acl_t.transpose() * &ht) - DMatrix::identity(n, n) * (2.0 * eps_f);
    let lin_margin = lin.symmetric_eigen().eigenvalues.min();
    say(
        opts,
        &format!(
            "{}: linearised margin at the origin {lin_margin:.3e}",
            kind.name()
        ),
    );
    let storage = trained.storage.to_storage(FRAC_BITS)?;
    let pf = crate::sound::storage::qmat_f64(storage.p());
    let plo = pf.symmetric_eigen().eigenvalues.min();
    if plo <= 0.0 {
        return Err(format!(
            "{}: the trained P is not positive definite",
            kind.name()
        ));
    }
    let alpha = short_below(0.5 * plo);
    let kf = gain.unwrap_or_else(|| DMatrix::zeros(nv, n));
    let kq: QMat = (0..nv)
        .map(|r| (0..n).map(|c| dyadic(kf[(r, c)], FRAC_BITS)).collect())
        .collect();
    let field = query::network_field(problem, Some(&kq), mq.as_ref())?;
    let vf = storage.to_f64();
    let probe = face_points(&mut rng, &dbox, FACE_PROBE);
    let face_min = probe
        .iter()
        .map(|x| vf.eval(x))
        .fold(f64::INFINITY, f64::min);
    let t_design = t0.elapsed().as_secs_f64();
    let mut report = CentralReport {
        face_level: face_min,
        epsilon: q_f64(&epsilon),
        t_design,
        gain_norm: kf.norm(),
        ..Default::default()
    };
    let search = ProverOptions {
        fail_fast: true,
        ..opts.prover.clone()
    };
    let t1 = Instant::now();
    let last_reason = std::cell::RefCell::new(String::new());
    let attempt = &mut |c: &BigRational| -> Result<Option<Proved>, String> {
        let mut trees = Vec::new();
        for j in 0..n {
            for upper in [false, true] {
                let q = query::central_face(
                    &field.bx[..n].to_vec(),
                    &field.names[..n],
                    &storage,
                    c,
                    j,
                    upper,
                );
                match prover::prove(&q, &search) {
                    Verdict::Certified(t) => trees.push(t),
                    v => {
                        *last_reason.borrow_mut() =
                            format!("{}: {}", q.label, super::prove::describe(&v));
                        return Ok(None);
                    }
                }
            }
        }
        let mut q = query::central_decrease(&field, &storage, &epsilon, c)?;
        q.basis = query::choose_basis_until(&q, opts.prover.deadline);
        let basis = q.basis.clone();
        Ok(match prover::prove(&q, &search) {
            Verdict::Certified(t) => Some(Proved {
                decrease: t,
                basis,
                faces: trees,
            }),
            v => {
                let at = match &v {
                    Verdict::Inconclusive { unproved, .. } => unproved
                        .first()
                        .map(|(b, g)| {
                            format!(
                                " (first unproved leaf {b:.3?}, G in [{:.3e}, {:.3e}])",
                                g.lo(),
                                g.hi()
                            )
                        })
                        .unwrap_or_default(),
                    _ => String::new(),
                };
                *last_reason.borrow_mut() = format!("decrease: {}{at}", super::prove::describe(&v));
                None
            }
        })
    };
    let mut tries = 0;
    let mut go = |_: f64| {
        tries += 1;
        tries <= 24
    };
    let found = level_search(
        opts,
        kind,
        0.98 * face_min,
        0.7,
        &mut go,
        &mut report,
        attempt,
    )?;
    let Some((level, proved)) = found else {
        return Err(format!(
            "{}: no level proved (trained V: smallest value sampled on the faces {face_min:.4e}; levels tried {:?}; the last: {}){}",
            kind.name(),
            report.tried.iter().map(|t| t.0).collect::<Vec<_>>(),
            last_reason.borrow(),
            if deadline_passed(opts) { "; time limit reached" } else { "" }
        ));
    };
    report.t_prove = t1.elapsed().as_secs_f64();
    report.level = q_f64(&level);
    let (share, ball) = measure(&vf, &dbox, report.level);
    report.share = share;
    report.inner_ball = ball;
    report.leaves = proved.decrease.leaves();
    report.methods = proved.decrease.method_counts();
    let cert = assemble(
        problem,
        kind,
        opts.mode,
        Parts {
            level: &level,
            epsilon: &epsilon,
            storage: &storage,
            alpha: &alpha,
            gain: &kq,
            m: mq.as_ref(),
            bx: &field.bx[..n],
            decrease: &proved.decrease,
            basis: proved.basis.as_ref(),
            containment: Some(&proved.faces),
        },
        vec![
            ("face_min_sampled", format!("{face_min:.6e}").into()),
            (
                "w2_norm",
                format!("{w2_before:.4} -> {:.4}", trained.storage.w2.norm()).into(),
            ),
            ("train_epochs", trained.epochs.into()),
        ],
    );
    Ok(CentralCertified { cert, report })
}

/// vol(Ω_c)/vol(D) by 20 000 uniform points of D (fixed seed), and the largest ball about
/// 0 inside Ω_c, by bisection along 2000 random directions (both estimates, for the report).
fn measure(v: &StorageF64, dbox: &[[f64; 2]], c: f64) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(super::measure::BOX_SHARE_SEED);
    let share = super::measure::share_of_box(v, dbox, c, &mut rng);
    let n = dbox.len();
    let rmax = dbox
        .iter()
        .map(|[l, h]| l.abs().min(h.abs()))
        .fold(f64::INFINITY, f64::min);
    let mut ball = rmax;
    for _ in 0..2000 {
        let g: Vec<f64> = (0..n).map(|_| rng.gen_range(-1.0f64..1.0)).collect();
        let norm = g.iter().map(|a| a * a).sum::<f64>().sqrt().max(1e-300);
        let at = |r: f64| g.iter().map(|a| a / norm * r).collect::<Vec<f64>>();
        if v.eval(&at(ball)) <= c {
            continue;
        }
        let (mut lo, mut hi) = (0.0, ball);
        for _ in 0..40 {
            let m = 0.5 * (lo + hi);
            if v.eval(&at(m)) <= c {
                lo = m;
            } else {
                hi = m;
            }
        }
        ball = lo;
    }
    (share, ball)
}
