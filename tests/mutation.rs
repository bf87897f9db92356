//! Mutation testing of the checker (issue 5): every committed compositional certificate
//! (certificates/*/*.cert.json but the central ones, each against its directory's problem.toml) is mutated one
//! field at a time — every top-level, matrix, box and LMI number nudged in its last digit
//! both ways and sign-flipped, a deterministic sample of proof-tree entries (leaf removed,
//! duplicated, method changed, split point nudged and flipped, split variable changed),
//! structural edits (entries removed, swapped, duplicated, unknown fields, wrong types,
//! another mode, pivot order) — plus a few *semantic* mutations that move one condition
//! exactly across its boundary while keeping every other hint consistent (the pivots
//! recomputed in ℚ).
//!
//! Each mutation is classified **by its meaning, without asking the checker**, by the
//! independent exact reading of the format in `fuzz/fuzz_targets/oracle.rs`:
//!
//! - *must reject*: it breaks a rule the format decides exactly (a box that is no longer
//!   the query box, a recorded pivot that is no longer the recomputed one, a tree that no
//!   longer covers its box, R_i ≠ Σ E_pᵀ Q_p E_p, ...) — *inconsistent*; or an exact
//!   computation shows a condition false (C1, C3 on a point face, C4, C5, or the semantic
//!   C2/C6 refutations built below) — *refuted*.
//! - *must accept*: the claim and every interval proof are unchanged and every changed
//!   quantity is re-verified exactly and holds (the same rational spelled differently,
//!   `meta` edited, pieces reordered, the pivot order changed with the pivots recomputed,
//!   α moved while P − αI ≻ 0, ε moved with the pivots recomputed and positive).
//! - *may accept*: consistent, but whether the interval leaves still prove it is the
//!   checker's business (a weaker claim such as a smaller level c; a *stronger* claim that
//!   is still true, such as c raised by 10⁻¹³ while min V on the faces exceeds c by ~10;
//!   a changed hint such as P, a gain, a split point or a leaf method).
//!
//! Note on "strengthening must be rejected": a nudge that strengthens the claim (c up, α
//! up, ε up with pivots recomputed, s up with the boxes rescaled) is *not* a defect when
//! the certificate still proves the stronger claim — the checker verifies proofs, not
//! that the producer's numbers were maximal. Such mutations are must-reject only when an
//! exact computation refutes them; the semantic mutations below place them exactly there.
//!
//! The test asserts: no must-reject mutation is accepted, every must-accept mutation is
//! accepted, and the checker never panics. It prints a summary per field kind; the
//! measured numbers are recorded in docs/mutation.md.

use crate::oracle;

use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use num_traits::{One, Signed, Zero};
use oracle::{
    fmt_q, get, get_mut, join, judge, k, nudge, parse_num, recompute_pivots, set_pivots, show,
    JPath, Prob, Reject, Seg, Q,
};
use serde_json::{json, Value};

use crate::common::repo;

/// Tree entries sampled per certificate: every k-th entry of all its trees together (in
/// document order), k = ceil(total / budget), budget TREE_SAMPLES (TREE_SAMPLES_LARGE for a
/// large certificate); small certificates also get the first entry of every tree.
const TREE_SAMPLES: usize = 60;
const TREE_SAMPLES_LARGE: usize = 10;
/// A certificate with more tree entries than this is *large* (a full replay in the test
/// profile takes 0.1–0.25 s): its box bounds are sampled every BOX_STRIDE-th.
const LARGE: usize = 2000;
const BOX_STRIDE: usize = 6;
/// Most number sites of one field kind mutated per certificate (beyond: a stride).
const MAX_SITES_PER_FIELD: usize = 120;
/// A certificate of more nodes than this (the 20-microgrid feeder) has its numbers sampled
/// like a large one.
const LARGE_NODES: usize = 8;
/// Neural storage weights (W1, W2) are mutated every WEIGHT_STRIDE-th.
const WEIGHT_STRIDE: usize = 8;

/// The a-priori meaning of a mutation (before any checking).
#[derive(Clone, Debug, PartialEq)]
enum Meaning {
    /// The printed claim or a certified condition gets stronger.
    Stronger,
    /// It gets weaker.
    Weaker,
    /// A recorded hint changes; the claim is not simply ordered.
    Hint,
    /// The same certificate in another spelling (same rationals, meta, order of pieces).
    Equivalent,
    /// Built to be false by an exact computation (the reason).
    Refuted(String),
}

/// One edit of the certificate's JSON.
#[derive(Clone, Debug)]
enum Edit {
    Set(JPath, Value),
    Remove(JPath),
    Insert(JPath, Value),
}

#[derive(Clone, Debug)]
struct Mutation {
    field: String,
    desc: String,
    meaning: Meaning,
    /// Every quantity the mutation changes is checked exactly (no interval proof is
    /// affected): if the oracle passes it, the checker must accept it.
    exact_only: bool,
    edits: Vec<Edit>,
}

fn apply(c: &mut Value, edits: &[Edit]) -> bool {
    for e in edits {
        let ok = match e {
            Edit::Set(p, v) => get_mut(c, p).map(|x| *x = v.clone()).is_some(),
            Edit::Remove(p) | Edit::Insert(p, _) => {
                let (last, parent) = p.split_last().expect("non-empty path");
                match (get_mut(c, parent), last) {
                    (Some(Value::Array(a)), Seg::I(i))
                        if matches!(e, Edit::Remove(_)) && *i < a.len() =>
                    {
                        a.remove(*i);
                        true
                    }
                    (Some(Value::Array(a)), Seg::I(i))
                        if matches!(e, Edit::Insert(..)) && *i <= a.len() =>
                    {
                        let Edit::Insert(_, v) = e else {
                            unreachable!()
                        };
                        a.insert(*i, v.clone());
                        true
                    }
                    (Some(Value::Object(o)), Seg::K(key)) if matches!(e, Edit::Remove(_)) => {
                        o.remove(key).is_some()
                    }
                    (Some(Value::Object(o)), Seg::K(key)) => {
                        let Edit::Insert(_, v) = e else {
                            unreachable!()
                        };
                        o.insert(key.clone(), v.clone());
                        true
                    }
                    _ => false,
                }
            }
        };
        if !ok {
            return false;
        }
    }
    true
}

fn s(v: &Value) -> &str {
    v.as_str().unwrap_or("")
}

fn q_of(v: &Value) -> Q {
    parse_num(s(v)).expect("a number")
}

fn qs(q: &Q) -> Value {
    Value::String(fmt_q(q))
}

fn i(n: usize) -> Seg {
    Seg::I(n)
}

/// The field kind of a number at `path` (None: not a number field we nudge).
fn field_kind(path: &[Seg]) -> Option<&'static str> {
    let keys: Vec<&str> = path
        .iter()
        .filter_map(|s| {
            if let Seg::K(k) = s {
                Some(k.as_str())
            } else {
                None
            }
        })
        .collect();
    if keys
        .iter()
        .any(|k| ["tree", "meta", "problem", "terms"].contains(k))
        && !keys.starts_with(&["bounded", "terms"])
    {
        return None;
    }
    Some(match *keys.last()? {
        "scale" => "scale",
        "level" => "level",
        "epsilon" => "epsilon",
        "P" => "storage.P",
        "W1" => "storage.W1",
        "W2" => "storage.W2",
        "alpha" => "alpha",
        "gain" => "gain",
        "supply" => "supply",
        "input_box" => "input_box",
        "drift" => "c2.drift",
        "Q" => "c2.Q",
        "box" => "box",
        // M's entries are `[column, value]` pairs in `linearized.M.rows` (format 3).
        "M" | "rows" => "linearized.M",
        "J" => "bounded.J",
        "gamma" => "bounded.gamma",
        "tau" => "bounded.tau",
        "pivots" => "lmi.pivots",
        _ => return None,
    })
}

fn number_sites(v: &Value, path: &mut JPath, out: &mut Vec<(JPath, &'static str)>) {
    match v {
        Value::String(x) if parse_num(x).is_some() => {
            if let Some(f) = field_kind(path) {
                out.push((path.clone(), f));
            }
        }
        Value::Array(a) => {
            for (n, x) in a.iter().enumerate() {
                path.push(i(n));
                number_sites(x, path, out);
                path.pop();
            }
        }
        Value::Object(o) => {
            for (key, x) in o {
                if key == "tree" || key == "meta" {
                    continue;
                }
                path.push(k(key));
                number_sites(x, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

fn tree_sites(c: &Value) -> Vec<JPath> {
    let mut out = Vec::new();
    for (n, nd) in c["nodes"].as_array().into_iter().flatten().enumerate() {
        for f in ["c2", "c3", "c4"] {
            for (e, _) in nd[f].as_array().into_iter().flatten().enumerate() {
                out.push(vec![k("nodes"), i(n), k(f), i(e), k("tree")]);
            }
        }
    }
    for (e, _) in c["bounded"]["terms"]
        .as_array()
        .into_iter()
        .flatten()
        .enumerate()
    {
        out.push(vec![k("bounded"), k("terms"), i(e), k("tree")]);
    }
    out
}

/// Direction meaning of moving a number at this field up (true) or down.
fn direction(field: &str, up: bool) -> Meaning {
    match (field, up) {
        ("level" | "alpha" | "epsilon" | "scale", true) | ("bounded.gamma", false) => {
            Meaning::Stronger
        }
        ("level" | "alpha" | "epsilon" | "scale", false) | ("bounded.gamma", true) => {
            Meaning::Weaker
        }
        _ => Meaning::Hint,
    }
}

fn m(field: &str, desc: String, meaning: Meaning, exact_only: bool, edits: Vec<Edit>) -> Mutation {
    Mutation {
        field: field.into(),
        desc,
        meaning,
        exact_only,
        edits,
    }
}

/// Single-number mutations: nudges both ways and a sign flip of every number site, and
/// equivalent respellings of a few. For a `large` certificate (sampling, documented in
/// docs/mutation.md): box bounds every BOX_STRIDE-th only, sign flips only of the
/// top-level numbers.
fn number_mutations(c: &Value, large: bool, out: &mut Vec<Mutation>) {
    let mut sites = Vec::new();
    number_sites(c, &mut Vec::new(), &mut sites);
    let mut nbox = 0;
    let mut nweight = 0;
    // Matrix fields with more than MAX_SITES_PER_FIELD entries (the 20-microgrid feeder's
    // M and supplies): every k-th entry, k = ⌈count/MAX_SITES_PER_FIELD⌉.
    let mut count: BTreeMap<&str, usize> = BTreeMap::new();
    for (_, f) in &sites {
        *count.entry(f).or_default() += 1;
    }
    let mut seen: BTreeMap<&str, usize> = BTreeMap::new();
    for (path, field) in &sites {
        let nth = seen.entry(field).or_default();
        *nth += 1;
        if *field != "box"
            && !field.starts_with("storage.W")
            && !(*nth - 1).is_multiple_of(count[field].div_ceil(MAX_SITES_PER_FIELD))
        {
            continue;
        }
        if *field == "box" {
            nbox += 1;
            if large && (nbox - 1) % BOX_STRIDE != 0 {
                continue;
            }
        }
        if field.starts_with("storage.W") {
            // Neural weights: every WEIGHT_STRIDE-th entry (each costs a full replay).
            nweight += 1;
            if (nweight - 1) % WEIGHT_STRIDE != 0 {
                continue;
            }
        }
        let v = s(get(c, path).unwrap()).to_string();
        let exact_only = *field == "alpha";
        for up in [true, false] {
            let Some(n) = nudge(&v, up) else { continue };
            let desc = format!("{} {v} -> {n}", show(path));
            out.push(m(
                field,
                desc,
                direction(field, up),
                exact_only,
                vec![Edit::Set(path.clone(), Value::String(n))],
            ));
        }
        if large && path.len() > 1 {
            continue;
        }
        let f = oracle::flip(&v);
        let val = q_of(&Value::String(v.clone()));
        let meaning = if val.is_zero() {
            Meaning::Equivalent
        } else {
            direction(field, val.is_negative())
        };
        let exact = exact_only || meaning == Meaning::Equivalent;
        out.push(m(
            field,
            format!("{} {v} -> {f} (sign)", show(path)),
            meaning,
            exact,
            vec![Edit::Set(path.clone(), Value::String(f))],
        ));
    }
    // Equivalent respellings (same rational): one site of each kind.
    let mut done = std::collections::BTreeSet::new();
    for (path, field) in &sites {
        if !done.insert(*field) {
            continue;
        }
        let v = s(get(c, path).unwrap()).to_string();
        let q = q_of(&Value::String(v.clone()));
        let alt = respell(&v);
        assert_eq!(parse_num(&alt), Some(q.clone()), "respelling {v} -> {alt}");
        out.push(m(
            "respelling",
            format!("{} {v} -> {alt} ({field})", show(path)),
            Meaning::Equivalent,
            true,
            vec![Edit::Set(path.clone(), Value::String(alt))],
        ));
    }
}

/// The same rational in another spelling: `p/q` -> `2p/2q`, a decimal -> `Ne-k`, an
/// integer -> `n.0`.
fn respell(v: &str) -> String {
    let (sign, body) = match v.strip_prefix('-') {
        Some(r) => ("-", r),
        None => ("", v),
    };
    if let Some((a, b)) = body.split_once('/') {
        let (a, b): (num_bigint::BigInt, num_bigint::BigInt) =
            (a.parse().unwrap(), b.parse().unwrap());
        format!("{sign}{}/{}", a * 2, b * 2)
    } else if let Some((a, b)) = body.split_once('.') {
        let n: num_bigint::BigInt = format!("{a}{b}").parse().unwrap();
        format!("{sign}{n}e-{}", b.len())
    } else {
        format!("{v}.0")
    }
}

/// Tree-entry mutations on a deterministic sample.
fn tree_total(c: &Value) -> usize {
    tree_sites(c)
        .iter()
        .map(|t| get(c, t).and_then(Value::as_array).map_or(0, Vec::len))
        .sum()
}

fn tree_mutations(c: &Value, out: &mut Vec<Mutation>) -> (usize, usize) {
    let trees = tree_sites(c);
    let total = tree_total(c);
    let large = total > LARGE;
    let stride = total
        .div_ceil(if large {
            TREE_SAMPLES_LARGE
        } else {
            TREE_SAMPLES
        })
        .max(1);
    let mut g = 0;
    let mut sampled = 0;
    for t in &trees {
        let arr = get(c, t)
            .and_then(Value::as_array)
            .cloned()
            .unwrap_or_default();
        for (e, tok) in arr.iter().enumerate() {
            let take = (e == 0 && !large) || g % stride == 0;
            g += 1;
            if !take {
                continue;
            }
            sampled += 1;
            let p = join(t, &[i(e)]);
            let tok = s(tok).to_string();
            let at = show(&p);
            let h = Meaning::Hint;
            out.push(m(
                "tree.remove",
                format!("{at} {tok:?} removed"),
                h.clone(),
                false,
                vec![Edit::Remove(p.clone())],
            ));
            out.push(m(
                "tree.duplicate",
                format!("{at} {tok:?} duplicated"),
                h.clone(),
                false,
                vec![Edit::Insert(p.clone(), Value::String(tok.clone()))],
            ));
            if let Some(rest) = tok.strip_prefix("S ") {
                let (j, pt) = rest.split_once(' ').unwrap();
                let j: usize = j.parse().unwrap();
                for up in [true, false] {
                    let n = nudge(pt, up).unwrap();
                    out.push(m(
                        "tree.split-point",
                        format!("{at} {tok:?} -> \"S {j} {n}\""),
                        h.clone(),
                        false,
                        vec![Edit::Set(p.clone(), Value::String(format!("S {j} {n}")))],
                    ));
                }
                let f = oracle::flip(pt);
                out.push(m(
                    "tree.split-point",
                    format!("{at} {tok:?} -> \"S {j} {f}\" (sign)"),
                    h.clone(),
                    false,
                    vec![Edit::Set(p.clone(), Value::String(format!("S {j} {f}")))],
                ));
                let mut vars = vec![j + 1];
                if j > 0 {
                    vars.push(j - 1);
                }
                for j2 in vars {
                    out.push(m(
                        "tree.split-var",
                        format!("{at} {tok:?} -> \"S {j2} {pt}\""),
                        h.clone(),
                        false,
                        vec![Edit::Set(p.clone(), Value::String(format!("S {j2} {pt}")))],
                    ));
                }
            } else {
                for meth in ["N", "C", "T", "H"] {
                    if meth != tok {
                        out.push(m(
                            "tree.method",
                            format!("{at} {tok:?} -> {meth:?}"),
                            h.clone(),
                            false,
                            vec![Edit::Set(p.clone(), Value::String(meth.into()))],
                        ));
                    }
                }
            }
        }
    }
    (total, sampled)
}

fn structure_mutations(c: &Value, out: &mut Vec<Mutation>) {
    let st = |f: &str, d: &str, meaning: Meaning, exact: bool, e: Vec<Edit>| {
        m(f, d.to_string(), meaning, exact, e)
    };
    let inc = Meaning::Hint;
    let mode = s(&c["mode"]).to_string();
    let nn = c["nodes"].as_array().unwrap().len();
    // Versions: 4 does not exist; 2 is 3 without the sparse M, 1 is 2 without O, TB, HB and
    // `basis` (the oracle decides whether the certificate uses them); strings and floats are
    // not versions.
    for (d, v) in [
        ("format_version -> 4", json!(4)),
        ("format_version -> 1", json!(1)),
        ("format_version -> 2", json!(2)),
        ("format_version -> \"3\"", json!("3")),
        ("format_version -> 3.0", json!(3.0)),
    ] {
        out.push(st(
            "format_version",
            d,
            inc.clone(),
            false,
            vec![Edit::Set(vec![k("format_version")], v)],
        ));
    }
    let sha = s(&c["problem"]["sha256"]).to_string();
    let last = if sha.ends_with('0') { '1' } else { '0' };
    let sha2 = format!("{}{last}", &sha[..63]);
    out.push(st(
        "problem",
        "problem.sha256 last digit",
        inc.clone(),
        false,
        vec![Edit::Set(vec![k("problem"), k("sha256")], json!(sha2))],
    ));
    out.push(st(
        "problem",
        "problem.sha256 upper case",
        inc.clone(),
        false,
        vec![Edit::Set(
            vec![k("problem"), k("sha256")],
            json!(sha.to_uppercase()),
        )],
    ));
    let name = s(&c["problem"]["name"]).to_string();
    out.push(st(
        "problem",
        "problem.name changed",
        inc.clone(),
        false,
        vec![Edit::Set(
            vec![k("problem"), k("name")],
            json!(format!("{name}x")),
        )],
    ));
    for other in ["exact", "linearized", "bounded", "Exact"] {
        if other != mode {
            out.push(st(
                "mode",
                &format!("mode -> {other}"),
                inc.clone(),
                false,
                vec![Edit::Set(vec![k("mode")], json!(other))],
            ));
        }
    }
    out.push(st(
        "unknown field",
        "top-level unknown field",
        inc.clone(),
        false,
        vec![Edit::Insert(vec![k("extra")], json!("1"))],
    ));
    out.push(st(
        "unknown field",
        "node unknown field",
        inc.clone(),
        false,
        vec![Edit::Insert(vec![k("nodes"), i(0), k("beta")], json!("1"))],
    ));
    out.push(st(
        "unknown field",
        "lmi unknown field",
        inc.clone(),
        false,
        vec![Edit::Insert(vec![k("lmi"), k("eps")], json!("1"))],
    ));
    out.push(st(
        "unknown field",
        "c3 entry unknown field",
        inc.clone(),
        false,
        vec![Edit::Insert(
            vec![k("nodes"), i(0), k("c3"), i(0), k("method")],
            json!("N"),
        )],
    ));
    out.push(st(
        "meta",
        "meta: field added",
        Meaning::Equivalent,
        true,
        vec![Edit::Insert(
            vec![k("meta"), k("note")],
            json!({"x": [1, 2]}),
        )],
    ));
    out.push(st(
        "meta",
        "meta removed",
        Meaning::Equivalent,
        true,
        vec![Edit::Remove(vec![k("meta")])],
    ));
    out.push(st(
        "meta",
        "meta -> array",
        inc.clone(),
        false,
        vec![Edit::Set(vec![k("meta")], json!([]))],
    ));
    out.push(st(
        "meta",
        "meta -> string",
        inc.clone(),
        false,
        vec![Edit::Set(vec![k("meta")], json!("x"))],
    ));
    out.push(st(
        "nodes",
        "last node removed",
        inc.clone(),
        false,
        vec![Edit::Remove(vec![k("nodes"), i(nn - 1)])],
    ));
    let n0 = c["nodes"][0].clone();
    let n1 = c["nodes"][1].clone();
    out.push(st(
        "nodes",
        "nodes 0 and 1 swapped",
        inc.clone(),
        false,
        vec![
            Edit::Set(vec![k("nodes"), i(0)], n1.clone()),
            Edit::Set(vec![k("nodes"), i(1)], n0.clone()),
        ],
    ));
    out.push(st(
        "nodes",
        "node 0 appended again",
        inc.clone(),
        false,
        vec![Edit::Insert(vec![k("nodes"), i(nn)], n0.clone())],
    ));
    out.push(st(
        "nodes",
        "node 0 name -> node 1's",
        inc.clone(),
        false,
        vec![Edit::Set(
            vec![k("nodes"), i(0), k("name")],
            n1["name"].clone(),
        )],
    ));
    out.push(st(
        "storage",
        "storage.type -> neural",
        inc.clone(),
        false,
        vec![Edit::Set(
            vec![k("nodes"), i(0), k("storage"), k("type")],
            json!("neural"),
        )],
    ));
    out.push(st(
        "storage",
        "storage.type -> cubic",
        inc.clone(),
        false,
        vec![Edit::Set(
            vec![k("nodes"), i(0), k("storage"), k("type")],
            json!("cubic"),
        )],
    ));
    // (A node without secondary inputs has no gain rows to remove.)
    if c["nodes"][0]["gain"]
        .as_array()
        .is_some_and(|g| !g.is_empty())
    {
        out.push(st(
            "gain",
            "gain: a row removed",
            inc.clone(),
            false,
            vec![Edit::Remove(vec![k("nodes"), i(0), k("gain"), i(0)])],
        ));
    }
    if mode == "exact" {
        let b = c["nodes"][0]["c3"][0]["box"].clone();
        out.push(st(
            "input_box",
            "input_box added in exact mode",
            inc.clone(),
            false,
            vec![Edit::Insert(vec![k("nodes"), i(0), k("input_box")], b)],
        ));
        let c3 = c["nodes"][0]["c3"][0].clone();
        out.push(st(
            "c4",
            "c4 entry added in exact mode",
            inc.clone(),
            false,
            vec![Edit::Insert(vec![k("nodes"), i(0), k("c4"), i(0)], c3)],
        ));
        out.push(st(
            "linearized",
            "linearized section added in exact mode",
            inc.clone(),
            false,
            vec![Edit::Insert(vec![k("linearized")], json!({"M": []}))],
        ));
    } else {
        out.push(st(
            "input_box",
            "input_box removed",
            inc.clone(),
            false,
            vec![Edit::Remove(vec![k("nodes"), i(0), k("input_box")])],
        ));
    }
    // c2 pieces.
    let c2 = c["nodes"][0]["c2"].as_array().unwrap().clone();
    if c2.len() > 1 {
        let last = c2.len() - 1;
        out.push(st(
            "c2",
            "c2: last piece removed",
            inc.clone(),
            false,
            vec![Edit::Remove(vec![k("nodes"), i(0), k("c2"), i(last)])],
        ));
        out.push(st(
            "c2",
            "c2: pieces 1 and last swapped (order of pieces is free)",
            Meaning::Equivalent,
            true,
            vec![
                Edit::Set(vec![k("nodes"), i(0), k("c2"), i(1)], c2[last].clone()),
                Edit::Set(vec![k("nodes"), i(0), k("c2"), i(last)], c2[1].clone()),
            ],
        ));
        out.push(st(
            "c2",
            "c2: piece 1 duplicated",
            inc.clone(),
            false,
            vec![Edit::Insert(
                vec![k("nodes"), i(0), k("c2"), i(1)],
                c2[1].clone(),
            )],
        ));
        let mut moved = c2[1].clone();
        moved["terms"] = json!([]);
        out.push(st(
            "c2",
            "c2: the term of piece 1 dropped",
            inc.clone(),
            false,
            vec![Edit::Set(vec![k("nodes"), i(0), k("c2"), i(1)], moved)],
        ));
    } else {
        let mut terms = c2[0]["terms"].as_array().unwrap().clone();
        terms.reverse();
        out.push(st(
            "c2",
            "c2[0].terms reversed (any order in this mode)",
            Meaning::Equivalent,
            true,
            vec![Edit::Set(
                vec![k("nodes"), i(0), k("c2"), i(0), k("terms")],
                Value::Array(terms.clone()),
            )],
        ));
        terms.pop();
        out.push(st(
            "c2",
            "c2[0].terms: one term dropped",
            inc.clone(),
            false,
            vec![Edit::Set(
                vec![k("nodes"), i(0), k("c2"), i(0), k("terms")],
                Value::Array(terms),
            )],
        ));
        out.push(st(
            "c2",
            "c2: piece 0 duplicated",
            inc.clone(),
            false,
            vec![Edit::Insert(
                vec![k("nodes"), i(0), k("c2"), i(1)],
                c2[0].clone(),
            )],
        ));
    }
    out.push(st(
        "c2",
        "c2[0].tree replaced by one natural leaf",
        Meaning::Hint,
        false,
        vec![Edit::Set(
            vec![k("nodes"), i(0), k("c2"), i(0), k("tree")],
            json!(["N"]),
        )],
    ));
    out.push(st(
        "c2",
        "c2[0].tree emptied",
        inc.clone(),
        false,
        vec![Edit::Set(
            vec![k("nodes"), i(0), k("c2"), i(0), k("tree")],
            json!([]),
        )],
    ));
    let c3 = c["nodes"][0]["c3"].as_array().unwrap().clone();
    out.push(st(
        "c3",
        "c3[0] removed",
        inc.clone(),
        false,
        vec![Edit::Remove(vec![k("nodes"), i(0), k("c3"), i(0)])],
    ));
    out.push(st(
        "c3",
        "c3[0] and c3[1] swapped",
        inc.clone(),
        false,
        vec![
            Edit::Set(vec![k("nodes"), i(0), k("c3"), i(0)], c3[1].clone()),
            Edit::Set(vec![k("nodes"), i(0), k("c3"), i(1)], c3[0].clone()),
        ],
    ));
    if mode == "bounded" {
        let c4 = c["nodes"][0]["c4"].as_array().unwrap().clone();
        out.push(st(
            "c4",
            "c4[0] removed",
            inc.clone(),
            false,
            vec![Edit::Remove(vec![k("nodes"), i(0), k("c4"), i(0)])],
        ));
        out.push(st(
            "c4",
            "c4[0] and c4[1] swapped (upper/lower trees exchanged)",
            Meaning::Hint,
            false,
            vec![
                Edit::Set(vec![k("nodes"), i(0), k("c4"), i(0)], c4[1].clone()),
                Edit::Set(vec![k("nodes"), i(0), k("c4"), i(1)], c4[0].clone()),
            ],
        ));
        let ts = c["bounded"]["terms"].as_array().unwrap().clone();
        out.push(st(
            "bounded",
            "bounded.terms: last removed",
            inc.clone(),
            false,
            vec![Edit::Remove(vec![
                k("bounded"),
                k("terms"),
                i(ts.len() - 1),
            ])],
        ));
        out.push(st(
            "bounded",
            "bounded.terms 1 and 2 swapped",
            inc.clone(),
            false,
            vec![
                Edit::Set(vec![k("bounded"), k("terms"), i(1)], ts[2].clone()),
                Edit::Set(vec![k("bounded"), k("terms"), i(2)], ts[1].clone()),
            ],
        ));
        out.push(st(
            "bounded",
            "bounded.terms[1].J: entry removed",
            inc.clone(),
            false,
            vec![Edit::Remove(vec![
                k("bounded"),
                k("terms"),
                i(1),
                k("J"),
                i(0),
            ])],
        ));
    }
    if mode == "linearized" {
        out.push(st(
            "linearized.M",
            "linearized.M: last row removed",
            inc.clone(),
            false,
            vec![Edit::Remove(vec![
                k("linearized"),
                k("M"),
                k("rows"),
                i(nn - 1),
            ])],
        ));
        // A listed entry moved to the next column (or to column 0 from the last one).
        let cols = c["linearized"]["M"]["cols"].as_u64().unwrap();
        let j = c["linearized"]["M"]["rows"][0][0][0].as_u64().unwrap();
        out.push(st(
            "linearized.M",
            "linearized.M: row 0's first entry in another column",
            inc.clone(),
            false,
            vec![Edit::Set(
                vec![k("linearized"), k("M"), k("rows"), i(0), i(0), i(0)],
                json!((j + 1) % cols),
            )],
        ));
    }
    // LMI order and pivots.
    let order: Vec<u64> = c["lmi"]["order"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    let n = order.len();
    let op = |v: Vec<u64>| Edit::Set(vec![k("lmi"), k("order")], json!(v));
    let mut sw = order.clone();
    sw.swap(0, 1);
    out.push(st(
        "lmi.order",
        "lmi.order: entries 0 and 1 swapped",
        Meaning::Hint,
        false,
        vec![op(sw.clone())],
    ));
    let mut sw2 = order.clone();
    sw2.swap(n - 2, n - 1);
    out.push(st(
        "lmi.order",
        "lmi.order: last two swapped",
        Meaning::Hint,
        false,
        vec![op(sw2)],
    ));
    let mut dup = order.clone();
    dup[1] = dup[0];
    out.push(st(
        "lmi.order",
        "lmi.order: an index repeated",
        inc.clone(),
        false,
        vec![op(dup)],
    ));
    let mut oor = order.clone();
    oor[0] = n as u64;
    out.push(st(
        "lmi.order",
        "lmi.order: index out of range",
        inc.clone(),
        false,
        vec![op(oor)],
    ));
    out.push(st(
        "lmi.order",
        "lmi.order: last entry removed",
        inc.clone(),
        false,
        vec![op(order[..n - 1].to_vec())],
    ));
    out.push(st(
        "lmi.order",
        "lmi.order: -1",
        inc.clone(),
        false,
        vec![Edit::Set(vec![k("lmi"), k("order"), i(0)], json!(-1))],
    ));
    out.push(st(
        "lmi.order",
        "lmi.order: an index as a string",
        inc.clone(),
        false,
        vec![Edit::Set(
            vec![k("lmi"), k("order"), i(0)],
            json!(order[0].to_string()),
        )],
    ));
    out.push(st(
        "lmi.pivots",
        "lmi.pivots: last removed",
        inc.clone(),
        false,
        vec![Edit::Remove(vec![k("lmi"), k("pivots"), i(n - 1)])],
    ));
    out.push(st(
        "lmi.pivots",
        "lmi.pivots: one appended",
        inc.clone(),
        false,
        vec![Edit::Insert(vec![k("lmi"), k("pivots"), i(n)], json!("1"))],
    ));
    let mut piv = c["lmi"]["pivots"].as_array().unwrap().clone();
    piv.swap(0, 1);
    out.push(st(
        "lmi.pivots",
        "lmi.pivots: 0 and 1 swapped",
        inc,
        false,
        vec![Edit::Set(vec![k("lmi"), k("pivots")], Value::Array(piv))],
    ));
}

/// `edits` plus the pivots recomputed (exactly, by the oracle) for the edited certificate.
fn with_pivots(p: &Prob, c: &Value, mut edits: Vec<Edit>) -> Vec<Edit> {
    let mut cc = c.clone();
    assert!(apply(&mut cc, &edits));
    let piv = recompute_pivots(p, &cc).expect("pivots");
    set_pivots(&mut cc, &piv);
    edits.push(Edit::Set(
        vec![k("lmi"), k("pivots")],
        cc["lmi"]["pivots"].clone(),
    ));
    edits
}

/// Rational value of a problem parameter written as a plain decimal.
fn param(p: &Prob, name: &str) -> Option<Q> {
    p.param(name).and_then(|s| parse_num(s.trim()))
}

/// Semantic mutations: one condition moved exactly to (or across) its boundary, every other
/// hint kept consistent.
fn semantic_mutations(p: &Prob, c: &Value, out: &mut Vec<Mutation>) {
    let mode = s(&c["mode"]).to_string();
    let level = q_of(&c["level"]);
    let eps = q_of(&c["epsilon"]);
    let two = Q::from_integer(2.into());
    let sm = "semantic";
    // (C3): c against min over the face points of V = P b² (one-dimensional nodes).
    let mut vmin: Option<Q> = None;
    for (n, nd) in c["nodes"].as_array().unwrap().iter().enumerate() {
        if p.nodes[n].states.len() != 1 {
            continue;
        }
        let pm = q_of(&nd["storage"]["P"][0][0]);
        for f in 0..2 {
            let b = q_of(&nd["c3"][f]["box"][0][0]);
            let v = &pm * &b * &b;
            if vmin.as_ref().is_none_or(|x| &v < x) {
                vmin = Some(v);
            }
        }
    }
    if let Some(v) = vmin {
        let set = |q: &Q| vec![Edit::Set(vec![k("level")], qs(q))];
        out.push(m(
            sm,
            format!("level := min face V = {} (C3 is strict)", fmt_q(&v)),
            Meaning::Stronger,
            false,
            set(&v),
        ));
        out.push(m(
            sm,
            "level := min face V + 1/2^40".into(),
            Meaning::Stronger,
            false,
            set(&(&v + Q::new(1.into(), (1u64 << 40).into()))),
        ));
        out.push(m(
            sm,
            "level := (c + min face V)/2 (stronger, still true)".into(),
            Meaning::Stronger,
            false,
            set(&((&level + &v) / &two)),
        ));
        out.push(m(
            sm,
            "level := c/2".into(),
            Meaning::Weaker,
            false,
            set(&(&level / &two)),
        ));
    }
    // (C1): alpha against P (one-dimensional nodes).
    for (n, nd) in c["nodes"].as_array().unwrap().iter().enumerate() {
        if p.nodes[n].states.len() != 1 {
            continue;
        }
        let pm = q_of(&nd["storage"]["P"][0][0]);
        let alpha = q_of(&nd["alpha"]);
        let at = vec![k("nodes"), i(n), k("alpha")];
        let tiny = Q::new(1.into(), (1u64 << 40).into());
        out.push(m(
            sm,
            format!("node {n} alpha := P (C1 is strict)"),
            Meaning::Stronger,
            true,
            vec![Edit::Set(at.clone(), qs(&pm))],
        ));
        out.push(m(
            sm,
            format!("node {n} alpha := P - 2^-40 (stronger, true)"),
            Meaning::Stronger,
            true,
            vec![Edit::Set(at.clone(), qs(&(&pm - &tiny)))],
        ));
        out.push(m(
            sm,
            format!("node {n} alpha := alpha/2"),
            Meaning::Weaker,
            true,
            vec![Edit::Set(at.clone(), qs(&(&alpha / &two)))],
        ));
        out.push(m(
            sm,
            format!("node {n} P := alpha (C1 fails)"),
            Meaning::Hint,
            false,
            vec![Edit::Set(
                vec![k("nodes"), i(n), k("storage"), k("P"), i(0), i(0)],
                qs(&alpha),
            )],
        ));
        if n > 0 {
            break;
        }
    }
    // (C5): epsilon scaled with the pivots recomputed.
    let eps_at = vec![k("epsilon")];
    out.push(m(
        sm,
        "epsilon := epsilon/2, pivots recomputed".into(),
        Meaning::Weaker,
        true,
        with_pivots(p, c, vec![Edit::Set(eps_at.clone(), qs(&(&eps / &two)))]),
    ));
    for e in [1u32, 2, 4, 12, 24] {
        let f = Q::from_integer(num_bigint::BigInt::from(1u64 << e));
        out.push(m(
            sm,
            format!("epsilon := epsilon * 2^{e}, pivots recomputed"),
            Meaning::Stronger,
            true,
            with_pivots(p, c, vec![Edit::Set(eps_at.clone(), qs(&(&eps * &f)))]),
        ));
    }
    // Pivot order changed with the pivots recomputed: the same claim.
    let order: Vec<u64> = c["lmi"]["order"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    let mut rev = order.clone();
    rev.reverse();
    out.push(m(
        sm,
        "lmi.order reversed, pivots recomputed".into(),
        Meaning::Equivalent,
        true,
        with_pivots(
            p,
            c,
            vec![Edit::Set(vec![k("lmi"), k("order")], json!(rev))],
        ),
    ));
    let mut rot = order.clone();
    rot.rotate_left(1);
    out.push(m(
        sm,
        "lmi.order rotated, pivots recomputed".into(),
        Meaning::Equivalent,
        true,
        with_pivots(
            p,
            c,
            vec![Edit::Set(vec![k("lmi"), k("order")], json!(rot))],
        ),
    ));
    // Scale moved with every X-box rescaled (the claim's X_i = s D_i changes consistently).
    let sc = q_of(&c["scale"]);
    for (f, meaning) in [
        (Q::new(1025.into(), 1024.into()), Meaning::Stronger),
        (Q::new(1023.into(), 1024.into()), Meaning::Weaker),
    ] {
        let s2 = &sc * &f;
        if s2 > Q::one() {
            continue;
        }
        let mut edits = vec![Edit::Set(vec![k("scale")], qs(&s2))];
        let nin = |n: usize| {
            if mode == "exact" {
                0
            } else {
                p.nodes[n].inputs.len()
            }
        };
        let mut boxes: Vec<(JPath, usize)> = Vec::new();
        for (n, _) in p.nodes.iter().enumerate() {
            for e in 0..c["nodes"][n]["c2"].as_array().unwrap().len() {
                boxes.push((vec![k("nodes"), i(n), k("c2"), i(e), k("box")], nin(n)));
            }
            for fld in ["c3", "c4"] {
                for e in 0..c["nodes"][n][fld].as_array().unwrap().len() {
                    boxes.push((vec![k("nodes"), i(n), k(fld), i(e), k("box")], 0));
                }
            }
        }
        for e in 0..c["bounded"]["terms"].as_array().map_or(0, Vec::len) {
            boxes.push((vec![k("bounded"), k("terms"), i(e), k("box")], 0));
        }
        for (bp, skip) in boxes {
            let b = get(c, &bp).unwrap().as_array().unwrap();
            let nb: Vec<Value> = b
                .iter()
                .enumerate()
                .map(|(j, pr)| {
                    if j < skip {
                        pr.clone()
                    } else {
                        json!([qs(&(q_of(&pr[0]) * &f)), qs(&(q_of(&pr[1]) * &f))])
                    }
                })
                .collect();
            edits.push(Edit::Set(bp, Value::Array(nb)));
        }
        out.push(m(
            sm,
            format!("scale := s * {}, every X box rescaled", fmt_q(&f)),
            meaning,
            false,
            edits,
        ));
    }
    // (C2) refuted exactly, mg3-style nodes: f = (-D x - p + v)/J with rational D, J, zero gain.
    for (n, nd) in p.nodes.iter().enumerate().take(2) {
        let num = n + 1;
        let shape = format!("(-D{num}*d{num} - p{num} + v{num}) / J{num}");
        if nd.dynamics.first().map(String::as_str) != Some(shape.as_str()) {
            continue;
        }
        let (Some(dd), Some(jj)) = (param(p, &format!("D{num}")), param(p, &format!("J{num}")))
        else {
            continue;
        };
        let pm = q_of(&c["nodes"][n]["storage"]["P"][0][0]);
        // G(0, x) = (R_xx + 2 P D / J) x^2 at u = 0 (c_p = 0 there).
        let thr = -(&two * &pm * &dd / &jj);
        let small = Q::new(1.into(), 1024.into());
        let supply = &c["nodes"][n]["supply"];
        let xx = supply.as_array().unwrap().len() - 1;
        if mode == "exact" {
            // The piece of the node's self term (F without arguments: phi = 0 exactly).
            let Some(pk) = c["nodes"][n]["c2"]
                .as_array()
                .unwrap()
                .iter()
                .position(|pc| {
                    pc["terms"].as_array().map(|t| t.len()) == Some(1) && {
                        let tn = s(&pc["terms"][0]);
                        p.terms.iter().any(|t| {
                            t.name == tn && t.arg_names.iter().all(|a| !t.f.contains(a.as_str()))
                        })
                    }
                })
            else {
                continue;
            };
            let qv = q_of(&c["nodes"][n]["c2"][pk]["Q"][0][0]);
            let rv = q_of(&supply[xx][xx]);
            for (newq, meaning, what) in [
                (
                    &thr - &small,
                    Meaning::Refuted("G = -x^2/1024 < 0 for x != 0".into()),
                    "= -2PD/J - 1/1024",
                ),
                (
                    thr.clone(),
                    Meaning::Stronger,
                    "= -2PD/J (G = 0: true, not strictly convex)",
                ),
                (&qv + Q::one(), Meaning::Weaker, "raised by 1"),
            ] {
                let edits = vec![
                    Edit::Set(
                        vec![k("nodes"), i(n), k("c2"), i(pk), k("Q"), i(0), i(0)],
                        qs(&newq),
                    ),
                    Edit::Set(
                        vec![k("nodes"), i(n), k("supply"), i(xx), i(xx)],
                        qs(&(&rv + &newq - &qv)),
                    ),
                ];
                out.push(m(
                    sm,
                    format!("node {n} c2[{pk}] (phi = 0) Q {what}, supply and pivots recomputed"),
                    meaning,
                    false,
                    with_pivots(p, c, edits),
                ));
            }
        } else if mode == "linearized" {
            for (newr, meaning, what) in [
                (
                    &thr - &small,
                    Meaning::Refuted("G(0, x) = -x^2/1024 < 0 for x != 0".into()),
                    "= -2PD/J - 1/1024",
                ),
                (
                    q_of(&supply[xx][xx]) + Q::one(),
                    Meaning::Weaker,
                    "raised by 1",
                ),
            ] {
                let edits = vec![
                    Edit::Set(
                        vec![k("nodes"), i(n), k("c2"), i(0), k("Q"), i(xx), i(xx)],
                        qs(&newr),
                    ),
                    Edit::Set(vec![k("nodes"), i(n), k("supply"), i(xx), i(xx)], qs(&newr)),
                ];
                out.push(m(
                    sm,
                    format!("node {n} R_xx {what} (Q = R), pivots recomputed"),
                    meaning,
                    false,
                    with_pivots(p, c, edits),
                ));
            }
        }
    }
    // (C4) linearized: input_box shrunk just inside the exact range of M y (c2 box too).
    if mode == "linearized" {
        let mm = &c["linearized"]["M"]["rows"][0];
        let (mut lo, mut hi) = (Q::zero(), Q::zero());
        // Output y = x in the committed cases: column `col` is state j of some node, whose
        // box bounds are the lower and upper faces c3[2j], c3[2j + 1] (in state order).
        let cols: Vec<(usize, usize)> = (0..p.nodes.len())
            .flat_map(|nd| {
                let d = c["nodes"][nd]["c3"].as_array().map_or(0, Vec::len) / 2;
                (0..d).map(move |j| (nd, j))
            })
            .collect();
        for e in mm.as_array().unwrap() {
            let (col, x) = (e[0].as_u64().unwrap() as usize, &e[1]);
            let (nd, j) = cols[col];
            let b = &c["nodes"][nd]["c3"];
            let (a, bb) = (
                q_of(&b[2 * j]["box"][j][0]),
                q_of(&b[2 * j + 1]["box"][j][0]),
            );
            let (x1, x2) = (q_of(x) * &a, q_of(x) * &bb);
            if x1 <= x2 {
                lo += x1;
                hi += x2;
            } else {
                lo += x2;
                hi += x1;
            }
        }
        let d = (&hi - &lo) / Q::from_integer(1000.into());
        let nb = json!([qs(&(&lo + &d)), qs(&(&hi - &d))]);
        out.push(m(
            sm,
            "node 0 input_box shrunk inside the exact range of M y (c2 box too)".into(),
            Meaning::Hint,
            false,
            vec![
                Edit::Set(vec![k("nodes"), i(0), k("input_box"), i(0)], nb.clone()),
                Edit::Set(vec![k("nodes"), i(0), k("c2"), i(0), k("box"), i(0)], nb),
            ],
        ));
    }
    // (C4) bounded: the upper bound of input 0 made negative (every term is 0 at w = 0).
    if mode == "bounded" && c["nodes"][0]["c2"][0]["tree"] == json!(["T"]) {
        let lo = c["nodes"][0]["input_box"][0][0].clone();
        let nb = json!([lo, "-1/1000"]);
        out.push(m(
            sm,
            "node 0 input_box[0].hi := -1/1000 (c2 box too, its T leaf -> H)".into(),
            Meaning::Hint,
            false,
            vec![
                Edit::Set(vec![k("nodes"), i(0), k("input_box"), i(0)], nb.clone()),
                Edit::Set(vec![k("nodes"), i(0), k("c2"), i(0), k("box"), i(0)], nb),
                Edit::Set(
                    vec![k("nodes"), i(0), k("c2"), i(0), k("tree")],
                    json!(["H"]),
                ),
            ],
        ));
    }
    // (C6) bounded, a term with phi = 0 exactly (F without its arguments).
    if mode == "bounded" {
        for (t, pt) in p.terms.iter().enumerate() {
            if !pt.arg_names.iter().all(|a| !pt.f.contains(a.as_str())) || pt.args.len() != 1 {
                continue;
            }
            let g = q_of(&c["bounded"]["terms"][t]["gamma"]);
            let base = vec![k("bounded"), k("terms"), i(t)];
            out.push(m(
                sm,
                format!(
                    "bounded.terms[{t}] ({}, phi = 0) J := [2 gamma], pivots recomputed",
                    pt.name
                ),
                Meaning::Refuted("phi = 0 exactly, so |Dphi - J| = 2 gamma > gamma".into()),
                false,
                with_pivots(
                    p,
                    c,
                    vec![Edit::Set(join(&base, &[k("J")]), json!([qs(&(&g * &two))]))],
                ),
            ));
            out.push(m(
                sm,
                format!(
                    "bounded.terms[{t}] ({}, phi = 0) gamma := 0, pivots recomputed",
                    pt.name
                ),
                Meaning::Stronger,
                false,
                with_pivots(
                    p,
                    c,
                    vec![Edit::Set(join(&base, &[k("gamma")]), json!("0"))],
                ),
            ));
            break;
        }
    }
}

#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Class {
    MustReject,
    MayAccept,
    MustAccept,
}

struct Run {
    cert: String,
    mu: Mutation,
    class: Class,
    why: String,
    code: i32,
    msg: String,
}

fn classify(p: &Prob, orig: &Value, mu: &Mutation, c: &Value) -> (Class, String) {
    match judge(p, c, Some(orig)) {
        Err(r @ Reject::Inconsistent(_)) | Err(r @ Reject::Refuted(_)) => {
            (Class::MustReject, r.to_string())
        }
        Ok(()) => match &mu.meaning {
            Meaning::Refuted(w) => (Class::MustReject, format!("refuted: {w}")),
            Meaning::Equivalent => (Class::MustAccept, "equivalent".into()),
            _ if mu.exact_only => (Class::MustAccept, "exactly re-verified".into()),
            _ => (Class::MayAccept, "consistent".into()),
        },
    }
}

fn committed() -> Vec<(std::path::PathBuf, std::path::PathBuf)> {
    let mut out = Vec::new();
    let mut dirs: Vec<_> = std::fs::read_dir(repo("certificates"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    for d in dirs {
        if !d.join("problem.toml").exists() {
            continue;
        }
        let mut certs: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.to_string_lossy().ends_with(".cert.json"))
            .collect();
        certs.sort();
        for c in certs {
            // Central certificates (`"kind": "central"`, the QL/QCL baselines) are a form
            // the oracle does not read: their defects are covered by the golden invalid
            // `central-*` certificates and the checker's own tests, not by this test.
            let v: Value = serde_json::from_slice(&std::fs::read(&c).unwrap()).unwrap();
            if v.get("kind").and_then(Value::as_str) == Some("central") {
                continue;
            }
            out.push((d.join("problem.toml"), c));
        }
    }
    out
}

fn meaning_name(m: &Meaning) -> &'static str {
    match m {
        Meaning::Stronger => "stronger",
        Meaning::Weaker => "weaker",
        Meaning::Hint => "hint",
        Meaning::Equivalent => "equivalent",
        Meaning::Refuted(_) => "refuted",
    }
}

#[test]
fn mutations_of_committed_certificates() {
    let t0 = Instant::now();
    let certs = committed();
    assert!(certs.len() >= 4, "{certs:?}");
    struct Case {
        name: String,
        ptext: Vec<u8>,
        prob: Prob,
        cert: Value,
        muts: Vec<Mutation>,
    }
    let mut cases = Vec::new();
    let mut sample_note = Vec::new();
    for (pp, cp) in &certs {
        let ptext = std::fs::read(pp).unwrap();
        let prob = Prob::parse(std::str::from_utf8(&ptext).unwrap()).unwrap();
        let cert: Value = serde_json::from_slice(&std::fs::read(cp).unwrap()).unwrap();
        let name = format!(
            "{}/{}",
            pp.parent().unwrap().file_name().unwrap().to_string_lossy(),
            cp.file_name().unwrap().to_string_lossy()
        );
        assert_eq!(
            judge(&prob, &cert, None),
            Ok(()),
            "{name}: the oracle must pass the committed certificate"
        );
        let mut muts = Vec::new();
        let nodes = cert["nodes"].as_array().map_or(0, Vec::len);
        number_mutations(
            &cert,
            tree_total(&cert) > LARGE || nodes > LARGE_NODES,
            &mut muts,
        );
        let (total, sampled) = tree_mutations(&cert, &mut muts);
        structure_mutations(&cert, &mut muts);
        semantic_mutations(&prob, &cert, &mut muts);
        sample_note.push(format!(
            "{name}: {} mutations, tree entries sampled {sampled} of {total}",
            muts.len()
        ));
        cases.push(Case {
            name,
            ptext,
            prob,
            cert,
            muts,
        });
    }
    let jobs: Vec<(usize, usize)> = cases
        .iter()
        .enumerate()
        .flat_map(|(c, cs)| (0..cs.muts.len()).map(move |m| (c, m)))
        .collect();
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<(usize, Run)>> = Mutex::new(Vec::new());
    let threads = std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .min(4);
    std::thread::scope(|sc| {
        for _ in 0..threads {
            sc.spawn(|| loop {
                let j = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(ci, mi)) = jobs.get(j) else { break };
                let cs = &cases[ci];
                let mu = &cs.muts[mi];
                let mut c = cs.cert.clone();
                assert!(
                    apply(&mut c, &mu.edits),
                    "{}: {}: the edit did not apply",
                    cs.name,
                    mu.desc
                );
                let (class, why) = classify(&cs.prob, &cs.cert, mu, &c);
                let bytes = serde_json::to_vec(&c).unwrap();
                let out = catch_unwind(AssertUnwindSafe(|| {
                    netlyap_check::check_bytes("problem.toml", &cs.ptext, "cert.json", &bytes)
                }));
                let (code, msg) = match out {
                    Ok(o) => (
                        i32::from(o.exit_code()),
                        format!("{}{}", o.stdout(), o.stderr())
                            .lines()
                            .next()
                            .unwrap_or("")
                            .to_string(),
                    ),
                    Err(_) => (-1, "PANIC".into()),
                };
                results.lock().unwrap().push((
                    j,
                    Run {
                        cert: cs.name.clone(),
                        mu: mu.clone(),
                        class,
                        why,
                        code,
                        msg,
                    },
                ));
            });
        }
    });
    let mut results = results.into_inner().unwrap();
    results.sort_by_key(|r| r.0);
    let runs: Vec<Run> = results.into_iter().map(|r| r.1).collect();

    // Summary per field kind.
    #[derive(Default)]
    struct Row {
        tried: usize,
        rej: usize,
        must_rej: usize,
        must_rej_ok: usize,
        may: BTreeMap<&'static str, (usize, usize)>,
        must_acc: usize,
        must_acc_ok: usize,
    }
    let mut rows: BTreeMap<String, Row> = BTreeMap::new();
    let mut by_cert: BTreeMap<String, (usize, usize, usize)> = BTreeMap::new();
    for r in &runs {
        let row = rows.entry(r.mu.field.clone()).or_default();
        row.tried += 1;
        let rejected = r.code != 0;
        row.rej += usize::from(rejected);
        let bc = by_cert.entry(r.cert.clone()).or_default();
        bc.0 += 1;
        bc.1 += usize::from(rejected);
        match r.class {
            Class::MustReject => {
                row.must_rej += 1;
                row.must_rej_ok += usize::from(rejected);
            }
            Class::MustAccept => {
                row.must_acc += 1;
                row.must_acc_ok += usize::from(!rejected);
            }
            Class::MayAccept => {
                let e = row.may.entry(meaning_name(&r.mu.meaning)).or_default();
                e.0 += 1;
                e.1 += usize::from(!rejected);
                bc.2 += usize::from(!rejected);
            }
        }
    }
    let mut table = String::from(
        "| field kind | tried | rejected | must reject: rejected/tried | may accept: accepted/tried (by meaning) | must accept: accepted/tried |\n|---|---|---|---|---|---|\n",
    );
    let mut tot = Row::default();
    for (f, r) in &rows {
        let may: Vec<String> = r
            .may
            .iter()
            .map(|(m, (n, a))| format!("{m} {a}/{n}"))
            .collect();
        table += &format!(
            "| {f} | {} | {} | {}/{} | {} | {}/{} |\n",
            r.tried,
            r.rej,
            r.must_rej_ok,
            r.must_rej,
            if may.is_empty() {
                "-".into()
            } else {
                may.join(", ")
            },
            r.must_acc_ok,
            r.must_acc
        );
        tot.tried += r.tried;
        tot.rej += r.rej;
        tot.must_rej += r.must_rej;
        tot.must_rej_ok += r.must_rej_ok;
        tot.must_acc += r.must_acc;
        tot.must_acc_ok += r.must_acc_ok;
        for (m, (n, a)) in &r.may {
            let e = tot.may.entry(m).or_default();
            e.0 += n;
            e.1 += a;
        }
    }
    let may: Vec<String> = tot
        .may
        .iter()
        .map(|(m, (n, a))| format!("{m} {a}/{n}"))
        .collect();
    table += &format!(
        "| **total** | {} | {} | {}/{} | {} | {}/{} |\n",
        tot.tried,
        tot.rej,
        tot.must_rej_ok,
        tot.must_rej,
        may.join(", "),
        tot.must_acc_ok,
        tot.must_acc
    );
    println!("\n{table}");
    let why = |p: &str| {
        runs.iter()
            .filter(|r| r.class == Class::MustReject && r.why.starts_with(p))
            .count()
    };
    println!(
        "must reject: {} inconsistent (an exact rule broken), {} refuted (a condition false by exact computation)",
        why("inconsistent"),
        why("refuted")
    );
    for (c, (n, rej, acc)) in &by_cert {
        println!("{c}: {n} tried, {rej} rejected, {acc} may-accept accepted");
    }
    for n in &sample_note {
        println!("{n}");
    }
    println!("semantic mutations:");
    for r in runs.iter().filter(|r| r.mu.field == "semantic") {
        println!(
            "  {} | {} | {:?} | exit {} | {}",
            r.cert, r.mu.desc, r.class, r.code, r.msg
        );
    }
    println!("accepted may-accept mutations (first 40):");
    for r in runs
        .iter()
        .filter(|r| r.class == Class::MayAccept && r.code == 0)
        .take(40)
    {
        println!(
            "  {} | {} | {} | {}",
            r.cert,
            r.mu.field,
            meaning_name(&r.mu.meaning),
            r.mu.desc
        );
    }
    println!(
        "mutation testing: {} mutations in {:.1} s on {threads} threads",
        runs.len(),
        t0.elapsed().as_secs_f64()
    );

    let panics: Vec<String> = runs
        .iter()
        .filter(|r| r.code == -1)
        .map(|r| format!("{}: {}", r.cert, r.mu.desc))
        .collect();
    assert!(panics.is_empty(), "checker panicked on: {panics:#?}");
    let accepted_bad: Vec<String> = runs
        .iter()
        .filter(|r| r.class == Class::MustReject && r.code == 0)
        .map(|r| {
            format!(
                "{}: {} [{}] ({}) edits {:?}",
                r.cert, r.mu.desc, r.mu.field, r.why, r.mu.edits
            )
        })
        .collect();
    assert!(
        accepted_bad.is_empty(),
        "CHECKER BUG: must-reject mutations accepted:\n{}",
        accepted_bad.join("\n")
    );
    let rejected_good: Vec<String> = runs
        .iter()
        .filter(|r| r.class == Class::MustAccept && r.code != 0)
        .map(|r| {
            format!(
                "{}: {} [{}] -> exit {}: {}",
                r.cert, r.mu.desc, r.mu.field, r.code, r.msg
            )
        })
        .collect();
    assert!(
        rejected_good.is_empty(),
        "must-accept mutations rejected:\n{}",
        rejected_good.join("\n")
    );
    // The classification must not be vacuous.
    assert!(
        tot.must_rej * 2 > tot.tried,
        "most mutations are must-reject"
    );
}
