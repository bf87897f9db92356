//! The committed fuzz corpus on stable (issue 5): every file under fuzz/corpus/<target>/
//! runs through exactly the body of its fuzz target (fuzz/fuzz_targets/cases.rs, included
//! here), so a regression found by fuzzing and committed as a seed is a test failure
//! without cargo-fuzz. Each target must have a committed corpus.

use crate::oracle;

#[path = "../fuzz/fuzz_targets/cases.rs"]
mod cases;

use std::panic::{catch_unwind, AssertUnwindSafe};

use crate::common::repo;

type Body = fn(&[u8]);

const TARGETS: [(&str, Body); 4] = [
    ("problem_parser", cases::problem_parser),
    ("interval_ops", cases::interval_ops),
    ("check_bytes", cases::check_bytes),
    ("check_mutate", cases::check_mutate),
];

fn corpus(target: &str) -> Vec<std::path::PathBuf> {
    let dir = repo(&format!("fuzz/corpus/{target}"));
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
}

#[test]
fn every_fuzz_target_has_a_committed_corpus() {
    let manifest = std::fs::read_to_string(repo("fuzz/Cargo.toml")).unwrap();
    let bins: Vec<&str> = manifest
        .lines()
        .filter_map(|l| l.strip_prefix("name = \""))
        .filter_map(|l| l.strip_suffix('"'))
        .filter(|n| *n != "netlyap-fuzz")
        .collect();
    let mut names: Vec<&str> = TARGETS.iter().map(|t| t.0).collect();
    names.sort_unstable();
    let mut b = bins.clone();
    b.sort_unstable();
    assert_eq!(b, names, "fuzz/Cargo.toml targets and the replayed ones");
    for t in bins {
        assert!(corpus(t).len() >= 3, "fuzz/corpus/{t}: a few seeds");
    }
}

#[test]
fn committed_fuzz_corpus_replays_without_a_panic() {
    let mut failed = Vec::new();
    let mut n = 0;
    for (target, body) in TARGETS {
        for f in corpus(target) {
            let data = std::fs::read(&f).unwrap();
            n += 1;
            if let Err(e) = catch_unwind(AssertUnwindSafe(|| body(&data))) {
                let msg = e
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()));
                failed.push(format!(
                    "{target}/{}: {}",
                    f.file_name().unwrap().to_string_lossy(),
                    msg.unwrap_or_default()
                ));
            }
        }
    }
    assert!(
        failed.is_empty(),
        "{n} corpus files, failures:\n{}",
        failed.join("\n")
    );
}

/// The structure-aware harness is not vacuous: its seeds apply mutations, the unmutated
/// seeds are VALID, and the oracle classifies at least one seed as must-reject, which the
/// checker rejects.
#[test]
fn check_mutate_seeds_exercise_the_oracle() {
    let mut must_reject = 0;
    for f in corpus("check_mutate") {
        let data = std::fs::read(&f).unwrap();
        let (which, c, steps) = cases::mutate(&data).expect("a seed selects a certificate");
        let p = oracle::Prob::parse(std::str::from_utf8(cases::PROBLEM).unwrap()).unwrap();
        let verdict = oracle::judge(&p, &c, None);
        let out = netlyap_check::check_bytes(
            "problem.toml",
            cases::PROBLEM,
            "cert.json",
            &serde_json::to_vec(&c).unwrap(),
        );
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        if steps.is_empty() {
            assert_eq!(
                (verdict.clone(), out.exit_code()),
                (Ok(()), 0),
                "{name}: {}",
                cases::CERTS_NAMES[which]
            );
        }
        if verdict.is_err() {
            must_reject += 1;
            assert_ne!(out.exit_code(), 0, "{name}: {verdict:?} {steps:?}");
        }
    }
    assert!(must_reject >= 3, "{must_reject} must-reject seeds");
}
