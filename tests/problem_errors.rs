//! Bad problem files: each gives one line naming the file, line and column, exit code 2, and
//! no panic (issue 2, "Judged by").

use crate::common::netlyap;

const GOOD: &str = r#"format = "netlyap-problem/1"
name = "t"
[parameters]
J = "1.2"
g = "0.5"
[[node]]
name = "a"
states = ["x1"]
inputs = ["p1"]
outputs = ["y1"]
[node.dynamics]
x1 = "(-x1 - p1) / J"
[node.output]
y1 = "x1"
[node.domain]
x1 = ["-1", "1"]
[[node]]
name = "b"
states = ["x2"]
inputs = ["p2"]
outputs = ["y2"]
[node.dynamics]
x2 = "-x2 - p2"
[node.output]
y2 = "x2"
[node.domain]
x2 = ["-1", "1"]
[[coupling]]
name = "P_ab"
feeds = "a.p1"
F = "g*sin(u - w)"
args = [{ name = "u", output = "a.y1", at = "0" }, { name = "w", output = "b.y2", at = "1/2" }]
"#;

/// (description, edit of the good file, expected line, expected column, expected text).
fn cases() -> Vec<(&'static str, String, usize, usize, &'static str)> {
    vec![
        (
            "syntax error in an expression",
            GOOD.replace("(-x1 - p1) / J", "(-x1 - p1 / J"),
            12,
            20,
            "expected `)`",
        ),
        (
            "unknown variable",
            GOOD.replace("-x2 - p2", "-x2 - p3"),
            23,
            13,
            "unknown name `p3`",
        ),
        (
            "missing node (no [[node]] at all)",
            GOOD.split("[[node]]").next().unwrap().to_string(),
            1,
            1,
            "missing field `node`",
        ),
        (
            "coupling term naming a missing node",
            GOOD.replace("output = \"b.y2\"", "output = \"c.y2\""),
            32,
            75,
            "reads node `c`, which does not exist",
        ),
        (
            "coupling term feeding a missing node",
            GOOD.replace("feeds = \"a.p1\"", "feeds = \"z.p1\""),
            30,
            9,
            "feeds names node `z`, which does not exist",
        ),
        (
            "dynamics not zero at the origin",
            GOOD.replace("-x2 - p2", "-x2 - p2 + 0.25"),
            23,
            7,
            "the dynamics of x2 are 1/4 at the origin",
        ),
        (
            "dynamics not exactly known at the origin",
            GOOD.replace("-x2 - p2", "-x2 - p2 + cos(1) - cos(1)"),
            23,
            7,
            "cannot establish exactly",
        ),
        (
            "float parameter",
            GOOD.replace("J = \"1.2\"", "J = 1.2"),
            4,
            5,
            "TOML floats are not exact",
        ),
        (
            "origin not interior",
            GOOD.replace("x2 = [\"-1\", \"1\"]", "x2 = [\"0\", \"1\"]"),
            27,
            6,
            "lo < 0 < hi",
        ),
        (
            "TOML syntax error",
            GOOD.replace("name = \"t\"", "name = \"t"),
            2,
            10,
            "invalid basic string",
        ),
        (
            "unknown key",
            GOOD.replace("name = \"t\"", "name = \"t\"\ncolour = \"red\""),
            3,
            1,
            "unknown field `colour`",
        ),
        // Issue 12: an undefined value never turns into a defined one, and exact numbers
        // have the checker's limits (docs/problem-format.md, "Limits").
        (
            "an undefined factor under a power 0 (issue 12, 4)",
            GOOD.replace("-x2 - p2", "(-x2 - p2) * sqrt(x2 - pi - 10)^0"),
            23,
            7,
            "undefined at the origin",
        ),
        (
            "an undefined factor times 0 (issue 12, 4)",
            GOOD.replace("-x2 - p2", "-x2 - p2 + 0*sqrt(x2 - 1)"),
            23,
            7,
            "undefined at the origin",
        ),
        (
            "a parameter product chain beyond the size limit (issue 12, 3)",
            GOOD.replace(
                "g = \"0.5\"",
                "g = \"0.5\"\nz0 = \"1e1000\"\nz1 = \"z0*z0\"\nz2 = \"z1*z1\"\nz3 = \"z2*z2\"",
            ),
            9,
            7,
            "beyond the limit of 16384 bits",
        ),
        (
            "a literal longer than 2000 characters (issue 12, 3)",
            GOOD.replace("g = \"0.5\"", &format!("g = \"0.{}\"", "5".repeat(2000))),
            5,
            6,
            "number longer than 2000 characters",
        ),
        (
            "a decimal exponent beyond 1000 (issue 12, 3)",
            GOOD.replace("g = \"0.5\"", "g = \"5e1001\""),
            5,
            8,
            "decimal exponent too large",
        ),
        // Issue 13: every error names the fix when there is one.
        (
            "a neighbour's state in a node's dynamics (issue 13, 1)",
            GOOD.replace("-x2 - p2", "-x2 - p2 + x1"),
            23,
            18,
            "`x1` is a state of node a; a node's dynamics may use only its own variables — write the cross-node part as a [[coupling]] term",
        ),
        (
            "a neighbour's output in a node's dynamics (issue 13, 1)",
            GOOD.replace("-x2 - p2", "-x2 - p2 + y1"),
            23,
            18,
            "`y1` is an output of node a",
        ),
        (
            "`**` for a power (issue 13, 1)",
            GOOD.replace("-x2 - p2", "-x2 - p2 + x2**3"),
            23,
            21,
            "`**` is not an operator: write a power as `x^2`",
        ),
        (
            "a float quoted back as the fix (issue 13, 1)",
            GOOD.replace("g = \"0.5\"", "g = 0.5"),
            5,
            5,
            "parameter g: TOML floats are not exact; write the number as a string, \"0.5\"",
        ),
        (
            "a missing field names its table (issue 13, 1)",
            GOOD.replace(", output = \"b.y2\"", ""),
            32,
            52,
            "missing field `output` (in an entry of `args` of [[coupling]] \"P_ab\"): every argument names the output it reads",
        ),
        (
            "a missing `feeds` names its coupling term (issue 13, 1)",
            GOOD.replace("feeds = \"a.p1\"", ""),
            28,
            1,
            "missing field `feeds` (in [[coupling]] \"P_ab\"): a coupling term names the input it feeds",
        ),
        (
            "a misspelt key in an argument names its table (issue 13, 1)",
            GOOD.replace("output = \"b.y2\"", "outptu = \"b.y2\""),
            32,
            66,
            "unknown field `outptu`, expected one of `name`, `output`, `at` (in an entry of `args` of [[coupling]] \"P_ab\")",
        ),
        (
            "dynamics for a non-state",
            GOOD.replace(
                "x1 = \"(-x1 - p1) / J\"",
                "x1 = \"(-x1 - p1) / J\"\nx9 = \"0\"",
            ),
            13,
            6,
            "`x9` is not a state",
        ),
    ]
}

#[test]
fn bad_problem_files_give_one_line_errors_with_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.toml");
    std::fs::write(&good, GOOD).unwrap();
    let (code, _, err) = netlyap(&["info", good.to_str().unwrap()], dir.path());
    assert_eq!(code, 0, "the good file must pass: {err}");
    for (what, text, line, col, msg) in cases() {
        assert_ne!(text, GOOD, "{what}: the edit did not apply");
        let f = dir.path().join("bad.toml");
        std::fs::write(&f, &text).unwrap();
        let (code, out, err) = netlyap(&["info", "bad.toml"], dir.path());
        assert_eq!(code, 2, "{what}: exit code (stderr: {err})");
        assert!(out.is_empty(), "{what}: nothing on stdout, got {out}");
        assert!(!err.contains("panicked"), "{what}: panic: {err}");
        let lines: Vec<&str> = err.lines().collect();
        assert_eq!(lines.len(), 1, "{what}: one line, got {err:?}");
        let prefix = format!("netlyap: bad.toml:{line}:{col}: ");
        assert!(
            lines[0].starts_with(&prefix),
            "{what}: expected prefix {prefix:?}, got {:?}",
            lines[0]
        );
        assert!(
            lines[0].contains(msg),
            "{what}: expected {msg:?} in {:?}",
            lines[0]
        );
    }
}

/// Files with several errors: every one is reported, one line each, in file order (issue 13).
/// (line, column, expected text) of one error.
type Located = (usize, usize, &'static str);

fn several() -> Vec<(&'static str, String, Vec<Located>)> {
    vec![
        (
            "two float parameters",
            GOOD.replace("J = \"1.2\"", "J = 1.2")
                .replace("g = \"0.5\"", "g = 0.5"),
            vec![
                (
                    4,
                    5,
                    "parameter J: TOML floats are not exact; write the number as a string, \"1.2\"",
                ),
                (
                    5,
                    5,
                    "parameter g: TOML floats are not exact; write the number as a string, \"0.5\"",
                ),
            ],
        ),
        (
            "a neighbour's state in both nodes' dynamics",
            GOOD.replace("-x2 - p2", "-x2 - p2 + x1")
                .replace("(-x1 - p1) / J", "(-x1 - p1 + x2) / J"),
            vec![
                (
                    12,
                    19,
                    "unknown name `x2` in node a dynamics of x1: `x2` is a state of node b",
                ),
                (
                    23,
                    18,
                    "unknown name `x1` in node b dynamics of x2: `x1` is a state of node a",
                ),
            ],
        ),
    ]
}

#[test]
fn a_file_with_several_errors_reports_them_all() {
    let dir = tempfile::tempdir().unwrap();
    for (what, text, want) in several() {
        assert_ne!(text, GOOD, "{what}: the edit did not apply");
        std::fs::write(dir.path().join("bad.toml"), &text).unwrap();
        let (code, out, err) = netlyap(&["info", "bad.toml"], dir.path());
        assert_eq!(code, 2, "{what}: exit code (stderr: {err})");
        assert!(out.is_empty(), "{what}: nothing on stdout, got {out}");
        let lines: Vec<&str> = err.lines().collect();
        assert_eq!(
            lines.len(),
            want.len(),
            "{what}: one line per error, got {err:?}"
        );
        for (got, (line, col, msg)) in lines.iter().zip(&want) {
            let prefix = format!("netlyap: bad.toml:{line}:{col}: ");
            assert!(
                got.starts_with(&prefix),
                "{what}: expected prefix {prefix:?}, got {got:?}"
            );
            assert!(got.contains(msg), "{what}: expected {msg:?} in {got:?}");
        }
    }
}

#[test]
fn at_is_optional_and_defaults_to_zero() {
    // Issue 13: `at` may be left out when the set point is 0; the file is the same problem
    // as with `at = "0"` written out (the derived set points agree).
    let dir = tempfile::tempdir().unwrap();
    let without = GOOD.replace(", at = \"0\"", "");
    assert_ne!(without, GOOD);
    let mut outs = Vec::new();
    for (name, text) in [("with.toml", GOOD.to_string()), ("without.toml", without)] {
        std::fs::write(dir.path().join(name), text).unwrap();
        let (code, out, err) = netlyap(&["info", name], dir.path());
        assert_eq!(code, 0, "{name}: {err}");
        // Drop the header line (its hash differs with the file's bytes).
        outs.push(out.lines().skip(1).collect::<Vec<_>>().join("\n"));
    }
    assert_eq!(outs[0], outs[1]);
}

#[test]
fn unreadable_problem_file_is_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let (code, _, err) = netlyap(&["info", "does-not-exist.toml"], dir.path());
    assert_eq!(code, 2);
    assert!(
        err.contains("does-not-exist.toml") && err.contains("cannot read"),
        "{err}"
    );
}
