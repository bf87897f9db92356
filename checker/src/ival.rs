//! Outward-rounded interval arithmetic on f64 — the only module that rounds.
//!
//! Every operation returns an interval containing the exact real result for every choice
//! of reals in its operand intervals. IEEE-754 +, −, ×, ÷, √ are correctly rounded to
//! nearest, so the exact result of one operation lies strictly between the neighbours of
//! the rounded one: `next_down` / `next_up` of it bound it (the `*_rd` / `*_ru` helpers).
//! Sums use TwoSum (exact in round-to-nearest) to learn the sign of the rounding error and
//! move only when the sum was inexact. The FPU rounding mode is never read or changed;
//! Rust guarantees round-to-nearest-even.
//!
//! Invariant: `lo ≤ hi`, `lo < +∞`, `hi > −∞` (an infinite bound means "unbounded"), or
//! both bounds NaN: "undefined" (a division by an interval containing 0, √ of a negative
//! number). NaN propagates, and every comparison a leaf makes is false on NaN, so an
//! undefined value never proves anything.
//!
//! exp, sin, cos and tanh are enclosed by argument reduction and Taylor polynomials with
//! rigorous remainders, built only on the operations above; π comes from Machin's formula
//! evaluated in exact rationals. No platform or libm transcendental function is used.

use crate::num::{q_down, q_up, Q};
use num_traits::Zero;
use std::ops::{Add, Div, Mul, Neg, Sub};
use std::sync::OnceLock;

/// A closed interval [lo, hi] of reals (see the module docs for the invariant).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Iv {
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
}

fn fmin(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.min(b)
    }
}
fn fmax(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

/// a + b rounded down. TwoSum: s + e = a + b exactly; e < 0 means s is above the sum.
fn add_rd(a: f64, b: f64) -> f64 {
    let s = a + b;
    if s.is_infinite() {
        // Finite operands overflowed: the sum exceeds f64::MAX in magnitude.
        return if s > 0.0 { f64::MAX } else { s };
    }
    let bb = s - a;
    let e = (a - (s - bb)) + (b - bb);
    if e >= 0.0 {
        s
    } else {
        s.next_down()
    }
}
/// a + b rounded up (mirror of `add_rd`).
fn add_ru(a: f64, b: f64) -> f64 {
    -add_rd(-a, -b)
}
/// True for ±2^k, k normal: multiplying a number by it is exact unless the result
/// overflows or is subnormal.
fn pow2ish(x: f64) -> bool {
    x.is_normal() && x.to_bits() & ((1u64 << 52) - 1) == 0
}

/// a · b rounded down: exact if a factor is 0, or a factor is ±2^k and the product is
/// normal; else next_down(fl(a·b)).
fn mul_rd(a: f64, b: f64) -> f64 {
    if a == 0.0 || b == 0.0 {
        return 0.0;
    }
    let p = a * b;
    if p == f64::INFINITY {
        f64::MAX
    } else if p.is_normal() && (pow2ish(a) || pow2ish(b)) {
        p
    } else {
        p.next_down()
    }
}
/// a · b rounded up.
fn mul_ru(a: f64, b: f64) -> f64 {
    -mul_rd(-a, b)
}
/// a / b rounded down (b ≠ 0): exact if a = 0, or b = ±2^k and the quotient is normal.
fn div_rd(a: f64, b: f64) -> f64 {
    if a == 0.0 {
        return 0.0;
    }
    let q = a / b;
    if q == f64::INFINITY {
        f64::MAX
    } else if q.is_normal() && pow2ish(b) {
        q
    } else {
        q.next_down()
    }
}
/// a / b rounded up (b ≠ 0).
fn div_ru(a: f64, b: f64) -> f64 {
    -div_rd(-a, b)
}

impl Iv {
    /// The undefined interval.
    pub const NAN: Iv = Iv { lo: f64::NAN, hi: f64::NAN };
    /// [0, 0].
    pub const ZERO: Iv = Iv { lo: 0.0, hi: 0.0 };
    /// [1, 1].
    pub const ONE: Iv = Iv { lo: 1.0, hi: 1.0 };
    /// [−1, 1].
    pub const UNIT: Iv = Iv { lo: -1.0, hi: 1.0 };

    /// [lo, hi]; NaN if either bound is NaN or lo > hi.
    pub fn new(lo: f64, hi: f64) -> Iv {
        if lo <= hi {
            Iv { lo, hi }
        } else {
            Iv::NAN
        }
    }
    /// The degenerate interval [x, x].
    pub fn point(x: f64) -> Iv {
        Iv::new(x, x)
    }
    /// The tightest f64 interval containing the rational q.
    pub fn from_q(q: &Q) -> Iv {
        Iv::new(q_down(q), q_up(q))
    }
    /// True if a bound is NaN (undefined value).
    pub fn is_nan(self) -> bool {
        self.lo.is_nan() || self.hi.is_nan()
    }
    /// True for exactly [0, 0].
    pub fn is_zero(self) -> bool {
        self.lo == 0.0 && self.hi == 0.0
    }
    /// True if 0 ∈ [lo, hi] (false for NaN).
    pub fn contains_zero(self) -> bool {
        self.lo <= 0.0 && self.hi >= 0.0
    }
    /// max(|lo|, |hi|) (NaN for NaN).
    pub fn mag(self) -> f64 {
        fmax(self.lo.abs(), self.hi.abs())
    }
    /// A point inside the interval (its rounded midpoint, clamped).
    pub fn mid(self) -> f64 {
        if !(self.lo.is_finite() && self.hi.is_finite()) {
            return if self.lo.is_finite() {
                self.lo
            } else if self.hi.is_finite() {
                self.hi
            } else {
                0.0
            };
        }
        (0.5 * self.lo + 0.5 * self.hi).clamp(self.lo, self.hi)
    }
    /// Intersection with [lo, hi] (used only with bounds known to hold for the function).
    pub fn clamp(self, lo: f64, hi: f64) -> Iv {
        if self.is_nan() {
            return Iv::NAN;
        }
        Iv::new(fmax(self.lo, lo).min(hi), fmin(self.hi, hi).max(lo))
    }

    /// x² (tighter than x·x when 0 ∈ x): [0, max(lo², hi²)] if 0 ∈ x.
    pub fn sqr(self) -> Iv {
        if self.is_nan() {
            Iv::NAN
        } else if self.lo >= 0.0 {
            Iv::new(mul_rd(self.lo, self.lo), mul_ru(self.hi, self.hi))
        } else if self.hi <= 0.0 {
            Iv::new(mul_rd(self.hi, self.hi), mul_ru(self.lo, self.lo))
        } else {
            let m = self.mag();
            Iv::new(0.0, mul_ru(m, m))
        }
    }
    /// 1/x = [1/hi, 1/lo] for 0 ∉ x (1/x is decreasing on each half-line); NaN otherwise.
    pub fn recip(self) -> Iv {
        Iv::ONE / self
    }
    /// √x = [√lo, √hi] (increasing); NaN if lo < 0.
    pub fn sqrt(self) -> Iv {
        if self.is_nan() || self.lo < 0.0 {
            return Iv::NAN;
        }
        let lo = self.lo.sqrt().next_down();
        Iv::new(if lo < 0.0 { 0.0 } else { lo }, self.hi.sqrt().next_up())
    }
    /// xⁿ for an integer n (x⁰ = 1; negative n = 1/x^|n|).
    pub fn powi(self, n: i64) -> Iv {
        if self.is_nan() {
            return Iv::NAN;
        }
        if n < 0 {
            return self.powi(n.unsigned_abs() as i64).recip();
        }
        let n = n as u64;
        match n {
            0 => Iv::ONE,
            1 => self,
            2 => self.sqr(),
            _ if n.is_multiple_of(2) => {
                // Even: xⁿ = |x|ⁿ, increasing in |x|.
                let (a, b) = if self.lo >= 0.0 {
                    (self.lo, self.hi)
                } else if self.hi <= 0.0 {
                    (-self.hi, -self.lo)
                } else {
                    (0.0, self.mag())
                };
                Iv::new(pow_rd(a, n), pow_ru(b, n))
            }
            _ => {
                // Odd: xⁿ increasing; (−a)ⁿ = −aⁿ.
                let lo = if self.lo >= 0.0 { pow_rd(self.lo, n) } else { -pow_ru(-self.lo, n) };
                let hi = if self.hi >= 0.0 { pow_ru(self.hi, n) } else { -pow_rd(-self.hi, n) };
                Iv::new(lo, hi)
            }
        }
    }
    /// e^x = [exp↓(lo), exp↑(hi)] (increasing).
    pub fn exp(self) -> Iv {
        if self.is_nan() {
            return Iv::NAN;
        }
        let a = exp_point(self.lo);
        if self.lo == self.hi {
            return a;
        }
        Iv::new(a.lo, exp_point(self.hi).hi)
    }
    /// tanh x = [tanh↓(lo), tanh↑(hi)] (increasing).
    pub fn tanh(self) -> Iv {
        if self.is_nan() {
            return Iv::NAN;
        }
        let a = tanh_point(self.lo);
        if self.lo == self.hi {
            return a;
        }
        Iv::new(a.lo, tanh_point(self.hi).hi)
    }
    /// (sin x, cos x) over the interval, with extremum detection.
    pub fn sin_cos(self) -> (Iv, Iv) {
        if self.is_nan() {
            return (Iv::NAN, Iv::NAN);
        }
        if !(self.lo.is_finite() && self.hi.is_finite()) || self.hi - self.lo > 6.0 {
            return (Iv::UNIT, Iv::UNIT);
        }
        let (sa, ca) = sincos_point(self.lo);
        if self.lo == self.hi {
            return (sa, ca);
        }
        let (sb, cb) = sincos_point(self.hi);
        let k = consts();
        // May [lo, hi] contain shift + 2πn for an integer n? With t(x) = (x − shift)/(2π)
        // enclosed outward, such n satisfy ceil(t(lo)↓) ≤ n ≤ t(hi)↑: a sound superset.
        let hits = |shift: Iv| {
            let ta = (Iv::point(self.lo) - shift) / k.two_pi;
            let tb = (Iv::point(self.hi) - shift) / k.two_pi;
            ta.lo.ceil() <= tb.hi || ta.lo.is_nan() || tb.hi.is_nan()
        };
        let half = k.half_pi;
        let range = |a: Iv, b: Iv, has_max: bool, has_min: bool| {
            let lo = if has_min { -1.0 } else { fmin(a.lo, b.lo) };
            let hi = if has_max { 1.0 } else { fmax(a.hi, b.hi) };
            Iv::new(lo, hi).clamp(-1.0, 1.0)
        };
        // sin: maxima at π/2 + 2πn, minima at −π/2 + 2πn; cos: maxima at 2πn, minima at π + 2πn.
        let s = range(sa, sb, hits(half), hits(-half));
        let c = range(ca, cb, hits(Iv::ZERO), hits(k.pi));
        (s, c)
    }
}

/// aⁿ rounded down, a ≥ 0: binary powering with every product rounded down (all partial
/// products are ≥ 0, so rounding each down keeps a lower bound).
fn pow_rd(a: f64, n: u64) -> f64 {
    let (mut base, mut e, mut acc) = (a, n, 1.0);
    while e > 0 {
        if e & 1 == 1 {
            acc = mul_rd(acc, base);
        }
        e >>= 1;
        if e > 0 {
            base = mul_rd(base, base);
        }
    }
    acc
}
/// aⁿ rounded up, a ≥ 0.
fn pow_ru(a: f64, n: u64) -> f64 {
    let (mut base, mut e, mut acc) = (a, n, 1.0);
    while e > 0 {
        if e & 1 == 1 {
            acc = mul_ru(acc, base);
        }
        e >>= 1;
        if e > 0 {
            base = mul_ru(base, base);
        }
    }
    acc
}

impl Add for Iv {
    type Output = Iv;
    /// [a, b] + [c, d] = [a + c ↓, b + d ↑].
    fn add(self, o: Iv) -> Iv {
        if self.is_nan() || o.is_nan() {
            return Iv::NAN;
        }
        Iv::new(add_rd(self.lo, o.lo), add_ru(self.hi, o.hi))
    }
}
impl Sub for Iv {
    type Output = Iv;
    /// [a, b] − [c, d] = [a − d ↓, b − c ↑].
    fn sub(self, o: Iv) -> Iv {
        self + (-o)
    }
}
impl Neg for Iv {
    type Output = Iv;
    /// −[a, b] = [−b, −a] (exact).
    fn neg(self) -> Iv {
        Iv { lo: -self.hi, hi: -self.lo }
    }
}
impl Mul for Iv {
    type Output = Iv;
    /// [a, b]·[c, d]: the extreme products by sign case, each rounded outward.
    fn mul(self, o: Iv) -> Iv {
        let (a, b) = (self, o);
        if a.is_nan() || b.is_nan() {
            return Iv::NAN;
        }
        if a.is_zero() || b.is_zero() {
            return Iv::ZERO;
        }
        let (lo, hi) = if a.lo >= 0.0 {
            if b.lo >= 0.0 {
                (mul_rd(a.lo, b.lo), mul_ru(a.hi, b.hi))
            } else if b.hi <= 0.0 {
                (mul_rd(a.hi, b.lo), mul_ru(a.lo, b.hi))
            } else {
                (mul_rd(a.hi, b.lo), mul_ru(a.hi, b.hi))
            }
        } else if a.hi <= 0.0 {
            if b.lo >= 0.0 {
                (mul_rd(a.lo, b.hi), mul_ru(a.hi, b.lo))
            } else if b.hi <= 0.0 {
                (mul_rd(a.hi, b.hi), mul_ru(a.lo, b.lo))
            } else {
                (mul_rd(a.lo, b.hi), mul_ru(a.lo, b.lo))
            }
        } else if b.lo >= 0.0 {
            (mul_rd(a.lo, b.hi), mul_ru(a.hi, b.hi))
        } else if b.hi <= 0.0 {
            (mul_rd(a.hi, b.lo), mul_ru(a.lo, b.lo))
        } else {
            (fmin(mul_rd(a.lo, b.hi), mul_rd(a.hi, b.lo)), fmax(mul_ru(a.lo, b.lo), mul_ru(a.hi, b.hi)))
        };
        Iv::new(lo, hi)
    }
}
impl Div for Iv {
    type Output = Iv;
    /// [a, b]/[c, d] for 0 ∉ [c, d], by sign case; NaN (undefined) if 0 ∈ [c, d].
    fn div(self, o: Iv) -> Iv {
        let (a, b) = (self, o);
        if a.is_nan() || b.is_nan() || b.contains_zero() {
            return Iv::NAN;
        }
        let (lo, hi) = if b.lo > 0.0 {
            if a.lo >= 0.0 {
                (div_rd(a.lo, b.hi), div_ru(a.hi, b.lo))
            } else if a.hi <= 0.0 {
                (div_rd(a.lo, b.lo), div_ru(a.hi, b.hi))
            } else {
                (div_rd(a.lo, b.lo), div_ru(a.hi, b.lo))
            }
        } else if a.lo >= 0.0 {
            (div_rd(a.hi, b.hi), div_ru(a.lo, b.lo))
        } else if a.hi <= 0.0 {
            (div_rd(a.hi, b.lo), div_ru(a.lo, b.hi))
        } else {
            (div_rd(a.hi, b.hi), div_ru(a.lo, b.hi))
        };
        Iv::new(lo, hi)
    }
}

/// Rigorous constants: π and the Cody–Waite split π/2 = c1 + c2 + c3 (c1, c2 with 33
/// significant bits, so k·c1 and k·c2 are exact for |k| < 2^20; c3 an interval).
pub struct Consts {
    /// π.
    pub pi: Iv,
    /// π/2.
    pub half_pi: Iv,
    /// 2π.
    pub two_pi: Iv,
    c1: f64,
    c2: f64,
    c3: Iv,
}

/// Bounds of atan(1/n) from its alternating series Σ (−1)^k / ((2k+1) n^(2k+1)): two
/// consecutive partial sums bracket the value (terms decrease in magnitude).
fn atan_inv(n: u32, terms: usize) -> (Q, Q) {
    let n = Q::from_integer(n.into());
    let n2 = &n * &n;
    let mut pow = n.clone();
    let mut s = Q::zero();
    let mut prev = Q::zero();
    for k in 0..terms {
        prev = s.clone();
        let t = (Q::from_integer((2 * k + 1).into()) * &pow).recip();
        if k % 2 == 0 {
            s += t;
        } else {
            s -= t;
        }
        pow = &pow * &n2;
    }
    if prev < s {
        (prev, s)
    } else {
        (s, prev)
    }
}

/// π ∈ [lo, hi] by Machin: π = 16 atan(1/5) − 4 atan(1/239), error < 10^-60.
pub fn pi_bounds() -> (Q, Q) {
    let (a_lo, a_hi) = atan_inv(5, 45);
    let (b_lo, b_hi) = atan_inv(239, 14);
    let k16 = Q::from_integer(16.into());
    let k4 = Q::from_integer(4.into());
    (&k16 * a_lo - &k4 * &b_hi, &k16 * a_hi - &k4 * b_lo)
}

/// The process-wide constants (computed once, in exact rationals).
pub fn consts() -> &'static Consts {
    static C: OnceLock<Consts> = OnceLock::new();
    C.get_or_init(|| {
        let (lo, hi) = pi_bounds();
        let two = Q::from_integer(2.into());
        let (hlo, hhi) = (&lo / &two, &hi / &two);
        let trunc = |x: &Q, bits: usize| {
            let s = Q::from_integer(num_bigint::BigInt::from(1) << bits);
            (x * &s).floor() / s
        };
        let c1 = trunc(&hlo, 32);
        let c2 = trunc(&(&hlo - &c1), 65);
        let rest_lo = &hlo - &c1 - &c2;
        let rest_hi = &hhi - &c1 - &c2;
        Consts {
            pi: Iv::new(q_down(&lo), q_up(&hi)),
            half_pi: Iv::new(q_down(&hlo), q_up(&hhi)),
            two_pi: Iv::new(q_down(&(&lo * &two)), q_up(&(&hi * &two))),
            c1: q_down(&c1),
            c2: q_down(&c2),
            c3: Iv::new(q_down(&rest_lo), q_up(&rest_hi)),
        }
    })
}

const TINY: f64 = 5.421010862427522e-20; // 2^-64
const NFACT: usize = 48;

/// Enclosures of 1/k! for k < NFACT, from exact rationals (each within one ulp).
fn inv_fact() -> &'static [Iv; NFACT] {
    static F: OnceLock<[Iv; NFACT]> = OnceLock::new();
    F.get_or_init(|| {
        let mut out = [Iv::ONE; NFACT];
        let mut f = Q::from_integer(1.into());
        for (k, o) in out.iter_mut().enumerate().skip(1) {
            f *= Q::from_integer(k.into());
            *o = Iv::from_q(&f.recip());
        }
        out
    })
}

/// The smallest n ≥ 1 (n + 1 < NFACT) with m^(n+1)/(n+1)! ≤ tol; only a choice of
/// truncation, the remainder itself is bounded rigorously by the caller.
fn terms_for(m: f64, tol: f64, step: usize) -> usize {
    let c = inv_fact();
    let mut n = step;
    while n + step < NFACT - 1 && pow_ru(m, (n + 1) as u64) * c[n + 1].hi > tol {
        n += step;
    }
    n
}

/// Horner: Σ_k coef(k)·y^k for k ≤ n.
fn horner(y: Iv, n: usize, coef: impl Fn(usize) -> Iv) -> Iv {
    let mut p = coef(n);
    for k in (0..n).rev() {
        p = p * y + coef(k);
    }
    p
}

/// e^r for |r| ≤ 1/2 from Σ_{k≤N} r^k/k! plus the Lagrange remainder
/// |R| = e^ξ |r|^{N+1}/(N+1)! ≤ 2·|r|^{N+1}/(N+1)! (e^{1/2} < 2).
fn exp_small(r: f64) -> Iv {
    let c = inv_fact();
    let m = r.abs();
    let n = terms_for(m, TINY, 1);
    let rem = mul_ru(2.0, mul_ru(pow_ru(m, (n + 1) as u64), c[n + 1].hi));
    horner(Iv::point(r), n, |k| c[k]) + Iv::new(-rem, rem)
}

/// e^x for a point x: halve x exactly until |r| ≤ 1/2, e^x = (e^r)^(2^k) by k squarings.
fn exp_point(x: f64) -> Iv {
    if x.is_nan() {
        return Iv::NAN;
    }
    if x > 709.79 {
        // ln(f64::MAX) < 709.783: e^x > f64::MAX.
        return Iv::new(f64::MAX, f64::INFINITY);
    }
    if x < -745.2 {
        // e^x < 2^-1075 < the smallest subnormal.
        return Iv::new(0.0, f64::from_bits(1));
    }
    let (mut r, mut k) = (x, 0);
    while r.abs() > 0.5 {
        r *= 0.5;
        k += 1;
    }
    let mut e = exp_small(r);
    for _ in 0..k {
        e = e.sqr();
    }
    e.clamp(0.0, f64::INFINITY)
}

/// tanh x for 0 < x ≤ 1/2 as sinh/cosh from their Taylor polynomials in y = x² up to
/// degree 2K+1 / 2K. Both tails are positive and below the exp tail
/// Σ_{n>2K+1} x^n/n! ≤ e^x x^{2K+2}/(2K+2)! ≤ 2 x^{2K+2}/(2K+2)!.
fn tanh_small(x: f64) -> Iv {
    let c = inv_fact();
    let kk = terms_for(x, x * TINY, 2) / 2;
    let y = Iv::point(x).sqr();
    let tail = mul_ru(2.0, mul_ru(pow_ru(x, (2 * kk + 2) as u64), c[2 * kk + 2].hi));
    let s = Iv::point(x) * horner(y, kk, |k| c[2 * k + 1]) + Iv::new(0.0, tail);
    let ch = horner(y, kk, |k| c[2 * k]) + Iv::new(0.0, tail);
    (s / ch).clamp(0.0, 1.0)
}

/// tanh x for a point x: odd; sinh/cosh series for |x| ≤ 1/2; else 1 − 2/(e^{2x} + 1).
fn tanh_point(x: f64) -> Iv {
    if x.is_nan() {
        return Iv::NAN;
    }
    if x < 0.0 {
        return -tanh_point(-x);
    }
    if x == 0.0 {
        return Iv::ZERO;
    }
    if x <= 0.5 {
        return tanh_small(x);
    }
    let e = exp_point(2.0 * x); // 2x exact (no overflow: x ≤ f64::MAX/2 or e = [MAX, ∞])
    let e = if x > 354.0 { Iv::new(f64::MAX, f64::INFINITY) } else { e };
    (Iv::ONE - Iv::point(2.0) / (e + Iv::ONE)).clamp(0.0, 1.0)
}

/// (sin r, cos r) for an interval r with |r| < 1 by Taylor polynomials in y = r² of
/// degree 2K+1 (sin) and 2K (cos). Lagrange (|sin⁽ⁿ⁾|, |cos⁽ⁿ⁾| ≤ 1): the remainders are
/// ≤ |r|^{2K+3}/(2K+3)! and ≤ |r|^{2K+2}/(2K+2)!, both ≤ |r|^{2K+2}/(2K+2)! as |r| < 1.
fn sin_cos_small(r: Iv) -> (Iv, Iv) {
    let c = inv_fact();
    let m = r.mag();
    if m.is_nan() || m >= 1.0 {
        return (Iv::UNIT, Iv::UNIT);
    }
    let kk = terms_for(m, m * TINY, 2) / 2;
    let y = r.sqr();
    let sign = |k: usize, v: Iv| if k.is_multiple_of(2) { v } else { -v };
    let e = mul_ru(pow_ru(m, (2 * kk + 2) as u64), c[2 * kk + 2].hi);
    let s = r * horner(y, kk, |k| sign(k, c[2 * k + 1])) + Iv::new(-e, e);
    let co = horner(y, kk, |k| sign(k, c[2 * k])) + Iv::new(-e, e);
    (s, co)
}

/// (sin x, cos x) for a point x: x = k·π/2 + r with π/2 = c1 + c2 + c3 (Cody–Waite, the
/// products k·c1 and k·c2 exact), then the quadrant k mod 4 picks ±sin r / ±cos r.
fn sincos_point(x: f64) -> (Iv, Iv) {
    if x.is_nan() {
        return (Iv::NAN, Iv::NAN);
    }
    if x.abs() > 1.0e6 {
        return (Iv::UNIT, Iv::UNIT);
    }
    let k = consts();
    let q = (x / k.c1).round();
    let r = Iv::point(x) - Iv::point(q * k.c1) - Iv::point(q * k.c2) - Iv::point(q) * k.c3;
    let (s, c) = sin_cos_small(r);
    let (s, c) = match (q as i64).rem_euclid(4) {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    };
    (s.clamp(-1.0, 1.0), c.clamp(-1.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::num::f64_to_q;
    use proptest::prelude::*;

    fn rq(x: f64) -> Q {
        f64_to_q(x).unwrap()
    }
    fn contains(i: Iv, v: &Q) -> bool {
        !i.is_nan() && (i.lo == f64::NEG_INFINITY || rq(i.lo) <= *v) && (i.hi == f64::INFINITY || *v <= rq(i.hi))
    }
    fn contains_range(i: Iv, lo: &Q, hi: &Q) -> bool {
        !i.is_nan() && rq(i.lo) <= *lo && *hi <= rq(i.hi)
    }

    /// f64s over many magnitudes, with the edge cases.
    fn num() -> impl Strategy<Value = f64> {
        prop_oneof![
            Just(0.0),
            Just(1.0),
            Just(-1.0),
            Just(5e-324),
            Just(f64::MIN_POSITIVE),
            (-1.0e3f64..1.0e3),
            (-1.0f64..1.0),
            (any::<bool>(), 1.0f64..2.0, -1000i32..1000).prop_map(|(s, m, e)| if s { -m * 2f64.powi(e) } else { m * 2f64.powi(e) }),
        ]
    }
    fn iv() -> impl Strategy<Value = Iv> {
        (num(), num()).prop_map(|(a, b)| Iv::new(a.min(b), a.max(b)))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]
        #[test]
        fn basic_ops_enclose(a in iv(), b in iv()) {
            let pts = |i: Iv| [rq(i.lo), rq(i.hi), (rq(i.lo) + rq(i.hi)) / Q::from_integer(2.into())];
            for x in pts(a) {
                for y in pts(b) {
                    prop_assert!(contains(a + b, &(&x + &y)));
                    prop_assert!(contains(a - b, &(&x - &y)));
                    prop_assert!(contains(a * b, &(&x * &y)));
                    if b.contains_zero() {
                        prop_assert!((a / b).is_nan());
                    } else {
                        prop_assert!(contains(a / b, &(&x / &y)));
                    }
                    prop_assert!(contains(a.sqr(), &(&x * &x)));
                    prop_assert!(contains(a.powi(3), &(&x * &x * &x)));
                }
            }
        }

        #[test]
        fn sqrt_encloses(x in num()) {
            let x = x.abs();
            let s = Iv::point(x).sqrt();
            let v = rq(x);
            prop_assert!(rq(s.lo) * rq(s.lo) <= v && v <= rq(s.hi) * rq(s.hi));
            prop_assert!(s.hi <= s.lo.next_up().next_up());
        }

        #[test]
        fn transcendental_points(i in -30_000i64..30_000, frac in prop_oneof![Just(0.0), 0.0f64..1.0]) {
            let x = i as f64 / 1024.0 + frac * 1e-3;
            let xq = rq(x);
            let (elo, ehi) = exp_ref(&xq);
            let e = Iv::point(x).exp();
            prop_assert!(contains_range(e, &elo, &ehi), "exp({x}) = {e:?}");
            prop_assert!(e.hi - e.lo <= 1e-13 * e.hi);
            let (tlo, thi) = tanh_ref(&xq);
            let t = Iv::point(x).tanh();
            prop_assert!(contains_range(t, &tlo, &thi), "tanh({x}) = {t:?}");
            prop_assert!(t.hi - t.lo <= 1e-14 * t.lo.abs().max(t.hi.abs()) + 1e-300);
            if x.abs() <= 20.0 {
                let (slo, shi, clo, chi) = sincos_ref(&xq);
                let (s, c) = Iv::point(x).sin_cos();
                prop_assert!(contains_range(s, &slo, &shi), "sin({x}) = {s:?}");
                prop_assert!(contains_range(c, &clo, &chi), "cos({x}) = {c:?}");
                prop_assert!(s.hi - s.lo <= 1e-14 + 1e-14 * s.hi.abs() && c.hi - c.lo <= 1e-14 + 1e-14 * c.hi.abs());
            }
        }

        #[test]
        fn transcendental_intervals(a in -8_000i64..8_000, w in 0i64..8_000) {
            let (lo, hi) = (a as f64 / 1024.0, (a + w) as f64 / 1024.0);
            let v = Iv::new(lo, hi);
            let (e, t, (s, c)) = (v.exp(), v.tanh(), v.sin_cos());
            for k in 0..=4 {
                let x = lo + (hi - lo) * k as f64 / 4.0;
                let xq = rq(x);
                let (l, h) = exp_ref(&xq);
                prop_assert!(contains_range(e, &l, &h));
                let (l, h) = tanh_ref(&xq);
                prop_assert!(contains_range(t, &l, &h));
                let (sl, sh, cl, ch) = sincos_ref(&xq);
                prop_assert!(contains_range(s, &sl, &sh) && contains_range(c, &cl, &ch), "{v:?} {s:?} {c:?} at {x}");
            }
        }
    }

    use num_bigint::BigInt;
    use num_traits::Signed;

    /// Fixed point with 256 fractional bits: value = n / 2^256.
    const FB: usize = 256;
    fn fx(x: &Q) -> BigInt {
        // Exact for the f64 inputs used here (denominators ≤ 2^1074 would not be, but the
        // test inputs have |x| ≥ 2^-60 or are 0).
        let v = x * Q::from_integer(BigInt::from(1) << FB);
        assert!(v.is_integer(), "fixed point not exact");
        v.to_integer()
    }
    fn unfx(n: &BigInt) -> Q {
        Q::new(n.clone(), BigInt::from(1) << FB)
    }
    fn div_floor(a: &BigInt, b: &BigInt) -> BigInt {
        num_integer::Integer::div_floor(a, b)
    }
    fn div_ceil(a: &BigInt, b: &BigInt) -> BigInt {
        -num_integer::Integer::div_floor(&-a, b)
    }
    /// Bounds [lo_k, hi_k] of |x|^k/k! for k = 0..=n, in fixed point, rounded outward.
    fn power_terms(ax: &BigInt, n: usize) -> Vec<(BigInt, BigInt)> {
        let one = BigInt::from(1) << FB;
        let mut out = vec![(one.clone(), one)];
        for k in 1..=n {
            let (l, h) = &out[k - 1];
            let d = BigInt::from(k) << FB;
            out.push((div_floor(&(l * ax), &d), div_ceil(&(h * ax), &d)));
        }
        out
    }

    /// e^x: the Taylor series with the Lagrange remainder |x|^{N+1}/(N+1)!·3^⌈x⌉ (x ≥ 0),
    /// and 1/e^{−x} for x < 0, in 256-bit fixed point rounded outward.
    fn exp_ref(x: &Q) -> (Q, Q) {
        if x.is_negative() {
            let (l, h) = exp_ref(&-x);
            return (h.recip(), l.recip());
        }
        let xi = fx(x);
        let m: usize = x.ceil().to_integer().to_string().parse().unwrap();
        let n = 60 + 4 * m;
        let t = power_terms(&xi, n + 1);
        let lo: BigInt = t[..=n].iter().map(|p| &p.0).sum();
        let hi: BigInt = t[..=n].iter().map(|p| &p.1).sum::<BigInt>() + &t[n + 1].1 * num_traits::pow(BigInt::from(3), m);
        (unfx(&lo), unfx(&hi))
    }
    fn tanh_ref(x: &Q) -> (Q, Q) {
        let two = Q::from_integer(2.into());
        let one = Q::from_integer(1.into());
        let (l, h) = exp_ref(&(x * &two));
        (&one - &two / (l + &one), &one - &two / (h + &one))
    }
    /// sin and cos by their Taylor series with the Lagrange remainder |x|^{N+1}/(N+1)!.
    fn sincos_ref(x: &Q) -> (Q, Q, Q, Q) {
        let n = 90;
        let t = power_terms(&fx(&x.abs()), n + 1);
        let neg = x.is_negative();
        let (mut slo, mut shi, mut clo, mut chi) = (BigInt::from(0), BigInt::from(0), BigInt::from(0), BigInt::from(0));
        for (k, (l, h)) in t[..=n].iter().enumerate() {
            // sign of x^k/k! in sin/cos: cos: (+, -) on k ≡ 0, 2; sin: (+, -) on k ≡ 1, 3, times sign(x)^k.
            let plus = matches!(k % 4, 0 | 1) ^ (neg && k % 2 == 1);
            let (a, b) = if k % 2 == 0 { (&mut clo, &mut chi) } else { (&mut slo, &mut shi) };
            if plus {
                *a += l;
                *b += h;
            } else {
                *a -= h;
                *b -= l;
            }
        }
        let r = &t[n + 1].1;
        (unfx(&(slo - r)), unfx(&(shi + r)), unfx(&(clo - r)), unfx(&(chi + r)))
    }

    #[test]
    fn pi_and_constants() {
        let (lo, hi) = pi_bounds();
        assert!(&hi - &lo < Q::new(1.into(), num_traits::pow(num_bigint::BigInt::from(10), 60)));
        let k = consts();
        assert_eq!(k.pi, Iv::new(std::f64::consts::PI, std::f64::consts::PI.next_up()));
        assert!(contains_range(k.half_pi + Iv::ZERO, &(&lo / Q::from_integer(2.into())), &(&hi / Q::from_integer(2.into()))));
        assert_eq!(Iv::ZERO.exp(), Iv::ONE);
        assert_eq!(Iv::ZERO.sin_cos(), (Iv::ZERO, Iv::ONE));
        assert_eq!(Iv::ZERO.tanh(), Iv::ZERO);
        assert!(Iv::new(-1.0, 1.0).sqrt().is_nan());
        assert!(Iv::new(-1.0, 1.0).recip().is_nan());
        assert_eq!(Iv::new(1.0, 2.0).sin_cos().0.hi, 1.0);
        assert_eq!(Iv::new(3.0, 3.5).sin_cos().1.lo, -1.0);
        assert_eq!(Iv::point(800.0).exp().hi, f64::INFINITY);
        assert_eq!(Iv::point(1000.0).tanh(), Iv::new(1.0f64.next_down(), 1.0));
        assert!(Iv::new(-1e10, 1e10).sin_cos().0 == Iv::UNIT);
    }
}
