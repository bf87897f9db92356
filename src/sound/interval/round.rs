//! Directed rounding of the basic operations and of the elementary functions: every helper
//! says its direction in its name (`*_rd` a lower bound of the exact value, `*_ru` an upper
//! bound), with the derivation beside it (see the parent module for the argument).

// ---------------------------------------------------------------------------------------------
// Directed rounding of the basic operations (the direction is in the name)
// ---------------------------------------------------------------------------------------------

/// Lower bound of the exact `x + y`: `next_down(RN(x + y))`, or `0` when `RN(x + y) = 0`
/// (then `x + y = 0` exactly, by gradual underflow).
#[inline]
pub(super) fn add_rd(x: f64, y: f64) -> f64 {
    let s = x + y;
    if s == 0.0 {
        0.0
    } else {
        s.next_down()
    }
}

/// Upper bound of the exact `x + y` (see [`add_rd`]).
#[inline]
pub(super) fn add_ru(x: f64, y: f64) -> f64 {
    let s = x + y;
    if s == 0.0 {
        0.0
    } else {
        s.next_up()
    }
}

/// Lower bound of the exact `x − y` (see [`add_rd`]).
#[inline]
pub(super) fn sub_rd(x: f64, y: f64) -> f64 {
    let s = x - y;
    if s == 0.0 {
        0.0
    } else {
        s.next_down()
    }
}

/// Upper bound of the exact `x − y` (see [`add_rd`]).
#[inline]
pub(super) fn sub_ru(x: f64, y: f64) -> f64 {
    let s = x - y;
    if s == 0.0 {
        0.0
    } else {
        s.next_up()
    }
}

/// Lower bound of the exact `x · y`; exactly `0` when a factor is `0`, including `0 · ±∞`
/// (an infinite endpoint stands for finite values, whose product with 0 is 0). Otherwise no
/// NaN is possible and `next_down(RN(x · y))` bounds `x · y` from below (overflow to `+∞`
/// gives `f64::MAX`, underflow to `±0` gives `−2⁻¹⁰⁷⁴`).
#[inline]
pub(super) fn mul_rd(x: f64, y: f64) -> f64 {
    if x == 0.0 || y == 0.0 {
        0.0
    } else {
        (x * y).next_down()
    }
}

/// Upper bound of the exact `x · y` (see [`mul_rd`]).
#[inline]
pub(super) fn mul_ru(x: f64, y: f64) -> f64 {
    if x == 0.0 || y == 0.0 {
        0.0
    } else {
        (x * y).next_up()
    }
}

/// Lower bound of the exact `x / y` for `y ≠ 0`: exactly `0` when `x = 0`; `∞/∞` (NaN) is
/// replaced by `0`, a value the caller may always add to its candidates (see the `Div`
/// implementation).
#[inline]
pub(super) fn div_rd(x: f64, y: f64) -> f64 {
    let q = x / y;
    if x == 0.0 || q.is_nan() {
        0.0
    } else {
        q.next_down()
    }
}

/// Upper bound of the exact `x / y` for `y ≠ 0` (see [`div_rd`]).
#[inline]
pub(super) fn div_ru(x: f64, y: f64) -> f64 {
    let q = x / y;
    if x == 0.0 || q.is_nan() {
        0.0
    } else {
        q.next_up()
    }
}

/// Lower bound of `√x` for `x ≥ 0` (`√0 = 0` exactly; otherwise `√x ≥ 2⁻⁵³⁷`, so
/// `next_down` stays `≥ 0`).
#[inline]
pub(super) fn sqrt_rd(x: f64) -> f64 {
    if x == 0.0 {
        0.0
    } else {
        x.sqrt().next_down()
    }
}

/// Upper bound of `√x` for `x ≥ 0` (`√∞ = ∞`).
#[inline]
pub(super) fn sqrt_ru(x: f64) -> f64 {
    if x == 0.0 {
        0.0
    } else {
        x.sqrt().next_up()
    }
}

/// Lower bound of `xⁿ` for `0 ≤ x < ∞`, `n ≥ 1`, by binary powering with every product
/// rounded down. All factors are `≥ 0`, where `×` is increasing in each factor, so rounding
/// each partial product down keeps a lower bound; clamping at `0` is sound since `xⁿ ≥ 0`.
#[inline]
pub(super) fn pow_rd_nonneg(x: f64, mut n: u32) -> f64 {
    let mut base = x;
    let mut acc: Option<f64> = None;
    loop {
        if n & 1 == 1 {
            acc = Some(match acc {
                None => base,
                Some(v) => mul_rd(v, base).max(0.0),
            });
        }
        n >>= 1;
        if n == 0 {
            return acc.unwrap_or(1.0);
        }
        base = mul_rd(base, base).max(0.0);
    }
}

/// Upper bound of `xⁿ` for `0 ≤ x ≤ ∞`, `n ≥ 1`, by binary powering with every product
/// rounded up (the same monotonicity argument as [`pow_rd_nonneg`]). No `0 · ∞` arises: a
/// rounded-up positive product is never `0`.
#[inline]
pub(super) fn pow_ru_nonneg(x: f64, mut n: u32) -> f64 {
    let mut base = x;
    let mut acc: Option<f64> = None;
    loop {
        if n & 1 == 1 {
            acc = Some(match acc {
                None => base,
                Some(v) => mul_ru(v, base),
            });
        }
        n >>= 1;
        if n == 0 {
            return acc.unwrap_or(1.0);
        }
        base = mul_ru(base, base);
    }
}

/// `min` of two non-NaN floats (a plain comparison; NaN never reaches it).
#[inline]
pub(super) fn min2(x: f64, y: f64) -> f64 {
    if x < y {
        x
    } else {
        y
    }
}

/// `max` of two non-NaN floats.
#[inline]
pub(super) fn max2(x: f64, y: f64) -> f64 {
    if x > y {
        x
    } else {
        y
    }
}

// ---------------------------------------------------------------------------------------------
// Directed rounding of the elementary functions (core-math is correctly rounded to nearest)
// ---------------------------------------------------------------------------------------------

/// Lower bound of `eˣ`: `next_down(RN(eˣ))`, clamped at `0 < eˣ`; `e⁰ = 1` exactly.
#[inline]
pub(super) fn exp_rd(x: f64) -> f64 {
    if x == 0.0 {
        1.0
    } else {
        core_math::exp(x).next_down().max(0.0)
    }
}

/// Upper bound of `eˣ`: `next_up(RN(eˣ))` (`e^∞ = ∞`); `e⁰ = 1` exactly.
#[inline]
pub(super) fn exp_ru(x: f64) -> f64 {
    if x == 0.0 {
        1.0
    } else {
        core_math::exp(x).next_up()
    }
}

/// Lower bound of `tanh x`: `next_down(RN(tanh x))`, clamped at `−1 < tanh x`;
/// `tanh 0 = 0` exactly.
#[inline]
pub(super) fn tanh_rd(x: f64) -> f64 {
    if x == 0.0 {
        0.0
    } else {
        core_math::tanh(x).next_down().max(-1.0)
    }
}

/// Upper bound of `tanh x`: `next_up(RN(tanh x))`, clamped at `tanh x < 1`.
#[inline]
pub(super) fn tanh_ru(x: f64) -> f64 {
    if x == 0.0 {
        0.0
    } else {
        core_math::tanh(x).next_up().min(1.0)
    }
}

/// Lower and upper bounds of `sin x` for finite `x` from one correctly rounded evaluation
/// (`sin 0 = 0` exactly). The caller clamps to `[−1, 1]`.
#[inline]
pub(super) fn sin_rd_ru(x: f64) -> (f64, f64) {
    if x == 0.0 {
        (0.0, 0.0)
    } else {
        let s = core_math::sin(x);
        (s.next_down(), s.next_up())
    }
}

/// Lower and upper bounds of `cos x` for finite `x` (`cos 0 = 1` exactly).
#[inline]
pub(super) fn cos_rd_ru(x: f64) -> (f64, f64) {
    if x == 0.0 {
        (1.0, 1.0)
    } else {
        let c = core_math::cos(x);
        (c.next_down(), c.next_up())
    }
}
