//! The nodes of the ADMM, their R-update with retraining, ADMM itself and the joint fit.

use super::*;

// ---------------------------------------------------------------------------------------
// Nodes and ADMM
// ---------------------------------------------------------------------------------------

/// One (C2) piece of a node as the learner sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct PieceData {
    /// Positions of x_i among the piece coordinates z.
    pub x_pos: Vec<usize>,
    /// E_p: positions of z's coordinates in the node's [u_i; x_i].
    pub embed: Vec<usize>,
    /// ∂F_p/∂z(0) at v = 0 (d × |z|).
    pub jac0: DMatrix<f64>,
    /// ∂F_p/∂v(0) (d × n_v; d × 0 without secondary inputs).
    pub bv0: DMatrix<f64>,
    /// Samples (training set, also the sampled constraints of the fit).
    pub samples: Vec<Sample>,
}

/// A node in the ADMM: its pieces, and the current storage function and gain.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeLearner {
    /// The pieces (one in linearized/bounded mode).
    pub pieces: Vec<PieceData>,
    /// |u_i|.
    pub n_u: usize,
    /// |u_i| + d_i (the size of R_i).
    pub dim: usize,
    /// V_i.
    pub storage: NeuralStorage,
    /// K_i (`None`: DNL, v = 0).
    pub gain: Option<DMatrix<f64>>,
}

/// The result of one node's R-update.
#[derive(Clone, Debug, PartialEq)]
pub struct RStep {
    /// Q_p per piece.
    pub q: Vec<DMatrix<f64>>,
    /// R_i = Σ_p E_pᵀQ_pE_p.
    pub r: DMatrix<f64>,
    /// ‖R_i − target‖_F.
    pub dist: f64,
    /// The loss of the retraining, if V_i (and K_i) were retrained and kept.
    pub train_loss: Option<f64>,
    /// V_i (and K_i) were retrained, and the refit was not closer to the target.
    pub futile: bool,
}

/// ADMM options.
#[derive(Clone, Debug, PartialEq)]
pub struct AdmmOptions {
    /// Stop when Σ_i ‖R_i − Z_i‖_F ≤ η (default 1e-6, the paper's).
    pub eta: f64,
    /// Iteration budget (default 50).
    pub max_iter: usize,
    /// ε of the network LMI in the Z-update (default 1e-3).
    pub eps: f64,
    /// μ of the fits (sampled and linearised margins) and of the Z_i¹¹ ⪰ μI block (default
    /// 1e-3).
    pub mu: f64,
    /// Retraining in the R-update; `None` (default): V_i, K_i stay fixed and the R-update is
    /// the convex fit only (then ADMM is convex and converges whenever the sets intersect).
    pub train: Option<TrainOptions>,
    /// Retrain only if the fit's ‖R_i − target‖_F exceeds this (default 1e-6).
    pub retrain_tol: f64,
    /// Base seed of the per-node, per-iteration training seeds (default 0).
    pub seed: u64,
}

impl Default for AdmmOptions {
    fn default() -> Self {
        AdmmOptions {
            eta: 1e-6,
            max_iter: 50,
            eps: 1e-3,
            mu: 1e-3,
            train: None,
            retrain_tol: 1e-6,
            seed: 0,
        }
    }
}

/// Timings and residual of one ADMM iteration.
#[derive(Clone, Debug, PartialEq)]
pub struct IterStats {
    /// Σ_i ‖R_i − Z_i‖_F after the iteration.
    pub residual: f64,
    /// Wall time of the (parallel) R-update.
    pub r_update: Duration,
    /// Wall time of the Z-update.
    pub z_update: Duration,
    /// Per node: the retraining loss if V_i was retrained and kept.
    pub train_loss: Vec<Option<f64>>,
    /// Per node: V_i was retrained and not kept (it is not retrained again in the run).
    pub futile: Vec<bool>,
}

/// The outcome of [`admm`].
#[derive(Clone, Debug, PartialEq)]
pub struct AdmmResult {
    /// Σ_i ‖R_i − Z_i‖_F ≤ η was reached.
    pub converged: bool,
    /// Per node, per piece: the Q_p of the last R-update.
    pub q: Vec<Vec<DMatrix<f64>>>,
    /// The last R_i.
    pub r: Vec<DMatrix<f64>>,
    /// The last Z_i (these satisfy the network LMI with margin ε).
    pub z: Vec<DMatrix<f64>>,
    /// The last S_i.
    pub s: Vec<DMatrix<f64>>,
    /// The residual of every iteration.
    pub residuals: Vec<f64>,
    /// Per-iteration statistics.
    pub stats: Vec<IterStats>,
}

impl NodeLearner {
    /// The embeddings E_p of the pieces.
    pub fn embeds(&self) -> Vec<Vec<usize>> {
        self.pieces.iter().map(|p| p.embed.clone()).collect()
    }

    /// The pieces evaluated at the current V_i, K_i.
    pub fn piece_fits(&self) -> Vec<PieceFit> {
        self.pieces
            .iter()
            .map(|p| {
                PieceFit::new(
                    &self.storage,
                    self.gain.as_ref(),
                    &p.jac0,
                    &p.bv0,
                    &p.x_pos,
                    &p.samples,
                )
            })
            .collect()
    }

    /// The Z-update constraints of this node.
    pub fn z_block(&self, mu: f64) -> ZBlock {
        ZBlock::from_embedding(self.n_u, self.dim, &self.embeds(), mu)
    }

    /// Fit at the current V_i, K_i: (Q_p, R_i, ‖R_i − target‖_F).
    fn fit(
        &self,
        target: &DMatrix<f64>,
        mu: f64,
    ) -> Option<(Vec<DMatrix<f64>>, DMatrix<f64>, f64)> {
        let embed = self.embeds();
        let q = fit_supply(&self.piece_fits(), target, &embed, mu)?;
        let r = assemble_supply(&q, &embed, self.dim);
        let dist = (&r - target).norm();
        Some((q, r, dist))
    }

    /// The R-update for `target` = Z_i − S_i: fit the supply rate given V_i, K_i
    /// ([`fit_supply`]); if it stays farther than `opts.retrain_tol` from the target and
    /// training is on, retrain V_i (and K_i), warm-started, against the least-norm piece
    /// split of the target ([`split_target`]) with `seed`, refit, and keep the new V_i, K_i
    /// only if the refit is closer to the target. Deterministic in its inputs. `self` is not
    /// changed: the step comes with the retrained V_i, K_i if they are kept (what
    /// [`crate::dist::map`] moves between ranks; [`r_updates`] stores them).
    pub fn r_step(
        &self,
        target: &DMatrix<f64>,
        opts: &AdmmOptions,
        seed: u64,
        may_train: bool,
    ) -> Result<(RStep, Option<Retrained>), String> {
        let mut kept = None;
        let (mut q, mut r, mut dist) = self
            .fit(target, opts.mu)
            .ok_or_else(|| "supply fit failed".to_string())?;
        let mut train_loss = None;
        let mut futile = false;
        if let Some(topts) = opts.train.as_ref().filter(|_| may_train) {
            if dist > opts.retrain_tol {
                let split = split_target(target, &self.embeds());
                let pieces: Vec<PieceTarget> = self
                    .pieces
                    .iter()
                    .zip(split)
                    .map(|(p, q)| PieceTarget {
                        q,
                        x_pos: p.x_pos.clone(),
                        samples: p.samples.clone(),
                    })
                    .collect();
                let mut k = self.gain.clone();
                let topts = TrainOptions {
                    seed,
                    ..topts.clone()
                };
                let res = train_node(&pieces, &self.storage, k.as_mut(), &topts);
                let cand = NodeLearner {
                    storage: res.storage,
                    gain: k,
                    ..self.clone()
                };
                if let Some((q2, r2, d2)) = cand.fit(target, opts.mu) {
                    if d2 < dist {
                        (q, r, dist) = (q2, r2, d2);
                        kept = Some((cand.storage, cand.gain));
                        train_loss = Some(res.loss);
                    }
                }
                futile = kept.is_none();
            }
        }
        Ok((
            RStep {
                q,
                r,
                dist,
                train_loss,
                futile,
            },
            kept,
        ))
    }
}

/// A retrained storage function and gain (V_i, K_i).
pub type Retrained = (NeuralStorage, Option<DMatrix<f64>>);

/// The R-updates of all nodes for their targets, in node order: over the MPI ranks and
/// rayon's threads ([`crate::dist::map_balanced`]); the kept V_i, K_i are stored in `nodes`. The
/// seed of node i is `seed(i)`; node i is not retrained where `settled[i]` (an empty slice:
/// every node may be).
pub fn r_updates(
    nodes: &mut [NodeLearner],
    targets: &[DMatrix<f64>],
    opts: &AdmmOptions,
    seed: &(dyn Fn(usize) -> u64 + Sync),
    settled: &[bool],
) -> Vec<Result<RStep, String>> {
    let pairs: Vec<(&NodeLearner, &DMatrix<f64>)> = nodes.iter().zip(targets).collect();
    let n = pairs.len();
    let steps = crate::dist::map_balanced(
        &pairs,
        |i, _| format!("r-update of node {i} of {n}"),
        |i, (node, t)| {
            let may = !settled.get(i).copied().unwrap_or(false);
            (node.r_step(t, opts, seed(i), may), true)
        },
    );
    nodes
        .iter_mut()
        .zip(steps)
        .map(|(node, st)| {
            st.map(|(step, kept)| {
                if let Some((storage, gain)) = kept {
                    node.storage = storage;
                    node.gain = gain;
                }
                step
            })
        })
        .collect()
}

/// splitmix64 of (base, node, iteration): the training seed of one R-update.
pub(super) fn mix_seed(base: u64, node: usize, iter: usize) -> u64 {
    let mut x = base
        ^ (node as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ (iter as u64).wrapping_mul(0xd1b5_4a32_d192_ed03);
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// ADMM over the supply rates (paper eq. RZS-update, Algorithm 1), starting from Z⁰ = `z0`,
/// S⁰ = 0: per iteration k,
/// 1. R-update per node, in parallel with rayon, collected in node order
///    ([`r_updates`]: [`NodeLearner::r_step`] for target Z_i − S_i; V_i, K_i are updated in `nodes`),
/// 2. Z-update ([`z_update`] of R_i + S_i with `phi`, ε = `opts.eps` and each node's
///    [`ZBlock`]),
/// 3. S_i ← S_i + R_i − Z_i,
///
/// until Σ_i ‖R_i − Z_i‖_F ≤ η or `opts.max_iter` iterations. `progress(k, residual)` is
/// called on the calling thread after iteration k (1-based); returning `false` stops the
/// loop there (the caller's budget, e.g. a residual that stalls). Every node's work is
/// single-threaded and seeded by (opts.seed, node, iteration), so the outcome does not
/// depend on the number of rayon threads. Errors: shape mismatch, or a fit or the Z-update
/// failing (with the iteration and node).
pub fn admm(
    nodes: &mut [NodeLearner],
    z0: &[DMatrix<f64>],
    phi: &dyn Fn(&[AffMat]) -> SparseSym,
    opts: &AdmmOptions,
    progress: &dyn Fn(usize, f64) -> bool,
) -> Result<AdmmResult, String> {
    if z0.len() != nodes.len()
        || z0
            .iter()
            .zip(nodes.iter())
            .any(|(z, n)| z.shape() != (n.dim, n.dim))
    {
        return Err("admm: z0 must hold one dim × dim matrix per node".into());
    }
    let blocks: Vec<ZBlock> = nodes.iter().map(|n| n.z_block(opts.mu)).collect();
    let mut z: Vec<DMatrix<f64>> = z0.iter().map(sym).collect();
    let mut s: Vec<DMatrix<f64>> = z
        .iter()
        .map(|m| DMatrix::zeros(m.nrows(), m.ncols()))
        .collect();
    let mut q = Vec::new();
    let mut r = Vec::new();
    let mut residuals = Vec::new();
    let mut stats = Vec::new();
    let mut converged = false;
    // A node whose retraining once failed to bring its fit closer is not retrained again in
    // this run: the fit alone moves its R_i from then on.
    let mut settled = vec![false; nodes.len()];
    for it in 0..opts.max_iter {
        let t0 = Instant::now();
        let targets: Vec<DMatrix<f64>> = z.iter().zip(&s).map(|(z, s)| z - s).collect();
        let seed = |i| mix_seed(opts.seed, i, it);
        let steps: Vec<RStep> = r_updates(nodes, &targets, opts, &seed, &settled)
            .into_iter()
            .enumerate()
            .map(|(i, st)| st.map_err(|e| format!("admm iteration {}: node {i}: {e}", it + 1)))
            .collect::<Result<_, _>>()?;
        let t1 = Instant::now();
        let train_loss = steps.iter().map(|st| st.train_loss).collect();
        let futile = steps.iter().map(|st| st.futile).collect();
        for (f, st) in settled.iter_mut().zip(&steps) {
            *f |= st.futile;
        }
        q = steps.iter().map(|st| st.q.clone()).collect();
        r = steps.into_iter().map(|st| st.r).collect::<Vec<_>>();
        let rps: Vec<DMatrix<f64>> = r.iter().zip(&s).map(|(r, s)| r + s).collect();
        z = crate::dist::root(|| z_update(&rps, phi, opts.eps, &blocks))
            .ok_or_else(|| format!("admm iteration {}: Z-update failed", it + 1))?;
        let t2 = Instant::now();
        let mut residual = 0.0;
        for ((si, ri), zi) in s.iter_mut().zip(&r).zip(&z) {
            *si += ri - zi;
            residual += (ri - zi).norm();
        }
        residuals.push(residual);
        stats.push(IterStats {
            residual,
            r_update: t1 - t0,
            z_update: t2 - t1,
            train_loss,
            futile,
        });
        let go_on = progress(it + 1, residual);
        if residual <= opts.eta {
            converged = true;
            break;
        }
        if !go_on {
            break;
        }
    }
    Ok(AdmmResult {
        converged,
        q,
        r,
        z,
        s,
        residuals,
        stats,
    })
}

/// The convex problem ADMM solves, in one SDP, for fixed V_i, K_i: piece matrices Q_p for
/// every node meeting the local constraints of [`fit_supply`] and, with R_i = Σ_p E_pᵀQ_pE_p,
/// the network LMI −Φ(R) − εI ⪰ 0, minimising Σ_i ‖R_i − targets_i‖_F² (+ the 10⁻⁶ tie
/// break). Recommended as the last step before rationalising (targets = ADMM's Z_i): its
/// Q_p satisfy both sides at once. `None` if infeasible or the solver fails.
pub fn joint_fit(
    nodes: &[NodeLearner],
    targets: &[DMatrix<f64>],
    phi: &dyn Fn(&[AffMat]) -> SparseSym,
    eps: f64,
    mu: f64,
) -> Option<Vec<Vec<DMatrix<f64>>>> {
    if targets.len() != nodes.len() {
        return None;
    }
    let mut sdp = Sdp::new();
    let mut qs: Vec<Vec<SymMat>> = Vec::new();
    let mut rs: Vec<AffMat> = Vec::new();
    let rho = FIT_REG.sqrt();
    for (node, t) in nodes.iter().zip(targets) {
        if t.shape() != (node.dim, node.dim) {
            return None;
        }
        let mut qn = Vec::new();
        for pf in node.piece_fits() {
            let qp = add_piece_fit(&mut sdp, &pf, mu)?;
            let z = DMatrix::zeros(qp.n(), qp.n());
            sdp.minimize_sq_frobenius_distance(&qp.as_mat().scale(rho), &z)
                .ok()?;
            qn.push(qp);
        }
        let qa: Vec<&AffMat> = qn.iter().map(|q| q.as_mat()).collect();
        let r = assemble_aff(&qa, &node.embeds(), node.dim);
        sdp.minimize_sq_frobenius_distance(&r, &sym(t)).ok()?;
        rs.push(r);
        qs.push(qn);
    }
    sdp.psd_sparse(&lmi_slack(&phi(&rs), eps)).ok()?;
    let sol = sdp.solve(&SolveOptions::default());
    if !sol.status.is_solved() {
        return None;
    }
    Some(
        qs.iter()
            .map(|qn| qn.iter().map(|q| sol.matrix(q.as_mat())).collect())
            .collect(),
    )
}
