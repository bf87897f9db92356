//! The functions G of the prover queries (certificates/README.md, "(C2)"–"(C6)"),
//! evaluated over a box with interval AD. ∇V_i uses the closed forms for the two storage
//! types, re-derived here: quadratic ∇V = 2Px; neural, by the chain rule on V = Σ_i s_i² +
//! xᵀPx (s = W2 t, t = tanh(W1 x)): ∂V/∂x_j = 2(Px)_j + Σ_i 2s_i Σ_k (W2_ik W1_kj)(1 − t_k²).
//! Each s_i multiplies once, after the sum over k: with output weights of both signs (a
//! network that is flatter than quadratic inside D) the sum cancels, which the interval of
//! W1ᵀ((1 − t²) ⊙ W2ᵀs) would not see (s would enter once per hidden unit).

use crate::ad::Ad;
use crate::cert::{Mat, Storage};
use crate::expr::{eval_ad, Env};
use crate::ival::Iv;
use crate::num::Q;
use crate::problem::Problem;

fn ivm(m: &Mat, k: i64) -> Vec<Vec<Iv>> {
    let k = Q::from_integer(k.into());
    m.iter().map(|r| r.iter().map(|x| Iv::from_q(&(x * &k))).collect()).collect()
}

/// Σ_j c_j x_j (zero coefficients skipped).
fn lin(c: &[Iv], x: &[Ad]) -> Ad {
    let mut s = Ad::cst(Iv::ZERO);
    for (ci, xi) in c.iter().zip(x) {
        if !ci.is_zero() {
            s = s.add(&xi.scale(*ci));
        }
    }
    s
}

/// zᵀQz as Σ_j Q_jj z_j² + Σ_{j<k} 2Q_jk z_j z_k (Q symmetric).
pub struct QuadForm(Vec<Vec<Iv>>);

impl QuadForm {
    /// From an exactly symmetric matrix.
    pub fn new(q: &Mat) -> QuadForm {
        let two = Q::from_integer(2.into());
        let row =
            |(j, r): (usize, &Vec<Q>)| r.iter().enumerate().map(|(k, x)| Iv::from_q(&if k == j { x.clone() } else { x * &two })).collect();
        QuadForm(q.iter().enumerate().map(row).collect())
    }
    fn eval(&self, z: &[Ad]) -> Ad {
        let mut s = Ad::cst(Iv::ZERO);
        for (j, row) in self.0.iter().enumerate() {
            for (k, c) in row.iter().enumerate().skip(j) {
                if c.is_zero() {
                    continue;
                }
                let (Some(a), Some(b)) = (z.get(j), z.get(k)) else {
                    return Ad::cst(Iv::NAN);
                };
                let t = if j == k { a.sqr() } else { a.mul(b) };
                s = s.add(&t.scale(*c));
            }
        }
        s
    }
}

/// W1, W2, and per state j the products C_j[i][k] = 2·W2_ik·W1_kj (exact, then enclosed).
type Net = (Vec<Vec<Iv>>, Vec<Vec<Iv>>, Vec<Vec<Vec<Iv>>>);

/// V_i with interval coefficients.
pub struct StorageIv {
    quad: QuadForm,
    p2: Vec<Vec<Iv>>,
    net: Option<Net>,
}

impl StorageIv {
    /// From the certificate's storage function.
    pub fn new(s: &Storage) -> StorageIv {
        let p = s.p();
        let net = match s {
            Storage::Neural { w1, w2, .. } => {
                let two = Q::from_integer(2.into());
                let c = |j: usize| {
                    w2.iter()
                        .map(|r| r.iter().zip(w1).map(|(a, w)| w.get(j).map_or(Iv::NAN, |b| Iv::from_q(&(a * b * &two)))).collect())
                        .collect()
                };
                Some((ivm(w1, 1), ivm(w2, 1), (0..p.len()).map(c).collect()))
            }
            Storage::Quadratic { .. } => None,
        };
        StorageIv { quad: QuadForm::new(p), p2: ivm(p, 2), net }
    }
    fn hidden(&self, w1: &[Vec<Iv>], w2: &[Vec<Iv>], x: &[Ad]) -> (Vec<Ad>, Vec<Ad>) {
        let t: Vec<Ad> = w1.iter().map(|r| lin(r, x).tanh()).collect();
        let s = w2.iter().map(|r| lin(r, &t)).collect();
        (t, s)
    }
    /// V(x) = |W2 tanh(W1 x)|² + xᵀPx.
    pub fn value(&self, x: &[Ad]) -> Ad {
        let mut v = self.quad.eval(x);
        if let Some((w1, w2, _)) = &self.net {
            for s in self.hidden(w1, w2, x).1 {
                v = v.add(&s.sqr());
            }
        }
        v
    }
    /// ∇V(x) by the closed form.
    pub fn grad(&self, x: &[Ad]) -> Vec<Ad> {
        let mut g: Vec<Ad> = self.p2.iter().map(|r| lin(r, x)).collect();
        if let Some((w1, w2, c)) = &self.net {
            let (t, s) = self.hidden(w1, w2, x);
            let tp: Vec<Ad> = t.iter().map(|tk| Ad::cst(Iv::ONE).sub(&tk.sqr())).collect();
            for (gl, cl) in g.iter_mut().zip(c) {
                for (si, ci) in s.iter().zip(cl) {
                    *gl = gl.add(&si.mul(&lin(ci, &tp)));
                }
            }
        }
        g
    }
}

/// The set K of an `O` leaf: S(z) = Σ_{k∈K} V_k(x_k), each x_k read from positions of z.
pub struct Outside<'a> {
    /// V_k and the z-position of each of node k's states, for k in K.
    pub parts: Vec<(&'a StorageIv, Vec<usize>)>,
    /// What S is, for messages: `the sum of V_k over K = {…}` (or the central V).
    pub what: String,
    /// An upper bound of the level c (f64, rounded up).
    pub c: f64,
}

impl Outside<'_> {
    /// The natural interval extension of S over the box z (NaN if K is empty).
    pub fn eval(&self, z: &[Iv]) -> Iv {
        let at = |j: &usize| Ad::cst(z.get(*j).copied().unwrap_or(Iv::NAN));
        let vk = self.parts.iter().map(|(st, pos)| st.value(&pos.iter().map(at).collect::<Vec<_>>()).v);
        vk.reduce(|a, b| a + b).unwrap_or(Iv::NAN)
    }
}

/// A coupling term read from positions of the query vector z.
pub struct TermEval {
    /// Term index in the problem.
    pub term: usize,
    /// z-position of each argument.
    pub pos: Vec<usize>,
    fstar: Iv,
}

impl TermEval {
    /// Prepares φ_t with its arguments at z-positions `pos`.
    pub fn new(p: &Problem, term: usize, pos: Vec<usize>) -> TermEval {
        let t = &p.terms[term];
        let at: Vec<Ad> = t.args.iter().map(|a| Ad::cst(a.at)).collect();
        let fstar = eval_ad(&t.f, &Env { params: &p.params, state: &[], input: &[], secondary: &[], arg: &at }).v;
        TermEval { term, pos, fstar }
    }
    /// φ(w) = F(w* + w) − F(w*).
    pub fn phi(&self, p: &Problem, z: &[Ad]) -> Ad {
        let t = &p.terms[self.term];
        let args: Vec<Ad> = t.args.iter().zip(&self.pos).map(|(a, &j)| z.get(j).map_or(Ad::cst(Iv::NAN), |w| w.add_cst(a.at))).collect();
        eval_ad(&t.f, &Env { params: &p.params, state: &[], input: &[], secondary: &[], arg: &args }).add_cst(-self.fstar)
    }
}

/// How a (C2) query obtains the node's inputs c_i from z.
pub enum Inputs {
    /// c_j = z_j (linearized and bounded modes).
    Free,
    /// c_j = Σ of these terms (exact mode; one list per input).
    Terms(Vec<Vec<TermEval>>),
    /// c_j = row j · z (a central certificate's linearized mode: node i's rows of M).
    Linear(Vec<Vec<Iv>>),
}

impl Inputs {
    /// c from z (`Free`: its first m coordinates).
    fn eval(&self, p: &Problem, z: &[Ad], m: usize) -> Vec<Ad> {
        match self {
            Inputs::Free => z[..m].to_vec(),
            Inputs::Terms(per) => per.iter().map(|ts| ts.iter().fold(Ad::cst(Iv::ZERO), |s, t| s.add(&t.phi(p, z)))).collect(),
            Inputs::Linear(rows) => rows.iter().map(|r| lin(r, z)).collect(),
        }
    }
}

/// f_i(x, c, v), component by component as the problem file writes it.
fn field(p: &Problem, node: usize, x: &[Ad], c: &[Ad], v: &[Ad]) -> Vec<Ad> {
    let env = Env { params: &p.params, state: x, input: c, secondary: v, arg: &[] };
    p.nodes[node].dynamics.iter().map(|e| eval_ad(e, &env)).collect()
}

/// Σ_j a_j b_j, in order from 0.
fn dot(s: Ad, a: &[Ad], b: &[Ad]) -> Ad {
    a.iter().zip(b).fold(s, |s, (a, b)| s.add(&a.mul(b)))
}

/// How the drift w_p enters: w f(x,0,v) + f(x,c_p,v) − f(x,0,v), simplified exactly.
pub enum Drift {
    /// w = 1: f(x, c_p, v).
    Full,
    /// A piece without terms: w·f(x, 0, v).
    Only(Iv),
    /// f(x, c_p, v) − (1 − w)·f(x, 0, v); holds (1 − w, w). A component whose dynamics
    /// name no input is w·f_j(x, 0, v) exactly (the difference is 0; certificates/README.md).
    Mixed(Iv, Iv),
}

/// A query "G ≥ 0 (or > 0) on a box".
pub enum Query<'a> {
    /// (C2): G = zᵀQz − ∇V(x)·F(z), z = [u; x].
    Dissip {
        /// Node index.
        node: usize,
        /// V_i.
        st: &'a StorageIv,
        /// K_i.
        gain: Vec<Vec<Iv>>,
        /// Q_p.
        quad: QuadForm,
        /// c_i from z.
        inputs: Inputs,
        /// w_p.
        drift: Drift,
    },
    /// (Z2) of a central certificate: G = −ε xᵀx − ∇V(x)·F(x), z = x stacked.
    Central {
        /// V.
        st: &'a StorageIv,
        /// −εI.
        quad: QuadForm,
        /// Per node: the offset of its states in x, its rows of K (over x), c_i from x.
        nodes: Vec<(usize, Vec<Vec<Iv>>, Inputs)>,
    },
    /// (C3): G = V(x) − c.
    Level {
        /// V_i.
        st: &'a StorageIv,
        /// c.
        c: Iv,
    },
    /// (C4) bounded: U.hi − Σφ or Σφ − U.lo.
    InputBound {
        /// The terms feeding the input.
        terms: Vec<TermEval>,
        /// The bound.
        bound: Iv,
        /// Upper (true) or lower.
        upper: bool,
    },
    /// (C6): γ² − Σ_j (∂φ/∂w_j − J_j)², z = w in argument order.
    Sector {
        /// The term.
        term: TermEval,
        /// J_k.
        j: Vec<Iv>,
        /// γ².
        gamma2: Iv,
    },
}

impl Query<'_> {
    /// G over the box z, with derivatives up to `order` (0, 1 or 2).
    pub fn eval(&self, p: &Problem, z: &[Iv], order: u8) -> Ad {
        self.eval_in(p, z, order, None)
    }
    /// G over the box z, with derivatives up to `order` in the coordinates w of z = Bw when
    /// `rows` holds the rows of B (enclosed in f64 intervals), else in z. A (C6) query is
    /// always differentiated in z: its value is made of φ's derivatives.
    pub fn eval_in(&self, p: &Problem, z: &[Iv], order: u8, rows: Option<&[Vec<Iv>]>) -> Ad {
        let n = z.len();
        let rows = rows.filter(|_| !matches!(self, Query::Sector { .. }));
        let var = |j: usize, v: Iv, ord: u8| match rows {
            Some(b) => Ad::seeded(v, b.get(j).cloned().unwrap_or_else(|| vec![Iv::NAN; n]), ord),
            None => Ad::var(v, j, n, ord),
        };
        let vars = |ord: u8| -> Vec<Ad> { z.iter().enumerate().map(|(j, &v)| var(j, v, ord)).collect() };
        match self {
            Query::Dissip { node, st, gain, quad, inputs, drift } => {
                let nd = &p.nodes[*node];
                let z = vars(order);
                let Some(m) = n.checked_sub(nd.states.len()) else {
                    return Ad::cst(Iv::NAN);
                };
                let x = &z[m..];
                let v: Vec<Ad> = gain.iter().map(|r| lin(r, x)).collect();
                let c = inputs.eval(p, &z, m);
                let f = |c: &[Ad]| field(p, *node, x, c, &v);
                let fc = f(&c);
                let fv: Vec<Ad> = match drift {
                    Drift::Full => fc,
                    Drift::Only(w) => fc.iter().map(|a| a.scale(*w)).collect(),
                    Drift::Mixed(one_minus_w, w) => {
                        let zero = vec![Ad::cst(Iv::ZERO); c.len()];
                        let f0 = f(&zero);
                        fc.iter()
                            .zip(f0)
                            .zip(&nd.dynamics)
                            .map(|((a, b), e)| if crate::expr::has_input(e) { a.sub(&b.scale(*one_minus_w)) } else { b.scale(*w) })
                            .collect()
                    }
                };
                quad.eval(&z).sub(&dot(Ad::cst(Iv::ZERO), &st.grad(x), &fv))
            }
            Query::Central { st, quad, nodes } => {
                let z = vars(order);
                let g = st.grad(&z);
                let mut s = Ad::cst(Iv::ZERO);
                for (i, (off, gain, inputs)) in nodes.iter().enumerate() {
                    let r = *off..off + p.nodes.get(i).map_or(0, |nd| nd.states.len());
                    let (Some(x), Some(gx)) = (z.get(r.clone()), g.get(r)) else {
                        return Ad::cst(Iv::NAN);
                    };
                    let v: Vec<Ad> = gain.iter().map(|r| lin(r, &z)).collect();
                    s = dot(s, gx, &field(p, i, x, &inputs.eval(p, &z, 0), &v));
                }
                quad.eval(&z).sub(&s)
            }
            Query::Level { st, c } => st.value(&vars(order)).add_cst(-*c),
            Query::InputBound { terms, bound, upper } => {
                let z = vars(order);
                let s = terms.iter().fold(Ad::cst(Iv::ZERO), |s, t| s.add(&t.phi(p, &z)));
                if *upper {
                    s.neg().add_cst(*bound)
                } else {
                    s.add_cst(-*bound)
                }
            }
            Query::Sector { term, j, gamma2 } => {
                let f = term.phi(p, &vars(order + 1));
                if f.v.is_nan() {
                    return Ad::cst(Iv::NAN); // φ undefined somewhere on the box: G proves nothing
                }
                let mut g = Ad::cst(*gamma2);
                for (k, jk) in j.iter().enumerate() {
                    let pos = term.pos.get(k).copied().unwrap_or(usize::MAX);
                    let dg = if order >= 1 { (0..n).map(|l| f.hess(pos, l)).collect() } else { Vec::new() };
                    let d = Ad { v: f.grad(pos), g: dg, h: Vec::new() };
                    g = g.sub(&d.add_cst(-*jk).sqr());
                }
                g
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn q(x: f64) -> Q {
        Q::from_float(x).unwrap()
    }

    /// A one-state network whose outputs cancel to first order (3β·tanh(x/9) − β·tanh(x/3)).
    fn cancelling(beta: f64) -> Storage {
        let w1 = vec![vec![q(1.0 / 9.0)], vec![q(1.0 / 3.0)]];
        let w2 = vec![vec![q(3.0 * beta), q(-beta)]];
        Storage::Neural { w1, w2, p: vec![vec![q(1.0)]] }
    }

    proptest! {
        /// ∇V by the closed form encloses the gradient that the AD takes of V itself (an
        /// independent derivation: the chain rule through tanh and the squares).
        #[test]
        fn closed_form_gradient_encloses_the_ad_of_v(ws in prop::collection::vec(-2.0f64..2.0, 12), x0 in -2.0f64..2.0, x1 in -2.0f64..2.0) {
            let w1 = vec![vec![q(ws[0]), q(ws[1])], vec![q(ws[2]), q(ws[3])], vec![q(ws[4]), q(ws[5])]];
            let w2 = vec![vec![q(ws[6]), q(ws[7]), q(ws[8])], vec![q(ws[9]), q(ws[10]), q(ws[11])]];
            let s = StorageIv::new(&Storage::Neural { w1, w2, p: vec![vec![q(0.5), q(0.1)], vec![q(0.1), q(0.7)]] });
            let x = [Ad::var(Iv::point(x0), 0, 2, 1), Ad::var(Iv::point(x1), 1, 2, 1)];
            let v = s.value(&x);
            let xc = [Ad::cst(Iv::point(x0)), Ad::cst(Iv::point(x1))];
            for (j, g) in s.grad(&xc).iter().enumerate() {
                let (a, b) = (g.v, v.grad(j));
                prop_assert!(a.lo <= b.hi + 1e-9 && b.lo <= a.hi + 1e-9, "{j}: {a:?} against {b:?}");
                prop_assert!(a.hi - a.lo < 1e-9);
            }
        }
    }

    #[test]
    fn cancelling_outputs_enter_the_gradient_once() {
        // Over x ∈ [1, 1.25] the form W1ᵀ((1 − t²) ⊙ W2ᵀs) multiplies the interval of s once
        // per hidden unit, so the two terms' widths add although their values cancel; the
        // chain-rule form multiplies s once by the (cancelled) sum. Measured: 6.4 against 78.
        let s = StorageIv::new(&cancelling(20.0));
        let x = [Ad::cst(Iv::new(1.0, 1.25))];
        let g = s.grad(&x)[0].v;
        let (w1, w2) = ([1.0 / 9.0, 1.0 / 3.0], [60.0, -20.0]);
        let (t0, t1) = ((x[0].v * Iv::point(w1[0])).tanh(), (x[0].v * Iv::point(w1[1])).tanh());
        let sv = t0 * Iv::point(w2[0]) + t1 * Iv::point(w2[1]);
        let old = Iv::point(2.0) * Iv::new(1.0, 1.25)
            + (Iv::ONE - t0 * t0) * sv * Iv::point(2.0 * w1[0] * w2[0])
            + (Iv::ONE - t1 * t1) * sv * Iv::point(2.0 * w1[1] * w2[1]);
        let (new_w, old_w) = (g.hi - g.lo, old.hi - old.lo);
        assert!(new_w < 0.2 * old_w, "chain rule {g:?} ({new_w}), per unit {old:?} ({old_w})");
        // Both enclose the true derivative at the ends.
        for xv in [1.0f64, 1.25] {
            let sx = 60.0 * (xv / 9.0).tanh() - 20.0 * (xv / 3.0).tanh();
            let ds = 60.0 / 9.0 * (1.0 - (xv / 9.0).tanh().powi(2)) - 20.0 / 3.0 * (1.0 - (xv / 3.0).tanh().powi(2));
            let d = 2.0 * xv + 2.0 * sx * ds;
            assert!(g.lo <= d && d <= g.hi && old.lo <= d && d <= old.hi, "{d} in {g:?} and {old:?}");
        }
    }
}
