//! Outward-rounded interval arithmetic: the verifier's one home of directed rounding.
//!
//! An [`Interval`] `[lo, hi]` is a non-empty closed set of reals. Its endpoints are `f64`,
//! never NaN, `lo ≤ hi`; an infinite endpoint means "unbounded on that side", so `lo` is never
//! `+∞` and `hi` is never `−∞` (`[−∞, ∞]` is [`Interval::ENTIRE`]). Every operation returns an
//! interval that contains the exact real image of its arguments: for `f` and intervals
//! `X`, `Y`, `f(X, Y) ⊇ { f(x, y) : x ∈ X, y ∈ Y }` (design §4, "Outward rounding").
//!
//! # How the rounding direction is obtained
//!
//! IEEE-754 `+ − × ÷ √` are correctly rounded: the computed `r = RN(z)` is the float nearest
//! to the exact real `z`. Between `r` and `z` there is then no other float, so
//! `next_down(r) ≤ z ≤ next_up(r)`. This also holds on overflow (`RN(z) = +∞` only when
//! `z > f64::MAX`, and `next_down(+∞) = f64::MAX`) and on underflow (`RN(z) = ±0` gives
//! `[−2⁻¹⁰⁷⁴, 2⁻¹⁰⁷⁴] ∋ z`). Every helper that rounds says its direction in its name:
//! `*_rd` (a lower bound of the exact value) and `*_ru` (an upper bound). The one-ulp step is
//! skipped only where the result is exact: a product or quotient with a zero factor, and a sum
//! or difference that rounds to zero (with gradual underflow `RN(x ± y) = 0` implies
//! `x ± y = 0`), so that `0` stays an exact `0` (a proof "G ≥ 0" on a box touching the origin
//! must not fail by a subnormal).
//!
//! `exp`, `tanh`, `sin` and `cos` come from the `core-math` crate (the CORE-MATH library),
//! whose functions are correctly rounded to nearest; the same one-ulp widening therefore
//! encloses the exact value. Each result is then clamped to the function's range.
//!
//! Assumptions: the default floating-point environment (round to nearest, no flush-to-zero or
//! denormals-are-zero), which Rust code never changes.
//!
//! An infinite endpoint stands for arbitrarily large finite values, so a zero endpoint times an
//! infinite endpoint contributes exactly `0` (never NaN), and `∞/∞` contributes `0`, which is
//! never an extreme of a quotient (see the `Div` implementation).

#![forbid(unsafe_code)]
#![warn(missing_docs)]

use std::f64::consts::PI as PI_RN;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

use num_rational::BigRational;
use num_traits::ToPrimitive;

/// A non-empty closed interval `[lo, hi]` of reals with `f64` endpoints.
///
/// Invariant: no endpoint is NaN, `lo ≤ hi`, `lo < +∞` and `hi > −∞`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    lo: f64,
    hi: f64,
}

mod round;
#[cfg(test)]
mod tests;

use round::*;

/// q as a float when q = n/2^k exactly with |n| < 2^53 and k ≤ 1022 (reduced form, so the
/// denominator is 2^k): then n is an exact f64, 2^−k a normal one, and their product, of
/// magnitude ≥ 2^−1022 unless n = 0, is exact. `None` otherwise.
pub(crate) fn dyadic_f64(q: &BigRational) -> Option<f64> {
    let d = q.denom();
    let k = d.trailing_zeros()?;
    if d.bits() != k + 1 || k > 1022 || q.numer().bits() > 53 {
        return None;
    }
    let n = q.numer().to_i64()? as f64;
    Some(n * f64::from_bits((1023 - k) << 52))
}

/// `f64` nearest to π; it lies below π (π − PI_RN ≈ 1.2246·10⁻¹⁶), so `[PI_RN, next_up]`
/// encloses π (checked in the tests against π to 80 digits and Machin's formula).
const PI_HI: f64 = PI_RN.next_up();

/// Beyond this magnitude `sin`/`cos` return `[−1, 1]` (always sound; keeps the reduction
/// arithmetic below far from the precision limit).
const TRIG_MAX_ARG: f64 = 1.0e6;

/// Is there possibly an integer `k` with `a ≤ o + 2kπ ≤ b`, for `o ∈ offset` and finite
/// `a ≤ b`? Never answers `false` when such a `k` exists.
///
/// ∃k ∈ ℤ: a ≤ o + 2kπ ≤ b ⟺ ⌈(a − o)/(2π)⌉ ≤ ⌊(b − o)/(2π)⌋. With `t_lo` a lower
/// bound of `(a − o)/(2π)` and `t_hi` an upper bound of `(b − o)/(2π)` (interval
/// arithmetic on the π enclosure), `⌈t_lo⌉ ≤ ⌈(a − o)/(2π)⌉` and
/// `⌊(b − o)/(2π)⌋ ≤ ⌊t_hi⌋`, so the computed test `⌈t_lo⌉ ≤ ⌊t_hi⌋` holds whenever the
/// exact one does: rounding can only report an extremum that is not there, never miss one.
#[inline]
fn may_contain_periodic(a: f64, b: f64, offset: Interval) -> bool {
    let t_lo = ((Interval { lo: a, hi: a } - offset) / Interval::TWO_PI).lo;
    let t_hi = ((Interval { lo: b, hi: b } - offset) / Interval::TWO_PI).hi;
    t_lo.ceil() <= t_hi.floor()
}

impl Interval {
    /// `[−∞, ∞]`, the whole real line.
    pub const ENTIRE: Interval = Interval {
        lo: f64::NEG_INFINITY,
        hi: f64::INFINITY,
    };
    /// `[0, 0]`.
    pub const ZERO: Interval = Interval { lo: 0.0, hi: 0.0 };
    /// `[1, 1]`.
    pub const ONE: Interval = Interval { lo: 1.0, hi: 1.0 };
    /// `[−1, 1]`, the range of sin, cos and (a superset of) tanh.
    const UNIT: Interval = Interval { lo: -1.0, hi: 1.0 };
    /// An enclosure of π.
    const PI: Interval = Interval {
        lo: PI_RN,
        hi: PI_HI,
    };
    /// An enclosure of π/2 (halving is exact).
    const HALF_PI: Interval = Interval {
        lo: PI_RN * 0.5,
        hi: PI_HI * 0.5,
    };
    /// An enclosure of −π/2.
    const NEG_HALF_PI: Interval = Interval {
        lo: -PI_HI * 0.5,
        hi: -PI_RN * 0.5,
    };
    /// An enclosure of 2π (doubling is exact).
    const TWO_PI: Interval = Interval {
        lo: PI_RN * 2.0,
        hi: PI_HI * 2.0,
    };

    /// The interval `[lo, hi]`.
    ///
    /// # Panics
    /// If an endpoint is NaN, `lo > hi`, `lo = +∞` or `hi = −∞` (such an interval would
    /// contain no real number). A silently invalid interval would be a soundness bug, so this
    /// check is on in release builds too; use [`Interval::try_new`] to get an `Option`.
    #[inline]
    #[must_use]
    pub const fn new(lo: f64, hi: f64) -> Self {
        match Self::try_new(lo, hi) {
            Some(x) => x,
            None => {
                panic!("Interval::new: invalid endpoints (NaN, lo > hi, lo = +inf or hi = -inf)")
            }
        }
    }

    /// The interval `[lo, hi]`, or `None` if an endpoint is NaN, `lo > hi`, `lo = +∞` or
    /// `hi = −∞`.
    #[inline]
    #[must_use]
    pub const fn try_new(lo: f64, hi: f64) -> Option<Self> {
        // NaN fails `lo <= hi`
        if lo <= hi && lo < f64::INFINITY && hi > f64::NEG_INFINITY {
            Some(Interval { lo, hi })
        } else {
            None
        }
    }

    /// The point interval `[x, x]`.
    ///
    /// # Panics
    /// If `x` is not finite (`±∞` is not a real number, NaN is nothing).
    #[inline]
    #[must_use]
    pub const fn point(x: f64) -> Self {
        assert!(x.is_finite(), "Interval::point: non-finite value");
        Interval { lo: x, hi: x }
    }

    /// A rigorous enclosure of π: `[f64 nearest π, its next_up]` (the nearest `f64` lies
    /// below π).
    #[inline]
    #[must_use]
    pub const fn pi() -> Self {
        Self::PI
    }

    /// The tightest enclosure of the rational `q`: `[largest f64 ≤ q, smallest f64 ≥ q]`
    /// (a point when `q` is a float). `q > f64::MAX` gives `[f64::MAX, ∞]` and
    /// `q < −f64::MAX` gives `[−∞, −f64::MAX]`.
    ///
    /// An approximation from `to_f64` is corrected by exact comparisons with the rational
    /// value of each candidate float (`BigRational::from_float` is exact), so the result does
    /// not depend on how well `to_f64` rounds.
    ///
    /// A dyadic q = n/2^k with |n| < 2^53 and k ≤ 1022 (every split point of a proof tree)
    /// is a float, n·2^−k exactly: it takes a fast path without big-number comparisons.
    #[must_use]
    pub fn from_rational(q: &BigRational) -> Self {
        match dyadic_f64(q) {
            Some(x) => Interval { lo: x, hi: x },
            None => Self::from_rational_by_search(q),
        }
    }

    /// [`from_rational`](Self::from_rational) without the dyadic fast path.
    fn from_rational_by_search(q: &BigRational) -> Self {
        let exact = |x: f64| BigRational::from_float(x).expect("finite float");
        static MAX: std::sync::OnceLock<BigRational> = std::sync::OnceLock::new();
        let max = MAX.get_or_init(|| exact(f64::MAX));
        if q > max {
            return Interval {
                lo: f64::MAX,
                hi: f64::INFINITY,
            };
        }
        if *q < -max {
            return Interval {
                lo: f64::NEG_INFINITY,
                hi: -f64::MAX,
            };
        }
        // From here −MAX ≤ q ≤ MAX, so both enclosing floats are finite.
        let approx = q
            .to_f64()
            .filter(|x| x.is_finite())
            .unwrap_or(0.0)
            .clamp(-f64::MAX, f64::MAX);
        // Walk down until lo ≤ q (stops at −MAX at the latest) ...
        let mut lo = approx;
        while exact(lo) > *q {
            lo = lo.next_down();
        }
        // ... then up while the next float is still ≤ q: lo is the largest float ≤ q.
        while lo < f64::MAX && exact(lo.next_up()) <= *q {
            lo = lo.next_up();
        }
        // If lo < q, then next_up(lo) > q by maximality (and lo < q ≤ MAX keeps it finite).
        let hi = if exact(lo) == *q { lo } else { lo.next_up() };
        Interval { lo, hi }
    }

    /// The lower endpoint (may be `−∞`, never `+∞` or NaN).
    #[inline]
    #[must_use]
    pub const fn lo(self) -> f64 {
        self.lo
    }

    /// The upper endpoint (may be `+∞`, never `−∞` or NaN).
    #[inline]
    #[must_use]
    pub const fn hi(self) -> f64 {
        self.hi
    }

    /// A finite `f64` in the interval: the rounded midpoint for a bounded interval, `0` for
    /// `ENTIRE`, `±f64::MAX` for a half-unbounded one.
    #[inline]
    #[must_use]
    pub fn mid(self) -> f64 {
        let (a, b) = (self.lo, self.hi);
        let m = if a == f64::NEG_INFINITY {
            if b == f64::INFINITY {
                0.0
            } else {
                -f64::MAX
            }
        } else if b == f64::INFINITY {
            f64::MAX
        } else {
            // RN is monotone, so 0.5 · RN(a + b) ∈ [a, b] (2a, 2b are floats unless a + b
            // overflows, and then the halves are exact); the clamp guards the rest.
            let m = 0.5 * (a + b);
            if m.is_finite() {
                m
            } else {
                0.5 * a + 0.5 * b
            }
        };
        m.max(a).min(b)
    }

    /// An upper bound `r` of the distance from [`Interval::mid`] to either endpoint, so that
    /// `self ⊆ [mid − r, mid + r]` (`∞` for an unbounded interval).
    #[inline]
    #[must_use]
    pub fn rad(self) -> f64 {
        let m = self.mid();
        max2(sub_ru(m, self.lo), sub_ru(self.hi, m))
    }

    /// An upper bound of the width `hi − lo` (`∞` for an unbounded interval).
    #[inline]
    #[must_use]
    pub fn width(self) -> f64 {
        sub_ru(self.hi, self.lo)
    }

    /// Whether `x ∈ [lo, hi]` (`false` for NaN).
    #[inline]
    #[must_use]
    pub fn contains(self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }

    /// Whether `0 ∈ [lo, hi]`.
    #[inline]
    #[must_use]
    pub fn contains_zero(self) -> bool {
        self.lo <= 0.0 && 0.0 <= self.hi
    }

    /// The smallest interval containing both.
    #[inline]
    #[must_use]
    pub fn hull(self, other: Interval) -> Interval {
        Interval {
            lo: min2(self.lo, other.lo),
            hi: max2(self.hi, other.hi),
        }
    }

    /// The intersection, `None` when it is empty.
    #[inline]
    #[must_use]
    pub fn intersect(self, other: Interval) -> Option<Interval> {
        let lo = max2(self.lo, other.lo);
        let hi = min2(self.hi, other.hi);
        if lo <= hi {
            Some(Interval { lo, hi })
        } else {
            None
        }
    }

    /// Whether `self ⊆ other`.
    #[inline]
    #[must_use]
    pub fn is_subset(self, other: Interval) -> bool {
        other.lo <= self.lo && self.hi <= other.hi
    }

    /// The magnitude `max |x|` over the interval (exact).
    #[inline]
    #[must_use]
    pub fn mag(self) -> f64 {
        max2(self.lo.abs(), self.hi.abs())
    }

    /// The mignitude `min |x|` over the interval (exact; `0` if it contains 0).
    #[inline]
    #[must_use]
    pub fn mig(self) -> f64 {
        if self.contains_zero() {
            0.0
        } else {
            min2(self.lo.abs(), self.hi.abs())
        }
    }

    /// `{ |x| : x ∈ self }` = `[mig, mag]` (exact).
    #[inline]
    #[must_use]
    pub fn abs(self) -> Interval {
        Interval {
            lo: self.mig(),
            hi: self.mag(),
        }
    }

    /// The product when an endpoint is 0: each corner is bounded on its own, a corner
    /// with a zero factor exactly 0 (also `0 · ±∞`), so that `[0, b] × [0, d]` keeps the
    /// exact lower bound 0. Min and max of per-corner bounds bound min and max.
    #[inline]
    fn mul_zero_endpoint(self, rhs: Interval) -> Interval {
        let (a, b, c, d) = (self.lo, self.hi, rhs.lo, rhs.hi);
        Interval {
            lo: min2(
                min2(mul_rd(a, c), mul_rd(a, d)),
                min2(mul_rd(b, c), mul_rd(b, d)),
            ),
            hi: max2(
                max2(mul_ru(a, c), mul_ru(a, d)),
                max2(mul_ru(b, c), mul_ru(b, d)),
            ),
        }
    }

    /// Reciprocal `1/x`; [`Interval::ENTIRE`] if the interval contains 0.
    // 0 ∉ [c, d]: 1/x is decreasing on each sign, so 1/[c, d] = [1/d, 1/c], rounded outward.
    #[inline]
    #[must_use]
    pub fn recip(self) -> Interval {
        if self.contains_zero() {
            return Self::ENTIRE;
        }
        Interval {
            lo: div_rd(1.0, self.hi),
            hi: div_ru(1.0, self.lo),
        }
    }

    /// Square, tight: `[0, max(a², b²)]` when the interval contains 0.
    // x² is decreasing on (−∞, 0] and increasing on [0, ∞):
    // a ≥ 0: [a², b²]; b ≤ 0: [b², a²]; a < 0 < b: [0, max(a², b²)]. The lower bound is
    // clamped at 0 (x² ≥ 0), which also removes the −2⁻¹⁰⁷⁴ of an underflowed square.
    #[inline]
    #[must_use]
    pub fn sqr(self) -> Interval {
        let (a, b) = (self.lo, self.hi);
        if a >= 0.0 {
            Interval {
                lo: mul_rd(a, a).max(0.0),
                hi: mul_ru(b, b),
            }
        } else if b <= 0.0 {
            Interval {
                lo: mul_rd(b, b).max(0.0),
                hi: mul_ru(a, a),
            }
        } else {
            Interval {
                lo: 0.0,
                hi: max2(mul_ru(a, a), mul_ru(b, b)),
            }
        }
    }

    /// Integer power `xⁿ`, tight for even `n` (`[migⁿ, magⁿ]`); `x⁰ = 1` (also for
    /// intervals containing 0); a negative `n` is `(1/x)^|n|`, so [`Interval::ENTIRE`] when
    /// the interval contains 0.
    // Even n: xⁿ = |x|ⁿ is increasing in |x| ∈ [mig, mag], so [migⁿ, magⁿ].
    // Odd n: xⁿ is increasing on ℝ, so [aⁿ, bⁿ], with aⁿ = −|a|ⁿ for a < 0 (an upper bound of
    // |a|ⁿ negated is a lower bound of aⁿ). Powers of non-negative floats are bounded by
    // binary powering with each product rounded in one direction (pow_rd_nonneg, pow_ru_nonneg).
    // n < 0: x ∈ X ⇒ 1/x ∈ recip(X) ⇒ xⁿ = (1/x)^|n| ∈ recip(X)^|n| (the reciprocal first:
    // a power that underflows to [0, ε] would make a later reciprocal ENTIRE).
    #[inline]
    #[must_use]
    pub fn powi(self, n: i32) -> Interval {
        match n {
            0 => Self::ONE,
            1 => self,
            2 => self.sqr(),
            _ if n < 0 => self.recip().powi_pos(n.unsigned_abs()),
            _ => self.powi_pos(n.unsigned_abs()),
        }
    }

    /// `xⁿ` for `n ≥ 1` (see [`Interval::powi`]).
    #[inline]
    fn powi_pos(self, n: u32) -> Interval {
        let (a, b) = (self.lo, self.hi);
        if n.is_multiple_of(2) {
            // mig is finite (it is |a| or |b| of a finite endpoint, or 0)
            Interval {
                lo: pow_rd_nonneg(self.mig(), n),
                hi: pow_ru_nonneg(self.mag(), n),
            }
        } else {
            // a < +∞ and b > −∞, so the arguments of pow_rd_nonneg are finite
            Interval {
                lo: if a >= 0.0 {
                    pow_rd_nonneg(a, n)
                } else {
                    -pow_ru_nonneg(-a, n)
                },
                hi: if b >= 0.0 {
                    pow_ru_nonneg(b, n)
                } else {
                    -pow_rd_nonneg(-b, n)
                },
            }
        }
    }

    /// Square root of the non-negative part: `√(X ∩ [0, ∞))`. If the interval has no
    /// non-negative point (`hi < 0`), returns [`Interval::ENTIRE`], so that no proof can go
    /// through on it.
    ///
    /// Clamping the domain is sound where the exact argument is known to be `≥ 0` and only its
    /// enclosure reaches below 0 (overestimation); it encloses `{ √x : x ∈ X, x ≥ 0 }`.
    // √ is increasing on [0, ∞): √[max(a, 0), b] = [√max(a, 0), √b], rounded outward; the
    // lower bound stays ≥ 0 (sqrt_rd).
    #[inline]
    #[must_use]
    pub fn sqrt(self) -> Interval {
        if self.hi < 0.0 {
            return Self::ENTIRE;
        }
        Interval {
            lo: sqrt_rd(self.lo.max(0.0)),
            hi: sqrt_ru(self.hi),
        }
    }

    /// `eˣ`, outward rounded, with lower bound `≥ 0`.
    // exp is increasing: exp([a, b]) = [e^a, e^b]. core-math's exp is correctly rounded to
    // nearest, so next_down / next_up of it bound the exact value; the lower bound is clamped
    // at 0 < e^a (e^−∞ = 0, and an underflowed 0 would otherwise step to −2⁻¹⁰⁷⁴).
    #[inline]
    #[must_use]
    pub fn exp(self) -> Interval {
        Interval {
            lo: exp_rd(self.lo),
            hi: exp_ru(self.hi),
        }
    }

    /// `tanh x`, outward rounded, within `[−1, 1]`.
    // tanh is increasing: tanh([a, b]) = [tanh a, tanh b]; correctly rounded core-math values
    // widened by one ulp, clamped to [−1, 1] ⊇ (−1, 1) (tanh(±∞) = ±1).
    #[inline]
    #[must_use]
    pub fn tanh(self) -> Interval {
        Interval {
            lo: tanh_rd(self.lo),
            hi: tanh_ru(self.hi),
        }
    }

    /// `sin x`, outward rounded, within `[−1, 1]`; `[−1, 1]` for an interval of width
    /// `≥ 2π`, with an infinite endpoint or beyond `±10⁶`.
    // sin is continuous, so sin([a, b]) is the hull of sin a, sin b and the values at interior
    // critical points: 1 at π/2 + 2kπ and −1 at −π/2 + 2kπ. The endpoint values are correctly
    // rounded core-math results widened by one ulp; ±1 is added whenever the interval *may*
    // contain such a point (may_contain_periodic never misses one). The early [−1, 1] is
    // always a valid enclosure, so its test need not be rigorous.
    #[inline]
    #[must_use]
    pub fn sin(self) -> Interval {
        let (a, b) = (self.lo, self.hi);
        // `!(… < …)` so that a NaN width (impossible, but cheap to cover) takes this branch too
        if !(a >= -TRIG_MAX_ARG && b <= TRIG_MAX_ARG && b - a < Self::TWO_PI.lo) {
            return Self::UNIT;
        }
        let (la, ha) = sin_rd_ru(a);
        let (lb, hb) = sin_rd_ru(b);
        let hi = if may_contain_periodic(a, b, Self::HALF_PI) {
            1.0
        } else {
            max2(ha, hb).min(1.0)
        };
        let lo = if may_contain_periodic(a, b, Self::NEG_HALF_PI) {
            -1.0
        } else {
            min2(la, lb).max(-1.0)
        };
        Interval { lo, hi }
    }

    /// `cos x`, outward rounded, within `[−1, 1]`; `[−1, 1]` for an interval of width
    /// `≥ 2π`, with an infinite endpoint or beyond `±10⁶`.
    // As for sin, with the maxima 1 at 2kπ and the minima −1 at π + 2kπ.
    #[inline]
    #[must_use]
    pub fn cos(self) -> Interval {
        let (a, b) = (self.lo, self.hi);
        if !(a >= -TRIG_MAX_ARG && b <= TRIG_MAX_ARG && b - a < Self::TWO_PI.lo) {
            return Self::UNIT;
        }
        let (la, ha) = cos_rd_ru(a);
        let (lb, hb) = cos_rd_ru(b);
        let hi = if may_contain_periodic(a, b, Self::ZERO) {
            1.0
        } else {
            max2(ha, hb).min(1.0)
        };
        let lo = if may_contain_periodic(a, b, Self::PI) {
            -1.0
        } else {
            min2(la, lb).max(-1.0)
        };
        Interval { lo, hi }
    }
}

// ---------------------------------------------------------------------------------------------
// Operators
// ---------------------------------------------------------------------------------------------

/// Negation, exact.
impl Neg for Interval {
    type Output = Interval;
    // −[a, b] = [−b, −a]
    #[inline]
    fn neg(self) -> Interval {
        Interval {
            lo: -self.hi,
            hi: -self.lo,
        }
    }
}

/// Sum, outward rounded.
impl Add for Interval {
    type Output = Interval;
    // [a, b] + [c, d] = [a + c, b + d], lower sum rounded down, upper rounded up. No NaN:
    // a, c < +∞ so a + c is never ∞ − ∞; likewise b + d.
    #[inline]
    fn add(self, rhs: Interval) -> Interval {
        Interval {
            lo: add_rd(self.lo, rhs.lo),
            hi: add_ru(self.hi, rhs.hi),
        }
    }
}

/// Difference, outward rounded.
impl Sub for Interval {
    type Output = Interval;
    // [a, b] − [c, d] = [a − d, b − c], rounded outward. No NaN: a < +∞ and d > −∞, so
    // a − d is never ∞ − ∞ (nor −∞ − (−∞)); likewise b − c.
    #[inline]
    fn sub(self, rhs: Interval) -> Interval {
        Interval {
            lo: sub_rd(self.lo, rhs.hi),
            hi: sub_ru(self.hi, rhs.lo),
        }
    }
}

/// Product, outward rounded (four products; `0 · ±∞ = 0`).
impl Mul for Interval {
    type Output = Interval;
    // [a, b] × [c, d] = [min(ac, ad, bc, bd), max(ac, ad, bc, bd)]: x·y is bilinear, so its
    // extremes over the box are at corners (for an infinite endpoint: the limit, with
    // 0·(±∞) = 0 because the zero endpoint itself is a point of the interval).
    // Without a zero endpoint no corner is 0·∞, so no product is NaN, and as RN is monotone,
    // min RN(corner) = RN(min corner): one next_down of the min (one next_up of the max)
    // bounds the exact extreme. With a zero endpoint, see mul_zero_endpoint.
    #[inline]
    fn mul(self, rhs: Interval) -> Interval {
        let (a, b, c, d) = (self.lo, self.hi, rhs.lo, rhs.hi);
        if a == 0.0 || b == 0.0 || c == 0.0 || d == 0.0 {
            return self.mul_zero_endpoint(rhs);
        }
        let (p1, p2, p3, p4) = (a * c, a * d, b * c, b * d);
        Interval {
            lo: min2(min2(p1, p2), min2(p3, p4)).next_down(),
            hi: max2(max2(p1, p2), max2(p3, p4)).next_up(),
        }
    }
}

/// Quotient, outward rounded; a divisor containing 0 gives [`Interval::ENTIRE`].
impl Div for Interval {
    type Output = Interval;
    // 0 ∉ [c, d]: x/y is monotone in x (y has one sign) and in y (for each sign of x), so its
    // extremes are at the four corners [min(a/c, a/d, b/c, b/d), max(…)], rounded outward.
    // A corner ∞/∞ (NaN) is never needed: with c > 0, the sup is b/c (= ∞ when b = ∞, c < ∞)
    // and the inf is a/c (= −∞ when a = −∞) or a/d for finite a; similarly for d < 0. Putting
    // 0 in its place only adds a candidate, which can only widen the result.
    #[inline]
    fn div(self, rhs: Interval) -> Interval {
        let (a, b, c, d) = (self.lo, self.hi, rhs.lo, rhs.hi);
        if c <= 0.0 && d >= 0.0 {
            return Interval::ENTIRE;
        }
        Interval {
            lo: min2(
                min2(div_rd(a, c), div_rd(a, d)),
                min2(div_rd(b, c), div_rd(b, d)),
            ),
            hi: max2(
                max2(div_ru(a, c), div_ru(a, d)),
                max2(div_ru(b, c), div_ru(b, d)),
            ),
        }
    }
}

macro_rules! scalar_and_assign_operators {
    ($($trait:ident, $method:ident, $assign_trait:ident, $assign_method:ident;)*) => {$(
        /// The `f64` is the exact point `[x, x]`; panics if it is not finite.
        impl $trait<f64> for Interval {
            type Output = Interval;
            #[inline]
            fn $method(self, rhs: f64) -> Interval {
                $trait::$method(self, Interval::point(rhs))
            }
        }

        impl $assign_trait for Interval {
            #[inline]
            fn $assign_method(&mut self, rhs: Interval) {
                *self = $trait::$method(*self, rhs);
            }
        }
    )*};
}

scalar_and_assign_operators! {
    Add, add, AddAssign, add_assign;
    Sub, sub, SubAssign, sub_assign;
    Mul, mul, MulAssign, mul_assign;
    Div, div, DivAssign, div_assign;
}

impl std::iter::Sum for Interval {
    /// Outward-rounded sum (starting from the first term, so a single term is returned
    /// unchanged); `ZERO` for an empty iterator.
    fn sum<I: Iterator<Item = Interval>>(iter: I) -> Interval {
        iter.reduce(|a, b| a + b).unwrap_or(Interval::ZERO)
    }
}
