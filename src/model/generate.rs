//! Problem files generated from a recipe (`netlyap generate`), for networks too regular or
//! too large to write by hand:
//!
//! - [`vdp_ring`]: a ring of N coupled reversed Van der Pol oscillators, the
//!   compositional-verification benchmark of the literature;
//! - [`droop_feeder`]: N droop-controlled microgrids on a synthetic distribution feeder
//!   (radial or meshed), parameters drawn from the ranges of the paper's case III and lines
//!   made of the IEEE 123 feeder's segments, reproducible from a seed.
//!
//! **The ring.** Node i has states (x_i1, x_i2), one input u_i and the outputs y_i = x_i:
//! ẋ_i1 = −x_i2, ẋ_i2 = x_i1 − μ(1 − x_i1²)x_i2 + u_i (the Van der Pol oscillator in reversed
//! time: the origin is stable, its basin bounded by the unstable limit cycle), coupled to
//! its successor in the ring by the term u_i ∋ m·x_i1·x_{i+1,2} (for N = 2: each node to the
//! other). Every term reads the node's own output and the neighbour's, so the problem also
//! exercises self-reading coupling terms.
//!
//! **The feeder.** Microgrid i sits at bus i with the droop model of case III
//! ([`crate::model::cases::droop_network`]). Its J_δ, J_E, D_δ, D_E, δ* and E* are drawn
//! uniformly on a decimal grid from the ranges of the paper's case III table (J_δ ∈ [8, 12],
//! J_E ∈ [10.2, 12.9], D_δ ∈ [2.08, 2.356], D_E ∈ [2, 2.5], δ* ∈ [0°, 0.233°],
//! E* ∈ [0.999, 1.003] p.u.). `radial`: bus i ≥ 2 hangs off one of the (at most) three buses
//! before it, so the feeder is a tree with N − 1 lines that is long rather than bushy, like a
//! distribution feeder. `meshed`: the same tree plus ⌊N/5⌋ (at least one from N = 3) tie
//! lines between buses not yet connected. Every line is the series connection of 2–8
//! segments drawn from the in-service lines of the IEEE 123 feeder (its per-unit r and x, so
//! its conductor configurations and lengths); line charging and loads are left out, as in
//! case III's reduction. Set-point powers are derived (P* := P(δ*, E*)), so the origin is an
//! exact equilibrium. The seed drives a ChaCha8 generator, so a (N, seed, topology) triple
//! gives the same bytes on every platform.

use rand::{Rng, SeedableRng};

use crate::model::cases::{self, DroopParams};
use crate::model::matpower;

/// Topology of a generated feeder.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Topology {
    /// A tree: N − 1 lines.
    Radial,
    /// The tree plus tie lines (⌊N/5⌋, at least one from N = 3).
    Meshed,
}

impl std::str::FromStr for Topology {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "radial" => Ok(Topology::Radial),
            "meshed" => Ok(Topology::Meshed),
            _ => Err(format!("--topology {s}: expected radial or meshed")),
        }
    }
}

impl Topology {
    fn name(self) -> &'static str {
        match self {
            Topology::Radial => "radial",
            Topology::Meshed => "meshed",
        }
    }
}

/// Largest feeder [`droop_feeder`] writes (the problem file grows with the number of lines).
pub const MAX_FEEDER_NODES: usize = 100_000;

/// A value drawn uniformly from `lo + k·step`, `k = 0..=steps`, printed with `digits`
/// decimals (exact in the problem format).
fn grid(rng: &mut impl Rng, lo: f64, step: f64, steps: u32, digits: usize) -> String {
    let k = rng.gen_range(0..=steps);
    format!("{:.*}", digits, lo + step * f64::from(k))
}

/// The lines of a feeder on buses `0..n`: pairs `(i, k)`, `i < k`, in the order drawn.
fn feeder_lines(rng: &mut impl Rng, n: usize, topology: Topology) -> Vec<(usize, usize)> {
    let mut lines: Vec<(usize, usize)> = (1..n)
        .map(|k| (rng.gen_range(k.saturating_sub(3)..k), k))
        .collect();
    if topology == Topology::Meshed && n >= 3 {
        let ties = (n / 5).max(1);
        let mut adjacent = std::collections::BTreeSet::new();
        adjacent.extend(lines.iter().copied());
        // Every bus pair not yet adjacent is a candidate; at most n(n−1)/2 − (n − 1) exist,
        // and n ≥ 3 leaves at least one, so the draw below ends.
        let free = n * (n - 1) / 2 - adjacent.len();
        let mut added = 0;
        let mut tries = 0usize;
        while added < ties.min(free) {
            let i = rng.gen_range(0..n);
            let k = rng.gen_range(0..n);
            let (i, k) = (i.min(k), i.max(k));
            tries += 1;
            if i == k || adjacent.contains(&(i, k)) {
                if tries > 1000 * n {
                    break; // nearly complete graph: enough ties
                }
                continue;
            }
            adjacent.insert((i, k));
            lines.push((i, k));
            added += 1;
        }
    }
    lines
}

/// The problem text of `n` ≥ 2 droop-controlled microgrids on a synthetic feeder (module
/// docs), reproducible from `seed`, with the injections written as coupling terms in `form`
/// ([`cases::Form`]; the bus form is the default of `netlyap generate feeder`, so that the
/// scaling figures of docs/benchmarks.md stay comparable).
pub fn droop_feeder(
    n: usize,
    seed: u64,
    topology: Topology,
    form: cases::Form,
) -> Result<String, String> {
    if n < 2 {
        return Err("--nodes: a feeder needs at least 2 microgrids".into());
    }
    if n > MAX_FEEDER_NODES {
        return Err(format!("--nodes {n}: at most {MAX_FEEDER_NODES}"));
    }
    let case = matpower::parse_case(cases::IEEE123_CASE, "data/ieee123/case_ieee123.m")
        .map_err(|e| e.to_string())?;
    let segments: Vec<(f64, f64)> = case
        .branches
        .iter()
        .filter(|b| b.status && b.ratio == 0.0 && b.angle_deg == 0.0 && b.r > 0.0 && b.x > 0.0)
        .map(|b| (b.r, b.x))
        .collect();
    if segments.is_empty() {
        return Err("the embedded IEEE 123 case has no line segments".into());
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let droop: Vec<DroopParams> = (0..n)
        .map(|_| DroopParams {
            j_delta: grid(&mut rng, 8.0, 0.01, 400, 2),
            j_e: grid(&mut rng, 10.2, 0.01, 270, 2),
            d_delta: grid(&mut rng, 2.08, 0.001, 276, 3),
            d_e: grid(&mut rng, 2.0, 0.001, 500, 3),
            delta_deg: grid(&mut rng, 0.0, 0.001, 233, 3),
            e: grid(&mut rng, 0.999, 0.001, 4, 3),
        })
        .collect();
    let lines = feeder_lines(&mut rng, n, topology);
    let mut g = nalgebra::DMatrix::<f64>::zeros(n, n);
    let mut b = nalgebra::DMatrix::<f64>::zeros(n, n);
    for &(i, k) in &lines {
        let m = rng.gen_range(2..=8usize);
        let (mut r, mut x) = (0.0, 0.0);
        for _ in 0..m {
            let (sr, sx) = segments[rng.gen_range(0..segments.len())];
            r += sr;
            x += sx;
        }
        // y = 1/(r + jx) = g − jb with g = r/|z|², b = x/|z|² (cases.rs conventions).
        let z2 = r * r + x * x;
        let (gl, bl) = (r / z2, x / z2);
        g[(i, k)] -= gl;
        g[(k, i)] -= gl;
        b[(i, k)] += bl;
        b[(k, i)] += bl;
        g[(i, i)] += gl;
        g[(k, k)] += gl;
        b[(i, i)] -= bl;
        b[(k, k)] -= bl;
    }
    let net = matpower::ReducedNetwork {
        pcc_ids: (1..=n as u32).collect(),
        g,
        b,
    };
    let t = topology.name();
    // The bus form keeps the name and header it always had (committed feeder20 bytes).
    let (form_arg, form_name) = match form {
        cases::Form::Bus => ("", ""),
        cases::Form::Lines => (" --form lines", "-lines"),
    };
    let header = vec![
        format!(
            "Generated by `netlyap generate feeder --nodes {n} --seed {seed} --topology {t}{form_arg}`."
        ),
        "Droop parameters drawn from the ranges of the paper's case III; lines of 2-8 IEEE 123 \
         segments (src/model/generate.rs)."
            .to_string(),
        "Set-point powers are derived from the network: P* := P(delta*, E*), Q* := Q(delta*, E*)."
            .to_string(),
    ];
    let desc = format!(
        "{n} droop-controlled microgrids on a synthetic {t} feeder ({} lines, seed {seed})",
        lines.len()
    );
    Ok(cases::droop_network(
        &format!("feeder{n}-{t}-s{seed}{form_name}"),
        &header,
        &net,
        &droop,
        ("1", "0.5"),
        Some(&desc),
        form,
    ))
}

/// The feeder a bench case name stands for: `feederN` (radial, seed 1, bus form), optionally
/// followed by `-radial` or `-meshed`, `-sSEED` and `-lines` or `-bus`, e.g.
/// `feeder100-meshed-s3` or `feeder100-lines`; `None` for other names.
pub fn named_feeder(name: &str) -> Option<Result<String, String>> {
    let mut parts = name.strip_prefix("feeder")?.split('-');
    let n: usize = parts.next()?.parse().ok()?;
    let (mut topology, mut seed, mut form) = (Topology::Radial, 1u64, cases::Form::Bus);
    for part in parts {
        match part {
            "radial" => topology = Topology::Radial,
            "meshed" => topology = Topology::Meshed,
            "lines" => form = cases::Form::Lines,
            "bus" => form = cases::Form::Bus,
            s => seed = s.strip_prefix('s')?.parse().ok()?,
        }
    }
    Some(droop_feeder(n, seed, topology, form))
}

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

    /// Adjacency read back from the parsed problem: which nodes each coupling term reads.
    fn lines_of(p: &Problem) -> std::collections::BTreeSet<(usize, usize)> {
        p.couplings
            .iter()
            .filter_map(|c| {
                let r = c.nodes_read();
                (r.len() == 2).then(|| (r[0].min(r[1]), r[0].max(r[1])))
            })
            .collect()
    }

    /// Connected through the lines (a union-find oracle).
    fn connected(n: usize, lines: &std::collections::BTreeSet<(usize, usize)>) -> bool {
        let mut parent: Vec<usize> = (0..n).collect();
        fn root(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                i = p[i];
            }
            i
        }
        for &(i, k) in lines {
            let (a, b) = (root(&mut parent, i), root(&mut parent, k));
            parent[a] = b;
        }
        let r0 = root(&mut parent, 0);
        (0..n).all(|i| root(&mut parent, i) == r0)
    }

    #[test]
    fn a_radial_feeder_is_a_connected_tree_and_a_meshed_one_has_ties() {
        for n in [2, 3, 10, 57] {
            let text = droop_feeder(n, 7, Topology::Radial, cases::Form::Bus).unwrap();
            let p = Problem::from_str(&text, "feeder.toml").unwrap();
            assert_eq!(p.nodes.len(), n);
            let lines = lines_of(&p);
            assert_eq!(lines.len(), n - 1, "a tree on {n} buses");
            assert!(connected(n, &lines));
            // P and Q: one own term per node, one per line end.
            assert_eq!(p.couplings.len(), 2 * (n + 2 * (n - 1)));
            let text = droop_feeder(n, 7, Topology::Meshed, cases::Form::Bus).unwrap();
            let p = Problem::from_str(&text, "feeder.toml").unwrap();
            let meshed = lines_of(&p);
            let ties = if n >= 3 { (n / 5).max(1) } else { 0 };
            assert_eq!(meshed.len(), n - 1 + ties);
            assert!(connected(n, &meshed));
        }
    }

    #[test]
    fn a_feeder_is_reproducible_from_its_seed_and_differs_between_seeds() {
        let a = droop_feeder(12, 3, Topology::Meshed, cases::Form::Bus).unwrap();
        assert_eq!(
            a,
            droop_feeder(12, 3, Topology::Meshed, cases::Form::Bus).unwrap()
        );
        assert_ne!(
            a,
            droop_feeder(12, 4, Topology::Meshed, cases::Form::Bus).unwrap()
        );
        assert_ne!(
            a,
            droop_feeder(12, 3, Topology::Radial, cases::Form::Bus).unwrap()
        );
    }

    #[test]
    fn feeder_parameters_lie_in_case_three_ranges_and_lines_are_lossy_and_inductive() {
        let text = droop_feeder(40, 11, Topology::Meshed, cases::Form::Bus).unwrap();
        let p = Problem::from_str(&text, "feeder.toml").unwrap();
        let val = |name: &str| -> f64 {
            let line = text
                .lines()
                .find(|l| l.starts_with(&format!("{name} = ")))
                .unwrap_or_else(|| panic!("{name} missing"));
            line.split('"').nth(1).unwrap().parse().unwrap()
        };
        for i in 1..=p.nodes.len() {
            for (name, lo, hi) in [
                ("Jd", 8.0, 12.0),
                ("Je", 10.2, 12.9),
                ("Dd", 2.08, 2.356),
                ("De", 2.0, 2.5),
                ("dsdeg", 0.0, 0.233),
                ("Es", 0.999, 1.003),
            ] {
                let v = val(&format!("{name}{i}"));
                assert!((lo - 1e-12..=hi + 1e-12).contains(&v), "{name}{i} = {v}");
            }
        }
        for (i, k) in lines_of(&p) {
            let (g, b) = (
                val(&format!("G{}_{}", i + 1, k + 1)),
                val(&format!("B{}_{}", i + 1, k + 1)),
            );
            // Off the diagonal G_ik = −g < 0 and B_ik = b > 0; IEEE 123 segments have
            // x/r between 0.47 and 2.05; single segments have |y| of 159–1310 p.u., so 2–8 in
            // series keep it between 19 and 655.
            assert!(g < 0.0 && b > 0.0, "line {i}-{k}: G {g}, B {b}");
            let y = g.hypot(b);
            assert!((19.0..656.0).contains(&y), "line {i}-{k}: |y| = {y}");
        }
    }

    #[test]
    fn bench_names_stand_for_feeders() {
        let f = |n: &str| named_feeder(n).map(Result::unwrap);
        assert_eq!(
            f("feeder12"),
            Some(droop_feeder(12, 1, Topology::Radial, cases::Form::Bus).unwrap())
        );
        assert_eq!(
            f("feeder12-meshed-s5"),
            Some(droop_feeder(12, 5, Topology::Meshed, cases::Form::Bus).unwrap())
        );
        assert_eq!(
            f("feeder12-s5"),
            Some(droop_feeder(12, 5, Topology::Radial, cases::Form::Bus).unwrap())
        );
        let lines = f("feeder12-meshed-s5-lines").unwrap();
        assert_eq!(
            lines,
            droop_feeder(12, 5, Topology::Meshed, cases::Form::Lines).unwrap()
        );
        assert_ne!(Some(lines), f("feeder12-meshed-s5-bus"));
        for bad in ["mg3", "feeder", "feederx", "feeder12-ring", "feeder12-sx"] {
            assert!(named_feeder(bad).is_none(), "{bad}");
        }
        assert!(named_feeder("feeder1").unwrap().is_err());
    }

    #[test]
    fn feeder_refuses_bad_sizes() {
        assert!(droop_feeder(1, 0, Topology::Radial, cases::Form::Bus).is_err());
        assert!(droop_feeder(MAX_FEEDER_NODES + 1, 0, Topology::Radial, cases::Form::Bus).is_err());
        assert!("ring".parse::<Topology>().is_err());
    }
}
