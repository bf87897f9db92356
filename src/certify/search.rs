//! Stage 2: the region search, and inside it the counterexample rounds of one attempt.
//!
//! An attempt at a region (a box scale s and, in the level search, a target set E inside
//! the boxes): the [`Target`] of that region, the method's [`Session`] for it, then rounds
//! of propose → round → the level c to aim at → (C2) obligations at c (with `outside`
//! leaves) → prove; a round whose proofs all succeed ends the attempt, otherwise the
//! counterexamples join the target's samples and go back to the method as [`Feedback`],
//! until the method has no further candidate.
//!
//! The searches ([`SearchPlan`]): over the box scale (halving from 1, or growing from a warm
//! start's scale), and the *level search*: boxes = the whole domain, and target sets
//! E = {Σ_i x_iᵀP_ix_i ≤ γc} grown around the best certified region Ω_c (P_i the quadratic
//! part of V_i), keeping the region of largest volume.

use std::fmt;
use std::time::Instant;

use nalgebra::DMatrix;
use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::{One, ToPrimitive};

use super::finish::level_target;
use super::measure::log_volume;
use super::method::{
    progress, AfterLimit, DesignLog, Feedback, LevelStart, Method, SearchPlan, Session,
};
use super::obligations::c2_queries;
use super::peak;
use super::prove::{counterexamples, debug_verdicts, prove_many, prove_until_limit, search_prover};
use super::round::{round, Exact};
use super::target::{Ellipsoid, Target, TargetSpec};
use super::{Certified, CertifyOptions, Report};
use crate::model::problem::Problem;
use crate::sound::prover::Verdict;
use crate::sound::storage::qmat_f64;

/// An attempt that proved (C2) at `level`: its target, exact design, (C2) verdicts and the
/// session that proposed it.
pub(crate) struct Proved<'a> {
    pub(crate) target: Target<'a>,
    pub(crate) exact: Exact,
    pub(crate) c2: Vec<Verdict>,
    pub(crate) level: BigRational,
    pub(crate) session: Box<dyn Session>,
}

impl Proved<'_> {
    /// The log-volume of the region it aims at, Ω = {x ∈ ΠX_i : Σ_i V_i ≤ level}.
    fn log_volume(&self) -> f64 {
        log_volume(
            self.target.problem,
            &self.exact.storage,
            &self.target.scale,
            self.level.to_f64().unwrap_or(0.0),
        )
    }
}

/// One attempted region, for the report.
#[derive(Clone, Debug, PartialEq)]
pub struct Tried {
    /// The box scale s.
    pub scale: f64,
    /// The target set's growth factor γ over the best region so far (0: the boxes).
    pub grow: f64,
    /// Whether (C2) proved.
    pub proved: bool,
    /// A level step that proved but whose certified region was not larger than the best so
    /// far (so the search kept the best one).
    pub not_larger: bool,
}

impl fmt::Display for Tried {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mark = match (self.proved, self.not_larger) {
            (false, _) => "✗",
            (true, false) => "✓",
            (true, true) => "✓ (not larger)",
        };
        if self.grow > 0.0 {
            write!(f, "level ×{:.3} {mark}", self.grow)
        } else {
            write!(f, "scale {:.4} {mark}", self.scale)
        }
    }
}

/// What a search needs besides the region.
pub(crate) struct Ctx<'a, 'm> {
    pub(crate) problem: &'a Problem,
    pub(crate) method: &'m dyn Method,
    pub(crate) opts: &'a CertifyOptions,
    pub(crate) warm: Option<&'a Certified>,
    pub(crate) report: Report,
    pub(crate) log: DesignLog,
    /// What the proofs of each round established, in words (for progress and time limits).
    pub(crate) proved: Vec<String>,
}

/// The error prefix of a run ended by `--time-limit` (the CLI maps it to exit code 3).
pub const TIME_LIMIT: &str = "time limit";

/// A progress line on stderr when progress is on and stderr is not a terminal (where the
/// progress bars show instead), so that a log file shows how far a run got.
pub(crate) fn say(opts: &CertifyOptions, msg: &str) {
    use std::io::IsTerminal;
    if opts.progress && !std::io::stderr().is_terminal() {
        eprintln!("netlyap: {msg}");
    }
}

impl<'a> Ctx<'a, '_> {
    /// One attempt at box scale `s` with target set `within` (growth factor `grow` for the
    /// report); `None` if the method runs out of candidates.
    fn attempt(
        &mut self,
        s: &BigRational,
        within: Option<Ellipsoid>,
        grow: f64,
    ) -> Result<Option<Proved<'a>>, String> {
        self.check_deadline()?;
        let r = self.attempt_inner(s, within);
        let t = Tried {
            scale: s.to_f64().unwrap_or(0.0),
            grow,
            proved: matches!(r, Ok(Some(_))),
            not_larger: false,
        };
        // A level step is reported once the search has compared its region with the best.
        if grow == 0.0 {
            say(self.opts, &format!("{} region {t}", self.method.name()));
        }
        self.report.tried.push(t);
        r
    }

    /// Marks the last level step as proved but not larger (if so) and reports it.
    fn settle_level_step(&mut self, not_larger: bool) {
        if let Some(t) = self.report.tried.last_mut() {
            t.not_larger = t.proved && not_larger;
            let line = format!("{} region {t}", self.method.name());
            say(self.opts, &line);
        }
    }

    fn attempt_inner(
        &mut self,
        s: &BigRational,
        within: Option<Ellipsoid>,
    ) -> Result<Option<Proved<'a>>, String> {
        let (problem, opts) = (self.problem, self.opts);
        peak::boundary("other");
        let t0 = Instant::now();
        let spec = TargetSpec {
            mode: opts.mode,
            scale: s.clone(),
            within,
            split: self.method.drift(),
            samples: self.method.samples(),
            seed: opts.seed,
            progress: opts.progress,
        };
        let mut target = Target::new(problem, &spec)?;
        // A synthesis that fails at this target (a supply fit without a solution, an SDP
        // without one) proves nothing here: the target is not proved, and the search goes on
        // from what it has (a time limit still ends the run).
        let name = self.method.name().to_string();
        let no_candidate = |e: String| -> Result<Option<Proved<'a>>, String> {
            if e.starts_with(TIME_LIMIT) {
                return Err(e);
            }
            say(opts, &format!("{name}: no candidate at this target: {e}"));
            Ok(None)
        };
        let mut session = match self.method.begin(&target, self.warm, &mut self.log) {
            Ok(s) => s,
            Err(e) => {
                self.report.t_synth += t0.elapsed().as_secs_f64();
                peak::boundary("synthesis");
                return no_candidate(e);
            }
        };
        self.report.t_synth += t0.elapsed().as_secs_f64();
        peak::boundary("synthesis");
        let po = search_prover(&opts.prover);
        let sf = s.to_f64().unwrap_or(0.0);
        let mut feedback: Option<Feedback> = None;
        loop {
            peak::boundary("other");
            let t0 = Instant::now();
            let cand = session.propose(&target, feedback.as_ref(), &mut self.log);
            self.report.t_synth += t0.elapsed().as_secs_f64();
            peak::boundary("synthesis");
            let cand = match cand {
                Ok(c) => c,
                Err(e) => return no_candidate(e),
            };
            let Some(cand) = cand else {
                return Ok(None);
            };
            let exact = round(problem, &cand)?;
            let level = level_target(&target, &exact)?;
            let qs = c2_queries(&target, &exact, Some(&level))?;
            peak::boundary("other");
            let t1 = Instant::now();
            let label = format!(
                "{} c2 at scale {sf:.4}, c {:.3e}",
                cand.label,
                level.to_f64().unwrap_or(0.0)
            );
            let pb = progress(qs.len() as u64, &label, opts.progress);
            let skip = matches!(session.after_limit(), AfterLimit::Skip);
            let verdicts = if skip {
                prove_until_limit(&qs, &po, &pb)
            } else {
                prove_many(&qs, &po, &pb)
            };
            pb.finish_and_clear();
            self.report.t_prove += t1.elapsed().as_secs_f64();
            peak::boundary("proofs");
            debug_verdicts(&label, &qs, &verdicts);
            let open: Vec<&str> = qs
                .iter()
                .zip(&verdicts)
                .filter(|(_, v)| !v.is_certified())
                .map(|(q, _)| q.label.as_str())
                .collect();
            let stopped = matches!(opts.prover.deadline, Some(d) if Instant::now() > d);
            let line = format!(
                "{label}: (C2) proved for {}/{} pieces{}",
                qs.len() - open.len(),
                qs.len(),
                if open.is_empty() {
                    String::new()
                } else if stopped {
                    format!(
                        " when the time limit stopped the round (open: {})",
                        open.join(", ")
                    )
                } else {
                    format!(" (not: {})", open.join(", "))
                }
            );
            say(self.opts, &line);
            self.proved.push(line);
            self.check_deadline()?;
            if verdicts.iter().all(Verdict::is_certified) {
                return Ok(Some(Proved {
                    target,
                    exact,
                    c2: verdicts,
                    level,
                    session,
                }));
            }
            let limit_hit = verdicts
                .iter()
                .any(|v| matches!(v, Verdict::Inconclusive { .. }));
            // After a limit in a round that skips, which queries ran (and so which leaves
            // were left unproved) depends on the ranks and threads: such a round gives no
            // counterexamples, so that the next candidate does not depend on them either.
            let mut cex = Vec::new();
            let mut k = 0;
            for node in &target.nodes {
                let mut per = Vec::new();
                for _ in &node.pieces {
                    per.push(if skip && limit_hit {
                        Vec::new()
                    } else {
                        counterexamples(&verdicts[k])
                    });
                    k += 1;
                }
                cex.push(per);
            }
            target.add_counterexamples(&cex);
            let round = feedback.as_ref().map_or(0, |f| f.round) + 1;
            feedback = Some(Feedback {
                counterexamples: cex,
                limit_hit,
                round,
            });
        }
    }

    /// Walk the regions by `plan`; the best region that proved.
    pub(crate) fn search(&mut self, plan: &SearchPlan) -> Result<Proved<'a>, String> {
        let two = BigRational::from_integer(BigInt::from(2));
        match plan {
            SearchPlan::Halving { start, min, steps } => {
                let mut s = start.clone();
                let mut fail_hi: Option<BigRational> = None;
                let mut best = loop {
                    if let Some(p) = self.attempt(&s, None, 0.0)? {
                        break (s, p);
                    }
                    fail_hi = Some(s.clone());
                    s = &s / &two;
                    if s.to_f64().unwrap_or(0.0) < *min {
                        return Err(format!(
                            "not proved: no scale down to {min} could be certified (tried {})",
                            self.tried()
                        ));
                    }
                };
                if let Some(mut hi) = fail_hi {
                    for _ in 0..*steps {
                        let mid = (&best.0 + &hi) / &two;
                        match self.attempt(&mid, None, 0.0)? {
                            Some(p) => best = (mid, p),
                            None => hi = mid,
                        }
                    }
                }
                self.report.box_scale = Some(best.0.clone());
                Ok(best.1)
            }
            SearchPlan::Growing { start, steps } => {
                // The start scale, or up to four halvings below it.
                let mut s = start.clone();
                let mut first = None;
                for _ in 0..5 {
                    if let Some(p) = self.attempt(&s, None, 0.0)? {
                        first = Some(p);
                        break;
                    }
                    s = &s / &two;
                }
                let Some(first) = first else {
                    return Err(format!(
                        "not proved: no {} design proved at the warm start's scale {start} or four halvings below it (tried {})",
                        self.method.name(),
                        self.tried()
                    ));
                };
                let start = &s;
                let mut best = first;
                let mut lo = start.clone();
                let mut hi = (start * &two).min(BigRational::one());
                let mut cand = hi.clone();
                for _ in 0..*steps {
                    if cand <= lo {
                        break;
                    }
                    match self.attempt(&cand, None, 0.0)? {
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
                self.report.box_scale = Some(lo);
                Ok(best)
            }
            SearchPlan::Level { start, grow, steps } => {
                let one = BigRational::one();
                let (mut best, mut best_vol, mut reference) = match start {
                    LevelStart::Boxes(plan) => {
                        let p = self.search(plan)?;
                        let v = p.log_volume();
                        let r = Reference::of(&p.exact.storage, &p.level);
                        (Some(p), v, r)
                    }
                    LevelStart::Warm => {
                        let w = self.warm.ok_or("the level search needs a warm start")?;
                        let storage = w
                            .cert
                            .nodes
                            .iter()
                            .map(|n| n.storage.to_storage())
                            .collect::<Result<Vec<_>, _>>()?;
                        let level = crate::sound::exact::parse_rational(&w.cert.level)
                            .map_err(|e| e.to_string())?;
                        (None, f64::NEG_INFINITY, Reference::of(&storage, &level))
                    }
                };
                // A warm start with a larger region than the box search's is the better
                // reference to grow from (the method still has to beat its own best).
                if let (Some(w), true) = (self.warm, best.is_some()) {
                    let storage = w
                        .cert
                        .nodes
                        .iter()
                        .map(|n| n.storage.to_storage())
                        .collect::<Result<Vec<_>, _>>()?;
                    let level = crate::sound::exact::parse_rational(&w.cert.level)
                        .map_err(|e| e.to_string())?;
                    let scale = crate::sound::exact::parse_rational(&w.cert.scale)
                        .map_err(|e| e.to_string())?;
                    let wv = log_volume(
                        self.problem,
                        &storage,
                        &scale,
                        level.to_f64().unwrap_or(0.0),
                    );
                    if wv > best_vol {
                        reference = Reference::of(&storage, &level);
                    }
                }
                // From a warm start the first target is its own region.
                let mut g = if best.is_none() { 1.0 } else { *grow };
                for _ in 0..*steps {
                    let within = reference.grown(g);
                    let r = self.attempt(&one, Some(within), g)?;
                    if std::env::var_os("NETLYAP_DEBUG").is_some() {
                        eprintln!(
                            "level search: ×{g:.3}: {:?} against {best_vol:.4}",
                            r.as_ref().map(|p| (p.log_volume(), p.level.to_f64()))
                        );
                    }
                    let larger = matches!(&r, Some(p) if p.log_volume() > best_vol + 1e-6);
                    self.settle_level_step(!larger);
                    match r {
                        Some(p) if larger => {
                            best_vol = p.log_volume();
                            reference = Reference::of(&p.exact.storage, &p.level);
                            best = Some(p);
                            g = *grow;
                        }
                        _ if best.is_none() => {
                            return Err(format!(
                            "not proved: no {} design proved on its warm start's region (tried {})",
                            self.method.name(),
                            self.tried()
                        ))
                        }
                        // (C2) proved on the grown target but the region did not grow:
                        // what caps it is not the target but the box faces ((C3)) or the
                        // level the new design reaches inside it, which a smaller target
                        // rarely lifts (none of the committed searches found a larger
                        // region after such a step). Shrinking answers a refutation only.
                        Some(_) => break,
                        None => {
                            g = g.sqrt();
                            if g < 1.05 {
                                break;
                            }
                        }
                    }
                }
                best.ok_or_else(|| "not proved: the level search ended without a region".into())
            }
        }
    }

    /// Err with what was proved so far once the `--time-limit` deadline has passed.
    pub(crate) fn check_deadline(&self) -> Result<(), String> {
        match self.opts.prover.deadline {
            Some(d) if std::time::Instant::now() > d => Err(format!(
                "{TIME_LIMIT} reached: nothing certified; what the proofs established so far: {}",
                if self.proved.is_empty() {
                    "nothing".to_string()
                } else {
                    self.proved.join("; ")
                }
            )),
            _ => Ok(()),
        }
    }

    /// The regions tried so far, in words.
    fn tried(&self) -> String {
        let t: Vec<String> = self.report.tried.iter().map(|t| t.to_string()).collect();
        t.join(", ")
    }
}

/// The region a level search grows from: the quadratic parts P_i of the storage functions
/// and the level c (Ω_c ⊆ {Σ_i x_iᵀP_ix_i ≤ c}, since V_i ≥ x_iᵀP_ix_i).
struct Reference {
    p: Vec<DMatrix<f64>>,
    c: f64,
}

impl Reference {
    fn of(storage: &[crate::sound::storage::Storage], level: &BigRational) -> Reference {
        Reference {
            p: storage.iter().map(|s| qmat_f64(s.p())).collect(),
            c: level.to_f64().unwrap_or(0.0),
        }
    }

    /// E = {Σ_i x_iᵀP_ix_i ≤ γc} with ratio γ (at least 1.5): the region aimed at contains
    /// the reference ellipsoid {Σ_i x_iᵀP_ix_i ≤ c}.
    fn grown(&self, gamma: f64) -> Ellipsoid {
        Ellipsoid {
            s: self.p.iter().map(|p| p / (gamma * self.c)).collect(),
            ratio: gamma.max(1.5),
        }
    }
}
