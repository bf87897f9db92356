//! The bodies of the fuzz targets, one function per target, shared with the stable corpus
//! replay `tests/fuzz_corpus.rs` (which includes this file and `oracle.rs` with `#[path]`),
//! so that every committed corpus file runs through exactly the same code on stable.
//! Each function panics on a violated property; libFuzzer reports a panic as a crash.
#![allow(dead_code)]

use super::oracle::{self, get, get_mut, judge, show, JPath, Prob, Seg};
use serde_json::Value;
use std::sync::OnceLock;

/// The fixed problem of the checker targets (committed).
pub const PROBLEM: &[u8] = include_bytes!("../../certificates/mg3/problem.toml");
/// The committed certificates `check_mutate` starts from (the small ones, for speed).
pub const CERTS: [&str; 2] = [
    include_str!("../../certificates/mg3/quadratic-bounded.cert.json"),
    include_str!("../../certificates/mg3/quadratic-linearized.cert.json"),
];

fn prob() -> &'static Prob {
    static P: OnceLock<Prob> = OnceLock::new();
    P.get_or_init(|| {
        Prob::parse(std::str::from_utf8(PROBLEM).expect("UTF-8")).expect("the committed problem")
    })
}

fn certs() -> &'static [Value] {
    static C: OnceLock<Vec<Value>> = OnceLock::new();
    C.get_or_init(|| {
        CERTS
            .iter()
            .map(|c| serde_json::from_str(c).expect("committed certificate"))
            .collect()
    })
}

/// `problem_parser`: the producer's problem parser on arbitrary bytes returns Ok or an
/// error with a position, never panics.
pub fn problem_parser(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Err(e) = netlyap::model::problem::Problem::from_str(text, "fuzz.toml") {
            assert!(e.line >= 1 && e.col >= 1, "error without a position: {e}");
        }
    }
}

/// `interval_ops`: the producer's interval operations against an exact rational
/// reference. The input is 6 little-endian f64 (zero-padded): two intervals and two
/// relative positions of exact points inside them; each of + − × ÷ √ x² must enclose the
/// exact result.
pub fn interval_ops(data: &[u8]) {
    use netlyap::sound::interval::Interval;
    use num_rational::BigRational;
    let mut buf = [0u8; 48];
    let n = data.len().min(48);
    buf[..n].copy_from_slice(&data[..n]);
    let d: Vec<f64> = buf
        .chunks(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    let q = |x: f64| BigRational::from_float(x).expect("finite");
    let contains = |iv: Interval, v: &BigRational| {
        (!iv.lo().is_finite() || q(iv.lo()) <= *v) && (!iv.hi().is_finite() || q(iv.hi()) >= *v)
    };
    let interval = |a: f64, b: f64| {
        if !a.is_finite() || !b.is_finite() || a.abs() > 1e150 || b.abs() > 1e150 {
            return None;
        }
        let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
        Some((Interval::new(lo, hi), lo, hi))
    };
    let (Some((x, xl, xh)), Some((y, yl, yh))) = (interval(d[0], d[1]), interval(d[2], d[3]))
    else {
        return;
    };
    let (s, t) = (d[4].abs().fract(), d[5].abs().fract());
    if !s.is_finite() || !t.is_finite() {
        return;
    }
    let px = q(xl) + (q(xh) - q(xl)) * q(s);
    let py = q(yl) + (q(yh) - q(yl)) * q(t);
    assert!(contains(x + y, &(&px + &py)), "add");
    assert!(contains(x - y, &(&px - &py)), "sub");
    assert!(contains(x * y, &(&px * &py)), "mul");
    assert!(contains(x.sqr(), &(&px * &px)), "sqr");
    if !y.contains_zero() {
        assert!(contains(x / y, &(&px / &py)), "div");
    }
    if xl >= 0.0 {
        let r = x.sqrt();
        assert!(
            q(r.lo()) * q(r.lo()) <= px && (!r.hi().is_finite() || px <= q(r.hi()) * q(r.hi())),
            "sqrt"
        );
    }
}

/// The checker's output contract (checker/README.md): exit 0 with the claim then `VALID`;
/// exit 1 with one `INVALID: ` line on stdout; exit 2 with one line on stderr.
fn contract(out: &netlyap_check::Outcome) {
    let (o, e) = (out.stdout(), out.stderr());
    match out.exit_code() {
        0 => assert!(
            o.ends_with("\nVALID\n") && e.is_empty(),
            "valid: {o:?} {e:?}"
        ),
        1 => assert!(
            o.starts_with("INVALID: ") && o.lines().count() == 1 && e.is_empty(),
            "invalid: {o:?} {e:?}"
        ),
        2 => assert!(
            o.is_empty()
                && e.starts_with("cert.json")
                && e.lines().count() == 1
                && e.ends_with('\n'),
            "malformed: {o:?} {e:?}"
        ),
        c => panic!("exit code {c}"),
    }
}

/// `check_bytes`: the checker on arbitrary bytes as the certificate, against the fixed
/// committed problem: never panics, keeps its output contract, and a VALID verdict on a
/// JSON object implies the exact rules of the format hold (the oracle agrees).
pub fn check_bytes(data: &[u8]) {
    let out = netlyap_check::check_bytes("problem.toml", PROBLEM, "cert.json", data);
    contract(&out);
    if out.exit_code() == 0 {
        if let Ok(v @ Value::Object(_)) = serde_json::from_slice::<Value>(data) {
            if let Err(r) = judge(prob(), &v, None) {
                panic!("VALID, but the oracle says it must be rejected: {r}");
            }
        }
    }
}

/// A byte cursor over the fuzzer's input.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn u8(&mut self) -> Option<u8> {
        let (b, rest) = self.0.split_first()?;
        self.0 = rest;
        Some(*b)
    }
    fn pick(&mut self, n: usize) -> Option<usize> {
        if n == 0 {
            return None;
        }
        let hi = usize::from(self.u8()?);
        let lo = usize::from(self.u8().unwrap_or(0));
        Some((hi << 8 | lo) % n)
    }
}

/// Every number string outside `meta`/`problem` and every tree entry, with its path.
fn strings(
    v: &Value,
    path: &mut JPath,
    nums: &mut Vec<JPath>,
    tokens: &mut Vec<JPath>,
    arrays: &mut Vec<JPath>,
) {
    match v {
        Value::String(s) => {
            let in_tree = path.iter().any(|p| *p == Seg::K("tree".into()));
            if in_tree {
                tokens.push(path.clone());
            } else if oracle::parse_num(s).is_some() {
                nums.push(path.clone());
            }
        }
        Value::Array(a) => {
            arrays.push(path.clone());
            for (i, x) in a.iter().enumerate() {
                path.push(Seg::I(i));
                strings(x, path, nums, tokens, arrays);
                path.pop();
            }
        }
        Value::Object(o) => {
            for (k, x) in o {
                if k == "meta" || k == "problem" {
                    continue;
                }
                path.push(Seg::K(k.clone()));
                strings(x, path, nums, tokens, arrays);
                path.pop();
            }
        }
        _ => {}
    }
}

/// A replacement for the number `s`, chosen by `b`.
fn new_number(s: &str, b: u8, other: &str) -> String {
    use oracle::{fmt_q, nudge, parse_num, Q};
    let q = parse_num(s).unwrap_or_default();
    match b % 9 {
        0 => nudge(s, true).unwrap_or_else(|| s.to_string()),
        1 => nudge(s, false).unwrap_or_else(|| s.to_string()),
        2 => oracle::flip(s),
        3 => fmt_q(&(&q * Q::from_integer(2.into()))),
        4 => fmt_q(&(&q / Q::from_integer(2.into()))),
        5 => "0".into(),
        6 => "1".into(),
        7 => other.to_string(),
        _ => fmt_q(&(&q + Q::new(1.into(), 1024.into()))),
    }
}

/// Applies up to 8 fuzzer-chosen mutations to a committed certificate; returns the
/// mutated value and a description of the steps.
pub fn mutate(data: &[u8]) -> Option<(usize, Value, Vec<String>)> {
    let mut b = Bytes(data);
    let which = usize::from(b.u8()?) % CERTS.len();
    let mut c = certs()[which].clone();
    let mut steps = Vec::new();
    for _ in 0..8 {
        let Some(op) = b.u8() else { break };
        let (mut nums, mut tokens, mut arrays) = (Vec::new(), Vec::new(), Vec::new());
        strings(&c, &mut Vec::new(), &mut nums, &mut tokens, &mut arrays);
        match op % 6 {
            // Replace a number string (split points included).
            0 => {
                let all: Vec<&JPath> = nums.iter().chain(tokens.iter()).collect();
                let Some(i) = b.pick(all.len()) else { continue };
                let p = all[i].clone();
                let how = b.u8().unwrap_or(0);
                let other = b
                    .pick(nums.len())
                    .and_then(|j| get(&c, &nums[j]))
                    .and_then(Value::as_str)
                    .unwrap_or("1")
                    .to_string();
                let cur = get(&c, &p)
                    .and_then(Value::as_str)
                    .unwrap_or("")
                    .to_string();
                let new =
                    if let Some((j, pt)) = cur.strip_prefix("S ").and_then(|r| r.split_once(' ')) {
                        format!("S {j} {}", new_number(pt, how, &other))
                    } else if oracle::parse_num(&cur).is_some() {
                        new_number(&cur, how, &other)
                    } else {
                        continue;
                    };
                steps.push(format!("{} {cur:?} -> {new:?}", show(&p)));
                *get_mut(&mut c, &p)? = Value::String(new);
            }
            // Delete an array entry.
            1 => {
                let Some(i) = b.pick(arrays.len()) else {
                    continue;
                };
                let p = arrays[i].clone();
                let Some(Value::Array(a)) = get_mut(&mut c, &p) else {
                    continue;
                };
                let Some(k) = b.pick(a.len()) else { continue };
                a.remove(k);
                steps.push(format!("{}[{k}] deleted", show(&p)));
            }
            // Duplicate a tree entry.
            2 => {
                let Some(i) = b.pick(tokens.len()) else {
                    continue;
                };
                let p = tokens[i].clone();
                let (Some(Seg::I(k)), parent) = (p.last().cloned(), &p[..p.len() - 1]) else {
                    continue;
                };
                let Some(Value::Array(a)) = get_mut(&mut c, parent) else {
                    continue;
                };
                let t = a[k].clone();
                a.insert(k + 1, t);
                steps.push(format!("{} duplicated", show(&p)));
            }
            // Change a leaf method.
            3 => {
                let leaves: Vec<&JPath> = tokens
                    .iter()
                    .filter(|p| {
                        get(&c, p)
                            .and_then(Value::as_str)
                            .is_some_and(|s| s.len() == 1)
                    })
                    .collect();
                let Some(i) = b.pick(leaves.len()) else {
                    continue;
                };
                let p = leaves[i].clone();
                let m = ["N", "C", "T", "H"][usize::from(b.u8().unwrap_or(0)) % 4];
                steps.push(format!("{} -> {m}", show(&p)));
                *get_mut(&mut c, &p)? = Value::String(m.into());
            }
            // Swap two entries of an array.
            4 => {
                let Some(i) = b.pick(arrays.len()) else {
                    continue;
                };
                let p = arrays[i].clone();
                let Some(Value::Array(a)) = get_mut(&mut c, &p) else {
                    continue;
                };
                let (Some(x), Some(y)) = (b.pick(a.len()), b.pick(a.len())) else {
                    continue;
                };
                a.swap(x, y);
                steps.push(format!("{} entries {x} and {y} swapped", show(&p)));
            }
            // Change a split variable.
            _ => {
                let splits: Vec<&JPath> = tokens
                    .iter()
                    .filter(|p| {
                        get(&c, p)
                            .and_then(Value::as_str)
                            .is_some_and(|s| s.starts_with("S "))
                    })
                    .collect();
                let Some(i) = b.pick(splits.len()) else {
                    continue;
                };
                let p = splits[i].clone();
                let cur = get(&c, &p).and_then(Value::as_str)?.to_string();
                let (j, pt) = cur[2..].split_once(' ')?;
                let j: usize = j.parse().ok()?;
                let j2 = if b.u8().unwrap_or(0) % 2 == 0 {
                    j + 1
                } else {
                    j.saturating_sub(1)
                };
                steps.push(format!("{} {cur:?} -> \"S {j2} {pt}\"", show(&p)));
                *get_mut(&mut c, &p)? = Value::String(format!("S {j2} {pt}"));
            }
        }
    }
    Some((which, c, steps))
}

/// `check_mutate`: a committed certificate under a fuzzer-chosen sequence of structure-aware
/// mutations. The checker must never panic, must keep its output contract, and must never
/// say VALID when the independent exact reading (`oracle.rs`) says the mutated certificate
/// must be rejected (inconsistent with its own hints, or a condition refuted exactly).
pub fn check_mutate(data: &[u8]) {
    let Some((which, c, steps)) = mutate(data) else {
        return;
    };
    let bytes = serde_json::to_vec(&c).expect("serialize");
    let out = netlyap_check::check_bytes("problem.toml", PROBLEM, "cert.json", &bytes);
    contract(&out);
    if out.exit_code() == 0 {
        if let Err(r) = judge(prob(), &c, Some(&certs()[which])) {
            panic!(
                "CHECKER ACCEPTED a must-reject mutation of {}: {r}; steps {steps:?}",
                CERTS_NAMES[which]
            );
        }
    }
}

/// Names of [`CERTS`], for messages.
pub const CERTS_NAMES: [&str; 2] = [
    "mg3/quadratic-bounded.cert.json",
    "mg3/quadratic-linearized.cert.json",
];
