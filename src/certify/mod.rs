//! The certification pipeline (`netlyap certify`): one pipeline for every method.
//!
//! ```text
//!            ┌──────────── method (src/methods/: quadratic, dnl, dncl, …) ─────────────┐
//!            │  Method::begin(target)  →  Session::propose(target, feedback) → Candidate │
//!            └──────────────▲─────────────────────────────────────┬────────────────────┘
//!                  Target,  │ Feedback (counterexamples)           │ Candidate (f64)
//!  problem ──► 2 search ──► 1 target ─────────────────────────────┼──────────────────┐
//!              (box scale)  (pieces, fields, samples, U_i, M)      ▼                  │
//!                  ▲                                   3 round (exact rationals)      │
//!                  │                                              ▼                  │
//!                  │ proved / not          5 prove ◄── 4 obligations (C2 queries)    │
//!                  └──────────────────────── (interval branch and bound) ────────────┘
//!                                                │ (C2) proved
//!                                                ▼
//!                        7 finish: level c (C3), C4, C6, α (C1), exact LMI (6), certificate
//!                                                ▼
//!                        8 output: independent checker ══ trust boundary ══► atomic write
//! ```
//!
//! The stages, each a module: [`target`] (1), [`search`] (2), [`round`] (3),
//! [`obligations`] (4), [`prove`] (5), [`lmi`] (6), [`finish`] (7), [`output`] (8); the
//! wire format is [`certificate`], and [`measure`] measures a certificate's region for
//! reports. A method implements [`method::Method`] and does one
//! thing: propose a candidate in floating point for a target, given the feedback of the
//! proofs so far. Everything else is here, and nothing here knows which method it runs.

pub mod central;
pub mod certificate;
pub mod cnl;
pub mod finish;
pub mod lmi;
pub mod measure;
pub mod method;
pub mod obligations;
pub mod output;
pub mod peak;
pub mod prove;
pub mod repair;
pub mod round;
pub mod search;
pub mod target;

use std::time::Instant;

use crate::model::problem::Problem;
use crate::sound::prover::ProverOptions;
use certificate::Certificate;
use method::{DesignLog, Method};

/// The interconnection mode (DESIGN §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Node inputs are the neighbours' outputs: the true network.
    Exact,
    /// The paper's linearised coupling u = My.
    Linearized,
    /// Coupling-term bounds and S-procedure multipliers: the true network.
    Bounded,
}

impl Mode {
    /// The certificate's name of the mode.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Exact => "exact",
            Mode::Linearized => "linearized",
            Mode::Bounded => "bounded",
        }
    }

    /// Parse a mode name.
    pub fn parse(s: &str) -> Option<Mode> {
        Some(match s {
            "exact" => Mode::Exact,
            "linearized" => Mode::Linearized,
            "bounded" => Mode::Bounded,
            _ => return None,
        })
    }
}

/// Options of a certification run.
#[derive(Clone, Debug)]
pub struct CertifyOptions {
    /// Interconnection mode.
    pub mode: Mode,
    /// Seed of every random choice.
    pub seed: u64,
    /// Prover limits (and the deadline of `--time-limit`).
    pub prover: ProverOptions,
    /// Show progress bars.
    pub progress: bool,
}

impl Default for CertifyOptions {
    fn default() -> Self {
        CertifyOptions {
            mode: Mode::Exact,
            seed: 1,
            prover: ProverOptions {
                max_leaves: 60_000,
                ..ProverOptions::default()
            },
            progress: false,
        }
    }
}

/// What a run measured (for the summary and docs/results.md).
#[derive(Clone, Debug, Default)]
pub struct Report {
    /// The certified scale s.
    pub scale: f64,
    /// c.
    pub level: f64,
    /// ε.
    pub epsilon: f64,
    /// The regions tried, in order.
    pub tried: Vec<search::Tried>,
    /// The best box scale of the box-scale search (before a level search), if one ran.
    pub box_scale: Option<num_rational::BigRational>,
    /// Leaves per condition: (c2, c3, c4, c6).
    pub leaves: (usize, usize, usize, usize),
    /// Leaf methods over all trees: (natural, centered, taylor2 and hull-taylor2, outside).
    pub methods: (usize, usize, usize, usize),
    /// Seconds in the method (targets, designs, training): everything before the proofs.
    pub t_synth: f64,
    /// Seconds in interval proofs.
    pub t_prove: f64,
    /// Seconds of the whole run (set for warm starts; the CLI measures its own).
    pub t_total: f64,
    /// Largest inner ball radius of Ω_c (Euclidean, all states).
    pub inner_ball: f64,
    /// The method's figures of the accepted candidate (also in the certificate's `meta`).
    pub design: serde_json::Map<String, serde_json::Value>,
    /// The method's stage times over the run.
    pub times: Vec<(String, f64)>,
    /// Leaves the checker refuted that were split and proved again ([`repair`]).
    pub repairs: usize,
    /// The checker's verdict if it still rejects the certificate after the repairs.
    pub self_check: Option<String>,
}

/// A certified result: the certificate, what was measured, and the warm start's result if
/// the method had one.
#[derive(Clone, Debug)]
pub struct Certified {
    /// The certificate (not yet self-checked or written: see [`output`]).
    pub cert: Certificate,
    /// What was measured.
    pub report: Report,
    /// The warm start's result ([`Method::warm_start`]).
    pub warm: Option<Box<Certified>>,
}

/// Certify `problem` with `method`: the warm start (if the method has one), the region
/// search with counterexample rounds, and the finish. The certificate is not yet checked
/// or written ([`output::check_and_write`] does both).
pub fn run(
    problem: &Problem,
    method: &dyn Method,
    opts: &CertifyOptions,
) -> Result<Certified, String> {
    method.validate(opts.mode)?;
    problem.check_identity_outputs()?;
    let warm = match method.warm_start() {
        Some(w) => {
            let t0 = Instant::now();
            let mut c = run(problem, &*w, opts)
                .map_err(|e| format!("the {} warm start failed: {e}", w.name()))?;
            c.report.t_total = t0.elapsed().as_secs_f64();
            Some(Box::new(c))
        }
        None => None,
    };
    let plan = method.search(warm.as_deref())?;
    let mut ctx = search::Ctx {
        problem,
        method,
        opts,
        warm: warm.as_deref(),
        report: Report::default(),
        log: DesignLog::default(),
        proved: Vec::new(),
    };
    let proved = ctx.search(&plan)?;
    search::say(
        opts,
        &format!(
            "{}: (C2) proved; the level, (C3), the network LMI and the self-check",
            method.name()
        ),
    );
    let mut meta = serde_json::Map::new();
    meta.insert(
        "producer".into(),
        format!("netlyap {}", env!("CARGO_PKG_VERSION")).into(),
    );
    meta.insert("method".into(), method.name().into());
    meta.insert("seed".into(), opts.seed.into());
    meta.insert("samples".into(), method.samples().into());
    let design = proved.session.meta();
    meta.extend(design.clone());
    let mut report = std::mem::take(&mut ctx.report);
    report.design = design;
    report.design.extend(proved.session.figures());
    report.times = ctx.log.times().to_vec();
    let (cert, report) = finish::finish(
        &proved.target,
        &proved.exact,
        proved.c2,
        &proved.level,
        opts,
        report,
        serde_json::Value::Object(meta),
    )
    .map_err(|e| match ctx.check_deadline() {
        Err(t) => t,
        Ok(()) => e,
    })?;
    Ok(Certified { cert, report, warm })
}
