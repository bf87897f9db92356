//! Malformed inputs (issue 5): a table of bad problem files through the `netlyap` binary
//! (`netlyap info`) and the checker's problem parser, and a table of bad certificates
//! through `netlyap_check::check_bytes` — truncated, wrong types, huge or NaN numbers, deep
//! nesting, duplicated or unknown keys, wrong version — each with its expected exit code
//! and message (`{pos}` in an expected message stands for `LINE:COL`), and never a panic.
//! Then determinism and atomic output of `netlyap certify`: identical bytes with 1 and 2
//! threads, and a failed run leaves no certificate and no temporary file behind.

use std::path::Path;
use std::process::Command;

use netlyap_check::check_bytes;
use serde_json::json;

use crate::common::repo;

/// A small valid problem (two nodes, one coupling term).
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

/// `{pos}` matches `LINE:COL` (digits:digits); everything else literally.
fn matches(pat: &str, line: &str) -> bool {
    let Some((a, b)) = pat.split_once("{pos}") else {
        return pat == line;
    };
    let Some(rest) = line.strip_prefix(a) else {
        return false;
    };
    let Some(mid) = rest.strip_suffix(b) else {
        return false;
    };
    let mut it = mid.splitn(2, ':');
    let ok =
        |s: Option<&str>| s.is_some_and(|s| !s.is_empty() && s.bytes().all(|c| c.is_ascii_digit()));
    ok(it.next()) && ok(it.next())
}

fn rep(from: &str, to: &str) -> Vec<u8> {
    assert_eq!(GOOD.matches(from).count(), 1, "{from:?}");
    GOOD.replacen(from, to, 1).into_bytes()
}

const NAN_P: &str = "netlyap: bad.toml:4:5: parameter J: `nan` is not a finite number (numbers are exact, written as strings, e.g. \"1.5\")";
const INF_P: &str = "netlyap: bad.toml:4:5: parameter J: `inf` is not a finite number (numbers are exact, written as strings, e.g. \"1.5\")";
const FLOAT_C: &str = "problem.toml:4:5: TOML floats are not exact: write the number as a string";

/// (what, bytes, `netlyap info` exit code and stderr line, checker exit code and first
/// stderr line; the checker reads the problem first, so it is given the certificate `{}`).
type ProblemCase = (&'static str, Vec<u8>, i32, &'static str, u8, &'static str);

fn problem_cases() -> Vec<ProblemCase> {
    let cut = GOOD.find("(-x1 - p1").unwrap() + 4;
    let mut non_utf8 = GOOD.as_bytes().to_vec();
    non_utf8.insert(40, 0xff);
    let deep_expr = format!("J = \"{}1.2{}\"", "(".repeat(5000), ")".repeat(5000));
    let deep_toml = format!("J = {}{}", "[".repeat(5000), "]".repeat(5000));
    let deep_inline = format!("J = {}1{}", "{a=".repeat(3000), "}".repeat(3000));
    let huge_exact = format!("J = \"1{}\"", "0".repeat(100_000));
    let j = "J = \"1.2\"";
    let d1 = "x1 = [\"-1\", \"1\"]";
    let x2 = "x2 = \"-x2 - p2\"";
    vec![
        ("empty file", Vec::new(), 2, "netlyap: bad.toml:1:1: missing field `format`", 2, "problem.toml:1:1: missing field `format`"),
        ("not UTF-8", non_utf8, 2, "netlyap: bad.toml:1:1: the problem file is not valid UTF-8 (byte 40)", 2, "problem.toml: not UTF-8"),
        (
            "truncated inside a string",
            GOOD.as_bytes()[..cut].to_vec(),
            2,
            "netlyap: bad.toml:12:11: invalid basic string",
            2,
            "problem.toml:12:11: invalid basic string",
        ),
        (
            "truncated inside a table header",
            GOOD.as_bytes()[..GOOD.find("[node.output]").unwrap() + 6].to_vec(),
            2,
            "netlyap: bad.toml:13:6: invalid table header expected `.`, `]`",
            2,
            "problem.toml:13:6: invalid table header expected `.`, `]`",
        ),
        (
            "wrong version",
            rep("netlyap-problem/1", "netlyap-problem/2"),
            2,
            "netlyap: bad.toml:1:10: expected format = \"netlyap-problem/1\", found \"netlyap-problem/2\"",
            2,
            "problem.toml:1:10: format must be \"netlyap-problem/1\", not \"netlyap-problem/2\"",
        ),
        (
            "wrong type: states a string",
            rep("states = [\"x1\"]", "states = \"x1\""),
            2,
            "netlyap: bad.toml:8:10: invalid type: string \"x1\", expected a sequence (in [[node]] \"a\")",
            2,
            "problem.toml:8:10: invalid type: string \"x1\", expected a sequence",
        ),
        (
            "wrong type: name an integer",
            rep("name = \"t\"", "name = 3"),
            2,
            "netlyap: bad.toml:2:8: invalid type: integer `3`, expected a string",
            2,
            "problem.toml:2:8: invalid type: integer `3`, expected a string",
        ),
        (
            "wrong type: a domain bound a boolean",
            rep(d1, "x1 = [\"-1\", true]"),
            2,
            "netlyap: bad.toml:16:13: node a domain of x1: expected an exact number, found a boolean",
            2,
            "problem.toml:16:13: a domain bound is a string or an integer (TOML floats are not exact)",
        ),
        (
            "wrong type: a node as a table, not an array of tables",
            rep("[[node]]\nname = \"b\"", "[node]\nname = \"b\""),
            2,
            "netlyap: bad.toml:17:1: invalid table header duplicate key `node` in document root",
            2,
            "problem.toml:17:1: invalid table header duplicate key `node` in document root",
        ),
        (
            "huge decimal exponent",
            rep(j, "J = \"1e999999\""),
            2,
            "netlyap: bad.toml:4:8: parameter J: decimal exponent too large (at most ±1000, the limit)",
            2,
            "problem.toml:4:6: bad number `1e999999`: exponent beyond ±1000",
        ),
        (
            "huge exponent in a domain bound",
            rep(d1, "x1 = [\"-1e999999\", \"1\"]"),
            2,
            "netlyap: bad.toml:16:11: node a domain of x1: decimal exponent too large (at most ±1000, the limit)",
            2,
            "problem.toml:16:9: bad number `1e999999`: exponent beyond ±1000",
        ),
        (
            "huge TOML integer",
            rep(j, "J = 99999999999999999999999"),
            2,
            "netlyap: bad.toml:4:5: number too large to fit in target type",
            2,
            "problem.toml:4:5: number too large to fit in target type",
        ),
        ("NaN as a TOML float", rep(j, "J = nan"), 2, NAN_P, 2, FLOAT_C),
        ("inf as a TOML float", rep(j, "J = inf"), 2, INF_P, 2, FLOAT_C),
        (
            "NaN as a name",
            rep(j, "J = \"nan\""),
            2,
            "netlyap: bad.toml:4:6: unknown name `nan` in parameter J (parameters may use numbers, pi, functions and other parameters)",
            2,
            "problem.toml:4:6: unknown name `nan` (not a parameter or a variable in scope here)",
        ),
        (
            "division by an exact zero",
            rep(x2, "x2 = \"-x2 - p2 + x2/0\""),
            2,
            "netlyap: bad.toml:23:7: node b: cannot establish exactly that the dynamics of x2 vanish at the origin: it is undefined at the origin",
            2,
            "problem.toml:23:6: node b: the dynamics of state x2 at the origin: division by zero",
        ),
        (
            "5000 nested parentheses",
            rep(j, &deep_expr),
            2,
            "netlyap: bad.toml:4:206: parameter J: expression nested too deeply",
            2,
            "problem.toml:4:263: nesting deeper than 256",
        ),
        ("5000 nested TOML arrays", rep(j, &deep_toml), 2, "netlyap: bad.toml:4:84: recursion limit exceeded", 2, "problem.toml:4:84: recursion limit exceeded"),
        (
            "3000 nested inline tables",
            rep(j, &deep_inline),
            2,
            "netlyap: bad.toml:4:242: recursion limit exceeded",
            2,
            "problem.toml:4:242: recursion limit exceeded",
        ),
        (
            "duplicated key",
            rep("name = \"t\"", "name = \"t\"\nname = \"u\""),
            2,
            "netlyap: bad.toml:3:1: duplicate key `name` in document root",
            2,
            "problem.toml:3:1: duplicate key `name` in document root",
        ),
        (
            "duplicated parameter",
            rep("g = \"0.5\"", "g = \"0.5\"\ng = \"0.6\""),
            2,
            "netlyap: bad.toml:6:1: duplicate key `g` in table `parameters`",
            2,
            "problem.toml:6:1: duplicate key `g` in table `parameters`",
        ),
        (
            "duplicated dynamics entry",
            rep(x2, "x2 = \"-x2 - p2\"\nx2 = \"-x2\""),
            2,
            "netlyap: bad.toml:24:1: duplicate key `x2` in table `node.dynamics`",
            2,
            "problem.toml:24:1: duplicate key `x2` in table `node.dynamics`",
        ),
        (
            "unknown top-level key",
            rep("name = \"t\"", "name = \"t\"\nversion = 1"),
            2,
            "netlyap: bad.toml:3:1: unknown field `version`, expected one of `format`, `name`, `description`, `parameters`, `node`, `coupling`",
            2,
            "problem.toml:3:1: unknown field `version`, expected one of `format`, `name`, `description`, `parameters`, `node`, `coupling`",
        ),
        (
            "unknown key in an argument",
            rep("at = \"1/2\" }", "at = \"1/2\", scale = \"2\" }"),
            2,
            "netlyap: bad.toml:32:95: unknown field `scale`, expected one of `name`, `output`, `at` (in an entry of `args` of [[coupling]] \"P_ab\")",
            2,
            "problem.toml:32:95: unknown field `scale`, expected one of `name`, `output`, `at`",
        ),
        // Huge but exact is fine: accepted quickly, no panic.
        // Issue 12: both readers limit a literal to 2000 characters.
        (
            "a 100001-digit exact parameter (beyond the literal limit)",
            rep(j, &huge_exact),
            2,
            "netlyap: bad.toml:4:6: parameter J: number longer than 2000 characters (the limit)",
            2,
            "problem.toml:4:6: number longer than 2000 characters (the limit)",
        ),
    ]
}

fn run_info(bytes: &[u8], dir: &Path) -> (i32, String, String) {
    std::fs::write(dir.join("bad.toml"), bytes).unwrap();
    crate::common::netlyap(&["info", "bad.toml"], dir)
}

#[test]
fn bad_problem_files_in_the_producer_and_the_checker() {
    let dir = tempfile::tempdir().unwrap();
    let (code, _, err) = run_info(GOOD.as_bytes(), dir.path());
    assert_eq!(code, 0, "the good file must pass: {err}");
    let mut bad = Vec::new();
    let mut table = Vec::new();
    for (what, bytes, code, msg, ccode, cmsg) in problem_cases() {
        let (c, out, err) = run_info(&bytes, dir.path());
        let line = err.lines().next().unwrap_or("").to_string();
        let v = check_bytes("problem.toml", &bytes, "cert.json", b"{}");
        let cline = v.stderr().lines().next().unwrap_or("").to_string();
        table.push(format!(
            "| {what} | {c} | `{}` | {} | `{}` |",
            &line[..line.len().min(140)],
            v.exit_code(),
            &cline[..cline.len().min(140)]
        ));
        let one_line =
            err.lines().count() == usize::from(code != 0) && (code == 0 || out.is_empty());
        if c != code || !one_line || err.contains("panicked") || (code != 0 && !matches(msg, &line))
        {
            bad.push(format!(
                "netlyap info, {what}: expected {code} {msg:?}, got {c} {err:?}"
            ));
        }
        // (That it is one line is `checker_malformed_problem_messages_are_one_line`.)
        if v.exit_code() != ccode || !v.stdout().is_empty() || !matches(cmsg, &cline) {
            bad.push(format!(
                "checker, {what}: expected {ccode} {cmsg:?}, got {} {:?}",
                v.exit_code(),
                v.stderr()
            ));
        }
    }
    println!("{}", table.join("\n"));
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

/// The `meta` object of the committed mg3 linearized certificate.
const META: &str = "\"meta\": {\n    \"method\": \"quadratic\",\n    \"producer\": \"netlyap 0.1.0\",\n    \"samples\": 400,\n    \"seed\": 1\n  }";

fn base_cert() -> (Vec<u8>, String) {
    let p = std::fs::read(repo("certificates/mg3/problem.toml")).unwrap();
    let c =
        std::fs::read_to_string(repo("certificates/mg3/quadratic-linearized.cert.json")).unwrap();
    (p, c)
}

/// The base certificate with `from` (occurring exactly once) replaced by `to`.
fn crep(base: &str, from: &str, to: &str) -> Vec<u8> {
    assert_eq!(base.matches(from).count(), 1, "{from:?}");
    base.replacen(from, to, 1).into_bytes()
}

/// The base certificate with the first `from` (node 0's, in document order) replaced.
fn crep_first(base: &str, from: &str, to: &str) -> Vec<u8> {
    assert!(base.contains(from), "{from:?}");
    base.replacen(from, to, 1).into_bytes()
}

/// A left comb of depth n + 1 over variable 1 (x in [-3, 3]): splits at -3 + 3/2^k for
/// k = 0..=n, then n + 2 `H` leaves.
fn comb(n: u32) -> String {
    let mut t: Vec<String> = vec!["\"S 1 0\"".into()];
    for k in 1..=n {
        let d = num_bigint::BigInt::from(1) << k;
        t.push(format!("\"S 1 -{}/{d}\"", (&d - 1) * 3));
    }
    t.extend((0..n + 2).map(|_| "\"H\"".to_string()));
    format!("\"tree\": [{}]", t.join(", "))
}

/// (what, certificate bytes, exit code, expected first line: stderr for 2, stdout for 0/1).
/// A pattern ending in `...` is a prefix.
type CertCase = (&'static str, Vec<u8>, u8, String);

fn cert_cases(c: &str) -> Vec<CertCase> {
    let lvl = "\"level\": \"14069653759/16777216\"";
    let with_level = |v: &str| crep(c, lvl, &format!("\"level\": {v}"));
    let num = |v: &str| crep(c, lvl, &format!("\"level\": \"{v}\""));
    let not_exact = |v: &str, why: &str| {
        format!("cert.json: level: not an exact number: \"{v}\" (expected an integer, a decimal or p/q): {why}")
    };
    let meta = "\"meta\": {";
    let tree0 = "\"tree\": [\n            \"T\"\n          ]";
    let at_nodes = c.find("\"nodes\": [").unwrap() + "\"nodes\": [".len();
    let at_name = c.find("\"name\": \"mg3\"").unwrap() + "\"name\": \"m".len();
    let mut non_utf8 = c.as_bytes().to_vec();
    non_utf8.insert(c.find("mg3").unwrap() + 1, 0xff);
    let mut bom = b"\xef\xbb\xbf".to_vec();
    bom.extend_from_slice(c.as_bytes());
    let deep_meta = format!(
        "\"meta\": {{\"a\": {}{}, ",
        "[".repeat(200),
        "]".repeat(200)
    );
    let deep_obj = format!(
        "\"meta\": {}{{}}{}, \"x\": {{",
        "{\"a\": ".repeat(100_000),
        "}".repeat(100_000)
    );
    let s = String::from;
    vec![
        ("empty file", Vec::new(), 2, s("cert.json:1:0: EOF while parsing a value")),
        ("not JSON", b"hello".to_vec(), 2, s("cert.json:1:1: expected value")),
        ("a UTF-8 byte-order mark", bom, 2, s("cert.json:1:1: expected value")),
        ("a byte that is not UTF-8", non_utf8, 2, s("cert.json:{pos}: invalid unicode code point")),
        ("truncated after `\"nodes\": [`", c.as_bytes()[..at_nodes].to_vec(), 2, s("cert.json:{pos}: EOF while parsing a list")),
        ("truncated inside a string", c.as_bytes()[..at_name].to_vec(), 2, s("cert.json:{pos}: EOF while parsing a string")),
        ("an empty array", b"[]".to_vec(), 2, s("cert.json:1:0: invalid type: sequence, expected an object")),
        ("null", b"null".to_vec(), 2, s("cert.json:1:4: invalid type: null, expected an object")),
        ("wrong type: scale a JSON number", crep(c, "\"scale\": \"1\"", "\"scale\": 1"), 2, s("cert.json:{pos}: invalid type: integer `1`, expected a string")),
        ("wrong type: a supply entry a JSON float", crep(c, "\"437132231/4194304\",\n          \"-478954197", "0.5,\n          \"-478954197"), 2, s("cert.json:{pos}: invalid type: floating point `0.5`, expected a string")),
        ("wrong type: format_version a string", crep(c, "\"format_version\": 3", "\"format_version\": \"1\""), 2, s("cert.json:{pos}: invalid type: string \"1\", expected u64")),
        ("wrong type: format_version 1.0", crep(c, "\"format_version\": 3", "\"format_version\": 1.0"), 2, s("cert.json:{pos}: invalid type: floating point `1.0`, expected u64")),
        ("wrong type: a negative pivot index", crep(c, "\"order\": [\n      0,", "\"order\": [\n      -2,"), 2, s("cert.json:{pos}: invalid value: integer `-2`, expected u64")),
        ("wrong shape: a box entry with one bound", crep(c, "\"input_box\": [\n        [\n          \"-2.988311767578125\",\n          \"2.988311767578125\"\n        ]", "\"input_box\": [\n        [\n          \"-2.988311767578125\"\n        ]"), 2, s("cert.json:{pos}: invalid length 1, expected a tuple of size 2")),
        ("wrong version", crep(c, "\"format_version\": 3", "\"format_version\": 4"), 2, s("cert.json: format_version: expected 1, 2 or 3, got 4")),
        ("format_version 1e400", crep(c, "\"format_version\": 3", "\"format_version\": 1e400"), 2, s("cert.json:{pos}: number out of range")),
        ("huge exponent", num("1e1001"), 2, not_exact("1e1001", "exponent beyond ±1000")),
        ("a 2001-character number", num(&format!("1{}", "0".repeat(2000))), 2, s("cert.json: level: number longer than 2000 characters")),
        ("huge but exact level (1e1000)", num("1e1000"), 1, s("INVALID: node mg1 c3[0] leaf 0: natural lower bound -inf is not > 0")),
        ("\"NaN\"", num("NaN"), 2, not_exact("NaN", "malformed digits")),
        ("\"inf\"", num("inf"), 2, not_exact("inf", "malformed digits")),
        ("\"+1\"", num("+1"), 2, not_exact("+1", "malformed digits")),
        ("\".5\"", num(".5"), 2, not_exact(".5", "malformed digits")),
        ("\"1/0\"", num("1/0"), 2, s("cert.json: level: zero denominator in \"1/0\"")),
        ("a JSON NaN literal", with_level("NaN"), 2, s("cert.json:{pos}: expected value")),
        ("200 nested arrays in meta", crep(c, meta, &format!("{deep_meta}\"b\": {{")).into_iter().collect(), 2, s("cert.json:{pos}: recursion limit exceeded")),
        ("100000 nested objects in meta", crep(c, meta, &deep_obj), 2, s("cert.json:{pos}: recursion limit exceeded")),
        ("100000 nested arrays at the top", format!("{}{}", "[".repeat(100_000), "]".repeat(100_000)).into_bytes(), 2, s("cert.json:1:0: invalid type: sequence, expected an object")),
        ("duplicated key", crep(c, lvl, &format!("{lvl},\n  \"level\": \"1\"")), 2, s("cert.json:{pos}: duplicate field `level`")),
        ("duplicated key inside meta (free-form: accepted)", crep(c, "\"seed\": 1", "\"seed\": 1, \"seed\": 2"), 0, s("problem: mg3 (sha256 2cfce4aa08f411a07d92ac66810b8cc761919e2d89484612132570fca94b5d94)")),
        ("unknown top-level key", crep(c, lvl, &format!("{lvl},\n  \"levels\": \"1\"")), 2, s("cert.json:{pos}: unknown field `levels`, expected one of `format_version`, `problem`, `mode`, `scale`, `level`, `epsilon`, `nodes`, `bounded`, `linearized`, `lmi`, `meta`, `kind`")),
        ("unknown key in a node", crep(c, "\"alpha\": \"797599419/16777216\",", "\"alpha\": \"797599419/16777216\", \"beta\": \"1\","), 2, s("cert.json:{pos}: unknown field `beta`, expected one of `name`, `storage`, `alpha`, `gain`, `supply`, `input_box`, `c2`, `c3`, `c4`")),
        ("missing key", crep(c, "\"epsilon\": \"0.0004999637603759765625\",", ""), 2, s("cert.json:{pos}: missing field `epsilon`")),
        ("meta an array", crep(c, META, "\"meta\": []"), 2, s("cert.json:{pos}: invalid type: sequence, expected a map")),
        ("unknown mode", crep(c, "\"mode\": \"linearized\"", "\"mode\": \"quadratic\""), 2, s("cert.json: mode: unknown mode \"quadratic\" (expected exact, linearized or bounded)")),
        ("sha256 not 64 hex digits", crep(c, "2cfce4aa08f411a07d92ac66810b8cc761919e2d89484612132570fca94b5d94", "XYZ"), 2, s("cert.json: problem.sha256: expected 64 lowercase hex digits")),
        ("neural storage without W1, W2", crep(c, "\"type\": \"quadratic\",\n        \"P\": [\n          [\n            \"1595198839/", "\"type\": \"neural\",\n        \"P\": [\n          [\n            \"1595198839/"), 2, s("cert.json: nodes[0].storage: a quadratic storage has only P; a neural one has W1, W2 and P")),
        ("tree entry `S 0`", crep_first(c, tree0, "\"tree\": [\"S 0\"]"), 2, s("cert.json: nodes[0].c2[0].tree[0]: bad tree entry \"S 0\" (expected \"S j p\", \"N\", \"C\", \"T\", \"H\", \"TB\", \"HB\" or \"O\")")),
        ("tree entry `X`", crep_first(c, tree0, "\"tree\": [\"X\"]"), 2, s("cert.json: nodes[0].c2[0].tree[0]: bad tree entry \"X\" (expected \"S j p\", \"N\", \"C\", \"T\", \"H\", \"TB\", \"HB\" or \"O\")")),
        ("split variable 99999999999", crep_first(c, tree0, "\"tree\": [\"S 99999999999 0\", \"N\", \"N\"]"), 2, s("cert.json: nodes[0].c2[0].tree[0]: bad tree entry \"S 99999999999 0\" (expected \"S j p\", \"N\", \"C\", \"T\", \"H\", \"TB\", \"HB\" or \"O\")")),
        ("split variable 5 of 2", crep_first(c, tree0, "\"tree\": [\"S 5 0\", \"T\", \"T\"]"), 1, s("INVALID: node mg1 c2[0] tree[0]: split variable 5 out of range (the box has 2 variables)")),
        ("a tree of 100000 splits", crep_first(c, tree0, &format!("\"tree\": [{}\"T\"]", "\"S 0 0\", ".repeat(100_000))), 1, s("INVALID: node mg1 c2[0] tree[1]: split point 0 is not strictly inside [-97921/32768, 0] of variable 0")),
        ("a 1001-deep tree covering the box exactly (H leaves)", crep_first(c, tree0, &comb(1000)), 0, s("problem: mg3 (sha256 2cfce4aa08f411a07d92ac66810b8cc761919e2d89484612132570fca94b5d94)")),
        ("a tree with 100000 trailing leaves", crep_first(c, tree0, &format!("\"tree\": [\"T\"{}]", ", \"T\"".repeat(100_000))), 1, s("INVALID: node mg1 c2[0] tree[1]: entry after the end of the complete tree")),
        // The sparse M (format 3): its rules, and the dense form of formats 1 and 2.
        ("sparse M in format 2", jedit(c, |v| v["format_version"] = json!(2)), 2, s("cert.json: linearized.M: the sparse form {cols, rows} needs format_version 3, got 2")),
        ("M's entries out of column order", jedit(c, |v| v["linearized"]["M"]["rows"][0].as_array_mut().unwrap().swap(0, 1)), 2, s("cert.json: linearized.M.rows[0][1]: column 0 does not come after the previous entry's")),
        ("an M column listed twice", jedit(c, |v| v["linearized"]["M"]["rows"][0][1][0] = json!(0)), 2, s("cert.json: linearized.M.rows[0][1]: column 0 does not come after the previous entry's")),
        ("an M column beyond cols", jedit(c, |v| v["linearized"]["M"]["cols"] = json!(2)), 2, s("cert.json: linearized.M.rows[0][2]: column 2 is not below cols = 2")),
        ("an M entry 0", jedit(c, |v| v["linearized"]["M"]["rows"][1][0][1] = json!("0")), 2, s("cert.json: linearized.M.rows[1][0]: an entry 0 (zeros are not listed)")),
        ("an M entry not a number", jedit(c, |v| v["linearized"]["M"]["rows"][1][0][1] = json!("x")), 2, s("cert.json: linearized.M.rows[1][0]: not an exact number: \"x\" (expected an integer, a decimal or p/q): malformed digits")),
        ("M with cols 4 (the network has 3 outputs)", jedit(c, |v| v["linearized"]["M"]["cols"] = json!(4)), 1, s("INVALID: linearized.M: expected 3 columns, row 0 has 4")),
        ("M with an unknown field", jedit(c, |v| v["linearized"]["M"]["n"] = json!(3)), 2, s("cert.json:{pos}: unknown field `n`, expected `cols` or `rows`")),
        ("M dense in format 2 (still read)", jedit(c, |v| dense_m(v, 2)), 0, s("problem: mg3 (sha256 2cfce4aa08f411a07d92ac66810b8cc761919e2d89484612132570fca94b5d94)")),
        ("M dense in format 3 (still read)", jedit(c, |v| dense_m(v, 3)), 0, s("problem: mg3 (sha256 2cfce4aa08f411a07d92ac66810b8cc761919e2d89484612132570fca94b5d94)")),
    ]
}

/// The base certificate parsed, edited by `f` and written pretty.
fn jedit(base: &str, f: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
    let mut v: serde_json::Value = serde_json::from_str(base).unwrap();
    f(&mut v);
    serde_json::to_vec_pretty(&v).unwrap()
}

/// M rewritten as dense rows ("0" where no entry is listed), with `format_version` set.
fn dense_m(v: &mut serde_json::Value, version: u64) {
    let m = &v["linearized"]["M"];
    let cols = m["cols"].as_u64().unwrap() as usize;
    let rows: Vec<Vec<serde_json::Value>> = m["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            let mut d = vec![json!("0"); cols];
            for e in r.as_array().unwrap() {
                d[e[0].as_u64().unwrap() as usize] = e[1].clone();
            }
            d
        })
        .collect();
    v["linearized"]["M"] = json!(rows);
    v["format_version"] = json!(version);
}

#[test]
fn bad_certificates_in_the_checker() {
    let (p, c) = base_cert();
    assert_eq!(
        check_bytes("problem.toml", &p, "cert.json", c.as_bytes()).exit_code(),
        0
    );
    let mut bad = Vec::new();
    let mut table = Vec::new();
    for (what, bytes, code, want) in cert_cases(&c) {
        let v = check_bytes("problem.toml", &p, "cert.json", &bytes);
        let (stream, other) = if code == 2 {
            (v.stderr(), v.stdout())
        } else {
            (v.stdout(), v.stderr())
        };
        let line = stream.lines().next().unwrap_or("").to_string();
        table.push(format!(
            "| {what} | {} | `{}` |",
            v.exit_code(),
            &line[..line.len().min(150)]
        ));
        let ok_lines = code == 0 || stream.lines().count() == 1;
        let ok = match want.strip_suffix("...") {
            Some(prefix) => line.starts_with(prefix),
            None => matches(&want, &line),
        };
        if v.exit_code() != code || !ok || !ok_lines || !other.is_empty() {
            bad.push(format!(
                "{what}: expected {code} {want:?}, got {} stdout {:?} stderr {:?}",
                v.exit_code(),
                v.stdout(),
                v.stderr()
            ));
        }
    }
    println!("{}", table.join("\n"));
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

// ---- Conformance: a JSON `null` is never a value (serde reads it as an absent optional
// ---- field), and an object (a TOML table) is never written as an array of its values
// ---- (serde's sequence form of a struct). Each case below was VALID (or accepted) before.

/// A certificate under the mg3 problem: (exit code, first line of stderr, stdout).
fn check_cert(cert: &[u8]) -> (u8, String, String) {
    let p = std::fs::read(repo("certificates/mg3/problem.toml")).unwrap();
    let v = check_bytes("problem.toml", &p, "cert.json", cert);
    let line = v.stderr().lines().next().unwrap_or("").to_string();
    (v.exit_code(), line, v.stdout())
}

fn mg3_cert(name: &str) -> String {
    std::fs::read_to_string(repo(&format!("certificates/mg3/{name}.cert.json"))).unwrap()
}

#[test]
fn checker_rejects_null_for_optional_fields() {
    let lin = mg3_cert("quadratic-linearized");
    let bounded = mg3_cert("quadratic-bounded");
    let exact = mg3_cert("quadratic");
    let ty = "\"type\": \"quadratic\",";
    let lmi = "\"lmi\": {";
    let cases = [
        (crep(&lin, META, "\"meta\": null"), "meta"),
        (
            crep(&lin, lmi, &format!("\"bounded\": null, {lmi}")),
            "bounded",
        ),
        (
            crep(&bounded, lmi, &format!("\"linearized\": null, {lmi}")),
            "linearized",
        ),
        (
            crep_first(&exact, "\"alpha\":", "\"input_box\": null, \"alpha\":"),
            "nodes[0].input_box",
        ),
        (
            crep_first(&lin, ty, &format!("{ty} \"W1\": null,")),
            "nodes[0].storage.W1",
        ),
        (
            crep_first(&lin, ty, &format!("{ty} \"W2\": null,")),
            "nodes[0].storage.W2",
        ),
        (
            crep_first(&bounded, ty, &format!("{ty} \"W1\": null, \"W2\": null,")),
            "nodes[0].storage.W1",
        ),
    ];
    let mut bad = Vec::new();
    for (bytes, at) in cases {
        let want = format!("cert.json: {at}: null is not a value (leave an absent field out)");
        let (code, line, out) = check_cert(&bytes);
        if (code, line.as_str(), out.as_str()) != (2, want.as_str(), "") {
            bad.push(format!(
                "{at}: null: got {code} {line:?} {:?}",
                out.lines().last()
            ));
        }
    }
    // Inside `meta` (free-form) a null is fine.
    let (code, _, out) = check_cert(&crep(&lin, "\"seed\": 1", "\"seed\": null"));
    assert_eq!(code, 0, "null inside meta: {out}");
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

/// The fields of each certificate object in declaration order, by the name of the field
/// holding it (`""`: the top level); serde's sequence form lists the values in this order.
const FIELD_ORDER: [(&str, &[&str]); 12] = [
    (
        "",
        &[
            "format_version",
            "problem",
            "mode",
            "scale",
            "level",
            "epsilon",
            "nodes",
            "bounded",
            "linearized",
            "lmi",
            "meta",
        ],
    ),
    ("problem", &["name", "sha256"]),
    (
        "nodes",
        &[
            "name",
            "storage",
            "alpha",
            "gain",
            "supply",
            "input_box",
            "c2",
            "c3",
            "c4",
        ],
    ),
    ("storage", &["type", "P", "W1", "W2"]),
    ("c2", &["terms", "drift", "Q", "box", "tree"]),
    ("c3", &["box", "tree"]),
    ("c4", &["box", "tree"]),
    ("bounded", &["terms"]),
    ("terms", &["name", "J", "gamma", "tau", "box", "tree"]),
    ("linearized", &["M"]),
    ("M", &["cols", "rows"]),
    ("lmi", &["order", "pivots"]),
];

/// Every object of a certificate outside `meta`: (JSON pointer, name of the field holding it).
fn objects(v: &serde_json::Value, ptr: &str, key: &str, out: &mut Vec<(String, String)>) {
    match v {
        serde_json::Value::Object(m) if key != "meta" => {
            out.push((ptr.to_string(), key.to_string()));
            for (k, x) in m {
                objects(x, &format!("{ptr}/{k}"), k, out);
            }
        }
        serde_json::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                objects(x, &format!("{ptr}/{i}"), key, out);
            }
        }
        _ => {}
    }
}

#[test]
fn checker_rejects_positional_objects() {
    let (mut kinds, mut n, mut bad) = (std::collections::BTreeSet::new(), 0, Vec::new());
    for name in ["quadratic-linearized", "quadratic-bounded"] {
        let v: serde_json::Value = serde_json::from_str(&mg3_cert(name)).unwrap();
        let mut objs = Vec::new();
        objects(&v, "", "", &mut objs);
        for (ptr, key) in objs {
            let fields = FIELD_ORDER
                .iter()
                .find(|f| f.0 == key)
                .unwrap_or_else(|| panic!("{name} {ptr}: `{key}`"))
                .1;
            let obj = v.pointer(&ptr).unwrap().as_object().unwrap();
            assert!(
                obj.keys().all(|k| fields.contains(&k.as_str())),
                "{name} {ptr}: a field not in {fields:?}"
            );
            let mut w = v.clone();
            *w.pointer_mut(&ptr).unwrap() = fields
                .iter()
                .map(|f| obj.get(*f).cloned().unwrap_or_default())
                .collect();
            let (code, line, out) =
                check_cert(serde_json::to_string_pretty(&w).unwrap().as_bytes());
            // M's array form is the dense M of formats 1 and 2: its positional form
            // [cols, rows] is read as dense rows and fails at `cols` (3 for mg3).
            let want = if key == "M" {
                "cert.json:{pos}: invalid type: integer `3`, expected a sequence"
            } else {
                "cert.json:{pos}: invalid type: sequence, expected an object"
            };
            let ok = matches(want, &line);
            if !(code == 2 && ok && out.is_empty()) {
                bad.push(format!(
                    "{name} `{ptr}` as an array: got {code} {line:?} {:?}",
                    out.lines().last()
                ));
            }
            kinds.insert(key);
            n += 1;
        }
    }
    let all: std::collections::BTreeSet<String> =
        FIELD_ORDER.iter().map(|f| f.0.to_string()).collect();
    assert_eq!(kinds, all, "every kind of object is tried");
    assert!(
        bad.is_empty(),
        "{} of {n} objects:\n{}",
        bad.len(),
        bad.join("\n")
    );
}

#[test]
fn problem_parsers_reject_positional_tables() {
    let arg = "{ name = \"u\", output = \"a.y1\", at = \"0\" }";
    let coupling = GOOD.find("[[coupling]]").unwrap();
    let head = "format = \"netlyap-problem/1\"\nname = \"t\"\n";
    let args = "[{ name = \"u\", output = \"a.y1\", at = \"0\" }, { name = \"w\", output = \"b.y2\", at = \"1/2\" }]";
    let coup = |t: &str| format!("{head}coupling = [{t}]\n{}", &GOOD[head.len()..coupling]);
    let nodes = |t: &str| {
        let (p, c) = (GOOD.find("[[node]]").unwrap(), coupling);
        format!("{head}node = [{t}]\n{}{}", &GOOD[head.len()..p], &GOOD[c..])
    };
    // Node a and node b: name, states, inputs, secondary, outputs, dynamics, output, domain.
    let (na, nb) = (
        [
            "\"a\"",
            "[\"x1\"]",
            "[\"p1\"]",
            "[]",
            "[\"y1\"]",
            "{ x1 = \"(-x1 - p1) / J\" }",
            "{ y1 = \"x1\" }",
            "{ x1 = [\"-1\", \"1\"] }",
        ],
        [
            "\"b\"",
            "[\"x2\"]",
            "[\"p2\"]",
            "[]",
            "[\"y2\"]",
            "{ x2 = \"-x2 - p2\" }",
            "{ y2 = \"x2\" }",
            "{ x2 = [\"-1\", \"1\"] }",
        ],
    );
    let keys = [
        "name",
        "states",
        "inputs",
        "secondary",
        "outputs",
        "dynamics",
        "output",
        "domain",
    ];
    let table = |v: &[&str; 8]| {
        format!(
            "{{ {} }}",
            keys.iter()
                .zip(v)
                .map(|(k, x)| format!("{k} = {x}"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    let array = |v: &[&str; 8]| format!("[{}]", v.join(", "));
    // (what, the file with tables, the file with an array of values instead, its first byte)
    let cases = [
        (
            "an `args` entry",
            GOOD.to_string(),
            GOOD.replace(arg, "[\"u\", \"a.y1\", \"0\"]"),
            "[\"u\"",
        ),
        (
            "a [[coupling]]",
            coup(&format!(
                "{{ name = \"P_ab\", feeds = \"a.p1\", F = \"g*sin(u - w)\", args = {args} }}"
            )),
            coup(&format!("[\"P_ab\", \"a.p1\", \"g*sin(u - w)\", {args}]")),
            "[\"P_ab\"",
        ),
        (
            "a [[node]]",
            nodes(&format!("{}, {}", table(&na), table(&nb))),
            nodes(&format!("{}, {}", table(&na), array(&nb))),
            "[\"b\"",
        ),
    ];
    let dir = tempfile::tempdir().unwrap();
    let mut bad = Vec::new();
    for (what, tables, arrays, first) in cases {
        assert_ne!(tables, arrays, "{what}");
        let (code, _, err) = run_info(tables.as_bytes(), dir.path());
        assert_eq!(code, 0, "{what} as a table: {err}");
        let v = check_bytes("problem.toml", tables.as_bytes(), "cert.json", b"{}");
        assert_eq!(
            v.stderr(),
            "cert.json:1:2: missing field `format_version`\n",
            "{what} as a table"
        );
        let at = arrays.find(first).unwrap();
        let line = arrays[..at].matches('\n').count() + 1;
        let col = at - arrays[..at].rfind('\n').map_or(0, |i| i + 1) + 1;
        let msg = format!("{line}:{col}: invalid type: sequence, expected a table");
        let (code, _, err) = run_info(arrays.as_bytes(), dir.path());
        // The producer names the table the value is in (issue 13): "… (in …)".
        let want = format!("netlyap: bad.toml:{msg}");
        if code != 2 || !(err == format!("{want}\n") || err.starts_with(&format!("{want} (in "))) {
            bad.push(format!(
                "netlyap info, {what} as an array: got {code} {err:?}"
            ));
        }
        let v = check_bytes("problem.toml", arrays.as_bytes(), "cert.json", b"{}");
        if (v.exit_code(), v.stderr()) != (2, format!("problem.toml:{msg}\n")) {
            bad.push(format!(
                "checker, {what} as an array: got {} {:?}",
                v.exit_code(),
                v.stderr()
            ));
        }
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn checker_malformed_problem_messages_are_one_line() {
    for (what, bytes, _, _, ccode, _) in problem_cases() {
        let v = check_bytes("problem.toml", &bytes, "cert.json", b"{}");
        assert_eq!(
            (v.exit_code(), v.stderr().lines().count()),
            (ccode, 1),
            "{what}: {:?}",
            v.stderr()
        );
    }
}

// ---- Determinism and atomic output of `netlyap certify`.

fn certify(dir: &Path, args: &[&str], threads: &str) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_netlyap"))
        .arg("certify")
        .args(args)
        .current_dir(dir)
        .env("OPENBLAS_NUM_THREADS", "1")
        .env("RAYON_NUM_THREADS", threads)
        .output()
        .expect("run netlyap");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Every entry of `dir` (dotfiles included), sorted.
fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn certify_gives_identical_bytes_with_one_and_two_threads() {
    for (case, mode) in [("mg3", "linearized"), ("mg4", "exact")] {
        let dir = tempfile::tempdir().unwrap();
        let problem = std::fs::read(repo(&format!("certificates/{case}/problem.toml"))).unwrap();
        std::fs::write(dir.path().join("problem.toml"), &problem).unwrap();
        let mut outs = Vec::new();
        for t in ["1", "2"] {
            let name = format!("t{t}.cert.json");
            let (code, err) = certify(
                dir.path(),
                &["problem.toml", "--mode", mode, "-o", &name],
                t,
            );
            assert_eq!(code, 0, "{case} {mode} RAYON_NUM_THREADS={t}: {err}");
            outs.push(std::fs::read(dir.path().join(&name)).unwrap());
        }
        assert!(
            outs[0] == outs[1],
            "{case} {mode}: the certificate depends on the number of threads"
        );
        assert_eq!(
            check_bytes("problem.toml", &problem, "cert.json", &outs[0]).exit_code(),
            0,
            "{case} {mode}: VALID"
        );
        assert_eq!(
            listing(dir.path()),
            ["problem.toml", "t1.cert.json", "t2.cert.json"],
            "{case}: no temporary file left"
        );
    }
}

#[test]
fn a_failed_certify_leaves_no_certificate_and_no_temporary_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let good = std::fs::read_to_string(repo("certificates/mg3/problem.toml")).unwrap();
    let unstable = good.replacen("D1 = \"1.2\"", "D1 = \"-1.2\"", 1);
    assert_ne!(unstable, good);
    std::fs::write(d.join("problem.toml"), &good).unwrap();
    std::fs::write(d.join("unstable.toml"), &unstable).unwrap();
    std::fs::create_dir(d.join("sub")).unwrap();
    std::fs::write(d.join("old.cert.json"), "old contents").unwrap();
    let before = listing(d);
    // (path, args, expected message fragment)
    let runs: [(&[&str], &str); 5] = [
        (
            &[
                "problem.toml",
                "--mode",
                "linearized",
                "-o",
                "nodir/x.cert.json",
            ],
            "cannot write nodir/x.cert.json",
        ),
        (
            &["problem.toml", "--mode", "linearized", "-o", "sub"],
            "cannot write sub",
        ),
        (&["unstable.toml", "--mode", "linearized"], "not proved"),
        (
            &["unstable.toml", "--mode", "linearized", "-o", "x.cert.json"],
            "not proved",
        ),
        (
            &[
                "unstable.toml",
                "--mode",
                "linearized",
                "-o",
                "old.cert.json",
            ],
            "not proved",
        ),
    ];
    for (args, msg) in runs {
        let (code, err) = certify(d, args, "2");
        assert_ne!(code, 0, "{args:?} must fail");
        assert!(
            err.contains(msg) && !err.contains("panicked"),
            "{args:?}: {err}"
        );
        assert_eq!(
            listing(d),
            before,
            "{args:?}: nothing written, no temporary file"
        );
        assert!(listing(&d.join("sub")).is_empty(), "{args:?}");
        assert_eq!(
            std::fs::read_to_string(d.join("old.cert.json")).unwrap(),
            "old contents",
            "{args:?}"
        );
    }
    assert!(!d.join("nodir").exists());
}
