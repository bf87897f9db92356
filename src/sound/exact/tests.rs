// Matrix tests read best with (i, j) loops.
#![allow(clippy::needless_range_loop)]

use super::*;
use proptest::prelude::*;
use std::collections::HashMap;

fn int(v: i64) -> BigRational {
    BigRational::from_integer(BigInt::from(v))
}
fn ratio(p: i64, d: i64) -> BigRational {
    BigRational::new(BigInt::from(p), BigInt::from(d))
}
fn int_matrix(m: &[&[i64]]) -> Vec<Vec<BigRational>> {
    m.iter()
        .map(|r| r.iter().map(|&v| int(v)).collect())
        .collect()
}
fn permute(a: &[Vec<BigRational>], order: &[usize]) -> Vec<Vec<BigRational>> {
    order
        .iter()
        .map(|&i| order.iter().map(|&j| a[i][j].clone()).collect())
        .collect()
}

// --- Oracle: determinants by Laplace expansion along the first row, memoised over the
// set of remaining columns. Written independently of the elimination code.
fn det_oracle(m: &[Vec<BigRational>]) -> BigRational {
    fn rec(
        m: &[Vec<BigRational>],
        row: usize,
        cols: u32,
        memo: &mut HashMap<u32, BigRational>,
    ) -> BigRational {
        if cols == 0 {
            return BigRational::one();
        }
        if let Some(v) = memo.get(&cols) {
            return v.clone();
        }
        let mut total = BigRational::zero();
        let mut t = 0; // rank of column j among the remaining ones: sign (−1)^t
        for j in 0..m.len() {
            if cols & (1 << j) == 0 {
                continue;
            }
            if !m[row][j].is_zero() {
                let minor = rec(m, row + 1, cols & !(1 << j), memo);
                let term = &m[row][j] * minor;
                if t % 2 == 0 {
                    total += term;
                } else {
                    total -= term;
                }
            }
            t += 1;
        }
        memo.insert(cols, total.clone());
        total
    }
    rec(m, 0, (1u32 << m.len()) - 1, &mut HashMap::new())
}

/// det of the leading (k+1)×(k+1) blocks of A[order, order], k = 0..n−1.
fn leading_dets(a: &[Vec<BigRational>], order: &[usize]) -> Vec<BigRational> {
    let p = permute(a, order);
    (1..=p.len())
        .map(|k| {
            let block: Vec<Vec<BigRational>> = p[..k].iter().map(|r| r[..k].to_vec()).collect();
            det_oracle(&block)
        })
        .collect()
}

/// What `ldlt_pivots` must return according to the oracle.
fn expected_pivots(a: &[Vec<BigRational>], order: &[usize]) -> Result<Vec<BigRational>, LdlError> {
    let dets = leading_dets(a, order);
    let n = dets.len();
    let mut prev = BigRational::one();
    let mut out = Vec::new();
    for (k, d) in dets.iter().enumerate() {
        out.push(d / &prev);
        if d.is_zero() && k + 1 < n {
            return Err(LdlError::ZeroPivot {
                position: k,
                index: order[k],
            });
        }
        prev = d.clone();
    }
    Ok(out)
}

/// What `check_positive_definite` must return according to the oracle.
fn expected_pd(
    a: &[Vec<BigRational>],
    order: &[usize],
) -> Result<Vec<BigRational>, (usize, BigRational)> {
    let dets = leading_dets(a, order);
    let mut prev = BigRational::one();
    let mut out = Vec::new();
    for (k, d) in dets.iter().enumerate() {
        if !d.is_positive() {
            return Err((k, d / &prev));
        }
        out.push(d / &prev);
        prev = d.clone();
    }
    Ok(out)
}

fn all_permutations(n: usize) -> Vec<Vec<usize>> {
    fn rec(prefix: &mut Vec<usize>, used: &mut [bool], out: &mut Vec<Vec<usize>>) {
        if prefix.len() == used.len() {
            out.push(prefix.clone());
            return;
        }
        for i in 0..used.len() {
            if !used[i] {
                used[i] = true;
                prefix.push(i);
                rec(prefix, used, out);
                prefix.pop();
                used[i] = false;
            }
        }
    }
    let mut out = Vec::new();
    rec(&mut Vec::new(), &mut vec![false; n], &mut out);
    out
}

/// A small deterministic generator for the larger, non-proptest tests.
struct SplitMix(u64);
impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform-ish in [−1, 1).
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// A dense symmetric n×n matrix with 20-bit dyadic entries, diagonally dominant (≻ 0).
fn dense_dyadic(n: usize, seed: u64) -> Vec<Vec<BigRational>> {
    let mut rng = SplitMix(seed);
    let mut f = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in i + 1..n {
            let v = rng.unit();
            f[i][j] = v;
            f[j][i] = v;
        }
        f[i][i] = n as f64 * (1.0 + rng.unit().abs());
    }
    round_matrix_dyadic(&f, 20).unwrap()
}

// --- Strategies.

fn symmetric_from_upper_vals<T: Clone>(n: usize, vals: &[T]) -> Vec<Vec<T>> {
    let mut m: Vec<Vec<Option<T>>> = vec![vec![None; n]; n];
    let mut it = vals.iter();
    for i in 0..n {
        for j in i..n {
            let v = it.next().unwrap().clone();
            m[i][j] = Some(v.clone());
            m[j][i] = Some(v);
        }
    }
    m.into_iter()
        .map(|r| r.into_iter().map(Option::unwrap).collect())
        .collect()
}

fn int_entry() -> impl Strategy<Value = BigRational> + Clone {
    prop_oneof![1 => Just(0i64), 4 => -9i64..=9].prop_map(int)
}
fn rat_entry() -> impl Strategy<Value = BigRational> + Clone {
    prop_oneof![
        1 => Just(BigRational::zero()),
        4 => (-30i64..=30, 1i64..=12).prop_map(|(p, d)| ratio(p, d)),
    ]
}
/// A random symmetric n×n matrix (1 ≤ n ≤ 7) and a random permutation.
fn sym_and_order(
    entry: impl Strategy<Value = BigRational> + Clone + 'static,
) -> impl Strategy<Value = (Vec<Vec<BigRational>>, Vec<usize>)> {
    (1usize..=7).prop_flat_map(move |n| {
        (
            proptest::collection::vec(entry.clone(), n * (n + 1) / 2),
            Just((0..n).collect::<Vec<usize>>()).prop_shuffle(),
        )
            .prop_map(move |(vals, order)| (symmetric_from_upper_vals(n, &vals), order))
    })
}

fn any_rational() -> impl Strategy<Value = BigRational> {
    prop_oneof![
        (-1_000_000i64..=1_000_000, 1i64..=1_000_000).prop_map(|(p, d)| ratio(p, d)),
        (any::<i64>(), 0u32..=80)
            .prop_map(|(p, k)| BigRational::new(BigInt::from(p), BigInt::one() << k)),
        (any::<i64>(), 0u32..=40)
            .prop_map(|(p, k)| BigRational::new(BigInt::from(p), BigInt::from(10u32).pow(k))),
        (any::<i64>(), any::<i64>(), 1u64..=u64::MAX).prop_map(|(a, b, d)| {
            BigRational::new(BigInt::from(a) * BigInt::from(b), BigInt::from(d))
        }),
        (-1e6f64..1e6).prop_map(|x| rational_from_f64(x).unwrap()),
    ]
}

fn finite_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1e6f64..1e6,
        1 => -1e-6f64..1e-6,
        1 => prop_oneof![
            Just(0.0),
            Just(-0.0),
            Just(f64::MAX),
            Just(f64::MIN),
            Just(f64::MIN_POSITIVE),
            Just(5e-324),
            Just(-5e-324),
            Just(0.5),
            Just(-2.5),
            Just(1e300),
        ],
    ]
}

/// The rounded elimination of certificates/README.md ("Rounded elimination"), written
/// densely from the spec's two rules, for every step (it does not stop at a pivot ≤ 0):
/// n_ij = ⌊2^B A'_ij⌋, n_ii lowered by the row's non-zero off-diagonal count; at step k with
/// p = n_kk and R = {i > k : n_ik ≠ 0}: n_ij −= ⌈n_ik n_jk / p⌉ (i, j ∈ R) and n_ii −= |R| − 1.
fn rounded_oracle(a: &[Vec<BigRational>], order: &[usize], bits: u32) -> Vec<BigRational> {
    use num_integer::Integer;
    let n = a.len();
    let p = permute(a, order);
    let mut m: Vec<Vec<BigInt>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| (p[i][j].numer() << bits).div_floor(p[i][j].denom()))
                .collect()
        })
        .collect();
    for i in 0..n {
        let c = (0..n).filter(|&j| j != i && !p[i][j].is_zero()).count();
        m[i][i] -= BigInt::from(c);
    }
    let grid = BigInt::one() << bits;
    let mut out = Vec::new();
    for k in 0..n {
        let pk = m[k][k].clone();
        out.push(BigRational::new(pk.clone(), grid.clone()));
        if !pk.is_positive() {
            // Later steps would divide by p ≤ 0: the spec stops here; pad with the pivot.
            while out.len() < n {
                out.push(BigRational::new(pk.clone(), grid.clone()));
            }
            return out;
        }
        let r: Vec<usize> = (k + 1..n).filter(|&i| !m[i][k].is_zero()).collect();
        for &i in &r {
            for &j in &r {
                let t = &m[i][k] * &m[j][k];
                m[i][j] -= (t + &pk - 1u32).div_floor(&pk);
            }
            m[i][i] -= BigInt::from(r.len() - 1);
        }
    }
    out
}

// --- LDLᵀ and Bareiss against the oracle.

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn ldlt_matches_leading_minors_int((a, order) in sym_and_order(int_entry())) {
        let expected = expected_pivots(&a, &order);
        prop_assert_eq!(ldlt_pivots(&a, &order), expected.clone());
        prop_assert_eq!(bareiss_pivots(&a, &order), expected);
    }

    #[test]
    fn ldlt_matches_leading_minors_rational((a, order) in sym_and_order(rat_entry())) {
        let expected = expected_pivots(&a, &order);
        prop_assert_eq!(ldlt_pivots(&a, &order), expected.clone());
        prop_assert_eq!(bareiss_pivots(&a, &order), expected);
    }

    #[test]
    fn short_ldlt_is_ldlt_or_a_pivot_too_long(
        (a, order) in sym_and_order(rat_entry()),
        max_len in 1usize..12,
    ) {
        let expected = expected_pivots(&a, &order);
        match (ldlt_pivots_short(&SymSparse::from_dense(&a).unwrap(), &order, max_len), expected) {
            (Ok(Some(p)), Ok(e)) => {
                prop_assert_eq!(&p, &e);
                prop_assert!(p.iter().all(|d| format_rational(d).len() <= max_len));
            }
            // Stopped early: some pivot of the full elimination is longer than the limit.
            (Ok(None), Ok(e)) => {
                prop_assert!(e.iter().any(|d| format_rational(d).len() > max_len));
            }
            (Ok(None), Err(LdlError::ZeroPivot { position, .. })) => {
                let full = leading_dets(&a, &order);
                let pivots: Vec<BigRational> = (0..position)
                    .map(|k| if k == 0 { full[0].clone() } else { &full[k] / &full[k - 1] })
                    .collect();
                prop_assert!(pivots.iter().any(|d| format_rational(d).len() > max_len));
            }
            (got, e) => prop_assert_eq!(got.map(|p| p.unwrap_or_default()), e),
        }
    }

    #[test]
    fn sparse_matrix_and_min_degree_agree_with_dense((a, order) in sym_and_order(int_entry())) {
        let s = SymSparse::from_dense(&a).unwrap();
        prop_assert_eq!(s.to_dense(), a.clone());
        prop_assert_eq!(min_degree_order_sparse(&s), min_degree_order(&a));
        prop_assert_eq!(s.neg().to_dense(), a.iter().map(|r| r.iter().map(|v| -v).collect::<Vec<_>>()).collect::<Vec<_>>());
        // Adding A entry by entry (upper triangle) rebuilds A; adding −A gives zero storage.
        let n = a.len();
        let mut b = SymSparse::zeros(n);
        for i in 0..n {
            for j in i..n {
                b.add(i, j, &a[i][j]);
            }
        }
        prop_assert_eq!(&b, &s);
        for i in 0..n {
            for j in i..n {
                b.add(i, j, &-&a[i][j]);
            }
        }
        prop_assert_eq!(b.nnz(), 0);
        for bits in [1u32, 8, 64] {
            let got = match rounded_pivots_sparse(&s, &order, bits) {
                Ok(p) => p,
                Err(PdError::NotPositiveDefinite { position, pivot, .. }) => {
                    let mut o = rounded_oracle(&a, &order, bits);
                    prop_assert!(!o[position].is_positive());
                    prop_assert!(o[..position].iter().all(|d| d.is_positive()));
                    o.truncate(position);
                    prop_assert_eq!(pivot, rounded_oracle(&a, &order, bits)[position].clone());
                    o
                }
                Err(e) => panic!("{e:?}"),
            };
            let o = rounded_oracle(&a, &order, bits);
            prop_assert_eq!(&got[..], &o[..got.len()]);
        }
    }

    #[test]
    fn check_pd_matches_oracle((a, order) in sym_and_order(int_entry())) {
        let got = check_positive_definite(&a, &order);
        match expected_pd(&a, &order) {
            Ok(p) => prop_assert_eq!(got, Ok(p)),
            Err((position, pivot)) => prop_assert_eq!(
                got,
                Err(PdError::NotPositiveDefinite { position, index: order[position], pivot })
            ),
        }
    }

    #[test]
    fn leading_minors_int_matches_oracle((a, order) in sym_and_order(int_entry())) {
        let b: Vec<Vec<BigInt>> =
            a.iter().map(|r| r.iter().map(|x| x.to_integer()).collect()).collect();
        let dets = leading_dets(&a, &order);
        let n = dets.len();
        let first_zero = dets[..n - 1].iter().position(Zero::is_zero);
        match first_zero {
            Some(k) => prop_assert_eq!(
                leading_minors_int(&b, &order),
                Err(LdlError::ZeroPivot { position: k, index: order[k] })
            ),
            None => prop_assert_eq!(
                leading_minors_int(&b, &order),
                Ok(dets.iter().map(|d| d.to_integer()).collect::<Vec<_>>())
            ),
        }
    }

    /// BᵀB + I ≻ 0: passes in every order (all orders up to 5×5, a few random ones above).
    #[test]
    fn gram_plus_identity_is_pd(
        (n, vals) in (1usize..=6).prop_flat_map(|n| (Just(n), proptest::collection::vec(-5i64..=5, n * n)))
    ) {
        let b: Vec<Vec<BigRational>> =
            (0..n).map(|i| (0..n).map(|j| int(vals[i * n + j])).collect()).collect();
        let a = add(&mat_mul(&transpose(&b).unwrap(), &b).unwrap(), &identity(n)).unwrap();
        let orders = if n <= 5 {
            all_permutations(n)
        } else {
            vec![(0..n).collect(), (0..n).rev().collect(), min_degree_order(&a)]
        };
        for order in orders {
            let p = check_positive_definite(&a, &order);
            prop_assert!(p.is_ok(), "order {:?}: {:?}", order, p);
            let p = p.unwrap();
            prop_assert!(p.iter().all(Signed::is_positive));
            prop_assert_eq!(Ok(p.clone()), ldlt_pivots(&a, &order));
            prop_assert_eq!(Ok(p.clone()), bareiss_pivots(&a, &order));
            // ∏ D_k = det A, whatever the order.
            let prod = p.iter().fold(BigRational::one(), |acc, d| acc * d);
            prop_assert_eq!(prod, det_oracle(&a));
        }
    }

    /// Strictly diagonally dominant with positive diagonal ⇒ ≻ 0, in every order.
    #[test]
    fn diagonally_dominant_is_pd(
        (a, order) in sym_and_order(rat_entry()).prop_map(|(mut a, order)| {
            let n = a.len();
            for i in 0..n {
                let off: BigRational = (0..n)
                    .filter(|&j| j != i)
                    .map(|j| a[i][j].abs())
                    .fold(BigRational::zero(), |s, x| s + x);
                a[i][i] = off + ratio(1, 7);
            }
            (a, order)
        })
    ) {
        let p = check_positive_definite(&a, &order);
        prop_assert!(p.is_ok(), "{:?}", p);
        prop_assert_eq!(p.map_err(|_| ()), expected_pd(&a, &order).map_err(|_| ()));
    }

    #[test]
    fn min_degree_order_is_a_permutation((a, _) in sym_and_order(int_entry())) {
        let mut order = min_degree_order(&a);
        order.sort_unstable();
        prop_assert_eq!(order, (0..a.len()).collect::<Vec<_>>());
    }
}

#[test]
fn known_indefinite_fail_at_the_right_position() {
    // [[1,2],[2,1]]: D = (1, −3) in either order.
    let a = int_matrix(&[&[1, 2], &[2, 1]]);
    for order in [[0, 1], [1, 0]] {
        assert_eq!(
            check_positive_definite(&a, &order),
            Err(PdError::NotPositiveDefinite {
                position: 1,
                index: order[1],
                pivot: int(-3)
            })
        );
    }
    // diag(2, 3, −1, 5): fails where index 2 comes in the order.
    let d = int_matrix(&[&[2, 0, 0, 0], &[0, 3, 0, 0], &[0, 0, -1, 0], &[0, 0, 0, 5]]);
    for order in all_permutations(4) {
        let position = order.iter().position(|&i| i == 2).unwrap();
        assert_eq!(
            check_positive_definite(&d, &order),
            Err(PdError::NotPositiveDefinite {
                position,
                index: 2,
                pivot: int(-1)
            })
        );
    }
    // Positive diagonal, indefinite: [[2,3,0],[3,5,1],[0,1,2]]: D = (2, 1/2, 0).
    let a = int_matrix(&[&[2, 3, 0], &[3, 5, 1], &[0, 1, 2]]);
    assert_eq!(
        check_positive_definite(&a, &[0, 1, 2]),
        Err(PdError::NotPositiveDefinite {
            position: 2,
            index: 2,
            pivot: int(0)
        })
    );
    // The same matrix through ldlt_pivots: a zero *last* pivot is a result, not an error.
    assert_eq!(
        ldlt_pivots(&a, &[0, 1, 2]),
        Ok(vec![int(2), ratio(1, 2), int(0)])
    );
    // A negative first pivot.
    let a = int_matrix(&[&[-1, 0], &[0, 1]]);
    assert_eq!(
        check_positive_definite(&a, &[0, 1]),
        Err(PdError::NotPositiveDefinite {
            position: 0,
            index: 0,
            pivot: int(-1)
        })
    );
    // The empty matrix is (vacuously) positive definite.
    assert_eq!(check_positive_definite(&[], &[]), Ok(vec![]));
}

#[test]
fn zero_pivot_before_the_end_is_reported() {
    let a = int_matrix(&[&[0, 1], &[1, 0]]);
    let want = Err(LdlError::ZeroPivot {
        position: 0,
        index: 1,
    });
    assert_eq!(ldlt_pivots(&a, &[1, 0]), want);
    assert_eq!(bareiss_pivots(&a, &[1, 0]), want);
    // [[1,1,0],[1,1,0],[0,0,1]]: D_1 = 0 at position 1 (index 1).
    let a = int_matrix(&[&[1, 1, 0], &[1, 1, 0], &[0, 0, 1]]);
    let want = Err(LdlError::ZeroPivot {
        position: 1,
        index: 1,
    });
    assert_eq!(ldlt_pivots(&a, &[0, 1, 2]), want);
    assert_eq!(bareiss_pivots(&a, &[0, 1, 2]), want);
    // Reordered so that the singular pair comes last: fine.
    assert_eq!(
        ldlt_pivots(&a, &[2, 0, 1]),
        Ok(vec![int(1), int(1), int(0)])
    );
    assert_eq!(
        bareiss_pivots(&a, &[2, 0, 1]),
        Ok(vec![int(1), int(1), int(0)])
    );
}

#[test]
fn malformed_inputs_are_errors() {
    let sq = int_matrix(&[&[1, 2], &[2, 1]]);
    let asym = int_matrix(&[&[1, 2], &[3, 1]]);
    let rect = int_matrix(&[&[1, 2, 3], &[2, 1, 0]]);
    let ragged = vec![vec![int(1), int(2)], vec![int(2)]];
    type F = fn(&[Vec<BigRational>], &[usize]) -> Result<Vec<BigRational>, LdlError>;
    for f in [ldlt_pivots as F, bareiss_pivots as F] {
        assert_eq!(
            f(&asym, &[0, 1]),
            Err(LdlError::Matrix(MatrixError::NotSymmetric {
                row: 0,
                col: 1,
                upper: "2".into(),
                lower: "3".into()
            }))
        );
        assert_eq!(
            f(&rect, &[0, 1]),
            Err(LdlError::Matrix(MatrixError::NotSquare {
                rows: 2,
                cols: 3
            }))
        );
        assert!(matches!(
            f(&ragged, &[0, 1]),
            Err(LdlError::Matrix(MatrixError::Ragged { row: 1, .. }))
        ));
        assert_eq!(
            f(&sq, &[0]),
            Err(LdlError::Matrix(MatrixError::OrderLength { len: 1, n: 2 }))
        );
        assert_eq!(
            f(&sq, &[0, 0]),
            Err(LdlError::Matrix(MatrixError::OrderDuplicate {
                position: 1,
                index: 0
            }))
        );
        assert_eq!(
            f(&sq, &[0, 7]),
            Err(LdlError::Matrix(MatrixError::OrderOutOfRange {
                position: 1,
                index: 7,
                n: 2
            }))
        );
    }
    assert!(matches!(
        check_positive_definite(&asym, &[0, 1]),
        Err(PdError::Matrix(MatrixError::NotSymmetric { .. }))
    ));
    let bi = vec![
        vec![BigInt::from(1), BigInt::from(2)],
        vec![BigInt::from(3), BigInt::from(1)],
    ];
    assert!(matches!(
        leading_minors_int(&bi, &[0, 1]),
        Err(LdlError::Matrix(MatrixError::NotSymmetric { .. }))
    ));
    // Messages say where and what.
    let msg = ldlt_pivots(&asym, &[0, 1]).unwrap_err().to_string();
    assert_eq!(msg, "matrix is not symmetric: a[0][1] = 2 but a[1][0] = 3");
    let msg = check_positive_definite(&sq, &[0, 1])
        .unwrap_err()
        .to_string();
    assert_eq!(
        msg,
        "not positive definite: pivot 1 (row/column 1) is -3 ≤ 0"
    );
    // Shape errors of the helpers.
    assert!(matches!(
        mat_mul(&rect, &rect),
        Err(MatrixError::DimensionMismatch { op: "mat_mul", .. })
    ));
    assert!(matches!(
        add(&rect, &sq),
        Err(MatrixError::DimensionMismatch { .. })
    ));
    assert!(matches!(
        transpose(&ragged),
        Err(MatrixError::Ragged { .. })
    ));
}

#[test]
fn bareiss_equals_ldlt_on_larger_dyadic_matrices() {
    for (n, seed) in [(12, 1), (20, 2)] {
        let a = dense_dyadic(n, seed);
        let orders = [
            (0..n).collect::<Vec<_>>(),
            (0..n).rev().collect(),
            (0..n).map(|i| (i * 7) % n).collect(),
        ];
        for order in orders {
            let l = ldlt_pivots(&a, &order).unwrap();
            assert_eq!(Ok(l.clone()), bareiss_pivots(&a, &order));
            assert_eq!(Ok(l), check_positive_definite(&a, &order));
        }
    }
}

/// A random tree (node i > 0 hangs off a random earlier node), as a Laplacian-like matrix.
fn tree_matrix(n: usize, seed: u64) -> Vec<Vec<BigRational>> {
    let mut rng = SplitMix(seed);
    let mut a = vec![vec![BigRational::zero(); n]; n];
    for i in 1..n {
        let p = (rng.next() % i as u64) as usize;
        let w = ratio(1 + (rng.next() % 9) as i64, 4);
        a[i][p] = -w.clone();
        a[p][i] = -w.clone();
        a[i][i] += &w;
        a[p][p] += &w;
    }
    for (i, row) in a.iter_mut().enumerate() {
        row[i] += ratio(1, 3);
    }
    a
}

#[test]
fn tree_in_min_degree_order_has_no_fill() {
    for seed in 0..20 {
        let a = tree_matrix(40, seed);
        let order = min_degree_order(&a);
        let rows = permuted_upper(&a, &order, show_rational, Clone::clone).unwrap();
        let e = ldlt_core(rows, Stop::ZeroBeforeLast).ok().unwrap();
        assert_eq!(e.fill, 0, "seed {seed}");
        assert_eq!(Ok(e.pivots.clone()), bareiss_pivots(&a, &order));
        assert!(e.pivots.iter().all(Signed::is_positive));
    }
    // A star eliminated centre-first fills in completely; leaves-first does not fill.
    let n = 8;
    let mut star = identity(n);
    for i in 1..n {
        star[0][i] = ratio(1, 4);
        star[i][0] = ratio(1, 4);
    }
    let order = min_degree_order(&star);
    // After six leaves, the centre and the last leaf both have degree 1: the tie goes to 0.
    assert_eq!(order, vec![1, 2, 3, 4, 5, 6, 0, 7]);
    let fill = |order: &[usize]| {
        let rows = permuted_upper(&star, order, show_rational, Clone::clone).unwrap();
        ldlt_core(rows, Stop::ZeroBeforeLast).ok().unwrap().fill
    };
    assert_eq!(fill(&order), 0);
    assert_eq!(fill(&(0..n).collect::<Vec<_>>()), (n - 1) * (n - 2) / 2);
}

#[test]
fn min_degree_order_ties_and_odd_inputs() {
    // No edges: ties broken by index.
    assert_eq!(min_degree_order(&identity(4)), vec![0, 1, 2, 3]);
    // Path 0–1–2–3: the ends have degree 1; 0 first, then 1 (now an end), …
    let p = int_matrix(&[&[2, 1, 0, 0], &[1, 2, 1, 0], &[0, 1, 2, 1], &[0, 0, 1, 2]]);
    assert_eq!(min_degree_order(&p), vec![0, 1, 2, 3]);
    // Ragged / short rows never panic.
    let odd = vec![vec![int(1), int(1), int(1), int(1)], vec![], vec![int(0)]];
    let mut o = min_degree_order(&odd);
    o.sort_unstable();
    assert_eq!(o, vec![0, 1, 2]);
    assert_eq!(min_degree_order(&[]), Vec::<usize>::new());
}

#[test]
fn helpers() {
    let a = int_matrix(&[&[1, 2, 3], &[4, 5, 6]]);
    let at = transpose(&a).unwrap();
    assert_eq!(at, int_matrix(&[&[1, 4], &[2, 5], &[3, 6]]));
    assert_eq!(
        mat_mul(&a, &at).unwrap(),
        int_matrix(&[&[14, 32], &[32, 77]])
    );
    assert_eq!(mat_mul(&identity(2), &a).unwrap(), a);
    assert_eq!(add(&a, &a).unwrap(), scale(&int(2), &a));
    assert_eq!(scale(&ratio(1, 2), &a)[0][0], ratio(1, 2));
}

// --- Numbers.

#[test]
fn parse_accepts() {
    let table: &[(&str, BigRational)] = &[
        ("0", int(0)),
        ("-0", int(0)),
        ("007", int(7)),
        ("-3", int(-3)),
        ("0.125", ratio(1, 8)),
        ("-1.5", ratio(-3, 2)),
        ("-1.5e-3", ratio(-3, 2000)),
        ("1E3", int(1000)),
        ("2e+2", int(200)),
        ("2.50e1", int(25)),
        ("0.0e0", int(0)),
        ("1e-0005", ratio(1, 100_000)),
        ("3/4", ratio(3, 4)),
        ("-6/8", ratio(-3, 4)),
        ("0/5", int(0)),
        ("00012/0004", int(3)),
    ];
    for (s, v) in table {
        assert_eq!(&parse_rational(s).unwrap(), v, "{s}");
    }
    assert_eq!(
        parse_rational("1e1000").unwrap(),
        BigRational::from_integer(BigInt::from(10u32).pow(1000))
    );
    assert_eq!(
        parse_rational("-1E-1000").unwrap(),
        BigRational::new(BigInt::from(-1), BigInt::from(10u32).pow(1000))
    );
    let big = "123456789012345678901234567890123456789";
    assert_eq!(parse_rational(big).unwrap().to_string(), big);
}

#[test]
fn parse_rejects() {
    use ParseRationalErrorKind as K;
    let d = |c: char| K::ExpectedDigit { found: Some(c) };
    let end = K::ExpectedDigit { found: None };
    let table: Vec<(&str, usize, K)> = vec![
        ("", 0, K::Empty),
        (" 1", 0, d(' ')),
        ("1 ", 1, K::UnexpectedCharacter(' ')),
        ("1\n", 1, K::UnexpectedCharacter('\n')),
        ("inf", 0, d('i')),
        ("-inf", 1, d('i')),
        ("Infinity", 0, d('I')),
        ("NaN", 0, d('N')),
        ("nan", 0, d('n')),
        ("1.", 2, end.clone()),
        (".5", 0, d('.')),
        ("-.5", 1, d('.')),
        ("0x10", 1, K::UnexpectedCharacter('x')),
        ("1/0", 2, K::ZeroDenominator),
        ("1/000", 2, K::ZeroDenominator),
        ("1/-2", 2, d('-')),
        ("1/+2", 2, d('+')),
        ("1/", 2, end.clone()),
        ("/2", 0, d('/')),
        ("1//2", 2, d('/')),
        ("1/2/3", 3, K::UnexpectedCharacter('/')),
        ("1/2e3", 3, K::UnexpectedCharacter('e')),
        ("1.5/2", 3, K::UnexpectedCharacter('/')),
        ("+", 0, d('+')),
        ("+7", 0, d('+')),
        ("+6/3", 0, d('+')),
        ("-", 1, end.clone()),
        ("--1", 1, d('-')),
        ("-+1", 1, d('+')),
        ("1e", 2, end.clone()),
        ("1e+", 3, end.clone()),
        ("1e1.5", 3, K::UnexpectedCharacter('.')),
        ("1e1001", 2, K::ExponentOutOfRange),
        ("1e-1001", 3, K::ExponentOutOfRange),
        ("1e99999999999999999999999", 2, K::ExponentOutOfRange),
        ("1_000", 1, K::UnexpectedCharacter('_')),
        ("1,5", 1, K::UnexpectedCharacter(',')),
        ("١", 0, d('١')),
        ("1é", 1, K::UnexpectedCharacter('é')),
        ("0.1f", 3, K::UnexpectedCharacter('f')),
    ];
    for (s, position, kind) in table {
        let e = parse_rational(s).unwrap_err();
        assert_eq!((e.position, &e.kind), (position, &kind), "{s:?}");
        assert_eq!(e.input, s);
    }
    assert_eq!(
        parse_rational("1.").unwrap_err().to_string(),
        "invalid number \"1.\": expected a digit at byte 2, found the end of the string \
         (expected an integer \"-3\", a decimal \"-1.5e-3\" or a fraction \"p/q\" with q > 0)"
    );
    let long = "1".repeat(MAX_NUMBER_LEN);
    assert!(parse_rational(&long).is_ok());
    let e = parse_rational(&format!("{long}1")).unwrap_err();
    assert_eq!(e.kind, K::TooLong);
    assert!(e
        .to_string()
        .contains("2001 bytes, longer than the limit of 2000"));
    assert!(parse_rational("1/0")
        .unwrap_err()
        .to_string()
        .contains("zero denominator"));
}

#[test]
fn format_table() {
    let table: &[(BigRational, &str)] = &[
        (int(0), "0"),
        (int(-3), "-3"),
        (int(1000), "1000"),
        (ratio(1, 8), "0.125"),
        (ratio(-3, 2), "-1.5"),
        (ratio(-3, 2000), "-0.0015"),
        (ratio(1, 3), "1/3"),
        (ratio(-1, 3), "-1/3"),
        (ratio(7, 6), "7/6"),
        (ratio(1, 1024), "0.0009765625"),
        (ratio(12345, 100), "123.45"),
        (ratio(1, 1 << 20), "0.00000095367431640625"),
        (ratio(-3, 1 << 21), "-0.000001430511474609375"),
    ];
    for (v, s) in table {
        assert_eq!(format_rational(v), *s);
    }
    // 2^−100 has 70 significant digits: p/q.
    let v = BigRational::new(BigInt::one(), BigInt::one() << 100);
    assert_eq!(format_rational(&v), "1/1267650600228229401496703205376");
    // 24 significant digits: decimal; 25: fraction.
    let v = BigRational::new(
        BigInt::parse_bytes(b"123456789012345678901234", 10).unwrap(),
        BigInt::from(10),
    );
    assert_eq!(format_rational(&v), "12345678901234567890123.4");
    let v = BigRational::new(
        BigInt::parse_bytes(b"1234567890123456789012345", 10).unwrap(),
        BigInt::from(10),
    );
    assert_eq!(format_rational(&v), "246913578024691357802469/2");
    // 10^−30: one significant digit.
    let v = BigRational::new(BigInt::one(), BigInt::from(10u32).pow(30));
    assert_eq!(format_rational(&v), format!("0.{}1", "0".repeat(29)));
    // 0.1 as a double is not short.
    assert_eq!(
        format_rational(&rational_from_f64(0.1).unwrap()),
        "3602879701896397/36028797018963968"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn format_parse_round_trip(v in any_rational()) {
        let s = format_rational(&v);
        prop_assert_eq!(parse_rational(&s), Ok(v.clone()), "{}", s);
        // Canonical: the formatted string of the parsed value is the same string.
        prop_assert_eq!(format_rational(&parse_rational(&s).unwrap()), s);
    }

    #[test]
    fn parse_never_panics(s in "[-+0-9./eE xa-z]{0,24}") {
        if let Ok(v) = parse_rational(&s) {
            // Whatever parses round-trips through the canonical form.
            prop_assert_eq!(parse_rational(&format_rational(&v)), Ok(v));
        }
    }

    #[test]
    fn parse_decimal_matches_construction(
        neg in any::<bool>(), int_part in 0u64..1_000_000, frac in 0u32..1000, e in -30i32..30
    ) {
        let s = format!("{}{}.{:03}e{}", if neg { "-" } else { "" }, int_part, frac, e);
        let m = BigRational::from_integer(BigInt::from(int_part * 1000 + u64::from(frac)));
        let ten = BigRational::from_integer(BigInt::from(10));
        let mut want = m * ten.pow(e - 3);
        if neg {
            want = -want;
        }
        prop_assert_eq!(parse_rational(&s), Ok(want));
    }

    #[test]
    fn rational_from_f64_is_exact(x in finite_f64()) {
        let r = rational_from_f64(x).unwrap();
        // An independent conversion and the way back.
        prop_assert_eq!(Some(r.clone()), BigRational::from_float(x));
        prop_assert_eq!(num_traits::ToPrimitive::to_f64(&r), Some(x));
    }

    #[test]
    fn round_dyadic_error_bound(x in finite_f64(), bits in prop_oneof![0u32..=80, Just(1074u32), Just(5000u32), Just(u32::MAX)]) {
        let r = round_dyadic(x, bits).unwrap();
        let exact = rational_from_f64(x).unwrap();
        let b = bits.min(1074);
        let pow = BigRational::from_integer(BigInt::one() << b);
        // A multiple of 2^−b …
        prop_assert!((&r * &pow).is_integer());
        // … within 2^−(b+1) of x.
        let half_ulp = BigRational::new(BigInt::one(), BigInt::one() << (b + 1));
        prop_assert!((&r - &exact).abs() <= half_ulp);
        if b >= 1074 {
            prop_assert_eq!(r, exact);
        }
    }

    #[test]
    fn round_matrix_keeps_symmetry(
        (n, vals, bits) in (1usize..=6).prop_flat_map(|n| (Just(n), proptest::collection::vec(finite_f64(), n * (n + 1) / 2), 0u32..=40))
    ) {
        let a = symmetric_from_upper_vals(n, &vals);
        let r = round_matrix_dyadic(&a, bits).unwrap();
        prop_assert_eq!(transpose(&r).unwrap(), r.clone());
        for i in 0..n {
            for j in 0..n {
                prop_assert_eq!(Some(r[i][j].clone()), round_dyadic(a[i][j], bits));
            }
        }
        // A nearly symmetric input: round_symmetric_dyadic symmetrizes from the upper triangle.
        let mut b = a.clone();
        if n > 1 {
            b[1][0] += 1e-9;
        }
        let s = round_symmetric_dyadic(&b, bits).unwrap();
        prop_assert_eq!(transpose(&s).unwrap(), s.clone());
        prop_assert_eq!(&s, &r);
        let e = symmetric_from_f64(&b).unwrap();
        prop_assert_eq!(transpose(&e).unwrap(), e.clone());
        prop_assert_eq!(e[0][n - 1].clone(), rational_from_f64(a[0][n - 1]).unwrap());
    }
}

#[test]
fn floats_edge_cases() {
    assert_eq!(rational_from_f64(f64::NAN), None);
    assert_eq!(rational_from_f64(f64::INFINITY), None);
    assert_eq!(round_dyadic(f64::NEG_INFINITY, 10), None);
    assert_eq!(rational_from_f64(-0.0), Some(int(0)));
    assert_eq!(
        rational_from_f64(5e-324),
        Some(BigRational::new(BigInt::one(), BigInt::one() << 1074))
    );
    assert_eq!(round_dyadic(0.3, 0), Some(int(0)));
    assert_eq!(round_dyadic(0.5, 0), Some(int(1)));
    assert_eq!(round_dyadic(-0.5, 0), Some(int(-1)));
    assert_eq!(round_dyadic(2.5, 0), Some(int(3)));
    assert_eq!(round_dyadic(0.1, 3), Some(ratio(1, 8)));
    assert_eq!(round_dyadic(1e300, 20), rational_from_f64(1e300));
    assert_eq!(round_dyadic(1e-300, 20), Some(int(0)));
    assert!(matches!(
        round_matrix_dyadic(&[vec![1.0, f64::NAN]], 10),
        Err(MatrixError::NonFinite { row: 0, col: 1, .. })
    ));
    assert!(matches!(
        round_matrix_dyadic(&[vec![1.0, 2.0], vec![1.0]], 10),
        Err(MatrixError::Ragged { row: 1, .. })
    ));
    assert!(matches!(
        round_symmetric_dyadic(&[vec![1.0, 2.0]], 10),
        Err(MatrixError::NotSquare { rows: 1, cols: 2 })
    ));
    // Only the upper triangle is read.
    assert!(symmetric_from_f64(&[vec![1.0, 2.0], vec![f64::NAN, 3.0]]).is_ok());
    // A rectangular matrix rounds entrywise.
    assert_eq!(
        round_matrix_dyadic(&[vec![0.1, 0.2, 0.3]], 2).unwrap(),
        vec![vec![int(0), ratio(1, 4), ratio(1, 4)]]
    );
}

#[test]
fn dense_50_agrees() {
    let a = dense_dyadic(50, 7);
    let order: Vec<usize> = (0..50).collect();
    let l = ldlt_pivots(&a, &order).unwrap();
    assert_eq!(Ok(l), bareiss_pivots(&a, &order));
}

/// `cargo test --release --lib exact::tests::timing_dense_50 -- --ignored --nocapture`
#[test]
#[ignore]
fn timing_dense_50() {
    let a = dense_dyadic(50, 7);
    let order: Vec<usize> = (0..50).collect();
    for _ in 0..3 {
        let t = std::time::Instant::now();
        let l = ldlt_pivots(&a, &order).unwrap();
        let tl = t.elapsed();
        let t = std::time::Instant::now();
        let b = bareiss_pivots(&a, &order).unwrap();
        let tb = t.elapsed();
        assert_eq!(l, b);
        println!("dense 50×50, 20-bit dyadic: ldlt_pivots {tl:?}, bareiss_pivots {tb:?}");
    }
    // How long the pivots get as strings (the checker accepts at most MAX_NUMBER_LEN).
    for n in [25, 50, 100, 150] {
        let a = dense_dyadic(n, 7);
        let order: Vec<usize> = (0..n).collect();
        let t = std::time::Instant::now();
        let p = ldlt_pivots(&a, &order).unwrap();
        let tl = t.elapsed();
        let longest = p.iter().map(|d| format_rational(d).len()).max().unwrap();
        println!("n = {n}: ldlt_pivots {tl:?}, longest pivot string {longest} bytes");
    }
}

#[test]
fn rounded_pivots_prove_a_long_chain_whose_exact_pivots_grow() {
    // A path (tridiagonal) of 200 entries 3 on the diagonal and −1 − 1/(7·k) next to it: the
    // exact pivots are continued fractions whose size grows along the chain; the rounded
    // ones stay on the grid 2^−64.
    let n = 200;
    let mut a = vec![vec![BigRational::zero(); n]; n];
    for i in 0..n {
        a[i][i] = int(3);
        if i + 1 < n {
            let off = -(int(1) + ratio(1, 7 * (i as i64 + 1)));
            a[i][i + 1] = off.clone();
            a[i + 1][i] = off;
        }
    }
    let order: Vec<usize> = (0..n).collect();
    let exact = ldlt_pivots(&a, &order).unwrap();
    let rounded = rounded_pivots(&a, &order, 64).unwrap();
    let len = |q: &BigRational| format_rational(q).len();
    assert!(len(&exact[n - 1]) > 1000, "{}", len(&exact[n - 1]));
    assert!(rounded.iter().all(|p| len(p) <= 45 && p.is_positive()));
    for (e, r) in exact.iter().zip(&rounded) {
        assert!(r <= e, "a rounded pivot is never above the exact one here");
    }
}
