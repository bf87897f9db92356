//! Oracles: exact rationals for `+ − × ÷ √ powi` and `from_rational`; for `exp`, `tanh`,
//! `sin`, `cos` a fixed-point interval reference ([`reference`]) with rigorous Taylor
//! remainders and π from Machin's formula, hundreds of bits wider than `f64`.

use super::*;
use num_bigint::BigInt;
use num_traits::{One, Signed, Zero};
use proptest::prelude::*;
use std::cmp::Ordering;
use std::f64::consts::{FRAC_PI_2, PI};

// -----------------------------------------------------------------------------------------
// Exact helpers
// -----------------------------------------------------------------------------------------

/// The exact rational value of a finite float.
fn q(x: f64) -> BigRational {
    BigRational::from_float(x).expect("finite float")
}

fn qi(n: i64) -> BigRational {
    BigRational::from_integer(BigInt::from(n))
}

/// The invariant of every interval the module hands out.
fn assert_valid(x: Interval, what: &str) {
    assert!(
        !x.lo.is_nan() && !x.hi.is_nan(),
        "{what}: NaN endpoint in {x:?}"
    );
    assert!(x.lo <= x.hi, "{what}: lo > hi in {x:?}");
    assert!(
        x.lo < f64::INFINITY && x.hi > f64::NEG_INFINITY,
        "{what}: infinite wrong-side endpoint in {x:?}"
    );
}

/// `x ≤ v` exactly (`−∞` is below everything, `+∞` above).
fn le_q(x: f64, v: &BigRational) -> bool {
    x == f64::NEG_INFINITY || (x != f64::INFINITY && q(x) <= *v)
}

/// `x ≥ v` exactly.
fn ge_q(x: f64, v: &BigRational) -> bool {
    x == f64::INFINITY || (x != f64::NEG_INFINITY && q(x) >= *v)
}

fn encloses(x: Interval, v: &BigRational) -> bool {
    le_q(x.lo, v) && ge_q(x.hi, v)
}

fn approx(v: &BigRational) -> f64 {
    v.to_f64().unwrap_or(f64::NAN)
}

fn assert_encloses(x: Interval, v: &BigRational, what: &str) {
    assert_valid(x, what);
    assert!(
        encloses(x, v),
        "{what}: {x:?} does not contain the exact {v} (≈ {:e})",
        approx(v)
    );
}

/// `[lo_ref, hi_ref] ⊆ x`.
fn assert_encloses_range(x: Interval, lo_ref: &BigRational, hi_ref: &BigRational, what: &str) {
    assert_valid(x, what);
    assert!(
        le_q(x.lo, lo_ref) && ge_q(x.hi, hi_ref),
        "{what}: {x:?} does not contain [{:e}, {:e}] (lo − ref = {:e}, hi − ref = {:e})",
        approx(lo_ref),
        approx(hi_ref),
        if x.lo.is_finite() {
            approx(&(q(x.lo) - lo_ref))
        } else {
            f64::NAN
        },
        if x.hi.is_finite() {
            approx(&(q(x.hi) - hi_ref))
        } else {
            f64::NAN
        },
    );
}

/// Tightness: each bound is at most one ulp beyond the tightest float bound of the exact
/// range `[lo_ref, hi_ref]` (what `next_down`/`next_up` of a correctly rounded value give).
fn assert_tight(x: Interval, lo_ref: &BigRational, hi_ref: &BigRational, what: &str) {
    let l = Interval::from_rational(lo_ref).lo.next_down();
    let h = Interval::from_rational(hi_ref).hi.next_up();
    assert!(
        x.lo >= l && x.hi <= h,
        "{what}: {x:?} is looser than one ulp around [{:e}, {:e}]",
        approx(lo_ref),
        approx(hi_ref)
    );
}

/// The exact point `lo + t/2³² · (hi − lo)` of a bounded interval.
fn lerp(x: Interval, t: u32) -> BigRational {
    let (a, b) = (q(x.lo), q(x.hi));
    let t = BigRational::new(BigInt::from(t), BigInt::one() << 32u32);
    &a + (&b - &a) * t
}

/// `vⁿ`, exactly (`v ≠ 0` for `n < 0`).
fn qpow(v: &BigRational, n: i32) -> BigRational {
    let mut r = BigRational::one();
    for _ in 0..n.unsigned_abs() {
        r *= v;
    }
    if n < 0 {
        r.recip()
    } else {
        r
    }
}

fn min_max(vs: &[BigRational]) -> (BigRational, BigRational) {
    let lo = vs.iter().min().expect("non-empty").clone();
    let hi = vs.iter().max().expect("non-empty").clone();
    (lo, hi)
}

/// `x` moved by `u` ulps (within the finite floats).
fn step_ulps(mut x: f64, u: i32) -> f64 {
    for _ in 0..u.unsigned_abs() {
        x = if u > 0 { x.next_up() } else { x.next_down() };
    }
    x.clamp(-f64::MAX, f64::MAX)
}

fn sorted(x: f64, y: f64) -> Interval {
    Interval::new(x.min(y), x.max(y))
}

// -----------------------------------------------------------------------------------------
// Strategies (`any::<f64>()` is uniform over bit patterns: use ranges and edge cases)
// -----------------------------------------------------------------------------------------

/// `±10^e`, `e` uniform in the range.
fn log_uniform(lo_exp: f64, hi_exp: f64) -> impl Strategy<Value = f64> + Clone {
    (any::<bool>(), lo_exp..hi_exp).prop_map(|(neg, e)| {
        let m = 10f64.powf(e);
        if neg {
            -m
        } else {
            m
        }
    })
}

/// `10^e > 0`, `e` uniform in the range.
fn log_uniform_pos(lo_exp: f64, hi_exp: f64) -> impl Strategy<Value = f64> + Clone {
    (lo_exp..hi_exp).prop_map(|e| 10f64.powf(e))
}

const ARITH_EDGES: &[f64] = &[
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    -2.0,
    3.0,
    0.1,
    f64::MAX,
    -f64::MAX,
    f64::MIN_POSITIVE,
    -f64::MIN_POSITIVE,
    5e-324,
    -5e-324,
    1e300,
    -1e300,
    1e-300,
    1e154,
    -1e154,
    1e-160,
];

fn arith_f64() -> impl Strategy<Value = f64> + Clone {
    prop_oneof![
        4 => -10.0..10.0f64,
        2 => -1.0e6..1.0e6f64,
        3 => log_uniform(-320.0, 307.0),
        2 => prop::sample::select(ARITH_EDGES),
        1 => (-7i32..=7, -60i32..60).prop_map(|(m, e)| f64::from(m) * 2f64.powi(e)),
    ]
}

fn arith_interval() -> impl Strategy<Value = Interval> {
    prop_oneof![
        3 => (arith_f64(), arith_f64()).prop_map(|(x, y)| sorted(x, y)),
        1 => arith_f64().prop_map(Interval::point),
        1 => (arith_f64(), 0i32..200).prop_map(|(x, u)| sorted(x, step_ulps(x, u))),
        1 => (arith_f64(), 0.0..2.0f64)
            .prop_map(|(x, w)| sorted(x, (x + w * x.abs()).clamp(-f64::MAX, f64::MAX))),
    ]
}

/// A bounded interval `[a, b]` and the same with each side possibly made unbounded.
fn maybe_unbounded() -> impl Strategy<Value = (Interval, Interval)> {
    (arith_interval(), any::<bool>(), any::<bool>()).prop_map(|(x, open_lo, open_hi)| {
        let u = Interval::new(
            if open_lo { f64::NEG_INFINITY } else { x.lo },
            if open_hi { f64::INFINITY } else { x.hi },
        );
        (x, u)
    })
}

const TINY_EDGES: &[f64] = &[
    5e-324,
    -5e-324,
    1.5e-323,
    f64::MIN_POSITIVE,
    -f64::MIN_POSITIVE,
    2.0e-308,
    1e-310,
    -1e-300,
    1e-300,
];

fn tiny_f64() -> impl Strategy<Value = f64> + Clone {
    prop_oneof![
        3 => log_uniform(-323.5, -5.0),
        1 => prop::sample::select(TINY_EDGES),
    ]
}

/// Floats within a few ulps of kπ/2, |k| ≤ kmax.
fn near_half_pi_multiple(kmax: i32) -> impl Strategy<Value = f64> + Clone {
    (-kmax..=kmax, -3i32..=3).prop_map(|(k, u)| step_ulps(f64::from(k) * FRAC_PI_2, u))
}

const TRIG_EDGES: &[f64] = &[
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    FRAC_PI_2,
    -FRAC_PI_2,
    PI,
    -PI,
    2.0 * PI,
    -2.0 * PI,
    3.0 * FRAC_PI_2,
    100.0,
    -100.0,
    99.99,
    1e-8,
    -1e-8,
    1e-300,
    5e-324,
    -5e-324,
];

/// Arguments for sin, cos and tanh: |x| ≤ 100 and edge cases.
fn trig_arg() -> impl Strategy<Value = f64> + Clone {
    prop_oneof![
        5 => -100.0..=100.0f64,
        2 => -4.0..4.0f64,
        2 => near_half_pi_multiple(63),
        1 => tiny_f64(),
        1 => prop::sample::select(TRIG_EDGES),
    ]
}

const EXP_EDGES: &[f64] = &[
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    50.0,
    -50.0,
    std::f64::consts::LN_2,
    -std::f64::consts::LN_2,
    1e-300,
    -1e-300,
    5e-324,
    1e-17,
    -1e-17,
];

/// Arguments for exp: |x| ≤ 50 and edge cases.
fn exp_arg() -> impl Strategy<Value = f64> + Clone {
    prop_oneof![
        5 => -50.0..=50.0f64,
        2 => -1.0..1.0f64,
        1 => tiny_f64(),
        1 => prop::sample::select(EXP_EDGES),
    ]
}

/// Intervals from `arg`: two arguments, or an argument and a (mostly small) width, or a
/// point.
fn fn_interval(arg: impl Strategy<Value = f64> + Clone) -> impl Strategy<Value = Interval> {
    prop_oneof![
        2 => (arg.clone(), arg.clone()).prop_map(|(x, y)| sorted(x, y)),
        3 => (arg.clone(), log_uniform_pos(-15.0, 0.8)).prop_map(|(x, w)| sorted(x, x + w)),
        1 => arg.prop_map(Interval::point),
    ]
}

// -----------------------------------------------------------------------------------------
// The high-precision reference for exp, tanh, sin, cos
// -----------------------------------------------------------------------------------------

mod reference {
    //! Fixed-point interval arithmetic on `BigInt`: [`Fx`] is `[lo·2⁻ᵖ, hi·2⁻ᵖ]`, every
    //! operation rounds its lower bound down (`div_floor`) and its upper bound up, so an
    //! `Fx` computed from enclosures encloses the exact result. Series are truncated with a
    //! rigorous remainder bound added to the enclosure.

    use num_bigint::BigInt;
    use num_integer::Integer;
    use num_rational::BigRational;
    use num_traits::{One, Signed, ToPrimitive, Zero};
    use std::sync::OnceLock;

    /// `[lo·2⁻ᵖ, hi·2⁻ᵖ]`.
    #[derive(Clone, Debug)]
    pub struct Fx {
        pub lo: BigInt,
        pub hi: BigInt,
        pub p: u32,
    }

    pub fn pow2(p: u32) -> BigInt {
        BigInt::one() << p
    }

    /// `⌈n/d⌉` for `d > 0`.
    pub fn div_ceil(n: &BigInt, d: &BigInt) -> BigInt {
        -((-n).div_floor(d))
    }

    impl Fx {
        pub fn from_rational(v: &BigRational, p: u32) -> Fx {
            let s = v * BigRational::from_integer(pow2(p));
            Fx {
                lo: s.floor().to_integer(),
                hi: s.ceil().to_integer(),
                p,
            }
        }

        pub fn int(n: i64, p: u32) -> Fx {
            let v = BigInt::from(n) << p;
            Fx {
                lo: v.clone(),
                hi: v,
                p,
            }
        }

        pub fn add(&self, o: &Fx) -> Fx {
            assert_eq!(self.p, o.p);
            Fx {
                lo: &self.lo + &o.lo,
                hi: &self.hi + &o.hi,
                p: self.p,
            }
        }

        pub fn sub(&self, o: &Fx) -> Fx {
            assert_eq!(self.p, o.p);
            Fx {
                lo: &self.lo - &o.hi,
                hi: &self.hi - &o.lo,
                p: self.p,
            }
        }

        pub fn neg(&self) -> Fx {
            Fx {
                lo: -&self.hi,
                hi: -&self.lo,
                p: self.p,
            }
        }

        /// Four products, the min floored and the max ceiled after dividing by 2ᵖ.
        pub fn mul(&self, o: &Fx) -> Fx {
            assert_eq!(self.p, o.p);
            let c = [
                &self.lo * &o.lo,
                &self.lo * &o.hi,
                &self.hi * &o.lo,
                &self.hi * &o.hi,
            ];
            let d = pow2(self.p);
            Fx {
                lo: c.iter().min().unwrap().div_floor(&d),
                hi: div_ceil(c.iter().max().unwrap(), &d),
                p: self.p,
            }
        }

        /// Exact multiple.
        pub fn mul_int(&self, k: i64) -> Fx {
            let k = BigInt::from(k);
            let (a, b) = (&self.lo * &k, &self.hi * &k);
            let (lo, hi) = if k.is_negative() { (b, a) } else { (a, b) };
            Fx { lo, hi, p: self.p }
        }

        /// Division by a positive integer.
        pub fn div_int(&self, n: u64) -> Fx {
            assert!(n > 0);
            let n = BigInt::from(n);
            Fx {
                lo: self.lo.div_floor(&n),
                hi: div_ceil(&self.hi, &n),
                p: self.p,
            }
        }

        /// `self / o` for `o > 0`: four quotients (in units of 2⁻ᵖ: `X·2ᵖ / Y`).
        pub fn div(&self, o: &Fx) -> Fx {
            assert_eq!(self.p, o.p);
            assert!(
                o.lo.is_positive(),
                "reference division needs a positive divisor"
            );
            let d = pow2(self.p);
            let nums = [&self.lo * &d, &self.hi * &d];
            let dens = [&o.lo, &o.hi];
            let mut lo: Option<BigInt> = None;
            let mut hi: Option<BigInt> = None;
            for n in &nums {
                for den in dens {
                    let l = n.div_floor(den);
                    let h = div_ceil(n, den);
                    lo = Some(match lo {
                        Some(v) if v <= l => v,
                        _ => l,
                    });
                    hi = Some(match hi {
                        Some(v) if v >= h => v,
                        _ => h,
                    });
                }
            }
            Fx {
                lo: lo.unwrap(),
                hi: hi.unwrap(),
                p: self.p,
            }
        }

        /// An upper bound of `|x|·2ᵖ` over the interval.
        pub fn mag(&self) -> BigInt {
            self.lo.abs().max(self.hi.abs())
        }

        /// `[lo − r, hi + r]` (r in units of 2⁻ᵖ).
        pub fn widen(&self, r: &BigInt) -> Fx {
            Fx {
                lo: &self.lo - r,
                hi: &self.hi + r,
                p: self.p,
            }
        }

        /// The same enclosure at a lower precision.
        pub fn rescale(&self, p: u32) -> Fx {
            assert!(p <= self.p);
            let d = pow2(self.p - p);
            Fx {
                lo: self.lo.div_floor(&d),
                hi: div_ceil(&self.hi, &d),
                p,
            }
        }

        /// Intersect with `[−1, 1]` (for functions known to take values there).
        pub fn clamp_unit(&self) -> Fx {
            let one = pow2(self.p);
            Fx {
                lo: self.lo.clone().max(-one.clone()),
                hi: self.hi.clone().min(one),
                p: self.p,
            }
        }

        /// The rational endpoints.
        pub fn bounds(&self) -> (BigRational, BigRational) {
            (
                BigRational::new(self.lo.clone(), pow2(self.p)),
                BigRational::new(self.hi.clone(), pow2(self.p)),
            )
        }
    }

    /// `L` with `|v| < 2^(L+1)` (and `|v| > 2^(L−1)`), for `v ≠ 0`.
    pub fn log2_approx(v: &BigRational) -> i64 {
        v.numer().bits() as i64 - v.denom().bits() as i64
    }

    /// Working precision: 320 bits below the magnitude of small arguments (so tiny
    /// results of sin, tanh keep a relative precision far below one ulp).
    pub fn precision_for(v: &BigRational) -> u32 {
        if v.is_zero() {
            320
        } else {
            320 + u32::try_from((-log2_approx(v)).max(0)).unwrap()
        }
    }

    /// `atan(1/n)` for an integer `n ≥ 2`:
    /// Σₖ (−1)ᵏ / ((2k+1) n^(2k+1)), an alternating series with decreasing terms, so the
    /// tail after any term is bounded by the first omitted term.
    fn atan_inv(n: u64, p: u32) -> Fx {
        let one = pow2(p);
        let n = BigInt::from(n);
        let n2 = &n * &n;
        let mut pow = n.clone();
        let (mut lo, mut hi) = (BigInt::zero(), BigInt::zero());
        for k in 0u64.. {
            let den = &pow * BigInt::from(2 * k + 1);
            let fl = one.div_floor(&den);
            let ce = div_ceil(&one, &den);
            if ce <= BigInt::one() {
                lo -= &ce;
                hi += &ce;
                break;
            }
            if k % 2 == 0 {
                lo += fl;
                hi += ce;
            } else {
                lo -= ce;
                hi -= fl;
            }
            pow *= &n2;
        }
        Fx { lo, hi, p }
    }

    /// Precision at which π is computed once.
    pub const PI_BITS: u32 = 4096;

    /// π at `p ≤ PI_BITS` bits by Machin's formula π = 16 atan(1/5) − 4 atan(1/239).
    pub fn pi(p: u32) -> Fx {
        static PI: OnceLock<Fx> = OnceLock::new();
        PI.get_or_init(|| {
            atan_inv(5, PI_BITS)
                .mul_int(16)
                .sub(&atan_inv(239, PI_BITS).mul_int(4))
        })
        .rescale(p)
    }

    /// `e^v` at precision `p` (the result may carry more bits).
    ///
    /// Reduction `r = v/2ˢ` with `|r| < 2⁻¹¹`; Taylor series with the tail
    /// Σ_{j≥k} |r|ʲ/j! ≤ 2|r|ᵏ/k! (ratio ≤ |r|/(k+1) ≤ 1/2), where |r|ᵏ/k! is bounded by the
    /// magnitude of the enclosure of the k-th term; then squaring s times.
    pub fn exp(v: &BigRational, p: u32) -> Fx {
        let s = if v.is_zero() {
            0
        } else {
            u32::try_from((log2_approx(v) + 12).max(0)).unwrap()
        };
        let p = p + 2 * s;
        let r = Fx::from_rational(&(v / BigRational::from_integer(pow2(s))), p);
        let mut sum = Fx::int(1, p);
        let mut term = sum.clone();
        for k in 1u64.. {
            assert!(k < 10_000, "exp series did not converge");
            term = term.mul(&r).div_int(k);
            let m = term.mag();
            if m <= BigInt::one() {
                sum = sum.widen(&(m * 2u32));
                break;
            }
            sum = sum.add(&term);
        }
        for _ in 0..s {
            sum = sum.mul(&sum);
        }
        sum
    }

    /// `tanh v = (e^{2v} − 1)/(e^{2v} + 1)`.
    pub fn tanh(v: &BigRational, p: u32) -> Fx {
        let t = exp(&(v * BigRational::from_integer(BigInt::from(2))), p).rescale(p);
        let one = Fx::int(1, p);
        t.sub(&one).div(&t.add(&one)).clamp_unit()
    }

    /// Taylor series of sin on an interval `r`, with the Lagrange remainder
    /// |R| ≤ |r|^(2j+1)/(2j+1)! (all derivatives of sin are bounded by 1), bounded by the
    /// magnitude of the enclosure of the first omitted term.
    fn taylor_sin(r: &Fx) -> Fx {
        let r2 = r.mul(r);
        let mut sum = r.clone();
        let mut term = r.clone();
        for j in 1u64.. {
            assert!(j < 10_000, "sin series did not converge");
            term = term.mul(&r2).div_int((2 * j) * (2 * j + 1)).neg();
            let m = term.mag();
            if m <= BigInt::one() {
                return sum.widen(&m);
            }
            sum = sum.add(&term);
        }
        unreachable!()
    }

    /// Taylor series of cos, remainder |r|^(2j)/(2j)! as for sin.
    fn taylor_cos(r: &Fx) -> Fx {
        let r2 = r.mul(r);
        let mut sum = Fx::int(1, r.p);
        let mut term = sum.clone();
        for j in 1u64.. {
            assert!(j < 10_000, "cos series did not converge");
            term = term.mul(&r2).div_int((2 * j - 1) * (2 * j)).neg();
            let m = term.mag();
            if m <= BigInt::one() {
                return sum.widen(&m);
            }
            sum = sum.add(&term);
        }
        unreachable!()
    }

    /// `(sin v, cos v)`: v = r + kπ/2 with k the integer nearest v/(π/2) (any k is
    /// correct; this one keeps |r| ≲ π/4), r enclosed using the π enclosure, then the
    /// quadrant identities.
    pub fn sin_cos(v: &BigRational, p: u32) -> (Fx, Fx) {
        let k = (v.to_f64().unwrap() / std::f64::consts::FRAC_PI_2).round() as i64;
        let x = Fx::from_rational(v, p);
        let r = if k == 0 {
            x
        } else {
            x.sub(&pi(p).div_int(2).mul_int(k))
        };
        let (s, c) = (taylor_sin(&r).clamp_unit(), taylor_cos(&r).clamp_unit());
        match k.rem_euclid(4) {
            0 => (s, c),
            1 => (c, s.neg()),
            2 => (s.neg(), c.neg()),
            _ => (c.neg(), s),
        }
    }
}

/// The reference enclosure of `f(v)` as rational bounds.
#[derive(Clone, Copy, Debug)]
enum Fun {
    Exp,
    Tanh,
    Sin,
    Cos,
}

impl Fun {
    fn reference(self, v: &BigRational) -> (BigRational, BigRational) {
        let p = reference::precision_for(v);
        match self {
            Fun::Exp => {
                // e^v ≥ 1 for v ≥ 0 and e^v ≤ 1 for v ≤ 0: keeps the reference tight at 1
                let (mut l, mut h) = reference::exp(v, 320).bounds();
                let one = BigRational::one();
                if !v.is_negative() && l < one {
                    l = one.clone();
                }
                if !v.is_positive() && h > one {
                    h = one;
                }
                (l, h)
            }
            Fun::Tanh => reference::tanh(v, p).bounds(),
            Fun::Sin => reference::sin_cos(v, p).0.bounds(),
            Fun::Cos => reference::sin_cos(v, p).1.bounds(),
        }
    }

    fn interval(self, x: Interval) -> Interval {
        match self {
            Fun::Exp => x.exp(),
            Fun::Tanh => x.tanh(),
            Fun::Sin => x.sin(),
            Fun::Cos => x.cos(),
        }
    }

    fn core_math(self, x: f64) -> f64 {
        match self {
            Fun::Exp => core_math::exp(x),
            Fun::Tanh => core_math::tanh(x),
            Fun::Sin => core_math::sin(x),
            Fun::Cos => core_math::cos(x),
        }
    }
}

/// The float nearest to `v` (ties to even), `None` beyond the finite range.
fn round_nearest(v: &BigRational) -> Option<f64> {
    let iv = Interval::from_rational(v);
    if iv.lo == iv.hi {
        return Some(iv.lo);
    }
    if !iv.lo.is_finite() || !iv.hi.is_finite() {
        return None;
    }
    let below = v - q(iv.lo);
    let above = q(iv.hi) - v;
    Some(match below.cmp(&above) {
        Ordering::Less => iv.lo,
        Ordering::Greater => iv.hi,
        Ordering::Equal if iv.lo.to_bits().is_multiple_of(2) => iv.lo,
        Ordering::Equal => iv.hi,
    })
}

/// The point enclosure contains the reference, is at most one ulp beyond it, and
/// core-math returned the correctly rounded value (the premise of the module).
fn check_point_fn(f: Fun, x: f64) {
    let iv = f.interval(Interval::point(x));
    let (l, h) = f.reference(&q(x));
    let what = format!("{f:?}({x:e})");
    assert_encloses_range(iv, &l, &h, &what);
    assert_tight(iv, &l, &h, &what);
    if let (Some(rl), Some(rh)) = (round_nearest(&l), round_nearest(&h)) {
        if rl == rh {
            assert_eq!(
                f.core_math(x),
                rl,
                "{what}: core-math is not correctly rounded"
            );
        }
    }
}

/// The interval enclosure contains the reference at the endpoints and at `n` evenly
/// spaced interior rationals plus the given random ones.
fn check_interval_fn(f: Fun, x: Interval, n_even: u32, random: &[u32]) {
    let iv = f.interval(x);
    let what = format!("{f:?}({x:?})");
    assert_valid(iv, &what);
    let mut points: Vec<BigRational> = vec![q(x.lo), q(x.hi)];
    for i in 1..n_even {
        let t = BigRational::new(BigInt::from(i), BigInt::from(n_even));
        points.push(q(x.lo) + (q(x.hi) - q(x.lo)) * t);
    }
    points.extend(random.iter().map(|&t| lerp(x, t)));
    for v in &points {
        let (l, h) = f.reference(v);
        assert_encloses_range(iv, &l, &h, &format!("{what} at {:e}", approx(v)));
    }
}

// -----------------------------------------------------------------------------------------
// Unit tests: constants, constructors, the reference itself
// -----------------------------------------------------------------------------------------

/// π to 80 decimals (truncated), an independent check of the Machin reference.
const PI_DIGITS: &str = "3.14159265358979323846264338327950288419716939937510\
                         582097494459230781640628620899";

fn decimal(s: &str) -> (BigRational, BigRational) {
    let (int, frac) = s.split_once('.').unwrap();
    let scale = BigInt::from(10).pow(u32::try_from(frac.len()).unwrap());
    let n: BigInt = format!("{int}{frac}").parse().unwrap();
    let v = BigRational::new(n, scale.clone());
    let ulp = BigRational::new(BigInt::one(), scale);
    (v.clone(), v + ulp)
}

#[test]
fn reference_pi_matches_digits() {
    let (d_lo, d_hi) = decimal(PI_DIGITS);
    let (l, h) = reference::pi(reference::PI_BITS).bounds();
    assert!(d_lo <= l && h <= d_hi, "Machin π disagrees with the digits");
    assert!(&h - &l < BigRational::new(BigInt::one(), BigInt::one() << 4000u32));
}

#[test]
fn reference_known_values() {
    // e to 50 decimals, sin 1, cos 1, tanh 1 to 40 decimals (truncated)
    let cases: [(Fun, &str); 4] = [
        (
            Fun::Exp,
            "2.71828182845904523536028747135266249775724709369995",
        ),
        (Fun::Sin, "0.8414709848078965066525023216302989996225"),
        (Fun::Cos, "0.5403023058681397174009366074429766037323"),
        (Fun::Tanh, "0.7615941559557648881194582826047935904127"),
    ];
    for (f, digits) in cases {
        let (d_lo, d_hi) = decimal(digits);
        let (l, h) = f.reference(&qi(1));
        assert!(d_lo <= l && h <= d_hi, "{f:?}(1) disagrees with the digits");
    }
    // sin(π/6) = 1/2 with π/6 enclosed from the π reference: check sin at both ends
    let (pl, ph) = reference::pi(400).bounds();
    let half = BigRational::new(BigInt::one(), BigInt::from(2));
    let (s_lo, _) = Fun::Sin.reference(&(ph / qi(6)));
    let (_, s_hi) = Fun::Sin.reference(&(pl / qi(6)));
    assert!(s_lo >= &half - BigRational::new(BigInt::one(), BigInt::one() << 300u32));
    assert!(s_hi <= &half + BigRational::new(BigInt::one(), BigInt::one() << 300u32));
}

#[test]
fn reference_floor_ceil_helpers() {
    use num_integer::Integer;
    let (n, d) = (BigInt::from(-7), BigInt::from(2));
    assert_eq!(n.div_floor(&d), BigInt::from(-4));
    assert_eq!(reference::div_ceil(&n, &d), BigInt::from(-3));
    assert_eq!(reference::div_ceil(&BigInt::from(7), &d), BigInt::from(4));
    assert_eq!(reference::div_ceil(&BigInt::from(8), &d), BigInt::from(4));
}

#[test]
fn pi_encloses_pi_tightly() {
    let p = Interval::pi();
    assert_eq!(p.lo(), PI);
    assert_eq!(p.hi(), PI.next_up());
    let (l, h) = reference::pi(400).bounds();
    assert!(q(p.lo()) < l && h < q(p.hi()));
    // the derived constants are exact scalings
    assert_eq!(Interval::HALF_PI.lo() * 2.0, p.lo());
    assert_eq!(Interval::HALF_PI.hi() * 2.0, p.hi());
    assert_eq!(Interval::TWO_PI.lo(), 2.0 * p.lo());
    assert_eq!(Interval::NEG_HALF_PI, -Interval::HALF_PI);
}

#[test]
fn constants() {
    assert_eq!((Interval::ZERO.lo(), Interval::ZERO.hi()), (0.0, 0.0));
    assert_eq!((Interval::ONE.lo(), Interval::ONE.hi()), (1.0, 1.0));
    assert_eq!(Interval::ENTIRE.lo(), f64::NEG_INFINITY);
    assert_eq!(Interval::ENTIRE.hi(), f64::INFINITY);
}

#[test]
fn constructors_validate() {
    assert_eq!(Interval::try_new(1.0, 0.0), None);
    assert_eq!(Interval::try_new(f64::NAN, 0.0), None);
    assert_eq!(Interval::try_new(0.0, f64::NAN), None);
    assert_eq!(Interval::try_new(f64::INFINITY, f64::INFINITY), None);
    assert_eq!(
        Interval::try_new(f64::NEG_INFINITY, f64::NEG_INFINITY),
        None
    );
    assert_eq!(
        Interval::try_new(f64::NEG_INFINITY, f64::INFINITY),
        Some(Interval::ENTIRE)
    );
    assert_eq!(Interval::try_new(-0.0, 0.0).map(Interval::lo), Some(0.0));
    assert_eq!(Interval::new(2.0, 2.0), Interval::point(2.0));
}

#[test]
#[should_panic(expected = "invalid endpoints")]
fn new_panics_on_reversed() {
    let _ = Interval::new(1.0, -1.0);
}

#[test]
#[should_panic(expected = "invalid endpoints")]
fn new_panics_on_nan() {
    let _ = Interval::new(f64::NAN, 1.0);
}

#[test]
#[should_panic(expected = "non-finite")]
fn point_panics_on_infinity() {
    let _ = Interval::point(f64::INFINITY);
}

#[test]
fn from_rational_edges() {
    let third = BigRational::new(BigInt::one(), BigInt::from(3));
    let t = Interval::from_rational(&third);
    assert_eq!(t.hi(), t.lo().next_up());
    assert!(q(t.lo()) < third && third < q(t.hi()));
    assert_eq!(Interval::from_rational(&qi(0)), Interval::ZERO);
    assert_eq!(Interval::from_rational(&q(0.1)), Interval::point(0.1));
    let huge = q(f64::MAX) * qi(2);
    assert_eq!(
        Interval::from_rational(&huge),
        Interval::new(f64::MAX, f64::INFINITY)
    );
    assert_eq!(
        Interval::from_rational(&-huge),
        Interval::new(f64::NEG_INFINITY, -f64::MAX)
    );
    let just_above_max = q(f64::MAX) + BigRational::new(BigInt::one(), BigInt::from(7));
    assert_eq!(
        Interval::from_rational(&just_above_max),
        Interval::new(f64::MAX, f64::INFINITY)
    );
    assert_eq!(
        Interval::from_rational(&q(f64::MAX)),
        Interval::point(f64::MAX)
    );
    // below the smallest subnormal
    let tiny = q(5e-324) / qi(3);
    assert_eq!(Interval::from_rational(&tiny), Interval::new(0.0, 5e-324));
    assert_eq!(
        Interval::from_rational(&-tiny),
        Interval::new(-5e-324, -0.0)
    );
    // 10^-400 and 10^400 (to_f64 of the ratio gives 0 / NaN-prone values)
    let e400 = BigRational::from_integer(BigInt::from(10).pow(400u32));
    assert_eq!(
        Interval::from_rational(&e400.recip()),
        Interval::new(0.0, 5e-324)
    );
    assert_eq!(
        Interval::from_rational(&e400),
        Interval::new(f64::MAX, f64::INFINITY)
    );
}

// -----------------------------------------------------------------------------------------
// Unit tests: special values of the operations
// -----------------------------------------------------------------------------------------

fn iv(lo: f64, hi: f64) -> Interval {
    Interval::new(lo, hi)
}

const INF: f64 = f64::INFINITY;

#[test]
fn zero_times_anything_is_zero() {
    assert_eq!(Interval::ZERO * Interval::ENTIRE, Interval::ZERO);
    assert_eq!(iv(-0.0, 0.0) * Interval::ENTIRE, Interval::ZERO);
    assert_eq!(iv(0.0, 1.0) * iv(1.0, INF), iv(0.0, INF));
    assert_eq!(iv(-INF, 0.0) * iv(0.0, INF), iv(-INF, 0.0));
    assert_eq!(iv(0.0, 2.0) * iv(0.0, 3.0), iv(0.0, 6.0f64.next_up()));
    assert_eq!(Interval::ZERO * 5.0, Interval::ZERO);
    assert_eq!(Interval::ENTIRE * Interval::ENTIRE, Interval::ENTIRE);
    assert_eq!(iv(1.0, INF) * iv(1.0, INF), iv(1.0f64.next_down(), INF));
    assert_eq!(iv(-INF, -1.0) * iv(-INF, -1.0), iv(1.0f64.next_down(), INF));
}

#[test]
fn exact_zero_stays_exact() {
    assert_eq!(Interval::ZERO + Interval::ZERO, Interval::ZERO);
    assert_eq!(iv(-1.0, 0.0) + iv(1.0, 2.0), iv(0.0, 2.0f64.next_up()));
    assert_eq!(Interval::point(3.5) - Interval::point(3.5), Interval::ZERO);
    assert_eq!(Interval::ZERO / iv(1.0, 2.0), Interval::ZERO);
    assert_eq!(iv(-2.0, 0.0).sqr().lo(), 0.0);
    assert_eq!(iv(0.0, 4.0).sqrt().lo(), 0.0);
    assert_eq!(Interval::ZERO.powi(3), Interval::ZERO);
}

#[test]
fn overflow_and_underflow() {
    let max = Interval::point(f64::MAX);
    assert_eq!(max + max, iv(f64::MAX, INF));
    assert_eq!(-max - max, iv(-INF, -f64::MAX));
    assert_eq!(
        Interval::point(1e300) * Interval::point(1e300),
        iv(f64::MAX, INF)
    );
    assert_eq!(
        Interval::point(1e300) * Interval::point(-1e300),
        iv(-INF, -f64::MAX)
    );
    let u = Interval::point(1e-300) * Interval::point(1e-300);
    assert_eq!(u, iv(-5e-324, 5e-324));
    assert_eq!(
        Interval::point(1e300) / Interval::point(1e-300),
        iv(f64::MAX, INF)
    );
    assert_eq!(max.sqr(), iv(f64::MAX, INF));
    assert_eq!(max.powi(3), iv(f64::MAX, INF));
    assert_eq!((-max).powi(3), iv(-INF, -f64::MAX));
    assert_eq!(Interval::point(1e-200).powi(-2), iv(f64::MAX, INF));
}

#[test]
fn division_by_zero_containing() {
    assert_eq!(Interval::ONE / iv(-1.0, 1.0), Interval::ENTIRE);
    assert_eq!(Interval::ONE / iv(0.0, 1.0), Interval::ENTIRE);
    assert_eq!(Interval::ONE / iv(-1.0, -0.0), Interval::ENTIRE);
    assert_eq!(Interval::ZERO / Interval::ZERO, Interval::ENTIRE);
    assert_eq!(iv(-1.0, 1.0).recip(), Interval::ENTIRE);
    assert_eq!(iv(-1.0, 1.0).powi(-2), iv(0.0, INF));
    assert_eq!(iv(-1.0, 1.0).powi(-3), Interval::ENTIRE);
    // ∞/∞ corners
    assert_eq!(iv(1.0, INF) / iv(1.0, INF), iv(-5e-324, INF));
    let q = iv(-INF, 1.0) / iv(1.0, INF);
    assert_eq!(q.lo(), f64::NEG_INFINITY);
    assert!(q.hi() >= 1.0);
    assert_eq!(Interval::ENTIRE / iv(2.0, 3.0), Interval::ENTIRE);
    assert_eq!(
        iv(2.0, 4.0) / iv(2.0, 2.0),
        iv(1.0f64.next_down(), 2.0f64.next_up())
    );
}

#[test]
fn sqrt_domain() {
    let s = iv(-4.0, 4.0).sqrt();
    assert_eq!(s.lo(), 0.0);
    assert!(s.contains(2.0) && s.hi() <= 2.0f64.next_up());
    assert_eq!(iv(-2.0, -1.0).sqrt(), Interval::ENTIRE);
    assert_eq!(iv(-1.0, -0.0).sqrt(), Interval::ZERO);
    assert_eq!(Interval::ENTIRE.sqrt(), iv(0.0, INF));
    assert_eq!(Interval::ZERO.sqrt(), Interval::ZERO);
}

#[test]
fn sqr_and_powi_are_tight() {
    assert_eq!(iv(-2.0, 3.0).sqr(), iv(0.0, 9.0f64.next_up()));
    assert_eq!(
        iv(-3.0, -2.0).sqr(),
        iv(4.0f64.next_down(), 9.0f64.next_up())
    );
    assert_eq!(iv(-2.0, 3.0).powi(4).lo(), 0.0);
    assert_eq!(iv(-2.0, 3.0).powi(0), Interval::ONE);
    assert_eq!(Interval::ENTIRE.powi(0), Interval::ONE);
    assert_eq!(iv(-2.0, 3.0).powi(1), iv(-2.0, 3.0));
    assert_eq!(Interval::ENTIRE.powi(2), iv(0.0, INF));
    assert_eq!(Interval::ENTIRE.powi(3), Interval::ENTIRE);
    let p = iv(2.0, 2.0).powi(i32::MIN);
    assert!(p.lo() == 0.0 && p.hi() > 0.0 && p.hi() < 1e-300, "{p:?}");
    let cube = iv(-2.0, 3.0).powi(3);
    assert!(cube.contains(-8.0) && cube.contains(27.0));
    assert!(cube.lo() >= (-8.0f64).next_down().next_down());
}

#[test]
fn exp_edges() {
    assert_eq!(Interval::ENTIRE.exp(), iv(0.0, INF));
    assert_eq!(Interval::ZERO.exp(), Interval::ONE);
    assert_eq!(Interval::point(710.0).exp(), iv(f64::MAX, INF));
    assert_eq!(Interval::point(-800.0).exp(), iv(0.0, 5e-324));
    assert_eq!(iv(-INF, 0.0).exp(), iv(0.0, 1.0));
    assert_eq!(Interval::point(-f64::MAX).exp(), iv(0.0, 5e-324));
    assert_eq!(Interval::point(f64::MAX).exp(), iv(f64::MAX, INF));
}

#[test]
fn tanh_edges() {
    assert_eq!(Interval::ENTIRE.tanh(), iv(-1.0, 1.0));
    assert_eq!(Interval::ZERO.tanh(), Interval::ZERO);
    assert_eq!(Interval::point(40.0).tanh(), iv(1.0f64.next_down(), 1.0));
    assert_eq!(Interval::point(-40.0).tanh(), iv(-1.0, (-1.0f64).next_up()));
    assert_eq!(iv(0.0, INF).tanh(), iv(0.0, 1.0));
}

#[test]
fn sin_cos_edges() {
    let unit = iv(-1.0, 1.0);
    assert_eq!(Interval::ENTIRE.sin(), unit);
    assert_eq!(Interval::ENTIRE.cos(), unit);
    assert_eq!(iv(0.0, 7.0).sin(), unit);
    assert_eq!(iv(0.0, INF).cos(), unit);
    assert_eq!(Interval::point(1e7).sin(), unit);
    assert_eq!(Interval::ZERO.sin(), Interval::ZERO);
    assert_eq!(Interval::ZERO.cos(), Interval::ONE);
    let s = Interval::new(0.0, PI).sin();
    assert_eq!(s.hi(), 1.0);
    assert!(s.lo() <= 0.0 && s.lo() > -1e-15);
    let c = Interval::new(-0.5, 0.5).cos();
    assert_eq!(c.hi(), 1.0);
    assert!(c.lo() > 0.87 && c.lo() < 0.88);
    let c = Interval::new(3.0, 3.5).cos();
    assert_eq!(c.lo(), -1.0);
    let s = Interval::new(4.0, 5.0).sin();
    assert_eq!(s.lo(), -1.0);
    assert!(s.hi() < -0.75);
    // [−3.1, 3.1], just under 2π wide: both extrema
    let s = Interval::new(-3.1, 3.1).sin();
    assert_eq!(s, unit);
    // [1, 1.5]: increasing part, no extremum
    let s = Interval::new(1.0, 1.5).sin();
    assert!(s.hi() < 1.0 && s.lo() > 0.84);
}

/// Up to the 10⁶ cut-off, a small interval around every extremum point (sampled k) reports
/// ±1, and an interval of the same size half a period away does not.
#[test]
fn sin_cos_extrema_far_out() {
    for k in (-159_000i32..=159_000).step_by(997) {
        for (is_sin, offset, max) in [
            (true, FRAC_PI_2, true),
            (true, -FRAC_PI_2, false),
            (false, 0.0, true),
            (false, PI, false),
        ] {
            let c = offset + f64::from(k) * 2.0 * PI;
            let f = |x: Interval| if is_sin { x.sin() } else { x.cos() };
            let y = f(iv(c - 1e-6, c + 1e-6));
            assert_valid(y, "far out");
            if max {
                assert_eq!(y.hi(), 1.0, "k = {k}, sin = {is_sin}: missed max");
            } else {
                assert_eq!(y.lo(), -1.0, "k = {k}, sin = {is_sin}: missed min");
            }
            // a quarter period away the function is near 0: no extremum reported
            let z = f(iv(c + FRAC_PI_2 - 1e-6, c + FRAC_PI_2 + 1e-6));
            assert!(z.lo() > -1e-3 && z.hi() < 1e-3, "k = {k}: {z:?}");
        }
    }
}

#[test]
fn set_operations() {
    let a = iv(-1.0, 2.0);
    let b = iv(1.0, 5.0);
    assert_eq!(a.hull(b), iv(-1.0, 5.0));
    assert_eq!(a.intersect(b), Some(iv(1.0, 2.0)));
    assert_eq!(a.intersect(iv(3.0, 4.0)), None);
    assert_eq!(a.intersect(iv(2.0, 4.0)), Some(Interval::point(2.0)));
    assert!(iv(0.0, 1.0).is_subset(a));
    assert!(!b.is_subset(a));
    assert!(a.is_subset(Interval::ENTIRE));
    assert!(a.contains(0.0) && a.contains(2.0) && !a.contains(2.5));
    assert!(!a.contains(f64::NAN));
    assert!(a.contains_zero() && !b.contains_zero());
    assert!(iv(-0.0, -0.0).contains_zero());
    assert_eq!(a.mag(), 2.0);
    assert_eq!(a.mig(), 0.0);
    assert_eq!(iv(-3.0, -2.0).mig(), 2.0);
    assert_eq!(iv(-3.0, -2.0).mag(), 3.0);
    assert_eq!(iv(-3.0, -2.0).abs(), iv(2.0, 3.0));
    assert_eq!(Interval::ENTIRE.mag(), INF);
    assert_eq!(-a, iv(-2.0, 1.0));
}

#[test]
fn mid_rad_width_edges() {
    assert_eq!(Interval::ENTIRE.mid(), 0.0);
    assert_eq!(iv(-INF, 5.0).mid(), -f64::MAX);
    assert_eq!(iv(3.0, INF).mid(), f64::MAX);
    assert_eq!(iv(-INF, -f64::MAX).mid(), -f64::MAX);
    assert_eq!(iv(f64::MAX, INF).mid(), f64::MAX);
    assert_eq!(iv(f64::MAX, f64::MAX).mid(), f64::MAX);
    assert_eq!(iv(-f64::MAX, f64::MAX).mid(), 0.0);
    assert_eq!(iv(5e-324, 5e-324).mid(), 5e-324);
    assert_eq!(iv(1.0, 3.0).mid(), 2.0);
    assert_eq!(iv(1.0, 3.0).rad(), 1.0f64.next_up());
    assert_eq!(iv(1.0, 3.0).width(), 2.0f64.next_up());
    assert_eq!(Interval::ENTIRE.rad(), INF);
    assert_eq!(Interval::ENTIRE.width(), INF);
    assert_eq!(iv(-f64::MAX, f64::MAX).width(), INF);
    assert_eq!(Interval::point(7.0).rad(), 0.0);
    assert_eq!(Interval::point(7.0).width(), 0.0);
}

#[test]
fn operators_and_sum() {
    let a = iv(1.0, 2.0);
    assert_eq!(a + 1.0, a + Interval::ONE);
    assert_eq!(a - 1.0, a - Interval::ONE);
    assert_eq!(a * 2.0, a * Interval::point(2.0));
    assert_eq!(a / 2.0, a / Interval::point(2.0));
    let mut b = a;
    b += a;
    assert_eq!(b, a + a);
    b -= a;
    assert_eq!(b, a + a - a);
    b *= a;
    assert_eq!(b, (a + a - a) * a);
    let s: Interval = [a, a, a].into_iter().sum();
    assert_eq!(s, a + a + a);
    let one: Interval = [a].into_iter().sum();
    assert_eq!(one, a);
    let none: Interval = std::iter::empty().sum();
    assert_eq!(none, Interval::ZERO);
}

/// Intervals with special endpoints, and finite sample points in each.
fn specials() -> Vec<(Interval, Vec<f64>)> {
    let m = f64::MAX;
    let t = 5e-324;
    let list = [
        Interval::ENTIRE,
        iv(-INF, 0.0),
        iv(0.0, INF),
        iv(-INF, -1.0),
        iv(1.0, INF),
        iv(-INF, -m),
        iv(m, INF),
        iv(-INF, m),
        iv(-m, INF),
        Interval::ZERO,
        iv(-0.0, 0.0),
        iv(-0.0, -0.0),
        Interval::ONE,
        iv(-1.0, 1.0),
        iv(-m, m),
        iv(0.0, 1.0),
        iv(-1.0, 0.0),
        Interval::point(m),
        Interval::point(-m),
        Interval::point(t),
        iv(-t, t),
        iv(2.0, 3.0),
        iv(-1e-300, 1e300),
    ];
    let candidates = [
        -m, -1e300, -3.0, -1.0, -t, 0.0, t, 1e-300, 0.5, 1.0, 2.5, 1e300, m,
    ];
    list.iter()
        .map(|&x| {
            let mut pts: Vec<f64> = candidates
                .iter()
                .copied()
                .filter(|&c| x.contains(c))
                .collect();
            for e in [x.lo(), x.hi()] {
                if e.is_finite() {
                    pts.push(e);
                }
            }
            (x, pts)
        })
        .collect()
}

#[test]
fn special_endpoints_table() {
    let sp = specials();
    for (x, xs) in &sp {
        for (y, ys) in &sp {
            let (s, d, p, r) = (*x + *y, *x - *y, *x * *y, *x / *y);
            for &a in xs {
                for &b in ys {
                    let (qa, qb) = (q(a), q(b));
                    let ctx = format!("{x:?}, {y:?} at {a:e}, {b:e}");
                    assert_encloses(s, &(&qa + &qb), &format!("add {ctx}"));
                    assert_encloses(d, &(&qa - &qb), &format!("sub {ctx}"));
                    assert_encloses(p, &(&qa * &qb), &format!("mul {ctx}"));
                    if b != 0.0 {
                        assert_encloses(r, &(&qa / &qb), &format!("div {ctx}"));
                    }
                }
            }
            assert_valid(x.hull(*y), "hull");
            if let Some(i) = x.intersect(*y) {
                assert_valid(i, "intersect");
            }
        }
        let ctx = format!("{x:?}");
        for n in -4..=5 {
            let pw = x.powi(n);
            for &a in xs {
                if n >= 0 || a != 0.0 {
                    assert_encloses(pw, &qpow(&q(a), n), &format!("powi({n}) {ctx} at {a:e}"));
                }
            }
        }
        let (neg, sq, rc, sr) = (-*x, x.sqr(), x.recip(), x.sqrt());
        let (e, th, sn, cs) = (x.exp(), x.tanh(), x.sin(), x.cos());
        for r in [neg, sq, rc, sr, e, th, sn, cs, x.abs()] {
            assert_valid(r, &ctx);
        }
        assert!(x.contains(x.mid()), "mid {ctx}");
        assert!(x.mid().is_finite(), "mid {ctx}");
        assert!(x.rad() >= 0.0 && x.width() >= 0.0, "rad/width {ctx}");
        for &a in xs {
            let qa = q(a);
            assert_encloses(neg, &-&qa, &format!("neg {ctx}"));
            assert_encloses(sq, &(&qa * &qa), &format!("sqr {ctx}"));
            if a != 0.0 {
                assert_encloses(rc, &qa.recip(), &format!("recip {ctx}"));
            }
            if a >= 0.0 {
                assert!(sr.lo() >= 0.0);
                let lo2 = q(sr.lo()) * q(sr.lo());
                assert!(lo2 <= qa, "sqrt lo {ctx}");
                assert!(
                    !sr.hi().is_finite() || q(sr.hi()) * q(sr.hi()) >= qa,
                    "sqrt hi {ctx}"
                );
            }
            if a.abs() <= 50.0 {
                let (l, h) = Fun::Exp.reference(&qa);
                assert_encloses_range(e, &l, &h, &format!("exp {ctx}"));
            }
            if a.abs() <= 100.0 {
                for f in [Fun::Tanh, Fun::Sin, Fun::Cos] {
                    let (l, h) = f.reference(&qa);
                    assert_encloses_range(f.interval(*x), &l, &h, &format!("{f:?} {ctx}"));
                }
            } else if a > 0.0 {
                assert_eq!(th.hi(), 1.0, "tanh {ctx}");
            } else {
                assert_eq!(th.lo(), -1.0, "tanh {ctx}");
            }
        }
    }
}

// -----------------------------------------------------------------------------------------
// Properties: arithmetic against exact rationals
// -----------------------------------------------------------------------------------------

/// Check `+ − × ÷` of `x`, `y` at the corners and at interior points, and the tightness
/// of the result against the exact range.
fn check_binary(x: Interval, y: Interval, tx: u32, ty: u32) {
    let ctx = format!("{x:?}, {y:?}");
    let (s, d, p, r) = (x + y, x - y, x * y, x / y);
    // the per-corner product used with a zero endpoint, exercised on every input
    let pz = x.mul_zero_endpoint(y);
    if ![x.lo, x.hi, y.lo, y.hi].contains(&0.0) {
        // next_down is monotone: the min-then-round fast path equals per-corner rounding
        assert_eq!(p, pz, "mul fast path {ctx}");
    }
    let xs = [q(x.lo), q(x.hi), lerp(x, tx)];
    let ys = [q(y.lo), q(y.hi), lerp(y, ty)];
    for a in &xs {
        for b in &ys {
            assert_encloses(s, &(a + b), &format!("add {ctx}"));
            assert_encloses(d, &(a - b), &format!("sub {ctx}"));
            assert_encloses(p, &(a * b), &format!("mul {ctx}"));
            assert_encloses(pz, &(a * b), &format!("mul_zero_endpoint {ctx}"));
            if !b.is_zero() {
                assert_encloses(r, &(a / b), &format!("div {ctx}"));
            }
        }
    }
    let (a, b, c, e) = (&xs[0], &xs[1], &ys[0], &ys[1]);
    assert_tight(s, &(a + c), &(b + e), &format!("add {ctx}"));
    assert_tight(d, &(a - e), &(b - c), &format!("sub {ctx}"));
    let (lo, hi) = min_max(&[a * c, a * e, b * c, b * e]);
    assert_tight(p, &lo, &hi, &format!("mul {ctx}"));
    assert_tight(pz, &lo, &hi, &format!("mul_zero_endpoint {ctx}"));
    if y.contains_zero() {
        assert_eq!(r, Interval::ENTIRE, "div {ctx}");
    } else {
        let (lo, hi) = min_max(&[a / c, a / e, b / c, b / e]);
        assert_tight(r, &lo, &hi, &format!("div {ctx}"));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn prop_binary_points(x in arith_f64(), y in arith_f64()) {
        check_binary(Interval::point(x), Interval::point(y), 0, 0);
    }

    #[test]
    fn prop_binary_intervals(
        x in arith_interval(), y in arith_interval(), tx in any::<u32>(), ty in any::<u32>()
    ) {
        check_binary(x, y, tx, ty);
    }

    #[test]
    fn prop_binary_unbounded(
        (xb, xu) in maybe_unbounded(), (yb, yu) in maybe_unbounded(),
        tx in any::<u32>(), ty in any::<u32>()
    ) {
        let ctx = format!("{xu:?}, {yu:?}");
        let (s, d, p, r) = (xu + yu, xu - yu, xu * yu, xu / yu);
        for a in [q(xb.lo), q(xb.hi), lerp(xb, tx)] {
            for b in [q(yb.lo), q(yb.hi), lerp(yb, ty)] {
                assert_encloses(s, &(&a + &b), &format!("add {ctx}"));
                assert_encloses(d, &(&a - &b), &format!("sub {ctx}"));
                assert_encloses(p, &(&a * &b), &format!("mul {ctx}"));
                if !b.is_zero() {
                    assert_encloses(r, &(&a / &b), &format!("div {ctx}"));
                }
            }
        }
        for n in [-3, -2, 2, 3, 4] {
            let pw = xu.powi(n);
            for a in [q(xb.lo), q(xb.hi), lerp(xb, tx)] {
                if n > 0 || !a.is_zero() {
                    assert_encloses(pw, &qpow(&a, n), &format!("powi({n}) {ctx}"));
                }
            }
        }
    }

    #[test]
    fn prop_powi(x in arith_interval(), n in -9i32..=9, t in any::<u32>()) {
        let pw = x.powi(n);
        let ctx = format!("{x:?}.powi({n})");
        let pts = [q(x.lo), q(x.hi), lerp(x, t)];
        for v in &pts {
            if n >= 0 || !v.is_zero() {
                assert_encloses(pw, &qpow(v, n), &ctx);
            }
        }
        if n == 2 {
            prop_assert!(pw.is_subset(x * x), "{}: sqr looser than x·x", ctx);
            prop_assert_eq!(pw, x.sqr());
        }
        if n > 0 && n % 2 == 0 && x.contains_zero() {
            prop_assert_eq!(pw.lo(), 0.0, "{}: even power not tight at 0", ctx);
        }
        if n > 0 && n % 2 == 0 {
            prop_assert!(pw.lo() >= 0.0, "{}: negative even power", ctx);
        }
    }

    #[test]
    fn prop_sqrt(x in arith_interval(), t in any::<u32>()) {
        let s = x.sqrt();
        let ctx = format!("sqrt {x:?}");
        assert_valid(s, &ctx);
        if x.hi < 0.0 {
            prop_assert_eq!(s, Interval::ENTIRE);
        } else {
            prop_assert!(s.lo >= 0.0, "{}", ctx);
            // the non-negative part [a', b] and points in it
            let a = x.lo.max(0.0);
            let part = Interval::new(a, x.hi);
            for v in [q(part.lo), q(part.hi), lerp(part, t)] {
                prop_assert!(q(s.lo) * q(s.lo) <= v, "{}: lo² > {}", ctx, v);
                prop_assert!(
                    !s.hi.is_finite() || q(s.hi) * q(s.hi) >= v, "{}: hi² < {}", ctx, v
                );
            }
            // tightness: two ulps up from lo squares to ≥ a', two down from hi to ≤ b
            let l2 = s.lo.next_up().next_up();
            prop_assert!(q(l2) * q(l2) >= q(a), "{}: lo not tight", ctx);
            if s.hi.is_finite() && s.hi > 0.0 {
                let h2 = s.hi.next_down().next_down();
                prop_assert!(q(h2) * q(h2) <= q(x.hi), "{}: hi not tight", ctx);
            }
        }
    }

    #[test]
    fn prop_from_rational(
        n in any::<i64>(), n2 in any::<u64>(), d in 1u64.., e in -1200i32..1200
    ) {
        let num = (BigInt::from(n) << 64u32) + BigInt::from(n2);
        let mut v = BigRational::new(num, BigInt::from(d));
        let scale = BigRational::from_integer(BigInt::one() << e.unsigned_abs());
        if e >= 0 { v *= scale } else { v /= scale }
        let x = Interval::from_rational(&v);
        assert_encloses(x, &v, "from_rational");
        if x.lo == x.hi {
            prop_assert!(q(x.lo) == v);
        } else {
            // adjacent floats strictly around v: the tightest enclosure
            prop_assert_eq!(x.lo.next_up(), x.hi);
            prop_assert!(le_q(x.lo, &v) && !ge_q(x.lo, &v));
            prop_assert!(ge_q(x.hi, &v) && !le_q(x.hi, &v));
        }
        prop_assert_eq!(Interval::from_rational(&q(x.lo.clamp(-f64::MAX, f64::MAX))).lo,
            x.lo.clamp(-f64::MAX, f64::MAX));
    }

    #[test]
    fn prop_mid_rad_width(x in arith_interval()) {
        let m = x.mid();
        prop_assert!(m.is_finite() && x.contains(m));
        let r = x.rad();
        let (qm, qr) = (q(m), if r.is_finite() { Some(q(r)) } else { None });
        if let Some(qr) = qr {
            prop_assert!(&qm - &qr <= q(x.lo) && q(x.hi) <= &qm + &qr);
        }
        let w = x.width();
        prop_assert!(!w.is_finite() || q(w) >= q(x.hi) - q(x.lo));
    }

    #[test]
    fn prop_set_operations(x in arith_interval(), y in arith_interval()) {
        let h = x.hull(y);
        prop_assert!(x.is_subset(h) && y.is_subset(h));
        match x.intersect(y) {
            Some(i) => prop_assert!(i.is_subset(x) && i.is_subset(y)),
            None => prop_assert!(x.hi < y.lo || y.hi < x.lo),
        }
        prop_assert_eq!(x.mag(), x.lo.abs().max(x.hi.abs()));
        prop_assert!(x.mig() <= x.mag());
        prop_assert!(x.contains(x.mig()) || x.contains(-x.mig()));
    }
}

// -----------------------------------------------------------------------------------------
// Properties: exp, tanh, sin, cos against the high-precision reference
// -----------------------------------------------------------------------------------------

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn prop_exp_points(x in exp_arg()) {
        check_point_fn(Fun::Exp, x);
    }

    #[test]
    fn prop_tanh_points(x in trig_arg()) {
        check_point_fn(Fun::Tanh, x);
    }

    #[test]
    fn prop_sin_points(x in trig_arg()) {
        check_point_fn(Fun::Sin, x);
    }

    #[test]
    fn prop_cos_points(x in trig_arg()) {
        check_point_fn(Fun::Cos, x);
    }

    #[test]
    fn prop_exp_intervals(x in fn_interval(exp_arg()), t in prop::array::uniform4(any::<u32>())) {
        check_interval_fn(Fun::Exp, x, 1, &t);
    }

    #[test]
    fn prop_tanh_intervals(x in fn_interval(trig_arg()), t in prop::array::uniform4(any::<u32>())) {
        check_interval_fn(Fun::Tanh, x, 1, &t);
    }

    #[test]
    fn prop_sin_intervals(x in fn_interval(trig_arg()), t in prop::array::uniform4(any::<u32>())) {
        check_interval_fn(Fun::Sin, x, 8, &t);
    }

    #[test]
    fn prop_cos_intervals(x in fn_interval(trig_arg()), t in prop::array::uniform4(any::<u32>())) {
        check_interval_fn(Fun::Cos, x, 8, &t);
    }

    /// Intervals around an extremum point (offset + 2kπ, at least 10⁻⁹ inside, far more
    /// than the error of its `f64` approximation) report ±1; dense sampling stays inside.
    #[test]
    fn prop_sin_cos_report_extrema(
        k in -15i32..=15,
        which in 0usize..4,
        d1 in log_uniform_pos(-9.0, 0.3),
        d2 in log_uniform_pos(-9.0, 0.3),
    ) {
        let (f, offset, extreme) = [
            (Fun::Sin, FRAC_PI_2, 1.0),
            (Fun::Sin, -FRAC_PI_2, -1.0),
            (Fun::Cos, 0.0, 1.0),
            (Fun::Cos, PI, -1.0),
        ][which];
        let c = offset + f64::from(k) * 2.0 * PI;
        let x = Interval::new(c - d1, c + d2);
        let y = f.interval(x);
        if extreme > 0.0 {
            prop_assert_eq!(y.hi(), 1.0, "{:?}({:?}) missed the maximum", f, x);
        } else {
            prop_assert_eq!(y.lo(), -1.0, "{:?}({:?}) missed the minimum", f, x);
        }
        check_interval_fn(f, x, 32, &[]);
    }

    /// Intervals at least ~3·10⁻⁶ away from every extremum do not report ±1, and their
    /// bounds are within one ulp of the reference at the endpoints.
    #[test]
    fn prop_sin_cos_no_spurious_extrema(
        a in -100.0..100.0f64, w in log_uniform_pos(-12.0, 0.4), cos in any::<bool>()
    ) {
        let x = Interval::new(a, a + w);
        let f = if cos { Fun::Cos } else { Fun::Sin };
        // extrema of sin at π/2 + jπ, of cos at jπ: in units of π from the first one
        let shift = if cos { 0.0 } else { FRAC_PI_2 };
        let (ta, tb) = ((x.lo - shift) / PI, (x.hi - shift) / PI);
        prop_assume!((ta - 1e-6).floor() == (tb + 1e-6).floor());
        let y = f.interval(x);
        prop_assert!(y.hi() < 1.0 && y.lo() > -1.0, "{:?}({:?}) = {:?}", f, x, y);
        let (la, ha) = f.reference(&q(x.lo));
        let (lb, hb) = f.reference(&q(x.hi));
        let (lo, _) = min_max(&[la, lb]);
        let (_, hi) = min_max(&[ha, hb]);
        assert_encloses_range(y, &lo, &hi, &format!("{f:?}({x:?})"));
        assert_tight(y, &lo, &hi, &format!("{f:?}({x:?})"));
    }
}

proptest! {
    /// The dyadic fast path of `from_rational` against the exact search, on n/2^k across the
    /// path's edges (53-bit numerators, k up to and past 1022, subnormal results).
    #[test]
    fn dyadic_fast_path_matches_the_search(n in -(1i64 << 54)..(1i64 << 54), k in 0u32..1100) {
        let v = BigRational::new(BigInt::from(n), BigInt::from(2).pow(k));
        let got = Interval::from_rational(&v);
        let want = Interval::from_rational_by_search(&v);
        prop_assert_eq!(got.lo().to_bits(), want.lo().to_bits());
        prop_assert_eq!(got.hi().to_bits(), want.hi().to_bits());
        if dyadic_f64(&v).is_some() {
            prop_assert_eq!(q(got.lo()), v);
        }
    }
}
