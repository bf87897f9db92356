//! Second-order forward-mode automatic differentiation over intervals.
//!
//! An [`Ad`] encloses, over a box, a function's value, gradient and Hessian. Every rule is
//! the chain rule with interval coefficients, so each component encloses the true
//! derivative at every point of the box, provided every elementary function stays in the
//! region where it is C² — otherwise a coefficient is undefined (NaN) and nothing proves.
//! A constant has an empty gradient and Hessian; in an order-1 evaluation non-constants
//! carry only a gradient. The Hessian is symmetric, stored packed (j ≥ k).

use crate::ival::Iv;

/// Value, gradient and packed Hessian enclosures.
#[derive(Clone, Debug)]
pub struct Ad {
    /// Value enclosure.
    pub v: Iv,
    /// Gradient enclosure (empty: zero).
    pub g: Vec<Iv>,
    /// Packed lower-triangular Hessian enclosure, index `j(j+1)/2 + k` for j ≥ k (empty: zero).
    pub h: Vec<Iv>,
}

/// Packed index of the Hessian entry (j, k).
pub fn hidx(j: usize, k: usize) -> usize {
    let (a, b) = if j >= k { (j, k) } else { (k, j) };
    a * (a + 1) / 2 + b
}

fn merge(a: &[Iv], b: &[Iv], f: impl Fn(Iv, Iv) -> Iv) -> Vec<Iv> {
    if a.is_empty() && b.is_empty() {
        return Vec::new();
    }
    let n = a.len().max(b.len());
    (0..n).map(|j| f(a.get(j).copied().unwrap_or(Iv::ZERO), b.get(j).copied().unwrap_or(Iv::ZERO))).collect()
}

impl Ad {
    /// A constant (zero derivatives).
    pub fn cst(v: Iv) -> Ad {
        Ad { v, g: Vec::new(), h: Vec::new() }
    }
    /// The j-th of n independent variables, with value range v, for derivatives up to `order`.
    pub fn var(v: Iv, j: usize, n: usize, order: u8) -> Ad {
        let mut g = vec![Iv::ZERO; n];
        if let Some(x) = g.get_mut(j) {
            *x = Iv::ONE;
        }
        Ad::seeded(v, g, order)
    }
    /// A variable z_j = Σ_k s_k w_k that is linear in the n = `s.len()` coordinates w the
    /// derivatives are taken in (gradient s, Hessian 0): seeded with row j of a basis B,
    /// z = Bw, every rule below then encloses the derivatives of G(Bw) in w, i.e. Bᵀ∇G and
    /// Bᵀ∇²G B, since the chain rule holds in any linear coordinates (∇²z_j = 0).
    pub fn seeded(v: Iv, s: Vec<Iv>, order: u8) -> Ad {
        if order == 0 {
            return Ad::cst(v);
        }
        let n = s.len();
        let h = if order >= 2 { vec![Iv::ZERO; n * (n + 1) / 2] } else { Vec::new() };
        Ad { v, g: s, h }
    }
    /// True if the derivatives are zero.
    pub fn is_const(&self) -> bool {
        self.g.is_empty() && self.h.is_empty()
    }
    /// Gradient component j.
    pub fn grad(&self, j: usize) -> Iv {
        self.g.get(j).copied().unwrap_or(Iv::ZERO)
    }
    /// Hessian entry (j, k).
    pub fn hess(&self, j: usize, k: usize) -> Iv {
        self.h.get(hidx(j, k)).copied().unwrap_or(Iv::ZERO)
    }
    /// c·self for an interval constant c.
    pub fn scale(&self, c: Iv) -> Ad {
        Ad { v: self.v * c, g: self.g.iter().map(|&x| x * c).collect(), h: self.h.iter().map(|&x| x * c).collect() }
    }
    /// self + c for an interval constant c.
    pub fn add_cst(&self, c: Iv) -> Ad {
        Ad { v: self.v + c, g: self.g.clone(), h: self.h.clone() }
    }
    /// (f∘u): value f0, f' = f1, f'' = f2 at u's range (f1, f2 needed only if u varies):
    /// ∇ = f1 ∇u, H = f1 Hu + f2 ∇u ∇uᵀ.
    fn chain(&self, f0: Iv, f1: impl FnOnce() -> Iv, f2: impl FnOnce() -> Iv) -> Ad {
        if self.is_const() {
            return Ad::cst(f0);
        }
        let d1 = f1();
        let g: Vec<Iv> = self.g.iter().map(|&x| x * d1).collect();
        let mut h = Vec::new();
        if !self.h.is_empty() {
            let d2 = f2();
            let n = self.g.len();
            h = Vec::with_capacity(self.h.len());
            for j in 0..n {
                for k in 0..=j {
                    h.push(d1 * self.hess(j, k) + d2 * (self.grad(j) * self.grad(k)));
                }
            }
        }
        Ad { v: f0, g, h }
    }
    /// −u.
    pub fn neg(&self) -> Ad {
        Ad { v: -self.v, g: self.g.iter().map(|&x| -x).collect(), h: self.h.iter().map(|&x| -x).collect() }
    }
    /// u + w.
    pub fn add(&self, o: &Ad) -> Ad {
        Ad { v: self.v + o.v, g: merge(&self.g, &o.g, |a, b| a + b), h: merge(&self.h, &o.h, |a, b| a + b) }
    }
    /// u − w.
    pub fn sub(&self, o: &Ad) -> Ad {
        Ad { v: self.v - o.v, g: merge(&self.g, &o.g, |a, b| a - b), h: merge(&self.h, &o.h, |a, b| a - b) }
    }
    /// u·w: ∇ = u∇w + w∇u, H = uHw + wHu + ∇u∇wᵀ + ∇w∇uᵀ.
    pub fn mul(&self, o: &Ad) -> Ad {
        if self.is_const() {
            return o.scale(self.v);
        }
        if o.is_const() {
            return self.scale(o.v);
        }
        let n = self.g.len().max(o.g.len());
        let g = (0..n).map(|j| self.v * o.grad(j) + o.v * self.grad(j)).collect();
        let mut h = Vec::new();
        if !(self.h.is_empty() && o.h.is_empty()) {
            h.reserve(n * (n + 1) / 2);
            for j in 0..n {
                for k in 0..=j {
                    let cross = self.grad(j) * o.grad(k) + self.grad(k) * o.grad(j);
                    h.push(self.v * o.hess(j, k) + o.v * self.hess(j, k) + cross);
                }
            }
        }
        Ad { v: self.v * o.v, g, h }
    }
    /// u/w = u·(1/w), with the value enclosed directly as u/w.
    pub fn div(&self, o: &Ad) -> Ad {
        let mut r = if o.is_const() { self.scale(o.v.recip()) } else { self.mul(&o.recip()) };
        r.v = self.v / o.v;
        r
    }
    /// u²: f' = 2u, f'' = 2.
    pub fn sqr(&self) -> Ad {
        let v = self.v;
        self.chain(v.sqr(), || Iv::point(2.0) * v, || Iv::point(2.0))
    }
    /// 1/u: f' = −1/u², f'' = 2/u³.
    pub fn recip(&self) -> Ad {
        let r = self.v.recip();
        self.chain(r, || -r.sqr(), || Iv::point(2.0) * r * r.sqr())
    }
    /// √u: f' = 1/(2√u), f'' = −f'/(2u).
    pub fn sqrt(&self) -> Ad {
        let (v, s) = (self.v, self.v.sqrt());
        let d1 = Iv::point(0.5) / s;
        self.chain(s, || d1, || -(d1 / (Iv::point(2.0) * v)))
    }
    /// e^u: f' = f'' = e^u.
    pub fn exp(&self) -> Ad {
        let e = self.v.exp();
        self.chain(e, || e, || e)
    }
    /// sin u: f' = cos u, f'' = −sin u.
    pub fn sin(&self) -> Ad {
        let (s, c) = self.v.sin_cos();
        self.chain(s, || c, || -s)
    }
    /// cos u: f' = −sin u, f'' = −cos u.
    pub fn cos(&self) -> Ad {
        let (s, c) = self.v.sin_cos();
        self.chain(c, || -s, || -c)
    }
    /// tanh u: f' = 1 − t² ∈ [0, 1], f'' = −2t(1 − t²), t = tanh u.
    pub fn tanh(&self) -> Ad {
        let t = self.v.tanh();
        let d1 = (Iv::ONE - t.sqr()).clamp(0.0, 1.0);
        self.chain(t, || d1, || Iv::point(-2.0) * t * d1)
    }
    /// uⁿ: f' = n uⁿ⁻¹, f'' = n(n−1) uⁿ⁻² (n = 0: the constant 1 where u is defined, and
    /// undefined, every component NaN, if u may be undefined somewhere on the box).
    pub fn powi(&self, n: i64) -> Ad {
        match n {
            0 if self.v.is_nan() => self.scale(Iv::NAN),
            0 => Ad::cst(Iv::ONE),
            1 => self.clone(),
            2 => self.sqr(),
            _ => {
                let v = self.v;
                let nf = n as f64;
                self.chain(v.powi(n), || Iv::point(nf) * v.powi(n - 1), || Iv::point(nf * (nf - 1.0)) * v.powi(n - 2))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::expr::{eval_ad, parse, Env, Sym, Var};
    use crate::num::{f64_to_q, Q};
    use proptest::prelude::*;

    fn res(n: &str) -> Option<Sym> {
        match n {
            "x" => Some(Sym::Var(Var::State(0))),
            "y" => Some(Sym::Var(Var::State(1))),
            _ => None,
        }
    }
    fn has(i: Iv, v: &Q) -> bool {
        match (f64_to_q(i.lo), f64_to_q(i.hi)) {
            (Some(l), Some(h)) => &l <= v && v <= &h,
            _ => false,
        }
    }
    fn eval(src: &str, b: [Iv; 2]) -> Ad {
        let e = parse(src, &res).unwrap();
        let st = [Ad::var(b[0], 0, 2, 2), Ad::var(b[1], 1, 2, 2)];
        eval_ad(&e, &Env { params: &[], state: &st, input: &[], secondary: &[], arg: &[] })
    }

    proptest! {
        /// A polynomial Σ c_ij x^i y^j: value, gradient and Hessian enclosures over a box
        /// contain the exact rational derivatives at sampled points.
        #[test]
        fn polynomial_derivatives_exact(c in prop::collection::vec(-4i64..5, 16), x0 in -64i64..64, y0 in -64i64..64, w in 0i64..32) {
            let mut src = String::from("0");
            for i in 0..4 { for j in 0..4 { src += &format!(" + {}*x^{i}*y^{j}", c[i * 4 + j]).replace("+ -", "- "); } }
            let b = [Iv::new(x0 as f64 / 32.0, (x0 + w) as f64 / 32.0), Iv::new(y0 as f64 / 32.0, (y0 + w) as f64 / 32.0)];
            let a = eval(&src, b);
            for t in [0, w / 2, w] {
                let (x, y) = (Q::new((x0 + t).into(), 32.into()), Q::new((y0 + w - t).into(), 32.into()));
                let pw = |v: &Q, k: i64| if k < 0 { Q::from_integer(0.into()) } else { num_traits::pow(v.clone(), k as usize) };
                let (mut v, mut gx, mut gy, mut hxx, mut hxy, mut hyy) = (Q::from_integer(0.into()), Q::from_integer(0.into()), Q::from_integer(0.into()), Q::from_integer(0.into()), Q::from_integer(0.into()), Q::from_integer(0.into()));
                for i in 0..4i64 { for j in 0..4i64 {
                    let k = Q::from_integer(c[(i * 4 + j) as usize].into());
                    let (fi, fj) = (Q::from_integer(i.into()), Q::from_integer(j.into()));
                    v += &k * pw(&x, i) * pw(&y, j);
                    gx += &k * &fi * pw(&x, i - 1) * pw(&y, j);
                    gy += &k * &fj * pw(&x, i) * pw(&y, j - 1);
                    hxx += &k * &fi * (&fi - Q::from_integer(1.into())) * pw(&x, i - 2) * pw(&y, j);
                    hxy += &k * &fi * &fj * pw(&x, i - 1) * pw(&y, j - 1);
                    hyy += &k * &fj * (&fj - Q::from_integer(1.into())) * pw(&x, i) * pw(&y, j - 2);
                }}
                prop_assert!(has(a.v, &v) && has(a.grad(0), &gx) && has(a.grad(1), &gy));
                prop_assert!(has(a.hess(0, 0), &hxx) && has(a.hess(1, 0), &hxy) && has(a.hess(0, 1), &hxy) && has(a.hess(1, 1), &hyy));
            }
        }

        /// Transcendental compositions against central finite differences at a point.
        #[test]
        fn derivatives_match_finite_differences(x in -2.0f64..2.0, y in -2.0f64..2.0) {
            let src = "tanh(x*y) + sin(x)*exp(y/3) - cos(x - y)^2 + sqrt(2 + x^2) / (3 + y^2)";
            let f = |x: f64, y: f64| eval(src, [Iv::point(x), Iv::point(y)]);
            let a = f(x, y);
            let h = 1e-4;
            let (fx, fy) = ((f(x + h, y).v.lo - f(x - h, y).v.lo) / (2.0 * h), (f(x, y + h).v.lo - f(x, y - h).v.lo) / (2.0 * h));
            let gxx = (f(x + h, y).grad(0).lo - f(x - h, y).grad(0).lo) / (2.0 * h);
            let gxy = (f(x, y + h).grad(0).lo - f(x, y - h).grad(0).lo) / (2.0 * h);
            prop_assert!((a.grad(0).mid() - fx).abs() < 1e-6 && (a.grad(1).mid() - fy).abs() < 1e-6);
            prop_assert!((a.hess(0, 0).mid() - gxx).abs() < 1e-6 && (a.hess(1, 0).mid() - gxy).abs() < 1e-6);
            prop_assert!(a.v.hi - a.v.lo < 1e-13 && a.hess(1, 1).hi - a.hess(1, 1).lo < 1e-12);
        }
    }

    #[test]
    fn undefined_propagates() {
        let a = eval("sqrt(x)", [Iv::new(0.0, 1.0), Iv::ZERO]);
        assert!(!a.v.is_nan() && a.grad(0).is_nan());
        assert!(eval("1/x", [Iv::new(-1.0, 1.0), Iv::ZERO]).v.is_nan());
    }
}
