//! Stage 7: from a (C2)-proved design to the certificate: the largest level c with (C3),
//! the (C4) and (C6) proofs of bounded mode, (C1)'s α, the supply rates R_i, the exact
//! network LMI and its pivots, and the certificate with every tree.

use std::time::Instant;

use num_rational::BigRational;
use num_traits::{Signed, ToPrimitive};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::certificate::*;
use super::lmi::lmi_matrix;
use super::method::progress;
use super::obligations::{c3_queries, c4_queries, c6_queries};
use super::peak;
use super::prove::{describe, leaves, prove_many, tree};
use super::round::{dyadic_down, Exact};
use super::target::{node_sel, Target};
use super::{CertifyOptions, Mode, Report};
use crate::sound::exact::{
    check_positive_definite, format_rational, ldlt_pivots_short, min_degree_order_sparse,
    rounded_pivots_sparse, SymSparse,
};
use crate::sound::prover::Verdict;
use crate::sound::query::{box_f64, node_box, QBox, Query};
use crate::sound::storage::{qmat_f64, QMat, Storage, StorageF64};

/// Candidate levels c for (C3), largest first: each is at most a bound of min V_i over
/// every face of X_i (the proofs decide). Quadratic storage: min over the face's hyperplane
/// of xᵀPx = b²/(P⁻¹)_jj, shaved by 2%. Neural storage (V ≥ xᵀPx): the face minimum sampled
/// on a grid, shaved by 3%, then the quadratic-part bound.
fn level_candidates(t: &Target, ex: &Exact) -> Result<Vec<BigRational>, String> {
    let mut cmin = f64::INFINITY;
    let mut smin = f64::INFINITY;
    for i in 0..t.problem.nodes.len() {
        let p = qmat_f64(ex.storage[i].p());
        let pinv = p.clone().try_inverse().ok_or("singular P")?;
        let bx = box_f64(&node_box(t.problem, i, &t.scale));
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
    let lp = qmat_f64(st.p()).symmetric_eigenvalues().max();
    match st {
        Storage::Quadratic { .. } => lp,
        Storage::Neural { w1, w2, .. } => {
            let norm2 = |m: &QMat| qmat_f64(m).singular_values().max();
            lp + (norm2(w1) * norm2(w2)).powi(2)
        }
    }
}

/// An upper bound of sup V(x)/|x|² over the cube [−r, r]^d (V neural, d its dimension), on
/// a grid of sub-cubes B (1024 for d = 1, 64 per side for d = 2, at most 4096 in all): on each,
/// the smaller of two bounds, both outward-rounded interval evaluations of `tape` = [V, the
/// entries of ∇²V]:
/// - ½λ_max of ∇²V enclosed over hull(B ∪ {0}) (Gershgorin): V(0) = 0 and ∇V(0) = 0, so
///   V(x) = ∫₀¹ (1 − t) xᵀ∇²V(tx) x dt, and tx stays in that hull;
/// - sup V(B) / min over B of |x|² (where B keeps away from 0).
fn growth_within(tape: &crate::model::expr::Tape, d: usize, r: f64) -> f64 {
    use crate::sound::interval::Interval;
    let per = (4096f64.powf(1.0 / d as f64) as usize).clamp(1, 1024);
    let (mut work, mut out) = (Vec::new(), Vec::new());
    let mut worst = 0.0f64;
    let mut idx = vec![0usize; d];
    loop {
        let b: Vec<(f64, f64)> = idx
            .iter()
            .map(|&k| {
                let lo = -r + 2.0 * r * k as f64 / per as f64;
                let hi = -r + 2.0 * r * (k + 1) as f64 / per as f64;
                (lo.next_down(), hi.next_up())
            })
            .collect();
        let hull: Vec<Interval> = b
            .iter()
            .map(|&(l, h)| Interval::new(l.min(0.0), h.max(0.0)))
            .collect();
        tape.eval_interval_into(&hull, &mut work, &mut out);
        let mut lam = 0.0f64;
        for j in 0..d {
            let off: f64 = (0..d)
                .filter(|&k| k != j)
                .map(|k| out[1 + j * d + k].mag())
                .sum();
            lam = lam.max(out[1 + j * d + j].hi() + off);
        }
        let mut bound = lam / 2.0;
        let near: f64 = b
            .iter()
            .map(|&(l, h)| {
                if l > 0.0 {
                    l * l
                } else if h < 0.0 {
                    h * h
                } else {
                    0.0
                }
            })
            .sum();
        if near > 0.0 {
            let x: Vec<Interval> = b.iter().map(|&(l, h)| Interval::new(l, h)).collect();
            tape.eval_interval_into(&x, &mut work, &mut out);
            bound = bound.min(out[0].hi() / (near * (1.0 - 1e-12)));
        }
        worst = worst.max(bound);
        if !worst.is_finite() {
            return f64::INFINITY;
        }
        let Some(j) = (0..d).find(|&j| idx[j] + 1 < per) else {
            break;
        };
        idx[j] += 1;
        for v in idx.iter_mut().take(j) {
            *v = 0;
        }
    }
    worst * (1.0 + 1e-9)
}

/// The largest r (by bisection, at least `r0`, at most `r_max`) found such that the ball
/// |x| ≤ r lies in Ω_c: every neural V_i ≤ g_i(r)|x_i|² on [−r, r]^d ([`growth_within`]),
/// quadratic V_i ≤ λ_max(P_i)|x_i|², so Σ_i V_i ≤ max_i g_i(r)·r² there, which must be ≤ c.
/// A figure of the report (not part of the claim), kept sound all the same.
fn inner_ball(storage: &[Storage], level: f64, r0: f64, r_max: f64) -> f64 {
    let tapes: Vec<(Option<crate::model::expr::Tape>, usize, f64)> = storage
        .iter()
        .map(|st| {
            let d = st.p().len();
            match st {
                Storage::Quadratic { .. } => (None, d, storage_growth(st)),
                Storage::Neural { .. } => {
                    let mut pool = crate::model::expr::Pool::new();
                    let x: Vec<_> = (0..d as u32).map(|k| pool.var(k)).collect();
                    let v = st.value_expr(&mut pool, &x);
                    let h = pool.hessian(v, d as u32);
                    let ids: Vec<_> = std::iter::once(v).chain(h.into_iter().flatten()).collect();
                    (Some(crate::model::expr::Tape::new(&pool, &ids)), d, 0.0)
                }
            }
        })
        .collect();
    let fits = |r: f64| {
        let g = tapes
            .iter()
            .map(|(t, d, lp)| t.as_ref().map_or(*lp, |t| growth_within(t, *d, r)))
            .fold(0.0, f64::max);
        g * r * r * (1.0 + 1e-9) <= level
    };
    let (mut lo, mut hi) = (r0, r_max);
    if lo >= hi {
        return r0.min(r_max);
    }
    if fits(hi) {
        return hi;
    }
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if fits(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// R_i = Σ_p E_pᵀ Q_p E_p (exact mode), or R_i itself.
fn supplies(t: &Target, ex: &Exact) -> Vec<QMat> {
    (0..t.nodes.len())
        .map(|i| match t.mode {
            Mode::Exact => {
                let n = node_sel(t.problem, i).len();
                let mut r = vec![vec![BigRational::default(); n]; n];
                for (k, piece) in t.nodes[i].pieces.iter().enumerate() {
                    let pos = &piece.embed;
                    for a in 0..pos.len() {
                        for b in 0..pos.len() {
                            r[pos[a]][pos[b]] += &ex.q[i][k][a][b];
                        }
                    }
                }
                r
            }
            _ => ex.q[i][0].clone(),
        })
        .collect()
}

fn wbox(b: &QBox) -> WireBox {
    b.iter()
        .map(|[l, h]| [format_rational(l), format_rational(h)])
        .collect()
}

/// The level c to aim the (C2) proofs at: the largest (C3) candidate
/// ([`level_candidates`]) and, for a target set E, at most the largest level whose set
/// {x ∈ ΠX_i : Σ_i V_i ≤ c} stays inside E (estimated on E's boundary along 4096 random
/// directions and the axes, shaved by 10%, so that leaves straddling the boundary of the
/// region still lie where the samples are; for neural storage only in the directions where
/// E's boundary comes before the box's): the samples lie in E.
pub(crate) fn level_target(t: &Target, ex: &Exact) -> Result<BigRational, String> {
    let face = level_candidates(t, ex)?[0].clone();
    let Some(e) = &t.within else {
        return Ok(face);
    };
    let problem = t.problem;
    let n = problem.n_states();
    let vf: Vec<StorageF64> = ex.storage.iter().map(Storage::to_f64).collect();
    let boxes: Vec<[f64; 2]> = (0..problem.nodes.len())
        .flat_map(|i| box_f64(&node_box(problem, i, &t.scale)))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(0x006c_6576_656c);
    let mut dirs: Vec<Vec<f64>> = Vec::new();
    for j in 0..n {
        for s in [-1.0, 1.0] {
            let mut d = vec![0.0; n];
            d[j] = s;
            dirs.push(d);
        }
    }
    for _ in 0..4096 {
        // Gaussian directions by Box–Muller (uniform on the sphere).
        let d: Vec<f64> = (0..n)
            .map(|_| {
                let (u1, u2): (f64, f64) = (rng.gen_range(1e-12..1.0), rng.gen_range(0.0..1.0));
                (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
            })
            .collect();
        dirs.push(d);
    }
    let neural = ex
        .storage
        .iter()
        .any(|s| matches!(s, Storage::Neural { .. }));
    let mut cmin = f64::INFINITY;
    for d in &dirs {
        // The boundary of E ∩ ΠX_i along d.
        let mut q = 0.0;
        let mut tb = f64::INFINITY;
        let mut off = 0;
        for (i, node) in problem.nodes.iter().enumerate() {
            let di = &d[off..off + node.states.len()];
            for a in 0..di.len() {
                for b in 0..di.len() {
                    q += e.s[i][(a, b)] * di[a] * di[b];
                }
            }
            off += node.states.len();
        }
        for (j, &dj) in d.iter().enumerate() {
            if dj > 0.0 {
                tb = tb.min(boxes[j][1] / dj);
            } else if dj < 0.0 {
                tb = tb.min(boxes[j][0] / dj);
            }
        }
        let te = if q > 0.0 {
            1.0 / q.sqrt()
        } else {
            f64::INFINITY
        };
        let tt = te.min(tb);
        if !tt.is_finite() {
            continue;
        }
        // Shaved by 10% where E's boundary comes first. Neural storage, where the box's
        // does: the samples reach the box there and the sampled face candidate (already
        // shaved by 3%) is the bound. (Measured: the same rule for quadratic storage makes
        // the quadratic level search on case I end lower, 0.38 of the domain against 0.44,
        // so quadratic storage keeps the 10% everywhere.)
        let shave = if te < tb || !neural { 0.9 } else { 1.0 };
        let mut v = 0.0;
        let mut off = 0;
        for (i, node) in problem.nodes.iter().enumerate() {
            let xi: Vec<f64> = d[off..off + node.states.len()]
                .iter()
                .map(|x| x * tt)
                .collect();
            v += vf[i].eval(&xi);
            off += node.states.len();
        }
        cmin = cmin.min(shave * v);
    }
    let fit = dyadic_down(cmin, 24);
    Ok(if fit.is_positive() && fit < face {
        fit
    } else {
        face
    })
}

/// The certificate of a (C2)-proved design (proved with `outside` leaves at `level_max`), and
/// the report with what was measured.
pub(crate) fn finish(
    t: &Target,
    ex: &Exact,
    c2v: Vec<Verdict>,
    level_max: &BigRational,
    opts: &CertifyOptions,
    mut report: Report,
    meta: serde_json::Value,
) -> Result<(Certificate, Report), String> {
    let problem = t.problem;
    let n = problem.nodes.len();
    // The (C2) trees hold at every level ≤ level_max (an `outside` leaf at level_max is one
    // at any smaller c): the largest candidate ≤ level_max that passes (C3).
    let mut candidates = vec![level_max.clone()];
    candidates.extend(
        level_candidates(t, ex)?
            .into_iter()
            .filter(|c| c < level_max),
    );
    let c4q = c4_queries(t)?;
    let c6q = c6_queries(t)?;
    peak::boundary("other");
    let t1 = Instant::now();
    // (C3) with the largest candidate level that proves; then (C4), (C6).
    let mut chosen = None;
    for (k, level) in candidates.iter().enumerate() {
        let c3q = c3_queries(t, ex, level);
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
    let (level, c3q, v3) = chosen.ok_or("not proved: no candidate level c")?;
    let rest: Vec<Query> = c4q.iter().chain(&c6q).cloned().collect();
    let pb = progress(rest.len() as u64, "c4, c6", opts.progress);
    let vr = prove_many(&rest, &opts.prover, &pb);
    pb.finish_and_clear();
    report.t_prove += t1.elapsed().as_secs_f64();
    peak::boundary("proofs");
    for (qq, vv) in rest.iter().zip(&vr) {
        if !vv.is_certified() {
            return Err(format!("not proved: {} ({})", qq.label, describe(vv)));
        }
    }
    let (v4, v6) = vr.split_at(c4q.len());
    // C1: α = λ_min(P)/2, checked exactly.
    let mut alphas = Vec::new();
    for st in &ex.storage {
        let p = qmat_f64(st.p());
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
    peak::boundary("other");
    let supplies = supplies(t, ex);
    let a = lmi_matrix(t, &supplies, &ex.tau, &ex.eps)?;
    let order = min_degree_order_sparse(&a);
    // Rank 0 runs the exact LMI and broadcasts its pivots (one process: a call).
    let (pivots, frac_bits) = crate::dist::root(|| lmi_pivots(&a, &order))?;
    peak::boundary("LMI");
    // Assemble: the queries and verdicts are in node order, so each node takes its share.
    let c2q = super::obligations::c2_queries(t, ex, Some(level_max))?;
    let (mut k2, mut k3, mut k4) = (0, 0, 0);
    let mut nodes = Vec::new();
    for i in 0..n {
        let node = &problem.nodes[i];
        let mut c2 = Vec::new();
        for (k, piece) in t.nodes[i].pieces.iter().enumerate() {
            c2.push(PieceCert {
                terms: piece
                    .terms
                    .iter()
                    .map(|&t| problem.couplings[t].name.clone())
                    .collect(),
                drift: format_rational(&piece.drift),
                q: mat_to_wire(&ex.q[i][k]),
                bx: wbox(&c2q[k2].bx),
                tree: tree(&c2v[k2])?.to_wire(),
                basis: c2q[k2].basis.as_ref().map(mat_to_wire),
            });
            k2 += 1;
        }
        let mut c3 = Vec::new();
        for _ in 0..2 * node.states.len() {
            c3.push(ProofCert {
                bx: wbox(&c3q[k3].bx),
                tree: tree(&v3[k3])?.to_wire(),
            });
            k3 += 1;
        }
        let mut c4 = Vec::new();
        if t.mode == Mode::Bounded {
            for _ in 0..2 * node.inputs.len() {
                c4.push(ProofCert {
                    bx: wbox(&c4q[k4].bx),
                    tree: tree(&v4[k4])?.to_wire(),
                });
                k4 += 1;
            }
        }
        nodes.push(NodeCert {
            name: node.name.clone(),
            storage: StorageCert::from(&ex.storage[i]),
            alpha: format_rational(&alphas[i]),
            gain: mat_to_wire(&ex.gains[i]),
            supply: mat_to_wire(&supplies[i]),
            input_box: t.nodes[i].input_box.as_ref().map(wbox),
            c2,
            c3,
            c4,
        });
    }
    let linearized = (t.mode == Mode::Linearized).then(|| LinearizedCert {
        m: t.m.as_ref().expect("M in linearized mode").to_wire(),
    });
    let bounded = if t.mode == Mode::Bounded {
        let mut terms = Vec::new();
        for (k, c) in problem.couplings.iter().enumerate() {
            terms.push(BoundedTermCert {
                name: c.name.clone(),
                j: t.bounds[k].j.iter().map(format_rational).collect(),
                gamma: format_rational(&t.bounds[k].gamma),
                tau: format_rational(&ex.tau[k]),
                bx: wbox(&c6q[k].bx),
                tree: tree(&v6[k])?.to_wire(),
            });
        }
        Some(BoundedCert { terms })
    } else {
        None
    };
    // Report.
    report.leaves = (leaves(&c2v), leaves(&v3), leaves(v4), leaves(v6));
    for vv in c2v.iter().chain(&v3).chain(&vr) {
        if let Verdict::Certified(tr) = vv {
            let (a, b, c, d) = tr.method_counts();
            report.methods.0 += a;
            report.methods.1 += b;
            report.methods.2 += c;
            report.methods.3 += d;
        }
    }
    report.scale = t.scale.to_f64().unwrap_or(0.0);
    report.level = level.to_f64().unwrap_or(0.0);
    report.epsilon = ex.eps.to_f64().unwrap_or(0.0);
    let lmax = ex.storage.iter().map(storage_growth).fold(0.0, f64::max);
    let mut r = (report.level / lmax).sqrt();
    let mut r_max = f64::INFINITY;
    for i in 0..n {
        for b in node_box(problem, i, &t.scale) {
            r_max = r_max
                .min(b[0].abs().to_f64().unwrap_or(0.0))
                .min(b[1].to_f64().unwrap_or(0.0));
        }
    }
    r = r.min(r_max);
    if ex
        .storage
        .iter()
        .any(|s| matches!(s, Storage::Neural { .. }))
    {
        // The norm bound ignores cancellation between hidden units; the Hessian's does not.
        r = inner_ball(&ex.storage, report.level, r, r_max);
    }
    report.inner_ball = r;
    let cert = Certificate {
        format_version: FORMAT_VERSION,
        problem: ProblemRef {
            name: problem.name.clone(),
            sha256: problem.sha256.clone(),
        },
        mode: t.mode.name().into(),
        scale: format_rational(&t.scale),
        level: format_rational(&level),
        epsilon: format_rational(&ex.eps),
        nodes,
        linearized,
        bounded,
        lmi: LmiCert {
            order,
            pivots: pivots.iter().map(format_rational).collect(),
            frac_bits,
        },
        meta,
    };
    // Stage 7½: the self-check, repairing leaves the checker refutes.
    let mut cert = cert;
    let mut keyed: Vec<(String, &Query)> = Vec::new();
    for q in c2q.iter().chain(&c3q).chain(&c4q) {
        keyed.push((q.label.clone(), q));
    }
    for (k, q) in c6q.iter().enumerate() {
        keyed.push((format!("bounded.terms[{k}]"), q));
    }
    match super::repair::check_and_repair(problem, &mut cert, &keyed, &opts.prover) {
        Ok(n) => report.repairs = n,
        Err(e) => report.self_check = Some(e),
    }
    Ok((cert, report))
}

/// Longest exact LDLᵀ pivot, in characters, that a certificate records; beyond it (the
/// checker reads numbers of at most 2000) the rounded elimination is used.
const MAX_EXACT_PIVOT_LEN: usize = 1000;

/// Largest LMI dimension whose pivots a certificate may record exactly (the checker's exact
/// LDLᵀ is dense and refuses larger ones, certificates/README.md "Network LMI"); above it
/// the rounded elimination is used whatever the pivots' length.
const MAX_EXACT_LMI_DIM: usize = 256;

/// The network LMI's pivots in `order`: exact LDLᵀ when every pivot is short and the
/// dimension at most [`MAX_EXACT_LMI_DIM`] (all committed certificates of the small cases),
/// else the rounded elimination on the grid 2^−B for the
/// first B of 64, 128, 256 whose pivots are all > 0 (`frac_bits` = Some(B)).
fn lmi_pivots(a: &SymSparse, order: &[usize]) -> Result<(Vec<BigRational>, Option<u32>), String> {
    let short = match a.dim() <= MAX_EXACT_LMI_DIM {
        true => ldlt_pivots_short(a, order, MAX_EXACT_PIVOT_LEN)
            .map_err(|e| format!("not proved: network LMI: {e:?}"))?,
        false => None,
    };
    if let Some(pivots) = short {
        if let Some((k, p)) = pivots.iter().enumerate().find(|(_, p)| !p.is_positive()) {
            return Err(format!(
                "not proved: network LMI pivot {k} is {} ≤ 0",
                format_rational(p)
            ));
        }
        return Ok((pivots, None));
    }
    let mut last = String::new();
    for bits in [64, 128, 256] {
        match rounded_pivots_sparse(a, order, bits) {
            Ok(p) => return Ok((p, Some(bits))),
            Err(e) => last = e.to_string(),
        }
    }
    Err(format!(
        "not proved: network LMI: the exact pivots are too long to record and the rounded \
         elimination fails on the grid 2^-256 ({last})"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::methods::learn::NeuralStorage;
    use nalgebra::DMatrix;

    /// Three one-dimensional nodes with the "flat inside" shape on [−3, 3].
    fn shaped() -> Vec<Storage> {
        [1.1, 0.9, 1.3]
            .iter()
            .enumerate()
            .map(|(i, &p)| {
                let mut v = NeuralStorage::init(1, 6, 3, &DMatrix::from_element(1, 1, p), i as u64);
                assert!(v.shape_flat_inside(&[3.0], 0.3));
                v.to_storage(20).unwrap()
            })
            .collect()
    }

    #[test]
    fn the_inner_ball_lies_in_the_sublevel_set_and_is_not_far_inside_it() {
        let st = shaped();
        let vf: Vec<StorageF64> = st.iter().map(Storage::to_f64).collect();
        let c = 0.97
            * vf.iter()
                .flat_map(|v| [v.eval(&[3.0]), v.eval(&[-3.0])])
                .fold(f64::INFINITY, f64::min);
        let lmax = st.iter().map(storage_growth).fold(0.0, f64::max);
        let r_norm = (c / lmax).sqrt();
        let r = inner_ball(&st, c, r_norm, 3.0);
        // Sound: Σ V_i ≤ c on the sphere of radius r (20 000 directions and the axes).
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut dirs: Vec<[f64; 3]> = (0..3)
            .flat_map(|j| {
                [1.0, -1.0].map(|s| {
                    let mut d = [0.0; 3];
                    d[j] = s;
                    d
                })
            })
            .collect();
        dirs.extend((0..20_000).map(|_| [0; 3].map(|_| rng.gen_range(-1.0..1.0f64))));
        for d in dirs {
            let n = d.iter().map(|a| a * a).sum::<f64>().sqrt();
            let s: f64 = (0..3).map(|i| vf[i].eval(&[r * d[i] / n])).sum();
            assert!(s <= c, "Σ V = {s} > c = {c} at radius {r}");
        }
        // Tight: within 5 % of where the steepest V_i alone reaches c on an axis.
        let mut axis = 3.0f64;
        for v in &vf {
            let (mut lo, mut hi) = (0.0, 3.0);
            for _ in 0..60 {
                let m = 0.5 * (lo + hi);
                if v.eval(&[m]).max(v.eval(&[-m])) <= c {
                    lo = m;
                } else {
                    hi = m;
                }
            }
            axis = axis.min(lo);
        }
        assert!(r >= 0.95 * axis, "r = {r}, axis extent {axis}");
        // The norm bound ‖W1‖‖W2‖ does not see the outputs cancel.
        assert!(r_norm < 0.5 * r, "norm bound {r_norm}, r = {r}");
    }
}
