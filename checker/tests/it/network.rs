//! Tree networks of 1000 two-state nodes (2000 states; the LMI of dimension 2000, or 2999 in
//! bounded mode): node i ≥ 1 reads its parent (one of the three nodes before it), so every
//! node couples to 1–4 neighbours and the LMI's graph is a tree. The certificates are built
//! here by hand (V_i = |x_i|², R_i = the field's quadratic form + I/8, so every `T` leaf holds)
//! with the LMI matrix from the spec's formula and its pivots from this file's own
//! implementation of the rounded rule (certificates/README.md, "Rounded elimination").

use netlyap_check::{check_bytes, sha256_hex, Outcome};
use num_bigint::BigInt;
use num_integer::Integer;
use num_rational::BigRational as Q;
use num_traits::{One, Signed, Zero};
use serde_json::{json, Value};
use std::collections::HashMap;

const BITS: u32 = 64;

struct Tree {
    parent: Vec<usize>,
    /// The coupling gains a_i ∈ [1/64, 1/8) (a_0 unused).
    a: Vec<Q>,
}

fn tree(n: usize) -> Tree {
    let mut seed = 7u64;
    let mut next = move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 33) as usize
    };
    let parent = (0..n).map(|i| if i == 0 { 0 } else { i - 1 - next() % i.min(3) }).collect();
    let a = (0..n).map(|_| Q::new(BigInt::from((1 << 18) + next() % (7 << 18)), BigInt::from(1u64 << 24))).collect();
    Tree { parent, a }
}

fn r(n: i64, d: i64) -> Q {
    Q::new(n.into(), d.into())
}

/// p_i' = −p_i + u_i, q_i' = −q_i + p_i/4; u_i = a_i·p_parent (one coupling term per node ≥ 1).
fn problem(t: &Tree) -> String {
    let n = t.parent.len();
    let mut s = format!("format = \"netlyap-problem/1\"\nname = \"tree{n}\"\n\n[parameters]\n");
    for i in 1..n {
        s += &format!("a{i} = \"{}\"\n", t.a[i]);
    }
    for i in 0..n {
        let (inp, u) = if i > 0 { (format!("inputs = [\"u{i}\"]\n"), format!(" + u{i}")) } else { (String::new(), String::new()) };
        s += &format!(
            "\n[[node]]\nname = \"n{i}\"\nstates = [\"p{i}\", \"q{i}\"]\n{inp}outputs = [\"yp{i}\", \"yq{i}\"]\n[node.dynamics]\n\
             p{i} = \"-p{i}{u}\"\nq{i} = \"-q{i} + p{i}/4\"\n[node.output]\nyp{i} = \"p{i}\"\nyq{i} = \"q{i}\"\n\
             [node.domain]\np{i} = [-1, 1]\nq{i} = [-1, 1]\n"
        );
    }
    for i in 1..n {
        let p = t.parent[i];
        s += &format!("\n[[coupling]]\nname = \"t{i}\"\nfeeds = \"n{i}.u{i}\"\nF = \"a{i}*w\"\nargs = [ {{ name = \"w\", output = \"n{p}.yp{p}\", at = \"0\" }} ]\n");
    }
    s
}

/// R_i = F_i + I/8, F_i the form of ∇V·f over [u_i; x_i] (exact: u_i = the parent's two states).
fn supply(t: &Tree, i: usize, mode: &str) -> Vec<Vec<Q>> {
    let nu = if i == 0 {
        0
    } else if mode == "exact" {
        2
    } else {
        1
    };
    let mut m = vec![vec![Q::zero(); nu + 2]; nu + 2];
    (m[nu][nu], m[nu + 1][nu + 1], m[nu][nu + 1], m[nu + 1][nu]) = (r(-2, 1), r(-2, 1), r(1, 4), r(1, 4));
    if nu > 0 {
        let c = if mode == "exact" { t.a[i].clone() } else { Q::one() };
        (m[0][nu], m[nu][0]) = (c.clone(), c);
    }
    for (j, row) in m.iter_mut().enumerate() {
        row[j] += r(1, 8);
    }
    m
}

/// A from certificates/README.md, "Network LMI", as a sparse symmetric matrix.
fn lmi(t: &Tree, mode: &str, eps: &Q, tau: &Q, gamma: &Q) -> Vec<HashMap<usize, Q>> {
    let n = t.parent.len();
    let (ny, k) = (2 * n, if mode == "bounded" { n - 1 } else { 0 });
    let mut a: Vec<HashMap<usize, Q>> = vec![HashMap::new(); ny + k];
    let mut add = |i: usize, j: usize, v: Q| *a[i].entry(j).or_insert_with(Q::zero) += v;
    for i in 0..n {
        let p = t.parent[i];
        let mut rows: Vec<Vec<(usize, Q)>> = match (i, mode) {
            (0, _) => vec![],
            (_, "exact") => vec![vec![(2 * p, Q::one())], vec![(2 * p + 1, Q::one())]],
            _ => vec![vec![(2 * p, t.a[i].clone())]],
        };
        rows.extend([vec![(2 * i, Q::one())], vec![(2 * i + 1, Q::one())]]);
        let rm = supply(t, i, mode);
        for (sa, ra) in rows.iter().zip(&rm) {
            for (sb, rab) in rows.iter().zip(ra) {
                for (c1, v1) in sa {
                    for (c2, v2) in sb {
                        add(*c1, *c2, v1 * rab * v2);
                    }
                }
            }
        }
    }
    for y in 0..ny {
        add(y, y, eps.clone());
    }
    for kk in 0..k {
        let (i, p) = (kk + 1, t.parent[kk + 1]);
        let rm = supply(t, i, mode);
        add(2 * p, 2 * p, tau * gamma * gamma);
        for (y, v) in [(2 * p, &rm[0][0] * &t.a[i]), (2 * i, rm[0][1].clone()), (2 * i + 1, rm[0][2].clone())] {
            add(y, ny + kk, v.clone());
            add(ny + kk, y, v);
        }
        add(ny + kk, ny + kk, &rm[0][0] - tau);
    }
    a.into_iter().map(|row| row.into_iter().map(|(j, v)| (j, -v)).collect()).collect()
}

/// The rounded rule, written for this test: pivots up to the first ≤ 0.
fn rounded(a: &[HashMap<usize, Q>], order: &[usize]) -> Vec<Q> {
    let n = order.len();
    let grid = Q::from_integer(BigInt::one() << BITS);
    let pos: HashMap<usize, usize> = order.iter().enumerate().map(|(k, &o)| (o, k)).collect();
    let mut low: Vec<HashMap<usize, BigInt>> = vec![HashMap::new(); n];
    let mut count = vec![0usize; n];
    for (oi, row) in a.iter().enumerate() {
        for (oj, v) in row {
            let (i, j) = (pos[&oi], pos[oj]);
            if j <= i {
                low[i].insert(j, (v * &grid).floor().to_integer());
                if j < i && !v.is_zero() {
                    count[i] += 1;
                    count[j] += 1;
                }
            }
        }
    }
    let mut below: Vec<Vec<usize>> = vec![Vec::new(); n];
    for i in 0..n {
        *low[i].entry(i).or_default() -= count[i];
        for &j in low[i].keys().filter(|&&j| j < i) {
            below[j].push(i);
        }
    }
    let mut piv = Vec::new();
    for k in 0..n {
        let p = low[k][&k].clone();
        piv.push(Q::new(p.clone(), BigInt::one() << BITS));
        if !p.is_positive() {
            break;
        }
        let mut rs: Vec<usize> = below[k].iter().copied().filter(|&i| !low[i][&k].is_zero()).collect();
        rs.sort_unstable();
        for (x, &i) in rs.iter().enumerate() {
            for &j in &rs[..=x] {
                let t = &low[i][&k] * &low[j][&k];
                if !low[i].contains_key(&j) {
                    below[j].push(i);
                }
                let e = low[i].entry(j).or_default();
                *e -= t.div_ceil(&p);
                if i == j {
                    *e -= rs.len() - 1;
                }
            }
        }
    }
    piv
}

/// The problem and a certificate in `mode`, its LMI in the given order (leaves first, or
/// natural), with margin ε.
fn case(n: usize, mode: &str, leaves_first: bool, eps: Q) -> (String, String, Vec<Q>) {
    let t = tree(n);
    let p = problem(&t);
    let (tau, gamma, ubox) = (r(2, 1), r(1, 1000), r(1, 4));
    let x = json!([["-1", "1"], ["-1", "1"]]);
    let nodes: Vec<Value> = (0..n)
        .map(|i| {
            let sup: Vec<Vec<String>> = supply(&t, i, mode).iter().map(|r| r.iter().map(Q::to_string).collect()).collect();
            let ub = json!([[(-&ubox).to_string(), ubox.to_string()]]);
            let (bx, terms) = match (i, mode) {
                (0, _) => (x.clone(), json!([])),
                (_, "exact") => (json!([["-1", "1"], ["-1", "1"], ["-1", "1"], ["-1", "1"]]), json!([format!("t{i}")])),
                _ => (json!([ub[0].clone(), ["-1", "1"], ["-1", "1"]]), json!([format!("t{i}")])),
            };
            let faces: Vec<Value> = (0..4)
                .map(|f| {
                    let mut b = x.clone();
                    let v = if f % 2 == 0 { "-1" } else { "1" };
                    b[f / 2] = json!([v, v]);
                    json!({"box": b, "tree": ["N"]})
                })
                .collect();
            let c4 = if mode == "bounded" && i > 0 {
                json!([{"box": [["-1", "1"]], "tree": ["N"]}, {"box": [["-1", "1"]], "tree": ["N"]}])
            } else {
                json!([])
            };
            let mut nd = json!({"name": format!("n{i}"), "storage": {"type": "quadratic", "P": [["1", "0"], ["0", "1"]]},
                "alpha": "1/2", "gain": [], "supply": sup,
                "c2": [{"terms": terms, "drift": "1", "Q": sup, "box": bx, "tree": ["T"]}], "c3": faces, "c4": c4});
            if mode != "exact" {
                nd["input_box"] = if i == 0 { json!([]) } else { ub };
            }
            nd
        })
        .collect();
    let a = lmi(&t, mode, &eps, &tau, &gamma);
    let ny = 2 * n;
    let order: Vec<usize> = match leaves_first {
        true => (ny..a.len()).chain((0..ny).rev()).collect(),
        false => (0..a.len()).collect(),
    };
    let piv = rounded(&a, &order);
    let mut pivots: Vec<String> = piv.iter().map(Q::to_string).collect();
    pivots.resize(a.len(), "1".into());
    let mut c = json!({"format_version": 2, "problem": {"name": format!("tree{n}"), "sha256": sha256_hex(p.as_bytes())},
        "mode": mode, "scale": "1", "level": "1/2", "epsilon": eps.to_string(), "nodes": nodes,
        "lmi": {"order": order, "pivots": pivots, "frac_bits": BITS}, "meta": {}});
    if mode == "bounded" {
        let terms: Vec<Value> = (1..n)
            .map(|i| json!({"name": format!("t{i}"), "J": [t.a[i].to_string()], "gamma": gamma.to_string(), "tau": tau.to_string(), "box": [["-1", "1"]], "tree": ["N"]}))
            .collect();
        c["bounded"] = json!({ "terms": terms });
    }
    let mut text = c.to_string();
    if mode == "linearized" {
        // M (n − 1) × 2n, dense as the format has it: written as text, not as 4 million JSON values.
        let m: Vec<String> = (1..n)
            .map(|i| {
                format!(
                    "[{}]",
                    (0..ny)
                        .map(|y| if y == 2 * t.parent[i] { format!("\"{}\"", t.a[i]) } else { "\"0\"".into() })
                        .collect::<Vec<_>>()
                        .join(",")
                )
            })
            .collect();
        text = text.replacen("\"meta\":{}", &format!("\"meta\":{{}},\"linearized\":{{\"M\":[{}]}}", m.join(",")), 1);
    }
    (p, text, piv)
}

fn run(p: &str, c: &str) -> (Outcome, f64) {
    let t0 = std::time::Instant::now();
    let o = check_bytes("problem.toml", p.as_bytes(), "cert.json", c.as_bytes());
    (o, t0.elapsed().as_secs_f64())
}

#[test]
fn tree_networks_of_2000_states_are_valid_in_every_mode() {
    for (mode, eps) in [("exact", r(1, 2)), ("linearized", r(1, 2)), ("bounded", r(1, 4))] {
        let (p, c, piv) = case(1000, mode, true, eps);
        assert!(piv.iter().all(Q::is_positive), "{mode}");
        let (o, dt) = run(&p, &c);
        assert!(matches!(o, Outcome::Valid { .. }), "{mode}: {o:?}");
        eprintln!("{mode}: {} bytes, VALID in {dt:.2} s", c.len());
    }
    // Natural order (parents first): the elimination fills in among siblings, still VALID.
    let (p, c, _) = case(1000, "exact", false, r(1, 2));
    assert!(matches!(run(&p, &c).0, Outcome::Valid { .. }));
}

#[test]
fn tree_networks_of_2000_states_fail_where_they_should() {
    // A recorded pivot changed: named, with the recomputed one.
    let (p, c, piv) = case(1000, "exact", true, r(1, 2));
    let mut v: Value = serde_json::from_str(&c).unwrap();
    v["lmi"]["pivots"][1500] = json!("1");
    let Outcome::Invalid(m) = run(&p, &v.to_string()).0 else { panic!() };
    assert_eq!(m, format!("lmi pivots[1500]: recorded 1, recomputed {}", piv[1500]));
    // A margin ε too large for the nodes with most children: refused at the first pivot ≤ 0,
    // the one the rule gives, in the middle of the elimination.
    let (p, c, piv) = case(1000, "exact", true, r(5, 4));
    let k = piv.len() - 1;
    assert!(!piv[k].is_positive() && k > 10 && k < 1990, "{k}");
    let Outcome::Invalid(m) = run(&p, &c).0 else { panic!() };
    assert_eq!(
        m,
        format!("lmi: pivot {k} is {}, not > 0: the network LMI is not proved by the rounded elimination on the grid 2^-64", piv[k])
    );
}
