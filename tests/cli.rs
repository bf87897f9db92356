//! The command line as a new user meets it (issue 13, items 3–6): progress lines in a log,
//! `--time-limit`, a simulation that blows up, the linearisation's verdict, and the warning
//! when the linearised model has no coupling.

use crate::common::netlyap;

/// Two first-order nodes coupled through `F`, with `DYN1` the first node's dynamics.
fn two(dyn1: &str, f: &str) -> String {
    format!(
        r#"format = "netlyap-problem/1"
name = "two"
[parameters]
g = "1/2"
[[node]]
name = "a"
states = ["x1"]
inputs = ["u1"]
outputs = ["y1"]
[node.dynamics]
x1 = "{dyn1}"
[node.output]
y1 = "x1"
[node.domain]
x1 = ["-2", "2"]
[[node]]
name = "b"
states = ["x2"]
inputs = ["u2"]
outputs = ["y2"]
[node.dynamics]
x2 = "-2*x2 + u2"
[node.output]
y2 = "x2"
[node.domain]
x2 = ["-2", "2"]
[[coupling]]
name = "ab"
feeds = "a.u1"
F = "{f}"
args = [ {{ name = "p", output = "a.y1" }}, {{ name = "q", output = "b.y2" }} ]
[[coupling]]
name = "ba"
feeds = "b.u2"
F = "{f}"
args = [ {{ name = "p", output = "b.y2" }}, {{ name = "q", output = "a.y1" }} ]
"#
    )
}

const STABLE: &str = "-x1 - x1^3 + u1";
const SINE: &str = "g*sin(q - p)";

#[test]
fn certify_writes_progress_lines_when_stderr_is_not_a_terminal() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("p.toml"), two(STABLE, SINE)).unwrap();
    let (code, _, err) = netlyap(&["certify", "p.toml", "-o", "c.json"], dir.path());
    assert_eq!(code, 0, "{err}");
    let progress: Vec<&str> = err.lines().filter(|l| l.starts_with("netlyap: ")).collect();
    assert!(
        progress.iter().any(|l| l.contains("(C2) proved for")),
        "a line per proof round: {err}"
    );
    assert!(
        progress.iter().any(|l| l.contains("region scale 1.0000 ✓")),
        "a line per region tried: {err}"
    );
    // No terminal control sequences (progress bars) in a log.
    assert!(
        !err.contains('\u{1b}'),
        "escape sequences in a log: {err:?}"
    );
    // --quiet: no progress lines at all.
    let (code, _, err) = netlyap(
        &["certify", "p.toml", "-o", "d.json", "--quiet"],
        dir.path(),
    );
    assert_eq!(code, 0, "{err}");
    assert!(
        !err.lines().any(|l| l.starts_with("netlyap: ")),
        "--quiet prints no progress: {err}"
    );
}

#[test]
fn time_limit_ends_with_a_report_exit_code_3_and_no_certificate() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("p.toml"), two(STABLE, SINE)).unwrap();
    // A limit that has passed once the first proof round is done: the run stops there.
    let (code, out, err) = netlyap(
        &[
            "certify",
            "p.toml",
            "-o",
            "c.json",
            "--time-limit",
            "0.000001",
        ],
        dir.path(),
    );
    assert_eq!(code, 3, "exit code 3 on a time limit: {err}");
    assert!(out.is_empty(), "{out}");
    let last = err.lines().last().unwrap_or("");
    assert!(
        last.starts_with(
            "netlyap: time limit reached: nothing certified; what the proofs established so far: "
        ),
        "{err}"
    );
    assert!(
        !dir.path().join("c.json").exists(),
        "no certificate on a time limit"
    );
    let files = |d: &std::path::Path| -> Vec<String> {
        std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n != "p.toml" && !n.starts_with('m'))
            .collect()
    };
    assert!(
        files(dir.path()).is_empty(),
        "no partial output files: {:?}",
        files(dir.path())
    );
    // A limit within the run: either the run finished in time (a certificate, exit 0) or it
    // stopped with the rounds proved so far named (exit 3, no certificate). Which one
    // depends on the machine's speed; each outcome is checked in full.
    for (k, limit) in ["0.05", "0.2"].iter().enumerate() {
        let out_name = format!("m{k}.json");
        let (code, _, err) = netlyap(
            &["certify", "p.toml", "-o", &out_name, "--time-limit", limit],
            dir.path(),
        );
        let written = dir.path().join(&out_name).exists();
        match code {
            0 => assert!(written, "exit 0 writes the certificate: {err}"),
            3 => {
                assert!(!written, "exit 3 writes nothing: {err}");
                let last = err.lines().last().unwrap_or("");
                let so_far = last
                    .strip_prefix("netlyap: time limit reached: nothing certified; what the proofs established so far: ")
                    .unwrap_or_else(|| panic!("{err}"));
                assert!(
                    so_far == "nothing" || so_far.contains("(C2) proved for"),
                    "the report names the rounds: {so_far}"
                );
            }
            _ => panic!("--time-limit {limit}: exit {code}: {err}"),
        }
    }
    assert!(
        files(dir.path()).is_empty(),
        "no temporary files left: {:?}",
        files(dir.path())
    );
    // A bad limit is bad input.
    let (code, _, err) = netlyap(&["certify", "p.toml", "--time-limit", "-1"], dir.path());
    assert_eq!(code, 2, "{err}");
    // bench reads the limit the same way (NaN and ∞ used to panic there).
    for bad in ["NaN", "inf", "-1"] {
        let (code, _, err) = netlyap(
            &["bench", "--cases", "mg3", "--time-limit", bad],
            dir.path(),
        );
        assert_eq!(code, 2, "bench --time-limit {bad}: {err}");
        assert!(
            err.contains("expected a positive number of seconds"),
            "bench --time-limit {bad}: {err}"
        );
    }
}

#[test]
fn simulate_keeps_the_trajectory_up_to_a_blow_up() {
    let dir = tempfile::tempdir().unwrap();
    // ẋ1 = x1² − x1 + u1 blows up in finite time from x1 = 3.
    std::fs::write(dir.path().join("p.toml"), two("x1^2 - x1 + u1", SINE)).unwrap();
    let (code, _, err) = netlyap(
        &[
            "simulate", "p.toml", "--x0", "3,0", "--t-end", "10", "-o", "sim.csv",
        ],
        dir.path(),
    );
    assert_eq!(code, 1, "a blow-up is a failed run: {err}");
    assert!(
        err.contains("sim.csv"),
        "the message names the partial file: {err}"
    );
    let csv = std::fs::read_to_string(dir.path().join("sim.csv")).expect("the partial CSV");
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(csv.lines().next(), Some("t,x1,x2"));
    assert!(
        rows.len() > 10,
        "the computed part is kept: {} rows",
        rows.len()
    );
    assert_eq!(rows[0], vec![0.0, 3.0, 0.0]);
    let last = rows.last().unwrap();
    // x1 grows towards the blow-up, which happens before t = 1 (x1 ≥ 3 gives ẋ1 ≥ x1²/2 − 1/2·…).
    assert!(last[0] < 10.0 && last[1] > 30.0, "last row {last:?}");
    assert!(rows.iter().all(|r| r.iter().all(|v| v.is_finite())));
    // A stable run writes the whole horizon and exits 0.
    std::fs::write(dir.path().join("q.toml"), two(STABLE, SINE)).unwrap();
    let (code, _, err) = netlyap(
        &[
            "simulate", "q.toml", "--x0", "1,-1", "--t-end", "5", "-o", "ok.csv",
        ],
        dir.path(),
    );
    assert_eq!(code, 0, "{err}");
    let ok = std::fs::read_to_string(dir.path().join("ok.csv")).unwrap();
    let t_last: f64 = ok
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!((t_last - 5.0).abs() < 1e-9, "ends at t_end, got {t_last}");
}

#[test]
fn linearize_prints_a_verdict_first_and_matrices_on_request() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("s.toml"), two(STABLE, SINE)).unwrap();
    std::fs::write(dir.path().join("u.toml"), two("x1 - x1^3 + u1", SINE)).unwrap();
    let (code, out, err) = netlyap(&["linearize", "s.toml"], dir.path());
    assert_eq!(code, 0, "{err}");
    let first = out.lines().next().unwrap();
    // A = [[-1 - g, g], [g, -2 - g]] with g = 1/2: eigenvalues -7/4 ± √5/4 · …; the largest
    // is (-4 + √2)/2 = -1.292893.
    assert!(
        first.contains("spectral abscissa max Re λ(A) = -1.292893"),
        "{first}"
    );
    assert!(first.contains(": locally exponentially stable"), "{first}");
    assert!(
        !out.contains("coupling Jacobian"),
        "no matrices unless asked: {out}"
    );
    let (code, out, err) = netlyap(&["linearize", "u.toml"], dir.path());
    assert_eq!(code, 0, "{err}");
    assert!(
        out.lines().next().unwrap().contains("NOT locally stable"),
        "{out}"
    );
    let (code, out, err) = netlyap(&["linearize", "s.toml", "--matrices"], dir.path());
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("coupling Jacobian M = dc/dy(0) (2x2)"),
        "{out}"
    );
    assert!(
        out.lines()
            .next()
            .unwrap()
            .contains("locally exponentially stable"),
        "{out}"
    );
}

#[test]
fn linearized_mode_warns_when_the_coupling_has_no_jacobian() {
    let dir = tempfile::tempdir().unwrap();
    // g·p·q has a zero Jacobian at the origin: the linearised model is uncoupled.
    std::fs::write(dir.path().join("p.toml"), two(STABLE, "g*p*q")).unwrap();
    let (code, _, err) = netlyap(
        &[
            "certify",
            "p.toml",
            "--mode",
            "linearized",
            "-o",
            "c.json",
            "--quiet",
        ],
        dir.path(),
    );
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("WARNING: M = 0: the certified (linearised) model has no coupling at all"),
        "{err}"
    );
    let v = netlyap_check::run(&dir.path().join("p.toml"), &dir.path().join("c.json"));
    let netlyap_check::Outcome::Valid { claim } = v else {
        panic!("{}{}", v.stdout(), v.stderr())
    };
    assert!(
        claim.contains("M is 0: the certified model has no coupling at all"),
        "{claim}"
    );
    // With the sine coupling, M ≠ 0: no warning.
    std::fs::write(dir.path().join("q.toml"), two(STABLE, SINE)).unwrap();
    let (code, _, err) = netlyap(
        &[
            "certify",
            "q.toml",
            "--mode",
            "linearized",
            "-o",
            "d.json",
            "--quiet",
        ],
        dir.path(),
    );
    assert_eq!(code, 0, "{err}");
    assert!(!err.contains("WARNING"), "{err}");
}

/// A margin design that clarabel ends on a numerical error is still proposed (the prover
/// decides) when nothing else is: a 50-node feeder in exact mode at box scale 2⁻¹⁰, where
/// clarabel reports a numerical error for the margin SDP on this machine and the
/// taylor2-aimed fallback has no positive margin, is certified by the margin design's last
/// iterate (before, "not proved"; docs/benchmarks.md: the same at N = 100 and 1000).
#[test]
fn a_margin_design_stopped_by_a_numerical_error_is_still_a_candidate() {
    let dir = tempfile::tempdir().unwrap();
    let gen = [
        "generate",
        "feeder",
        "--nodes",
        "50",
        "--seed",
        "1",
        "--topology",
        "radial",
        "-o",
        "f.toml",
    ];
    let (code, _, err) = netlyap(&gen, dir.path());
    assert_eq!(code, 0, "{err}");
    let (code, out, err) = netlyap(
        &[
            "certify",
            "f.toml",
            "--method",
            "quadratic",
            "--mode",
            "exact",
            "--scale-start",
            "0.0009765625",
            "--level-steps",
            "0",
            "-o",
            "c.json",
        ],
        dir.path(),
    );
    assert_eq!(code, 0, "{out}{err}");
    let line = err
        .lines()
        .find(|l| l.contains(" c2 at scale 0.0010,"))
        .unwrap_or_else(|| panic!("no (C2) round at 2^-10: {err}"));
    assert!(
        line.starts_with("netlyap: quadratic c2 at scale 0.0010,"),
        "the margin design is the candidate: {line}"
    );
    let (done, all) = line
        .rsplit_once("proved for ")
        .and_then(|(_, r)| r.trim_end_matches(" pieces").split_once('/'))
        .unwrap_or_else(|| panic!("{line}"));
    assert_eq!(done, all, "{line}");
    assert!(!err.contains("taylor2 c2 at"), "{err}");
    assert!(out.contains("VALID") || err.contains("VALID"), "{out}{err}");
}

/// `--scale-start S`: the box search begins at S (mg4 bounded proves s = 1/16, so that is the
/// run's one attempt, and the certificate's scale); S outside (0, 1], the neural methods and the
/// central baselines are refused with a message and exit code 2, before any work.
#[test]
fn scale_start_is_the_first_box_tried() {
    let dir = tempfile::tempdir().unwrap();
    let problem = concat!(env!("CARGO_MANIFEST_DIR"), "/certificates/mg4/problem.toml");
    let args = |extra: &[&'static str]| {
        let mut a = vec!["certify", problem, "--mode", "bounded", "-o", "c.json"];
        a.extend_from_slice(extra);
        a
    };
    let (code, out, err) = netlyap(
        &args(&["--scale-start", "0.0625", "--level-steps", "0", "--quiet"]),
        dir.path(),
    );
    assert_eq!(code, 0, "{out}{err}");
    let all = out + &err;
    assert!(
        all.contains("regions tried: scale 0.0625 ✓\n"),
        "one attempt, at the start scale: {all}"
    );
    let cert: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("c.json")).unwrap()).unwrap();
    assert_eq!(cert["scale"], "0.0625", "{}", cert["scale"]);
    for (extra, want) in [
        (
            &["--scale-start", "2"][..],
            "netlyap: --scale-start 2: expected a box scale in (0, 1]",
        ),
        (
            &["--scale-start", "0"][..],
            "netlyap: --scale-start 0: expected a box scale in (0, 1]",
        ),
        (
            &["--scale-start", "0.5", "--method", "dnl"][..],
            "netlyap: --scale-start: --method dnl starts from its warm start's scale",
        ),
        (
            &["--scale-start", "0.5", "--method", "ql"][..],
            "netlyap: --scale-start: --method ql certifies the whole domain",
        ),
    ] {
        let (code, out, err) = netlyap(&args(extra), dir.path());
        assert_eq!(code, 2, "{extra:?}: {out}{err}");
        assert!(err.starts_with(want), "{extra:?}: {err}");
    }
}
