//! The SDP model (constraints, objective) and its solution through clarabel.

use super::*;

// ---------------------------------------------------------------------------------------
// The model
// ---------------------------------------------------------------------------------------

/// A semidefinite program under construction (module docs for the maths and conventions).
#[derive(Clone, Debug)]
pub struct Sdp {
    id: u64,
    nvars: usize,
    pub(super) zero_rows: Vec<AffExpr>,
    pub(super) nonneg_rows: Vec<AffExpr>,
    /// Each cone: (t, x₁, …, x_k), k ≥ 1.
    socs: Vec<Vec<AffExpr>>,
    /// Each cone: (n, its svec rows already scaled by √2 off the diagonal, as (svec index,
    /// row) for the rows that are not structural zeros, in increasing index), n ≥ 2.
    pub(super) psds: Vec<(usize, Vec<(usize, AffExpr)>)>,
    /// Linear objective set by `minimize`.
    objective: AffExpr,
    /// Affine part accumulated by the quadratic terms (linear and constant terms of the
    /// expanded squares).
    quad_affine: AffExpr,
    /// Clarabel's P (objective ½xᵀPx), upper triangle, keyed (column, row), row ≤ column.
    quad: BTreeMap<(usize, usize), f64>,
}

impl Default for Sdp {
    fn default() -> Self {
        Self::new()
    }
}

impl Sdp {
    /// An empty model (no variables, no constraints, objective 0).
    pub fn new() -> Self {
        Sdp {
            id: NEXT_MODEL_ID.fetch_add(1, Ordering::Relaxed),
            nvars: 0,
            zero_rows: Vec::new(),
            nonneg_rows: Vec::new(),
            socs: Vec::new(),
            psds: Vec::new(),
            objective: AffExpr::zero(),
            quad_affine: AffExpr::zero(),
            quad: BTreeMap::new(),
        }
    }

    /// Number of scalar variables so far.
    pub fn num_vars(&self) -> usize {
        self.nvars
    }

    /// A new free scalar variable.
    pub fn var(&mut self) -> Var {
        let v = Var {
            model: self.id,
            index: self.nvars,
        };
        self.nvars += 1;
        v
    }

    /// n new free scalar variables.
    pub fn vars(&mut self, n: usize) -> Vec<Var> {
        (0..n).map(|_| self.var()).collect()
    }

    /// A symmetric n×n matrix of n(n+1)/2 new free variables, created in PSD-triangle
    /// order (upper triangle, column by column).
    pub fn sym_matrix(&mut self, n: usize) -> SymMat {
        let vars = self.vars(n * (n + 1) / 2);
        let mat = AffMat::from_fn(n, n, |i, j| AffExpr::from(vars[svec_index(i, j)]));
        SymMat { vars, mat }
    }

    fn check_expr(&self, e: &AffExpr, what: &'static str) -> Result<(), SdpError> {
        if !(e.model == NO_MODEL || e.model == self.id)
            || e.terms.last().is_some_and(|&(i, _)| i >= self.nvars)
        {
            return Err(SdpError::ForeignVariable);
        }
        if !e.is_finite() {
            return Err(SdpError::NonFinite(what));
        }
        Ok(())
    }

    fn check_var(&self, v: Var) -> Result<(), SdpError> {
        if v.model == self.id && v.index < self.nvars {
            Ok(())
        } else {
            Err(SdpError::ForeignVariable)
        }
    }

    /// The constraint e(x) = 0.
    pub fn eq(&mut self, e: impl Into<AffExpr>) -> Result<(), SdpError> {
        let e = e.into();
        self.check_expr(&e, "eq constraint")?;
        self.zero_rows.push(e);
        Ok(())
    }

    /// The constraint e(x) ≥ 0.
    pub fn nonneg(&mut self, e: impl Into<AffExpr>) -> Result<(), SdpError> {
        let e = e.into();
        self.check_expr(&e, "nonneg constraint")?;
        self.nonneg_rows.push(e);
        Ok(())
    }

    /// The second-order cone constraint ‖(x₁, …, x_k)‖₂ ≤ t (`SecondOrderConeT(k + 1)`
    /// with slack (t, x₁, …, x_k)). With k = 0 it is t ≥ 0.
    pub fn soc(&mut self, t: impl Into<AffExpr>, x: &[AffExpr]) -> Result<(), SdpError> {
        let t = t.into();
        self.check_expr(&t, "soc constraint")?;
        for e in x {
            self.check_expr(e, "soc constraint")?;
        }
        if x.is_empty() {
            self.nonneg_rows.push(t);
        } else {
            let mut cone = Vec::with_capacity(x.len() + 1);
            cone.push(t);
            cone.extend_from_slice(x);
            self.socs.push(cone);
        }
        Ok(())
    }

    /// ‖X‖_F ≤ t, as one second-order cone. If X is exactly symmetric, the cone holds the
    /// diagonal and √2 times the strict upper triangle (the same norm, half the size);
    /// otherwise all entries.
    pub fn frobenius_le(&mut self, t: impl Into<AffExpr>, x: &AffMat) -> Result<(), SdpError> {
        let entries: Vec<AffExpr> = if x.is_exactly_symmetric() {
            let mut v = Vec::with_capacity(x.rows * (x.rows + 1) / 2);
            for j in 0..x.cols {
                for i in 0..=j {
                    let e = x.at(i, j);
                    v.push(if i == j {
                        e.clone()
                    } else {
                        e.scale(std::f64::consts::SQRT_2)
                    });
                }
            }
            v
        } else {
            x.data.clone()
        };
        self.soc(t, &entries)
    }

    /// The LMI X ⪰ 0 for a square, symmetric X (module docs: PSD triangle convention).
    ///
    /// Errors: `NotSquare`; `NotSymmetric` if X_ij and X_ji differ by more than
    /// [`SYMMETRY_RTOL`] times the largest coefficient of X; `NonFinite`;
    /// `ForeignVariable`. Nothing is added on error.
    pub fn psd(&mut self, x: &AffMat) -> Result<(), SdpError> {
        let n = x.rows;
        if x.cols != n {
            return Err(SdpError::NotSquare {
                rows: x.rows,
                cols: x.cols,
            });
        }
        for e in &x.data {
            self.check_expr(e, "psd constraint")?;
        }
        let tol = SYMMETRY_RTOL * x.max_abs();
        for j in 0..n {
            for i in 0..j {
                let (a, b) = (x.at(i, j), x.at(j, i));
                if a != b {
                    let defect = AffExpr::lin_comb([(1.0, a), (-1.0, b)]).max_abs();
                    if defect > tol {
                        return Err(SdpError::NotSymmetric {
                            row: i,
                            col: j,
                            defect,
                        });
                    }
                }
            }
        }
        match n {
            0 => {}
            1 => self.nonneg_rows.push(x.at(0, 0).clone()),
            _ => {
                let mut rows = Vec::with_capacity(n * (n + 1) / 2);
                for j in 0..n {
                    for i in 0..=j {
                        let (a, b) = (x.at(i, j), x.at(j, i));
                        rows.push(if i == j {
                            a.clone()
                        } else if a == b {
                            a.scale(std::f64::consts::SQRT_2)
                        } else {
                            // √2·(a + b)/2
                            AffExpr::lin_comb([
                                (std::f64::consts::FRAC_1_SQRT_2, a),
                                (std::f64::consts::FRAC_1_SQRT_2, b),
                            ])
                        });
                    }
                }
                debug_assert_eq!(rows.len(), svec_index(n - 1, n - 1) + 1);
                let rows = rows
                    .into_iter()
                    .enumerate()
                    .filter(|(_, e)| !e.is_structural_zero())
                    .collect();
                self.psds.push((n, rows));
            }
        }
        Ok(())
    }

    /// The LMI X ⪰ 0 for a [`SparseSym`] X (symmetric by construction): the same cone as
    /// [`Sdp::psd`] of its dense form, built from the stored entries only, so a network LMI
    /// of dimension n with O(n) non-zeros costs O(n) here (plus clarabel's n(n+1)/2 slack
    /// rows, empty but for the pattern). Above dimension [`OWN_CHORDAL_MIN_DIM`], if X has at
    /// most 16 stored entries per row on average, the cone is decomposed here, one small
    /// cone per clique of a chordal extension of X's pattern (`Sdp::psd_decomposed`), and
    /// clarabel sees no large cone.
    ///
    /// Errors: `NonFinite`, `ForeignVariable`. Nothing is added on error.
    pub fn psd_sparse(&mut self, x: &SparseSym) -> Result<(), SdpError> {
        for (_, e) in x.upper() {
            self.check_expr(e, "psd constraint")?;
        }
        match x.dim() {
            0 => {}
            1 => self.nonneg_rows.push(x.get(0, 0)),
            // A dense pattern gains nothing from a decomposition, and its elimination would
            // cost O(n³): the cone goes to clarabel whole.
            n if n > OWN_CHORDAL_MIN_DIM && x.upper().count() <= 16 * n => self.psd_decomposed(x),
            n => {
                let mut rows: Vec<(usize, AffExpr)> = x
                    .upper()
                    .map(|(&(i, j), e)| {
                        let row = if i == j {
                            e.clone()
                        } else {
                            e.scale(std::f64::consts::SQRT_2)
                        };
                        (svec_index(i, j), row)
                    })
                    .filter(|(_, e)| !e.is_structural_zero())
                    .collect();
                rows.sort_by_key(|r| r.0);
                self.psds.push((n, rows));
            }
        }
        Ok(())
    }

    /// Set the linear part of the objective to e (replacing a previous `minimize`; the
    /// quadratic terms are kept). The constant of e is reported in the objective values.
    pub fn minimize(&mut self, e: impl Into<AffExpr>) -> Result<(), SdpError> {
        let e = e.into();
        self.check_expr(&e, "objective")?;
        self.objective = e;
        Ok(())
    }

    /// Add coeff·a·b to the objective (a = b allowed: coeff·a²). Maps to clarabel's P
    /// (objective ½xᵀPx, upper triangle): P_ab = P_ba += coeff for a ≠ b, P_aa += 2·coeff.
    /// The total quadratic part must be convex; that is not checked.
    pub fn add_quadratic(&mut self, a: Var, b: Var, coeff: f64) -> Result<(), SdpError> {
        self.check_var(a)?;
        self.check_var(b)?;
        if !coeff.is_finite() {
            return Err(SdpError::NonFinite("add_quadratic coefficient"));
        }
        let (r, c) = if a.index <= b.index {
            (a.index, b.index)
        } else {
            (b.index, a.index)
        };
        let p = if r == c { 2.0 * coeff } else { coeff };
        *self.quad.entry((c, r)).or_insert(0.0) += p;
        Ok(())
    }

    /// Add ‖X − T‖_F² = Σ_ij (X_ij − T_ij)² to the objective (call once per block for the
    /// ADMM Z-update Σ_i ‖Z_i − (R_i + S_i)‖_F²). Every entry of X counts, so for a
    /// symmetric X the off-diagonal pairs count twice, as in the Frobenius norm.
    ///
    /// Encoding: the quadratic P, not an epigraph cone. Each entry e = g·x + c − T_ij
    /// contributes e² = xᵀggᵀx + 2(c − T_ij)gᵀx + (c − T_ij)², i.e. P += 2ggᵀ, q +=
    /// 2(c − T_ij)g and a constant. For X from [`Sdp::sym_matrix`] P is diagonal. Squares of
    /// several calls add up exactly (an SOC epigraph ‖X − T‖_F ≤ t would minimise the
    /// norm, not its square, and sums of norms are a different problem; a rotated cone
    /// would add a cone and rows), and clarabel handles a quadratic objective natively.
    pub fn minimize_sq_frobenius_distance(
        &mut self,
        x: &AffMat,
        target: &DMatrix<f64>,
    ) -> Result<(), SdpError> {
        if x.shape() != target.shape() {
            return Err(SdpError::ShapeMismatch {
                op: "minimize_sq_frobenius_distance",
                left: x.shape(),
                right: target.shape(),
            });
        }
        check_finite_matrix(target, "frobenius distance target")?;
        for e in &x.data {
            self.check_expr(e, "frobenius distance objective")?;
        }
        // Contributions are collected first and merged only if all are finite, so a
        // failed call leaves the model unchanged.
        let mut quad: Vec<((usize, usize), f64)> = Vec::new();
        let mut affine: Vec<AffExpr> = Vec::with_capacity(x.data.len() + 2);
        affine.push(self.quad_affine.clone());
        let mut constant = 0.0;
        for i in 0..x.rows {
            for j in 0..x.cols {
                let e = x.at(i, j);
                let c = e.constant - target[(i, j)];
                for (p, &(ip, gp)) in e.terms.iter().enumerate() {
                    for &(iq, gq) in &e.terms[p..] {
                        // ip ≤ iq (terms are sorted): upper-triangle entry (row ip, col iq).
                        quad.push(((iq, ip), 2.0 * gp * gq));
                    }
                }
                let mut lin = e.clone();
                lin.constant = 0.0;
                affine.push(lin.scale(2.0 * c));
                constant += c * c;
            }
        }
        affine.push(AffExpr::constant(constant));
        let quad_affine = AffExpr::lin_comb(affine.iter().map(|e| (1.0, e)));
        if !quad_affine.is_finite() || quad.iter().any(|(_, v)| !v.is_finite()) {
            return Err(SdpError::NonFinite("frobenius distance objective"));
        }
        for (key, v) in quad {
            *self.quad.entry(key).or_insert(0.0) += v;
        }
        self.quad_affine = quad_affine;
        Ok(())
    }

    /// Build clarabel's (P, q, A, b, cones) and the objective offset.
    fn assemble(&self) -> Assembled {
        let n = self.nvars;
        // Objective.
        let lin = AffExpr::lin_comb([(1.0, &self.objective), (1.0, &self.quad_affine)]);
        let mut q = vec![0.0; n];
        for &(i, a) in &lin.terms {
            q[i] = a;
        }
        let mut p_colptr = vec![0usize; n + 1];
        let mut p_rowval = Vec::with_capacity(self.quad.len());
        let mut p_nzval = Vec::with_capacity(self.quad.len());
        for (&(c, r), &v) in &self.quad {
            if v != 0.0 {
                p_colptr[c + 1] += 1;
                p_rowval.push(r);
                p_nzval.push(v);
            }
        }
        for c in 0..n {
            p_colptr[c + 1] += p_colptr[c];
        }
        let p = CscMatrix::new(n, n, p_colptr, p_rowval, p_nzval);

        // Constraint rows, in cone order.
        let mut rows: Vec<&AffExpr> = Vec::new();
        let mut cones = Vec::new();
        if !self.zero_rows.is_empty() {
            rows.extend(&self.zero_rows);
            cones.push(SupportedConeT::ZeroConeT(self.zero_rows.len()));
        }
        if !self.nonneg_rows.is_empty() {
            rows.extend(&self.nonneg_rows);
            cones.push(SupportedConeT::NonnegativeConeT(self.nonneg_rows.len()));
        }
        for cone in &self.socs {
            rows.extend(cone);
            cones.push(SupportedConeT::SecondOrderConeT(cone.len()));
        }
        // s = e(x) = g·x + h  ⇔  A row = −g, b = h.
        let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
        let mut b = Vec::with_capacity(rows.len());
        let mut put = |r: usize, e: &AffExpr, b: &mut Vec<f64>| {
            for &(i, a) in &e.terms {
                cols[i].push((r, -a)); // rows visited in increasing order: sorted columns
            }
            b[r] = e.constant;
        };
        b.resize(rows.len(), 0.0);
        for (r, e) in rows.iter().enumerate() {
            put(r, e, &mut b);
        }
        // PSD cones: structural-zero rows are empty rows with b = 0.
        for (dim, svec) in &self.psds {
            let base = b.len();
            b.resize(base + svec_index(dim - 1, dim - 1) + 1, 0.0);
            for (k, e) in svec {
                put(base + k, e, &mut b);
            }
            cones.push(SupportedConeT::PSDTriangleConeT(*dim));
        }
        let m = b.len();
        let nnz = cols.iter().map(Vec::len).sum();
        let mut colptr = Vec::with_capacity(n + 1);
        let mut rowval = Vec::with_capacity(nnz);
        let mut nzval = Vec::with_capacity(nnz);
        colptr.push(0);
        for col in cols {
            for (r, v) in col {
                rowval.push(r);
                nzval.push(v);
            }
            colptr.push(rowval.len());
        }
        let a = CscMatrix::new(m, n, colptr, rowval, nzval);
        Assembled {
            p,
            q,
            a,
            b,
            cones,
            offset: lin.constant,
        }
    }

    /// Clarabel's clique-merge strategy for the chordal decomposition: its default,
    /// "clique_graph" (merges cliques whose union costs less than the separate blocks), up
    /// to PSD cones of dimension [`CLIQUE_GRAPH_MAX_DIM`]; "parent_child" (merges along the
    /// clique tree only) above. Measured here: on the 2000-dimensional network LMI of a
    /// radial feeder of 1000 microgrids, clique_graph's post-processing had not finished
    /// after 60 s (90 % of the run's samples in `post_process_merge`), while every
    /// committed certificate's LMI (dimension ≤ 200) keeps the default and its bytes. Since
    /// [`Sdp::psd_sparse`] decomposes sparse cones above that dimension itself, only a cone
    /// with a dense pattern reaches clarabel that large.
    fn merge_method(&self) -> &'static str {
        match self.psds.iter().map(|(n, _)| *n).max() {
            Some(n) if n > CLIQUE_GRAPH_MAX_DIM => "parent_child",
            _ => "clique_graph",
        }
    }

    /// Solve with clarabel. Never fails: every outcome (including invalid `opts`, which
    /// gives `SdpStatus::Other`, and a solver panic, caught and reported as `Other`) is
    /// reported in the returned [`Solution`]'s status.
    ///
    /// Settings: verbose as in `opts` (off by default), `max_iter` and tolerances from
    /// `opts`, no time limit, one thread, QDLDL, chordal decomposition on, other settings
    /// clarabel's defaults.
    pub fn solve(&self, opts: &SolveOptions) -> Solution {
        let n = self.nvars;
        let failed = |status: SdpStatus| Solution {
            status,
            x: vec![f64::NAN; n],
            primal_obj: f64::NAN,
            dual_obj: f64::NAN,
            iterations: 0,
            model: self.id,
        };
        if let Err(msg) = opts.validate() {
            return failed(SdpStatus::Other(format!("invalid SolveOptions: {msg}")));
        }
        let settings = DefaultSettingsBuilder::<f64>::default()
            .verbose(opts.verbose)
            .max_iter(opts.max_iter)
            .tol_gap_abs(opts.tol_gap_abs)
            .tol_gap_rel(opts.tol_gap_rel)
            .tol_feas(opts.tol_feas)
            .tol_infeas_abs(opts.tol_infeas_abs)
            .tol_infeas_rel(opts.tol_infeas_rel)
            .time_limit(f64::INFINITY)
            .max_threads(1)
            .direct_solve_method("qdldl".to_string())
            .chordal_decomposition_enable(true)
            .chordal_decomposition_merge_method(self.merge_method().to_string())
            .build();
        let settings = match settings {
            Ok(s) => s,
            Err(e) => return failed(SdpStatus::Other(format!("clarabel settings: {e}"))),
        };
        let prob = self.assemble();
        let run = catch_unwind(AssertUnwindSafe(|| {
            let mut solver =
                DefaultSolver::new(&prob.p, &prob.q, &prob.a, &prob.b, &prob.cones, settings)?;
            solver.solve();
            let s = &solver.solution;
            Ok::<_, clarabel::solver::SolverError>((
                s.status,
                s.x.clone(),
                s.obj_val,
                s.obj_val_dual,
                s.iterations,
            ))
        }));
        match run {
            Ok(Ok((status, x, obj, dual, iterations))) => Solution {
                status: SdpStatus::from(status),
                x,
                primal_obj: obj + prob.offset,
                dual_obj: dual + prob.offset,
                iterations,
                model: self.id,
            },
            Ok(Err(e)) => failed(SdpStatus::Other(format!("clarabel setup: {e}"))),
            Err(panic) => {
                let msg = panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                failed(SdpStatus::Other(format!("clarabel panicked: {msg}")))
            }
        }
    }
}

pub(super) struct Assembled {
    p: CscMatrix<f64>,
    q: Vec<f64>,
    a: CscMatrix<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
    offset: f64,
}

// ---------------------------------------------------------------------------------------
// Options and results
// ---------------------------------------------------------------------------------------

/// Solver options (clarabel's names; the defaults are clarabel's, with `max_iter` 200).
#[derive(Clone, Debug, PartialEq)]
pub struct SolveOptions {
    /// Maximum number of interior-point iterations (default 200).
    pub max_iter: u32,
    /// Absolute duality-gap tolerance (default 1e-8).
    pub tol_gap_abs: f64,
    /// Relative duality-gap tolerance (default 1e-8).
    pub tol_gap_rel: f64,
    /// Primal and dual feasibility tolerance (default 1e-8).
    pub tol_feas: f64,
    /// Absolute infeasibility-certificate tolerance (default 1e-8).
    pub tol_infeas_abs: f64,
    /// Relative infeasibility-certificate tolerance (default 1e-8).
    pub tol_infeas_rel: f64,
    /// Print clarabel's iteration log to stdout (default false).
    pub verbose: bool,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            max_iter: 200,
            tol_gap_abs: 1e-8,
            tol_gap_rel: 1e-8,
            tol_feas: 1e-8,
            tol_infeas_abs: 1e-8,
            tol_infeas_rel: 1e-8,
            verbose: false,
        }
    }
}

impl SolveOptions {
    fn validate(&self) -> Result<(), String> {
        let tols = [
            ("tol_gap_abs", self.tol_gap_abs),
            ("tol_gap_rel", self.tol_gap_rel),
            ("tol_feas", self.tol_feas),
            ("tol_infeas_abs", self.tol_infeas_abs),
            ("tol_infeas_rel", self.tol_infeas_rel),
        ];
        for (name, v) in tols {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v} must be finite and positive"));
            }
        }
        Ok(())
    }
}

/// The solver's outcome. Outcomes are data, not errors (as in Clarabel.rs).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SdpStatus {
    /// Solved to the requested tolerances.
    Solved,
    /// Solved to clarabel's reduced tolerances only.
    AlmostSolved,
    /// The constraints are infeasible (a dual certificate was found).
    PrimalInfeasible,
    /// The objective is unbounded below (a primal certificate was found).
    DualInfeasible,
    /// Primal infeasible, certificate to reduced tolerances only.
    AlmostPrimalInfeasible,
    /// Dual infeasible, certificate to reduced tolerances only.
    AlmostDualInfeasible,
    /// The iteration limit was reached first.
    MaxIterations,
    /// Clarabel stopped on a numerical error.
    NumericalError,
    /// Anything else (insufficient progress, invalid options, setup failure, …), described.
    Other(String),
}

impl SdpStatus {
    /// `Solved` or `AlmostSolved`: [`Solution::x`] is a (near-)optimal point.
    pub fn is_solved(&self) -> bool {
        matches!(self, SdpStatus::Solved | SdpStatus::AlmostSolved)
    }

    /// Solved, or stopped on a numerical error or the iteration limit: [`Solution::x`] is
    /// clarabel's last iterate, which may still be a useful (unverified) point.
    pub fn has_iterate(&self) -> bool {
        self.is_solved() || matches!(self, SdpStatus::NumericalError | SdpStatus::MaxIterations)
    }
}

impl From<SolverStatus> for SdpStatus {
    fn from(s: SolverStatus) -> Self {
        match s {
            SolverStatus::Solved => SdpStatus::Solved,
            SolverStatus::AlmostSolved => SdpStatus::AlmostSolved,
            SolverStatus::PrimalInfeasible => SdpStatus::PrimalInfeasible,
            SolverStatus::DualInfeasible => SdpStatus::DualInfeasible,
            SolverStatus::AlmostPrimalInfeasible => SdpStatus::AlmostPrimalInfeasible,
            SolverStatus::AlmostDualInfeasible => SdpStatus::AlmostDualInfeasible,
            SolverStatus::MaxIterations => SdpStatus::MaxIterations,
            SolverStatus::NumericalError => SdpStatus::NumericalError,
            other => SdpStatus::Other(format!("{other:?}")),
        }
    }
}

/// The result of [`Sdp::solve`].
#[derive(Clone, Debug)]
pub struct Solution {
    /// The outcome.
    pub status: SdpStatus,
    /// The variables, indexed by [`Var::index`]. Meaningful when `status.is_solved()`;
    /// for infeasibility it is whatever clarabel returns; NaN if clarabel did not run.
    pub x: Vec<f64>,
    /// Primal objective, constants included (NaN when infeasible or not run).
    pub primal_obj: f64,
    /// Dual objective, constants included (NaN when infeasible or not run).
    pub dual_obj: f64,
    /// Interior-point iterations.
    pub iterations: u32,
    model: u64,
}

impl Solution {
    /// The value of e at [`Solution::x`]; NaN if e uses variables of another model.
    pub fn value(&self, e: &AffExpr) -> f64 {
        if e.model == NO_MODEL || e.model == self.model {
            e.eval(&self.x)
        } else {
            f64::NAN
        }
    }

    /// The value of a variable (NaN if it belongs to another model).
    pub fn var_value(&self, v: Var) -> f64 {
        if v.model == self.model {
            self.x.get(v.index).copied().unwrap_or(f64::NAN)
        } else {
            f64::NAN
        }
    }

    /// The value of X at [`Solution::x`], entry by entry as [`Solution::value`].
    pub fn matrix(&self, m: &AffMat) -> DMatrix<f64> {
        DMatrix::from_fn(m.rows, m.cols, |i, j| self.value(m.at(i, j)))
    }
}
