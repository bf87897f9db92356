//! LDLᵀ over ℚ in a given pivot order, the same pivots by fraction-free (Bareiss)
//! elimination over ℤ, and a minimum-degree pivot order.

use super::*;

// ---------------------------------------------------------------------------------------------
// LDLᵀ over ℚ
// ---------------------------------------------------------------------------------------------

/// Result of the elimination core: the pivots, and how many entries were filled in (became
/// non-zero where A' had a structural zero), for tests of the ordering.
pub(super) struct Elimination {
    pub(super) pivots: Vec<BigRational>,
    #[cfg_attr(not(test), allow(dead_code))]
    pub(super) fill: usize,
}

pub(super) enum Stop {
    /// Stop (error) at a zero pivot that is not the last.
    ZeroBeforeLast,
    /// Stop at the first pivot ≤ 0.
    NonPositive,
    /// Stop at a zero pivot that is not the last, or at a pivot whose decimal form
    /// ([`format_rational`]) has more than this many characters.
    ZeroBeforeLastOrLonger(usize),
}

/// True if `format_rational(q)` has more than `max` characters (decided from the bit
/// lengths when they suffice: a b-bit integer has at most ⌊b·log₁₀2⌋ + 1 digits, and a
/// finite decimal p/(2^a·5^b) has at most max(a, b) ≤ bits(denominator) more, besides its
/// sign, "0" and "." — so both printed forms are within numer bits·log₁₀2 + denom bits + 5).
fn longer_than(q: &BigRational, max: usize) -> bool {
    let (pb, db) = (q.numer().bits() as f64, q.denom().bits() as f64);
    if pb * std::f64::consts::LOG10_2 + db + 5.0 < max as f64 {
        return false;
    }
    format_rational(q).len() > max
}

/// Row i of the current Schur complement, entries j ≥ i, as integers over one common
/// denominator: A'_ij = num[j] / den, with den > 0 and gcd(den, num[·]) = 1 (the row in
/// lowest terms). One denominator per row instead of one per entry replaces a gcd per
/// arithmetic operation by a few gcds per row update.
pub(super) struct RationalRow {
    num: BTreeMap<usize, BigInt>,
    den: BigInt,
}

impl RationalRow {
    fn from_sparse(row: BTreeMap<usize, BigRational>) -> Self {
        let den = row
            .values()
            .fold(BigInt::one(), |acc, q| acc.lcm(q.denom()));
        let num = row
            .into_iter()
            .map(|(j, q)| {
                let (p, d) = q.into_raw();
                (j, p * (&den / d))
            })
            .collect();
        RationalRow { num, den }
    }

    /// Divides numerators and denominator by their gcd g (g > 0 as den > 0). A numerator
    /// already divisible by the running g costs a division instead of a gcd.
    fn reduce(&mut self) {
        let mut g = self.den.clone();
        for v in self.num.values() {
            if g.is_one() {
                return;
            }
            if !v.is_multiple_of(&g) {
                g = g.gcd(v);
            }
        }
        if g.is_one() {
            return;
        }
        for v in self.num.values_mut() {
            *v /= &g; // exact
        }
        self.den /= &g; // exact
    }
}

/// Symmetric Gaussian elimination on the sparse upper triangle of A' (right-looking), over ℚ.
///
/// Step k: D_k = A'_kk (current). For i, j > k the Schur complement update is
///   A'_ij ← A'_ij − L_ik·A'_kj,   L_ik = A'_ki / D_k,
/// done for j ≥ i only (the Schur complement stays symmetric, so A'_ik = A'_ki is read from
/// row k) and only for rows with A'_ki ≠ 0 (a zero multiplier changes nothing). With the
/// rows as integers over a common denominator (row k: N_k / c_k, row i: N_i / c_i),
/// L_ik = N_k[i] / N_k[k], and with P = N_k[k]·c_k, β = N_k[i]·c_i:
///   A'_ij − L_ik·A'_kj = N_i[j]/c_i − N_k[i]·N_k[j]/(N_k[k]·c_k)
///                      = (N_i[j]·P − β·N_k[j]) / (c_i·P),
/// after which row i is brought back to lowest terms; P and β are negated together when
/// P < 0 to keep the denominator positive. The pivot D_k = N_k[k]/c_k is then reduced.
/// New non-zeros (fill) can only appear at columns j where A'_kj ≠ 0; with a perfect
/// elimination order (e.g. leaves first on a tree) there are none.
///
/// Returns Err((position, pivot)) at the stop condition.
pub(super) fn ldlt_core(
    rows: SparseUpper<BigRational>,
    stop: Stop,
) -> Result<Elimination, (usize, BigRational)> {
    let mut rows: Vec<RationalRow> = rows.into_iter().map(RationalRow::from_sparse).collect();
    let n = rows.len();
    let mut pivots = Vec::with_capacity(n);
    let mut fill = 0;
    for k in 0..n {
        let RationalRow {
            num: mut n_k,
            den: c_k,
        } = std::mem::replace(
            &mut rows[k],
            RationalRow {
                num: BTreeMap::new(),
                den: BigInt::one(),
            },
        );
        let n_kk = n_k.remove(&k).unwrap_or_else(BigInt::zero);
        let d = BigRational::new(n_kk.clone(), c_k.clone()); // c_k > 0
        let bad = match stop {
            Stop::ZeroBeforeLast => d.is_zero() && k + 1 < n,
            Stop::NonPositive => !d.is_positive(),
            Stop::ZeroBeforeLastOrLonger(max) => (d.is_zero() && k + 1 < n) || longer_than(&d, max),
        };
        if bad {
            return Err((k, d));
        }
        if !n_k.is_empty() {
            // Here D_k ≠ 0: a zero pivot is either reported above or the last one, and the
            // last row has nothing right of the diagonal.
            let mut p = &n_kk * &c_k;
            let negate = p.is_negative();
            if negate {
                p = -p;
            }
            // Entries of row k right of the diagonal, all non-zero, in column order.
            let off: Vec<(usize, BigInt)> = n_k.into_iter().collect();
            for (t, (i, n_ki)) in off.iter().enumerate() {
                let row = &mut rows[*i];
                let mut beta = n_ki * &row.den;
                if negate {
                    beta = -beta;
                }
                if !p.is_one() {
                    for v in row.num.values_mut() {
                        *v *= &p;
                    }
                    row.den *= &p;
                }
                for (j, n_kj) in &off[t..] {
                    let delta = &beta * n_kj;
                    match row.num.entry(*j) {
                        std::collections::btree_map::Entry::Occupied(mut e) => {
                            *e.get_mut() -= delta;
                        }
                        std::collections::btree_map::Entry::Vacant(e) => {
                            fill += 1;
                            e.insert(-delta);
                        }
                    }
                }
                row.num.retain(|_, v| !v.is_zero());
                row.reduce();
            }
        }
        pivots.push(d);
    }
    Ok(Elimination { pivots, fill })
}

pub(super) fn show_rational(q: &BigRational) -> String {
    format_rational(q)
}

/// All pivots D_0, …, D_{n−1} of A' = A[order, order] = L D Lᵀ, by symmetric Gaussian
/// elimination over ℚ without further pivoting — exactly what the checker recomputes for
/// the certificate's `lmi.pivots`.
///
/// Errors: A not square or not exactly symmetric, `order` not a permutation of 0..n, or a
/// zero pivot before the last ([`LdlError::ZeroPivot`]; a zero last pivot is returned).
/// Zero multipliers are skipped, so sparse matrices in a low-fill order (see
/// [`min_degree_order`]) are cheap; on dense matrices [`bareiss_pivots`] is faster.
pub fn ldlt_pivots(a: &[Vec<BigRational>], order: &[usize]) -> Result<Vec<BigRational>, LdlError> {
    let rows = permuted_upper(a, order, show_rational, Clone::clone)?;
    ldlt_core(rows, Stop::ZeroBeforeLast)
        .map(|e| e.pivots)
        .map_err(|(position, _)| LdlError::ZeroPivot {
            position,
            index: order[position],
        })
}

/// [`ldlt_pivots`], but `Ok(None)` as soon as a pivot's decimal form has more than
/// `max_len` characters: the elimination stops there instead of running on with numbers
/// that grow along every chain (a radial feeder of N microgrids has pivots of O(N) times an
/// entry's length, so the full exact elimination would cost O(N²) long multiplications).
pub fn ldlt_pivots_short(
    a: &SymSparse,
    order: &[usize],
    max_len: usize,
) -> Result<Option<Vec<BigRational>>, LdlError> {
    let rows = a.permuted_upper(order)?;
    match ldlt_core(rows, Stop::ZeroBeforeLastOrLonger(max_len)) {
        Ok(e) => Ok(Some(e.pivots)),
        Err((_, d)) if !d.is_zero() => Ok(None),
        Err((position, _)) => Err(LdlError::ZeroPivot {
            position,
            index: order[position],
        }),
    }
}

/// Proves A ≻ 0: runs the elimination of [`ldlt_pivots`] and returns the pivots if every one
/// is > 0 (then A is positive definite, by Sylvester's criterion on A[order, order]).
/// Stops at the first pivot ≤ 0 with [`PdError::NotPositiveDefinite`] (then A is not
/// positive definite: its leading principal minors up to that point are positive and the
/// next is ≤ 0). Other errors: malformed input.
pub fn check_positive_definite(
    a: &[Vec<BigRational>],
    order: &[usize],
) -> Result<Vec<BigRational>, PdError> {
    let rows = permuted_upper(a, order, show_rational, Clone::clone)?;
    ldlt_core(rows, Stop::NonPositive)
        .map(|e| e.pivots)
        .map_err(|(position, pivot)| PdError::NotPositiveDefinite {
            position,
            index: order[position],
            pivot,
        })
}

// ---------------------------------------------------------------------------------------------
// Bareiss over ℤ
// ---------------------------------------------------------------------------------------------

/// Fraction-free (Bareiss) symmetric elimination on the sparse upper triangle of an integer
/// matrix B; returns its leading principal minors Δ_0, …, Δ_{n−1}.
///
/// Invariant: after step k, for i, j > k, b_ij = det B[{0..k, i}, {0..k, j}]
/// (a (k+2)×(k+2) minor); in particular b_kk at step k is Δ_k. The update
///   b_ij ← (b_kk·b_ij − b_ik·b_kj) / Δ_{k−1}        (Δ_{−1} = 1)
/// is Sylvester's determinant identity, and the division is exact. It needs Δ_{k−1} ≠ 0, so
/// it stops at a zero minor before the last. Entries where b_ik = 0 are only rescaled
/// (b_ij ← b_kk·b_ij / Δ_{k−1}); zeros stay zero unless b_ik·b_kj ≠ 0.
///
/// Returns Err(position) at a zero minor before the last.
pub(super) fn bareiss_core(mut rows: SparseUpper<BigInt>) -> Result<Vec<BigInt>, usize> {
    let n = rows.len();
    let mut minors = Vec::with_capacity(n);
    let mut prev = BigInt::one();
    for k in 0..n {
        let mut row_k = std::mem::take(&mut rows[k]);
        let p = row_k.remove(&k).unwrap_or_else(BigInt::zero);
        if p.is_zero() && k + 1 < n {
            return Err(k);
        }
        let off: Vec<(usize, BigInt)> = row_k.into_iter().collect();
        for (i, row_i) in rows.iter_mut().enumerate().skip(k + 1) {
            // b_ik = b_ki (symmetry); position of i among the non-zeros of row k.
            let t = off.partition_point(|(j, _)| *j < i);
            let b_ki = off.get(t).filter(|(j, _)| *j == i).map(|(_, v)| v);
            for v in row_i.values_mut() {
                *v *= &p;
            }
            if let Some(b_ki) = b_ki {
                for (j, b_kj) in &off[t..] {
                    let e = row_i.entry(*j).or_insert_with(BigInt::zero);
                    *e -= b_ki * b_kj;
                }
            }
            if !prev.is_one() {
                for v in row_i.values_mut() {
                    *v /= &prev; // exact (Sylvester)
                }
            }
            row_i.retain(|_, v| !v.is_zero());
        }
        minors.push(p.clone());
        prev = p;
    }
    Ok(minors)
}

/// The leading principal minors Δ_0, …, Δ_{n−1} of B[order, order] for a symmetric integer
/// matrix B (Δ_k = det of the leading (k+1)×(k+1) block), by Bareiss elimination.
///
/// Errors: B not square or not exactly symmetric, `order` not a permutation, or Δ_k = 0 for
/// some k < n−1 ([`LdlError::ZeroPivot`] at the first such k; elimination cannot go on).
pub fn leading_minors_int(a: &[Vec<BigInt>], order: &[usize]) -> Result<Vec<BigInt>, LdlError> {
    let rows = permuted_upper(a, order, BigInt::to_string, Clone::clone)?;
    bareiss_core(rows).map_err(|position| LdlError::ZeroPivot {
        position,
        index: order[position],
    })
}

/// The same pivots as [`ldlt_pivots`], computed fraction-free: A is scaled by the lcm s of
/// its denominators to an integer matrix B = s·A, the leading principal minors Δ_k of
/// B[order, order] are computed by Bareiss elimination, and
/// D_k = Δ_k / (s·Δ_{k−1}) (Δ_{−1} = 1), since the minors of A' are Δ_k / s^(k+1).
/// Agrees exactly with [`ldlt_pivots`], errors included.
pub fn bareiss_pivots(
    a: &[Vec<BigRational>],
    order: &[usize],
) -> Result<Vec<BigRational>, LdlError> {
    let n = symmetric_dim(a, show_rational)?;
    check_order(order, n)?;
    let s = a
        .iter()
        .enumerate()
        .flat_map(|(i, r)| r[i..].iter())
        .fold(BigInt::one(), |acc, q| acc.lcm(q.denom()));
    let to_int = |q: &BigRational| q.numer() * (&s / q.denom());
    let rows = permuted_upper(a, order, show_rational, to_int)?;
    let minors = bareiss_core(rows).map_err(|position| LdlError::ZeroPivot {
        position,
        index: order[position],
    })?;
    let mut pivots = Vec::with_capacity(n);
    let mut prev = BigInt::one();
    for m in minors {
        // prev ≠ 0 here: a zero minor before the last was reported above.
        pivots.push(BigRational::new(m.clone(), &s * &prev));
        prev = m;
    }
    Ok(pivots)
}

// ---------------------------------------------------------------------------------------------
// Ordering
// ---------------------------------------------------------------------------------------------

/// A minimum-degree elimination order for the structural non-zeros of A.
///
/// The graph has an edge i–j (i ≠ j) when `a[i][j]` or `a[j][i]` is non-zero. Repeatedly the
/// vertex of least current degree is eliminated (ties: the smallest index) and its
/// neighbours are joined into a clique (the fill it causes). On a forest this eliminates
/// leaves first and gives no fill at all. The order is only a hint for low fill; any
/// permutation is valid for [`ldlt_pivots`]. Never fails: the dimension is `a.len()`,
/// missing entries of short rows count as zero and columns ≥ `a.len()` are ignored.
pub fn min_degree_order(a: &[Vec<BigRational>]) -> Vec<usize> {
    let n = a.len();
    let mut adj: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); n];
    for (i, row) in a.iter().enumerate() {
        for (j, v) in row.iter().enumerate().take(n) {
            if i != j && !v.is_zero() {
                adj[i].insert(j);
                adj[j].insert(i);
            }
        }
    }
    min_degree_core(adj)
}

/// [`min_degree_order`] of a [`SymSparse`] (the same order for the same pattern), in
/// O(n log n + fill) for a sparse pattern: the vertices are kept in a set ordered by
/// (current degree, index), so each step takes the least one without a scan.
pub fn min_degree_order_sparse(a: &SymSparse) -> Vec<usize> {
    let n = a.dim();
    let adj: Vec<BTreeSet<usize>> = (0..n)
        .map(|i| a.row(i).map(|(j, _)| j).filter(|&j| j != i).collect())
        .collect();
    min_degree_core(adj)
}

/// Minimum-degree elimination on a symmetric adjacency (no self loops): least (degree,
/// index) first, its neighbours joined into a clique.
fn min_degree_core(mut adj: Vec<BTreeSet<usize>>) -> Vec<usize> {
    let n = adj.len();
    let mut queue: BTreeSet<(usize, usize)> = (0..n).map(|i| (adj[i].len(), i)).collect();
    let mut order = Vec::with_capacity(n);
    while let Some((_, v)) = queue.pop_first() {
        order.push(v);
        let nbrs: Vec<usize> = std::mem::take(&mut adj[v]).into_iter().collect();
        for &u in &nbrs {
            queue.remove(&(adj[u].len(), u));
            adj[u].remove(&v);
            for &w in &nbrs {
                if w != u {
                    adj[u].insert(w);
                }
            }
            queue.insert((adj[u].len(), u));
        }
    }
    order
}

// ---------------------------------------------------------------------------------------------

// ---------------------------------------------------------------------------------------------
// Rounded elimination on a dyadic grid
// ---------------------------------------------------------------------------------------------

/// The pivots of the *rounded* elimination of A' = A[order, order] on the grid 2^−B,
/// B = `frac_bits` (certificates/README.md, "Rounded elimination"): what the checker
/// recomputes when the certificate's `lmi.frac_bits` is B. All pivots > 0 prove A ≻ 0, and
/// every number stays near B bits plus the entries' magnitude, however long the elimination
/// (exact LDLᵀ pivots grow by the entries' size at every step of a chain: a 30-microgrid
/// feeder's pivots pass the checker's 2000-character limit).
///
/// In integers n_ij standing for n_ij·2^−B: n_ij = ⌊2^B A'_ij⌋, and each diagonal entry is
/// lowered by the number of non-zero off-diagonal entries of its row (the rounding error
/// A' − Ñ is then diagonally dominant with a non-negative diagonal, so positive
/// semidefinite). At step k, with p = n_kk > 0 and R = {i > k : n_ik ≠ 0}, every n_ij with
/// i, j ∈ R becomes n_ij − ⌈n_ik n_jk / p⌉, and each n_ii, i ∈ R, is lowered by a further
/// |R| − 1 (the same argument for the Schur complement). Stored column-wise and sparse: an
/// order without fill keeps the work linear in the number of non-zeros.
///
/// Errors: malformed input, or the first pivot ≤ 0 ([`PdError::NotPositiveDefinite`], with
/// the rounded pivot; A may still be positive definite, with a margin below the rounding).
pub fn rounded_pivots(
    a: &[Vec<BigRational>],
    order: &[usize],
    frac_bits: u32,
) -> Result<Vec<BigRational>, PdError> {
    square_dim(a).map_err(PdError::Matrix)?;
    let a = SymSparse::from_dense(a).map_err(PdError::Matrix)?;
    rounded_pivots_sparse(&a, order, frac_bits)
}

/// [`rounded_pivots`] of a [`SymSparse`]: the same pivots, in O(nnz + fill) work.
pub fn rounded_pivots_sparse(
    a: &SymSparse,
    order: &[usize],
    frac_bits: u32,
) -> Result<Vec<BigRational>, PdError> {
    let n = a.dim();
    let up = a.permuted_upper(order).map_err(PdError::Matrix)?;
    let grid = BigInt::one() << frac_bits;
    // cols[j]: the entries (i ≥ j) of column j of the lower triangle of Ñ (the upper
    // triangle's row j, transposed).
    let mut cols: Vec<BTreeMap<usize, BigInt>> = vec![BTreeMap::new(); n];
    let mut lower = vec![0usize; n];
    for (j, row) in up.into_iter().enumerate() {
        for (i, q) in row {
            cols[j].insert(i, (q.numer() << frac_bits).div_floor(q.denom()));
            if j < i {
                lower[i] += 1;
                lower[j] += 1;
            }
        }
    }
    for (j, col) in cols.iter_mut().enumerate() {
        *col.entry(j).or_insert_with(BigInt::zero) -= BigInt::from(lower[j]);
    }
    let mut pivots = Vec::with_capacity(n);
    for k in 0..n {
        let col = std::mem::take(&mut cols[k]);
        let p = col.get(&k).cloned().unwrap_or_else(BigInt::zero);
        let pivot = BigRational::new(p.clone(), grid.clone());
        if !p.is_positive() {
            return Err(PdError::NotPositiveDefinite {
                position: k,
                index: order[k],
                pivot,
            });
        }
        pivots.push(pivot);
        let rows: Vec<(usize, BigInt)> = col
            .into_iter()
            .filter(|(i, v)| *i > k && !v.is_zero())
            .collect();
        let extra = BigInt::from(rows.len().saturating_sub(1));
        for (x, (j, njk)) in rows.iter().enumerate() {
            for (i, nik) in &rows[x..] {
                let t = nik * njk;
                let e = cols[*j].entry(*i).or_insert_with(BigInt::zero);
                *e += (-t).div_floor(&p);
                if i == j {
                    *e -= &extra;
                }
            }
        }
    }
    Ok(pivots)
}
