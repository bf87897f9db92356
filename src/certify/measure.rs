//! Measures of a certificate's region for reports and figures (f64, never part of a claim).

use num_rational::BigRational;
use num_traits::{One, ToPrimitive};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::certificate::Certificate;
use crate::model::problem::Problem;
use crate::sound::exact::parse_rational;
use crate::sound::query::{box_f64, node_box};
use crate::sound::storage::{Storage, StorageF64};

/// The fraction of the problem's whole domain ΠD_i inside a certificate's set
/// Ω_c = {x ∈ ΠX_i : Σ V_i(x_i) ≤ c}, by Monte Carlo in f64 with a fixed seed (for
/// comparing regions; not part of any claim). Uniform samples of the domain cannot see a
/// tiny region: the tools use [`log_domain_share`]; this is its independent check in the tests.
#[cfg(test)]
fn volume_fraction(problem: &Problem, cert: &Certificate, samples: usize) -> Result<f64, String> {
    let scale = parse_rational(&cert.scale).map_err(|e| e.to_string())?;
    let level = parse_rational(&cert.level)
        .map_err(|e| e.to_string())?
        .to_f64()
        .unwrap_or(0.0);
    let one = BigRational::one();
    let storages: Vec<StorageF64> = cert
        .nodes
        .iter()
        .map(|n| n.storage.to_storage().map(|s| s.to_f64()))
        .collect::<Result<_, _>>()?;
    let doms: Vec<Vec<[f64; 2]>> = (0..problem.nodes.len())
        .map(|i| box_f64(&node_box(problem, i, &one)))
        .collect();
    let boxes: Vec<Vec<[f64; 2]>> = (0..problem.nodes.len())
        .map(|i| box_f64(&node_box(problem, i, &scale)))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(0x766f_6c75_6d65);
    let mut inside = 0usize;
    for _ in 0..samples {
        let mut v = 0.0;
        let mut in_box = true;
        for i in 0..problem.nodes.len() {
            let x: Vec<f64> = doms[i]
                .iter()
                .map(|[l, h]| rng.gen_range(*l..=*h))
                .collect();
            in_box &= x
                .iter()
                .zip(&boxes[i])
                .all(|(xv, [l, h])| l <= xv && xv <= h);
            v += storages[i].eval(&x);
        }
        if in_box && v <= level {
            inside += 1;
        }
    }
    Ok(inside as f64 / samples.max(1) as f64)
}

/// ln(vol(Ω_c)/vol(ΠD_i)) of a certificate, from [`log_volume`] (so that tiny regions are
/// measured too, unlike uniform samples of the domain), as a logarithm: the share of a
/// 2000-dimensional region is far below f64's range.
pub fn log_domain_share(problem: &Problem, cert: &Certificate) -> Result<f64, String> {
    let storage = cert
        .nodes
        .iter()
        .map(|n| n.storage.to_storage())
        .collect::<Result<Vec<_>, _>>()?;
    let scale = parse_rational(&cert.scale).map_err(|e| e.to_string())?;
    let level = parse_rational(&cert.level)
        .map_err(|e| e.to_string())?
        .to_f64()
        .unwrap_or(0.0);
    let one = BigRational::one();
    let log_dom: f64 = (0..problem.nodes.len())
        .flat_map(|i| box_f64(&node_box(problem, i, &one)))
        .map(|[l, h]| (h - l).ln())
        .sum();
    Ok(log_volume(problem, &storage, &scale, level) - log_dom)
}

/// The natural logarithm of the volume of Ω_c = {x ∈ ΠX_i : Σ_i V_i(x_i) ≤ c}, X_i = s·D_i:
/// by Monte Carlo (20 000 points, fixed seed) in the ellipsoid E = {Σ_i x_iᵀP_ix_i ≤ c} ⊇ Ω_c
/// (V_i ≥ x_iᵀP_ix_i), whose volume is known: log vol(E) + log(share of E's points in Ω_c).
/// −∞ if no point is inside. For comparing regions, not a claim.
pub fn log_volume(problem: &Problem, storage: &[Storage], scale: &BigRational, c: f64) -> f64 {
    use crate::sound::storage::qmat_f64;
    let n = problem.n_states();
    if c <= 0.0 || n == 0 {
        return f64::NEG_INFINITY;
    }
    // P = blkdiag(P_i); E = {xᵀPx ≤ c} = {L⁻ᵀ u : |u| ≤ √c} with P = LLᵀ. P is block
    // diagonal, so is L: one Cholesky factor per node (the dense factor's blocks, exactly:
    // the zeros off the blocks add nothing), and x_i = L_i⁻ᵀ u_i node by node. Dense, this
    // was O(n²) per point and O(n³) once (n = 2000: minutes).
    if storage.len() != problem.nodes.len() {
        return f64::NEG_INFINITY;
    }
    let mut lts = Vec::with_capacity(storage.len());
    let mut log_det_l = 0.0;
    for (st, node) in storage.iter().zip(&problem.nodes) {
        let pi = qmat_f64(st.p());
        if pi.nrows() != node.states.len() {
            return f64::NEG_INFINITY;
        }
        let Some(chol) = pi.cholesky() else {
            return f64::NEG_INFINITY;
        };
        for v in chol.l().diagonal().iter() {
            log_det_l += v.ln();
        }
        lts.push(chol.l().transpose());
    }
    // log vol of the unit n-ball: (n/2) log π − log Γ(n/2 + 1).
    let log_ball = 0.5 * n as f64 * std::f64::consts::PI.ln() - ln_gamma(0.5 * n as f64 + 1.0);
    let log_e = log_ball + 0.5 * n as f64 * c.ln() - log_det_l;
    let vf: Vec<StorageF64> = storage.iter().map(Storage::to_f64).collect();
    let boxes: Vec<[f64; 2]> = (0..problem.nodes.len())
        .flat_map(|i| box_f64(&node_box(problem, i, scale)))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(0x6c6f_6776_6f6c);
    let total = 20_000;
    let mut inside = 0usize;
    let mut g = vec![0.0; n];
    let mut x = vec![0.0; n];
    for _ in 0..total {
        // Uniform in the unit ball: a Gaussian direction and radius U^(1/n).
        for gj in g.iter_mut() {
            let (u1, u2): (f64, f64) = (rng.gen_range(1e-12..1.0), rng.gen_range(0.0..1.0));
            *gj = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
        }
        let norm = g.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-300);
        let r: f64 = rng.gen_range(0.0f64..1.0).powf(1.0 / n as f64) * c.sqrt();
        let mut off = 0;
        for lt in &lts {
            let d = lt.nrows();
            let u =
                nalgebra::DVector::from_iterator(d, g[off..off + d].iter().map(|v| v / norm * r));
            let Some(xi) = lt.solve_upper_triangular(&u) else {
                return f64::NEG_INFINITY;
            };
            x[off..off + d].copy_from_slice(xi.as_slice());
            off += d;
        }
        if x.iter().zip(&boxes).any(|(v, [l, h])| v < l || v > h) {
            continue;
        }
        let mut v = 0.0;
        let mut off = 0;
        for (i, node) in problem.nodes.iter().enumerate() {
            let d = node.states.len();
            v += vf[i].eval(&x[off..off + d]);
            off += d;
        }
        if v <= c {
            inside += 1;
        }
    }
    if inside == 0 {
        return f64::NEG_INFINITY;
    }
    log_e + (inside as f64 / total as f64).ln()
}

/// ln Γ(x) for x > 0 (Lanczos, g = 7; relative error below 1e-13).
pub(crate) fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (k, c) in C.iter().enumerate().skip(1) {
        a += c / (x + k as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Seed of [`share_of_box`]'s points when the caller starts a fresh generator.
pub const BOX_SHARE_SEED: u64 = 0x636e_6c6d;

/// The share of 20 000 uniform points of `dbox` (drawn from `rng`) where `v ≤ c`: the
/// Monte Carlo vol(Ω_c)/vol(D) of a central neural certificate (a measurement, not a claim).
pub fn share_of_box(v: &StorageF64, dbox: &[[f64; 2]], c: f64, rng: &mut ChaCha8Rng) -> f64 {
    let total = 20_000;
    let inside = (0..total)
        .filter(|_| {
            let x: Vec<f64> = dbox.iter().map(|[l, h]| rng.gen_range(*l..*h)).collect();
            v.eval(&x) <= c
        })
        .count();
    inside as f64 / total as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn volume_of_a_box_filling_level_is_the_box_share() {
        // With c huge, Ω_c is the whole box X = s·D: the fraction is s^n.
        let p = Problem::from_str(&crate::model::cases::builtin("mg3").unwrap(), "mg3").unwrap();
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/certificates/mg3/quadratic-linearized.cert.json"
        ))
        .unwrap();
        let mut cert: Certificate = serde_json::from_str(&text).unwrap();
        cert.scale = "1/2".into();
        cert.level = "1000000000".into();
        let v = volume_fraction(&p, &cert, 20_000).unwrap();
        assert!((v - 0.125).abs() < 0.01, "{v}");
        cert.level = "0".into();
        assert_eq!(volume_fraction(&p, &cert, 1000).unwrap(), 0.0);
    }

    #[test]
    fn domain_share_agrees_with_uniform_sampling_of_the_domain() {
        // Two independent Monte Carlo estimates of one committed region's share of D: in
        // an ellipsoid containing Ω_c (log_domain_share) and uniform in D (volume_fraction).
        let p = Problem::from_str(&crate::model::cases::builtin("mg3").unwrap(), "mg3").unwrap();
        for name in ["quadratic", "dnl", "quadratic-bounded"] {
            let text = std::fs::read_to_string(format!(
                "{}/certificates/mg3/{name}.cert.json",
                env!("CARGO_MANIFEST_DIR")
            ))
            .unwrap();
            let cert: Certificate = serde_json::from_str(&text).unwrap();
            let a = log_domain_share(&p, &cert).unwrap().exp();
            let b = volume_fraction(&p, &cert, 40_000).unwrap();
            // 40 000 uniform samples: σ ≤ 0.0025; log_domain_share's own error is relative.
            assert!((a - b).abs() < 0.015 + 0.05 * b, "{name}: {a} against {b}");
            assert!(a > 0.0, "{name}");
        }
    }
}
