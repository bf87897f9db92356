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

use crate::expr::Tape;
use crate::query::{Field, QBox};
use crate::sdp::{AffExpr, AffMat, Sdp, SolveOptions, SymMat};

/// A (C2) field with its linearisation and samples, ready for the SDP.
#[derive(Clone, Debug)]
pub struct FieldData {
    /// ∂F/∂z(0): rows states, columns coordinates.
    pub jac: DMatrix<f64>,
    /// Positions of the node's states among the coordinates.
    pub x_pos: Vec<usize>,
    /// Sample points z_s and F(z_s).
    pub samples: Vec<(Vec<f64>, Vec<f64>)>,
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
