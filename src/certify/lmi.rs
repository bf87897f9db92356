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

fn zeros(r: usize, c: usize) -> QMat {
    vec![vec![BigRational::zero(); c]; r]
}

/// The exact matrix A whose positive definiteness is the network LMI (certificates/README.md),
/// by its non-zero entries: Φ = Σ_i T_iᵀR_iT_i is accumulated from the sparse rows of each
/// T_i, so a network of N nodes costs O(N) entries and work (the bounded mode's
/// S-procedure matrix is assembled densely, for the small networks that mode is for).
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
    let phi = phi.to_dense();
    let (nu, kt) = (problem.n_inputs(), problem.couplings.len());
    let m = t.m.as_ref().ok_or("bounded target without M")?;
    let mut r11 = zeros(nu, nu);
    let mut r12 = zeros(nu, ny);
    for (i, node) in problem.nodes.iter().enumerate() {
        let (ni, d) = (node.inputs.len(), node.states.len());
        let (ro, yo) = (problem.input_offset(i), problem.output_offset(i));
        for a in 0..ni {
            for b in 0..ni {
                r11[ro + a][ro + b] = supplies[i][a][b].clone();
            }
            for b in 0..d {
                r12[ro + a][yo + b] = supplies[i][a][ni + b].clone();
            }
        }
    }
    let dim = ny + kt;
    let mut l = zeros(dim, dim);
    for r in 0..ny {
        for c in 0..ny {
            l[r][c] = phi[r][c].clone();
        }
        l[r][r] += eps;
    }
    let inp: Vec<usize> = problem
        .couplings
        .iter()
        .map(|c| problem.input_offset(c.feeds.0) + c.feeds.1)
        .collect();
    for (k, c) in problem.couplings.iter().enumerate() {
        let g2 = &t.bounds[k].gamma * &t.bounds[k].gamma;
        for a in &c.args {
            let col = problem.output_offset(a.output.0) + a.output.1;
            l[col][col] += &tau[k] * &g2;
        }
    }
    // X = R¹¹M + R¹² (nu × ny); top-right = Xᵀ B: entry (r, k) = X[inp_k][r].
    let mut x = r12.clone();
    for a in 0..nu {
        for b in 0..nu {
            if r11[a][b].is_zero() {
                continue;
            }
            for (c, mv) in &m.rows[b] {
                x[a][*c] += &r11[a][b] * mv;
            }
        }
    }
    for k in 0..kt {
        for r in 0..ny {
            l[r][ny + k] = x[inp[k]][r].clone();
            l[ny + k][r] = x[inp[k]][r].clone();
        }
        for k2 in 0..kt {
            l[ny + k][ny + k2] = r11[inp[k]][inp[k2]].clone();
        }
        l[ny + k][ny + k] -= &tau[k];
    }
    let l: QMat = l
        .iter()
        .map(|row| row.iter().map(|v| -v.clone()).collect())
        .collect();
    SymSparse::from_dense(&l).map_err(|e| format!("the bounded-mode LMI matrix: {e:?}"))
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
