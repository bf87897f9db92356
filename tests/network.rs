//! Linearisation against finite differences; simulation of the true nonlinear network
//! (issue 2).

use nalgebra::DMatrix;
use netlyap::model::network::{coupling_jacobian, Coupling, Network};
use netlyap::model::problem::Problem;
use netlyap::tools::simulate::{simulate, SimOptions};

use crate::common::{netlyap, repo};

fn load(case: &str) -> Problem {
    Problem::from_file(&repo(&format!("certificates/{case}/problem.toml"))).unwrap()
}

#[test]
fn network_jacobian_matches_finite_differences() {
    for case in ["mg3", "mg4", "ieee123"] {
        let p = load(case);
        let net = Network::new(&p, &None, &Coupling::True).unwrap();
        let a = net.jacobian_at_origin();
        let n = net.dim();
        let h = 1e-6;
        for c in 0..n {
            let (mut xp, mut xm) = (vec![0.0; n], vec![0.0; n]);
            xp[c] = h;
            xm[c] = -h;
            let (mut fp, mut fm) = (vec![0.0; n], vec![0.0; n]);
            net.eval(&xp, &mut fp);
            net.eval(&xm, &mut fm);
            for r in 0..n {
                let fd = (fp[r] - fm[r]) / (2.0 * h);
                assert!(
                    (a[(r, c)] - fd).abs() <= 1e-6 * (1.0 + fd.abs()),
                    "{case} A[{r}][{c}] = {} vs fd {fd}",
                    a[(r, c)]
                );
            }
        }
    }
}

#[test]
fn coupling_jacobian_matches_finite_differences_and_the_linearised_network() {
    for case in ["mg3", "mg4", "ieee123"] {
        let p = load(case);
        let m = coupling_jacobian(&p);
        // The network with linear coupling u = M y has the same Jacobian at the origin.
        let lin = Network::new(&p, &None, &Coupling::Linear(m.clone())).unwrap();
        let tru = Network::new(&p, &None, &Coupling::True).unwrap();
        let (al, at) = (lin.jacobian_at_origin(), tru.jacobian_at_origin());
        assert!(
            (&al - &at).abs().max() <= 1e-12,
            "{case}: linearised {al} vs true {at}"
        );
        // M by finite differences of the coupling sums (the inputs) at the origin: with
        // the dynamics' dependence on the inputs, dF/dx = A0 + B M, so check B M directly.
        let n = tru.dim();
        let h = 1e-6;
        let zero = DMatrix::zeros(m.nrows(), m.ncols());
        let no_coupling = Network::new(&p, &None, &Coupling::Linear(zero)).unwrap();
        let a0 = no_coupling.jacobian_at_origin();
        for c in 0..n {
            let (mut xp, mut xm) = (vec![0.0; n], vec![0.0; n]);
            xp[c] = h;
            xm[c] = -h;
            let (mut fp, mut fm) = (vec![0.0; n], vec![0.0; n]);
            tru.eval(&xp, &mut fp);
            tru.eval(&xm, &mut fm);
            for r in 0..n {
                let fd = (fp[r] - fm[r]) / (2.0 * h) - a0[(r, c)];
                let bm = at[(r, c)] - a0[(r, c)];
                assert!(
                    (bm - fd).abs() <= 1e-6 * (1.0 + fd.abs()),
                    "{case} (BM)[{r}][{c}] = {bm} vs fd {fd}"
                );
            }
        }
    }
}

#[test]
fn case_i_stays_at_the_origin_and_converges_from_a_small_perturbation() {
    let p = load("mg3");
    let net = Network::new(&p, &None, &Coupling::True).unwrap();
    let opts = SimOptions {
        t_end: 20.0,
        ..SimOptions::default()
    };
    let at_rest = simulate(|_, x, dx| net.eval(x, dx), &[0.0, 0.0, 0.0], &opts).unwrap();
    for x in &at_rest.x {
        assert!(x.iter().all(|v| v.abs() < 1e-12), "left the origin: {x:?}");
    }
    let kicked = simulate(|_, x, dx| net.eval(x, dx), &[0.1, -0.1, 0.05], &opts).unwrap();
    let end = kicked.x.last().unwrap();
    assert!(
        end.iter().all(|v| v.abs() < 1e-6),
        "did not converge: {end:?}"
    );
    // It converges monotonically in norm after the transient (eigenvalues ≈ −1.13 ± 0.37i, −2.07).
    let norm = |x: &Vec<f64>| x.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(norm(end) < 1e-4 * norm(&kicked.x[0]));
}

#[test]
fn simulate_command_writes_csv() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim.csv");
    let prob = repo("certificates/mg3/problem.toml");
    let (code, _, err) = netlyap(
        &[
            "simulate",
            prob.to_str().unwrap(),
            "--x0",
            "0.1,-0.1,0.05",
            "--t-end",
            "10",
            "-o",
            out.to_str().unwrap(),
        ],
        dir.path(),
    );
    assert_eq!(code, 0, "{err}");
    let csv = std::fs::read_to_string(&out).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next().unwrap(), "t,d1,d2,d3");
    let last: Vec<f64> = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|s| s.parse().unwrap())
        .collect();
    assert!(
        (last[0] - 10.0).abs() < 1e-9 && last[1..].iter().all(|v| v.abs() < 1e-3),
        "{last:?}"
    );
    // Wrong length of --x0: exit 2 with a message naming the states.
    let (code, _, err) = netlyap(
        &[
            "simulate",
            prob.to_str().unwrap(),
            "--x0",
            "0.1",
            "--t-end",
            "1",
        ],
        dir.path(),
    );
    assert_eq!(code, 2);
    assert!(err.contains("d1, d2, d3"), "{err}");
}
