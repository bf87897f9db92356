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

    /// ∇V as expressions in the closed form the checker encloses (checker/src/query.rs), the
    /// chain rule on V = Σ_i s_i² + xᵀPx (s = W2 t, t = tanh(W1 x)):
    /// (∇V)_l = Σ_k 2P_lk x_k + Σ_i (2s_i)·Σ_k (W2_ik W1_kl)(1 − t_k²).
    /// It has the grouping of the symbolic derivative of [`Storage::value_expr`] (what the
    /// node-wise (C2) queries enclose): each s_i multiplies once, after the sum over the
    /// hidden units, which cancels where output weights of both signs make V flat inside.
    /// Enclosing the same form on both sides keeps the natural and centred enclosures of
    /// the two alike, so that leaves the prover proves are proved by the checker too.
    pub fn grad_expr(&self, pool: &mut Pool, x: &[Id]) -> Vec<Id> {
        let two = BigRational::from_integer(2.into());
        let lin = |pool: &mut Pool, row: &[BigRational], v: &[Id], k: &BigRational| -> Id {
            let terms: Vec<Id> = row
                .iter()
                .zip(v)
                .filter(|(w, _)| !w.is_zero())
                .map(|(w, &xv)| {
                    let c = pool.constant(w * k);
                    pool.mul(c, xv)
                })
                .collect();
            pool.sum(&terms)
        };
        let p = self.p();
        let mut g: Vec<Id> = p.iter().map(|r| lin(pool, r, x, &two)).collect();
        if let Storage::Neural { w1, w2, .. } = self {
            let one = BigRational::from_integer(1.into());
            let t: Vec<Id> = w1
                .iter()
                .map(|r| {
                    let s = lin(pool, r, x, &one);
                    pool.tanh(s)
                })
                .collect();
            let tp: Vec<Id> = t
                .iter()
                .map(|&tk| {
                    let c1 = pool.constant(one.clone());
                    let tt = pool.powi(tk, 2);
                    pool.sub(c1, tt)
                })
                .collect();
            let s: Vec<Id> = w2.iter().map(|r| lin(pool, r, &t, &one)).collect();
            for (l, gl) in g.iter_mut().enumerate() {
                let mut terms = vec![*gl];
                for (row, &si) in w2.iter().zip(&s) {
                    let c: Vec<BigRational> = row.iter().zip(w1).map(|(a, w)| a * &w[l]).collect();
                    let ds = lin(pool, &c, &tp, &one);
                    let c2 = pool.constant(two.clone());
                    let s2 = pool.mul(c2, si);
                    terms.push(pool.mul(s2, ds));
                }
                *gl = pool.sum(&terms);
            }
        }
        g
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::expr::Tape;
    use proptest::prelude::*;

    fn q(k: i64) -> BigRational {
        BigRational::new(k.into(), 64.into())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The closed form of ∇V the prover shares with the checker equals the symbolic
        /// derivative of V (an independent construction: `Pool::deriv` of `value_expr`).
        #[test]
        fn closed_form_gradient_is_the_derivative(
            d in 1usize..4, h in 1usize..5, m in 1usize..4,
            ws in proptest::collection::vec(-128i64..128, 64),
            xs in proptest::collection::vec(-2.0f64..2.0, 3),
        ) {
            let mut it = ws.iter().cycle();
            let mut mat = |r: usize, c: usize| -> QMat {
                (0..r).map(|_| (0..c).map(|_| q(*it.next().unwrap())).collect()).collect()
            };
            let w1 = mat(h, d);
            let w2 = mat(m, h);
            let a = mat(d, d);
            let p: QMat = (0..d).map(|i| (0..d).map(|j| &a[i][j] + &a[j][i]).collect()).collect();
            let st = Storage::Neural { w1, w2, p };
            let mut pool = Pool::new();
            let x: Vec<Id> = (0..d as u32).map(|k| pool.var(k)).collect();
            let v = st.value_expr(&mut pool, &x);
            let sym: Vec<Id> = (0..d as u32).map(|k| pool.deriv(v, k)).collect();
            let closed = st.grad_expr(&mut pool, &x);
            let at = &xs[..d];
            let a = Tape::new(&pool, &sym).eval_f64(at);
            let b = Tape::new(&pool, &closed).eval_f64(at);
            for (s, c) in a.iter().zip(&b) {
                prop_assert!((s - c).abs() <= 1e-9 * (1.0 + s.abs()), "{} vs {}", s, c);
            }
        }
    }
}
