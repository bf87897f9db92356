//! `netlyap-check`: the independent, trusted checker of netlyap stability certificates.
//!
//! **Trust boundary.** netlyap (learning, ADMM, float SDP, its own verifier) is an
//! untrusted producer. This crate is the only thing a user trusts: it reads the problem
//! file a person wrote and a certificate, and re-proves the certificate's claim from hints
//! — every expression, ∇V_i and Hessian re-derived here (interval forward-mode AD, not the
//! producer's symbolic derivatives), every proof tree replayed over exact rational boxes
//! and re-checked with this crate's own outward-rounded intervals (own exp/sin/cos/tanh),
//! the network LMI rebuilt in ℚ and its LDLᵀ redone exactly. It never searches, shares no
//! code with the producer, has no `unsafe`, no threads, and a short dependency allow-list.
//!
//! Layout, semantics first: [`num`] (exact numbers), [`ival`] (the only rounding),
//! [`ad`] (interval AD), [`expr`] and [`problem`] (the problem file), [`wire`] and
//! [`cert`] (the certificate), [`query`] (the functions G), [`tree`] (replay and leaf
//! methods), [`linalg`] (exact LDLᵀ), [`check`] (the conditions and the claim).
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod ad;
pub mod cert;
pub mod check;
pub mod expr;
pub mod ival;
pub mod linalg;
pub mod num;
pub mod problem;
pub mod query;
pub mod tree;
pub mod wire;

use sha2::{Digest, Sha256};
use std::path::Path;

/// The result of checking one certificate: the exit-code contract as a value.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Every condition proved: the claim in words (without the final `VALID`). Exit 0.
    Valid {
        /// The claim text, several lines.
        claim: String,
    },
    /// A condition failed: `where: what`. Exit 1.
    Invalid(String),
    /// The problem or the certificate is malformed (or unreadable): one line naming the
    /// file and the place. Exit 2.
    Malformed(String),
}

impl Outcome {
    /// 0, 1 or 2.
    pub fn exit_code(&self) -> u8 {
        match self {
            Outcome::Valid { .. } => 0,
            Outcome::Invalid(_) => 1,
            Outcome::Malformed(_) => 2,
        }
    }
    /// What goes to stdout: the claim then `VALID`, or the `INVALID: …` line.
    pub fn stdout(&self) -> String {
        match self {
            Outcome::Valid { claim } => format!("{claim}VALID\n"),
            Outcome::Invalid(m) => format!("INVALID: {m}\n"),
            Outcome::Malformed(_) => String::new(),
        }
    }
    /// What goes to stderr: the malformed-input line, if any.
    pub fn stderr(&self) -> String {
        match self {
            Outcome::Malformed(m) => format!("{m}\n"),
            _ => String::new(),
        }
    }
}

/// `Err(msg())` if `bad`, else `Ok(())`: the checker's `if bad { return Err(…) }`, in one line.
pub(crate) fn fail_if<E>(bad: bool, msg: impl FnOnce() -> E) -> Result<(), E> {
    if bad {
        Err(msg())
    } else {
        Ok(())
    }
}

/// SHA-256 of bytes as 64 lowercase hex digits.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Checks the certificate at `cert_path` against the problem at `problem_path`.
pub fn run(problem_path: &Path, cert_path: &Path) -> Outcome {
    let read = |p: &Path| std::fs::read(p).map_err(|e| Outcome::Malformed(format!("{}: cannot read: {e}", p.display())));
    let (pb, cb) = match (read(problem_path), read(cert_path)) {
        (Ok(p), Ok(c)) => (p, c),
        (Err(e), _) | (_, Err(e)) => return e,
    };
    check_bytes(&problem_path.display().to_string(), &pb, &cert_path.display().to_string(), &cb)
}

/// The JSON document as `T`, or the malformed-input outcome naming the position.
fn read_json<T: serde::de::DeserializeOwned>(cert_name: &str, cert: &[u8]) -> Result<T, Outcome> {
    serde_json::from_slice(cert).map_err(|e| match e.line() {
        0 => Outcome::Malformed(format!("{cert_name}: {e}")),
        _ => {
            let msg = e.to_string();
            let msg = msg.strip_suffix(&format!(" at line {} column {}", e.line(), e.column())).unwrap_or(&msg);
            Outcome::Malformed(format!("{cert_name}:{}:{}: {msg}", e.line(), e.column()))
        }
    })
}

/// Checks certificate bytes against problem bytes; the names are used in messages.
pub fn check_bytes(problem_name: &str, problem: &[u8], cert_name: &str, cert: &[u8]) -> Outcome {
    let sha = sha256_hex(problem);
    let Ok(text) = std::str::from_utf8(problem) else {
        return Outcome::Malformed(format!("{problem_name}: not UTF-8"));
    };
    let prob = match problem::parse_problem(text) {
        Ok(p) => p,
        Err(e) => return Outcome::Malformed(e.render(problem_name, text)),
    };
    // The kind decides which document to read: `kind` alone first (every other field skipped).
    let kind = serde_json::from_slice::<wire::Obj<wire::WKind>>(cert).ok().and_then(|k| k.0.kind);
    let wire = match kind.as_ref().map(|k| k.as_str()) {
        Some(Some("central")) => read_json(cert_name, cert).map(|w: wire::Obj<wire::WCentral>| wire::WDoc::Central(w.0)),
        None | Some(Some("compositional")) => read_json(cert_name, cert).map(|w: wire::Obj<wire::WCert>| wire::WDoc::Compositional(w.0)),
        Some(_) => {
            let k: String = kind.map(|k| k.to_string()).unwrap_or_default().chars().take(60).collect();
            return Outcome::Malformed(format!("{cert_name}: kind: unknown kind {k} (expected compositional or central)"));
        }
    };
    let wire = match wire {
        Ok(w) => w,
        Err(e) => return e,
    };
    if wire::may_hold_null(cert) {
        if let Some(at) = serde_json::from_slice(cert).ok().and_then(|v| wire::null_at(&v, "")) {
            return Outcome::Malformed(format!("{cert_name}: {at}: null is not a value (leave an absent field out)"));
        }
    }
    let c = match cert::interp(wire) {
        Ok(c) => c,
        Err(e) => return Outcome::Malformed(format!("{cert_name}: {e}")),
    };
    match check::check(&prob, &c, &sha) {
        Ok(()) => Outcome::Valid { claim: check::claim(&prob, &c, &sha) },
        Err(e) => Outcome::Invalid(e),
    }
}
