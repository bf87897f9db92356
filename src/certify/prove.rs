//! Stage 5: proving the obligations with the interval branch and bound
//! ([`crate::sound::prover`]), queries in parallel, and turning what did not prove into
//! counterexamples for the next candidate.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use indicatif::ProgressBar;

use crate::dist::Timing;
use crate::sound::prover::{self, ProverOptions, Verdict};
use crate::sound::query::Query;

/// Prove every query (in parallel; the verdicts in query order).
pub fn prove_many(qs: &[Query], opts: &ProverOptions, pb: &ProgressBar) -> Vec<Verdict> {
    crate::dist::map_balanced(qs, cost_key, |_, q| {
        let r = prover::prove(q, opts);
        pb.inc(1);
        (r, true)
    })
}

/// What a query's proof time is remembered by, to spread the next proofs over MPI ranks
/// ([`crate::dist::map_balanced`]): its label. A piece costs about the same, relative to the
/// others, from one candidate to the next (measured on mg3: the quadratic warm start's costliest
/// pieces are the neural storage's too), so the first neural proofs use the warm start's times.
fn cost_key(_: usize, q: &Query) -> String {
    q.label.clone()
}

/// Like [`prove_many`], but once a query hits a search limit (`Inconclusive`), the queries
/// not yet started are skipped (`Inconclusive`, "skipped") and those under way end early
/// (`Inconclusive`, "cancelled"), on every MPI rank ([`crate::dist::map_stoppable`]). Which
/// ones are skipped or cancelled depends on the number of ranks and threads, so callers
/// use only two things: whether some verdict is `Inconclusive` (the same for every count:
/// true exactly when some query hits a limit, whether or not others were skipped) and,
/// when none is, the verdicts, and then every query was proved in full.
pub fn prove_until_limit(qs: &[Query], opts: &ProverOptions, pb: &ProgressBar) -> Vec<Verdict> {
    let stop = Arc::new(AtomicBool::new(false));
    // A proof under way when another query hits its limit ends too (its round has failed).
    let opts = ProverOptions {
        cancel: Some(stop.clone()),
        ..opts.clone()
    };
    crate::dist::map_stoppable(qs, cost_key, &stop, |_, q| {
        if stop.load(Ordering::Relaxed) {
            let skipped = Verdict::Inconclusive {
                unproved: vec![],
                reason: "skipped after a search limit elsewhere".into(),
            };
            // A skipped query's time says nothing about its cost.
            return (skipped, Timing::Unmeasured);
        }
        let r = prover::prove(q, &opts);
        // A proof stopped at a search limit (or cancelled) took the limit's time, not the
        // proof's: recorded, it would mislead the next candidate's spread (measured on mg3,
        // where the warm start's last attempts stop at the limit on a piece that the neural
        // storage proves fast).
        // One that hit the limit itself is tried first next time (the next target of a region
        // search usually fails on the same piece); one cancelled by another's limit is not.
        let timing = match &r {
            Verdict::Inconclusive { reason, .. } => {
                stop.store(true, Ordering::Relaxed);
                if reason == prover::CANCELLED {
                    Timing::Unmeasured
                } else {
                    Timing::HitLimit
                }
            }
            _ => Timing::Measured,
        };
        pb.inc(1);
        (r, timing)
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
