//! docs/tutorial.md is true (issue 13): its files are written, its commands run in a fresh
//! directory, and each command's output is compared with the page, times in seconds masked.
//!
//! The page's conventions, which this test reads:
//! - a ```` ```toml ```` block whose first line is `# file: NAME` is written to NAME, whole;
//! - a ```` ```sh ```` block holds one command, `$ netlyap …` or `$ netlyap-check …`;
//! - the next block, ```` ```text ````, is what the command prints (stderr, then stdout), or the
//!   next paragraph says `(no output: exit code 0)`.
//!
//! Every command must exit 0, and every file a command names after `-o` must exist
//! afterwards. `NETLYAP_BLESS=1 cargo nextest run tutorial` rewrites the page's outputs
//! from a run instead of comparing (for a deliberate change of the output).

use std::path::Path;

use crate::common::{netlyap, repo};

/// One step of the page.
#[derive(Debug)]
enum Step {
    File {
        name: String,
        text: String,
    },
    Command {
        args: Vec<String>,
        expected: Option<(usize, usize)>,
    },
}

/// The steps, with the line range (start, end exclusive) of each expected-output block.
fn steps(lines: &[&str]) -> Vec<Step> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let l = lines[i].trim_end();
        if l == "```toml" || l == "```sh" {
            let start = i + 1;
            let mut end = start;
            while end < lines.len() && lines[end].trim_end() != "```" {
                end += 1;
            }
            assert!(
                end < lines.len(),
                "docs/tutorial.md:{}: unclosed block",
                i + 1
            );
            let body = &lines[start..end];
            if l == "```toml" {
                if let Some(name) = body.first().and_then(|f| f.strip_prefix("# file: ")) {
                    out.push(Step::File {
                        name: name.trim().to_string(),
                        text: body.join("\n") + "\n",
                    });
                }
            } else {
                assert_eq!(
                    body.len(),
                    1,
                    "docs/tutorial.md:{}: one command per block",
                    start + 1
                );
                let cmd = body[0].strip_prefix("$ ").unwrap_or_else(|| {
                    panic!("docs/tutorial.md:{}: a command starts with '$ '", start + 1)
                });
                let args: Vec<String> = cmd.split_whitespace().map(str::to_string).collect();
                // The expected output: the next non-blank line opens a text block or says
                // there is none.
                let mut j = end + 1;
                while j < lines.len() && lines[j].trim().is_empty() {
                    j += 1;
                }
                let expected = if j < lines.len() && lines[j].trim_end() == "```text" {
                    let s = j + 1;
                    let mut e = s;
                    while e < lines.len() && lines[e].trim_end() != "```" {
                        e += 1;
                    }
                    Some((s, e))
                } else {
                    assert!(
                        j < lines.len() && lines[j].starts_with("(no output: exit code 0)"),
                        "docs/tutorial.md:{}: a command is followed by a ```text block or '(no output: exit code 0)'",
                        end + 1
                    );
                    None
                };
                out.push(Step::Command { args, expected });
            }
            i = end + 1;
        } else {
            i += 1;
        }
    }
    out
}

/// Times in seconds (`0.52s`) masked as `<t>s`; trailing blanks dropped.
fn mask(text: &str) -> String {
    let mut out = String::new();
    for line in text.lines() {
        let c: Vec<char> = line.trim_end().chars().collect();
        let mut k = 0;
        while k < c.len() {
            let word_start = k == 0 || !c[k - 1].is_ascii_alphanumeric() && c[k - 1] != '.';
            if word_start && c[k].is_ascii_digit() {
                let mut e = k;
                while e < c.len() && c[e].is_ascii_digit() {
                    e += 1;
                }
                if e + 1 < c.len() && c[e] == '.' && c[e + 1].is_ascii_digit() {
                    let mut f = e + 1;
                    while f < c.len() && c[f].is_ascii_digit() {
                        f += 1;
                    }
                    let ends =
                        f + 1 == c.len() || f + 1 < c.len() && !c[f + 1].is_ascii_alphanumeric();
                    if f < c.len() && c[f] == 's' && ends {
                        out.push_str("<t>s");
                        k = f + 1;
                        continue;
                    }
                }
            }
            out.push(c[k]);
            k += 1;
        }
        out.push('\n');
    }
    out
}

#[test]
fn masking_hides_times_only() {
    assert_eq!(
        mask("synthesis 0.28s, proofs 12.5s; c 3.920e2, VALID in 0.00s  \nx1.5s 2.5 s"),
        "synthesis <t>s, proofs <t>s; c 3.920e2, VALID in <t>s\nx1.5s 2.5 s\n"
    );
}

/// Runs one command in `dir`; (exit code, stderr then stdout).
fn run(args: &[String], dir: &Path) -> (i32, String) {
    match args[0].as_str() {
        "netlyap" => {
            let a: Vec<&str> = args[1..].iter().map(String::as_str).collect();
            let (code, out, err) = netlyap(&a, dir);
            (code, err + &out)
        }
        "netlyap-check" => {
            // The checker's library entry point, which its binary prints unchanged.
            assert_eq!(args.len(), 3, "netlyap-check PROBLEM CERT");
            let v = netlyap_check::run(
                Path::new(&args[1]).to_path_buf().as_path(),
                &dir.join(&args[2]),
            );
            let code = match v {
                netlyap_check::Outcome::Valid { .. } => 0,
                netlyap_check::Outcome::Invalid(_) => 1,
                netlyap_check::Outcome::Malformed(_) => 2,
            };
            // Messages name the files as given on the command line.
            let text = (v.stderr() + &v.stdout()).replace(&format!("{}/", dir.display()), "");
            (code, text)
        }
        other => panic!("docs/tutorial.md: unknown program {other}"),
    }
}

#[test]
fn the_tutorial_is_true() {
    let path = repo("docs/tutorial.md");
    let page = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<&str> = page.lines().collect();
    let steps = steps(&lines);
    let commands = steps
        .iter()
        .filter(|s| matches!(s, Step::Command { .. }))
        .count();
    assert!(
        commands >= 6,
        "expected the tutorial's commands, found {steps:?}"
    );
    let bless = std::env::var_os("NETLYAP_BLESS").is_some();
    let dir = tempfile::tempdir().unwrap();
    let mut replaced: Vec<((usize, usize), String)> = Vec::new();
    let mut failures = Vec::new();
    for step in &steps {
        match step {
            Step::File { name, text } => std::fs::write(dir.path().join(name), text).unwrap(),
            Step::Command { args, expected } => {
                // The checker reads the problem relative to the directory too.
                let mut args = args.clone();
                if args[0] == "netlyap-check" {
                    args[1] = dir.path().join(&args[1]).display().to_string();
                }
                let (code, got) = run(&args, dir.path());
                let cmd = args.join(" ");
                assert_eq!(code, 0, "`{cmd}` exited {code}:\n{got}");
                for w in args.windows(2) {
                    if w[0] == "-o" {
                        assert!(
                            dir.path().join(&w[1]).exists(),
                            "`{cmd}` did not write {}",
                            w[1]
                        );
                    }
                }
                match expected {
                    None => {
                        if !got.trim().is_empty() {
                            failures.push(format!(
                                "`{cmd}`: the page says no output, it printed:\n{got}"
                            ));
                        }
                    }
                    Some((s, e)) => {
                        let want = lines[*s..*e].join("\n") + "\n";
                        if mask(&want) != mask(&got) {
                            failures.push(format!(
                                "`{cmd}` (docs/tutorial.md:{}):\n--- the page\n{}--- the run\n{}",
                                s + 1,
                                mask(&want),
                                mask(&got)
                            ));
                        }
                        replaced.push(((*s, *e), got));
                    }
                }
            }
        }
    }
    if bless {
        let mut out: Vec<String> = Vec::new();
        let mut i = 0;
        for ((s, e), got) in &replaced {
            out.extend(lines[i..*s].iter().map(|l| l.to_string()));
            out.extend(got.lines().map(|l| l.trim_end().to_string()));
            i = *e;
        }
        out.extend(lines[i..].iter().map(|l| l.to_string()));
        std::fs::write(&path, out.join("\n") + "\n").unwrap();
        return;
    }
    assert!(
        failures.is_empty(),
        "docs/tutorial.md does not match what the commands print (NETLYAP_BLESS=1 rewrites it):\n{}",
        failures.join("\n")
    );
}
