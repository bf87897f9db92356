//! The learning core (untrusted producer, design §7 and the paper's §III, Algorithm 1):
//! neural storage functions with hand-written derivatives, per-node training of V_i (and the
//! secondary gain K_i) against the sampled dissipation loss, the convex supply-rate fit given
//! V_i (the R-update), the network-LMI projection (the Z-update) and the ADMM loop around them.
//!
//! Nothing here is trusted: whatever comes out is rationalised and proved by the interval
//! prover and replayed by the checker. What this module must be is *deterministic* (the same
//! inputs and seeds give bit-identical outputs, independently of the rayon thread count) and
//! honest about what it optimises.
//!
//! # The storage function (certificates/README.md, `"neural"`)
//!
//! V(x) = |W2 tanh(W1 x)|² + xᵀPx, W1 ∈ ℝ^{h×d}, W2 ∈ ℝ^{m×h}, P = Pᵀ ∈ ℝ^{d×d}, no biases,
//! so V(0) = 0 and ∇V(0) = 0 exactly. With s = W1x, t = tanh s, t' = 1 − t², a = W2 t,
//! g = W2ᵀa:
//!
//! - ∇V(x) = 2 W1ᵀ(t' ⊙ g) + 2Px,
//! - ∇²V(0) = 2(W1ᵀW2ᵀW2W1 + P) (tanh s = s − s³/3 + …, so V = |W2W1x|² + xᵀPx + O(|x|⁴)).
//!
//! # The Lie term and its parameter gradient (the "mixed second derivative")
//!
//! For a direction f (the field at the sample), with φ = W1 f, u = t' ⊙ φ, b = W2 u
//! (b = ∂a/∂x · f) and G = W2ᵀW2 (so g = Gt, W2ᵀb = Gu):
//!
//! ℓ = ∇V(x)·f = 2 a·b + 2 xᵀPf = 2 tᵀGu + 2 xᵀPf.
//!
//! - ∂ℓ/∂W2 = 2(b tᵀ + a uᵀ)   (ℓ = 2(W2t)·(W2u)).
//! - ∂ℓ/∂s_k = 2 t'_k ((Gu)_k − 2 t_k φ_k (Gt)_k)   (∂t_k/∂s_k = t'_k, ∂t'_k/∂s_k = −2t_k t'_k),
//!   ∂ℓ/∂φ_k = 2 t'_k (Gt)_k, and since s = W1x, φ = W1f:
//!   ∂ℓ/∂W1 = (∂ℓ/∂s) xᵀ + (∂ℓ/∂φ) fᵀ.
//! - ∂ℓ/∂P = x fᵀ + f xᵀ on symmetric P (the Frobenius gradient on Sym(d): for a symmetric
//!   direction S, dℓ = 2xᵀSf = ⟨xfᵀ + fxᵀ, S⟩).
//! - For the secondary gain (DNCL), f = f0 + B_v K x and ∂ℓ/∂f = ∇V(x), so
//!   ∂ℓ/∂K = (B_vᵀ ∇V(x)) xᵀ.
//!
//! These closed forms are tested against num-dual hyper-dual numbers (ε₁ along f in x, ε₂
//! along a parameter direction; the ε₁ε₂ part is ∂ℓ/∂θ) and against finite differences.
//!
//! # The secondary input (DNCL)
//!
//! Assumption: the field is affine in the secondary input v, F(z; v) = F(z; 0) + B_v(z) v,
//! which holds for the microgrid models (v enters the droop equations additively). A sample
//! then stores f0 = F(z; 0) and B_v = ∂F/∂v at z, and with v = K x_i,
//! F(z; K) = f0 + B_v K x_i exactly. In exact mode, a piece with drift w_p has
//! F_p = w_p f(x, 0, v) + f(x, c_p, v) − f(x, 0, v), so its B_v is w_p · ∂f/∂v (when ∂f/∂v
//! does not depend on c, as in the microgrids).
//!
//! # The linearised margin
//!
//! G(z) = zᵀQz − ∇V(x)·F(z) with x = E_x z. Near 0, ∇V(x) = 2H̃x + O(|x|³) with
//! H̃ = ∇²V(0)/2 = W1ᵀW2ᵀW2W1 + P, and F(z) = Az + O(|z|²) with A = ∂F/∂z(0)
//! (= A₀ + B_v(0) K E_x with a gain). Hence
//! ∇V·F = 2xᵀH̃Az + O(|z|³) = zᵀ(E_xᵀH̃A + AᵀH̃E_x)z + O(|z|³), so
//! G(z) = zᵀ(Q − L)z + O(|z|³), L = E_xᵀH̃A + AᵀH̃E_x, and ∇²G(0) = 2(Q − L). The prover's
//! `taylor2` leaf at the origin needs Q − L ≻ 0 (design §4); the learner asks Q − L ⪰ μI.
//! (This is `quadratic::add_dissipation`'s L(P) with P replaced by H̃.)
//!
//! # ADMM (paper eq. RZS-update)
//!
//! R_i^{k+1} = argmin_{R_i locally feasible} ‖R_i − Z_i^k + S_i^k‖_F² (per node, in parallel),
//! Z^{k+1} = argmin_{Z: −Φ(Z) − εI ⪰ 0} Σ_i ‖R_i^{k+1} − Z_i + S_i^k‖_F²,
//! S_i^{k+1} = S_i^k + R_i^{k+1} − Z_i^{k+1}, until Σ_i ‖R_i − Z_i‖_F ≤ η.
//! "Locally feasible" is: some piece matrices Q_p with R_i = Σ_p E_pᵀQ_pE_p meet the sampled
//! constraints and the linearised margin for the current V_i, K_i ([`fit_supply`]); V_i, K_i
//! themselves are retrained towards the target when the fit cannot reach it
//! ([`NodeLearner::r_update`]). Given the V_i the whole problem is convex, and
//! [`joint_fit`] solves it in one SDP (the recommended last step before rationalising).

use std::time::{Duration, Instant};

use nalgebra::{DMatrix, DVector};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::methods::sdp::{AffExpr, AffMat, Sdp, SolveOptions, SymMat};
use crate::sound::exact::{round_matrix_dyadic, round_symmetric_dyadic};
use crate::sound::storage::Storage;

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
struct Work {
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
    gradv: Vec<f64>,
}

impl Work {
    fn new(d: usize, h: usize, m: usize) -> Work {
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
    fn zeros(v: &NeuralStorage, nv: usize) -> ParamGrad {
        ParamGrad {
            w1: DMatrix::zeros(v.w1.nrows(), v.w1.ncols()),
            w2: DMatrix::zeros(v.w2.nrows(), v.w2.ncols()),
            p: DMatrix::zeros(v.p.nrows(), v.p.ncols()),
            k: DMatrix::zeros(nv, v.dim()),
        }
    }

    fn clear(&mut self) {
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
    fn forward(&self, x: &[f64], f: &[f64], w: &mut Work) -> f64 {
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
    fn backward(&self, x: &[f64], f: &[f64], w: &Work, weight: f64, g: &mut ParamGrad) {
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
fn sym(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

// ---------------------------------------------------------------------------------------
// Training
// ---------------------------------------------------------------------------------------

/// One training sample of a piece: z = [u_p; x_i], the field at v = 0 and ∂F/∂v there.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// z_s.
    pub z: Vec<f64>,
    /// f0_s = F_p(z_s; v = 0) (length d).
    pub f0: Vec<f64>,
    /// B_v = ∂F_p/∂v at z_s (d × n_v; any width when the node has no gain).
    pub bv: DMatrix<f64>,
}

impl Sample {
    /// A sample without secondary inputs (B_v is d × 0).
    pub fn without_gain(z: Vec<f64>, f0: Vec<f64>) -> Sample {
        let d = f0.len();
        Sample {
            z,
            f0,
            bv: DMatrix::zeros(d, 0),
        }
    }

    /// F(z_s; K) = f0 + B_v K x_s, x_s = z_s at `x_pos` (f0 itself without a gain).
    pub fn field(&self, x_pos: &[usize], gain: Option<&DMatrix<f64>>) -> Vec<f64> {
        let mut f = self.f0.clone();
        if let Some(k) = gain {
            let x: Vec<f64> = x_pos.iter().map(|&p| self.z[p]).collect();
            let kx = k * DVector::from_column_slice(&x);
            let bkx = &self.bv * kx;
            for (fj, b) in f.iter_mut().zip(bkx.iter()) {
                *fj += b;
            }
        }
        f
    }
}

/// A piece's training target: the piece matrix Q_p and its samples.
#[derive(Clone, Debug, PartialEq)]
pub struct PieceTarget {
    /// Q_p over z (symmetric).
    pub q: DMatrix<f64>,
    /// Positions of x_i among z.
    pub x_pos: Vec<usize>,
    /// The samples.
    pub samples: Vec<Sample>,
}

/// Training options (defaults: the paper's Adam, lr 0.01, β = (0.9, 0.999)).
#[derive(Clone, Debug, PartialEq)]
pub struct TrainOptions {
    /// Adam learning rate (default 0.01).
    pub lr: f64,
    /// Adam β₁ (default 0.9).
    pub beta1: f64,
    /// Adam β₂ (default 0.999).
    pub beta2: f64,
    /// Adam ε (default 1e-8).
    pub adam_eps: f64,
    /// Epoch budget (default 2000); one epoch is one pass over all samples.
    pub epochs: usize,
    /// Mini-batch size; `None` (default) is full batch (one Adam step per epoch).
    pub batch: Option<usize>,
    /// Margin μ of the loss (default 1e-3).
    pub mu: f64,
    /// Train P too (default false: P stays the warm start, which keeps (C1)'s α fixed).
    pub train_p: bool,
    /// With `train_p`: after each step P is projected onto {P ⪰ p_min I} (default 1e-3).
    pub p_min: f64,
    /// Train the gain K when one is given (default true).
    pub train_gain: bool,
    /// Seed of the mini-batch shuffling (default 0).
    pub seed: u64,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            lr: 0.01,
            beta1: 0.9,
            beta2: 0.999,
            adam_eps: 1e-8,
            epochs: 2000,
            batch: None,
            mu: 1e-3,
            train_p: false,
            p_min: 1e-3,
            train_gain: true,
            seed: 0,
        }
    }
}

/// The outcome of [`train_node`].
#[derive(Clone, Debug, PartialEq)]
pub struct TrainResult {
    /// The parameters with the lowest full loss seen (the gain, if any, is written back
    /// through `train_node`'s `gain` argument, consistently with these).
    pub storage: NeuralStorage,
    /// Its full loss L.
    pub loss: f64,
    /// The full loss at the start of every epoch run, then at the end.
    pub history: Vec<f64>,
    /// Epochs run (fewer than the budget on an early stop at L = 0).
    pub epochs: usize,
    /// Samples with a positive hinge term at the returned parameters.
    pub violations: usize,
}

/// A sample ready for the loss: x_s, f0_s, B_v and r_s = z_sᵀQ_pz_s − μ|z_s|².
struct Flat<'a> {
    x: Vec<f64>,
    f0: &'a [f64],
    bv: &'a DMatrix<f64>,
    rhs: f64,
}

fn flatten<'a>(pieces: &'a [PieceTarget], d: usize, nv: Option<usize>, mu: f64) -> Vec<Flat<'a>> {
    let mut out = Vec::new();
    for (pi, p) in pieces.iter().enumerate() {
        let n = p.q.nrows();
        assert_eq!(p.q.shape(), (n, n), "piece {pi}: Q must be square");
        assert_eq!(p.x_pos.len(), d, "piece {pi}: x_pos must have d entries");
        assert!(
            p.x_pos.iter().all(|&k| k < n),
            "piece {pi}: x_pos out of range"
        );
        for (si, s) in p.samples.iter().enumerate() {
            assert_eq!(s.z.len(), n, "piece {pi} sample {si}: |z| ≠ dim Q");
            assert_eq!(s.f0.len(), d, "piece {pi} sample {si}: |f0| ≠ d");
            if let Some(nv) = nv {
                assert_eq!(
                    s.bv.shape(),
                    (d, nv),
                    "piece {pi} sample {si}: B_v not d × n_v"
                );
            }
            let zq = DVector::from_column_slice(&s.z);
            let rhs = zq.dot(&(&p.q * &zq)) - mu * zq.norm_squared();
            out.push(Flat {
                x: p.x_pos.iter().map(|&k| s.z[k]).collect(),
                f0: &s.f0,
                bv: &s.bv,
                rhs,
            });
        }
    }
    out
}

/// Σ over `idx` of max(0, ℓ_s − r_s), and (if `grad`) `weight`·its gradient added to `grad`.
/// Returns (sum of hinge terms, number of positive terms).
fn eval_samples(
    flats: &[Flat],
    idx: &[usize],
    v: &NeuralStorage,
    gain: Option<&DMatrix<f64>>,
    mut grad: Option<(&mut ParamGrad, f64)>,
    w: &mut Work,
) -> (f64, usize) {
    let d = v.dim();
    let mut f = vec![0.0; d];
    let mut kx = vec![0.0; gain.map_or(0, |k| k.nrows())];
    let (mut sum, mut viol) = (0.0, 0usize);
    for &i in idx {
        let s = &flats[i];
        f.copy_from_slice(s.f0);
        if let Some(k) = gain {
            // f = f0 + B_v (K x).
            for (l, c) in kx.iter_mut().enumerate() {
                *c = (0..d).map(|j| k[(l, j)] * s.x[j]).sum::<f64>();
            }
            for (j, fj) in f.iter_mut().enumerate() {
                *fj += kx
                    .iter()
                    .enumerate()
                    .map(|(l, c)| s.bv[(j, l)] * c)
                    .sum::<f64>();
            }
        }
        let hinge = v.forward(&s.x, &f, w) - s.rhs;
        if hinge > 0.0 {
            sum += hinge;
            viol += 1;
            if let Some((g, weight)) = grad.as_mut() {
                v.backward(&s.x, &f, w, *weight, g);
                if gain.is_some() {
                    // ∂ℓ/∂K = (B_vᵀ∇V) xᵀ.
                    for l in 0..kx.len() {
                        let c: f64 = (0..d).map(|j| s.bv[(j, l)] * w.gradv[j]).sum();
                        for (j, xj) in s.x.iter().enumerate() {
                            g.k[(l, j)] += *weight * c * xj;
                        }
                    }
                }
            }
        }
    }
    (sum, viol)
}

/// The dissipation loss L = (1/N) Σ_p Σ_s max(0, ∇V(x_s)·F_p(z_s; K) − z_sᵀQ_pz_s + μ|z_s|²)
/// (N = total number of samples) and its gradient in closed form (module docs), w.r.t. W1,
/// W2, P and, when `gain` is given, K (F = f0 + B_v K x). At a kink (hinge exactly 0) the
/// subgradient 0 is used.
///
/// # Panics
/// On inconsistent shapes (see [`PieceTarget`], [`Sample`]).
pub fn loss_and_grad(
    pieces: &[PieceTarget],
    v: &NeuralStorage,
    gain: Option<&DMatrix<f64>>,
    mu: f64,
) -> (f64, ParamGrad) {
    let nv = gain.map(|k| k.nrows());
    let flats = flatten(pieces, v.dim(), nv, mu);
    let mut g = ParamGrad::zeros(v, nv.unwrap_or(0));
    if flats.is_empty() {
        return (0.0, g);
    }
    let weight = 1.0 / flats.len() as f64;
    let idx: Vec<usize> = (0..flats.len()).collect();
    let mut w = Work::new(v.dim(), v.hidden(), v.outputs());
    let (sum, _) = eval_samples(&flats, &idx, v, gain, Some((&mut g, weight)), &mut w);
    (sum * weight, g)
}

/// Adam state of one parameter block.
struct Adam {
    m: Vec<f64>,
    v: Vec<f64>,
}

impl Adam {
    fn new(n: usize) -> Adam {
        Adam {
            m: vec![0.0; n],
            v: vec![0.0; n],
        }
    }

    /// θ ← θ − lr·m̂/(√v̂ + ε), m̂ = m/(1 − β₁ᵗ), v̂ = v/(1 − β₂ᵗ) (t ≥ 1).
    fn step(&mut self, theta: &mut [f64], grad: &[f64], t: i32, o: &TrainOptions) {
        let c1 = 1.0 - o.beta1.powi(t);
        let c2 = 1.0 - o.beta2.powi(t);
        for (((th, g), m), v) in theta
            .iter_mut()
            .zip(grad)
            .zip(self.m.iter_mut())
            .zip(self.v.iter_mut())
        {
            *m = o.beta1 * *m + (1.0 - o.beta1) * g;
            *v = o.beta2 * *v + (1.0 - o.beta2) * g * g;
            *th -= o.lr * (*m / c1) / ((*v / c2).sqrt() + o.adam_eps);
        }
    }
}

/// Project a symmetric P onto {P ⪰ p_min I} (eigenvalues clipped), if it is not inside.
fn project_p(p: &mut DMatrix<f64>, p_min: f64) {
    let d = p.nrows();
    let shifted = &*p - DMatrix::identity(d, d) * p_min;
    if shifted.cholesky().is_some() {
        return;
    }
    let e = p.clone().symmetric_eigen();
    let lam = e.eigenvalues.map(|l| l.max(p_min));
    let q = &e.eigenvectors;
    *p = sym(&(q * DMatrix::from_diagonal(&lam) * q.transpose()));
}

/// Train one node's storage function (and gain) against the sampled dissipation loss of
/// design §7 ([`loss_and_grad`]; positivity is by construction, so the paper's positivity
/// terms are dropped), with Adam.
///
/// - Full batch (`opts.batch = None`): one step per epoch on the full loss. Mini-batch: the
///   sample order is reshuffled every epoch with a `ChaCha8Rng` seeded by `opts.seed`, one
///   step per batch (loss normalised by the batch size).
/// - The full loss is evaluated at the start of every epoch; training stops early when it
///   is exactly 0 (every sample meets its constraint with margin μ|z|²). The parameters with
///   the lowest full loss seen are returned.
/// - `gain`: K (n_v × d) for DNCL, trained jointly (if `opts.train_gain`) and overwritten with
///   the K of the returned parameters; `None` means v = 0 (DNL).
/// - `opts.train_p`: P is trained too and projected onto {P ⪰ p_min I} after every step.
///
/// Deterministic: single-threaded, fixed summation order; the same inputs give
/// bit-identical outputs.
///
/// # Panics
/// On inconsistent shapes.
pub fn train_node(
    pieces: &[PieceTarget],
    init: &NeuralStorage,
    gain: Option<&mut DMatrix<f64>>,
    opts: &TrainOptions,
) -> TrainResult {
    let d = init.dim();
    let nv = gain.as_ref().map(|k| k.nrows());
    if let Some(k) = gain.as_ref() {
        assert_eq!(k.ncols(), d, "train_node: K must be n_v × d");
    }
    let flats = flatten(pieces, d, nv, opts.mu);
    let mut v = init.clone();
    let mut k: Option<DMatrix<f64>> = gain.as_ref().map(|k| (*k).clone());
    let train_k = k.is_some() && opts.train_gain;
    let mut w = Work::new(d, v.hidden(), v.outputs());
    let nflat = flats.len();
    let all: Vec<usize> = (0..nflat).collect();
    let full_loss = |v: &NeuralStorage, k: Option<&DMatrix<f64>>, w: &mut Work| -> (f64, usize) {
        if nflat == 0 {
            return (0.0, 0);
        }
        let (s, n) = eval_samples(&flats, &all, v, k, None, w);
        (s / nflat as f64, n)
    };
    let mut g = ParamGrad::zeros(&v, nv.unwrap_or(0));
    let mut adam = [
        Adam::new(v.w1.len()),
        Adam::new(v.w2.len()),
        Adam::new(v.p.len()),
        Adam::new(g.k.len()),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut order = all.clone();
    let batch = opts.batch.unwrap_or(nflat).clamp(1, nflat.max(1));
    let mut history = Vec::new();
    let mut best: Option<(f64, NeuralStorage, Option<DMatrix<f64>>)> = None;
    let mut t = 0i32;
    let mut epochs = 0;
    for _ in 0..opts.epochs {
        let (loss, _) = full_loss(&v, k.as_ref(), &mut w);
        history.push(loss);
        if best.as_ref().is_none_or(|b| loss < b.0) {
            best = Some((loss, v.clone(), k.clone()));
        }
        if loss == 0.0 {
            break;
        }
        epochs += 1;
        if batch < nflat {
            order.shuffle(&mut rng);
        }
        for chunk in order.chunks(batch) {
            g.clear();
            let weight = 1.0 / chunk.len() as f64;
            eval_samples(
                &flats,
                chunk,
                &v,
                k.as_ref(),
                Some((&mut g, weight)),
                &mut w,
            );
            t = t.saturating_add(1);
            adam[0].step(v.w1.as_mut_slice(), g.w1.as_slice(), t, opts);
            adam[1].step(v.w2.as_mut_slice(), g.w2.as_slice(), t, opts);
            if opts.train_p {
                adam[2].step(v.p.as_mut_slice(), g.p.as_slice(), t, opts);
                project_p(&mut v.p, opts.p_min);
            }
            if train_k {
                if let Some(km) = k.as_mut() {
                    adam[3].step(km.as_mut_slice(), g.k.as_slice(), t, opts);
                }
            }
        }
    }
    if epochs == opts.epochs {
        // The budget ran out: score the parameters after the last step too.
        let (loss, _) = full_loss(&v, k.as_ref(), &mut w);
        history.push(loss);
        if best.as_ref().is_none_or(|b| loss < b.0) {
            best = Some((loss, v.clone(), k.clone()));
        }
    }
    let (loss, storage, kbest) = best.unwrap_or((0.0, v, k));
    let (_, violations) = full_loss(&storage, kbest.as_ref(), &mut w);
    if let (Some(out), Some(kb)) = (gain, kbest) {
        *out = kb;
    }
    TrainResult {
        storage,
        loss,
        history,
        epochs,
        violations,
    }
}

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
const FIT_REG: f64 = 1e-6;

/// Add piece p's local constraints to `sdp`: Q_p − L_p − μI ⪰ 0 and, per sample,
/// z_sᵀQ_pz_s − ℓ_s − μ|z_s|² ≥ 0. Returns Q_p.
fn add_piece_fit(sdp: &mut Sdp, pf: &PieceFit, mu: f64) -> Option<SymMat> {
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
fn assemble_aff(q: &[&AffMat], embed: &[Vec<usize>], n: usize) -> AffMat {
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
    phi: &dyn Fn(&[AffMat]) -> AffMat,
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
    let ph = phi(&mats);
    if ph.nrows() != ph.ncols() {
        return None;
    }
    sdp.psd(&lmi_slack(&ph, eps)).ok()?;
    let sol = sdp.solve(&SolveOptions::default());
    if !sol.status.is_solved() {
        return None;
    }
    Some(zs.iter().map(|z| sol.matrix(z.as_mat())).collect())
}

/// −Φ − εI.
fn lmi_slack(phi: &AffMat, eps: f64) -> AffMat {
    let mut a = -phi;
    for j in 0..a.nrows() {
        let v = a[(j, j)].clone() - eps;
        a.set(j, j, v);
    }
    a
}

/// Φ(Z) = Σ_i T_iᵀZ_iT_i for constant maps T_i = [M_i; E_i] from y to [u_i; x_i] (rows
/// [u_i; x_i], columns y): in exact mode T_i is the 0/1 selection of [x_{N(i)}; x_i]
/// ([`crate::certify::target::selection_map`]); in linearized mode the rows of M for node i over E_i.
///
/// # Panics
/// The returned closure panics if a Z_i does not have T_i's row count.
pub fn congruence_phi(maps: Vec<DMatrix<f64>>) -> impl Fn(&[AffMat]) -> AffMat {
    move |z: &[AffMat]| {
        let ny = maps.first().map_or(0, |t| t.ncols());
        let mut acc = AffMat::zeros(ny, ny);
        for (zi, t) in z.iter().zip(&maps) {
            let c = zi
                .congruence(t)
                .expect("congruence_phi: Z_i and T_i do not fit");
            acc = acc
                .try_add(&c)
                .expect("congruence_phi: maps of different widths");
        }
        acc
    }
}

// ---------------------------------------------------------------------------------------
// Nodes and ADMM
// ---------------------------------------------------------------------------------------

/// One (C2) piece of a node as the learner sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct PieceData {
    /// Positions of x_i among the piece coordinates z.
    pub x_pos: Vec<usize>,
    /// E_p: positions of z's coordinates in the node's [u_i; x_i].
    pub embed: Vec<usize>,
    /// ∂F_p/∂z(0) at v = 0 (d × |z|).
    pub jac0: DMatrix<f64>,
    /// ∂F_p/∂v(0) (d × n_v; d × 0 without secondary inputs).
    pub bv0: DMatrix<f64>,
    /// Samples (training set, also the sampled constraints of the fit).
    pub samples: Vec<Sample>,
}

/// A node in the ADMM: its pieces, and the current storage function and gain.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeLearner {
    /// The pieces (one in linearized/bounded mode).
    pub pieces: Vec<PieceData>,
    /// |u_i|.
    pub n_u: usize,
    /// |u_i| + d_i (the size of R_i).
    pub dim: usize,
    /// V_i.
    pub storage: NeuralStorage,
    /// K_i (`None`: DNL, v = 0).
    pub gain: Option<DMatrix<f64>>,
}

/// The result of one node's R-update.
#[derive(Clone, Debug, PartialEq)]
pub struct RStep {
    /// Q_p per piece.
    pub q: Vec<DMatrix<f64>>,
    /// R_i = Σ_p E_pᵀQ_pE_p.
    pub r: DMatrix<f64>,
    /// ‖R_i − target‖_F.
    pub dist: f64,
    /// The loss of the retraining, if V_i (and K_i) were retrained and kept.
    pub train_loss: Option<f64>,
}

/// ADMM options.
#[derive(Clone, Debug, PartialEq)]
pub struct AdmmOptions {
    /// Stop when Σ_i ‖R_i − Z_i‖_F ≤ η (default 1e-6, the paper's).
    pub eta: f64,
    /// Iteration budget (default 50).
    pub max_iter: usize,
    /// ε of the network LMI in the Z-update (default 1e-3).
    pub eps: f64,
    /// μ of the fits (sampled and linearised margins) and of the Z_i¹¹ ⪰ μI block (default
    /// 1e-3).
    pub mu: f64,
    /// Retraining in the R-update; `None` (default): V_i, K_i stay fixed and the R-update is
    /// the convex fit only (then ADMM is convex and converges whenever the sets intersect).
    pub train: Option<TrainOptions>,
    /// Retrain only if the fit's ‖R_i − target‖_F exceeds this (default 1e-6).
    pub retrain_tol: f64,
    /// Base seed of the per-node, per-iteration training seeds (default 0).
    pub seed: u64,
}

impl Default for AdmmOptions {
    fn default() -> Self {
        AdmmOptions {
            eta: 1e-6,
            max_iter: 50,
            eps: 1e-3,
            mu: 1e-3,
            train: None,
            retrain_tol: 1e-6,
            seed: 0,
        }
    }
}

/// Timings and residual of one ADMM iteration.
#[derive(Clone, Debug, PartialEq)]
pub struct IterStats {
    /// Σ_i ‖R_i − Z_i‖_F after the iteration.
    pub residual: f64,
    /// Wall time of the (parallel) R-update.
    pub r_update: Duration,
    /// Wall time of the Z-update.
    pub z_update: Duration,
    /// Per node: the retraining loss if V_i was retrained and kept.
    pub train_loss: Vec<Option<f64>>,
}

/// The outcome of [`admm`].
#[derive(Clone, Debug, PartialEq)]
pub struct AdmmResult {
    /// Σ_i ‖R_i − Z_i‖_F ≤ η was reached.
    pub converged: bool,
    /// Per node, per piece: the Q_p of the last R-update.
    pub q: Vec<Vec<DMatrix<f64>>>,
    /// The last R_i.
    pub r: Vec<DMatrix<f64>>,
    /// The last Z_i (these satisfy the network LMI with margin ε).
    pub z: Vec<DMatrix<f64>>,
    /// The last S_i.
    pub s: Vec<DMatrix<f64>>,
    /// The residual of every iteration.
    pub residuals: Vec<f64>,
    /// Per-iteration statistics.
    pub stats: Vec<IterStats>,
}

impl NodeLearner {
    /// The embeddings E_p of the pieces.
    pub fn embeds(&self) -> Vec<Vec<usize>> {
        self.pieces.iter().map(|p| p.embed.clone()).collect()
    }

    /// The pieces evaluated at the current V_i, K_i.
    pub fn piece_fits(&self) -> Vec<PieceFit> {
        self.pieces
            .iter()
            .map(|p| {
                PieceFit::new(
                    &self.storage,
                    self.gain.as_ref(),
                    &p.jac0,
                    &p.bv0,
                    &p.x_pos,
                    &p.samples,
                )
            })
            .collect()
    }

    /// The Z-update constraints of this node.
    pub fn z_block(&self, mu: f64) -> ZBlock {
        ZBlock::from_embedding(self.n_u, self.dim, &self.embeds(), mu)
    }

    /// Fit at the current V_i, K_i: (Q_p, R_i, ‖R_i − target‖_F).
    fn fit(
        &self,
        target: &DMatrix<f64>,
        mu: f64,
    ) -> Option<(Vec<DMatrix<f64>>, DMatrix<f64>, f64)> {
        let embed = self.embeds();
        let q = fit_supply(&self.piece_fits(), target, &embed, mu)?;
        let r = assemble_supply(&q, &embed, self.dim);
        let dist = (&r - target).norm();
        Some((q, r, dist))
    }

    /// The R-update for `target` = Z_i − S_i: fit the supply rate given V_i, K_i
    /// ([`fit_supply`]); if it stays farther than `opts.retrain_tol` from the target and
    /// training is on, retrain V_i (and K_i), warm-started, against the least-norm piece
    /// split of the target ([`split_target`]) with `seed`, refit, and keep the new V_i, K_i
    /// only if the refit is closer to the target. Deterministic in its inputs.
    pub fn r_update(
        &mut self,
        target: &DMatrix<f64>,
        opts: &AdmmOptions,
        seed: u64,
    ) -> Result<RStep, String> {
        let (mut q, mut r, mut dist) = self
            .fit(target, opts.mu)
            .ok_or_else(|| "supply fit failed".to_string())?;
        let mut train_loss = None;
        if let Some(topts) = opts.train.as_ref() {
            if dist > opts.retrain_tol {
                let split = split_target(target, &self.embeds());
                let pieces: Vec<PieceTarget> = self
                    .pieces
                    .iter()
                    .zip(split)
                    .map(|(p, q)| PieceTarget {
                        q,
                        x_pos: p.x_pos.clone(),
                        samples: p.samples.clone(),
                    })
                    .collect();
                let mut k = self.gain.clone();
                let topts = TrainOptions {
                    seed,
                    ..topts.clone()
                };
                let res = train_node(&pieces, &self.storage, k.as_mut(), &topts);
                let cand = NodeLearner {
                    storage: res.storage,
                    gain: k,
                    ..self.clone()
                };
                if let Some((q2, r2, d2)) = cand.fit(target, opts.mu) {
                    if d2 < dist {
                        (q, r, dist) = (q2, r2, d2);
                        self.storage = cand.storage;
                        self.gain = cand.gain;
                        train_loss = Some(res.loss);
                    }
                }
            }
        }
        Ok(RStep {
            q,
            r,
            dist,
            train_loss,
        })
    }
}

/// splitmix64 of (base, node, iteration): the training seed of one R-update.
fn mix_seed(base: u64, node: usize, iter: usize) -> u64 {
    let mut x = base
        ^ (node as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ (iter as u64).wrapping_mul(0xd1b5_4a32_d192_ed03);
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// ADMM over the supply rates (paper eq. RZS-update, Algorithm 1), starting from Z⁰ = `z0`,
/// S⁰ = 0: per iteration k,
/// 1. R-update per node, in parallel with rayon, collected in node order
///    ([`NodeLearner::r_update`] for target Z_i − S_i; V_i, K_i are updated in `nodes`),
/// 2. Z-update ([`z_update`] of R_i + S_i with `phi`, ε = `opts.eps` and each node's
///    [`ZBlock`]),
/// 3. S_i ← S_i + R_i − Z_i,
///
/// until Σ_i ‖R_i − Z_i‖_F ≤ η or `opts.max_iter` iterations. `progress(k, residual)` is
/// called on the calling thread after iteration k (1-based); returning `false` stops the
/// loop there (the caller's budget, e.g. a residual that stalls). Every node's work is
/// single-threaded and seeded by (opts.seed, node, iteration), so the outcome does not
/// depend on the number of rayon threads. Errors: shape mismatch, or a fit or the Z-update
/// failing (with the iteration and node).
pub fn admm(
    nodes: &mut [NodeLearner],
    z0: &[DMatrix<f64>],
    phi: &dyn Fn(&[AffMat]) -> AffMat,
    opts: &AdmmOptions,
    progress: &dyn Fn(usize, f64) -> bool,
) -> Result<AdmmResult, String> {
    if z0.len() != nodes.len()
        || z0
            .iter()
            .zip(nodes.iter())
            .any(|(z, n)| z.shape() != (n.dim, n.dim))
    {
        return Err("admm: z0 must hold one dim × dim matrix per node".into());
    }
    let blocks: Vec<ZBlock> = nodes.iter().map(|n| n.z_block(opts.mu)).collect();
    let mut z: Vec<DMatrix<f64>> = z0.iter().map(sym).collect();
    let mut s: Vec<DMatrix<f64>> = z
        .iter()
        .map(|m| DMatrix::zeros(m.nrows(), m.ncols()))
        .collect();
    let mut q = Vec::new();
    let mut r = Vec::new();
    let mut residuals = Vec::new();
    let mut stats = Vec::new();
    let mut converged = false;
    for it in 0..opts.max_iter {
        let t0 = Instant::now();
        let targets: Vec<DMatrix<f64>> = z.iter().zip(&s).map(|(z, s)| z - s).collect();
        let steps: Vec<Result<RStep, String>> = nodes
            .par_iter_mut()
            .zip(targets.par_iter())
            .enumerate()
            .map(|(i, (node, t))| {
                node.r_update(t, opts, mix_seed(opts.seed, i, it))
                    .map_err(|e| format!("admm iteration {}: node {i}: {e}", it + 1))
            })
            .collect();
        let steps: Vec<RStep> = steps.into_iter().collect::<Result<_, _>>()?;
        let t1 = Instant::now();
        let train_loss = steps.iter().map(|st| st.train_loss).collect();
        q = steps.iter().map(|st| st.q.clone()).collect();
        r = steps.into_iter().map(|st| st.r).collect::<Vec<_>>();
        let rps: Vec<DMatrix<f64>> = r.iter().zip(&s).map(|(r, s)| r + s).collect();
        z = z_update(&rps, phi, opts.eps, &blocks)
            .ok_or_else(|| format!("admm iteration {}: Z-update failed", it + 1))?;
        let t2 = Instant::now();
        let mut residual = 0.0;
        for ((si, ri), zi) in s.iter_mut().zip(&r).zip(&z) {
            *si += ri - zi;
            residual += (ri - zi).norm();
        }
        residuals.push(residual);
        stats.push(IterStats {
            residual,
            r_update: t1 - t0,
            z_update: t2 - t1,
            train_loss,
        });
        let go_on = progress(it + 1, residual);
        if residual <= opts.eta {
            converged = true;
            break;
        }
        if !go_on {
            break;
        }
    }
    Ok(AdmmResult {
        converged,
        q,
        r,
        z,
        s,
        residuals,
        stats,
    })
}

/// The convex problem ADMM solves, in one SDP, for fixed V_i, K_i: piece matrices Q_p for
/// every node meeting the local constraints of [`fit_supply`] and, with R_i = Σ_p E_pᵀQ_pE_p,
/// the network LMI −Φ(R) − εI ⪰ 0, minimising Σ_i ‖R_i − targets_i‖_F² (+ the 10⁻⁶ tie
/// break). Recommended as the last step before rationalising (targets = ADMM's Z_i): its
/// Q_p satisfy both sides at once. `None` if infeasible or the solver fails.
pub fn joint_fit(
    nodes: &[NodeLearner],
    targets: &[DMatrix<f64>],
    phi: &dyn Fn(&[AffMat]) -> AffMat,
    eps: f64,
    mu: f64,
) -> Option<Vec<Vec<DMatrix<f64>>>> {
    if targets.len() != nodes.len() {
        return None;
    }
    let mut sdp = Sdp::new();
    let mut qs: Vec<Vec<SymMat>> = Vec::new();
    let mut rs: Vec<AffMat> = Vec::new();
    let rho = FIT_REG.sqrt();
    for (node, t) in nodes.iter().zip(targets) {
        if t.shape() != (node.dim, node.dim) {
            return None;
        }
        let mut qn = Vec::new();
        for pf in node.piece_fits() {
            let qp = add_piece_fit(&mut sdp, &pf, mu)?;
            let z = DMatrix::zeros(qp.n(), qp.n());
            sdp.minimize_sq_frobenius_distance(&qp.as_mat().scale(rho), &z)
                .ok()?;
            qn.push(qp);
        }
        let qa: Vec<&AffMat> = qn.iter().map(|q| q.as_mat()).collect();
        let r = assemble_aff(&qa, &node.embeds(), node.dim);
        sdp.minimize_sq_frobenius_distance(&r, &sym(t)).ok()?;
        rs.push(r);
        qs.push(qn);
    }
    let ph = phi(&rs);
    if ph.nrows() != ph.ncols() {
        return None;
    }
    sdp.psd(&lmi_slack(&ph, eps)).ok()?;
    let sol = sdp.solve(&SolveOptions::default());
    if !sol.status.is_solved() {
        return None;
    }
    Some(
        qs.iter()
            .map(|qn| qn.iter().map(|q| sol.matrix(q.as_mat())).collect())
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::certify::target::selection_map;
    use num_dual::{Dual64, DualNum, HyperDual64};
    use proptest::prelude::*;
    use rand::Rng;

    // ---- helpers ------------------------------------------------------------------------

    fn rand_mat(rng: &mut ChaCha8Rng, r: usize, c: usize, a: f64) -> DMatrix<f64> {
        let v: Vec<f64> = (0..r * c).map(|_| rng.gen_range(-a..=a)).collect();
        DMatrix::from_column_slice(r, c, &v)
    }

    fn rand_storage(rng: &mut ChaCha8Rng, d: usize, h: usize, m: usize) -> NeuralStorage {
        NeuralStorage {
            w1: rand_mat(rng, h, d, 2.0),
            w2: rand_mat(rng, m, h, 1.5),
            p: sym(&rand_mat(rng, d, d, 1.0)),
        }
    }

    fn rand_vec(rng: &mut ChaCha8Rng, n: usize, a: f64) -> Vec<f64> {
        (0..n).map(|_| rng.gen_range(-a..=a)).collect()
    }

    fn lift<D>(m: &DMatrix<f64>, dm: &DMatrix<f64>, mk: impl Fn(f64, f64) -> D) -> Vec<Vec<D>> {
        (0..m.nrows())
            .map(|i| (0..m.ncols()).map(|j| mk(m[(i, j)], dm[(i, j)])).collect())
            .collect()
    }

    /// V over (hyper-)dual numbers, written independently of the closed forms.
    fn v_generic<D: DualNum<f64> + Copy>(w1: &[Vec<D>], w2: &[Vec<D>], p: &[Vec<D>], x: &[D]) -> D {
        let t: Vec<D> = w1
            .iter()
            .map(|row| {
                row.iter()
                    .zip(x)
                    .fold(D::zero(), |acc, (w, xi)| acc + *w * *xi)
                    .tanh()
            })
            .collect();
        let mut v = D::zero();
        for row in w2 {
            let a = row
                .iter()
                .zip(&t)
                .fold(D::zero(), |acc, (w, ti)| acc + *w * *ti);
            v += a * a;
        }
        for (j, row) in p.iter().enumerate() {
            for (k, pjk) in row.iter().enumerate() {
                v += *pjk * x[j] * x[k];
            }
        }
        v
    }

    /// Hyper-dual oracle: V(x + ε₁f(ε₂), θ + ε₂dθ) with f(ε₂) = f + ε₂df; returns
    /// (ε₁ part = ∇V·f, ε₁ε₂ part = d(∇V·f)/dε₂).
    fn oracle_lie(
        v: &NeuralStorage,
        dir: &NeuralStorage,
        x: &[f64],
        f: &[f64],
        df: &[f64],
    ) -> (f64, f64) {
        let hd = |a: f64, b: f64| HyperDual64::new(a, 0.0, b, 0.0);
        let w1 = lift(&v.w1, &dir.w1, hd);
        let w2 = lift(&v.w2, &dir.w2, hd);
        let p = lift(&v.p, &dir.p, hd);
        let xs: Vec<HyperDual64> = (0..x.len())
            .map(|j| HyperDual64::new(x[j], f[j], 0.0, df[j]))
            .collect();
        let r = v_generic(&w1, &w2, &p, &xs);
        (r.eps1, r.eps1eps2)
    }

    fn zero_like(v: &NeuralStorage) -> NeuralStorage {
        NeuralStorage {
            w1: v.w1.map(|_| 0.0),
            w2: v.w2.map(|_| 0.0),
            p: v.p.map(|_| 0.0),
        }
    }

    fn dot(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
        a.iter().zip(b.iter()).map(|(x, y)| x * y).sum()
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
    }

    fn bits(m: &DMatrix<f64>) -> Vec<u64> {
        m.iter().map(|x| x.to_bits()).collect()
    }

    fn min_eig(m: &DMatrix<f64>) -> f64 {
        sym(m).symmetric_eigenvalues().min()
    }

    fn x_dim() -> impl Strategy<Value = f64> {
        prop_oneof![Just(0.0), Just(1e-3), 0.1f64..3.0]
    }

    // ---- gradient oracles -----------------------------------------------------------------

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        /// V, ∇V and ∇²V(0) against dual numbers.
        #[test]
        fn value_grad_hessian_match_duals(
            d in 1usize..5, h in 1usize..7, m in 1usize..4, seed in any::<u64>(), xs in x_dim()
        ) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let v = rand_storage(&mut rng, d, h, m);
            let x = rand_vec(&mut rng, d, xs);
            let dl = |a: f64, _b: f64| Dual64::new(a, 0.0);
            let z = zero_like(&v);
            let (w1, w2, p) = (lift(&v.w1, &z.w1, dl), lift(&v.w2, &z.w2, dl), lift(&v.p, &z.p, dl));
            let g = v.grad(&x);
            for (k, gk) in g.iter().enumerate() {
                let xd: Vec<Dual64> = (0..d)
                    .map(|j| Dual64::new(x[j], if j == k { 1.0 } else { 0.0 }))
                    .collect();
                let r = v_generic(&w1, &w2, &p, &xd);
                prop_assert!(close(r.re, v.value(&x), 1e-12));
                prop_assert!(close(r.eps, *gk, 1e-10), "∂V/∂x{} {} vs {}", k, r.eps, gk);
            }
            let hd = |a: f64, _b: f64| HyperDual64::new(a, 0.0, 0.0, 0.0);
            let (w1, w2, p) = (lift(&v.w1, &z.w1, hd), lift(&v.w2, &z.w2, hd), lift(&v.p, &z.p, hd));
            let hess = v.hessian_at_origin();
            for a in 0..d {
                for b in 0..d {
                    let xd: Vec<HyperDual64> = (0..d)
                        .map(|j| HyperDual64::new(
                            0.0,
                            if j == a { 1.0 } else { 0.0 },
                            if j == b { 1.0 } else { 0.0 },
                            0.0,
                        ))
                        .collect();
                    let r = v_generic(&w1, &w2, &p, &xd);
                    prop_assert!(close(r.eps1eps2, hess[(a, b)], 1e-10));
                }
            }
        }

        /// ℓ = ∇V·f and ∂ℓ/∂(W1, W2, P), one parameter (P: one symmetric pair) at a time,
        /// against hyper-dual numbers.
        #[test]
        fn lie_param_grad_matches_hyperduals(
            d in 1usize..5, h in 1usize..7, m in 1usize..4, seed in any::<u64>(), xs in x_dim()
        ) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let v = rand_storage(&mut rng, d, h, m);
            let x = rand_vec(&mut rng, d, xs);
            let f = rand_vec(&mut rng, d, 3.0);
            let g = v.lie_param_grad(&x, &f);
            let zf = vec![0.0; d];
            let base = zero_like(&v);
            let (l, _) = oracle_lie(&v, &base, &x, &f, &zf);
            prop_assert!(close(l, g.value, 1e-10));
            let gd: f64 = g.grad_v.iter().zip(&f).map(|(a, b)| a * b).sum();
            prop_assert!(close(gd, g.value, 1e-12));
            for idx in 0..v.w1.len() {
                let mut dir = base.clone();
                dir.w1.as_mut_slice()[idx] = 1.0;
                let (_, dl) = oracle_lie(&v, &dir, &x, &f, &zf);
                prop_assert!(close(dl, g.w1.as_slice()[idx], 1e-9), "W1[{}]: {} vs {}", idx, dl, g.w1.as_slice()[idx]);
            }
            for idx in 0..v.w2.len() {
                let mut dir = base.clone();
                dir.w2.as_mut_slice()[idx] = 1.0;
                let (_, dl) = oracle_lie(&v, &dir, &x, &f, &zf);
                prop_assert!(close(dl, g.w2.as_slice()[idx], 1e-9));
            }
            for a in 0..d {
                for b in a..d {
                    let mut dir = base.clone();
                    dir.p[(a, b)] = 1.0;
                    dir.p[(b, a)] = 1.0;
                    let (_, dl) = oracle_lie(&v, &dir, &x, &f, &zf);
                    prop_assert!(close(dl, dot(&g.p, &dir.p), 1e-9));
                }
            }
        }

        /// The full loss and its gradient (W1, W2, P and K, through F = f0 + B_v K x), along
        /// a random direction, against hyper-dual numbers; and ℓ along that direction
        /// against central finite differences.
        #[test]
        fn loss_grad_matches_oracle_and_fd(
            d in 1usize..4, h in 1usize..6, m in 1usize..4, nv in 1usize..3,
            npieces in 1usize..3, seed in any::<u64>()
        ) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let v = rand_storage(&mut rng, d, h, m);
            let k = rand_mat(&mut rng, nv, d, 1.0);
            let mu = 0.01;
            let pieces: Vec<PieceTarget> = (0..npieces)
                .map(|pi| {
                    let n = d + pi; // piece pi has pi input coordinates first
                    let x_pos: Vec<usize> = (pi..pi + d).collect();
                    let samples = (0..6)
                        .map(|_| Sample {
                            z: rand_vec(&mut rng, n, 2.0),
                            f0: rand_vec(&mut rng, d, 2.0),
                            bv: rand_mat(&mut rng, d, nv, 1.0),
                        })
                        .collect();
                    PieceTarget { q: sym(&rand_mat(&mut rng, n, n, 1.0)), x_pos, samples }
                })
                .collect();
            let (loss, g) = loss_and_grad(&pieces, &v, Some(&k), mu);
            let dir = rand_storage(&mut rng, d, h, m);
            let dk = rand_mat(&mut rng, nv, d, 1.0);
            let (mut lo, mut dlo, mut n) = (0.0, 0.0, 0usize);
            for pt in &pieces {
                for s in &pt.samples {
                    n += 1;
                    let x: Vec<f64> = pt.x_pos.iter().map(|&j| s.z[j]).collect();
                    let f = s.field(&pt.x_pos, Some(&k));
                    let dfv = &s.bv * (&dk * DVector::from_column_slice(&x));
                    let (l, dl) = oracle_lie(&v, &dir, &x, &f, dfv.as_slice());
                    let zq = DVector::from_column_slice(&s.z);
                    let hinge = l - zq.dot(&(&pt.q * &zq)) + mu * zq.norm_squared();
                    if hinge > 0.0 {
                        lo += hinge;
                        dlo += dl;
                    }
                    // Finite differences of ℓ along (dir, dk).
                    let hstep = 1e-6;
                    let shift = |sg: f64| {
                        let vs = NeuralStorage {
                            w1: &v.w1 + &dir.w1 * (sg * hstep),
                            w2: &v.w2 + &dir.w2 * (sg * hstep),
                            p: &v.p + &dir.p * (sg * hstep),
                        };
                        let ks = &k + &dk * (sg * hstep);
                        vs.lie(&x, &s.field(&pt.x_pos, Some(&ks)))
                    };
                    let fd = (shift(1.0) - shift(-1.0)) / (2.0 * hstep);
                    prop_assert!(close(fd, dl, 1e-5), "fd {} vs dual {}", fd, dl);
                }
            }
            lo /= n as f64;
            dlo /= n as f64;
            prop_assert!(close(loss, lo, 1e-10));
            let closed = dot(&g.w1, &dir.w1) + dot(&g.w2, &dir.w2) + dot(&g.p, &dir.p) + dot(&g.k, &dk);
            prop_assert!(close(closed, dlo, 1e-9), "closed {} vs oracle {}", closed, dlo);
        }
    }

    /// G(εz)/ε² → zᵀ(Q − L)z: the linearised term (with a gain) matches the nonlinear query.
    #[test]
    fn linear_term_is_second_order_of_g() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let v = rand_storage(&mut rng, 2, 4, 2);
        let k = rand_mat(&mut rng, 1, 2, 1.0);
        // z = [u; x1; x2], F = A0 z + cubic terms + B_v(z) K x with B_v = b0 + O(|z|).
        let a0 = rand_mat(&mut rng, 2, 3, 1.0);
        let b0 = rand_mat(&mut rng, 2, 1, 1.0);
        let x_pos = [1usize, 2];
        let sample = |z: &[f64]| {
            let zv = DVector::from_column_slice(z);
            let mut f0 = &a0 * &zv;
            f0[0] += z[0] * z[0] * z[1];
            f0[1] -= z[2].powi(3);
            let bv = &b0 + DMatrix::from_element(2, 1, 0.5 * z[0]);
            Sample {
                z: z.to_vec(),
                f0: f0.as_slice().to_vec(),
                bv,
            }
        };
        let a = jacobian_with_gain(&a0, &b0, Some(&k), &x_pos);
        let lin = linear_term(&(v.hessian_at_origin() * 0.5), &a, &x_pos);
        let q = sym(&rand_mat(&mut rng, 3, 3, 1.0));
        for _ in 0..5 {
            let z = rand_vec(&mut rng, 3, 1.0);
            let eps = 1e-4;
            let ze: Vec<f64> = z.iter().map(|c| c * eps).collect();
            let s = sample(&ze);
            let x: Vec<f64> = x_pos.iter().map(|&j| ze[j]).collect();
            let zq = DVector::from_column_slice(&ze);
            let g = zq.dot(&(&q * &zq)) - v.lie(&x, &s.field(&x_pos, Some(&k)));
            let zv = DVector::from_column_slice(&z);
            let quad = zv.dot(&((&q - &lin) * &zv));
            assert!(
                (g / (eps * eps) - quad).abs() < 1e-3 * (1.0 + quad.abs()),
                "{} vs {quad}",
                g / (eps * eps)
            );
        }
    }

    #[test]
    fn rounding_to_storage_keeps_the_function() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let v = rand_storage(&mut rng, 2, 3, 2);
        let s = v.to_storage(40).unwrap();
        let x = [0.3, -0.7];
        assert!((s.eval_f64(&x) - v.value(&x)).abs() < 1e-9);
        assert_eq!(s.p()[0][1], s.p()[1][0]);
    }

    #[test]
    fn init_is_seeded_and_near_the_warm_start() {
        let p0 = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        let a = NeuralStorage::init(2, 8, 3, &p0, 11);
        let b = NeuralStorage::init(2, 8, 3, &p0, 11);
        assert_eq!(a, b);
        assert_ne!(a, NeuralStorage::init(2, 8, 3, &p0, 12));
        assert_eq!(a.p, p0);
        let h = a.hessian_at_origin() * 0.5 - &p0;
        assert!(h.norm() < 0.05, "network part at the origin {}", h.norm());
    }

    // ---- training ---------------------------------------------------------------------------

    /// z = [u, x] on an n×n grid over [−a, a]² without the origin.
    fn grid(n: usize, a: f64) -> Vec<Vec<f64>> {
        let c = |i: usize| -a + 2.0 * a * i as f64 / (n - 1) as f64;
        let mut out = Vec::new();
        for i in 0..n {
            for j in 0..n {
                let z = vec![c(i), c(j)];
                if z.iter().any(|v| *v != 0.0) {
                    out.push(z);
                }
            }
        }
        out
    }

    fn q_scalar() -> DMatrix<f64> {
        DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, -0.5])
    }

    fn hinges(pt: &PieceTarget, v: &NeuralStorage, k: Option<&DMatrix<f64>>, mu: f64) -> f64 {
        pt.samples
            .iter()
            .map(|s| {
                let x: Vec<f64> = pt.x_pos.iter().map(|&j| s.z[j]).collect();
                let zq = DVector::from_column_slice(&s.z);
                v.lie(&x, &s.field(&pt.x_pos, k)) - zq.dot(&(&pt.q * &zq)) + mu * zq.norm_squared()
            })
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// ẋ = −x + u with Q = [[2, 0], [0, −½]]: feasible for V = p x², p ∈ (0.27, 3.7), but not
    /// for the warm start p0 = 0.1; training the network closes the gap.
    #[test]
    fn training_reaches_zero_loss_on_scalar_system() {
        let samples: Vec<Sample> = grid(13, 2.0)
            .into_iter()
            .map(|z| {
                let f = vec![-z[1] + z[0]];
                Sample::without_gain(z, f)
            })
            .collect();
        let pt = PieceTarget {
            q: q_scalar(),
            x_pos: vec![1],
            samples,
        };
        let p0 = DMatrix::from_element(1, 1, 0.1);
        let init = NeuralStorage::init(1, 8, 2, &p0, 5);
        let opts = TrainOptions {
            mu: 0.01,
            ..TrainOptions::default()
        };
        assert!(hinges(&pt, &init, None, opts.mu) > 0.0);
        let res = train_node(std::slice::from_ref(&pt), &init, None, &opts);
        assert_eq!(
            res.loss,
            0.0,
            "history tail {:?}",
            &res.history[res.history.len().saturating_sub(3)..]
        );
        assert_eq!(res.violations, 0);
        assert!(res.epochs < opts.epochs);
        assert!(hinges(&pt, &res.storage, None, opts.mu) <= 0.0);
        assert_eq!(res.storage.p, p0, "P is not trained by default");
        // Determinism: bit-identical on a second run.
        let again = train_node(std::slice::from_ref(&pt), &init, None, &opts);
        assert_eq!(bits(&again.storage.w1), bits(&res.storage.w1));
        assert_eq!(bits(&again.storage.w2), bits(&res.storage.w2));
        assert_eq!(again.history.len(), res.history.len());
    }

    /// ẋ = x + ½u + v is unstable at K = 0; the gain is trained jointly (DNCL), with
    /// mini-batches and P trained too.
    #[test]
    fn training_with_gain_and_minibatches() {
        let samples: Vec<Sample> = grid(11, 1.0)
            .into_iter()
            .map(|z| Sample {
                f0: vec![z[1] + 0.5 * z[0]],
                bv: DMatrix::from_element(1, 1, 1.0),
                z,
            })
            .collect();
        let pt = PieceTarget {
            q: q_scalar(),
            x_pos: vec![1],
            samples,
        };
        let init = NeuralStorage::init(1, 6, 2, &DMatrix::from_element(1, 1, 1.0), 9);
        let opts = TrainOptions {
            mu: 0.01,
            batch: Some(32),
            train_p: true,
            p_min: 0.5,
            epochs: 1500,
            seed: 4,
            ..TrainOptions::default()
        };
        let mut k = DMatrix::zeros(1, 1);
        assert!(hinges(&pt, &init, Some(&k), opts.mu) > 0.0);
        let res = train_node(std::slice::from_ref(&pt), &init, Some(&mut k), &opts);
        assert_eq!(res.loss, 0.0);
        assert!(k[(0, 0)] < -1.0, "K = {}", k[(0, 0)]);
        assert!(hinges(&pt, &res.storage, Some(&k), opts.mu) <= 0.0);
        assert!(res.storage.p[(0, 0)] >= 0.5);
        let mut k2 = DMatrix::zeros(1, 1);
        let again = train_node(std::slice::from_ref(&pt), &init, Some(&mut k2), &opts);
        assert_eq!(bits(&k2), bits(&k));
        assert_eq!(bits(&again.storage.w1), bits(&res.storage.w1));
        assert_eq!(bits(&again.storage.p), bits(&res.storage.p));
    }

    // ---- the supply fit ---------------------------------------------------------------------

    /// A node x_i with neighbours a, b: [u; x] = [x_a, x_b, x_i]; pieces own ([x_i]),
    /// a ([x_a, x_i]) and b ([x_b, x_i]), with sine couplings.
    fn three_piece_node(v: NeuralStorage) -> NodeLearner {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut piece = |embed: Vec<usize>, c: f64| {
            let n = embed.len();
            let samples = (0..60)
                .map(|_| {
                    let z = rand_vec(&mut rng, n, 1.0);
                    let x = z[n - 1];
                    let f = if n == 1 {
                        -x - 0.2 * x.powi(3)
                    } else {
                        c * (z[0] - x).sin()
                    };
                    Sample::without_gain(z, vec![f])
                })
                .collect();
            let jac0 = if n == 1 {
                DMatrix::from_element(1, 1, -1.0)
            } else {
                DMatrix::from_row_slice(1, 2, &[c, -c])
            };
            PieceData {
                x_pos: vec![n - 1],
                embed,
                jac0,
                bv0: DMatrix::zeros(1, 0),
                samples,
            }
        };
        let pieces = vec![
            piece(vec![2], 0.0),
            piece(vec![0, 2], 0.4),
            piece(vec![1, 2], 0.3),
        ];
        NodeLearner {
            pieces,
            n_u: 2,
            dim: 3,
            storage: v,
            gain: None,
        }
    }

    fn check_fit(node: &NodeLearner, q: &[DMatrix<f64>], mu: f64) {
        for (pf, qp) in node.piece_fits().iter().zip(q) {
            let m = qp - &pf.lin - DMatrix::identity(qp.nrows(), qp.nrows()) * mu;
            assert!(min_eig(&m) >= -1e-7, "linear margin {}", min_eig(&m));
            for (z, l) in &pf.samples {
                let zq = DVector::from_column_slice(z);
                let slack = zq.dot(&(qp * &zq)) - l - mu * zq.norm_squared();
                assert!(slack >= -1e-7, "sampled slack {slack}");
            }
        }
    }

    #[test]
    fn fit_supply_meets_its_constraints_and_reaches_feasible_targets() {
        let v = NeuralStorage::init(1, 6, 2, &DMatrix::from_element(1, 1, 1.0), 2);
        let node = three_piece_node(v);
        let mu = 1e-3;
        let embed = node.embeds();
        let q = fit_supply(&node.piece_fits(), &DMatrix::zeros(3, 3), &embed, mu).unwrap();
        check_fit(&node, &q, mu);
        let r0 = assemble_supply(&q, &embed, 3);
        assert_eq!(r0[(0, 1)], 0.0, "x_a x_b is in no piece");
        assert!(r0[(0, 0)] >= mu - 1e-7 && r0[(1, 1)] >= mu - 1e-7);
        // R0 + I is feasible (add I to the pieces), so the fit reaches it.
        let target = &r0 + DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 1.0, 1.0]));
        let q1 = fit_supply(&node.piece_fits(), &target, &embed, mu).unwrap();
        check_fit(&node, &q1, mu);
        let dist = (assemble_supply(&q1, &embed, 3) - &target).norm();
        assert!(dist < 1e-4, "distance to a feasible target {dist}");
        // Inconsistent shapes.
        assert!(fit_supply(&node.piece_fits(), &DMatrix::zeros(3, 3), &embed[..2], mu).is_none());
    }

    #[test]
    fn split_and_zero_structure() {
        let embed = vec![vec![2], vec![0, 2], vec![1, 2]];
        let t = DMatrix::from_fn(3, 3, |i, j| (i + j) as f64 + 1.0);
        let parts = split_target(&t, &embed);
        let r = assemble_supply(&parts, &embed, 3);
        for (a, b) in [(0, 0), (0, 2), (1, 1), (1, 2), (2, 2), (2, 0)] {
            assert!((r[(a, b)] - t[(a, b)]).abs() < 1e-12);
        }
        assert_eq!(r[(0, 1)], 0.0);
        let zb = ZBlock::from_embedding(2, 3, &embed, 0.1);
        assert_eq!(zb.zeros, vec![(0, 1)]);
    }

    // ---- Z-update and ADMM ------------------------------------------------------------------

    /// Two nodes, y = [x1, x2]; node 1 reads x2, node 2 reads x1; R_i over [x_other; x_self].
    fn two_node_phi() -> impl Fn(&[AffMat]) -> AffMat {
        congruence_phi(vec![selection_map(&[1, 0], 2), selection_map(&[0, 1], 2)])
    }

    fn phi_f64(z: &[DMatrix<f64>]) -> DMatrix<f64> {
        let t = [selection_map(&[1, 0], 2), selection_map(&[0, 1], 2)];
        z.iter()
            .zip(&t)
            .map(|(z, t)| t.transpose() * z * t)
            .fold(DMatrix::zeros(2, 2), |a, b| a + b)
    }

    #[test]
    fn z_update_satisfies_the_network_lmi() {
        let rps = vec![
            DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.5, 1.0]),
            DMatrix::from_row_slice(2, 2, &[-0.2, 0.3, 0.3, 0.4]),
        ];
        let phi = two_node_phi();
        let eps = 1e-2;
        let blocks = vec![
            ZBlock {
                n_u: 1,
                mu: 0.05,
                zeros: vec![],
            },
            ZBlock {
                n_u: 1,
                mu: 0.05,
                zeros: vec![],
            },
        ];
        let z = z_update(&rps, &phi, eps, &blocks).unwrap();
        let a = -phi_f64(&z) - DMatrix::identity(2, 2) * eps;
        assert!(min_eig(&a) >= -1e-7, "−Φ(Z) − εI min eig {}", min_eig(&a));
        for zi in &z {
            assert!(zi[(0, 0)] >= 0.05 - 1e-7);
            assert_eq!(zi, &zi.transpose());
        }
        // Without blocks too.
        let z = z_update(&rps, &phi, eps, &[]).unwrap();
        assert!(min_eig(&(-phi_f64(&z) - DMatrix::identity(2, 2) * eps)) >= -1e-7);
        // A point already inside stays put.
        let inside = vec![
            DMatrix::from_row_slice(2, 2, &[0.5, 0.0, 0.0, -1.0]),
            DMatrix::from_row_slice(2, 2, &[0.5, 0.0, 0.0, -1.0]),
        ];
        let z = z_update(&inside, &phi, eps, &blocks).unwrap();
        assert!((&z[0] - &inside[0]).norm() < 1e-6);
    }

    /// ẋ1 = −x1 + ½x2, ẋ2 = −x2 + ½x1 (exact mode, one piece per node).
    fn toy_nodes(h: usize) -> Vec<NodeLearner> {
        (0..2)
            .map(|i| {
                let samples = grid(9, 1.0)
                    .into_iter()
                    .map(|z| {
                        let f = vec![-z[1] + 0.5 * z[0]];
                        Sample::without_gain(z, f)
                    })
                    .collect();
                let piece = PieceData {
                    x_pos: vec![1],
                    embed: vec![0, 1],
                    jac0: DMatrix::from_row_slice(1, 2, &[0.5, -1.0]),
                    bv0: DMatrix::zeros(1, 0),
                    samples,
                };
                let v = NeuralStorage::init(1, h, 2, &DMatrix::from_element(1, 1, 1.0), 30 + i);
                NodeLearner {
                    pieces: vec![piece],
                    n_u: 1,
                    dim: 2,
                    storage: v,
                    gain: None,
                }
            })
            .collect()
    }

    #[test]
    fn admm_converges_on_two_node_linear_network() {
        let mut nodes = toy_nodes(4);
        let phi = two_node_phi();
        let opts = AdmmOptions {
            eta: 1e-4,
            max_iter: 30,
            eps: 1e-2,
            mu: 1e-3,
            ..AdmmOptions::default()
        };
        let z0 = vec![DMatrix::zeros(2, 2), DMatrix::zeros(2, 2)];
        let seen = std::sync::Mutex::new(Vec::new());
        let res = admm(&mut nodes, &z0, &phi, &opts, &|k, r| {
            seen.lock().unwrap().push((k, r));
            true
        })
        .unwrap();
        assert!(res.converged, "residuals {:?}", res.residuals);
        assert!(
            res.residuals.len() <= 15,
            "{} iterations",
            res.residuals.len()
        );
        assert_eq!(seen.lock().unwrap().len(), res.residuals.len());
        let a = -phi_f64(&res.z) - DMatrix::identity(2, 2) * opts.eps;
        assert!(min_eig(&a) >= -1e-7);
        for (i, node) in nodes.iter().enumerate() {
            check_fit(node, &res.q[i], opts.mu);
        }
        // The final joint fit: one set of Q_p meeting both sides.
        let q = joint_fit(&nodes, &res.z, &phi, opts.eps, opts.mu).unwrap();
        let r: Vec<DMatrix<f64>> = nodes
            .iter()
            .zip(&q)
            .map(|(n, q)| assemble_supply(q, &n.embeds(), n.dim))
            .collect();
        assert!(min_eig(&(-phi_f64(&r) - DMatrix::identity(2, 2) * opts.eps)) >= -1e-7);
        for (node, qn) in nodes.iter().zip(&q) {
            check_fit(node, qn, opts.mu);
        }
    }

    /// ADMM with retraining: bit-identical on 1 and 2 rayon threads.
    #[test]
    fn admm_with_training_is_thread_count_independent() {
        let run = |threads: usize| {
            let mut nodes = toy_nodes(4);
            let phi = two_node_phi();
            let opts = AdmmOptions {
                eta: 1e-9,
                max_iter: 3,
                eps: 1e-2,
                train: Some(TrainOptions {
                    epochs: 60,
                    ..TrainOptions::default()
                }),
                seed: 5,
                ..AdmmOptions::default()
            };
            let z0 = vec![DMatrix::zeros(2, 2), DMatrix::zeros(2, 2)];
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let res = pool
                .install(|| admm(&mut nodes, &z0, &phi, &opts, &|_, _| true))
                .unwrap();
            (res, nodes)
        };
        let (a, na) = run(1);
        let (b, nb) = run(2);
        assert_eq!(
            a.residuals.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            b.residuals.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        for i in 0..2 {
            assert_eq!(bits(&a.r[i]), bits(&b.r[i]));
            assert_eq!(bits(&a.z[i]), bits(&b.z[i]));
            assert_eq!(bits(&na[i].storage.w1), bits(&nb[i].storage.w1));
            assert_eq!(bits(&na[i].storage.w2), bits(&nb[i].storage.w2));
        }
        // Retraining happened (and was kept) at least once: the parallel path was exercised.
        assert!(a
            .stats
            .iter()
            .any(|s| s.train_loss.iter().any(Option::is_some)));
    }
}
