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

/// The producer's rounded elimination (`lmi.frac_bits`) computes what the independent
/// oracle's dense reading of certificates/README.md ("Rounded elimination") computes, on
/// random sparse symmetric matrices, and its positive pivots are a proof: exact LDLᵀ finds
/// the matrix positive definite too.
mod rounded {
    use crate::oracle;
    use netlyap::sound::exact::{check_positive_definite, rounded_pivots, PdError};
    use num_bigint::BigInt;
    use num_rational::BigRational;
    use num_traits::Signed;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn rounded_pivots_match_the_oracle_and_prove_positive_definiteness(
            n in 1usize..7,
            vals in prop::collection::vec(-9i64..10, 49),
            mask in prop::collection::vec(any::<bool>(), 49),
            den in 1i64..6,
            boost in 0i64..25,
            bits in 1u32..16,
            rot in 0usize..7,
        ) {
            let mut a = vec![vec![BigRational::from_integer(BigInt::from(0)); n]; n];
            for i in 0..n {
                for j in 0..=i {
                    let mut v = BigRational::new(BigInt::from(vals[i * 7 + j] * i64::from(i == j || mask[i * 7 + j])), BigInt::from(den));
                    if i == j {
                        v += BigRational::from_integer(BigInt::from(boost));
                    }
                    a[i][j] = v.clone();
                    a[j][i] = v;
                }
            }
            let order: Vec<usize> = (0..n).map(|k| (k + rot) % n).collect();
            let want = oracle::rounded_ldlt(&a, &order, bits).expect("order indexes A");
            match rounded_pivots(&a, &order, bits) {
                Ok(p) => {
                    prop_assert!(check_positive_definite(&a, &order).is_ok());
                    prop_assert_eq!(p, want);
                }
                Err(PdError::NotPositiveDefinite { position, pivot, .. }) => {
                    prop_assert_eq!(position + 1, want.len());
                    prop_assert_eq!(&pivot, want.last().unwrap());
                    prop_assert!(!pivot.is_positive());
                }
                Err(e) => prop_assert!(false, "{:?}", e),
            }
        }
    }
}
