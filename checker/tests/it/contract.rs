//! The resource contract (certificates/README.md, "Limits and resource contract") as
//! properties over growing inputs — long numbers, deep split chains, random trees, parameter
//! chains, big LMI denominators: each is answered with the verdict class an independent
//! oracle here predicts, every limit by the one line naming it, and a replay holds exactly
//! one frame per open split. Sizes are kept small enough for a debug build (a few seconds);
//! `hostile.rs` has the full-size inputs.
use super::fixtures::*;
use super::hostile::chain;
use netlyap_check::cert::{interp_token, Method, Token};
use netlyap_check::ival::Iv;
use netlyap_check::num::{f64_to_q, parse_q};
use netlyap_check::tree::replay;
use netlyap_check::{sha256_hex, Outcome};
use num_bigint::BigInt;
use num_integer::Integer;
use num_traits::{One, Pow};
use proptest::prelude::*;
use serde_json::json;

fn class(o: &Outcome) -> &'static str {
    match o {
        Outcome::Valid { .. } => "VALID",
        Outcome::Invalid(_) => "INVALID",
        Outcome::Malformed(_) => "MALFORMED",
    }
}
fn msg(o: &Outcome) -> String {
    match o {
        Outcome::Valid { .. } => String::new(),
        Outcome::Invalid(m) | Outcome::Malformed(m) => m.clone(),
    }
}

/// A random tree in preorder over `b`: splits of random variables at random interior
/// rationals; also the leaves' boxes (a naive replay that copies the box per split).
fn random_tree(
    b: &mut Vec<(Q, Q)>,
    depth: usize,
    choices: &mut impl Iterator<Item = u32>,
    out: &mut Vec<String>,
    leaves: &mut Vec<Vec<(Q, Q)>>,
) -> usize {
    let c = choices.next().unwrap_or(0);
    if depth == 0 || c.is_multiple_of(3) {
        out.push(["N", "C", "T", "H"][(c / 3 % 4) as usize].into());
        leaves.push(b.clone());
        return 0;
    }
    let j = (c / 3) as usize % b.len();
    let t = Q::new(BigInt::from(1 + c % 97), BigInt::from(98));
    let (lo, hi) = b[j].clone();
    let p = &lo + (&hi - &lo) * t;
    out.push(format!("S {j} {p}"));
    b[j] = (lo.clone(), p.clone());
    let l = random_tree(b, depth - 1, choices, out, leaves);
    b[j] = (p, hi.clone());
    let r = random_tree(b, depth - 1, choices, out, leaves);
    b[j] = (lo, hi);
    1 + l.max(r)
}

fn tokens(tree: &[String]) -> Vec<Token> {
    tree.iter().map(|t| interp_token(t).unwrap()).collect()
}

/// m uncoupled nodes ẋ_i = −x_i in exact mode, supply R_i = −1 + 1/q_i (q_i of `digits[i]`
/// digits): every tree proves, and the LMI A = diag(1/2 − 1/q_i) has long denominators.
fn uncoupled(qs: &[BigInt]) -> (String, serde_json::Value) {
    let mut p = String::from("format = \"netlyap-problem/1\"\nname = \"many\"\n");
    let mut nodes = Vec::new();
    for (i, qi) in qs.iter().enumerate() {
        p += &format!("[[node]]\nname = \"n{i}\"\nstates = [\"x{i}\"]\noutputs = [\"y{i}\"]\n[node.dynamics]\nx{i} = \"-x{i}\"\n[node.output]\ny{i} = \"x{i}\"\n[node.domain]\nx{i} = [-1, 1]\n");
        let r = (Q::new(BigInt::one(), qi.clone()) - Q::one()).to_string();
        nodes.push(json!({"name": format!("n{i}"), "storage": quadratic("1"), "alpha": "1/2", "gain": [], "supply": [[r]],
            "c2": [{"terms": [], "drift": "1", "Q": [[r]], "box": [["-1", "1"]], "tree": ["T"]}],
            "c3": [{"box": [["-1", "-1"]], "tree": ["N"]}, {"box": [["1", "1"]], "tree": ["N"]}], "c4": []}));
    }
    let c = json!({"format_version": 1, "problem": {"name": "many", "sha256": sha256_hex(p.as_bytes())}, "mode": "exact",
        "scale": "1", "level": "1/2", "epsilon": "1/2", "nodes": nodes,
        "lmi": {"order": (0..qs.len()).collect::<Vec<_>>(), "pivots": vec!["1/2"; qs.len()]}});
    (p, c)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    /// The replay's leaves are the naive replay's (exactly, with enclosing f64 boxes), the
    /// frames held at once are the tree's depth, and a truncated or extended array is refused.
    #[test]
    fn replay_is_the_naive_replay(dims in 1usize..5, depth in 0usize..9, choices in prop::collection::vec(any::<u32>(), 1..600), cut in 1usize..4) {
        let mut root: Vec<(Q, Q)> = (0..dims).map(|j| (q(&format!("-{}/3", j + 1)), q(&format!("{}/7", 2 * j + 1)))).collect();
        let (mut tree, mut want) = (Vec::new(), Vec::new());
        let d = random_tree(&mut root, depth, &mut choices.into_iter(), &mut tree, &mut want);
        let mut got = Vec::new();
        let peak = replay(&root, &tokens(&tree), &mut |i, m, qb, fb| {
            let enclosed = qb.iter().zip(fb).all(|((l, h), f)| {
                f64_to_q(f.lo).is_some_and(|x| &x <= *l) && f64_to_q(f.hi).is_some_and(|x| &x >= *h)
            });
            assert!(enclosed && matches!(m, Method::Natural | Method::Centered | Method::Taylor2 | Method::HullTaylor2), "leaf {i}");
            got.push(qb.iter().map(|(l, h)| ((*l).clone(), (*h).clone())).collect::<Vec<_>>());
            Ok(())
        });
        prop_assert_eq!(peak, Ok(d));
        prop_assert_eq!(got, want);
        let short = &tree[..tree.len().saturating_sub(cut)];
        let err = replay(&root, &tokens(short), &mut |_, _, _, _| Ok(())).unwrap_err();
        prop_assert!(err.starts_with("tree: incomplete") || (short.is_empty() && err.contains("missing")), "{}", err);
        let mut long = tree.clone();
        long.push("N".into());
        prop_assert_eq!(replay(&root, &tokens(&long), &mut |_, _, _, _| Ok(())).unwrap_err(), format!("tree[{}]: entry after the end of the complete tree", tree.len()));
    }

    /// Deep chains under 1000-digit bounds: VALID, one frame per split.
    #[test]
    fn deep_chains(n in 1usize..1500) {
        let (p, c) = chain(1, n);
        let o = check(&p, &c);
        prop_assert_eq!(class(&o), "VALID", "{}", msg(&o));
        let tree: Vec<String> = serde_json::from_value(c["nodes"][0]["c2"][0]["tree"].clone()).unwrap();
        let root: Vec<(Q, Q)> = vec![(q(c["nodes"][0]["c2"][0]["box"][0][0].as_str().unwrap()), q(c["nodes"][0]["c2"][0]["box"][0][1].as_str().unwrap()))];
        let mut leaves = 0;
        prop_assert_eq!(replay(&root, &tokens(&tree), &mut |_, _, _, _| { leaves += 1; Ok(()) }), Ok(n));
        prop_assert_eq!(leaves, n + 1);
    }

    /// A long number anywhere: malformed iff longer than 2000 characters, else the verdict of
    /// its value (a level 1/(10^k − 1) proves; a pivot of k digits does not; a split point
    /// 0.33…3 proves).
    #[test]
    fn long_numbers(k in 1usize..2600, place in 0usize..4) {
        let mut c = scalar_cert("exact", false);
        let mut p = SCALAR.to_string();
        let (text, ok) = match place {
            0 => (format!("1/{}", "9".repeat(k)), "VALID"),
            1 => (format!("1{}", "0".repeat(k - 1)), "INVALID"),
            2 => (format!("0.{}", "3".repeat(k)), "VALID"),
            _ => ("7".repeat(k), "VALID"),
        };
        match place {
            0 => c["level"] = json!(text),
            1 => c["lmi"]["pivots"][0] = json!(text),
            2 => c["nodes"][0]["c2"][0]["tree"] = json!([format!("S 0 {text}"), "T", "H"]),
            _ => {
                p = p.replace("k = \"1/2\"", &format!("k = \"1/2\"\nz = \"{text}\""));
                c["problem"]["sha256"] = json!(sha256_hex(p.as_bytes()));
            }
        }
        let o = check(&p, &c);
        let want = if text.len() > 2000 { "MALFORMED" } else { ok };
        prop_assert_eq!(class(&o), want, "{}", msg(&o));
        if want == "MALFORMED" {
            prop_assert!(msg(&o).contains("number longer than 2000 characters"), "{}", msg(&o));
        }
    }

    /// Random parameter DAGs (products, sums, quotients, powers of earlier ones and of
    /// literals up to 60 digits): malformed, naming the 16384-bit limit, iff the oracle's
    /// exact values (or a power's bound bits(q)·n) exceed it.
    #[test]
    fn parameter_chains(ops in prop::collection::vec((0u8..4, any::<u16>(), any::<u16>(), 1u32..60), 1..12)) {
        let mut vals: Vec<Q> = Vec::new();
        let mut src = String::new();
        let mut over = false;
        for (i, &(op, a, b, dig)) in ops.iter().enumerate() {
            let lit = format!("{}3", "7".repeat(dig as usize));
            let pick = |x: u16| if vals.is_empty() || x.is_multiple_of(4) { (lit.clone(), parse_q(&lit).unwrap()) } else { let k = x as usize % vals.len(); (format!("z{k}"), vals[k].clone()) };
            let ((ea, va), (eb, vb)) = (pick(a), pick(b));
            let bits = |v: &Q| v.numer().bits() + v.denom().bits();
            let (e, v) = match op {
                0 => (format!("{ea}*{eb}"), &va * &vb),
                1 => (format!("{ea} + {eb}"), &va + &vb),
                2 => (format!("{ea}/{eb}"), &va / &vb),
                _ => {
                    let n = 1 + u32::from(b % 9);
                    over |= bits(&va) * u64::from(n) > 16384;
                    (format!("({ea})^{n}"), Pow::pow(&va, n))
                }
            };
            over |= bits(&v) > 16384;
            src += &format!("z{i} = \"{e}\"\n");
            vals.push(v);
            if over {
                break;
            }
        }
        let p = SCALAR.replace("k = \"1/2\"", &format!("k = \"1/2\"\n{src}"));
        let mut c = scalar_cert("exact", false);
        c["problem"]["sha256"] = json!(sha256_hex(p.as_bytes()));
        let o = check(&p, &c);
        prop_assert_eq!(class(&o), if over { "MALFORMED" } else { "VALID" }, "{}", msg(&o));
        if over {
            prop_assert!(msg(&o).contains("16384 bits"), "{}", msg(&o));
        }
    }

    /// Up to 12 nodes whose supplies carry 1/q_i (q_i up to 1000 digits): the LMI's common
    /// denominator is Π q_i; INVALID naming the common-denominator or Hadamard limit when it
    /// is beyond 32768 bits (the oracle: the lcm computed here), else the recomputed pivot 0.
    #[test]
    fn big_lmi_denominators(ds in prop::collection::vec(1usize..1000, 1..12), seed in any::<u64>()) {
        let mut s = seed | 1;
        let qs: Vec<BigInt> = ds.iter().map(|&d| {
            // The leading digit is at least 3: pivot 0 is ½ − 1/q_0, which q = 1 or 2 makes
            // ≤ 0, a different verdict from the one this property is about.
            let digits: String = (0..d).map(|i| { s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407); if i == 0 { char::from(b'3' + ((s >> 33) % 7) as u8) } else { char::from(b'1' + ((s >> 33) % 9) as u8) } }).collect();
            digits.parse().unwrap()
        }).collect();
        let (p, c) = uncoupled(&qs);
        let o = check(&p, &c);
        let m = msg(&o);
        let l = qs.iter().fold(BigInt::from(2), |l, q| l.lcm(q));
        prop_assert_eq!(class(&o), "INVALID", "{}", m);
        if l.bits() > 32768 + 1 {
            prop_assert!(m.contains("beyond the limit of 32768 bits"), "{}", m);
        } else {
            prop_assert!(m.starts_with("lmi pivots[0]: recorded 1/2, recomputed ") || m.contains("beyond the limit of 32768 bits"), "{}", m);
        }
    }
}

/// Intervals are f64: a sanity check that the replay's f64 box of the root is outward.
#[test]
fn root_box_outward() {
    let root = vec![(q("-1/3"), q("1/3"))];
    let mut ok = false;
    replay(&root, &tokens(&["N".to_string()]), &mut |_, _, _, fb: &[Iv]| {
        ok = f64_to_q(fb[0].lo).unwrap() < q("-1/3") && f64_to_q(fb[0].hi).unwrap() > q("1/3");
        Ok(())
    })
    .unwrap();
    assert!(ok);
}
