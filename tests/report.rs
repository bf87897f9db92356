//! `netlyap report` (issue 9): every certified region drawn in docs/results/ is a committed
//! certificate that the independent checker accepts, every figure the pages show exists, and
//! the command itself runs end to end on a small budget and refuses bad input.

use netlyap_check::{run, Outcome};

use crate::common::{netlyap, repo};

/// The backticked paths of a "Regions drawn from:" line.
fn drawn(line: &str) -> Vec<String> {
    line.split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect()
}

/// The targets of the Markdown links and images of a page that are local files.
fn local_links(md: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = md;
    while let Some(k) = rest.find("](") {
        rest = &rest[k + 2..];
        if let Some(e) = rest.find(')') {
            let t = &rest[..e];
            if !t.contains("://") && !t.starts_with('#') {
                out.push(t.to_string());
            }
            rest = &rest[e..];
        }
    }
    out
}

#[test]
fn every_drawn_region_is_a_committed_valid_certificate() {
    for case in ["mg3", "mg4", "ieee123"] {
        let page = repo(&format!("docs/results/{case}.md"));
        let md = std::fs::read_to_string(&page)
            .unwrap_or_else(|e| panic!("{}: {e} (run `netlyap report {case}`)", page.display()));
        assert!(
            md.contains(&format!("netlyap report {case}")),
            "{case}.md is not the command's page"
        );
        let lines: Vec<&str> = md
            .lines()
            .filter(|l| l.starts_with("Regions drawn from:"))
            .collect();
        assert!(!lines.is_empty(), "{case}.md draws no region");
        let mut n = 0;
        for l in lines {
            let certs = drawn(l);
            assert!(!certs.is_empty(), "{case}.md: `{l}` names no certificate");
            for c in certs {
                let cert = repo(&c);
                let problem = cert.parent().unwrap().join("problem.toml");
                assert!(cert.exists(), "{case}.md draws {c}, which is not committed");
                let v = run(&problem, &cert);
                assert!(
                    matches!(v, Outcome::Valid { .. }),
                    "{case}.md draws {c}, which the checker rejects: {}{}",
                    v.stdout(),
                    v.stderr()
                );
                n += 1;
            }
        }
        assert!(n >= 2, "{case}.md draws {n} regions");
        for link in local_links(&md) {
            assert!(
                repo("docs/results").join(&link).exists(),
                "{case}.md links {link}, which does not exist"
            );
        }
    }
}

#[test]
fn report_runs_end_to_end_and_reproduces_the_committed_certificates() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let (code, _, err) = netlyap(
        &[
            "report",
            "mg3",
            "--methods",
            "ql,quadratic",
            "--time-limit",
            "60",
            "--basin",
            "20",
            "--grid",
            "12",
            "--out-dir",
            out.to_str().unwrap(),
            "--certs",
            repo("certificates/mg3").to_str().unwrap(),
        ],
        dir.path(),
    );
    assert_eq!(code, 0, "{err}");
    let md = std::fs::read_to_string(out.join("mg3.md")).unwrap();
    for (row, file) in [
        (
            "| QUADRATIC | linearised (paper) | yes |",
            "quadratic-linearized",
        ),
        ("| QL | linearised (paper) | yes |", "ql-linearized"),
        ("| QUADRATIC | true network | yes |", "quadratic"),
        ("| QL | true network | yes |", "ql"),
    ] {
        let line = md
            .lines()
            .find(|l| l.starts_with(row))
            .unwrap_or_else(|| panic!("no row `{row}` in\n{md}"));
        assert!(
            line.contains(&format!(
                "`{file}.cert.json`: VALID, reproduced byte for byte"
            )),
            "{line}"
        );
    }
    assert!(md.contains("*(i) the RoAs of DNCL and DNL"), "{md}");
    for f in ["mg3-regions-exact", "mg3-regions-linearized"] {
        for ext in ["svg", "png"] {
            let p = out.join(format!("{f}.{ext}"));
            assert!(
                std::fs::metadata(&p)
                    .map(|m| m.len() > 1000)
                    .unwrap_or(false),
                "{}",
                p.display()
            );
        }
    }
    // Without DNL and DNCL there is no Fig. 3.
    assert!(!out.join("mg3-lyapunov.svg").exists());
}

#[test]
fn report_refuses_bad_input_with_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let (code, _, err) = netlyap(&["report", "mg9"], dir.path());
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("unknown case `mg9`"), "{err}");
    let (code, _, err) = netlyap(&["report", "mg3", "--methods", "lyap"], dir.path());
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--methods: unknown method `lyap`"), "{err}");
    // The committed certificates of another case are refused by their problem file.
    let (code, _, err) = netlyap(
        &[
            "report",
            "mg3",
            "--certs",
            repo("certificates/mg4").to_str().unwrap(),
        ],
        dir.path(),
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("differs from the built-in case mg3"), "{err}");
    assert!(
        !dir.path().join("docs").exists(),
        "nothing is written on bad input"
    );
}
