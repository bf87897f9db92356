//! An independent, second reading of the *exact* rules of certificates/README.md, used to
//! classify mutated certificates without asking the checker (issue 5).
//!
//! Shared by the mutation tests (`tests/mutation.rs`), the corpus replay
//! (`tests/fuzz_corpus.rs`) and the fuzz targets (`fuzz/fuzz_targets/*.rs`), which include
//! it with `#[path]`. It decides everything the format makes decidable in exact arithmetic:
//! the schema (fields, types, shapes), the header, every box against the query box derived
//! from the problem, symmetry, the supply decomposition R_i = Σ_p E_pᵀ Q_p E_p (or Q = R),
//! the drifts, the structure of every proof tree (complete, splits strictly inside, `T`/`H`
//! only where allowed, `T` only on leaves containing the origin), the network LMI rebuilt in
//! ℚ with its LDLᵀ pivots in the recorded order, and a few conditions that are exact for the
//! committed certificates: (C1) P − αI ≻ 0, (C3) for one-dimensional quadratic storage
//! (V = P b² > c on the face point b), (C4) in linearized mode, and (C4) in bounded mode at
//! w = 0 (where every coupling term is exactly 0). It does not evaluate interval leaf
//! methods and it does not check the linearized Jacobian tolerance: a certificate it passes
//! may still be rightly rejected by the checker, but a certificate it fails must be
//! rejected. It is never stricter than the format (ambiguities are read leniently).
#![allow(dead_code)]

use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::{One, Signed, Zero};
use serde_json::Value;

/// Exact rationals.
pub type Q = BigRational;
/// A dense exact matrix.
pub type Mat = Vec<Vec<Q>>;
/// An exact box.
pub type QBox = Vec<(Q, Q)>;

/// Why a certificate must be rejected.
#[derive(Debug, Clone, PartialEq)]
pub enum Reject {
    /// A rule of the format that is decidable exactly (schema, boxes, symmetry, supply
    /// decomposition, drifts, tree structure, recorded pivots, ...) is broken.
    Inconsistent(String),
    /// A condition is false by an exact computation (C1, C3 on a point face, C4, C5).
    Refuted(String),
}

impl std::fmt::Display for Reject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Reject::Inconsistent(m) => write!(f, "inconsistent: {m}"),
            Reject::Refuted(m) => write!(f, "refuted: {m}"),
        }
    }
}

fn inc<T>(m: impl Into<String>) -> Result<T, Reject> {
    Err(Reject::Inconsistent(m.into()))
}
fn refuted<T>(m: impl Into<String>) -> Result<T, Reject> {
    Err(Reject::Refuted(m.into()))
}

// ---------------------------------------------------------------------------------------
// Numbers

fn digits(s: &str) -> Option<BigInt> {
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    BigInt::parse_bytes(s.as_bytes(), 10)
}

/// A certificate number: `-`? then an integer, a decimal `D[.D][(e|E)[±]D]` or `p/q` (q > 0).
/// Exponents beyond ±1000 are refused (the checker documents the same limit).
pub fn parse_num(s: &str) -> Option<Q> {
    if s.len() > 2000 {
        return None;
    }
    let (neg, body) = match s.strip_prefix('-') {
        Some(r) => (true, r),
        None => (false, s),
    };
    let v = if let Some((p, q)) = body.split_once('/') {
        let (p, q) = (digits(p)?, digits(q)?);
        if q.is_zero() {
            return None;
        }
        Q::new(p, q)
    } else {
        let (mant, exp) = match body.find(['e', 'E']) {
            Some(i) => (&body[..i], Some(&body[i + 1..])),
            None => (body, None),
        };
        let (int, frac) = match mant.split_once('.') {
            Some((a, b)) if !b.is_empty() => (a, b),
            Some(_) => return None,
            None => (mant, ""),
        };
        digits(int)?;
        let m = digits(&format!("{int}{frac}"))?;
        let mut e: i64 = 0;
        if let Some(es) = exp {
            let (eneg, ed) = match (es.strip_prefix('-'), es.strip_prefix('+')) {
                (Some(r), _) => (true, r),
                (_, Some(r)) => (false, r),
                _ => (false, es),
            };
            if ed.len() > 4 {
                return None;
            }
            e = i64::try_from(digits(ed)?).ok()?;
            if e > 1000 {
                return None;
            }
            if eneg {
                e = -e;
            }
        }
        let e = e - frac.len() as i64;
        let ten = BigInt::from(10);
        if e >= 0 {
            Q::from_integer(m * num_traits::pow(ten, e as usize))
        } else {
            Q::new(m, num_traits::pow(ten, (-e) as usize))
        }
    };
    Some(if neg { -v } else { v })
}

/// Exact rational → `p/q` (or an integer) string.
pub fn fmt_q(q: &Q) -> String {
    if q.denom().is_one() {
        q.numer().to_string()
    } else {
        format!("{}/{}", q.numer(), q.denom())
    }
}

/// The same spelling with the last digit moved by one (`up`: the value increases). For
/// `p/q` the numerator moves by one; for an integer or decimal (with or without exponent)
/// the last mantissa digit.
pub fn nudge(s: &str, up: bool) -> Option<String> {
    parse_num(s)?;
    let one = BigInt::one();
    if let Some((p, q)) = s.split_once('/') {
        let n = BigInt::parse_bytes(p.as_bytes(), 10)?;
        let n = if up { n + one } else { n - one };
        return Some(format!("{n}/{q}"));
    }
    let (mant, exp) = match s.find(['e', 'E']) {
        Some(i) => (&s[..i], &s[i..]),
        None => (s, ""),
    };
    let (neg, body) = match mant.strip_prefix('-') {
        Some(r) => (true, r),
        None => (false, mant),
    };
    let (int, frac) = body.split_once('.').unwrap_or((body, ""));
    let mut n = BigInt::parse_bytes(format!("{int}{frac}").as_bytes(), 10)?;
    if neg {
        n = -n;
    }
    n = if up { n + one } else { n - one };
    let (neg, mut ds) = (n.is_negative(), n.abs().to_string());
    while ds.len() <= frac.len() {
        ds.insert(0, '0');
    }
    let cut = ds.len() - frac.len();
    let body = if frac.is_empty() {
        ds
    } else {
        format!("{}.{}", &ds[..cut], &ds[cut..])
    };
    Some(format!("{}{body}{exp}", if neg { "-" } else { "" }))
}

/// The sign flipped (`"-0"` for `"0"`).
pub fn flip(s: &str) -> String {
    match s.strip_prefix('-') {
        Some(r) => r.to_string(),
        None => format!("-{s}"),
    }
}

// ---------------------------------------------------------------------------------------
// JSON paths

/// One step of a JSON path.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Seg {
    /// An object key.
    K(String),
    /// An array index.
    I(usize),
}

/// A path from the certificate's root.
pub type JPath = Vec<Seg>;

/// `nodes[0].c2[1].tree[17]`.
pub fn show(p: &[Seg]) -> String {
    let mut s = String::new();
    for seg in p {
        match seg {
            Seg::K(k) if s.is_empty() => s.push_str(k),
            Seg::K(k) => {
                s.push('.');
                s.push_str(k);
            }
            Seg::I(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// The value at `p`.
pub fn get<'a>(v: &'a Value, p: &[Seg]) -> Option<&'a Value> {
    p.iter().try_fold(v, |v, s| match s {
        Seg::K(k) => v.get(k.as_str()),
        Seg::I(i) => v.get(*i),
    })
}

/// The value at `p`, mutably.
pub fn get_mut<'a>(v: &'a mut Value, p: &[Seg]) -> Option<&'a mut Value> {
    p.iter().try_fold(v, |v, s| match s {
        Seg::K(k) => v.get_mut(k.as_str()),
        Seg::I(i) => v.get_mut(*i),
    })
}

/// `p` extended by keys/indices.
pub fn join(p: &[Seg], more: &[Seg]) -> JPath {
    p.iter().chain(more).cloned().collect()
}

/// Shorthand for a key segment.
pub fn k(s: &str) -> Seg {
    Seg::K(s.to_string())
}

// ---------------------------------------------------------------------------------------
// The problem, as far as certificates need it

/// A node of the problem.
#[derive(Clone, Debug)]
pub struct PNode {
    /// Name.
    pub name: String,
    /// States, in order.
    pub states: Vec<String>,
    /// Primary inputs, in order.
    pub inputs: Vec<String>,
    /// Number of secondary inputs.
    pub n_sec: usize,
    /// Output j is exactly state j.
    pub y_is_x: bool,
    /// The domain D_i (exact rational bounds), in state order.
    pub domain: QBox,
    /// Raw `[parameters]`-level dynamics strings, in state order.
    pub dynamics: Vec<String>,
}

/// A coupling term.
#[derive(Clone, Debug)]
pub struct PTerm {
    /// Name.
    pub name: String,
    /// The node it feeds, and which of its inputs.
    pub node: usize,
    /// Input index within the node.
    pub input: usize,
    /// Arguments: (node, output index), in `args` order.
    pub args: Vec<(usize, usize)>,
    /// Argument names.
    pub arg_names: Vec<String>,
    /// The expression F.
    pub f: String,
}

/// What certificates need of a problem file.
#[derive(Clone, Debug)]
pub struct Prob {
    /// `name`.
    pub name: String,
    /// SHA-256 of the file's bytes, lowercase hex.
    pub sha: String,
    /// Nodes in order.
    pub nodes: Vec<PNode>,
    /// Coupling terms in order.
    pub terms: Vec<PTerm>,
    /// `[parameters]` as raw strings.
    pub params: Vec<(String, String)>,
}

fn toml_strs(v: Option<&toml::Value>) -> Vec<String> {
    v.and_then(|v| v.as_array())
        .map(|a| {
            a.iter()
                .filter_map(|x| x.as_str().map(str::to_string))
                .collect()
        })
        .unwrap_or_default()
}

impl Prob {
    /// Reads the parts of a (valid) problem file that certificates refer to. Domain bounds
    /// must be plain numbers (strings or integers); anything else is an error here.
    pub fn parse(text: &str) -> Result<Prob, String> {
        use sha2::{Digest, Sha256};
        let sha: String = Sha256::digest(text.as_bytes())
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        let t: toml::Value = toml::from_str(text).map_err(|e| e.to_string())?;
        let name = t
            .get("name")
            .and_then(|v| v.as_str())
            .ok_or("no name")?
            .to_string();
        let mut params = Vec::new();
        if let Some(ps) = t.get("parameters").and_then(|v| v.as_table()) {
            for (k, v) in ps {
                params.push((
                    k.clone(),
                    v.as_str()
                        .map(str::to_string)
                        .unwrap_or_else(|| v.to_string()),
                ));
            }
        }
        let mut nodes = Vec::new();
        for n in t.get("node").and_then(|v| v.as_array()).ok_or("no nodes")? {
            let states = toml_strs(n.get("states"));
            let outputs = toml_strs(n.get("outputs"));
            let out = n.get("output").and_then(|v| v.as_table());
            let y_is_x = outputs.len() == states.len()
                && outputs.iter().zip(&states).all(|(o, s)| {
                    out.and_then(|t| t.get(o))
                        .and_then(|v| v.as_str())
                        .map(str::trim)
                        == Some(s.as_str())
                });
            let dom = n
                .get("domain")
                .and_then(|v| v.as_table())
                .ok_or("no domain")?;
            let mut domain = Vec::new();
            for s in &states {
                let b = dom
                    .get(s)
                    .and_then(|v| v.as_array())
                    .ok_or("domain entry")?;
                let q = |v: &toml::Value| match v {
                    toml::Value::String(s) => parse_num(s.trim()),
                    toml::Value::Integer(i) => Some(Q::from_integer(BigInt::from(*i))),
                    _ => None,
                };
                let (Some(lo), Some(hi)) = (b.first().and_then(q), b.get(1).and_then(q)) else {
                    return Err(format!("domain of {s}: not a plain number"));
                };
                domain.push((lo, hi));
            }
            let dyn_t = n.get("dynamics").and_then(|v| v.as_table());
            let dynamics = states
                .iter()
                .map(|s| {
                    dyn_t
                        .and_then(|t| t.get(s))
                        .and_then(|v| v.as_str())
                        .unwrap_or("")
                        .to_string()
                })
                .collect();
            nodes.push(PNode {
                name: n
                    .get("name")
                    .and_then(|v| v.as_str())
                    .ok_or("node name")?
                    .to_string(),
                inputs: toml_strs(n.get("inputs")),
                n_sec: toml_strs(n.get("secondary")).len(),
                states,
                y_is_x,
                domain,
                dynamics,
            });
        }
        let mut terms = Vec::new();
        let empty = Vec::new();
        for c in t
            .get("coupling")
            .and_then(|v| v.as_array())
            .unwrap_or(&empty)
        {
            let feeds = c.get("feeds").and_then(|v| v.as_str()).ok_or("feeds")?;
            let (nn, inp) = feeds.rsplit_once('.').ok_or("feeds")?;
            let node = nodes
                .iter()
                .position(|n| n.name == nn)
                .ok_or("feeds node")?;
            let input = nodes[node]
                .inputs
                .iter()
                .position(|x| x == inp)
                .ok_or("feeds input")?;
            let mut args = Vec::new();
            let mut arg_names = Vec::new();
            for a in c.get("args").and_then(|v| v.as_array()).ok_or("args")? {
                let o = a.get("output").and_then(|v| v.as_str()).ok_or("output")?;
                let (an, ao) = o.rsplit_once('.').ok_or("output")?;
                let an = nodes.iter().position(|n| n.name == an).ok_or("arg node")?;
                let out_names = toml_strs(
                    t.get("node")
                        .and_then(|v| v.as_array())
                        .and_then(|v| v.get(an))
                        .and_then(|n| n.get("outputs")),
                );
                let ao = out_names.iter().position(|x| x == ao).ok_or("arg output")?;
                args.push((an, ao));
                arg_names.push(
                    a.get("name")
                        .and_then(|v| v.as_str())
                        .unwrap_or("")
                        .to_string(),
                );
            }
            terms.push(PTerm {
                name: c
                    .get("name")
                    .and_then(|v| v.as_str())
                    .ok_or("term name")?
                    .to_string(),
                node,
                input,
                args,
                arg_names,
                f: c.get("F")
                    .and_then(|v| v.as_str())
                    .unwrap_or("")
                    .to_string(),
            });
        }
        Ok(Prob {
            name,
            sha,
            nodes,
            terms,
            params,
        })
    }

    /// A parameter's raw string.
    pub fn param(&self, name: &str) -> Option<&str> {
        self.params
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }

    /// Terms feeding node i, in problem order.
    pub fn feeds(&self, i: usize) -> Vec<usize> {
        (0..self.terms.len())
            .filter(|&t| self.terms[t].node == i)
            .collect()
    }

    /// Nodes other than i read by these terms, increasing.
    pub fn nbrs(&self, i: usize, terms: &[usize]) -> Vec<usize> {
        let mut v: Vec<usize> = terms
            .iter()
            .flat_map(|&t| self.terms[t].args.iter().map(|a| a.0))
            .filter(|&k| k != i)
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// Offsets of each node's outputs in y, and n_y.
    pub fn yoff(&self) -> (Vec<usize>, usize) {
        let mut off = Vec::new();
        let mut n = 0;
        for nd in &self.nodes {
            off.push(n);
            n += nd.states.len();
        }
        (off, n)
    }

    /// Offsets of each node's inputs in the stacked input vector, and their number.
    pub fn uoff(&self) -> (Vec<usize>, usize) {
        let mut off = Vec::new();
        let mut n = 0;
        for nd in &self.nodes {
            off.push(n);
            n += nd.inputs.len();
        }
        (off, n)
    }
}

// ---------------------------------------------------------------------------------------
// Exact linear algebra

/// A dense copy of A[order, order] (missing entries of short rows as 0); `None` if `order`
/// does not index A.
fn permuted(a: &Mat, order: &[usize]) -> Option<Mat> {
    if order.iter().any(|&o| o >= a.len()) {
        return None;
    }
    Some(
        order
            .iter()
            .map(|&r| {
                order
                    .iter()
                    .map(|&c| a[r].get(c).cloned().unwrap_or_else(Q::zero))
                    .collect()
            })
            .collect(),
    )
}

/// LDLᵀ without pivoting of A[order, order]: the pivots, stopping after the first one that
/// is not > 0. `None` if `order` does not index A.
pub fn ldlt(a: &Mat, order: &[usize]) -> Option<Vec<Q>> {
    let n = order.len();
    let mut m = permuted(a, order)?;
    let mut piv = Vec::with_capacity(n);
    for kk in 0..n {
        let d = m[kk][kk].clone();
        piv.push(d.clone());
        if !d.is_positive() {
            break;
        }
        let (top, below) = m.split_at_mut(kk + 1);
        let prow = &top[kk];
        for row in below.iter_mut() {
            if row[kk].is_zero() {
                continue;
            }
            let f = &row[kk] / &d;
            for (x, pv) in row.iter_mut().zip(prow).skip(kk + 1) {
                if !pv.is_zero() {
                    *x -= &f * pv;
                }
            }
        }
    }
    Some(piv)
}

/// The rounded elimination of certificates/README.md ("Rounded elimination") on the grid
/// 2^-bits, in rationals on a dense copy: every entry rounded down to the grid, diagonals
/// lowered by one grid step per non-zero off-diagonal entry of the row (initially) and per
/// other updated row (each step), Schur updates rounded down. Stops after the first pivot
/// that is not > 0. `None` if `order` does not index A.
#[allow(clippy::needless_range_loop)] // dense index arithmetic, as the README states it
pub fn rounded_ldlt(a: &Mat, order: &[usize], bits: u32) -> Option<Vec<Q>> {
    let n = order.len();
    let g = Q::from_integer(BigInt::one() << bits);
    let down = |x: &Q| (x * &g).floor() / &g;
    let mut m = permuted(a, order)?;
    for i in 0..n {
        let nz = (0..n).filter(|&j| j != i && !m[i][j].is_zero()).count();
        for j in 0..n {
            m[i][j] = down(&m[i][j]);
        }
        m[i][i] -= Q::from_integer(BigInt::from(nz)) / &g;
    }
    let mut piv = Vec::with_capacity(n);
    for k in 0..n {
        let d = m[k][k].clone();
        piv.push(d.clone());
        if !d.is_positive() {
            break;
        }
        let rows: Vec<usize> = (k + 1..n).filter(|&i| !m[i][k].is_zero()).collect();
        for &i in &rows {
            for &j in &rows {
                let t = &m[i][k] * &m[j][k] / &d;
                m[i][j] = down(&(&m[i][j] - t));
            }
            m[i][i] -= Q::from_integer(BigInt::from(rows.len() - 1)) / &g;
        }
    }
    Some(piv)
}

fn zeros(r: usize, c: usize) -> Mat {
    vec![vec![Q::zero(); c]; r]
}

/// Φ += Sᵀ R S.
fn congruence(phi: &mut Mat, s: &Mat, r: &Mat) {
    for (a, sa) in s.iter().enumerate() {
        for (b, sb) in s.iter().enumerate() {
            let rab = &r[a][b];
            if rab.is_zero() {
                continue;
            }
            for (c1, x) in sa.iter().enumerate() {
                if x.is_zero() {
                    continue;
                }
                for (c2, y) in sb.iter().enumerate() {
                    if !y.is_zero() {
                        phi[c1][c2] += x * rab * y;
                    }
                }
            }
        }
    }
}

/// The data of one bounded-mode term that enters the LMI.
pub struct TermLmi {
    /// J_k.
    pub j: Vec<Q>,
    /// γ_k.
    pub gamma: Q,
    /// τ_k.
    pub tau: Q,
}

/// The LMI matrix A of certificates/README.md ("Network LMI"), from its ingredients.
/// `mode` is `exact`, `linearized` or `bounded`; `m` the linearized M; `b` the bounded terms.
pub fn lmi_matrix(
    p: &Prob,
    mode: &str,
    eps: &Q,
    supply: &[Mat],
    m: Option<&Mat>,
    b: Option<&[TermLmi]>,
) -> Mat {
    let (yoff, ny) = p.yoff();
    let (uoff, nu) = p.uoff();
    let bm: Option<Mat> = b.map(|b| {
        let mut mm = zeros(nu, ny);
        for (tb, t) in b.iter().zip(&p.terms) {
            for (jk, a) in tb.j.iter().zip(&t.args) {
                mm[uoff[t.node] + t.input][yoff[a.0] + a.1] += jk;
            }
        }
        mm
    });
    let mfull = if mode == "bounded" { bm.as_ref() } else { m };
    let mut phi = zeros(ny, ny);
    for (i, nd) in p.nodes.iter().enumerate() {
        let mut s: Mat = Vec::new();
        if mode == "exact" {
            for kk in p.nbrs(i, &p.feeds(i)) {
                for o in 0..p.nodes[kk].states.len() {
                    let mut r = vec![Q::zero(); ny];
                    r[yoff[kk] + o] = Q::one();
                    s.push(r);
                }
            }
        } else if let Some(mm) = mfull {
            s.extend(mm[uoff[i]..uoff[i] + nd.inputs.len()].iter().cloned());
        }
        for o in 0..nd.states.len() {
            let mut r = vec![Q::zero(); ny];
            r[yoff[i] + o] = Q::one();
            s.push(r);
        }
        congruence(&mut phi, &s, &supply[i]);
    }
    let (Some(b), Some(mm)) = (b, bm.as_ref()) else {
        for (j, row) in phi.iter_mut().enumerate() {
            for v in row.iter_mut() {
                *v = -v.clone();
            }
            row[j] -= eps;
        }
        return phi;
    };
    let kt = p.terms.len();
    let mut r11 = zeros(nu, nu);
    let mut r12 = zeros(nu, ny);
    for (i, nd) in p.nodes.iter().enumerate() {
        let mi = nd.inputs.len();
        for a in 0..mi {
            for c in 0..mi {
                r11[uoff[i] + a][uoff[i] + c] = supply[i][a][c].clone();
            }
            for o in 0..nd.states.len() {
                r12[uoff[i] + a][yoff[i] + o] = supply[i][a][mi + o].clone();
            }
        }
    }
    // N = R¹¹ M + R¹².
    let mut nmat = r12;
    for a in 0..nu {
        for col in 0..ny {
            for c in 0..nu {
                if !r11[a][c].is_zero() && !mm[c][col].is_zero() {
                    nmat[a][col] += &r11[a][c] * &mm[c][col];
                }
            }
        }
    }
    let inp: Vec<usize> = p.terms.iter().map(|t| uoff[t.node] + t.input).collect();
    let mut l = zeros(ny + kt, ny + kt);
    for j in 0..ny {
        for c in 0..ny {
            l[j][c] = phi[j][c].clone();
        }
        l[j][j] += eps;
    }
    for (kk, (tb, t)) in b.iter().zip(&p.terms).enumerate() {
        let tg = &tb.tau * &tb.gamma * &tb.gamma;
        for a in &t.args {
            l[yoff[a.0] + a.1][yoff[a.0] + a.1] += &tg;
        }
        for y in 0..ny {
            l[y][ny + kk] = nmat[inp[kk]][y].clone();
            l[ny + kk][y] = nmat[inp[kk]][y].clone();
        }
        for (k2, &i2) in inp.iter().enumerate() {
            l[ny + kk][ny + k2] = r11[inp[kk]][i2].clone();
        }
        l[ny + kk][ny + kk] -= &tb.tau;
    }
    for row in l.iter_mut() {
        for v in row.iter_mut() {
            *v = -v.clone();
        }
    }
    l
}

// ---------------------------------------------------------------------------------------
// Reading the certificate

fn obj<'a>(
    v: &'a Value,
    at: &str,
    req: &[&str],
    opt: &[&str],
) -> Result<&'a serde_json::Map<String, Value>, Reject> {
    let Some(o) = v.as_object() else {
        return inc(format!("{at}: not an object"));
    };
    for key in o.keys() {
        if !req.contains(&key.as_str()) && !opt.contains(&key.as_str()) {
            return inc(format!("{at}: unknown field {key}"));
        }
    }
    for r in req {
        if !o.contains_key(*r) {
            return inc(format!("{at}: missing field {r}"));
        }
    }
    Ok(o)
}

fn num(v: &Value, at: &str) -> Result<Q, Reject> {
    match v.as_str().and_then(parse_num) {
        Some(q) => Ok(q),
        None => inc(format!("{at}: not an exact number string")),
    }
}

fn arr<'a>(v: &'a Value, at: &str) -> Result<&'a Vec<Value>, Reject> {
    match v.as_array() {
        Some(a) => Ok(a),
        None => inc(format!("{at}: not an array")),
    }
}

/// M, dense rows or (format 3) `{"cols": n, "rows": [[[j, x], ...], ...]}` with each row's
/// columns strictly increasing and below n and no listed value 0; as a dense matrix.
fn m_mat(v: &Value, at: &str) -> Result<Mat, Reject> {
    if !v.is_object() {
        return mat(v, at);
    }
    let o = obj(v, at, &["cols", "rows"], &[])?;
    let Some(n) = o["cols"].as_u64().filter(|_| o["cols"].is_u64()) else {
        return inc(format!("{at}.cols: not an integer"));
    };
    if n > 1 << 20 {
        return inc(format!("{at}.cols: too large"));
    }
    let mut out = Vec::new();
    for (i, r) in arr(&o["rows"], at)?.iter().enumerate() {
        let mut row = vec![Q::zero(); n as usize];
        let mut last: Option<u64> = None;
        for (k, e) in arr(r, at)?.iter().enumerate() {
            let ek = format!("{at}.rows[{i}][{k}]");
            let pair = arr(e, &ek)?;
            let j = match pair.first().and_then(Value::as_u64) {
                Some(j)
                    if pair.len() == 2
                        && pair[0].is_u64()
                        && j < n
                        && last.is_none_or(|l| j > l) =>
                {
                    j
                }
                _ => {
                    return inc(format!(
                        "{ek}: not [column, value] with increasing columns below cols"
                    ))
                }
            };
            let x = num(&pair[1], &ek)?;
            if x.is_zero() {
                return inc(format!("{ek}: an entry 0"));
            }
            row[j as usize] = x;
            last = Some(j);
        }
        out.push(row);
    }
    Ok(out)
}

fn mat(v: &Value, at: &str) -> Result<Mat, Reject> {
    arr(v, at)?
        .iter()
        .enumerate()
        .map(|(i, r)| {
            arr(r, at)?
                .iter()
                .enumerate()
                .map(|(j, x)| num(x, &format!("{at}[{i}][{j}]")))
                .collect()
        })
        .collect()
}

fn shape(m: &Mat, r: usize, c: usize, at: &str) -> Result<(), Reject> {
    if m.len() != r || m.iter().any(|row| row.len() != c) {
        return inc(format!("{at}: not {r} x {c}"));
    }
    Ok(())
}

fn symmetric(m: &Mat, n: usize, at: &str) -> Result<(), Reject> {
    shape(m, n, n, at)?;
    for (i, row) in m.iter().enumerate() {
        for (j, v) in row.iter().enumerate().take(i) {
            if *v != m[j][i] {
                return inc(format!("{at}: not symmetric at ({i}, {j})"));
            }
        }
    }
    Ok(())
}

fn qbox(v: &Value, at: &str) -> Result<QBox, Reject> {
    arr(v, at)?
        .iter()
        .enumerate()
        .map(|(i, pr)| {
            let pr = arr(pr, at)?;
            if pr.len() != 2 {
                return inc(format!("{at}[{i}]: not a [lo, hi] pair"));
            }
            Ok((num(&pr[0], at)?, num(&pr[1], at)?))
        })
        .collect()
}

fn same_box(got: &QBox, want: &QBox, at: &str) -> Result<(), Reject> {
    if got != want {
        return inc(format!("{at}: box differs from the query box"));
    }
    Ok(())
}

/// Which leaf methods a tree may use: `taylor` `T`/`H` (c2 trees), `outside` `O` (format 2,
/// not c3 trees), `basis` `TB`/`HB` (format 2, c2 pieces with a basis).
#[derive(Clone, Copy)]
pub struct Leaves {
    /// T and H.
    pub taylor: bool,
    /// O.
    pub outside: bool,
    /// TB and HB.
    pub basis: bool,
}

/// Replays a proof tree structurally.
pub fn replay(root: &QBox, tree: &Value, leaves: Leaves, at: &str) -> Result<(), Reject> {
    let Leaves {
        taylor,
        outside,
        basis,
    } = leaves;
    let tree = arr(tree, at)?;
    let mut stack = vec![root.clone()];
    for (i, t) in tree.iter().enumerate() {
        let Some(t) = t.as_str() else {
            return inc(format!("{at}[{i}]: not a string"));
        };
        let Some(mut bx) = stack.pop() else {
            return inc(format!("{at}[{i}]: trailing entry"));
        };
        match t {
            "N" | "C" => {}
            "O" if outside => {}
            "O" => return inc(format!("{at}[{i}]: O not allowed here")),
            "H" if taylor => {}
            "HB" if basis => {}
            "T" if taylor => {
                if !bx.iter().all(|(l, h)| !l.is_positive() && !h.is_negative()) {
                    return inc(format!("{at}[{i}]: T leaf without the origin"));
                }
            }
            "TB" if basis => {
                if !bx.iter().all(|(l, h)| !l.is_positive() && !h.is_negative()) {
                    return inc(format!("{at}[{i}]: TB leaf without the origin"));
                }
            }
            "T" | "H" => return inc(format!("{at}[{i}]: T/H outside c2")),
            "TB" | "HB" => return inc(format!("{at}[{i}]: TB/HB without a basis")),
            _ => {
                let parts: Vec<&str> = t.split(' ').collect();
                let (j, pt) = match parts.as_slice() {
                    ["S", j, pt] => match (
                        j.parse::<usize>()
                            .ok()
                            .filter(|_| j.bytes().all(|b| b.is_ascii_digit())),
                        parse_num(pt),
                    ) {
                        (Some(j), Some(pt)) => (j, pt),
                        _ => return inc(format!("{at}[{i}]: bad split {t:?}")),
                    },
                    _ => return inc(format!("{at}[{i}]: bad entry {t:?}")),
                };
                let Some((lo, hi)) = bx.get(j).cloned() else {
                    return inc(format!("{at}[{i}]: split variable {j} out of range"));
                };
                if !(lo < pt && pt < hi) {
                    return inc(format!("{at}[{i}]: split point not strictly inside"));
                }
                let mut right = bx.clone();
                right[j].0 = pt.clone();
                bx[j].1 = pt;
                stack.push(right);
                stack.push(bx);
            }
        }
    }
    if !stack.is_empty() {
        return inc(format!("{at}: incomplete tree"));
    }
    Ok(())
}

/// Judges a certificate (parsed JSON) against a problem. `orig`, if given, is a certificate
/// known to pass (the unmutated one): proof trees whose box and tree are unchanged from it
/// at the same place are not replayed again.
pub fn judge(p: &Prob, c: &Value, orig: Option<&Value>) -> Result<(), Reject> {
    let top = obj(
        c,
        "certificate",
        &[
            "format_version",
            "problem",
            "mode",
            "scale",
            "level",
            "epsilon",
            "nodes",
            "lmi",
        ],
        &["bounded", "linearized", "meta"],
    )?;
    // Version 2 adds the leaf methods O, TB, HB and the pieces' optional `basis`; version 3
    // the sparse form of M.
    let version = match top["format_version"].as_u64() {
        Some(v @ 1..=3) if top["format_version"].is_u64() => v,
        _ => return inc("format_version is not the integer 1, 2 or 3"),
    };
    let v2 = version >= 2;
    let pr = obj(&top["problem"], "problem", &["name", "sha256"], &[])?;
    if pr["name"].as_str() != Some(p.name.as_str()) {
        return inc("problem.name");
    }
    if pr["sha256"].as_str() != Some(p.sha.as_str()) {
        return inc("problem.sha256");
    }
    let mode = match top["mode"].as_str() {
        Some(m @ ("exact" | "linearized" | "bounded")) => m,
        _ => return inc("mode"),
    };
    let s = num(&top["scale"], "scale")?;
    let level = num(&top["level"], "level")?;
    let eps = num(&top["epsilon"], "epsilon")?;
    if !(s.is_positive() && s <= Q::one()) {
        return inc("scale not in (0, 1]");
    }
    if !level.is_positive() {
        return inc("level not > 0");
    }
    if !eps.is_positive() {
        return inc("epsilon not > 0");
    }
    if top.contains_key("linearized") != (mode == "linearized")
        || top.contains_key("bounded") != (mode == "bounded")
    {
        return inc("linearized/bounded present iff the mode says so");
    }
    if let Some(m) = top.get("meta") {
        if !m.is_object() {
            return inc("meta is not an object");
        }
    }
    let nodes = arr(&top["nodes"], "nodes")?;
    if nodes.len() != p.nodes.len() {
        return inc("nodes: wrong count");
    }
    let (uoff, nu_all) = p.uoff();
    let (_, ny) = p.yoff();
    let xbox: Vec<QBox> = p
        .nodes
        .iter()
        .map(|n| n.domain.iter().map(|(l, h)| (l * &s, h * &s)).collect())
        .collect();
    let lin_m = match top.get("linearized") {
        Some(l) => {
            let l = obj(l, "linearized", &["M"], &[])?;
            if l["M"].is_object() && version < 3 {
                return inc("linearized.M: the sparse form needs format_version 3");
            }
            let m = m_mat(&l["M"], "linearized.M")?;
            shape(&m, nu_all, ny, "linearized.M")?;
            Some(m)
        }
        None => None,
    };
    let unchanged = |path: &[Seg]| match orig {
        Some(o) => {
            let bp = join(path, &[k("box")]);
            let tp = join(path, &[k("tree")]);
            get(o, &bp).is_some() && get(o, &bp) == get(c, &bp) && get(o, &tp) == get(c, &tp)
        }
        None => false,
    };
    // `kind`: 2 for c2 trees, 3 for c3, 4 for c4 and bounded-term trees.
    let prove = |path: JPath, want: &QBox, kind: u8| -> Result<(), Reject> {
        let at = show(&path);
        let v = get(c, &path).expect("path exists");
        let o = obj(
            v,
            &at,
            &["box", "tree"],
            &["terms", "drift", "Q", "name", "J", "gamma", "tau", "basis"],
        )?;
        same_box(&qbox(&o["box"], &at)?, want, &at)?;
        let has_basis = o.contains_key("basis");
        if has_basis {
            if !v2 || kind != 2 {
                return inc(format!("{at}: basis only in c2 pieces of format 2"));
            }
            let b = mat(&o["basis"], &format!("{at}.basis"))?;
            shape(&b, want.len(), want.len(), &format!("{at}.basis"))?;
        }
        if unchanged(&path) {
            return Ok(());
        }
        let leaves = Leaves {
            taylor: kind == 2,
            outside: v2 && kind != 3,
            basis: v2 && has_basis,
        };
        replay(want, &o["tree"], leaves, &format!("{at}.tree"))
    };
    let mut supplies = Vec::new();
    for (i, (nv, nd)) in nodes.iter().zip(&p.nodes).enumerate() {
        let at = format!("nodes[{i}]");
        let np = vec![k("nodes"), Seg::I(i)];
        let n = obj(
            nv,
            &at,
            &[
                "name", "storage", "alpha", "gain", "supply", "c2", "c3", "c4",
            ],
            &["input_box"],
        )?;
        if n["name"].as_str() != Some(nd.name.as_str()) {
            return inc(format!("{at}.name"));
        }
        if !nd.y_is_x {
            return inc(format!("{at}: the problem's outputs are not the states"));
        }
        let d = nd.states.len();
        let st = obj(
            &n["storage"],
            &format!("{at}.storage"),
            &["type", "P"],
            &["W1", "W2"],
        )?;
        let pm = mat(&st["P"], &format!("{at}.storage.P"))?;
        symmetric(&pm, d, &format!("{at}.storage.P"))?;
        let quadratic = match (st["type"].as_str(), st.get("W1"), st.get("W2")) {
            (Some("quadratic"), None, None) => true,
            (Some("neural"), Some(w1), Some(w2)) => {
                let w1 = mat(w1, &format!("{at}.storage.W1"))?;
                let w2 = mat(w2, &format!("{at}.storage.W2"))?;
                if w1.is_empty() || w2.is_empty() {
                    return inc(format!("{at}.storage: empty W"));
                }
                shape(&w1, w1.len(), d, "W1")?;
                shape(&w2, w2.len(), w1.len(), "W2")?;
                false
            }
            _ => return inc(format!("{at}.storage")),
        };
        let alpha = num(&n["alpha"], &format!("{at}.alpha"))?;
        if !alpha.is_positive() {
            return inc(format!("{at}.alpha not > 0"));
        }
        let mut shifted = pm.clone();
        for (j, row) in shifted.iter_mut().enumerate() {
            row[j] -= &alpha;
        }
        let order: Vec<usize> = (0..d).collect();
        if ldlt(&shifted, &order).is_some_and(|pv| pv.iter().any(|x| !x.is_positive())) {
            return refuted(format!("{at}: (C1) P - alpha I is not positive definite"));
        }
        shape(
            &mat(&n["gain"], &format!("{at}.gain"))?,
            nd.n_sec,
            d,
            &format!("{at}.gain"),
        )?;
        let feeds = p.feeds(i);
        let nb = p.nbrs(i, &feeds);
        let nu = if mode == "exact" {
            nb.iter().map(|&kk| p.nodes[kk].states.len()).sum()
        } else {
            nd.inputs.len()
        };
        let supply = mat(&n["supply"], &format!("{at}.supply"))?;
        symmetric(&supply, nu + d, &format!("{at}.supply"))?;
        let ubox: QBox = match (mode, n.get("input_box")) {
            ("exact", None) => nb.iter().flat_map(|&kk| xbox[kk].clone()).collect(),
            ("exact", Some(_)) => return inc(format!("{at}.input_box in exact mode")),
            (_, None) => return inc(format!("{at}.input_box missing")),
            (_, Some(b)) => {
                let b = qbox(b, &format!("{at}.input_box"))?;
                if b.len() != nd.inputs.len() || b.iter().any(|(l, h)| l > h) {
                    return inc(format!("{at}.input_box"));
                }
                b
            }
        };
        // (C2)
        let c2 = arr(&n["c2"], &format!("{at}.c2"))?;
        if c2.is_empty() {
            return inc(format!("{at}.c2 empty"));
        }
        let mut all = Vec::new();
        let mut used = Vec::new();
        let mut sum = Q::zero();
        for (kk, pc) in c2.iter().enumerate() {
            let a = format!("{at}.c2[{kk}]");
            let o = obj(pc, &a, &["terms", "drift", "Q", "box", "tree"], &["basis"])?;
            let mut ts = Vec::new();
            for t in arr(&o["terms"], &a)? {
                let Some(t) = t
                    .as_str()
                    .and_then(|t| p.terms.iter().position(|x| x.name == t))
                else {
                    return inc(format!("{a}.terms: unknown"));
                };
                if p.terms[t].node != i || all.contains(&t) {
                    return inc(format!("{a}.terms: not feeding the node, or twice"));
                }
                all.push(t);
                ts.push(t);
            }
            let w = num(&o["drift"], &format!("{a}.drift"))?;
            if w.is_negative() {
                return inc(format!("{a}.drift < 0"));
            }
            sum += w;
            used.push(ts);
        }
        if feeds.iter().any(|t| !all.contains(t)) {
            return inc(format!("{at}.c2: a term is in no piece"));
        }
        if !sum.is_one() {
            return inc(format!("{at}.c2: drifts do not sum to 1"));
        }
        if mode != "exact" {
            if c2.len() != 1 {
                return inc(format!("{at}.c2: one piece in this mode"));
            }
            if mat(&c2[0]["Q"], "Q")? != supply {
                return inc(format!("{at}.c2[0].Q differs from the supply"));
            }
            let want: QBox = ubox.iter().chain(&xbox[i]).cloned().collect();
            prove(join(&np, &[k("c2"), Seg::I(0)]), &want, 2)?;
        } else {
            let mut rsum = zeros(nu + d, nu + d);
            for (kk, ts) in used.iter().enumerate() {
                let a = format!("{at}.c2[{kk}]");
                let npc = p.nbrs(i, ts);
                let nup: usize = npc.iter().map(|&m| p.nodes[m].states.len()).sum();
                let qm = mat(&c2[kk]["Q"], &format!("{a}.Q"))?;
                symmetric(&qm, nup + d, &format!("{a}.Q"))?;
                let mut emap = Vec::new();
                for &m in &npc {
                    let off: usize = nb
                        .iter()
                        .take_while(|&&x| x != m)
                        .map(|&x| p.nodes[x].states.len())
                        .sum();
                    emap.extend(off..off + p.nodes[m].states.len());
                }
                emap.extend(nu..nu + d);
                for (r, row) in qm.iter().enumerate() {
                    for (cc, v) in row.iter().enumerate() {
                        rsum[emap[r]][emap[cc]] += v;
                    }
                }
                let want: QBox = npc
                    .iter()
                    .flat_map(|&m| xbox[m].clone())
                    .chain(xbox[i].clone())
                    .collect();
                prove(join(&np, &[k("c2"), Seg::I(kk)]), &want, 2)?;
            }
            if rsum != supply {
                return inc(format!("{at}.supply is not the sum of the pieces"));
            }
        }
        // (C3)
        let c3 = arr(&n["c3"], &format!("{at}.c3"))?;
        if c3.len() != 2 * d {
            return inc(format!("{at}.c3 count"));
        }
        for kk in 0..2 * d {
            let mut face = xbox[i].clone();
            let b = if kk % 2 == 0 {
                face[kk / 2].0.clone()
            } else {
                face[kk / 2].1.clone()
            };
            face[kk / 2] = (b.clone(), b.clone());
            obj(&c3[kk], &format!("{at}.c3[{kk}]"), &["box", "tree"], &[])?;
            prove(join(&np, &[k("c3"), Seg::I(kk)]), &face, 3)?;
            if quadratic && d == 1 && &pm[0][0] * &b * &b <= level {
                return refuted(format!(
                    "{at}.c3[{kk}]: (C3) V = P b^2 <= c on the face point"
                ));
            }
        }
        // (C4)
        let c4 = arr(&n["c4"], &format!("{at}.c4"))?;
        match mode {
            "exact" | "linearized" if !c4.is_empty() => return inc(format!("{at}.c4 not empty")),
            "exact" => {}
            "linearized" => {
                let m = lin_m.as_ref().expect("checked above");
                let ys: Vec<&(Q, Q)> = xbox.iter().flatten().collect();
                for (j, u) in ubox.iter().enumerate() {
                    let (mut lo, mut hi) = (Q::zero(), Q::zero());
                    for (mk, (a, b)) in m[uoff[i] + j].iter().zip(&ys) {
                        let (x, y) = (mk * a, mk * b);
                        if x <= y {
                            lo += x;
                            hi += y;
                        } else {
                            lo += y;
                            hi += x;
                        }
                    }
                    if lo < u.0 || hi > u.1 {
                        return refuted(format!("{at}: (C4) M y leaves input_box[{j}]"));
                    }
                }
            }
            _ => {
                if c4.len() != 2 * nd.inputs.len() {
                    return inc(format!("{at}.c4 count"));
                }
                for (j, u) in ubox.iter().enumerate() {
                    let mut outs: Vec<(usize, usize)> = feeds
                        .iter()
                        .filter(|&&t| p.terms[t].input == j)
                        .flat_map(|&t| p.terms[t].args.clone())
                        .collect();
                    outs.sort_unstable();
                    outs.dedup();
                    let want: QBox = outs.iter().map(|&(m, o)| xbox[m][o].clone()).collect();
                    for sd in 0..2 {
                        obj(&c4[2 * j + sd], &format!("{at}.c4"), &["box", "tree"], &[])?;
                        prove(join(&np, &[k("c4"), Seg::I(2 * j + sd)]), &want, 4)?;
                    }
                    // Every coupling term is exactly 0 at w = 0, which lies in the box.
                    if u.1.is_negative() || u.0.is_positive() {
                        return refuted(format!(
                            "{at}: (C4) input_box[{j}] excludes the value 0 at w = 0"
                        ));
                    }
                }
            }
        }
        supplies.push(supply);
    }
    // Bounded: (C6) entries.
    let mut tl = Vec::new();
    if let Some(b) = top.get("bounded") {
        let b = obj(b, "bounded", &["terms"], &[])?;
        let ts = arr(&b["terms"], "bounded.terms")?;
        if ts.len() != p.terms.len() {
            return inc("bounded.terms count");
        }
        for (kk, (tv, t)) in ts.iter().zip(&p.terms).enumerate() {
            let at = format!("bounded.terms[{kk}]");
            let o = obj(tv, &at, &["name", "J", "gamma", "tau", "box", "tree"], &[])?;
            if o["name"].as_str() != Some(t.name.as_str()) {
                return inc(format!("{at}.name"));
            }
            let j: Vec<Q> = arr(&o["J"], &at)?
                .iter()
                .map(|x| num(x, &at))
                .collect::<Result<_, _>>()?;
            if j.len() != t.args.len() {
                return inc(format!("{at}.J length"));
            }
            let gamma = num(&o["gamma"], &at)?;
            let tau = num(&o["tau"], &at)?;
            if gamma.is_negative() || tau.is_negative() {
                return inc(format!("{at}: gamma or tau < 0"));
            }
            let want: QBox = t
                .args
                .iter()
                .map(|&(m, out)| xbox[m][out].clone())
                .collect();
            prove(vec![k("bounded"), k("terms"), Seg::I(kk)], &want, 4)?;
            tl.push(TermLmi { j, gamma, tau });
        }
    }
    // (C5)
    let lmi = obj(&top["lmi"], "lmi", &["order", "pivots"], &["frac_bits"])?;
    let frac_bits = match lmi.get("frac_bits") {
        None => None,
        Some(b) => match b.as_u64() {
            Some(b) if (1..=1024).contains(&b) => Some(b as u32),
            _ => return inc("lmi.frac_bits is not an integer in 1..=1024"),
        },
    };
    // The LMI's ingredients unchanged from a certificate known to pass: nothing to redo.
    if let Some(o) = orig {
        let same = |key: &str| o.get(key) == c.get(key);
        let supplies_same = (0..p.nodes.len()).all(|n| {
            o["nodes"].get(n).map(|x| &x["supply"]) == c["nodes"].get(n).map(|x| &x["supply"])
        });
        let terms_same = (0..p.terms.len()).all(|t| {
            let (a, b) = (&o["bounded"]["terms"][t], &c["bounded"]["terms"][t]);
            a["J"] == b["J"] && a["gamma"] == b["gamma"] && a["tau"] == b["tau"]
        });
        if ["mode", "epsilon", "linearized", "lmi"]
            .iter()
            .all(|k| same(k))
            && supplies_same
            && terms_same
        {
            return Ok(());
        }
    }
    let a = lmi_matrix(
        p,
        mode,
        &eps,
        &supplies,
        lin_m.as_ref(),
        top.get("bounded").map(|_| tl.as_slice()),
    );
    let n = a.len();
    let order = arr(&lmi["order"], "lmi.order")?;
    let mut seen = vec![false; n];
    let mut ord = Vec::new();
    for o in order {
        match o.as_u64().map(|x| x as usize) {
            Some(x) if o.is_u64() && x < n && !seen[x] => {
                seen[x] = true;
                ord.push(x);
            }
            _ => return inc("lmi.order is not a permutation"),
        }
    }
    if ord.len() != n {
        return inc("lmi.order length");
    }
    let rec: Vec<Q> = arr(&lmi["pivots"], "lmi.pivots")?
        .iter()
        .map(|x| num(x, "lmi.pivots"))
        .collect::<Result<_, _>>()?;
    if rec.len() != n {
        return inc("lmi.pivots length");
    }
    let piv = match frac_bits {
        Some(b) => rounded_ldlt(&a, &ord, b),
        None => ldlt(&a, &ord),
    }
    .expect("order indexes A");
    if let Some(kk) = piv.iter().position(|d| !d.is_positive()) {
        return refuted(format!("(C5) LDLT pivot {kk} is not > 0"));
    }
    if piv != rec {
        return inc("lmi.pivots differ from the recomputed ones");
    }
    Ok(())
}

/// The exact LDLᵀ pivots the certificate's LMI has in its recorded order, with every
/// pivot recomputed from the certificate's own data (used to build mutations that change
/// an LMI ingredient and re-record the pivots). `None` if the data does not fit the problem.
pub fn recompute_pivots(p: &Prob, c: &Value) -> Option<Vec<Q>> {
    let mode = c["mode"].as_str()?;
    let eps = parse_num(c["epsilon"].as_str()?)?;
    let nodes = c["nodes"].as_array()?;
    let supplies: Vec<Mat> = nodes
        .iter()
        .map(|n| mat(&n["supply"], "").ok())
        .collect::<Option<_>>()?;
    let m = c.get("linearized").and_then(|l| m_mat(&l["M"], "").ok());
    let tl: Option<Vec<TermLmi>> = c.get("bounded").map(|b| {
        b["terms"]
            .as_array()
            .map(|ts| {
                ts.iter()
                    .filter_map(|t| {
                        Some(TermLmi {
                            j: t["J"]
                                .as_array()?
                                .iter()
                                .filter_map(|x| x.as_str().and_then(parse_num))
                                .collect(),
                            gamma: parse_num(t["gamma"].as_str()?)?,
                            tau: parse_num(t["tau"].as_str()?)?,
                        })
                    })
                    .collect()
            })
            .unwrap_or_default()
    });
    let a = lmi_matrix(p, mode, &eps, &supplies, m.as_ref(), tl.as_deref());
    let order: Vec<usize> = c["lmi"]["order"]
        .as_array()?
        .iter()
        .map(|o| o.as_u64().map(|x| x as usize))
        .collect::<Option<_>>()?;
    match c["lmi"].get("frac_bits") {
        Some(b) => rounded_ldlt(&a, &order, u32::try_from(b.as_u64()?).ok()?),
        None => ldlt(&a, &order),
    }
}

/// Writes `pivots` into the certificate's `lmi.pivots`, padding with `"1"` after a pivot
/// that is not > 0 (so the array keeps its length).
pub fn set_pivots(c: &mut Value, pivots: &[Q]) {
    let n = c["lmi"]["order"].as_array().map_or(0, Vec::len);
    let mut v: Vec<Value> = pivots.iter().map(|q| Value::String(fmt_q(q))).collect();
    while v.len() < n {
        v.push(Value::String("1".into()));
    }
    c["lmi"]["pivots"] = Value::Array(v);
}
