//! Stage 2: the region search, and inside it the counterexample rounds of one attempt.
//!
//! An attempt at box scale s: the [`Target`] at s, the method's [`Session`] for it, then
//! rounds of propose → round → (C2) obligations → prove; a round whose proofs all succeed
//! ends the attempt, otherwise the counterexamples join the target's samples and go back
//! to the method as [`Feedback`], until the method has no further candidate.

use std::time::Instant;

use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::{One, ToPrimitive};

use super::method::{progress, AfterLimit, DesignLog, Feedback, Method, SearchPlan, Session};
use super::obligations::c2_queries;
use super::prove::{counterexamples, debug_verdicts, prove_many, prove_until_limit, search_prover};
use super::round::{round, Exact};
use super::target::Target;
use super::{Certified, CertifyOptions, Report};
use crate::model::problem::Problem;
use crate::sound::prover::Verdict;

/// An attempt that proved (C2): its target, exact design, (C2) verdicts and the session
/// that proposed it.
pub(crate) struct Proved<'a> {
    pub(crate) target: Target<'a>,
    pub(crate) exact: Exact,
    pub(crate) c2: Vec<Verdict>,
    pub(crate) session: Box<dyn Session>,
}

/// What a search needs besides the scale.
pub(crate) struct Ctx<'a, 'm> {
    pub(crate) problem: &'a Problem,
    pub(crate) method: &'m dyn Method,
    pub(crate) opts: &'a CertifyOptions,
    pub(crate) warm: Option<&'a Certified>,
    pub(crate) report: Report,
    pub(crate) log: DesignLog,
}

impl<'a> Ctx<'a, '_> {
    /// One attempt at scale `s`; `None` if the method runs out of candidates.
    fn attempt(&mut self, s: &BigRational) -> Result<Option<Proved<'a>>, String> {
        let r = self.attempt_inner(s);
        self.report
            .tried
            .push((s.to_f64().unwrap_or(0.0), matches!(r, Ok(Some(_)))));
        r
    }

    fn attempt_inner(&mut self, s: &BigRational) -> Result<Option<Proved<'a>>, String> {
        let (problem, opts) = (self.problem, self.opts);
        let t0 = Instant::now();
        let mut target = Target::new(
            problem,
            opts.mode,
            s,
            self.method.drift(),
            self.method.samples(),
            opts.seed,
            opts.progress,
        )?;
        let mut session = self.method.begin(&target, self.warm, &mut self.log)?;
        self.report.t_synth += t0.elapsed().as_secs_f64();
        let po = search_prover(&opts.prover);
        let sf = s.to_f64().unwrap_or(0.0);
        let mut feedback: Option<Feedback> = None;
        loop {
            let t0 = Instant::now();
            let cand = session.propose(&target, feedback.as_ref(), &mut self.log)?;
            self.report.t_synth += t0.elapsed().as_secs_f64();
            let Some(cand) = cand else {
                return Ok(None);
            };
            let exact = round(problem, &cand)?;
            let qs = c2_queries(&target, &exact)?;
            let t1 = Instant::now();
            let label = format!("{} c2 at scale {sf:.4}", cand.label);
            let pb = progress(qs.len() as u64, &label, opts.progress);
            let verdicts = match session.after_limit() {
                AfterLimit::Skip => prove_until_limit(&qs, &po, &pb),
                AfterLimit::Prove => prove_many(&qs, &po, &pb),
            };
            pb.finish_and_clear();
            self.report.t_prove += t1.elapsed().as_secs_f64();
            debug_verdicts(&label, &qs, &verdicts);
            if verdicts.iter().all(Verdict::is_certified) {
                return Ok(Some(Proved {
                    target,
                    exact,
                    c2: verdicts,
                    session,
                }));
            }
            let mut cex = Vec::new();
            let mut k = 0;
            for node in &target.nodes {
                let mut per = Vec::new();
                for _ in &node.pieces {
                    per.push(counterexamples(&verdicts[k]));
                    k += 1;
                }
                cex.push(per);
            }
            target.add_counterexamples(&cex);
            let round = feedback.as_ref().map_or(0, |f| f.round) + 1;
            feedback = Some(Feedback {
                counterexamples: cex,
                limit_hit: verdicts
                    .iter()
                    .any(|v| matches!(v, Verdict::Inconclusive { .. })),
                round,
            });
        }
    }

    /// Walk the box scale by `plan`; the largest scale that proved.
    pub(crate) fn search(&mut self, plan: &SearchPlan) -> Result<Proved<'a>, String> {
        let two = BigRational::from_integer(BigInt::from(2));
        match plan {
            SearchPlan::Halving { min, steps } => {
                let mut s = BigRational::one();
                let mut fail_hi: Option<BigRational> = None;
                let mut best = loop {
                    if let Some(p) = self.attempt(&s)? {
                        break (s, p);
                    }
                    fail_hi = Some(s.clone());
                    s = &s / &two;
                    if s.to_f64().unwrap_or(0.0) < *min {
                        return Err(format!(
                            "not proved: no scale down to {min} could be certified (tried {:?})",
                            self.report.tried
                        ));
                    }
                };
                if let Some(mut hi) = fail_hi {
                    for _ in 0..*steps {
                        let mid = (&best.0 + &hi) / &two;
                        match self.attempt(&mid)? {
                            Some(p) => best = (mid, p),
                            None => hi = mid,
                        }
                    }
                }
                Ok(best.1)
            }
            SearchPlan::Growing { start, steps } => {
                let Some(first) = self.attempt(start)? else {
                    return Err(format!(
                        "not proved: no {} design proved at the warm start's scale {start} (tried {:?})",
                        self.method.name(),
                        self.report.tried
                    ));
                };
                let mut best = first;
                let mut lo = start.clone();
                let mut hi = (start * &two).min(BigRational::one());
                let mut cand = hi.clone();
                for _ in 0..*steps {
                    if cand <= lo {
                        break;
                    }
                    match self.attempt(&cand)? {
                        Some(p) => {
                            lo = cand.clone();
                            best = p;
                        }
                        None => hi = cand.clone(),
                    }
                    if lo == hi {
                        break;
                    }
                    cand = (&lo + &hi) / &two;
                }
                Ok(best)
            }
        }
    }
}
