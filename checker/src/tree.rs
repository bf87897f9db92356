//! Replay of a preorder proof tree over exact rational boxes, and the three leaf methods.
//!
//! One pass over the array with an explicit stack of pending boxes: each entry consumes
//! the box on top; a split `S j p` (lo_j < p < hi_j, exactly) replaces it by its two
//! halves, left on top. The array must consume exactly the root box: an entry with no
//! box left is trailing, boxes left at the end are missing subtrees. Since the halves of a
//! split partition its box, the leaves cover the root box exactly. Each split point is
//! converted to f64 once, outward, so every leaf also has an enclosing f64 box.

use crate::cert::{Method, QBox, Token};
use crate::ival::Iv;
use crate::linalg::ldlt_pivots;
use crate::num::{f64_to_q, q_down, q_up, Q};
use crate::problem::Problem;
use crate::query::Query;
use num_traits::{Signed, Zero};

/// The leaf callback: (preorder index, method, exact box, enclosing f64 box).
pub type LeafFn<'a> = dyn FnMut(usize, Method, &QBox, &[Iv]) -> Result<(), String> + 'a;

/// Replays `tokens` over `root`, calling `leaf(index, method, exact box, f64 box)` on
/// every leaf. Errors are `tree[i]: …`, `tree: …` or whatever `leaf` returns.
pub fn replay(root: &QBox, tokens: &[Token], leaf: &mut LeafFn) -> Result<(), String> {
    let froot: Vec<Iv> = root.iter().map(|(l, h)| Iv::new(q_down(l), q_up(h))).collect();
    let mut stack: Vec<(QBox, Vec<Iv>)> = vec![(root.clone(), froot)];
    for (i, tok) in tokens.iter().enumerate() {
        let Some((mut qb, mut fb)) = stack.pop() else {
            return Err(format!("tree[{i}]: entry after the end of the complete tree"));
        };
        match tok {
            Token::Split(j, p) => {
                let Some((lo, hi)) = qb.get(*j) else {
                    return Err(format!("tree[{i}]: split variable {j} out of range (the box has {} variables)", qb.len()));
                };
                if !(lo < p && p < hi) {
                    return Err(format!("tree[{i}]: split point {p} is not strictly inside [{lo}, {hi}] of variable {j}"));
                }
                let (pd, pu) = (q_down(p), q_up(p));
                let mut right = (qb.clone(), fb.clone());
                right.0[*j].0 = p.clone();
                right.1[*j] = Iv::new(pd, right.1[*j].hi);
                qb[*j].1 = p.clone();
                fb[*j] = Iv::new(fb[*j].lo, pu);
                stack.push(right);
                stack.push((qb, fb));
            }
            Token::Leaf(m) => leaf(i, *m, &qb, &fb)?,
        }
    }
    if !stack.is_empty() {
        return Err(format!("tree: incomplete, {} subtree(s) missing after the last entry (a gap in the cover)", stack.len()));
    }
    Ok(())
}

/// Which leaf rules apply to a query.
#[derive(Clone, Copy, Debug)]
pub struct Rules {
    /// The query is strict (> 0), as (C3).
    pub strict: bool,
    /// `T` leaves are allowed (only (C2)).
    pub taylor: bool,
}

fn verdict(i: usize, what: &str, lo: f64, strict: bool) -> Result<(), String> {
    if (strict && lo > 0.0) || (!strict && lo >= 0.0) {
        return Ok(());
    }
    if lo.is_nan() {
        return Err(format!("leaf {i}: {what}: G is undefined on the leaf (no enclosure)"));
    }
    let op = if strict { "is not > 0" } else { "< 0" };
    Err(format!("leaf {i}: {what} lower bound {lo:.3e} {op}"))
}

/// Proves one leaf with its method: `N` G(L) ≥ 0; `C` G(m) + ∇G(L)·(L − m) ≥ 0 (m a
/// point of L; by the mean value theorem along segments in the convex L); `T` (only if
/// `taylor`, only on leaves containing the origin, where G(0) = 0, ∇G(0) = 0) Hc − δI ≻ 0
/// for the Hessian enclosure H = Hc ± Δ, δ = max_j Σ_k Δ_jk; `H` the same with H enclosed
/// over hull(L ∪ {0}) on any c2 leaf. Strict: lower bound > 0.
pub fn prove_leaf(q: &Query, p: &Problem, i: usize, m: Method, qb: &QBox, fb: &[Iv], rules: Rules) -> Result<(), String> {
    let Rules { strict, taylor } = rules;
    match m {
        Method::Natural => verdict(i, "natural", q.eval(p, fb, 0).v.lo, strict),
        Method::Centered => {
            let mid: Vec<Iv> = fb.iter().map(|b| Iv::point(b.mid())).collect();
            let gm = q.eval(p, &mid, 0).v;
            let gr = q.eval(p, fb, 1);
            let acc = fb.iter().zip(&mid).enumerate().fold(gm, |s, (j, (b, c))| s + gr.grad(j) * (*b - *c));
            verdict(i, "centered", acc.lo, strict)
        }
        Method::Taylor2 | Method::HullTaylor2 => {
            if !taylor {
                let name = if m == Method::Taylor2 { "taylor2 (T)" } else { "hull-taylor2 (H)" };
                return Err(format!("leaf {i}: {name} is allowed only in c2 trees"));
            }
            if m == Method::Taylor2 && !qb.iter().all(|(l, h)| !l.is_positive() && !h.is_negative()) {
                return Err(format!("leaf {i}: taylor2 leaf does not contain the origin"));
            }
            // H: the segment from 0 to any z in L lies in the box hull(L, 0), so enclose the Hessian there.
            let hull: Vec<Iv> = fb.iter().map(|b| Iv::new(b.lo.min(0.0), b.hi.max(0.0))).collect();
            let h = q.eval(p, &hull, 2);
            let n = fb.len();
            let two = Q::from_integer(2.into());
            let mut hc = vec![vec![Q::zero(); n]; n];
            let mut delta = Q::zero();
            let mut rows = vec![Q::zero(); n];
            for j in 0..n {
                for k in 0..=j {
                    let e = h.hess(j, k);
                    let (Some(lo), Some(hi)) = (f64_to_q(e.lo), f64_to_q(e.hi)) else {
                        return Err(format!("leaf {i}: taylor2: Hessian entry ({j}, {k}) has no finite enclosure"));
                    };
                    let c = (&lo + &hi) / &two;
                    let d = (hi - lo) / &two;
                    hc[j][k] = c.clone();
                    hc[k][j] = c;
                    rows[j] += &d;
                    if k != j {
                        rows[k] += d;
                    }
                }
            }
            for r in rows {
                if r > delta {
                    delta = r;
                }
            }
            for (j, row) in hc.iter_mut().enumerate() {
                row[j] -= &delta;
            }
            let order: Vec<usize> = (0..n).collect();
            match ldlt_pivots(&hc, &order).iter().enumerate().find(|(_, d)| !d.is_positive()) {
                Some((k, d)) => Err(format!(
                    "leaf {i}: taylor2: Hc - delta*I is not positive definite (pivot {k} = {:.3e} <= 0, delta = {:.3e})",
                    crate::num::q_down(d),
                    q_down(&delta)
                )),
                None => Ok(()),
            }
        }
    }
}
