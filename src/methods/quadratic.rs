//! Synthesis of quadratic storage functions and supply rates (untrusted): one SDP over the
//! per-node dissipation inequalities — linearised at the origin with a margin, and sampled
//! on the target box with the true nonlinear field — jointly with the network LMI.
//!
//! For V_i = xᵀP_i x and a (C2) field F(z), the query G(z) = zᵀQz − 2xᵀP_i F(z) is linear in
//! (P_i, Q) at every fixed z, so sampled constraints G(z_s) ≥ μ|z_s|² are linear; at the
//! origin G ≈ zᵀ(Q − L(P_i))z with L(P) = E_xᵀPA + AᵀPE_x, A = ∂F/∂z(0).

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::methods::sdp::{AffExpr, AffMat, Sdp, SolveOptions, SymMat};
use crate::model::expr::Tape;
use crate::sound::interval::Interval;
use crate::sound::query::{Field, QBox};

/// A (C2) field with its linearisation and samples, ready for the SDP.
#[derive(Clone, Debug)]
pub struct FieldData {
    /// ∂F/∂z(0): rows states, columns coordinates.
    pub jac: DMatrix<f64>,
    /// Positions of the node's states among the coordinates.
    pub x_pos: Vec<usize>,
    /// Sample points z_s and F(z_s).
    pub samples: Vec<(Vec<f64>, Vec<f64>)>,
    /// Hessian data for a design aimed at `taylor2` leaves (empty unless requested).
    pub taylor: Vec<TaylorBox>,
}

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

/// Box bounds as f64.
pub fn box_f64(bx: &QBox) -> Vec<[f64; 2]> {
    use num_traits::ToPrimitive;
    bx.iter()
        .map(|[l, h]| [l.to_f64().unwrap_or(0.0), h.to_f64().unwrap_or(0.0)])
        .collect()
}

impl FieldData {
    /// Linearise `field` and sample it: `n_random` uniform points plus the box's corners
    /// (when few) and the centres of its faces, all deterministic in `seed`.
    pub fn new(field: &Field, n_random: usize, seed: u64, extra: &[Vec<f64>]) -> FieldData {
        let n = field.dim();
        let jv = field.jacobian_at_origin();
        let jac = DMatrix::from_fn(field.f.len(), n, |r, c| jv[r][c]);
        let x_pos = field.x_vars.iter().map(|&k| k as usize).collect();
        let b = box_f64(&field.bx);
        let mut pts: Vec<Vec<f64>> = Vec::new();
        if n <= 6 {
            for mask in 0..(1usize << n) {
                pts.push(
                    (0..n)
                        .map(|j| if mask >> j & 1 == 1 { b[j][1] } else { b[j][0] })
                        .collect(),
                );
            }
        }
        for j in 0..n {
            for side in 0..2 {
                let mut p = vec![0.0; n];
                p[j] = b[j][side];
                pts.push(p);
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..n_random {
            pts.push(
                (0..n)
                    .map(|j| {
                        if b[j][0] < b[j][1] {
                            rng.gen_range(b[j][0]..=b[j][1])
                        } else {
                            b[j][0]
                        }
                    })
                    .collect(),
            );
        }
        pts.extend(extra.iter().cloned());
        let tape = Tape::new(&field.pool, &field.f);
        let samples = pts
            .into_iter()
            .filter(|z| z.iter().any(|v| *v != 0.0))
            .map(|z| {
                let f = tape.eval_f64(&z);
                (z, f)
            })
            .filter(|(_, f)| f.iter().all(|v| v.is_finite()))
            .collect();
        FieldData {
            jac,
            x_pos,
            samples,
            taylor: Vec::new(),
        }
    }
}

/// The (C2) inequality of one field inside an SDP: Q − L(P) ⪰ μI and the sampled
/// G(z_s) ≥ μ|z_s|².
pub fn add_dissipation(
    sdp: &mut Sdp,
    fd: &FieldData,
    p: &AffMat,
    q: &AffMat,
    mu: &AffExpr,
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
    for a in 0..n {
        let v = m[(a, a)].clone() - mu.clone();
        m.set(a, a, v);
    }
    sdp.psd(&m).map_err(|e| e.to_string())?;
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
        let nz: f64 = z.iter().map(|v| v * v).sum();
        e -= mu.clone() * nz;
        sdp.nonneg(e).map_err(|e| e.to_string())?;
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

/// Default solver options for synthesis.
pub fn solve_options() -> SolveOptions {
    SolveOptions::default()
}

/// The symmetric part of a float matrix.
pub fn sym(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

/// A deterministic jitter-free helper: the `k`-th sample seed for a label.
pub fn seed_for(base: u64, label: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ base;
    for b in label.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}
