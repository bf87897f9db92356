//! The verifier's interval operations against an exact rational reference: for arbitrary
//! finite endpoints and points inside, each of + − × ÷ √ x² must enclose the exact result.
#![no_main]

use libfuzzer_sys::fuzz_target;
use netlyap::interval::Interval;
use num_rational::BigRational;

fn q(x: f64) -> BigRational {
    BigRational::from_float(x).expect("finite")
}

fn contains(iv: Interval, v: &BigRational) -> bool {
    let lo_ok = !iv.lo().is_finite() || q(iv.lo()) <= *v;
    let hi_ok = !iv.hi().is_finite() || q(iv.hi()) >= *v;
    lo_ok && hi_ok
}

fn interval(a: f64, b: f64) -> Option<(Interval, f64, f64)> {
    if !a.is_finite() || !b.is_finite() || a.abs() > 1e150 || b.abs() > 1e150 {
        return None;
    }
    let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
    Some((Interval::new(lo, hi), lo, hi))
}

fuzz_target!(|data: [f64; 6]| {
    let (Some((x, xl, xh)), Some((y, yl, yh))) =
        (interval(data[0], data[1]), interval(data[2], data[3]))
    else {
        return;
    };
    let (s, t) = (data[4].abs().fract(), data[5].abs().fract());
    if !s.is_finite() || !t.is_finite() {
        return;
    }
    // Exact points inside each interval (rational convex combinations of the endpoints).
    let px = q(xl) + (q(xh) - q(xl)) * q(s);
    let py = q(yl) + (q(yh) - q(yl)) * q(t);
    assert!(contains(x + y, &(&px + &py)), "add");
    assert!(contains(x - y, &(&px - &py)), "sub");
    assert!(contains(x * y, &(&px * &py)), "mul");
    assert!(contains(x.sqr(), &(&px * &px)), "sqr");
    if !y.contains_zero() {
        assert!(contains(x / y, &(&px / &py)), "div");
    }
    if xl >= 0.0 {
        let r = x.sqrt();
        // lo² ≤ px ≤ hi² exactly.
        assert!(
            q(r.lo()) * q(r.lo()) <= px && (!r.hi().is_finite() || px <= q(r.hi()) * q(r.hi())),
            "sqrt"
        );
    }
});
