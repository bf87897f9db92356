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
/// a · b rounded down: [a·b] = exact if a factor is 0, else next_down(fl(a·b)).
fn mul_rd(a: f64, b: f64) -> f64 {
    if a == 0.0 || b == 0.0 {
        return 0.0;
    }
    let p = a * b;
    if p == f64::INFINITY {
        f64::MAX
    } else {
        p.next_down()
    }
}
/// a · b rounded up.
fn mul_ru(a: f64, b: f64) -> f64 {
    -mul_rd(-a, b)
}
/// a / b rounded down (b ≠ 0).
fn div_rd(a: f64, b: f64) -> f64 {
    if a == 0.0 {
        return 0.0;
    }
    let q = a / b;
    if q == f64::INFINITY {
        f64::MAX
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
            return if self.lo.is_finite() { self.lo } else if self.hi.is_finite() { self.hi } else { 0.0 };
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
            _ if n % 2 == 0 => {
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
            !(ta.lo.ceil() > tb.hi)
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

/// e^r for |r| ≤ 1/2 from Σ_{k≤N} r^k/k! plus the Lagrange remainder
/// |R| = e^ξ |r|^{N+1}/(N+1)! ≤ 2·|r^N/N!|·|r|/(N+1) (e^{1/2} < 2).
fn exp_small(r: f64) -> Iv {
    let ri = Iv::point(r);
    let (mut sum, mut term, mut n) = (Iv::ONE, Iv::ONE, 1.0);
    loop {
        term = term * ri / Iv::point(n);
        sum = sum + term;
        if term.mag() <= TINY || n >= 40.0 {
            break;
        }
        n += 1.0;
    }
    let rem = mul_ru(2.0, mul_ru(term.mag(), div_ru(r.abs(), n + 1.0)));
    sum + Iv::new(-rem, rem)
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

/// tanh x for 0 < x ≤ 1/2 as sinh/cosh, both from their positive Taylor series. After the
/// term of index k the tail of either series is below that term (successive ratios < 1/48).
fn tanh_small(x: f64) -> Iv {
    let xi = Iv::point(x);
    let x2 = xi.sqr();
    let (mut s, mut ts, mut c, mut tc, mut k) = (xi, xi, Iv::ONE, Iv::ONE, 1.0f64);
    loop {
        tc = tc * x2 / Iv::point((2.0 * k - 1.0) * (2.0 * k));
        c = c + tc;
        ts = ts * x2 / Iv::point((2.0 * k) * (2.0 * k + 1.0));
        s = s + ts;
        if (ts.hi <= s.lo * TINY && tc.hi <= TINY) || k >= 30.0 {
            break;
        }
        k += 1.0;
    }
    let s = s + Iv::new(0.0, ts.hi);
    let c = c + Iv::new(0.0, tc.hi);
    (s / c).clamp(0.0, 1.0)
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

/// (sin r, cos r) for an interval r with |r| < 1 by Taylor series; the Lagrange remainder
/// after the last computed term t (degree j) is ≤ |r|^{j+2}/(j+2)! ≤ mag(t) (|r| < 1).
fn sin_cos_small(r: Iv) -> (Iv, Iv) {
    let r2 = r.sqr();
    let m = r.mag();
    let (mut s, mut ts, mut c, mut tc, mut k) = (r, r, Iv::ONE, Iv::ONE, 1.0f64);
    loop {
        tc = -(tc * r2 / Iv::point((2.0 * k - 1.0) * (2.0 * k)));
        c = c + tc;
        ts = -(ts * r2 / Iv::point((2.0 * k) * (2.0 * k + 1.0)));
        s = s + ts;
        if (ts.mag() <= m * TINY && tc.mag() <= TINY) || k >= 30.0 {
            break;
        }
        k += 1.0;
    }
    let (es, ec) = (ts.mag(), tc.mag());
    (s + Iv::new(-es, es), c + Iv::new(-ec, ec))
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
