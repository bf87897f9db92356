//! The case-study problem files: committed = generated, parse, and the derived set points
//! match ../shared/microgrid-data.md and data/ieee123 (issue 2).

use netlyap::model::cases;
use netlyap::model::network::{coupling_jacobian, set_point_inputs};
use netlyap::model::problem::Problem;

use crate::common::{netlyap, repo, root};

fn load(case: &str) -> Problem {
    Problem::from_file(&repo(&format!("certificates/{case}/problem.toml")))
        .expect("committed problem parses")
}

#[test]
fn committed_problem_files_are_what_the_generators_write() {
    for case in cases::BUILTIN {
        let committed =
            std::fs::read_to_string(repo(&format!("certificates/{case}/problem.toml"))).unwrap();
        let generated = cases::builtin(case).unwrap();
        assert_eq!(
            committed, generated,
            "certificates/{case}/problem.toml is stale: run `netlyap case {case} -o ...`"
        );
    }
}

#[test]
fn case_iii_is_produced_by_the_matpower_importer() {
    let args: Vec<&str> = cases::IEEE123_COMMAND.split_whitespace().skip(1).collect();
    let (code, out, err) = netlyap(&args, &root());
    assert_eq!(code, 0, "{err}");
    let committed = std::fs::read_to_string(repo("certificates/ieee123/problem.toml")).unwrap();
    assert_eq!(out, committed);
}

/// Case III is written in line-flow form (the importer's default); its bus form (one own term
/// E_i²G_ii per node) is the same network: both give the same vector field at random states
/// of the domain, with and without the shunt residuals, and the set points agree.
#[test]
fn the_line_and_bus_forms_of_case_iii_are_the_same_network() {
    let mut args: Vec<&str> = cases::IEEE123_COMMAND.split_whitespace().skip(1).collect();
    args.extend(["--form", "bus"]);
    let (code, bus_text, err) = netlyap(&args, &root());
    assert_eq!(code, 0, "{err}");
    assert!(bus_text.contains("`netlyap import matpower") && bus_text.contains("--form bus"));
    let bus = Problem::from_str(&bus_text, "<bus>").unwrap();
    let lines = load("ieee123");
    // Not the same file twice: the bus form has an own term per node, the line form none.
    assert_eq!((own_terms(&bus), own_terms(&lines)), (10, 0));
    assert_eq!(bus.couplings.len(), lines.couplings.len() + 10);
    let worst = field_difference(&bus, &lines);
    assert!(worst < 1e-9, "the two forms' fields differ by {worst:e}");
    let (sb, sl) = (set_point_inputs(&bus), set_point_inputs(&lines));
    assert_eq!(sb.len(), sl.len());
    for (a, b) in sb.iter().zip(&sl) {
        assert!((a - b).abs() < 1e-9, "set point {a} vs {b}");
    }
}

/// The coupling terms that read one node only (the bus form's own terms E_i²G_ii).
fn own_terms(p: &Problem) -> usize {
    p.couplings
        .iter()
        .filter(|c| c.nodes_read().len() == 1)
        .count()
}

/// The largest difference between two problems' true-network vector fields over the origin
/// and 499 pseudo-random states (angles in [−1, 1], voltages in [−0.5, 0.5]).
fn field_difference(bus: &Problem, lines: &Problem) -> f64 {
    use netlyap::model::network::{Coupling, Network};
    let (fb, fl) = (
        Network::new(bus, &None, &Coupling::True).unwrap(),
        Network::new(lines, &None, &Coupling::True).unwrap(),
    );
    let n = lines.n_states();
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut worst: f64 = 0.0;
    for s in 0..500 {
        let x: Vec<f64> = (0..n)
            .map(|j| {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                let u = (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
                // Angles in [-1, 1], voltages in [-0.5, 0.5]; the first point is the origin.
                if s == 0 {
                    0.0
                } else if j % 2 == 0 {
                    u
                } else {
                    0.5 * u
                }
            })
            .collect();
        let (mut db, mut dl) = (vec![0.0; n], vec![0.0; n]);
        fb.eval(&x, &mut db);
        fl.eval(&x, &mut dl);
        for j in 0..n {
            // The terms are of size |Y| ≈ 300 and cancel to the field's size; compare at that
            // scale (a difference in a single term would be ≥ 10⁻³ here).
            worst = worst.max((db[j] - dl[j]).abs());
        }
    }
    worst
}

/// A synthetic feeder in line-flow form (`generate feeder --form lines`) is the same network
/// as in the bus form: no own terms, one term fewer per node and input, the same field.
#[test]
fn the_line_and_bus_forms_of_a_feeder_are_the_same_network() {
    let gen = |form: &[&str]| {
        let mut args = vec![
            "generate",
            "feeder",
            "--nodes",
            "12",
            "--seed",
            "3",
            "--topology",
            "meshed",
        ];
        args.extend(form);
        let (code, out, err) = netlyap(&args, &root());
        assert_eq!(code, 0, "{err}");
        out
    };
    let (bus_text, lines_text) = (gen(&[]), gen(&["--form", "lines"]));
    assert_eq!(bus_text, gen(&["--form", "bus"]), "bus is the default form");
    assert!(lines_text.contains("--topology meshed --form lines`"));
    let bus = Problem::from_str(&bus_text, "<bus>").unwrap();
    let lines = Problem::from_str(&lines_text, "<lines>").unwrap();
    assert_eq!((own_terms(&bus), own_terms(&lines)), (24, 0));
    assert_eq!(bus.couplings.len(), lines.couplings.len() + 24);
    let worst = field_difference(&bus, &lines);
    assert!(worst < 1e-9, "the two forms' fields differ by {worst:e}");
    let (code, _, err) = netlyap(
        &[
            "generate", "feeder", "--nodes", "4", "--kind", "vdp", "--form", "lines",
        ],
        &root(),
    );
    assert_eq!(code, 2, "--form with --kind vdp: {err}");
    assert!(err.contains("--form lines: --kind vdp"), "{err}");
}

/// The synthetic feeder (issue 10) is what its recorded command writes, through the CLI.
#[test]
fn the_feeder_case_is_produced_by_the_generator_command() {
    let args = [
        "generate",
        "feeder",
        "--nodes",
        "20",
        "--seed",
        "1",
        "--topology",
        "radial",
    ];
    let (code, out, err) = netlyap(&args, &root());
    assert_eq!(code, 0, "{err}");
    let committed = std::fs::read_to_string(repo("certificates/feeder20/problem.toml")).unwrap();
    assert_eq!(
        out, committed,
        "certificates/feeder20/problem.toml is stale"
    );
    assert!(committed.contains(&format!("`netlyap {}`", args.join(" "))));
    assert_eq!(load("feeder20").nodes.len(), 20);
}

fn assert_close(got: &[f64], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= tol,
            "{what}[{k}]: derived {g}, expected {w}"
        );
    }
}

#[test]
fn case_i_derived_set_points() {
    // microgrid-data.md, case I: derived P(δ*, E) = (0.17069, 1.45712, −0.00370).
    let p = load("mg3");
    assert_close(
        &set_point_inputs(&p),
        &[0.17069, 1.45712, -0.00370],
        1e-4,
        "P*",
    );
}

#[test]
fn case_ii_derived_set_points_reproduce_the_printed_q() {
    // The reconstructed line data reproduce the printed Q* (residual below 1e-7).
    let p = load("mg4");
    assert_close(
        &set_point_inputs(&p),
        &[0.013, -0.013, 0.017, -0.009],
        1e-4,
        "Q*",
    );
}

#[test]
fn case_iii_derived_set_points_match_the_kron_reduction_data() {
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(repo("data/ieee123/ieee123_5mg.json")).unwrap(),
    )
    .unwrap();
    let col = |k: &str| -> Vec<f64> {
        json[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    let (pj, qj) = (col("P"), col("Q"));
    let p = load("ieee123");
    let sp = set_point_inputs(&p);
    // Inputs are stacked (p1, q1, p2, q2, ...).
    let ps: Vec<f64> = sp.iter().step_by(2).copied().collect();
    let qs: Vec<f64> = sp.iter().skip(1).step_by(2).copied().collect();
    assert_close(&ps, &pj, 1e-4, "P*");
    assert_close(&qs, &qj, 1e-4, "Q*");
    // Tighter: the problem's exact decimals reproduce the JSON's doubles to 1e-9.
    assert_close(&ps, &pj, 1e-9, "P* (1e-9)");
    assert_close(&qs, &qj, 1e-9, "Q* (1e-9)");
}

#[test]
fn case_iii_reduced_admittance_matches_the_reference_json() {
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(repo("data/ieee123/ieee123_5mg.json")).unwrap(),
    )
    .unwrap();
    let case = netlyap::model::matpower::parse_case(cases::IEEE123_CASE, "case_ieee123.m").unwrap();
    let net = netlyap::model::matpower::reduce_case(
        &case,
        &netlyap::model::matpower::ieee123_default_pcc(),
        false,
    )
    .unwrap();
    let mut ymax: f64 = 0.0;
    for i in 0..5 {
        for k in 0..5 {
            ymax = ymax.max(net.g[(i, k)].hypot(net.b[(i, k)]));
        }
    }
    for (name, m) in [("G", &net.g), ("B", &net.b)] {
        for i in 0..5 {
            for k in 0..5 {
                let want = json[name][i][k].as_f64().unwrap();
                let rel = (m[(i, k)] - want).abs() / ymax;
                assert!(
                    rel <= 1e-9,
                    "{name}[{i}][{k}]: {} vs {want} (rel {rel:e})",
                    m[(i, k)]
                );
            }
        }
    }
}

#[test]
fn problem_files_state_the_coupling_structure() {
    let p = load("mg3");
    assert_eq!(p.nodes.len(), 3);
    assert_eq!(p.neighbours(0), vec![1, 2]);
    let m = coupling_jacobian(&p);
    assert_eq!((m.nrows(), m.ncols()), (3, 3));
    let p = load("mg4");
    assert_eq!(p.neighbours(0), vec![1]);
    assert_eq!(p.neighbours(1), vec![0, 2]);
    let p = load("ieee123");
    assert_eq!(p.n_states(), 10);
    assert_eq!(p.neighbours(2), vec![0, 1, 3]);
    assert_eq!(p.neighbours(4), vec![3]);
}

/// A feeder beyond the old network limit of 256 states (150 microgrids, 300 states) is
/// certified end to end through the CLI with the box search only, and its certificate is
/// VALID in the independent checker: the sparse SDP (clique merging above dimension 256),
/// the sparse exact LMI with the rounded elimination forced above dimension 256, and the
/// checker's sparse LMI.
#[test]
fn a_feeder_of_300_states_is_certified_and_checked() {
    let dir = std::env::temp_dir().join(format!("netlyap-feeder150-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let gen = [
        "generate",
        "feeder",
        "--nodes",
        "150",
        "--seed",
        "1",
        "--topology",
        "radial",
        "-o",
        "f.toml",
    ];
    let (code, _, err) = netlyap(&gen, &dir);
    assert_eq!(code, 0, "{err}");
    let cert = [
        "certify",
        "f.toml",
        "--mode",
        "linearized",
        "--level-steps",
        "0",
        "--quiet",
        "-o",
        "f.cert.json",
    ];
    let (code, out, err) = netlyap(&cert, &dir);
    assert_eq!(code, 0, "{out}{err}");
    assert!(
        (out.clone() + &err).contains("checker: VALID"),
        "{out}{err}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("f.cert.json")).unwrap()).unwrap();
    assert_eq!(json["lmi"]["order"].as_array().unwrap().len(), 300);
    assert!(
        json["lmi"]["frac_bits"].as_u64().is_some(),
        "rounded elimination above 256"
    );
    let v = netlyap_check::run(&dir.join("f.toml"), &dir.join("f.cert.json"));
    assert!(
        matches!(v, netlyap_check::Outcome::Valid { .. }),
        "{}",
        v.stderr()
    );
    std::fs::remove_dir_all(&dir).ok();
}
