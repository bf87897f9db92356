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

// ---------------------------------------------------------------------------------------------
// Number strings
// ---------------------------------------------------------------------------------------------

/// Largest |exponent| accepted in a decimal such as `1.5e-3` (bounds the size of
/// 10^exponent). The same bound as the checker's.
pub const MAX_DECIMAL_EXPONENT: u32 = 1000;

/// Longest number string accepted, in bytes. The same bound as the checker's: a number that
/// [`format_rational`] writes longer than this cannot go into a certificate.
pub const MAX_NUMBER_LEN: usize = 2000;

/// [`format_rational`] writes a non-integer as a decimal when it has a finite decimal
/// expansion with at most this many significant digits (digits not counting the sign, the
/// point and leading zeros); otherwise it writes `p/q`.
pub const MAX_DECIMAL_DIGITS: usize = 24;

/// What was wrong with a number string (see [`ParseRationalError`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ParseRationalErrorKind {
    /// The string is empty.
    Empty,
    /// The string is longer than [`MAX_NUMBER_LEN`] bytes.
    TooLong,
    /// A decimal digit was required here; `found` is the character seen (None: end of input).
    ExpectedDigit {
        /// The character found instead, or `None` at the end of the input.
        found: Option<char>,
    },
    /// A complete number was read but the string goes on with this character.
    UnexpectedCharacter(char),
    /// The denominator of `p/q` is zero.
    ZeroDenominator,
    /// The exponent of a decimal exceeds [`MAX_DECIMAL_EXPONENT`] in absolute value.
    ExponentOutOfRange,
}

/// A string that is not an exact number in the certificate syntax.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseRationalError {
    /// The offending string (as given).
    pub input: String,
    /// Byte offset in `input` where the problem was found.
    pub position: usize,
    /// What was wrong.
    pub kind: ParseRationalErrorKind,
}

impl fmt::Display for ParseRationalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Keep messages short even for absurdly long inputs.
        const SHOWN: usize = 64;
        let shown: String = self.input.chars().take(SHOWN).collect();
        let ellipsis = if self.input.chars().count() > SHOWN {
            "…"
        } else {
            ""
        };
        write!(f, "invalid number {:?}{}: ", shown, ellipsis)?;
        match &self.kind {
            ParseRationalErrorKind::Empty => write!(f, "empty string")?,
            ParseRationalErrorKind::TooLong => write!(
                f,
                "{} bytes, longer than the limit of {}",
                self.input.len(),
                MAX_NUMBER_LEN
            )?,
            ParseRationalErrorKind::ExpectedDigit { found: Some(c) } => write!(
                f,
                "expected a digit at byte {}, found {:?}",
                self.position, c
            )?,
            ParseRationalErrorKind::ExpectedDigit { found: None } => write!(
                f,
                "expected a digit at byte {}, found the end of the string",
                self.position
            )?,
            ParseRationalErrorKind::UnexpectedCharacter(c) => {
                write!(f, "unexpected character {:?} at byte {}", c, self.position)?
            }
            ParseRationalErrorKind::ZeroDenominator => write!(f, "zero denominator")?,
            ParseRationalErrorKind::ExponentOutOfRange => write!(
                f,
                "exponent at byte {} exceeds {} in absolute value",
                self.position, MAX_DECIMAL_EXPONENT
            )?,
        }
        write!(
            f,
            " (expected an integer \"-3\", a decimal \"-1.5e-3\" or a fraction \"p/q\" with q > 0)"
        )
    }
}

impl std::error::Error for ParseRationalError {}

/// Parses an exact number in the certificate syntax (`certificates/README.md`, "Numbers").
///
/// Grammar (ASCII only, no whitespace anywhere, at most [`MAX_NUMBER_LEN`] bytes):
/// ```text
/// number   = ["-"] digits ( "/" digits | ["." digits] [exponent] )
/// exponent = ("e" | "E") ["+" | "-"] digits     |value| ≤ MAX_DECIMAL_EXPONENT
/// digits   = ("0".."9")+
/// ```
/// The only sign is a leading `-` on the whole number (as in the checker, a leading `+` is
/// rejected); a fraction's denominator must be non-zero and has no sign of its own. Leading
/// zeros are allowed. Rejected, among others: `""`, `" 1"`, `"+1"`, `"1."`, `".5"`,
/// `"inf"`, `"NaN"`, `"0x10"`, `"1/0"`, `"1/-2"`, `"1.5/2"`, `"1e"`, `"1e1001"`.
pub fn parse_rational(s: &str) -> Result<BigRational, ParseRationalError> {
    let bytes = s.as_bytes();
    let err = |position: usize, kind: ParseRationalErrorKind| ParseRationalError {
        input: s.to_string(),
        position,
        kind,
    };
    // The character at a byte offset (offsets we report are always char boundaries, since we
    // only ever advance over ASCII bytes).
    let char_at = |position: usize| s.get(position..).and_then(|rest| rest.chars().next());
    let expect_digits = |start: usize| -> Result<usize, ParseRationalError> {
        let end = start
            + bytes[start..]
                .iter()
                .take_while(|b| b.is_ascii_digit())
                .count();
        if end == start {
            Err(err(
                start,
                ParseRationalErrorKind::ExpectedDigit {
                    found: char_at(start),
                },
            ))
        } else {
            Ok(end)
        }
    };

    if s.is_empty() {
        return Err(err(0, ParseRationalErrorKind::Empty));
    }
    if s.len() > MAX_NUMBER_LEN {
        return Err(err(MAX_NUMBER_LEN, ParseRationalErrorKind::TooLong));
    }
    let negative = bytes[0] == b'-';
    let mut pos = usize::from(negative);
    let int_start = pos;
    let int_end = expect_digits(int_start)?;
    pos = int_end;

    // An ASCII digit string is always a valid base-10 integer; the fallback is unreachable.
    let digits_to_int = |range: &[u8]| BigInt::parse_bytes(range, 10).unwrap_or_else(BigInt::zero);
    let signed = |v: BigRational| if negative { -v } else { v };

    // Fraction p/q.
    if bytes.get(pos) == Some(&b'/') {
        let den_start = pos + 1;
        let den_end = expect_digits(den_start)?;
        if let Some(c) = char_at(den_end) {
            return Err(err(den_end, ParseRationalErrorKind::UnexpectedCharacter(c)));
        }
        let p = digits_to_int(&bytes[int_start..int_end]);
        let q = digits_to_int(&bytes[den_start..den_end]);
        if q.is_zero() {
            return Err(err(den_start, ParseRationalErrorKind::ZeroDenominator));
        }
        return Ok(signed(BigRational::new(p, q)));
    }

    // Decimal d+(.d+)?([eE][+-]?d+)?
    let mut frac = &bytes[0..0];
    if bytes.get(pos) == Some(&b'.') {
        let frac_start = pos + 1;
        let frac_end = expect_digits(frac_start)?;
        frac = &bytes[frac_start..frac_end];
        pos = frac_end;
    }
    let mut exponent: i64 = 0;
    if matches!(bytes.get(pos), Some(b'e') | Some(b'E')) {
        pos += 1;
        let exp_negative = match bytes.get(pos) {
            Some(b'-') => {
                pos += 1;
                true
            }
            Some(b'+') => {
                pos += 1;
                false
            }
            _ => false,
        };
        let exp_start = pos;
        let exp_end = expect_digits(exp_start)?;
        let mut value: i64 = 0;
        for &b in &bytes[exp_start..exp_end] {
            value = value * 10 + i64::from(b - b'0');
            if value > i64::from(MAX_DECIMAL_EXPONENT) {
                return Err(err(exp_start, ParseRationalErrorKind::ExponentOutOfRange));
            }
        }
        exponent = if exp_negative { -value } else { value };
        pos = exp_end;
    }
    if let Some(c) = char_at(pos) {
        return Err(err(pos, ParseRationalErrorKind::UnexpectedCharacter(c)));
    }

    // value = (int digits ++ frac digits) · 10^(exponent − #frac digits)
    let mut mantissa_digits = bytes[int_start..int_end].to_vec();
    mantissa_digits.extend_from_slice(frac);
    let mantissa = digits_to_int(&mantissa_digits);
    // |shift| ≤ MAX_DECIMAL_EXPONENT + s.len(), which fits in u32 for any string we can hold;
    // saturate rather than wrap for the (impossible) rest.
    let shift = exponent - frac.len() as i64;
    let ten_pow = |k: u64| BigInt::from(10u32).pow(u32::try_from(k).unwrap_or(u32::MAX));
    let value = if shift >= 0 {
        BigRational::from_integer(mantissa * ten_pow(shift.unsigned_abs()))
    } else {
        BigRational::new(mantissa, ten_pow(shift.unsigned_abs()))
    };
    Ok(signed(value))
}

/// Formats a rational canonically, in the syntax [`parse_rational`] reads.
///
/// - an integer as itself: `"0"`, `"-3"`;
/// - a non-integer whose denominator is 2^a·5^b (a finite decimal) with at most
///   [`MAX_DECIMAL_DIGITS`] significant digits as a plain decimal with the fewest fraction
///   digits: `"0.125"`, `"-1.5"`, `"0.00000095367431640625"` (= 2^−20); 20-bit dyadic
///   numbers of moderate size print this way;
/// - otherwise `"p/q"` in lowest terms, the sign on p: `"-1/3"`.
///
/// Every rational has exactly one such string, and `parse_rational(&format_rational(q))`
/// returns `q` whenever the string has at most [`MAX_NUMBER_LEN`] bytes (the length limit
/// of the checker; longer numbers cannot be written into a certificate).
pub fn format_rational(q: &BigRational) -> String {
    // BigRational is kept in lowest terms with a positive denominator.
    let (p, d) = (q.numer(), q.denom());
    if d.is_one() {
        return p.to_string();
    }
    if let Some(decimal) = finite_decimal(p, d) {
        return decimal;
    }
    format!("{}/{}", p, d)
}

/// The plain decimal for p/d (lowest terms, d > 1) if d = 2^a·5^b and the decimal has at
/// most [`MAX_DECIMAL_DIGITS`] significant digits.
///
/// With m = max(a, b), p/d = N / 10^m for the integer N = p·2^(m−a)·5^(m−b). N is not a
/// multiple of 10 (if a = b = m, N = p is coprime to 10; if a > b, N = p·5^(m−b) is odd; if
/// b > a, N = p·2^(m−a) is not a multiple of 5), so m is the least number of fraction digits
/// and the string is canonical.
fn finite_decimal(p: &BigInt, d: &BigInt) -> Option<String> {
    let a = d.trailing_zeros().unwrap_or(0);
    let mut rest = d >> a;
    let five = BigInt::from(5u32);
    let mut b: u64 = 0;
    loop {
        let (quot, rem) = rest.div_rem(&five);
        if !rem.is_zero() {
            break;
        }
        rest = quot;
        b += 1;
    }
    if !rest.is_one() {
        return None;
    }
    // Cheap early exit before building N: one of m−a, m−b is 0 and N ≥ 2^(m−a)·5^(m−b), so
    // if the other exceeds 4·MAX_DECIMAL_DIGITS then N ≥ 2^97 > 10^24 has too many digits.
    let m = a.max(b);
    if (m - a) + (m - b) > 4 * MAX_DECIMAL_DIGITS as u64 {
        return None;
    }
    let n_abs = p.abs()
        * BigInt::from(2u32).pow(u32::try_from(m - a).ok()?)
        * five.pow(u32::try_from(m - b).ok()?);
    let digits = n_abs.to_string();
    if digits.len() > MAX_DECIMAL_DIGITS {
        return None;
    }
    let m = usize::try_from(m).ok()?;
    let sign = if p.is_negative() { "-" } else { "" };
    Some(if digits.len() > m {
        let (int_part, frac_part) = digits.split_at(digits.len() - m);
        format!("{sign}{int_part}.{frac_part}")
    } else {
        format!("{sign}0.{}{digits}", "0".repeat(m - digits.len()))
    })
}

// ---------------------------------------------------------------------------------------------
// Floats
// ---------------------------------------------------------------------------------------------

/// Largest number of fraction bits an `f64` can carry (the smallest subnormal is 2^−1074).
const F64_MAX_FRAC_BITS: u32 = 1074;

/// Splits a finite `f64` into (negative, m, e) with |x| = m·2^e exactly, m < 2^53.
fn decode_f64(x: f64) -> Option<(bool, u64, i32)> {
    if !x.is_finite() {
        return None;
    }
    let bits = x.to_bits();
    let negative = bits >> 63 == 1;
    let biased = ((bits >> 52) & 0x7ff) as i32;
    let fraction = bits & ((1u64 << 52) - 1);
    Some(if biased == 0 {
        // Subnormal (or zero): fraction · 2^(1 − 1023 − 52).
        (negative, fraction, -1074)
    } else {
        (negative, fraction | (1u64 << 52), biased - 1075)
    })
}

/// m·2^e as a rational (exact), negated if `negative`.
fn scaled_pow2(negative: bool, m: BigInt, e: i64) -> BigRational {
    let pow = |k: u64| BigInt::one() << k;
    let v = if e >= 0 {
        BigRational::from_integer(m * pow(e.unsigned_abs()))
    } else {
        BigRational::new(m, pow(e.unsigned_abs()))
    };
    if negative {
        -v
    } else {
        v
    }
}

/// The exact value of a finite `f64` (every finite double is a dyadic rational); `None` for
/// NaN and ±∞. `-0.0` gives 0.
pub fn rational_from_f64(x: f64) -> Option<BigRational> {
    let (negative, m, e) = decode_f64(x)?;
    Some(scaled_pow2(negative, BigInt::from(m), i64::from(e)))
}

/// The multiple of 2^−`frac_bits` nearest to `x`, exactly; ties are rounded away from zero.
/// `None` for NaN and ±∞. The error is at most 2^−(frac_bits+1). For `frac_bits ≥ 1074` the
/// result is `x` itself (every double is a multiple of 2^−1074).
pub fn round_dyadic(x: f64, frac_bits: u32) -> Option<BigRational> {
    let (negative, m, e) = decode_f64(x)?;
    let bits = frac_bits.min(F64_MAX_FRAC_BITS);
    // |x|·2^bits = m·2^(e+bits).
    let t = i64::from(e) + i64::from(bits);
    if t >= 0 {
        // Already a multiple of 2^−bits.
        return Some(scaled_pow2(negative, BigInt::from(m), i64::from(e)));
    }
    // k = round(m / 2^s), s = −t ≥ 1, half away from zero (we round |x|, then apply the sign).
    // m < 2^53, so for s ≥ 54, m/2^s < 1/2 and k = 0; otherwise m + 2^(s−1) < 2^54 fits.
    let s = t.unsigned_abs();
    let k = if s >= 54 {
        0
    } else {
        (m + (1u64 << (s - 1))) >> s
    };
    Some(scaled_pow2(negative, BigInt::from(k), -i64::from(bits)))
}

/// Rounds every entry of a rectangular matrix with [`round_dyadic`].
///
/// Rounding is a function of the entry, so an exactly symmetric input gives an exactly
/// symmetric output; for a square input the upper triangle is rounded and mirrored to every
/// lower entry equal to its transpose (each such pair is rounded once). A nearly symmetric
/// input stays nearly symmetric: use [`round_symmetric_dyadic`] to symmetrize.
/// Errors: ragged rows, a NaN or infinite entry.
pub fn round_matrix_dyadic(
    a: &[Vec<f64>],
    frac_bits: u32,
) -> Result<Vec<Vec<BigRational>>, MatrixError> {
    let (rows, cols) = dims(a)?;
    let round = |i: usize, j: usize| {
        round_dyadic(a[i][j], frac_bits).ok_or(MatrixError::NonFinite {
            row: i,
            col: j,
            value: a[i][j],
        })
    };
    let mut out: Vec<Vec<BigRational>> = Vec::with_capacity(rows);
    for i in 0..rows {
        let mut row = Vec::with_capacity(cols);
        for j in 0..cols {
            // Entry (i, j) below the diagonal of a square matrix equal to (j, i), which was
            // rounded already: mirror it.
            let mirrored = rows == cols && j < i && a[i][j] == a[j][i];
            row.push(if mirrored {
                out[j][i].clone()
            } else {
                round(i, j)?
            });
        }
        out.push(row);
    }
    Ok(out)
}

/// A symmetric rational matrix from a square float matrix that is symmetric up to noise
/// (e.g. an SDP solution): the upper triangle (i ≤ j) is rounded with [`round_dyadic`] and
/// mirrored; the strict lower triangle is ignored. The result is exactly symmetric.
/// Errors: not square, a NaN or infinite entry in the upper triangle.
pub fn round_symmetric_dyadic(
    a: &[Vec<f64>],
    frac_bits: u32,
) -> Result<Vec<Vec<BigRational>>, MatrixError> {
    symmetric_from_upper(a, |x| round_dyadic(x, frac_bits))
}

/// Like [`round_symmetric_dyadic`] without rounding: the exact values of the upper triangle
/// (i ≤ j), mirrored; the strict lower triangle is ignored.
/// Errors: not square, a NaN or infinite entry in the upper triangle.
pub fn symmetric_from_f64(a: &[Vec<f64>]) -> Result<Vec<Vec<BigRational>>, MatrixError> {
    symmetric_from_upper(a, rational_from_f64)
}

#[allow(clippy::needless_range_loop)] // (i, j) indexes the input and both output triangles
fn symmetric_from_upper(
    a: &[Vec<f64>],
    convert: impl Fn(f64) -> Option<BigRational>,
) -> Result<Vec<Vec<BigRational>>, MatrixError> {
    let n = square_dim(a)?;
    let mut out = vec![vec![BigRational::zero(); n]; n];
    for i in 0..n {
        for j in i..n {
            let v = convert(a[i][j]).ok_or(MatrixError::NonFinite {
                row: i,
                col: j,
                value: a[i][j],
            })?;
            out[j][i] = v.clone();
            out[i][j] = v;
        }
    }
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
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

// ---------------------------------------------------------------------------------------------
// LDLᵀ over ℚ
// ---------------------------------------------------------------------------------------------

/// Result of the elimination core: the pivots, and how many entries were filled in (became
/// non-zero where A' had a structural zero), for tests of the ordering.
struct Elimination {
    pivots: Vec<BigRational>,
    #[cfg_attr(not(test), allow(dead_code))]
    fill: usize,
}

enum Stop {
    /// Stop (error) at a zero pivot that is not the last.
    AtZeroBeforeLast,
    /// Stop at the first pivot ≤ 0.
    AtNonPositive,
}

/// Row i of the current Schur complement, entries j ≥ i, as integers over one common
/// denominator: A'_ij = num[j] / den, with den > 0 and gcd(den, num[·]) = 1 (the row in
/// lowest terms). One denominator per row instead of one per entry replaces a gcd per
/// arithmetic operation by a few gcds per row update.
struct RationalRow {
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
fn ldlt_core(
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
            Stop::AtZeroBeforeLast => d.is_zero() && k + 1 < n,
            Stop::AtNonPositive => !d.is_positive(),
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

fn show_rational(q: &BigRational) -> String {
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
    ldlt_core(rows, Stop::AtZeroBeforeLast)
        .map(|e| e.pivots)
        .map_err(|(position, _)| LdlError::ZeroPivot {
            position,
            index: order[position],
        })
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
    ldlt_core(rows, Stop::AtNonPositive)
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
fn bareiss_core(mut rows: SparseUpper<BigInt>) -> Result<Vec<BigInt>, usize> {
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
    let mut alive = vec![true; n];
    let mut order = Vec::with_capacity(n);
    for _ in 0..n {
        let Some(v) = (0..n)
            .filter(|&i| alive[i])
            .min_by_key(|&i| (adj[i].len(), i))
        else {
            break;
        };
        alive[v] = false;
        order.push(v);
        let nbrs: Vec<usize> = std::mem::take(&mut adj[v]).into_iter().collect();
        for &u in &nbrs {
            adj[u].remove(&v);
            for &w in &nbrs {
                if w != u {
                    adj[u].insert(w);
                }
            }
        }
    }
    order
}

// ---------------------------------------------------------------------------------------------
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

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // matrix tests read best with (i, j) loops
mod tests {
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
    fn expected_pivots(
        a: &[Vec<BigRational>],
        order: &[usize],
    ) -> Result<Vec<BigRational>, LdlError> {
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
            let e = ldlt_core(rows, Stop::AtZeroBeforeLast).ok().unwrap();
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
            ldlt_core(rows, Stop::AtZeroBeforeLast).ok().unwrap().fill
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
}
