//! Certificate number strings and exact conversions of `f64`: [`parse_rational`],
//! [`format_rational`], [`rational_from_f64`], dyadic rounding.

use super::*;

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
pub(super) fn finite_decimal(p: &BigInt, d: &BigInt) -> Option<String> {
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
pub(super) const F64_MAX_FRAC_BITS: u32 = 1074;

/// Splits a finite `f64` into (negative, m, e) with |x| = m·2^e exactly, m < 2^53.
pub(super) fn decode_f64(x: f64) -> Option<(bool, u64, i32)> {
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
pub(super) fn scaled_pow2(negative: bool, m: BigInt, e: i64) -> BigRational {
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
pub(super) fn symmetric_from_upper(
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
