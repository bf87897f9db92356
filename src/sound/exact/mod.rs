//! Exact rationals and exact linear algebra for the producer side.
//!
//! Trust: nothing here is trusted. The network LMI (design §5) is proved by the independent
//! checker, which re-reads every number and redoes the LDLᵀ itself; this module computes the
//! same quantities so that the producer can write the pivot order and the pivots into the
//! certificate (as hints) and can refuse to write a certificate the checker would reject.
//!
//! Contents:
//! - the certificate number syntax (`certificates/README.md`, "Numbers"):
//!   [`parse_rational`] and the canonical [`format_rational`];
//! - exact conversion and dyadic rounding of `f64` ([`rational_from_f64`], [`round_dyadic`],
//!   [`round_matrix_dyadic`], [`round_symmetric_dyadic`], [`symmetric_from_f64`]);
//! - LDLᵀ over ℚ in a given pivot order, exactly as the checker runs it
//!   (`certificates/README.md`, "Network LMI"): [`ldlt_pivots`], [`check_positive_definite`];
//! - the same pivots by fraction-free (Bareiss) elimination over ℤ, a second method that is
//!   much faster on dense matrices: [`bareiss_pivots`], [`leading_minors_int`];
//! - a minimum-degree pivot order for low fill ([`min_degree_order`]) and a few small matrix
//!   helpers.
//!
//! Matrices are `Vec<Vec<_>>` in row-major order. Every public function validates its input
//! and returns an error instead of panicking.
//!
//! The pivots. For a symmetric A and a permutation `order`, let A' = A[order, order] (so
//! `A'[i][j] = A[order[i]][order[j]]`) and let Δ_k be the determinant of its leading
//! (k+1)×(k+1) block, Δ_{−1} = 1. Symmetric Gaussian elimination without pivoting succeeds
//! iff Δ_0, …, Δ_{n−2} ≠ 0, and then A' = L D Lᵀ (L unit lower triangular) with
//! D_k = Δ_k / Δ_{k−1}. Hence A ≻ 0 iff every D_k > 0 (Sylvester's criterion), which is what
//! the certificate's `lmi.pivots` claims.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;

use num_bigint::BigInt;
use num_integer::Integer;
use num_rational::BigRational;
use num_traits::{One, Signed, Zero};

mod ldlt;
mod number;
#[cfg(test)]
mod tests;

pub use ldlt::*;
pub use number::*;

// Errors
// ---------------------------------------------------------------------------------------------

/// A matrix (or pivot order) of the wrong shape or kind.
#[derive(Debug, Clone, PartialEq)]
pub enum MatrixError {
    /// Row `row` has `len` entries where `expected` were required.
    Ragged {
        /// Index of the offending row.
        row: usize,
        /// Its number of entries.
        len: usize,
        /// The required number of entries.
        expected: usize,
    },
    /// A square matrix was required.
    NotSquare {
        /// Number of rows.
        rows: usize,
        /// Number of columns.
        cols: usize,
    },
    /// An exactly symmetric matrix was required, but `a[row][col] ≠ a[col][row]` (row < col);
    /// the two values are given in the certificate number syntax.
    NotSymmetric {
        /// Row of the upper entry.
        row: usize,
        /// Column of the upper entry.
        col: usize,
        /// `a[row][col]`.
        upper: String,
        /// `a[col][row]`.
        lower: String,
    },
    /// The pivot order has `len` entries, the matrix is `n`×`n`.
    OrderLength {
        /// Length of the order.
        len: usize,
        /// Dimension of the matrix.
        n: usize,
    },
    /// `order[position] = index` is not below `n`.
    OrderOutOfRange {
        /// Position in the order.
        position: usize,
        /// The entry found there.
        index: usize,
        /// Dimension of the matrix.
        n: usize,
    },
    /// `order[position] = index` occurred earlier in the order.
    OrderDuplicate {
        /// Position of the repeated entry.
        position: usize,
        /// The repeated index.
        index: usize,
    },
    /// The operands of `op` have incompatible shapes (rows, columns).
    DimensionMismatch {
        /// The operation, e.g. `"mat_mul"`.
        op: &'static str,
        /// Shape of the left operand.
        left: (usize, usize),
        /// Shape of the right operand.
        right: (usize, usize),
    },
    /// Entry (row, col) is NaN or infinite.
    NonFinite {
        /// Row of the entry.
        row: usize,
        /// Column of the entry.
        col: usize,
        /// The entry.
        value: f64,
    },
}

impl fmt::Display for MatrixError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MatrixError::Ragged { row, len, expected } => {
                write!(f, "row {row} has {len} entries, expected {expected}")
            }
            MatrixError::NotSquare { rows, cols } => {
                write!(f, "matrix is {rows}×{cols}, expected a square matrix")
            }
            MatrixError::NotSymmetric {
                row,
                col,
                upper,
                lower,
            } => write!(
                f,
                "matrix is not symmetric: a[{row}][{col}] = {upper} but a[{col}][{row}] = {lower}"
            ),
            MatrixError::OrderLength { len, n } => write!(
                f,
                "pivot order has {len} entries, expected {n} (a permutation of 0..{n})"
            ),
            MatrixError::OrderOutOfRange { position, index, n } => write!(
                f,
                "pivot order: order[{position}] = {index} is out of range 0..{n}"
            ),
            MatrixError::OrderDuplicate { position, index } => {
                write!(f, "pivot order: order[{position}] = {index} is repeated")
            }
            MatrixError::DimensionMismatch { op, left, right } => write!(
                f,
                "{op}: incompatible shapes {}×{} and {}×{}",
                left.0, left.1, right.0, right.1
            ),
            MatrixError::NonFinite { row, col, value } => {
                write!(
                    f,
                    "entry ({row}, {col}) is {value}, expected a finite number"
                )
            }
        }
    }
}

impl std::error::Error for MatrixError {}

/// Why [`ldlt_pivots`], [`bareiss_pivots`] or [`leading_minors_int`] failed.
#[derive(Debug, Clone, PartialEq)]
pub enum LdlError {
    /// Malformed input: not square, not exactly symmetric, or `order` not a permutation.
    Matrix(MatrixError),
    /// Pivot `position` (row/column `index = order[position]` of A) is zero and is not the
    /// last: the leading (position+1)×(position+1) block of A[order, order] is singular, so
    /// elimination without pivoting cannot go on.
    ZeroPivot {
        /// Position in the pivot order.
        position: usize,
        /// The row/column of A, `order[position]`.
        index: usize,
    },
}

impl fmt::Display for LdlError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LdlError::Matrix(e) => e.fmt(f),
            LdlError::ZeroPivot { position, index } => write!(
                f,
                "zero pivot at position {position} (row/column {index}) before the last: \
                 the leading {}×{} block of A[order, order] is singular",
                position + 1,
                position + 1
            ),
        }
    }
}

impl std::error::Error for LdlError {}

impl From<MatrixError> for LdlError {
    fn from(e: MatrixError) -> Self {
        LdlError::Matrix(e)
    }
}

/// Why [`check_positive_definite`] failed.
#[derive(Debug, Clone, PartialEq)]
pub enum PdError {
    /// Malformed input: not square, not exactly symmetric, or `order` not a permutation.
    Matrix(MatrixError),
    /// The first pivot ≤ 0 is at `position` (row/column `index = order[position]` of A):
    /// the matrix is not positive definite.
    NotPositiveDefinite {
        /// Position in the pivot order.
        position: usize,
        /// The row/column of A, `order[position]`.
        index: usize,
        /// The pivot D_position (≤ 0).
        pivot: BigRational,
    },
}

impl fmt::Display for PdError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PdError::Matrix(e) => e.fmt(f),
            PdError::NotPositiveDefinite {
                position,
                index,
                pivot,
            } => write!(
                f,
                "not positive definite: pivot {position} (row/column {index}) is {} ≤ 0",
                format_rational(pivot)
            ),
        }
    }
}

impl std::error::Error for PdError {}

impl From<MatrixError> for PdError {
    fn from(e: MatrixError) -> Self {
        PdError::Matrix(e)
    }
}

// ---------------------------------------------------------------------------------------------
// Validation
// ---------------------------------------------------------------------------------------------

/// (rows, cols) of a rectangular matrix; a matrix with no rows is 0×0.
fn dims<T>(a: &[Vec<T>]) -> Result<(usize, usize), MatrixError> {
    let cols = a.first().map_or(0, Vec::len);
    for (row, r) in a.iter().enumerate() {
        if r.len() != cols {
            return Err(MatrixError::Ragged {
                row,
                len: r.len(),
                expected: cols,
            });
        }
    }
    Ok((a.len(), cols))
}

fn square_dim<T>(a: &[Vec<T>]) -> Result<usize, MatrixError> {
    let n = a.len();
    for (row, r) in a.iter().enumerate() {
        if r.len() != n {
            return Err(if dims(a).is_ok() {
                MatrixError::NotSquare {
                    rows: n,
                    cols: r.len(),
                }
            } else {
                MatrixError::Ragged {
                    row,
                    len: r.len(),
                    expected: n,
                }
            });
        }
    }
    Ok(n)
}

/// Checks that `a` is square and exactly symmetric; returns n.
#[allow(clippy::needless_range_loop)] // compares a[i][j] with a[j][i]
fn symmetric_dim<T: PartialEq>(
    a: &[Vec<T>],
    show: impl Fn(&T) -> String,
) -> Result<usize, MatrixError> {
    let n = square_dim(a)?;
    for i in 0..n {
        for j in i + 1..n {
            if a[i][j] != a[j][i] {
                return Err(MatrixError::NotSymmetric {
                    row: i,
                    col: j,
                    upper: show(&a[i][j]),
                    lower: show(&a[j][i]),
                });
            }
        }
    }
    Ok(n)
}

fn check_order(order: &[usize], n: usize) -> Result<(), MatrixError> {
    if order.len() != n {
        return Err(MatrixError::OrderLength {
            len: order.len(),
            n,
        });
    }
    let mut seen = vec![false; n];
    for (position, &index) in order.iter().enumerate() {
        match seen.get_mut(index) {
            None => return Err(MatrixError::OrderOutOfRange { position, index, n }),
            Some(true) => return Err(MatrixError::OrderDuplicate { position, index }),
            Some(s) => *s = true,
        }
    }
    Ok(())
}

/// The upper triangle of A' = A[order, order] as sparse rows: row i maps j ≥ i to A'_ij ≠ 0.
type SparseUpper<T> = Vec<BTreeMap<usize, T>>;

/// Validates (square, symmetric, permutation) and returns the sparse upper triangle of
/// A[order, order], converting entries with `convert`.
fn permuted_upper<T: PartialEq + Zero, U>(
    a: &[Vec<T>],
    order: &[usize],
    show: impl Fn(&T) -> String,
    convert: impl Fn(&T) -> U,
) -> Result<SparseUpper<U>, MatrixError> {
    let n = symmetric_dim(a, show)?;
    check_order(order, n)?;
    Ok((0..n)
        .map(|i| {
            (i..n)
                .filter_map(|j| {
                    let v = &a[order[i]][order[j]];
                    (!v.is_zero()).then(|| (j, convert(v)))
                })
                .collect()
        })
        .collect())
}

/// A symmetric n×n rational matrix by its non-zero entries: `rows[i]` maps j to A_ij ≠ 0,
/// both triangles stored (A_ij and A_ji are the same number). The network LMI of a network
/// of N nodes has O(N) non-zeros; as dense rows it would need n² numbers (4·10⁶ at
/// N = 1000 microgrids, n = 2000) and every dense pass n² steps.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SymSparse {
    rows: Vec<BTreeMap<usize, BigRational>>,
}

impl SymSparse {
    /// The n×n zero matrix.
    pub fn zeros(n: usize) -> Self {
        SymSparse {
            rows: vec![BTreeMap::new(); n],
        }
    }

    /// The dimension n.
    pub fn dim(&self) -> usize {
        self.rows.len()
    }

    /// Number of stored (non-zero) entries, both triangles.
    pub fn nnz(&self) -> usize {
        self.rows.iter().map(BTreeMap::len).sum()
    }

    /// A_ij (zero if not stored).
    pub fn get(&self, i: usize, j: usize) -> BigRational {
        self.rows
            .get(i)
            .and_then(|r| r.get(&j))
            .cloned()
            .unwrap_or_else(BigRational::zero)
    }

    /// The non-zero entries of row i, (j, A_ij) in increasing j.
    pub fn row(&self, i: usize) -> impl Iterator<Item = (usize, &BigRational)> {
        self.rows[i].iter().map(|(&j, v)| (j, v))
    }

    /// A_ij = A_ji ← A_ij + v (an entry that becomes zero is removed). Panics out of range.
    pub fn add(&mut self, i: usize, j: usize, v: &BigRational) {
        if v.is_zero() {
            return;
        }
        let mut put = |r: usize, c: usize| {
            let e = self.rows[r].entry(c).or_insert_with(BigRational::zero);
            *e += v;
            if e.is_zero() {
                self.rows[r].remove(&c);
            }
        };
        put(i, j);
        if i != j {
            put(j, i);
        }
    }

    /// The sparse matrix of a dense one; `Err` if it is not square or not exactly
    /// symmetric.
    pub fn from_dense(a: &[Vec<BigRational>]) -> Result<Self, MatrixError> {
        let n = symmetric_dim(a, show_rational)?;
        Ok(SymSparse {
            rows: (0..n)
                .map(|i| {
                    (0..n)
                        .filter(|&j| !a[i][j].is_zero())
                        .map(|j| (j, a[i][j].clone()))
                        .collect()
                })
                .collect(),
        })
    }

    /// The dense rows.
    pub fn to_dense(&self) -> Vec<Vec<BigRational>> {
        let n = self.dim();
        (0..n)
            .map(|i| (0..n).map(|j| self.get(i, j)).collect())
            .collect()
    }

    /// −A.
    pub fn neg(&self) -> Self {
        SymSparse {
            rows: self
                .rows
                .iter()
                .map(|r| r.iter().map(|(&j, v)| (j, -v)).collect())
                .collect(),
        }
    }

    /// The sparse upper triangle of A[order, order] (the order validated), in
    /// O(nnz log n).
    fn permuted_upper(&self, order: &[usize]) -> Result<SparseUpper<BigRational>, MatrixError> {
        let n = self.dim();
        check_order(order, n)?;
        let mut pos = vec![0; n];
        for (k, &o) in order.iter().enumerate() {
            pos[o] = k;
        }
        let mut up: SparseUpper<BigRational> = vec![BTreeMap::new(); n];
        for (i, row) in self.rows.iter().enumerate() {
            for (&j, v) in row {
                if pos[i] <= pos[j] {
                    up[pos[i]].insert(pos[j], v.clone());
                }
            }
        }
        Ok(up)
    }
}

// Small helpers
// ---------------------------------------------------------------------------------------------

/// The n×n identity matrix.
pub fn identity(n: usize) -> Vec<Vec<BigRational>> {
    (0..n)
        .map(|i| {
            (0..n)
                .map(|j| {
                    if i == j {
                        BigRational::one()
                    } else {
                        BigRational::zero()
                    }
                })
                .collect()
        })
        .collect()
}

/// Aᵀ. Errors: ragged rows.
pub fn transpose(a: &[Vec<BigRational>]) -> Result<Vec<Vec<BigRational>>, MatrixError> {
    let (rows, cols) = dims(a)?;
    Ok((0..cols)
        .map(|j| (0..rows).map(|i| a[i][j].clone()).collect())
        .collect())
}

/// The product A·B (zero entries of A are skipped). Errors: ragged rows, or the columns of A
/// do not match the rows of B. A matrix with no rows is taken as 0×0.
pub fn mat_mul(
    a: &[Vec<BigRational>],
    b: &[Vec<BigRational>],
) -> Result<Vec<Vec<BigRational>>, MatrixError> {
    let (ar, ac) = dims(a)?;
    let (br, bc) = dims(b)?;
    if ac != br {
        return Err(MatrixError::DimensionMismatch {
            op: "mat_mul",
            left: (ar, ac),
            right: (br, bc),
        });
    }
    let mut out = vec![vec![BigRational::zero(); bc]; ar];
    for (out_row, a_row) in out.iter_mut().zip(a) {
        for (a_ik, b_row) in a_row.iter().zip(b) {
            if a_ik.is_zero() {
                continue;
            }
            for (o, b_kj) in out_row.iter_mut().zip(b_row) {
                if !b_kj.is_zero() {
                    *o += a_ik * b_kj;
                }
            }
        }
    }
    Ok(out)
}

/// The sum A + B. Errors: ragged rows or different shapes.
pub fn add(
    a: &[Vec<BigRational>],
    b: &[Vec<BigRational>],
) -> Result<Vec<Vec<BigRational>>, MatrixError> {
    let (ar, ac) = dims(a)?;
    let (br, bc) = dims(b)?;
    if (ar, ac) != (br, bc) {
        return Err(MatrixError::DimensionMismatch {
            op: "add",
            left: (ar, ac),
            right: (br, bc),
        });
    }
    Ok(a.iter()
        .zip(b)
        .map(|(x, y)| x.iter().zip(y).map(|(p, q)| p + q).collect())
        .collect())
}

/// The product c·A (any shape, ragged rows included).
pub fn scale(c: &BigRational, a: &[Vec<BigRational>]) -> Vec<Vec<BigRational>> {
    a.iter()
        .map(|row| row.iter().map(|x| c * x).collect())
        .collect()
}
