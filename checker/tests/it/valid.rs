use super::fixtures::*;
use netlyap_check::Outcome;

fn assert_valid(problem: &str, cert: &serde_json::Value) -> String {
    match check(problem, cert) {
        Outcome::Valid { claim } => claim,
        o => panic!("expected VALID, got {o:?}"),
    }
}

#[test]
fn scalar_exact_quadratic_by_hand() {
    // Hand proof: G = -x² + 2x·(3x/2) = 2x², Hessian 4 ≻ 0 on the whole box (one T leaf);
    // V(±1) = 1 > c = 1/2; A = -(-1) - 1/2 = 1/2.
    let claim = assert_valid(SCALAR, &scalar_cert("exact", false));
    assert!(claim.contains("mode: exact -- about the true nonlinear network"), "{claim}");
    assert!(claim.contains("X_n1 = [-1, 1] for (x)"), "{claim}");
    assert!(claim.contains("c = 1/2, network margin epsilon = 1/2, scale s = 1"), "{claim}");
    assert!(claim.contains(&format!("problem: scalar (sha256 {})", netlyap_check::sha256_hex(SCALAR.as_bytes()))));
    assert!(claim.contains("Omega_c = { x in X_n1 : V_n1(x_n1) <= c }"), "{claim}");
}

#[test]
fn scalar_linearized_quadratic_by_hand() {
    // G = u² + 2ux - 3/2 x² + 2x² - 2xu = u² + x²/2; Φ = 1/4 - 1 - 3/2 = -9/4; A = 5/4.
    let claim = assert_valid(SCALAR, &scalar_cert("linearized", false));
    assert!(claim.contains("ONLY about the network with linearised coupling u = M y"), "{claim}");
}

#[test]
fn scalar_bounded_quadratic_by_hand() {
    let claim = assert_valid(SCALAR, &scalar_cert("bounded", false));
    assert!(claim.contains("mode: bounded -- about the true nonlinear network"), "{claim}");
}

#[test]
fn scalar_neural_all_modes() {
    for mode in ["exact", "linearized", "bounded"] {
        let c = search(SCALAR, scalar_cert(mode, true));
        assert_valid(SCALAR, &c);
        let n = c["nodes"][0]["c2"][0]["tree"].as_array().unwrap().len();
        assert!(n > 1, "{mode}: the neural C2 needs a real tree");
    }
}

#[test]
fn two_linear_two_pieces() {
    // G_0 = x_b²/4 + x_a²/4, G_1 = x_a²/4; R = Σ E_pᵀ Q_p E_p; Φ = [[-9/4, 1], [1, -9/4]].
    assert_valid(TWO_LINEAR, &two_linear_cert());
}

#[test]
fn two_sin_nonlinear() {
    let c = search(TWO_SIN, two_sin_cert());
    let claim = assert_valid(TWO_SIN, &c);
    assert!(claim.contains("X_a = [-1/2, 1/2] for (xa)"));
    assert!(claim.contains("V_a(x_a) + V_b(x_b) <= c"));
}

#[test]
fn scale_shrinks_boxes() {
    let mut c = scalar_cert("exact", false);
    c["scale"] = serde_json::json!("1/2");
    c["level"] = serde_json::json!("1/8");
    c["nodes"][0]["c2"][0]["box"] = serde_json::json!([["-1/2", "1/2"]]);
    c["nodes"][0]["c3"] = serde_json::json!([{"box": [["-1/2", "-1/2"]], "tree": ["N"]}, {"box": [["1/2", "1/2"]], "tree": ["N"]}]);
    let claim = assert_valid(SCALAR, &c);
    assert!(claim.contains("X_n1 = [-1/2, 1/2]"));
}

/// The producer's committed certificates (if any) check, and mutations of them do not.
#[test]
fn committed_certificates() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../certificates");
    let Ok(cases) = std::fs::read_dir(&root) else { return };
    for case in cases.flatten() {
        let problem = case.path().join("problem.toml");
        let Ok(ptext) = std::fs::read_to_string(&problem) else { continue };
        for f in std::fs::read_dir(case.path()).unwrap().flatten() {
            let path = f.path();
            if !path.to_string_lossy().ends_with(".cert.json") {
                continue;
            }
            let out = netlyap_check::run(&problem, &path);
            assert!(matches!(out, Outcome::Valid { .. }), "{}: {out:?}", path.display());
            let mut c: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            let level = super::fixtures::q(c["level"].as_str().unwrap());
            c["level"] = serde_json::json!((level * super::fixtures::q("1000")).to_string());
            let out = check(&ptext, &c);
            // (C3) (central: (Z3) containment) fails, or an `outside` leaf (format 2) that is
            // no longer outside.
            assert!(
                matches!(&out, Outcome::Invalid(m) if m.contains(" c3[") || m.contains("containment state") || m.contains("outside")),
                "{}: {out:?}",
                path.display()
            );
        }
    }
}
