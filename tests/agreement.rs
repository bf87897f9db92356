//! The producer and the checker agree by construction (issue 12, item 7): on random small
//! networks whose coupling terms read the node's own output as well as the neighbour's
//! (the self-reading terms that once made them disagree), every certificate the producer
//! makes is accepted by the independent checker as it is — without the repair of a single
//! leaf (the repair stage would otherwise hide a disagreement).

use netlyap::certify::{self, CertifyOptions};
use netlyap::methods::quadratic::Quadratic;
use netlyap::model::problem::Problem;

/// Two nodes with states (x1, y1) and (x2, y2): a damped oscillator each, coupled by
/// m·a·b terms with a the node's own first state and b the neighbour's second.
fn problem(d: [u8; 2], k: [u8; 2], m: i8, cubic: u8) -> String {
    let mut s = String::from("format = \"netlyap-problem/1\"\nname = \"agree\"\n[parameters]\n");
    s += &format!("m = \"{}/10\"\nc = \"{}/10\"\n", m, cubic);
    for i in 1..=2 {
        let j = 3 - i;
        s += &format!(
            "[[node]]\nname = \"n{i}\"\nstates = [\"x{i}\", \"y{i}\"]\ninputs = [\"u{i}\"]\noutputs = [\"p{i}\", \"q{i}\"]\n[node.dynamics]\nx{i} = \"y{i}\"\ny{i} = \"-{k}*x{i} - {d}/2*y{i} - c*x{i}^3 + u{i}\"\n[node.output]\np{i} = \"x{i}\"\nq{i} = \"y{i}\"\n[node.domain]\nx{i} = [\"-1\", \"1\"]\ny{i} = [\"-1\", \"1\"]\n",
            k = 1 + k[i - 1],
            d = 1 + d[i - 1],
        );
        s += &format!(
            "[[coupling]]\nname = \"c{i}{j}\"\nfeeds = \"n{i}.u{i}\"\nF = \"m*a*b\"\nargs = [ {{ name = \"a\", output = \"n{i}.p{i}\" }}, {{ name = \"b\", output = \"n{j}.q{j}\" }} ]\n"
        );
    }
    s
}

/// Random networks (a fixed pseudo-random family, so the test is the same in every run).
#[test]
fn the_checker_accepts_every_producer_leaf_as_it_is() {
    let mut rng = 0x2545_f491_4f6c_dd1d_u64;
    let mut next = |n: u64| {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng % n
    };
    let mut certified = 0;
    let mut tried = Vec::new();
    for _ in 0..5 {
        let d = [next(3) as u8, next(3) as u8];
        let k = [next(3) as u8, next(3) as u8];
        let m = next(11) as i8 - 5;
        let cubic = next(3) as u8;
        let text = problem(d, k, m, cubic);
        let p = Problem::from_str(&text, "agree.toml").unwrap();
        let method = Quadratic {
            samples: 120,
            scale_steps: 1,
            level_steps: 1,
            min_scale: 1.0 / 8.0,
            ..Quadratic::default()
        };
        tried.push(format!("d {d:?} k {k:?} m {m} c {cubic}"));
        // Not proved is an honest outcome; a certificate must pass the checker untouched.
        let Ok(c) = certify::run(&p, &method, &CertifyOptions::default()) else {
            continue;
        };
        assert_eq!(
            c.report.repairs,
            0,
            "{}: the checker refuted a producer leaf",
            tried.last().unwrap()
        );
        assert!(c.report.self_check.is_none(), "{:?}", c.report.self_check);
        let v = netlyap_check::check_bytes(
            "agree.toml",
            text.as_bytes(),
            "cert.json",
            c.cert.to_json().as_bytes(),
        );
        assert_eq!(v.exit_code(), 0, "{}{}", v.stdout(), v.stderr());
        certified += 1;
    }
    assert!(
        certified >= 2,
        "only {certified} of {tried:?} certified: the test would prove little"
    );
}
