//! Stage 7½: the self-check, and the repair of leaves the checker refutes.
//!
//! The producer's prover and the independent checker enclose the same functions G with
//! different arithmetic (symbolic derivatives here, forward-mode differentiation there;
//! different elementary functions), so on a marginal leaf they can disagree. The spec fixes
//! the expressions they enclose (certificates/README.md), which keeps such leaves rare;
//! when the checker still refutes a leaf, that leaf is split in two and each half proved
//! again (smaller boxes give tighter enclosures on both sides), and the certificate is
//! checked again — at most [`MAX_REPAIRS`] times. A certificate leaves the producer only
//! when the checker accepts it ([`super::output`] checks again before writing).

use num_rational::BigRational;
use num_traits::ToPrimitive;

use super::certificate::Certificate;
use super::output::self_check;
use crate::model::problem::Problem;
use crate::sound::exact::parse_rational;
use crate::sound::prover::{self, split_point, ProverOptions, Verdict};
use crate::sound::query::{QBox, Query};

/// Repairs per certificate.
pub const MAX_REPAIRS: usize = 64;

/// The location of a refuted leaf: the tree (its key in the checker's messages) and the
/// leaf's preorder index.
fn parse_refutation(msg: &str) -> Option<(String, usize)> {
    let body = msg.strip_prefix("INVALID: ")?;
    let at = body.find(" leaf ")?;
    let key = body[..at].to_string();
    let rest = &body[at + 6..];
    let end = rest.find(':')?;
    Some((key, rest[..end].parse().ok()?))
}

/// The tree of the certificate entry called `key` (as the checker names it).
fn tree_mut<'c>(cert: &'c mut Certificate, key: &str) -> Option<&'c mut Vec<String>> {
    if let Some(rest) = key.strip_prefix("bounded.terms[") {
        let k: usize = rest.strip_suffix(']')?.parse().ok()?;
        return cert.bounded.as_mut()?.terms.get_mut(k).map(|t| &mut t.tree);
    }
    let rest = key.strip_prefix("node ")?;
    let (name, entry) = rest.rsplit_once(' ')?;
    let (kind, idx) = entry.split_once('[')?;
    let k: usize = idx.strip_suffix(']')?.parse().ok()?;
    let node = cert.nodes.iter_mut().find(|n| n.name == name)?;
    match kind {
        "c2" => node.c2.get_mut(k).map(|p| &mut p.tree),
        "c3" => node.c3.get_mut(k).map(|p| &mut p.tree),
        "c4" => node.c4.get_mut(k).map(|p| &mut p.tree),
        _ => None,
    }
}

/// The box of the leaf at preorder index `leaf` of `tree` over `root`.
fn leaf_box(root: &QBox, tree: &[String], leaf: usize) -> Option<QBox> {
    let mut stack = vec![root.clone()];
    for (i, t) in tree.iter().enumerate() {
        let mut b = stack.pop()?;
        if let Some(rest) = t.strip_prefix("S ") {
            let (j, p) = rest.split_once(' ')?;
            let j: usize = j.parse().ok()?;
            let p = parse_rational(p).ok()?;
            if i == leaf {
                return None;
            }
            let mut right = b.clone();
            right[j][0] = p.clone();
            b[j][1] = p;
            stack.push(right);
            stack.push(b);
        } else if i == leaf {
            return Some(b);
        }
    }
    None
}

/// Split the leaf `leaf` of `tree` (query `q`) in two and prove both halves afresh.
fn split_leaf(
    q: &Query,
    tree: &mut Vec<String>,
    leaf: usize,
    opts: &ProverOptions,
) -> Result<(), String> {
    let bx = leaf_box(&q.bx, tree, leaf).ok_or("the refuted leaf is not in the tree")?;
    // The widest side relative to the query's box.
    let rel = |j: usize| {
        let w = (&bx[j][1] - &bx[j][0]).to_f64().unwrap_or(0.0);
        let r = (&q.bx[j][1] - &q.bx[j][0])
            .to_f64()
            .unwrap_or(1.0)
            .max(1e-300);
        w / r
    };
    let j = (0..bx.len())
        .filter(|&j| bx[j][0] < bx[j][1])
        .max_by(|&a, &b| rel(a).total_cmp(&rel(b)))
        .ok_or("the refuted leaf cannot be split")?;
    let two = BigRational::from_integer(2.into());
    let at = split_point(&bx[j][0], &bx[j][1], &two);
    let mut halves = Vec::new();
    for side in 0..2 {
        let mut h = bx.clone();
        if side == 0 {
            h[j][1] = at.clone();
        } else {
            h[j][0] = at.clone();
        }
        let sub = Query { bx: h, ..q.clone() };
        // The checker refuted this leaf: its halves get taylor2 leaves only with a margin of
        // 1/16 of δ over the checker's test (the Hessian enclosures of producer and checker
        // differ by a few per cent where they disagree), else they split further.
        let strict = ProverOptions {
            taylor_margin: 4,
            ..opts.clone()
        };
        match prover::prove(&sub, &strict) {
            Verdict::Certified(t) => halves.push(t.to_wire()),
            v => {
                return Err(format!(
                    "{}: a half of the refuted leaf {leaf} does not prove ({})",
                    q.label,
                    super::prove::describe(&v)
                ))
            }
        }
    }
    let mut repl = vec![format!(
        "S {j} {}",
        crate::sound::exact::format_rational(&at)
    )];
    repl.extend(halves.concat());
    tree.splice(leaf..=leaf, repl);
    Ok(())
}

/// Self-check `cert` about `problem`; while the checker refutes a leaf of one of the trees
/// whose queries are `queries` (keyed as the checker names them), split and re-prove it.
/// Returns the number of repairs, or the checker's verdict when it cannot be repaired.
pub fn check_and_repair(
    problem: &Problem,
    cert: &mut Certificate,
    queries: &[(String, &Query)],
    opts: &ProverOptions,
) -> Result<usize, String> {
    for repairs in 0..=MAX_REPAIRS {
        let msg = match self_check(&problem.file, problem.text.as_bytes(), &cert.to_json()) {
            Ok(_) => return Ok(repairs),
            Err(m) => m,
        };
        let refuted = parse_refutation(&msg);
        let Some((key, leaf)) = refuted.filter(|_| repairs < MAX_REPAIRS) else {
            return Err(match repairs {
                MAX_REPAIRS => format!(
                    "the independent checker still rejects the certificate after {MAX_REPAIRS} leaf repairs: {msg}"
                ),
                _ => format!("the independent checker rejects the certificate: {msg}"),
            });
        };
        let Some(q) = queries.iter().find(|(k, _)| *k == key).map(|(_, q)| *q) else {
            return Err(format!(
                "the independent checker rejects the certificate: {msg}"
            ));
        };
        let tree =
            tree_mut(cert, &key).ok_or_else(|| format!("no tree {key} in the certificate"))?;
        split_leaf(q, tree, leaf, opts).map_err(|e| {
            format!("the independent checker rejects the certificate ({msg}), and the repair failed: {e}")
        })?;
    }
    unreachable!("the loop returns")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refutations_are_located() {
        assert_eq!(
            parse_refutation("INVALID: node mg2 c2[0] leaf 17: natural lower bound -3.1e-4 < 0"),
            Some(("node mg2 c2[0]".into(), 17))
        );
        assert_eq!(
            parse_refutation("INVALID: bounded.terms[3] leaf 2: natural lower bound -1e0 < 0"),
            Some(("bounded.terms[3]".into(), 2))
        );
        assert_eq!(parse_refutation("INVALID: lmi pivot 0: ..."), None);
    }

    #[test]
    fn leaf_boxes_follow_the_splits() {
        let q = |s: &str| parse_rational(s).unwrap();
        let root: QBox = vec![[q("-1"), q("1")], [q("-1"), q("1")]];
        let tree: Vec<String> = ["S 0 0", "N", "S 1 1/2", "N", "N"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(
            leaf_box(&root, &tree, 1).unwrap(),
            vec![[q("-1"), q("0")], [q("-1"), q("1")]]
        );
        assert_eq!(
            leaf_box(&root, &tree, 4).unwrap(),
            vec![[q("0"), q("1")], [q("1/2"), q("1")]]
        );
        assert_eq!(leaf_box(&root, &tree, 2), None);
    }
}
