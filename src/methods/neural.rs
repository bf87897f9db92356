//! The DNL and DNCL methods (`netlyap certify --method dnl|dncl`; the paper's §III and
//! Algorithm 1, DESIGN §7): neural storage functions V_i(x) = |W2 tanh(W1 x)|² + xᵀP_i x
//! (and, for DNCL, secondary gains K_i with v_i = K_i x_i), trained per node against the
//! sampled dissipation loss, coupled through ADMM over the supply rates with the central
//! Z-update an SDP over the network LMI.
//!
//! As a method of the pipeline ([`crate::certify::method`]), in `exact` mode (the true
//! network):
//! - **Warm start**: the quadratic method's certificate gives the first box scale and, per
//!   node, P_i (the quadratic part of V_i, kept fixed so that (C1)'s α stays) and R_i (the
//!   ADMM's Z⁰) where the target's own quadratic design has no positive margin; in the level
//!   search P_i then takes the shape of the domain's inscribed ellipsoid (same total trace).
//! - **Search**: from the warm start's scale upwards ([`SearchPlan::Growing`]).
//! - **Per target** ([`Method::begin`]): the quadratic design of the target (P_i, Z⁰ and the
//!   margin μ), the learners on the target's samples (2000 per piece by default, the
//!   paper's figure for cases I and II), and [`learn::admm`] with per-node retraining in the
//!   R-updates (rayon, deterministic).
//! - **Proposals** ([`Session::propose`]): [`learn::joint_fit`] for supply rates meeting the
//!   local constraints and the network LMI at once; after a rejected proposal its
//!   counterexamples join the samples, the nodes are retrained towards their Z_i and refitted
//!   (up to `rounds` times).
//!
//! The drift f_i(x, 0, v) is spread equally over the pieces ([`DriftSplit::Equal`]): every
//! coupling piece gets its share of the node's own damping, and with DNCL v = K_i x_i enters
//! every piece (B_v = w_p ∂f/∂v), so training K_i acts where the coupling is.

use std::time::Instant;

use nalgebra::DMatrix;

use super::learn::{
    self, AdmmOptions, NeuralStorage, NodeLearner, PieceData, Sample, TrainOptions,
};
use super::quadratic::{self, Aim, Quadratic};
use crate::certify::certificate::mat_from_wire;
use crate::certify::method::{
    progress, seed_for, Candidate, DesignLog, DriftSplit, Feedback, LevelStart, Method, SearchPlan,
    Session, StorageForm,
};
use crate::certify::target::Target;
use crate::certify::{Certified, Mode};
use crate::model::expr::Tape;
use crate::sound::exact::parse_rational;
use crate::sound::query::{box_f64, node_box, Field};
use crate::sound::storage::qmat_f64;

/// The network-LMI margin ε of the Z-update and the fits (the certificate carries ε/2).
const EPS: f64 = 1e-3;
/// The margin μ of the fits (sampled and linearised) and of Z_i¹¹ ⪰ μI.
const MU: f64 = 1e-3;
/// μ where the target's quadratic design has no positive margin.
const MU_FALLBACK: f64 = 1e-2;
/// The default k of [`Neural::shape`] (measured on case I, docs/results.md: 0.1, 0.3 and 0.6
/// gave DNL 0.49, 0.54 and 0.48 of the domain, before ADMM settled nodes whose retraining
/// was not kept).
pub const SHAPE: f64 = 0.3;

/// DNL (storage functions only, v = 0) or DNCL (with secondary gains K_i).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Distributed neural Lyapunov functions.
    Dnl,
    /// Distributed neural Lyapunov functions with secondary controllers.
    Dncl,
}

impl Kind {
    /// The certificate's name of the method.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Dnl => "dnl",
            Kind::Dncl => "dncl",
        }
    }

    /// Parse a method name.
    pub fn parse(s: &str) -> Option<Kind> {
        match s {
            "dnl" => Some(Kind::Dnl),
            "dncl" => Some(Kind::Dncl),
            _ => None,
        }
    }
}

/// The DNL/DNCL method and its options.
#[derive(Clone, Debug)]
pub struct Neural {
    /// DNL or DNCL.
    pub kind: Kind,
    /// Hidden width h of W1 (h × d).
    pub hidden: usize,
    /// Output width m of W2 (m × h).
    pub outputs: usize,
    /// Random samples per (C2) piece (the paper: 2000 for cases I and II, 4000 for III).
    pub samples: usize,
    /// Adam epochs per retraining.
    pub epochs: usize,
    /// ADMM iteration budget per target.
    pub admm_iters: usize,
    /// Counterexample rounds per target.
    pub rounds: usize,
    /// Box-scale attempts above the warm start's scale.
    pub grow_steps: usize,
    /// Attempts of the level search after the box-scale search.
    pub level_steps: usize,
    /// The network part's initial shape ([`NeuralStorage::shape_flat_inside`]): `Some(k)`
    /// at k times the quadratic part on the faces (0: the small random network instead);
    /// `None` (the default): k = [`SHAPE`] where the warm start certifies the whole domain
    /// in exact mode (its region is then capped by the ellipsoid's shape, not by the
    /// dissipation), else the random network.
    pub shape: Option<f64>,
    /// The warm start.
    pub warm: Quadratic,
}

impl Neural {
    /// `kind` with the default options.
    pub fn new(kind: Kind) -> Neural {
        Neural {
            kind,
            hidden: 6,
            outputs: 3,
            samples: 2000,
            epochs: 300,
            admm_iters: 8,
            rounds: 3,
            grow_steps: 3,
            level_steps: 10,
            shape: None,
            warm: Quadratic::default(),
        }
    }
}

/// F_p(z; v = 0) and B_v = ∂F_p/∂v at z, from one tape over [z; v].
struct PieceTape {
    tape: Tape,
    d: usize,
    /// The secondary inputs among the field's variables (all held at 0 in samples).
    n_free: usize,
    /// Columns of B_v computed (0 for DNL).
    nv: usize,
}

impl PieceTape {
    /// `n_free`: the node's secondary inputs (variables after z in `field`); `nv` of them
    /// (the first) get their B_v column.
    fn new(field: &Field, n_free: usize, nv: usize) -> PieceTape {
        let mut pool = field.pool.clone();
        let n = field.dim() as u32;
        let mut outs = field.f.clone();
        for &fj in &field.f {
            for c in 0..nv as u32 {
                outs.push(pool.deriv(fj, n + c));
            }
        }
        PieceTape {
            tape: Tape::new(&pool, &outs),
            d: field.f.len(),
            n_free,
            nv,
        }
    }

    fn sample(&self, z: &[f64]) -> Sample {
        let mut x = z.to_vec();
        x.resize(z.len() + self.n_free, 0.0);
        let o = self.tape.eval_f64(&x);
        Sample {
            z: z.to_vec(),
            f0: o[..self.d].to_vec(),
            bv: DMatrix::from_row_slice(self.d, self.nv, &o[self.d..]),
        }
    }
}

/// R_i = Σ_p E_pᵀQ_pE_p from per-piece matrices.
fn node_supplies(t: &Target, q: &[Vec<DMatrix<f64>>]) -> Vec<DMatrix<f64>> {
    t.nodes
        .iter()
        .zip(q)
        .map(|(node, qi)| {
            let embed: Vec<Vec<usize>> = node.pieces.iter().map(|p| p.embed.clone()).collect();
            learn::assemble_supply(qi, &embed, node.dim)
        })
        .collect()
}

/// One matrix per node.
type PerNode = Vec<DMatrix<f64>>;

/// Replace the storage matrices P_i by the shape of the largest ellipsoid in the boxes
/// X_i = s·D_i (the inscribed one: P_i ∝ diag(1/h_j²), h_j the half-widths), scaled to the
/// same total trace Σ_i tr P_i.
fn domain_shaped(
    problem: &crate::model::problem::Problem,
    scale: &num_rational::BigRational,
    p: &mut PerNode,
) {
    let shapes: PerNode = (0..p.len())
        .map(|i| {
            let bx = box_f64(&node_box(problem, i, scale));
            DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
                bx.len(),
                bx.iter().map(|[l, h]| 4.0 / ((h - l) * (h - l))),
            ))
        })
        .collect();
    let f =
        p.iter().map(|m| m.trace()).sum::<f64>() / shapes.iter().map(|m| m.trace()).sum::<f64>();
    for (pi, q) in p.iter_mut().zip(shapes) {
        *pi = q * f;
    }
}

/// The warm start's P_i and R_i per node.
fn warm_matrices(warm: &Certified) -> Result<(PerNode, PerNode), String> {
    let mut p = Vec::new();
    let mut r = Vec::new();
    for n in &warm.cert.nodes {
        let st = n.storage.to_storage()?;
        p.push(qmat_f64(st.p()));
        r.push(qmat_f64(&mat_from_wire(&n.supply)?));
    }
    Ok((p, r))
}

impl Method for Neural {
    fn name(&self) -> &str {
        self.kind.name()
    }

    fn validate(&self, mode: Mode) -> Result<(), String> {
        if mode == Mode::Bounded {
            return Err(format!(
                "--method {}: only --mode exact (the true network) and linearized are implemented for neural storage functions",
                self.kind.name()
            ));
        }
        if self.hidden == 0 || self.outputs == 0 {
            return Err("--hidden and --outputs must be at least 1".into());
        }
        Ok(())
    }

    fn samples(&self) -> usize {
        self.samples
    }

    fn drift(&self) -> DriftSplit {
        DriftSplit::Equal
    }

    fn warm_start(&self) -> Option<Box<dyn Method>> {
        Some(Box::new(self.warm.clone()))
    }

    fn search(&self, warm: Option<&Certified>) -> Result<SearchPlan, String> {
        let w = warm.ok_or("the neural methods need their warm start")?;
        // From the warm start's box scale upwards in boxes (as the box-scale search of the
        // earlier releases), then the level search from the best box region.
        let start = match &w.report.box_scale {
            Some(s) => s.clone(),
            None => parse_rational(&w.cert.scale).map_err(|e| e.to_string())?,
        };
        Ok(SearchPlan::Level {
            start: LevelStart::Boxes(Box::new(SearchPlan::Growing {
                start,
                steps: self.grow_steps,
            })),
            grow: 4.0,
            steps: self.level_steps,
        })
    }

    fn begin(
        &self,
        target: &Target,
        warm: Option<&Certified>,
        log: &mut DesignLog,
    ) -> Result<Box<dyn Session>, String> {
        let t0 = Instant::now();
        let problem = target.problem;
        let n = problem.nodes.len();
        let warm = warm.ok_or("the neural methods need their warm start")?;
        // Warm start at this target: its own quadratic design if the SDP has a positive
        // margin, else the warm start's certificate. The fits' margin μ: half the quadratic
        // design's where it has one (room between the samples for the proofs), at least MU.
        let (p0, z0, mu) = match quadratic::design(target, Aim::Margin)? {
            Some(d) if d.mu > 0.0 => {
                let z = node_supplies(target, &d.q);
                (d.p, z, (d.mu / 2.0).max(MU))
            }
            _ => {
                let (mut p, r) = warm_matrices(warm)?;
                if target.within.is_some() {
                    // In the level search the boxes are the whole domain and the region is
                    // bounded by (C3) on the box faces; the warm start's P (designed for a
                    // smaller box) would keep its shape at every target. The quadratic part
                    // takes the shape of the largest ellipsoid in the domain instead (the
                    // inscribed one, P ∝ diag(1/h_j²)), at the warm start's total trace; the
                    // training and the gains must make the rest dissipative.
                    domain_shaped(problem, &target.scale, &mut p);
                }
                (p, r, MU_FALLBACK)
            }
        };
        let whole = parse_rational(&warm.cert.scale).is_ok_and(|s| s == num_traits::One::one());
        let shape = self
            .shape
            .unwrap_or(if whole && target.mode == Mode::Exact {
                SHAPE
            } else {
                0.0
            });
        let mut learners = Vec::new();
        let mut tapes: Vec<Vec<PieceTape>> = Vec::new();
        for i in 0..n {
            let node = &problem.nodes[i];
            let d = node.states.len();
            let nv = if self.kind == Kind::Dncl {
                node.secondary.len()
            } else {
                0
            };
            let mut pieces = Vec::new();
            let mut tp = Vec::new();
            for (k, piece) in target.nodes[i].pieces.iter().enumerate() {
                let fd = &piece.data;
                let pt = PieceTape::new(&target.field_free_v(i, k)?, node.secondary.len(), nv);
                pieces.push(PieceData {
                    x_pos: fd.x_pos.clone(),
                    embed: piece.embed.clone(),
                    jac0: fd.jac.clone(),
                    bv0: pt.sample(&vec![0.0; fd.jac.ncols()]).bv,
                    samples: fd.samples.iter().map(|(z, _)| pt.sample(z)).collect(),
                });
                tp.push(pt);
            }
            let dim = target.nodes[i].dim;
            let seed = seed_for(target.seed, &format!("{} neural {i}", problem.name));
            let mut storage = NeuralStorage::init(d, self.hidden, self.outputs, &p0[i], seed);
            if shape > 0.0 {
                let half: Vec<f64> = box_f64(&node_box(problem, i, &target.scale))
                    .iter()
                    .map(|[l, h]| (h - l) / 2.0)
                    .collect();
                storage.shape_flat_inside(&half, shape);
            }
            learners.push(NodeLearner {
                pieces,
                n_u: dim - d,
                dim,
                storage,
                gain: (nv > 0).then(|| DMatrix::zeros(nv, d)),
            });
            tapes.push(tp);
        }
        log.add("setup", t0.elapsed());
        let aopts = AdmmOptions {
            max_iter: self.admm_iters,
            eps: EPS,
            mu,
            train: Some(TrainOptions {
                epochs: self.epochs,
                mu,
                train_gain: self.kind == Kind::Dncl,
                ..TrainOptions::default()
            }),
            // Retrain a node only when its convex fit stays 0.1% (of the mean ‖Z_i⁰‖_F) away
            // from its target: the fit alone then moves R_i, training moves V_i when it must.
            retrain_tol: 1e-3 * z0.iter().map(|z| z.norm()).sum::<f64>() / n.max(1) as f64,
            seed: target.seed,
            ..AdmmOptions::default()
        };
        let sf = num_traits::ToPrimitive::to_f64(&target.scale).unwrap_or(0.0);
        let pb = progress(
            self.admm_iters as u64,
            &format!("{} ADMM at scale {sf:.4}", self.kind.name()),
            target.progress,
        );
        // Budget: stop when, after 3 iterations, the residual is still above 1% of Σ‖Z_i⁰‖_F
        // and has not halved (the local sets and the network LMI do not meet on these
        // samples).
        let zsum: f64 = z0.iter().map(|z| z.norm()).sum();
        let first = std::sync::Mutex::new(None);
        let phi = learn::congruence_phi(target.maps.clone());
        // ‖W2‖_F per node before any training: whether the network part earned its place
        // is read off against the final ones (issue 11).
        let w2_init: Vec<f64> = learners.iter().map(|l| l.storage.w2.norm()).collect();
        let res = learn::admm(&mut learners, &z0, &phi, &aopts, &|k, r| {
            pb.set_position(k as u64);
            pb.set_message(format!("ADMM at {sf:.4}, residual {r:.1e}"));
            let mut f = first.lock().unwrap_or_else(|e| e.into_inner());
            let r0 = *f.get_or_insert(r);
            !(k >= 3 && r > 1e-2 * zsum && r > 0.5 * r0)
        })?;
        pb.finish_and_clear();
        for st in &res.stats {
            log.add("R-updates (training)", st.r_update);
            log.add("Z-updates", st.z_update);
        }
        if std::env::var_os("NETLYAP_DEBUG").is_some() {
            eprintln!(
                "neural at {sf}: mu {mu:e}, ADMM residuals {:?}",
                res.residuals
            );
            for st in &res.stats {
                eprintln!("  train losses {:?}", st.train_loss);
            }
        }
        Ok(Box::new(NeuralSession {
            kind: self.kind,
            rounds: self.rounds,
            meta: [
                ("hidden", self.hidden.into()),
                ("outputs", self.outputs.into()),
                ("epochs", self.epochs.into()),
                ("quadratic_scale", warm.cert.scale.clone().into()),
            ]
            .into_iter()
            .map(|(k, v): (&str, serde_json::Value)| (k.to_string(), v))
            .collect(),
            learners,
            tapes,
            targets: res.z,
            aopts,
            iters: res.residuals.len(),
            residual: res.residuals.last().copied().unwrap_or(0.0),
            converged: res.converged,
            round: 0,
            w2_init,
        }))
    }
}

/// A neural method's state at one target: the learners after ADMM, their Z_i.
struct NeuralSession {
    kind: Kind,
    rounds: usize,
    meta: serde_json::Map<String, serde_json::Value>,
    learners: Vec<NodeLearner>,
    tapes: Vec<Vec<PieceTape>>,
    targets: Vec<DMatrix<f64>>,
    aopts: AdmmOptions,
    iters: usize,
    residual: f64,
    converged: bool,
    /// Counterexample rounds so far.
    round: usize,
    /// ‖W2‖_F per node at initialisation.
    w2_init: Vec<f64>,
}

impl Session for NeuralSession {
    fn propose(
        &mut self,
        target: &Target,
        feedback: Option<&Feedback>,
        log: &mut DesignLog,
    ) -> Result<Option<Candidate>, String> {
        if let Some(fb) = feedback {
            if self.round == self.rounds {
                return Ok(None);
            }
            // Counterexamples join the samples of their piece; retrain towards Z_i and refit.
            let t3 = Instant::now();
            for (i, l) in self.learners.iter_mut().enumerate() {
                for (p, piece) in l.pieces.iter_mut().enumerate() {
                    for z in &fb.counterexamples[i][p] {
                        piece.samples.push(self.tapes[i][p].sample(z));
                    }
                }
            }
            let name = &target.problem.name;
            let seeds: Vec<u64> = (0..self.learners.len())
                .map(|i| seed_for(target.seed, &format!("{name} retrain {i} {}", self.round)))
                .collect();
            let aopts = &self.aopts;
            learn::r_updates(&mut self.learners, &self.targets, aopts, &|i| seeds[i], &[])
                .into_iter()
                .collect::<Result<Vec<_>, String>>()?;
            log.add("fits", t3.elapsed());
            self.round += 1;
        }
        let phi = learn::congruence_phi(target.maps.clone());
        let t1 = Instant::now();
        let fit = learn::joint_fit(&self.learners, &self.targets, &phi, EPS, self.aopts.mu);
        log.add("fits", t1.elapsed());
        let Some(qs) = fit else {
            if std::env::var_os("NETLYAP_DEBUG").is_some() {
                eprintln!("  round {}: joint fit failed", self.round);
            }
            return Ok(None);
        };
        Ok(Some(Candidate {
            storage: self
                .learners
                .iter()
                .map(|l| StorageForm::Neural {
                    w1: l.storage.w1.clone(),
                    w2: l.storage.w2.clone(),
                    p: l.storage.p.clone(),
                })
                .collect(),
            supply: qs,
            gains: self.learners.iter().map(|l| l.gain.clone()).collect(),
            tau: vec![],
            eps: EPS,
            label: format!("{} (round {})", self.kind.name(), self.round),
        }))
    }

    fn meta(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut m = self.meta.clone();
        m.insert("admm_iterations".into(), self.iters.into());
        m.insert("counterexample_rounds".into(), self.round.into());
        m
    }

    fn figures(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut m = serde_json::Map::new();
        m.insert("admm_residual".into(), self.residual.into());
        m.insert("admm_converged".into(), self.converged.into());
        let w2: Vec<String> = self
            .w2_init
            .iter()
            .zip(&self.learners)
            .map(|(a, l)| format!("{a:.3}→{:.3}", l.storage.w2.norm()))
            .collect();
        m.insert("w2_norm_init_to_final".into(), w2.join(" ").into());
        if self.kind == Kind::Dncl {
            let k: Vec<String> = self
                .learners
                .iter()
                .map(|l| format!("{:.3}", l.gain.as_ref().map_or(0.0, |g| g.norm())))
                .collect();
            m.insert("gain_norms".into(), k.join(" ").into());
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::certify::target::exact_pieces;
    use crate::certify::CertifyOptions;
    use crate::model::problem::Problem;
    use crate::sound::query;
    use num_rational::BigRational;
    use num_traits::{One, Zero};

    fn mg3() -> Problem {
        Problem::from_str(&crate::model::cases::builtin("mg3").unwrap(), "mg3").unwrap()
    }

    #[test]
    fn method_names_round_trip() {
        for m in [Kind::Dnl, Kind::Dncl] {
            assert_eq!(Kind::parse(m.name()), Some(m));
        }
        assert_eq!(Kind::parse("quadratic"), None);
    }

    #[test]
    fn bounded_mode_is_refused() {
        let opts = CertifyOptions {
            mode: Mode::Bounded,
            ..CertifyOptions::default()
        };
        let e = crate::certify::run(&mg3(), &Neural::new(Kind::Dnl), &opts).unwrap_err();
        assert!(e.contains("only --mode exact"), "{e}");
    }

    #[test]
    fn piece_tape_gives_the_field_and_its_secondary_jacobian() {
        // mg3 node 0, own piece: f = (−D1 d1 − p1 + v1)/J1 with p1 the own terms; ∂f/∂v1 = 1/J1.
        let p = mg3();
        let pieces = exact_pieces(&p, 0, DriftSplit::OwnPiece);
        let (terms, drift) = &pieces[0];
        let one = BigRational::one();
        let f = query::piece_field_free_v(&p, 0, terms, drift, &one).unwrap();
        let zero_gain = vec![vec![BigRational::zero(); 1]; 1];
        let g = query::piece_field(&p, 0, &zero_gain, terms, drift, &one).unwrap();
        let pt = PieceTape::new(&f, 1, 1);
        let t = Tape::new(&g.pool, &g.f);
        for z in [0.3, -1.2, 2.5] {
            let s = pt.sample(&[z]);
            let want = t.eval_f64(&[z]);
            assert!(
                (s.f0[0] - want[0]).abs() < 1e-12,
                "{} vs {}",
                s.f0[0],
                want[0]
            );
            assert!((s.bv[(0, 0)] - 1.0 / 1.2).abs() < 1e-12, "{}", s.bv[(0, 0)]);
        }
        // A neighbour piece has drift 0 and no v in its deviation: B_v = 0.
        let (terms, drift) = &pieces[1];
        let f = query::piece_field_free_v(&p, 0, terms, drift, &one).unwrap();
        let s = PieceTape::new(&f, 1, 1).sample(&[0.4, -0.7]);
        assert_eq!(s.bv[(0, 0)], 0.0);
    }
}
