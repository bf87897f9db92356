//! Stage 1 of the pipeline: the target of one attempt. For a mode and a box scale s it fixes
//! the shape of the proof obligations — per node its (C2) pieces (terms and drift shares),
//! their fields F_p(z) with linearisation and samples, and in the free-input modes the input
//! boxes U_i, the rational M and the coupling bounds (J_k, γ_k) — and the network-LMI maps
//! T_i = [M_i; E_i]. Methods read it; only the pipeline changes it (counterexamples join the
//! samples of their piece).

use nalgebra::DMatrix;
use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::{ToPrimitive, Zero};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::method::{seed_for, DriftSplit};
use super::round::{dyadic, dyadic_down, dyadic_up};
use super::Mode;
use crate::model::expr::Tape;
use crate::model::network;
use crate::model::problem::Problem;
use crate::sound::exact::format_rational;
use crate::sound::interval::Interval;
use crate::sound::query::{self, box_f64, node_box, Field, QBox};
use crate::sound::storage::QMat;

/// A (C2) field with its linearisation and samples.
#[derive(Clone, Debug)]
pub struct FieldData {
    /// ∂F/∂z(0): rows states, columns coordinates.
    pub jac: DMatrix<f64>,
    /// Positions of the node's states among the coordinates.
    pub x_pos: Vec<usize>,
    /// Sample points z_s and F(z_s): the box's corners (when few) and face centres,
    /// uniform random points, then the counterexamples in the order they were found.
    pub samples: Vec<(Vec<f64>, Vec<f64>)>,
    /// The box the random samples were drawn from: the query box, or the bounding box of
    /// the target set inside it.
    pub bbox: Vec<[f64; 2]>,
    /// Is the field linear (every component affine in z, zero at the origin)?
    pub linear: bool,
}

/// A target set E = {x : Σ_i x_iᵀ S_i x_i ≤ 1} (S_i ≻ 0, one per node): where a method is
/// asked to make the condition hold (its samples lie in E ∩ the boxes). The region it aims
/// at lies between E/√ρ and E, ρ = `ratio` (for quadratic storage: S_i ⪯ P_i ⪯ ρS_i).
#[derive(Clone, Debug, PartialEq)]
pub struct Ellipsoid {
    /// S_i per node.
    pub s: Vec<DMatrix<f64>>,
    /// ρ ≥ 1.
    pub ratio: f64,
}

impl Ellipsoid {
    /// Σ_i x_iᵀ S_i x_i over the nodes `nodes` (node index, coordinates in z) at z.
    pub fn value(&self, nodes: &[(usize, Vec<u32>)], z: &[f64]) -> f64 {
        let mut v = 0.0;
        for (k, vars) in nodes {
            let s = &self.s[*k];
            for (a, &va) in vars.iter().enumerate() {
                for (b, &vb) in vars.iter().enumerate() {
                    v += s[(a, b)] * z[va as usize] * z[vb as usize];
                }
            }
        }
        v
    }
}

impl FieldData {
    /// Linearise `field` and sample it: `n_random` uniform points plus the box's corners
    /// (when few) and the centres of its faces, all deterministic in `seed`. Points at the
    /// origin and points where F is not finite are left out. With `within`, the points lie
    /// in the target set instead: uniform in E ∩ box (by rejection from E's bounding box),
    /// and the ends of E's axes in place of corners and face centres.
    pub fn new(field: &Field, n_random: usize, seed: u64, within: Option<&Ellipsoid>) -> FieldData {
        let n = field.dim();
        let jv = field.jacobian_at_origin();
        let jac = DMatrix::from_fn(field.f.len(), n, |r, c| jv[r][c]);
        let x_pos = field.x_vars.iter().map(|&k| k as usize).collect();
        let b = box_f64(&field.bx);
        let mut pts: Vec<Vec<f64>> = Vec::new();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut bbox = b.clone();
        match within {
            None => {
                if n <= 6 {
                    for mask in 0..(1usize << n) {
                        pts.push(
                            (0..n)
                                .map(|j| if mask >> j & 1 == 1 { b[j][1] } else { b[j][0] })
                                .collect(),
                        );
                    }
                }
                for j in 0..n {
                    for side in 0..2 {
                        let mut p = vec![0.0; n];
                        p[j] = b[j][side];
                        pts.push(p);
                    }
                }
                for _ in 0..n_random {
                    pts.push(
                        (0..n)
                            .map(|j| {
                                if b[j][0] < b[j][1] {
                                    rng.gen_range(b[j][0]..=b[j][1])
                                } else {
                                    b[j][0]
                                }
                            })
                            .collect(),
                    );
                }
            }
            Some(e) => {
                // E's bounding box on the coordinates of its nodes: |z_j| ≤ √((S_k⁻¹)_jj).
                let mut bb = b.clone();
                let mut in_e = vec![false; n];
                for (k, vars) in &field.nodes {
                    let inv = e.s[*k].clone().try_inverse();
                    for (a, &v) in vars.iter().enumerate() {
                        let h = inv
                            .as_ref()
                            .map_or(f64::INFINITY, |m| m[(a, a)].max(0.0).sqrt());
                        let j = v as usize;
                        bb[j] = [b[j][0].max(-h), b[j][1].min(h)];
                        in_e[j] = true;
                        // The ends of the axis inside the box.
                        let t = 1.0 / e.s[*k][(a, a)].max(1e-300).sqrt();
                        for end in [b[j][0].max(-t), b[j][1].min(t)] {
                            let mut p = vec![0.0; n];
                            p[j] = end;
                            pts.push(p);
                        }
                    }
                }
                for j in 0..n {
                    if !in_e[j] {
                        for side in 0..2 {
                            let mut p = vec![0.0; n];
                            p[j] = b[j][side];
                            pts.push(p);
                        }
                    }
                }
                bbox = bb.clone();
                let mut found = 0;
                let mut tries = 0;
                while found < n_random && tries < 200 * n_random.max(1) {
                    tries += 1;
                    let z: Vec<f64> = (0..n)
                        .map(|j| {
                            if bb[j][0] < bb[j][1] {
                                rng.gen_range(bb[j][0]..=bb[j][1])
                            } else {
                                bb[j][0]
                            }
                        })
                        .collect();
                    if e.value(&field.nodes, &z) <= 1.0 {
                        pts.push(z);
                        found += 1;
                    }
                }
            }
        }
        let mut fd = FieldData {
            jac,
            x_pos,
            samples: Vec::new(),
            bbox,
            linear: field.is_linear(),
        };
        fd.extend(field, &pts);
        fd
    }

    /// Append the points `pts` (skipping the origin and points where F is not finite).
    pub fn extend(&mut self, field: &Field, pts: &[Vec<f64>]) {
        let tape = Tape::new(&field.pool, &field.f);
        for z in pts {
            if z.iter().all(|v| *v == 0.0) {
                continue;
            }
            let f = tape.eval_f64(z);
            if f.iter().all(|v| v.is_finite()) {
                self.samples.push((z.clone(), f));
            }
        }
    }
}

/// One (C2) piece of a node.
#[derive(Clone, Debug)]
pub struct PieceTarget {
    /// The coupling terms of the piece (indices into the problem's couplings).
    pub terms: Vec<usize>,
    /// Its share w_p of the drift f_i(x, 0, v) (exact mode; 1 otherwise).
    pub drift: BigRational,
    /// The field F_p(z) with v = 0, over the piece's coordinates z and its box.
    pub field: Field,
    /// Its linearisation and samples.
    pub data: FieldData,
    /// Global y positions of z's coordinates (exact mode: z = [u_p; x_i]); in the free-input
    /// modes the positions of x_i only.
    pub sel: Vec<usize>,
    /// Positions of z's coordinates in the node's [u_i; x_i].
    pub embed: Vec<usize>,
}

/// One node of a target.
#[derive(Clone, Debug)]
pub struct NodeTarget {
    /// The (C2) pieces (one in the free-input modes).
    pub pieces: Vec<PieceTarget>,
    /// Linearized and bounded modes: U_i.
    pub input_box: Option<QBox>,
    /// |u_i| + d_i, the size of the supply rate R_i.
    pub dim: usize,
}

/// Bounded mode: the bound of one coupling term's nonlinearity.
#[derive(Clone, Debug, PartialEq)]
pub struct TermBound {
    /// J_k, one entry per argument.
    pub j: Vec<BigRational>,
    /// γ_k.
    pub gamma: BigRational,
}

/// The target of one attempt.
#[derive(Clone, Debug)]
pub struct Target<'a> {
    /// The problem.
    pub problem: &'a Problem,
    /// The interconnection mode.
    pub mode: Mode,
    /// The box scale s: X_i = s·D_i.
    pub scale: BigRational,
    /// Per node.
    pub nodes: Vec<NodeTarget>,
    /// Linearized and bounded modes: the rational M of u = My (+ e(y) in bounded mode), by
    /// its non-zero entries.
    pub m: Option<RowSparse>,
    /// Bounded mode: per coupling term.
    pub bounds: Vec<TermBound>,
    /// Per node: T_i = [M_i; E_i] (rows [u_i; x_i], columns y) in f64, so that
    /// Φ(R) = Σ_i T_iᵀ R_i T_i.
    pub maps: Vec<DMatrix<f64>>,
    /// The target set the samples lie in (`None`: the boxes).
    pub within: Option<Ellipsoid>,
    /// The run's seed (methods derive their own seeds from it with
    /// [`super::method::seed_for`]).
    pub seed: u64,
    /// Whether progress bars are shown.
    pub progress: bool,
}

fn zeros(r: usize, c: usize) -> QMat {
    vec![vec![BigRational::zero(); c]; r]
}

/// A rational matrix by rows, each row's non-zero entries as (column, value) in increasing
/// column order. M of u = M y has as many entries in a row as there are coupling arguments
/// feeding the input (11 992 in the 2000 rows of the 1000-node feeder); dense, it is O(N²)
/// big rationals (4·10⁶ at N = 1000, about 240 MB of the producer's peak).
#[derive(Clone, Debug, PartialEq)]
pub struct RowSparse {
    /// The number of columns.
    pub ncols: usize,
    /// Per row, its non-zero entries.
    pub rows: Vec<Vec<(usize, BigRational)>>,
}

impl RowSparse {
    /// The certificate's wire form: per row its non-zero entries (column, exact string).
    pub fn to_wire(&self) -> crate::certify::certificate::WireM {
        use crate::certify::certificate::{SparseWire, WireM};
        WireM::Sparse(SparseWire {
            cols: self.ncols,
            rows: self
                .rows
                .iter()
                .map(|r| {
                    r.iter()
                        .filter(|(_, v)| !v.is_zero())
                        .map(|(c, v)| (*c, format_rational(v)))
                        .collect()
                })
                .collect(),
        })
    }

    /// An f64 copy, dense.
    pub fn to_f64(&self) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(self.rows.len(), self.ncols);
        for (r, row) in self.rows.iter().enumerate() {
            for (c, v) in row {
                m[(r, *c)] = v.to_f64().unwrap_or(f64::NAN);
            }
        }
        m
    }
}

fn q(x: i64) -> BigRational {
    BigRational::from_integer(BigInt::from(x))
}

/// The (C2) pieces of node `i` in exact mode: first the own piece (the terms reading only
/// `i`), then one piece per set of other nodes read; the drift shares by `split`.
pub fn exact_pieces(
    problem: &Problem,
    i: usize,
    split: DriftSplit,
) -> Vec<(Vec<usize>, BigRational)> {
    let mut groups: Vec<(Vec<usize>, Vec<usize>)> = vec![(vec![], vec![])];
    for t in problem.terms_feeding(i) {
        let others: Vec<usize> = problem.couplings[t]
            .nodes_read()
            .into_iter()
            .filter(|&k| k != i)
            .collect();
        match groups.iter_mut().find(|g| g.0 == others) {
            Some(g) => g.1.push(t),
            None => groups.push((others, vec![t])),
        }
    }
    let n = groups.len() as i64;
    groups
        .into_iter()
        .enumerate()
        .map(|(k, (_, terms))| {
            let w = match split {
                DriftSplit::OwnPiece if k == 0 => q(1),
                DriftSplit::OwnPiece => q(0),
                DriftSplit::Equal => BigRational::new(1.into(), n.into()),
            };
            (terms, w)
        })
        .collect()
}

/// Global y positions of the coordinates of an exact-mode piece of node `i`.
pub fn piece_sel(problem: &Problem, i: usize, terms: &[usize]) -> Vec<usize> {
    let mut sel = Vec::new();
    for k in query::piece_neighbours(problem, i, terms) {
        let off = problem.state_offset(k);
        sel.extend(off..off + problem.nodes[k].states.len());
    }
    let off = problem.state_offset(i);
    sel.extend(off..off + problem.nodes[i].states.len());
    sel
}

/// Global y positions of [u_i; x_i] in exact mode (u_i = the states of N(i)).
pub fn node_sel(problem: &Problem, i: usize) -> Vec<usize> {
    let mut sel = Vec::new();
    for k in problem.neighbours(i) {
        let off = problem.state_offset(k);
        sel.extend(off..off + problem.nodes[k].states.len());
    }
    let off = problem.state_offset(i);
    sel.extend(off..off + problem.nodes[i].states.len());
    sel
}

fn interval_of(b: &[BigRational; 2]) -> Interval {
    Interval::new(
        Interval::from_rational(&b[0]).lo(),
        Interval::from_rational(&b[1]).hi(),
    )
}

/// Upper bound of output `out` of `tape` over `bx` by interval evaluation on a uniform grid
/// of sub-boxes (`cells` per coordinate).
fn grid_sup(tape: &Tape, out: usize, bx: &[[f64; 2]], cells: usize) -> f64 {
    let n = bx.len();
    let total = cells.pow(n as u32);
    let mut best = f64::NEG_INFINITY;
    let mut x = vec![Interval::ZERO; n];
    for idx in 0..total {
        let mut r = idx;
        for j in 0..n {
            let c = r % cells;
            r /= cells;
            let (lo, hi) = (bx[j][0], bx[j][1]);
            let w = (hi - lo) / cells as f64;
            let a = if c == 0 { lo } else { lo + w * c as f64 };
            let b = if c + 1 == cells {
                hi
            } else {
                lo + w * (c + 1) as f64
            };
            x[j] = Interval::new(a.next_down().max(lo.min(a)), b.next_up().min(hi.max(b)));
        }
        let v = tape.eval_interval(&x)[out];
        best = best.max(v.hi());
    }
    best
}

/// Largest joint grid (cells in all) of the bounded mode's input-box estimate; above it, the
/// estimate adds the ranges of the input's terms instead (up to 7 outputs read: 5^7 = 78 125
/// cells; a feeder node with four neighbours reads 10). The committed bounded certificate
/// (mg3: at most 3 outputs per input) keeps the joint grid, its input boxes and its bytes.
const GRID_MAX_CELLS: usize = 100_000;

/// The range of the sum of `terms` (some of those feeding input `jn` of node `i`) over the
/// boxes (`scale`·D) of the outputs they read: an estimate on a grid of interval evaluations,
/// for the input box (C4) then proves. With every term of the input, the (C4) query's own
/// grid; with one term, a grid over that term's arguments only.
fn input_range(
    problem: &Problem,
    i: usize,
    jn: usize,
    terms: &[usize],
    scale: &BigRational,
) -> Result<(f64, f64), String> {
    let up = query::c4_bound_of(problem, i, jn, terms, true, &q(0), scale)?;
    let mut pp = up.pool.clone();
    let neg = pp.neg(up.g);
    let t = Tape::new(&pp, &[up.g, neg]);
    let bxf = box_f64(&up.bx);
    let cells = if bxf.len() <= 2 { 24 } else { 5 };
    // G = −c for bound 0 (upper query): sup(−G) = sup c; sup(G) = −inf c.
    Ok((-grid_sup(&t, 0, &bxf, cells), grid_sup(&t, 1, &bxf, cells)))
}

/// T_i = [M_i; E_i] for the free-input modes (rows u_i then x_i; columns y).
fn free_input_map(problem: &Problem, i: usize, m: &RowSparse) -> DMatrix<f64> {
    let nu = problem.nodes[i].inputs.len();
    let d = problem.nodes[i].states.len();
    let ny = problem.n_outputs();
    let (ro, yo) = (problem.input_offset(i), problem.output_offset(i));
    let mut t = DMatrix::zeros(nu + d, ny);
    for r in 0..nu {
        for (c, v) in &m.rows[ro + r] {
            t[(r, *c)] = v.to_f64().unwrap_or(f64::NAN);
        }
    }
    for r in 0..d {
        t[(nu + r, yo + r)] = 1.0;
    }
    t
}

/// The 0/1 map y ↦ (y_s)_{s ∈ sel}.
pub fn selection_map(sel: &[usize], ny: usize) -> DMatrix<f64> {
    DMatrix::from_fn(sel.len(), ny, |r, c| if sel[r] == c { 1.0 } else { 0.0 })
}

/// What fixes a target besides the problem.
#[derive(Clone, Debug)]
pub struct TargetSpec {
    /// The interconnection mode.
    pub mode: Mode,
    /// The box scale s (X_i = s·D_i).
    pub scale: BigRational,
    /// The target set inside the boxes (`None`: the boxes themselves).
    pub within: Option<Ellipsoid>,
    /// How the drift is spread over a node's pieces.
    pub split: DriftSplit,
    /// Random samples per piece.
    pub samples: usize,
    /// The run's seed.
    pub seed: u64,
    /// Show progress bars.
    pub progress: bool,
}

impl<'a> Target<'a> {
    /// The target of `spec`: samples per piece seeded from the seed and the piece.
    pub fn new(problem: &'a Problem, spec: &TargetSpec) -> Result<Target<'a>, String> {
        let TargetSpec {
            mode,
            scale,
            split,
            samples,
            seed,
            progress,
            ..
        } = spec;
        let (mode, split, samples, seed, progress) = (*mode, *split, *samples, *seed, *progress);
        let within = spec.within.as_ref();
        let n = problem.nodes.len();
        let ny = problem.n_outputs();
        let zero_gain = |i: usize| {
            zeros(
                problem.nodes[i].secondary.len(),
                problem.nodes[i].states.len(),
            )
        };
        let sample_seed = |i: usize, k: usize| seed_for(seed, &format!("{} {i} {k}", problem.name));
        let mut out = Target {
            problem,
            mode,
            scale: scale.clone(),
            nodes: Vec::new(),
            m: None,
            bounds: Vec::new(),
            maps: Vec::new(),
            within: spec.within.clone(),
            seed,
            progress,
        };
        if mode == Mode::Exact {
            for i in 0..n {
                let sel = node_sel(problem, i);
                let mut pieces = Vec::new();
                for (k, (terms, drift)) in exact_pieces(problem, i, split).into_iter().enumerate() {
                    let field =
                        query::piece_field(problem, i, &zero_gain(i), &terms, &drift, scale)?;
                    let data = FieldData::new(&field, samples, sample_seed(i, k), within);
                    let psel = piece_sel(problem, i, &terms);
                    let embed = psel
                        .iter()
                        .map(|g| {
                            sel.iter()
                                .position(|x| x == g)
                                .ok_or("a piece coordinate outside its node")
                        })
                        .collect::<Result<Vec<_>, _>>()?;
                    pieces.push(PieceTarget {
                        terms,
                        drift,
                        field,
                        data,
                        sel: psel,
                        embed,
                    });
                }
                out.maps.push(selection_map(&sel, ny));
                out.nodes.push(NodeTarget {
                    pieces,
                    input_box: None,
                    dim: sel.len(),
                });
            }
            return Ok(out);
        }
        let mq = if mode == Mode::Linearized {
            let m = network::coupling_jacobian(problem);
            let rows = (0..m.nrows())
                .map(|r| {
                    (0..m.ncols())
                        .filter(|&c| m[(r, c)] != 0.0)
                        .map(|c| (c, dyadic(m[(r, c)], 40)))
                        .filter(|(_, v)| !v.is_zero())
                        .collect()
                })
                .collect();
            RowSparse { ncols: ny, rows }
        } else {
            let mut acc: Vec<std::collections::BTreeMap<usize, BigRational>> =
                vec![Default::default(); problem.n_inputs()];
            // One pool for every term's derivatives (a clone per term was O(N²)).
            let mut pool = problem.pool.clone();
            for (t, c) in problem.couplings.iter().enumerate() {
                // J_k: midpoint of the interval Jacobian over W_k; γ_k from a grid bound.
                let grads: Vec<_> = c
                    .args
                    .iter()
                    .map(|a| pool.deriv(c.phi_args, a.var))
                    .collect();
                let tape = Tape::new(&pool, &grads);
                let nv = problem.vars.len();
                let mut x = vec![Interval::ZERO; nv];
                for a in &c.args {
                    x[a.var as usize] =
                        interval_of(&node_box(problem, a.output.0, scale)[a.output.1]);
                }
                let g = tape.eval_interval(&x);
                let j: Vec<BigRational> = g.iter().map(|iv| dyadic(iv.mid(), 30)).collect();
                let row = problem.input_offset(c.feeds.0) + c.feeds.1;
                for (a, jv) in c.args.iter().zip(&j) {
                    let col = problem.output_offset(a.output.0) + a.output.1;
                    *acc[row].entry(col).or_insert_with(BigRational::zero) += jv;
                }
                let probe = query::c6_term(problem, &mut pool, t, &j, &q(0), scale)?;
                // sup of Σ(∂φ − J)² = −G with γ = 0.
                let mut pp = probe.pool.clone();
                let neg = pp.neg(probe.g);
                let tp = Tape::new(&pp, &[neg]);
                let bxf = box_f64(&probe.bx);
                let cells = if bxf.len() <= 2 { 24 } else { 6 };
                let sup = grid_sup(&tp, 0, &bxf, cells).max(0.0);
                let gamma = dyadic_up(sup.sqrt() * 1.02 + 1e-9, 20);
                out.bounds.push(TermBound { j, gamma });
            }
            let rows = acc
                .into_iter()
                .map(|r| r.into_iter().filter(|(_, v)| !v.is_zero()).collect())
                .collect();
            RowSparse { ncols: ny, rows }
        };
        // The output y_g's box and the node it belongs to, by stacked output index g (the
        // boxes of the outputs are the first ones of the node's box, as below).
        let out_node: Vec<(usize, usize)> = (0..n)
            .flat_map(|k| (0..problem.nodes[k].outputs.len()).map(move |o| (k, o)))
            .collect();
        let boxes: Vec<QBox> = if mode == Mode::Linearized {
            (0..n).map(|k| node_box(problem, k, scale)).collect()
        } else {
            Vec::new()
        };
        for i in 0..n {
            let mut ub = QBox::new();
            let in_off = problem.input_offset(i);
            for jn in 0..problem.nodes[i].inputs.len() {
                let row = in_off + jn;
                let (lo, hi) = if mode == Mode::Linearized {
                    // Exact range of M_row · y over the box (over the row's non-zeros: the
                    // zeros add exactly nothing, and a feeder's row has a handful of them).
                    let (mut lo, mut hi) = (BigRational::zero(), BigRational::zero());
                    for (g, mv) in &mq.rows[row] {
                        let (k, o) = out_node[*g];
                        let bxk = &boxes[k];
                        let (a, b) = (mv * &bxk[o][0], mv * &bxk[o][1]);
                        let (mn, mx) = if a < b { (a, b) } else { (b, a) };
                        lo += mn;
                        hi += mx;
                    }
                    (lo.to_f64().unwrap_or(0.0), hi.to_f64().unwrap_or(0.0))
                } else {
                    let terms = query::terms_of_input(problem, i, jn);
                    let dims = query::outputs_read_by(problem, &terms).len() as u32;
                    if dims <= 2
                        || 5usize
                            .checked_pow(dims)
                            .is_some_and(|n| n <= GRID_MAX_CELLS)
                    {
                        input_range(problem, i, jn, &terms, scale)?
                    } else {
                        // A node with many neighbours: the joint grid would have 5^dims cells.
                        // The input is the sum of its terms, so the sum of their ranges (each
                        // over its own arguments) contains its range.
                        let mut sum = (0.0, 0.0);
                        for &t in &terms {
                            let (l, h) = input_range(problem, i, jn, &[t], scale)?;
                            sum = (sum.0 + l, sum.1 + h);
                        }
                        sum
                    }
                };
                let w = (hi - lo).abs().max(1e-6);
                ub.push([
                    dyadic_down(lo - w / 32.0 - 1e-6, 16),
                    dyadic_up(hi + w / 32.0 + 1e-6, 16),
                ]);
            }
            let field = query::free_input_field(problem, i, &zero_gain(i), &ub, scale)?;
            let data = FieldData::new(&field, samples, sample_seed(i, 0), within);
            let nu = problem.nodes[i].inputs.len();
            let d = problem.nodes[i].states.len();
            let off = problem.output_offset(i);
            out.maps.push(free_input_map(problem, i, &mq));
            out.nodes.push(NodeTarget {
                pieces: vec![PieceTarget {
                    terms: problem.terms_feeding(i),
                    drift: q(1),
                    field,
                    data,
                    sel: (off..off + d).collect(),
                    embed: (0..nu + d).collect(),
                }],
                input_box: Some(ub),
                dim: nu + d,
            });
        }
        out.m = Some(mq);
        Ok(out)
    }

    /// The counterexamples join the samples of their piece.
    pub fn add_counterexamples(&mut self, cex: &[Vec<Vec<Vec<f64>>>]) {
        for (node, c) in self.nodes.iter_mut().zip(cex) {
            for (piece, pts) in node.pieces.iter_mut().zip(c) {
                piece.data.extend(&piece.field, pts);
            }
        }
    }

    /// Exact mode: the field of piece `k` of node `i` with the secondary inputs free,
    /// F_p(z, v) over z (the piece's coordinates) then v (for methods that train K_i).
    pub fn field_free_v(&self, i: usize, k: usize) -> Result<Field, String> {
        let p = &self.nodes[i].pieces[k];
        if let Some(ub) = &self.nodes[i].input_box {
            // Linearized and bounded modes: the node's one piece, inputs free in U_i.
            return query::free_input_field_free_v(self.problem, i, ub, &self.scale);
        }
        query::piece_field_free_v(self.problem, i, &p.terms, &p.drift, &self.scale)
    }

    /// The number of (C2) pieces over all nodes.
    pub fn n_pieces(&self) -> usize {
        self.nodes.iter().map(|n| n.pieces.len()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::certify::certificate::WireM;
    use crate::sound::storage::qmat_f64;
    use proptest::prelude::*;
    use rand::Rng;

    /// The non-zero entries of the dense `m` (`ncols` columns).
    fn from_dense(m: &QMat, ncols: usize) -> RowSparse {
        let rows = m
            .iter()
            .map(|r| {
                r.iter()
                    .enumerate()
                    .filter(|(_, v)| !v.is_zero())
                    .map(|(c, v)| (c, v.clone()))
                    .collect()
            })
            .collect();
        RowSparse { ncols, rows }
    }

    /// Dense rows, zeros included (written independently of `to_wire`'s placement).
    fn to_dense(s: &RowSparse) -> QMat {
        (0..s.rows.len())
            .map(|r| {
                (0..s.ncols)
                    .map(|c| {
                        let e = s.rows[r].iter().find(|(k, _)| *k == c);
                        e.map_or_else(BigRational::zero, |(_, v)| v.clone())
                    })
                    .collect()
            })
            .collect()
    }

    /// Each coupling term's grid range (the bounded mode's input-box estimate, term by term,
    /// for nodes with many neighbours) contains the term's values at random points of its arguments' boxes,
    /// and at half scale it is no wider than at full scale.
    #[test]
    fn term_ranges_contain_the_terms_values() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/certificates/feeder20/problem.toml"
        ))
        .unwrap();
        let p = Problem::from_str(&text, "feeder20").unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (one, half) = (q(1), BigRational::new(1.into(), 2.into()));
        for (t, c) in p.couplings.iter().enumerate() {
            let (i, jn) = c.feeds;
            let (lo, hi) = input_range(&p, i, jn, &[t], &one).unwrap();
            let (lo2, hi2) = input_range(&p, i, jn, &[t], &half).unwrap();
            assert!(
                lo <= lo2 && hi2 <= hi && lo < hi,
                "{}: {lo} {hi} {lo2} {hi2}",
                c.name
            );
            for _ in 0..200 {
                let mut x = vec![0.0; p.vars.len()];
                for a in &c.args {
                    let b = &node_box(&p, a.output.0, &one)[a.output.1];
                    let (l, h) = (b[0].to_f64().unwrap(), b[1].to_f64().unwrap());
                    x[p.nodes[a.output.0].states[a.output.1] as usize] = rng.gen_range(l..=h);
                }
                let v = p.pool.eval_f64(c.phi_states, &x);
                let tol = 1e-12 * (1.0 + v.abs());
                assert!(
                    lo - tol <= v && v <= hi + tol,
                    "{}: {v} outside [{lo}, {hi}]",
                    c.name
                );
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The sparse M keeps exactly the non-zero entries, and its dense, wire and f64 forms
        /// are those of the dense matrix it came from (the oracle: the dense functions).
        #[test]
        fn row_sparse_is_the_dense_matrix(
            r in 0usize..6, c in 1usize..7,
            ks in proptest::collection::vec(prop_oneof![3 => Just(0i64), 1 => -50i64..50], 42),
        ) {
            let dense: QMat = (0..r)
                .map(|i| (0..c).map(|j| BigRational::new(ks[i * 7 + j].into(), 8.into())).collect())
                .collect();
            let s = from_dense(&dense, c);
            prop_assert_eq!(s.rows.len(), r);
            for (row, drow) in s.rows.iter().zip(&dense) {
                prop_assert!(row.windows(2).all(|w| w[0].0 < w[1].0));
                prop_assert!(row.iter().all(|(_, v)| !v.is_zero()));
                prop_assert_eq!(row.len(), drow.iter().filter(|v| !v.is_zero()).count());
            }
            prop_assert_eq!(&to_dense(&s), &dense);
            prop_assert_eq!(s.to_wire(), WireM::sparse_of(&dense, c));
            prop_assert_eq!(&s.to_wire().to_dense().unwrap(), &dense);
            if r > 0 {
                prop_assert_eq!(s.to_f64(), qmat_f64(&dense));
            }
        }
    }
}
