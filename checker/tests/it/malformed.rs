use super::fixtures::*;
use netlyap_check::{check_bytes, Outcome};
use serde_json::json;

fn malformed_cert(text: &str) -> String {
    match check_bytes("problem.toml", SCALAR.as_bytes(), "cert.json", text.as_bytes()) {
        Outcome::Malformed(m) => m,
        o => panic!("expected malformed, got {o:?}"),
    }
}
fn malformed_problem(text: &str) -> String {
    match check_bytes("problem.toml", text.as_bytes(), "cert.json", b"{}") {
        Outcome::Malformed(m) => m,
        o => panic!("expected malformed, got {o:?}"),
    }
}

#[test]
fn truncated_json() {
    let s = scalar_cert("exact", false).to_string();
    for cut in [0, 1, s.len() / 3, s.len() / 2, s.len() - 1] {
        let m = malformed_cert(&s[..cut]);
        assert!(m.starts_with("cert.json:"), "{m}");
    }
    assert!(malformed_cert(&s[..s.len() / 2]).contains("EOF while parsing"));
}

#[test]
fn numbers_must_be_strings() {
    let mut c = scalar_cert("exact", false);
    c["level"] = json!(0.5);
    let m = malformed_cert(&c.to_string());
    assert!(m.starts_with("cert.json:1:") && m.contains("invalid type: floating point `0.5`, expected a string"), "{m}");
    let mut c = scalar_cert("exact", false);
    c["nodes"][0]["supply"] = json!([[-1]]);
    assert!(malformed_cert(&c.to_string()).contains("invalid type: integer `-1`, expected a string"));
}

#[test]
fn bad_number_strings() {
    for (v, m) in [
        ("NaN", "cert.json: level: not an exact number: \"NaN\" (expected an integer, a decimal or p/q): malformed digits"),
        ("inf", "cert.json: level: not an exact number: \"inf\" (expected an integer, a decimal or p/q): malformed digits"),
        ("1/0", "cert.json: level: zero denominator in \"1/0\""),
        ("1e99999", "cert.json: level: not an exact number: \"1e99999\" (expected an integer, a decimal or p/q): exponent beyond ±1000"),
    ] {
        let mut c = scalar_cert("exact", false);
        c["level"] = json!(v);
        assert_eq!(malformed_cert(&c.to_string()), m);
    }
    let mut c = scalar_cert("exact", false);
    c["nodes"][0]["supply"][0][0] = json!("9".repeat(100_000));
    assert_eq!(malformed_cert(&c.to_string()), "cert.json: nodes[0].supply[0][0]: number longer than 2000 characters");
    let mut c = scalar_cert("exact", false);
    c["nodes"][0]["c2"][0]["tree"] = json!(["S 0 x"]);
    assert!(malformed_cert(&c.to_string()).starts_with("cert.json: nodes[0].c2[0].tree[0]: not an exact number"));
    c["nodes"][0]["c2"][0]["tree"] = json!(["X"]);
    assert_eq!(
        malformed_cert(&c.to_string()),
        "cert.json: nodes[0].c2[0].tree[0]: bad tree entry \"X\" (expected \"S j p\", \"N\", \"C\", \"T\", \"H\", \"TB\", \"HB\" or \"O\")"
    );
}

#[test]
fn version_unknown_and_duplicate_keys() {
    let mut c = scalar_cert("exact", false);
    c["format_version"] = json!(4);
    assert_eq!(malformed_cert(&c.to_string()), "cert.json: format_version: expected 1, 2 or 3, got 4");
    let mut c = scalar_cert("exact", false);
    c["extra"] = json!("1");
    assert!(malformed_cert(&c.to_string()).contains("unknown field `extra`"));
    let mut c = scalar_cert("exact", false);
    c["nodes"][0]["c2"][0]["foo"] = json!(1);
    assert!(malformed_cert(&c.to_string()).contains("unknown field `foo`"));
    let s = scalar_cert("exact", false).to_string().replacen("\"level\":\"1/2\"", "\"level\":\"1/2\",\"level\":\"1/4\"", 1);
    assert!(malformed_cert(&s).contains("duplicate field `level`"), "{s}");
    let mut c = scalar_cert("exact", false);
    c["mode"] = json!("fast");
    assert_eq!(malformed_cert(&c.to_string()), "cert.json: mode: unknown mode \"fast\" (expected exact, linearized or bounded)");
    let mut c = scalar_cert("exact", false);
    c["problem"]["sha256"] = json!("ABC");
    assert_eq!(malformed_cert(&c.to_string()), "cert.json: problem.sha256: expected 64 lowercase hex digits");
    let mut c = scalar_cert("exact", false);
    c["meta"] = json!([1]);
    assert!(malformed_cert(&c.to_string()).contains("invalid type: sequence, expected a map"));
    let mut c = scalar_cert("exact", false);
    c["nodes"][0]["storage"]["type"] = json!("cubic");
    assert_eq!(malformed_cert(&c.to_string()), "cert.json: nodes[0].storage.type: unknown type \"cubic\"");
}

#[test]
fn deep_nesting() {
    let deep = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
    let s = scalar_cert("exact", false).to_string().replacen("\"meta\":{", &format!("\"meta\":{{\"x\":{deep},"), 1);
    assert!(malformed_cert(&s).contains("recursion limit exceeded"));
    let mut e = "x".to_string();
    for _ in 0..2000 {
        e = format!("({e})");
    }
    let p = SCALAR.replace("x = \"-x + u\"", &format!("x = \"-x + u + 0*{e}\""));
    assert!(malformed_problem(&p).contains("nesting deeper than 256"));
    let p = SCALAR.replace("x = \"-x + u\"", &format!("x = \"-x + u{}\"", " + 0*x".repeat(3000)));
    assert!(malformed_problem(&p).contains("expression deeper than 400"));
}

#[test]
fn problem_errors_have_positions() {
    let cases: Vec<(String, &str)> = vec![
        (SCALAR.replace("k = \"1/2\"", "k = 0.5"), "problem.toml:6:5: TOML floats are not exact: write the number as a string"),
        (
            SCALAR.replace("x = \"-x + u\"", "x = \"-x + v\""),
            "problem.toml:15:11: unknown name `v` (not a parameter or a variable in scope here)",
        ),
        (
            SCALAR.replace("x = \"-x + u\"", "x = \"-x + u + 1\""),
            "problem.toml:15:5: node n1: the dynamics of state x is 1 at the origin, not 0",
        ),
        (
            SCALAR.replace("x = \"-x + u\"", "x = \"-x + u + sin(k)\""),
            "problem.toml:15:5: node n1: the dynamics of state x cannot be established to be exactly 0 at the origin",
        ),
        (
            SCALAR.replace("x = \"-x + u\"", "x = \"-x + u/(k - 1/2)\""),
            "problem.toml:15:5: node n1: the dynamics of state x at the origin: division by zero",
        ),
        (
            SCALAR.replace("description", "descr"),
            "problem.toml:3:1: unknown field `descr`, expected one of `format`, `name`, `description`, `parameters`, `node`, `coupling`",
        ),
        (
            SCALAR.replace("netlyap-problem/1", "netlyap-problem/2"),
            "problem.toml:1:10: format must be \"netlyap-problem/1\", not \"netlyap-problem/2\"",
        ),
        (SCALAR.replace("k = \"1/2\"", "k = \"2*m\"\nm = \"k\""), "problem.toml:6:5: parameters depend on each other in a cycle"),
        (SCALAR.replace("x = [\"-1\", \"1\"]", "x = [\"1\", \"2\"]"), "problem.toml:19:5: the domain of x must satisfy lo < 0 < hi"),
        (SCALAR.replace("feeds = \"n1.u\"", "feeds = \"n2.u\""), "problem.toml:23:9: no node named `n2`"),
        (
            SCALAR.replace("outputs = [\"y\"]", "outputs = [\"x\"]"),
            "problem.toml:13:12: `x` is declared twice (states, inputs, secondary inputs and outputs must be unique)",
        ),
        (
            SCALAR.replace("[node.output]", "[node.output]\nz = \"x\""),
            "problem.toml:16:1: output has an entry `z` that is not one of [\"y\"]",
        ),
        (
            SCALAR.replace("F = \"-k*a\"", "F = \"-k*a^2^2\""),
            "problem.toml:24:12: `^` cannot be chained (write a^(b*c) as an integer power of one atom)",
        ),
        ("a = [".to_string(), "problem.toml:1:6: invalid array expected `]`"),
    ];
    for (p, want) in cases {
        let m = malformed_problem(&p);
        assert_eq!(m, want);
    }
}
