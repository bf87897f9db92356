use netlyap_check::{check_bytes, sha256_hex, Outcome};
use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::Zero;
use serde_json::{json, Value};

pub type Q = BigRational;

pub fn q(s: &str) -> Q {
    netlyap_check::num::parse_q(s).unwrap()
}

/// Naive rational LDLᵀ pivots in natural order — an oracle independent of the
/// crate's Bareiss elimination.
pub fn naive_pivots(a: &[Vec<Q>]) -> Vec<Q> {
    let n = a.len();
    let mut m: Vec<Vec<Q>> = a.to_vec();
    let mut out = Vec::new();
    for k in 0..n {
        let p = m[k][k].clone();
        out.push(p.clone());
        if p.is_zero() {
            break;
        }
        let pivot_row = m[k].clone();
        for row in m.iter_mut().skip(k + 1) {
            let f = &row[k] / &p;
            for (x, y) in row.iter_mut().zip(&pivot_row).skip(k) {
                *x -= &f * y;
            }
        }
    }
    out
}

pub fn qm(rows: &[&[&str]]) -> Vec<Vec<Q>> {
    rows.iter().map(|r| r.iter().map(|s| q(s)).collect()).collect()
}

pub fn pivots_json(a: &[&[&str]]) -> Value {
    json!(naive_pivots(&qm(a)).iter().map(|p| p.to_string()).collect::<Vec<_>>())
}

pub const SCALAR: &str = r#"format = "netlyap-problem/1"
name = "scalar"
description = "one node, x' = -x + u, with a shunt coupling u = -x/2"

[parameters]
k = "1/2"

[[node]]
name = "n1"
states = ["x"]
inputs = ["u"]
secondary = []
outputs = ["y"]
[node.dynamics]
x = "-x + u"
[node.output]
y = "x"
[node.domain]
x = ["-1", "1"]

[[coupling]]
name = "shunt"
feeds = "n1.u"
F = "-k*a"
args = [ { name = "a", output = "n1.y", at = "0" } ]
"#;

pub const TWO_LINEAR: &str = r#"format = "netlyap-problem/1"
name = "two-linear"

[[node]]
name = "a"
states = ["xa"]
inputs = ["ua"]
outputs = ["ya"]
[node.dynamics]
xa = "-xa + ua"
[node.output]
ya = "xa"
[node.domain]
xa = [-1, 1]

[[node]]
name = "b"
states = ["xb"]
inputs = ["ub"]
outputs = ["yb"]
[node.dynamics]
xb = "-xb + ub"
[node.output]
yb = "xb"
[node.domain]
xb = [-1, 1]

[[coupling]]
name = "t_ab"
feeds = "a.ua"
F = "w/2"
args = [ { name = "w", output = "b.yb", at = "0" } ]

[[coupling]]
name = "s_a"
feeds = "a.ua"
F = "-w/2"
args = [ { name = "w", output = "a.ya", at = "0" } ]

[[coupling]]
name = "t_ba"
feeds = "b.ub"
F = "w/2"
args = [ { name = "w", output = "a.ya", at = "0" } ]

[[coupling]]
name = "s_b"
feeds = "b.ub"
F = "-w/2"
args = [ { name = "w", output = "b.yb", at = "0" } ]
"#;

pub const TWO_SIN: &str = r#"format = "netlyap-problem/1"
name = "two-sin"

[parameters]
d0 = "0"

[[node]]
name = "a"
states = ["xa"]
inputs = ["ua"]
outputs = ["ya"]
[node.dynamics]
xa = "-2*xa + ua"
[node.output]
ya = "xa"
[node.domain]
xa = ["-1/2", "1/2"]

[[node]]
name = "b"
states = ["xb"]
inputs = ["ub"]
outputs = ["yb"]
[node.dynamics]
xb = "-2*xb + ub"
[node.output]
yb = "xb"
[node.domain]
xb = ["-1/2", "1/2"]

[[coupling]]
name = "tab"
feeds = "a.ua"
F = "sin(w)"
args = [ { name = "w", output = "b.yb", at = "d0" } ]

[[coupling]]
name = "tba"
feeds = "b.ub"
F = "sin(w)"
args = [ { name = "w", output = "a.ya", at = "d0" } ]
"#;

pub fn quadratic(p: &str) -> Value {
    json!({"type": "quadratic", "P": [[p]]})
}
pub fn neural() -> Value {
    json!({"type": "neural", "W1": [["1"]], "W2": [["1"]], "P": [["1/2"]]})
}

fn faces(lo: &str, hi: &str) -> Value {
    json!([{"box": [[lo, lo]], "tree": ["N"]}, {"box": [[hi, hi]], "tree": ["N"]}])
}

/// The scalar problem's certificate in `mode` with a quadratic (V = x²) or neural
/// (V = tanh(x)² + x²/2) storage. Trees are placeholders; `search` completes them.
pub fn scalar_cert(mode: &str, neural_v: bool) -> Value {
    let sha = sha256_hex(SCALAR.as_bytes());
    let (storage, alpha) = if neural_v { (neural(), "1/4") } else { (quadratic("1"), "1/2") };
    let mut c = json!({
        "format_version": 1,
        "problem": {"name": "scalar", "sha256": sha},
        "mode": mode, "scale": "1", "level": "1/2",
        "nodes": [{"name": "n1", "storage": storage, "alpha": alpha, "gain": [],
                   "c3": faces("-1", "1"), "c4": []}],
        "meta": {"producer": "hand"}
    });
    let mut top: Vec<(&str, Value)> = Vec::new();
    let node = &mut c["nodes"][0];
    match (mode, neural_v) {
        ("exact", false) => {
            // G = -x² + 2x·(3x/2) = 2x²; A = 1 - ε.
            node["supply"] = json!([["-1"]]);
            node["c2"] = json!([{"terms": ["shunt"], "drift": "1", "Q": [["-1"]], "box": [["-1", "1"]], "tree": ["T"]}]);
            top.push(("epsilon", json!("1/2")));
            top.push(("lmi", json!({"order": [0], "pivots": ["1/2"]})));
        }
        ("exact", true) => {
            node["supply"] = json!([["-1/2"]]);
            node["c2"] = json!([{"terms": ["shunt"], "drift": "1", "Q": [["-1/2"]], "box": [["-1", "1"]], "tree": ["N"]}]);
            top.push(("epsilon", json!("1/4")));
            top.push(("lmi", json!({"order": [0], "pivots": ["1/4"]})));
        }
        (_, nv) => {
            let r = if nv { json!([["8", "3/2"], ["3/2", "-3/2"]]) } else { json!([["1", "1"], ["1", "-3/2"]]) };
            node["supply"] = r.clone();
            node["input_box"] = json!([["-1", "1"]]);
            node["c2"] = json!([{"terms": ["shunt"], "drift": "1", "Q": r, "box": [["-1", "1"], ["-1", "1"]], "tree": [if nv { "N" } else { "T" }]}]);
            // Φ = r11/4 - r12 + r22 (M = -1/2): -9/4 (quadratic) or -1 (neural).
            let eps = if nv { "1/2" } else { "1" };
            top.push(("epsilon", json!(eps)));
            if mode == "linearized" {
                node["c4"] = json!([]);
                top.push(("linearized", json!({"M": [["-1/2"]]})));
                top.push(("lmi", json!({"order": [0], "pivots": [if nv { "1/2" } else { "5/4" }]})));
            } else {
                node["c4"] = json!([{"box": [["-1", "1"]], "tree": ["N"]}, {"box": [["-1", "1"]], "tree": ["N"]}]);
                let tau = if nv { "40" } else { "2" };
                top.push(("bounded", json!({"terms": [{"name": "shunt", "J": ["-1/2"], "gamma": "1/1000", "tau": tau, "box": [["-1", "1"]], "tree": ["N"]}]})));
                // L = [[Φ + ε + τγ², N], [N, R11 - τ]], N = R11·M + R12; A = -L.
                let a: [[&str; 2]; 2] =
                    if nv { [["1/2 - 40/1000000", "5/2"], ["5/2", "32"]] } else { [["5/4 - 2/1000000", "-1/2"], ["-1/2", "1"]] };
                let a: Vec<Vec<Q>> = a.iter().map(|r| r.iter().map(|s| eval_simple(s)).collect()).collect();
                top.push(("lmi", json!({"order": [0, 1], "pivots": naive_pivots(&a).iter().map(|p| p.to_string()).collect::<Vec<_>>()})));
            }
        }
    }
    for (k, v) in top {
        c[k] = v;
    }
    c
}

/// "a - b" or a number.
fn eval_simple(s: &str) -> Q {
    match s.split_once(" - ") {
        Some((a, b)) => q(a) - q(b),
        None => q(s),
    }
}

/// Two linear nodes, each with a neighbour term and a shunt, in two pieces (drift 1/2 each).
pub fn two_linear_cert() -> Value {
    let sha = sha256_hex(TWO_LINEAR.as_bytes());
    let node = |n: &str, t: &str, s: &str| {
        json!({"name": n, "storage": quadratic("1"), "alpha": "1/2", "gain": [],
            "supply": [["1/4", "1/2"], ["1/2", "-5/2"]],
            "c2": [
                {"terms": [t], "drift": "1/2", "Q": [["1/4", "1/2"], ["1/2", "-3/4"]], "box": [["-1", "1"], ["-1", "1"]], "tree": ["T"]},
                {"terms": [s], "drift": "1/2", "Q": [["-7/4"]], "box": [["-1", "1"]], "tree": ["T"]}
            ],
            "c3": faces("-1", "1"), "c4": []})
    };
    json!({
        "format_version": 1, "problem": {"name": "two-linear", "sha256": sha},
        "mode": "exact", "scale": "1", "level": "1/2", "epsilon": "1/2",
        "nodes": [node("a", "t_ab", "s_a"), node("b", "t_ba", "s_b")],
        "lmi": {"order": [0, 1], "pivots": pivots_json(&[&["7/4", "-1"], &["-1", "7/4"]])}
    })
}

/// Two nodes coupled through sin, exact mode, scale 1, V = x².
pub fn two_sin_cert() -> Value {
    let sha = sha256_hex(TWO_SIN.as_bytes());
    let node = |n: &str, t: &str| {
        json!({"name": n, "storage": quadratic("1"), "alpha": "1/2", "gain": [],
            "supply": [["1/2", "1"], ["1", "-3"]],
            "c2": [{"terms": [t], "drift": "1", "Q": [["1/2", "1"], ["1", "-3"]], "box": [["-1/2", "1/2"], ["-1/2", "1/2"]], "tree": ["N"]}],
            "c3": faces("-1/2", "1/2"), "c4": []})
    };
    json!({
        "format_version": 1, "problem": {"name": "two-sin", "sha256": sha},
        "mode": "exact", "scale": "1", "level": "1/8", "epsilon": "1/4",
        "nodes": [node("a", "tab"), node("b", "tba")],
        "lmi": {"order": [0, 1], "pivots": pivots_json(&[&["9/4", "-2"], &["-2", "9/4"]])}
    })
}

pub fn check(problem: &str, cert: &Value) -> Outcome {
    check_bytes("problem.toml", problem.as_bytes(), "cert.json", cert.to_string().as_bytes())
}

/// The `tree` array a message's location refers to.
fn tree_ptr(cert: &Value, loc: &str) -> Option<String> {
    let (head, idx) = loc.rsplit_once('[')?;
    let idx: usize = idx.trim_end_matches(']').parse().ok()?;
    if let Some(rest) = head.strip_prefix("node ") {
        let (name, kind) = rest.split_once(' ')?;
        let ni = cert["nodes"].as_array()?.iter().position(|n| n["name"] == name)?;
        return Some(format!("/nodes/{ni}/{kind}/{idx}"));
    }
    head.strip_prefix("bounded.terms").map(|_| format!("/bounded/terms/{idx}"))
}

/// Replays a tree (test side, rationals) to the box of entry `k`.
fn leaf_box(root: &[(Q, Q)], tree: &[String], k: usize) -> Vec<(Q, Q)> {
    let mut stack = vec![root.to_vec()];
    for (i, t) in tree.iter().enumerate() {
        let b = stack.pop().unwrap();
        if i == k {
            return b;
        }
        if let Some(rest) = t.strip_prefix("S ") {
            let (j, p) = rest.split_once(' ').unwrap();
            let (j, p) = (j.parse::<usize>().unwrap(), q(p));
            let (mut l, mut r) = (b.clone(), b);
            l[j].1 = p.clone();
            r[j].0 = p;
            stack.push(r);
            stack.push(l);
        }
    }
    panic!("leaf {k} not found")
}

/// Test-only tree search driven by the checker's own messages: a failing leaf is retried
/// with the next method (N → C → T) and then split at the midpoint of its widest side.
pub fn search(problem: &str, mut cert: Value) -> Value {
    for _ in 0..2000 {
        let out = check(problem, &cert);
        let Outcome::Invalid(msg) = &out else {
            return cert;
        };
        let Some((loc, rest)) = msg.split_once(" leaf ") else { panic!("search stuck: {msg}") };
        let k: usize = rest.split(':').next().unwrap().parse().unwrap();
        let ptr = tree_ptr(&cert, loc).unwrap_or_else(|| panic!("no tree for {loc}"));
        let entry = cert.pointer_mut(&ptr).unwrap();
        let tree: Vec<String> = serde_json::from_value(entry["tree"].clone()).unwrap();
        let next = match tree[k].as_str() {
            "N" => Some("C"),
            "C" => Some("T"),
            _ => None,
        };
        let mut tree = tree;
        if let Some(m) = next {
            tree[k] = m.to_string();
        } else {
            let root: Vec<(Q, Q)> =
                entry["box"].as_array().unwrap().iter().map(|p| (q(p[0].as_str().unwrap()), q(p[1].as_str().unwrap()))).collect();
            let b = leaf_box(&root, &tree, k);
            let (j, _) = b.iter().enumerate().map(|(j, (l, h))| (j, h - l)).max_by(|a, b| a.1.cmp(&b.1)).unwrap();
            let mid = (&b[j].0 + &b[j].1) / Q::from_integer(BigInt::from(2));
            assert!(tree.len() < 5000, "tree too large at {loc}");
            tree.splice(k..=k, [format!("S {j} {mid}"), "N".into(), "N".into()]);
        }
        entry["tree"] = json!(tree);
    }
    panic!("search did not converge")
}
