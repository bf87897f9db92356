//! Exact linear algebra over ℚ: shape and symmetry checks, and LDLᵀ pivots in a given order.
//!
//! The pivots are computed by fraction-free (Bareiss) elimination on the integer matrix
//! L·A' (L the lcm of the denominators, A' = A[order, order]): after step k the pivot
//! entry is the leading principal minor Δ_{k+1}(L·A'), and the LDLᵀ pivot of A' is
//! D_k = Δ_{k+1}/Δ_k = Δ_{k+1}(LA')/(Δ_k(LA')·L) — the same numbers rational LDLᵀ
//! without pivoting produces, obtained with exact integer divisions only. Entries that
//! stay zero (no fill) are skipped, so a tree-structured matrix costs O(n · nnz). The
//! rounded elimination works on the sparse matrix itself (columns as maps, fill inserted
//! where it arises), so a tree in a fill-free order costs O(nnz).

use crate::cert::Mat;
use crate::fail_if;
use crate::num::{qeq, Work, Q};
use num_bigint::BigInt;
use num_integer::Integer;
use num_traits::{One, Signed, Zero};
use std::collections::BTreeMap;

/// A sparse symmetric matrix: row i maps j to A_ij (an absent entry is 0), both triangles.
pub type Sparse = Vec<BTreeMap<usize, Q>>;

/// The nonzero entries of the rows `m`.
pub fn sparse(m: &[Vec<Q>]) -> Sparse {
    m.iter().map(|r| r.iter().enumerate().filter(|(_, v)| !v.is_zero()).map(|(j, v)| (j, v.clone())).collect()).collect()
}

/// Checks that `m` is `rows × cols`.
pub fn check_shape(m: &Mat, rows: usize, cols: usize, what: &str) -> Result<(), String> {
    check_dims(&m.iter().map(Vec::len).collect::<Vec<_>>(), rows, cols, what)
}

/// Checks that rows of these lengths make a `rows × cols` matrix.
pub fn check_dims(lens: &[usize], rows: usize, cols: usize, what: &str) -> Result<(), String> {
    fail_if(lens.len() != rows, || format!("{what}: expected {rows} rows, got {}", lens.len()))?;
    match lens.iter().position(|&l| l != cols) {
        Some(i) => Err(format!("{what}: expected {cols} columns, row {i} has {}", lens[i])),
        None => Ok(()),
    }
}

/// Checks that `m` is n × n and exactly symmetric.
pub fn check_symmetric(m: &Mat, n: usize, what: &str) -> Result<(), String> {
    check_shape(m, n, n, what)?;
    #[allow(clippy::needless_range_loop)]
    for i in 0..n {
        for j in 0..i {
            if !qeq(&m[i][j], &m[j][i]) {
                return Err(format!("{what}: not symmetric: entry [{i}][{j}] = {} but [{j}][{i}] = {}", m[i][j], m[j][i]));
            }
        }
    }
    Ok(())
}

/// Largest size, in bits, of the integer matrix B = L·A' of an exact LDLᵀ: of L, and of
/// its Hadamard bound H = Σ_i ⌈log2 ‖B_i‖₂⌉ (rows B_i, each counted as at least 1). Every
/// number the elimination forms is a minor of B or a product of two, so it has at most 2H + 1
/// bits, and B never holds more than n²/2 numbers of H bits.
pub const MAX_LDLT_BITS: u64 = 32_768;

/// Largest work of one exact LDLᵀ, in units of one limb-by-limb product: a product or exact
/// division of integers of a and b 64-bit limbs costs (a + 2)(b + 2) units, a gcd (for L) 16
/// times that; an update of an entry in the rounded elimination 128 more (finding it in the
/// sparse matrix, often a cache miss). A unit takes ~1–3 ns (release build), so one LDLᵀ takes
/// at most a few seconds.
pub const MAX_LDLT_WORK: u64 = 1 << 30;
const UPDATE: u64 = 128;

/// Largest dimension of an exact LDLᵀ, whose integer matrix is dense (n²/2 numbers of up to
/// 2·[`MAX_LDLT_BITS`] + 1 bits); the rounded elimination is sparse and has no such limit.
pub const MAX_EXACT_DIM: usize = 256;

/// Largest memory of the rounded elimination's entries, in bits, each entry counted as 1024
/// bits (its share of the maps) plus its own size: 2³⁰ bits, 128 MB, whatever the fill.
pub const MAX_HELD_BITS: u64 = 1 << 30;

fn too_big(what: &str, b: u64) -> String {
    format!("cannot be decided: its exact LDLT needs {what} of {b} bits, beyond the limit of {MAX_LDLT_BITS} bits")
}

/// LDLᵀ of A[order, order] (A symmetric, `order` a permutation of valid indices), without
/// pivoting: calls `each(k, D_k)` as soon as pivot k is known and stops at its first error
/// or after the first pivot ≤ 0. D_k is passed unreduced (a positive denominator).
pub fn ldlt(a: &Sparse, order: &[usize], each: &mut dyn FnMut(usize, &Q) -> Result<(), String>) -> Result<(), String> {
    let (n, zero) = (order.len(), Q::zero());
    fail_if(n > MAX_EXACT_DIM, || format!("cannot be decided: its exact LDLT has dimension {n}, beyond the limit of {MAX_EXACT_DIM}"))?;
    let at = |i: usize, j: usize| a[order[i]].get(&order[j]).unwrap_or(&zero);
    let w = Work::new(MAX_LDLT_WORK);
    let charge = |units| w.charge(units).map_err(|e| format!("cannot be decided: {e}"));
    let cost = |a: &BigInt, b: &BigInt| (a.bits() / 64 + 2) * (b.bits() / 64 + 2);
    let mut l = BigInt::one();
    for i in 0..n {
        for j in 0..=i {
            let d = at(i, j).denom();
            if !d.is_one() {
                charge(16 * cost(&l, d))?;
                l = l.lcm(d);
                fail_if(l.bits() > MAX_LDLT_BITS, || too_big("a common denominator", l.bits()))?;
            }
        }
    }
    // Lower triangle of the integer matrix L·A', then its Hadamard bound.
    charge(n as u64 * n as u64 * cost(&l, &l))?;
    let mut b: Vec<Vec<BigInt>> = (0..n).map(|i| (0..=i).map(|j| at(i, j).numer() * (&l / at(i, j).denom())).collect()).collect();
    let mut row = vec![0u64; n];
    for i in 0..n {
        for j in 0..=i {
            let e = b[i][j].bits();
            row[i] = row[i].max(e);
            row[j] = row[j].max(e);
        }
    }
    let half_log_n = u64::from(usize::BITS - n.leading_zeros()) / 2 + 1;
    let h: u64 = row.iter().map(|r| r + half_log_n).sum();
    fail_if(h > MAX_LDLT_BITS, || too_big("a Hadamard bound", h))?;
    let mut prev = BigInt::one();
    for k in 0..n {
        let p = b[k][k].clone();
        each(k, &Q::new_raw(p.clone(), &prev * &l))?;
        if !p.is_positive() {
            return Ok(());
        }
        let col: Vec<BigInt> = (k + 1..n).map(|i| b[i][k].clone()).collect();
        for i in k + 1..n {
            let bik = &col[i - k - 1];
            for j in k + 1..=i {
                let bjk = &col[j - k - 1];
                let e = &mut b[i][j];
                let fill = !(bik.is_zero() || bjk.is_zero());
                let units = match (fill, e.is_zero()) {
                    (false, true) => 1,
                    _ => cost(e, &p) + cost(e, &prev) + cost(&p, &prev) + if fill { cost(bik, bjk) } else { 0 },
                };
                charge(units)?;
                if !fill {
                    if !e.is_zero() {
                        *e = (&*e * &p) / &prev;
                    }
                } else {
                    *e = (&*e * &p - bik * bjk) / &prev;
                }
            }
        }
        prev = p;
    }
    Ok(())
}

/// Largest `lmi.frac_bits`.
pub const MAX_FRAC_BITS: u64 = 1024;

/// Rounded LDLᵀ of A[order, order] on the grid 2^-B, B = `bits` (`lmi.frac_bits`;
/// certificates/README.md, "Rounded elimination"): N = ⌊2^B A'⌋ with each diagonal entry
/// lowered by its row's number of nonzero off-diagonal entries of A'; at step k, with
/// p = N_kk > 0 and R the rows i > k with N_ik ≠ 0, N_ij −= ⌈N_ik N_jk / p⌉ for i, j ∈ R, and
/// N_ii −= |R| − 1. Each rounding lowers the matrix by a diagonally dominant (so positive
/// semidefinite) one, so pivots p/2^B all > 0 prove A ≻ 0. Calls `each(k, p/2^B)` like
/// [`ldlt`]; integer arithmetic only, on the sparse lower triangle (a map per column, fill
/// inserted where it arises), so step k touches only the rows R.
pub fn rounded_ldlt(a: &Sparse, order: &[usize], bits: u64, each: &mut dyn FnMut(usize, &Q) -> Result<(), String>) -> Result<(), String> {
    let n = order.len();
    let w = Work::new(MAX_LDLT_WORK);
    let charge = |units| w.charge(units).map_err(|e| format!("cannot be decided: {e}"));
    let cost = |a: &BigInt, b: &BigInt| (a.bits() / 64 + 2) * (b.bits() / 64 + 2);
    let grid = BigInt::one() << bits;
    let mut pos = vec![0; n];
    for (k, &o) in order.iter().enumerate() {
        pos[o] = k;
    }
    // col[j]: the entries n_ij, i ≥ j, of column j (the diagonal too); c[i] and held as above.
    let (mut col, mut c, mut held): (Vec<BTreeMap<usize, BigInt>>, _, _) = (vec![BTreeMap::new(); n], vec![0u64; n], 0);
    for (i, row) in order.iter().map(|&o| &a[o]).enumerate() {
        for (j, q) in row.iter().map(|(o, q)| (pos[*o], q)).filter(|&(j, _)| j <= i) {
            charge(cost(q.numer(), &grid) + cost(q.numer(), q.denom()))?;
            let v = (q.numer() << bits).div_floor(q.denom());
            held += 1024 + v.bits();
            let nz = u64::from(j < i && !q.is_zero());
            (c[i], c[j]) = (c[i] + nz, c[j] + nz);
            col[j].insert(i, v);
        }
    }
    for (j, cj) in c.into_iter().enumerate() {
        *col[j].entry(j).or_default() -= cj;
    }
    for k in 0..n {
        let p = col[k].remove(&k).unwrap_or_default();
        each(k, &Q::new_raw(p.clone(), grid.clone()))?;
        if !p.is_positive() {
            return Ok(());
        }
        let rows: Vec<(usize, BigInt)> = std::mem::take(&mut col[k]).into_iter().filter(|(_, v)| !v.is_zero()).collect();
        for (x, (i, bik)) in rows.iter().enumerate() {
            for (j, bjk) in &rows[..=x] {
                let t = bik * bjk;
                charge(cost(bik, bjk) + cost(&t, &p) + UPDATE)?;
                let e = col[*j].entry(*i).or_default();
                let old = e.bits();
                *e += (-t).div_floor(&p);
                if i == j {
                    *e -= rows.len() - 1;
                }
                held += e.bits().saturating_sub(old) + if old == 0 { 1024 } else { 0 };
                fail_if(e.bits() > MAX_LDLT_BITS, || too_big("an entry", e.bits()))?;
                if held > MAX_HELD_BITS {
                    return Err(format!("cannot be decided: its rounded elimination holds more than {MAX_HELD_BITS} bits of entries (fill), beyond the limit"));
                }
            }
        }
    }
    Ok(())
}

/// A ≻ 0 (every LDLᵀ pivot in natural order > 0), else `is not positive definite TAG: LDLT
/// pivot k = D_k <= 0` or the size-limit error of [`ldlt`].
pub fn positive_definite(a: &Mat, tag: &str) -> Result<(), String> {
    let order: Vec<usize> = (0..a.len()).collect();
    ldlt(&sparse(a), &order, &mut |k, d| match d.is_positive() {
        true => Ok(()),
        false => Err(format!("is not positive definite {tag}: LDLT pivot {k} = {} <= 0", Q::new(d.numer().clone(), d.denom().clone()))),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn ldlt_pivots(a: &Mat, order: &[usize]) -> Vec<Q> {
        let mut v = Vec::new();
        ldlt(&sparse(a), order, &mut |_, d| {
            v.push(Q::new(d.numer().clone(), d.denom().clone()));
            Ok(())
        })
        .unwrap();
        v
    }

    /// det by rational Gaussian elimination with row swaps — an independent oracle.
    fn det(m: &[Vec<Q>]) -> Q {
        let mut a = m.to_vec();
        let n = a.len();
        let mut d = Q::one();
        for k in 0..n {
            let Some(p) = (k..n).find(|&i| !a[i][k].is_zero()) else {
                return Q::zero();
            };
            if p != k {
                a.swap(p, k);
                d = -d;
            }
            d *= &a[k][k];
            let pivot_row = a[k].clone();
            for row in a.iter_mut().skip(k + 1) {
                let f = &row[k] / &pivot_row[k];
                for (x, y) in row.iter_mut().zip(&pivot_row).skip(k) {
                    *x -= &f * y;
                }
            }
        }
        d
    }

    proptest! {
        #[test]
        fn pivots_are_ratios_of_leading_minors(n in 1usize..6, vals in prop::collection::vec(-6i64..7, 36), boost in 0i64..12, den in 1i64..4, rot in 0usize..6) {
            let mut a = vec![vec![Q::zero(); n]; n];
            for i in 0..n {
                for j in 0..=i {
                    let v = Q::new(vals[i * 6 + j].into(), den.into()) + if i == j { Q::from_integer(boost.into()) } else { Q::zero() };
                    a[i][j] = v.clone();
                    a[j][i] = v;
                }
            }
            let order: Vec<usize> = (0..n).map(|k| (k + rot) % n).collect();
            let ap: Vec<Vec<Q>> = order.iter().map(|&i| order.iter().map(|&j| a[i][j].clone()).collect()).collect();
            let piv = ldlt_pivots(&a, &order);
            let mut prev = Q::one();
            for (k, d) in piv.iter().enumerate() {
                let lead: Vec<Vec<Q>> = ap[..=k].iter().map(|r| r[..=k].to_vec()).collect();
                let m = det(&lead);
                prop_assert_eq!(d.clone(), &m / &prev);
                if !d.is_positive() {
                    prop_assert_eq!(k, piv.len() - 1);
                    break;
                }
                prev = m;
            }
            prop_assert!(piv.len() == n || !piv[piv.len() - 1].is_positive());
        }
    }

    fn rounded_pivots(a: &Mat, order: &[usize], bits: u64) -> Vec<Q> {
        let mut v = Vec::new();
        rounded_ldlt(&sparse(a), order, bits, &mut |_, d| {
            v.push(Q::new(d.numer().clone(), d.denom().clone()));
            Ok(())
        })
        .unwrap();
        v
    }

    /// Symmetric A from the lower triangle of `vals` (entries vals/den, `boost` on the
    /// diagonal), sparse where `mask` is 0.
    fn sym(n: usize, vals: &[i64], mask: &[bool], boost: i64, den: i64) -> Mat {
        let mut a = vec![vec![Q::zero(); n]; n];
        for i in 0..n {
            for j in 0..=i {
                let keep = i == j || mask[i * 7 + j];
                let v = if keep { Q::new(vals[i * 7 + j].into(), den.into()) } else { Q::zero() }
                    + if i == j { Q::from_integer(boost.into()) } else { Q::zero() };
                a[i][j] = v.clone();
                a[j][i] = v;
            }
        }
        a
    }

    proptest! {
        /// Soundness against the exact oracle: whenever every rounded pivot is > 0 (on any
        /// grid, however coarse), every exact pivot is > 0 too; and on a fine grid a matrix
        /// whose exact pivots are all ≥ 1 is also proved by the rounded elimination.
        #[test]
        fn rounded_pivots_positive_imply_positive_definite(n in 1usize..7, vals in prop::collection::vec(-9i64..10, 49), mask in prop::collection::vec(any::<bool>(), 49), boost in 0i64..30, den in 1i64..7, bits in 1u64..12, rot in 0usize..7) {
            let a = sym(n, &vals, &mask, boost, den);
            let order: Vec<usize> = (0..n).map(|k| (k + rot) % n).collect();
            let rounded = rounded_pivots(&a, &order, bits);
            let exact = ldlt_pivots(&a, &order);
            if rounded.len() == n && rounded.iter().all(Q::is_positive) {
                prop_assert!(exact.len() == n && exact.iter().all(Q::is_positive), "rounded {:?} exact {:?}", rounded, exact);
            }
            if exact.iter().all(|d| *d >= Q::one()) {
                let fine = rounded_pivots(&a, &order, 40);
                prop_assert!(fine.len() == n && fine.iter().all(Q::is_positive), "fine {:?} exact {:?}", fine, exact);
            }
        }
    }

    #[test]
    fn rounded_elimination_by_hand() {
        let q = |v: i64| Q::from_integer(v.into());
        // [[2, 1], [1, 2]] on the grid 1/4: N = [[8, 4], [4, 8]], diagonals lowered by one
        // neighbour each: [[7, 4], [4, 7]]; then n_11 = 7 − ⌈16/7⌉ = 4. Pivots 7/4 and 1
        // (the exact ones are 2 and 3/2).
        let a = vec![vec![q(2), q(1)], vec![q(1), q(2)]];
        assert_eq!(rounded_pivots(&a, &[0, 1], 2), vec![Q::new(7.into(), 4.into()), q(1)]);
        // Positive definite with a margin below the grid: not proved (the honest outcome).
        let tiny = Q::new(1.into(), BigInt::one() << 70u32);
        let b = vec![vec![q(1), q(1)], vec![q(1), q(1) + tiny]];
        assert_eq!(ldlt_pivots(&b, &[0, 1]).iter().filter(|d| d.is_positive()).count(), 2);
        assert!(!rounded_pivots(&b, &[0, 1], 64)[1].is_positive());
        // A negative entry rounds down (away from zero), and the diagonal still pays.
        let c = vec![vec![q(1), Q::new((-1).into(), 3.into())], vec![Q::new((-1).into(), 3.into()), q(1)]];
        // N = [[8, −3], [−3, 8]] − I = [[7, −3], [−3, 7]]; n_11 = 7 − ⌈9/7⌉ = 5.
        assert_eq!(rounded_pivots(&c, &[0, 1], 3), vec![Q::new(7.into(), 8.into()), Q::new(5.into(), 8.into())]);
    }

    #[test]
    fn shapes() {
        let q = |v: i64| Q::from_integer(v.into());
        let m = vec![vec![q(1), q(2)], vec![q(3), q(1)]];
        assert_eq!(check_symmetric(&m, 2, "M").unwrap_err(), "M: not symmetric: entry [1][0] = 3 but [0][1] = 2");
        assert!(check_shape(&m, 2, 3, "M").is_err());
        assert_eq!(positive_definite(&vec![vec![q(2), q(1)], vec![q(1), q(2)]], "(C1)"), Ok(()));
        assert_eq!(
            positive_definite(&vec![vec![q(1), q(2)], vec![q(2), q(1)]], "(C1)").unwrap_err(),
            "is not positive definite (C1): LDLT pivot 1 = -3 <= 0"
        );
        // The size limits: a common denominator, then a Hadamard bound, beyond MAX_LDLT_BITS.
        let big = |k: u32| Q::new(1.into(), BigInt::from(3).pow(k) * 2 + 1);
        let m = vec![vec![big(11_000), q(0)], vec![q(0), big(11_001)]];
        assert!(positive_definite(&m, "(C1)").unwrap_err().starts_with("cannot be decided: its exact LDLT needs a common denominator of "));
        let m = vec![vec![Q::from_integer(BigInt::from(3).pow(21_000)), q(0)], vec![q(0), q(1)]];
        assert!(positive_definite(&m, "(C1)").unwrap_err().starts_with("cannot be decided: its exact LDLT needs a Hadamard bound of "));
        // The work limit: 48 x 48 entries over one 15 850-bit denominator (the lcms alone).
        let d: BigInt = BigInt::from(3).pow(10_000u32) * 2 + 1;
        let m: Mat = (0..48).map(|i| (0..48).map(|j| Q::new(BigInt::from(1 + u8::from(i == j)), d.clone())).collect()).collect();
        assert_eq!(
            positive_definite(&m, "(C1)").unwrap_err(),
            format!("cannot be decided: the exact arithmetic needs more than {MAX_LDLT_WORK} units of work, beyond the limit")
        );
        // Each pivot is passed on as soon as it is known; the first error stops the elimination.
        let mut calls = 0;
        let e = ldlt(&sparse(&[vec![q(1), q(0)], vec![q(0), q(1)]]), &[0, 1], &mut |_, _| {
            calls += 1;
            Err("stop".into())
        });
        assert_eq!((e, calls), (Err("stop".to_string()), 1));
    }

    /// The spec's rounded elimination ("Rounded elimination"), written densely and literally:
    /// the oracle of the sparse one. A' = A[order, order]; returns the pivots up to the first ≤ 0.
    fn dense_rounded(a: &Mat, order: &[usize], bits: u64) -> Vec<Q> {
        let n = order.len();
        let ap = |i: usize, j: usize| &a[order[i]][order[j]];
        let mut m: Vec<Vec<BigInt>> =
            (0..n).map(|i| (0..n).map(|j| (ap(i, j).numer() << bits).div_floor(ap(i, j).denom())).collect()).collect();
        for (i, row) in m.iter_mut().enumerate() {
            row[i] -= (0..n).filter(|&j| j != i && !ap(i, j).is_zero()).count();
        }
        let mut piv = Vec::new();
        for k in 0..n {
            let p = m[k][k].clone();
            piv.push(Q::new(p.clone(), BigInt::one() << bits));
            if !p.is_positive() {
                break;
            }
            let r: Vec<usize> = (k + 1..n).filter(|&i| !m[i][k].is_zero()).collect();
            for &i in &r {
                for &j in &r {
                    let t = &m[i][k] * &m[j][k];
                    // ⌈t/p⌉ = −⌊−t/p⌋; both triangles, as the oracle keeps the whole matrix.
                    m[i][j] += (-t).div_floor(&p);
                    if i == j {
                        m[i][i] -= r.len() - 1;
                    }
                }
            }
        }
        piv
    }

    fn sparse_rounded(a: &Sparse, order: &[usize], bits: u64) -> Result<Vec<Q>, String> {
        let mut v = Vec::new();
        rounded_ldlt(a, order, bits, &mut |_, d| {
            v.push(Q::new(d.numer().clone(), d.denom().clone()));
            Ok(())
        })
        .map(|_| v)
    }

    proptest! {
        /// The sparse rounded elimination gives exactly the dense oracle's pivots, on random
        /// sparse symmetric matrices in random orders, with structural entries whose value is
        /// exactly 0 (they count as zero) and tiny entries that round to 0 (they count).
        #[test]
        fn sparse_rounded_elimination_is_the_dense_rule(n in 1usize..9, vals in prop::collection::vec(-40i64..41, 81), kind in prop::collection::vec(0u8..4, 81), boost in 0i64..40, den in 1i64..200, bits in 1u64..10, perm in Just((0..9).collect::<Vec<usize>>()).prop_shuffle()) {
            let mut a: Mat = vec![vec![Q::zero(); n]; n];
            let mut sp: Sparse = vec![BTreeMap::new(); n];
            for i in 0..n {
                for j in 0..=i {
                    // kind 0: absent; 1: stored, value exactly 0; 2: tiny (|v| < 2^-bits); 3: vals/den.
                    let v = match kind[i * 9 + j] {
                        0 | 1 => Q::zero(),
                        2 => Q::new(vals[i * 9 + j].signum().into(), BigInt::one() << (bits + 3)),
                        _ => Q::new(vals[i * 9 + j].into(), den.into()),
                    } + if i == j { Q::from_integer(boost.into()) } else { Q::zero() };
                    (a[i][j], a[j][i]) = (v.clone(), v.clone());
                    if kind[i * 9 + j] != 0 || i == j {
                        sp[i].insert(j, v.clone());
                        sp[j].insert(i, v);
                    }
                }
            }
            let order: Vec<usize> = perm.into_iter().filter(|&k| k < n).collect();
            prop_assert_eq!(sparse_rounded(&sp, &order, bits).unwrap(), dense_rounded(&a, &order, bits));
        }
    }

    /// The recurrence of the rounded rule on a tridiagonal matrix (diagonal `d`, off-diagonal
    /// `b`) in natural order: an independent closed form of its pivots. n_ii = ⌊2^B d_i⌋ − c_i,
    /// m = ⌊2^B b⌋, and at each step R = {k + 1}: p_{k+1} = n_{k+1,k+1} − ⌈m²/p_k⌉.
    fn tridiagonal(d: &[Q], b: &Q, bits: u64) -> (Sparse, Vec<Q>) {
        let n = d.len();
        let mut a: Sparse = vec![BTreeMap::new(); n];
        for i in 0..n {
            a[i].insert(i, d[i].clone());
            if i + 1 < n {
                a[i].insert(i + 1, b.clone());
                a[i + 1].insert(i, b.clone());
            }
        }
        let fl = |q: &Q| (q.numer() << bits).div_floor(q.denom());
        let m = fl(b);
        let mut piv: Vec<BigInt> = Vec::new();
        for (i, di) in d.iter().enumerate() {
            let c = usize::from(i > 0) + usize::from(i + 1 < n);
            let mut p = fl(di) - c;
            if let Some(prev) = piv.last() {
                p -= (&m * &m).div_ceil(prev);
            }
            let stop = !p.is_positive();
            piv.push(p);
            if stop {
                break;
            }
        }
        (a, piv.into_iter().map(|p| Q::new(p, BigInt::one() << bits)).collect())
    }

    #[test]
    fn rounded_elimination_of_a_2000_tree() {
        // Tridiagonal, diagonally dominant (a path: a tree, fill-free in natural order).
        let q = |a: i64, b: i64| Q::new(a.into(), b.into());
        let d: Vec<Q> = (0..2000).map(|i| q(3 + (i % 7), 2) + q(1, 3 + i)).collect();
        let (a, want) = tridiagonal(&d, &q(-7, 10), 64);
        let order: Vec<usize> = (0..2000).collect();
        let got = sparse_rounded(&a, &order, 64).unwrap();
        assert_eq!(got.len(), 2000);
        assert!(got.iter().all(Q::is_positive));
        assert_eq!(got, want);
        // The same path with a negative definite block at 1000..1010: refused at pivot 1000, exactly.
        let mut d2 = d.clone();
        for v in &mut d2[1000..1010] {
            *v = q(-1, 1);
        }
        let (a2, want2) = tridiagonal(&d2, &q(-7, 10), 64);
        let got2 = sparse_rounded(&a2, &order, 64).unwrap();
        assert_eq!((got2.len(), want2.len()), (1001, 1001));
        assert!(got2[..1000].iter().all(Q::is_positive) && !got2[1000].is_positive());
        assert_eq!(got2, want2);
        // A random tree (parent among the 3 previous nodes) in leaves-first order: all pivots
        // positive, and the same as the dense oracle on a 400-node part.
        let mut t: Sparse = vec![BTreeMap::new(); 2000];
        let mut seed = 12345u64;
        for i in 0..2000usize {
            t[i].insert(i, q(4, 1));
            if i > 0 {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let par = i - 1 - (seed >> 33) as usize % i.min(3);
                t[i].insert(par, q(-1, 3));
                t[par].insert(i, q(-1, 3));
            }
        }
        let rev: Vec<usize> = (0..2000).rev().collect();
        let piv = sparse_rounded(&t, &rev, 64).unwrap();
        assert!(piv.len() == 2000 && piv.iter().all(Q::is_positive));
        let dense: Mat = (0..400).map(|i| (0..400).map(|j| t[i].get(&j).cloned().unwrap_or_default()).collect()).collect();
        let rev400: Vec<usize> = (0..400).rev().collect();
        let part: Sparse = t[..400].iter().map(|r| r.range(..400).map(|(j, v)| (*j, v.clone())).collect()).collect();
        assert_eq!(sparse_rounded(&part, &rev400, 64).unwrap(), dense_rounded(&dense, &rev400, 64));
    }

    #[test]
    fn sparse_limits() {
        // The exact LDLT is dense: refused beyond MAX_EXACT_DIM, never allocated.
        let eye: Sparse = (0..257).map(|i| BTreeMap::from([(i, Q::one())])).collect();
        let order: Vec<usize> = (0..257).collect();
        assert_eq!(
            ldlt(&eye, &order, &mut |_, _| Ok(())).unwrap_err(),
            "cannot be decided: its exact LDLT has dimension 257, beyond the limit of 256"
        );
        assert_eq!(sparse_rounded(&eye, &order, 8).unwrap().len(), 257);
        // A star eliminated hub first fills the whole matrix: refused by the memory of the fill.
        let n = 4096;
        let mut star: Sparse = (0..n).map(|i| BTreeMap::from([(i, Q::from_integer(n.into()))])).collect();
        for i in 1..n {
            star[0].insert(i, Q::one());
            star[i].insert(0, Q::one());
        }
        let order: Vec<usize> = (0..n).collect();
        let e = sparse_rounded(&star, &order, 8).unwrap_err();
        assert_eq!(
            e,
            format!("cannot be decided: its rounded elimination holds more than {MAX_HELD_BITS} bits of entries (fill), beyond the limit")
        );
        // Leaves first, the star has no fill at all.
        let rev: Vec<usize> = (0..n).rev().collect();
        assert!(sparse_rounded(&star, &rev, 8).unwrap().iter().all(Q::is_positive));
    }
}
