//! The method interface: the one thing a method does is propose a candidate.
//!
//! A method (quadratic, dnl, dncl, …) is asked, for one [`Target`] (the problem, the mode,
//! the box scale, the (C2) pieces with their fields and samples) and the [`Feedback`] of
//! the proofs of its previous candidates, for a [`Candidate`] in floating point: storage
//! functions, supply rates, gains. Everything else — the region search, sampling, rounding
//! to exact rationals, the proof obligations, proving, counterexample rounds, the exact
//! LMI, the certificate, the self-check and the write — is the pipeline's
//! ([`crate::certify`]). A method never sees those stages, and the pipeline never knows
//! which method it runs: it only reads the properties a method declares here.
//!
//! A new method is a type implementing [`Method`] (its per-target state is a [`Session`])
//! in `src/methods/`, registered by name in [`crate::methods::by_name`].

use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::DMatrix;
use num_rational::BigRational;

use super::target::Target;
use super::{Certified, Mode};

/// A storage function V_i in floating point, as a method proposes it.
#[derive(Clone, Debug, PartialEq)]
pub enum StorageForm {
    /// V(x) = xᵀPx (P symmetric).
    Quadratic {
        /// P.
        p: DMatrix<f64>,
    },
    /// V(x) = |W2 tanh(W1 x)|² + xᵀPx (no biases).
    Neural {
        /// W1 (h × d).
        w1: DMatrix<f64>,
        /// W2 (m × h).
        w2: DMatrix<f64>,
        /// P (symmetric).
        p: DMatrix<f64>,
    },
}

/// A candidate in floating point. The pipeline rounds it to exact rationals (symmetric
/// matrices by their symmetric part, every entry to a multiple of 2⁻²⁴), builds the proof
/// obligations and proves them; nothing in it is trusted.
#[derive(Clone, Debug)]
pub struct Candidate {
    /// V_i, one per node.
    pub storage: Vec<StorageForm>,
    /// Per node, one matrix per piece of its target: Q_p over the piece's coordinates z_p
    /// (exact mode), or the supply rate R_i over [u_i; x_i] (linearized, bounded).
    pub supply: Vec<Vec<DMatrix<f64>>>,
    /// K_i per node (v_i = K_i x_i); `None` is K_i = 0.
    pub gains: Vec<Option<DMatrix<f64>>>,
    /// Bounded mode: the S-procedure multipliers τ_k ≥ 0, one per coupling term.
    pub tau: Vec<f64>,
    /// The network-LMI margin the design meets (Φ ⪯ −εI); the certificate carries ε/2,
    /// rounded down.
    pub eps: f64,
    /// A short label for progress and debugging output (e.g. "taylor2").
    pub label: String,
}

/// What the proofs of a rejected candidate said, for the next proposal.
#[derive(Clone, Debug)]
pub struct Feedback {
    /// Per node, per piece: points of unproved or refuted (C2) leaves (they have also
    /// joined that piece's samples in the target).
    pub counterexamples: Vec<Vec<Vec<Vec<f64>>>>,
    /// Some (C2) query hit a search limit of the prover (its leaves are too hard, rather
    /// than the candidate being refuted).
    pub limit_hit: bool,
    /// How many candidates were rejected at this target so far (1 for the first feedback).
    pub round: usize,
}

/// How the drift f_i(x, 0, v) is spread over a node's (C2) pieces in exact mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DriftSplit {
    /// All of it on the node's own piece (the terms reading only the node itself).
    OwnPiece,
    /// Equal shares over all pieces (so that v = K x reaches every coupling piece).
    Equal,
}

/// How the pipeline walks the box scale s (the certified boxes are X_i = s·D_i).
#[derive(Clone, Debug, PartialEq)]
pub enum SearchPlan {
    /// From s = `start` (1 unless told otherwise), halve until an attempt proves (not below
    /// `min`), then bisect between the largest proved and the smallest failed scale, `steps`
    /// attempts (none if `start` proves).
    Halving {
        /// The first scale tried.
        start: BigRational,
        /// The smallest scale tried.
        min: f64,
        /// Bisection attempts after the first success.
        steps: usize,
    },
    /// `start` must prove (else up to four halvings below it); then min(2·start, 1) and
    /// bisection towards it, at most `steps` attempts above the scale that proved.
    Growing {
        /// The first scale (e.g. a warm start's).
        start: BigRational,
        /// Attempts above `start`.
        steps: usize,
    },
    /// The level search: boxes = the whole domain (s = 1), and target sets
    /// E = {Σ_i x_iᵀP_ix_i ≤ γc} around the best region Ω_c so far (P_i the quadratic part
    /// of V_i); after a success (a larger region) γ is `grow` again, after a refutation √γ,
    /// until γ < 1.05 or `steps` attempts. A target that proves without a larger region ends
    /// the search: the region is capped by something else (the box faces of (C3), or the level
    /// the design reaches), which a smaller target rarely lifts.
    Level {
        /// Where the first region comes from.
        start: LevelStart,
        /// The growth factor γ of the level (the radius grows by √γ).
        grow: f64,
        /// Attempts.
        steps: usize,
    },
}

/// The first region of a level search.
#[derive(Clone, Debug, PartialEq)]
pub enum LevelStart {
    /// A box-scale search ([`SearchPlan::Halving`] or [`SearchPlan::Growing`]); its best
    /// region is the first reference.
    Boxes(Box<SearchPlan>),
    /// The warm start's region (its certificate's V_i and c), which must prove first.
    Warm,
}

/// Whether the pipeline proves the remaining (C2) queries of a candidate once one has hit a
/// search limit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AfterLimit {
    /// Skip them, and end those under way: the method proposes differently after a search
    /// limit anyway. Such a round gives the method no counterexamples (which queries ran
    /// depends on the ranks and threads), only `limit_hit`. Only saves time.
    Skip,
    /// Prove them all: their counterexamples feed the next proposal.
    Prove,
}

/// Named wall times of a method's stages, summed over a run (for its summary line).
#[derive(Clone, Debug, Default)]
pub struct DesignLog {
    times: Vec<(String, f64)>,
}

impl DesignLog {
    /// Add `d` to the stage `name` (created on first use, in that order).
    pub fn add(&mut self, name: &str, d: Duration) {
        let s = d.as_secs_f64();
        match self.times.iter_mut().find(|(n, _)| n == name) {
            Some((_, t)) => *t += s,
            None => self.times.push((name.to_string(), s)),
        }
    }

    /// Seconds spent in stage `name` (0 if never logged).
    pub fn get(&self, name: &str) -> f64 {
        self.times
            .iter()
            .find(|(n, _)| n == name)
            .map_or(0.0, |(_, t)| *t)
    }

    /// All stages, in the order first logged.
    pub fn times(&self) -> &[(String, f64)] {
        &self.times
    }
}

/// A way of proposing candidates.
pub trait Method {
    /// The name written to the certificate's `meta.method` (e.g. `quadratic`, `dnl`).
    fn name(&self) -> &str;

    /// Whether the method runs in `mode` with its options; the error names what is not
    /// supported.
    fn validate(&self, mode: Mode) -> Result<(), String>;

    /// Random samples per (C2) piece in the targets.
    fn samples(&self) -> usize;

    /// How the drift is spread over a node's pieces (exact mode).
    fn drift(&self) -> DriftSplit {
        DriftSplit::OwnPiece
    }

    /// A method whose certificate this one starts from (run by the pipeline first, with the
    /// same options), if any.
    fn warm_start(&self) -> Option<Box<dyn Method>> {
        None
    }

    /// The box-scale search, given the warm start's result (if [`Method::warm_start`]).
    fn search(&self, warm: Option<&Certified>) -> Result<SearchPlan, String>;

    /// Start proposing at one target.
    fn begin(
        &self,
        target: &Target,
        warm: Option<&Certified>,
        log: &mut DesignLog,
    ) -> Result<Box<dyn Session>, String>;
}

/// A method's state at one target: the proposals and what it learned from their proofs.
pub trait Session {
    /// The next candidate: the first with `feedback = None`, then after each rejected one
    /// with what its proofs said (the target's samples then include the counterexamples).
    /// `None`: the method has no (further) candidate at this target.
    fn propose(
        &mut self,
        target: &Target,
        feedback: Option<&Feedback>,
        log: &mut DesignLog,
    ) -> Result<Option<Candidate>, String>;

    /// What the pipeline does after a search limit (see [`AfterLimit`]).
    fn after_limit(&self) -> AfterLimit {
        AfterLimit::Prove
    }

    /// Method-specific figures of the accepted candidate, for the certificate's `meta`
    /// and the report (e.g. ADMM iterations).
    fn meta(&self) -> serde_json::Map<String, serde_json::Value> {
        serde_json::Map::new()
    }

    /// Figures for the report only (not written to the certificate).
    fn figures(&self) -> serde_json::Map<String, serde_json::Value> {
        serde_json::Map::new()
    }
}

/// A deterministic seed for a label: FNV-1a of the label's bytes, started from `base`.
pub fn seed_for(base: u64, label: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ base;
    for b in label.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// A progress bar of `n` steps (hidden unless `on`).
pub fn progress(n: u64, msg: &str, on: bool) -> ProgressBar {
    if !on {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(n);
    pb.set_style(
        ProgressStyle::with_template("{msg:>28} [{bar:30}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_message(msg.to_string());
    pb
}
