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

mod affine;
mod chordal;
mod model;
#[cfg(test)]
mod tests;

pub use affine::*;
pub use model::*;

/// Relative tolerance of the symmetry check in [`Sdp::psd`]: X_ij and X_ji may differ, in
/// every coefficient and in the constant, by at most this times the largest absolute
/// coefficient (or constant) of X. It only absorbs floating-point rounding of expressions
/// that are symmetric in exact arithmetic; [`AffMat::congruence`] of an exactly symmetric
/// matrix is exactly symmetric and needs no tolerance at all.
pub const SYMMETRY_RTOL: f64 = 1e-9;

/// Largest PSD cone dimension for which [`Sdp::solve`] lets clarabel merge cliques by its
/// default "clique_graph" strategy; above it, "parent_child" (`Sdp::merge_method`).
pub const CLIQUE_GRAPH_MAX_DIM: usize = 256;

/// Smallest dimension above which [`Sdp::psd_sparse`] decomposes the cone itself
/// (`chordal.rs`) instead of leaving it to clarabel. Every committed certificate's LMI
/// (dimension ≤ 40), and the N = 100 feeders' (200), keep clarabel's decomposition and their
/// bytes.
pub const OWN_CHORDAL_MIN_DIM: usize = 256;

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
