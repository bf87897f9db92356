//! Stage 3: rounding a floating-point [`Candidate`] to the exact design the proofs and the
//! certificate are about. Every entry becomes a multiple of 2⁻²⁴ (symmetric matrices by
//! their symmetric part, so they are exactly symmetric); ε is halved and rounded down, so
//! the exact LMI keeps half of the design's margin; τ_k is rounded down and clipped at 0.
//! Rounding is the only place where a method's floats become numbers of the certificate.

use nalgebra::DMatrix;
use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::{One, Zero};

use super::method::{Candidate, StorageForm};
use crate::model::problem::Problem;
use crate::sound::exact::{round_dyadic, round_matrix_dyadic};
use crate::sound::storage::{QMat, Storage};

/// Fraction bits of every rounded entry.
pub const BITS: u32 = 24;

/// The multiple of 2^−bits nearest to `x` (0 for a non-finite `x`).
pub(crate) fn dyadic(x: f64, bits: u32) -> BigRational {
    round_dyadic(x, bits).unwrap_or_default()
}

/// Round down (toward −∞) to a multiple of 2^−bits.
pub(crate) fn dyadic_down(x: f64, bits: u32) -> BigRational {
    let s = BigRational::from_integer(BigInt::one() << bits);
    let v = BigRational::from_float(x).unwrap_or_default() * &s;
    v.floor() / s
}

/// Round up (toward +∞) to a multiple of 2^−bits.
pub(crate) fn dyadic_up(x: f64, bits: u32) -> BigRational {
    let s = BigRational::from_integer(BigInt::one() << bits);
    let v = BigRational::from_float(x).unwrap_or_default() * &s;
    v.ceil() / s
}

/// The symmetric part (M + Mᵀ)/2 of a square float matrix, rounded entrywise: exactly
/// symmetric.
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

fn round_rect(m: &DMatrix<f64>, what: &str) -> Result<QMat, String> {
    let rows: Vec<Vec<f64>> = (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect();
    round_matrix_dyadic(&rows, BITS).map_err(|e| format!("candidate {what}: {e}"))
}

/// The exact design: what the proof obligations and the certificate are about.
#[derive(Clone, Debug)]
pub struct Exact {
    /// V_i.
    pub storage: Vec<Storage>,
    /// Per node, per piece: Q_p (exact mode), or the one R_i (free-input modes).
    pub q: Vec<Vec<QMat>>,
    /// Bounded mode: τ_k.
    pub tau: Vec<BigRational>,
    /// ε of the network LMI.
    pub eps: BigRational,
    /// K_i per node (zero matrices for K_i = 0).
    pub gains: Vec<QMat>,
}

/// Round `c` for `problem` (shapes are checked where the proofs need them).
pub fn round(problem: &Problem, c: &Candidate) -> Result<Exact, String> {
    let n = problem.nodes.len();
    if c.storage.len() != n || c.supply.len() != n || c.gains.len() != n {
        return Err(format!(
            "candidate: {} storage functions, {} supply lists, {} gains for {n} nodes",
            c.storage.len(),
            c.supply.len(),
            c.gains.len()
        ));
    }
    let storage = c
        .storage
        .iter()
        .map(|s| {
            Ok(match s {
                StorageForm::Quadratic { p } => Storage::Quadratic {
                    p: round_sym(p, BITS),
                },
                StorageForm::Neural { w1, w2, p } => Storage::Neural {
                    w1: round_rect(w1, "W1")?,
                    w2: round_rect(w2, "W2")?,
                    p: round_sym(p, BITS),
                },
            })
        })
        .collect::<Result<Vec<_>, String>>()?;
    let mut gains = Vec::new();
    for (node, k) in problem.nodes.iter().zip(&c.gains) {
        let (r, d) = (node.secondary.len(), node.states.len());
        gains.push(match k {
            Some(k) if k.shape() == (r, d) => round_rect(k, "gain")?,
            Some(k) => {
                return Err(format!(
                    "candidate gain of node {} is {}x{}, must be {r}x{d}",
                    node.name,
                    k.nrows(),
                    k.ncols()
                ))
            }
            None => vec![vec![BigRational::zero(); d]; r],
        });
    }
    Ok(Exact {
        storage,
        q: c.supply
            .iter()
            .map(|v| v.iter().map(|m| round_sym(m, BITS)).collect())
            .collect(),
        tau: c
            .tau
            .iter()
            .map(|&t| dyadic_down(t, BITS).max(BigRational::zero()))
            .collect(),
        eps: dyadic_down(c.eps / 2.0, BITS),
        gains,
    })
}
