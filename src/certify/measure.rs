//! Measures of a certificate's region for reports and figures (f64, never part of a claim).

use num_rational::BigRational;
use num_traits::{One, ToPrimitive};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::certificate::Certificate;
use crate::model::problem::Problem;
use crate::sound::exact::parse_rational;
use crate::sound::query::{box_f64, node_box};
use crate::sound::storage::StorageF64;

/// The fraction of the problem's whole domain ΠD_i inside a certificate's set
/// Ω_c = {x ∈ ΠX_i : Σ V_i(x_i) ≤ c}, by Monte Carlo in f64 with a fixed seed (for
/// comparing regions; not part of any claim).
pub fn volume_fraction(
    problem: &Problem,
    cert: &Certificate,
    samples: usize,
) -> Result<f64, String> {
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
}
