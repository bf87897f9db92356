//! Problem files generated from a recipe (`netlyap generate`), for networks too regular to
//! write by hand: a ring of N coupled reversed Van der Pol oscillators, the
//! compositional-verification benchmark of the literature.
//!
//! Node i has states (x_i1, x_i2), one input u_i and the outputs y_i = x_i:
//! ẋ_i1 = −x_i2, ẋ_i2 = x_i1 − μ(1 − x_i1²)x_i2 + u_i (the Van der Pol oscillator in reversed
//! time: the origin is stable, its basin bounded by the unstable limit cycle), coupled to
//! its successor in the ring by the term u_i ∋ m·x_i1·x_{i+1,2} (for N = 2: each node to the
//! other). Every term reads the node's own output and the neighbour's, so the problem also
//! exercises self-reading coupling terms.

/// The ring of `n` ≥ 2 reversed Van der Pol oscillators with parameters μ = `mu` and
/// coupling `m` (exact decimal strings), domains x_i1 ∈ [−2.5, 2.5], x_i2 ∈ [−5.5, 5.5].
pub fn vdp_ring(n: usize, mu: &str, m: &str) -> Result<String, String> {
    if n < 2 {
        return Err("--nodes: a ring needs at least 2 nodes".into());
    }
    for (what, v) in [("--mu", mu), ("--coupling", m)] {
        crate::sound::exact::parse_rational(v).map_err(|e| format!("{what} {v}: {e}"))?;
    }
    let mut s = format!(
        "# A ring of {n} reversed Van der Pol oscillators (netlyap generate vdp --nodes {n} --mu {mu} --coupling {m}).\n\
         format = \"netlyap-problem/1\"\nname = \"vdp-ring{n}\"\n\
         description = \"Ring of {n} reversed Van der Pol oscillators, coupling m*x_i1*x_(i+1)2\"\n\n\
         [parameters]\nmu = \"{mu}\"\nm = \"{m}\"\n"
    );
    for i in 1..=n {
        s += &format!(
            "\n[[node]]\nname = \"n{i}\"\nstates = [\"x{i}_1\", \"x{i}_2\"]\ninputs = [\"u{i}\"]\n\
             outputs = [\"y{i}_1\", \"y{i}_2\"]\n[node.dynamics]\nx{i}_1 = \"-x{i}_2\"\n\
             x{i}_2 = \"x{i}_1 - mu*(1 - x{i}_1^2)*x{i}_2 + u{i}\"\n[node.output]\n\
             y{i}_1 = \"x{i}_1\"\ny{i}_2 = \"x{i}_2\"\n[node.domain]\n\
             x{i}_1 = [\"-2.5\", \"2.5\"]\nx{i}_2 = [\"-5.5\", \"5.5\"]\n"
        );
    }
    for i in 1..=n {
        let j = i % n + 1;
        s += &format!(
            "\n[[coupling]]\nname = \"c{i}_{j}\"\nfeeds = \"n{i}.u{i}\"\nF = \"m*a*b\"\n\
             args = [ {{ name = \"a\", output = \"n{i}.y{i}_1\" }}, {{ name = \"b\", output = \"n{j}.y{j}_2\" }} ]\n"
        );
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::problem::Problem;

    #[test]
    fn the_ring_is_a_valid_problem_with_self_reading_terms() {
        for n in [2, 3, 10] {
            let text = vdp_ring(n, "1", "0.1").unwrap();
            let p = Problem::from_str(&text, "ring.toml").unwrap();
            assert_eq!(p.nodes.len(), n);
            assert_eq!(p.couplings.len(), n);
            for (i, c) in p.couplings.iter().enumerate() {
                let read = c.nodes_read();
                assert!(read.contains(&i), "term {i} reads its own node");
                assert_eq!(read.len(), 2);
            }
        }
        assert!(vdp_ring(1, "1", "0.1").is_err());
        assert!(vdp_ring(3, "x", "0.1").is_err());
    }
}
