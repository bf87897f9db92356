//! The certificate's wire format (certificates/README.md, normative): serde types, and the
//! two rules derived serde does not enforce. Every number is a JSON string; unknown fields
//! are rejected everywhere except `meta`; every struct is read through [`Obj`] (an object,
//! never an array of its values), and no field is ever null ([`null_at`]).
//! Numbers and tree entries are parsed as they are read ([`WNum`], [`WTree`]): no string of
//! the certificate is kept, so memory stays a small multiple of the certificate's size. A
//! syntax error in one is kept and reported, with its path, by [`crate::cert`], which turns
//! these into exact domain types.

use crate::cert::{interp_token, Token};
use crate::num::{parse_q, Q};
use num_traits::Zero;
use serde::de::value::{MapAccessDeserializer, SeqAccessDeserializer};
use serde::de::{Deserializer, MapAccess, SeqAccess, Visitor};
use serde::Deserialize;
use serde_json::Value;
use std::{collections::BTreeMap, fmt, marker::PhantomData};

/// A JSON string parsed by `f` as it is read (expecting "a string", like `String`).
fn parse_str<'de, D: Deserializer<'de>, T>(d: D, f: fn(&str) -> T) -> Result<T, D::Error> {
    struct V<T>(fn(&str) -> T);
    impl<T> Visitor<'_> for V<T> {
        type Value = T;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("a string")
        }
        fn visit_str<E>(self, s: &str) -> Result<T, E> {
            Ok((self.0)(s))
        }
    }
    d.deserialize_str(V(f))
}

/// An exact number (a JSON string), or why its text is not one.
pub struct WNum(pub Result<Q, String>);

impl<'de> Deserialize<'de> for WNum {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        parse_str(d, parse_q).map(WNum)
    }
}

/// A proof tree: its entries, and the first entry that is not one (index, why).
pub struct WTree {
    /// The entries read.
    pub toks: Vec<Token>,
    /// The first bad entry.
    pub bad: Option<(usize, String)>,
}

impl<'de> Deserialize<'de> for WTree {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Tok(Result<Token, String>);
        impl<'de> Deserialize<'de> for Tok {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                parse_str(d, interp_token).map(Tok)
            }
        }
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = WTree;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a sequence")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut a: A) -> Result<WTree, A::Error> {
                let mut t = WTree { toks: Vec::new(), bad: None };
                while let Some(Tok(r)) = a.next_element()? {
                    match r {
                        Ok(tok) => t.toks.push(tok),
                        Err(e) => _ = t.bad.get_or_insert((t.toks.len(), e)),
                    }
                }
                Ok(t)
            }
        }
        d.deserialize_seq(V)
    }
}

/// A row of a matrix, kept as its length and its non-zero entries by column (a linearized M
/// is mostly zeros: 11 992 of its 4 million entries are not at N = 1000), or its first entry
/// that is not a number (index, why). Read one row at a time, so a dense M is never held.
pub struct WSparseRow(pub Result<(usize, BTreeMap<usize, Q>), (usize, String)>);

impl<'de> Deserialize<'de> for WSparseRow {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let row = Vec::<WNum>::deserialize(d)?;
        let n = row.len();
        let nz = row.into_iter().enumerate().filter(|(_, x)| !x.0.as_ref().is_ok_and(Q::is_zero));
        Ok(WSparseRow(nz.map(|(j, x)| x.0.map(|q| (j, q)).map_err(|e| (j, e))).collect::<Result<_, _>>().map(|m| (n, m))))
    }
}

/// A struct read only from an object (`TABLE`: a TOML table): serde's derived `Deserialize`
/// also takes the struct's values as an array in field order, which no format here allows.
pub struct Obj<T, const TABLE: bool = false>(pub T);
/// A struct read only from a TOML table.
pub type Table<T> = Obj<T, true>;

impl<T, const TABLE: bool> std::ops::Deref for Obj<T, TABLE> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

impl<'de, T: Deserialize<'de>, const TABLE: bool> Deserialize<'de> for Obj<T, TABLE> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<T, const TABLE: bool>(PhantomData<T>);
        impl<'de, T: Deserialize<'de>, const TABLE: bool> Visitor<'de> for V<T, TABLE> {
            type Value = T;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(if TABLE { "a table" } else { "an object" })
            }
            fn visit_map<A: MapAccess<'de>>(self, a: A) -> Result<T, A::Error> {
                T::deserialize(MapAccessDeserializer::new(a))
            }
        }
        d.deserialize_map(V::<T, TABLE>(PhantomData)).map(Obj)
    }
}

/// The path of a JSON `null` outside `meta`'s content, if any. No field of the format is
/// ever null, but serde reads a null as an absent optional field.
pub fn null_at(v: &Value, at: &str) -> Option<String> {
    let join = |k: &str| if at.is_empty() { k.to_string() } else { format!("{at}.{k}") };
    match v {
        Value::Null => Some(at.to_string()),
        Value::Array(a) => a.iter().enumerate().find_map(|(i, x)| null_at(x, &format!("{at}[{i}]"))),
        Value::Object(m) if at != "meta" => m.iter().find_map(|(k, x)| null_at(x, &join(k))),
        _ => None,
    }
}

/// A matrix: rows of exact numbers.
pub type WMat = Vec<Vec<WNum>>;
/// A box: `[lo, hi]` pairs of exact numbers.
pub type WBox = Vec<(WNum, WNum)>;

/// True unless the JSON text certainly holds no `null` outside strings (then no [`null_at`]
/// walk, which needs the whole document as a `Value`, is needed).
pub fn may_hold_null(json: &[u8]) -> bool {
    let (mut in_str, mut esc) = (false, false);
    json.iter().enumerate().any(|(i, &b)| {
        match (in_str, esc, b) {
            (true, true, _) => esc = false,
            (true, false, b'\\') => esc = true,
            (_, false, b'"') => in_str = !in_str,
            (false, _, b'n') => return json[i..].starts_with(b"null"),
            _ => {}
        }
        false
    })
}

/// The top-level certificate object.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WCert {
    /// 1, 2 or 3 (2 adds the leaf methods `TB`, `HB`, `O` and a piece's `basis`; 3 the sparse M).
    pub format_version: u64,
    /// The problem it is about.
    pub problem: Obj<WProblem>,
    /// `exact`, `linearized` or `bounded`.
    pub mode: String,
    /// s.
    pub scale: WNum,
    /// c.
    pub level: WNum,
    /// ε.
    pub epsilon: WNum,
    /// One entry per problem node.
    pub nodes: Vec<Obj<WNode>>,
    /// Present iff mode is bounded.
    pub bounded: Option<Obj<WBounded>>,
    /// Present iff mode is linearized.
    pub linearized: Option<Obj<WLinearized>>,
    /// The network-LMI hint.
    pub lmi: Obj<WLmi>,
    /// Free-form, ignored; must be an object.
    pub meta: Option<serde_json::Map<String, serde_json::Value>>,
    /// Absent or `compositional` (read first, alone, by [`WKind`]).
    pub kind: Option<String>,
}

/// The top-level `kind` alone (every other field ignored): which document to read.
#[derive(Deserialize)]
pub struct WKind {
    /// `compositional`, `central`, or absent (any JSON value, so that reading it fails only
    /// where reading the whole document does).
    pub kind: Option<Value>,
}

/// A certificate document of either kind.
pub enum WDoc {
    /// The per-node certificate.
    Compositional(WCert),
    /// One Lyapunov function of the whole network (`"kind": "central"`).
    Central(WCentral),
}

/// The top-level object of a central certificate.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WCentral {
    /// 2 or 3 (3 adds the sparse M).
    pub format_version: u64,
    /// `central`.
    pub kind: String,
    /// The problem it is about.
    pub problem: Obj<WProblem>,
    /// `exact` or `linearized`.
    pub mode: String,
    /// c.
    pub level: WNum,
    /// ε.
    pub epsilon: WNum,
    /// V: quadratic, or neural (then `containment` is required).
    pub storage: Obj<WStorage>,
    /// α.
    pub alpha: WNum,
    /// K, n_v × n.
    pub gain: WMat,
    /// Present iff mode is linearized.
    pub linearized: Option<Obj<WLinearized>>,
    /// (Z2).
    pub decrease: Obj<WDecrease>,
    /// (Z3'): one entry per face of D, iff the storage is neural.
    pub containment: Option<Vec<Obj<WProof>>>,
    /// Free-form, ignored; must be an object.
    pub meta: Option<serde_json::Map<String, serde_json::Value>>,
}

/// `problem`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WProblem {
    /// The problem's name.
    pub name: String,
    /// SHA-256 of the problem bytes, 64 lowercase hex digits.
    pub sha256: String,
}

/// `storage`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WStorage {
    /// `quadratic` or `neural`.
    #[serde(rename = "type")]
    pub kind: String,
    /// P.
    #[serde(rename = "P")]
    pub p: WMat,
    /// W1 (neural only).
    #[serde(rename = "W1")]
    pub w1: Option<WMat>,
    /// W2 (neural only).
    #[serde(rename = "W2")]
    pub w2: Option<WMat>,
}

/// One per-node entry.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WNode {
    /// Node name.
    pub name: String,
    /// V_i.
    pub storage: Obj<WStorage>,
    /// α_i.
    pub alpha: WNum,
    /// K_i.
    pub gain: WMat,
    /// R_i.
    pub supply: WMat,
    /// U_i (linearized and bounded modes).
    pub input_box: Option<WBox>,
    /// (C2) pieces.
    pub c2: Vec<Obj<WPiece>>,
    /// (C3) faces.
    pub c3: Vec<Obj<WProof>>,
    /// (C4) input bounds.
    pub c4: Vec<Obj<WProof>>,
}

/// One (C2) piece.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WPiece {
    /// Coupling-term names.
    pub terms: Vec<String>,
    /// w_p.
    pub drift: WNum,
    /// Q_p.
    #[serde(rename = "Q")]
    pub q: WMat,
    /// Query box.
    #[serde(rename = "box")]
    pub bx: WBox,
    /// Preorder proof tree.
    pub tree: WTree,
    /// The basis of its `TB`/`HB` leaves (format 2).
    pub basis: Option<WMat>,
}

/// A central certificate's (Z2) entry.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WDecrease {
    /// Query box (D).
    #[serde(rename = "box")]
    pub bx: WBox,
    /// Preorder proof tree.
    pub tree: WTree,
    /// The basis of its `TB`/`HB` leaves.
    pub basis: Option<WMat>,
}

/// A query box with its proof tree.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WProof {
    /// Query box.
    #[serde(rename = "box")]
    pub bx: WBox,
    /// Preorder proof tree.
    pub tree: WTree,
}

/// `bounded`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WBounded {
    /// One per coupling term, in problem order.
    pub terms: Vec<Obj<WTermBound>>,
}

/// One (C6) entry.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WTermBound {
    /// Term name.
    pub name: String,
    /// J_k, one per argument.
    #[serde(rename = "J")]
    pub j: Vec<WNum>,
    /// γ_k.
    pub gamma: WNum,
    /// τ_k.
    pub tau: WNum,
    /// W_k.
    #[serde(rename = "box")]
    pub bx: WBox,
    /// Preorder proof tree.
    pub tree: WTree,
}

/// `linearized`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WLinearized {
    /// M.
    #[serde(rename = "M")]
    pub m: WM,
}

/// M: dense rows (an array), read row by row as their non-zero entries; or (format 3, an
/// object) its column count and per row its entries `[column, value]`.
pub enum WM {
    /// An array of dense rows.
    Dense(Vec<WSparseRow>),
    /// `{"cols": n, "rows": [[[j, x], ...], ...]}`.
    Sparse(WMSparse),
}

/// The sparse form of M.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WMSparse {
    /// The number of columns.
    pub cols: u64,
    /// Per row, its listed entries (column, value).
    pub rows: Vec<Vec<(u64, WNum)>>,
}

impl<'de> Deserialize<'de> for WM {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = WM;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("an array of rows or an object {cols, rows}")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, a: A) -> Result<WM, A::Error> {
                Deserialize::deserialize(SeqAccessDeserializer::new(a)).map(WM::Dense)
            }
            fn visit_map<A: MapAccess<'de>>(self, a: A) -> Result<WM, A::Error> {
                Deserialize::deserialize(MapAccessDeserializer::new(a)).map(WM::Sparse)
            }
        }
        d.deserialize_any(V)
    }
}

/// `lmi`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WLmi {
    /// Pivot order (indices).
    pub order: Vec<u64>,
    /// LDLᵀ pivots, in order.
    pub pivots: Vec<WNum>,
    /// The rounded elimination's grid 2^-B (absent: exact LDLᵀ).
    pub frac_bits: Option<u64>,
}
