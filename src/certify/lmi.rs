//! Stage 6: the network LMI in exact rationals (certificates/README.md, "Network LMI"):
//! Φ = Σ_i T_iᵀ R_i T_i with T_i = [M_i; E_i], and the matrix A whose positive
//! definiteness is the LMI (−Φ − εI, or −L with the bounded mode's S-procedure matrix L);
//! its LDLᵀ pivots in a fill-reducing order are the certificate's hint.

use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::Zero;

use super::target::Target;
use super::Mode;
use crate::sound::storage::QMat;

fn q(x: i64) -> BigRational {
    BigRational::from_integer(BigInt::from(x))
}

fn zeros(r: usize, c: usize) -> QMat {
    vec![vec![BigRational::zero(); c]; r]
}

/// The exact matrix A whose positive definiteness is the network LMI (certificates/README.md).
pub fn lmi_matrix(
    t: &Target,
    supplies: &[QMat],
    tau: &[BigRational],
    eps: &BigRational,
) -> Result<QMat, String> {
    let (problem, mode) = (t.problem, t.mode);
    let ny = problem.n_outputs();
    let n = problem.nodes.len();
    let mut phi = zeros(ny, ny);
    // Φ = Σ_i T_iᵀ R_i T_i with T_i = [M_i; E_i].
    let maps: Vec<QMat> = (0..n)
        .map(|i| match mode {
            Mode::Exact => {
                let sel = super::target::node_sel(problem, i);
                let mut ti = zeros(sel.len(), ny);
                for (a, &g) in sel.iter().enumerate() {
                    ti[a][g] = q(1);
                }
                ti
            }
            _ => {
                let m = t.m.as_ref().expect("M in a free-input mode");
                let nu = problem.nodes[i].inputs.len();
                let d = problem.nodes[i].states.len();
                let (ro, yo) = (problem.input_offset(i), problem.output_offset(i));
                let mut ti = zeros(nu + d, ny);
                for r in 0..nu {
                    ti[r].clone_from(&m[ro + r]);
                }
                for r in 0..d {
                    ti[nu + r][yo + r] = q(1);
                }
                ti
            }
        })
        .collect();
    for i in 0..n {
        congruence_add(&mut phi, &supplies[i], &maps[i]);
    }
    if mode != Mode::Bounded {
        let mut a = zeros(ny, ny);
        for r in 0..ny {
            for c in 0..ny {
                a[r][c] = -phi[r][c].clone();
            }
            a[r][r] -= eps;
        }
        return Ok(a);
    }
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
            for c in 0..ny {
                if !m[b][c].is_zero() {
                    x[a][c] += &r11[a][b] * &m[b][c];
                }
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
    Ok(l.iter()
        .map(|row| row.iter().map(|v| -v.clone()).collect())
        .collect())
}

fn congruence_add(acc: &mut QMat, r: &QMat, t: &QMat) {
    // acc += Tᵀ R T.
    let (rows, cols) = (t.len(), acc.len());
    let mut rt = zeros(rows, cols);
    for a in 0..rows {
        for b in 0..rows {
            if r[a][b].is_zero() {
                continue;
            }
            for c in 0..cols {
                if !t[b][c].is_zero() {
                    rt[a][c] += &r[a][b] * &t[b][c];
                }
            }
        }
    }
    for a in 0..rows {
        for c in 0..cols {
            if t[a][c].is_zero() {
                continue;
            }
            for d in 0..cols {
                if !rt[a][d].is_zero() {
                    acc[c][d] += &t[a][c] * &rt[a][d];
                }
            }
        }
    }
}
