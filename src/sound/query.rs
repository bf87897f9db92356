//! The queries "G ≥ 0 (or > 0) on a box" behind conditions (C2), (C3), (C4) and (C6)
//! (certificates/README.md gives the exact G of each). Each query owns a fresh expression
//! pool whose variables are the query's coordinates.

use std::collections::HashMap;

use num_rational::BigRational;
use num_traits::{One, Zero};

use crate::model::expr::{Id, Pool};
use crate::model::problem::{Problem, VarKind};
use crate::sound::storage::{QMat, Storage};

/// A box of exact bounds.
pub type QBox = Vec<[BigRational; 2]>;

/// One query.
#[derive(Clone, Debug)]
pub struct Query {
    /// Where it belongs, for messages and certificates (e.g. `node mg1 c2[0]`).
    pub label: String,
    /// Its expressions; variables 0..n are the coordinates.
    pub pool: Pool,
    /// G.
    pub g: Id,
    /// The box.
    pub bx: QBox,
    /// G > 0 required (else G ≥ 0).
    pub strict: bool,
    /// taylor2 leaves allowed (C2 queries: G(0) = 0, ∇G(0) = 0 by construction).
    pub taylor2: bool,
    /// Coordinate names.
    pub names: Vec<String>,
    /// `outside` leaves: where S > c on a leaf, the query need not hold there.
    pub outside: Option<Outside>,
    /// The basis B of `TB`/`HB` leaves (C2 queries only; square, invertible).
    pub basis: Option<QMat>,
}

/// The data of `outside` leaves (certificates/README.md, "O"): S(z) = Σ_{k∈K} V_k(x_k) over
/// the nodes K all of whose states are coordinates of the query, and the level c. Inside
/// Ω_c = {x : Σ_i V_i(x_i) ≤ c} every partial sum is ≤ c (V_i ≥ 0), so a leaf on which
/// S > c holds everywhere contains no point of Ω_c, and the condition is not needed there.
#[derive(Clone, Debug)]
pub struct Outside {
    /// S, in the query's pool.
    pub s: Id,
    /// c.
    pub level: BigRational,
}

impl Query {
    /// Dimension.
    pub fn dim(&self) -> usize {
        self.bx.len()
    }
}

/// A box's bounds in f64 (nearest; for sampling and designs, never for proofs).
pub fn box_f64(bx: &QBox) -> Vec<[f64; 2]> {
    use num_traits::ToPrimitive;
    bx.iter()
        .map(|[l, h]| [l.to_f64().unwrap_or(0.0), h.to_f64().unwrap_or(0.0)])
        .collect()
}

/// X_i = s·D_i.
pub fn node_box(problem: &Problem, i: usize, scale: &BigRational) -> QBox {
    problem.nodes[i]
        .domain
        .iter()
        .map(|[lo, hi]| [lo * scale, hi * scale])
        .collect()
}

/// Import node `i`'s dynamics f_i(x, c, v) into `pool` with the given images of its
/// states, inputs and secondary inputs.
fn dynamics(
    problem: &Problem,
    i: usize,
    pool: &mut Pool,
    states: &HashMap<u32, Id>,
    inputs: &[Id],
    secondary: &[Id],
) -> Vec<Id> {
    let node = &problem.nodes[i];
    let mut out = Vec::new();
    for &d in &node.dynamics {
        let mut memo = HashMap::new();
        let mut sub = |p: &mut Pool, v: u32| -> Id {
            match problem.vars[v as usize].kind {
                VarKind::State { .. } => states[&v],
                VarKind::Input { index, .. } => inputs[index],
                VarKind::Secondary { index, .. } => secondary[index],
                VarKind::Arg { .. } => p.zero(),
            }
        };
        out.push(pool.import(&problem.pool, d, &mut sub, &mut memo));
    }
    out
}

/// Σ of the given coupling terms (in state form), per input of node `i`.
fn input_sums(
    problem: &Problem,
    i: usize,
    terms: &[usize],
    pool: &mut Pool,
    states: &HashMap<u32, Id>,
) -> Result<Vec<Id>, String> {
    let mut sums: Vec<Id> = (0..problem.nodes[i].inputs.len())
        .map(|_| pool.zero())
        .collect();
    for &t in terms {
        let c = &problem.couplings[t];
        if c.feeds.0 != i {
            return Err(format!(
                "term {} does not feed node {}",
                c.name, problem.nodes[i].name
            ));
        }
        let mut memo = HashMap::new();
        let mut missing = None;
        let mut sub = |p: &mut Pool, v: u32| -> Id {
            match states.get(&v) {
                Some(&id) => id,
                None => {
                    missing = Some(v);
                    p.zero()
                }
            }
        };
        let e = pool.import(&problem.pool, c.phi_states, &mut sub, &mut memo);
        if let Some(v) = missing {
            return Err(format!(
                "term {} reads {}, which is not a coordinate of this query",
                c.name, problem.vars[v as usize].name
            ));
        }
        sums[c.feeds.1] = pool.add(sums[c.feeds.1], e);
    }
    Ok(sums)
}

/// zᵀQz as an expression.
fn quad_form(pool: &mut Pool, q: &QMat, z: &[Id]) -> Id {
    let mut terms = Vec::new();
    for j in 0..z.len() {
        for k in 0..z.len() {
            if q[j][k].is_zero() {
                continue;
            }
            let c = pool.constant(q[j][k].clone());
            let zz = pool.mul(z[j], z[k]);
            terms.push(pool.mul(c, zz));
        }
    }
    pool.sum(&terms)
}

/// v = K x.
fn gain_times(pool: &mut Pool, k: &QMat, x: &[Id]) -> Vec<Id> {
    k.iter()
        .map(|row| {
            let t: Vec<Id> = row
                .iter()
                .zip(x)
                .filter(|(c, _)| !c.is_zero())
                .map(|(c, &xv)| {
                    let cc = pool.constant(c.clone());
                    pool.mul(cc, xv)
                })
                .collect();
            pool.sum(&t)
        })
        .collect()
}

/// −∇V(x)·F as an expression, given V over the state nodes `x` (which must be variables).
fn minus_lie(pool: &mut Pool, storage: &Storage, x_vars: &[u32], f: &[Id]) -> Id {
    let x: Vec<Id> = x_vars.iter().map(|&k| pool.var(k)).collect();
    let v = storage.value_expr(pool, &x);
    let mut terms = Vec::new();
    for (j, &k) in x_vars.iter().enumerate() {
        let dv = pool.deriv(v, k);
        terms.push(pool.mul(dv, f[j]));
    }
    let s = pool.sum(&terms);
    pool.neg(s)
}

/// The vector field of a (C2) query: F(z) over the query coordinates z, with the
/// positions of the node's own states among them.
#[derive(Clone, Debug)]
pub struct Field {
    /// Expressions; variables 0..n are the coordinates.
    pub pool: Pool,
    /// F, one entry per state of the node.
    pub f: Vec<Id>,
    /// The coordinates holding the node's states x_i.
    pub x_vars: Vec<u32>,
    /// The query box.
    pub bx: QBox,
    /// Coordinate names.
    pub names: Vec<String>,
    /// The nodes all of whose states are coordinates, with those coordinates (in state
    /// order): the nodes K of an `outside` test.
    pub nodes: Vec<(usize, Vec<u32>)>,
}

impl Field {
    /// Number of coordinates.
    pub fn dim(&self) -> usize {
        self.bx.len()
    }

    /// Is F linear in z: every component affine (syntactically, `expr::is_affine_in`) and
    /// exactly 0 at the origin? Then F(z) = (∂F/∂z(0))·z for every z.
    pub fn is_linear(&self) -> bool {
        self.f.iter().all(|&fj| {
            crate::model::expr::is_affine_in(&self.pool, fj, &|_| true)
                && self.pool.exact_at_origin(fj).is_ok_and(|v| v.is_zero())
        })
    }

    /// ∂F/∂z at z = 0 (rows: states, columns: coordinates), in f64.
    pub fn jacobian_at_origin(&self) -> Vec<Vec<f64>> {
        let mut pool = self.pool.clone();
        let n = self.dim();
        let ids: Vec<Id> = self
            .f
            .iter()
            .flat_map(|&fj| (0..n as u32).map(move |k| (fj, k)))
            .collect::<Vec<_>>()
            .into_iter()
            .map(|(fj, k)| pool.deriv(fj, k))
            .collect();
        let v = crate::model::expr::Tape::new(&pool, &ids).eval_f64(&vec![0.0; n]);
        v.chunks(n).map(|c| c.to_vec()).collect()
    }

    /// The query G = zᵀQz − ∇V(x)·F(z); with `outside` = (the storage functions of all
    /// nodes, c), the data of `outside` leaves at level c.
    pub fn c2_query(
        &self,
        label: String,
        storage: &Storage,
        q: &QMat,
        outside: Option<(&[Storage], &BigRational)>,
    ) -> Result<Query, String> {
        let n = self.dim();
        if q.len() != n || q.iter().any(|r| r.len() != n) {
            return Err(format!("{label}: Q must be {n}x{n}"));
        }
        let mut pool = self.pool.clone();
        let z: Vec<Id> = (0..n as u32).map(|k| pool.var(k)).collect();
        let qf = quad_form(&mut pool, q, &z);
        let ml = minus_lie(&mut pool, storage, &self.x_vars, &self.f);
        let g = pool.add(qf, ml);
        let outside = outside.map(|(all, level)| {
            let s = self.partial_sum(&mut pool, all);
            Outside {
                s,
                level: level.clone(),
            }
        });
        Ok(Query {
            label,
            pool,
            g,
            bx: self.bx.clone(),
            strict: false,
            taylor2: true,
            names: self.names.clone(),
            outside,
            basis: None,
        })
    }

    /// Σ_{k∈K} V_k(x_k) over the field's nodes K, in `pool`.
    fn partial_sum(&self, pool: &mut Pool, all: &[Storage]) -> Id {
        let terms: Vec<Id> = self
            .nodes
            .iter()
            .map(|(k, vars)| {
                let x: Vec<Id> = vars.iter().map(|&v| pool.var(v)).collect();
                all[*k].value_expr(pool, &x)
            })
            .collect();
        pool.sum(&terms)
    }
}

/// A basis B for the `TB`/`HB` leaves of a (C2) query whose Hessian at the origin, H0, is
/// positive definite but badly conditioned (λ_max/λ_min > 4): the eigenvectors scaled by
/// λ^{−1/2} (so BᵀH0B ≈ I), normalised to largest entry 1 and rounded to multiples of
/// 2⁻³⁰. `None` otherwise. (The prover checks nothing about B; the checker checks BᵀB ≻ 0.)
pub fn choose_basis(q: &Query) -> Option<QMat> {
    choose_basis_until(q, None)
}

/// [`choose_basis`], or `None` (no basis) once `deadline` has passed during the symbolic
/// Hessian.
pub fn choose_basis_until(q: &Query, deadline: Option<std::time::Instant>) -> Option<QMat> {
    let n = q.dim();
    if n < 2 || !q.taylor2 {
        return None;
    }
    let mut pool = q.pool.clone();
    let h = pool.hessian_until(q.g, n as u32, deadline)?;
    let ids: Vec<Id> = h.iter().flatten().copied().collect();
    let hv = crate::model::expr::Tape::new(&pool, &ids).eval_f64(&vec![0.0; n]);
    if hv.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let hm = nalgebra::DMatrix::from_row_slice(n, n, &hv);
    let e = ((&hm + hm.transpose()) * 0.5).symmetric_eigen();
    let (lmin, lmax) = e
        .eigenvalues
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &l| (a.min(l), b.max(l)));
    if lmin.is_nan() || lmin <= 0.0 || lmax / lmin <= 4.0 {
        return None;
    }
    let mut b = e.eigenvectors.clone();
    for (c, &l) in e.eigenvalues.iter().enumerate() {
        let f = 1.0 / l.sqrt();
        for r in 0..n {
            b[(r, c)] *= f;
        }
    }
    let m = b.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let rows: Vec<Vec<f64>> = (0..n)
        .map(|r| (0..n).map(|c| b[(r, c)] / m).collect())
        .collect();
    crate::sound::exact::round_matrix_dyadic(&rows, 30).ok()
}

/// The neighbours N_p read by the terms of a piece of node `i` (increasing, without i).
pub fn piece_neighbours(problem: &Problem, i: usize, terms: &[usize]) -> Vec<usize> {
    let mut np: Vec<usize> = terms
        .iter()
        .flat_map(|&t| problem.couplings[t].nodes_read())
        .filter(|&k| k != i)
        .collect();
    np.sort_unstable();
    np.dedup();
    np
}

/// The exact-mode field of a (C2) piece of node `i` (certificates/README.md): z = [u_p; x_i],
/// F_p = w f_i(x, 0, v) + f_i(x, c_p(z), v) − f_i(x, 0, v), v = K x.
pub fn piece_field(
    problem: &Problem,
    i: usize,
    gain: &QMat,
    terms: &[usize],
    drift: &BigRational,
    scale: &BigRational,
) -> Result<Field, String> {
    piece_field_with(problem, i, terms, drift, scale, &mut |pool, x, _| {
        gain_times(pool, gain, x)
    })
}

/// The exact-mode field of a piece with the secondary inputs v free: F_p(z, v) over the
/// variables z (0..n, the query coordinates as in [`piece_field`]) then v (n..n + n_v); the
/// box covers z only. For the learner's B_v = ∂F_p/∂v samples (DNCL).
pub fn piece_field_free_v(
    problem: &Problem,
    i: usize,
    terms: &[usize],
    drift: &BigRational,
    scale: &BigRational,
) -> Result<Field, String> {
    let nv = problem.nodes[i].secondary.len() as u32;
    piece_field_with(problem, i, terms, drift, scale, &mut |pool, _, next| {
        (0..nv).map(|c| pool.var(next + c)).collect()
    })
}

/// v as expressions, from (pool, x, the next free variable).
type SecondaryOf<'a> = dyn FnMut(&mut Pool, &[Id], u32) -> Vec<Id> + 'a;

/// [`piece_field`] with v given by `v_of(pool, x, next free variable)`.
fn piece_field_with(
    problem: &Problem,
    i: usize,
    terms: &[usize],
    drift: &BigRational,
    scale: &BigRational,
    v_of: &mut SecondaryOf<'_>,
) -> Result<Field, String> {
    let np = piece_neighbours(problem, i, terms);
    let mut pool = Pool::new();
    let mut states: HashMap<u32, Id> = HashMap::new();
    let mut bx = QBox::new();
    let mut names = Vec::new();
    let mut next = 0u32;
    let mut nodes = Vec::new();
    for &k in &np {
        let mut vars = Vec::new();
        for (j, &s) in problem.nodes[k].states.iter().enumerate() {
            states.insert(s, pool.var(next));
            names.push(problem.vars[s as usize].name.clone());
            bx.push(node_box(problem, k, scale)[j].clone());
            vars.push(next);
            next += 1;
        }
        nodes.push((k, vars));
    }
    let mut x_vars = Vec::new();
    for (j, &s) in problem.nodes[i].states.iter().enumerate() {
        states.insert(s, pool.var(next));
        x_vars.push(next);
        names.push(problem.vars[s as usize].name.clone());
        bx.push(node_box(problem, i, scale)[j].clone());
        next += 1;
    }
    let x: Vec<Id> = x_vars.iter().map(|&k| pool.var(k)).collect();
    let v = v_of(&mut pool, &x, next);
    let cp = input_sums(problem, i, terms, &mut pool, &states)?;
    let zeros: Vec<Id> = cp.iter().map(|_| pool.zero()).collect();
    let f_c = dynamics(problem, i, &mut pool, &states, &cp, &v);
    let f_0 = dynamics(problem, i, &mut pool, &states, &zeros, &v);
    // F_p = w f(x,0,v) + f(x,c_p,v) − f(x,0,v), written as certificates/README.md fixes it
    // (so that the checker encloses the same expression): for a state whose dynamics name
    // no input, w·f_j(x,0,v) (the difference is exactly 0); otherwise f_j(x,c_p,v) if w = 1,
    // w·f_j(x,0,v) for a piece without terms, else f_j(x,c_p,v) − (1 − w)·f_j(x,0,v).
    let w = pool.constant(drift.clone());
    let one_minus_w = pool.constant(BigRational::one() - drift);
    let node = &problem.nodes[i];
    let f: Vec<Id> = f_c
        .iter()
        .zip(&f_0)
        .enumerate()
        .map(|(j, (&fc, &f0))| {
            if !node.mentions_input.get(j).copied().unwrap_or(true) || terms.is_empty() {
                pool.mul(w, f0)
            } else if drift.is_one() {
                fc
            } else {
                let r = pool.mul(one_minus_w, f0);
                pool.sub(fc, r)
            }
        })
        .collect();
    nodes.push((i, x_vars.clone()));
    Ok(Field {
        pool,
        f,
        x_vars,
        bx,
        names,
        nodes,
    })
}

/// The field of node `i` with free inputs u ∈ U (linearized and bounded modes):
/// z = [u; x], F = f_i(x, u, Kx).
pub fn free_input_field(
    problem: &Problem,
    i: usize,
    gain: &QMat,
    input_box: &QBox,
    scale: &BigRational,
) -> Result<Field, String> {
    free_input_field_with(problem, i, input_box, scale, &mut |pool, x, _| {
        gain_times(pool, gain, x)
    })
}

/// [`free_input_field`] with the secondary inputs v free: F(z, v) over z = [u; x]
/// (0..n_u + d) then v (n_u + d..); the box covers z only. For the learner's
/// B_v = ∂F/∂v samples (DNCL in linearized mode).
pub fn free_input_field_free_v(
    problem: &Problem,
    i: usize,
    input_box: &QBox,
    scale: &BigRational,
) -> Result<Field, String> {
    let nv = problem.nodes[i].secondary.len() as u32;
    free_input_field_with(problem, i, input_box, scale, &mut |pool, _, next| {
        (0..nv).map(|c| pool.var(next + c)).collect()
    })
}

/// [`free_input_field`] with v given by `v_of(pool, x, the next free variable)`.
fn free_input_field_with(
    problem: &Problem,
    i: usize,
    input_box: &QBox,
    scale: &BigRational,
    v_of: &mut SecondaryOf<'_>,
) -> Result<Field, String> {
    let node = &problem.nodes[i];
    let nu = node.inputs.len();
    if input_box.len() != nu {
        return Err(format!(
            "input box of node {} needs {nu} entries",
            node.name
        ));
    }
    let mut pool = Pool::new();
    let mut names: Vec<String> = node
        .inputs
        .iter()
        .map(|&v| problem.vars[v as usize].name.clone())
        .collect();
    let u: Vec<Id> = (0..nu as u32).map(|k| pool.var(k)).collect();
    let mut states = HashMap::new();
    let mut x_vars = Vec::new();
    for (j, &s) in node.states.iter().enumerate() {
        let k = (nu + j) as u32;
        states.insert(s, pool.var(k));
        x_vars.push(k);
        names.push(problem.vars[s as usize].name.clone());
    }
    let x: Vec<Id> = x_vars.iter().map(|&k| pool.var(k)).collect();
    let v = v_of(&mut pool, &x, (nu + node.states.len()) as u32);
    let f = dynamics(problem, i, &mut pool, &states, &u, &v);
    let mut bx = input_box.clone();
    bx.extend(node_box(problem, i, scale));
    let nodes = vec![(i, x_vars.clone())];
    Ok(Field {
        pool,
        f,
        x_vars,
        bx,
        names,
        nodes,
    })
}

/// The exact-mode (C2) query of piece `piece` of node `i`.
#[allow(clippy::too_many_arguments)]
pub fn c2_exact_piece(
    problem: &Problem,
    i: usize,
    piece: usize,
    storage: &Storage,
    gain: &QMat,
    terms: &[usize],
    drift: &BigRational,
    q: &QMat,
    scale: &BigRational,
    outside: Option<(&[Storage], &BigRational)>,
) -> Result<Query, String> {
    let field = piece_field(problem, i, gain, terms, drift, scale)?;
    field.c2_query(
        format!("node {} c2[{piece}]", problem.nodes[i].name),
        storage,
        q,
        outside,
    )
}

#[allow(clippy::too_many_arguments)]
/// The (C2) query of node `i` with free inputs u ∈ U (linearized and bounded modes):
/// G = [u; x]ᵀR[u; x] − ∇V·f_i(x, u, Kx).
pub fn c2_free_input(
    problem: &Problem,
    i: usize,
    storage: &Storage,
    gain: &QMat,
    r: &QMat,
    input_box: &QBox,
    scale: &BigRational,
    outside: Option<(&[Storage], &BigRational)>,
) -> Result<Query, String> {
    let field = free_input_field(problem, i, gain, input_box, scale)?;
    field.c2_query(
        format!("node {} c2[0]", problem.nodes[i].name),
        storage,
        r,
        outside,
    )
}

/// The (C3) query of node `i`, state `j`, lower (`upper = false`) or upper face:
/// V_i(x) − c > 0 on the face.
pub fn c3_face(
    problem: &Problem,
    i: usize,
    j: usize,
    upper: bool,
    storage: &Storage,
    c: &BigRational,
    scale: &BigRational,
) -> Query {
    let node = &problem.nodes[i];
    let mut pool = Pool::new();
    let x: Vec<Id> = (0..node.states.len() as u32).map(|k| pool.var(k)).collect();
    let v = storage.value_expr(&mut pool, &x);
    let cc = pool.constant(c.clone());
    let g = pool.sub(v, cc);
    let mut bx = node_box(problem, i, scale);
    let b = if upper {
        bx[j][1].clone()
    } else {
        bx[j][0].clone()
    };
    bx[j] = [b.clone(), b];
    let names = node
        .states
        .iter()
        .map(|&s| problem.vars[s as usize].name.clone())
        .collect();
    let face = 2 * j + usize::from(upper);
    Query {
        label: format!("node {} c3[{face}]", node.name),
        pool,
        g,
        bx,
        strict: true,
        taylor2: false,
        names,
        outside: None,
        basis: None,
    }
}

/// The terms feeding input `j` of node `i`, in problem order.
pub fn terms_of_input(problem: &Problem, i: usize, j: usize) -> Vec<usize> {
    (0..problem.couplings.len())
        .filter(|&t| problem.couplings[t].feeds == (i, j))
        .collect()
}

/// The distinct outputs read by `terms`, ordered by (node, output index).
pub fn outputs_read_by(problem: &Problem, terms: &[usize]) -> Vec<(usize, usize)> {
    let mut v: Vec<(usize, usize)> = terms
        .iter()
        .flat_map(|&t| problem.couplings[t].args.iter().map(|a| a.output))
        .collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// The (C4) query of bounded mode for input `j` of node `i`: upper: hi − c_ij ≥ 0, lower:
/// c_ij − lo ≥ 0, over the outputs the input's terms read (y = x).
pub fn c4_bound(
    problem: &Problem,
    i: usize,
    j: usize,
    upper: bool,
    bound: &BigRational,
    scale: &BigRational,
) -> Result<Query, String> {
    let terms = terms_of_input(problem, i, j);
    c4_bound_of(problem, i, j, &terms, upper, bound, scale)
}

/// [`c4_bound`] for the sum of some of the input's `terms` only, over the outputs they read
/// (the bounded target estimates a crowded input's range term by term with it).
pub fn c4_bound_of(
    problem: &Problem,
    i: usize,
    j: usize,
    terms: &[usize],
    upper: bool,
    bound: &BigRational,
    scale: &BigRational,
) -> Result<Query, String> {
    if let Some(&t) = terms
        .iter()
        .find(|&&t| problem.couplings[t].feeds != (i, j))
    {
        return Err(format!(
            "term {} does not feed input {j} of node {}",
            problem.couplings[t].name, problem.nodes[i].name
        ));
    }
    let outs = outputs_read_by(problem, terms);
    let mut pool = Pool::new();
    let mut states = HashMap::new();
    let mut bx = QBox::new();
    let mut names = Vec::new();
    for (k, &(nd, o)) in outs.iter().enumerate() {
        let s = problem.nodes[nd].states[o];
        states.insert(s, pool.var(k as u32));
        bx.push(node_box(problem, nd, scale)[o].clone());
        names.push(problem.vars[s as usize].name.clone());
    }
    let sums = input_sums(problem, i, terms, &mut pool, &states)?;
    let b = pool.constant(bound.clone());
    let g = if upper {
        pool.sub(b, sums[j])
    } else {
        pool.sub(sums[j], b)
    };
    let entry = 2 * j + usize::from(!upper);
    Ok(Query {
        label: format!("node {} c4[{entry}]", problem.nodes[i].name),
        pool,
        g,
        bx,
        strict: false,
        taylor2: false,
        names,
        outside: None,
        basis: None,
    })
}

/// The (C6) query of coupling term `t`: γ² − Σ_j (∂φ/∂w_j(w) − J_j)² ≥ 0 on W_t.
///
/// `src` is the pool the term's derivatives are taken in: a clone of `problem.pool` that the
/// caller makes once for all the terms (cloning it per term made a network's terms cost
/// O(N²)). Derivatives are hash-consed, so what other terms left in it changes nothing: the
/// query is imported from it by structure.
pub fn c6_term(
    problem: &Problem,
    src: &mut Pool,
    t: usize,
    jrow: &[BigRational],
    gamma: &BigRational,
    scale: &BigRational,
) -> Result<Query, String> {
    let c = &problem.couplings[t];
    if jrow.len() != c.args.len() {
        return Err(format!(
            "J of term {} needs {} entries",
            c.name,
            c.args.len()
        ));
    }
    let grads: Vec<Id> = c
        .args
        .iter()
        .map(|a| src.deriv(c.phi_args, a.var))
        .collect();
    let mut pool = Pool::new();
    let amap: HashMap<u32, usize> = c.args.iter().enumerate().map(|(k, a)| (a.var, k)).collect();
    let mut terms = Vec::new();
    for (k, &gk) in grads.iter().enumerate() {
        let mut memo = HashMap::new();
        let mut sub = |p: &mut Pool, v: u32| -> Id {
            match amap.get(&v) {
                Some(&k) => p.var(k as u32),
                None => p.zero(),
            }
        };
        let d = pool.import(src, gk, &mut sub, &mut memo);
        let jc = pool.constant(jrow[k].clone());
        let diff = pool.sub(d, jc);
        terms.push(pool.powi(diff, 2));
    }
    let s = pool.sum(&terms);
    let g2 = pool.constant(gamma * gamma);
    let g = pool.sub(g2, s);
    let bx = c
        .args
        .iter()
        .map(|a| node_box(problem, a.output.0, scale)[a.output.1].clone())
        .collect();
    let names = c.args.iter().map(|a| a.name.clone()).collect();
    Ok(Query {
        label: format!("bounded term {}", c.name),
        pool,
        g,
        bx,
        strict: false,
        taylor2: false,
        names,
        outside: None,
        basis: None,
    })
}

/// The whole network's field for a central certificate (certificates/README.md, "Central
/// certificates"): variables 0..n are the stacked states x, F(x) component (i, j) =
/// f_ij(x_i, c_i(x), v_i) with v = Kx (`gain`: n_v × n, `None` for free secondary inputs,
/// which then are the variables n..n + n_v) and c_i the sum of the terms feeding node i
/// (`m = None`, exact mode) or node i's rows of Mx (linearized mode). The box is D.
pub fn network_field(
    problem: &Problem,
    gain: Option<&QMat>,
    m: Option<&QMat>,
) -> Result<Field, String> {
    let n = problem.n_states();
    let nv: usize = problem.nodes.iter().map(|nd| nd.secondary.len()).sum();
    let mut pool = Pool::new();
    let mut states = HashMap::new();
    let mut bx = QBox::new();
    let mut names = Vec::new();
    let mut nodes = Vec::new();
    let mut next = 0u32;
    for (i, node) in problem.nodes.iter().enumerate() {
        let mut vars = Vec::new();
        for (j, &s) in node.states.iter().enumerate() {
            states.insert(s, pool.var(next));
            names.push(problem.vars[s as usize].name.clone());
            bx.push(node.domain[j].clone());
            vars.push(next);
            next += 1;
        }
        nodes.push((i, vars));
    }
    let x: Vec<Id> = (0..n as u32).map(|k| pool.var(k)).collect();
    let v: Vec<Id> = match gain {
        Some(k) => {
            if k.len() != nv || k.iter().any(|r| r.len() != n) {
                return Err(format!("the central gain must be {nv}x{n}"));
            }
            gain_times(&mut pool, k, &x)
        }
        None => (0..nv as u32).map(|c| pool.var(n as u32 + c)).collect(),
    };
    let mx: Option<Vec<Id>> = match m {
        Some(m) => {
            if m.len() != problem.n_inputs() || m.iter().any(|r| r.len() != n) {
                return Err(format!("M must be {}x{n}", problem.n_inputs()));
            }
            Some(gain_times(&mut pool, m, &x))
        }
        None => None,
    };
    let (mut f, mut voff, mut uoff) = (Vec::new(), 0, 0);
    for (i, node) in problem.nodes.iter().enumerate() {
        let ni = node.inputs.len();
        let ci = match &mx {
            Some(mx) => mx[uoff..uoff + ni].to_vec(),
            None => input_sums(problem, i, &problem.terms_feeding(i), &mut pool, &states)?,
        };
        let vi = &v[voff..voff + node.secondary.len()];
        f.extend(dynamics(problem, i, &mut pool, &states, &ci, vi));
        voff += node.secondary.len();
        uoff += ni;
    }
    Ok(Field {
        pool,
        f,
        x_vars: (0..n as u32).collect(),
        bx,
        names,
        nodes,
    })
}

/// The (Z2) decrease query of a central certificate: G = −ε xᵀx − ∇V(x)·F(x) on D, with
/// `outside` leaves at level c (S = V, the whole V).
pub fn central_decrease(
    field: &Field,
    storage: &Storage,
    epsilon: &BigRational,
    level: &BigRational,
) -> Result<Query, String> {
    let n = field.dim();
    let q: QMat = (0..n)
        .map(|j| {
            (0..n)
                .map(|k| {
                    if j == k {
                        -epsilon.clone()
                    } else {
                        BigRational::zero()
                    }
                })
                .collect()
        })
        .collect();
    let mut query = field.c2_query("decrease".into(), storage, &q, None)?;
    let x: Vec<Id> = (0..n as u32).map(|k| query.pool.var(k)).collect();
    if matches!(storage, Storage::Neural { .. }) {
        // G = −ε xᵀx − ∇V·F with ∇V in the checker's closed form (Storage::grad_expr).
        let pool = &mut query.pool;
        let grad = storage.grad_expr(pool, &x);
        let terms: Vec<Id> = grad
            .iter()
            .zip(&field.f)
            .map(|(&g, &f)| pool.mul(g, f))
            .collect();
        let lie = pool.sum(&terms);
        let qf = quad_form(pool, &q, &x);
        query.g = pool.sub(qf, lie);
    }
    let s = storage.value_expr(&mut query.pool, &x);
    query.outside = Some(Outside {
        s,
        level: level.clone(),
    });
    Ok(query)
}

/// The (Z3') containment query of a neural central certificate on face `2j + upper` of D
/// (`bx`): V(x) − c > 0 (strict) on D with coordinate j fixed to its bound.
pub fn central_face(
    bx: &QBox,
    names: &[String],
    storage: &Storage,
    c: &BigRational,
    j: usize,
    upper: bool,
) -> Query {
    let mut pool = Pool::new();
    let x: Vec<Id> = (0..bx.len() as u32).map(|k| pool.var(k)).collect();
    let v = storage.value_expr(&mut pool, &x);
    let cc = pool.constant(c.clone());
    let g = pool.sub(v, cc);
    let mut fb = bx.clone();
    let b = fb[j][usize::from(upper)].clone();
    fb[j] = [b.clone(), b];
    Query {
        label: format!("containment[{}]", 2 * j + usize::from(upper)),
        pool,
        g,
        bx: fb,
        strict: true,
        taylor2: false,
        names: names.to_vec(),
        outside: None,
        basis: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::expr::Tape;
    use num_bigint::BigInt;

    /// A field of two coordinates on [−1, 1]², F built by `f` from the pool and x0, x1.
    fn field(f: impl Fn(&mut Pool, Id, Id) -> Vec<Id>) -> Field {
        let mut pool = Pool::new();
        let (x0, x1) = (pool.var(0), pool.var(1));
        let f = f(&mut pool, x0, x1);
        let one = BigRational::from_integer(BigInt::from(1));
        Field {
            pool,
            f,
            x_vars: vec![0, 1],
            bx: vec![[-one.clone(), one.clone()], [-one.clone(), one]],
            names: vec!["x0".into(), "x1".into()],
            nodes: vec![(0, vec![0, 1])],
        }
    }

    #[test]
    fn is_linear_accepts_linear_fields_only() {
        let linear = field(|p, x0, x1| {
            let two = p.int(-2);
            let a = p.mul(two, x0);
            let half = p.constant(BigRational::new(BigInt::from(1), BigInt::from(2)));
            let three = p.int(3);
            let b = p.div(x1, three);
            let f0 = p.add(a, b);
            let f1 = p.mul(half, x1);
            vec![f0, p.neg(f1)]
        });
        assert!(linear.is_linear());
        // Its Jacobian is the whole field: F(z) = J z at a point.
        let j = linear.jacobian_at_origin();
        let f = Tape::new(&linear.pool, &linear.f).eval_f64(&[0.3, -0.7]);
        for r in 0..2 {
            let jz = j[r][0] * 0.3 + j[r][1] * -0.7;
            assert!((jz - f[r]).abs() < 1e-15, "row {r}: {jz} against {}", f[r]);
        }
        let nonlinear = [
            field(|p, x0, _| vec![p.sin(x0), x0]),
            field(|p, x0, x1| vec![p.mul(x0, x1), x1]),
            field(|p, x0, x1| vec![x0, p.div(x1, x0)]),
            field(|p, x0, x1| vec![x0, p.powi(x1, 2)]),
            // Affine but not zero at the origin.
            field(|p, x0, x1| {
                let one = p.one();
                vec![p.add(x0, one), x1]
            }),
        ];
        for (k, f) in nonlinear.iter().enumerate() {
            assert!(!f.is_linear(), "field {k} is not linear");
        }
    }
}
