//! A synthetic large certificate: a node with 8 states and a 16-neuron neural storage;
//! one (C3) face proved by a uniform tree of 2^16 natural leaves and another by 2^14
//! centered leaves. Run with `--ignored --nocapture` in release mode to measure.
use netlyap_check::{check_bytes, sha256_hex, Outcome};
use serde_json::json;
use std::time::Instant;

fn uniform(depth: usize, dims: &[usize], lo: f64, hi: f64, leaf: &str) -> Vec<String> {
    // Preorder of a complete tree splitting dims round-robin at midpoints. Leaf "CT":
    // centered, or taylor2 on leaves containing the origin.
    fn rec(out: &mut Vec<String>, d: usize, depth: usize, dims: &[usize], b: &mut Vec<(f64, f64)>, leaf: &str) {
        if d == depth {
            let origin = b.iter().all(|&(l, h)| l <= 0.0 && h >= 0.0);
            let outer = b.iter().all(|&(l, h)| (l + h).abs() >= 1.5);
            out.push(match leaf {
                "CT" if origin => "T".to_string(),
                "CT" if outer => "C".to_string(),
                "CT" => "N".to_string(),
                l => l.to_string(),
            });
            return;
        }
        let j = dims[d % dims.len()];
        let (l, h) = b[j];
        let m = (l + h) / 2.0;
        out.push(format!("S {j} {m}"));
        b[j] = (l, m);
        rec(out, d + 1, depth, dims, b, leaf);
        b[j] = (m, h);
        rec(out, d + 1, depth, dims, b, leaf);
        b[j] = (l, h);
    }
    let mut out = Vec::new();
    let mut b = vec![(lo, hi); 8];
    rec(&mut out, 0, depth, dims, &mut b, leaf);
    out
}

#[test]
#[ignore]
fn large_tree_replay_speed() {
    let d = 8;
    let states: Vec<String> = (0..d).map(|j| format!("x{j}")).collect();
    let mut p = String::from("format = \"netlyap-problem/1\"\nname = \"big\"\n[[node]]\nname = \"n\"\n");
    p += &format!("states = {:?}\noutputs = {:?}\n[node.dynamics]\n", states, states.iter().map(|s| format!("y{s}")).collect::<Vec<_>>());
    for s in &states {
        p += &format!("{s} = \"0\"\n");
    }
    p += "[node.output]\n";
    for s in &states {
        p += &format!("y{s} = \"{s}\"\n");
    }
    p += "[node.domain]\n";
    for s in &states {
        p += &format!("{s} = [\"-1\", \"1\"]\n");
    }
    let h = 16;
    let w1: Vec<Vec<String>> = (0..h).map(|i| (0..d).map(|j| format!("{}", ((i * 7 + j * 3) % 5) as f64 / 8.0 - 0.25)).collect()).collect();
    let w2: Vec<Vec<String>> = (0..4).map(|i| (0..h).map(|j| format!("{}", ((i + j) % 3) as f64 / 4.0)).collect()).collect();
    let pm: Vec<Vec<String>> = (0..d).map(|i| (0..d).map(|j| if i == j { "1".into() } else { "0".into() }).collect()).collect();
    let face = |j: usize, v: &str| -> Vec<[String; 2]> {
        (0..d).map(|k| if k == j { [v.into(), v.into()] } else { ["-1".into(), "1".into()] }).collect()
    };
    let mut c3 = Vec::new();
    let c2tree = uniform(14, &(0..d).collect::<Vec<_>>(), -1.0, 1.0, "CT");
    let mut leaves = c2tree.iter().filter(|t| !t.starts_with('S')).count();
    let count = |m: &str| c2tree.iter().filter(|t| *t == m).count();
    eprintln!("c2: {} N, {} C, {} T leaves", count("N"), count("C"), count("T"));
    for k in 0..2 * d {
        let (j, v) = (k / 2, if k % 2 == 0 { "-1" } else { "1" });
        let others: Vec<usize> = (0..d).filter(|&x| x != j).collect();
        let tree = match k {
            0 => uniform(16, &others, -1.0, 1.0, "N"),
            1 => uniform(12, &others, -1.0, 1.0, "N"),
            _ => vec!["N".to_string()],
        };
        leaves += tree.iter().filter(|t| !t.starts_with('S')).count();
        c3.push(json!({"box": face(j, v), "tree": tree}));
    }
    let supply = pm.clone();
    let xbox: Vec<[&str; 2]> = vec![["-1", "1"]; d];
    let cert = json!({"format_version": 1, "problem": {"name": "big", "sha256": sha256_hex(p.as_bytes())},
        "mode": "exact", "scale": "1", "level": "1/2", "epsilon": "1/2",
        "nodes": [{"name": "n", "storage": {"type": "neural", "W1": w1, "W2": w2, "P": pm}, "alpha": "1/2", "gain": [],
                   "supply": supply, "c2": [{"terms": [], "drift": "1", "Q": pm, "box": xbox, "tree": c2tree}], "c3": c3, "c4": []}],
        "lmi": {"order": (0..d).collect::<Vec<_>>(), "pivots": vec!["1"; d]}});
    let bytes = cert.to_string();
    let t = Instant::now();
    let out = check_bytes("big.toml", p.as_bytes(), "big.json", bytes.as_bytes());
    let dt = t.elapsed();
    eprintln!("{leaves} leaves, {} MB certificate: {:?} -> {:?}", bytes.len() / 1_000_000, dt, out.exit_code());
    // G = |x|² proves (C2) with one leaf; the LMI (checked last, after every tree) fails
    // because R = I: reaching it shows every tree was replayed.
    match out {
        Outcome::Invalid(m) => assert!(m.starts_with("lmi: pivot 0"), "{m}"),
        o => panic!("{o:?}"),
    }
}

/// Cost of one leaf by method, for the 8-state, 16-neuron storage of the test above:
/// (C3) G = V − c and (C2) G = |u|² + xᵀx − ∇V(x)·f(x, u) with f = −x + u (z of dim 8+8).
#[test]
#[ignore]
fn leaf_costs() {
    use netlyap_check::cert::{Method, Storage};
    use netlyap_check::ival::Iv;
    use netlyap_check::num::parse_q;
    use netlyap_check::query::{Drift, Inputs, QuadForm, Query, StorageIv};
    use netlyap_check::tree::{prove_leaf, Rules};
    let d = 8;
    let mut p = String::from("format = \"netlyap-problem/1\"\nname = \"big\"\n[[node]]\nname = \"n\"\n");
    let st: Vec<String> = (0..d).map(|j| format!("x{j}")).collect();
    let ins: Vec<String> = (0..d).map(|j| format!("u{j}")).collect();
    p += &format!(
        "states = {st:?}\ninputs = {ins:?}\noutputs = {:?}\n[node.dynamics]\n",
        st.iter().map(|s| format!("y{s}")).collect::<Vec<_>>()
    );
    for j in 0..d {
        p += &format!("x{j} = \"-x{j} + u{j}\"\n");
    }
    p += "[node.output]\n";
    for s in &st {
        p += &format!("y{s} = \"{s}\"\n");
    }
    p += "[node.domain]\n";
    for s in &st {
        p += &format!("{s} = [\"-1\", \"1\"]\n");
    }
    let prob = netlyap_check::problem::parse_problem(&p).unwrap();
    let qm = |r: usize, c: usize, f: &dyn Fn(usize, usize) -> f64| -> Vec<Vec<_>> {
        (0..r).map(|i| (0..c).map(|j| parse_q(&format!("{}", f(i, j))).unwrap()).collect()).collect()
    };
    let storage = Storage::Neural {
        w1: qm(16, d, &|i, j| ((i * 7 + j * 3) % 5) as f64 / 8.0 - 0.25),
        w2: qm(4, 16, &|i, j| ((i + j) % 3) as f64 / 4.0),
        p: qm(d, d, &|i, j| if i == j { 1.0 } else { 0.0 }),
    };
    let siv = StorageIv::new(&storage);
    let level = Query::Level { st: &siv, c: Iv::point(0.5) };
    let dis = Query::Dissip {
        node: 0,
        st: &siv,
        gain: vec![],
        quad: QuadForm::new(&qm(2 * d, 2 * d, &|i, j| if i == j { 1.0 } else { 0.0 })),
        inputs: Inputs::Free,
        drift: Drift::Full,
    };
    let q8: Vec<(netlyap_check::num::Q, netlyap_check::num::Q)> =
        (0..d).map(|_| (parse_q("1/2").unwrap(), parse_q("3/4").unwrap())).collect();
    let f8: Vec<Iv> = (0..d).map(|_| Iv::new(0.5, 0.75)).collect();
    let q16: Vec<_> = q8.iter().chain(&q8).cloned().collect();
    let f16: Vec<Iv> = f8.iter().chain(&f8).copied().collect();
    let o16: Vec<_> = (0..2 * d).map(|_| (parse_q("-1/4").unwrap(), parse_q("1/4").unwrap())).collect();
    let g16: Vec<Iv> = (0..2 * d).map(|_| Iv::new(-0.25, 0.25)).collect();
    let n = 2000;
    for (name, q, qb, fb, ms) in [
        ("C3 dim 8", &level, &q8, &f8, &[Method::Natural, Method::Centered][..]),
        ("C2 dim 16", &dis, &q16, &f16, &[Method::Natural, Method::Centered]),
        ("C2 dim 16 at the origin", &dis, &o16, &g16, &[Method::Taylor2]),
    ] {
        for &m in ms {
            let t = std::time::Instant::now();
            let qb: Vec<_> = qb.iter().map(|(l, h)| (l, h)).collect();
            for _ in 0..n {
                let _ = prove_leaf(q, &prob, 0, m, &qb, fb, Rules { strict: false, taylor: true, basis: None, outside: None });
            }
            eprintln!("{name} {m:?}: {:.1} us/leaf", t.elapsed().as_secs_f64() * 1e6 / n as f64);
        }
    }
}
