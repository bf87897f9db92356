//! `check_*`: the conditions of docs/design.md §3 against the problem, in order — the
//! header, per node (C1) (C2) (C3) (C4), the mode's extra conditions ((C4) exactly and the
//! Jacobian tolerance of M in linearized mode; (C6) in bounded mode), and the network LMI
//! (C5 / C5'); for a central certificate (Z1), (Z3) or (Z3') and (Z2) instead of the per-node
//! conditions and the LMI. Every error is `where: what`.

use crate::ad::Ad;
use crate::cert::{Central, Cert, Mat, Mode, Proof, QBox, Storage};
use crate::expr::{affine_in_inputs, eval_ad, Env};
use crate::fail_if;
use crate::ival::Iv;
use crate::linalg::{check_dims, check_shape, check_symmetric, ldlt, positive_definite, rounded_ldlt, Sparse};
use crate::num::{f64_to_q, q_up, qcmp, qeq, qop, show, Work, MAX_CERT_WORK, Q};
use crate::problem::{Arg, Problem};
use crate::query::{Drift, Inputs, Outside, QuadForm, Query, StorageIv, TermEval};
use crate::tree::{prove_leaf, replay, Rules};
use num_traits::{One, Signed, Zero};
use std::collections::{BTreeMap, BTreeSet, HashMap};

fn zeros(r: usize, c: usize) -> Mat {
    vec![vec![Q::zero(); c]; r]
}
/// The row e_j of length n.
fn unit(n: usize, j: usize) -> Vec<Q> {
    (0..n).map(|k| if k == j { Q::one() } else { Q::zero() }).collect()
}
fn neg(m: Sparse) -> Sparse {
    m.into_iter().map(|r| r.into_iter().map(|(j, v)| (j, -v)).collect()).collect()
}
fn fmt_box(b: &[(Q, Q)]) -> String {
    b.iter().map(|(l, h)| format!("[{l}, {h}]")).collect::<Vec<_>>().join(" x ")
}
fn fmt_row(r: &[Q]) -> String {
    format!("[{}]", r.iter().map(Q::to_string).collect::<Vec<_>>().join(", "))
}
/// Largest number of variables of a query box (every (C2)–(C6) query), of the network the
/// checker certifies (its states, primary and secondary inputs, the network LMI's dimension:
/// its matrices are sparse: 16 384 holds the bounded LMI of a 1000-node feeder, 7996), and of
/// the widths of a neural storage (a leaf costs h·m). They bound the memory of a leaf's
/// Hessian (64³ intervals) and the sizes of the network's data; the LDLᵀ's fill and work have
/// limits of their own.
pub const MAX_QUERY_DIM: usize = 64;
/// See [`MAX_QUERY_DIM`].
pub const MAX_NET_DIM: usize = 16384;
/// See [`MAX_QUERY_DIM`].
pub const MAX_STORAGE_WIDTH: usize = 256;

/// x += v, metered by `w` and within [`crate::num::MAX_BITS`].
fn acc(w: &Work, x: &mut Q, v: Q) -> Result<(), String> {
    *x = w.op(x, &v, |a, b| qop(a, b, false))?;
    Ok(())
}
/// a·b, metered by `w` and within [`crate::num::MAX_BITS`].
fn mul(w: &Work, a: &Q, b: &Q) -> Result<Q, String> {
    w.op(a, b, |a, b| qop(a, b, true))
}
fn mat_eq(a: &Mat, b: &Mat) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(r, s)| r.len() == s.len() && r.iter().zip(s).all(|(x, y)| qeq(x, y)))
}

/// Derived network data shared by the checks.
pub struct Net<'a> {
    p: &'a Problem,
    c: &'a Cert,
    /// y-offset of each node (y = x stacked).
    yoff: Vec<usize>,
    /// Offset of each node's inputs in the stacked input vector.
    uoff: Vec<usize>,
    /// n_y.
    ny: usize,
    /// Total number of primary inputs.
    nu: usize,
    /// X_i = s·D_i.
    pub xbox: Vec<QBox>,
    /// Terms feeding each node.
    feeds: Vec<Vec<usize>>,
    /// The meter of the exact arithmetic on certificate numbers.
    work: Work,
    /// Coupling-term index by name.
    term_ix: HashMap<&'a str, usize>,
    /// Every node's V_k (shapes and (C1) checked by [`check_v`] before any tree).
    sts: Vec<StorageIv>,
}

impl<'a> Net<'a> {
    fn new(p: &'a Problem, c: &'a Cert) -> Result<Net<'a>, String> {
        let (mut yoff, mut uoff, mut ny, mut nu, mut nv) = (Vec::new(), Vec::new(), 0, 0, 0);
        for n in &p.nodes {
            yoff.push(ny);
            uoff.push(nu);
            ny += n.states.len();
            nu += n.inputs.len();
            nv += n.secondary.len();
        }
        let k = if c.mode == Mode::Bounded { p.terms.len() } else { 0 };
        let sizes = [(ny, "states"), (nu, "primary inputs"), (nv, "secondary inputs"), (ny + k, "LMI dimensions")];
        if let Some((n, what)) = sizes.into_iter().find(|x| x.0 > MAX_NET_DIM) {
            return Err(format!("nodes: the network has {n} {what}, beyond the limit of {MAX_NET_DIM}"));
        }
        let work = Work::new(MAX_CERT_WORK);
        let sc = |b: &Q| mul(&work, b, &c.scale).map_err(|e| format!("scale: s*D_i: {e}"));
        let xbox = p.nodes.iter().map(|n| n.domain.iter().map(|(l, h)| Ok((sc(l)?, sc(h)?))).collect()).collect::<Result<_, String>>()?;
        let mut feeds = vec![Vec::new(); p.nodes.len()];
        for (k, t) in p.terms.iter().enumerate() {
            feeds[t.node].push(k);
        }
        let term_ix = p.terms.iter().enumerate().map(|(k, t)| (t.name.as_str(), k)).collect();
        let sts = c.nodes.iter().map(|n| StorageIv::new(&n.storage)).collect();
        Ok(Net { p, c, yoff, uoff, ny, nu, xbox, feeds, work, term_ix, sts })
    }

    /// Nodes other than i read by these terms, increasing.
    fn nbrs(&self, i: usize, terms: &[usize]) -> Vec<usize> {
        let s: BTreeSet<usize> = terms.iter().flat_map(|&t| self.p.terms[t].args.iter().map(|a| a.node)).filter(|&k| k != i).collect();
        s.into_iter().collect()
    }

    fn dim(&self, k: usize) -> usize {
        self.p.nodes[k].states.len()
    }

    /// K and c of the `O` leaves of a query whose variable j is state `coords[j]` = (node,
    /// state) — an output (node, o) is state o, since y = x — or an input ((usize::MAX, 0)):
    /// the nodes all of whose states are variables, each with their positions.
    fn outside(&self, coords: &[(usize, usize)]) -> Outside<'_> {
        let nodes: BTreeSet<usize> = coords.iter().map(|c| c.0).filter(|&k| k < self.p.nodes.len()).collect();
        let pos = |k: usize| (0..self.dim(k)).map(|o| coords.iter().position(|&c| c == (k, o))).collect::<Option<Vec<_>>>();
        let parts: Vec<(usize, Vec<usize>)> = nodes.into_iter().filter_map(|k| Some((k, pos(k)?))).collect();
        let names = parts.iter().map(|(k, _)| self.p.nodes[*k].name.as_str()).collect::<Vec<_>>().join(", ");
        let what = format!("the sum of V_k over K = {{{names}}}");
        Outside { parts: parts.into_iter().map(|(k, ps)| (&self.sts[k], ps)).collect(), what, c: q_up(&self.c.level) }
    }

    fn prove(&self, q: &Query, proof: &Proof, w: &str, rules: Rules) -> Result<(), String> {
        let p = self.p;
        replay(&proof.bx, &proof.tree, &mut |i, m, qb, fb| prove_leaf(q, p, i, m, qb, fb, rules)).map(drop).map_err(|e| format!("{w} {e}"))
    }
}

fn check_box(got: &QBox, want: &QBox, w: &str) -> Result<(), String> {
    if want.len() > MAX_QUERY_DIM {
        return Err(format!("{w} box: the query has {} variables, beyond the limit of {MAX_QUERY_DIM}", want.len()));
    }
    fail_if(got.len() != want.len(), || format!("{w} box: {} variables, expected {} (the query box)", got.len(), want.len()))?;
    if let Some((j, (g, e))) = got.iter().zip(want).enumerate().find(|(_, (g, e))| !(qeq(&g.0, &e.0) && qeq(&g.1, &e.1))) {
        let why = "(the query box must be covered exactly)";
        return Err(format!("{w} box: variable {j} is [{}, {}], expected [{}, {}] {why}", g.0, g.1, e.0, e.1));
    }
    Ok(())
}

fn ivm(m: &[Vec<Q>]) -> Vec<Vec<Iv>> {
    m.iter().map(|r| r.iter().map(Iv::from_q).collect()).collect()
}

/// Checks the certificate against the problem whose bytes hash to `sha`.
pub fn check(p: &Problem, c: &Cert, sha: &str) -> Result<(), String> {
    fail_if(c.sha256 != sha, || format!("problem: sha256 {} does not match the problem file (sha256 {sha})", c.sha256))?;
    if c.problem_name != p.name {
        return Err(format!("problem: name {:?} does not match the problem's name {:?}", c.problem_name, p.name));
    }
    fail_if(!(c.scale.is_positive() && c.scale <= Q::one()), || format!("scale: s = {} must satisfy 0 < s <= 1", c.scale))?;
    fail_if(!c.level.is_positive(), || format!("level: c = {} must be > 0", c.level))?;
    fail_if(!c.epsilon.is_positive(), || format!("epsilon: {} must be > 0", c.epsilon))?;
    match (c.mode, c.lin_m.is_some(), c.bounded.is_some()) {
        (Mode::Exact, false, false) | (Mode::Linearized, true, false) | (Mode::Bounded, false, true) => {}
        _ => return Err("mode: `linearized` must be present iff mode is linearized, `bounded` iff bounded".into()),
    }
    if c.central.is_none() && c.nodes.len() != p.nodes.len() {
        return Err(format!("nodes: {} entries, the problem has {} nodes", c.nodes.len(), p.nodes.len()));
    }
    for (i, nd) in p.nodes.iter().enumerate() {
        if let Some(nc) = c.nodes.get(i).filter(|nc| nc.name != nd.name) {
            return Err(format!("nodes: entry {:?} where node {:?} was expected (problem order)", nc.name, nd.name));
        }
        fail_if(!nd.output_is_state, || format!("node {}: certification requires y = x (output j must be exactly state j)", nd.name))?;
    }
    let net = Net::new(p, c)?;
    if let Some(m) = &c.lin_m {
        check_dims(&m.iter().map(|r| r.0).collect::<Vec<_>>(), net.nu, net.ny, "linearized.M")?;
    }
    if let Some(z) = &c.central {
        return check_central(&net, z);
    }
    if let Some(b) = &c.bounded {
        if b.len() != p.terms.len() {
            return Err(format!("bounded.terms: {} entries, the problem has {} coupling terms", b.len(), p.terms.len()));
        }
    }
    // V_i's shapes and (C1), for every node before any tree (`O` leaves use every V_k ≥ 0).
    for (nd, nc) in p.nodes.iter().zip(&c.nodes) {
        let at = ["storage", "storage.P", "alpha"].map(|f| format!("node {} {f}", nd.name));
        check_v(&nc.storage, &nc.alpha, nd.states.len(), at, "(C1)")?;
    }
    for i in 0..p.nodes.len() {
        check_node(&net, i)?;
    }
    match c.mode {
        Mode::Linearized => check_jacobian(&net)?,
        Mode::Bounded => check_sector(&net)?,
        Mode::Exact => {}
    }
    check_lmi(&net)
}

/// V's shapes over d variables (P symmetric; a neural V's W1 h × d, W2 m × h, 1 ≤ h, m ≤
/// [`MAX_STORAGE_WIDTH`]), then α > 0 and P − αI ≻ 0 by exact LDLᵀ ((C1), (Z1)). `at` names the
/// storage, its P and α.
fn check_v(st: &Storage, alpha: &Q, d: usize, at: [String; 3], tag: &str) -> Result<(), String> {
    let [w, wp, wa] = at;
    check_symmetric(st.p(), d, &wp)?;
    if let Storage::Neural { w1, w2, .. } = st {
        fail_if(w1.is_empty() || w2.is_empty(), || format!("{w}: W1 and W2 need at least one row"))?;
        if w1.len().max(w2.len()) > MAX_STORAGE_WIDTH {
            return Err(format!("{w}: W1 and W2 have {} and {} rows, beyond the limit of {MAX_STORAGE_WIDTH}", w1.len(), w2.len()));
        }
        check_shape(w1, w1.len(), d, &format!("{w}.W1"))?;
        check_shape(w2, w2.len(), w1.len(), &format!("{w}.W2"))?;
    }
    fail_if(!alpha.is_positive(), || format!("{wa}: {alpha} must be > 0"))?;
    let mut shifted = st.p().clone();
    for (j, row) in shifted.iter_mut().enumerate() {
        row[j] -= alpha;
    }
    positive_definite(&shifted, tag).map_err(|e| format!("{wa}: P - alpha*I {e}"))
}

/// (C3), (Z3'): V − c > 0 (strict) on the 2d faces of the box `x`, proofs[2j] on the lower
/// face of variable j (x_j = lo_j), proofs[2j + 1] on the upper; `w` names the list, `at(k)`
/// entry k's box and its tree.
fn check_faces(net: &Net, st: &StorageIv, x: &QBox, proofs: &[Proof], w: &str, at: impl Fn(usize) -> [String; 2]) -> Result<(), String> {
    fail_if(proofs.len() != 2 * x.len(), || format!("{w}: {} entries, expected 2*{} (one per face)", proofs.len(), x.len()))?;
    let level = Query::Level { st, c: Iv::from_q(&net.c.level) };
    for (k, pr) in proofs.iter().enumerate() {
        let mut face = x.clone();
        let b = if k % 2 == 0 { face[k / 2].0.clone() } else { face[k / 2].1.clone() };
        face[k / 2] = (b.clone(), b);
        let [wb, wt] = at(k);
        check_box(&pr.bx, &face, &wb)?;
        net.prove(&level, pr, &wt, Rules { strict: true, taylor: false, basis: None, outside: None })?;
    }
    Ok(())
}

/// Per input of a node, the terms of `ts` feeding it (in `ts` order), each argument read
/// from z at `pos(arg)`.
fn per_input(p: &Problem, ts: &[usize], inputs: usize, pos: impl Fn(&Arg) -> usize) -> Vec<Vec<TermEval>> {
    let terms = |inp| ts.iter().filter(move |&&t| p.terms[t].input == inp);
    (0..inputs).map(|inp| terms(inp).map(|&t| TermEval::new(p, t, p.terms[t].args.iter().map(&pos).collect())).collect()).collect()
}

/// A central certificate (certificates/README.md, "Central certificates"): (Z1) with V's
/// shapes, the shapes of K (and M, whose Jacobian check is the linearized mode's), then per
/// face of D (Z3') by trees (neural V) or (Z3) exactly (quadratic V), then (Z2) over D.
fn check_central(net: &Net, z: &Central) -> Result<(), String> {
    let (p, c, n) = (net.p, net.c, net.ny);
    let pm = z.storage.p();
    check_v(&z.storage, &z.alpha, n, ["storage", "storage: P", "storage: alpha"].map(String::from), "(Z1)")?;
    check_shape(&z.gain, p.nodes.iter().map(|nd| nd.secondary.len()).sum(), n, "gain")?;
    check_jacobian(net)?;
    let (d, st): (QBox, _) = (net.xbox.concat(), StorageIv::new(&z.storage));
    let names: Vec<&String> = p.nodes.iter().flat_map(|nd| &nd.states).collect();
    let face = |k: usize| format!("containment state {} {} face", names[k / 2], ["lower", "upper"][k % 2]);
    if let Some(trees) = &z.containment {
        // (Z3'): V − c > 0 on every face of D, by trees as (C3)'s.
        check_faces(net, &st, &d, trees, "containment", |k| [format!("containment[{k}]"), face(k) + ":"])?;
    }
    // (Z3) (exact, cheap): [[P, e_j], [e_jᵀ, b²/c]] ≻ 0, i.e. b² > c (P⁻¹)_jj: xᵀPx > c on the face's hyperplane.
    for (k, b) in d.iter().flat_map(|(lo, hi)| [lo, hi]).enumerate().filter(|_| z.containment.is_none()) {
        let (w, j) = (face(k), k / 2);
        let t = mul(&net.work, b, b).and_then(|b2| net.work.op(&b2, &c.level, |a, l| a / l)).map_err(|e| format!("{w}: b^2/c: {e}"))?;
        let mut m: Mat = pm.iter().zip(unit(n, j)).map(|(r, e)| r.iter().cloned().chain([e]).collect()).collect();
        m.push(unit(n, j).into_iter().chain([t]).collect());
        positive_definite(&m, "(Z3: V <= c somewhere on the face)").map_err(|e| format!("{w}: [[P, e_j], [e_j^T, b^2/c]] {e}"))?;
    }
    // (Z2): G = −ε xᵀx − ∇V·F over D (s = 1, so X_i = D_i); F as the problem writes f_i, with
    // c_i the terms feeding node i summed in problem order (exact) or node i's rows of M x.
    check_box(&z.decrease.bx, &d, "decrease")?;
    let rows = z.basis.as_ref().map(|b| basis_rows(net, b, n, "decrease")).transpose()?;
    let gain = ivm(&z.gain);
    let (mut v0, mut nodes) = (0, Vec::new());
    let dense = |(n, r): &(usize, BTreeMap<usize, Q>)| (0..*n).map(|k| r.get(&k).map_or(Iv::ZERO, Iv::from_q)).collect();
    for (i, nd) in p.nodes.iter().enumerate() {
        let inputs = match &c.lin_m {
            Some(m) => Inputs::Linear(m[net.uoff[i]..][..nd.inputs.len()].iter().map(dense).collect()),
            None => Inputs::Terms(per_input(p, &net.feeds[i], nd.inputs.len(), |a| net.yoff[a.node] + a.output)),
        };
        nodes.push((net.yoff[i], gain[v0..v0 + nd.secondary.len()].to_vec(), inputs));
        v0 += nd.secondary.len();
    }
    let eps: Mat = (0..n).map(|j| unit(n, j).into_iter().map(|e| -e * &c.epsilon).collect()).collect();
    let qy = Query::Central { st: &st, quad: QuadForm::new(&eps), nodes };
    let out = Outside { parts: vec![(&st, (0..n).collect())], what: format!("V(x) = {}", z.storage.formula()), c: q_up(&c.level) };
    net.prove(&qy, &z.decrease, "decrease", Rules { strict: false, taylor: true, basis: rows.as_deref(), outside: Some(&out) })?;
    Ok(())
}

fn check_node(net: &Net, i: usize) -> Result<(), String> {
    let (c, nd, nc) = (net.c, &net.p.nodes[i], &net.c.nodes[i]);
    let (w, d) = (format!("node {}", nd.name), nd.states.len());
    check_shape(&nc.gain, nd.secondary.len(), d, &format!("{w} gain"))?;
    let feeds = &net.feeds[i];
    let nb = net.nbrs(i, feeds);
    let nu = match c.mode {
        Mode::Exact => nb.iter().map(|&k| net.dim(k)).sum(),
        _ => nd.inputs.len(),
    };
    check_symmetric(&nc.supply, nu + d, &format!("{w} supply"))?;
    let ubox: QBox = match (c.mode, &nc.input_box) {
        (Mode::Exact, None) => nb.iter().flat_map(|&k| net.xbox[k].clone()).collect(),
        (Mode::Exact, Some(_)) => return Err(format!("{w} input_box: must be absent in exact mode (U_i is the neighbours' boxes)")),
        (_, None) => return Err(format!("{w} input_box: required in this mode")),
        (_, Some(b)) => {
            fail_if(b.len() != nd.inputs.len(), || format!("{w} input_box: {} entries, the node has {} inputs", b.len(), nd.inputs.len()))?;
            // 0 ∈ U_ij (u = 0 at the equilibrium; T and H leaves use G(0) = 0 at a point of the box).
            if let Some(j) = b.iter().position(|(l, h)| l.is_positive() || h.is_negative() || !qcmp(l, h).is_lt()) {
                return Err(format!("{w} input_box[{j}]: [{}, {}] must satisfy lo <= 0 <= hi and lo < hi", b[j].0, b[j].1));
            }
            b.clone()
        }
    };
    let st = &net.sts[i];
    check_c2(net, i, &w, st, &ubox)?;
    // (C3) level containment, strict, on the 2d faces of X_i.
    check_faces(net, st, &net.xbox[i], &nc.c3, &format!("{w} c3"), |k| [0, 1].map(|_| format!("{w} c3[{k}]")))?;
    // (C4) input range.
    match c.mode {
        Mode::Exact | Mode::Linearized if !nc.c4.is_empty() => Err(format!("{w} c4: must be empty in this mode")),
        Mode::Exact => Ok(()),
        Mode::Linearized => check_c4_linear(net, i, &w, &ubox),
        Mode::Bounded => check_c4_bounded(net, i, &w, &ubox),
    }
}

fn check_c2(net: &Net, i: usize, w: &str, st: &StorageIv, ubox: &QBox) -> Result<(), String> {
    let (p, c, nd, nc) = (net.p, net.c, &net.p.nodes[i], &net.c.nodes[i]);
    let (d, feeds) = (nd.states.len(), &net.feeds[i]);
    fail_if(nc.c2.is_empty(), || format!("{w} c2: at least one piece is required"))?;
    let mut used: Vec<Vec<usize>> = Vec::new();
    let mut all = BTreeSet::new();
    let mut sum = Q::zero();
    for (k, pc) in nc.c2.iter().enumerate() {
        let mut ts = Vec::new();
        for name in &pc.terms {
            let Some(&t) = net.term_ix.get(name.as_str()) else {
                return Err(format!("{w} c2[{k}] terms: unknown coupling term {name:?}"));
            };
            fail_if(p.terms[t].node != i, || format!("{w} c2[{k}] terms: {name} does not feed node {}", nd.name))?;
            fail_if(!all.insert(t), || format!("{w} c2[{k}] terms: {name} appears twice (pieces must be disjoint)"))?;
            ts.push(t);
        }
        fail_if(pc.drift.is_negative(), || format!("{w} c2[{k}] drift: {} must be >= 0", pc.drift))?;
        acc(&net.work, &mut sum, pc.drift.clone()).map_err(|e| format!("{w} c2: the drifts' sum: {e}"))?;
        used.push(ts);
    }
    if let Some(&t) = feeds.iter().find(|t| !all.contains(t)) {
        return Err(format!("{w} c2: coupling term {} feeds the node but is in no piece", p.terms[t].name));
    }
    fail_if(!sum.is_one(), || format!("{w} c2: the drifts sum to {sum}, not exactly 1"))?;
    let gain = ivm(&nc.gain);
    if c.mode != Mode::Exact {
        fail_if(nc.c2.len() != 1, || format!("{w} c2: this mode takes exactly one piece"))?;
        let pc = &nc.c2[0];
        fail_if(!mat_eq(&pc.q, &nc.supply), || format!("{w} c2[0] Q: must equal the supply matrix R_i in this mode"))?;
        let want: QBox = ubox.iter().chain(&net.xbox[i]).cloned().collect();
        let wk = format!("{w} c2[0]");
        check_box(&pc.proof.bx, &want, &wk)?;
        let rows = pc.basis.as_ref().map(|b| basis_rows(net, b, want.len(), &wk)).transpose()?;
        let coords: Vec<(usize, usize)> = ubox.iter().map(|_| (usize::MAX, 0)).chain((0..d).map(|o| (i, o))).collect();
        let qy = Query::Dissip { node: i, st, gain, quad: QuadForm::new(&pc.q), inputs: Inputs::Free, drift: Drift::Full };
        let rules = Rules { strict: false, taylor: true, basis: rows.as_deref(), outside: Some(&net.outside(&coords)) };
        return net.prove(&qy, &pc.proof, &wk, rules);
    }
    if nc.c2.len() > 1 {
        if let Some(j) = nd.dynamics.iter().position(|e| !affine_in_inputs(e)) {
            return Err(format!(
                "{w} c2: with more than one piece f_i must be affine in the inputs, and the dynamics of {} is not (syntactic rule)",
                nd.states[j]
            ));
        }
    }
    // Exact mode: R_i = Σ_p E_pᵀ Q_p E_p, then each piece's query.
    let nb = net.nbrs(i, feeds);
    let nu: usize = nb.iter().map(|&k| net.dim(k)).sum();
    let mut rsum = zeros(nu + d, nu + d);
    let mut pieces = Vec::new();
    for (k, (pc, ts)) in nc.c2.iter().zip(&used).enumerate() {
        let wk = format!("{w} c2[{k}]");
        let np = net.nbrs(i, ts);
        let nup: usize = np.iter().map(|&k| net.dim(k)).sum();
        check_symmetric(&pc.q, nup + d, &format!("{wk} Q"))?;
        // Position of each z_p coordinate inside [u_i; x_i], and of each node's block in z_p.
        let mut emap = Vec::new();
        let mut zpos = vec![usize::MAX; p.nodes.len()];
        for &kk in &np {
            zpos[kk] = emap.len();
            let off: usize = nb.iter().take_while(|&&m| m != kk).map(|&m| net.dim(m)).sum();
            emap.extend(off..off + net.dim(kk));
        }
        zpos[i] = emap.len();
        emap.extend(nu..nu + d);
        for (a, ra) in pc.q.iter().enumerate() {
            for (b, v) in ra.iter().enumerate() {
                acc(&net.work, &mut rsum[emap[a]][emap[b]], v.clone())
                    .map_err(|e| format!("{w} supply: the sum of the pieces' E_p^T Q_p E_p: {e}"))?;
            }
        }
        let want: QBox = np.iter().flat_map(|&kk| net.xbox[kk].clone()).chain(net.xbox[i].clone()).collect();
        check_box(&pc.proof.bx, &want, &wk)?;
        let rows = pc.basis.as_ref().map(|b| basis_rows(net, b, want.len(), &wk)).transpose()?;
        let coords: Vec<(usize, usize)> = np.iter().chain([&i]).flat_map(|&kk| (0..net.dim(kk)).map(move |o| (kk, o))).collect();
        let per = per_input(p, ts, nd.inputs.len(), |a| zpos[a.node] + a.output);
        let drift = match (pc.drift.is_one(), ts.is_empty()) {
            (true, _) => Drift::Full,
            (_, true) => Drift::Only(Iv::from_q(&pc.drift)),
            _ => Drift::Mixed(Iv::from_q(&(Q::one() - &pc.drift)), Iv::from_q(&pc.drift)),
        };
        let qy = Query::Dissip { node: i, st, gain: gain.clone(), quad: QuadForm::new(&pc.q), inputs: Inputs::Terms(per), drift };
        pieces.push((qy, wk, rows, net.outside(&coords)));
    }
    fail_if(!mat_eq(&rsum, &nc.supply), || format!("{w} supply: R_i is not exactly the sum of the pieces' E_p^T Q_p E_p"))?;
    for ((qy, wk, rows, out), pc) in pieces.iter().zip(&nc.c2) {
        net.prove(qy, &pc.proof, wk, Rules { strict: false, taylor: true, basis: rows.as_deref(), outside: Some(out) })?;
    }
    Ok(())
}

/// A piece's basis B: n × n, with BᵀB ≻ 0 by exact LDLᵀ in natural order (B invertible),
/// BᵀB formed with the meter of every product of certificate numbers; returns B's rows
/// enclosed in f64 intervals, the seeds of its `TB`/`HB` leaves.
fn basis_rows(net: &Net, b: &Mat, n: usize, w: &str) -> Result<Vec<Vec<Iv>>, String> {
    check_shape(b, n, n, &format!("{w} basis"))?;
    let mut btb = zeros(n, n);
    for j in 0..n {
        for k in 0..=j {
            for r in b {
                let e = &mut btb[j][k];
                mul(&net.work, &r[j], &r[k]).and_then(|x| acc(&net.work, e, x)).map_err(|e| format!("{w} basis: B^T B: {e}"))?;
            }
            btb[k][j] = btb[j][k].clone();
        }
    }
    positive_definite(&btb, "(B is singular)").map_err(|e| format!("{w} basis: B^T B {e}"))?;
    Ok(ivm(b))
}

/// Linearized (C4): Σ_k M_jk X_k ⊆ U_ij exactly, for each input j of node i.
fn check_c4_linear(net: &Net, i: usize, w: &str, ubox: &QBox) -> Result<(), String> {
    let Some(m) = &net.c.lin_m else {
        return Err("linearized: missing".into());
    };
    let ys: Vec<&(Q, Q)> = net.xbox.iter().flatten().collect();
    for (j, u) in ubox.iter().enumerate() {
        let (mut lo, mut hi) = (Q::zero(), Q::zero());
        let input = &net.p.nodes[i].inputs[j];
        for (mk, (a, b)) in m[net.uoff[i] + j].1.iter().map(|(k, mk)| (mk, ys[*k])) {
            let (a, b) = if mk.is_positive() { (a, b) } else { (b, a) };
            let wk = &net.work;
            (mul(wk, mk, a).and_then(|x| acc(wk, &mut lo, x)).and_then(|_| mul(wk, mk, b)).and_then(|y| acc(wk, &mut hi, y)))
                .map_err(|e| format!("{w} c4: input {input}: the range of M y: {e}"))?;
        }
        if qcmp(&lo, &u.0).is_lt() || qcmp(&hi, &u.1).is_gt() {
            let (lo, hi) = (show(&lo), show(&hi));
            return Err(format!("{w} c4: input {input}: M y ranges over [{lo}, {hi}], not inside input_box [{}, {}] (C4)", u.0, u.1));
        }
    }
    Ok(())
}

/// Bounded (C4): trees for U.hi − c_j ≥ 0 and c_j − U.lo ≥ 0 over the outputs c_j reads.
fn check_c4_bounded(net: &Net, i: usize, w: &str, ubox: &QBox) -> Result<(), String> {
    let (p, nc) = (net.p, &net.c.nodes[i]);
    fail_if(nc.c4.len() != 2 * ubox.len(), || format!("{w} c4: {} entries, expected 2 per input ({})", nc.c4.len(), 2 * ubox.len()))?;
    for (j, u) in ubox.iter().enumerate() {
        let ts: Vec<usize> = net.feeds[i].iter().copied().filter(|&t| p.terms[t].input == j).collect();
        let outs: Vec<(usize, usize)> =
            ts.iter().flat_map(|&t| p.terms[t].args.iter().map(|a| (a.node, a.output))).collect::<BTreeSet<_>>().into_iter().collect();
        let want: QBox = outs.iter().map(|&(k, o)| net.xbox[k][o].clone()).collect();
        for (s, upper) in [(0, true), (1, false)] {
            let k = 2 * j + s;
            let wk = format!("{w} c4[{k}]");
            let pr = &nc.c4[k];
            check_box(&pr.bx, &want, &wk)?;
            let pos = |a: &Arg| outs.iter().position(|&o| o == (a.node, a.output)).unwrap_or(usize::MAX);
            let terms = ts.iter().map(|&t| TermEval::new(p, t, p.terms[t].args.iter().map(pos).collect())).collect();
            let bound = Iv::from_q(if upper { &u.1 } else { &u.0 });
            let rules = Rules { strict: false, taylor: false, basis: None, outside: Some(&net.outside(&outs)) };
            net.prove(&Query::InputBound { terms, bound, upper }, pr, &wk, rules)?;
        }
    }
    Ok(())
}

/// Linearized: |M_jk − ∂c_j/∂y_k(0)| ≤ 10⁻⁹, with an interval enclosure of the Jacobian.
fn check_jacobian(net: &Net) -> Result<(), String> {
    let (p, Some(m)) = (net.p, &net.c.lin_m) else {
        return Ok(());
    };
    let mut jac = vec![BTreeMap::new(); net.nu];
    for t in &p.terms {
        let n = t.args.len();
        let args: Vec<Ad> = t.args.iter().enumerate().map(|(j, a)| Ad::var(a.at, j, n, 1)).collect();
        let f = eval_ad(&t.f, &Env { params: &p.params, state: &[], input: &[], secondary: &[], arg: &args });
        fail_if(f.v.is_nan(), || format!("linearized.M: the coupling term {} is undefined at its set point", t.name))?;
        for (j, a) in t.args.iter().enumerate() {
            let e = jac[net.uoff[t.node] + t.input].entry(net.yoff[a.node] + a.output).or_insert(Iv::ZERO);
            *e = *e + f.grad(j);
        }
    }
    let tol = Q::new(1.into(), 1_000_000_000.into());
    for (r, ((_, mr), jr)) in m.iter().zip(&jac).enumerate() {
        // An entry that M leaves 0 and no coupling term reads holds at once (most of M).
        for k in mr.keys().chain(jr.keys()).copied().collect::<BTreeSet<usize>>() {
            let (mv, jv) = (&mr.get(&k).cloned().unwrap_or_else(Q::zero), jr.get(&k).copied().unwrap_or(Iv::ZERO));
            let (Some(lo), Some(hi)) = (f64_to_q(jv.lo), f64_to_q(jv.hi)) else {
                return Err(format!("linearized.M[{r}][{k}]: the Jacobian of the coupling at the origin has no finite enclosure"));
            };
            // lo ≥ M − tol and hi ≤ M + tol, with the sums on the short side.
            if qcmp(&(lo + &tol), mv).is_lt() || qcmp(&(hi - &tol), mv).is_gt() {
                return Err(format!("linearized.M[{r}][{k}]: {mv} is not within 1e-9 of dc/dy(0), enclosed in [{}, {}]", jv.lo, jv.hi));
            }
        }
    }
    Ok(())
}

/// Bounded (C6): γ_k² − ‖Dφ_k − J_k‖² ≥ 0 on W_k, plus the entries' shapes and signs.
fn check_sector(net: &Net) -> Result<(), String> {
    let (p, Some(b)) = (net.p, &net.c.bounded) else {
        return Ok(());
    };
    for (k, (tb, t)) in b.iter().zip(&p.terms).enumerate() {
        let w = format!("bounded.terms[{k}]");
        if tb.name != t.name {
            return Err(format!("{w}: name {:?}, expected {:?} (problem order)", tb.name, t.name));
        }
        fail_if(tb.j.len() != t.args.len(), || format!("{w} J: {} entries, the term has {} arguments", tb.j.len(), t.args.len()))?;
        fail_if(tb.gamma.is_negative() || tb.tau.is_negative(), || format!("{w}: gamma and tau must be >= 0"))?;
        let want: QBox = t.args.iter().map(|a| net.xbox[a.node][a.output].clone()).collect();
        let w = format!("{w} ({})", t.name);
        check_box(&tb.proof.bx, &want, &w)?;
        let qy = Query::Sector {
            term: TermEval::new(p, k, (0..t.args.len()).collect()),
            j: tb.j.iter().map(Iv::from_q).collect(),
            gamma2: Iv::from_q(&mul(&net.work, &tb.gamma, &tb.gamma).map_err(|e| format!("{w}: gamma^2: {e}"))?),
        };
        let coords: Vec<(usize, usize)> = t.args.iter().map(|a| (a.node, a.output)).collect();
        net.prove(&qy, &tb.proof, &w, Rules { strict: false, taylor: false, basis: None, outside: Some(&net.outside(&coords)) })?;
    }
    Ok(())
}

/// Φ += Sᵀ R S, S by its sparse rows.
fn add_congruence(w: &Work, phi: &mut Sparse, s: &Sparse, r: &Mat) -> Result<(), String> {
    let mut t: Sparse = vec![BTreeMap::new(); s.len()];
    for (a, ra) in r.iter().enumerate() {
        for (b, rab) in ra.iter().enumerate().filter(|(_, x)| !x.is_zero()) {
            for (col, sv) in s[b].iter().filter(|(_, x)| !x.is_zero()) {
                acc(w, t[a].entry(*col).or_default(), mul(w, rab, sv)?)?;
            }
        }
    }
    for (sa, ta) in s.iter().zip(&t) {
        for (c1, sv) in sa.iter().filter(|(_, x)| !x.is_zero()) {
            for (c2, tv) in ta.iter().filter(|(_, x)| !x.is_zero()) {
                acc(w, phi[*c1].entry(*c2).or_default(), mul(w, sv, tv)?)?;
            }
        }
    }
    Ok(())
}

/// The matrix A whose positive definiteness is the network LMI, built exactly in ℚ as a sparse
/// matrix; every entry and partial sum within [`crate::num::MAX_BITS`].
pub fn lmi_matrix(net: &Net) -> Result<Sparse, String> {
    let (p, c) = (net.p, net.c);
    let (ny, w, empty) = (net.ny, &net.work, || vec![BTreeMap::new(); net.nu]);
    let unit = |y: usize| BTreeMap::from([(y, Q::one())]);
    // Bounded: M = Σ_k e_input(k) J_k C_k.
    let mut bm: Sparse = empty();
    for (tb, t) in c.bounded.iter().flatten().zip(&p.terms) {
        for (jk, a) in tb.j.iter().zip(&t.args) {
            acc(w, bm[net.uoff[t.node] + t.input].entry(net.yoff[a.node] + a.output).or_default(), jk.clone())?;
        }
    }
    let mut phi: Sparse = vec![BTreeMap::new(); ny];
    for (i, nd) in p.nodes.iter().enumerate() {
        // [M_i; E_i], one node at a time; u = M y (exact: the 0/1 selection of the neighbours' outputs).
        let rows = net.uoff[i]..net.uoff[i] + nd.inputs.len();
        let mut s: Sparse = match (c.mode, &c.lin_m) {
            (Mode::Exact, _) => {
                net.nbrs(i, &net.feeds[i]).iter().flat_map(|&k| (0..net.dim(k)).map(move |o| unit(net.yoff[k] + o))).collect()
            }
            (_, Some(m)) => m[rows].iter().map(|r| r.1.clone()).collect(),
            _ => bm[rows].to_vec(),
        };
        s.extend((0..nd.states.len()).map(|o| unit(net.yoff[i] + o)));
        add_congruence(w, &mut phi, &s, &c.nodes[i].supply)?;
    }
    let Some(b) = &c.bounded else {
        // A = −(Φ + εI).
        for (j, row) in phi.iter_mut().enumerate() {
            acc(w, row.entry(j).or_default(), c.epsilon.clone())?;
        }
        return Ok(neg(phi));
    };
    // Bounded: L = [[Φ + εI + Σ τγ² CᵀC, Nᵀ B], [Bᵀ N, Bᵀ R¹¹ B − T]], N = R¹¹M + R¹², A = −L.
    let (mut r11, mut nmat) = (empty(), empty());
    for (i, nd) in p.nodes.iter().enumerate() {
        let (u0, m_i, y0) = (net.uoff[i], nd.inputs.len(), net.yoff[i]);
        for (a, ra) in c.nodes[i].supply.iter().take(m_i).enumerate() {
            r11[u0 + a] = ra[..m_i].iter().enumerate().map(|(bb, v)| (u0 + bb, v.clone())).collect();
            nmat[u0 + a] = ra[m_i..].iter().enumerate().map(|(o, v)| (y0 + o, v.clone())).collect();
        }
    }
    for (na, ra) in nmat.iter_mut().zip(&r11) {
        for (bb, r) in ra.iter().filter(|(_, x)| !x.is_zero()) {
            for (col, mv) in &bm[*bb] {
                acc(w, na.entry(*col).or_default(), mul(w, r, mv)?)?;
            }
        }
    }
    let mut l = phi;
    l.resize(ny + p.terms.len(), BTreeMap::new());
    for (j, row) in l.iter_mut().enumerate().take(ny) {
        acc(w, row.entry(j).or_default(), c.epsilon.clone())?;
    }
    let inp: Vec<usize> = p.terms.iter().map(|t| net.uoff[t.node] + t.input).collect();
    let mut by_input = vec![Vec::new(); net.nu];
    inp.iter().enumerate().for_each(|(k, &u)| by_input[u].push(k));
    for (k, (tb, t)) in b.iter().zip(&p.terms).enumerate() {
        let tg = mul(w, &mul(w, &tb.tau, &tb.gamma)?, &tb.gamma)?;
        for a in &t.args {
            let y = net.yoff[a.node] + a.output;
            acc(w, l[y].entry(y).or_default(), tg.clone())?;
        }
        for (y, v) in &nmat[inp[k]] {
            l[*y].insert(ny + k, v.clone());
            l[ny + k].insert(*y, v.clone());
        }
        for (u, v) in &r11[inp[k]] {
            l[ny + k].extend(by_input[*u].iter().map(|kk| (ny + kk, v.clone())));
        }
        acc(w, l[ny + k].entry(ny + k).or_default(), -&tb.tau)?;
    }
    Ok(neg(l))
}

/// (C5): the LDLᵀ of A[order, order] (exact, or rounded on the grid 2^-frac_bits), each pivot
/// compared with the recorded one as soon as it is computed.
fn check_lmi(net: &Net) -> Result<(), String> {
    let c = net.c;
    let a = lmi_matrix(net).map_err(|e| format!("lmi: the network LMI matrix: {e}"))?;
    let n = a.len();
    let mut seen = vec![false; n];
    let mut order = Vec::with_capacity(n);
    fail_if(c.order.len() != n, || format!("lmi order: {} entries, the LMI matrix has dimension {n}", c.order.len()))?;
    for (k, &o) in c.order.iter().enumerate() {
        match usize::try_from(o).ok().filter(|&o| o < n) {
            Some(o) if !seen[o] => {
                seen[o] = true;
                order.push(o);
            }
            _ => return Err(format!("lmi order[{k}]: {o} makes the order not a permutation of 0..{n}")),
        }
    }
    fail_if(c.pivots.len() != n, || format!("lmi pivots: {} entries, expected {n}", c.pivots.len()))?;
    let reduced = |d: &Q| show(&Q::new(d.numer().clone(), d.denom().clone()));
    let elim = |a: &Sparse, o: &[usize], f: &mut dyn FnMut(usize, &Q) -> Result<(), String>| match c.frac_bits {
        Some(b) => rounded_ldlt(a, o, b, f),
        None => ldlt(a, o, f),
    };
    elim(&a, &order, &mut |k, d| {
        if !d.is_positive() {
            let why = c
                .frac_bits
                .map_or("does not hold in this order".into(), |b| format!("is not proved by the rounded elimination on the grid 2^-{b}"));
            return Err(format!("lmi: pivot {k} is {}, not > 0: the network LMI {why}", reduced(d)));
        }
        match qeq(d, &c.pivots[k]) {
            true => Ok(()),
            false => Err(format!("lmi pivots[{k}]: recorded {}, recomputed {}", c.pivots[k], reduced(d))),
        }
    })
    .map_err(|e| if e.starts_with("lmi") { e } else { format!("lmi: the network LMI matrix {e}") })
}

/// The claim, in words, of a certificate that checked.
pub fn claim(p: &Problem, c: &Cert, sha: &str) -> String {
    let xbox: Vec<QBox> = p.nodes.iter().map(|n| n.domain.iter().map(|(l, h)| (l * &c.scale, h * &c.scale)).collect()).collect();
    let mut s = format!("problem: {} (sha256 {sha})\n", p.name);
    let neural = c.central.as_ref().is_some_and(|z| matches!(z.storage, Storage::Neural { .. }));
    if let Some(z) = &c.central {
        let (vf, ms) = (z.storage.formula(), if neural { "W1, W2, P" } else { "P" });
        s += &format!("kind: central -- ONE Lyapunov function V(x) = {vf} of the whole network ({ms} from the certificate), not per-node storage functions\n");
    }
    s += match c.mode {
        Mode::Exact => "mode: exact -- about the true nonlinear network, every coupling term exactly as in the problem file\n",
        Mode::Bounded => "mode: bounded -- about the true nonlinear network (coupling c(y) = M y + e(y), e bounded by certified sector bounds)\n",
        Mode::Linearized => "mode: linearized -- ONLY about the network with linearised coupling u = M y (M from the certificate, printed below), NOT the true nonlinear network\n",
    };
    let xs = p.nodes.iter().map(|n| format!("X_{}", n.name)).collect::<Vec<_>>().join(" x ");
    let vs = p.nodes.iter().map(|n| format!("V_{0}(x_{0})", n.name)).collect::<Vec<_>>().join(" + ");
    let zero = |m: &[Vec<Q>]| m.iter().flatten().all(Q::is_zero);
    let states = p.nodes.iter().flat_map(|n| &n.states).map(String::as_str).collect::<Vec<_>>().join(", ");
    if let Some(z) = &c.central {
        let (set, lies, mats) = match neural {
            false => ("the ellipsoid\n  Omega_c = { x : x^T P x <= c }", "lies inside D and", "P is the matrix"),
            true => ("the set\n  Omega_c = { x in D : V(x) <= c }", "is invariant and lies", "W1, W2, P are the matrices"),
        };
        s += &format!("claim: the origin of that network is asymptotically stable, and {set}, x = ({states}),\n  {lies} in its region of attraction, where {mats} in the certificate,\n");
        s += &format!("  c = {}, decrease margin epsilon = {} (dV/dt <= -epsilon |x|^2 on Omega_c), and\n", c.level, c.epsilon);
        let vs: Vec<String> = p.nodes.iter().flat_map(|n| n.secondary.iter().map(move |v| format!("{}.{v}", n.name))).collect();
        s += &match (vs.is_empty(), zero(&z.gain)) {
            (true, _) => "  the network has no secondary inputs (K has no rows),\n".to_string(),
            (_, true) => "  with every secondary input v = K x = 0 (K in the certificate is all zero: no controller),\n".to_string(),
            _ => {
                format!(
                    "  with the secondary inputs closed by the certificate's gain v = K x, exactly, row by row (columns x = ({states})):\n"
                ) + &vs.iter().zip(&z.gain).map(|(v, r)| format!("    {v} = {}\n", fmt_row(r))).collect::<String>()
            }
        };
    } else {
        s += &format!("claim: the origin of that network is asymptotically stable, and the set\n  Omega_c = {{ x in {xs} : {vs} <= c }}\n  lies in its region of attraction, where V_i are the storage functions in the certificate,\n");
        s += &format!("  c = {}, network margin epsilon = {}, scale s = {} of the problem's domains, and\n", c.level, c.epsilon, c.scale);
        if c.nodes.iter().all(|n| zero(&n.gain)) {
            s += "  with every secondary input v_i = K_i y_i = 0 (all gains in the certificate are zero),\n";
        } else {
            s += "  with the secondary inputs closed by the certificate's gains v_i = K_i y_i, exactly (the network certified includes that controller):\n";
            for (nd, nc) in p.nodes.iter().zip(&c.nodes) {
                let (v, y) = (nd.secondary.join(", "), nd.outputs.join(", "));
                let rows = nc.gain.iter().map(|r| fmt_row(r)).collect::<Vec<_>>().join(", ");
                s += &match (nd.secondary.is_empty(), zero(&nc.gain)) {
                    (true, _) => format!("    K_{}: none (no secondary inputs)\n", nd.name),
                    (_, true) => format!("    K_{} = 0 ({v} = 0)\n", nd.name),
                    _ => format!("    K_{} = [{rows}] (rows {v}; columns {y})\n", nd.name),
                };
            }
        }
    }
    if let Some(m) = &c.lin_m {
        // Row by row, the non-zero entries only (a 1000-node feeder's M has 4 to 10 per row).
        let ys: Vec<String> = p.nodes.iter().flat_map(|n| n.outputs.iter().map(move |y| format!("{}.{y}", n.name))).collect();
        let us: Vec<String> = p.nodes.iter().flat_map(|n| n.inputs.iter().map(move |u| format!("{}.{u}", n.name))).collect();
        s += "  with the certificate's coupling u = M y, exactly, row by row (the non-zero entries of M; outputs named node.output):\n";
        for (u, r) in us.iter().zip(m) {
            let t: Vec<String> = r.1.iter().map(|(k, v)| format!("{v} * {}", ys[*k])).collect();
            s += &format!("    {u} = {}\n", if t.is_empty() { "0".to_string() } else { t.join(" + ") });
        }
        let zr: Vec<&str> = us.iter().zip(m).filter(|(_, r)| r.1.is_empty()).map(|(u, _)| u.as_str()).collect();
        if zr.len() == m.len() {
            s += "  M is 0: the certified model has no coupling at all\n";
        } else if !zr.is_empty() {
            s += &format!("  rows of M for inputs {} are 0: those inputs are uncoupled in the certified model\n", zr.join(", "));
        }
    }
    if c.central.is_some() {
        return s + &format!("  D = {} for ({states}), the problem's domains\n", fmt_box(&xbox.concat()));
    }
    for (nd, b) in p.nodes.iter().zip(&xbox) {
        s += &format!("  X_{} = {} for ({})\n", nd.name, fmt_box(b), nd.states.join(", "));
    }
    s
}

#[cfg(test)]
mod central_tests {
    //! Central certificates (`"kind": "central"`) by hand: tiny problems where G, (Z3) and
    //! the claim are known in closed form, each check with a true and a false case.
    use crate::{check_bytes, sha256_hex, Outcome};
    use serde_json::{json, Value};

    /// ẋ = −x + u, u = −x/2 (a self-reading term): F = −3x/2, with V = x², ε = 1/2 the
    /// query is G = 5x²/2 (a `T` leaf proves it, a natural one does not: G([−1, 1]) ∋ −7/2).
    const ONE: &str = r#"format = "netlyap-problem/1"
name = "one"

[parameters]
k = "1/2"

[[node]]
name = "n1"
states = ["x"]
inputs = ["u"]
outputs = ["y"]
[node.dynamics]
x = "-x + u"
[node.output]
y = "x"
[node.domain]
x = ["-1", "1"]

[[coupling]]
name = "shunt"
feeds = "n1.u"
F = "-k*a"
args = [ { name = "a", output = "n1.y", at = "0" } ]
"#;

    /// a: ẋa = −xa + ua + va, ua = sin(xb)/2; b: ẋb = −xb. With V = |x|², K = [−1/2, 0],
    /// ε = 1/4: G = 11/4 xa² − xa sin(xb) + 7/4 xb² (exact), − xa xb in place of the sine
    /// (linearized, M = [0, 1/2]); both Hessians are ≻ 0 on [−1, 1]², so `T` proves.
    const TWO: &str = r#"format = "netlyap-problem/1"
name = "two"

[[node]]
name = "a"
states = ["xa"]
inputs = ["ua"]
secondary = ["va"]
outputs = ["ya"]
[node.dynamics]
xa = "-xa + ua + va"
[node.output]
ya = "xa"
[node.domain]
xa = [-1, 1]

[[node]]
name = "b"
states = ["xb"]
outputs = ["yb"]
[node.dynamics]
xb = "-xb"
[node.output]
yb = "xb"
[node.domain]
xb = [-1, 1]

[[coupling]]
name = "t"
feeds = "a.ua"
F = "sin(w)/2"
args = [ { name = "w", output = "b.yb", at = "0" } ]
"#;

    fn cert(problem: &str, name: &str, p: Value, gain: Value, bx: Value, tree: Value) -> Value {
        json!({"format_version": 2, "kind": "central", "problem": {"name": name, "sha256": sha256_hex(problem.as_bytes())},
            "mode": "exact", "level": "1/2", "epsilon": "1/2", "storage": {"type": "quadratic", "P": p}, "alpha": "1/2",
            "gain": gain, "decrease": {"box": bx, "tree": tree}, "meta": {"producer": "hand"}})
    }
    fn one() -> Value {
        cert(ONE, "one", json!([["1"]]), json!([]), json!([["-1", "1"]]), json!(["T"]))
    }
    fn two(mode: &str) -> Value {
        let mut c =
            cert(TWO, "two", json!([["1", "0"], ["0", "1"]]), json!([["-1/2", "0"]]), json!([["-1", "1"], ["-1", "1"]]), json!(["T"]));
        c["epsilon"] = json!("1/4");
        if mode == "linearized" {
            c["mode"] = json!(mode);
            c["linearized"] = json!({"M": [["0", "1/2"]]});
        }
        c
    }
    fn run(problem: &str, c: &Value) -> Outcome {
        check_bytes("problem.toml", problem.as_bytes(), "cert.json", c.to_string().as_bytes())
    }
    fn valid(problem: &str, c: &Value) -> String {
        match run(problem, c) {
            Outcome::Valid { claim } => claim,
            o => panic!("expected VALID, got {o:?}"),
        }
    }
    fn invalid(problem: &str, c: &Value) -> String {
        match run(problem, c) {
            Outcome::Invalid(m) => m,
            o => panic!("expected INVALID, got {o:?}"),
        }
    }
    fn malformed(problem: &str, c: &Value) -> String {
        match run(problem, c) {
            Outcome::Malformed(m) => m,
            o => panic!("expected malformed, got {o:?}"),
        }
    }
    fn with(mut c: Value, ptr: &str, v: Value) -> Value {
        *c.pointer_mut(ptr).unwrap() = v;
        c
    }

    #[test]
    fn valid_one_node_and_its_claim() {
        let claim = valid(ONE, &one());
        let sha = sha256_hex(ONE.as_bytes());
        assert_eq!(
            claim,
            format!(
                "problem: one (sha256 {sha})\n\
                 kind: central -- ONE Lyapunov function V(x) = x^T P x of the whole network (P from the certificate), not per-node storage functions\n\
                 mode: exact -- about the true nonlinear network, every coupling term exactly as in the problem file\n\
                 claim: the origin of that network is asymptotically stable, and the ellipsoid\n  Omega_c = {{ x : x^T P x <= c }}, x = (x),\n  \
                 lies inside D and in its region of attraction, where P is the matrix in the certificate,\n  \
                 c = 1/2, decrease margin epsilon = 1/2 (dV/dt <= -epsilon |x|^2 on Omega_c), and\n  \
                 the network has no secondary inputs (K has no rows),\n  D = [-1, 1] for (x), the problem's domains\n"
            )
        );
        // `O` leaves where V = x² > c = 1/2, i.e. |x| > 1/√2.
        valid(ONE, &with(one(), "/decrease/tree", json!(["S 0 -3/4", "O", "S 0 3/4", "T", "O"])));
    }

    #[test]
    fn a_leaf_that_does_not_prove() {
        assert_eq!(invalid(ONE, &with(one(), "/decrease/tree", json!(["N"]))), "decrease leaf 0: natural lower bound -3.500e0 < 0");
        let m = invalid(ONE, &with(one(), "/decrease/tree", json!(["S 0 0", "T", "C"])));
        assert!(m.starts_with("decrease leaf 2: centered lower bound "), "{m}");
        assert_eq!(
            invalid(ONE, &with(one(), "/decrease/tree", json!(["S 0 1/2", "T"]))),
            "decrease tree: incomplete, 1 subtree(s) missing after the last entry (a gap in the cover)"
        );
        // The coupling term is part of F: with ua = 4 xb instead of sin(xb)/2, G is indefinite.
        let strong = TWO.replace("sin(w)/2", "4*w");
        let c = with(two("exact"), "/problem/sha256", json!(sha256_hex(strong.as_bytes())));
        assert!(invalid(&strong, &c).starts_with("decrease leaf 0: taylor2: Hc - delta*I is not positive definite"));
    }

    #[test]
    fn an_outside_leaf_where_v_is_at_most_c() {
        assert_eq!(
            invalid(ONE, &with(one(), "/decrease/tree", json!(["S 0 1/2", "T", "O"]))),
            "decrease leaf 2: outside: V(x) = x^T P x has lower bound 2.500e-1, not > c = 5.000e-1"
        );
    }

    #[test]
    fn containment_fails_for_a_level_too_large() {
        // [[1, 1], [1, b²/c]] ≻ 0 iff b² > c: at c = 1 the lower face of [−1, 1] fails first.
        assert_eq!(
            invalid(ONE, &with(one(), "/level", json!("1"))),
            "containment state x lower face: [[P, e_j], [e_j^T, b^2/c]] is not positive definite (Z3: V <= c somewhere on the face): LDLT pivot 1 = 0 <= 0"
        );
        // On [−2, 1], c = 1: the lower face holds (4 > 1), the upper one does not.
        let wide = ONE.replace("x = [\"-1\", \"1\"]", "x = [\"-2\", \"1\"]");
        let c = with(with(one(), "/problem/sha256", json!(sha256_hex(wide.as_bytes()))), "/decrease/box", json!([["-2", "1"]]));
        valid(&wide, &c);
        let m = invalid(&wide, &with(c, "/level", json!("1")));
        assert!(m.starts_with("containment state x upper face: "), "{m}");
        // Two states, P = I: (P⁻¹)_jj = 1, so c = 1 fails at xa's lower face (pivot 2).
        let m = invalid(TWO, &with(two("exact"), "/level", json!("1")));
        assert!(m.starts_with("containment state xa lower face: ") && m.ends_with("LDLT pivot 2 = 0 <= 0"), "{m}");
    }

    #[test]
    fn storage_must_be_positive_definite() {
        assert_eq!(
            invalid(ONE, &with(one(), "/storage/P", json!([["-1"]]))),
            "storage: alpha: P - alpha*I is not positive definite (Z1): LDLT pivot 0 = -3/2 <= 0"
        );
        assert_eq!(invalid(ONE, &with(one(), "/alpha", json!("0"))), "storage: alpha: 0 must be > 0");
        assert_eq!(
            invalid(ONE, &with(one(), "/alpha", json!("1"))),
            "storage: alpha: P - alpha*I is not positive definite (Z1): LDLT pivot 0 = 0 <= 0"
        );
        assert_eq!(
            invalid(TWO, &with(two("exact"), "/storage/P", json!([["1", "0"], ["1/2", "1"]]))),
            "storage: P: not symmetric: entry [1][0] = 1/2 but [0][1] = 0"
        );
        assert_eq!(invalid(TWO, &with(two("exact"), "/storage/P", json!([["1"]]))), "storage: P: expected 2 rows, got 1");
    }

    #[test]
    fn the_box_must_be_d_exactly() {
        assert_eq!(
            invalid(ONE, &with(one(), "/decrease/box", json!([["-1", "2"]]))),
            "decrease box: variable 0 is [-1, 2], expected [-1, 1] (the query box must be covered exactly)"
        );
        assert_eq!(
            invalid(TWO, &with(two("exact"), "/decrease/box", json!([["-1", "1"]]))),
            "decrease box: 1 variables, expected 2 (the query box)"
        );
        // n ≤ 64: 65 one-state nodes ẋ = −x.
        let mut big = "format = \"netlyap-problem/1\"\nname = \"big\"\n".to_string();
        for k in 0..65 {
            big += &format!("[[node]]\nname = \"n{k}\"\nstates = [\"x{k}\"]\noutputs = [\"y{k}\"]\n[node.dynamics]\nx{k} = \"-x{k}\"\n[node.output]\ny{k} = \"x{k}\"\n[node.domain]\nx{k} = [-1, 1]\n");
        }
        let eye: Vec<Vec<String>> = (0..65).map(|j| (0..65).map(|k| if j == k { "1".into() } else { "0".into() }).collect()).collect();
        let c = cert(&big, "big", json!(eye), json!([]), json!(vec![["-1", "1"]; 65]), json!(["T"]));
        assert_eq!(invalid(&big, &c), "decrease box: the query has 65 variables, beyond the limit of 64");
    }

    #[test]
    fn two_nodes_exact_and_linearized() {
        let claim = valid(TWO, &two("exact"));
        assert!(claim.contains("mode: exact -- about the true nonlinear network"), "{claim}");
        assert!(claim.contains("gain v = K x, exactly, row by row (columns x = (xa, xb)):\n    a.va = [-1/2, 0]\n"), "{claim}");
        assert!(claim.ends_with("  D = [-1, 1] x [-1, 1] for (xa, xb), the problem's domains\n"), "{claim}");
        let claim = valid(TWO, &with(two("exact"), "/gain", json!([["0", "0"]])));
        assert!(claim.contains("with every secondary input v = K x = 0 (K in the certificate is all zero: no controller)"), "{claim}");
        let claim = valid(TWO, &two("linearized"));
        assert!(claim.contains("mode: linearized -- ONLY about the network with linearised coupling u = M y"), "{claim}");
        assert!(claim.contains("outputs named node.output):\n    a.ua = 1/2 * b.yb\n"), "{claim}");
        let m = invalid(TWO, &with(two("linearized"), "/linearized/M/0/1", json!("1/3")));
        assert!(m.starts_with("linearized.M[0][1]: 1/3 is not within 1e-9 of dc/dy(0)"), "{m}");
        assert_eq!(
            invalid(TWO, &with(two("linearized"), "/linearized/M", json!([["0"]]))),
            "linearized.M: expected 2 columns, row 0 has 1"
        );
        let mut c = two("linearized");
        c.as_object_mut().unwrap().remove("linearized");
        assert_eq!(invalid(TWO, &c), "mode: `linearized` must be present iff mode is linearized, `bounded` iff bounded");
        assert_eq!(invalid(TWO, &with(two("exact"), "/gain", json!([["0"]]))), "gain: expected 2 columns, row 0 has 1");
        assert_eq!(invalid(TWO, &with(two("exact"), "/gain", json!([]))), "gain: expected 1 rows, got 0");
    }

    #[test]
    fn a_basis_for_tb_and_hb() {
        let c = with(two("exact"), "/decrease/tree", json!(["S 1 1/2", "TB", "HB"]));
        let mut b = c.clone();
        b["decrease"]["basis"] = json!([["1/2", "0"], ["1/4", "1"]]);
        valid(TWO, &b);
        assert_eq!(invalid(TWO, &c), "decrease leaf 1: taylor2 in a basis (TB) needs the piece's basis, and the piece has none");
        b["decrease"]["basis"] = json!([["1", "1"], ["1", "1"]]);
        assert_eq!(invalid(TWO, &b), "decrease basis: B^T B is not positive definite (B is singular): LDLT pivot 1 = 0 <= 0");
    }

    #[test]
    fn wire_rules() {
        for (k, v) in [("nodes", json!([])), ("scale", json!("1")), ("lmi", json!({})), ("bounded", json!({}))] {
            let mut c = one();
            c[k] = v;
            let m = malformed(ONE, &c);
            assert!(m.starts_with("cert.json:1:") && m.contains(&format!("unknown field `{k}`")), "{m}");
        }
        let cases = [
            ("/mode", json!("bounded"), "cert.json: mode: \"bounded\" is not a mode of central certificates (expected exact or linearized)"),
            ("/format_version", json!(1), "cert.json: format_version: expected 2 or 3 (a central certificate), got 1"),
            ("/kind", json!("global"), "cert.json: kind: unknown kind \"global\" (expected compositional or central)"),
            ("/storage", json!({"type": "neural", "W1": [["1"]], "W2": [["1"]], "P": [["1"]]}), "cert.json: containment: required with a neural storage ((Z3') trees, one per face of D)"),
            ("/storage/type", json!("cubic"), "cert.json: storage.type: unknown type \"cubic\""),
            ("/level", json!("x"), "cert.json: level: not an exact number: \"x\" (expected an integer, a decimal or p/q): malformed digits"),
            ("/decrease/tree", json!(["TB", "O", "X"]), "cert.json: decrease.tree[2]: bad tree entry \"X\" (expected \"S j p\", \"N\", \"C\", \"T\", \"H\", \"TB\", \"HB\" or \"O\")"),
            ("/meta", Value::Null, "cert.json: meta: null is not a value (leave an absent field out)"),
        ];
        for (ptr, v, want) in cases {
            assert_eq!(malformed(ONE, &with(one(), ptr, v)), want, "{ptr}");
        }
        let mut c = one();
        c.as_object_mut().unwrap().remove("decrease");
        assert!(malformed(ONE, &c).contains("missing field `decrease`"));
        assert_eq!(malformed(ONE, &with(one(), "/kind", json!(2))), "cert.json: kind: unknown kind 2 (expected compositional or central)");
    }

    /// ONE with V = tanh(x)² + x²/2 (α = 1/4): G = x² + 3x tanh(x)(1 − tanh²x) ≥ 0 (`N` away
    /// from 0, `T` on [−1/4, 1/4]); V(±1) ≈ 1.08 > c = 9/10 on both faces, though xᵀPx = 1/2
    /// there, so the exact (Z3) would fail: the face trees are what proves containment.
    fn neural() -> Value {
        let mut c = with(one(), "/storage", json!({"type": "neural", "W1": [["1"]], "W2": [["1"]], "P": [["1/2"]]}));
        c["alpha"] = json!("1/4");
        c["level"] = json!("9/10");
        c["decrease"]["tree"] = json!(["S 0 -1/2", "N", "S 0 -1/4", "N", "S 0 1/4", "T", "S 0 1/2", "N", "N"]);
        c["containment"] = json!([{"box": [["-1", "-1"]], "tree": ["N"]}, {"box": [["1", "1"]], "tree": ["N"]}]);
        c
    }

    #[test]
    fn valid_neural_storage_and_its_claim() {
        let claim = valid(ONE, &neural());
        let sha = sha256_hex(ONE.as_bytes());
        assert_eq!(
            claim,
            format!(
                "problem: one (sha256 {sha})\n\
                 kind: central -- ONE Lyapunov function V(x) = |W2 tanh(W1 x)|^2 + x^T P x of the whole network (W1, W2, P from the certificate), not per-node storage functions\n\
                 mode: exact -- about the true nonlinear network, every coupling term exactly as in the problem file\n\
                 claim: the origin of that network is asymptotically stable, and the set\n  Omega_c = {{ x in D : V(x) <= c }}, x = (x),\n  \
                 is invariant and lies in its region of attraction, where W1, W2, P are the matrices in the certificate,\n  \
                 c = 9/10, decrease margin epsilon = 1/2 (dV/dt <= -epsilon |x|^2 on Omega_c), and\n  \
                 the network has no secondary inputs (K has no rows),\n  D = [-1, 1] for (x), the problem's domains\n"
            )
        );
        // `O` leaves use the whole V: on [19/20, 1], V >= tanh(19/20)^2 + 361/800 > 9/10.
        let tree = json!(["S 0 -1/2", "N", "S 0 -1/4", "N", "S 0 1/4", "T", "S 0 1/2", "N", "S 0 19/20", "N", "O"]);
        valid(ONE, &with(neural(), "/decrease/tree", tree));
        // Any (C3) leaf method: `C` on the upper face.
        valid(ONE, &with(neural(), "/containment/1/tree", json!(["C"])));
        // The same certificate with the quadratic part alone fails (exact (Z3)): x^T P x = 1/2 <= c on the faces.
        let mut q = with(neural(), "/storage", json!({"type": "quadratic", "P": [["1/2"]]}));
        q.as_object_mut().unwrap().remove("containment");
        assert!(invalid(ONE, &q).starts_with("containment state x lower face: [[P, e_j], [e_j^T, b^2/c]] is not positive definite"));
    }

    #[test]
    fn neural_containment_and_decrease_failures() {
        // V(±1) ≈ 1.080 < c = 6/5: the lower face fails first.
        assert_eq!(
            invalid(ONE, &with(neural(), "/level", json!("6/5"))),
            "containment state x lower face: leaf 0: natural lower bound -1.200e-1 is not > 0"
        );
        // On [−2, 1], V(−2) ≈ 2.93 but V(1) ≈ 1.08: only the upper face fails at c = 6/5.
        let wide = ONE.replace("x = [\"-1\", \"1\"]", "x = [\"-2\", \"1\"]");
        let mut c = with(with(neural(), "/problem/sha256", json!(sha256_hex(wide.as_bytes()))), "/level", json!("6/5"));
        c["containment"][0]["box"] = json!([["-2", "-2"]]);
        assert_eq!(invalid(&wide, &c), "containment state x upper face: leaf 0: natural lower bound -1.200e-1 is not > 0");
        // The trees' own rules: no `O`, no `T`, complete trees, splits strictly inside.
        let face = |t: Value| invalid(ONE, &with(neural(), "/containment/1/tree", t));
        assert_eq!(face(json!(["O"])), "containment state x upper face: leaf 0: outside (O) is not allowed in c3 trees");
        assert_eq!(face(json!(["T"])), "containment state x upper face: leaf 0: taylor2 (T) is allowed only in c2 trees");
        assert_eq!(face(json!(["N", "N"])), "containment state x upper face: tree[1]: entry after the end of the complete tree");
        assert_eq!(
            face(json!(["S 0 1"])),
            "containment state x upper face: tree[0]: split point 1 is not strictly inside [1, 1] of variable 0"
        );
        // Count and boxes.
        let two = |v: Value| invalid(ONE, &with(neural(), "/containment", v));
        assert_eq!(two(json!([{"box": [["-1", "-1"]], "tree": ["N"]}])), "containment: 1 entries, expected 2*1 (one per face)");
        assert_eq!(two(json!([])), "containment: 0 entries, expected 2*1 (one per face)");
        assert_eq!(
            invalid(ONE, &with(neural(), "/containment/0/box", json!([["-1", "1"]]))),
            "containment[0] box: variable 0 is [-1, 1], expected [-1, -1] (the query box must be covered exactly)"
        );
        // Upper before lower is the wrong order.
        let swapped = json!([{"box": [["1", "1"]], "tree": ["N"]}, {"box": [["-1", "-1"]], "tree": ["N"]}]);
        assert_eq!(two(swapped), "containment[0] box: variable 0 is [1, 1], expected [-1, -1] (the query box must be covered exactly)");
        assert_eq!(
            invalid(ONE, &with(neural(), "/containment/1/box", json!([["1", "1"], ["0", "0"]]))),
            "containment[1] box: 2 variables, expected 1 (the query box)"
        );
        // (Z2) with the neural V: a margin too large, and an `O` leaf where V <= c.
        assert_eq!(invalid(ONE, &with(neural(), "/epsilon", json!("5"))), "decrease leaf 1: natural lower bound -4.334e0 < 0");
        let tree = json!(["S 0 -1/2", "N", "S 0 -1/4", "N", "S 0 1/4", "T", "S 0 1/2", "N", "O"]);
        let m = invalid(ONE, &with(neural(), "/decrease/tree", tree));
        assert!(m.starts_with("decrease leaf 8: outside: V(x) = |W2 tanh(W1 x)|^2 + x^T P x has lower bound 3.38"), "{m}");
        assert!(m.ends_with(", not > c = 9.000e-1"), "{m}");
    }

    #[test]
    fn neural_two_states_faces() {
        // TWO with V = tanh(xa)² + |x|²/2 (W1 = I, W2 = [1, 0]): V ≥ 1.08 on the xa faces, but
        // V(0, ±1) = 1/2 on the xb faces.
        let mut c = two("exact");
        c["storage"] = json!({"type": "neural", "W1": [["1", "0"], ["0", "1"]], "W2": [["1", "0"]], "P": [["1/2", "0"], ["0", "1/2"]]});
        c["alpha"] = json!("1/4");
        c["level"] = json!("2/5");
        c["decrease"]["tree"] = json!(["N"]);
        let faces = [[["-1", "-1"], ["-1", "1"]], [["1", "1"], ["-1", "1"]], [["-1", "1"], ["-1", "-1"]], [["-1", "1"], ["1", "1"]]];
        c["containment"] = json!(faces.map(|b| json!({"box": b, "tree": ["N"]})));
        // All four faces hold at c = 2/5, so the check reaches (Z2), whose natural leaf fails.
        assert!(invalid(TWO, &c).starts_with("decrease leaf 0: natural lower bound "));
        assert_eq!(
            invalid(TWO, &with(c.clone(), "/containment/3/box", json!(faces[2]))),
            "containment[3] box: variable 1 is [-1, -1], expected [1, 1] (the query box must be covered exactly)"
        );
        // At c = 3/5 the xa faces still hold and the xb faces do not (V(0, -1) = 1/2), whatever the tree.
        let c = with(c, "/level", json!("3/5"));
        assert_eq!(invalid(TWO, &c), "containment state xb lower face: leaf 0: natural lower bound -1.000e-1 is not > 0");
        let m = invalid(TWO, &with(c.clone(), "/containment/2/tree", json!(["S 0 1/2", "C", "N"])));
        assert!(m.starts_with("containment state xb lower face: leaf 1: centered lower bound -"), "{m}");
        let mut short = c;
        short["containment"].as_array_mut().unwrap().pop();
        assert_eq!(invalid(TWO, &short), "containment: 3 entries, expected 2*2 (one per face)");
    }

    #[test]
    fn neural_storage_shapes_and_z1() {
        let st = |k: &str, v: Value| invalid(ONE, &with(neural(), &format!("/storage/{k}"), v));
        assert_eq!(st("W1", json!([["1", "0"]])), "storage.W1: expected 1 columns, row 0 has 2");
        assert_eq!(st("W2", json!([["1", "1"]])), "storage.W2: expected 1 columns, row 0 has 2");
        assert_eq!(st("W1", json!([])), "storage: W1 and W2 need at least one row");
        assert_eq!(st("W2", json!([])), "storage: W1 and W2 need at least one row");
        assert_eq!(st("W1", json!(vec![["1"]; 257])), "storage: W1 and W2 have 257 and 1 rows, beyond the limit of 256");
        assert_eq!(st("P", json!([["1/2", "0"]])), "storage: P: expected 1 columns, row 0 has 2");
        // (Z1) is on P alone: P − αI ≻ 0 with α = 1/2 fails although V ≥ x²/2.
        assert_eq!(
            invalid(ONE, &with(neural(), "/alpha", json!("1/2"))),
            "storage: alpha: P - alpha*I is not positive definite (Z1): LDLT pivot 0 = 0 <= 0"
        );
        // Hidden width 2, output width 1 (W2 · tanh(W1 x) = tanh(x) − tanh(x) = 0: V = x²/2, still fine for (Z2),
        // but V(±1) = 1/2 <= c).
        let mut c = with(neural(), "/storage/W1", json!([["1"], ["1"]]));
        c["storage"]["W2"] = json!([["1", "-1"]]);
        assert_eq!(invalid(ONE, &c), "containment state x lower face: leaf 0: natural lower bound -4.000e-1 is not > 0");
    }

    #[test]
    fn neural_wire_rules() {
        let mut c = neural();
        c.as_object_mut().unwrap().remove("containment");
        assert_eq!(malformed(ONE, &c), "cert.json: containment: required with a neural storage ((Z3') trees, one per face of D)");
        let mut c = one();
        c["containment"] = json!([{"box": [["-1", "-1"]], "tree": ["N"]}, {"box": [["1", "1"]], "tree": ["N"]}]);
        assert_eq!(malformed(ONE, &c), "cert.json: containment: must be absent with a quadratic storage ((Z3) is exact)");
        let cases = [
            ("/storage", json!({"type": "neural", "W1": [["1"]], "P": [["1/2"]]}), "cert.json: storage: a quadratic storage has only P; a neural one has W1, W2 and P"),
            ("/storage", json!({"type": "quadratic", "W1": [["1"]], "W2": [["1"]], "P": [["1/2"]]}), "cert.json: storage: a quadratic storage has only P; a neural one has W1, W2 and P"),
            ("/storage/W2/0/0", json!("1/0"), "cert.json: storage.W2[0][0]: zero denominator in \"1/0\""),
            ("/containment/1/tree", json!(["N", "X"]), "cert.json: containment[1].tree[1]: bad tree entry \"X\" (expected \"S j p\", \"N\", \"C\", \"T\", \"H\", \"TB\", \"HB\" or \"O\")"),
            ("/containment/0/box/0/1", json!("y"), "cert.json: containment[0].box[0][1]: not an exact number: \"y\" (expected an integer, a decimal or p/q): malformed digits"),
            ("/containment", Value::Null, "cert.json: containment: null is not a value (leave an absent field out)"),
        ];
        for (ptr, v, want) in cases {
            assert_eq!(malformed(ONE, &with(neural(), ptr, v)), want, "{ptr}");
        }
        for (ptr, v, what) in [
            ("/containment/0", json!({"box": [["-1", "-1"]]}), "missing field `tree`"),
            ("/containment/0/basis", json!([]), "unknown field `basis`"),
        ] {
            let m = match ptr.strip_suffix("/basis") {
                Some(p) => {
                    let mut c = neural();
                    c.pointer_mut(p).unwrap()["basis"] = v;
                    malformed(ONE, &c)
                }
                None => malformed(ONE, &with(neural(), ptr, v)),
            };
            assert!(m.starts_with("cert.json:1:") && m.contains(what), "{m}");
        }
    }

    #[test]
    fn compositional_documents_are_unchanged() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../certificates/mg3/");
        let (Ok(p), Ok(c)) = (std::fs::read(format!("{dir}problem.toml")), std::fs::read(format!("{dir}quadratic.cert.json"))) else {
            panic!("committed mg3 files")
        };
        let Outcome::Valid { claim } = check_bytes("p", &p, "c", &c) else { panic!("mg3 quadratic is valid") };
        let mut v: Value = serde_json::from_slice(&c).unwrap();
        v["kind"] = json!("compositional");
        assert_eq!(check_bytes("p", &p, "c", v.to_string().as_bytes()), Outcome::Valid { claim });
        v["kind"] = json!("central");
        let m = match check_bytes("p", &p, "c", v.to_string().as_bytes()) {
            Outcome::Malformed(m) => m,
            o => panic!("{o:?}"),
        };
        assert!(m.starts_with("c:1:") && m.contains("unknown field `"), "{m}");
    }
}

#[cfg(test)]
mod lmi_tests {
    //! The sparse network-LMI assembly against dense oracles written from the spec's formulas
    //! (certificates/README.md, "Network LMI").
    use super::*;
    use crate::linalg::sparse;
    use crate::problem::parse_problem;
    use crate::wire::{Obj, WCert, WDoc};
    use proptest::prelude::*;

    fn mm(a: &Mat, b: &Mat) -> Mat {
        let (n, k) = (b.len(), b.first().map_or(0, Vec::len));
        a.iter().map(|r| (0..k).map(|j| (0..n).map(|l| &r[l] * &b[l][j]).fold(Q::zero(), |s, x| s + x)).collect()).collect()
    }
    fn tr(a: &Mat, rows: usize) -> Mat {
        (0..a.first().map_or(rows, Vec::len)).map(|j| a.iter().map(|r| r[j].clone()).collect()).collect()
    }
    fn dense(s: &Sparse, n: usize) -> Mat {
        s.iter().map(|r| (0..n).map(|j| r.get(&j).cloned().unwrap_or_default()).collect()).collect()
    }

    /// A straight from the spec: Φ = Σ_i [M_i; E_i]ᵀ R_i [M_i; E_i]; A = −Φ − εI, or in bounded
    /// mode A = −L with L = [[Φ + εI + Σ_k τ_k γ_k² C_kᵀC_k, NᵀB], [BᵀN, BᵀR¹¹B − T]], N = R¹¹M + R¹².
    fn dense_lmi(p: &Problem, c: &Cert) -> Mat {
        let dims: Vec<usize> = p.nodes.iter().map(|n| n.states.len()).collect();
        let yoff: Vec<usize> = dims.iter().scan(0, |s, d| Some(std::mem::replace(s, *s + d))).collect();
        let ins: Vec<usize> = p.nodes.iter().map(|n| n.inputs.len()).collect();
        let uoff: Vec<usize> = ins.iter().scan(0, |s, d| Some(std::mem::replace(s, *s + d))).collect();
        let (ny, nu, kt) = (dims.iter().sum::<usize>(), ins.iter().sum::<usize>(), p.terms.len());
        let e = |n: usize, j: usize| -> Vec<Q> { (0..n).map(|k| if k == j { Q::one() } else { Q::zero() }).collect() };
        let mut m = zeros(nu, ny);
        for (r, (_, row)) in c.lin_m.iter().flatten().enumerate() {
            row.iter().for_each(|(k, v)| m[r][*k] = v.clone());
        }
        for (tb, t) in c.bounded.iter().flatten().zip(&p.terms) {
            for (j, a) in tb.j.iter().zip(&t.args) {
                m[uoff[t.node] + t.input][yoff[a.node] + a.output] += j;
            }
        }
        let mut phi = zeros(ny, ny);
        for (i, nd) in p.nodes.iter().enumerate() {
            let mut t: Mat = match c.mode {
                Mode::Exact => {
                    let nb: BTreeSet<usize> =
                        p.terms.iter().filter(|t| t.node == i).flat_map(|t| t.args.iter().map(|a| a.node)).filter(|&k| k != i).collect();
                    let (yoff, dims) = (&yoff, &dims);
                    nb.iter().flat_map(|&k| (0..dims[k]).map(move |o| yoff[k] + o)).map(|y| e(ny, y)).collect()
                }
                _ => m[uoff[i]..uoff[i] + nd.inputs.len()].to_vec(),
            };
            t.extend((0..dims[i]).map(|o| e(ny, yoff[i] + o)));
            let add = mm(&tr(&t, ny), &mm(&c.nodes[i].supply, &t));
            phi.iter_mut().flatten().zip(add.into_iter().flatten()).for_each(|(x, y)| *x += y);
        }
        for (j, row) in phi.iter_mut().enumerate() {
            row[j] += &c.epsilon;
        }
        let Some(b) = &c.bounded else {
            return phi.into_iter().map(|r| r.into_iter().map(|v| -v).collect()).collect();
        };
        let (mut r11, mut r12, mut bm) = (zeros(nu, nu), zeros(nu, ny), zeros(nu, kt));
        for (i, nd) in p.nodes.iter().enumerate() {
            let (mi, r) = (nd.inputs.len(), &c.nodes[i].supply);
            for a in 0..mi {
                (0..mi).for_each(|bb| r11[uoff[i] + a][uoff[i] + bb] = r[a][bb].clone());
                (0..dims[i]).for_each(|o| r12[uoff[i] + a][yoff[i] + o] = r[a][mi + o].clone());
            }
        }
        for (k, (tb, t)) in b.iter().zip(&p.terms).enumerate() {
            bm[uoff[t.node] + t.input][k] = Q::one();
            let ck: Mat = t.args.iter().map(|a| e(ny, yoff[a.node] + a.output)).collect();
            let add = mm(&tr(&ck, ny), &ck);
            let tg = &tb.tau * &tb.gamma * &tb.gamma;
            phi.iter_mut().flatten().zip(add.into_iter().flatten()).for_each(|(x, y)| *x += y * &tg);
        }
        let nmat: Mat = mm(&r11, &m).into_iter().zip(r12).map(|(x, y)| x.into_iter().zip(y).map(|(a, b)| a + b).collect()).collect();
        let l12 = mm(&tr(&nmat, ny), &bm);
        let mut l22 = mm(&tr(&bm, kt), &mm(&r11, &bm));
        for (k, tb) in b.iter().enumerate() {
            l22[k][k] -= &tb.tau;
        }
        let l21 = tr(&l12, kt);
        let rows = phi
            .into_iter()
            .zip(l12)
            .map(|(a, b)| a.into_iter().chain(b).collect())
            .chain(l21.into_iter().zip(l22).map(|(a, b)| a.into_iter().chain(b).collect()));
        rows.map(|r: Vec<Q>| r.into_iter().map(|v| -v).collect()).collect()
    }

    fn committed(case: &str, file: &str) -> (Problem, Cert) {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../certificates/");
        let p = std::fs::read_to_string(format!("{dir}{case}/problem.toml")).unwrap();
        let w: Obj<WCert> = serde_json::from_slice(&std::fs::read(format!("{dir}{case}/{file}")).unwrap()).unwrap();
        (parse_problem(&p).unwrap(), crate::cert::interp(WDoc::Compositional(w.0)).unwrap())
    }

    #[test]
    fn lmi_matrix_is_the_dense_formula() {
        let cases = [
            ("mg3", "quadratic.cert.json"),
            ("mg3", "quadratic-linearized.cert.json"),
            ("mg3", "quadratic-bounded.cert.json"),
            ("mg4", "dncl.cert.json"),
            ("ieee123", "quadratic.cert.json"),
            ("feeder20", "quadratic-linearized.cert.json"),
        ];
        for (case, file) in cases {
            let (p, c) = committed(case, file);
            let net = Net::new(&p, &c).unwrap();
            let a = lmi_matrix(&net).unwrap();
            let want = dense_lmi(&p, &c);
            assert_eq!(a.len(), want.len(), "{case} {file}");
            assert!(a.iter().flatten().all(|(&j, _)| j < want.len()), "{case} {file}");
            assert!(dense(&a, want.len()) == want, "{case} {file}");
        }
        // A bounded certificate whose τ and γ change the matrix (the committed one's may be 0).
        let (p, mut c) = committed("mg3", "quadratic-bounded.cert.json");
        for (k, tb) in c.bounded.iter_mut().flatten().enumerate() {
            (tb.tau, tb.gamma) = (Q::new((k as i64 + 2).into(), 3.into()), Q::new(1.into(), (k as i64 + 5).into()));
        }
        let net = Net::new(&p, &c).unwrap();
        assert!(dense(&lmi_matrix(&net).unwrap(), net.ny + p.terms.len()) == dense_lmi(&p, &c));
    }

    proptest! {
        /// Φ += SᵀRS on sparse rows (with stored zeros) agrees with the dense product.
        #[test]
        fn congruence_is_the_dense_product(n in 1usize..7, m in 1usize..6, s in prop::collection::vec((0u8..3, -5i64..6), 42), r in prop::collection::vec(-4i64..5, 36), phi0 in prop::collection::vec(-3i64..4, 49)) {
            let q = |v: i64| Q::new(v.into(), 4.into());
            let sd: Mat = (0..m).map(|a| (0..n).map(|j| if s[a * 7 + j].0 == 2 { q(s[a * 7 + j].1) } else { Q::zero() }).collect()).collect();
            // kind 0: absent, 1: a stored 0, 2: a stored value.
            let ss: Sparse = (0..m).map(|a| (0..n).filter(|&j| s[a * 7 + j].0 > 0).map(|j| (j, sd[a][j].clone())).collect()).collect();
            let rd: Mat = (0..m).map(|a| (0..m).map(|b| q(r[a.max(b) * 6 + a.min(b)])).collect()).collect();
            let pd: Mat = (0..n).map(|i| (0..n).map(|j| q(phi0[i.max(j) * 7 + i.min(j)])).collect()).collect();
            let mut ps = sparse(&pd);
            add_congruence(&Work::new(MAX_CERT_WORK), &mut ps, &ss, &rd).unwrap();
            let want = mm(&tr(&sd, n), &mm(&rd, &sd));
            let want: Mat = want.into_iter().zip(pd).map(|(x, y)| x.into_iter().zip(y).map(|(a, b)| a + b).collect()).collect();
            prop_assert!(dense(&ps, n) == want);
        }
    }
}
