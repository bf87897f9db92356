//! Certificates replayed against *changed* problems (issue 5). The problem file is edited
//! and the certificate's `problem.sha256` is replaced by the SHA-256 of the edited bytes,
//! so the hash check passes and only the mathematics can catch the change. Every edit that
//! makes the certified claim false or unprovable from the recorded hints must be rejected
//! (exit 1) at the place that depends on it; two controls (a comment, and a domain scaled
//! together with the certificate's scale) must stay VALID, which shows that the rejections
//! come from the mathematics and not from the rewritten bytes.

use sha2::{Digest, Sha256};

use crate::common::repo;

fn sha(b: &[u8]) -> String {
    Sha256::digest(b)
        .iter()
        .map(|x| format!("{x:02x}"))
        .collect()
}

/// `text` with each `from` replaced by `to`; each `from` must occur exactly once.
fn edit(text: &str, edits: &[(&str, &str)], what: &str) -> String {
    let mut t = text.to_string();
    for (from, to) in edits {
        assert_eq!(
            t.matches(from).count(),
            1,
            "{what}: {from:?} must occur exactly once"
        );
        t = t.replacen(from, to, 1);
    }
    t
}

/// Replays `case/cert` against the edited problem, with the hash (and `cert_edits`, applied
/// to the certificate text) rewritten. Returns (exit code, first line of stdout+stderr).
fn replay(
    case: &str,
    cert: &str,
    edits: &[(&str, &str)],
    cert_edits: &[(&str, &str)],
    what: &str,
) -> (u8, String) {
    let ptext =
        std::fs::read_to_string(repo(&format!("certificates/{case}/problem.toml"))).unwrap();
    let ctext = std::fs::read_to_string(repo(&format!("certificates/{case}/{cert}"))).unwrap();
    let new = edit(&ptext, edits, what);
    assert_ne!(new, ptext, "{what}");
    let (old_sha, new_sha) = (sha(ptext.as_bytes()), sha(new.as_bytes()));
    assert_eq!(
        ctext.matches(&old_sha).count(),
        1,
        "{what}: the certificate names its problem's hash"
    );
    let c = edit(&ctext.replace(&old_sha, &new_sha), cert_edits, what);
    let out = netlyap_check::check_bytes("problem.toml", new.as_bytes(), "cert.json", c.as_bytes());
    let text = format!("{}{}", out.stdout(), out.stderr());
    (
        out.exit_code(),
        text.lines().next().unwrap_or("").to_string(),
    )
}

const MG3: [&str; 3] = [
    "quadratic.cert.json",
    "quadratic-linearized.cert.json",
    "quadratic-bounded.cert.json",
];

/// (description, case, certificate, problem edits, expected INVALID prefix).
type Case = (
    &'static str,
    &'static str,
    &'static str,
    Vec<(&'static str, &'static str)>,
    &'static str,
);

fn cases() -> Vec<Case> {
    let mut v: Vec<Case> = Vec::new();
    let [ex, lin, bd] = MG3;
    // Dynamics made unstable: the damping of mg1 flipped.
    for (c, at) in [
        (ex, "node mg1 c2[0] leaf 0: taylor2"),
        (lin, "node mg1 c2[0] leaf 0: taylor2"),
        (bd, "node mg1 c2[0] leaf 0: taylor2"),
    ] {
        v.push((
            "damping D1 sign flipped (unstable node)",
            "mg3",
            c,
            vec![("D1 = \"1.2\"", "D1 = \"-1.2\"")],
            at,
        ));
    }
    v.push((
        "damping D1 sign flipped (unstable node)",
        "mg4",
        ex,
        vec![("D1 = \"0.2\"", "D1 = \"-0.2\"")],
        "node mg1 c2[0]",
    ));
    // A parameter changed: the inertia J1 (10x: the damping no longer dominates).
    for (c, at) in [
        (ex, "node mg1 c2[0] leaf 0: taylor2"),
        (lin, "node mg1 c2[0] leaf 0: taylor2"),
        (bd, "node mg1 c2[0] leaf 0: taylor2"),
    ] {
        v.push((
            "inertia J1 = 1.2 -> 12",
            "mg3",
            c,
            vec![("J1 = \"1.2\"", "J1 = \"12\"")],
            at,
        ));
    }
    // A parameter changed: the line susceptance b12 doubled.
    for (c, at) in [
        (ex, "node mg1 c2[1]"),
        (lin, "linearized.M[0][0]"),
        (bd, "node mg1 c4["),
    ] {
        v.push((
            "line susceptance b12 doubled",
            "mg3",
            c,
            vec![("b12 = \"0.4151\"", "b12 = \"0.8302\"")],
            at,
        ));
    }
    v.push((
        "line admittance y12 doubled",
        "mg4",
        ex,
        vec![("y12 = \"0.32778924\"", "y12 = \"0.65557848\"")],
        "node mg1 c2[",
    ));
    // A domain enlarged (the recorded query boxes no longer match X = s D).
    for (c, at) in [
        (ex, "node mg1 c2[0] box"),
        (lin, "node mg1 c2[0] box"),
        (bd, "node mg1 c2[0] box"),
    ] {
        v.push((
            "domain of d1 enlarged",
            "mg3",
            c,
            vec![("d1 = [\"-3\", \"3\"]", "d1 = [\"-3.5\", \"3.5\"]")],
            at,
        ));
    }
    // A coupling term removed.
    let p13 = "[[coupling]]\nname = \"P_1_3\"\nfeeds = \"mg1.p1\"\nF = \"E1*E3*(-g13*cos(a - b) + b13*sin(a - b))\"\nargs = [{ name = \"a\", output = \"mg1.y1\", at = \"ds1\" }, { name = \"b\", output = \"mg3.y3\", at = \"ds3\" }]\n";
    for (c, at) in [
        // N(mg1) loses mg3: u_1 has one block fewer.
        (ex, "node mg1 supply: expected 2 rows, got 3"),
        (lin, "node mg1 c2[0] terms: unknown coupling term \"P_1_3\""),
        (
            bd,
            "bounded.terms: 9 entries, the problem has 8 coupling terms",
        ),
    ] {
        v.push(("coupling term P_1_3 deleted", "mg3", c, vec![(p13, "")], at));
    }
    // A coupling term removed *without* touching the structure: its F made identically 0.
    let f13 = "F = \"E1*E3*(-g13*cos(a - b) + b13*sin(a - b))\"";
    // (Bounded: the input range only shrinks, so C4 still holds; the sector bound of the
    // term, |Dphi - J| <= gamma with the recorded J, fails.)
    // (Exact: the piece of P_1_3 becomes z'Qz, which its recorded tree does not prove.)
    for (c, at) in [
        (ex, "node mg1 c2[2] leaf"),
        (lin, "linearized.M[0][0]"),
        (bd, "bounded.terms[2] (P_1_3) leaf"),
    ] {
        v.push((
            "coupling term P_1_3 zeroed (F = 0*(a - b))",
            "mg3",
            c,
            vec![(f13, "F = \"0*(a - b)\"")],
            at,
        ));
    }
    v.push((
        "self term Q_1_1 zeroed (F = 0*a)",
        "mg4",
        ex,
        vec![("F = \"a^2*(b12)\"", "F = \"0*a\"")],
        "node mg1 c2[0]",
    ));
    // An argument's set point changed.
    let a12 = "name = \"P_1_2\"\nfeeds = \"mg1.p1\"\nF = \"E1*E2*(-g12*cos(a - b) + b12*sin(a - b))\"\nargs = [{ name = \"a\", output = \"mg1.y1\", at = \"ds1\" }, { name = \"b\", output = \"mg2.y2\", at = \"ds2\" }]";
    let a12b = "name = \"P_1_2\"\nfeeds = \"mg1.p1\"\nF = \"E1*E2*(-g12*cos(a - b) + b12*sin(a - b))\"\nargs = [{ name = \"a\", output = \"mg1.y1\", at = \"ds1\" }, { name = \"b\", output = \"mg2.y2\", at = \"ds3\" }]";
    for (c, at) in [
        (ex, "node mg1 c2[1]"),
        (lin, "linearized.M[0][0]"),
        (bd, "node mg1 c4["),
    ] {
        v.push((
            "set point of P_1_2's argument b: ds2 -> ds3",
            "mg3",
            c,
            vec![(a12, a12b)],
            at,
        ));
    }
    v
}

#[test]
fn certificates_against_changed_problems_are_rejected_by_the_mathematics() {
    let mut report = Vec::new();
    let mut bad = Vec::new();
    for (what, case, cert, edits, at) in cases() {
        let (code, msg) = replay(case, cert, &edits, &[], what);
        report.push(format!("| {what} | {case}/{cert} | {code} | `{msg}` |"));
        let want = format!("INVALID: {at}");
        if code != 1 || !msg.starts_with(&want) {
            bad.push(format!(
                "{what} ({case}/{cert}): expected exit 1 and {want:?}, got exit {code}: {msg}"
            ));
        }
    }
    println!("{}", report.join("\n"));
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn controls_stay_valid_with_the_hash_rewritten() {
    // A comment: the same mathematics, other bytes.
    for cert in MG3 {
        let (code, msg) = replay(
            "mg3",
            cert,
            &[(
                "format = \"netlyap-problem/1\"",
                "format = \"netlyap-problem/1\"  # edited",
            )],
            &[],
            "comment",
        );
        assert_eq!(code, 0, "comment added, {cert}: {msg}");
    }
    // Every domain doubled and the certificate's scale halved: X_i = s D_i is unchanged.
    let doms = [
        ("d1 = [\"-3\", \"3\"]", "d1 = [\"-6\", \"6\"]"),
        ("d2 = [\"-3\", \"3\"]", "d2 = [\"-6\", \"6\"]"),
        ("d3 = [\"-3\", \"3\"]", "d3 = [\"-6\", \"6\"]"),
    ];
    let (code, msg) = replay(
        "mg3",
        MG3[0],
        &doms,
        &[("\"scale\": \"1\"", "\"scale\": \"1/2\"")],
        "domains doubled, scale halved",
    );
    assert_eq!(code, 0, "{msg}");
    // ... but the domains doubled alone (the certificate's X_i would double) is rejected.
    let (code, msg) = replay("mg3", MG3[0], &doms, &[], "domains doubled");
    assert_eq!(
        (code, msg.starts_with("INVALID: node mg1 c2[0] box")),
        (1, true),
        "{msg}"
    );
}
