//! The neural storage function V(x) = |W2 tanh(W1 x)|² + xᵀPx with its hand-written
//! derivatives (the formulas are in the parent module's documentation).

use super::*;

// ---------------------------------------------------------------------------------------
// The network
// ---------------------------------------------------------------------------------------

/// A neural storage function V(x) = |W2 tanh(W1 x)|² + xᵀPx (bias-free; module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct NeuralStorage {
    /// W1, h × d.
    pub w1: DMatrix<f64>,
    /// W2, m × h.
    pub w2: DMatrix<f64>,
    /// P, d × d, symmetric.
    pub p: DMatrix<f64>,
}

/// ∂ℓ/∂θ for ℓ = ∇V(x)·f (module docs for the formulas).
#[derive(Clone, Debug, PartialEq)]
pub struct LieGrad {
    /// ℓ = ∇V(x)·f.
    pub value: f64,
    /// ∇V(x) (= ∂ℓ/∂f).
    pub grad_v: Vec<f64>,
    /// ∂ℓ/∂W1 = (∂ℓ/∂s) xᵀ + (∂ℓ/∂φ) fᵀ.
    pub w1: DMatrix<f64>,
    /// ∂ℓ/∂W2 = 2(b tᵀ + a uᵀ).
    pub w2: DMatrix<f64>,
    /// ∂ℓ/∂P = x fᵀ + f xᵀ (symmetric parametrisation).
    pub p: DMatrix<f64>,
}

/// Scratch buffers of one forward/backward pass (no allocation per sample).
#[derive(Clone, Debug)]
pub(super) struct Work {
    /// t = tanh(W1 x).
    t: Vec<f64>,
    /// t' = 1 − t².
    tp: Vec<f64>,
    /// φ = W1 f.
    phi: Vec<f64>,
    /// u = t' ⊙ φ.
    u: Vec<f64>,
    /// a = W2 t.
    a: Vec<f64>,
    /// b = W2 u.
    b: Vec<f64>,
    /// g = W2ᵀ a = G t.
    g: Vec<f64>,
    /// W2ᵀ b = G u.
    gb: Vec<f64>,
    /// P x.
    px: Vec<f64>,
    /// ∇V(x).
    pub(super) gradv: Vec<f64>,
}

impl Work {
    pub(super) fn new(d: usize, h: usize, m: usize) -> Work {
        Work {
            t: vec![0.0; h],
            tp: vec![0.0; h],
            phi: vec![0.0; h],
            u: vec![0.0; h],
            a: vec![0.0; m],
            b: vec![0.0; m],
            g: vec![0.0; h],
            gb: vec![0.0; h],
            px: vec![0.0; d],
            gradv: vec![0.0; d],
        }
    }
}

/// Gradient accumulators (same shapes as the parameters; `k` is n_v × d, possibly empty).
#[derive(Clone, Debug, PartialEq)]
pub struct ParamGrad {
    /// ∂L/∂W1.
    pub w1: DMatrix<f64>,
    /// ∂L/∂W2.
    pub w2: DMatrix<f64>,
    /// ∂L/∂P (symmetric).
    pub p: DMatrix<f64>,
    /// ∂L/∂K (n_v × d; 0 × d without a gain).
    pub k: DMatrix<f64>,
}

impl ParamGrad {
    pub(super) fn zeros(v: &NeuralStorage, nv: usize) -> ParamGrad {
        ParamGrad {
            w1: DMatrix::zeros(v.w1.nrows(), v.w1.ncols()),
            w2: DMatrix::zeros(v.w2.nrows(), v.w2.ncols()),
            p: DMatrix::zeros(v.p.nrows(), v.p.ncols()),
            k: DMatrix::zeros(nv, v.dim()),
        }
    }

    pub(super) fn clear(&mut self) {
        self.w1.fill(0.0);
        self.w2.fill(0.0);
        self.p.fill(0.0);
        self.k.fill(0.0);
    }
}

impl NeuralStorage {
    /// Initial network near a quadratic warm start p0 (e.g. the quadratic synthesis' P_i):
    /// P = p0, W1 entries uniform in (−1/√d, 1/√d) (so W1x is O(1) on boxes of O(1) size and
    /// tanh is used in its nonlinear range), W2 entries uniform in (−0.1/√h, 0.1/√h) (so
    /// |W2 tanh(W1x)|² ≤ 0.01·m: the network part starts as a small perturbation of xᵀp0x
    /// and ∇²V(0) = 2(p0 + W1ᵀW2ᵀW2W1) is close to 2p0). Drawn from
    /// `ChaCha8Rng::seed_from_u64(seed)`, W1 column-major first, then W2 column-major.
    ///
    /// # Panics
    /// If d, h or m is 0 or p0 is not d × d.
    pub fn init(d: usize, h: usize, m: usize, p0: &DMatrix<f64>, seed: u64) -> NeuralStorage {
        assert!(
            d > 0 && h > 0 && m > 0,
            "NeuralStorage::init: d, h, m must be ≥ 1"
        );
        assert_eq!(p0.shape(), (d, d), "NeuralStorage::init: p0 must be d × d");
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let a1 = 1.0 / (d as f64).sqrt();
        let a2 = 0.1 / (h as f64).sqrt();
        let v1: Vec<f64> = (0..h * d).map(|_| rng.gen_range(-a1..a1)).collect();
        let v2: Vec<f64> = (0..m * h).map(|_| rng.gen_range(-a2..a2)).collect();
        NeuralStorage {
            w1: DMatrix::from_column_slice(h, d, &v1),
            w2: DMatrix::from_column_slice(m, h, &v2),
            p: sym(p0),
        }
    }

    /// Gives the network part the shape "flat inside, steep at the faces" of the box with
    /// half-widths `half` (h_j), at `k` times the quadratic part on the faces: for each state
    /// j, hidden units 2j and 2j + 1 with W1 = e_j/(3h_j) and e_j/h_j, and output j with W2 =
    /// 3β_j and −β_j, so that its output β_j(3 tanh(x_j/(3h_j)) − tanh(x_j/h_j)) cancels to
    /// first order (8β_j/27·(x_j/h_j)³ + O(x⁵) near 0) and V gains (output)² ≈ x⁶ near the
    /// origin. β_j is set so that the term is k·P_jj·h_j² at x_j = ±h_j. All other weights
    /// are 0. Sublevel sets of Σ_i V_i with such terms fill more of the box than the
    /// inscribed ellipsoid (its share π/6 in three dimensions), the ceiling of any
    /// quadratic certificate. Returns false (and changes nothing) unless 2d ≤ h, d ≤ m and
    /// every h_j is positive and finite.
    pub fn shape_flat_inside(&mut self, half: &[f64], k: f64) -> bool {
        let (d, h, m) = (self.dim(), self.hidden(), self.outputs());
        let widths = half.iter().all(|h| h.is_finite() && *h > 0.0);
        if half.len() != d || 2 * d > h || d > m || !widths {
            return false;
        }
        let g1 = 3.0 * (1.0f64 / 3.0).tanh() - 1.0f64.tanh();
        self.w1.fill(0.0);
        self.w2.fill(0.0);
        for (j, &hj) in half.iter().enumerate() {
            let beta = (k * self.p[(j, j)].max(0.0)).sqrt() * hj / g1;
            self.w1[(2 * j, j)] = 1.0 / (3.0 * hj);
            self.w1[(2 * j + 1, j)] = 1.0 / hj;
            self.w2[(j, 2 * j)] = 3.0 * beta;
            self.w2[(j, 2 * j + 1)] = -beta;
        }
        true
    }

    /// State dimension d.
    pub fn dim(&self) -> usize {
        self.w1.ncols()
    }

    /// Hidden width h.
    pub fn hidden(&self) -> usize {
        self.w1.nrows()
    }

    /// Output width m.
    pub fn outputs(&self) -> usize {
        self.w2.nrows()
    }

    /// V(x) = |W2 tanh(W1x)|² + xᵀPx.
    pub fn value(&self, x: &[f64]) -> f64 {
        let xv = DVector::from_column_slice(x);
        let t = (&self.w1 * &xv).map(f64::tanh);
        let a = &self.w2 * t;
        a.norm_squared() + xv.dot(&(&self.p * &xv))
    }

    /// ∇V(x) = 2 W1ᵀ((1 − t²) ⊙ (W2ᵀa)) + 2Px, t = tanh(W1x), a = W2t.
    pub fn grad(&self, x: &[f64]) -> Vec<f64> {
        let mut w = Work::new(self.dim(), self.hidden(), self.outputs());
        let zero = vec![0.0; self.dim()];
        self.forward(x, &zero, &mut w);
        w.gradv
    }

    /// ∇²V(0) = 2(W1ᵀW2ᵀW2W1 + P).
    pub fn hessian_at_origin(&self) -> DMatrix<f64> {
        let c = &self.w2 * &self.w1;
        sym(&((c.transpose() * c + &self.p) * 2.0))
    }

    /// ℓ = ∇V(x)·f.
    pub fn lie(&self, x: &[f64], f: &[f64]) -> f64 {
        let mut w = Work::new(self.dim(), self.hidden(), self.outputs());
        self.forward(x, f, &mut w)
    }

    /// ℓ = ∇V(x)·f, ∇V(x), and ∂ℓ/∂(W1, W2, P) in closed form (module docs).
    pub fn lie_param_grad(&self, x: &[f64], f: &[f64]) -> LieGrad {
        let mut w = Work::new(self.dim(), self.hidden(), self.outputs());
        let value = self.forward(x, f, &mut w);
        let mut g = ParamGrad::zeros(self, 0);
        self.backward(x, f, &w, 1.0, &mut g);
        LieGrad {
            value,
            grad_v: w.gradv,
            w1: g.w1,
            w2: g.w2,
            p: g.p,
        }
    }

    /// Forward pass at x along f: fills `w` (∇V(x) in `w.gradv`) and returns ℓ = ∇V(x)·f.
    #[allow(clippy::needless_range_loop)] // dense kernels indexed by (row, col)
    pub(super) fn forward(&self, x: &[f64], f: &[f64], w: &mut Work) -> f64 {
        let (d, h, m) = (self.dim(), self.hidden(), self.outputs());
        debug_assert!(x.len() == d && f.len() == d);
        for k in 0..h {
            let (mut s, mut ph) = (0.0, 0.0);
            for j in 0..d {
                let c = self.w1[(k, j)];
                s += c * x[j];
                ph += c * f[j];
            }
            let t = s.tanh();
            w.t[k] = t;
            w.tp[k] = 1.0 - t * t;
            w.phi[k] = ph;
            w.u[k] = w.tp[k] * ph;
        }
        for i in 0..m {
            let (mut a, mut b) = (0.0, 0.0);
            for k in 0..h {
                let c = self.w2[(i, k)];
                a += c * w.t[k];
                b += c * w.u[k];
            }
            w.a[i] = a;
            w.b[i] = b;
        }
        for k in 0..h {
            let (mut g, mut gb) = (0.0, 0.0);
            for i in 0..m {
                let c = self.w2[(i, k)];
                g += c * w.a[i];
                gb += c * w.b[i];
            }
            w.g[k] = g;
            w.gb[k] = gb;
        }
        for j in 0..d {
            let mut px = 0.0;
            for l in 0..d {
                px += self.p[(j, l)] * x[l];
            }
            w.px[j] = px;
        }
        // ∇V_j = 2 Σ_k W1_kj t'_k g_k + 2 (Px)_j.
        for j in 0..d {
            let mut s = 0.0;
            for k in 0..h {
                s += self.w1[(k, j)] * w.tp[k] * w.g[k];
            }
            w.gradv[j] = 2.0 * s + 2.0 * w.px[j];
        }
        w.gradv.iter().zip(f).map(|(a, b)| a * b).sum()
    }

    /// Adds weight·∂ℓ/∂(W1, W2, P) at (x, f) to `g`, using the buffers of [`Self::forward`].
    #[allow(clippy::needless_range_loop)] // dense kernels indexed by (row, col)
    pub(super) fn backward(&self, x: &[f64], f: &[f64], w: &Work, weight: f64, g: &mut ParamGrad) {
        let (d, h, m) = (self.dim(), self.hidden(), self.outputs());
        // ∂ℓ/∂W2 = 2(b tᵀ + a uᵀ).
        for k in 0..h {
            for i in 0..m {
                g.w2[(i, k)] += weight * 2.0 * (w.b[i] * w.t[k] + w.a[i] * w.u[k]);
            }
        }
        // ∂ℓ/∂s_k = 2t'_k((Gu)_k − 2t_kφ_k(Gt)_k), ∂ℓ/∂φ_k = 2t'_k(Gt)_k.
        for k in 0..h {
            let ds = 2.0 * w.tp[k] * (w.gb[k] - 2.0 * w.t[k] * w.phi[k] * w.g[k]);
            let dphi = 2.0 * w.tp[k] * w.g[k];
            for j in 0..d {
                g.w1[(k, j)] += weight * (ds * x[j] + dphi * f[j]);
            }
        }
        // ∂ℓ/∂P = x fᵀ + f xᵀ.
        for l in 0..d {
            for j in 0..d {
                g.p[(j, l)] += weight * (x[j] * f[l] + f[j] * x[l]);
            }
        }
    }

    /// V(x) from the buffers of [`Self::forward`] at x: |a|² + x·Px.
    pub(super) fn value_from(&self, x: &[f64], w: &Work) -> f64 {
        let net: f64 = w.a.iter().map(|a| a * a).sum();
        net + x.iter().zip(&w.px).map(|(a, b)| a * b).sum::<f64>()
    }

    /// Adds weight·∂V(x)/∂(W1, W2, P) to `g`, using the buffers of [`Self::forward`] at x:
    /// ∂V/∂W2 = 2a tᵀ, ∂V/∂W1 = 2(t' ⊙ g) xᵀ (g = W2ᵀa), ∂V/∂P = x xᵀ.
    pub(super) fn value_backward(&self, x: &[f64], w: &Work, weight: f64, g: &mut ParamGrad) {
        let (d, h, m) = (self.dim(), self.hidden(), self.outputs());
        for k in 0..h {
            for i in 0..m {
                g.w2[(i, k)] += weight * 2.0 * w.a[i] * w.t[k];
            }
            let ds = 2.0 * w.tp[k] * w.g[k];
            for j in 0..d {
                g.w1[(k, j)] += weight * ds * x[j];
            }
        }
        for l in 0..d {
            for j in 0..d {
                g.p[(j, l)] += weight * x[j] * x[l];
            }
        }
    }

    /// The certificate form: W1, W2 rounded entrywise to multiples of 2^−`frac_bits`, P
    /// rounded symmetrically (upper triangle, mirrored). The caller chooses α for (C1)
    /// below λ_min of the *rounded* P.
    pub fn to_storage(&self, frac_bits: u32) -> Result<Storage, String> {
        let rows = |m: &DMatrix<f64>| -> Vec<Vec<f64>> {
            (0..m.nrows())
                .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
                .collect()
        };
        Ok(Storage::Neural {
            w1: round_matrix_dyadic(&rows(&self.w1), frac_bits).map_err(|e| e.to_string())?,
            w2: round_matrix_dyadic(&rows(&self.w2), frac_bits).map_err(|e| e.to_string())?,
            p: round_symmetric_dyadic(&rows(&self.p), frac_bits).map_err(|e| e.to_string())?,
        })
    }
}

/// (M + Mᵀ)/2, exactly symmetric.
pub(super) fn sym(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

// ---------------------------------------------------------------------------------------
