//! Certificate wire types (certificates/README.md is the normative specification).
//!
//! Wire types are separate from the domain types: every number is an exact string, and
//! field order is fixed, so that the same certificate always serialises to the same bytes.

use serde::{Deserialize, Serialize};

use crate::sound::exact::{format_rational, parse_rational};
use crate::sound::storage::{QMat, Storage};

/// Current certificate format version (3: M is written sparse, [`SparseWire`]).
pub const FORMAT_VERSION: u32 = 3;

/// A rational as a string.
pub type Num = String;
/// A box: one `[lo, hi]` per variable.
pub type WireBox = Vec<[Num; 2]>;
/// A matrix, row-major.
pub type WireMatrix = Vec<Vec<Num>>;

/// The top-level certificate.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Certificate {
    /// Always [`FORMAT_VERSION`].
    pub format_version: u32,
    /// The problem it is about.
    pub problem: ProblemRef,
    /// `exact`, `linearized` or `bounded`.
    pub mode: String,
    /// s: X_i = s·D_i.
    pub scale: Num,
    /// c.
    pub level: Num,
    /// ε.
    pub epsilon: Num,
    /// One per node.
    pub nodes: Vec<NodeCert>,
    /// Linearized mode only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub linearized: Option<LinearizedCert>,
    /// Bounded mode only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bounded: Option<BoundedCert>,
    /// The network LMI hint.
    pub lmi: LmiCert,
    /// Producer information (ignored by the checker).
    pub meta: serde_json::Value,
}

/// The problem a certificate is about.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ProblemRef {
    /// Its `name`.
    pub name: String,
    /// SHA-256 of its bytes.
    pub sha256: String,
}

/// A storage function.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(tag = "type", deny_unknown_fields)]
pub enum StorageCert {
    /// V = xᵀPx.
    #[serde(rename = "quadratic")]
    Quadratic {
        /// P.
        #[serde(rename = "P")]
        p: WireMatrix,
    },
    /// V = |W2 tanh(W1 x)|² + xᵀPx.
    #[serde(rename = "neural")]
    Neural {
        /// W1 (h × d).
        #[serde(rename = "W1")]
        w1: WireMatrix,
        /// W2 (m × h).
        #[serde(rename = "W2")]
        w2: WireMatrix,
        /// P.
        #[serde(rename = "P")]
        p: WireMatrix,
    },
}

/// Per-node part.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NodeCert {
    /// Node name.
    pub name: String,
    /// V_i.
    pub storage: StorageCert,
    /// α_i of (C1).
    pub alpha: Num,
    /// K_i.
    pub gain: WireMatrix,
    /// R_i over [u_i; x_i].
    pub supply: WireMatrix,
    /// U_i (linearized / bounded modes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_box: Option<WireBox>,
    /// (C2) pieces.
    pub c2: Vec<PieceCert>,
    /// (C3) faces.
    pub c3: Vec<ProofCert>,
    /// (C4) input-range proofs (bounded mode).
    pub c4: Vec<ProofCert>,
}

/// A (C2) piece.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PieceCert {
    /// Coupling terms in this piece.
    pub terms: Vec<String>,
    /// Drift weight w_p.
    pub drift: Num,
    /// Q_p.
    #[serde(rename = "Q")]
    pub q: WireMatrix,
    /// Query box.
    #[serde(rename = "box")]
    pub bx: WireBox,
    /// Proof tree (preorder).
    pub tree: Vec<String>,
    /// The basis B of the tree's `TB`/`HB` leaves (format version 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub basis: Option<WireMatrix>,
}

/// A query box with its proof tree.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ProofCert {
    /// Query box.
    #[serde(rename = "box")]
    pub bx: WireBox,
    /// Proof tree (preorder).
    pub tree: Vec<String>,
}

/// Linearized-mode data.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LinearizedCert {
    /// M (inputs × outputs).
    #[serde(rename = "M")]
    pub m: WireM,
}

/// M on the wire: sparse (written from format 3), or dense rows (formats 1 and 2, read).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum WireM {
    /// `{"cols": n, "rows": [[[column, value], ...], ...]}`.
    Sparse(SparseWire),
    /// Dense rows.
    Dense(WireMatrix),
}

/// A sparse matrix on the wire: its column count and, per row, its non-zero entries as
/// `[column, value]` with increasing columns (certificates/README.md, "Linearized mode").
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SparseWire {
    /// The number of columns.
    pub cols: usize,
    /// Per row, its non-zero entries.
    pub rows: Vec<Vec<(usize, Num)>>,
}

impl WireM {
    /// The sparse wire form of a dense matrix of `cols` columns (its zeros left out).
    pub fn sparse_of(m: &QMat, cols: usize) -> WireM {
        let row = |r: &Vec<_>| -> Vec<(usize, Num)> {
            r.iter()
                .enumerate()
                .filter(|(_, v): &(usize, &num_rational::BigRational)| {
                    !num_traits::Zero::is_zero(*v)
                })
                .map(|(j, v)| (j, format_rational(v)))
                .collect()
        };
        WireM::Sparse(SparseWire {
            cols,
            rows: m.iter().map(row).collect(),
        })
    }

    /// The matrix, dense.
    pub fn to_dense(&self) -> Result<QMat, String> {
        match self {
            WireM::Dense(m) => mat_from_wire(m),
            WireM::Sparse(s) => s
                .rows
                .iter()
                .map(|r| {
                    let mut out = vec![num_rational::BigRational::from_integer(0.into()); s.cols];
                    for (j, v) in r {
                        let slot = out
                            .get_mut(*j)
                            .ok_or_else(|| format!("column {j} beyond cols = {}", s.cols))?;
                        *slot = parse_rational(v).map_err(|e| format!("`{v}`: {e}"))?;
                    }
                    Ok(out)
                })
                .collect(),
        }
    }

    /// The number of rows.
    pub fn rows(&self) -> usize {
        match self {
            WireM::Dense(m) => m.len(),
            WireM::Sparse(s) => s.rows.len(),
        }
    }

    /// The indices of the rows that are 0.
    pub fn zero_rows(&self) -> Vec<usize> {
        let zero = |v: &Num| v.trim_start_matches('-') == "0";
        match self {
            WireM::Dense(m) => (0..m.len()).filter(|&k| m[k].iter().all(zero)).collect(),
            WireM::Sparse(s) => (0..s.rows.len())
                .filter(|&k| s.rows[k].iter().all(|(_, v)| zero(v)))
                .collect(),
        }
    }
}

/// Bounded-mode data.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BoundedCert {
    /// One per coupling term, in problem order.
    pub terms: Vec<BoundedTermCert>,
}

/// One coupling term's (C6) data.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BoundedTermCert {
    /// Term name.
    pub name: String,
    /// J_k, one entry per argument.
    #[serde(rename = "J")]
    pub j: Vec<Num>,
    /// γ_k.
    pub gamma: Num,
    /// τ_k.
    pub tau: Num,
    /// W_k.
    #[serde(rename = "box")]
    pub bx: WireBox,
    /// Proof tree of (C6).
    pub tree: Vec<String>,
}

/// The network-LMI hint.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LmiCert {
    /// Pivot order.
    pub order: Vec<usize>,
    /// The LDLᵀ pivots in that order.
    pub pivots: Vec<Num>,
    /// The rounded elimination's grid 2^−B (certificates/README.md, "Rounded elimination");
    /// absent: exact LDLᵀ.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frac_bits: Option<u32>,
}

impl Certificate {
    /// Serialise deterministically (pretty, fixed field order, trailing newline).
    pub fn to_json(&self) -> String {
        let mut s =
            serde_json::to_string_pretty(self).expect("certificate serialisation cannot fail");
        s.push('\n');
        s
    }
}

/// Matrix to wire strings.
pub fn mat_to_wire(m: &QMat) -> WireMatrix {
    m.iter()
        .map(|r| r.iter().map(format_rational).collect())
        .collect()
}

/// Wire strings to a matrix.
pub fn mat_from_wire(m: &[Vec<String>]) -> Result<QMat, String> {
    m.iter()
        .map(|r| {
            r.iter()
                .map(|s| parse_rational(s).map_err(|e| format!("`{s}`: {e}")))
                .collect()
        })
        .collect()
}

impl From<&Storage> for StorageCert {
    fn from(s: &Storage) -> StorageCert {
        match s {
            Storage::Quadratic { p } => StorageCert::Quadratic { p: mat_to_wire(p) },
            Storage::Neural { w1, w2, p } => StorageCert::Neural {
                w1: mat_to_wire(w1),
                w2: mat_to_wire(w2),
                p: mat_to_wire(p),
            },
        }
    }
}

impl StorageCert {
    /// The storage function it writes.
    pub fn to_storage(&self) -> Result<Storage, String> {
        Ok(match self {
            StorageCert::Quadratic { p } => Storage::Quadratic {
                p: mat_from_wire(p)?,
            },
            StorageCert::Neural { w1, w2, p } => Storage::Neural {
                w1: mat_from_wire(w1)?,
                w2: mat_from_wire(w2)?,
                p: mat_from_wire(p)?,
            },
        })
    }
}

/// A central certificate (certificates/README.md, "Central certificates"): one quadratic
/// Lyapunov function of the whole network.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CentralCertificate {
    /// Always [`FORMAT_VERSION`].
    pub format_version: u32,
    /// Always `central`.
    pub kind: String,
    /// The problem it is about.
    pub problem: ProblemRef,
    /// `exact` or `linearized`.
    pub mode: String,
    /// c.
    pub level: Num,
    /// ε of (Z2).
    pub epsilon: Num,
    /// V over the stacked states: xᵀPx (QL, QCL) or neural (CNL, CNCL).
    pub storage: StorageCert,
    /// α of (Z1).
    pub alpha: Num,
    /// K (n_v × n): v = Kx.
    pub gain: WireMatrix,
    /// Linearized mode only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub linearized: Option<LinearizedCert>,
    /// (Z2).
    pub decrease: DecreaseCert,
    /// (Z3') trees, one per face of D (neural storage only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub containment: Option<Vec<ProofCert>>,
    /// Producer information (ignored by the checker).
    pub meta: serde_json::Value,
}

/// The (Z2) decrease proof of a central certificate.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DecreaseCert {
    /// D.
    #[serde(rename = "box")]
    pub bx: WireBox,
    /// Proof tree (preorder).
    pub tree: Vec<String>,
    /// The basis of `TB`/`HB` leaves.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub basis: Option<WireMatrix>,
}

impl CentralCertificate {
    /// Serialise deterministically (pretty, fixed field order, trailing newline).
    pub fn to_json(&self) -> String {
        let mut s =
            serde_json::to_string_pretty(self).expect("certificate serialisation cannot fail");
        s.push('\n');
        s
    }
}

/// A certificate of either kind, as read from a file.
#[derive(Clone, Debug, PartialEq)]
pub enum AnyCertificate {
    /// Per-node storage functions and the network LMI.
    Compositional(Certificate),
    /// One Lyapunov function of the whole network.
    Central(CentralCertificate),
}

impl AnyCertificate {
    /// Parse JSON text (the `kind` field decides the form).
    pub fn from_json(text: &str) -> Result<AnyCertificate, serde_json::Error> {
        #[derive(Deserialize)]
        struct Kind {
            #[serde(default)]
            kind: Option<String>,
        }
        let k: Kind = serde_json::from_str(text)?;
        Ok(match k.kind.as_deref() {
            Some("central") => AnyCertificate::Central(serde_json::from_str(text)?),
            _ => AnyCertificate::Compositional(serde_json::from_str(text)?),
        })
    }

    /// The mode name.
    pub fn mode(&self) -> &str {
        match self {
            AnyCertificate::Compositional(c) => &c.mode,
            AnyCertificate::Central(c) => &c.mode,
        }
    }

    /// The producer's method name (`meta.method`), if recorded.
    pub fn method(&self) -> Option<&str> {
        let meta = match self {
            AnyCertificate::Compositional(c) => &c.meta,
            AnyCertificate::Central(c) => &c.meta,
        };
        meta.get("method").and_then(|m| m.as_str())
    }
}
