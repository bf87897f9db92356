//! Storage functions behind one interface: quadratic V(x) = xᵀPx, and the bias-free tanh
//! network plus a quadratic term, V(x) = |W2 tanh(W1 x)|² + xᵀPx (DESIGN §4). Both have
//! V(0) = 0 and ∇V(0) = 0 exactly by construction; (C1) holds with α whenever
//! P − αI ≻ 0.

use num_rational::BigRational;
use num_traits::{ToPrimitive, Zero};

use crate::model::expr::{Id, Pool};

/// A rational matrix, row-major.
pub type QMat = Vec<Vec<BigRational>>;

/// A storage function V_i.
#[derive(Clone, Debug, PartialEq)]
pub enum Storage {
    /// xᵀPx.
    Quadratic {
        /// P (symmetric).
        p: QMat,
    },
    /// |W2 tanh(W1 x)|² + xᵀPx.
    Neural {
        /// W1 (h × d).
        w1: QMat,
        /// W2 (m × h).
        w2: QMat,
        /// P (symmetric).
        p: QMat,
    },
}

/// A rational matrix in f64 (nearest; NaN where a value does not fit).
pub fn qmat_f64(m: &QMat) -> nalgebra::DMatrix<f64> {
    let r = m.len();
    let c = m.first().map_or(0, Vec::len);
    nalgebra::DMatrix::from_fn(r, c, |i, j| m[i][j].to_f64().unwrap_or(f64::NAN))
}

/// An f64 copy of a rational matrix.
pub fn mat_f64(m: &QMat) -> Vec<Vec<f64>> {
    m.iter()
        .map(|r| r.iter().map(|q| q.to_f64().unwrap_or(f64::NAN)).collect())
        .collect()
}

impl Storage {
    /// The quadratic part P.
    pub fn p(&self) -> &QMat {
        match self {
            Storage::Quadratic { p } | Storage::Neural { p, .. } => p,
        }
    }

    /// State dimension.
    pub fn dim(&self) -> usize {
        self.p().len()
    }

    /// V as an expression over the given state nodes.
    pub fn value_expr(&self, pool: &mut Pool, x: &[Id]) -> Id {
        let mut terms = Vec::new();
        let p = self.p();
        for j in 0..x.len() {
            for k in 0..x.len() {
                if p[j][k].is_zero() {
                    continue;
                }
                let c = pool.constant(p[j][k].clone());
                let xx = pool.mul(x[j], x[k]);
                terms.push(pool.mul(c, xx));
            }
        }
        if let Storage::Neural { w1, w2, .. } = self {
            let t: Vec<Id> = w1
                .iter()
                .map(|row| {
                    let lin: Vec<Id> = row
                        .iter()
                        .zip(x)
                        .filter(|(w, _)| !w.is_zero())
                        .map(|(w, &xv)| {
                            let c = pool.constant(w.clone());
                            pool.mul(c, xv)
                        })
                        .collect();
                    let s = pool.sum(&lin);
                    pool.tanh(s)
                })
                .collect();
            for row in w2 {
                let lin: Vec<Id> = row
                    .iter()
                    .zip(&t)
                    .filter(|(w, _)| !w.is_zero())
                    .map(|(w, &tv)| {
                        let c = pool.constant(w.clone());
                        pool.mul(c, tv)
                    })
                    .collect();
                let a = pool.sum(&lin);
                terms.push(pool.powi(a, 2));
            }
        }
        pool.sum(&terms)
    }

    /// V(x) in f64 (converts the rationals on every call; for repeated evaluation use
    /// [`Storage::to_f64`] once).
    pub fn eval_f64(&self, x: &[f64]) -> f64 {
        self.to_f64().eval(x)
    }

    /// An f64 copy for repeated evaluation (figures, sampling; never for a proof).
    pub fn to_f64(&self) -> StorageF64 {
        StorageF64 {
            p: mat_f64(self.p()),
            net: match self {
                Storage::Quadratic { .. } => None,
                Storage::Neural { w1, w2, .. } => Some((mat_f64(w1), mat_f64(w2))),
            },
        }
    }
}

/// A storage function in f64 ([`Storage::to_f64`]).
#[derive(Clone, Debug)]
pub struct StorageF64 {
    p: Vec<Vec<f64>>,
    /// (W1, W2) of a neural storage function.
    net: Option<(F64Mat, F64Mat)>,
}

/// A row-major f64 matrix.
type F64Mat = Vec<Vec<f64>>;

impl StorageF64 {
    /// V(x) = |W2 tanh(W1 x)|² + xᵀPx in f64.
    pub fn eval(&self, x: &[f64]) -> f64 {
        let mut v = 0.0;
        for j in 0..x.len() {
            for k in 0..x.len() {
                v += self.p[j][k] * x[j] * x[k];
            }
        }
        if let Some((w1, w2)) = &self.net {
            let t: Vec<f64> = w1
                .iter()
                .map(|r| r.iter().zip(x).map(|(a, b)| a * b).sum::<f64>().tanh())
                .collect();
            for r in w2 {
                let a: f64 = r.iter().zip(&t).map(|(a, b)| a * b).sum();
                v += a * a;
            }
        }
        v
    }
}
