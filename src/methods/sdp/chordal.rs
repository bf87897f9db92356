//! Our own chordal decomposition of a large sparse LMI (`Sdp::psd_sparse` above
//! [`OWN_CHORDAL_MIN_DIM`](super::OWN_CHORDAL_MIN_DIM)).
//!
//! Clarabel decomposes a PSD cone itself, but its set-up costs O(cliques × columns)
//! (`augment_compact::add_clique_entries`) and its clique merges grow with the network
//! (docs/benchmarks.md, "Where the central SDP's time goes"). Here the cone is split before
//! clarabel sees it:
//!
//! 1. The sparsity graph of X (one vertex per row, an edge per stored off-diagonal entry)
//!    is made chordal by a minimum-degree elimination with fill (ties by the lower index,
//!    so the result is deterministic). A radial network's pattern is already chordal and
//!    gets no fill.
//! 2. The elimination's candidate cliques C_v = {v} ∪ {the neighbours of v not yet
//!    eliminated} are a perfect elimination ordering's cliques; C_v is kept iff it is
//!    maximal, i.e. iff no child u (v the first-eliminated vertex of C_u \ {u}) has
//!    |C_u| = |C_v| + 1.
//! 3. Agler's theorem: a matrix with a chordal pattern is PSD iff it is a sum of PSD
//!    matrices each supported on one maximal clique. So X ⪰ 0 becomes S_k ⪰ 0 for every
//!    clique k, with Σ_k S_k = X entry by entry. An entry covered by m cliques gets m − 1
//!    new free variables (its share in all but the last clique) and the last clique takes
//!    X_ab minus them; fill entries have X_ab = 0. No equality rows are needed.
//!
//! The decomposition is exact (the same feasible set, projected on the old variables), so
//! the optimum is the same up to the solver's tolerances; it is part of the untrusted
//! producer like the rest of this module.

use std::collections::{BTreeMap, BTreeSet};

use super::{svec_index, AffExpr, Sdp, SparseSym};

impl Sdp {
    /// X ⪰ 0 as one PSD cone per maximal clique of a chordal extension of X's pattern
    /// (module docs). The stored entries have been checked by the caller.
    pub(super) fn psd_decomposed(&mut self, x: &SparseSym) {
        let n = x.dim();
        let edges: Vec<(usize, usize)> = x
            .upper()
            .filter(|((i, j), e)| i != j && !e.is_structural_zero())
            .map(|(&(i, j), _)| (i, j))
            .collect();
        let cliques = maximal_cliques(n, &edges);
        let cover = entry_cover(&cliques);
        // shares[k]: clique k's entries, keyed by the global (a, b), a ≤ b.
        let mut shares: Vec<BTreeMap<(usize, usize), AffExpr>> =
            vec![BTreeMap::new(); cliques.len()];
        for (&(a, b), ks) in &cover {
            let (last, rest) = ks.split_last().expect("an entry has a clique");
            let mut remainder = x.get(a, b);
            for &k in rest {
                let t = AffExpr::from(self.var());
                remainder = AffExpr::lin_comb([(1.0, &remainder), (-1.0, &t)]);
                shares[k].insert((a, b), t);
            }
            shares[*last].insert((a, b), remainder);
        }
        for (clique, share) in cliques.iter().zip(shares) {
            let m = clique.len();
            if m == 1 {
                self.nonneg_rows
                    .push(share.into_values().next().unwrap_or_default());
                continue;
            }
            let local: BTreeMap<usize, usize> =
                clique.iter().enumerate().map(|(p, &v)| (v, p)).collect();
            let mut rows: Vec<(usize, AffExpr)> = share
                .into_iter()
                .map(|((a, b), e)| {
                    let (p, q) = (local[&a], local[&b]);
                    let row = if p == q {
                        e
                    } else {
                        e.scale(std::f64::consts::SQRT_2)
                    };
                    (svec_index(p.min(q), p.max(q)), row)
                })
                .filter(|(_, e)| !e.is_structural_zero())
                .collect();
            rows.sort_by_key(|r| r.0);
            self.psds.push((m, rows));
        }
    }
}

/// The maximal cliques of a chordal extension of the graph on `n` vertices with the given
/// edges (pairs (a, b), a ≠ b; duplicates and order ignored), each sorted, in elimination
/// order. Every vertex and every edge lies in at least one clique.
pub(super) fn maximal_cliques(n: usize, edges: &[(usize, usize)]) -> Vec<Vec<usize>> {
    let mut adj: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); n];
    for &(a, b) in edges {
        if a != b && a < n && b < n {
            adj[a].insert(b);
            adj[b].insert(a);
        }
    }
    let mut queue: BTreeSet<(usize, usize)> = (0..n).map(|v| (adj[v].len(), v)).collect();
    let mut order_of = vec![usize::MAX; n];
    // Per eliminated vertex, in elimination order: the vertex and its candidate clique.
    let mut cand: Vec<(usize, Vec<usize>)> = Vec::with_capacity(n);
    while let Some((_, v)) = queue.pop_first() {
        order_of[v] = cand.len();
        let nb: Vec<usize> = adj[v].iter().copied().collect();
        let mut clique = nb.clone();
        clique.push(v);
        clique.sort_unstable();
        cand.push((v, clique));
        // Fill: the neighbours become a clique; v leaves the graph.
        for &a in &nb {
            queue.remove(&(adj[a].len(), a));
            adj[a].remove(&v);
        }
        for (x, &a) in nb.iter().enumerate() {
            for &b in &nb[x + 1..] {
                adj[a].insert(b);
                adj[b].insert(a);
            }
        }
        for &a in &nb {
            queue.insert((adj[a].len(), a));
        }
        adj[v].clear();
    }
    // Parents: the first-eliminated vertex of C_u \ {u}. A candidate C_v is not maximal iff
    // a child u has |C_u| = |C_v| + 1.
    let mut child_max = vec![0usize; n];
    for (u, clique) in &cand {
        if let Some(p) = clique
            .iter()
            .copied()
            .filter(|w| w != u)
            .min_by_key(|&w| order_of[w])
        {
            child_max[p] = child_max[p].max(clique.len());
        }
    }
    cand.into_iter()
        .filter(|(v, clique)| child_max[*v] != clique.len() + 1)
        .map(|(_, clique)| clique)
        .collect()
}

/// For each entry (a, b), a ≤ b, of some clique (diagonal included): the cliques that
/// contain it, in clique order.
pub(super) fn entry_cover(cliques: &[Vec<usize>]) -> BTreeMap<(usize, usize), Vec<usize>> {
    let mut cover: BTreeMap<(usize, usize), Vec<usize>> = BTreeMap::new();
    for (k, c) in cliques.iter().enumerate() {
        for (x, &a) in c.iter().enumerate() {
            for &b in &c[x..] {
                cover.entry((a, b)).or_default().push(k);
            }
        }
    }
    cover
}

#[cfg(test)]
mod tests {
    use super::*;

    fn is_clique(c: &[usize], edges: &BTreeSet<(usize, usize)>) -> bool {
        c.iter().enumerate().all(|(x, &a)| {
            c[x + 1..]
                .iter()
                .all(|&b| edges.contains(&(a.min(b), a.max(b))))
        })
    }

    #[test]
    fn a_path_has_its_edges_as_cliques() {
        let cliques = maximal_cliques(5, &[(0, 1), (1, 2), (2, 3), (3, 4)]);
        let mut got = cliques.clone();
        got.sort();
        assert_eq!(got, vec![vec![0, 1], vec![1, 2], vec![2, 3], vec![3, 4]]);
    }

    #[test]
    fn a_cycle_gets_one_chord_and_two_triangles() {
        let cliques = maximal_cliques(4, &[(0, 1), (1, 2), (2, 3), (3, 0)]);
        assert_eq!(cliques.len(), 2, "{cliques:?}");
        assert!(cliques.iter().all(|c| c.len() == 3), "{cliques:?}");
    }

    #[test]
    fn isolated_vertices_are_cliques_of_one() {
        let cliques = maximal_cliques(3, &[(0, 1)]);
        let mut got = cliques.clone();
        got.sort();
        assert_eq!(got, vec![vec![0, 1], vec![2]]);
    }

    proptest::proptest! {
        /// Every edge and vertex is covered, every clique is a clique of the filled graph
        /// (checked against the fill recomputed independently: a clique's pairs must be
        /// edges or fill), and no clique contains another.
        #[test]
        fn cliques_cover_and_are_maximal(
            n in 1usize..12,
            raw in proptest::collection::vec((0usize..12, 0usize..12), 0..30),
        ) {
            let edges: Vec<(usize, usize)> =
                raw.into_iter().filter(|&(a, b)| a < n && b < n && a != b).collect();
            let cliques = maximal_cliques(n, &edges);
            let cover = entry_cover(&cliques);
            for v in 0..n {
                proptest::prop_assert!(cover.contains_key(&(v, v)), "vertex {} uncovered", v);
            }
            for &(a, b) in &edges {
                proptest::prop_assert!(cover.contains_key(&(a.min(b), a.max(b))));
            }
            for (x, c) in cliques.iter().enumerate() {
                for (y, d) in cliques.iter().enumerate() {
                    if x != y {
                        proptest::prop_assert!(
                            !c.iter().all(|v| d.contains(v)),
                            "clique {:?} inside {:?}", c, d
                        );
                    }
                }
            }
            // Chordality of the union of the cliques' pairs, the oracle: a graph is chordal
            // iff repeatedly removing a simplicial vertex empties it.
            let mut filled: BTreeSet<(usize, usize)> = BTreeSet::new();
            for c in &cliques {
                for (x, &a) in c.iter().enumerate() {
                    for &b in &c[x + 1..] {
                        filled.insert((a, b));
                    }
                }
            }
            let mut alive: BTreeSet<usize> = (0..n).collect();
            while !alive.is_empty() {
                let simplicial = alive.iter().copied().find(|&v| {
                    let nb: Vec<usize> = alive
                        .iter()
                        .copied()
                        .filter(|&w| w != v && filled.contains(&(v.min(w), v.max(w))))
                        .collect();
                    is_clique(&nb, &filled)
                });
                proptest::prop_assert!(simplicial.is_some(), "not chordal: {:?}", filled);
                alive.remove(&simplicial.unwrap());
            }
        }
    }
}
