//! Training one node's V_i (and K_i) against the sampled dissipation loss, with Adam.

use super::*;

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
pub(super) struct Flat<'a> {
    x: Vec<f64>,
    f0: &'a [f64],
    bv: &'a DMatrix<f64>,
    rhs: f64,
}

pub(super) fn flatten<'a>(
    pieces: &'a [PieceTarget],
    d: usize,
    nv: Option<usize>,
    mu: f64,
) -> Vec<Flat<'a>> {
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
pub(super) fn eval_samples(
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
pub(super) struct Adam {
    m: Vec<f64>,
    v: Vec<f64>,
}

impl Adam {
    pub(super) fn new(n: usize) -> Adam {
        Adam {
            m: vec![0.0; n],
            v: vec![0.0; n],
        }
    }

    /// θ ← θ − lr·m̂/(√v̂ + ε), m̂ = m/(1 − β₁ᵗ), v̂ = v/(1 − β₂ᵗ) (t ≥ 1).
    pub(super) fn step(&mut self, theta: &mut [f64], grad: &[f64], t: i32, o: &TrainOptions) {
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
pub(super) fn project_p(p: &mut DMatrix<f64>, p_min: f64) {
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
