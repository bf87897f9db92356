//! Certificate format version 2: the leaf methods `O` (outside), `TB`, `HB` (taylor2 and
//! hull-taylor2 in a piece's basis) and the per-piece `basis`, each rule side by side with a
//! true and a false case, and two properties against exact-rational oracles: an accepted `O`
//! leaf has Σ_K V_k > c at every sampled point, an accepted `TB`/`HB` leaf has G ≥ 0 at every
//! sampled point.
use super::fixtures::*;
use netlyap_check::{sha256_hex, Outcome};
use num_traits::{Signed, Zero};
use proptest::prelude::*;
use serde_json::{json, Value};

/// Expected outcome of one case.
enum Want {
    Valid,
    Invalid(&'static str),
    Malformed(&'static str),
}

fn expect(name: &str, problem: &str, c: &Value, want: &Want) {
    let out = check(problem, c);
    match (want, &out) {
        (Want::Valid, Outcome::Valid { .. }) => {}
        (Want::Invalid(m), Outcome::Invalid(got)) | (Want::Malformed(m), Outcome::Malformed(got)) => {
            assert_eq!(got, m, "{name}")
        }
        _ => panic!("{name}: unexpected {out:?}"),
    }
}

fn v(c: &Value, version: u64) -> Value {
    let mut c = c.clone();
    c["format_version"] = json!(version);
    c
}

/// SCALAR with x' = -x + u + x³ on [-2, 2]: in exact mode G = 2x² - 2x⁴, negative for
/// |x| > 1, so (C2) holds only where it is needed: on Ω_c for c < 1 (V = x²), and only `O`
/// leaves can cover |x| ≥ 3/4 (V ≥ 9/16 > c = 1/2 there). With c ≥ 3/2 the claim is
/// false: Ω_c contains the unstable equilibria ±√(3/2).
fn cubic() -> (String, Value) {
    let p = SCALAR.replace("x = \"-x + u\"", "x = \"-x + u + x^3\"").replace("x = [\"-1\", \"1\"]", "x = [\"-2\", \"2\"]");
    let mut c = v(&scalar_cert("exact", false), 2);
    c["problem"]["sha256"] = json!(sha256_hex(p.as_bytes()));
    c["nodes"][0]["c2"][0]["box"] = json!([["-2", "2"]]);
    c["nodes"][0]["c2"][0]["tree"] = json!(["S 0 -3/4", "O", "S 0 3/4", "N", "O"]);
    c["nodes"][0]["c3"] = json!([{"box": [["-2", "-2"]], "tree": ["N"]}, {"box": [["2", "2"]], "tree": ["N"]}]);
    let c = search(&p, c);
    (p, c)
}

#[test]
fn outside_leaves_in_c2() {
    let (p, c) = cubic();
    let tree = c["nodes"][0]["c2"][0]["tree"].as_array().unwrap().clone();
    let last = tree.len() - 1;
    assert_eq!((tree[1].as_str(), tree[last].as_str()), (Some("O"), Some("O")));
    let set = |k: usize, m: &str| {
        let mut c = c.clone();
        c["nodes"][0]["c2"][0]["tree"][k] = json!(m);
        c
    };
    let level = |l: &str| {
        let mut c = c.clone();
        c["level"] = json!(l);
        c
    };
    let cases: Vec<(&str, Value, Want)> = vec![
        ("O truly outside: V >= 9/16 > 1/2 on [-2, -3/4] and [3/4, 2]", c.clone(), Want::Valid),
        // The O leaves are needed: G < 0 at x = ±2.
        ("the O leaf as N", set(1, "N"), Want::Invalid("node n1 c2[0] leaf 1: natural lower bound -3.150e1 < 0")),
        (
            "c = 3/2: V = 9/16 <= c on the O leaf (and the claim is false)",
            level("3/2"),
            Want::Invalid("node n1 c2[0] leaf 1: outside: the sum of V_k over K = {n1} has lower bound 5.625e-1, not > c = 1.500e0"),
        ),
        (
            "c = 9/16: S = c at x = -3/4, strict",
            level("9/16"),
            Want::Invalid("node n1 c2[0] leaf 1: outside: the sum of V_k over K = {n1} has lower bound 5.625e-1, not > c = 5.625e-1"),
        ),
        (
            "O in a v1 certificate",
            v(&c, 1),
            Want::Malformed("cert.json: nodes[0].c2[0].tree[1]: leaf methods TB, HB and O need format_version 2"),
        ),
        ("format_version 4", v(&c, 4), Want::Malformed("cert.json: format_version: expected 1, 2 or 3, got 4")),
    ];
    for (name, c, want) in &cases {
        expect(name, &p, c, want);
    }
    // The whole box as one O leaf: it contains the origin, S = 0 there.
    let mut c0 = c.clone();
    c0["nodes"][0]["c2"][0]["tree"] = json!(["O"]);
    expect(
        "O on the origin",
        &p,
        &c0,
        &Want::Invalid("node n1 c2[0] leaf 0: outside: the sum of V_k over K = {n1} has lower bound 0.000e0, not > c = 5.000e-1"),
    );
}

#[test]
fn outside_leaves_in_c3_c4_and_terms() {
    let c = v(&scalar_cert("bounded", false), 2);
    let with = |ptr: &str, tree: Value| {
        let mut c = c.clone();
        *c.pointer_mut(ptr).unwrap() = tree;
        c
    };
    let cases: Vec<(&str, Value, Want)> = vec![
        ("the v2 bounded certificate", c.clone(), Want::Valid),
        ("c4, O outside", with("/nodes/0/c4/0/tree", json!(["S 0 3/4", "N", "O"])), Want::Valid),
        (
            "c4, O inside",
            with("/nodes/0/c4/1/tree", json!(["S 0 1/2", "N", "O"])),
            Want::Invalid("node n1 c4[1] leaf 2: outside: the sum of V_k over K = {n1} has lower bound 2.500e-1, not > c = 5.000e-1"),
        ),
        ("term, O outside", with("/bounded/terms/0/tree", json!(["S 0 -3/4", "O", "N"])), Want::Valid),
        (
            "term, O inside",
            with("/bounded/terms/0/tree", json!(["S 0 -1/2", "O", "N"])),
            Want::Invalid(
                "bounded.terms[0] (shunt) leaf 1: outside: the sum of V_k over K = {n1} has lower bound 2.500e-1, not > c = 5.000e-1",
            ),
        ),
        ("c2 (bounded), O outside", with("/nodes/0/c2/0/tree", json!(["S 1 -3/4", "O", "T"])), Want::Valid),
        (
            "c2 (bounded), O inside: K = {n1} reads x, not u",
            with("/nodes/0/c2/0/tree", json!(["S 0 -3/4", "O", "T"])),
            Want::Invalid("node n1 c2[0] leaf 1: outside: the sum of V_k over K = {n1} has lower bound 0.000e0, not > c = 5.000e-1"),
        ),
        // c3 faces have V = 1 > c: an O leaf would hold, but O is not a c3 method.
        ("c3, O", with("/nodes/0/c3/0/tree", json!(["O"])), Want::Invalid("node n1 c3[0] leaf 0: outside (O) is not allowed in c3 trees")),
        ("c3, N", with("/nodes/0/c3/0/tree", json!(["N"])), Want::Valid),
    ];
    for (name, c, want) in &cases {
        expect(name, SCALAR, c, want);
    }
}

/// A node with two states whose coupling term reads only the first: in bounded mode its
/// (C4) and (C6) boxes hold x1 only, so K is empty there; in (C2) K = {a} reads z = (x1, x2)
/// behind u. G = u² + x1²/2 + x2²/2 (V = x1² + x2²).
const TWO_STATE: &str = r#"format = "netlyap-problem/1"
name = "two-state"

[[node]]
name = "a"
states = ["x1", "x2"]
inputs = ["u"]
outputs = ["y1", "y2"]
[node.dynamics]
x1 = "-x1 + u"
x2 = "-x2"
[node.output]
y1 = "x1"
y2 = "x2"
[node.domain]
x1 = ["-1", "1"]
x2 = ["-1", "1"]

[[coupling]]
name = "shunt"
feeds = "a.u"
F = "-w/2"
args = [ { name = "w", output = "a.y1", at = "0" } ]
"#;

fn two_state_cert() -> Value {
    let face = |j: usize, b: &str| {
        let mut bx = json!([["-1", "1"], ["-1", "1"]]);
        bx[j] = json!([b, b]);
        json!({"box": bx, "tree": ["N"]})
    };
    let r = json!([["1", "1", "0"], ["1", "-3/2", "0"], ["0", "0", "-3/2"]]);
    // A = -L, L = [[Φ + εI + τγ² C^T C, N^T B], [B^T N, R11 - τ]], Φ = diag(-9/4, -3/2), N = (1/2, 0).
    let a = [["5/4 - 2/1000000", "0", "-1/2"], ["0", "1/2", "0"], ["-1/2", "0", "1"]];
    let a: Vec<Vec<Q>> =
        a.iter().map(|r| r.iter().map(|s| s.split_once(" - ").map_or_else(|| q(s), |(x, y)| q(x) - q(y))).collect()).collect();
    json!({
        "format_version": 2, "problem": {"name": "two-state", "sha256": sha256_hex(TWO_STATE.as_bytes())},
        "mode": "bounded", "scale": "1", "level": "1/2", "epsilon": "1",
        "nodes": [{"name": "a", "storage": {"type": "quadratic", "P": [["1", "0"], ["0", "1"]]}, "alpha": "1/2", "gain": [],
            "supply": r, "input_box": [["-1", "1"]],
            "c2": [{"terms": ["shunt"], "drift": "1", "Q": r, "box": [["-1", "1"], ["-1", "1"], ["-1", "1"]], "tree": ["T"]}],
            "c3": [face(0, "-1"), face(0, "1"), face(1, "-1"), face(1, "1")],
            "c4": [{"box": [["-1", "1"]], "tree": ["N"]}, {"box": [["-1", "1"]], "tree": ["N"]}]}],
        "bounded": {"terms": [{"name": "shunt", "J": ["-1/2"], "gamma": "1/1000", "tau": "2", "box": [["-1", "1"]], "tree": ["N"]}]},
        "lmi": {"order": [0, 1, 2], "pivots": naive_pivots(&a).iter().map(|p| p.to_string()).collect::<Vec<_>>()}
    })
}

#[test]
fn outside_needs_a_non_empty_k() {
    let c = two_state_cert();
    let with = |ptr: &str, tree: Value| {
        let mut c = c.clone();
        *c.pointer_mut(ptr).unwrap() = tree;
        c
    };
    let empty = "outside (O): no node has all its states among the query's variables (K is empty)";
    let cases: Vec<(&str, Value, Want, String)> = vec![
        ("the certificate", c.clone(), Want::Valid, String::new()),
        (
            "c4 reads x1 only",
            with("/nodes/0/c4/0/tree", json!(["S 0 3/4", "N", "O"])),
            Want::Invalid(""),
            format!("node a c4[0] leaf 2: {empty}"),
        ),
        (
            "the term reads x1 only",
            with("/bounded/terms/0/tree", json!(["S 0 3/4", "N", "O"])),
            Want::Invalid(""),
            format!("bounded.terms[0] (shunt) leaf 2: {empty}"),
        ),
        // z = (u, x1, x2): x1 ≥ 3/4 alone gives V ≥ 9/16 > 1/2.
        ("c2, x1 >= 3/4", with("/nodes/0/c2/0/tree", json!(["S 1 3/4", "T", "O"])), Want::Valid, String::new()),
        // x2 ≥ 1/2 gives only 1/4: a checker reading V at (u, x1) or at x2 alone would differ.
        (
            "c2, x2 >= 1/2",
            with("/nodes/0/c2/0/tree", json!(["S 2 1/2", "T", "O"])),
            Want::Invalid(""),
            "node a c2[0] leaf 2: outside: the sum of V_k over K = {a} has lower bound 2.500e-1, not > c = 5.000e-1".into(),
        ),
        (
            "c2, x1 >= 5/8 and x2 >= 5/8",
            with("/nodes/0/c2/0/tree", json!(["S 1 5/8", "T", "S 2 5/8", "H", "O"])),
            Want::Valid,
            String::new(),
        ),
    ];
    for (name, c, want, msg) in &cases {
        match (want, check(TWO_STATE, c)) {
            (Want::Valid, Outcome::Valid { .. }) => {}
            (Want::Invalid(_), Outcome::Invalid(m)) => assert_eq!(&m, msg, "{name}"),
            (_, o) => panic!("{name}: {o:?}"),
        }
    }
}

/// SCALAR in linearized mode with V = x²/3 and R = [[1e-17, 1/3], [1/3, -1/3]]: the
/// quadratic G = 1e-17 u² + x²/3, whose Hessian diag(2e-17, 2/3) is badly conditioned. Its
/// interval enclosure has a (u, x) entry of radius ~2e-16 (the rounded 2/3 of the supply and
/// of ∇V cancel), so δ > 2e-17 and `T` fails; in the basis B = diag(1e8, 1) the Hessian is
/// diag(0.2, 2/3) with off-diagonal radius ~2e-8, and `TB` proves.
fn badly_conditioned() -> Value {
    let mut c = v(&scalar_cert("linearized", false), 2);
    let r = json!([["1e-17", "1/3"], ["1/3", "-1/3"]]);
    let n = &mut c["nodes"][0];
    n["storage"]["P"] = json!([["1/3"]]);
    n["alpha"] = json!("1/6");
    n["supply"] = r.clone();
    n["c2"][0]["Q"] = r;
    n["c2"][0]["tree"] = json!(["TB"]);
    n["c2"][0]["basis"] = json!([["100000000", "0"], ["0", "1"]]);
    c["level"] = json!("1/4");
    c["epsilon"] = json!("1/2");
    // A = -Φ - ε = 2/3 - R11/4 - 1/2.
    c["lmi"]["pivots"] = json!([(q("1/6") - q("1e-17") / q("4")).to_string()]);
    c
}

#[test]
fn taylor2_in_a_basis() {
    let c = badly_conditioned();
    let with = |f: &dyn Fn(&mut Value)| {
        let mut c = c.clone();
        f(&mut c["nodes"][0]);
        c
    };
    let tree = |t: Value| with(&|n: &mut Value| n["c2"][0]["tree"] = t.clone());
    let no_basis = with(&|n: &mut Value| _ = n["c2"][0].as_object_mut().unwrap().remove("basis"));
    let t_fails = "node n1 c2[0] leaf 0: taylor2: Hc - delta*I is not positive definite (pivot 0 = -2.576e-16 <= 0, delta = 2.776e-16)";
    let cases: Vec<(&str, Value, Want)> = vec![
        ("TB proves where T fails", c.clone(), Want::Valid),
        ("T on the same leaf", tree(json!(["T"])), Want::Invalid(t_fails)),
        ("H on the same leaf", tree(json!(["H"])), Want::Invalid(t_fails)),
        ("HB on the same leaf", tree(json!(["HB"])), Want::Valid),
        ("HB off the origin", tree(json!(["S 1 1/2", "TB", "HB"])), Want::Valid),
        (
            "TB off the origin",
            tree(json!(["S 1 1/2", "TB", "TB"])),
            Want::Invalid("node n1 c2[0] leaf 2: taylor2 in the basis leaf does not contain the origin"),
        ),
        (
            "the identity basis is plain T",
            with(&|n: &mut Value| n["c2"][0]["basis"] = json!([["1", "0"], ["0", "1"]])),
            Want::Invalid("node n1 c2[0] leaf 0: taylor2 in the basis: Hc - delta*I is not positive definite (pivot 0 = -2.576e-16 <= 0, delta = 2.776e-16)"),
        ),
        (
            "a singular basis",
            with(&|n: &mut Value| n["c2"][0]["basis"] = json!([["100000000", "0"], ["100000000", "0"]])),
            Want::Invalid("node n1 c2[0] basis: B^T B is not positive definite (B is singular): LDLT pivot 1 = 0 <= 0"),
        ),
        (
            "a basis of the wrong size",
            with(&|n: &mut Value| n["c2"][0]["basis"] = json!([["1"]])),
            Want::Invalid("node n1 c2[0] basis: expected 2 rows, got 1"),
        ),
        (
            "TB without a basis",
            no_basis.clone(),
            Want::Invalid("node n1 c2[0] leaf 0: taylor2 in a basis (TB) needs the piece's basis, and the piece has none"),
        ),
        (
            "HB without a basis",
            with(&|n: &mut Value| {
                n["c2"][0].as_object_mut().unwrap().remove("basis");
                n["c2"][0]["tree"] = json!(["HB"]);
            }),
            Want::Invalid("node n1 c2[0] leaf 0: hull-taylor2 in a basis (HB) needs the piece's basis, and the piece has none"),
        ),
        (
            "TB in c3",
            with(&|n: &mut Value| n["c3"][0]["tree"] = json!(["TB"])),
            Want::Invalid("node n1 c3[0] leaf 0: taylor2 in a basis (TB) is allowed only in c2 trees"),
        ),
        ("v1: a basis and TB", v(&c, 1), Want::Malformed("cert.json: nodes[0].c2[0].basis: needs format_version 2")),
        ("v1: TB", v(&no_basis, 1), Want::Malformed("cert.json: nodes[0].c2[0].tree[0]: leaf methods TB, HB and O need format_version 2")),
        ("a basis in a v1 certificate", v(&tree(json!(["N"])), 1), Want::Malformed("cert.json: nodes[0].c2[0].basis: needs format_version 2")),
        ("an unused basis in v2", tree(json!(["N"])), Want::Invalid("node n1 c2[0] leaf 0: natural lower bound -2.333e0 < 0")),
        (
            "an unused singular basis",
            with(&|n: &mut Value| {
                n["c2"][0]["basis"] = json!([["0", "0"], ["0", "1"]]);
                n["c2"][0]["tree"] = json!(["N"]);
            }),
            Want::Invalid("node n1 c2[0] basis: B^T B is not positive definite (B is singular): LDLT pivot 0 = 0 <= 0"),
        ),
    ];
    for (name, c, want) in &cases {
        expect(name, SCALAR, c, want);
    }
    // Exact mode with two pieces, each with its own basis.
    let mut c = v(&two_linear_cert(), 2);
    for pc in c["nodes"][0]["c2"].as_array_mut().unwrap() {
        let n = pc["box"].as_array().unwrap().len();
        pc["basis"] = json!((0..n)
            .map(|j| (0..n)
                .map(|k| if j == k {
                    "2"
                } else if k > j {
                    "1/3"
                } else {
                    "0"
                })
                .collect::<Vec<_>>())
            .collect::<Vec<_>>());
        pc["tree"] = json!(["TB"]);
    }
    expect("two pieces, TB in upper triangular bases", TWO_LINEAR, &c, &Want::Valid);
    c["nodes"][0]["c2"][1]["basis"] = json!([["0"]]);
    expect(
        "a zero 1 x 1 basis",
        TWO_LINEAR,
        &c,
        &Want::Invalid("node a c2[1] basis: B^T B is not positive definite (B is singular): LDLT pivot 0 = 0 <= 0"),
    );
}

// ---------------------------------------------------------------------------------------
// Properties against exact-rational oracles.

fn r8(k: i64) -> Q {
    Q::new(k.into(), 8.into())
}

/// Two nodes: a (states xa1, xa2) and b (xb), a.ua ← b.yb, b.ub ← a.ya1.
const PAIR: &str = r#"format = "netlyap-problem/1"
name = "pair"

[[node]]
name = "a"
states = ["xa1", "xa2"]
inputs = ["ua"]
outputs = ["ya1", "ya2"]
[node.dynamics]
xa1 = "-xa1 + ua"
xa2 = "-xa2"
[node.output]
ya1 = "xa1"
ya2 = "xa2"
[node.domain]
xa1 = ["-1", "1"]
xa2 = ["-1", "1"]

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
xb = ["-1", "1"]

[[coupling]]
name = "t_ab"
feeds = "a.ua"
F = "w/2"
args = [ { name = "w", output = "b.yb", at = "0" } ]

[[coupling]]
name = "t_ba"
feeds = "b.ub"
F = "w/2"
args = [ { name = "w", output = "a.ya1", at = "0" } ]
"#;

/// A tree over `root` whose only `O` leaf is `target` (every other leaf `H`), and the
/// preorder index of that leaf.
fn tree_to(root: &[(Q, Q)], target: &[(Q, Q)], leaf: &str, other: &str) -> (Vec<String>, usize) {
    let mut t = vec![leaf.to_string()];
    for j in (0..root.len()).rev() {
        if target[j].1 < root[j].1 {
            t.insert(0, format!("S {j} {}", target[j].1));
            t.push(other.into());
        }
        if target[j].0 > root[j].0 {
            t.splice(0..0, [format!("S {j} {}", target[j].0), other.into()]);
        }
    }
    let k = t.iter().position(|s| s == leaf).unwrap();
    (t, k)
}

/// `n + 1` evenly spaced points of each side (a grid over the box).
fn grid(b: &[(Q, Q)], n: i64) -> Vec<Vec<Q>> {
    let mut pts = vec![vec![]];
    for (lo, hi) in b {
        let side: Vec<Q> = (0..=n).map(|k| lo + (hi - lo) * Q::new(k.into(), n.into())).collect();
        pts = pts.into_iter().flat_map(|p| side.iter().map(move |x| [p.clone(), vec![x.clone()]].concat())).collect();
    }
    pts
}

/// Node a's piece over z = (xb, xa1, xa2) with G = |z|² (Q cancels ∇V_a·f_a exactly), V_a
/// = xaᵀPa xa, V_b = pb xb², and one O leaf: K = {a, b}, S = pb xb² + xaᵀPa xa.
fn pair_cert(pa: [Q; 3], pb: &Q, level: &Q, tree: &[String]) -> Value {
    let s = |x: &Q| x.to_string();
    let (half, two) = (q("1/2"), q("2"));
    let qa = [
        [q("1"), &pa[0] * &half, &pa[1] * &half],
        [&pa[0] * &half, q("1") - &two * &pa[0], -(&two * &pa[1])],
        [&pa[1] * &half, -(&two * &pa[1]), q("1") - &two * &pa[2]],
    ];
    let qa: Vec<Vec<String>> = qa.iter().map(|r| r.iter().map(s).collect()).collect();
    let det = &pa[0] * &pa[2] - &pa[1] * &pa[1];
    let alpha = &det / (&two * (&pa[0] + &pa[2]));
    let faces = |n: usize| -> Vec<Value> {
        (0..2 * n)
            .map(|k| {
                let mut bx = vec![json!(["-1", "1"]); n];
                let b = if k % 2 == 0 { "-1" } else { "1" };
                bx[k / 2] = json!([b, b]);
                json!({"box": bx, "tree": ["N"]})
            })
            .collect()
    };
    json!({
        "format_version": 2, "problem": {"name": "pair", "sha256": sha256_hex(PAIR.as_bytes())},
        "mode": "exact", "scale": "1", "level": s(level), "epsilon": "1/1000",
        "nodes": [
            {"name": "a", "storage": {"type": "quadratic", "P": [[s(&pa[0]), s(&pa[1])], [s(&pa[1]), s(&pa[2])]]}, "alpha": s(&alpha),
             "gain": [], "supply": qa, "c2": [{"terms": ["t_ab"], "drift": "1", "Q": qa,
             "box": [["-1", "1"], ["-1", "1"], ["-1", "1"]], "tree": tree}], "c3": faces(2), "c4": []},
            {"name": "b", "storage": {"type": "quadratic", "P": [[s(pb)]]}, "alpha": s(&(pb / &two)), "gain": [],
             "supply": [["1", "0", "0"], ["0", "1", "0"], ["0", "0", "1"]],
             "c2": [{"terms": ["t_ba"], "drift": "1", "Q": [["1", "0", "0"], ["0", "1", "0"], ["0", "0", "1"]],
             "box": [["-1", "1"], ["-1", "1"], ["-1", "1"]], "tree": ["N"]}], "c3": faces(1), "c4": []}
        ],
        "lmi": {"order": [0, 1, 2], "pivots": ["1", "1", "1"]}
    })
}

fn side() -> impl Strategy<Value = (i64, i64)> {
    (-8i64..8, 1i64..16).prop_map(|(lo, w)| (lo, (lo + w).min(8)))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    /// Whenever the checker accepts the O leaf, Σ_{k∈K} V_k > c at every point of a 9⁴-point
    /// grid of the leaf (exact rationals, K = {a, b} derived here from the exact-mode rule).
    #[test]
    fn accepted_outside_leaves_are_outside(
        p1 in 2i64..32, p3 in 2i64..32, p2f in -7i64..8, pb in 2i64..32, c in 1i64..40,
        s0 in side(), s1 in side(), s2 in side()
    ) {
        let (p1, p3, pb, level) = (r8(p1), r8(p3), r8(pb), r8(c));
        let p2 = p1.clone().min(p3.clone()) * Q::new(p2f.into(), 8.into());
        let root = vec![(q("-1"), q("1")); 3];
        let target: Vec<(Q, Q)> = [s0, s1, s2].iter().map(|&(l, h)| (r8(l), r8(h))).collect();
        let (tree, k) = tree_to(&root, &target, "O", "H");
        let cert = pair_cert([p1.clone(), p2.clone(), p3.clone()], &pb, &level, &tree);
        let out = check(PAIR, &cert);
        let rejected = matches!(&out, Outcome::Invalid(m) if m.starts_with(&format!("node a c2[0] leaf {k}: outside: ")));
        if let Outcome::Invalid(m) | Outcome::Malformed(m) = &out {
            // Anything else must come from a check after the tree.
            prop_assert!(rejected || ["node a c3", "node b", "lmi"].iter().any(|p| m.starts_with(p)), "{m}");
        }
        if !rejected {
            for z in grid(&target, 8) {
                let (xb, x1, x2) = (&z[0], &z[1], &z[2]);
                let s = &pb * xb * xb + &p1 * x1 * x1 + q("2") * &p2 * x1 * x2 + &p3 * x2 * x2;
                prop_assert!(s > level, "accepted O leaf {target:?} has S = {s} <= c = {level} at {z:?}");
            }
        }
    }
}

/// SCALAR in linearized mode with polynomial dynamics x' = a1 x + a2 u + a3 x³ + a4 x² u:
/// G(u, x) = R11 u² + 2 R12 u x + R22 x² − 2 p x f(x, u), evaluated exactly by the oracle.
fn poly_problem(a: &[Q; 4]) -> String {
    let f = format!("({})*x + ({})*u + ({})*x^3 + ({})*x^2*u", a[0], a[1], a[2], a[3]);
    SCALAR.replace("x = \"-x + u\"", &format!("x = \"{f}\""))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// Whenever the checker accepts a TB or HB leaf (the first leaf of the tree, the corner box
    /// [-1, h0] × [-1, h1] of z = (u, x), which may or may not hold the origin), G ≥ 0 at
    /// every point of a 17 × 17 grid of the leaf (exact rationals).
    #[test]
    fn accepted_basis_leaves_are_nonnegative(
        a1 in -16i64..2, a2 in -8i64..9, a3 in -32i64..5, a4 in -4i64..5, r11 in 0i64..24, d12 in -4i64..5, r22 in -8i64..16, p in 1i64..9,
        e in prop::array::uniform4(-4i64..5), dg in prop::array::uniform2(1i64..17), h0 in -6i64..9, h1 in -6i64..9, hull in any::<bool>(), sep in any::<bool>()
    ) {
        // a3 < 0 makes G grow like x⁴ far out: convex away from 0 although maybe negative there.
        // R12 near p·a2, so that the cross term u·x of G is small and G often convex near 0;
        // or (sep) G = R11 u² + k2 x² + k4 x⁴ with k2 < 0 < k4: negative near x = 0 but
        // convex for x² > -k2/(6 k4), the trap of a Taylor form that skips the origin.
        let (a2, a3, a4) = if sep { (0, -4 - a3.rem_euclid(28), 0) } else { (a2, a3, a4) };
        let a = [r8(a1), r8(a2), Q::new(a3.into(), 32.into()), Q::new(a4.into(), 32.into())];
        let (r11, p) = (r8(r11 + if sep { 32 } else { 0 }), r8(p));
        let r12 = if sep { Q::zero() } else { &p * &a[1] + r8(d12) };
        let r22 = if sep { q("2") * &p * &a[0] - Q::new((1 + d12.abs()).into(), 16.into()) } else { r8(r22) };
        // B = (I + E) diag(dg)/4, E with entries in [-1/2, 1/2]: mostly well conditioned, sometimes not.
        // (sep: B diagonal, which keeps the x-variation of the Hessian out of the u entries.)
        let e = if sep { [0; 4] } else { e };
        let bq: Vec<Q> = (0..4).map(|k| (Q::from_integer(i64::from(k % 3 == 0).into()) + r8(e[k])) * Q::new(dg[k % 2].into(), 4.into())).collect();
        prop_assume!(!(&bq[0] * &bq[3] - &bq[1] * &bq[2]).is_zero());
        let problem = poly_problem(&a);
        let root = vec![(q("-1"), q("1")); 2];
        // (sep: the leaf x <= -1/4, -3/8 or -1/2, where G < 0 at the right end for small k2/k4.)
        let h1 = if sep { -2 - h1.rem_euclid(3) } else { h1 };
        let target = vec![(q("-1"), r8(h0)), (q("-1"), r8(h1))];
        let m = if hull { "HB" } else { "TB" };
        let (tree, k) = tree_to(&root, &target, m, "N");
        let mut c = v(&scalar_cert("linearized", false), 2);
        c["problem"]["sha256"] = json!(sha256_hex(problem.as_bytes()));
        let s = |x: &Q| x.to_string();
        let rm = json!([[s(&r11), s(&r12)], [s(&r12), s(&r22)]]);
        let n = &mut c["nodes"][0];
        n["storage"]["P"] = json!([[s(&p)]]);
        n["alpha"] = json!(s(&(&p / q("2"))));
        n["supply"] = rm.clone();
        n["c2"][0]["Q"] = rm;
        n["c2"][0]["tree"] = json!(tree);
        n["c2"][0]["basis"] = json!([[s(&bq[0]), s(&bq[1])], [s(&bq[2]), s(&bq[3])]]);
        let out = check(&problem, &c);
        let at = format!("node n1 c2[0] leaf {k}:");
        let rejected = matches!(&out, Outcome::Invalid(m) if m.starts_with(&format!("{at} taylor2 in the basis")));
        if let Outcome::Invalid(m) | Outcome::Malformed(m) = &out {
            let after = ["node n1 c2[0] leaf ", "node n1 c3", "node n1 c4", "linearized", "lmi"].iter().any(|p| m.starts_with(p));
            prop_assert!(rejected || after && !m.starts_with(&at), "{m}");
        }
        if !rejected {
            for z in grid(&target, 16) {
                let (u, x) = (&z[0], &z[1]);
                let f = &a[0] * x + &a[1] * u + &a[2] * x * x * x + &a[3] * x * x * u;
                let g = &r11 * u * u + q("2") * &r12 * u * x + &r22 * x * x - q("2") * &p * x * f;
                prop_assert!(!g.is_negative(), "accepted {m} leaf {target:?}: G = {g} < 0 at {z:?}");
            }
        }
    }
}
