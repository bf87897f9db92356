//! The convex parts of ADMM: the supply-rate fit given V_i (the R-update's convex step) and
//! the network-LMI projection (the Z-update).

use super::*;

// ---------------------------------------------------------------------------------------
// The R-update given V: fitting the supply rate
// ---------------------------------------------------------------------------------------

/// A piece's data for the supply fit, with V (and K) fixed: the linear term L_p and the
/// sampled Lie values.
#[derive(Clone, Debug, PartialEq)]
pub struct PieceFit {
    /// L_p = E_xᵀH̃A_p + A_pᵀH̃E_x (module docs, "linearised margin").
    pub lin: DMatrix<f64>,
    /// (z_s, ∇V(x_s)·F_p(z_s; K)).
    pub samples: Vec<(Vec<f64>, f64)>,
}

/// A = ∂F/∂z(0) with the gain in place: A₀ + B_v(0)·K·E_x (column `x_pos[j]` of A gets
/// B_v(0)·K·e_j).
pub fn jacobian_with_gain(
    jac0: &DMatrix<f64>,
    bv0: &DMatrix<f64>,
    gain: Option<&DMatrix<f64>>,
    x_pos: &[usize],
) -> DMatrix<f64> {
    let mut a = jac0.clone();
    if let Some(k) = gain {
        let bk = bv0 * k;
        for (j, &c) in x_pos.iter().enumerate() {
            for r in 0..a.nrows() {
                a[(r, c)] += bk[(r, j)];
            }
        }
    }
    a
}

/// L = E_xᵀH̃A + AᵀH̃E_x for H̃ = ∇²V(0)/2 (d × d), A (d × n), x_pos the rows of E_x
/// (module docs: G(z) = zᵀ(Q − L)z + O(|z|³)).
pub fn linear_term(h_half: &DMatrix<f64>, a: &DMatrix<f64>, x_pos: &[usize]) -> DMatrix<f64> {
    let n = a.ncols();
    let ha = h_half * a; // d × n
    let mut ex_t_ha = DMatrix::zeros(n, n); // E_xᵀ (H̃A)
    for (j, &r) in x_pos.iter().enumerate() {
        for c in 0..n {
            ex_t_ha[(r, c)] = ha[(j, c)];
        }
    }
    sym(&(&ex_t_ha + ex_t_ha.transpose()))
}

impl PieceFit {
    /// Evaluate V (and K) on a piece: L_p from `jac0` = ∂F/∂z(0) at v = 0 and
    /// `bv0` = ∂F/∂v(0), and ℓ_s = ∇V(x_s)·(f0_s + B_v,s K x_s) on every sample.
    pub fn new(
        v: &NeuralStorage,
        gain: Option<&DMatrix<f64>>,
        jac0: &DMatrix<f64>,
        bv0: &DMatrix<f64>,
        x_pos: &[usize],
        samples: &[Sample],
    ) -> PieceFit {
        let a = jacobian_with_gain(jac0, bv0, gain, x_pos);
        let lin = linear_term(&(v.hessian_at_origin() * 0.5), &a, x_pos);
        let samples = samples
            .iter()
            .map(|s| {
                let x: Vec<f64> = x_pos.iter().map(|&k| s.z[k]).collect();
                (s.z.clone(), v.lie(&x, &s.field(x_pos, gain)))
            })
            .collect();
        PieceFit { lin, samples }
    }
}

/// Σ_p E_pᵀQ_pE_p for index-list embeddings: `embed[p][a]` is the position in the node's
/// [u_i; x_i] (size n) of coordinate a of piece p, so (E_p)_{a, `embed[p][a]`} = 1.
pub fn assemble_supply(q: &[DMatrix<f64>], embed: &[Vec<usize>], n: usize) -> DMatrix<f64> {
    let mut r = DMatrix::zeros(n, n);
    for (qp, e) in q.iter().zip(embed) {
        for (a, &ea) in e.iter().enumerate() {
            for (b, &eb) in e.iter().enumerate() {
                r[(ea, eb)] += qp[(a, b)];
            }
        }
    }
    r
}

/// The least-norm split of a node matrix T into piece matrices (Σ_p E_pᵀQ_pE_p = T on every
/// entry some piece covers): entry (a, b) of piece p is T(e_a, e_b)/c, c the number of pieces
/// covering both positions. Uncovered entries of T are dropped.
pub fn split_target(target: &DMatrix<f64>, embed: &[Vec<usize>]) -> Vec<DMatrix<f64>> {
    let n = target.nrows();
    let mut count = DMatrix::<f64>::zeros(n, n);
    for e in embed {
        for &ea in e {
            for &eb in e {
                count[(ea, eb)] += 1.0;
            }
        }
    }
    embed
        .iter()
        .map(|e| {
            DMatrix::from_fn(e.len(), e.len(), |a, b| {
                target[(e[a], e[b])] / count[(e[a], e[b])]
            })
        })
        .collect()
}

/// Weight of the tie-breaking term ρΣ_p‖Q_p‖_F² in the fits (the x-x blocks of overlapping
/// pieces are otherwise determined only through their sum).
pub(super) const FIT_REG: f64 = 1e-6;

/// Add piece p's local constraints to `sdp`: Q_p − L_p − μI ⪰ 0 and, per sample,
/// z_sᵀQ_pz_s − ℓ_s − μ|z_s|² ≥ 0. Returns Q_p.
pub(super) fn add_piece_fit(sdp: &mut Sdp, pf: &PieceFit, mu: f64) -> Option<SymMat> {
    let n = pf.lin.nrows();
    let q = sdp.sym_matrix(n);
    let mut m = q.as_mat().try_sub(&AffMat::from_constant(&pf.lin)).ok()?;
    for a in 0..n {
        let e = m[(a, a)].clone() - mu;
        m.set(a, a, e);
    }
    sdp.psd(&m).ok()?;
    for (z, l) in &pf.samples {
        if z.len() != n {
            return None;
        }
        // zᵀQz = Σ_a Q_aa z_a² + 2 Σ_{a<b} Q_ab z_a z_b (one variable per pair).
        let mut items: Vec<(f64, AffExpr)> = Vec::new();
        for b in 0..n {
            for a in 0..=b {
                let c = if a == b {
                    z[a] * z[a]
                } else {
                    2.0 * z[a] * z[b]
                };
                if c != 0.0 {
                    items.push((c, q[(a, b)].clone()));
                }
            }
        }
        let nz: f64 = z.iter().map(|v| v * v).sum();
        let mut e = AffExpr::lin_comb(items.iter().map(|(c, e)| (*c, e)));
        e -= l + mu * nz;
        sdp.nonneg(e).ok()?;
    }
    Some(q)
}

/// Σ_p E_pᵀQ_pE_p as an affine matrix (exactly symmetric when every Q_p is).
pub(super) fn assemble_aff(q: &[&AffMat], embed: &[Vec<usize>], n: usize) -> AffMat {
    let mut r = AffMat::zeros(n, n);
    for (qp, e) in q.iter().zip(embed) {
        for (a, &ea) in e.iter().enumerate() {
            for (b, &eb) in e.iter().enumerate() {
                let v = r[(ea, eb)].clone() + qp[(a, b)].clone();
                r.set(ea, eb, v);
            }
        }
    }
    r
}

/// The R-update given V (convex): piece matrices Q_p minimising
/// ‖Σ_p E_pᵀQ_pE_p − target‖_F² (+ 10⁻⁶Σ_p‖Q_p‖_F² to make the minimiser unique) subject to
/// the sampled constraints z_sᵀQ_pz_s ≥ ℓ_s + μ|z_s|² (ℓ_s = ∇V(x_s)·F_s, linear in Q_p) and
/// the linearised margin Q_p − L_p ⪰ μI. `embed[p]` is E_p as an index list (positions of
/// piece p's coordinates in the node's [u_i; x_i]; n = target's size). Solved with clarabel
/// (constraints hold to its tolerance, ~10⁻⁸). `None` if the shapes are inconsistent or the
/// solver does not report success (the problem is always feasible: Q_p = cI with c large).
pub fn fit_supply(
    pieces: &[PieceFit],
    target: &DMatrix<f64>,
    embed: &[Vec<usize>],
    mu: f64,
) -> Option<Vec<DMatrix<f64>>> {
    let n = target.nrows();
    if pieces.len() != embed.len()
        || target.ncols() != n
        || pieces
            .iter()
            .zip(embed)
            .any(|(p, e)| p.lin.nrows() != e.len() || e.iter().any(|&k| k >= n))
    {
        return None;
    }
    let mut sdp = Sdp::new();
    let mut qs = Vec::new();
    for pf in pieces {
        qs.push(add_piece_fit(&mut sdp, pf, mu)?);
    }
    let qa: Vec<&AffMat> = qs.iter().map(|q| q.as_mat()).collect();
    let r = assemble_aff(&qa, embed, n);
    sdp.minimize_sq_frobenius_distance(&r, &sym(target)).ok()?;
    let rho = FIT_REG.sqrt();
    for q in &qs {
        let z = DMatrix::zeros(q.n(), q.n());
        sdp.minimize_sq_frobenius_distance(&q.as_mat().scale(rho), &z)
            .ok()?;
    }
    let sol = sdp.solve(&SolveOptions::default());
    if !sol.status.is_solved() {
        return None;
    }
    Some(qs.iter().map(|q| sol.matrix(q.as_mat())).collect())
}

// ---------------------------------------------------------------------------------------
// The Z-update
// ---------------------------------------------------------------------------------------

/// Per-node structure imposed on Z_i in the Z-update, beyond the network LMI.
#[derive(Clone, Debug, PartialEq)]
pub struct ZBlock {
    /// Size of the leading input block: Z_i[..n_u, ..n_u] ⪰ μI. Needed because every
    /// locally feasible R_i has R_i¹¹ ⪰ μI: L_p has a zero u-u block, so Q_p − L_p ⪰ μI
    /// forces Q_p¹¹ ⪰ μI, and the taylor2 leaf at the origin needs it (design §4).
    pub n_u: usize,
    /// μ.
    pub mu: f64,
    /// Entries (a, b), a ≤ b, that no piece covers; Z_i is held at 0 there (R_i is 0
    /// there by construction).
    pub zeros: Vec<(usize, usize)>,
}

impl ZBlock {
    /// The block of a node with n_u inputs, size n = n_u + d_i, and piece embeddings `embed`.
    pub fn from_embedding(n_u: usize, n: usize, embed: &[Vec<usize>], mu: f64) -> ZBlock {
        let mut covered = vec![vec![false; n]; n];
        for e in embed {
            for &a in e {
                for &b in e {
                    covered[a][b] = true;
                }
            }
        }
        let zeros = (0..n)
            .flat_map(|b| (0..=b).map(move |a| (a, b)))
            .filter(|&(a, b)| !covered[a][b])
            .collect();
        ZBlock { n_u, mu, zeros }
    }
}

/// The Z-update (paper eq. Z-update): Z_i minimising Σ_i ‖Z_i − (R_i + S_i)‖_F² subject to
/// −Φ(Z) − εI ⪰ 0 and, per node (if `blocks` is non-empty, one per node), the [`ZBlock`]
/// constraints. `phi` builds Φ from the Z variables (symmetric affine matrices of the sizes
/// of `r_plus_s`), so the caller chooses the interconnection mode (see [`congruence_phi`]).
/// `None` if the shapes are inconsistent or the solver does not report success.
pub fn z_update(
    r_plus_s: &[DMatrix<f64>],
    phi: &dyn Fn(&[AffMat]) -> SparseSym,
    eps: f64,
    blocks: &[ZBlock],
) -> Option<Vec<DMatrix<f64>>> {
    if !blocks.is_empty() && blocks.len() != r_plus_s.len() {
        return None;
    }
    let mut sdp = Sdp::new();
    let zs: Vec<SymMat> = r_plus_s.iter().map(|m| sdp.sym_matrix(m.nrows())).collect();
    for (z, t) in zs.iter().zip(r_plus_s) {
        if t.ncols() != t.nrows() {
            return None;
        }
        sdp.minimize_sq_frobenius_distance(z.as_mat(), &sym(t))
            .ok()?;
    }
    for (z, b) in zs.iter().zip(blocks) {
        if b.n_u > z.n() || b.zeros.iter().any(|&(a, c)| a >= z.n() || c >= z.n()) {
            return None;
        }
        if b.n_u > 0 {
            let uu = AffMat::from_fn(b.n_u, b.n_u, |i, j| {
                z[(i, j)].clone() - if i == j { b.mu } else { 0.0 }
            });
            sdp.psd(&uu).ok()?;
        }
        for &(a, c) in &b.zeros {
            sdp.eq(z[(a, c)].clone()).ok()?;
        }
    }
    let mats: Vec<AffMat> = zs.iter().map(|z| z.as_mat().clone()).collect();
    sdp.psd_sparse(&lmi_slack(&phi(&mats), eps)).ok()?;
    let sol = sdp.solve(&SolveOptions::default());
    if !sol.status.is_solved() {
        return None;
    }
    Some(zs.iter().map(|z| sol.matrix(z.as_mat())).collect())
}

/// −Φ − εI.
pub(super) fn lmi_slack(phi: &SparseSym, eps: f64) -> SparseSym {
    phi.neg_minus_diagonal(&AffExpr::constant(eps))
}

/// Φ(Z) = Σ_i T_iᵀZ_iT_i for constant maps T_i = [M_i; E_i] from y to [u_i; x_i] (rows
/// [u_i; x_i], columns y): in exact mode T_i is the 0/1 selection of [x_{N(i)}; x_i]
/// ([`crate::certify::target::selection_map`]); in linearized mode the rows of M for node i over E_i.
///
/// # Panics
/// The returned closure panics if a Z_i does not have T_i's row count.
pub fn congruence_phi(maps: Vec<DMatrix<f64>>) -> impl Fn(&[AffMat]) -> SparseSym {
    move |z: &[AffMat]| {
        let ny = maps.first().map_or(0, |t| t.ncols());
        let mut acc = SparseSym::zeros(ny);
        for (zi, t) in z.iter().zip(&maps) {
            acc.add_congruence(zi, t)
                .expect("congruence_phi: Z_i and T_i do not fit, or maps of different widths");
        }
        acc
    }
}

// ---------------------------------------------------------------------------------------
