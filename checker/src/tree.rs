//! Replay of a preorder proof tree over exact rational boxes, and the leaf methods.
//!
//! One pass over the array keeps one current box, whose bounds borrow the root box and the
//! split points (nothing is cloned), and a stack with one frame per open split: the variable,
//! the split point and the bound the split replaced (and its f64). `S j p` (lo_j < p < hi_j,
//! exactly) narrows the box to its left half and pushes a frame; when a subtree ends, the
//! innermost frame whose left half is done turns the box into its right half, and frames
//! whose right half is done restore their bound and pop. So memory is O(depth) words beyond
//! the certificate itself, and each entry costs O(1) amortised plus the f64 conversion of p.
//! The array must be exactly one complete tree: an entry after the root's subtree ended is
//! trailing, open subtrees at the end are missing. Since the halves of a split partition
//! its box, the leaves cover the root box exactly. Each split point is converted to f64 once,
//! outward, so every leaf also has an enclosing f64 box.

use crate::cert::{Method, QBox, Token};
use crate::fail_if;
use crate::ival::Iv;
use crate::linalg::{ldlt, sparse};
use crate::num::{f64_to_q, q_down, q_up, qcmp, Q};
use crate::problem::Problem;
use crate::query::{Outside, Query};
use num_traits::{Signed, Zero};

/// The leaf callback: (preorder index, method, exact box, enclosing f64 box).
pub type LeafFn<'a> = dyn FnMut(usize, Method, &[(&Q, &Q)], &[Iv]) -> Result<(), String> + 'a;

/// An open split: variable, split point (and its f64 bounds), the bound it replaced (the
/// upper one while the left half is replayed, then the lower one), and which half is current.
struct Frame<'a> {
    j: usize,
    p: &'a Q,
    pd: f64,
    old: &'a Q,
    fold: f64,
    right: bool,
}

/// Replays `tokens` over `root`, calling `leaf(index, method, exact box, f64 box)` on
/// every leaf; returns the largest number of open splits (the tree's depth, the frames
/// held at once). Errors are `tree[i]: …`, `tree: …` or whatever `leaf` returns.
pub fn replay(root: &QBox, tokens: &[Token], leaf: &mut LeafFn) -> Result<usize, String> {
    let mut qb: Vec<(&Q, &Q)> = root.iter().map(|(l, h)| (l, h)).collect();
    let mut fb: Vec<Iv> = root.iter().map(|(l, h)| Iv::new(q_down(l), q_up(h))).collect();
    let mut stack: Vec<Frame> = Vec::new();
    let (mut done, mut peak) = (false, 0);
    for (i, tok) in tokens.iter().enumerate() {
        fail_if(done, || format!("tree[{i}]: entry after the end of the complete tree"))?;
        match tok {
            Token::Split(j, p) => {
                let Some(&(lo, hi)) = qb.get(*j) else {
                    return Err(format!("tree[{i}]: split variable {j} out of range (the box has {} variables)", qb.len()));
                };
                if !(qcmp(lo, p).is_lt() && qcmp(p, hi).is_lt()) {
                    return Err(format!("tree[{i}]: split point {p} is not strictly inside [{lo}, {hi}] of variable {j}"));
                }
                stack.push(Frame { j: *j, p, pd: q_down(p), old: hi, fold: fb[*j].hi, right: false });
                peak = peak.max(stack.len());
                qb[*j].1 = p;
                fb[*j] = Iv::new(fb[*j].lo, q_up(p));
            }
            Token::Leaf(m) => {
                leaf(i, *m, &qb, &fb)?;
                loop {
                    let Some(f) = stack.last_mut() else {
                        done = true;
                        break;
                    };
                    let j = f.j;
                    if f.right {
                        (qb[j].0, fb[j].lo) = (f.old, f.fold);
                        stack.pop();
                        continue;
                    }
                    // The left half is done: restore hi_j, keep lo_j, and replay [p, hi_j].
                    (qb[j].1, fb[j].hi) = (f.old, f.fold);
                    (f.old, f.fold, f.right) = (qb[j].0, fb[j].lo, true);
                    (qb[j].0, fb[j].lo) = (f.p, f.pd);
                    break;
                }
            }
        }
    }
    if !done {
        let missing = 1 + stack.iter().filter(|f| !f.right).count();
        return Err(format!("tree: incomplete, {missing} subtree(s) missing after the last entry (a gap in the cover)"));
    }
    Ok(peak)
}

/// Which leaf rules apply to a query.
#[derive(Clone, Copy)]
pub struct Rules<'a> {
    /// The query is strict (> 0), as (C3).
    pub strict: bool,
    /// `T` and `H` leaves are allowed (only (C2)).
    pub taylor: bool,
    /// The rows of the piece's basis B, enclosed in f64 intervals: `TB` and `HB` are allowed.
    pub basis: Option<&'a [Vec<Iv>]>,
    /// K and c for `O` leaves (everywhere but (C3)).
    pub outside: Option<&'a Outside<'a>>,
}

fn verdict(i: usize, what: &str, lo: f64, strict: bool) -> Result<(), String> {
    if (strict && lo > 0.0) || (!strict && lo >= 0.0) {
        return Ok(());
    }
    fail_if(lo.is_nan(), || format!("leaf {i}: {what}: G is undefined on the leaf (no enclosure)"))?;
    let op = if strict { "is not > 0" } else { "< 0" };
    Err(format!("leaf {i}: {what} lower bound {lo:.3e} {op}"))
}

/// Proves one leaf with its method: `N` G(L) ≥ 0; `C` G(m) + ∇G(L)·(L − m) ≥ 0 (m a
/// point of L; by the mean value theorem along segments in the convex L); `T` (only if
/// `taylor`, only on leaves containing the origin, where G(0) = 0, ∇G(0) = 0) Hc − δI ≻ 0
/// for the Hessian enclosure H = Hc ± Δ, δ = max_j Σ_k Δ_jk; `H` the same with H enclosed
/// over hull(L ∪ {0}) on any c2 leaf. Strict: lower bound > 0. G must be defined on the
/// whole leaf (for `T`/`H` on the hull): an undefined value (NaN) proves nothing, even where
/// the method would not need it (the centered form's G(L), the Taylor forms' G and ∇G).
///
/// `TB`/`HB` (only with `basis`): as `T`/`H` for G̃(w) = G(Bw), whose Hessian Bᵀ∇²G(z)B is
/// enclosed by the AD seeded with the rows of B ([`Ad::seeded`](crate::ad::Ad::seeded)) over
/// the same z-box (L, or hull(L ∪ {0})). Sound (certificates/README.md): for z in L,
/// w = B⁻¹z exists (BᵀB ≻ 0 was checked), G̃(0) = G(0) = 0, ∇G̃(0) = Bᵀ∇G(0) = 0, and
/// G(z) = G̃(w) = ∫₀¹ (1 − t) wᵀ∇²G̃(tw) w dt with ∇²G̃(tw) = Bᵀ∇²G(tz)B; tz lies in L (`TB`:
/// L convex, 0 ∈ L) or in hull(L ∪ {0}) (`HB`), so that matrix lies in the enclosure H̃, every
/// symmetric matrix of which is ≻ 0 when H̃c − δ̃I ≻ 0 (Gershgorin on the radius Δ̃): G(z) ≥ 0.
/// The f64 rows enclose B's rational entries, so the AD's enclosure contains the exact
/// Bᵀ∇²G B (every rule is inclusion-monotone).
///
/// `O` (only with `outside`): the natural extension of S = Σ_{k∈K} V_k(x_k) over L has lower
/// bound > c (c rounded up). Sound: on Ω_c, Σ_i V_i ≤ c and every V_i ≥ 0 ((C1), checked for
/// every node before any tree), so S ≤ c at every point of the projection of Ω_c on the
/// query's variables; such a leaf holds none of them, and the theorem (docs/design.md §3)
/// uses (C2), (C4) and (C6) only at points of Ω_c.
pub fn prove_leaf(q: &Query, p: &Problem, i: usize, m: Method, qb: &[(&Q, &Q)], fb: &[Iv], rules: Rules) -> Result<(), String> {
    let Rules { strict, taylor, basis, outside } = rules;
    match m {
        Method::Natural => verdict(i, "natural", q.eval(p, fb, 0).v.lo, strict),
        Method::Centered => {
            let mid: Vec<Iv> = fb.iter().map(|b| Iv::point(b.mid())).collect();
            let gm = q.eval(p, &mid, 0).v;
            let gr = q.eval(p, fb, 1);
            let acc = fb.iter().zip(&mid).enumerate().fold(gm, |s, (j, (b, c))| s + gr.grad(j) * (*b - *c));
            verdict(i, "centered", if gr.v.is_nan() { f64::NAN } else { acc.lo }, strict)
        }
        Method::Outside => {
            let Some(o) = outside else {
                return Err(format!("leaf {i}: outside (O) is not allowed in c3 trees"));
            };
            if o.parts.is_empty() {
                return Err(format!("leaf {i}: outside (O): no node has all its states among the query's variables (K is empty)"));
            }
            let s = o.eval(fb).lo;
            match s > o.c {
                true => Ok(()),
                false if s.is_nan() => Err(format!("leaf {i}: outside: {} is undefined on the leaf", o.what)),
                false => Err(format!("leaf {i}: outside: {} has lower bound {s:.3e}, not > c = {:.3e}", o.what, o.c)),
            }
        }
        Method::Taylor2 | Method::HullTaylor2 | Method::TaylorBasis | Method::HullTaylorBasis => {
            let (name, tag, at_origin, seed) = match m {
                Method::Taylor2 => ("taylor2 (T)", "taylor2", true, None),
                Method::HullTaylor2 => ("hull-taylor2 (H)", "taylor2", false, None),
                Method::TaylorBasis => ("taylor2 in a basis (TB)", "taylor2 in the basis", true, Some(basis)),
                _ => ("hull-taylor2 in a basis (HB)", "taylor2 in the basis", false, Some(basis)),
            };
            fail_if(!taylor, || format!("leaf {i}: {name} is allowed only in c2 trees"))?;
            fail_if(seed == Some(None), || format!("leaf {i}: {name} needs the piece's basis, and the piece has none"))?;
            if at_origin && !qb.iter().all(|(l, h)| !l.is_positive() && !h.is_negative()) {
                return Err(format!("leaf {i}: {tag} leaf does not contain the origin"));
            }
            // H: the segment from 0 to any z in L lies in the box hull(L, 0), so enclose the Hessian there.
            let hull: Vec<Iv> = fb.iter().map(|b| Iv::new(b.lo.min(0.0), b.hi.max(0.0))).collect();
            let h = q.eval_in(p, &hull, 2, seed.flatten());
            if h.v.is_nan() || h.g.iter().any(|g| g.is_nan()) {
                return Err(format!("leaf {i}: {tag}: G is undefined on the leaf (no enclosure)"));
            }
            let n = fb.len();
            let two = Q::from_integer(2.into());
            let mut hc = vec![vec![Q::zero(); n]; n];
            let mut delta = Q::zero();
            let mut rows = vec![Q::zero(); n];
            for j in 0..n {
                for k in 0..=j {
                    let e = h.hess(j, k);
                    let (Some(lo), Some(hi)) = (f64_to_q(e.lo), f64_to_q(e.hi)) else {
                        return Err(format!("leaf {i}: {tag}: Hessian entry ({j}, {k}) has no finite enclosure"));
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
                if qcmp(&r, &delta).is_gt() {
                    delta = r;
                }
            }
            for (j, row) in hc.iter_mut().enumerate() {
                row[j] -= &delta;
            }
            let order: Vec<usize> = (0..n).collect();
            ldlt(&sparse(&hc), &order, &mut |k, d| match d.is_positive() {
                true => Ok(()),
                false => Err(format!("is not positive definite (pivot {k} = {:.3e} <= 0, delta = {:.3e})", q_down(d), q_down(&delta))),
            })
            .map_err(|e| format!("leaf {i}: {tag}: Hc - delta*I {e}"))
        }
    }
}
