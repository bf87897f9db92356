//! The expression engine: a hash-consed expression DAG with simplification, symbolic
//! derivatives (gradients and Hessians), compiled tapes for fast evaluation over `f64` and
//! [`crate::sound::interval::Interval`], and exact rational evaluation at the origin.
//!
//! Every expression the tool reasons about (node dynamics, coupling terms, storage
//! functions, the dissipation inequalities) lives in a [`Pool`]. Nodes are created
//! children-first, so a node's id is larger than its children's ids and the id order is a
//! topological order; structurally equal nodes are shared.
//!
//! The deviation construct of the problem format, φ(w) = F(w* + w) − F(w*), is the node
//! [`Op::Dev`]: it evaluates as a difference, differentiates as its first operand, and is
//! *exactly zero at the origin by construction* — exact evaluation at the origin never looks
//! inside it (see [`Pool::exact_at_origin`]).

use std::collections::HashMap;
use std::hash::{Hash, Hasher};

use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::{One, Signed, ToPrimitive, Zero};

use crate::sound::interval::Interval;

/// Index of a node in a [`Pool`].
pub type Id = u32;

/// One node of the expression DAG.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Op {
    /// An exact rational constant.
    Const(BigRational),
    /// The constant π.
    Pi,
    /// Variable number `k` of the pool's variable space.
    Var(u32),
    /// a + b.
    Add(Id, Id),
    /// a − b.
    Sub(Id, Id),
    /// a · b.
    Mul(Id, Id),
    /// a / b.
    Div(Id, Id),
    /// −a.
    Neg(Id),
    /// a^n, n an integer.
    Powi(Id, i32),
    /// sin a.
    Sin(Id),
    /// cos a.
    Cos(Id),
    /// tanh a.
    Tanh(Id),
    /// exp a.
    Exp(Id),
    /// √a.
    Sqrt(Id),
    /// Deviation F(w* + w) − F(w*): `shifted` − `base`, where `base` is `shifted` with every
    /// deviation variable set to 0. Exactly 0 at the origin.
    Dev(Id, Id),
}

/// A constant hashes by its numerator and denominator. num-rational's own `Hash` expands the
/// ratio as a continued fraction, one big division per step, so that it agrees with `Eq` on
/// unreduced ratios too; in the pool's interning that was ~16 % of a 1000-node certify run.
/// Every rational this crate makes is reduced: num-rational's constructors and arithmetic
/// reduce, and nothing here calls `Ratio::new_raw`. So equal constants have equal parts, and
/// the hash agrees with `Eq`. A ratio that was not reduced would only lose its sharing with an
/// equal constant; its node would still carry its value.
impl Hash for Op {
    fn hash<H: Hasher>(&self, h: &mut H) {
        std::mem::discriminant(self).hash(h);
        match self {
            Op::Const(q) => {
                q.numer().hash(h);
                q.denom().hash(h);
            }
            Op::Pi => {}
            Op::Var(k) => k.hash(h),
            Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Div(a, b) | Op::Dev(a, b) => {
                a.hash(h);
                b.hash(h);
            }
            Op::Powi(a, n) => {
                a.hash(h);
                n.hash(h);
            }
            Op::Neg(a) | Op::Sin(a) | Op::Cos(a) | Op::Tanh(a) | Op::Exp(a) | Op::Sqrt(a) => {
                a.hash(h)
            }
        }
    }
}

/// Bit mask of the variables (below 128) a node depends on; bit 127 also stands for "some
/// variable ≥ 127", which makes the mask conservative for large variable spaces.
type Mask = u128;

fn var_bit(k: u32) -> Mask {
    1u128 << k.min(127)
}

/// A hash-consed expression DAG.
#[derive(Clone, Debug, Default)]
pub struct Pool {
    ops: Vec<Op>,
    masks: Vec<Mask>,
    /// Whether a node may be undefined somewhere (it contains a division, a square root or
    /// a negative power whose argument is not a constant that makes it defined).
    partial: Vec<bool>,
    index: HashMap<Op, Id>,
    deriv_memo: HashMap<(Id, u32), Id>,
    /// The size in bits of the first folded constant that would have exceeded
    /// [`MAX_RATIONAL_BITS`] (it was left unfolded; readers of problem files report it).
    overflow: Option<u64>,
}

/// The largest exact rational a pool folds, in bits of numerator plus denominator (the
/// problem format's limit, docs/problem-format.md "Limits").
pub const MAX_RATIONAL_BITS: u64 = 16_384;

/// Bits of numerator plus denominator.
fn rational_bits(q: &BigRational) -> u64 {
    q.numer().bits() + q.denom().bits()
}

impl Pool {
    /// The size in bits of the first constant that was not folded because it would have
    /// exceeded [`MAX_RATIONAL_BITS`], if any.
    pub fn overflow(&self) -> Option<u64> {
        self.overflow
    }

    /// Whether folding `x` op `y` stays within the size limit (a bound: the result of +, −,
    /// ×, ÷ has at most bits(x) + bits(y) + 1 bits); records the overflow otherwise.
    fn foldable(&mut self, a: Id, b: Id) -> bool {
        let (Some(x), Some(y)) = (self.as_const(a), self.as_const(b)) else {
            return false;
        };
        let bits = rational_bits(x) + rational_bits(y) + 1;
        if bits > MAX_RATIONAL_BITS {
            self.overflow.get_or_insert(bits);
            return false;
        }
        true
    }

    /// An empty pool.
    pub fn new() -> Self {
        Self::default()
    }

    /// The node with id `id`.
    pub fn op(&self, id: Id) -> &Op {
        &self.ops[id as usize]
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.ops.len()
    }

    /// True if the pool has no nodes.
    pub fn is_empty(&self) -> bool {
        self.ops.is_empty()
    }

    /// True if node `id` may depend on variable `k`.
    pub fn depends_on(&self, id: Id, k: u32) -> bool {
        self.masks[id as usize] & var_bit(k) != 0
    }

    /// True if node `id` depends on no variable.
    pub fn is_constant(&self, id: Id) -> bool {
        self.masks[id as usize] == 0
    }

    /// True if node `id` may be undefined for some values of its variables (a division, a
    /// square root or a negative power inside). Simplifications never drop such a node:
    /// an undefined value must not turn into a defined one (0·u, u − u, u/u, u⁰).
    pub fn is_partial(&self, id: Id) -> bool {
        self.partial[id as usize]
    }

    fn intern(&mut self, op: Op) -> Id {
        if let Some(&id) = self.index.get(&op) {
            return id;
        }
        let mask = match &op {
            Op::Const(_) | Op::Pi => 0,
            Op::Var(k) => var_bit(*k),
            Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Div(a, b) | Op::Dev(a, b) => {
                self.masks[*a as usize] | self.masks[*b as usize]
            }
            Op::Neg(a)
            | Op::Powi(a, _)
            | Op::Sin(a)
            | Op::Cos(a)
            | Op::Tanh(a)
            | Op::Exp(a)
            | Op::Sqrt(a) => self.masks[*a as usize],
        };
        let part = |a: &Id| self.partial[*a as usize];
        let partial = match &op {
            Op::Const(_) | Op::Pi | Op::Var(_) => false,
            Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Dev(a, b) => part(a) || part(b),
            Op::Div(a, b) => part(a) || part(b) || self.as_const(*b).is_none_or(|q| q.is_zero()),
            Op::Powi(a, n) => part(a) || (*n < 0 && self.as_const(*a).is_none_or(|q| q.is_zero())),
            Op::Sqrt(a) => part(a) || self.as_const(*a).is_none_or(|q| q.is_negative()),
            Op::Neg(a) | Op::Sin(a) | Op::Cos(a) | Op::Tanh(a) | Op::Exp(a) => part(a),
        };
        let id = Id::try_from(self.ops.len()).expect("expression pool exceeds u32 nodes");
        self.ops.push(op.clone());
        self.masks.push(mask);
        self.partial.push(partial);
        self.index.insert(op, id);
        id
    }

    /// The exact constant of node `id`, if it is a `Const`.
    pub fn as_const(&self, id: Id) -> Option<&BigRational> {
        match self.op(id) {
            Op::Const(q) => Some(q),
            _ => None,
        }
    }

    fn is_zero(&self, id: Id) -> bool {
        self.as_const(id).is_some_and(|q| q.is_zero())
    }

    fn is_one(&self, id: Id) -> bool {
        self.as_const(id).is_some_and(|q| q.is_one())
    }

    /// An exact rational constant.
    pub fn constant(&mut self, q: BigRational) -> Id {
        debug_assert!(
            q.denom().is_positive() && num_integer::Integer::gcd(q.numer(), q.denom()).is_one(),
            "unreduced constant {q:?}"
        );
        self.intern(Op::Const(q))
    }

    /// The integer constant `n`.
    pub fn int(&mut self, n: i64) -> Id {
        self.constant(BigRational::from_integer(BigInt::from(n)))
    }

    /// The constant 0.
    pub fn zero(&mut self) -> Id {
        self.int(0)
    }

    /// The constant 1.
    pub fn one(&mut self) -> Id {
        self.int(1)
    }

    /// The constant π.
    pub fn pi(&mut self) -> Id {
        self.intern(Op::Pi)
    }

    /// Variable `k`.
    pub fn var(&mut self, k: u32) -> Id {
        self.intern(Op::Var(k))
    }

    /// a + b, simplified.
    pub fn add(&mut self, a: Id, b: Id) -> Id {
        if let (true, Some(x), Some(y)) = (self.foldable(a, b), self.as_const(a), self.as_const(b))
        {
            let s = x + y;
            return self.constant(s);
        }
        if self.is_zero(a) {
            return b;
        }
        if self.is_zero(b) {
            return a;
        }
        if let Op::Neg(nb) = *self.op(b) {
            return self.sub(a, nb);
        }
        let (a, b) = if a <= b { (a, b) } else { (b, a) };
        self.intern(Op::Add(a, b))
    }

    /// a − b, simplified.
    pub fn sub(&mut self, a: Id, b: Id) -> Id {
        if let (true, Some(x), Some(y)) = (self.foldable(a, b), self.as_const(a), self.as_const(b))
        {
            let s = x - y;
            return self.constant(s);
        }
        if a == b && !self.is_partial(a) {
            return self.zero();
        }
        if self.is_zero(b) {
            return a;
        }
        if self.is_zero(a) {
            return self.neg(b);
        }
        if let Op::Neg(nb) = *self.op(b) {
            return self.add(a, nb);
        }
        self.intern(Op::Sub(a, b))
    }

    /// a · b, simplified.
    pub fn mul(&mut self, a: Id, b: Id) -> Id {
        if let (true, Some(x), Some(y)) = (self.foldable(a, b), self.as_const(a), self.as_const(b))
        {
            let p = x * y;
            return self.constant(p);
        }
        if (self.is_zero(a) && !self.is_partial(b)) || (self.is_zero(b) && !self.is_partial(a)) {
            return self.zero();
        }
        if self.is_one(a) {
            return b;
        }
        if self.is_one(b) {
            return a;
        }
        if self.as_const(a).is_some_and(|q| *q == -BigRational::one()) {
            return self.neg(b);
        }
        if self.as_const(b).is_some_and(|q| *q == -BigRational::one()) {
            return self.neg(a);
        }
        if let Op::Neg(na) = *self.op(a) {
            let m = self.mul(na, b);
            return self.neg(m);
        }
        if let Op::Neg(nb) = *self.op(b) {
            let m = self.mul(a, nb);
            return self.neg(m);
        }
        // Constants first, then by id: a canonical order for sharing.
        let (a, b) = if self.as_const(b).is_some() || (self.as_const(a).is_none() && b < a) {
            (b, a)
        } else {
            (a, b)
        };
        if a == b {
            return self.powi(a, 2);
        }
        self.intern(Op::Mul(a, b))
    }

    /// a / b, simplified. Division by a constant becomes multiplication by its exact
    /// reciprocal.
    pub fn div(&mut self, a: Id, b: Id) -> Id {
        if let Some(y) = self.as_const(b) {
            if !y.is_zero() {
                let r = y.recip();
                let c = self.constant(r);
                return self.mul(a, c);
            }
        }
        // No 0/b → 0 and no a/a → 1: b may vanish.
        self.intern(Op::Div(a, b))
    }

    /// −a, simplified.
    pub fn neg(&mut self, a: Id) -> Id {
        if let Some(x) = self.as_const(a) {
            let n = -x;
            return self.constant(n);
        }
        if let Op::Neg(x) = *self.op(a) {
            return x;
        }
        if let Op::Sub(x, y) = *self.op(a) {
            return self.sub(y, x);
        }
        self.intern(Op::Neg(a))
    }

    /// a^n, simplified.
    pub fn powi(&mut self, a: Id, n: i32) -> Id {
        if n == 0 && !self.is_partial(a) {
            return self.one();
        }
        if n == 1 {
            return a;
        }
        if let Some(x) = self.as_const(a) {
            let bits = rational_bits(x).saturating_mul(u64::from(n.unsigned_abs()));
            if bits > MAX_RATIONAL_BITS {
                self.overflow.get_or_insert(bits);
            } else if !(x.is_zero() && n < 0) {
                let p = rational_powi(x, n);
                return self.constant(p);
            }
        }
        if let Op::Powi(b, m) = *self.op(a) {
            if let Some(nm) = n.checked_mul(m) {
                if n > 0 && m > 0 {
                    return self.powi(b, nm);
                }
            }
        }
        self.intern(Op::Powi(a, n))
    }

    /// sin a.
    pub fn sin(&mut self, a: Id) -> Id {
        if self.is_zero(a) {
            return self.zero();
        }
        self.intern(Op::Sin(a))
    }

    /// cos a.
    pub fn cos(&mut self, a: Id) -> Id {
        if self.is_zero(a) {
            return self.one();
        }
        self.intern(Op::Cos(a))
    }

    /// tanh a.
    pub fn tanh(&mut self, a: Id) -> Id {
        if self.is_zero(a) {
            return self.zero();
        }
        self.intern(Op::Tanh(a))
    }

    /// exp a.
    pub fn exp(&mut self, a: Id) -> Id {
        if self.is_zero(a) {
            return self.one();
        }
        self.intern(Op::Exp(a))
    }

    /// √a (exact for constant rational squares).
    pub fn sqrt(&mut self, a: Id) -> Id {
        if let Some(x) = self.as_const(a) {
            if let Some(r) = rational_sqrt_exact(x) {
                return self.constant(r);
            }
        }
        self.intern(Op::Sqrt(a))
    }

    /// The deviation `shifted − base` (see [`Op::Dev`]). Identical operands give 0.
    pub fn dev(&mut self, shifted: Id, base: Id) -> Id {
        if shifted == base {
            return self.zero();
        }
        self.intern(Op::Dev(shifted, base))
    }

    /// Σ terms (0 for an empty list).
    pub fn sum(&mut self, terms: &[Id]) -> Id {
        let mut acc = self.zero();
        for &t in terms {
            acc = self.add(acc, t);
        }
        acc
    }

    /// Rebuild node `id` of `src` inside `self`, replacing each variable `k` by `subst(k)`.
    /// `memo` caches the images of `src`'s nodes (pass a fresh map per substitution).
    pub fn import(
        &mut self,
        src: &Pool,
        id: Id,
        subst: &mut dyn FnMut(&mut Pool, u32) -> Id,
        memo: &mut HashMap<Id, Id>,
    ) -> Id {
        if let Some(&m) = memo.get(&id) {
            return m;
        }
        // Iterative post-order to avoid deep recursion on long sums.
        let mut stack = vec![(id, false)];
        while let Some((n, expanded)) = stack.pop() {
            if memo.contains_key(&n) {
                continue;
            }
            let children = src.children(n);
            if !expanded && children.iter().any(|c| !memo.contains_key(c)) {
                stack.push((n, true));
                for c in children {
                    if !memo.contains_key(&c) {
                        stack.push((c, false));
                    }
                }
                continue;
            }
            let m = |x: Id| memo[&x];
            let out = match src.op(n).clone() {
                Op::Const(q) => self.constant(q),
                Op::Pi => self.pi(),
                Op::Var(k) => subst(self, k),
                Op::Add(a, b) => self.add(m(a), m(b)),
                Op::Sub(a, b) => self.sub(m(a), m(b)),
                Op::Mul(a, b) => self.mul(m(a), m(b)),
                Op::Div(a, b) => self.div(m(a), m(b)),
                Op::Neg(a) => self.neg(m(a)),
                Op::Powi(a, k) => self.powi(m(a), k),
                Op::Sin(a) => self.sin(m(a)),
                Op::Cos(a) => self.cos(m(a)),
                Op::Tanh(a) => self.tanh(m(a)),
                Op::Exp(a) => self.exp(m(a)),
                Op::Sqrt(a) => self.sqrt(m(a)),
                Op::Dev(a, b) => self.dev(m(a), m(b)),
            };
            memo.insert(n, out);
        }
        memo[&id]
    }

    /// The children of node `id`.
    pub fn children(&self, id: Id) -> Vec<Id> {
        match self.op(id) {
            Op::Const(_) | Op::Pi | Op::Var(_) => vec![],
            Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Div(a, b) | Op::Dev(a, b) => {
                vec![*a, *b]
            }
            Op::Neg(a)
            | Op::Powi(a, _)
            | Op::Sin(a)
            | Op::Cos(a)
            | Op::Tanh(a)
            | Op::Exp(a)
            | Op::Sqrt(a) => vec![*a],
        }
    }

    /// ∂(node `id`)/∂(variable `k`), simplified and memoised.
    pub fn deriv(&mut self, id: Id, k: u32) -> Id {
        if !self.depends_on(id, k) {
            return self.zero();
        }
        if let Some(&d) = self.deriv_memo.get(&(id, k)) {
            return d;
        }
        // Children first (iteratively), so that the recursion below is shallow.
        let mut order = Vec::new();
        let mut stack = vec![id];
        while let Some(n) = stack.pop() {
            if self.deriv_memo.contains_key(&(n, k)) || !self.depends_on(n, k) {
                continue;
            }
            order.push(n);
            stack.extend(self.children(n));
        }
        for &n in order.iter().rev() {
            if self.deriv_memo.contains_key(&(n, k)) {
                continue;
            }
            let d = self.deriv_step(n, k);
            self.deriv_memo.insert((n, k), d);
        }
        self.deriv_memo[&(id, k)]
    }

    fn d_of(&mut self, n: Id, k: u32) -> Id {
        if !self.depends_on(n, k) {
            return self.zero();
        }
        match self.deriv_memo.get(&(n, k)) {
            Some(&d) => d,
            None => self.deriv(n, k),
        }
    }

    fn deriv_step(&mut self, n: Id, k: u32) -> Id {
        match self.op(n).clone() {
            Op::Const(_) | Op::Pi => self.zero(),
            Op::Var(j) => {
                if j == k {
                    self.one()
                } else {
                    self.zero()
                }
            }
            Op::Add(a, b) => {
                let (da, db) = (self.d_of(a, k), self.d_of(b, k));
                self.add(da, db)
            }
            Op::Sub(a, b) => {
                let (da, db) = (self.d_of(a, k), self.d_of(b, k));
                self.sub(da, db)
            }
            Op::Mul(a, b) => {
                let (da, db) = (self.d_of(a, k), self.d_of(b, k));
                let l = self.mul(da, b);
                let r = self.mul(a, db);
                self.add(l, r)
            }
            Op::Div(a, b) => {
                // (a/b)' = a'/b − a·b'/b²
                let (da, db) = (self.d_of(a, k), self.d_of(b, k));
                let l = self.div(da, b);
                let b2 = self.powi(b, 2);
                let adb = self.mul(a, db);
                let r = self.div(adb, b2);
                self.sub(l, r)
            }
            Op::Neg(a) => {
                let da = self.d_of(a, k);
                self.neg(da)
            }
            // (u⁰)' = 0 where u is defined (the leaf methods check G's own definedness).
            Op::Powi(_, 0) => self.zero(),
            Op::Powi(a, m) => {
                let da = self.d_of(a, k);
                let p = self.powi(a, m - 1);
                let c = self.int(i64::from(m));
                let cp = self.mul(c, p);
                self.mul(cp, da)
            }
            Op::Sin(a) => {
                let da = self.d_of(a, k);
                let c = self.cos(a);
                self.mul(c, da)
            }
            Op::Cos(a) => {
                let da = self.d_of(a, k);
                let s = self.sin(a);
                let ms = self.neg(s);
                self.mul(ms, da)
            }
            Op::Tanh(a) => {
                // tanh' = 1 − tanh²
                let da = self.d_of(a, k);
                let t = self.tanh(a);
                let t2 = self.powi(t, 2);
                let one = self.one();
                let s = self.sub(one, t2);
                self.mul(s, da)
            }
            Op::Exp(a) => {
                let da = self.d_of(a, k);
                let e = self.exp(a);
                self.mul(e, da)
            }
            Op::Sqrt(a) => {
                // (√a)' = a' / (2√a)
                let da = self.d_of(a, k);
                let s = self.sqrt(a);
                let two = self.int(2);
                let den = self.mul(two, s);
                self.div(da, den)
            }
            Op::Dev(a, _) => self.d_of(a, k),
        }
    }

    /// The gradient of `id` with respect to variables `0..n`.
    pub fn gradient(&mut self, id: Id, n: u32) -> Vec<Id> {
        (0..n).map(|k| self.deriv(id, k)).collect()
    }

    /// [`Pool::gradient`], or `None` once `deadline` has passed (looked at before each
    /// derivative). Without a deadline it is always `Some`.
    pub fn gradient_until(
        &mut self,
        id: Id,
        n: u32,
        deadline: Option<std::time::Instant>,
    ) -> Option<Vec<Id>> {
        let late = || deadline.is_some_and(|d| std::time::Instant::now() >= d);
        (0..n)
            .map(|k| (!late()).then(|| self.deriv(id, k)))
            .collect()
    }

    /// The Hessian of `id` with respect to variables `0..n` (symmetric; entry (j,k) for
    /// j > k is the same node as (k,j)).
    pub fn hessian(&mut self, id: Id, n: u32) -> Vec<Vec<Id>> {
        self.hessian_until(id, n, None)
            .expect("without a deadline, the Hessian always ends")
    }

    /// [`Pool::hessian`], or `None` once `deadline` has passed (looked at before each
    /// derivative of the gradient and each row of the Hessian: a network-wide query's
    /// symbolic Hessian can take minutes). Without a deadline it is always `Some`.
    #[allow(clippy::needless_range_loop)]
    pub fn hessian_until(
        &mut self,
        id: Id,
        n: u32,
        deadline: Option<std::time::Instant>,
    ) -> Option<Vec<Vec<Id>>> {
        let late = || deadline.is_some_and(|d| std::time::Instant::now() >= d);
        let g = self.gradient_until(id, n, deadline)?;
        let nu = n as usize;
        let mut h = vec![vec![0; nu]; nu];
        for j in 0..nu {
            if late() {
                return None;
            }
            for k in j..nu {
                let d = self.deriv(g[j], k as u32);
                h[j][k] = d;
                h[k][j] = d;
            }
        }
        Some(h)
    }

    /// Exact rational value of `id` with every variable set to 0, when this can be
    /// established exactly (see docs/problem-format.md, Validation 3): deviations are 0,
    /// sin 0 = tanh 0 = 0, cos 0 = exp 0 = 1, a product with an exact 0 factor is 0 when the
    /// other factor is defined at the origin, √ of a rational square. `Err` carries the
    /// reason: not an exactly known rational, or undefined at the origin (a division by 0,
    /// the square root of a negative number, also under a factor 0 or a power 0).
    pub fn exact_at_origin(&self, id: Id) -> Result<BigRational, String> {
        let mut memo: HashMap<Id, Origin> = HashMap::new();
        match self.exact_rec(id, &mut memo) {
            Origin::Exact(q) => Ok(q),
            Origin::Real => Err("its value at the origin is not an exactly known rational".into()),
            Origin::Undefined => Err("it is undefined at the origin".into()),
        }
    }

    fn exact_rec(&self, id: Id, memo: &mut HashMap<Id, Origin>) -> Origin {
        use Origin::{Exact, Real, Undefined};
        if let Some(v) = memo.get(&id) {
            return v.clone();
        }
        let zero = BigRational::zero;
        // A value known to be defined and nonzero at the origin (exact, or by the interval
        // enclosure of the expression at 0).
        let nonzero = |o: &Origin, node: Id| match o {
            Exact(q) => !q.is_zero(),
            Real => {
                let t = Tape::new(self, &[node]);
                !t.eval_interval(&vec![Interval::ZERO; t.n_vars() as usize])[0].contains_zero()
            }
            Undefined => false,
        };
        let v = match self.op(id) {
            Op::Const(q) => Exact(q.clone()),
            Op::Pi => Real,
            Op::Var(_) | Op::Dev(_, _) => Exact(zero()),
            Op::Add(a, b) | Op::Sub(a, b) => {
                match (self.exact_rec(*a, memo), self.exact_rec(*b, memo)) {
                    (Undefined, _) | (_, Undefined) => Undefined,
                    (Exact(x), Exact(y)) => Exact(if matches!(self.op(id), Op::Add(..)) {
                        x + y
                    } else {
                        x - y
                    }),
                    _ => Real,
                }
            }
            Op::Mul(a, b) => match (self.exact_rec(*a, memo), self.exact_rec(*b, memo)) {
                (Undefined, _) | (_, Undefined) => Undefined,
                (Exact(x), _) if x.is_zero() => Exact(zero()),
                (_, Exact(y)) if y.is_zero() => Exact(zero()),
                (Exact(x), Exact(y)) => Exact(x * y),
                _ => Real,
            },
            Op::Div(a, b) => {
                let (x, y) = (self.exact_rec(*a, memo), self.exact_rec(*b, memo));
                if matches!(x, Undefined) || !nonzero(&y, *b) {
                    Undefined
                } else {
                    match (x, y) {
                        (Exact(x), Exact(y)) => Exact(x / y),
                        (Exact(x), _) if x.is_zero() => Exact(zero()),
                        _ => Real,
                    }
                }
            }
            Op::Neg(a) => match self.exact_rec(*a, memo) {
                Exact(x) => Exact(-x),
                o => o,
            },
            Op::Powi(a, n) => {
                let x = self.exact_rec(*a, memo);
                if *n < 0 && !nonzero(&x, *a) {
                    Undefined
                } else {
                    match x {
                        Exact(q) if n.unsigned_abs() <= 64 => Exact(rational_powi(&q, *n)),
                        Undefined => Undefined,
                        _ => Real,
                    }
                }
            }
            Op::Sin(a) | Op::Tanh(a) => match self.exact_rec(*a, memo) {
                Exact(x) if x.is_zero() => Exact(zero()),
                Undefined => Undefined,
                _ => Real,
            },
            Op::Cos(a) | Op::Exp(a) => match self.exact_rec(*a, memo) {
                Exact(x) if x.is_zero() => Exact(BigRational::one()),
                Undefined => Undefined,
                _ => Real,
            },
            Op::Sqrt(a) => match self.exact_rec(*a, memo) {
                Exact(q) if q.is_negative() => Undefined,
                Exact(q) => rational_sqrt_exact(&q).map_or(Real, Exact),
                Undefined => Undefined,
                Real => {
                    let t = Tape::new(self, &[*a]);
                    if t.eval_interval(&vec![Interval::ZERO; t.n_vars() as usize])[0].lo() >= 0.0 {
                        Real
                    } else {
                        Undefined
                    }
                }
            },
        };
        memo.insert(id, v.clone());
        v
    }

    /// Evaluate `id` in `f64` at the point `x` (variables beyond `x.len()` are an error
    /// reported as NaN). For one-off evaluations; use a [`Tape`] in loops.
    pub fn eval_f64(&self, id: Id, x: &[f64]) -> f64 {
        Tape::new(self, &[id]).eval_f64(x)[0]
    }
}

/// A value at the origin: an exact rational, a real that is defined but not an exactly known
/// rational, or undefined.
#[derive(Clone, Debug)]
enum Origin {
    Exact(BigRational),
    Real,
    Undefined,
}

/// q^n for an integer n (q ≠ 0 when n < 0).
fn rational_powi(q: &BigRational, n: i32) -> BigRational {
    let mut r = BigRational::one();
    for _ in 0..n.unsigned_abs() {
        r *= q;
    }
    if n < 0 {
        r.recip()
    } else {
        r
    }
}

/// √q when q is the square of a rational.
fn rational_sqrt_exact(q: &BigRational) -> Option<BigRational> {
    if q.is_negative() {
        return None;
    }
    let (n, d) = (q.numer(), q.denom());
    let (rn, rd) = (n.sqrt(), d.sqrt());
    (&rn * &rn == *n && &rd * &rd == *d).then(|| BigRational::new(rn, rd))
}

/// Arithmetic a tape can evaluate in.
pub trait Scalar: Copy {
    /// From an exact constant.
    fn from_const(q: &BigRational) -> Self;
    /// π.
    fn pi() -> Self;
    /// a + b.
    fn add(self, b: Self) -> Self;
    /// a − b.
    fn sub(self, b: Self) -> Self;
    /// a · b.
    fn mul(self, b: Self) -> Self;
    /// a / b.
    fn div(self, b: Self) -> Self;
    /// −a.
    fn neg(self) -> Self;
    /// a^n.
    fn powi(self, n: i32) -> Self;
    /// sin.
    fn sin(self) -> Self;
    /// cos.
    fn cos(self) -> Self;
    /// tanh.
    fn tanh(self) -> Self;
    /// exp.
    fn exp(self) -> Self;
    /// √.
    fn sqrt(self) -> Self;
}

impl Scalar for f64 {
    fn from_const(q: &BigRational) -> Self {
        q.to_f64().unwrap_or(f64::NAN)
    }
    fn pi() -> Self {
        std::f64::consts::PI
    }
    fn add(self, b: Self) -> Self {
        self + b
    }
    fn sub(self, b: Self) -> Self {
        self - b
    }
    fn mul(self, b: Self) -> Self {
        self * b
    }
    fn div(self, b: Self) -> Self {
        self / b
    }
    fn neg(self) -> Self {
        -self
    }
    fn powi(self, n: i32) -> Self {
        f64::powi(self, n)
    }
    fn sin(self) -> Self {
        f64::sin(self)
    }
    fn cos(self) -> Self {
        f64::cos(self)
    }
    fn tanh(self) -> Self {
        f64::tanh(self)
    }
    fn exp(self) -> Self {
        f64::exp(self)
    }
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
}

impl Scalar for Interval {
    fn from_const(q: &BigRational) -> Self {
        Interval::from_rational(q)
    }
    fn pi() -> Self {
        Interval::pi()
    }
    fn add(self, b: Self) -> Self {
        self + b
    }
    fn sub(self, b: Self) -> Self {
        self - b
    }
    fn mul(self, b: Self) -> Self {
        self * b
    }
    fn div(self, b: Self) -> Self {
        self / b
    }
    fn neg(self) -> Self {
        -self
    }
    fn powi(self, n: i32) -> Self {
        Interval::powi(self, n)
    }
    fn sin(self) -> Self {
        Interval::sin(self)
    }
    fn cos(self) -> Self {
        Interval::cos(self)
    }
    fn tanh(self) -> Self {
        Interval::tanh(self)
    }
    fn exp(self) -> Self {
        Interval::exp(self)
    }
    fn sqrt(self) -> Self {
        Interval::sqrt(self)
    }
}

#[derive(Clone, Debug)]
enum Ins {
    Const(usize),
    Pi,
    Var(u32),
    Add(u32, u32),
    Sub(u32, u32),
    Mul(u32, u32),
    Div(u32, u32),
    Neg(u32),
    Powi(u32, i32),
    Sin(u32),
    Cos(u32),
    Tanh(u32),
    Exp(u32),
    Sqrt(u32),
}

/// A compiled, flat evaluation program for a set of output nodes of a pool.
#[derive(Clone, Debug)]
pub struct Tape {
    ins: Vec<Ins>,
    consts: Vec<BigRational>,
    const_f64: Vec<f64>,
    const_iv: Vec<Interval>,
    outputs: Vec<u32>,
    n_vars: u32,
}

impl Tape {
    /// Compile the nodes `outputs` of `pool` (and everything they depend on).
    pub fn new(pool: &Pool, outputs: &[Id]) -> Self {
        let mut needed = vec![false; pool.len()];
        let mut stack: Vec<Id> = outputs.to_vec();
        while let Some(n) = stack.pop() {
            if needed[n as usize] {
                continue;
            }
            needed[n as usize] = true;
            stack.extend(pool.children(n));
        }
        let mut slot = vec![u32::MAX; pool.len()];
        let mut ins = Vec::new();
        let mut consts = Vec::new();
        let mut n_vars = 0;
        for (n, need) in needed.iter().enumerate() {
            if !need {
                continue;
            }
            let s = |x: &Id| slot[*x as usize];
            let i = match pool.op(n as Id) {
                Op::Const(q) => {
                    consts.push(q.clone());
                    Ins::Const(consts.len() - 1)
                }
                Op::Pi => Ins::Pi,
                Op::Var(k) => {
                    n_vars = n_vars.max(k + 1);
                    Ins::Var(*k)
                }
                Op::Add(a, b) => Ins::Add(s(a), s(b)),
                Op::Sub(a, b) | Op::Dev(a, b) => Ins::Sub(s(a), s(b)),
                Op::Mul(a, b) => Ins::Mul(s(a), s(b)),
                Op::Div(a, b) => Ins::Div(s(a), s(b)),
                Op::Neg(a) => Ins::Neg(s(a)),
                Op::Powi(a, k) => Ins::Powi(s(a), *k),
                Op::Sin(a) => Ins::Sin(s(a)),
                Op::Cos(a) => Ins::Cos(s(a)),
                Op::Tanh(a) => Ins::Tanh(s(a)),
                Op::Exp(a) => Ins::Exp(s(a)),
                Op::Sqrt(a) => Ins::Sqrt(s(a)),
            };
            slot[n] = ins.len() as u32;
            ins.push(i);
        }
        let const_f64 = consts.iter().map(<f64 as Scalar>::from_const).collect();
        let const_iv = consts
            .iter()
            .map(<Interval as Scalar>::from_const)
            .collect();
        let outputs = outputs.iter().map(|o| slot[*o as usize]).collect();
        Tape {
            ins,
            consts,
            const_f64,
            const_iv,
            outputs,
            n_vars,
        }
    }

    /// Number of variables the tape reads (1 + the largest variable index).
    pub fn n_vars(&self) -> u32 {
        self.n_vars
    }

    /// Number of instructions.
    pub fn len(&self) -> usize {
        self.ins.len()
    }

    /// True if the tape has no instructions.
    pub fn is_empty(&self) -> bool {
        self.ins.is_empty()
    }

    /// Evaluate in any [`Scalar`], with `consts[i]` already converted; `work` is scratch.
    fn eval_with<T: Scalar>(&self, x: &[T], consts: &[T], work: &mut Vec<T>, out: &mut Vec<T>) {
        work.clear();
        for i in &self.ins {
            let w = |k: &u32| work[*k as usize];
            let v = match i {
                Ins::Const(c) => consts[*c],
                Ins::Pi => T::pi(),
                Ins::Var(k) => x[*k as usize],
                Ins::Add(a, b) => w(a).add(w(b)),
                Ins::Sub(a, b) => w(a).sub(w(b)),
                Ins::Mul(a, b) => w(a).mul(w(b)),
                Ins::Div(a, b) => w(a).div(w(b)),
                Ins::Neg(a) => w(a).neg(),
                Ins::Powi(a, n) => w(a).powi(*n),
                Ins::Sin(a) => w(a).sin(),
                Ins::Cos(a) => w(a).cos(),
                Ins::Tanh(a) => w(a).tanh(),
                Ins::Exp(a) => w(a).exp(),
                Ins::Sqrt(a) => w(a).sqrt(),
            };
            work.push(v);
        }
        out.clear();
        out.extend(self.outputs.iter().map(|o| work[*o as usize]));
    }

    /// Evaluate the outputs in `f64`. Panics if `x` is shorter than [`Tape::n_vars`].
    pub fn eval_f64(&self, x: &[f64]) -> Vec<f64> {
        let (mut w, mut o) = (Vec::with_capacity(self.ins.len()), Vec::new());
        self.eval_with(x, &self.const_f64, &mut w, &mut o);
        o
    }

    /// Evaluate the outputs in `f64` into `out`, reusing `work`.
    pub fn eval_f64_into(&self, x: &[f64], work: &mut Vec<f64>, out: &mut Vec<f64>) {
        self.eval_with(x, &self.const_f64, work, out);
    }

    /// Evaluate the outputs in outward-rounded interval arithmetic: each output encloses
    /// the range of its expression over the box `x`.
    pub fn eval_interval(&self, x: &[Interval]) -> Vec<Interval> {
        let (mut w, mut o) = (Vec::with_capacity(self.ins.len()), Vec::new());
        self.eval_with(x, &self.const_iv, &mut w, &mut o);
        o
    }

    /// Interval evaluation into `out`, reusing `work`.
    pub fn eval_interval_into(
        &self,
        x: &[Interval],
        work: &mut Vec<Interval>,
        out: &mut Vec<Interval>,
    ) {
        self.eval_with(x, &self.const_iv, work, out);
    }

    /// Interval evaluation into `out`, reusing `work`; `false` if some operation is possibly
    /// undefined on the box (a square root of an enclosure reaching below 0, a division by
    /// or a negative power of an enclosure containing 0), anywhere in the program, also
    /// under a factor 0: an undefined value proves nothing (certificates/README.md).
    pub fn eval_interval_defined(
        &self,
        x: &[Interval],
        work: &mut Vec<Interval>,
        out: &mut Vec<Interval>,
    ) -> bool {
        self.eval_with(x, &self.const_iv, work, out);
        self.ins.iter().all(|i| match i {
            Ins::Sqrt(a) => work[*a as usize].lo() >= 0.0,
            Ins::Div(_, b) => !work[*b as usize].contains_zero(),
            Ins::Powi(a, n) if *n < 0 => !work[*a as usize].contains_zero(),
            _ => true,
        })
    }

    /// Evaluate in another [`Scalar`] type (used by the dual-number test oracle).
    pub fn eval_generic<T: Scalar>(&self, x: &[T]) -> Vec<T> {
        let consts: Vec<T> = self.consts.iter().map(T::from_const).collect();
        let (mut w, mut o) = (Vec::new(), Vec::new());
        self.eval_with(x, &consts, &mut w, &mut o);
        o
    }
}

/// Syntactic affinity test: is node `id` affine in the variables for which `is_input`
/// holds? (No such variable inside a function, a denominator, a power other than 1, or a
/// product with another input-dependent factor.) A `true` answer is sound: the expression
/// then is b(x) + Σ_j a_j(x) u_j.
pub fn is_affine_in(pool: &Pool, id: Id, is_input: &dyn Fn(u32) -> bool) -> bool {
    // degree: 0 = independent of inputs, 1 = affine, 2 = not affine.
    fn deg(pool: &Pool, id: Id, is_input: &dyn Fn(u32) -> bool, memo: &mut HashMap<Id, u8>) -> u8 {
        if let Some(&d) = memo.get(&id) {
            return d;
        }
        let d = match pool.op(id) {
            Op::Const(_) | Op::Pi => 0,
            Op::Var(k) => u8::from(is_input(*k)),
            Op::Add(a, b) | Op::Sub(a, b) | Op::Dev(a, b) => {
                deg(pool, *a, is_input, memo).max(deg(pool, *b, is_input, memo))
            }
            Op::Mul(a, b) => (deg(pool, *a, is_input, memo) + deg(pool, *b, is_input, memo)).min(2),
            Op::Div(a, b) => {
                if deg(pool, *b, is_input, memo) == 0 {
                    deg(pool, *a, is_input, memo)
                } else {
                    2
                }
            }
            Op::Neg(a) => deg(pool, *a, is_input, memo),
            Op::Powi(a, n) => match deg(pool, *a, is_input, memo) {
                0 => 0,
                1 if *n == 1 => 1,
                _ => 2,
            },
            Op::Sin(a) | Op::Cos(a) | Op::Tanh(a) | Op::Exp(a) | Op::Sqrt(a) => {
                if deg(pool, *a, is_input, memo) == 0 {
                    0
                } else {
                    2
                }
            }
        };
        memo.insert(id, d);
        d
    }
    deg(pool, id, is_input, &mut HashMap::new()) <= 1
}

#[cfg(test)]
mod tests {
    //! Property tests of the expression engine against independent oracles: forward-mode
    //! hyper-dual numbers (num-dual, on the *undifferentiated* tape), central finite
    //! differences, a direct recursive f64 evaluation without simplification, and exact
    //! rational evaluation.
    use super::*;
    use num_dual::{DualNum, HyperDual64};
    use proptest::prelude::*;

    impl Scalar for HyperDual64 {
        fn from_const(q: &BigRational) -> Self {
            HyperDual64::from(q.to_f64().unwrap())
        }
        fn pi() -> Self {
            HyperDual64::from(std::f64::consts::PI)
        }
        fn add(self, b: Self) -> Self {
            self + b
        }
        fn sub(self, b: Self) -> Self {
            self - b
        }
        fn mul(self, b: Self) -> Self {
            self * b
        }
        fn div(self, b: Self) -> Self {
            self / b
        }
        fn neg(self) -> Self {
            -self
        }
        fn powi(self, n: i32) -> Self {
            DualNum::powi(&self, n)
        }
        fn sin(self) -> Self {
            DualNum::sin(&self)
        }
        fn cos(self) -> Self {
            DualNum::cos(&self)
        }
        fn tanh(self) -> Self {
            DualNum::tanh(&self)
        }
        fn exp(self) -> Self {
            DualNum::exp(&self)
        }
        fn sqrt(self) -> Self {
            DualNum::sqrt(&self)
        }
    }

    /// A random expression tree over variables 0..3, built so that it is defined
    /// everywhere (denominators and square roots are kept positive).
    #[derive(Clone, Debug)]
    enum T {
        C(i64, i64),
        V(u32),
        Pi,
        Add(Box<T>, Box<T>),
        Sub(Box<T>, Box<T>),
        Mul(Box<T>, Box<T>),
        DivPos(Box<T>, Box<T>),
        Neg(Box<T>),
        Pow(Box<T>, i32),
        Sin(Box<T>),
        Cos(Box<T>),
        Tanh(Box<T>),
        ExpSmall(Box<T>),
        SqrtPos(Box<T>),
    }

    fn tree() -> impl Strategy<Value = T> {
        let leaf = prop_oneof![
            (-5i64..6, 1i64..5).prop_map(|(a, b)| T::C(a, b)),
            (0u32..3).prop_map(T::V),
            Just(T::Pi),
        ];
        leaf.prop_recursive(5, 40, 2, |inner| {
            prop_oneof![
                (inner.clone(), inner.clone()).prop_map(|(a, b)| T::Add(Box::new(a), Box::new(b))),
                (inner.clone(), inner.clone()).prop_map(|(a, b)| T::Sub(Box::new(a), Box::new(b))),
                (inner.clone(), inner.clone()).prop_map(|(a, b)| T::Mul(Box::new(a), Box::new(b))),
                (inner.clone(), inner.clone())
                    .prop_map(|(a, b)| T::DivPos(Box::new(a), Box::new(b))),
                inner.clone().prop_map(|a| T::Neg(Box::new(a))),
                (inner.clone(), 0i32..4).prop_map(|(a, n)| T::Pow(Box::new(a), n)),
                inner.clone().prop_map(|a| T::Sin(Box::new(a))),
                inner.clone().prop_map(|a| T::Cos(Box::new(a))),
                inner.clone().prop_map(|a| T::Tanh(Box::new(a))),
                inner.clone().prop_map(|a| T::ExpSmall(Box::new(a))),
                inner.prop_map(|a| T::SqrtPos(Box::new(a))),
            ]
        })
    }

    fn build(p: &mut Pool, t: &T) -> Id {
        match t {
            T::C(a, b) => p.constant(BigRational::new((*a).into(), (*b).into())),
            T::V(k) => p.var(*k),
            T::Pi => p.pi(),
            T::Add(a, b) => {
                let (a, b) = (build(p, a), build(p, b));
                p.add(a, b)
            }
            T::Sub(a, b) => {
                let (a, b) = (build(p, a), build(p, b));
                p.sub(a, b)
            }
            T::Mul(a, b) => {
                let (a, b) = (build(p, a), build(p, b));
                p.mul(a, b)
            }
            T::DivPos(a, b) => {
                let (a, b) = (build(p, a), build(p, b));
                let b2 = p.powi(b, 2);
                let one = p.one();
                let d = p.add(b2, one);
                p.div(a, d)
            }
            T::Neg(a) => {
                let a = build(p, a);
                p.neg(a)
            }
            T::Pow(a, n) => {
                let a = build(p, a);
                p.powi(a, *n)
            }
            T::Sin(a) => {
                let a = build(p, a);
                p.sin(a)
            }
            T::Cos(a) => {
                let a = build(p, a);
                p.cos(a)
            }
            T::Tanh(a) => {
                let a = build(p, a);
                p.tanh(a)
            }
            T::ExpSmall(a) => {
                let a = build(p, a);
                let t = p.tanh(a);
                p.exp(t)
            }
            T::SqrtPos(a) => {
                let a = build(p, a);
                let a2 = p.powi(a, 2);
                let one = p.one();
                let s = p.add(a2, one);
                p.sqrt(s)
            }
        }
    }

    /// Direct f64 evaluation of the tree, no pool and no simplification.
    fn direct(t: &T, x: &[f64]) -> f64 {
        match t {
            T::C(a, b) => *a as f64 / *b as f64,
            T::V(k) => x[*k as usize],
            T::Pi => std::f64::consts::PI,
            T::Add(a, b) => direct(a, x) + direct(b, x),
            T::Sub(a, b) => direct(a, x) - direct(b, x),
            T::Mul(a, b) => direct(a, x) * direct(b, x),
            T::DivPos(a, b) => direct(a, x) / (direct(b, x).powi(2) + 1.0),
            T::Neg(a) => -direct(a, x),
            T::Pow(a, n) => direct(a, x).powi(*n),
            T::Sin(a) => direct(a, x).sin(),
            T::Cos(a) => direct(a, x).cos(),
            T::Tanh(a) => direct(a, x).tanh(),
            T::ExpSmall(a) => direct(a, x).tanh().exp(),
            T::SqrtPos(a) => (direct(a, x).powi(2) + 1.0).sqrt(),
        }
    }

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * (1.0 + a.abs().max(b.abs()))
    }

    fn point() -> impl Strategy<Value = Vec<f64>> {
        proptest::collection::vec(prop_oneof![Just(0.0), -1.5f64..1.5], 3)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// The hash of a node against `Eq`: one value reached by different arithmetic (a sum
        /// of two fractions, one fraction with a common factor, a product and a quotient of
        /// integers) hashes the same and is interned once; a different value is another node.
        #[test]
        fn equal_constants_hash_alike_and_are_interned_once(
            a in -50i64..50, b in 1i64..40, c in -50i64..50, d in 1i64..40, k in 1i64..30,
        ) {
            let q = |n: i64, m: i64| BigRational::new(n.into(), m.into());
            let x = q(a, b) + q(c, d);
            // The same value as one unreduced-looking fraction, reduced by the constructor,
            // and as a product and quotient of others.
            let y = q((a * d + c * b) * k, b * d * k);
            let z = (q(a * d + c * b, 1) * q(k, 1)) / q(b * d * k, 1);
            prop_assert_eq!(&x, &y);
            prop_assert_eq!(&x, &z);
            let state = std::collections::hash_map::RandomState::new();
            let h = |v: &BigRational| {
                use std::hash::BuildHasher;
                state.hash_one(Op::Const(v.clone()))
            };
            prop_assert_eq!(h(&x), h(&y));
            prop_assert_eq!(h(&x), h(&z));
            let mut p = Pool::new();
            let (ix, iy, iz) = (p.constant(x.clone()), p.constant(y), p.constant(z));
            prop_assert_eq!(ix, iy);
            prop_assert_eq!(ix, iz);
            // A different value is a different node.
            let other = &x + q(1, b * d);
            prop_assert_ne!(p.constant(other.clone()), ix);
            prop_assert_ne!(Op::Const(other), Op::Const(x.clone()));
            // Structural nodes hash by their children, as derived `Hash` would.
            let (v0, v1) = (p.var(0), p.var(1));
            let s1 = p.add(v0, v1);
            prop_assert_eq!(p.add(v0, v1), s1);
        }

        #[test]
        fn simplified_value_matches_direct_evaluation(t in tree(), x in point()) {
            let mut p = Pool::new();
            let id = build(&mut p, &t);
            let v = p.eval_f64(id, &x);
            let d = direct(&t, &x);
            prop_assume!(d.is_finite() && d.abs() < 1e6);
            prop_assert!(close(v, d, 1e-9), "pool {v} direct {d}");
        }

        #[test]
        fn gradient_and_hessian_match_hyperdual_oracle(t in tree(), x in point()) {
            let mut p = Pool::new();
            let id = build(&mut p, &t);
            let g = p.gradient(id, 3);
            let h = p.hessian(id, 3);
            // The deadline forms: without one, the same nodes; with a passed one, nothing.
            prop_assert_eq!(p.gradient_until(id, 3, None), Some(g.clone()));
            prop_assert_eq!(p.hessian_until(id, 3, None), Some(h.clone()));
            let past = Some(std::time::Instant::now());
            prop_assert_eq!(p.gradient_until(id, 3, past), None);
            prop_assert_eq!(p.hessian_until(id, 3, past), None);
            let mut outs = g.clone();
            for row in &h {
                outs.extend(row);
            }
            let sym = Tape::new(&p, &outs).eval_f64(&x);
            let tape = Tape::new(&p, &[id]);
            for j in 0..3 {
                for k in 0..3 {
                    let xs: Vec<HyperDual64> = (0..3)
                        .map(|m| HyperDual64::new(x[m], if m == j { 1.0 } else { 0.0 }, if m == k { 1.0 } else { 0.0 }, 0.0))
                        .collect();
                    let r = tape.eval_generic(&xs)[0];
                    prop_assume!(r.re.is_finite() && r.re.abs() < 1e6);
                    prop_assert!(close(sym[j], r.eps1, 1e-8), "d/dx{j}: symbolic {} dual {}", sym[j], r.eps1);
                    prop_assert!(close(sym[3 + 3 * j + k], r.eps1eps2, 1e-7), "H[{j}][{k}]: symbolic {} dual {}", sym[3 + 3 * j + k], r.eps1eps2);
                }
            }
        }

        #[test]
        fn gradient_matches_finite_differences(t in tree(), x in point()) {
            let mut p = Pool::new();
            let id = build(&mut p, &t);
            let g = p.gradient(id, 3);
            let gv = Tape::new(&p, &g).eval_f64(&x);
            for j in 0..3 {
                let h = 1e-6;
                let (mut a, mut b) = (x.clone(), x.clone());
                a[j] += h;
                b[j] -= h;
                let fd = (direct(&t, &a) - direct(&t, &b)) / (2.0 * h);
                prop_assume!(fd.is_finite() && fd.abs() < 1e4);
                prop_assert!((gv[j] - fd).abs() <= 1e-4 * (1.0 + fd.abs()), "d/dx{j}: {} vs fd {}", gv[j], fd);
            }
        }

        #[test]
        fn interval_evaluation_encloses_point_values(t in tree(), x in point(), w in 0.0f64..0.5) {
            let mut p = Pool::new();
            let id = build(&mut p, &t);
            let tape = Tape::new(&p, &[id]);
            let bx: Vec<Interval> = x.iter().map(|&v| Interval::new(v - w, v + w)).collect();
            let iv = tape.eval_interval(&bx)[0];
            for s in [-1.0, -0.3, 0.0, 0.7, 1.0] {
                let y: Vec<f64> = x.iter().map(|&v| v + s * w).collect();
                let d = direct(&t, &y);
                prop_assume!(d.is_finite() && d.abs() < 1e6);
                // The f64 reference itself carries rounding error: allow a relative 1e-9.
                let slack = 1e-9 * (1.0 + d.abs());
                prop_assert!(iv.lo() <= d + slack && d - slack <= iv.hi(), "{d} not in [{}, {}]", iv.lo(), iv.hi());
            }
        }

        #[test]
        fn exact_origin_value_agrees_with_f64(t in tree()) {
            let mut p = Pool::new();
            let id = build(&mut p, &t);
            if let Ok(q) = p.exact_at_origin(id) {
                let d = direct(&t, &[0.0; 3]);
                prop_assume!(d.is_finite());
                prop_assert!(close(q.to_f64().unwrap(), d, 1e-12), "exact {q} vs f64 {d}");
            }
        }
    }

    #[test]
    fn deviation_is_exactly_zero_at_the_origin_and_differentiates_as_its_shift() {
        // φ(w) = F(w* + w) − F(w*) with F = cos, w* = 1 (irrational values at the origin).
        let mut p = Pool::new();
        let w = p.var(0);
        let one = p.one();
        let sh = p.add(one, w);
        let f_sh = p.cos(sh);
        let f_b = p.cos(one);
        let phi = p.dev(f_sh, f_b);
        assert_eq!(p.exact_at_origin(phi).unwrap(), BigRational::zero());
        assert!(p.exact_at_origin(f_b).is_err());
        let d = p.deriv(phi, 0);
        assert!((p.eval_f64(d, &[0.0]) + 1f64.sin()).abs() < 1e-15);
        assert!((p.eval_f64(phi, &[0.5]) - (1.5f64.cos() - 1f64.cos())).abs() < 1e-15);
    }

    #[test]
    fn affinity_test() {
        let mut p = Pool::new();
        let (x, u) = (p.var(0), p.var(1));
        let sx = p.sin(x);
        let a = p.mul(sx, u);
        let b = p.add(a, x);
        assert!(is_affine_in(&p, b, &|k| k == 1));
        let su = p.sin(u);
        assert!(!is_affine_in(&p, su, &|k| k == 1));
        let uu = p.mul(u, u);
        assert!(!is_affine_in(&p, uu, &|k| k == 1));
        let d = p.div(x, u);
        assert!(!is_affine_in(&p, d, &|k| k == 1));
    }
}
