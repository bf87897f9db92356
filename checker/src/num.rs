//! Exact rationals ℚ: the certificate's number syntax, and the two bridges between ℚ and
//! f64 — exact (f64 → ℚ) and outward (ℚ → f64, rounded down or up). Nothing here goes
//! through binary floating point lossily.

use crate::fail_if;
use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::{One, Signed, ToPrimitive, Zero};
use std::cell::Cell;
use std::cmp::Ordering;

/// The exact rational type used throughout the checker.
pub type Q = BigRational;

/// Largest size, in bits (numerator plus denominator), of a rational the checker computes
/// from other numbers: a problem parameter, domain bound or exact origin value, a bound of
/// X_i = s·D_i, and every sum or product of certificate numbers (the LMI matrix, Σ_p E_pᵀQ_pE_p,
/// the drifts' sum, the linearized (C4) ranges). One operation on such numbers costs at most a
/// few milliseconds; a number read from a certificate has at most [`MAX_NUMBER_LEN`]
/// characters (< 6 700 bits) anyway.
pub const MAX_BITS: u64 = 16_384;

/// Size of q in bits: numerator plus denominator.
pub fn bits(q: &Q) -> u64 {
    q.numer().bits() + q.denom().bits()
}

/// q, or the error naming [`MAX_BITS`] if q is larger.
pub fn sized(q: Q) -> Result<Q, String> {
    match bits(&q) {
        b if b > MAX_BITS => Err(format!("a number of {b} bits arises, beyond the limit of {MAX_BITS} bits")),
        _ => Ok(q),
    }
}

/// a·b (`mul`) or a + b, reduced. When both denominators are powers of two (every number the
/// producer writes: f64 values, and points of a 2^-k grid), without a gcd: the exact result
/// n/2^e has its common factors of 2 shifted out, which leaves it in lowest terms (n odd, or
/// the denominator 1). Otherwise `num-rational`'s operation. A property test compares both.
pub fn qop(a: &Q, b: &Q, mul: bool) -> Q {
    let pow2 = |d: &BigInt| d.trailing_zeros().filter(|&t| d.bits() == t + 1);
    let (Some(ka), Some(kb)) = (pow2(a.denom()), pow2(b.denom())) else {
        return if mul { a * b } else { a + b };
    };
    let (n, e) = match mul {
        true => (a.numer() * b.numer(), ka + kb),
        false => ((a.numer() << (ka.max(kb) - ka)) + (b.numer() << (ka.max(kb) - kb)), ka.max(kb)),
    };
    let s = n.trailing_zeros().unwrap_or(e).min(e);
    Q::new_raw(n >> s, BigInt::one() << (e - s))
}

/// Largest amount of exact rational arithmetic of the problem's evaluation, and again of a
/// certificate's sums and products ([`crate::check`]), in units: an operation on a and b
/// costs (⌊(bits(a) + bits(b))/64⌋ + 16)² units — the operands' size in 64-bit limbs, plus a
/// constant for the fixed cost, squared, as the gcd normalisation is quadratic. A unit takes
/// ~7–21 ns (release build), so each of the two takes at most ~3 s.
pub const MAX_WORK: u64 = 1 << 27;
/// The limit of the certificate's sums and products, on the same scale: they grow with the
/// network (~150 000 units per microgrid of a feeder), so 2²⁹ units, ~4–11 s at most.
pub const MAX_CERT_WORK: u64 = 1 << 29;

/// A meter of exact work against a limit (interior mutability: it is shared by reference).
pub struct Work {
    used: Cell<u64>,
    limit: u64,
}

impl Work {
    /// A fresh meter with this limit.
    pub fn new(limit: u64) -> Work {
        Work { used: Cell::new(0), limit }
    }
    /// Charges `units`; past the limit, the error names it.
    pub fn charge(&self, units: u64) -> Result<(), String> {
        self.used.set(self.used.get().saturating_add(units));
        match self.used.get() > self.limit {
            true => Err(format!("the exact arithmetic needs more than {} units of work, beyond the limit", self.limit)),
            false => Ok(()),
        }
    }
    /// f(a, b), charged by the operands' size and within [`MAX_BITS`].
    pub fn op(&self, a: &Q, b: &Q, f: impl FnOnce(&Q, &Q) -> Q) -> Result<Q, String> {
        let l = (bits(a) + bits(b)) / 64 + 16;
        self.charge(l * l)?;
        sized(f(a, b))
    }
}

/// The order of a and b by cross-multiplication (denominators are positive). Used for every
/// comparison of certificate numbers: `num-rational`'s own `cmp` expands continued fractions
/// recursively, which on two close 2000-character fractions takes ~20 ms and thousands of
/// stack frames (a stack overflow for longer ones).
pub fn qcmp(a: &Q, b: &Q) -> Ordering {
    (a.numer() * b.denom()).cmp(&(b.numer() * a.denom()))
}

/// a = b exactly (see [`qcmp`]).
pub fn qeq(a: &Q, b: &Q) -> bool {
    qcmp(a, b).is_eq()
}

/// q for a message: in full up to 80 characters, else its first and last digits and its length.
pub fn show(q: &Q) -> String {
    let s = q.to_string();
    match s.len() {
        n if n > 80 => format!("{}...{} ({n} characters)", &s[..40], &s[n - 20..]),
        _ => s,
    }
}

/// Longest accepted number string, in bytes (a round-tripping f64 needs < 30; a dyadic
/// `p/q` with q = 2^1074 needs < 700).
pub const MAX_NUMBER_LEN: usize = 2000;
/// Largest accepted |decimal exponent| in `…e±N`.
pub const MAX_EXPONENT: i64 = 1000;

/// Parses a certificate number: an integer (`-3`), a decimal with optional exponent
/// (`0.125`, `-1.5e-3`) or a fraction `p/q` with q > 0. Only a leading `-` is allowed.
pub fn parse_q(s: &str) -> Result<Q, String> {
    fail_if(s.len() > MAX_NUMBER_LEN, || format!("number longer than {MAX_NUMBER_LEN} characters"))?;
    let bad = || format!("not an exact number: {s:?} (expected an integer, a decimal or p/q)");
    let (neg, body) = (s.starts_with('-'), s.strip_prefix('-').unwrap_or(s));
    let v = if let Some((p, q)) = body.split_once('/') {
        let (p, q) = (digits(p).ok_or_else(bad)?, digits(q).ok_or_else(bad)?);
        if q.is_zero() {
            return Err(format!("zero denominator in {s:?}"));
        }
        Q::new(p, q)
    } else {
        parse_decimal(body).map_err(|e| format!("{}: {e}", bad()))?
    };
    Ok(if neg { -v } else { v })
}

fn digits(s: &str) -> Option<BigInt> {
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    // Up to 19 digits fit a u64: no big-integer parse (most numbers of a certificate, e.g. the
    // zeros of a dense linearized M: 3.99 million of 4 million entries at N = 1000).
    if s.len() <= 19 {
        return s.parse::<u64>().ok().map(BigInt::from);
    }
    BigInt::parse_bytes(s.as_bytes(), 10)
}

/// Parses an unsigned decimal `DIGITS ['.' DIGITS] [('e'|'E') ['+'|'-'] DIGITS]` exactly.
pub fn parse_decimal(s: &str) -> Result<Q, String> {
    let (mant, exp) = s.split_once(['e', 'E']).map_or((s, None), |(m, e)| (m, Some(e)));
    let (int, frac) = mant.split_once('.').unwrap_or((mant, ""));
    fail_if(int.is_empty() || (mant.contains('.') && frac.is_empty()), || String::from("malformed digits"))?;
    let m = if frac.is_empty() { digits(int) } else { digits(&format!("{int}{frac}")) }.ok_or("malformed digits")?;
    let mut e: i64 = 0;
    if let Some(es) = exp {
        let (eneg, ed) = (es.starts_with('-'), es.strip_prefix(['-', '+']).unwrap_or(es));
        fail_if(ed.is_empty() || ed.len() > 6 || !ed.bytes().all(|b| b.is_ascii_digit()), || {
            String::from("malformed or too large exponent")
        })?;
        e = ed.parse::<i64>().map_err(|_| "malformed exponent")?;
        fail_if(e > MAX_EXPONENT, || format!("exponent beyond ±{MAX_EXPONENT}"))?;
        e = if eneg { -e } else { e };
    }
    let e = e - frac.len() as i64;
    let ten = BigInt::from(10u32);
    Ok(if e == 0 {
        Q::from_integer(m)
    } else if e > 0 {
        Q::from_integer(m * num_traits::pow(ten, e as usize))
    } else {
        Q::new(m, num_traits::pow(ten, (-e) as usize))
    })
}

/// The exact rational value of a finite f64 (`None` for NaN and ±∞).
pub fn f64_to_q(x: f64) -> Option<Q> {
    if !x.is_finite() {
        return None;
    }
    let bits = x.to_bits();
    let neg = bits >> 63 == 1;
    let ebits = ((bits >> 52) & 0x7ff) as i64;
    let frac = bits & ((1u64 << 52) - 1);
    let (mut m, mut e) = if ebits == 0 { (frac, -1074) } else { (frac | (1u64 << 52), ebits - 1075) };
    if m == 0 {
        return Some(Q::zero());
    }
    let tz = m.trailing_zeros();
    m >>= tz;
    e += i64::from(tz);
    let n = if neg { -BigInt::from(m) } else { BigInt::from(m) };
    Some(if e >= 0 {
        Q::from_integer(n << (e as usize))
    } else {
        // m is odd, so n / 2^-e is already in lowest terms.
        Q::new_raw(n, BigInt::one() << ((-e) as usize))
    })
}

/// 2^k for −1022 ≤ k ≤ 1023 (a normal number, exact).
fn pow2(k: i64) -> f64 {
    f64::from_bits(((k + 1023) as u64) << 52)
}

/// A close (not directed) f64 approximation of q; only a starting point for `q_down`.
fn approx(q: &Q) -> f64 {
    if q.is_zero() {
        return 0.0;
    }
    let n = q.numer().abs();
    let d = q.denom();
    let shift = 64 - (n.bits() as i64 - d.bits() as i64);
    let quo = if shift >= 0 { (n << (shift as usize)) / d } else { n / (d << ((-shift) as usize)) };
    let mut x = quo.to_f64().unwrap_or(f64::MAX) * if q.is_negative() { -1.0 } else { 1.0 };
    let mut k = -shift;
    while k > 1000 && x.is_finite() {
        x *= pow2(1000);
        k -= 1000;
    }
    while k < -1000 && x != 0.0 {
        x *= pow2(-1000);
        k += 1000;
    }
    if k.abs() <= 1000 {
        x *= pow2(k);
    }
    x
}

/// The largest f64 ≤ q (−∞ if q is below −f64::MAX).
pub fn q_down(q: &Q) -> f64 {
    let mut c = approx(q);
    if c == f64::INFINITY {
        c = f64::MAX;
    }
    if c == f64::NEG_INFINITY {
        return c;
    }
    while f64_to_q(c).is_some_and(|cq| qcmp(&cq, q).is_gt()) {
        c = c.next_down();
        if c.is_infinite() {
            return c;
        }
    }
    loop {
        let n = c.next_up();
        match f64_to_q(n) {
            Some(nq) if qcmp(&nq, q).is_le() => c = n,
            _ => break,
        }
    }
    c + 0.0
}

/// The smallest f64 ≥ q (+∞ if q is above f64::MAX).
pub fn q_up(q: &Q) -> f64 {
    -q_down(&-q) + 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn q(s: &str) -> Q {
        parse_q(s).unwrap()
    }

    #[test]
    fn syntax() {
        assert_eq!(q("-3"), Q::from_integer((-3).into()));
        assert_eq!(q("0.125"), Q::new(1.into(), 8.into()));
        assert_eq!(q("-1.5e-3"), Q::new((-3).into(), 2000.into()));
        assert_eq!(q("6/4"), Q::new(3.into(), 2.into()));
        assert_eq!(q("1E+2"), Q::from_integer(100.into()));
        for bad in ["", "-", "1.", ".5", "+1", "1/0", "1/-2", "NaN", "inf", "1e", "1e1001", "0x10", "1 ", "--1", "1/2/3", "1e9999999"] {
            assert!(parse_q(bad).is_err(), "{bad}");
        }
        assert!(parse_q(&"1".repeat(3000)).is_err());
    }

    proptest::proptest! {
        /// Decimals read exactly, against the big-integer reading of all their digits.
        #[test]
        fn decimals_are_exact(int in "[0-9]{1,30}", frac in "[0-9]{0,30}", e in -40i64..40) {
            let s = match (frac.is_empty(), e) {
                (true, 0) => int.clone(),
                (true, _) => format!("{int}e{e}"),
                (false, _) => format!("{int}.{frac}e{e}"),
            };
            let m = BigInt::parse_bytes(format!("{int}{frac}").as_bytes(), 10).unwrap();
            let k = e - frac.len() as i64;
            let ten = num_traits::pow(BigInt::from(10), k.unsigned_abs() as usize);
            let want = if k >= 0 { Q::from_integer(m * ten) } else { Q::new(m, ten) };
            proptest::prop_assert_eq!(parse_q(&s).unwrap(), want.clone());
            proptest::prop_assert_eq!(parse_q(&format!("-{s}")).unwrap(), -want);
        }

        /// The shift-reduced dyadic sum and product are num-rational's, reduced the same way
        /// (so `==` on the raw parts, not only on the values); other denominators fall through.
        #[test]
        fn dyadic_ops_are_exact(m in proptest::collection::vec((-(1i64 << 40)..(1i64 << 40), 0u32..70), 2), k in proptest::collection::vec(0u32..90, 2), odd in 0u32..2) {
            // Numerators with trailing zeros (and 0 itself), denominators 2^k, or 3·2^k.
            let n = |j: usize| BigInt::from(m[j].0 >> (m[j].1 % 41)) << m[j].1;
            let d = |j: usize| BigInt::from(if odd == 1 && j == 1 { 3 } else { 1 }) << k[j];
            let (a, b) = (Q::new(n(0), d(0)), Q::new(n(1), d(1)));
            for (mul, want) in [(true, &a * &b), (false, &a + &b)] {
                let got = qop(&a, &b, mul);
                proptest::prop_assert_eq!((got.numer(), got.denom()), (want.numer(), want.denom()));
            }
        }
    }

    #[test]
    fn work_meter() {
        let w = Work::new(1000);
        let (a, b) = (q("1/3"), q(&"9".repeat(200)));
        assert_eq!(w.op(&a, &b, |a, b| a * b).unwrap(), Q::new(BigInt::from(3), BigInt::one()) * &b / Q::from_integer(9.into()));
        assert_eq!(w.used.get(), 26 * 26); // bits 4 + 666: 10 limbs, + 16
        assert_eq!(w.op(&a, &b, |a, b| a + b).unwrap_err(), "the exact arithmetic needs more than 1000 units of work, beyond the limit");
        assert!(sized(Q::from_integer(BigInt::from(10).pow(4933u32))).unwrap_err().ends_with("beyond the limit of 16384 bits"));
    }

    #[test]
    fn conversions() {
        for x in [0.0, 1.0, -2.5, 0.1, 1e-310, f64::MAX, f64::MIN_POSITIVE, 5e-324, -1e300] {
            let r = f64_to_q(x).unwrap();
            assert_eq!(q_down(&r), x);
            assert_eq!(q_up(&r), x);
        }
        let third = q("1/3");
        let (d, u) = (q_down(&third), q_up(&third));
        assert_eq!(d.next_up(), u);
        assert!(f64_to_q(d).unwrap() < third && f64_to_q(u).unwrap() > third);
        let huge = q("1e400");
        assert_eq!(q_down(&huge), f64::MAX);
        assert_eq!(q_up(&huge), f64::INFINITY);
        let tiny = q("1e-400");
        assert_eq!(q_down(&tiny), 0.0);
        assert_eq!(q_up(&tiny), 5e-324);
        assert_eq!(q_up(&-tiny.clone()), 0.0);
    }
}
