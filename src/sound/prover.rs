//! Branch and bound for "G ≥ 0 (or > 0) on a box" (DESIGN §4), with the leaf methods
//! `natural`, `centered` and `taylor2`. The search records its tree in preorder — exactly the
//! certificate's tree format — and returns a [`Verdict`]: `Certified(tree)`,
//! `Refuted(point)` (a point where G < 0, confirmed with intervals), or `Inconclusive` with
//! the unproved leaves. Each query is searched sequentially and deterministically;
//! independent queries run in parallel ([`prove_all`]).

use crate::sound::interval::dyadic_f64;
use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::{Signed, ToPrimitive, Zero};
use rayon::prelude::*;

use crate::model::expr::{Id, Tape};
use crate::sound::exact::{check_positive_definite, format_rational};
use crate::sound::interval::Interval;
use crate::sound::query::{QBox, Query};

/// A leaf proof method.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Natural interval extension.
    Natural,
    /// Mean-value (centered) form.
    Centered,
    /// Second-order Taylor at the origin with an interval Hessian.
    Taylor2,
    /// taylor2 with the Hessian enclosed over hull(leaf ∪ {0}), on any leaf.
    HullTaylor2,
    /// The leaf lies outside the set the condition is needed on: S > c on it
    /// ([`crate::sound::query::Outside`]).
    Outside,
    /// taylor2 in the query's basis B (the Hessian of G(Bw)).
    TaylorBasis,
    /// hull-taylor2 in the query's basis B.
    HullTaylorBasis,
}

/// One preorder entry of a proof tree.
#[derive(Clone, Debug, PartialEq)]
pub enum Entry {
    /// Split coordinate `var` at `at`.
    Split {
        /// Coordinate.
        var: usize,
        /// Split point (strictly inside).
        at: BigRational,
    },
    /// A leaf and its method.
    Leaf(Method),
}

/// A proof tree in preorder.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tree {
    /// Entries in preorder.
    pub entries: Vec<Entry>,
}

impl Tree {
    /// The certificate form: `"S j p"`, `"N"`, `"C"`, `"T"`.
    pub fn to_wire(&self) -> Vec<String> {
        self.entries
            .iter()
            .map(|e| match e {
                Entry::Split { var, at } => format!("S {var} {}", format_rational(at)),
                Entry::Leaf(Method::Natural) => "N".into(),
                Entry::Leaf(Method::Centered) => "C".into(),
                Entry::Leaf(Method::Taylor2) => "T".into(),
                Entry::Leaf(Method::HullTaylor2) => "H".into(),
                Entry::Leaf(Method::Outside) => "O".into(),
                Entry::Leaf(Method::TaylorBasis) => "TB".into(),
                Entry::Leaf(Method::HullTaylorBasis) => "HB".into(),
            })
            .collect()
    }

    /// Number of leaves.
    pub fn leaves(&self) -> usize {
        self.entries
            .iter()
            .filter(|e| matches!(e, Entry::Leaf(_)))
            .count()
    }

    /// Leaves per method: (natural, centered, taylor2 and hull-taylor2, outside).
    pub fn method_counts(&self) -> (usize, usize, usize, usize) {
        let mut c = (0, 0, 0, 0);
        for e in &self.entries {
            match e {
                Entry::Leaf(Method::Natural) => c.0 += 1,
                Entry::Leaf(Method::Centered) => c.1 += 1,
                Entry::Leaf(
                    Method::Taylor2
                    | Method::HullTaylor2
                    | Method::TaylorBasis
                    | Method::HullTaylorBasis,
                ) => c.2 += 1,
                Entry::Leaf(Method::Outside) => c.3 += 1,
                Entry::Split { .. } => {}
            }
        }
        c
    }
}

/// The outcome of a query.
#[derive(Clone, Debug)]
pub enum Verdict {
    /// Proved; the tree is the proof.
    Certified(Tree),
    /// A point where G < 0 (resp. ≤ 0 for strict queries), with G's enclosure there.
    Refuted {
        /// The point.
        point: Vec<f64>,
        /// An enclosure of G at the point (its upper bound is < 0, or ≤ 0 if strict).
        value: Interval,
    },
    /// Limits reached; the leaves that were not proved (as f64 boxes, with G's natural
    /// enclosure on each).
    Inconclusive {
        /// Unproved leaves.
        unproved: Vec<(Vec<[f64; 2]>, Interval)>,
        /// Which limit.
        reason: String,
    },
}

impl Verdict {
    /// True if certified.
    pub fn is_certified(&self) -> bool {
        matches!(self, Verdict::Certified(_))
    }
}

/// Search limits.
#[derive(Clone, Debug)]
pub struct ProverOptions {
    /// Maximum number of leaves in one query's tree.
    pub max_leaves: usize,
    /// Maximum tree depth.
    pub max_depth: usize,
    /// Stop at the first unproved leaf (for scale searches) instead of collecting them.
    pub fail_fast: bool,
    /// Relative slack demanded of natural and centered leaves: the lower bound must be
    /// ≥ slack·(upper − lower) (0 = just ≥ 0). A positive slack leaves room for a checker
    /// whose enclosures differ from ours.
    pub slack: f64,
    /// Stop (Inconclusive, "time limit") once this instant has passed.
    pub deadline: Option<std::time::Instant>,
    /// Stop (Inconclusive, "cancelled") once this flag is set, for example because another
    /// query of the same round hit a search limit ([`crate::certify`]'s region search).
    /// Checked with the deadline, every 256 leaves.
    pub cancel: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// The taylor2 leaves' margin over the checker's test: Hc − δ(1 + 2⁻ᵏ)I ≻ 0 with
    /// k = `taylor_margin` (default 20). The repair of a leaf the checker refuted proves its
    /// halves with a larger margin (k = 4), where the two enclosures of the Hessian differ.
    pub taylor_margin: u32,
}

impl Default for ProverOptions {
    fn default() -> Self {
        ProverOptions {
            max_leaves: 200_000,
            max_depth: 200,
            fail_fast: false,
            slack: 0.0,
            deadline: None,
            cancel: None,
            taylor_margin: 20,
        }
    }
}

/// A query compiled for fast evaluation.
pub struct Compiled<'q> {
    q: &'q Query,
    n: usize,
    g: Tape,
    g_grad: Tape,
    hess: Option<Tape>,
    /// With a basis B: the Hessian of G(z + Bw) in w at w = 0 (= Bᵀ∇²G(z)B), upper
    /// triangle, over the inputs (z, w).
    hess_basis: Option<Tape>,
    /// `outside`: S's tape and an upper bound of c in f64.
    outside: Option<(Tape, f64)>,
    root_width: Vec<f64>,
}

impl<'q> Compiled<'q> {
    /// Compile `q` (symbolic gradient, and the Hessian if taylor2 is allowed).
    pub fn new(q: &'q Query) -> Self {
        Self::new_until(q, None).expect("without a deadline, compiling always ends")
    }

    /// [`Compiled::new`], or `None` once `deadline` has passed during the symbolic Hessian
    /// (a network-wide query's can take minutes).
    pub fn new_until(q: &'q Query, deadline: Option<std::time::Instant>) -> Option<Self> {
        let mut pool = q.pool.clone();
        let n = q.dim();
        let grad = pool.gradient_until(q.g, n as u32, deadline)?;
        let mut outs = vec![q.g];
        outs.extend(&grad);
        let g = Tape::new(&pool, &[q.g]);
        let g_grad = Tape::new(&pool, &outs);
        let hess = match q.taylor2 {
            false => None,
            true => {
                let h = pool.hessian_until(q.g, n as u32, deadline)?;
                let mut ids: Vec<Id> = Vec::new();
                for j in 0..n {
                    for k in j..n {
                        ids.push(h[j][k]);
                    }
                }
                Some(Tape::new(&pool, &ids))
            }
        };
        let hess_basis = q
            .basis
            .as_ref()
            .filter(|_| q.taylor2)
            .map(|b| basis_hessian(q, b));
        let outside = q.outside.as_ref().map(|o| {
            (
                Tape::new(&pool, &[o.s]),
                Interval::from_rational(&o.level).hi(),
            )
        });
        let root_width =
            q.bx.iter()
                .map(|[lo, hi]| (hi - lo).to_f64().unwrap_or(1.0).max(0.0))
                .collect();
        Some(Compiled {
            q,
            n,
            g,
            g_grad,
            hess,
            hess_basis,
            outside,
            root_width,
        })
    }
}

/// The Hessian of G̃(w) = G(z + Bw) with respect to w, as a tape over (z, w) (evaluated at
/// w = 0 it is Bᵀ∇²G(z)B): G is imported with z_j ↦ z_j + Σ_a B_ja w_a, so that the chain
/// rule's factors are exact constants of the expressions (a direction along which a
/// subexpression does not vary gets an exact 0) — the symbolic counterpart of forward-mode
/// differentiation seeded with B's columns.
fn basis_hessian(q: &Query, b: &[Vec<BigRational>]) -> Tape {
    let n = q.dim() as u32;
    let mut pool = crate::model::expr::Pool::new();
    let mut memo = std::collections::HashMap::new();
    let mut sub = |p: &mut crate::model::expr::Pool, v: u32| -> Id {
        let mut terms = vec![p.var(v)];
        for (a, bv) in b[v as usize].iter().enumerate() {
            if !bv.is_zero() {
                let c = p.constant(bv.clone());
                let w = p.var(n + a as u32);
                terms.push(p.mul(c, w));
            }
        }
        p.sum(&terms)
    };
    let g = pool.import(&q.pool, q.g, &mut sub, &mut memo);
    let mut ids = Vec::new();
    for a in 0..n {
        let ga = pool.deriv(g, n + a);
        for c in a..n {
            ids.push(pool.deriv(ga, n + c));
        }
    }
    Tape::new(&pool, &ids)
}

fn to_iv(b: &[BigRational; 2]) -> Interval {
    let lo = Interval::from_rational(&b[0]).lo();
    let hi = Interval::from_rational(&b[1]).hi();
    Interval::new(lo, hi)
}

/// The exact taylor2 test on the upper triangle's enclosures `ends` (as
/// [`interval_margin_test`], in ℚ): Hc − δ'I ≻ 0 by exact LDLᵀ.
fn exact_margin_test(n: usize, ends: &[(f64, f64)], k: u32) -> bool {
    let two = BigRational::from_integer(BigInt::from(2));
    let mut hq = vec![vec![BigRational::zero(); n]; n];
    let mut dq = BigRational::zero();
    let mut rows = vec![BigRational::zero(); n];
    let mut idx = 0;
    for j in 0..n {
        for kk in j..n {
            let (lo, hi) = ends[idx];
            idx += 1;
            let lo = BigRational::from_float(lo).unwrap_or_default();
            let hi = BigRational::from_float(hi).unwrap_or_default();
            let c = (&lo + &hi) / &two;
            let r = (&hi - &lo) / &two;
            hq[j][kk] = c.clone();
            hq[kk][j] = c;
            rows[j] += &r;
            if kk != j {
                rows[kk] += &r;
            }
        }
    }
    for r in &rows {
        if *r > dq {
            dq = r.clone();
        }
    }
    // A stated margin over the checker's test, whose enclosures differ from ours:
    // δ(1 + 2⁻ᵏ) + 2⁻⁴⁰·max_j |Hc_jj| (k = `taylor_margin`, 20 by default).
    let hmax = (0..n).map(|j| hq[j][j].abs()).max().unwrap_or_default();
    dq = &dq
        + &dq / BigRational::from_integer(BigInt::from(1u64 << k))
        + hmax / BigRational::from_integer(BigInt::from(1u64 << 40));
    for (j, row) in hq.iter_mut().enumerate() {
        row[j] -= &dq;
    }
    let order: Vec<usize> = (0..n).collect();
    check_positive_definite(&hq, &order).is_ok()
}

/// The taylor2 test of [`Search::taylor2`] on the upper triangle's enclosures `ends` (row by
/// row, (lo, hi) of each entry), in interval arithmetic: with c_jk = (lo + hi)/2, r_jk =
/// (hi − lo)/2, δ = max_j Σ_k r_jk, δ' = δ(1 + 2^−k) + 2^−40·max_j |c_jj|, is C − δ'I ≻ 0?
/// Every quantity is enclosed outward and δ' bounded above, so the matrix the exact test
/// decides lies in the interval matrix used here, and a smaller δ' only raises it. `true`
/// when the interval Cholesky factorisation has every pivot > 0: then every symmetric matrix
/// of the interval matrix is positive definite (each point factorisation stays inside the
/// interval one, by inclusion monotonicity), the exact one included. `false` decides
/// nothing.
fn interval_margin_test(n: usize, ends: &[(f64, f64)], k: u32) -> bool {
    let half = Interval::point(0.5);
    let mut c = vec![vec![Interval::ZERO; n]; n];
    let mut rows = vec![Interval::ZERO; n];
    let mut idx = 0;
    for j in 0..n {
        for kk in j..n {
            let (lo, hi) = (Interval::point(ends[idx].0), Interval::point(ends[idx].1));
            idx += 1;
            let (cj, r) = ((lo + hi) * half, (hi - lo) * half);
            c[j][kk] = cj;
            c[kk][j] = cj;
            rows[j] += r;
            if kk != j {
                rows[kk] += r;
            }
        }
    }
    let delta = rows.iter().fold(0.0f64, |a, r| a.max(r.hi()));
    let hmax = (0..n).fold(0.0f64, |a, j| a.max(c[j][j].abs().hi()));
    let d = Interval::point(delta);
    let dq = d
        + d * Interval::point(1.0 / (1u64 << k) as f64)
        + Interval::point(hmax) * Interval::point(1.0 / (1u64 << 40) as f64);
    let dq = Interval::point(dq.hi());
    for (j, row) in c.iter_mut().enumerate() {
        row[j] -= dq;
    }
    // Interval Cholesky, lower factor in place.
    let mut l = vec![vec![Interval::ZERO; n]; n];
    for j in 0..n {
        let mut dj = c[j][j];
        for lk in &l[j][..j] {
            dj -= *lk * *lk;
        }
        if dj.lo() <= 0.0 || !dj.hi().is_finite() {
            return false;
        }
        let sj = dj.sqrt();
        l[j][j] = sj;
        for i in j + 1..n {
            let mut s = c[i][j];
            for kk in 0..j {
                s -= l[i][kk] * l[j][kk];
            }
            l[i][j] = s / sj;
        }
    }
    true
}

/// (lo + hi)/2 as a float when it is one and both bounds are floats (the dyadic split
/// points and scaled domains of every tree): the f64 sum is exact when its rounding error
/// (Knuth's TwoSum) is 0, and the halving is exact when doubling it gives the sum back.
/// `None` otherwise, and the caller takes the exact rational midpoint; both give the same
/// point then.
fn exact_midpoint(lo: &BigRational, hi: &BigRational) -> Option<f64> {
    let (a, b) = (dyadic_f64(lo)?, dyadic_f64(hi)?);
    let s = a + b;
    let bb = s - a;
    let err = (a - (s - bb)) + (b - bb);
    let m = s / 2.0;
    (err == 0.0 && s.is_finite() && m * 2.0 == s).then_some(m)
}

/// The relative margin an `outside` leaf keeps over the level: S > c(1 + 2⁻⁴⁰) on the leaf.
const OUTSIDE_MARGIN: f64 = 1.0 / 1_099_511_627_776.0;

fn accept(lo: f64, hi: f64, strict: bool, slack: f64) -> bool {
    let need = slack * (hi - lo).max(0.0);
    if strict {
        lo > 0.0 && lo >= need
    } else {
        lo >= 0.0 && lo >= need
    }
}

struct Search<'a, 'q> {
    c: &'a Compiled<'q>,
    opts: &'a ProverOptions,
    tree: Tree,
    leaves: usize,
    unproved: Vec<(Vec<[f64; 2]>, Interval)>,
    refuted: Option<(Vec<f64>, Interval)>,
    stop: bool,
    /// The deadline passed (or the search was cancelled).
    timed_out: bool,
    /// The search was cancelled.
    cancelled: bool,
    work: Vec<Interval>,
    out: Vec<Interval>,
}

impl Search<'_, '_> {
    /// G's natural enclosure on `x`, or ENTIRE where G is possibly undefined on `x` (an
    /// undefined value proves nothing).
    fn natural(&mut self, x: &[Interval]) -> Interval {
        self.natural_defined(x).0
    }

    /// The natural enclosure of G on `x` (`ENTIRE` where undefined), and whether G is
    /// defined on `x`.
    fn natural_defined(&mut self, x: &[Interval]) -> (Interval, bool) {
        if self
            .c
            .g
            .eval_interval_defined(x, &mut self.work, &mut self.out)
        {
            (self.out[0], true)
        } else {
            (Interval::ENTIRE, false)
        }
    }

    fn centered(&mut self, bx: &QBox, x: &[Interval]) -> Option<Interval> {
        let n = self.c.n;
        // Mean value form around the exact midpoint m (enclosed by intervals).
        let m: Vec<Interval> = bx
            .iter()
            .map(|[lo, hi]| match exact_midpoint(lo, hi) {
                Some(v) => Interval::point(v),
                None => Interval::from_rational(&((lo + hi) / BigRational::from_integer(2.into()))),
            })
            .collect();
        if !self
            .c
            .g_grad
            .eval_interval_defined(&m, &mut self.work, &mut self.out)
        {
            return None;
        }
        let gm = self.out[0];
        if !self
            .c
            .g_grad
            .eval_interval_defined(x, &mut self.work, &mut self.out)
        {
            return None;
        }
        let mut acc = gm;
        for j in 0..n {
            acc += self.out[1 + j] * (x[j] - m[j]);
        }
        Some(acc)
    }

    /// The taylor2 test on the box `x` (the leaf for `T`/`TB`, the hull with the origin for
    /// `H`/`HB`), with the Hessian of G (`basis = false`) or of G̃(w) = G(Bw) in the query's
    /// basis B, Bᵀ∇²G(z)B enclosed over z ∈ x (`basis = true`).
    ///
    /// `g_defined`: whether G is defined on `x` (the caller has evaluated it there).
    fn taylor2(&mut self, x: &[Interval], basis: bool, g_defined: bool) -> bool {
        let c = self.c;
        let Some(h) = (if basis { &c.hess_basis } else { &c.hess }) else {
            return false;
        };
        let n = c.n;
        // G itself must be defined on the box whose Hessian is enclosed.
        if !g_defined {
            return false;
        }
        let defined = if basis {
            // Inputs z (the box) then w = 0: the Hessian in w at w = 0 over z.
            let mut zw = x.to_vec();
            zw.resize(2 * n, Interval::ZERO);
            h.eval_interval_defined(&zw, &mut self.work, &mut self.out)
        } else {
            h.eval_interval_defined(x, &mut self.work, &mut self.out)
        };
        if !defined {
            return false;
        }
        // Hc, Δ from the f64 endpoints; quick float screen first.
        let mut hc = vec![vec![0.0f64; n]; n];
        let mut dl = vec![vec![0.0f64; n]; n];
        let mut idx = 0;
        for j in 0..n {
            for k in j..n {
                let iv = self.out[idx];
                idx += 1;
                if !iv.lo().is_finite() || !iv.hi().is_finite() {
                    return false;
                }
                let (c, r) = ((iv.lo() + iv.hi()) / 2.0, (iv.hi() - iv.lo()) / 2.0);
                hc[j][k] = c;
                hc[k][j] = c;
                dl[j][k] = r;
                dl[k][j] = r;
            }
        }
        let delta = dl.iter().map(|r| r.iter().sum::<f64>()).fold(0.0, f64::max);
        // Float Cholesky screen with a relative margin.
        let mut a = hc.clone();
        for (j, row) in a.iter_mut().enumerate() {
            row[j] -= delta * (1.0 + 2e-6) + 1e-12 * row[j].abs() + 1e-300;
        }
        if !cholesky_ok(&mut a) {
            return false;
        }
        // The same test in interval arithmetic first: when it decides, the exact one below
        // would decide alike (it is run only when this one cannot tell).
        let k = self.opts.taylor_margin.min(62);
        let ends: Vec<(f64, f64)> = self.out[..n * (n + 1) / 2]
            .iter()
            .map(|iv| (iv.lo(), iv.hi()))
            .collect();
        if interval_margin_test(n, &ends, k) {
            return true;
        }
        // Exact: Hc − δI ≻ 0 with Hc, Δ rational from the interval endpoints.
        exact_margin_test(n, &ends, k)
    }

    /// Proves the box `bx`, whose f64 enclosure `xf` the caller keeps in step with it (each
    /// bound converted once, where it is made: at the root or at a split).
    fn rec(&mut self, bx: &mut QBox, xf: &mut Vec<Interval>, depth: usize) {
        if self.stop {
            return;
        }
        let x = xf.clone();
        let strict = self.c.q.strict;
        if let Some((tape, level)) = &self.c.outside {
            tape.eval_interval_into(&x, &mut self.work, &mut self.out);
            // A relative margin of 2⁻⁴⁰ over c, so that a checker with other roundings
            // agrees on the strict test.
            if self.out[0].lo() > level * (1.0 + OUTSIDE_MARGIN) {
                self.leaf(Method::Outside);
                return;
            }
        }
        let (g, g_defined) = self.natural_defined(&x);
        if accept(g.lo(), g.hi(), strict, self.opts.slack) {
            self.leaf(Method::Natural);
            return;
        }
        let contains_origin = bx
            .iter()
            .all(|[lo, hi]| !lo.is_positive() && !hi.is_negative());
        if self.c.q.taylor2 && contains_origin {
            if self.taylor2(&x, false, g_defined) {
                self.leaf(Method::Taylor2);
                return;
            }
            if self.c.hess_basis.is_some() && self.taylor2(&x, true, g_defined) {
                self.leaf(Method::TaylorBasis);
                return;
            }
        }
        if let Some(c) = self.centered(bx, &x) {
            if accept(c.lo(), c.hi(), strict, self.opts.slack) {
                self.leaf(Method::Centered);
                return;
            }
        }
        if self.c.q.taylor2 && !contains_origin {
            let hull: Vec<Interval> = x
                .iter()
                .map(|i| Interval::new(i.lo().min(0.0), i.hi().max(0.0)))
                .collect();
            let hull_defined = self.natural_defined(&hull).1;
            if self.taylor2(&hull, false, hull_defined) {
                self.leaf(Method::HullTaylor2);
                return;
            }
            if self.c.hess_basis.is_some() && self.taylor2(&hull, true, hull_defined) {
                self.leaf(Method::HullTaylorBasis);
                return;
            }
        }
        // Refutation: G at the midpoint.
        let m: Vec<f64> = x.iter().map(|i| i.mid()).collect();
        let mi: Vec<Interval> = m.iter().map(|&v| Interval::point(v)).collect();
        let gm = self.natural(&mi);
        let needed_at_m = match &self.c.outside {
            // A midpoint outside the set the condition is needed on refutes nothing.
            Some((tape, level)) => {
                tape.eval_interval_into(&mi, &mut self.work, &mut self.out);
                self.out[0].lo() <= *level
            }
            None => true,
        };
        if needed_at_m && (gm.hi() < 0.0 || (strict && gm.hi() <= 0.0)) {
            self.refuted = Some((m, gm));
            self.stop = true;
            return;
        }
        // Choose the split coordinate: widest scaled side.
        let mut best = None;
        let mut bw = 0.0;
        for j in 0..self.c.n {
            let w = (x[j].hi() - x[j].lo()) / self.c.root_width[j].max(1e-300);
            if bx[j][0] < bx[j][1] && w > bw {
                bw = w;
                best = Some(j);
            }
        }
        let check = self.leaves.is_multiple_of(256);
        let cancelled = check
            && self
                .opts
                .cancel
                .as_ref()
                .is_some_and(|c| c.load(std::sync::atomic::Ordering::Relaxed));
        let late = cancelled
            || check
                && self
                    .opts
                    .deadline
                    .is_some_and(|d| std::time::Instant::now() > d);
        if cancelled {
            self.cancelled = true;
        }
        if late {
            self.timed_out = true;
            self.stop = true;
        }
        let too_deep = late
            || self.timed_out
            || depth >= self.opts.max_depth
            || self.leaves >= self.opts.max_leaves;
        let Some(j) = best.filter(|_| !too_deep) else {
            self.unproved
                .push((x.iter().map(|i| [i.lo(), i.hi()]).collect(), g));
            self.leaves += 1;
            self.tree.entries.push(Entry::Leaf(Method::Natural));
            if self.opts.fail_fast || self.unproved.len() > 1000 {
                self.stop = true;
            }
            return;
        };
        let two = BigRational::from_integer(BigInt::from(2));
        let at = split_point(&bx[j][0], &bx[j][1], &two);
        self.tree.entries.push(Entry::Split {
            var: j,
            at: at.clone(),
        });
        let (saved, fsaved, fat) = (bx[j].clone(), xf[j], Interval::from_rational(&at));
        bx[j] = [saved[0].clone(), at.clone()];
        xf[j] = Interval::new(fsaved.lo(), fat.hi());
        self.rec(bx, xf, depth + 1);
        bx[j] = [at, saved[1].clone()];
        xf[j] = Interval::new(fat.lo(), fsaved.hi());
        self.rec(bx, xf, depth + 1);
        bx[j] = saved;
        xf[j] = fsaved;
    }

    fn leaf(&mut self, m: Method) {
        self.leaves += 1;
        self.tree.entries.push(Entry::Leaf(m));
    }
}

/// A split point strictly inside (lo, hi): the midpoint, rounded to a short dyadic when
/// that stays comfortably inside (keeps the certificate numbers short).
pub fn split_point(lo: &BigRational, hi: &BigRational, two: &BigRational) -> BigRational {
    let fast =
        exact_midpoint(lo, hi).and_then(|m| split_point_f64(dyadic_f64(lo)?, dyadic_f64(hi)?, m));
    if let Some(r) = fast.and_then(BigRational::from_float) {
        return r;
    }
    split_point_exact(lo, hi, two)
}

/// [`split_point`] in f64 for float bounds a < b with the exact midpoint m, when every step is
/// exact there: the width b − a (TwoSum error 0, so it is the rational width's f64 value and
/// gives the same k), m·2^k and its rounding (half away from zero, as `BigRational::round`),
/// and the quotient by 2^k. `None` where any step would round; the caller then takes the
/// rational path, which gives the same point whenever this one does.
fn split_point_f64(a: f64, b: f64, m: f64) -> Option<f64> {
    let w = b - a;
    let bb = w - b;
    let err = (b - (w - bb)) + (-a - bb);
    if err != 0.0 || w <= 0.0 || !w.is_finite() {
        return None;
    }
    let k = (-(w / 16.0).log2()).ceil().max(0.0) as u32 + 1;
    if k >= 1000 {
        return None;
    }
    let scale = f64::from_bits((1023 + u64::from(k)) << 52);
    let x = m * scale;
    let n = x.round();
    let r = n / scale;
    if !x.is_finite() || x / scale != m || r * scale != n {
        return None;
    }
    Some(if r > a && r < b { r } else { m })
}

/// [`split_point`] in rationals.
fn split_point_exact(lo: &BigRational, hi: &BigRational, two: &BigRational) -> BigRational {
    let mid = (lo + hi) / two;
    let w = (hi - lo).to_f64().unwrap_or(0.0);
    if w > 0.0 {
        // Round to a multiple of 2^-k with 2^-k ≤ w/16.
        let k = (-(w / 16.0).log2()).ceil().max(0.0) as u32 + 1;
        if k < 1000 {
            let scale = BigRational::from_integer(BigInt::from(1) << k);
            let r = (&mid * &scale).round() / &scale;
            if &r > lo && &r < hi {
                return r;
            }
        }
    }
    mid
}

fn cholesky_ok(a: &mut [Vec<f64>]) -> bool {
    let n = a.len();
    for j in 0..n {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k];
        }
        if d.is_nan() || d <= 0.0 {
            return false;
        }
        let d = d.sqrt();
        a[j][j] = d;
        for i in j + 1..n {
            let mut s = a[i][j];
            for k in 0..j {
                s -= a[i][k] * a[j][k];
            }
            a[i][j] = s / d;
        }
    }
    true
}

/// The reason of an `Inconclusive` verdict whose search was ended by
/// [`ProverOptions::cancel`].
pub const CANCELLED: &str = "cancelled";

/// Prove one query.
pub fn prove(q: &Query, opts: &ProverOptions) -> Verdict {
    match Compiled::new_until(q, opts.deadline) {
        Some(c) => prove_compiled(&c, opts),
        // The deadline passed while compiling: the root box is not proved, and G was not
        // evaluated on it.
        None => Verdict::Inconclusive {
            unproved: vec![(
                q.bx.iter().map(to_iv).map(|i| [i.lo(), i.hi()]).collect(),
                Interval::ENTIRE,
            )],
            reason: "time limit reached".to_string(),
        },
    }
}

/// Prove one compiled query.
pub fn prove_compiled(c: &Compiled, opts: &ProverOptions) -> Verdict {
    let mut s = Search {
        c,
        opts,
        tree: Tree::default(),
        leaves: 0,
        unproved: Vec::new(),
        refuted: None,
        stop: false,
        timed_out: false,
        cancelled: false,
        work: Vec::new(),
        out: Vec::new(),
    };
    let mut bx = c.q.bx.clone();
    let mut xf: Vec<Interval> = bx.iter().map(to_iv).collect();
    s.rec(&mut bx, &mut xf, 0);
    if let Some((point, value)) = s.refuted {
        return Verdict::Refuted { point, value };
    }
    if !s.unproved.is_empty() {
        let reason = if s.cancelled {
            CANCELLED.to_string()
        } else if s.timed_out {
            "time limit reached".to_string()
        } else if s.leaves >= opts.max_leaves {
            format!("leaf limit {} reached", opts.max_leaves)
        } else {
            format!("depth limit {} reached", opts.max_depth)
        };
        return Verdict::Inconclusive {
            unproved: s.unproved,
            reason,
        };
    }
    Verdict::Certified(s.tree)
}

/// Prove independent queries in parallel; the results are in input order and do not depend
/// on the number of threads.
pub fn prove_all(qs: &[Query], opts: &ProverOptions) -> Vec<Verdict> {
    qs.par_iter().map(|q| prove(q, opts)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn dy(n: i64, k: u32) -> BigRational {
        BigRational::new(BigInt::from(n), BigInt::from(2).pow(k))
    }

    proptest! {
        /// The f64 split point, where it is taken, is the rational one.
        #[test]
        fn split_point_fast_path_matches_the_rational_one(
            a in -(1i64 << 50)..(1i64 << 50), d in 1i64..(1i64 << 40), ka in 0u32..80, kd in 0u32..80,
        ) {
            let two = BigRational::from_integer(BigInt::from(2));
            let lo = dy(a, ka);
            let hi = &lo + dy(d, kd);
            prop_assert_eq!(split_point(&lo, &hi, &two), split_point_exact(&lo, &hi, &two));
        }
    }

    /// The fast path is the one taken on a tree's usual bounds.
    #[test]
    fn split_point_fast_path_is_taken() {
        assert_eq!(split_point_f64(-3.0, 3.0, 0.0), Some(0.0));
        assert_eq!(split_point_f64(0.0, 0.75, 0.375), Some(0.375));
        // A width that is not a float (2^60 + 1 − 1/4 is not): the rational path.
        assert_eq!(split_point_f64(-0.25, 1152921504606846976.0, 5.0e17), None);
    }

    /// Upper-triangle enclosures (row by row) of a random symmetric n × n matrix near
    /// `scale`·I plus coupling `off`, each entry widened by `w` (relative).
    fn ends_of(n: usize, seed: &[f64], off: f64, w: f64) -> Vec<(f64, f64)> {
        let mut out = Vec::new();
        let mut t = 0;
        for j in 0..n {
            for k in j..n {
                let v = if j == k {
                    1.0 + seed[t].abs()
                } else {
                    off * seed[t]
                };
                let r = w * (v.abs() + 1e-3) * seed[t + 1].abs();
                out.push((v - r, v + r));
                t += 2;
            }
        }
        out
    }

    proptest! {
        /// The interval pre-test never says "positive definite" where the exact test does
        /// not (so taylor2's verdicts, and the certificates, are those of the exact test),
        /// across well and badly conditioned matrices near the decision's edge.
        #[test]
        fn interval_margin_test_implies_the_exact_one(
            n in 1usize..5,
            seed in proptest::collection::vec(-1.0f64..1.0, 20),
            off in 0.0f64..1.5,
            w in 0.0f64..0.3,
            k in 0u32..30,
        ) {
            let ends = ends_of(n, &seed, off, w);
            if interval_margin_test(n, &ends, k) {
                prop_assert!(exact_margin_test(n, &ends, k), "{ends:?}");
            }
        }

        /// The float midpoint, where it is taken, is the exact rational midpoint; and it is
        /// taken for every pair of short dyadics of one scale (split points of one tree).
        #[test]
        fn exact_midpoint_is_the_rational_midpoint(
            a in -(1i64 << 54)..(1i64 << 54), b in -(1i64 << 54)..(1i64 << 54),
            ka in 0u32..1080, kb in 0u32..1080,
        ) {
            let (lo, hi) = (dy(a, ka), dy(b, kb));
            let exact = (&lo + &hi) / BigRational::from_integer(BigInt::from(2));
            if let Some(m) = exact_midpoint(&lo, &hi) {
                prop_assert_eq!(BigRational::from_float(m), Some(exact));
            }
            let (c, d) = (a >> 12, b >> 12);
            prop_assert!(exact_midpoint(&dy(c, 40), &dy(d, 40)).is_some());
        }
    }

    /// The pre-test decides the clear cases (it is not vacuous) and rejects an indefinite one.
    #[test]
    fn interval_margin_test_decides_clear_cases() {
        let diag = vec![(2.0, 2.0), (0.1, 0.1), (3.0, 3.0)];
        assert!(interval_margin_test(2, &diag, 20) && exact_margin_test(2, &diag, 20));
        let wide = vec![(2.0, 2.0), (-2.5, 2.5), (3.0, 3.0)];
        assert!(!interval_margin_test(2, &wide, 20) && !exact_margin_test(2, &wide, 20));
        let indefinite = vec![(1.0, 1.0), (2.0, 2.0), (1.0, 1.0)];
        assert!(
            !interval_margin_test(2, &indefinite, 20) && !exact_margin_test(2, &indefinite, 20)
        );
        let mut decided = 0;
        for t in 0..200 {
            let seed: Vec<f64> = (0..20)
                .map(|i| (((t * 37 + i * 11) % 97) as f64 / 48.5) - 1.0)
                .collect();
            let ends = ends_of(4, &seed, 0.3, 0.01);
            if interval_margin_test(4, &ends, 20) {
                assert!(exact_margin_test(4, &ends, 20));
                decided += 1;
            }
        }
        assert!(decided > 100, "{decided} of 200 decided");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        /// The basis Hessian of `TB`/`HB` leaves (`basis_hessian`, Bᵀ∇²G(z)B by the chain
        /// rule inside the expressions) encloses, over a box, the Hessian of w ↦ G(z + Bw) at
        /// w = 0 for every z of the box, as measured by an independent oracle: central second
        /// differences of G in f64 along the columns of B, at random points of the box.
        #[test]
        fn the_basis_hessian_encloses_second_differences_over_the_box(
            b in proptest::collection::vec(-8i64..=8, 9),
            centre in proptest::collection::vec(-8i64..=8, 3),
            pts in proptest::collection::vec(0.0f64..1.0, 3 * 12),
        ) {
            // G = tanh(x + 2y)·z² + sin(x·y) + x²·y − cos(z)·x (no structure the rule could
            // exploit; Hessian entries of order 1 on the box).
            let mut p = crate::model::expr::Pool::new();
            let (x, y, z) = (p.var(0), p.var(1), p.var(2));
            let two = p.int(2);
            let y2 = p.mul(two, y);
            let a = p.add(x, y2);
            let t = p.tanh(a);
            let z2 = p.powi(z, 2);
            let t1 = p.mul(t, z2);
            let xy = p.mul(x, y);
            let t2 = p.sin(xy);
            let x2 = p.powi(x, 2);
            let t3 = p.mul(x2, y);
            let cz = p.cos(z);
            let czx = p.mul(cz, x);
            let s12 = p.add(t1, t2);
            let s123 = p.add(s12, t3);
            let g = p.sub(s123, czx);
            // B = I + b/16 (the enclosure property does not need B invertible; the
            // certificate's basis is checked for that separately).
            let bq: crate::sound::storage::QMat = (0..3)
                .map(|r| {
                    (0..3)
                        .map(|c| {
                            BigRational::from_integer(BigInt::from(i64::from(r == c)))
                                + BigRational::new(BigInt::from(b[3 * r + c]), BigInt::from(16))
                        })
                        .collect()
                })
                .collect();
            // The box: centre/16 ± 1/16.
            let bxq: QBox = centre
                .iter()
                .map(|&m| [dy(2 * m - 2, 5), dy(2 * m + 2, 5)])
                .collect();
            let q = Query {
                label: "basis hessian".into(),
                pool: p.clone(),
                g,
                bx: bxq.clone(),
                strict: false,
                taylor2: true,
                names: vec!["x".into(), "y".into(), "z".into()],
                outside: None,
                basis: Some(bq.clone()),
            };
            let tape = basis_hessian(&q, &bq);
            let mut zw: Vec<Interval> = bxq.iter().map(to_iv).collect();
            zw.resize(6, Interval::ZERO);
            let enc = tape.eval_interval(&zw);
            let bf: Vec<Vec<f64>> = bq.iter().map(|r| r.iter().map(|v| v.to_f64().unwrap()).collect()).collect();
            let gf = |v: &[f64]| p.eval_f64(g, v);
            let h = 1e-4;
            for k in 0..12 {
                let zp: Vec<f64> = (0..3)
                    .map(|j| {
                        let [lo, hi] = &bxq[j];
                        let (lo, hi) = (lo.to_f64().unwrap(), hi.to_f64().unwrap());
                        lo + pts[3 * k + j] * (hi - lo)
                    })
                    .collect();
                let at = |sa: f64, a: usize, sc: f64, c: usize| -> f64 {
                    let v: Vec<f64> = (0..3)
                        .map(|r| zp[r] + h * (sa * bf[r][a] + sc * bf[r][c]))
                        .collect();
                    gf(&v)
                };
                let mut idx = 0;
                for a in 0..3 {
                    for c in a..3 {
                        let fd = (at(1.0, a, 1.0, c) - at(1.0, a, -1.0, c) - at(-1.0, a, 1.0, c)
                            + at(-1.0, a, -1.0, c))
                            / (4.0 * h * h);
                        let e = enc[idx];
                        idx += 1;
                        let tol = 1e-5 * (1.0 + fd.abs());
                        prop_assert!(
                            e.lo() - tol <= fd && fd <= e.hi() + tol,
                            "entry ({}, {}) at {:?}: second difference {} outside [{}, {}]",
                            a, c, zp, fd, e.lo(), e.hi()
                        );
                    }
                }
            }
        }
    }
}
