//! The branch-and-bound prover on queries with known answers (issue 3): known-true queries
//! are certified (with taylor2 at the origin), known-false ones refuted at a point where G
//! is provably negative, and limits give an honest Inconclusive.

use netlyap::model::expr::Pool;
use netlyap::sound::prover::{prove, prove_all, Entry, Method, ProverOptions, Verdict};
use netlyap::sound::query::{QBox, Query};
use num_bigint::BigInt;
use num_rational::BigRational;

fn q(n: i64, d: i64) -> BigRational {
    BigRational::new(BigInt::from(n), BigInt::from(d))
}

fn bx(b: &[(i64, i64, i64)]) -> QBox {
    b.iter().map(|&(l, h, d)| [q(l, d), q(h, d)]).collect()
}

/// G(x, y) = a x² + b y² + c x y + d·(x⁴ + sin(x)·y³) as a query.
fn query(a: i64, b: i64, c: i64, d: (i64, i64), bxs: QBox, strict: bool, taylor2: bool) -> Query {
    let mut p = Pool::new();
    let (x, y) = (p.var(0), p.var(1));
    let x2 = p.powi(x, 2);
    let y2 = p.powi(y, 2);
    let xy = p.mul(x, y);
    let (ca, cb, cc) = (p.int(a), p.int(b), p.int(c));
    let t1 = p.mul(ca, x2);
    let t2 = p.mul(cb, y2);
    let t3 = p.mul(cc, xy);
    let x4 = p.powi(x, 4);
    let sx = p.sin(x);
    let y3 = p.powi(y, 3);
    let s3 = p.mul(sx, y3);
    let h = p.add(x4, s3);
    let cd = p.constant(q(d.0, d.1));
    let t4 = p.mul(cd, h);
    let s = p.sum(&[t1, t2, t3, t4]);
    Query {
        label: "test".into(),
        pool: p,
        g: s,
        bx: bxs,
        strict,
        taylor2,
        names: vec!["x".into(), "y".into()],
        outside: None,
    }
}

#[test]
fn proves_a_true_query_with_the_origin_inside() {
    // 2x² + 2y² − xy + (1/10)(x⁴ + sin x·y³) ≥ 0 on [−1, 1]²: positive definite quadratic
    // part dominating the quartic remainder.
    let qy = query(
        2,
        2,
        -1,
        (1, 10),
        bx(&[(-1, 1, 1), (-1, 1, 1)]),
        false,
        true,
    );
    match prove(&qy, &ProverOptions::default()) {
        Verdict::Certified(t) => {
            let (_, _, taylor, _) = t.method_counts();
            assert!(
                taylor >= 1,
                "the leaves at the origin need taylor2: {:?}",
                t.to_wire()
            );
            // The tree is one complete preorder tree: #leaves = #splits + 1.
            let splits = t
                .entries
                .iter()
                .filter(|e| matches!(e, Entry::Split { .. }))
                .count();
            assert_eq!(t.leaves(), splits + 1);
        }
        v => panic!("expected a proof, got {v:?}"),
    }
}

#[test]
fn refutes_a_false_query_at_a_point_where_g_is_negative() {
    // x² + y² − 3xy is indefinite: negative along x = y.
    let qy = query(1, 1, -3, (0, 1), bx(&[(-1, 1, 1), (-1, 1, 1)]), false, true);
    match prove(&qy, &ProverOptions::default()) {
        Verdict::Refuted { point, value } => {
            assert!(value.hi() < 0.0);
            let (x, y) = (point[0], point[1]);
            assert!(x * x + y * y - 3.0 * x * y < 0.0, "{point:?}");
        }
        v => panic!("expected a refutation, got {v:?}"),
    }
}

#[test]
fn strict_queries_never_use_taylor2_and_need_a_positive_bound() {
    // x² + y² + 1 > 0 (strict) on a box away from nothing in particular.
    let mut qy = query(1, 1, 0, (0, 1), bx(&[(-1, 1, 1), (-1, 1, 1)]), true, false);
    let one = qy.pool.one();
    qy.g = qy.pool.add(qy.g, one);
    let Verdict::Certified(t) = prove(&qy, &ProverOptions::default()) else {
        panic!("x² + y² + 1 > 0")
    };
    assert!(t.entries.iter().all(|e| !matches!(
        e,
        Entry::Leaf(Method::Taylor2) | Entry::Leaf(Method::HullTaylor2)
    )));
    // x² + y² > 0 is false at the origin: strict queries are refuted there (G(0) = 0 is not > 0).
    let qy = query(1, 1, 0, (0, 1), bx(&[(-1, 1, 1), (-1, 1, 1)]), true, false);
    assert!(!prove(&qy, &ProverOptions::default()).is_certified());
}

#[test]
fn limits_give_inconclusive_with_the_unproved_leaves() {
    // True but hard without taylor2 at the origin: natural/centered cannot prove a leaf
    // containing the origin where G(0) = 0.
    let qy = query(
        2,
        2,
        -1,
        (0, 1),
        bx(&[(-1, 1, 1), (-1, 1, 1)]),
        false,
        false,
    );
    let opts = ProverOptions {
        max_leaves: 200,
        max_depth: 12,
        ..ProverOptions::default()
    };
    match prove(&qy, &opts) {
        Verdict::Inconclusive { unproved, .. } => {
            assert!(!unproved.is_empty());
            // The origin is in an unproved leaf.
            assert!(unproved
                .iter()
                .any(|(b, _)| b.iter().all(|[l, h]| *l <= 0.0 && 0.0 <= *h)));
        }
        v => panic!("expected inconclusive, got {v:?}"),
    }
}

#[test]
fn parallel_proofs_are_deterministic_and_in_input_order() {
    let qs: Vec<Query> = (1..6)
        .map(|k| {
            query(
                k + 1,
                2,
                -1,
                (1, 10 * k),
                bx(&[(-1, 1, 1), (-1, 1, 2)]),
                false,
                true,
            )
        })
        .collect();
    let a = prove_all(&qs, &ProverOptions::default());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let b = pool.install(|| prove_all(&qs, &ProverOptions::default()));
    for (x, y) in a.iter().zip(&b) {
        match (x, y) {
            (Verdict::Certified(s), Verdict::Certified(t)) => assert_eq!(s.to_wire(), t.to_wire()),
            _ => panic!("{x:?} / {y:?}"),
        }
    }
}

#[test]
fn neural_storage_vanishes_with_its_gradient_at_the_origin_exactly() {
    use netlyap::sound::storage::Storage;
    let w1 = vec![
        vec![q(1, 2), q(-3, 4)],
        vec![q(2, 1), q(1, 8)],
        vec![q(-1, 3), q(5, 7)],
    ];
    let w2 = vec![vec![q(1, 1), q(-1, 2), q(1, 4)]];
    let p = vec![vec![q(1, 10), q(0, 1)], vec![q(0, 1), q(1, 10)]];
    let s = Storage::Neural { w1, w2, p };
    let mut pool = Pool::new();
    let x = [pool.var(0), pool.var(1)];
    let v = s.value_expr(&mut pool, &x);
    assert_eq!(pool.exact_at_origin(v).unwrap(), q(0, 1));
    for k in 0..2 {
        let d = pool.deriv(v, k);
        assert_eq!(pool.exact_at_origin(d).unwrap(), q(0, 1), "dV/dx{k}(0)");
    }
    // And the expression agrees with the direct f64 evaluation.
    let pt = [0.3, -0.7];
    assert!((pool.eval_f64(v, &pt) - s.eval_f64(&pt)).abs() < 1e-12);
}
