use super::fixtures::*;
use std::process::Command;

fn run(problem: &str, cert: &str) -> (i32, String, String) {
    let dir = std::env::temp_dir().join(format!("netlyap-check-cli-{}-{}", std::process::id(), cert.len()));
    std::fs::create_dir_all(&dir).unwrap();
    let (p, c) = (dir.join("problem.toml"), dir.join("cert.json"));
    std::fs::write(&p, problem).unwrap();
    std::fs::write(&c, cert).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_netlyap-check")).arg(&p).arg(&c).output().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    (out.status.code().unwrap(), String::from_utf8(out.stdout).unwrap(), String::from_utf8(out.stderr).unwrap())
}

#[test]
fn valid_invalid_malformed_exit_codes() {
    let c = scalar_cert("exact", false);
    let (code, out, err) = run(SCALAR, &c.to_string());
    assert_eq!((code, err.as_str()), (0, ""));
    assert!(out.ends_with("\nVALID\n") && out.starts_with("problem: scalar (sha256 "), "{out}");
    let mut bad = c.clone();
    bad["level"] = serde_json::json!("2");
    let (code, out, err) = run(SCALAR, &bad.to_string());
    assert_eq!((code, out.as_str(), err.as_str()), (1, "INVALID: node n1 c3[0] leaf 0: natural lower bound -1.000e0 is not > 0\n", ""));
    let (code, out, err) = run(SCALAR, "{");
    assert_eq!((code, out.as_str()), (2, ""));
    assert!(err.contains("cert.json:1:1: EOF while parsing") && err.lines().count() == 1, "{err}");
    let (code, _, err) = run("format = 1", &c.to_string());
    assert_eq!(code, 2);
    assert!(err.contains("problem.toml:1:10: invalid type"), "{err}");
}

#[test]
fn usage_and_missing_files() {
    let out = Command::new(env!("CARGO_BIN_EXE_netlyap-check")).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = Command::new(env!("CARGO_BIN_EXE_netlyap-check")).args(["/nonexistent/p.toml", "/nonexistent/c.json"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).starts_with("/nonexistent/p.toml: cannot read"));
}
