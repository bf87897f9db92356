//! Stage 5: proving the obligations with the interval branch and bound
//! ([`crate::sound::prover`]), queries in parallel, and turning what did not prove into
//! counterexamples for the next candidate.

use std::sync::atomic::{AtomicBool, Ordering};

use indicatif::ProgressBar;

use crate::sound::prover::{self, ProverOptions, Verdict};
use crate::sound::query::Query;

/// Prove every query (in parallel; the verdicts in query order).
pub fn prove_many(qs: &[Query], opts: &ProverOptions, pb: &ProgressBar) -> Vec<Verdict> {
    crate::dist::map(qs, |_, q| {
        let r = prover::prove(q, opts);
        pb.inc(1);
        r
    })
}

/// Like [`prove_many`], but once a query hits a search limit (`Inconclusive`), the queries
/// not yet started are skipped (`Inconclusive`, "skipped"). Which ones are skipped may
/// depend on the number of threads; callers only use the verdicts when none is
/// `Inconclusive`, and then every query was proved, so its results do not.
pub fn prove_until_limit(qs: &[Query], opts: &ProverOptions, pb: &ProgressBar) -> Vec<Verdict> {
    let stop = AtomicBool::new(false);
    crate::dist::map(qs, |_, q| {
        if stop.load(Ordering::Relaxed) {
            return Verdict::Inconclusive {
                unproved: vec![],
                reason: "skipped after a search limit elsewhere".into(),
            };
        }
        let r = prover::prove(q, opts);
        if matches!(r, Verdict::Inconclusive { .. }) {
            stop.store(true, Ordering::Relaxed);
        }
        pb.inc(1);
        r
    })
}

/// The prover limits of the (C2) proofs inside a region search: every leaf tried (the
/// unproved ones give counterexamples), at most 20 000 leaves per query.
pub fn search_prover(base: &ProverOptions) -> ProverOptions {
    ProverOptions {
        fail_fast: false,
        max_leaves: base.max_leaves.min(20_000),
        ..base.clone()
    }
}

/// Representative points of unproved or refuted leaves (at most 50).
pub fn counterexamples(v: &Verdict) -> Vec<Vec<f64>> {
    match v {
        Verdict::Certified(_) => vec![],
        Verdict::Refuted { point, .. } => vec![point.clone()],
        Verdict::Inconclusive { unproved, .. } => unproved
            .iter()
            .take(50)
            .map(|b| b.0.iter().map(|[l, h]| 0.5 * (l + h)).collect())
            .collect(),
    }
}

/// A verdict in words.
pub fn describe(v: &Verdict) -> String {
    match v {
        Verdict::Certified(_) => "certified".into(),
        Verdict::Refuted { point, value } => {
            format!("refuted at {point:?}, G ∈ [{}, {}]", value.lo(), value.hi())
        }
        Verdict::Inconclusive { unproved, reason } => {
            format!("{} unproved leaves, {reason}", unproved.len())
        }
    }
}

/// The proof tree of a certified verdict.
pub(crate) fn tree(v: &Verdict) -> Result<&prover::Tree, String> {
    match v {
        Verdict::Certified(t) => Ok(t),
        other => Err(format!(
            "internal error: not certified: {}",
            describe(other)
        )),
    }
}

/// Leaves over all certified verdicts.
pub(crate) fn leaves(vs: &[Verdict]) -> usize {
    vs.iter()
        .map(|v| match v {
            Verdict::Certified(t) => t.leaves(),
            _ => 0,
        })
        .sum()
}

/// With `NETLYAP_DEBUG` set: every (C2) verdict on stderr, and for the ones that did not
/// prove the query's Hessian at the origin and some unproved leaves (for diagnosing hard
/// pieces; never changes a result).
pub(crate) fn debug_verdicts(label: &str, qs: &[Query], vs: &[Verdict]) {
    if std::env::var_os("NETLYAP_DEBUG").is_none() {
        return;
    }
    for (q, v) in qs.iter().zip(vs) {
        match v {
            Verdict::Certified(t) => eprintln!(
                "  {label}: {}: {} leaves {:?}",
                q.label,
                t.leaves(),
                t.method_counts()
            ),
            _ => {
                eprintln!("  {label}: {}: {}", q.label, describe(v));
                debug_query(q, v);
            }
        }
    }
}

fn debug_query(q: &Query, v: &Verdict) {
    use crate::model::expr::Tape;
    use crate::sound::query::box_f64;
    let mut pool = q.pool.clone();
    let n = q.dim();
    let h = pool.hessian(q.g, n as u32);
    let ids: Vec<_> = h.iter().flatten().copied().collect();
    let t = Tape::new(&pool, &ids);
    let hv = t.eval_f64(&vec![0.0; n]);
    let hm = nalgebra::DMatrix::from_row_slice(n, n, &hv);
    let e = hm.clone().symmetric_eigen();
    eprintln!("    names {:?} box {:?}", q.names, box_f64(&q.bx));
    eprintln!("    hess(0) eig {:?}", e.eigenvalues.as_slice());
    let half: Vec<f64> = box_f64(&q.bx).iter().map(|[l, h]| (h - l) / 2.0).collect();
    if let Verdict::Inconclusive { unproved, .. } = v {
        for (b, g) in unproved.iter().take(8) {
            let c: Vec<String> = b
                .iter()
                .zip(&half)
                .map(|([l, h], w)| format!("{:+.3}±{:.4}", (l + h) / 2.0 / w, (h - l) / 2.0 / w))
                .collect();
            eprintln!(
                "    leaf {} G in [{:.3e}, {:.3e}]",
                c.join(" "),
                g.lo(),
                g.hi()
            );
        }
    }
}
