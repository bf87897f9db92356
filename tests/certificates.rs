//! Committed certificates against the independent checker (issue 3): every certificate under
//! certificates/<case>/ is VALID and its claim names the right model; every golden invalid
//! certificate under certificates/invalid/ is rejected with exactly its expected message.

use std::path::Path;

use netlyap_check::{run, Outcome};

use crate::common::repo;

fn certificates() -> Vec<(std::path::PathBuf, std::path::PathBuf)> {
    let mut out = Vec::new();
    // Every case directory (certificates/invalid/ holds the golden invalid ones).
    let mut cases: Vec<_> = std::fs::read_dir(repo("certificates"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir() && !p.ends_with("invalid"))
        .collect();
    cases.sort();
    for dir in cases {
        let mut certs: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.to_string_lossy().ends_with(".cert.json"))
            .collect();
        certs.sort();
        for c in certs {
            out.push((dir.join("problem.toml"), c));
        }
    }
    out
}

#[test]
fn every_committed_certificate_is_valid() {
    let certs = certificates();
    assert!(
        certs.len() >= 10,
        "expected the committed certificates, found {certs:?}"
    );
    for (problem, cert) in certs {
        let v = run(&problem, &cert);
        let Outcome::Valid { claim } = &v else {
            panic!("{}: {}{}", cert.display(), v.stdout(), v.stderr());
        };
        let name = cert.file_name().unwrap().to_string_lossy().into_owned();
        if name.contains("linearized") {
            assert!(
                claim.contains("ONLY about the network with linearised coupling"),
                "{name}: {claim}"
            );
        } else {
            assert!(claim.contains("true nonlinear network"), "{name}: {claim}");
        }
        assert!(claim.contains("region of attraction"), "{name}: {claim}");
    }
}

#[test]
fn golden_invalid_certificates_are_rejected_with_their_messages() {
    let dir = repo("certificates/invalid");
    let problem = repo("certificates/mg4/problem.toml");
    let mut n = 0;
    let mut entries: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for cert in entries
        .iter()
        .filter(|p| p.to_string_lossy().ends_with(".cert.json"))
    {
        let stem = cert
            .to_string_lossy()
            .trim_end_matches(".cert.json")
            .to_string();
        let expected = std::fs::read_to_string(format!("{stem}.expected")).unwrap();
        // The rounded-* defects are about a certificate of the 20-microgrid feeder, whose
        // network LMI is proved by the rounded elimination (certificates/invalid/make.py).
        let v = match stem.rsplit('/').next() {
            Some(s) if s.starts_with("rounded-") => {
                run(&repo("certificates/feeder20/problem.toml"), cert)
            }
            // The cnl-* defects are about mg3's CNL certificate (a neural central one), the
            // linearized-* ones about mg3's linearized certificate (a sparse M).
            Some(s) if s.starts_with("cnl-") || s.starts_with("linearized-") => {
                run(&repo("certificates/mg3/problem.toml"), cert)
            }
            _ => run(&problem, cert),
        };
        assert_eq!(
            v.exit_code(),
            1,
            "{}: {}{}",
            cert.display(),
            v.stdout(),
            v.stderr()
        );
        assert_eq!(v.stdout(), expected, "{}", cert.display());
        n += 1;
    }
    assert_eq!(
        n, 17,
        "one golden certificate per defect of issue 3, two for format 2 (issue 11), two central and two neural central (issue 9), two rounded LMI eliminations and one sparse M (issue 10)"
    );
}

#[test]
fn a_valid_verdict_ends_with_the_valid_line() {
    let (problem, cert) = certificates().remove(0);
    let v = run(Path::new(&problem), Path::new(&cert));
    assert_eq!(v.exit_code(), 0);
    assert_eq!(v.stdout().lines().last(), Some("VALID"));
    assert!(
        v.stdout().contains("sha256"),
        "the claim names the problem hash"
    );
}
