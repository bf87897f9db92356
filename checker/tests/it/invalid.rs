use super::fixtures::*;
use netlyap_check::Outcome;
use serde_json::{json, Value};

fn invalid(problem: &str, cert: &Value) -> String {
    match check(problem, cert) {
        Outcome::Invalid(m) => m,
        o => panic!("expected INVALID, got {o:?}"),
    }
}

fn scalar() -> Value {
    scalar_cert("exact", false)
}

#[test]
fn gap_root_box_smaller_than_domain() {
    let mut c = scalar();
    c["nodes"][0]["c2"][0]["box"] = json!([["-1/2", "1"]]);
    assert_eq!(invalid(SCALAR, &c), "node n1 c2[0] box: variable 0 is [-1/2, 1], expected [-1, 1] (the query box must be covered exactly)");
}

#[test]
fn gap_missing_subtree() {
    let mut c = scalar();
    c["nodes"][0]["c2"][0]["tree"] = json!(["S 0 0", "T"]);
    assert_eq!(invalid(SCALAR, &c), "node n1 c2[0] tree: incomplete, 1 subtree(s) missing after the last entry (a gap in the cover)");
}

#[test]
fn trailing_entries() {
    let mut c = scalar();
    c["nodes"][0]["c2"][0]["tree"] = json!(["T", "N"]);
    assert_eq!(invalid(SCALAR, &c), "node n1 c2[0] tree[1]: entry after the end of the complete tree");
}

#[test]
fn split_not_strictly_inside() {
    let mut c = scalar();
    c["nodes"][0]["c2"][0]["tree"] = json!(["S 0 1", "T", "T"]);
    assert_eq!(invalid(SCALAR, &c), "node n1 c2[0] tree[0]: split point 1 is not strictly inside [-1, 1] of variable 0");
    c["nodes"][0]["c2"][0]["tree"] = json!(["S 1 0", "T", "T"]);
    assert_eq!(invalid(SCALAR, &c), "node n1 c2[0] tree[0]: split variable 1 out of range (the box has 1 variables)");
}

#[test]
fn leaf_that_does_not_prove() {
    let mut c = scalar();
    c["nodes"][0]["c2"][0]["tree"] = json!(["N"]);
    // Natural extension on [-1, 1]: -[0,1] - [-2,2]·[-3/2,3/2] = [-4, 3].
    assert_eq!(invalid(SCALAR, &c), "node n1 c2[0] leaf 0: natural lower bound -4.000e0 < 0");
}

#[test]
fn changed_weight() {
    let mut c = scalar();
    c["nodes"][0]["storage"]["P"] = json!([["1/4"]]);
    c["nodes"][0]["alpha"] = json!("1/8");
    c["level"] = json!("1/8");
    // G = -x² + 3/4 x² < 0: Hessian -1/2.
    let m = invalid(SCALAR, &c);
    assert!(m.starts_with("node n1 c2[0] leaf 0: taylor2: Hc - delta*I is not positive definite (pivot 0 = -5.000e-1"), "{m}");
    let mut c = search(SCALAR, scalar_cert("linearized", true));
    c["nodes"][0]["storage"]["W2"] = json!([["5"]]);
    let m = invalid(SCALAR, &c);
    assert!(m.starts_with("node n1 c2[0] leaf "), "{m}");
}

#[test]
fn alpha_not_below_p() {
    let mut c = scalar();
    c["nodes"][0]["alpha"] = json!("1");
    assert_eq!(invalid(SCALAR, &c), "node n1 alpha: P - alpha*I is not positive definite (C1): LDLT pivot 0 = 0 <= 0");
    c["nodes"][0]["alpha"] = json!("0");
    assert_eq!(invalid(SCALAR, &c), "node n1 alpha: 0 must be > 0");
}

#[test]
fn changed_supply_entry() {
    let mut c = scalar();
    c["nodes"][0]["supply"] = json!([["-2"]]);
    assert_eq!(invalid(SCALAR, &c), "node n1 supply: R_i is not exactly the sum of the pieces' E_p^T Q_p E_p");
    let mut c = scalar_cert("linearized", false);
    c["nodes"][0]["supply"][0][0] = json!("2");
    assert_eq!(invalid(SCALAR, &c), "node n1 c2[0] Q: must equal the supply matrix R_i in this mode");
    let mut c = two_linear_cert();
    c["nodes"][1]["supply"][1][1] = json!("-2");
    assert_eq!(invalid(TWO_LINEAR, &c), "node b supply: R_i is not exactly the sum of the pieces' E_p^T Q_p E_p");
    let mut c = scalar_cert("linearized", false);
    c["nodes"][0]["supply"][0][1] = json!("2");
    assert_eq!(invalid(SCALAR, &c), "node n1 supply: not symmetric: entry [1][0] = 1 but [0][1] = 2");
}

#[test]
fn raised_level() {
    let mut c = scalar();
    c["level"] = json!("2");
    assert_eq!(invalid(SCALAR, &c), "node n1 c3[0] leaf 0: natural lower bound -1.000e0 is not > 0");
}

#[test]
fn strict_c3_leaf_with_bound_zero() {
    let mut c = scalar();
    c["level"] = json!("1");
    assert_eq!(invalid(SCALAR, &c), "node n1 c3[0] leaf 0: natural lower bound 0.000e0 is not > 0");
}

#[test]
fn changed_pivot_order_and_pivots() {
    let mut c = scalar_cert("bounded", false);
    c["lmi"]["order"] = json!([1, 0]);
    assert_eq!(invalid(SCALAR, &c), "lmi pivots[0]: recorded 624999/500000, recomputed 1");
    c["lmi"]["order"] = json!([0, 0]);
    assert_eq!(invalid(SCALAR, &c), "lmi order[1]: 0 makes the order not a permutation of 0..2");
    let mut c = scalar_cert("bounded", false);
    c["lmi"]["pivots"][1] = json!("1/2");
    assert_eq!(invalid(SCALAR, &c), "lmi pivots[1]: recorded 1/2, recomputed 499999/624999");
    let mut c = scalar();
    c["epsilon"] = json!("1");
    assert_eq!(invalid(SCALAR, &c), "lmi: pivot 0 is 0, not > 0: the network LMI does not hold in this order");
}

#[test]
fn wrong_problem_hash_and_name() {
    let mut c = scalar();
    let bad = "0".repeat(64);
    c["problem"]["sha256"] = json!(bad);
    let m = invalid(SCALAR, &c);
    assert_eq!(
        m,
        format!("problem: sha256 {bad} does not match the problem file (sha256 {})", netlyap_check::sha256_hex(SCALAR.as_bytes()))
    );
    let mut c = scalar();
    c["problem"]["name"] = json!("other");
    assert_eq!(invalid(SCALAR, &c), "problem: name \"other\" does not match the problem's name \"scalar\"");
}

#[test]
fn taylor2_leaf_without_origin() {
    let mut c = scalar();
    c["nodes"][0]["c2"][0]["tree"] = json!(["S 0 1/2", "T", "T"]);
    assert_eq!(invalid(SCALAR, &c), "node n1 c2[0] leaf 2: taylor2 leaf does not contain the origin");
    let mut c = scalar();
    c["nodes"][0]["c3"][0]["tree"] = json!(["T"]);
    assert_eq!(invalid(SCALAR, &c), "node n1 c3[0] leaf 0: taylor2 (T) is allowed only in c2 trees");
    let mut c = scalar();
    c["nodes"][0]["c3"][0]["tree"] = json!(["H"]);
    assert_eq!(invalid(SCALAR, &c), "node n1 c3[0] leaf 0: hull-taylor2 (H) is allowed only in c2 trees");
}

#[test]
fn drifts_not_summing_to_one() {
    let mut c = scalar();
    c["nodes"][0]["c2"][0]["drift"] = json!("1/2");
    assert_eq!(invalid(SCALAR, &c), "node n1 c2: the drifts sum to 1/2, not exactly 1");
    let mut c = two_linear_cert();
    c["nodes"][0]["c2"][1]["drift"] = json!("1/4");
    assert_eq!(invalid(TWO_LINEAR, &c), "node a c2: the drifts sum to 3/4, not exactly 1");
    c["nodes"][0]["c2"][1]["drift"] = json!("-1/2");
    assert_eq!(invalid(TWO_LINEAR, &c), "node a c2[1] drift: -1/2 must be >= 0");
}

#[test]
fn missing_and_duplicated_terms() {
    let mut c = scalar();
    c["nodes"][0]["c2"][0]["terms"] = json!([]);
    assert_eq!(invalid(SCALAR, &c), "node n1 c2: coupling term shunt feeds the node but is in no piece");
    let mut c = two_linear_cert();
    c["nodes"][0]["c2"][1]["terms"] = json!(["t_ab"]);
    assert_eq!(invalid(TWO_LINEAR, &c), "node a c2[1] terms: t_ab appears twice (pieces must be disjoint)");
    c["nodes"][0]["c2"][1]["terms"] = json!(["t_ba"]);
    assert_eq!(invalid(TWO_LINEAR, &c), "node a c2[1] terms: t_ba does not feed node a");
    c["nodes"][0]["c2"][1]["terms"] = json!(["zz"]);
    assert_eq!(invalid(TWO_LINEAR, &c), "node a c2[1] terms: unknown coupling term \"zz\"");
}

#[test]
fn header_conditions() {
    for (k, v, m) in [
        ("scale", "0", "scale: s = 0 must satisfy 0 < s <= 1"),
        ("scale", "3/2", "scale: s = 3/2 must satisfy 0 < s <= 1"),
        ("level", "0", "level: c = 0 must be > 0"),
        ("epsilon", "-1", "epsilon: -1 must be > 0"),
        ("mode", "linearized", "mode: `linearized` must be present iff mode is linearized, `bounded` iff bounded"),
    ] {
        let mut c = scalar();
        c[k] = json!(v);
        assert_eq!(invalid(SCALAR, &c), m);
    }
}

#[test]
fn linearized_conditions() {
    let mut c = scalar_cert("linearized", false);
    c["linearized"]["M"] = json!([["-1/2"], ["0"]]);
    assert_eq!(invalid(SCALAR, &c), "linearized.M: expected 1 rows, got 2");
    c["linearized"]["M"] = json!([["-0.500000002"]]);
    let m = invalid(SCALAR, &c);
    assert!(m.starts_with("linearized.M[0][0]: -250000001/500000000 is not within 1e-9 of dc/dy(0)"), "{m}");
    let mut c = scalar_cert("linearized", false);
    c["nodes"][0]["input_box"] = json!([["-1/4", "1"]]);
    c["nodes"][0]["c2"][0]["box"] = json!([["-1/4", "1"], ["-1", "1"]]);
    assert_eq!(invalid(SCALAR, &c), "node n1 c4: input u: M y ranges over [-1/2, 1/2], not inside input_box [-1/4, 1] (C4)");
    let mut c = scalar_cert("linearized", false);
    c["nodes"][0]["c4"] = json!([{"box": [], "tree": ["N"]}]);
    assert_eq!(invalid(SCALAR, &c), "node n1 c4: must be empty in this mode");
}

#[test]
fn bounded_conditions() {
    let mut c = scalar_cert("bounded", false);
    // φ is linear with Dφ = J exactly, so γ = 0 proves (C6) — but γ enters the LMI.
    c["bounded"]["terms"][0]["gamma"] = json!("0");
    assert_eq!(invalid(SCALAR, &c), "lmi pivots[0]: recorded 624999/500000, recomputed 5/4");
    let mut c = scalar_cert("bounded", false);
    c["bounded"]["terms"][0]["J"] = json!(["-1/4"]);
    let m = invalid(SCALAR, &c);
    assert!(m.starts_with("bounded.terms[0] (shunt) leaf 0: natural lower bound"), "{m}");
    let mut c = scalar_cert("bounded", false);
    c["nodes"][0]["input_box"] = json!([["-1/4", "1"]]);
    c["nodes"][0]["c2"][0]["box"] = json!([["-1/4", "1"], ["-1", "1"]]);
    let m = invalid(SCALAR, &c);
    assert!(m.starts_with("node n1 c4[1] leaf 0: natural lower bound -2.500e-1"), "{m}");
    let mut c = scalar_cert("bounded", false);
    c["bounded"]["terms"][0]["tau"] = json!("-1");
    assert_eq!(invalid(SCALAR, &c), "bounded.terms[0]: gamma and tau must be >= 0");
}

#[test]
fn affinity_required_for_several_pieces() {
    let p = TWO_LINEAR.replace("xa = \"-xa + ua\"", "xa = \"-xa + ua*ua\"");
    let mut c = two_linear_cert();
    c["problem"]["sha256"] = json!(netlyap_check::sha256_hex(p.as_bytes()));
    assert_eq!(
        invalid(&p, &c),
        "node a c2: with more than one piece f_i must be affine in the inputs, and the dynamics of xa is not (syntactic rule)"
    );
}

#[test]
fn outputs_must_be_states() {
    let p = SCALAR.replace("y = \"x\"", "y = \"2*x\"");
    let mut c = scalar();
    c["problem"]["sha256"] = json!(netlyap_check::sha256_hex(p.as_bytes()));
    assert_eq!(invalid(&p, &c), "node n1: certification requires y = x (output j must be exactly state j)");
}

#[test]
fn dimensions() {
    let mut c = scalar();
    c["nodes"][0]["storage"]["P"] = json!([["1", "0"]]);
    assert_eq!(invalid(SCALAR, &c), "node n1 storage.P: expected 1 columns, row 0 has 2");
    let mut c = scalar();
    c["nodes"][0]["gain"] = json!([["1"]]);
    assert_eq!(invalid(SCALAR, &c), "node n1 gain: expected 0 rows, got 1");
    let mut c = scalar();
    c["nodes"][0]["c3"] = json!([]);
    assert_eq!(invalid(SCALAR, &c), "node n1 c3: 0 entries, expected 2*1 (one per face)");
    let mut c = scalar();
    c["nodes"][0]["input_box"] = json!([["-1", "1"]]);
    assert_eq!(invalid(SCALAR, &c), "node n1 input_box: must be absent in exact mode (U_i is the neighbours' boxes)");
    let mut c = scalar();
    c["lmi"]["pivots"] = json!(["1/2", "1"]);
    assert_eq!(invalid(SCALAR, &c), "lmi pivots: 2 entries, expected 1");
}
