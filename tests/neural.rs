//! The DNL/DNCL pipeline end to end on case I with a small budget (issue 4): the
//! certificate has the neural form, is VALID in the independent checker, is reproduced byte
//! for byte, and a wrong method/storage pair is refused before any work.

use netlyap::certify::{self, Certified, CertifyOptions};
use netlyap::methods::neural::{Kind, Neural};
use netlyap::model::problem::Problem;
use serde_json::Value;

use crate::common::{netlyap, repo};

/// A small budget of `kind` on `p` with `seed`.
fn small(p: &Problem, kind: Kind, seed: u64) -> Certified {
    let m = Neural {
        samples: 300,
        epochs: 30,
        admm_iters: 3,
        rounds: 2,
        grow_steps: 0,
        ..Neural::new(kind)
    };
    let opts = CertifyOptions {
        seed,
        ..CertifyOptions::default()
    };
    certify::run(p, &m, &opts).expect("certified")
}

fn mg3() -> (Problem, Vec<u8>) {
    let path = repo("certificates/mg3/problem.toml");
    let text = std::fs::read(&path).unwrap();
    (Problem::from_file(&path).unwrap(), text)
}

#[test]
fn dnl_certificate_of_case_one_is_neural_valid_and_reproducible() {
    let (p, text) = mg3();
    let c = small(&p, Kind::Dnl, 7);
    let json = c.cert.to_json();
    let v = netlyap_check::check_bytes("mg3", &text, "dnl", json.as_bytes());
    assert_eq!(v.exit_code(), 0, "{}{}", v.stdout(), v.stderr());
    let doc: Value = serde_json::from_str(&json).unwrap();
    assert_eq!(doc["meta"]["method"], "dnl");
    for n in doc["nodes"].as_array().unwrap() {
        assert_eq!(n["storage"]["type"], "neural", "{}", n["storage"]);
        let w2 = n["storage"]["W2"].as_array().unwrap();
        assert_eq!(w2.len(), 3, "m = 3 outputs");
        assert!(
            w2.iter()
                .flat_map(|r| r.as_array().unwrap())
                .any(|x| x != "0"),
            "the network part must not vanish"
        );
        // DNL: v = 0.
        assert!(n["gain"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|r| r.as_array().unwrap())
            .all(|x| x == "0"));
    }
    // At least the quadratic warm start's region: same or larger box scale.
    let warm = c.warm.as_ref().expect("the quadratic warm start");
    assert_eq!(warm.cert.meta["method"], "quadratic");
    assert!(c.report.scale >= warm.report.scale, "{:?}", c.report);
    assert!(c.report.level > 0.0 && c.report.design["admm_iterations"].as_u64() >= Some(1));
    // The same problem and seed give the same bytes.
    let again = small(&p, Kind::Dnl, 7);
    assert_eq!(again.cert.to_json(), json);
}

#[test]
fn dncl_certificate_of_case_one_is_valid_and_carries_its_gains() {
    let (p, text) = mg3();
    let json = small(&p, Kind::Dncl, 3).cert.to_json();
    let v = netlyap_check::check_bytes("mg3", &text, "dncl", json.as_bytes());
    assert_eq!(v.exit_code(), 0, "{}{}", v.stdout(), v.stderr());
    let doc: Value = serde_json::from_str(&json).unwrap();
    assert_eq!(doc["meta"]["method"], "dncl");
    // Each node's gain is 1 × 1 (one secondary input, one state) and the claim is made for
    // the closed loop with it: the checker's output names the gains only through the
    // certificate, so a changed gain must be rejected.
    let mut bad = doc.clone();
    bad["nodes"][0]["gain"][0][0] = Value::String("-1000".into());
    let bytes = serde_json::to_vec(&bad).unwrap();
    let v = netlyap_check::check_bytes("mg3", &text, "dncl", &bytes);
    assert_eq!(v.exit_code(), 1, "{}{}", v.stdout(), v.stderr());
}

#[test]
fn method_and_storage_must_agree() {
    let dir = repo("certificates/mg3");
    let (code, _, err) = netlyap(
        &[
            "certify",
            "problem.toml",
            "--method",
            "dnl",
            "--storage",
            "quadratic",
            "-o",
            "/dev/null",
        ],
        &dir,
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--storage quadratic: --method dnl learns neural storage functions"),
        "{err}"
    );
    let (code, _, err) = netlyap(&["certify", "problem.toml", "--method", "lyap"], &dir);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--method lyap: expected quadratic, dnl, dncl, ql, qcl, cnl or cncl"),
        "{err}"
    );
}

#[test]
fn a_neural_level_above_the_face_minimum_is_rejected() {
    // The committed DNL certificate of case I, with c raised 1% above min over the faces of
    // V_i (1-D nodes: the faces are the points ±3·s), is a false claim: (C3) must fail.
    use netlyap::certify::certificate::Certificate;
    use netlyap::sound::storage::Storage;
    let (_, text) = mg3();
    let bytes = std::fs::read(repo("certificates/mg3/dnl.cert.json")).unwrap();
    let cert: Certificate = serde_json::from_slice(&bytes).unwrap();
    let s = netlyap::sound::exact::parse_rational(&cert.scale).unwrap();
    let s: f64 = num_traits::ToPrimitive::to_f64(&s).unwrap();
    let mut vmin = f64::INFINITY;
    for n in &cert.nodes {
        let v = n.storage.to_storage().unwrap();
        assert!(matches!(v, Storage::Neural { .. }));
        for x in [-3.0 * s, 3.0 * s] {
            vmin = vmin.min(v.eval_f64(&[x]));
        }
    }
    let c: f64 = netlyap::sound::exact::parse_rational(&cert.level)
        .map(|q| num_traits::ToPrimitive::to_f64(&q).unwrap())
        .unwrap();
    assert!(
        c < vmin,
        "the committed c = {c} is below min face V = {vmin}"
    );
    let mut doc: Value = serde_json::from_slice(&bytes).unwrap();
    doc["level"] = Value::String(format!("{}", (vmin * 1.01).ceil() as u64));
    let v = netlyap_check::check_bytes("mg3", &text, "dnl", &serde_json::to_vec(&doc).unwrap());
    assert_eq!(v.exit_code(), 1, "{}{}", v.stdout(), v.stderr());
    // Rejected by (C3), or earlier by an `outside` leaf that is no longer outside.
    assert!(
        v.stdout().contains("c3") || v.stdout().contains("outside"),
        "{}",
        v.stdout()
    );
}
