//! The certificate's wire format (certificates/README.md, normative): serde types only.
//! Every number is a JSON string; unknown fields are rejected everywhere except `meta`.
//! [`crate::cert`] turns these into exact domain types.

use serde::Deserialize;

/// A matrix: rows of exact-number strings.
pub type WMat = Vec<Vec<String>>;
/// A box: `[lo, hi]` pairs of exact-number strings.
pub type WBox = Vec<(String, String)>;

/// The top-level certificate object.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WCert {
    /// Must be the integer 1.
    pub format_version: u64,
    /// The problem it is about.
    pub problem: WProblem,
    /// `exact`, `linearized` or `bounded`.
    pub mode: String,
    /// s.
    pub scale: String,
    /// c.
    pub level: String,
    /// ε.
    pub epsilon: String,
    /// One entry per problem node.
    pub nodes: Vec<WNode>,
    /// Present iff mode is bounded.
    pub bounded: Option<WBounded>,
    /// Present iff mode is linearized.
    pub linearized: Option<WLinearized>,
    /// The network-LMI hint.
    pub lmi: WLmi,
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
    pub storage: WStorage,
    /// α_i.
    pub alpha: String,
    /// K_i.
    pub gain: WMat,
    /// R_i.
    pub supply: WMat,
    /// U_i (linearized and bounded modes).
    pub input_box: Option<WBox>,
    /// (C2) pieces.
    pub c2: Vec<WPiece>,
    /// (C3) faces.
    pub c3: Vec<WProof>,
    /// (C4) input bounds.
    pub c4: Vec<WProof>,
}

/// One (C2) piece.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WPiece {
    /// Coupling-term names.
    pub terms: Vec<String>,
    /// w_p.
    pub drift: String,
    /// Q_p.
    #[serde(rename = "Q")]
    pub q: WMat,
    /// Query box.
    #[serde(rename = "box")]
    pub bx: WBox,
    /// Preorder proof tree.
    pub tree: Vec<String>,
}

/// A query box with its proof tree.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WProof {
    /// Query box.
    #[serde(rename = "box")]
    pub bx: WBox,
    /// Preorder proof tree.
    pub tree: Vec<String>,
}

/// `bounded`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WBounded {
    /// One per coupling term, in problem order.
    pub terms: Vec<WTermBound>,
}

/// One (C6) entry.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WTermBound {
    /// Term name.
    pub name: String,
    /// J_k, one per argument.
    #[serde(rename = "J")]
    pub j: Vec<String>,
    /// γ_k.
    pub gamma: String,
    /// τ_k.
    pub tau: String,
    /// W_k.
    #[serde(rename = "box")]
    pub bx: WBox,
    /// Preorder proof tree.
    pub tree: Vec<String>,
}

/// `linearized`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WLinearized {
    /// M.
    #[serde(rename = "M")]
    pub m: WMat,
}

/// `lmi`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WLmi {
    /// Pivot order (indices).
    pub order: Vec<u64>,
    /// LDLᵀ pivots, in order.
    pub pivots: Vec<String>,
}
