//! Variables, affine expressions and matrices of affine expressions: the modelling layer.

use super::*;

// ---------------------------------------------------------------------------------------
// Variables and affine expressions
// ---------------------------------------------------------------------------------------

/// A free scalar decision variable of one [`Sdp`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Var {
    pub(super) model: u64,
    pub(super) index: usize,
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
    pub(super) terms: Vec<(usize, f64)>,
    pub(super) constant: f64,
    pub(super) model: u64,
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

    /// No variable and a constant of exactly zero (either sign): what clarabel's chordal
    /// decomposition reads as a structural zero of a PSD cone.
    pub(super) fn is_structural_zero(&self) -> bool {
        self.terms.is_empty() && self.constant == 0.0
    }

    /// a·self.
    pub fn scale(&self, a: f64) -> AffExpr {
        AffExpr::lin_comb([(a, self)])
    }

    pub(super) fn is_finite(&self) -> bool {
        self.constant.is_finite() && self.terms.iter().all(|&(_, a)| a.is_finite())
    }

    /// Largest absolute coefficient or constant.
    pub(super) fn max_abs(&self) -> f64 {
        self.terms
            .iter()
            .fold(self.constant.abs(), |m, &(_, a)| m.max(a.abs()))
    }

    /// Evaluate at x (NaN if an index is out of range).
    pub(super) fn eval(&self, x: &[f64]) -> f64 {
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
    pub(super) rows: usize,
    pub(super) cols: usize,
    pub(super) data: Vec<AffExpr>,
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

    pub(super) fn at(&self, i: usize, j: usize) -> &AffExpr {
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

    pub(super) fn max_abs(&self) -> f64 {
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
    pub(super) vars: Vec<Var>,
    pub(super) mat: AffMat,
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

pub(super) fn check_finite_matrix(m: &DMatrix<f64>, what: &'static str) -> Result<(), SdpError> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(SdpError::NonFinite(what))
    }
}

// ---------------------------------------------------------------------------------------

// ---------------------------------------------------------------------------------------
// Sparse symmetric matrices of affine expressions
// ---------------------------------------------------------------------------------------

/// A symmetric n×n matrix of [`AffExpr`] stored by its structural non-zeros, upper triangle
/// (i ≤ j) only, for network LMIs: Φ = Σ_i T_iᵀZ_iT_i of a network of N nodes has O(N)
/// non-zeros, so building it densely (N congruences of n×n, n the network's output count)
/// costs O(N·n²) and n² memory, which at N = 1000 microgrids (n = 2000) is 4·10⁹ expression
/// operations. An entry that was never added to is a structural zero and reaches clarabel
/// as an empty row (its chordal decomposition reads the pattern from those).
///
/// Arithmetic is the dense [`AffMat`]'s, operation for operation: each stored entry is the
/// same sequence of [`AffExpr::lin_comb`] calls as the corresponding dense entry, so an LMI
/// built either way gives clarabel bit-identical data.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct SparseSym {
    n: usize,
    entries: BTreeMap<(usize, usize), AffExpr>,
}

impl SparseSym {
    /// The n×n zero matrix.
    pub fn zeros(n: usize) -> Self {
        SparseSym {
            n,
            entries: BTreeMap::new(),
        }
    }

    /// The dimension n.
    pub fn dim(&self) -> usize {
        self.n
    }

    /// Entry (i, j) = (j, i) (zero if not stored or out of range).
    pub fn get(&self, i: usize, j: usize) -> AffExpr {
        let key = if i <= j { (i, j) } else { (j, i) };
        self.entries.get(&key).cloned().unwrap_or_default()
    }

    /// The stored entries of the upper triangle, ((i, j), X_ij) with i ≤ j, in order.
    pub fn upper(&self) -> impl Iterator<Item = (&(usize, usize), &AffExpr)> {
        self.entries.iter()
    }

    /// X_ij = X_ji ← X_ij + e (as the dense `X + E` does entry by entry); `false` (and
    /// nothing changes) out of range.
    pub fn add_entry(&mut self, i: usize, j: usize, e: &AffExpr) -> bool {
        if i >= self.n || j >= self.n {
            return false;
        }
        let key = if i <= j { (i, j) } else { (j, i) };
        let slot = self.entries.entry(key).or_default();
        *slot = AffExpr::lin_comb([(1.0, &*slot), (1.0, e)]);
        true
    }

    /// X ← X + TᵀZT for a square, exactly symmetric r×r Z and a constant r×n T, computed
    /// like [`AffMat::congruence`] but only over the columns of T that have a non-zero
    /// entry (the other rows and columns of TᵀZT are exactly zero).
    ///
    /// Errors: `NotSquare`, `ShapeMismatch`, `NonFinite` (T), `NotSymmetric` (Z not
    /// bitwise symmetric).
    pub fn add_congruence(&mut self, z: &AffMat, t: &DMatrix<f64>) -> Result<(), SdpError> {
        if z.rows != z.cols {
            return Err(SdpError::NotSquare {
                rows: z.rows,
                cols: z.cols,
            });
        }
        if t.nrows() != z.rows || t.ncols() != self.n {
            return Err(SdpError::ShapeMismatch {
                op: "add_congruence",
                left: z.shape(),
                right: t.shape(),
            });
        }
        check_finite_matrix(t, "congruence map")?;
        let r = z.rows;
        // The first entry whose mirror is not bitwise the same function (the dense
        // congruence mirrors only exactly symmetric input; so does this one).
        if let Some((row, col)) = (0..r)
            .flat_map(|i| (i + 1..r).map(move |j| (i, j)))
            .find(|&(i, j)| z.at(i, j) != z.at(j, i))
        {
            let defect =
                AffExpr::lin_comb([(1.0, z.at(row, col)), (-1.0, z.at(col, row))]).max_abs();
            return Err(SdpError::NotSymmetric { row, col, defect });
        }
        let cols: Vec<usize> = (0..t.ncols())
            .filter(|&c| (0..r).any(|k| t[(k, c)] != 0.0))
            .collect();
        // Y = Z·T on those columns, entry (k, c) as AffMat::postmul forms it.
        let y: Vec<Vec<AffExpr>> = (0..r)
            .map(|k| {
                cols.iter()
                    .map(|&c| AffExpr::lin_comb((0..r).map(|l| (t[(l, c)], z.at(k, l)))))
                    .collect()
            })
            .collect();
        for (b, &cb) in cols.iter().enumerate() {
            for &ca in &cols[..=b] {
                let e = AffExpr::lin_comb((0..r).map(|k| (t[(k, ca)], &y[k][b])));
                self.add_entry(ca, cb, &e);
            }
        }
        Ok(())
    }

    /// X_ij = X_ji ← e (replacing what was stored); `false` (and nothing changes) out of
    /// range.
    pub fn set(&mut self, i: usize, j: usize, e: AffExpr) -> bool {
        if i >= self.n || j >= self.n {
            return false;
        }
        self.entries.insert(if i <= j { (i, j) } else { (j, i) }, e);
        true
    }

    /// The same entries in an n×n matrix (n ≥ the dimension: the new rows are zero; a
    /// smaller n drops the entries beyond it).
    pub fn resized(mut self, n: usize) -> SparseSym {
        self.entries.retain(|&(_, j), _| j < n);
        SparseSym {
            n,
            entries: self.entries,
        }
    }

    /// −X − cI (the slack of the LMI X + cI ⪯ 0), as the dense `-X` then `X_jj − c` forms it.
    pub fn neg_minus_diagonal(&self, c: &AffExpr) -> SparseSym {
        let mut out = SparseSym::zeros(self.n);
        for (&k, e) in &self.entries {
            out.entries.insert(k, -e);
        }
        for j in 0..self.n {
            let slot = out.entries.entry((j, j)).or_default();
            *slot = &*slot - c;
        }
        out
    }

    /// The dense matrix.
    pub fn to_dense(&self) -> AffMat {
        let mut m = AffMat::zeros(self.n, self.n);
        for (&(i, j), e) in &self.entries {
            m.set(i, j, e.clone());
            m.set(j, i, e.clone());
        }
        m
    }
}
