//! "The checker under hostile input": every input of the issue (items 1–6) and every stated
//! limit is answered within the contract — VALID, one `INVALID:` line or one malformed line
//! that names the limit. Inputs are generated here, at sizes that run in a debug build; the
//! full-size ones are `#[ignore]`d: `cargo test -p netlyap-check --release --test tests
//! hostile -- --ignored --nocapture` prints their time.
use super::fixtures::*;
use netlyap_check::{sha256_hex, Outcome};
use serde_json::{json, Value};
use std::process::Command;

/// The text of `certificates/<case>/<file>`.
fn committed(case: &str, file: &str) -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../certificates").join(case).join(file);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}
fn committed_cert(case: &str, file: &str) -> Value {
    serde_json::from_str(&committed(case, file)).unwrap()
}

/// The verdict as one string: `VALID`, `INVALID: …` or `MALFORMED: …`.
fn verdict(problem: &str, cert: &Value) -> String {
    match check(problem, cert) {
        Outcome::Valid { .. } => "VALID".into(),
        Outcome::Invalid(m) => format!("INVALID: {m}"),
        Outcome::Malformed(m) => format!("MALFORMED: {m}"),
    }
}
/// `problem` with `cert` re-hashed to it.
fn verdict_rehashed(problem: &str, mut cert: Value) -> String {
    cert["problem"]["sha256"] = json!(sha256_hex(problem.as_bytes()));
    verdict(problem, &cert)
}

/// A deterministic `digits`-digit number (seeded LCG).
fn digits(n: usize, seed: u64) -> String {
    let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    (0..n)
        .map(|i| {
            s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            char::from(b'0' + ((s >> 33) % 10) as u8 + u8::from(i == 0 && (s >> 33).is_multiple_of(10)))
        })
        .collect()
}
fn add(x: &Value, d: &Q) -> Value {
    json!((q(x.as_str().unwrap()) + d).to_string())
}

/// The binary on a problem and a certificate written to a temp dir, under a virtual-memory
/// cap (KB): (exit code, stdout, stderr, seconds).
fn run_capped(problem: &str, cert: &str, cap_kb: u64) -> (i32, String, String, f64) {
    let dir = std::env::temp_dir().join(format!("netlyap-check-hostile-{}-{}", std::process::id(), cert.len()));
    std::fs::create_dir_all(&dir).unwrap();
    let (p, c) = (dir.join("problem.toml"), dir.join("cert.json"));
    std::fs::write(&p, problem).unwrap();
    std::fs::write(&c, cert).unwrap();
    let t = std::time::Instant::now();
    let out = Command::new("sh")
        .args(["-c", &format!("ulimit -v {cap_kb}; exec \"$0\" \"$1\" \"$2\""), env!("CARGO_BIN_EXE_netlyap-check")])
        .arg(&p)
        .arg(&c)
        .output()
        .unwrap();
    let dt = t.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(&dir);
    (out.status.code().unwrap_or(-1), String::from_utf8(out.stdout).unwrap(), String::from_utf8(out.stderr).unwrap(), dt)
}

// ---- 1. Memory (and time per leaf) of the tree replay -------------------------------------

/// A node with d states ẋ_j = −x_j (no coupling), V = |x|², c2 piece with Q = −I over
/// X = s·[−1, 1]^d for a 1000-digit s; its tree: n left splits of x_0 at 1/2, 1/3, …, then
/// the leaves. With d = 1 (and the scalar problem) every leaf proves (VALID); with d > 1 the
/// first leaf (index n) does not (natural bound < 0 over the unsplit variables).
pub fn chain(d: usize, n: usize) -> (String, Value) {
    let s = format!("0.{}", "9".repeat(1000));
    let (lo, hi) = (format!("-{s}"), s.clone());
    let mut tree: Vec<String> = (0..n).map(|k| format!("S 0 1/{}", k + 2)).collect();
    let (problem, terms, q): (String, Vec<&str>, Value) = if d == 1 {
        // Scalar problem: G = 2x² (T on the leaf with the origin, H on [1/2, s], else N).
        tree.push("T".into());
        tree.extend((1..n).map(|_| "N".to_string()));
        tree.push("H".into());
        (SCALAR.to_string(), vec!["shunt"], json!([["-1"]]))
    } else {
        tree.extend((0..=n).map(|_| "N".to_string()));
        let st: Vec<String> = (0..d).map(|j| format!("x{j}")).collect();
        let mut p = format!("format = \"netlyap-problem/1\"\nname = \"chain\"\n[[node]]\nname = \"n1\"\nstates = {st:?}\n");
        p += &format!("outputs = {:?}\n[node.dynamics]\n", st.iter().map(|x| format!("y{x}")).collect::<Vec<_>>());
        p += &st.iter().map(|x| format!("{x} = \"-{x}\"\n")).collect::<String>();
        p += "[node.output]\n";
        p += &st.iter().map(|x| format!("y{x} = \"{x}\"\n")).collect::<String>();
        p += "[node.domain]\n";
        p += &st.iter().map(|x| format!("{x} = [\"-1\", \"1\"]\n")).collect::<String>();
        let m: Vec<Vec<&str>> = (0..d).map(|i| (0..d).map(|j| if i == j { "-1" } else { "0" }).collect()).collect();
        (p, vec![], json!(m))
    };
    let eye: Vec<Vec<&str>> = (0..d).map(|i| (0..d).map(|j| if i == j { "1" } else { "0" }).collect()).collect();
    let faces: Vec<Value> = (0..2 * d)
        .map(|k| {
            let v = if k % 2 == 0 { &lo } else { &hi };
            let b: Vec<[&String; 2]> = (0..d).map(|j| if j == k / 2 { [v, v] } else { [&lo, &hi] }).collect();
            json!({"box": b, "tree": ["N"]})
        })
        .collect();
    let cert = json!({"format_version": 1, "problem": {"name": if d == 1 { "scalar" } else { "chain" }, "sha256": sha256_hex(problem.as_bytes())},
        "mode": "exact", "scale": s, "level": "1/2", "epsilon": "1/2",
        "nodes": [{"name": "n1", "storage": {"type": "quadratic", "P": eye}, "alpha": "1/2", "gain": [], "supply": q,
                   "c2": [{"terms": terms, "drift": "1", "Q": q, "box": vec![[&lo, &hi]; d], "tree": tree}], "c3": faces, "c4": []}],
        "lmi": {"order": (0..d).collect::<Vec<_>>(), "pivots": vec!["1/2"; d]}});
    (problem, cert)
}

#[test]
fn tree_replay_is_bounded() {
    let (p, c) = chain(1, 5_000);
    assert_eq!(verdict(&p, &c), "VALID");
    let (p, c) = chain(6, 5_000);
    assert!(verdict(&p, &c).starts_with("INVALID: node n1 c2[0] leaf 5000: natural lower bound"), "{}", verdict(&p, &c));
    // 40 000 splits under twelve 1000-digit bounds: a copy of the box per split (the old
    // replay) needs ~220 MB; one frame per split needs a few MB. Under a 160 MB cap the
    // binary must still answer with its one line.
    let (p, c) = chain(6, 40_000);
    let (code, out, err, _) = run_capped(&p, &c.to_string(), 160_000);
    assert_eq!((code, err.as_str()), (1, ""), "{out}");
    assert!(out.starts_with("INVALID: node n1 c2[0] leaf 40000: natural lower bound") && out.lines().count() == 1, "{out}");
}

#[test]
#[ignore]
fn full_size_hostile_inputs() {
    // Issue items 1-4 at full size; each answered within 5 s and 500 MB (release build).
    let mut cases: Vec<(&str, String, String)> = Vec::new();
    for d in [1, 6] {
        let (p, c) = chain(d, 1_000_000);
        cases.push((if d == 1 { "1: 10^6 splits, 1 state (VALID)" } else { "1: 10^6 splits, 6 states" }, p, c.to_string()));
    }
    let (p, c) = lmi_perturbed("ieee123", 950);
    cases.push(("2: ieee123, supply perturbed by 1/q (950 digits)", p, c.to_string()));
    let lin = committed("mg3", "quadratic-linearized.cert.json");
    let base = committed("mg3", "problem.toml");
    let chain10: String = (1..10).map(|k| format!("z{k} = \"z{}*z{}\"\n", k - 1, k - 1)).collect();
    for (name, p) in [
        (
            "3: ten parameters z_k = z_{k-1}^2, z0 = 1e1000",
            base.replace("[parameters]\n", &format!("[parameters]\nz0 = \"1e1000\"\n{chain10}")),
        ),
        ("3: a 10^6-digit literal", base.replace("[parameters]\n", &format!("[parameters]\nzz = \"{}\"\n", "7".repeat(1_000_000)))),
        ("4: sqrt(d1 - pi - 10)^0", base.replace("-D1*d1 - p1", "-D1*d1*sqrt(d1 - pi - 10)^0 - p1")),
        ("4: (1/(d1 - 1))^0", base.replace("-D1*d1 - p1", "-D1*d1*(1/(d1 - 1))^0 - p1")),
    ] {
        let mut c: Value = serde_json::from_str(&lin).unwrap();
        c["problem"]["sha256"] = json!(sha256_hex(p.as_bytes()));
        cases.push((name, p, c.to_string()));
    }
    for (name, p, c) in cases {
        let (code, out, err, dt) = run_capped(&p, &c, 500_000);
        let line = if out.is_empty() { err.clone() } else { out.lines().last().unwrap_or("").to_string() };
        eprintln!("{name}: exit {code} in {dt:.2} s: {}", line.chars().take(160).collect::<String>());
        assert!(code == 0 || ((code == 1 || code == 2) && (out + &err).lines().count() == 1), "{name}: exit {code}");
        assert!(dt < 60.0, "{name}: {dt} s");
    }
}

// ---- 2. Time (and sizes) of the exact LDLT --------------------------------------------

/// A committed certificate whose pieces 0 (over the node's own states only) get 1/q added
/// to their diagonal, and the supply the same (so Σ E_pᵀQ_pE_p = R_i still holds), q
/// distinct `n`-digit numbers.
pub fn lmi_perturbed(case: &str, n: usize) -> (String, Value) {
    let mut c = committed_cert(case, "quadratic.cert.json");
    let mut seed = 1;
    for node in c["nodes"].as_array_mut().unwrap() {
        let d = node["c2"][0]["Q"].as_array().unwrap().len();
        let nu = node["supply"].as_array().unwrap().len() - d;
        for j in 0..d {
            seed += 1;
            let e = Q::new(1.into(), digits(n, seed).parse().unwrap());
            node["c2"][0]["Q"][j][j] = add(&node["c2"][0]["Q"][j][j], &e);
            node["supply"][nu + j][nu + j] = add(&node["supply"][nu + j][nu + j], &e);
        }
    }
    (committed(case, "problem.toml"), c)
}

#[test]
fn exact_ldlt_is_bounded() {
    let (p, c) = lmi_perturbed("ieee123", 950);
    let v = verdict(&p, &c);
    assert!(v.starts_with("INVALID: lmi: the network LMI matrix cannot be decided: its exact LDLT needs a Hadamard bound of "), "{v}");
    assert!(v.ends_with(" bits, beyond the limit of 32768 bits"), "{v}");
    // Every supply entry of a linearized certificate perturbed (and Q = R): the LMI's sums
    // exceed the size limit before any elimination.
    let mut c = committed_cert("mg3", "quadratic-linearized.cert.json");
    let mut seed = 100;
    for node in c["nodes"].as_array_mut().unwrap() {
        for i in 0..2 {
            for j in i..2 {
                seed += 1;
                let v = add(&node["supply"][i][j], &Q::new(1.into(), digits(950, seed).parse().unwrap()));
                (node["supply"][i][j], node["supply"][j][i]) = (v.clone(), v);
            }
        }
        node["c2"][0]["Q"] = node["supply"].clone();
    }
    let v = verdict(&committed("mg3", "problem.toml"), &c);
    assert!(
        v.starts_with("INVALID: lmi: the network LMI matrix: a number of ") && v.ends_with(" bits arises, beyond the limit of 16384 bits"),
        "{v}"
    );
    // One pivot that differs only by 1/q: reported at pivot 0, its value shortened to one line.
    let (p, c) = lmi_perturbed("mg3", 950);
    let v = verdict(&p, &c);
    assert!(v.starts_with("INVALID: lmi pivots[0]: recorded ") && v.ends_with(" characters)") && v.len() < 200, "{v}");
}

// ---- 3. Time in problem parameters -----------------------------------------------------

#[test]
fn problem_numbers_are_bounded() {
    let with = |params: &str| SCALAR.replace("k = \"1/2\"", &format!("k = \"1/2\"\n{params}"));
    let squares: String = (1..10).map(|k| format!("z{k} = \"z{}*z{}\"\n", k - 1, k - 1)).collect();
    let powers: String = (0..1500).map(|k| format!("p{k} = \"z^4\"\n")).collect();
    let cases: Vec<(String, String)> = vec![
        (format!("z0 = \"1e1000\"\n{squares}"), "problem.toml:10:6: a number of 26577 bits arises, beyond the limit of 16384 bits".into()),
        (format!("z = \"{}\"", "7".repeat(1_000_000)), "problem.toml:7:6: number longer than 2000 characters (the limit)".into()),
        ("z = \"1e1000^5\"".into(), "problem.toml:7:5: a number of more than 16384 bits would arise (the limit)".into()),
        (
            "z = \"1e1000^4\"\nw = \"z*1e1000\"".into(),
            "problem.toml:8:5: a number of 16611 bits arises, beyond the limit of 16384 bits".into(),
        ),
        (
            "z = \"1/7^1000 + 1/11^1000 + 1/13^1000 + 1/17^1000 + 1/19^1000\"".into(),
            "problem.toml:7:5: a number of 17128 bits arises, beyond the limit of 16384 bits".into(),
        ),
        (
            "z = \"1e999/3^1000/7^1000/11^1000/13^1000/17^1000\"".into(),
            "problem.toml:7:5: a number of 18959 bits arises, beyond the limit of 16384 bits".into(),
        ),
        (
            format!("z = \"1e1000\"\n{powers}"),
            "problem.toml:1140:9: the exact arithmetic needs more than 134217728 units of work, beyond the limit".into(),
        ),
    ];
    for (params, want) in cases {
        let p = with(&params);
        match check(&p, &scalar_cert("exact", false)) {
            Outcome::Malformed(m) => assert_eq!(m, want),
            o => panic!("{want}: got {o:?}"),
        }
    }
    // A domain bound and a set point are exact values too.
    let p = SCALAR.replace("x = [\"-1\", \"1\"]", "x = [\"-1\", \"1e1000^4*1e1000\"]");
    assert!(verdict(&p, &scalar_cert("exact", false)).ends_with("bits arises, beyond the limit of 16384 bits"));
}

// ---- 4. An undefined value never proves anything -----------------------------------------

#[test]
fn undefined_values_prove_nothing() {
    let base = committed("mg3", "problem.toml");
    let lin = committed_cert("mg3", "quadratic-linearized.cert.json");
    let exact = committed_cert("mg3", "quadratic.cert.json");
    assert_eq!(verdict_rehashed(&base, lin.clone()), "VALID");
    let dyn1 = "-D1*d1 - p1";
    for (from, to, cert, want) in [
        (dyn1, "-D1*d1*sqrt(d1 - pi - 10)^0 - p1", &lin, "MALFORMED: problem.toml:38:6: node mg1: the dynamics of state d1 at the origin: square root of a number not established to be >= 0"),
        (dyn1, "-D1*d1 + 0*sqrt(-pi) - p1", &lin, "MALFORMED: problem.toml:38:6: node mg1: the dynamics of state d1 at the origin: square root of a number not established to be >= 0"),
        (dyn1, "-D1*d1*(1/(d1 - 1))^0 - p1", &lin, "INVALID: node mg1 c2[0] leaf 0: "),
        (dyn1, "-D1*d1 + 0*(1/(d1 - 1)) - p1", &lin, "INVALID: node mg1 c2[0] leaf 0: "),
        (dyn1, "-D1*d1 + d1*(1/(d1 - 1) - 1/(d1 - 1)) - p1", &lin, "INVALID: node mg1 c2[0] leaf 0: "),
        (dyn1, "-D1*d1*((1/(d1 - 1))/(1/(d1 - 1))) - p1", &lin, "INVALID: node mg1 c2[0] leaf 0: "),
        (dyn1, "-D1*d1*(1/(d1 - 1))^0 - p1", &exact, "INVALID: node mg1 c2["),
        ("b12*sin(a - b))\"\nargs = [{ name = \"a\", output = \"mg1.y1\", at = \"ds1\" }, { name = \"b\", output = \"mg2.y2\"",
         "b12*sin(a - b))*(1/(a - 1))^0\"\nargs = [{ name = \"a\", output = \"mg1.y1\", at = \"ds1\" }, { name = \"b\", output = \"mg2.y2\"", &exact, "INVALID: node mg1 c2["),
    ] {
        let p = base.replacen(from, to, 1);
        assert_ne!(p, base, "{to}");
        let v = verdict_rehashed(&p, cert.clone());
        assert!(v.starts_with(want), "{to}: {v}");
        assert!(!v.starts_with("INVALID") || v.ends_with("G is undefined on the leaf (no enclosure)"), "{to}: {v}");
    }
}

// ---- 5. The claim names K_i and M ------------------------------------------------------

/// `cert` with the LMI pivots the checker recomputes (read from its messages).
fn fix_pivots(problem: &str, mut cert: Value) -> Value {
    for _ in 0..20 {
        let Outcome::Invalid(m) = check(problem, &cert) else { return cert };
        let (Some(k), Some(v)) = (m.strip_prefix("lmi pivots[").and_then(|r| r.split(']').next()), m.split("recomputed ").nth(1)) else {
            panic!("{m}")
        };
        cert["lmi"]["pivots"][k.parse::<usize>().unwrap()] = json!(v);
    }
    panic!("pivots do not converge")
}

#[test]
fn claim_names_gains_and_coupling() {
    // Two scalar nodes: n1 coupled as in SCALAR, n2 uncoupled with its own input; n1 with a
    // secondary input closed by a gain.
    let (head, coupling) = SCALAR.split_once("[[coupling]]").unwrap();
    let solo = head.replace("inputs = [\"u\"]\nsecondary = []", "inputs = [\"u\"]\nsecondary = [\"v\"]").replace("x = \"-x + u\"", "x = \"-x + u + v\"")
        + "[[node]]\nname = \"n2\"\nstates = [\"x2\"]\ninputs = [\"u2\"]\noutputs = [\"y2\"]\n[node.dynamics]\nx2 = \"-x2 + u2\"\n[node.output]\ny2 = \"x2\"\n[node.domain]\nx2 = [\"-1\", \"1\"]\n";
    let two = format!("{solo}\n[[coupling]]{coupling}");
    let mut c = scalar_cert("linearized", false);
    let mut n2 = c["nodes"][0].clone();
    n2["name"] = json!("n2");
    n2["c2"][0]["terms"] = json!([]);
    c["nodes"][0]["gain"] = json!([["0"]]);
    c["nodes"].as_array_mut().unwrap().push(n2);
    c["problem"]["name"] = json!("scalar");
    c["problem"]["sha256"] = json!(sha256_hex(two.as_bytes()));
    c["linearized"]["M"] = json!([["-1/2", "0"], ["0", "0"]]);
    c["lmi"] = json!({"order": [0, 1], "pivots": ["0", "0"]});
    let claim = |c: &Value| match check(&two, c) {
        Outcome::Valid { claim } => claim,
        o => panic!("{o:?}"),
    };
    let c = fix_pivots(&two, c);
    let s = claim(&c);
    assert!(s.contains("  with every secondary input v_i = K_i y_i = 0 (all gains in the certificate are zero),\n"), "{s}");
    assert!(s.contains("    n1.u = -1/2 * n1.y\n    n2.u2 = 0\n  rows of M for inputs n2.u2 are 0: those inputs are uncoupled in the certified model\n"), "{s}");
    // A non-zero gain K_n1 = [-1/4]: x' = -5/4 x + u, the same G still proves with T.
    let mut k = c.clone();
    k["nodes"][0]["gain"] = json!([["-1/4"]]);
    let s = claim(&fix_pivots(&two, k));
    assert!(s.contains("    K_n1 = [[-1/4]] (rows v; columns y)\n    K_n2: none (no secondary inputs)\n"), "{s}");
    // M = 0 in linearized mode: no coupling at all (the problem's coupling term removed).
    let mut z = c.clone();
    z["nodes"][0]["c2"][0]["terms"] = json!([]);
    z["problem"]["sha256"] = json!(sha256_hex(solo.as_bytes()));
    z["linearized"]["M"] = json!([["0", "0"], ["0", "0"]]);
    let s = match check(&solo, &fix_pivots(&solo, z)) {
        Outcome::Valid { claim } => claim,
        o => panic!("{o:?}"),
    };
    assert!(s.contains("  M is 0: the certified model has no coupling at all\n") && !s.contains("rows of M"), "{s}");
}

// ---- 6. input_box, orders, and the other limits ----------------------------------------

#[test]
fn spec_rules_and_limits() {
    let lin = || scalar_cert("linearized", false);
    let mut cases: Vec<(String, Value, &str)> = Vec::new();
    for (b, want) in [
        (json!([["1/2", "1"]]), "INVALID: node n1 input_box[0]: [1/2, 1] must satisfy lo <= 0 <= hi and lo < hi"),
        (json!([["-1", "-1/2"]]), "INVALID: node n1 input_box[0]: [-1, -1/2] must satisfy lo <= 0 <= hi and lo < hi"),
        (json!([["0", "0"]]), "INVALID: node n1 input_box[0]: [0, 0] must satisfy lo <= 0 <= hi and lo < hi"),
    ] {
        let mut c = lin();
        c["nodes"][0]["input_box"] = b;
        cases.push((SCALAR.into(), c, want));
    }
    // U_i is input_box as is: the scale applies to D_i only.
    let mut c = lin();
    c["scale"] = json!("1/2");
    c["nodes"][0]["c2"][0]["box"] = json!([["-1/2", "1/2"], ["-1/2", "1/2"]]);
    cases.push((
        SCALAR.into(),
        c,
        "INVALID: node n1 c2[0] box: variable 0 is [-1/2, 1/2], expected [-1, 1] (the query box must be covered exactly)",
    ));
    // (C3): lower face first.
    let mut c = lin();
    c["nodes"][0]["c3"] = json!([{"box": [["1", "1"]], "tree": ["N"]}, {"box": [["-1", "-1"]], "tree": ["N"]}]);
    cases.push((
        SCALAR.into(),
        c,
        "INVALID: node n1 c3[0] box: variable 0 is [1, 1], expected [-1, -1] (the query box must be covered exactly)",
    ));
    // Dimensions: a query of 65 variables; a network of one state more than the limit; a neural
    // storage of 257 rows.
    let (p, c) = chain(65, 0);
    cases.push((p, c, "INVALID: node n1 c2[0] box: the query has 65 variables, beyond the limit of 64"));
    let mut pbig = String::from("format = \"netlyap-problem/1\"\nname = \"wide\"\n");
    let wide = netlyap_check::check::MAX_NET_DIM + 1;
    for i in 0..wide {
        pbig += &format!("[[node]]\nname = \"n{i}\"\nstates = [\"x{i}\"]\noutputs = [\"y{i}\"]\n[node.dynamics]\nx{i} = \"-x{i}\"\n[node.output]\ny{i} = \"x{i}\"\n[node.domain]\nx{i} = [-1, 1]\n");
    }
    let mut c = scalar_cert("exact", false);
    let node = c["nodes"][0].clone();
    c["nodes"] = (0..wide)
        .map(|i| {
            let mut n = node.clone();
            n["name"] = json!(format!("n{i}"));
            n
        })
        .collect();
    c["problem"] = json!({"name": "wide", "sha256": sha256_hex(pbig.as_bytes())});
    let want = format!("INVALID: nodes: the network has {wide} states, beyond the limit of {}", wide - 1);
    cases.push((pbig, c, &want));
    let mut c = scalar_cert("exact", true);
    c["nodes"][0]["storage"]["W1"] = json!(vec![["1"]; 257]);
    c["nodes"][0]["storage"]["W2"] = json!([vec!["1"; 257]]);
    cases.push((SCALAR.into(), c, "INVALID: node n1 storage: W1 and W2 have 257 and 1 rows, beyond the limit of 256"));
    for (p, c, want) in cases {
        assert_eq!(verdict(&p, &c), want);
    }
}
