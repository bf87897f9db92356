//! A small modelling layer over the clarabel interior-point solver, for the semidefinite
//! programs netlyap produces (supply-rate matrices, storage functions, the ADMM Z-update).
//!
//! This layer is an *untrusted producer* (design §1, §5): its numbers are rounded to
//! rationals and re-checked exactly later. It must therefore be correct and deterministic,
//! but it is not part of the trusted base.
//!
//! # Modelling
//!
//! An [`Sdp`] owns a set of free scalar decision variables x ∈ ℝⁿ ([`Sdp::var`],
//! [`Sdp::vars`], [`Sdp::sym_matrix`]). Everything else is built from affine expressions
//! [`AffExpr`] (g·x + h, a sparse g) and matrices of them [`AffMat`]:
//!
//! | call | constraint |
//! |---|---|
//! | [`Sdp::eq`]`(e)` | e(x) = 0 |
//! | [`Sdp::nonneg`]`(e)` | e(x) ≥ 0 |
//! | [`Sdp::soc`]`(t, [x₁..x_k])` | ‖(x₁, …, x_k)‖₂ ≤ t |
//! | [`Sdp::frobenius_le`]`(t, X)` | ‖X‖_F ≤ t |
//! | [`Sdp::psd`]`(X)` | X = Xᵀ ⪰ 0 |
//!
//! The objective is `minimize`d:
//! f(x) = ℓ(x) + Σ_k c_k x_{a_k} x_{b_k} + Σ_m ‖X_m(x) − T_m‖_F², where ℓ is set by
//! [`Sdp::minimize`] (each call replaces it) and the quadratic terms accumulate through
//! [`Sdp::add_quadratic`] and [`Sdp::minimize_sq_frobenius_distance`]. The caller is
//! responsible for the quadratic part being convex (its Hessian positive semidefinite);
//! it is not checked.
//!
//! # Clarabel's standard form and how constraints map onto it
//!
//! Clarabel solves
//!
//! ```text
//!     minimise ½ xᵀPx + qᵀx   subject to   Ax + s = b,  s ∈ K = K₁ × … × K_p,
//! ```
//!
//! with P given by its upper triangle. A constraint "e(x) = Gx + h ∈ K_j" is written as the
//! block rows A_j = −G, b_j = h, so that the slack s_j = b_j − A_j x is exactly e(x). The
//! cones are emitted in a fixed order: one `ZeroConeT` with all equalities (in insertion
//! order), one `NonnegativeConeT` with all inequalities, then every `SecondOrderConeT`,
//! then every `PSDTriangleConeT`, each family in insertion order.
//!
//! Constant terms of the objective are not seen by clarabel; they are kept as an offset and
//! added back to [`Solution::primal_obj`] and [`Solution::dual_obj`].
//!
//! # PSD triangle convention (see [`svec_index`])
//!
//! `PSDTriangleConeT(n)` holds the *upper* triangle of a symmetric n×n matrix, column by
//! column, with the off-diagonal entries multiplied by √2:
//!
//! ```text
//!     svec(X) = (X₀₀, √2·X₀₁, X₁₁, √2·X₀₂, √2·X₁₂, X₂₂, …),   entry (i, j), i ≤ j, at j(j+1)/2 + i.
//! ```
//!
//! The √2 makes the map an isometry, ⟨svec X, svec Y⟩ = tr(XY), so the cone is self-dual
//! under the ordinary inner product. [`Sdp::psd`] first checks that X is symmetric as an
//! affine function of x (entry by entry, coefficients and constant, up to
//! [`SYMMETRY_RTOL`] relative to the largest coefficient of X), then stores
//! X_ii and √2·(X_ij + X_ji)/2 (i < j). A 1×1 PSD constraint becomes a nonnegativity row, a
//! 0×0 one is dropped.
//!
//! # Sparsity and chordal decomposition
//!
//! Chordal decomposition is on (clarabel's default, set explicitly here). Clarabel finds the
//! sparsity pattern of each PSD cone from the *structural* nonzeros of the rows of [A b]:
//! an entry of X is a structural zero iff it has no variable and a zero constant. This
//! module never stores a zero coefficient (exact cancellations are dropped from every
//! expression), so a banded LMI reaches clarabel as a banded pattern and is decomposed into
//! small cliques. Measured here (2 cores, `OPENBLAS_NUM_THREADS=1`, test profile): the
//! 40×40 banded Lyapunov LMI of the test `banded_40x40_chordal` solves in 6–12 ms with it
//! and ~3.5 s without (design §10: a banded 60×60 SDP, 4.5 ms against 12 s).
//!
//! # Determinism
//!
//! The same model solved with the same [`SolveOptions`] gives bit-identical results:
//! assembly is ordered (sorted sparse vectors, `BTreeMap`, no hash iteration), clarabel runs
//! single-threaded with the QDLDL factorisation and without a time limit, and verbose
//! output is off by default.
//!
//! **Environment.** Clarabel's SDP path calls LAPACK (OpenBLAS) for the eigen- and
//! Cholesky factorisations of the PSD blocks. Run with `OPENBLAS_NUM_THREADS=1` in the
//! environment (CI sets it): it avoids thread oversubscription under rayon and keeps the
//! BLAS reduction order fixed. This module does not (and must not) call
//! `std::env::set_var`; it is the runtime environment's job.
//!
//! # Errors and outcomes
//!
//! Malformed models are rejected when they are built, with an [`SdpError`]: non-square or
//! non-symmetric PSD input, shape mismatches, non-finite numbers, variables from another
//! [`Sdp`]. [`Sdp::solve`] never fails: the solver's outcome — including infeasibility and
//! numerical trouble — is data, an [`SdpStatus`] in the [`Solution`].

use std::collections::BTreeMap;
use std::fmt;
use std::iter::Sum;
use std::ops::{Add, AddAssign, Deref, Index, Mul, MulAssign, Neg, Sub, SubAssign};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering};

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::DMatrix;

/// Relative tolerance of the symmetry check in [`Sdp::psd`]: X_ij and X_ji may differ, in
/// every coefficient and in the constant, by at most this times the largest absolute
/// coefficient (or constant) of X. It only absorbs floating-point rounding of expressions
/// that are symmetric in exact arithmetic; [`AffMat::congruence`] of an exactly symmetric
/// matrix is exactly symmetric and needs no tolerance at all.
pub const SYMMETRY_RTOL: f64 = 1e-9;

/// Model tag of an expression without variables (a constant).
const NO_MODEL: u64 = 0;
/// Model tag of an expression that combines variables of two different models.
const MIXED_MODEL: u64 = u64::MAX;
/// Source of unique model ids (1, 2, …); ids only tag provenance, they never reach the solver.
static NEXT_MODEL_ID: AtomicU64 = AtomicU64::new(1);

fn join_model(a: u64, b: u64) -> u64 {
    match (a, b) {
        (NO_MODEL, m) | (m, NO_MODEL) => m,
        (a, b) if a == b => a,
        _ => MIXED_MODEL,
    }
}

/// Position of entry (i, j) of a symmetric n×n matrix in clarabel's `PSDTriangleConeT`
/// vector: the upper triangle stored column by column, so for i ≤ j the index is
/// j(j+1)/2 + i (the pair is ordered first, so (j, i) gives the same index). Off-diagonal
/// entries are stored multiplied by √2 (module docs).
pub fn svec_index(i: usize, j: usize) -> usize {
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    j * (j + 1) / 2 + i
}

// ---------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------

/// A malformed model, reported when the constraint or objective term is added.
#[derive(Clone, Debug, PartialEq)]
pub enum SdpError {
    /// A PSD constraint (or trace) was given a non-square matrix.
    NotSquare {
        /// Number of rows.
        rows: usize,
        /// Number of columns.
        cols: usize,
    },
    /// A PSD constraint was given a matrix whose entries (row, col) and (col, row) are
    /// different affine functions; `defect` is the largest coefficient difference.
    NotSymmetric {
        /// Row of the offending entry (row < col).
        row: usize,
        /// Column of the offending entry.
        col: usize,
        /// max |coefficient of X_row,col − coefficient of X_col,row| (constant included).
        defect: f64,
    },
    /// Operand shapes do not fit the operation.
    ShapeMismatch {
        /// The operation, e.g. `"congruence"`.
        op: &'static str,
        /// Shape (rows, cols) of the left operand.
        left: (usize, usize),
        /// Shape (rows, cols) of the right operand.
        right: (usize, usize),
    },
    /// A block layout passed to [`AffMat::blocks`] is ragged or inconsistent.
    BadBlocks(String),
    /// A coefficient, constant or matrix entry is NaN or infinite.
    NonFinite(&'static str),
    /// An expression uses a variable that does not belong to this [`Sdp`] (or mixes
    /// variables of several models).
    ForeignVariable,
}

impl fmt::Display for SdpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SdpError::NotSquare { rows, cols } => {
                write!(f, "matrix is {rows}x{cols}, a square matrix is required")
            }
            SdpError::NotSymmetric { row, col, defect } => write!(
                f,
                "matrix is not symmetric: entries ({row},{col}) and ({col},{row}) differ by {defect:e}"
            ),
            SdpError::ShapeMismatch { op, left, right } => write!(
                f,
                "{op}: incompatible shapes {}x{} and {}x{}",
                left.0, left.1, right.0, right.1
            ),
            SdpError::BadBlocks(msg) => write!(f, "bad block layout: {msg}"),
            SdpError::NonFinite(what) => write!(f, "non-finite number in {what}"),
            SdpError::ForeignVariable => {
                write!(f, "expression uses a variable of a different Sdp model")
            }
        }
    }
}

impl std::error::Error for SdpError {}

// ---------------------------------------------------------------------------------------
// Variables and affine expressions
// ---------------------------------------------------------------------------------------

/// A free scalar decision variable of one [`Sdp`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Var {
    model: u64,
    index: usize,
}

impl Var {
    /// Position of the variable in the solution vector [`Solution::x`].
    pub fn index(&self) -> usize {
        self.index
    }
}

/// An affine expression g·x + h in the variables of one [`Sdp`]: a sparse linear
/// combination (sorted by variable index, no zero coefficients) plus a constant.
///
/// Arithmetic: `+` and `-` between expressions, variables and `f64`, `*` by an `f64`,
/// unary `-`, `+=`, `-=`, `*=` and `Sum`. Coefficients that cancel exactly are removed, so
/// structural sparsity is preserved. Combining variables of two different models is
/// allowed by the operators but rejected (as [`SdpError::ForeignVariable`]) when the
/// expression is used in a constraint or objective.
#[derive(Clone, Debug, Default)]
pub struct AffExpr {
    /// (variable index, coefficient), strictly increasing index, coefficient ≠ 0.
    terms: Vec<(usize, f64)>,
    constant: f64,
    model: u64,
}

/// Equality of the affine functions (coefficients and constant); the model tag is ignored.
impl PartialEq for AffExpr {
    fn eq(&self, other: &Self) -> bool {
        self.constant == other.constant && self.terms == other.terms
    }
}

impl AffExpr {
    /// The zero expression.
    pub fn zero() -> Self {
        Self::default()
    }

    /// The constant expression c.
    pub fn constant(c: f64) -> Self {
        AffExpr {
            terms: Vec::new(),
            constant: c,
            model: NO_MODEL,
        }
    }

    /// The expression coeff·v.
    pub fn term(v: Var, coeff: f64) -> Self {
        let terms = if coeff == 0.0 {
            Vec::new()
        } else {
            vec![(v.index, coeff)]
        };
        AffExpr {
            terms,
            constant: 0.0,
            model: v.model,
        }
    }

    /// The constant part h.
    pub fn constant_part(&self) -> f64 {
        self.constant
    }

    /// The linear part as (variable index, coefficient) pairs, sorted by index, no zeros.
    pub fn terms(&self) -> &[(usize, f64)] {
        &self.terms
    }

    /// True if the expression has no variable (after exact cancellation).
    pub fn is_constant(&self) -> bool {
        self.terms.is_empty()
    }

    /// Σ_k c_k·e_k, computed in one pass (sort and merge). Terms with c_k = 0 are skipped
    /// entirely; coefficients that sum to exactly zero are removed. The summation order is
    /// the order of `items`, so the result is deterministic.
    pub fn lin_comb<'a>(items: impl IntoIterator<Item = (f64, &'a AffExpr)>) -> AffExpr {
        let mut buf: Vec<(usize, f64)> = Vec::new();
        let mut constant = 0.0;
        let mut model = NO_MODEL;
        for (c, e) in items {
            if c == 0.0 {
                continue;
            }
            model = join_model(model, e.model);
            constant += c * e.constant;
            buf.extend(e.terms.iter().map(|&(i, a)| (i, c * a)));
        }
        // Stable: equal indices keep the order of `items`, so the sums below are
        // evaluated in a fixed order.
        buf.sort_by_key(|&(i, _)| i);
        let mut terms: Vec<(usize, f64)> = Vec::with_capacity(buf.len());
        for (i, a) in buf {
            match terms.last_mut() {
                Some(last) if last.0 == i => last.1 += a,
                _ => terms.push((i, a)),
            }
        }
        terms.retain(|&(_, a)| a != 0.0);
        AffExpr {
            terms,
            constant,
            model,
        }
    }

    /// a·self.
    pub fn scale(&self, a: f64) -> AffExpr {
        AffExpr::lin_comb([(a, self)])
    }

    fn is_finite(&self) -> bool {
        self.constant.is_finite() && self.terms.iter().all(|&(_, a)| a.is_finite())
    }

    /// Largest absolute coefficient or constant.
    fn max_abs(&self) -> f64 {
        self.terms
            .iter()
            .fold(self.constant.abs(), |m, &(_, a)| m.max(a.abs()))
    }

    /// Evaluate at x (NaN if an index is out of range).
    fn eval(&self, x: &[f64]) -> f64 {
        self.terms.iter().fold(self.constant, |acc, &(i, a)| {
            acc + a * x.get(i).copied().unwrap_or(f64::NAN)
        })
    }
}

impl From<f64> for AffExpr {
    fn from(c: f64) -> Self {
        AffExpr::constant(c)
    }
}

impl From<Var> for AffExpr {
    fn from(v: Var) -> Self {
        AffExpr::term(v, 1.0)
    }
}

impl From<&AffExpr> for AffExpr {
    fn from(e: &AffExpr) -> Self {
        e.clone()
    }
}

impl<R: Into<AffExpr>> Add<R> for &AffExpr {
    type Output = AffExpr;
    fn add(self, rhs: R) -> AffExpr {
        AffExpr::lin_comb([(1.0, self), (1.0, &rhs.into())])
    }
}

impl<R: Into<AffExpr>> Sub<R> for &AffExpr {
    type Output = AffExpr;
    fn sub(self, rhs: R) -> AffExpr {
        AffExpr::lin_comb([(1.0, self), (-1.0, &rhs.into())])
    }
}

impl<R: Into<AffExpr>> Add<R> for AffExpr {
    type Output = AffExpr;
    fn add(self, rhs: R) -> AffExpr {
        &self + rhs
    }
}

impl<R: Into<AffExpr>> Sub<R> for AffExpr {
    type Output = AffExpr;
    fn sub(self, rhs: R) -> AffExpr {
        &self - rhs
    }
}

impl<R: Into<AffExpr>> Add<R> for Var {
    type Output = AffExpr;
    fn add(self, rhs: R) -> AffExpr {
        AffExpr::from(self) + rhs
    }
}

impl<R: Into<AffExpr>> Sub<R> for Var {
    type Output = AffExpr;
    fn sub(self, rhs: R) -> AffExpr {
        AffExpr::from(self) - rhs
    }
}

impl<R: Into<AffExpr>> AddAssign<R> for AffExpr {
    fn add_assign(&mut self, rhs: R) {
        *self = &*self + rhs;
    }
}

impl<R: Into<AffExpr>> SubAssign<R> for AffExpr {
    fn sub_assign(&mut self, rhs: R) {
        *self = &*self - rhs;
    }
}

impl MulAssign<f64> for AffExpr {
    fn mul_assign(&mut self, a: f64) {
        *self = self.scale(a);
    }
}

impl Mul<f64> for &AffExpr {
    type Output = AffExpr;
    fn mul(self, a: f64) -> AffExpr {
        self.scale(a)
    }
}

impl Mul<f64> for AffExpr {
    type Output = AffExpr;
    fn mul(self, a: f64) -> AffExpr {
        self.scale(a)
    }
}

impl Mul<f64> for Var {
    type Output = AffExpr;
    fn mul(self, a: f64) -> AffExpr {
        AffExpr::term(self, a)
    }
}

impl Neg for &AffExpr {
    type Output = AffExpr;
    fn neg(self) -> AffExpr {
        self.scale(-1.0)
    }
}

impl Neg for AffExpr {
    type Output = AffExpr;
    fn neg(self) -> AffExpr {
        self.scale(-1.0)
    }
}

impl Neg for Var {
    type Output = AffExpr;
    fn neg(self) -> AffExpr {
        AffExpr::term(self, -1.0)
    }
}

macro_rules! f64_lhs_ops {
    ($($t:ty),*) => {$(
        impl Add<$t> for f64 {
            type Output = AffExpr;
            fn add(self, rhs: $t) -> AffExpr {
                AffExpr::from(rhs) + self
            }
        }
        impl Sub<$t> for f64 {
            type Output = AffExpr;
            fn sub(self, rhs: $t) -> AffExpr {
                AffExpr::constant(self) - rhs
            }
        }
        impl Mul<$t> for f64 {
            type Output = AffExpr;
            fn mul(self, rhs: $t) -> AffExpr {
                rhs * self
            }
        }
    )*};
}
f64_lhs_ops!(AffExpr, &AffExpr, Var);

impl Sum for AffExpr {
    fn sum<I: Iterator<Item = AffExpr>>(iter: I) -> AffExpr {
        let items: Vec<AffExpr> = iter.collect();
        AffExpr::lin_comb(items.iter().map(|e| (1.0, e)))
    }
}

impl<'a> Sum<&'a AffExpr> for AffExpr {
    fn sum<I: Iterator<Item = &'a AffExpr>>(iter: I) -> AffExpr {
        AffExpr::lin_comb(iter.map(|e| (1.0, e)))
    }
}

// ---------------------------------------------------------------------------------------
// Matrices of affine expressions
// ---------------------------------------------------------------------------------------

/// A dense rows×cols matrix of [`AffExpr`] (row-major), for LMIs.
///
/// `+`, `-` (binary and unary) and `* f64` are provided as operators; the binary operators
/// panic on a shape mismatch, like nalgebra's. Use [`AffMat::try_add`] /
/// [`AffMat::try_sub`] for a `Result` instead.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct AffMat {
    rows: usize,
    cols: usize,
    data: Vec<AffExpr>,
}

impl AffMat {
    /// The rows×cols zero matrix.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        AffMat {
            rows,
            cols,
            data: vec![AffExpr::zero(); rows * cols],
        }
    }

    /// The n×n identity matrix (constant).
    pub fn identity(n: usize) -> Self {
        Self::from_fn(n, n, |i, j| {
            AffExpr::constant(if i == j { 1.0 } else { 0.0 })
        })
    }

    /// A matrix with entry (i, j) = f(i, j).
    pub fn from_fn(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> AffExpr) -> Self {
        let mut data = Vec::with_capacity(rows * cols);
        for i in 0..rows {
            for j in 0..cols {
                data.push(f(i, j));
            }
        }
        AffMat { rows, cols, data }
    }

    /// The constant matrix m.
    pub fn from_constant(m: &DMatrix<f64>) -> Self {
        Self::from_fn(m.nrows(), m.ncols(), |i, j| AffExpr::constant(m[(i, j)]))
    }

    /// A matrix from its rows; `Err(BadBlocks)` if the rows have different lengths.
    pub fn from_rows(rows: Vec<Vec<AffExpr>>) -> Result<Self, SdpError> {
        let nrows = rows.len();
        let ncols = rows.first().map_or(0, Vec::len);
        if let Some(k) = rows.iter().position(|r| r.len() != ncols) {
            return Err(SdpError::BadBlocks(format!(
                "row {k} has {} entries, row 0 has {ncols}",
                rows[k].len()
            )));
        }
        Ok(AffMat {
            rows: nrows,
            cols: ncols,
            data: rows.into_iter().flatten().collect(),
        })
    }

    /// Number of rows.
    pub fn nrows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn ncols(&self) -> usize {
        self.cols
    }

    /// (rows, cols).
    pub fn shape(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// Entry (i, j), or `None` out of range.
    pub fn get(&self, i: usize, j: usize) -> Option<&AffExpr> {
        if i < self.rows && j < self.cols {
            self.data.get(i * self.cols + j)
        } else {
            None
        }
    }

    /// Replace entry (i, j); returns `false` (and does nothing) out of range.
    pub fn set(&mut self, i: usize, j: usize, e: impl Into<AffExpr>) -> bool {
        if i < self.rows && j < self.cols {
            self.data[i * self.cols + j] = e.into();
            true
        } else {
            false
        }
    }

    fn at(&self, i: usize, j: usize) -> &AffExpr {
        &self.data[i * self.cols + j]
    }

    /// The entries, row-major.
    pub fn entries(&self) -> &[AffExpr] {
        &self.data
    }

    /// Xᵀ.
    pub fn transpose(&self) -> AffMat {
        AffMat::from_fn(self.cols, self.rows, |i, j| self.at(j, i).clone())
    }

    /// a·X.
    pub fn scale(&self, a: f64) -> AffMat {
        AffMat {
            rows: self.rows,
            cols: self.cols,
            data: self.data.iter().map(|e| e.scale(a)).collect(),
        }
    }

    /// X + Y, or `Err(ShapeMismatch)`.
    pub fn try_add(&self, other: &AffMat) -> Result<AffMat, SdpError> {
        self.zip_with(other, "add", 1.0)
    }

    /// X − Y, or `Err(ShapeMismatch)`.
    pub fn try_sub(&self, other: &AffMat) -> Result<AffMat, SdpError> {
        self.zip_with(other, "sub", -1.0)
    }

    fn zip_with(&self, other: &AffMat, op: &'static str, b: f64) -> Result<AffMat, SdpError> {
        if self.shape() != other.shape() {
            return Err(SdpError::ShapeMismatch {
                op,
                left: self.shape(),
                right: other.shape(),
            });
        }
        Ok(AffMat {
            rows: self.rows,
            cols: self.cols,
            data: self
                .data
                .iter()
                .zip(&other.data)
                .map(|(x, y)| AffExpr::lin_comb([(1.0, x), (b, y)]))
                .collect(),
        })
    }

    /// True if X is square and X_ij, X_ji are bitwise the same affine function.
    pub fn is_exactly_symmetric(&self) -> bool {
        self.rows == self.cols
            && (0..self.rows).all(|i| (i + 1..self.cols).all(|j| self.at(i, j) == self.at(j, i)))
    }

    /// L·X for a constant L, or `Err(ShapeMismatch)`.
    pub fn premul(&self, l: &DMatrix<f64>) -> Result<AffMat, SdpError> {
        if l.ncols() != self.rows {
            return Err(SdpError::ShapeMismatch {
                op: "premul",
                left: l.shape(),
                right: self.shape(),
            });
        }
        check_finite_matrix(l, "premul matrix")?;
        Ok(AffMat::from_fn(l.nrows(), self.cols, |i, j| {
            AffExpr::lin_comb((0..self.rows).map(|k| (l[(i, k)], self.at(k, j))))
        }))
    }

    /// X·R for a constant R, or `Err(ShapeMismatch)`.
    pub fn postmul(&self, r: &DMatrix<f64>) -> Result<AffMat, SdpError> {
        if r.nrows() != self.cols {
            return Err(SdpError::ShapeMismatch {
                op: "postmul",
                left: self.shape(),
                right: r.shape(),
            });
        }
        check_finite_matrix(r, "postmul matrix")?;
        Ok(AffMat::from_fn(self.rows, r.ncols(), |i, j| {
            AffExpr::lin_comb((0..self.cols).map(|k| (r[(k, j)], self.at(i, k))))
        }))
    }

    /// The congruence TᵀXT for a square n×n X and a constant n×m T (m×m result).
    ///
    /// Computed as Y = XT, then (TᵀY)_ij = Σ_k T_ki Y_kj, skipping zero entries of T. If X
    /// is exactly symmetric only the upper triangle is computed and mirrored, so the
    /// result is exactly symmetric too (no rounding asymmetry reaches [`Sdp::psd`]).
    pub fn congruence(&self, t: &DMatrix<f64>) -> Result<AffMat, SdpError> {
        if self.rows != self.cols {
            return Err(SdpError::NotSquare {
                rows: self.rows,
                cols: self.cols,
            });
        }
        if t.nrows() != self.rows {
            return Err(SdpError::ShapeMismatch {
                op: "congruence",
                left: self.shape(),
                right: t.shape(),
            });
        }
        let y = self.postmul(t)?;
        let m = t.ncols();
        let entry =
            |i: usize, j: usize| AffExpr::lin_comb((0..self.rows).map(|k| (t[(k, i)], y.at(k, j))));
        if self.is_exactly_symmetric() {
            let mut out = AffMat::zeros(m, m);
            for j in 0..m {
                for i in 0..=j {
                    let e = entry(i, j);
                    out.data[j * m + i] = e.clone();
                    out.data[i * m + j] = e;
                }
            }
            Ok(out)
        } else {
            Ok(AffMat::from_fn(m, m, entry))
        }
    }

    /// tr X, or `Err(NotSquare)`.
    pub fn trace(&self) -> Result<AffExpr, SdpError> {
        if self.rows != self.cols {
            return Err(SdpError::NotSquare {
                rows: self.rows,
                cols: self.cols,
            });
        }
        Ok(AffExpr::lin_comb(
            (0..self.rows).map(|i| (1.0, self.at(i, i))),
        ))
    }

    /// Assemble a block matrix from block rows: every block of block row r has the same
    /// number of rows, every block of block column c the same number of columns, and every
    /// block row has the same number of blocks. An empty layout gives a 0×0 matrix.
    pub fn blocks(layout: &[Vec<AffMat>]) -> Result<AffMat, SdpError> {
        let Some(first) = layout.first() else {
            return Ok(AffMat::zeros(0, 0));
        };
        let nbc = first.len();
        let widths: Vec<usize> = first.iter().map(AffMat::ncols).collect();
        let mut heights = Vec::with_capacity(layout.len());
        for (r, brow) in layout.iter().enumerate() {
            if brow.len() != nbc {
                return Err(SdpError::BadBlocks(format!(
                    "block row {r} has {} blocks, block row 0 has {nbc}",
                    brow.len()
                )));
            }
            let h = brow.first().map_or(0, AffMat::nrows);
            for (c, b) in brow.iter().enumerate() {
                if b.nrows() != h || b.ncols() != widths[c] {
                    return Err(SdpError::BadBlocks(format!(
                        "block ({r},{c}) is {}x{}, expected {h}x{}",
                        b.nrows(),
                        b.ncols(),
                        widths[c]
                    )));
                }
            }
            heights.push(h);
        }
        let rows: usize = heights.iter().sum();
        let cols: usize = widths.iter().sum();
        let mut data = Vec::with_capacity(rows * cols);
        for (brow, &h) in layout.iter().zip(&heights) {
            for i in 0..h {
                for b in brow {
                    data.extend_from_slice(&b.data[i * b.cols..(i + 1) * b.cols]);
                }
            }
        }
        Ok(AffMat { rows, cols, data })
    }

    /// Block-diagonal matrix blkdiag(X₁, …, X_k) (blocks may be rectangular).
    pub fn block_diag(blocks: &[AffMat]) -> AffMat {
        let rows = blocks.iter().map(AffMat::nrows).sum();
        let cols = blocks.iter().map(AffMat::ncols).sum();
        let mut out = AffMat::zeros(rows, cols);
        let (mut r0, mut c0) = (0, 0);
        for b in blocks {
            for i in 0..b.rows {
                for j in 0..b.cols {
                    out.data[(r0 + i) * cols + c0 + j] = b.at(i, j).clone();
                }
            }
            r0 += b.rows;
            c0 += b.cols;
        }
        out
    }

    fn max_abs(&self) -> f64 {
        self.data.iter().fold(0.0, |m, e| m.max(e.max_abs()))
    }
}

/// Entry (i, j). Panics out of range, like slice indexing; see [`AffMat::get`].
impl Index<(usize, usize)> for AffMat {
    type Output = AffExpr;
    fn index(&self, (i, j): (usize, usize)) -> &AffExpr {
        assert!(
            i < self.rows && j < self.cols,
            "AffMat index ({i},{j}) out of range for a {}x{} matrix",
            self.rows,
            self.cols
        );
        self.at(i, j)
    }
}

macro_rules! affmat_binops {
    ($lhs:ty, $rhs:ty) => {
        impl Add<$rhs> for $lhs {
            type Output = AffMat;
            /// Panics on a shape mismatch; see [`AffMat::try_add`].
            fn add(self, rhs: $rhs) -> AffMat {
                match self.try_add(&rhs) {
                    Ok(m) => m,
                    Err(e) => panic!("AffMat + AffMat: {e}"),
                }
            }
        }
        impl Sub<$rhs> for $lhs {
            type Output = AffMat;
            /// Panics on a shape mismatch; see [`AffMat::try_sub`].
            fn sub(self, rhs: $rhs) -> AffMat {
                match self.try_sub(&rhs) {
                    Ok(m) => m,
                    Err(e) => panic!("AffMat - AffMat: {e}"),
                }
            }
        }
    };
}
affmat_binops!(AffMat, AffMat);
affmat_binops!(AffMat, &AffMat);
affmat_binops!(&AffMat, AffMat);
affmat_binops!(&AffMat, &AffMat);

impl Neg for &AffMat {
    type Output = AffMat;
    fn neg(self) -> AffMat {
        self.scale(-1.0)
    }
}

impl Neg for AffMat {
    type Output = AffMat;
    fn neg(self) -> AffMat {
        self.scale(-1.0)
    }
}

impl Mul<f64> for &AffMat {
    type Output = AffMat;
    fn mul(self, a: f64) -> AffMat {
        self.scale(a)
    }
}

impl Mul<f64> for AffMat {
    type Output = AffMat;
    fn mul(self, a: f64) -> AffMat {
        self.scale(a)
    }
}

impl Mul<AffMat> for f64 {
    type Output = AffMat;
    fn mul(self, m: AffMat) -> AffMat {
        m.scale(self)
    }
}

impl Mul<&AffMat> for f64 {
    type Output = AffMat;
    fn mul(self, m: &AffMat) -> AffMat {
        m.scale(self)
    }
}

/// A symmetric n×n matrix of n(n+1)/2 fresh free variables, created by
/// [`Sdp::sym_matrix`]. Entry (i, j) and (j, i) are the same variable. Dereferences to its
/// [`AffMat`].
#[derive(Clone, Debug)]
pub struct SymMat {
    /// Variables in PSD-triangle order: variable of (i, j), i ≤ j, at [`svec_index`]`(i, j)`.
    vars: Vec<Var>,
    mat: AffMat,
}

impl SymMat {
    /// The dimension n.
    pub fn n(&self) -> usize {
        self.mat.rows
    }

    /// The variable of entry (i, j) (= that of (j, i)), or `None` out of range.
    pub fn var(&self, i: usize, j: usize) -> Option<Var> {
        if i < self.n() && j < self.n() {
            self.vars.get(svec_index(i, j)).copied()
        } else {
            None
        }
    }

    /// All n(n+1)/2 variables, upper triangle column by column ([`svec_index`] order).
    pub fn vars(&self) -> &[Var] {
        &self.vars
    }

    /// The matrix of affine expressions.
    pub fn as_mat(&self) -> &AffMat {
        &self.mat
    }

    /// The matrix of affine expressions, by value.
    pub fn into_mat(self) -> AffMat {
        self.mat
    }
}

impl Deref for SymMat {
    type Target = AffMat;
    fn deref(&self) -> &AffMat {
        &self.mat
    }
}

impl From<SymMat> for AffMat {
    fn from(s: SymMat) -> AffMat {
        s.mat
    }
}

fn check_finite_matrix(m: &DMatrix<f64>, what: &'static str) -> Result<(), SdpError> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(SdpError::NonFinite(what))
    }
}

// ---------------------------------------------------------------------------------------
// The model
// ---------------------------------------------------------------------------------------

/// A semidefinite program under construction (module docs for the maths and conventions).
#[derive(Clone, Debug)]
pub struct Sdp {
    id: u64,
    nvars: usize,
    zero_rows: Vec<AffExpr>,
    nonneg_rows: Vec<AffExpr>,
    /// Each cone: (t, x₁, …, x_k), k ≥ 1.
    socs: Vec<Vec<AffExpr>>,
    /// Each cone: (n, svec rows already scaled by √2 off the diagonal), n ≥ 2.
    psds: Vec<(usize, Vec<AffExpr>)>,
    /// Linear objective set by `minimize`.
    objective: AffExpr,
    /// Affine part accumulated by the quadratic terms (linear and constant terms of the
    /// expanded squares).
    quad_affine: AffExpr,
    /// Clarabel's P (objective ½xᵀPx), upper triangle, keyed (column, row), row ≤ column.
    quad: BTreeMap<(usize, usize), f64>,
}

impl Default for Sdp {
    fn default() -> Self {
        Self::new()
    }
}

impl Sdp {
    /// An empty model (no variables, no constraints, objective 0).
    pub fn new() -> Self {
        Sdp {
            id: NEXT_MODEL_ID.fetch_add(1, Ordering::Relaxed),
            nvars: 0,
            zero_rows: Vec::new(),
            nonneg_rows: Vec::new(),
            socs: Vec::new(),
            psds: Vec::new(),
            objective: AffExpr::zero(),
            quad_affine: AffExpr::zero(),
            quad: BTreeMap::new(),
        }
    }

    /// Number of scalar variables so far.
    pub fn num_vars(&self) -> usize {
        self.nvars
    }

    /// A new free scalar variable.
    pub fn var(&mut self) -> Var {
        let v = Var {
            model: self.id,
            index: self.nvars,
        };
        self.nvars += 1;
        v
    }

    /// n new free scalar variables.
    pub fn vars(&mut self, n: usize) -> Vec<Var> {
        (0..n).map(|_| self.var()).collect()
    }

    /// A symmetric n×n matrix of n(n+1)/2 new free variables, created in PSD-triangle
    /// order (upper triangle, column by column).
    pub fn sym_matrix(&mut self, n: usize) -> SymMat {
        let vars = self.vars(n * (n + 1) / 2);
        let mat = AffMat::from_fn(n, n, |i, j| AffExpr::from(vars[svec_index(i, j)]));
        SymMat { vars, mat }
    }

    fn check_expr(&self, e: &AffExpr, what: &'static str) -> Result<(), SdpError> {
        if !(e.model == NO_MODEL || e.model == self.id)
            || e.terms.last().is_some_and(|&(i, _)| i >= self.nvars)
        {
            return Err(SdpError::ForeignVariable);
        }
        if !e.is_finite() {
            return Err(SdpError::NonFinite(what));
        }
        Ok(())
    }

    fn check_var(&self, v: Var) -> Result<(), SdpError> {
        if v.model == self.id && v.index < self.nvars {
            Ok(())
        } else {
            Err(SdpError::ForeignVariable)
        }
    }

    /// The constraint e(x) = 0.
    pub fn eq(&mut self, e: impl Into<AffExpr>) -> Result<(), SdpError> {
        let e = e.into();
        self.check_expr(&e, "eq constraint")?;
        self.zero_rows.push(e);
        Ok(())
    }

    /// The constraint e(x) ≥ 0.
    pub fn nonneg(&mut self, e: impl Into<AffExpr>) -> Result<(), SdpError> {
        let e = e.into();
        self.check_expr(&e, "nonneg constraint")?;
        self.nonneg_rows.push(e);
        Ok(())
    }

    /// The second-order cone constraint ‖(x₁, …, x_k)‖₂ ≤ t (`SecondOrderConeT(k + 1)`
    /// with slack (t, x₁, …, x_k)). With k = 0 it is t ≥ 0.
    pub fn soc(&mut self, t: impl Into<AffExpr>, x: &[AffExpr]) -> Result<(), SdpError> {
        let t = t.into();
        self.check_expr(&t, "soc constraint")?;
        for e in x {
            self.check_expr(e, "soc constraint")?;
        }
        if x.is_empty() {
            self.nonneg_rows.push(t);
        } else {
            let mut cone = Vec::with_capacity(x.len() + 1);
            cone.push(t);
            cone.extend_from_slice(x);
            self.socs.push(cone);
        }
        Ok(())
    }

    /// ‖X‖_F ≤ t, as one second-order cone. If X is exactly symmetric, the cone holds the
    /// diagonal and √2 times the strict upper triangle (the same norm, half the size);
    /// otherwise all entries.
    pub fn frobenius_le(&mut self, t: impl Into<AffExpr>, x: &AffMat) -> Result<(), SdpError> {
        let entries: Vec<AffExpr> = if x.is_exactly_symmetric() {
            let mut v = Vec::with_capacity(x.rows * (x.rows + 1) / 2);
            for j in 0..x.cols {
                for i in 0..=j {
                    let e = x.at(i, j);
                    v.push(if i == j {
                        e.clone()
                    } else {
                        e.scale(std::f64::consts::SQRT_2)
                    });
                }
            }
            v
        } else {
            x.data.clone()
        };
        self.soc(t, &entries)
    }

    /// The LMI X ⪰ 0 for a square, symmetric X (module docs: PSD triangle convention).
    ///
    /// Errors: `NotSquare`; `NotSymmetric` if X_ij and X_ji differ by more than
    /// [`SYMMETRY_RTOL`] times the largest coefficient of X; `NonFinite`;
    /// `ForeignVariable`. Nothing is added on error.
    pub fn psd(&mut self, x: &AffMat) -> Result<(), SdpError> {
        let n = x.rows;
        if x.cols != n {
            return Err(SdpError::NotSquare {
                rows: x.rows,
                cols: x.cols,
            });
        }
        for e in &x.data {
            self.check_expr(e, "psd constraint")?;
        }
        let tol = SYMMETRY_RTOL * x.max_abs();
        for j in 0..n {
            for i in 0..j {
                let (a, b) = (x.at(i, j), x.at(j, i));
                if a != b {
                    let defect = AffExpr::lin_comb([(1.0, a), (-1.0, b)]).max_abs();
                    if defect > tol {
                        return Err(SdpError::NotSymmetric {
                            row: i,
                            col: j,
                            defect,
                        });
                    }
                }
            }
        }
        match n {
            0 => {}
            1 => self.nonneg_rows.push(x.at(0, 0).clone()),
            _ => {
                let mut rows = Vec::with_capacity(n * (n + 1) / 2);
                for j in 0..n {
                    for i in 0..=j {
                        let (a, b) = (x.at(i, j), x.at(j, i));
                        rows.push(if i == j {
                            a.clone()
                        } else if a == b {
                            a.scale(std::f64::consts::SQRT_2)
                        } else {
                            // √2·(a + b)/2
                            AffExpr::lin_comb([
                                (std::f64::consts::FRAC_1_SQRT_2, a),
                                (std::f64::consts::FRAC_1_SQRT_2, b),
                            ])
                        });
                    }
                }
                debug_assert_eq!(rows.len(), svec_index(n - 1, n - 1) + 1);
                self.psds.push((n, rows));
            }
        }
        Ok(())
    }

    /// Set the linear part of the objective to e (replacing a previous `minimize`; the
    /// quadratic terms are kept). The constant of e is reported in the objective values.
    pub fn minimize(&mut self, e: impl Into<AffExpr>) -> Result<(), SdpError> {
        let e = e.into();
        self.check_expr(&e, "objective")?;
        self.objective = e;
        Ok(())
    }

    /// Add coeff·a·b to the objective (a = b allowed: coeff·a²). Maps to clarabel's P
    /// (objective ½xᵀPx, upper triangle): P_ab = P_ba += coeff for a ≠ b, P_aa += 2·coeff.
    /// The total quadratic part must be convex; that is not checked.
    pub fn add_quadratic(&mut self, a: Var, b: Var, coeff: f64) -> Result<(), SdpError> {
        self.check_var(a)?;
        self.check_var(b)?;
        if !coeff.is_finite() {
            return Err(SdpError::NonFinite("add_quadratic coefficient"));
        }
        let (r, c) = if a.index <= b.index {
            (a.index, b.index)
        } else {
            (b.index, a.index)
        };
        let p = if r == c { 2.0 * coeff } else { coeff };
        *self.quad.entry((c, r)).or_insert(0.0) += p;
        Ok(())
    }

    /// Add ‖X − T‖_F² = Σ_ij (X_ij − T_ij)² to the objective (call once per block for the
    /// ADMM Z-update Σ_i ‖Z_i − (R_i + S_i)‖_F²). Every entry of X counts, so for a
    /// symmetric X the off-diagonal pairs count twice, as in the Frobenius norm.
    ///
    /// Encoding: the quadratic P, not an epigraph cone. Each entry e = g·x + c − T_ij
    /// contributes e² = xᵀggᵀx + 2(c − T_ij)gᵀx + (c − T_ij)², i.e. P += 2ggᵀ, q +=
    /// 2(c − T_ij)g and a constant. For X from [`Sdp::sym_matrix`] P is diagonal. Squares of
    /// several calls add up exactly (an SOC epigraph ‖X − T‖_F ≤ t would minimise the
    /// norm, not its square, and sums of norms are a different problem; a rotated cone
    /// would add a cone and rows), and clarabel handles a quadratic objective natively.
    pub fn minimize_sq_frobenius_distance(
        &mut self,
        x: &AffMat,
        target: &DMatrix<f64>,
    ) -> Result<(), SdpError> {
        if x.shape() != target.shape() {
            return Err(SdpError::ShapeMismatch {
                op: "minimize_sq_frobenius_distance",
                left: x.shape(),
                right: target.shape(),
            });
        }
        check_finite_matrix(target, "frobenius distance target")?;
        for e in &x.data {
            self.check_expr(e, "frobenius distance objective")?;
        }
        // Contributions are collected first and merged only if all are finite, so a
        // failed call leaves the model unchanged.
        let mut quad: Vec<((usize, usize), f64)> = Vec::new();
        let mut affine: Vec<AffExpr> = Vec::with_capacity(x.data.len() + 2);
        affine.push(self.quad_affine.clone());
        let mut constant = 0.0;
        for i in 0..x.rows {
            for j in 0..x.cols {
                let e = x.at(i, j);
                let c = e.constant - target[(i, j)];
                for (p, &(ip, gp)) in e.terms.iter().enumerate() {
                    for &(iq, gq) in &e.terms[p..] {
                        // ip ≤ iq (terms are sorted): upper-triangle entry (row ip, col iq).
                        quad.push(((iq, ip), 2.0 * gp * gq));
                    }
                }
                let mut lin = e.clone();
                lin.constant = 0.0;
                affine.push(lin.scale(2.0 * c));
                constant += c * c;
            }
        }
        affine.push(AffExpr::constant(constant));
        let quad_affine = AffExpr::lin_comb(affine.iter().map(|e| (1.0, e)));
        if !quad_affine.is_finite() || quad.iter().any(|(_, v)| !v.is_finite()) {
            return Err(SdpError::NonFinite("frobenius distance objective"));
        }
        for (key, v) in quad {
            *self.quad.entry(key).or_insert(0.0) += v;
        }
        self.quad_affine = quad_affine;
        Ok(())
    }

    /// Build clarabel's (P, q, A, b, cones) and the objective offset.
    fn assemble(&self) -> Assembled {
        let n = self.nvars;
        // Objective.
        let lin = AffExpr::lin_comb([(1.0, &self.objective), (1.0, &self.quad_affine)]);
        let mut q = vec![0.0; n];
        for &(i, a) in &lin.terms {
            q[i] = a;
        }
        let mut p_colptr = vec![0usize; n + 1];
        let mut p_rowval = Vec::with_capacity(self.quad.len());
        let mut p_nzval = Vec::with_capacity(self.quad.len());
        for (&(c, r), &v) in &self.quad {
            if v != 0.0 {
                p_colptr[c + 1] += 1;
                p_rowval.push(r);
                p_nzval.push(v);
            }
        }
        for c in 0..n {
            p_colptr[c + 1] += p_colptr[c];
        }
        let p = CscMatrix::new(n, n, p_colptr, p_rowval, p_nzval);

        // Constraint rows, in cone order.
        let mut rows: Vec<&AffExpr> = Vec::new();
        let mut cones = Vec::new();
        if !self.zero_rows.is_empty() {
            rows.extend(&self.zero_rows);
            cones.push(SupportedConeT::ZeroConeT(self.zero_rows.len()));
        }
        if !self.nonneg_rows.is_empty() {
            rows.extend(&self.nonneg_rows);
            cones.push(SupportedConeT::NonnegativeConeT(self.nonneg_rows.len()));
        }
        for cone in &self.socs {
            rows.extend(cone);
            cones.push(SupportedConeT::SecondOrderConeT(cone.len()));
        }
        for (dim, svec) in &self.psds {
            rows.extend(svec);
            cones.push(SupportedConeT::PSDTriangleConeT(*dim));
        }
        // s = e(x) = g·x + h  ⇔  A row = −g, b = h.
        let m = rows.len();
        let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
        let mut b = Vec::with_capacity(m);
        for (r, e) in rows.iter().enumerate() {
            for &(i, a) in &e.terms {
                cols[i].push((r, -a)); // rows visited in increasing order: sorted columns
            }
            b.push(e.constant);
        }
        let nnz = cols.iter().map(Vec::len).sum();
        let mut colptr = Vec::with_capacity(n + 1);
        let mut rowval = Vec::with_capacity(nnz);
        let mut nzval = Vec::with_capacity(nnz);
        colptr.push(0);
        for col in cols {
            for (r, v) in col {
                rowval.push(r);
                nzval.push(v);
            }
            colptr.push(rowval.len());
        }
        let a = CscMatrix::new(m, n, colptr, rowval, nzval);
        Assembled {
            p,
            q,
            a,
            b,
            cones,
            offset: lin.constant,
        }
    }

    /// Solve with clarabel. Never fails: every outcome (including invalid `opts`, which
    /// gives `SdpStatus::Other`, and a solver panic, caught and reported as `Other`) is
    /// reported in the returned [`Solution`]'s status.
    ///
    /// Settings: verbose as in `opts` (off by default), `max_iter` and tolerances from
    /// `opts`, no time limit, one thread, QDLDL, chordal decomposition on, other settings
    /// clarabel's defaults.
    pub fn solve(&self, opts: &SolveOptions) -> Solution {
        let n = self.nvars;
        let failed = |status: SdpStatus| Solution {
            status,
            x: vec![f64::NAN; n],
            primal_obj: f64::NAN,
            dual_obj: f64::NAN,
            iterations: 0,
            model: self.id,
        };
        if let Err(msg) = opts.validate() {
            return failed(SdpStatus::Other(format!("invalid SolveOptions: {msg}")));
        }
        let settings = DefaultSettingsBuilder::<f64>::default()
            .verbose(opts.verbose)
            .max_iter(opts.max_iter)
            .tol_gap_abs(opts.tol_gap_abs)
            .tol_gap_rel(opts.tol_gap_rel)
            .tol_feas(opts.tol_feas)
            .tol_infeas_abs(opts.tol_infeas_abs)
            .tol_infeas_rel(opts.tol_infeas_rel)
            .time_limit(f64::INFINITY)
            .max_threads(1)
            .direct_solve_method("qdldl".to_string())
            .chordal_decomposition_enable(true)
            .build();
        let settings = match settings {
            Ok(s) => s,
            Err(e) => return failed(SdpStatus::Other(format!("clarabel settings: {e}"))),
        };
        let prob = self.assemble();
        let run = catch_unwind(AssertUnwindSafe(|| {
            let mut solver =
                DefaultSolver::new(&prob.p, &prob.q, &prob.a, &prob.b, &prob.cones, settings)?;
            solver.solve();
            let s = &solver.solution;
            Ok::<_, clarabel::solver::SolverError>((
                s.status,
                s.x.clone(),
                s.obj_val,
                s.obj_val_dual,
                s.iterations,
            ))
        }));
        match run {
            Ok(Ok((status, x, obj, dual, iterations))) => Solution {
                status: SdpStatus::from(status),
                x,
                primal_obj: obj + prob.offset,
                dual_obj: dual + prob.offset,
                iterations,
                model: self.id,
            },
            Ok(Err(e)) => failed(SdpStatus::Other(format!("clarabel setup: {e}"))),
            Err(panic) => {
                let msg = panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                failed(SdpStatus::Other(format!("clarabel panicked: {msg}")))
            }
        }
    }
}

struct Assembled {
    p: CscMatrix<f64>,
    q: Vec<f64>,
    a: CscMatrix<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
    offset: f64,
}

// ---------------------------------------------------------------------------------------
// Options and results
// ---------------------------------------------------------------------------------------

/// Solver options (clarabel's names; the defaults are clarabel's, with `max_iter` 200).
#[derive(Clone, Debug, PartialEq)]
pub struct SolveOptions {
    /// Maximum number of interior-point iterations (default 200).
    pub max_iter: u32,
    /// Absolute duality-gap tolerance (default 1e-8).
    pub tol_gap_abs: f64,
    /// Relative duality-gap tolerance (default 1e-8).
    pub tol_gap_rel: f64,
    /// Primal and dual feasibility tolerance (default 1e-8).
    pub tol_feas: f64,
    /// Absolute infeasibility-certificate tolerance (default 1e-8).
    pub tol_infeas_abs: f64,
    /// Relative infeasibility-certificate tolerance (default 1e-8).
    pub tol_infeas_rel: f64,
    /// Print clarabel's iteration log to stdout (default false).
    pub verbose: bool,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            max_iter: 200,
            tol_gap_abs: 1e-8,
            tol_gap_rel: 1e-8,
            tol_feas: 1e-8,
            tol_infeas_abs: 1e-8,
            tol_infeas_rel: 1e-8,
            verbose: false,
        }
    }
}

impl SolveOptions {
    fn validate(&self) -> Result<(), String> {
        let tols = [
            ("tol_gap_abs", self.tol_gap_abs),
            ("tol_gap_rel", self.tol_gap_rel),
            ("tol_feas", self.tol_feas),
            ("tol_infeas_abs", self.tol_infeas_abs),
            ("tol_infeas_rel", self.tol_infeas_rel),
        ];
        for (name, v) in tols {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v} must be finite and positive"));
            }
        }
        Ok(())
    }
}

/// The solver's outcome. Outcomes are data, not errors (as in Clarabel.rs).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SdpStatus {
    /// Solved to the requested tolerances.
    Solved,
    /// Solved to clarabel's reduced tolerances only.
    AlmostSolved,
    /// The constraints are infeasible (a dual certificate was found).
    PrimalInfeasible,
    /// The objective is unbounded below (a primal certificate was found).
    DualInfeasible,
    /// Primal infeasible, certificate to reduced tolerances only.
    AlmostPrimalInfeasible,
    /// Dual infeasible, certificate to reduced tolerances only.
    AlmostDualInfeasible,
    /// The iteration limit was reached first.
    MaxIterations,
    /// Clarabel stopped on a numerical error.
    NumericalError,
    /// Anything else (insufficient progress, invalid options, setup failure, …), described.
    Other(String),
}

impl SdpStatus {
    /// `Solved` or `AlmostSolved`: [`Solution::x`] is a (near-)optimal point.
    pub fn is_solved(&self) -> bool {
        matches!(self, SdpStatus::Solved | SdpStatus::AlmostSolved)
    }
}

impl From<SolverStatus> for SdpStatus {
    fn from(s: SolverStatus) -> Self {
        match s {
            SolverStatus::Solved => SdpStatus::Solved,
            SolverStatus::AlmostSolved => SdpStatus::AlmostSolved,
            SolverStatus::PrimalInfeasible => SdpStatus::PrimalInfeasible,
            SolverStatus::DualInfeasible => SdpStatus::DualInfeasible,
            SolverStatus::AlmostPrimalInfeasible => SdpStatus::AlmostPrimalInfeasible,
            SolverStatus::AlmostDualInfeasible => SdpStatus::AlmostDualInfeasible,
            SolverStatus::MaxIterations => SdpStatus::MaxIterations,
            SolverStatus::NumericalError => SdpStatus::NumericalError,
            other => SdpStatus::Other(format!("{other:?}")),
        }
    }
}

/// The result of [`Sdp::solve`].
#[derive(Clone, Debug)]
pub struct Solution {
    /// The outcome.
    pub status: SdpStatus,
    /// The variables, indexed by [`Var::index`]. Meaningful when `status.is_solved()`;
    /// for infeasibility it is whatever clarabel returns; NaN if clarabel did not run.
    pub x: Vec<f64>,
    /// Primal objective, constants included (NaN when infeasible or not run).
    pub primal_obj: f64,
    /// Dual objective, constants included (NaN when infeasible or not run).
    pub dual_obj: f64,
    /// Interior-point iterations.
    pub iterations: u32,
    model: u64,
}

impl Solution {
    /// The value of e at [`Solution::x`]; NaN if e uses variables of another model.
    pub fn value(&self, e: &AffExpr) -> f64 {
        if e.model == NO_MODEL || e.model == self.model {
            e.eval(&self.x)
        } else {
            f64::NAN
        }
    }

    /// The value of a variable (NaN if it belongs to another model).
    pub fn var_value(&self, v: Var) -> f64 {
        if v.model == self.model {
            self.x.get(v.index).copied().unwrap_or(f64::NAN)
        } else {
            f64::NAN
        }
    }

    /// The value of X at [`Solution::x`], entry by entry as [`Solution::value`].
    pub fn matrix(&self, m: &AffMat) -> DMatrix<f64> {
        DMatrix::from_fn(m.rows, m.cols, |i, j| self.value(m.at(i, j)))
    }
}

// ---------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    fn opts() -> SolveOptions {
        SolveOptions::default()
    }

    fn min_eig(m: &DMatrix<f64>) -> f64 {
        let s = (m + m.transpose()) * 0.5;
        s.symmetric_eigenvalues().min()
    }

    fn max_eig(m: &DMatrix<f64>) -> f64 {
        let s = (m + m.transpose()) * 0.5;
        s.symmetric_eigenvalues().max()
    }

    fn c(v: f64) -> AffExpr {
        AffExpr::constant(v)
    }

    #[test]
    fn svec_layout() {
        // Upper triangle, column-major.
        let order: Vec<(usize, usize)> =
            (0..3).flat_map(|j| (0..=j).map(move |i| (i, j))).collect();
        for (k, &(i, j)) in order.iter().enumerate() {
            assert_eq!(svec_index(i, j), k);
            assert_eq!(svec_index(j, i), k);
        }
    }

    /// (a) min t s.t. [[t, 1], [1, t]] ⪰ 0 → t = 1 (tests the √2 off-diagonal scaling).
    #[test]
    fn a_two_by_two_lmi() {
        let mut sdp = Sdp::new();
        let t = sdp.var();
        let m = AffMat::from_rows(vec![vec![t.into(), c(1.0)], vec![c(1.0), t.into()]]).unwrap();
        sdp.psd(&m).unwrap();
        sdp.minimize(t).unwrap();
        let sol = sdp.solve(&opts());
        assert_eq!(sol.status, SdpStatus::Solved);
        assert!(
            (sol.var_value(t) - 1.0).abs() < 1e-7,
            "{}",
            sol.var_value(t)
        );
        assert!((sol.primal_obj - 1.0).abs() < 1e-7);
        assert!((sol.dual_obj - 1.0).abs() < 1e-7);
    }

    /// (b) Lyapunov: P ⪰ I, AᵀP + PA ⪯ −I for a Hurwitz A, verified by eigenvalues.
    #[test]
    fn b_lyapunov() {
        #[rustfmt::skip]
        let a = DMatrix::from_row_slice(3, 3, &[
            -1.0,  2.0,  0.0,
             0.0, -2.0,  1.0,
             0.5,  0.0, -3.0,
        ]);
        let eigs = a.complex_eigenvalues();
        assert!(
            eigs.iter().all(|z| z.re < 0.0),
            "A must be Hurwitz: {eigs:?}"
        );

        let mut sdp = Sdp::new();
        let p = sdp.sym_matrix(3);
        let lyap = p.premul(&a.transpose()).unwrap() + p.postmul(&a).unwrap();
        sdp.psd(&(&*p - AffMat::identity(3))).unwrap();
        sdp.psd(&(-&lyap - AffMat::identity(3))).unwrap();
        sdp.minimize(p.trace().unwrap()).unwrap();
        let sol = sdp.solve(&opts());
        assert_eq!(sol.status, SdpStatus::Solved);

        let pv = sol.matrix(&p);
        assert_eq!(pv, pv.transpose());
        let lyap_v = a.transpose() * &pv + &pv * &a;
        assert!((sol.matrix(&lyap) - &lyap_v).abs().max() < 1e-9);
        assert!(min_eig(&pv) >= 1.0 - 1e-6, "λmin(P) = {}", min_eig(&pv));
        assert!(
            max_eig(&lyap_v) <= -1.0 + 1e-6,
            "λmax(AᵀP+PA) = {}",
            max_eig(&lyap_v)
        );
    }

    /// (c) max s s.t. M − sI ⪰ 0 → λmin(M).
    #[test]
    fn c_max_lambda_min() {
        #[rustfmt::skip]
        let m = DMatrix::from_row_slice(4, 4, &[
             4.0,  1.0, -2.0,  0.5,
             1.0,  3.0,  0.7, -1.0,
            -2.0,  0.7,  1.0,  0.3,
             0.5, -1.0,  0.3,  2.0,
        ]);
        let mut sdp = Sdp::new();
        let s = sdp.var();
        let lmi = AffMat::from_fn(
            4,
            4,
            |i, j| {
                if i == j {
                    m[(i, j)] - s
                } else {
                    c(m[(i, j)])
                }
            },
        );
        sdp.psd(&lmi).unwrap();
        sdp.minimize(-s).unwrap();
        let sol = sdp.solve(&opts());
        assert_eq!(sol.status, SdpStatus::Solved);
        let expect = m.clone().symmetric_eigen().eigenvalues.min();
        assert!(
            (sol.var_value(s) - expect).abs() < 1e-6,
            "{} vs {expect}",
            sol.var_value(s)
        );
    }

    /// (d) X ⪰ I and −I − X ⪰ 0 is infeasible.
    #[test]
    fn d_infeasible_lmi() {
        let mut sdp = Sdp::new();
        let x = sdp.sym_matrix(3);
        sdp.psd(&(&*x - AffMat::identity(3))).unwrap();
        sdp.psd(&(-AffMat::identity(3) - &*x)).unwrap();
        sdp.minimize(x.trace().unwrap()).unwrap();
        let sol = sdp.solve(&opts());
        assert_eq!(sol.status, SdpStatus::PrimalInfeasible);
        assert!(sol.primal_obj.is_nan());
    }

    /// (e) min t s.t. ‖(3, 4)‖ ≤ t → 5, with constant and with variable cone entries.
    #[test]
    fn e_soc() {
        let mut sdp = Sdp::new();
        let t = sdp.var();
        sdp.soc(t, &[c(3.0), c(4.0)]).unwrap();
        sdp.minimize(t).unwrap();
        let sol = sdp.solve(&opts());
        assert_eq!(sol.status, SdpStatus::Solved);
        assert!((sol.var_value(t) - 5.0).abs() < 1e-7);

        let mut sdp = Sdp::new();
        let t = sdp.var();
        let y = sdp.vars(2);
        sdp.eq(y[0] - 3.0).unwrap();
        sdp.eq(y[1] + 4.0).unwrap();
        sdp.soc(t, &[y[0].into(), y[1].into()]).unwrap();
        sdp.minimize(t).unwrap();
        let sol = sdp.solve(&opts());
        assert_eq!(sol.status, SdpStatus::Solved);
        assert!((sol.var_value(t) - 5.0).abs() < 1e-7);
        assert!((sol.var_value(y[1]) + 4.0).abs() < 1e-7);
    }

    fn indefinite_target() -> DMatrix<f64> {
        #[rustfmt::skip]
        let t = DMatrix::from_row_slice(4, 4, &[
             1.0,  2.0,  0.0, -1.0,
             2.0, -1.0,  0.5,  0.0,
             0.0,  0.5, -2.0,  1.5,
            -1.0,  0.0,  1.5,  0.5,
        ]);
        t
    }

    /// Nearest PSD matrix to T in Frobenius norm: clip the negative eigenvalues.
    fn clip(t: &DMatrix<f64>) -> (DMatrix<f64>, f64) {
        let e = t.clone().symmetric_eigen();
        let lam = e.eigenvalues.map(|l| l.max(0.0));
        let x = &e.eigenvectors * DMatrix::from_diagonal(&lam) * e.eigenvectors.transpose();
        let dist2 = e.eigenvalues.iter().map(|l| l.min(0.0).powi(2)).sum();
        (x, dist2)
    }

    /// (f) min ‖X − T‖_F² over X ⪰ 0 (quadratic objective), and the same via the
    /// `frobenius_le` epigraph.
    #[test]
    fn f_nearest_psd() {
        let t = indefinite_target();
        let (expect, dist2) = clip(&t);
        assert!(min_eig(&t) < -1.0, "target must be indefinite");

        let mut sdp = Sdp::new();
        let x = sdp.sym_matrix(4);
        sdp.psd(&x).unwrap();
        sdp.minimize_sq_frobenius_distance(&x, &t).unwrap();
        let sol = sdp.solve(&opts());
        assert_eq!(sol.status, SdpStatus::Solved);
        let xv = sol.matrix(&x);
        println!("squared form: |X - X*| = {:e}", (&xv - &expect).abs().max());
        assert!((&xv - &expect).abs().max() < 1e-6, "{xv} vs {expect}");
        assert!(
            (sol.primal_obj - dist2).abs() < 1e-6,
            "{} vs {dist2}",
            sol.primal_obj
        );

        // Epigraph form: min s s.t. ‖X − T‖_F ≤ s, X ⪰ 0.
        let mut sdp = Sdp::new();
        let x = sdp.sym_matrix(4);
        let s = sdp.var();
        sdp.psd(&x).unwrap();
        sdp.frobenius_le(s, &(&*x - AffMat::from_constant(&t)))
            .unwrap();
        sdp.minimize(s).unwrap();
        let sol = sdp.solve(&opts());
        assert_eq!(sol.status, SdpStatus::Solved);
        // The norm is only first-order sharp along the optimal face, so an objective gap
        // of ~1e-8 leaves X accurate to ~√(gap·dist) ≈ 3e-5 only (measured); the squared
        // form above reaches 1e-6 on X. This is why the distance objective uses P.
        let err = (sol.matrix(&x) - &expect).abs().max();
        assert!(err < 1e-4, "{err:e}");
        assert!((sol.var_value(s) - dist2.sqrt()).abs() < 1e-7);

        // Non-symmetric argument (all entries in the cone): ‖[x − 1, 2x]‖ ≤ s.
        let mut sdp = Sdp::new();
        let (x, s) = (sdp.var(), sdp.var());
        let m = AffMat::from_rows(vec![vec![x - 1.0, x * 2.0]]).unwrap();
        sdp.frobenius_le(s, &m).unwrap();
        sdp.minimize(s).unwrap();
        let sol = sdp.solve(&opts());
        assert_eq!(sol.status, SdpStatus::Solved);
        assert!((sol.var_value(x) - 0.2).abs() < 1e-6);
        assert!((sol.var_value(s) - 0.8f64.sqrt()).abs() < 1e-6);
    }

    /// The ADMM shape: Σ_i ‖Z_i − T_i‖² over two blocks, coupled by an LMI.
    #[test]
    fn f2_sum_of_frobenius_terms() {
        let t1 = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 1.0]);
        let t2 = DMatrix::from_row_slice(2, 2, &[3.0, 0.0, 0.0, 3.0]);
        let mut sdp = Sdp::new();
        let z1 = sdp.sym_matrix(2);
        let z2 = sdp.sym_matrix(2);
        sdp.minimize_sq_frobenius_distance(&z1, &t1).unwrap();
        sdp.minimize_sq_frobenius_distance(&z2, &t2).unwrap();
        // 5I − Z1 − Z2 ⪰ 0: the unconstrained optimum 4I is feasible → distance 0.
        sdp.psd(&(AffMat::identity(2) * 5.0 - &*z1 - &*z2)).unwrap();
        let sol = sdp.solve(&opts());
        assert!(sol.status.is_solved());
        assert!((sol.matrix(&z1) - &t1).abs().max() < 1e-6);
        assert!(sol.primal_obj.abs() < 1e-6);
        // 2I − Z1 − Z2 ⪰ 0: optimum Z1 = 0, Z2 = 2I by symmetry of the shift, distance 4.
        sdp.psd(&(AffMat::identity(2) * 2.0 - &*z1 - &*z2)).unwrap();
        let sol = sdp.solve(&opts());
        assert!(sol.status.is_solved());
        let z1v = sol.matrix(&z1);
        let z2v = sol.matrix(&z2);
        assert!((z1v - DMatrix::<f64>::zeros(2, 2)).abs().max() < 1e-6);
        assert!((z2v - DMatrix::<f64>::identity(2, 2) * 2.0).abs().max() < 1e-6);
        assert!((sol.primal_obj - 4.0).abs() < 1e-6);
    }

    /// (g) [[TᵀPT + sI, TᵀP], [PT, P]] built with `blocks`/`congruence` equals the
    /// hand-assembled matrix, and both give the same optimum.
    #[test]
    fn g_blocks_and_congruence() {
        #[rustfmt::skip]
        let t = DMatrix::from_row_slice(2, 3, &[
            1.0, -0.5, 2.0,
            0.0,  1.5, 0.3,
        ]);
        let build = |hand: bool| {
            let mut sdp = Sdp::new();
            let p = sdp.sym_matrix(2);
            let s = sdp.var();
            let lmi = if hand {
                let pe = |k: usize, l: usize| AffExpr::from(p.var(k, l).unwrap());
                AffMat::from_fn(5, 5, |i, j| match (i < 3, j < 3) {
                    (true, true) => {
                        let mut e = AffExpr::zero();
                        for k in 0..2 {
                            for l in 0..2 {
                                e += pe(k, l) * (t[(k, i)] * t[(l, j)]);
                            }
                        }
                        if i == j {
                            e += s;
                        }
                        e
                    }
                    (true, false) => (0..2).map(|k| pe(k, j - 3) * t[(k, i)]).sum(),
                    (false, true) => (0..2).map(|k| pe(i - 3, k) * t[(k, j)]).sum(),
                    (false, false) => pe(i - 3, j - 3),
                })
            } else {
                let s_i =
                    AffMat::from_fn(3, 3, |i, j| if i == j { s.into() } else { AffExpr::zero() });
                let tpt = p.congruence(&t).unwrap() + s_i;
                let pt = p.postmul(&t).unwrap();
                AffMat::blocks(&[vec![tpt, pt.transpose()], vec![pt, p.as_mat().clone()]]).unwrap()
            };
            sdp.psd(&(&lmi - AffMat::identity(5))).unwrap();
            sdp.minimize(p.trace().unwrap() + s).unwrap();
            (sdp, lmi)
        };
        let (sdp_h, lmi_h) = build(true);
        let (sdp_b, lmi_b) = build(false);
        assert_eq!(lmi_h.shape(), (5, 5));
        assert!(lmi_b.is_exactly_symmetric());
        for (eh, eb) in lmi_h.entries().iter().zip(lmi_b.entries()) {
            assert_eq!(eh.terms().len(), eb.terms().len());
            assert_eq!(eh.constant_part(), eb.constant_part());
            for (&(ih, ah), &(ib, ab)) in eh.terms().iter().zip(eb.terms()) {
                assert_eq!(ih, ib);
                assert!((ah - ab).abs() <= 1e-14 * ah.abs().max(1.0));
            }
        }
        let sh = sdp_h.solve(&opts());
        let sb = sdp_b.solve(&opts());
        assert_eq!(sh.status, SdpStatus::Solved);
        assert_eq!(sb.status, SdpStatus::Solved);
        for (a, b) in sh.x.iter().zip(&sb.x) {
            assert!((a - b).abs() < 1e-7, "{:?} vs {:?}", sh.x, sb.x);
        }
        assert!(min_eig(&sb.matrix(&lmi_b)) >= 1.0 - 1e-6);
    }

    /// (h) The same model solved twice, and an identical model built afresh, give
    /// bit-identical results.
    #[test]
    fn h_determinism() {
        let build = || {
            let mut sdp = Sdp::new();
            let x = sdp.sym_matrix(4);
            sdp.psd(&x).unwrap();
            sdp.minimize_sq_frobenius_distance(&x, &indefinite_target())
                .unwrap();
            let s = sdp.var();
            sdp.psd(&(&*x - AffMat::identity(4) * 0.1)).unwrap();
            sdp.nonneg(s - 0.5).unwrap();
            sdp.minimize(s * 3.0).unwrap();
            sdp
        };
        let sdp = build();
        let s1 = sdp.solve(&opts());
        let s2 = sdp.solve(&opts());
        let s3 = build().solve(&opts());
        assert_eq!(s1.status, SdpStatus::Solved);
        for other in [&s2, &s3] {
            assert_eq!(other.status, s1.status);
            assert_eq!(other.iterations, s1.iterations);
            assert_eq!(other.primal_obj.to_bits(), s1.primal_obj.to_bits());
            assert_eq!(other.dual_obj.to_bits(), s1.dual_obj.to_bits());
            let b1: Vec<u64> = s1.x.iter().map(|v| v.to_bits()).collect();
            let b2: Vec<u64> = other.x.iter().map(|v| v.to_bits()).collect();
            assert_eq!(b1, b2);
        }
    }

    /// A 40×40 banded LMI (Lyapunov with a tridiagonal A and a tridiagonal P, so AᵀP + PA
    /// is pentadiagonal). Chordal decomposition sees the band; the time is printed.
    #[test]
    fn banded_40x40_chordal() {
        let n = 40;
        let a = DMatrix::from_fn(n, n, |i, j| match i.abs_diff(j) {
            0 => -2.0,
            1 => 1.0 + 0.1 * (i as f64 - j as f64),
            _ => 0.0,
        });
        let t0 = Instant::now();
        let mut sdp = Sdp::new();
        let d = sdp.vars(n);
        let o = sdp.vars(n - 1);
        let p = AffMat::from_fn(n, n, |i, j| match i.abs_diff(j) {
            0 => d[i].into(),
            1 => o[i.min(j)].into(),
            _ => AffExpr::zero(),
        });
        let lyap = p.premul(&a.transpose()).unwrap() + p.postmul(&a).unwrap();
        sdp.psd(&(&p - AffMat::identity(n))).unwrap();
        sdp.psd(&(-&lyap - AffMat::identity(n))).unwrap();
        sdp.minimize(p.trace().unwrap()).unwrap();
        let t_build = t0.elapsed();
        let t1 = Instant::now();
        let sol = sdp.solve(&opts());
        let t_solve = t1.elapsed();
        println!(
            "banded 40x40 LMI: build {:?}, solve {:?}, {} iterations, status {:?}",
            t_build, t_solve, sol.iterations, sol.status
        );
        assert_eq!(sol.status, SdpStatus::Solved);
        let pv = sol.matrix(&p);
        let lv = a.transpose() * &pv + &pv * &a;
        assert!(min_eig(&pv) >= 1.0 - 1e-6);
        assert!(max_eig(&lv) <= -1.0 + 1e-6);
        // P = cI is feasible for c = 1/(−2λmax(A_sym)), so the optimum is at most n·c.
        let c = 1.0 / (-2.0 * max_eig(&a));
        assert!(sol.primal_obj <= n as f64 * c.max(1.0) + 1e-6);
    }

    #[test]
    fn quadratic_objective() {
        // min x² + xy + y² − 3x → (2, −1), value −3.
        let mut sdp = Sdp::new();
        let (x, y) = (sdp.var(), sdp.var());
        sdp.add_quadratic(x, x, 1.0).unwrap();
        sdp.add_quadratic(y, x, 1.0).unwrap();
        sdp.add_quadratic(y, y, 1.0).unwrap();
        sdp.minimize(x * -3.0).unwrap();
        let sol = sdp.solve(&opts());
        assert_eq!(sol.status, SdpStatus::Solved);
        assert!((sol.var_value(x) - 2.0).abs() < 1e-7);
        assert!((sol.var_value(y) + 1.0).abs() < 1e-7);
        assert!((sol.primal_obj + 3.0).abs() < 1e-7);
    }

    #[test]
    fn other_statuses() {
        // Unbounded below.
        let mut sdp = Sdp::new();
        let x = sdp.var();
        sdp.nonneg(-x).unwrap();
        sdp.minimize(x).unwrap();
        assert_eq!(sdp.solve(&opts()).status, SdpStatus::DualInfeasible);

        // Iteration limit.
        let mut sdp = Sdp::new();
        let x = sdp.sym_matrix(3);
        sdp.psd(&(&*x - AffMat::identity(3))).unwrap();
        sdp.minimize(x.trace().unwrap()).unwrap();
        let few = SolveOptions {
            max_iter: 1,
            ..opts()
        };
        assert_eq!(sdp.solve(&few).status, SdpStatus::MaxIterations);

        // Invalid options are a status, not a panic.
        let bad = SolveOptions {
            tol_feas: -1.0,
            ..opts()
        };
        let sol = sdp.solve(&bad);
        assert!(matches!(sol.status, SdpStatus::Other(_)));
        assert!(sol.x.iter().all(|v| v.is_nan()));
    }

    #[test]
    fn degenerate_models() {
        // No variables at all: a constant feasible LMI.
        let mut sdp = Sdp::new();
        sdp.psd(&AffMat::identity(2)).unwrap();
        let sol = sdp.solve(&opts());
        assert!(sol.status.is_solved(), "{:?}", sol.status);
        assert!(sol.x.is_empty());

        // No constraints, bounded objective.
        let mut sdp = Sdp::new();
        let x = sdp.var();
        sdp.add_quadratic(x, x, 1.0).unwrap();
        sdp.minimize(x * 2.0 + 7.0).unwrap();
        let sol = sdp.solve(&opts());
        assert!(sol.status.is_solved(), "{:?}", sol.status);
        assert!((sol.var_value(x) + 1.0).abs() < 1e-7);
        assert!((sol.primal_obj - 6.0).abs() < 1e-7);

        // 0×0 and 1×1 LMIs, empty SOC.
        let mut sdp = Sdp::new();
        let x = sdp.var();
        sdp.psd(&AffMat::zeros(0, 0)).unwrap();
        sdp.psd(&AffMat::from_fn(1, 1, |_, _| x - 2.0)).unwrap();
        sdp.soc(x - 3.0, &[]).unwrap();
        sdp.minimize(x).unwrap();
        let sol = sdp.solve(&opts());
        assert_eq!(sol.status, SdpStatus::Solved);
        assert!((sol.var_value(x) - 3.0).abs() < 1e-7);
    }

    #[test]
    fn malformed_models_are_errors() {
        let mut sdp = Sdp::new();
        let x = sdp.sym_matrix(2);
        let v = sdp.var();
        let mut m = x.as_mat().clone();
        m.set(0, 1, &m[(0, 1)] + v);
        assert!(matches!(
            sdp.psd(&m),
            Err(SdpError::NotSymmetric { row: 0, col: 1, .. })
        ));
        assert!(matches!(
            sdp.psd(&AffMat::zeros(2, 3)),
            Err(SdpError::NotSquare { rows: 2, cols: 3 })
        ));
        assert!(matches!(
            sdp.nonneg(v * f64::NAN),
            Err(SdpError::NonFinite(_))
        ));
        assert!(matches!(
            sdp.eq(v + f64::INFINITY),
            Err(SdpError::NonFinite(_))
        ));

        let mut other = Sdp::new();
        let w = other.var();
        assert_eq!(sdp.eq(w), Err(SdpError::ForeignVariable));
        assert_eq!(sdp.eq(v + w), Err(SdpError::ForeignVariable));
        assert_eq!(sdp.add_quadratic(v, w, 1.0), Err(SdpError::ForeignVariable));
        assert!(other.solve(&opts()).value(&AffExpr::from(v)).is_nan());

        let t = DMatrix::<f64>::zeros(3, 2);
        assert!(matches!(
            x.congruence(&t),
            Err(SdpError::ShapeMismatch { .. })
        ));
        assert!(matches!(
            sdp.minimize_sq_frobenius_distance(&x, &t),
            Err(SdpError::ShapeMismatch { .. })
        ));
        assert!(matches!(
            AffMat::blocks(&[vec![AffMat::zeros(2, 2)], vec![AffMat::zeros(2, 3)]]),
            Err(SdpError::BadBlocks(_))
        ));
        assert!(matches!(
            AffMat::blocks(&[vec![AffMat::zeros(2, 2), AffMat::zeros(3, 1)]]),
            Err(SdpError::BadBlocks(_))
        ));
        assert!(AffMat::zeros(2, 2).try_add(&AffMat::zeros(2, 1)).is_err());
        // Nothing was added by the failed calls.
        assert_eq!(
            sdp.zero_rows.len() + sdp.nonneg_rows.len() + sdp.psds.len(),
            0
        );
    }

    #[test]
    fn expressions_keep_structural_zeros() {
        let mut sdp = Sdp::new();
        let (x, y) = (sdp.var(), sdp.var());
        let e = (x + y) - x;
        assert_eq!(e.terms(), &[(y.index(), 1.0)]);
        let z = (x * 2.0) - (2.0 * x);
        assert!(z.is_constant());
        assert_eq!(z, AffExpr::zero());
        assert_eq!((x * 0.0).terms().len(), 0);
        let s: AffExpr = [x.into(), y.into(), AffExpr::from(x) * -1.0].iter().sum();
        assert_eq!(s.terms(), &[(y.index(), 1.0)]);

        // Asymmetry from rounding only is accepted; the LMI uses the average.
        let mut m = AffMat::from_fn(2, 2, |i, j| if i == j { x.into() } else { y.into() });
        m.set(1, 0, y * (1.0 + 1e-13));
        sdp.psd(&m).unwrap();
    }
}
