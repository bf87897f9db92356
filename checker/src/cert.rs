//! Certificate domain types, and `interp_*`: wire → exact values. A failure here is a
//! malformed certificate (exit 2) and names the JSON field.

use crate::fail_if;
use crate::num::{parse_q, Q};
use crate::wire::*;
use num_traits::Zero;
use std::collections::BTreeMap;

/// Interconnection mode (docs/design.md §3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mode {
    /// u_i = neighbours' outputs; the true network.
    Exact,
    /// u = M y; only the linearised network.
    Linearized,
    /// u = c(y) bounded around M y; the true network.
    Bounded,
}

/// A dense exact matrix (dimensions are checked against the problem later).
pub type Mat = Vec<Vec<Q>>;
/// An exact box.
pub type QBox = Vec<(Q, Q)>;
/// linearized.M by rows: each row's length as written (checked against the problem later) and
/// its non-zero entries by column.
pub type RowsM = Vec<(usize, BTreeMap<usize, Q>)>;

/// A leaf method.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// `N`
    Natural,
    /// `C`
    Centered,
    /// `T`
    Taylor2,
    /// `H`: taylor2 with the Hessian enclosed over hull(leaf ∪ {0}), on any c2 leaf.
    HullTaylor2,
    /// `TB`: taylor2 with the Hessian of G(Bw) (the piece's basis B), format 2.
    TaylorBasis,
    /// `HB`: hull-taylor2 with the Hessian of G(Bw), format 2.
    HullTaylorBasis,
    /// `O`: outside, Σ_{k∈K} V_k > c on the leaf, format 2.
    Outside,
}

/// One preorder tree entry.
#[derive(Clone, Debug)]
pub enum Token {
    /// `S j p`.
    Split(usize, Box<Q>),
    /// A leaf.
    Leaf(Method),
}

/// A query box and its tree.
#[derive(Debug)]
pub struct Proof {
    /// The box as written.
    pub bx: QBox,
    /// The tree entries.
    pub tree: Vec<Token>,
}

/// V_i.
#[derive(Debug)]
pub enum Storage {
    /// xᵀPx.
    Quadratic {
        /// P
        p: Mat,
    },
    /// |W2 tanh(W1 x)|² + xᵀPx.
    Neural {
        /// W1
        w1: Mat,
        /// W2
        w2: Mat,
        /// P
        p: Mat,
    },
}

impl Storage {
    /// The P matrix.
    pub fn p(&self) -> &Mat {
        match self {
            Storage::Quadratic { p } | Storage::Neural { p, .. } => p,
        }
    }
    /// V(x), for messages and the claim.
    pub fn formula(&self) -> &'static str {
        ["x^T P x", "|W2 tanh(W1 x)|^2 + x^T P x"][matches!(self, Storage::Neural { .. }) as usize]
    }
}

/// A (C2) piece.
#[derive(Debug)]
pub struct Piece {
    /// Term names.
    pub terms: Vec<String>,
    /// w_p.
    pub drift: Q,
    /// Q_p.
    pub q: Mat,
    /// Box and tree.
    pub proof: Proof,
    /// The basis B of its `TB`/`HB` leaves (format 2).
    pub basis: Option<Mat>,
}

/// Per-node certificate data.
#[derive(Debug)]
pub struct NodeCert {
    /// Name.
    pub name: String,
    /// V_i.
    pub storage: Storage,
    /// α_i.
    pub alpha: Q,
    /// K_i.
    pub gain: Mat,
    /// R_i.
    pub supply: Mat,
    /// U_i.
    pub input_box: Option<QBox>,
    /// (C2).
    pub c2: Vec<Piece>,
    /// (C3).
    pub c3: Vec<Proof>,
    /// (C4).
    pub c4: Vec<Proof>,
}

/// A (C6) entry.
#[derive(Debug)]
pub struct TermBound {
    /// Term name.
    pub name: String,
    /// J_k.
    pub j: Vec<Q>,
    /// γ_k.
    pub gamma: Q,
    /// τ_k.
    pub tau: Q,
    /// W_k and tree.
    pub proof: Proof,
}

/// A whole certificate, numbers exact.
#[derive(Debug)]
pub struct Cert {
    /// problem.name.
    pub problem_name: String,
    /// problem.sha256.
    pub sha256: String,
    /// mode.
    pub mode: Mode,
    /// s.
    pub scale: Q,
    /// c.
    pub level: Q,
    /// ε.
    pub epsilon: Q,
    /// Nodes.
    pub nodes: Vec<NodeCert>,
    /// linearized.M.
    pub lin_m: Option<RowsM>,
    /// bounded.terms.
    pub bounded: Option<Vec<TermBound>>,
    /// lmi.order.
    pub order: Vec<u64>,
    /// lmi.pivots.
    pub pivots: Vec<Q>,
    /// lmi.frac_bits (rounded elimination).
    pub frac_bits: Option<u64>,
    /// A central certificate's own parts (then `nodes`, `order`, `pivots` are empty, s = 1).
    pub central: Option<Central>,
}

/// The parts of a central certificate (`"kind": "central"`) beyond the shared header.
#[derive(Debug)]
pub struct Central {
    /// V over the stacked state x: xᵀPx, or |W2 tanh(W1 x)|² + xᵀPx.
    pub storage: Storage,
    /// α.
    pub alpha: Q,
    /// K, n_v × n.
    pub gain: Mat,
    /// (Z2): box and tree.
    pub decrease: Proof,
    /// The basis B of its `TB`/`HB` leaves.
    pub basis: Option<Mat>,
    /// (Z3'): the face trees (neural storage); `None`: (Z3) exactly (quadratic).
    pub containment: Option<Vec<Proof>>,
}

fn num(s: WNum, at: &str) -> Result<Q, String> {
    s.0.map_err(|e| format!("{at}: {e}"))
}
fn mat(m: WMat, at: &str) -> Result<Mat, String> {
    let row = |(i, r): (usize, Vec<WNum>)| r.into_iter().enumerate().map(|(j, x)| num(x, &format!("{at}[{i}][{j}]"))).collect();
    m.into_iter().enumerate().map(row).collect()
}
/// M's rows as (length, non-zero entries). The sparse form (format 3) lists each row's entries
/// with increasing columns below `cols`, none of them 0, so each entry of M is listed once.
fn rows_m(m: WM, version: u64) -> Result<RowsM, String> {
    let s = match m {
        WM::Dense(m) => {
            return m.into_iter().enumerate().map(|(i, r)| r.0.map_err(|(j, e)| format!("linearized.M[{i}][{j}]: {e}"))).collect()
        }
        WM::Sparse(s) => s,
    };
    fail_if(version < 3, || format!("linearized.M: the sparse form {{cols, rows}} needs format_version 3, got {version}"))?;
    let row = |(i, r): (usize, Vec<(u64, WNum)>)| {
        let mut out = BTreeMap::new();
        for (k, (j, x)) in r.into_iter().enumerate() {
            let at = format!("linearized.M.rows[{i}][{k}]");
            fail_if(j >= s.cols, || format!("{at}: column {j} is not below cols = {}", s.cols))?;
            let after = |(&l, _): (&usize, _)| j as usize <= l;
            fail_if(out.last_key_value().is_some_and(after), || format!("{at}: column {j} does not come after the previous entry's"))?;
            let x = num(x, &at)?;
            fail_if(x.is_zero(), || format!("{at}: an entry 0 (zeros are not listed)"))?;
            out.insert(j as usize, x);
        }
        Ok((s.cols as usize, out))
    };
    s.rows.into_iter().enumerate().map(row).collect()
}
fn qbox(b: WBox, at: &str) -> Result<QBox, String> {
    b.into_iter().enumerate().map(|(i, (l, h))| Ok((num(l, &format!("{at}[{i}][0]"))?, num(h, &format!("{at}[{i}][1]"))?))).collect()
}

/// A storage function (`at`: `storage` or `nodes[i].storage`), P read first.
fn storage(s: WStorage, at: &str) -> Result<Storage, String> {
    let p = mat(s.p, &format!("{at}.P"))?;
    match (s.kind.as_str(), s.w1, s.w2) {
        ("quadratic", None, None) => Ok(Storage::Quadratic { p }),
        ("neural", Some(w1), Some(w2)) => Ok(Storage::Neural { w1: mat(w1, &format!("{at}.W1"))?, w2: mat(w2, &format!("{at}.W2"))?, p }),
        ("quadratic" | "neural", _, _) => Err(format!("{at}: a quadratic storage has only P; a neural one has W1, W2 and P")),
        (k, _, _) => Err(format!("{at}.type: unknown type {k:?}")),
    }
}

/// Parses one tree entry: `S j p`, `N`, `C`, `T`, `H`, `TB`, `HB` or `O`.
pub fn interp_token(t: &str) -> Result<Token, String> {
    use Method::*;
    if let Some(k) = ["N", "C", "T", "H", "TB", "HB", "O"].iter().position(|&m| m == t) {
        return Ok(Token::Leaf([Natural, Centered, Taylor2, HullTaylor2, TaylorBasis, HullTaylorBasis, Outside][k]));
    }
    let parts: Vec<&str> = t.split(' ').collect();
    match parts.as_slice() {
        ["S", j, p] if !j.is_empty() && j.len() <= 9 && j.bytes().all(|b| b.is_ascii_digit()) => {
            let j = j.parse::<usize>().map_err(|e| e.to_string())?;
            Ok(Token::Split(j, Box::new(parse_q(p)?)))
        }
        _ => Err(format!(
            "bad tree entry {:?} (expected \"S j p\", \"N\", \"C\", \"T\", \"H\", \"TB\", \"HB\" or \"O\")",
            t.chars().take(60).collect::<String>()
        )),
    }
}

/// A tree entry that format version 1 does not have (`TB`, `HB`, `O`).
fn v2_only(t: &Token) -> bool {
    matches!(t, Token::Leaf(Method::TaylorBasis | Method::HullTaylorBasis | Method::Outside))
}

fn proof(b: WBox, tree: WTree, at: &str, v1: bool) -> Result<Proof, String> {
    if let Some((i, e)) = tree.bad {
        return Err(format!("{at}.tree[{i}]: {e}"));
    }
    if let Some(i) = tree.toks.iter().position(|t| v1 && v2_only(t)) {
        return Err(format!("{at}.tree[{i}]: leaf methods TB, HB and O need format_version 2"));
    }
    Ok(Proof { bx: qbox(b, &format!("{at}.box"))?, tree: tree.toks })
}

/// The checks of the top level both kinds share: `format_version` (2 or 3 for a central
/// certificate), `problem.sha256`'s form, and `mode` (not `bounded` for a central one).
fn header(version: u64, sha: &str, mode: &str, central: bool) -> Result<Mode, String> {
    if !matches!(version, 1..=3) || (central && version == 1) {
        let want = if central { "2 or 3 (a central certificate)" } else { "1, 2 or 3" };
        return Err(format!("format_version: expected {want}, got {version}"));
    }
    if sha.len() != 64 || !sha.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b)) {
        return Err("problem.sha256: expected 64 lowercase hex digits".into());
    }
    match (mode, central) {
        ("exact", _) => Ok(Mode::Exact),
        ("linearized", _) => Ok(Mode::Linearized),
        ("bounded", false) => Ok(Mode::Bounded),
        (m, false) => Err(format!("mode: unknown mode {m:?} (expected exact, linearized or bounded)")),
        (m, true) => Err(format!("mode: {m:?} is not a mode of central certificates (expected exact or linearized)")),
    }
}

/// Wire → domain, either kind.
pub fn interp(w: WDoc) -> Result<Cert, String> {
    match w {
        WDoc::Compositional(w) => interp_cert(w),
        WDoc::Central(w) => interp_central(w),
    }
}

/// A central certificate, wire → domain (a [`Cert`] with `central` set). Errors name the
/// JSON field.
pub fn interp_central(w: WCentral) -> Result<Cert, String> {
    let mode = header(w.format_version, &w.problem.sha256, &w.mode, true)?;
    let (storage, d) = (storage(w.storage.0, "storage")?, w.decrease.0);
    let containment = match (&storage, w.containment) {
        (Storage::Neural { .. }, None) => return Err("containment: required with a neural storage ((Z3') trees, one per face of D)".into()),
        (Storage::Quadratic { .. }, Some(_)) => return Err("containment: must be absent with a quadratic storage ((Z3) is exact)".into()),
        (_, c) => c.map(|v| v.into_iter().enumerate().map(|(k, p)| proof(p.0.bx, p.0.tree, &format!("containment[{k}]"), false)).collect()),
    };
    let central = Central {
        storage,
        alpha: num(w.alpha, "alpha")?,
        gain: mat(w.gain, "gain")?,
        decrease: proof(d.bx, d.tree, "decrease", false)?,
        basis: d.basis.map(|b| mat(b, "decrease.basis")).transpose()?,
        containment: containment.transpose()?,
    };
    Ok(Cert {
        problem_name: w.problem.0.name,
        sha256: w.problem.0.sha256,
        mode,
        scale: Q::from_integer(1.into()),
        level: num(w.level, "level")?,
        epsilon: num(w.epsilon, "epsilon")?,
        nodes: Vec::new(),
        lin_m: w.linearized.map(|l| rows_m(l.0.m, w.format_version)).transpose()?,
        bounded: None,
        order: Vec::new(),
        pivots: Vec::new(),
        frac_bits: None,
        central: Some(central),
    })
}

/// Wire → domain (consuming the wire form, so no number is held twice). Errors name the
/// JSON field.
pub fn interp_cert(w: WCert) -> Result<Cert, String> {
    let mode = header(w.format_version, &w.problem.sha256, &w.mode, false)?;
    let v1 = w.format_version == 1;
    let mut nodes = Vec::new();
    for (i, n) in w.nodes.into_iter().enumerate() {
        let n = n.0;
        let at = format!("nodes[{i}]");
        let storage = storage(n.storage.0, &format!("{at}.storage"))?;
        let piece = |k: usize, pc: Obj<WPiece>| {
            let (pc, a) = (pc.0, format!("{at}.c2[{k}]"));
            let (drift, q) = (num(pc.drift, &format!("{a}.drift"))?, mat(pc.q, &format!("{a}.Q"))?);
            fail_if(v1 && pc.basis.is_some(), || format!("{a}.basis: needs format_version 2"))?;
            let basis = pc.basis.map(|b| mat(b, &format!("{a}.basis"))).transpose()?;
            Ok(Piece { terms: pc.terms, drift, q, proof: proof(pc.bx, pc.tree, &a, v1)?, basis })
        };
        let c2 = n.c2.into_iter().enumerate().map(|(k, pc)| piece(k, pc)).collect::<Result<_, String>>()?;
        let proofs = |v: Vec<Obj<WProof>>, f: &str| {
            v.into_iter().enumerate().map(|(k, p)| proof(p.0.bx, p.0.tree, &format!("{at}.{f}[{k}]"), v1)).collect::<Result<Vec<_>, _>>()
        };
        nodes.push(NodeCert {
            name: n.name,
            storage,
            alpha: num(n.alpha, &format!("{at}.alpha"))?,
            gain: mat(n.gain, &format!("{at}.gain"))?,
            supply: mat(n.supply, &format!("{at}.supply"))?,
            input_box: n.input_box.map(|b| qbox(b, &format!("{at}.input_box"))).transpose()?,
            c2,
            c3: proofs(n.c3, "c3")?,
            c4: proofs(n.c4, "c4")?,
        });
    }
    let term = |k: usize, t: Obj<WTermBound>| {
        let (t, a) = (t.0, format!("bounded.terms[{k}]"));
        Ok(TermBound {
            name: t.name,
            j: t.j.into_iter().enumerate().map(|(j, x)| num(x, &format!("{a}.J[{j}]"))).collect::<Result<_, _>>()?,
            gamma: num(t.gamma, &format!("{a}.gamma"))?,
            tau: num(t.tau, &format!("{a}.tau"))?,
            proof: proof(t.bx, t.tree, &a, v1)?,
        })
    };
    let bounded =
        w.bounded.map(|b| b.0.terms.into_iter().enumerate().map(|(k, t)| term(k, t)).collect::<Result<_, String>>()).transpose()?;
    Ok(Cert {
        problem_name: w.problem.0.name,
        sha256: w.problem.0.sha256,
        mode,
        scale: num(w.scale, "scale")?,
        level: num(w.level, "level")?,
        epsilon: num(w.epsilon, "epsilon")?,
        nodes,
        lin_m: w.linearized.map(|l| rows_m(l.0.m, w.format_version)).transpose()?,
        bounded,
        order: w.lmi.0.order,
        pivots: w.lmi.0.pivots.into_iter().enumerate().map(|(k, x)| num(x, &format!("lmi.pivots[{k}]"))).collect::<Result<_, _>>()?,
        frac_bits: match w.lmi.0.frac_bits {
            Some(b) if !(1..=crate::linalg::MAX_FRAC_BITS).contains(&b) => {
                return Err(format!("lmi.frac_bits: {b} is outside 1..={}", crate::linalg::MAX_FRAC_BITS))
            }
            b => b,
        },
        central: None,
    })
}
