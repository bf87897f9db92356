//! Stage 4: the proof obligations of an exact design — one query "G ≥ 0 (or > 0) on a
//! box" per (C2) piece, (C3) face, (C4) input bound and (C6) coupling term
//! (certificates/README.md gives each G).

use num_rational::BigRational;

use super::round::Exact;
use super::target::Target;
use super::Mode;
use crate::sound::query::{self, Query};

/// The (C2) queries, node by node and piece by piece (the order of the certificate); with a
/// level c, the queries allow `outside` leaves at c (the condition is needed on Ω_c only).
pub fn c2_queries(
    t: &Target,
    e: &Exact,
    level: Option<&BigRational>,
) -> Result<Vec<Query>, String> {
    let outside = level.map(|c| (e.storage.as_slice(), c));
    let problem = t.problem;
    let mut qs = Vec::new();
    for (i, node) in t.nodes.iter().enumerate() {
        let gain = &e.gains[i];
        match t.mode {
            Mode::Exact => {
                for (k, p) in node.pieces.iter().enumerate() {
                    qs.push(query::c2_exact_piece(
                        problem,
                        i,
                        k,
                        &e.storage[i],
                        gain,
                        &p.terms,
                        &p.drift,
                        &e.q[i][k],
                        &t.scale,
                        outside,
                    )?);
                }
            }
            _ => qs.push(query::c2_free_input(
                problem,
                i,
                &e.storage[i],
                gain,
                &e.q[i][0],
                node.input_box
                    .as_ref()
                    .ok_or("free-input target without U_i")?,
                &t.scale,
                outside,
            )?),
        }
    }
    for q in &mut qs {
        q.basis = query::choose_basis(q);
    }
    Ok(qs)
}

/// The (C3) queries at level `c`: per node, per state, the lower then the upper face.
pub fn c3_queries(t: &Target, e: &Exact, c: &BigRational) -> Vec<Query> {
    let mut qs = Vec::new();
    for (i, node) in t.problem.nodes.iter().enumerate() {
        for j in 0..node.states.len() {
            for upper in [false, true] {
                qs.push(query::c3_face(
                    t.problem,
                    i,
                    j,
                    upper,
                    &e.storage[i],
                    c,
                    &t.scale,
                ));
            }
        }
    }
    qs
}

/// Bounded mode: the (C4) queries, per node, per input, the upper then the lower bound of
/// U_i (empty in the other modes).
pub fn c4_queries(t: &Target) -> Result<Vec<Query>, String> {
    let mut qs = Vec::new();
    if t.mode != Mode::Bounded {
        return Ok(qs);
    }
    for (i, node) in t.nodes.iter().enumerate() {
        let ub = node
            .input_box
            .as_ref()
            .ok_or("bounded target without U_i")?;
        for j in 0..t.problem.nodes[i].inputs.len() {
            qs.push(query::c4_bound(t.problem, i, j, true, &ub[j][1], &t.scale)?);
            qs.push(query::c4_bound(
                t.problem, i, j, false, &ub[j][0], &t.scale,
            )?);
        }
    }
    Ok(qs)
}

/// Bounded mode: the (C6) query of every coupling term (empty in the other modes).
pub fn c6_queries(t: &Target) -> Result<Vec<Query>, String> {
    let mut src = t.problem.pool.clone();
    t.bounds
        .iter()
        .enumerate()
        .map(|(k, b)| query::c6_term(t.problem, &mut src, k, &b.j, &b.gamma, &t.scale))
        .collect()
}
