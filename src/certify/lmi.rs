//! Stage 6: the network LMI in exact rationals (certificates/README.md, "Network LMI"):
//! Φ = Σ_i T_iᵀ R_i T_i with T_i = [M_i; E_i], and the matrix A whose positive
//! definiteness is the LMI (−Φ − εI, or −L with the bounded mode's S-procedure matrix L);
//! its LDLᵀ pivots in a fill-reducing order are the certificate's hint.

use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::Zero;

use super::target::Target;
use super::Mode;
use crate::sound::exact::SymSparse;
use crate::sound::storage::QMat;
use std::collections::BTreeMap;

fn q(x: i64) -> BigRational {
    BigRational::from_integer(BigInt::from(x))
}

/// The exact matrix A whose positive definiteness is the network LMI (certificates/README.md),
/// by its non-zero entries: Φ = Σ_i T_iᵀR_iT_i is accumulated from the sparse rows of each
/// T_i, so a network of N nodes costs O(N) entries and work (the bounded mode's
/// S-procedure matrix too: its blocks are by node and by coupling term).
pub fn lmi_matrix(
    t: &Target,
    supplies: &[QMat],
    tau: &[BigRational],
    eps: &BigRational,
) -> Result<SymSparse, String> {
    let (problem, mode) = (t.problem, t.mode);
    let ny = problem.n_outputs();
    let n = problem.nodes.len();
    let mut phi = SymSparse::zeros(ny);
    // Φ = Σ_i T_iᵀ R_i T_i with T_i = [M_i; E_i], each row of T_i as (column, value) pairs.
    for i in 0..n {
        let ti: Vec<Vec<(usize, BigRational)>> = match mode {
            Mode::Exact => super::target::node_sel(problem, i)
                .into_iter()
                .map(|g| vec![(g, q(1))])
                .collect(),
            _ => {
                let m = t.m.as_ref().expect("M in a free-input mode");
                let nu = problem.nodes[i].inputs.len();
                let d = problem.nodes[i].states.len();
                let (ro, yo) = (problem.input_offset(i), problem.output_offset(i));
                let mut ti: Vec<Vec<(usize, BigRational)>> =
                    (0..nu).map(|r| m.rows[ro + r].clone()).collect();
                ti.extend((0..d).map(|r| vec![(yo + r, q(1))]));
                ti
            }
        };
        congruence_add(&mut phi, &supplies[i], &ti);
    }
    if mode != Mode::Bounded {
        let mut a = phi.neg();
        for r in 0..ny {
            a.add(r, r, &-eps);
        }
        return Ok(a);
    }
    // L = [[Φ + εI + Σ_k τ_k γ_k² C_kᵀC_k, XᵀB], [BᵀX, BᵀR¹¹B − T]] with X = R¹¹M + R¹²,
    // by its non-zero entries (R¹¹ and R¹² are block diagonal by node, M is sparse).
    let kt = problem.couplings.len();
    let m = t.m.as_ref().ok_or("bounded target without M")?;
    let mut l = SymSparse::zeros(ny + kt);
    for r in 0..ny {
        for (c, v) in phi.row(r).filter(|(c, _)| *c >= r) {
            l.add(r, c, v);
        }
        l.add(r, r, eps);
    }
    for (k, c) in problem.couplings.iter().enumerate() {
        let tg2 = &tau[k] * &t.bounds[k].gamma * &t.bounds[k].gamma;
        for a in &c.args {
            let col = problem.output_offset(a.output.0) + a.output.1;
            l.add(col, col, &tg2);
        }
    }
    // The terms feeding each input of each node.
    let mut feeding: Vec<Vec<usize>> = vec![Vec::new(); problem.n_inputs()];
    for (k, c) in problem.couplings.iter().enumerate() {
        feeding[problem.input_offset(c.feeds.0) + c.feeds.1].push(k);
    }
    for (i, node) in problem.nodes.iter().enumerate() {
        let (ni, d) = (node.inputs.len(), node.states.len());
        let (ro, yo) = (problem.input_offset(i), problem.output_offset(i));
        let r = &supplies[i];
        for a in 0..ni {
            // Row ro + a of X: Σ_b R¹¹_ab M_(ro+b) + R¹²_a (node i's outputs).
            let mut x: BTreeMap<usize, BigRational> = BTreeMap::new();
            for b in 0..ni {
                if r[a][b].is_zero() {
                    continue;
                }
                for (c, mv) in &m.rows[ro + b] {
                    *x.entry(*c).or_insert_with(BigRational::zero) += &r[a][b] * mv;
                }
            }
            for o in 0..d {
                *x.entry(yo + o).or_insert_with(BigRational::zero) += &r[a][ni + o];
            }
            for &k in &feeding[ro + a] {
                for (c, v) in &x {
                    l.add(*c, ny + k, v);
                }
                // BᵀR¹¹B: terms k, k2 feeding inputs a, b of the same node (k ≤ k2).
                for b in 0..ni {
                    for &k2 in feeding[ro + b].iter().filter(|&&k2| k2 >= k) {
                        l.add(ny + k, ny + k2, &r[a][b]);
                    }
                }
                l.add(ny + k, ny + k, &-&tau[k]);
            }
        }
    }
    Ok(l.neg())
}

/// acc += TᵀRT, T by its sparse rows (R square, of T's row count).
fn congruence_add(acc: &mut SymSparse, r: &QMat, t: &[Vec<(usize, BigRational)>]) {
    // RT, row a: Σ_b R_ab T_b, as a sparse row.
    let rt: Vec<BTreeMap<usize, BigRational>> = (0..t.len())
        .map(|a| {
            let mut row: BTreeMap<usize, BigRational> = BTreeMap::new();
            for (b, tb) in t.iter().enumerate() {
                if r[a][b].is_zero() {
                    continue;
                }
                for (c, v) in tb {
                    *row.entry(*c).or_insert_with(BigRational::zero) += &r[a][b] * v;
                }
            }
            row
        })
        .collect();
    // (TᵀRT)_cd = Σ_a T_ac (RT)_ad, added for c ≤ d (the matrix is symmetric).
    let mut out: BTreeMap<(usize, usize), BigRational> = BTreeMap::new();
    for (ta, rta) in t.iter().zip(&rt) {
        for (c, tv) in ta {
            for (d, v) in rta.range(c..) {
                *out.entry((*c, *d)).or_insert_with(BigRational::zero) += tv * v;
            }
        }
    }
    for ((c, d), v) in out {
        acc.add(c, d, &v);
    }
}
