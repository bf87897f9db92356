//! The closed-loop network: the true nonlinear interconnection (or its linearisation) as
//! one right-hand side over the stacked state, plus the coupling Jacobian M = ∂c/∂y(0) and
//! the linearised network matrix A = ∂ẋ/∂x(0).

use std::collections::HashMap;

use nalgebra::DMatrix;

use crate::model::expr::{Id, Pool, Tape};
use crate::model::problem::{Problem, VarKind};

/// How the primary inputs are formed.
#[derive(Clone, Debug)]
pub enum Coupling {
    /// c_i = Σ φ_t(y): the true nonlinear coupling.
    True,
    /// c = M y (M: inputs × outputs).
    Linear(DMatrix<f64>),
}

/// The network ẋ = F(x) in the pool variables 0..n (stacked states, node order).
#[derive(Clone, Debug)]
pub struct Network {
    /// Expressions (variables: stacked states).
    pub pool: Pool,
    /// One right-hand side per stacked state.
    pub rhs: Vec<Id>,
    tape: Tape,
    /// Names of the stacked states.
    pub names: Vec<String>,
}

/// The gain matrices K_i (secondary × outputs of node i, or secondary × all outputs for a
/// central controller); `None` means all zero.
pub type Gains = Option<Vec<DMatrix<f64>>>;

impl Network {
    /// Assemble the network of `problem` with secondary inputs v_i = K_i y_i.
    pub fn new(problem: &Problem, gains: &Gains, coupling: &Coupling) -> Result<Network, String> {
        let mut pool = Pool::new();
        let mut state_local: HashMap<u32, u32> = HashMap::new();
        let mut k = 0u32;
        for n in &problem.nodes {
            for &s in &n.states {
                state_local.insert(s, k);
                k += 1;
            }
        }
        let map_state = |pool: &mut Pool, v: u32| -> Id {
            match state_local.get(&v) {
                Some(&l) => pool.var(l),
                None => pool.zero(),
            }
        };
        // Outputs y_ik as local expressions.
        let mut outputs: Vec<Vec<Id>> = Vec::new();
        for n in &problem.nodes {
            let mut ys = Vec::new();
            for o in &n.outputs {
                let mut memo = HashMap::new();
                let mut sub = |p: &mut Pool, v: u32| map_state(p, v);
                ys.push(pool.import(&problem.pool, o.expr, &mut sub, &mut memo));
            }
            outputs.push(ys);
        }
        let flat_y: Vec<Id> = outputs.iter().flatten().copied().collect();
        // Inputs.
        let mut inputs: HashMap<u32, Id> = HashMap::new();
        for (i, n) in problem.nodes.iter().enumerate() {
            for (j, &v) in n.inputs.iter().enumerate() {
                let e = match coupling {
                    Coupling::True => {
                        let terms: Vec<Id> = problem
                            .couplings
                            .iter()
                            .filter(|c| c.feeds == (i, j))
                            .map(|c| c.phi_states)
                            .collect();
                        let mut acc = pool.zero();
                        for t in terms {
                            let mut memo = HashMap::new();
                            let mut sub = |p: &mut Pool, v: u32| map_state(p, v);
                            let e = pool.import(&problem.pool, t, &mut sub, &mut memo);
                            acc = pool.add(acc, e);
                        }
                        acc
                    }
                    Coupling::Linear(m) => {
                        let row = problem.input_offset(i) + j;
                        if m.nrows() != problem.n_inputs() || m.ncols() != problem.n_outputs() {
                            return Err(format!(
                                "coupling matrix is {}x{}, expected {}x{}",
                                m.nrows(),
                                m.ncols(),
                                problem.n_inputs(),
                                problem.n_outputs()
                            ));
                        }
                        let mut acc = pool.zero();
                        for (col, &y) in flat_y.iter().enumerate() {
                            let c = m[(row, col)];
                            if c != 0.0 {
                                let q = f64_exact(c);
                                let cq = pool.constant(q);
                                let t = pool.mul(cq, y);
                                acc = pool.add(acc, t);
                            }
                        }
                        acc
                    }
                };
                inputs.insert(v, e);
            }
        }
        // Secondary inputs.
        let mut secondary: HashMap<u32, Id> = HashMap::new();
        for (i, n) in problem.nodes.iter().enumerate() {
            for (j, &v) in n.secondary.iter().enumerate() {
                let mut acc = pool.zero();
                if let Some(g) = gains {
                    let kmat = g.get(i).ok_or("missing gain matrix for a node")?;
                    // A node's K_i reads its own outputs, or (a central controller, the
                    // QCL baseline) every output of the network.
                    let ys: &[Id] = if kmat.ncols() == n.outputs.len() {
                        &outputs[i]
                    } else {
                        &flat_y
                    };
                    if kmat.nrows() != n.secondary.len() || kmat.ncols() != ys.len() {
                        return Err(format!(
                            "gain of node {} is {}x{}, expected {}x{} (or {}x{}, reading every output)",
                            n.name,
                            kmat.nrows(),
                            kmat.ncols(),
                            n.secondary.len(),
                            n.outputs.len(),
                            n.secondary.len(),
                            flat_y.len()
                        ));
                    }
                    for (c, &y) in ys.iter().enumerate() {
                        let kv = kmat[(j, c)];
                        if kv != 0.0 {
                            let q = f64_exact(kv);
                            let kq = pool.constant(q);
                            let t = pool.mul(kq, y);
                            acc = pool.add(acc, t);
                        }
                    }
                }
                secondary.insert(v, acc);
            }
        }
        let mut rhs = Vec::new();
        for n in &problem.nodes {
            for &d in &n.dynamics {
                let mut memo = HashMap::new();
                let mut sub = |p: &mut Pool, v: u32| -> Id {
                    match &problem.vars[v as usize].kind {
                        VarKind::State { .. } => map_state(p, v),
                        VarKind::Input { .. } => inputs[&v],
                        VarKind::Secondary { .. } => secondary[&v],
                        VarKind::Arg { .. } => p.zero(),
                    }
                };
                rhs.push(pool.import(&problem.pool, d, &mut sub, &mut memo));
            }
        }
        let tape = Tape::new(&pool, &rhs);
        Ok(Network {
            pool,
            rhs,
            tape,
            names: problem.state_names(),
        })
    }

    /// Number of states.
    pub fn dim(&self) -> usize {
        self.rhs.len()
    }

    /// Evaluate ẋ = F(x) into `dx`.
    pub fn eval(&self, x: &[f64], dx: &mut [f64]) {
        let v = self.tape.eval_f64(x);
        dx.copy_from_slice(&v);
    }

    /// A = ∂F/∂x at the origin (symbolic derivatives evaluated in f64).
    pub fn jacobian_at_origin(&self) -> DMatrix<f64> {
        let mut pool = self.pool.clone();
        let n = self.dim();
        let mut ids = Vec::with_capacity(n * n);
        for r in 0..n {
            for c in 0..n {
                ids.push(pool.deriv(self.rhs[r], c as u32));
            }
        }
        let v = Tape::new(&pool, &ids).eval_f64(&vec![0.0; n]);
        DMatrix::from_row_slice(n, n, &v)
    }
}

/// M = ∂c/∂y(0): one row per primary input (node order, input order), one column per
/// output (node order, output order).
pub fn coupling_jacobian(problem: &Problem) -> DMatrix<f64> {
    let mut pool = problem.pool.clone();
    let (ni, no) = (problem.n_inputs(), problem.n_outputs());
    let mut entries: Vec<(usize, usize, Id)> = Vec::new();
    for c in &problem.couplings {
        let row = problem.input_offset(c.feeds.0) + c.feeds.1;
        for a in &c.args {
            let col = problem.output_offset(a.output.0) + a.output.1;
            let d = pool.deriv(c.phi_args, a.var);
            entries.push((row, col, d));
        }
    }
    let ids: Vec<Id> = entries.iter().map(|e| e.2).collect();
    let vals = Tape::new(&pool, &ids).eval_f64(&vec![0.0; problem.vars.len()]);
    let mut m = DMatrix::zeros(ni, no);
    for ((r, c, _), v) in entries.iter().zip(vals) {
        m[(*r, *c)] += v;
    }
    m
}

/// The set-point value of every primary input, Σ_t F_t(w*) (e.g. P_i*, Q_i*), stacked.
pub fn set_point_inputs(problem: &Problem) -> Vec<f64> {
    let ids: Vec<Id> = problem.couplings.iter().map(|c| c.at_value).collect();
    let vals = Tape::new(&problem.pool, &ids).eval_f64(&vec![0.0; problem.vars.len()]);
    let mut out = vec![0.0; problem.n_inputs()];
    for (c, v) in problem.couplings.iter().zip(vals) {
        out[problem.input_offset(c.feeds.0) + c.feeds.1] += v;
    }
    out
}

/// The exact rational value of a finite f64 (0 for non-finite input, which callers exclude).
fn f64_exact(x: f64) -> num_rational::BigRational {
    num_rational::BigRational::from_float(x).unwrap_or_default()
}
