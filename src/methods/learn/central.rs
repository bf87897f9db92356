//! Training one neural Lyapunov function of the whole network: the paper's centralised
//! baselines CNL and CNCL (§IV). Untrusted like the rest of this module: the prover and the
//! checker decide what it is worth.
//!
//! The target is the set Ω = {x ∈ D : V(x) ≤ ℓ} (ℓ = `level`, the producer normalises V so
//! that ℓ = 1 is the face bound of the warm start) and three sampled requirements, each a
//! hinge averaged over its samples:
//!
//! - decrease on the target set: ∇V(x)·F(x; K) + (ε + μ)|x|² ≤ 0 at every sample x of D
//!   with V(x) ≤ ℓ(1 + δ) (the mask is evaluated at the current parameters and carries no
//!   gradient; points outside the target set are the region's business, not the
//!   decrease's), divided by |x|², so that every sample counts alike whatever its radius;
//! - containment: V ≥ ℓ(1 + m_f) at samples of the faces of D (the prover's (Z3') trees);
//! - region: V ≤ ℓ(1 − m_in) at every sample of D, weighted by `inside_weight` — the
//!   pressure that makes Ω grow towards D; it loses wherever decrease or containment say
//!   otherwise.
//!
//! With v = Kx (CNCL), F(x; K) = f0 + B_v K x and ∂ℓ/∂K = (B_vᵀ∇V) xᵀ as in the per-node
//! trainer. Full batch Adam, single-threaded, fixed order: bit-identical outputs.

use super::train::{project_p, Adam};
use super::*;

/// One sample of the whole network: x, F(x; v = 0) and B_v = ∂F/∂v at x.
#[derive(Clone, Debug, PartialEq)]
pub struct CentralSample {
    /// x.
    pub x: Vec<f64>,
    /// F(x; 0).
    pub f0: Vec<f64>,
    /// ∂F/∂v at x (n × n_v).
    pub bv: DMatrix<f64>,
}

/// Options of [`train_central`].
#[derive(Clone, Debug, PartialEq)]
pub struct CentralTrainOptions {
    /// Adam, epochs, μ, P's projection, whether P and K are trained.
    pub adam: TrainOptions,
    /// ε asked of the decrease (the certificate's ε).
    pub epsilon: f64,
    /// The target level ℓ.
    pub level: f64,
    /// δ: the decrease is asked where V ≤ ℓ(1 + δ).
    pub mask_margin: f64,
    /// m_f: V ≥ ℓ(1 + m_f) on the faces.
    pub face_margin: f64,
    /// m_in: V ≤ ℓ(1 − m_in) inside (the region term).
    pub inside_margin: f64,
    /// Weight of the containment term.
    pub face_weight: f64,
    /// Weight of the region term.
    pub inside_weight: f64,
}

impl Default for CentralTrainOptions {
    fn default() -> Self {
        CentralTrainOptions {
            adam: TrainOptions {
                epochs: 3000,
                train_p: true,
                ..TrainOptions::default()
            },
            epsilon: 0.0,
            level: 1.0,
            mask_margin: 0.1,
            face_margin: 0.05,
            inside_margin: 0.05,
            face_weight: 1.0,
            inside_weight: 0.05,
        }
    }
}

/// The outcome of [`train_central`].
#[derive(Clone, Debug, PartialEq)]
pub struct CentralTrainResult {
    /// The parameters with the lowest loss seen.
    pub storage: NeuralStorage,
    /// Its loss.
    pub loss: f64,
    /// Epochs run.
    pub epochs: usize,
    /// Samples of the target set where the decrease hinge is positive.
    pub decrease_violations: usize,
    /// Face samples where the containment hinge is positive.
    pub face_violations: usize,
    /// Share of the D samples with V ≤ ℓ.
    pub inside: f64,
}

struct Scratch {
    w: Work,
    f: Vec<f64>,
    zero: Vec<f64>,
}

/// The loss and (if `g` is given) its gradient; returns (loss, decrease violations, face
/// violations, share inside).
fn central_loss(
    dec: &[CentralSample],
    faces: &[Vec<f64>],
    v: &NeuralStorage,
    k: Option<&DMatrix<f64>>,
    o: &CentralTrainOptions,
    mut g: Option<&mut ParamGrad>,
    s: &mut Scratch,
) -> (f64, usize, usize, f64) {
    let d = v.dim();
    let (mut loss, mut nd, mut nf, mut inside) = (0.0, 0usize, 0usize, 0usize);
    let wd = 1.0 / dec.len().max(1) as f64;
    let wf = o.face_weight / (faces.len().max(1) as f64 * o.level);
    let wi = o.inside_weight * wd / o.level;
    for sm in dec {
        s.f.copy_from_slice(&sm.f0);
        if let Some(k) = k {
            for l in 0..k.nrows() {
                let kx: f64 = (0..d).map(|j| k[(l, j)] * sm.x[j]).sum();
                for (j, fj) in s.f.iter_mut().enumerate() {
                    *fj += sm.bv[(j, l)] * kx;
                }
            }
        }
        let lie = v.forward(&sm.x, &s.f, &mut s.w);
        let val = v.value_from(&sm.x, &s.w);
        let r2 = sm.x.iter().map(|a| a * a).sum::<f64>().max(1e-300);
        if val <= o.level {
            inside += 1;
        }
        if val <= o.level * (1.0 + o.mask_margin) {
            let h = lie / r2 + o.epsilon + o.adam.mu;
            if h > 0.0 {
                loss += wd * h;
                nd += 1;
                if let Some(g) = g.as_deref_mut() {
                    v.backward(&sm.x, &s.f, &s.w, wd / r2, g);
                    if k.is_some() {
                        for l in 0..g.k.nrows() {
                            let c: f64 = (0..d).map(|j| sm.bv[(j, l)] * s.w.gradv[j]).sum();
                            for (j, xj) in sm.x.iter().enumerate() {
                                g.k[(l, j)] += wd / r2 * c * xj;
                            }
                        }
                    }
                }
            }
        }
        let hi = val - o.level * (1.0 - o.inside_margin);
        if hi > 0.0 {
            loss += wi * hi;
            if let Some(g) = g.as_deref_mut() {
                v.value_backward(&sm.x, &s.w, wi, g);
            }
        }
    }
    for x in faces {
        v.forward(x, &s.zero, &mut s.w);
        let h = o.level * (1.0 + o.face_margin) - v.value_from(x, &s.w);
        if h > 0.0 {
            loss += wf * h;
            nf += 1;
            if let Some(g) = g.as_deref_mut() {
                v.value_backward(x, &s.w, -wf, g);
            }
        }
    }
    (loss, nd, nf, inside as f64 * wd)
}

/// Train V (and K, when `gain` is given and `opts.adam.train_gain`) against the loss of the
/// module docs, from `init`, with full-batch Adam; the parameters with the lowest loss seen
/// are returned (and written to `gain`).
///
/// # Panics
/// On inconsistent shapes.
pub fn train_central(
    dec: &[CentralSample],
    faces: &[Vec<f64>],
    init: &NeuralStorage,
    gain: Option<&mut DMatrix<f64>>,
    opts: &CentralTrainOptions,
) -> CentralTrainResult {
    let d = init.dim();
    assert!(dec.iter().all(|s| s.x.len() == d && s.f0.len() == d));
    assert!(faces.iter().all(|x| x.len() == d));
    let mut v = init.clone();
    let mut k = gain.as_ref().map(|k| (*k).clone());
    let train_k = k.is_some() && opts.adam.train_gain;
    let mut s = Scratch {
        w: Work::new(d, v.hidden(), v.outputs()),
        f: vec![0.0; d],
        zero: vec![0.0; d],
    };
    let mut g = ParamGrad::zeros(&v, k.as_ref().map_or(0, |k| k.nrows()));
    let mut adam = [
        Adam::new(v.w1.len()),
        Adam::new(v.w2.len()),
        Adam::new(v.p.len()),
        Adam::new(g.k.len()),
    ];
    let mut best: Option<(f64, NeuralStorage, Option<DMatrix<f64>>)> = None;
    let mut epochs = 0;
    for t in 1..=opts.adam.epochs as i32 {
        g.clear();
        let (loss, ..) = central_loss(dec, faces, &v, k.as_ref(), opts, Some(&mut g), &mut s);
        if best.as_ref().is_none_or(|b| loss < b.0) {
            best = Some((loss, v.clone(), k.clone()));
        }
        if loss == 0.0 {
            break;
        }
        epochs += 1;
        adam[0].step(v.w1.as_mut_slice(), g.w1.as_slice(), t, &opts.adam);
        adam[1].step(v.w2.as_mut_slice(), g.w2.as_slice(), t, &opts.adam);
        if opts.adam.train_p {
            let gp = sym(&g.p);
            adam[2].step(v.p.as_mut_slice(), gp.as_slice(), t, &opts.adam);
            v.p = sym(&v.p);
            project_p(&mut v.p, opts.adam.p_min);
        }
        if train_k {
            if let Some(km) = k.as_mut() {
                adam[3].step(km.as_mut_slice(), g.k.as_slice(), t, &opts.adam);
            }
        }
    }
    let (loss, ..) = central_loss(dec, faces, &v, k.as_ref(), opts, None, &mut s);
    if best.as_ref().is_none_or(|b| loss < b.0) {
        best = Some((loss, v.clone(), k.clone()));
    }
    let (loss, storage, kbest) = best.unwrap_or((loss, v, k));
    let (_, nd, nf, inside) =
        central_loss(dec, faces, &storage, kbest.as_ref(), opts, None, &mut s);
    if let (Some(out), Some(kb)) = (gain, kbest) {
        *out = kb;
    }
    CentralTrainResult {
        storage,
        loss,
        epochs,
        decrease_violations: nd,
        face_violations: nf,
        inside,
    }
}
