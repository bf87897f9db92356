//! The quadratic method (`--method quadratic`): storage functions V_i = xᵀP_i x and supply
//! rates from one SDP over the per-node dissipation inequalities — linearised at the origin
//! with a margin, and sampled on the target box with the true nonlinear field — jointly with
//! the network LMI. Per target it proposes up to three such *margin* designs (the later ones
//! with the counterexamples of the earlier ones among the samples); in exact mode, when they
//! fail or hit a search limit of the prover, one *taylor2-aimed* design: every piece must
//! pass the `taylor2` leaf test on each orthant of its box, with the largest margin relative
//! to its Hessian variation (it certifies small boxes of stiff networks such as IEEE 123).
//!
//! For V_i = xᵀP_i x and a (C2) field F(z), the query G(z) = zᵀQz − 2xᵀP_i F(z) is linear in
//! (P_i, Q) at every fixed z, so sampled constraints G(z_s) ≥ μ|z_s|² are linear; at the
//! origin G ≈ zᵀ(Q − L(P_i))z with L(P) = E_xᵀPA + AᵀPE_x, A = ∂F/∂z(0).

use std::collections::{BTreeMap, BTreeSet};

use nalgebra::DMatrix;
use num_rational::BigRational;
use num_traits::{One, ToPrimitive};

use crate::certify::method::{
    AfterLimit, Candidate, DesignLog, DriftSplit, Feedback, LevelStart, Method, SearchPlan,
    Session, StorageForm,
};
use crate::certify::target::{Ellipsoid, FieldData, Target};
use crate::certify::{Certified, Mode};
use crate::methods::sdp::{AffExpr, AffMat, Sdp, SolveOptions, SparseSym, SymMat};
use crate::model::expr::Tape;
use crate::sound::interval::Interval;
use crate::sound::query::{box_f64, Field};

/// The Hessian of the Lie-derivative part of a (C2) query over one box, split by the
/// entries of P: with g_ab(z) = 2(x_a F_b + x_b F_a) (a < b) and g_aa = 2x_a F_a, the query
/// is G = zᵀQz − Σ_{a≤b} P_ab g_ab, so its interval Hessian over the box is contained in
/// 2Q − Σ P_ab [K_ab ± R_ab]. Used to design for the `taylor2` leaf test (untrusted: the
/// prover re-derives the enclosure of the rounded design).
#[derive(Clone, Debug)]
pub struct TaylorBox {
    /// The (a, b) pairs, a ≤ b, in the order of `mid` and `rows`.
    pub pairs: Vec<(usize, usize)>,
    /// Midpoint matrices K_ab.
    pub mid: Vec<DMatrix<f64>>,
    /// Row sums of the radius matrices R_ab.
    pub rows: Vec<Vec<f64>>,
}

/// The [`TaylorBox`] data of `field` over each box of `boxes`.
pub fn taylor_boxes(field: &Field, boxes: &[Vec<[f64; 2]>]) -> Vec<TaylorBox> {
    let n = field.dim();
    let d = field.x_vars.len();
    let mut pool = field.pool.clone();
    let mut pairs = Vec::new();
    let mut ids = Vec::new();
    for a in 0..d {
        for b in a..d {
            let xa = pool.var(field.x_vars[a]);
            let xb = pool.var(field.x_vars[b]);
            let t = if a == b {
                pool.mul(xa, field.f[a])
            } else {
                let t1 = pool.mul(xa, field.f[b]);
                let t2 = pool.mul(xb, field.f[a]);
                pool.add(t1, t2)
            };
            let two = pool.int(2);
            let g = pool.mul(two, t);
            let h = pool.hessian(g, n as u32);
            for j in 0..n {
                for k in j..n {
                    ids.push(h[j][k]);
                }
            }
            pairs.push((a, b));
        }
    }
    let tape = Tape::new(&pool, &ids);
    let per = n * (n + 1) / 2;
    boxes
        .iter()
        .map(|bx| {
            let x: Vec<Interval> = bx
                .iter()
                .map(|[l, h]| Interval::new(l.next_down(), h.next_up()))
                .collect();
            let v = tape.eval_interval(&x);
            let mut mid = Vec::new();
            let mut rows = Vec::new();
            for pi in 0..pairs.len() {
                let mut m = DMatrix::zeros(n, n);
                let mut r = vec![0.0; n];
                let mut idx = pi * per;
                for j in 0..n {
                    for k in j..n {
                        let iv = v[idx];
                        idx += 1;
                        let (c, w) = if iv.lo().is_finite() && iv.hi().is_finite() {
                            (iv.mid(), iv.rad())
                        } else {
                            (0.0, f64::INFINITY)
                        };
                        m[(j, k)] = c;
                        m[(k, j)] = c;
                        r[j] += w;
                        if k != j {
                            r[k] += w;
                        }
                    }
                }
                mid.push(m);
                rows.push(r);
            }
            TaylorBox {
                pairs: pairs.clone(),
                mid,
                rows,
            }
        })
        .collect()
}

/// The orthants of a box around the origin (the sub-boxes with one corner at 0), or the
/// box itself when the origin is not interior. The prover splits a box around the origin
/// at 0 first (the midpoint of a symmetric box), so a design that passes the `taylor2`
/// test on every orthant needs only `taylor2` leaves.
pub fn orthant_boxes(bx: &[[f64; 2]]) -> Vec<Vec<[f64; 2]>> {
    let n = bx.len();
    if bx.iter().any(|[l, h]| !(*l < 0.0 && *h > 0.0)) {
        return vec![bx.to_vec()];
    }
    (0..1usize << n)
        .map(|mask| {
            (0..n)
                .map(|j| {
                    if mask >> j & 1 == 1 {
                        [0.0, bx[j][1]]
                    } else {
                        [bx[j][0], 0.0]
                    }
                })
                .collect()
        })
        .collect()
}

/// The `taylor2` design constraints of one field: for every box of `tb`,
/// 2Q − Σ P_ab K_ab − δI ⪰ γ·ν·I with δ ≥ Σ_ab |P_ab| rowsum_j(R_ab) for every row j, where
/// ν is the field's Hessian variation with every |P_ab| = 1 (so that γ is relative to the
/// field's own nonlinearity). `abs_p[(a, b)]` must be an upper bound of |P_ab| (P_aa
/// itself on the diagonal).
pub fn add_taylor_design(
    sdp: &mut Sdp,
    tb: &[TaylorBox],
    p: &AffMat,
    abs_p: &AffMat,
    q: &AffMat,
    gamma: &AffExpr,
) -> Result<(), String> {
    let n = q.nrows();
    let nu = tb
        .iter()
        .flat_map(|b| (0..n).map(move |j| b.rows.iter().map(|r| r[j]).sum::<f64>()))
        .fold(0.0, f64::max)
        .max(1e-12);
    for b in tb {
        let delta = AffExpr::from(sdp.var());
        for j in 0..n {
            let mut e = delta.clone();
            for (pi, &(a, c)) in b.pairs.iter().enumerate() {
                let r = b.rows[pi][j];
                if !r.is_finite() {
                    return Err("taylor design: Hessian enclosure not finite".into());
                }
                if r != 0.0 {
                    e -= abs_p[(a, c)].clone() * r;
                }
            }
            sdp.nonneg(e).map_err(|e| e.to_string())?;
        }
        let mut h = q.scale(2.0);
        for (pi, &(a, c)) in b.pairs.iter().enumerate() {
            let k = &b.mid[pi];
            for j in 0..n {
                for l in 0..n {
                    let v = k[(j, l)];
                    if v != 0.0 {
                        let e = h[(j, l)].clone() - p[(a, c)].clone() * v;
                        h.set(j, l, e);
                    }
                }
            }
        }
        for j in 0..n {
            let v = h[(j, j)].clone() - delta.clone() - gamma.clone() * nu;
            h.set(j, j, v);
        }
        sdp.psd(&h).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// The margin of the sampled dissipation inequalities.
#[derive(Clone, Copy, Debug)]
pub enum Margin<'a> {
    /// μ|z|², μ a variable (maximised).
    Abs(&'a AffExpr),
    /// μ·zᵀWz for a fixed rate μ, W = the storage matrices of the piece's nodes on their
    /// coordinates (so the margin is μ·Σ_K V_k: scale-free).
    Rel(f64, &'a AffMat),
}

/// The (C2) inequality of one field inside an SDP: Q − L(P) ⪰ μI and the sampled
/// G(z_s) ≥ μ|z_s|² (or with μW and μ·z_sᵀWz_s for [`Margin::Rel`]); no samples for a
/// linear field, where the matrix inequality is the whole condition.
pub fn add_dissipation(
    sdp: &mut Sdp,
    fd: &FieldData,
    p: &AffMat,
    q: &AffMat,
    margin: Margin,
) -> Result<(), String> {
    let n = q.nrows();
    let d = fd.x_pos.len();
    // L = E_xᵀ P A + Aᵀ P E_x: entry (a, b) = Σ_{j} [a ∈ x] P_{ja} ... computed entrywise.
    let mut lin = AffMat::zeros(n, n);
    for a in 0..n {
        for b in 0..n {
            let mut e = AffExpr::zero();
            // (E_xᵀ P A)_{ab} = Σ_k P_{xa,k} A_{k,b} if a is a state coordinate.
            if let Some(ia) = fd.x_pos.iter().position(|&x| x == a) {
                for k in 0..d {
                    let c = fd.jac[(k, b)];
                    if c != 0.0 {
                        e += p[(ia, k)].clone() * c;
                    }
                }
            }
            if let Some(ib) = fd.x_pos.iter().position(|&x| x == b) {
                for k in 0..d {
                    let c = fd.jac[(k, a)];
                    if c != 0.0 {
                        e += p[(k, ib)].clone() * c;
                    }
                }
            }
            lin.set(a, b, e);
        }
    }
    let mut m = q.try_sub(&lin).map_err(|e| e.to_string())?;
    match margin {
        Margin::Abs(mu) => {
            for a in 0..n {
                let v = m[(a, a)].clone() - mu.clone();
                m.set(a, a, v);
            }
        }
        Margin::Rel(r, w) => m = m.try_sub(&w.scale(r)).map_err(|e| e.to_string())?,
    }
    sdp.psd(&m).map_err(|e| e.to_string())?;
    // For a linear field F(z) = Az, G(z) = zᵀ(Q − L(P))z exactly, so every sampled row is
    // implied by the matrix inequality above: rows that only cost (at N = 1000 feeders,
    // 424 000 of them were 2/3 of the central SDP's time).
    if fd.linear {
        return Ok(());
    }
    for (z, f) in &fd.samples {
        let mut e = AffExpr::zero();
        for a in 0..n {
            for b in 0..n {
                let c = z[a] * z[b];
                if c != 0.0 {
                    e += q[(a, b)].clone() * c;
                }
            }
        }
        for (ia, &xa) in fd.x_pos.iter().enumerate() {
            for (k, fk) in f.iter().enumerate() {
                let c = -2.0 * z[xa] * fk;
                if c != 0.0 {
                    e += p[(ia, k)].clone() * c;
                }
            }
        }
        match margin {
            Margin::Abs(mu) => {
                let nz: f64 = z.iter().map(|v| v * v).sum();
                e -= mu.clone() * nz;
            }
            Margin::Rel(r, w) => {
                for a in 0..n {
                    for b in 0..n {
                        let c = r * z[a] * z[b];
                        if c != 0.0 {
                            e -= w[(a, b)].clone() * c;
                        }
                    }
                }
            }
        }
        sdp.nonneg(e).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// (C3) at level κ with 2% to spare, as LMIs: for each state j with face bound
/// b_j = min(−lo_j, hi_j), [[P, e_j], [e_jᵀ, b_j²/(1.02κ)]] ⪰ 0 ⟺ (P⁻¹)_jj ≤ b_j²/(1.02κ) ⟺
/// min over the faces x_j = ±b_j of xᵀPx ≥ 1.02κ (Schur complement).
fn add_face_bounds(sdp: &mut Sdp, p: &SymMat, bx: &[[f64; 2]], kappa: f64) -> Result<(), String> {
    let d = p.n();
    for (j, [lo, hi]) in bx.iter().enumerate() {
        let b = (-lo).min(*hi);
        // Scaled by the congruence diag(I, 1/√s): [[P, e_j/√s], [e_jᵀ/√s, 1]] ⪰ 0, the same
        // set, with entries of order 1 at small levels (at κ ~ 10⁻⁶ the corner s is ~10⁶,
        // and clarabel stopped with a numerical error on IEEE 123's level targets).
        let a = (1.02 * kappa).sqrt() / b;
        let col = DMatrix::from_fn(d, 1, |r, _| if r == j { a } else { 0.0 });
        let m = AffMat::blocks(&[
            vec![p.as_mat().clone(), AffMat::from_constant(&col)],
            vec![
                AffMat::from_constant(&col.transpose()),
                AffMat::from_constant(&DMatrix::from_element(1, 1, 1.0)),
            ],
        ])
        .map_err(|e| e.to_string())?;
        sdp.psd(&m).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Bounds I ⪯ P ⪯ βI on a storage matrix.
pub fn add_storage_bounds(sdp: &mut Sdp, p: &SymMat, beta: f64) -> Result<(), String> {
    let n = p.n();
    let id = AffMat::identity(n);
    let lower = p.as_mat().try_sub(&id).map_err(|e| e.to_string())?;
    sdp.psd(&lower).map_err(|e| e.to_string())?;
    let upper = id
        .scale(beta)
        .try_sub(p.as_mat())
        .map_err(|e| e.to_string())?;
    sdp.psd(&upper).map_err(|e| e.to_string())
}

/// Default solver options for synthesis (clarabel's own progress output on stderr when the
/// environment has `NETLYAP_SDP_VERBOSE`, for looking into a slow or failing design).
pub fn solve_options() -> SolveOptions {
    SolveOptions {
        verbose: std::env::var_os("NETLYAP_SDP_VERBOSE").is_some(),
        ..SolveOptions::default()
    }
}

/// The symmetric part of a float matrix.
pub fn sym(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

/// A float design of one SDP.
#[derive(Clone, Debug)]
pub struct Design {
    /// P_i per node.
    pub p: Vec<DMatrix<f64>>,
    /// Per node: Q_p per piece (exact mode), or the one R_i.
    pub q: Vec<Vec<DMatrix<f64>>>,
    /// Bounded mode: τ_k.
    pub tau: Vec<f64>,
    /// The network-LMI margin ε.
    pub eps: f64,
    /// The design margin μ (the SDP's objective).
    pub mu: f64,
    /// clarabel solved the SDP (to its tolerances or its reduced ones); `false` for the last
    /// iterate of a solve that stopped on a numerical error or the iteration limit.
    pub solved: bool,
}

/// What the design SDP aims for.
#[derive(Clone, Copy, Debug)]
pub enum Aim<'a> {
    /// Largest margin μ: Q − L(P) ⪰ μI at the origin and G(z_s) ≥ μ|z_s|² at the samples.
    Margin,
    /// The `taylor2` leaf test on every orthant of every piece's box (the boxes' Hessian
    /// data per node and piece, [`taylor_boxes`]), with the largest margin relative to the
    /// piece's Hessian variation ([`add_taylor_design`]). Exact mode only.
    Taylor(&'a [Vec<Vec<TaylorBox>>]),
}

/// The taylor2 design data of a target: per node, per piece, the orthants of its box.
pub fn taylor_data(t: &Target) -> Vec<Vec<Vec<TaylorBox>>> {
    t.nodes
        .iter()
        .map(|n| {
            n.pieces
                .iter()
                .map(|p| taylor_boxes(&p.field, &orthant_boxes(&p.data.bbox)))
                .collect()
        })
        .collect()
}

/// Solve the design SDP of `t`: storage matrices I ⪯ P_i ⪯ 100I, the per-piece (or per-node)
/// dissipation constraints by `aim`, and the network LMI −Φ − εI ⪰ 0 (bounded mode: the
/// S-procedure matrix), maximising μ + ε/10 with 10⁻³ ≤ ε ≤ 1. `None` if the solver does not
/// report a solution.
///
/// For a target set E = {Σ x_iᵀS_ix_i ≤ 1} with ratio ρ (the level search) the storage
/// matrices are normalised by E instead, S_i ⪯ P_i ⪯ ρS_i: then {Σ V_i ≤ 1} lies between E/√ρ
/// and E (where the samples lie), so the region at level 1 contains E/√ρ; and (C3) holds at
/// level 1 with 2% to spare: min over each face x_j = ±b_j of x_iᵀP_ix_i is
/// b_j²/(P_i⁻¹)_jj ≥ 1.02, the LMI [[P_i, e_j], [e_jᵀ, b_j²/1.02]] ⪰ 0.
pub fn design(t: &Target, aim: Aim) -> Result<Option<Design>, String> {
    Ok(design_with(t, aim, None)?.filter(|d| d.solved))
}

/// The region design of a target set (the level search): first [`design`] with ρ = 100 (the
/// largest absolute margin μ*, storage matrices P*); then, with the decay-rate margin
/// r = μ*/(2λ_max(P*)) — G(z_s) ≥ r·Σ_K V_k(z_s), which P*, Q* meet, scaled, with room to
/// spare, and which no scaling of P changes — the storage matrices as small as E allows:
/// minimise Σ_i tr(S_i⁻¹P_i)/d_i (≥ 1 each, = 1 iff P_i = S_i), the first-order step of
/// maximising the region's volume (∝ Π det P_i^{−1/2}). The second design if it solves,
/// else the first. Without a target set, or in a taylor2-aimed design, just [`design`].
fn region_design(t: &Target, aim: Aim) -> Result<Option<Design>, String> {
    let Some(e) = &t.within else {
        return design(t, aim);
    };
    if !matches!(aim, Aim::Margin) {
        return design(t, aim);
    }
    let wide = Target {
        within: Some(Ellipsoid {
            s: e.s.clone(),
            ratio: 100.0,
        }),
        ..t.clone()
    };
    let Some(first) = design(&wide, aim)? else {
        return Ok(None);
    };
    if first.mu <= 0.0 {
        return Ok(Some(first));
    }
    let lmax = first
        .p
        .iter()
        .map(|p| p.symmetric_eigenvalues().max())
        .fold(0.0, f64::max);
    let r = first.mu / (2.0 * lmax.max(1e-300));
    Ok(Some(
        design_with(&wide, aim, Some(r))?
            .filter(|d| d.solved)
            .unwrap_or(first),
    ))
}

fn design_with(t: &Target, aim: Aim, relative: Option<f64>) -> Result<Option<Design>, String> {
    let problem = t.problem;
    let n = problem.nodes.len();
    let ny = problem.n_outputs();
    let mut sdp = Sdp::new();
    let mu = AffExpr::from(sdp.var());
    let eps_v = sdp.var();
    let eps = AffExpr::from(eps_v);
    let ps: Vec<SymMat> = (0..n)
        .map(|i| sdp.sym_matrix(problem.nodes[i].states.len()))
        .collect();
    match &t.within {
        None => {
            for p in &ps {
                add_storage_bounds(&mut sdp, p, 100.0)?;
            }
        }
        Some(e) => {
            // The level κ = 1/max_i λ_max(S_i) keeps P of order 1 (a tiny target set has a
            // huge S): κS_i ⪯ P_i ⪯ ρκS_i, and (C3) at level κ.
            let kappa = 1.0
                / e.s
                    .iter()
                    .map(|m| m.symmetric_eigenvalues().max())
                    .fold(1e-300, f64::max);
            for (i, p) in ps.iter().enumerate() {
                let s = AffMat::from_constant(&(&e.s[i] * kappa));
                let lower = p.as_mat().try_sub(&s).map_err(|e| e.to_string())?;
                sdp.psd(&lower).map_err(|e| e.to_string())?;
                let upper = s
                    .scale(e.ratio)
                    .try_sub(p.as_mat())
                    .map_err(|e| e.to_string())?;
                sdp.psd(&upper).map_err(|e| e.to_string())?;
                add_face_bounds(
                    &mut sdp,
                    p,
                    &box_f64(&crate::sound::query::node_box(problem, i, &t.scale)),
                    kappa,
                )?;
            }
        }
    }
    // The taylor2 design bounds the Hessian variation by Σ |P_ab| R_ab: variables
    // t_ab ≥ |P_ab| off the diagonal (P_aa > 0 itself on it).
    let mut abs_ps = Vec::new();
    if let Aim::Taylor(_) = aim {
        for p in &ps {
            let d = p.n();
            let mut a = AffMat::zeros(d, d);
            for r in 0..d {
                a.set(r, r, p.as_mat()[(r, r)].clone());
                for c in r + 1..d {
                    let tv = AffExpr::from(sdp.var());
                    let prc = p.as_mat()[(r, c)].clone();
                    sdp.nonneg(tv.clone() - prc.clone())
                        .map_err(|e| e.to_string())?;
                    sdp.nonneg(tv.clone() + prc).map_err(|e| e.to_string())?;
                    a.set(r, c, tv.clone());
                    a.set(c, r, tv);
                }
            }
            abs_ps.push(a);
        }
    }
    let mut qs: Vec<Vec<SymMat>> = Vec::new();
    let mut phi = SparseSym::zeros(ny);
    for i in 0..n {
        let mut qi = Vec::new();
        for (k, piece) in t.nodes[i].pieces.iter().enumerate() {
            let dim = piece.field.dim();
            let qm = sdp.sym_matrix(dim);
            match aim {
                Aim::Margin => match relative {
                    None => add_dissipation(
                        &mut sdp,
                        &piece.data,
                        ps[i].as_mat(),
                        qm.as_mat(),
                        Margin::Abs(&mu),
                    )?,
                    Some(r) => {
                        let mut w = AffMat::zeros(dim, dim);
                        for (k, vars) in &piece.field.nodes {
                            for (a, &va) in vars.iter().enumerate() {
                                for (b, &vb) in vars.iter().enumerate() {
                                    w.set(
                                        va as usize,
                                        vb as usize,
                                        ps[*k].as_mat()[(a, b)].clone(),
                                    );
                                }
                            }
                        }
                        add_dissipation(
                            &mut sdp,
                            &piece.data,
                            ps[i].as_mat(),
                            qm.as_mat(),
                            Margin::Rel(r, &w),
                        )?
                    }
                },
                Aim::Taylor(tb) => add_taylor_design(
                    &mut sdp,
                    &tb[i][k],
                    ps[i].as_mat(),
                    &abs_ps[i],
                    qm.as_mat(),
                    &mu,
                )?,
            }
            if t.mode == Mode::Exact {
                let sel = &piece.sel;
                for a in 0..dim {
                    for b in 0..dim {
                        if sel[a] <= sel[b] {
                            phi.add_entry(sel[a], sel[b], &qm[(a, b)]);
                        }
                    }
                }
            }
            qi.push(qm);
        }
        qs.push(qi);
    }
    let mut taus = Vec::new();
    match t.mode {
        Mode::Exact => {
            sdp.psd_sparse(&phi.neg_minus_diagonal(&eps))
                .map_err(|e| e.to_string())?;
        }
        Mode::Linearized | Mode::Bounded => {
            let mut phi = SparseSym::zeros(ny);
            for i in 0..n {
                phi.add_congruence(qs[i][0].as_mat(), &t.maps[i])
                    .map_err(|e| e.to_string())?;
            }
            if t.mode == Mode::Linearized {
                sdp.psd_sparse(&phi.neg_minus_diagonal(&eps))
                    .map_err(|e| e.to_string())?;
            } else {
                let kt = problem.couplings.len();
                let tau: Vec<_> = (0..kt).map(|_| sdp.var()).collect();
                for &tv in &tau {
                    sdp.nonneg(AffExpr::from(tv)).map_err(|e| e.to_string())?;
                }
                let l = bounded_lmi(
                    t,
                    &qs.iter().map(|v| v[0].as_mat().clone()).collect::<Vec<_>>(),
                    phi,
                    &tau.iter().map(|&tv| AffExpr::from(tv)).collect::<Vec<_>>(),
                    &eps,
                )?;
                // −L − 10⁻⁷I ⪰ 0.
                sdp.psd_sparse(&l.neg_minus_diagonal(&AffExpr::constant(1e-7)))
                    .map_err(|e| e.to_string())?;
                taus = tau;
            }
        }
    }
    sdp.nonneg(eps.clone() - AffExpr::constant(1e-3))
        .map_err(|e| e.to_string())?;
    sdp.nonneg(AffExpr::constant(1.0) - eps.clone())
        .map_err(|e| e.to_string())?;
    match (relative, &t.within) {
        (Some(_), Some(e)) => {
            let mut obj = -eps.clone() * 0.1;
            for (i, p) in ps.iter().enumerate() {
                let d = p.n();
                let w = e.s[i].clone().try_inverse().ok_or("singular target set")?;
                for a in 0..d {
                    for b in 0..d {
                        let c = w[(b, a)] / d as f64;
                        if c != 0.0 {
                            obj += p.as_mat()[(a, b)].clone() * c;
                        }
                    }
                }
            }
            sdp.nonneg(mu.clone()).map_err(|e| e.to_string())?;
            sdp.minimize(obj).map_err(|e| e.to_string())?;
        }
        _ => sdp
            .minimize(-mu.clone() - eps.clone() * 0.1)
            .map_err(|e| e.to_string())?,
    }
    let sol = sdp.solve(&solve_options());
    if std::env::var_os("NETLYAP_DEBUG").is_some() {
        eprintln!(
            "sdp ({}) at scale {}: {:?}, mu = {:e}, eps = {:e}",
            if matches!(aim, Aim::Margin) {
                "margin"
            } else {
                "taylor2"
            },
            t.scale,
            sol.status,
            sol.value(&mu),
            sol.value(&eps)
        );
    }
    // A design is only a candidate: the prover, the exact LMI and the checker decide. So
    // clarabel's last iterate is kept too (`solved: false`) when it stopped on a numerical
    // error or the iteration limit, if the later stages can take it: every variable finite,
    // ε > 0 and every P_i positive definite (else the level of (C3) is not defined). Only
    // the quadratic session uses such a design, as its last resort.
    let solved = sol.status.is_solved();
    if !solved {
        let usable = sol.status.has_iterate()
            && sol.x.iter().all(|v| v.is_finite())
            && sol.value(&eps) > 0.0
            && ps
                .iter()
                .all(|p| sol.matrix(p.as_mat()).cholesky().is_some());
        if !usable {
            return Ok(None);
        }
    }
    Ok(Some(Design {
        p: ps.iter().map(|p| sol.matrix(p.as_mat())).collect(),
        q: qs
            .iter()
            .map(|v| v.iter().map(|m| sol.matrix(m.as_mat())).collect())
            .collect(),
        tau: taus
            .iter()
            .map(|&tv| sol.value(&AffExpr::from(tv)).max(0.0))
            .collect(),
        eps: sol.value(&eps),
        mu: relative.unwrap_or_else(|| sol.value(&mu)),
        solved,
    }))
}

/// The bounded-mode S-procedure matrix L(R, τ, ε) (certificates/README.md), n_y + K square,
/// by its non-zero entries:
/// L = [[Φ + εI + Σ_k τ_k γ_k² C_kᵀC_k, Nᵀ B], [Bᵀ N, Bᵀ R¹¹ B − T]] with N = R¹¹M + R¹²,
/// R¹¹ and R¹² the input rows of the nodes' supply matrices (block diagonal by node), and B
/// the 0/1 map of the coupling terms to the inputs they feed. Every entry is the same
/// sequence of [`AffExpr::lin_comb`] calls as in the dense products (`R¹¹.postmul(M)`,
/// `R¹¹.congruence(B)`, …) over their non-zero items, so clarabel gets bit-identical data
/// (a unit test compares it with the dense formula), at O(non-zeros) cost instead of the
/// dense O((n_u)² n_y): at N = 1000 feeders L has dimension 7996.
fn bounded_lmi(
    t: &Target,
    r: &[AffMat],
    phi: SparseSym,
    tau: &[AffExpr],
    eps: &AffExpr,
) -> Result<SparseSym, String> {
    let problem = t.problem;
    let (nu, ny, kt) = (
        problem.n_inputs(),
        problem.n_outputs(),
        problem.couplings.len(),
    );
    let m = t.m.as_ref().ok_or("bounded target without M")?;
    // R¹¹ is block diagonal; its dense congruence is the mirrored one only if it is exactly
    // symmetric, which the supply variables are by construction.
    for (i, node) in problem.nodes.iter().enumerate() {
        let ni = node.inputs.len();
        if (0..ni).any(|a| (0..a).any(|b| r[i][(a, b)] != r[i][(b, a)])) {
            return Err(format!(
                "node {}: supply matrix not exactly symmetric",
                node.name
            ));
        }
    }
    let mut owner = vec![(0, 0); nu];
    for (i, node) in problem.nodes.iter().enumerate() {
        let ro = problem.input_offset(i);
        for a in 0..node.inputs.len() {
            owner[ro + a] = (i, a);
        }
    }
    let mut l = phi.resized(ny + kt);
    for j in 0..ny {
        l.add_entry(j, j, eps);
    }
    for (k, c) in problem.couplings.iter().enumerate() {
        let g2 = t.bounds[k].gamma.to_f64().unwrap_or(0.0).powi(2);
        for a in &c.args {
            let col = problem.output_offset(a.output.0) + a.output.1;
            l.add_entry(col, col, &(tau[k].clone() * g2));
        }
    }
    // N's row of each input: Σ_k M_kj R¹¹_{row,k} over the node's inputs k (ascending, the
    // non-zero M_kj only), plus R¹².
    let zero = AffExpr::zero();
    let mut nrow: Vec<BTreeMap<usize, AffExpr>> = Vec::with_capacity(nu);
    for &(i, a) in &owner {
        let (ro, yo) = (problem.input_offset(i), problem.output_offset(i));
        let (ni, d) = (problem.nodes[i].inputs.len(), problem.nodes[i].states.len());
        let mut items: BTreeMap<usize, Vec<(f64, &AffExpr)>> = BTreeMap::new();
        for k in ro..ro + ni {
            for (j, v) in &m.rows[k] {
                let v = v.to_f64().unwrap_or(f64::NAN);
                if !v.is_finite() {
                    return Err(format!("M entry ({k}, {j}) is not a finite float"));
                }
                if v != 0.0 {
                    items.entry(*j).or_default().push((v, &r[i][(a, k - ro)]));
                }
            }
        }
        let mut out = BTreeMap::new();
        for j in items
            .keys()
            .copied()
            .chain(yo..yo + d)
            .collect::<BTreeSet<_>>()
        {
            let pm = items
                .get(&j)
                .map_or_else(AffExpr::zero, |it| AffExpr::lin_comb(it.iter().copied()));
            let r12 = if (yo..yo + d).contains(&j) {
                &r[i][(a, ni + j - yo)]
            } else {
                &zero
            };
            out.insert(j, AffExpr::lin_comb([(1.0, &pm), (1.0, r12)]));
        }
        nrow.push(out);
    }
    let inp: Vec<usize> = problem
        .couplings
        .iter()
        .map(|c| problem.input_offset(c.feeds.0) + c.feeds.1)
        .collect();
    // Nᵀ B: column k is N's row of the input term k feeds.
    for (k, &u) in inp.iter().enumerate() {
        for (j, e) in &nrow[u] {
            l.set(*j, ny + k, AffExpr::lin_comb([(1.0, e)]));
        }
    }
    // Bᵀ R¹¹ B − T: terms k1 ≤ k2 feeding inputs of the same node.
    let mut by_node = vec![Vec::new(); problem.nodes.len()];
    for (k, &u) in inp.iter().enumerate() {
        by_node[owner[u].0].push(k);
    }
    for (i, ks) in by_node.iter().enumerate() {
        for (b, &k2) in ks.iter().enumerate() {
            for &k1 in &ks[..=b] {
                let (a1, a2) = (owner[inp[k1]].1, owner[inp[k2]].1);
                let y = AffExpr::lin_comb([(1.0, &r[i][(a1, a2)])]);
                l.set(ny + k1, ny + k2, AffExpr::lin_comb([(1.0, &y)]));
            }
        }
    }
    for (k, tk) in tau.iter().enumerate().take(kt) {
        let v = l.get(ny + k, ny + k) - tk.clone();
        l.set(ny + k, ny + k, v);
    }
    Ok(l)
}

impl Design {
    /// As a candidate of the pipeline.
    pub fn candidate(&self, label: &str) -> Candidate {
        Candidate {
            storage: self
                .p
                .iter()
                .map(|p| StorageForm::Quadratic { p: p.clone() })
                .collect(),
            supply: self.q.clone(),
            gains: vec![None; self.p.len()],
            tau: self.tau.clone(),
            eps: self.eps,
            label: label.into(),
        }
    }
}

/// The quadratic method.
#[derive(Clone, Debug)]
pub struct Quadratic {
    /// Random samples per (C2) piece.
    pub samples: usize,
    /// The box scale the box search starts at (1: the whole domain).
    pub start_scale: BigRational,
    /// The smallest box scale tried.
    pub min_scale: f64,
    /// Bisection steps of the box-scale search after the first success.
    pub scale_steps: usize,
    /// Attempts of the level search after the box-scale search (0: none).
    pub level_steps: usize,
    /// How the drift is spread over a node's pieces.
    pub drift: DriftSplit,
}

impl Default for Quadratic {
    fn default() -> Self {
        Quadratic {
            samples: 400,
            start_scale: BigRational::one(),
            min_scale: 1.0 / 1024.0,
            scale_steps: 5,
            level_steps: 8,
            drift: DriftSplit::Equal,
        }
    }
}

/// Margin designs per target (the later ones with the counterexamples among the samples).
const MARGIN_ROUNDS: usize = 3;

impl Method for Quadratic {
    fn name(&self) -> &str {
        "quadratic"
    }

    fn validate(&self, _mode: Mode) -> Result<(), String> {
        Ok(())
    }

    fn samples(&self) -> usize {
        self.samples
    }

    fn drift(&self) -> DriftSplit {
        self.drift
    }

    fn search(&self, _warm: Option<&Certified>) -> Result<SearchPlan, String> {
        let halving = LevelStart::Boxes(Box::new(SearchPlan::Halving {
            start: self.start_scale.clone(),
            min: self.min_scale,
            steps: self.scale_steps,
        }));
        Ok(match self.level_steps {
            0 => SearchPlan::Halving {
                start: self.start_scale.clone(),
                min: self.min_scale,
                steps: self.scale_steps,
            },
            steps => SearchPlan::Level {
                start: halving,
                grow: 4.0,
                steps,
            },
        })
    }

    fn begin(
        &self,
        target: &Target,
        _warm: Option<&Certified>,
        _log: &mut DesignLog,
    ) -> Result<Box<dyn Session>, String> {
        Ok(Box::new(QuadraticSession {
            exact: target.mode == Mode::Exact,
            linear: target
                .nodes
                .iter()
                .all(|n| n.pieces.iter().all(|p| p.data.linear)),
            state: State::Margin(0),
            spare: None,
        }))
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum State {
    /// The next proposal is margin design number k.
    Margin(usize),
    /// The next proposal is the taylor2-aimed design (exact mode).
    Taylor,
    /// Nothing more to propose.
    Done,
}

struct QuadraticSession {
    exact: bool,
    /// Every piece's field is linear: the design has no samples, so counterexamples cannot
    /// change it and one margin design is all there is.
    linear: bool,
    state: State,
    /// A margin design that clarabel did not solve but whose last iterate is usable
    /// (`Design::solved` false): proposed only if nothing else is. Measured: at box scale
    /// 2⁻¹⁰ clarabel stops the margin design of a feeder of 50, 100 or 1000 microgrids in
    /// exact mode on a numerical error, the taylor2-aimed design has no positive margin
    /// there, and the iterate proves (docs/benchmarks.md). Only in the box search (no
    /// target set): in case III's level search the first of the two region designs stops
    /// on a numerical error five times, and the designs built on those iterates cost five
    /// failed proof rounds (25.5 s against 18.9 s) for the same certificate.
    spare: Option<Design>,
}

impl QuadraticSession {
    /// After the margin designs: the taylor2-aimed one in exact mode, else nothing.
    fn after_margin(&self) -> State {
        if self.exact {
            State::Taylor
        } else {
            State::Done
        }
    }
}

impl Session for QuadraticSession {
    fn propose(
        &mut self,
        target: &Target,
        feedback: Option<&Feedback>,
        _log: &mut DesignLog,
    ) -> Result<Option<Candidate>, String> {
        if let Some(fb) = feedback {
            self.state = match self.state {
                // A search limit: the pieces are too hard for the prover, and more samples
                // hardly change that.
                State::Margin(_) if self.exact && fb.limit_hit => State::Taylor,
                State::Margin(k) if k + 1 < MARGIN_ROUNDS && !self.linear => State::Margin(k + 1),
                State::Margin(_) => self.after_margin(),
                State::Taylor | State::Done => State::Done,
            };
        }
        loop {
            match self.state {
                State::Margin(_) => {
                    // The box search (no target set) keeps unsolved iterates; the level
                    // search does not (`spare`).
                    let d = match target.within {
                        None => design_with(target, Aim::Margin, None)?,
                        Some(_) => region_design(target, Aim::Margin)?,
                    };
                    match d {
                        Some(d) if d.mu > 0.0 && d.solved => {
                            return Ok(Some(d.candidate("quadratic")))
                        }
                        Some(d) if d.mu > 0.0 => {
                            self.state = self.after_margin();
                            if self.state == State::Done {
                                return Ok(Some(d.candidate("quadratic")));
                            }
                            self.spare = Some(d);
                        }
                        _ => self.state = self.after_margin(),
                    }
                }
                State::Taylor => {
                    self.state = State::Done;
                    let tb = taylor_data(target);
                    let spare = self.spare.take();
                    return Ok(design(target, Aim::Taylor(&tb))?
                        .filter(|d| d.mu > 0.0)
                        .map(|d| d.candidate("taylor2"))
                        .or_else(|| spare.map(|d| d.candidate("quadratic"))));
                }
                State::Done => return Ok(None),
            }
        }
    }

    fn after_limit(&self) -> AfterLimit {
        if self.exact {
            AfterLimit::Skip
        } else {
            AfterLimit::Prove
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::certify::method::DriftSplit;
    use crate::certify::target::TargetSpec;
    use crate::model::problem::Problem;
    use num_bigint::BigInt;
    use num_rational::BigRational;

    /// The dense formula the sparse assembly replaced (its oracle): L(R, τ, ε) by dense
    /// products of affine matrices.
    fn dense_bounded_lmi(
        t: &Target,
        r: &[AffMat],
        phi: &AffMat,
        tau: &[AffExpr],
        eps: &AffExpr,
    ) -> Result<AffMat, String> {
        let problem = t.problem;
        let (nu, ny, kt) = (
            problem.n_inputs(),
            problem.n_outputs(),
            problem.couplings.len(),
        );
        let m = t.m.as_ref().ok_or("bounded target without M")?.to_f64();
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
            let g2 = t.bounds[k].gamma.to_f64().unwrap_or(0.0).powi(2);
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

    /// The sparse bounded LMI is the dense formula, entry for entry and bit for bit (both
    /// triangles), on a 20-node feeder whose nodes read several neighbours: supply matrices of
    /// distinct variables, a Φ with off-diagonal coupling, τ and ε variables.
    #[test]
    fn sparse_bounded_lmi_is_the_dense_formula() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/certificates/feeder20/problem.toml"
        ))
        .unwrap();
        let problem = Problem::from_str(&text, "feeder20").unwrap();
        let spec = TargetSpec {
            mode: Mode::Bounded,
            scale: BigRational::new(BigInt::from(1), BigInt::from(64)),
            within: None,
            split: DriftSplit::OwnPiece,
            samples: 4,
            seed: 1,
            progress: false,
        };
        let t = Target::new(&problem, &spec).unwrap();
        let mut sdp = Sdp::new();
        let r: Vec<AffMat> = problem
            .nodes
            .iter()
            .map(|nd| sdp.sym_matrix(nd.inputs.len() + nd.states.len()).into_mat())
            .collect();
        let ny = problem.n_outputs();
        let mut phi = SparseSym::zeros(ny);
        for (i, ri) in r.iter().enumerate() {
            phi.add_congruence(ri, &t.maps[i]).unwrap();
        }
        let eps = AffExpr::from(sdp.var());
        let tau: Vec<AffExpr> = (0..problem.couplings.len())
            .map(|_| AffExpr::from(sdp.var()))
            .collect();
        let sparse = bounded_lmi(&t, &r, phi.clone(), &tau, &eps)
            .unwrap()
            .to_dense();
        let dense = dense_bounded_lmi(&t, &r, &phi.to_dense(), &tau, &eps).unwrap();
        assert_eq!(sparse.shape(), dense.shape());
        assert_eq!(sparse.nrows(), ny + problem.couplings.len());
        // Non-zeros by block (Φ part, Nᵀ B, Bᵀ R¹¹ B − T): the comparison is not of empty
        // blocks.
        let mut nonzero = [0usize; 3];
        let nz = |e: &AffExpr| !(e.terms().is_empty() && e.constant_part() == 0.0);
        for i in 0..dense.nrows() {
            for j in 0..dense.ncols() {
                assert_eq!(sparse[(i, j)], dense[(i, j)], "entry ({i}, {j})");
                if nz(&dense[(i, j)]) {
                    nonzero[usize::from(i >= ny) + usize::from(j >= ny)] += 1;
                }
            }
        }
        assert!(
            nonzero.iter().all(|&k| k > ny),
            "{nonzero:?} non-zero entries by block"
        );
    }
}
