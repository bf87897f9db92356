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
        basis: None,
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

/// True on [−1, 1]², but hard without taylor2 at the origin: natural/centered cannot prove a
/// leaf containing the origin, where G(0) = 0.
fn hard_at_the_origin(taylor2: bool) -> Query {
    query(
        2,
        2,
        -1,
        (0, 1),
        bx(&[(-1, 1, 1), (-1, 1, 1)]),
        false,
        taylor2,
    )
}

#[test]
fn limits_give_inconclusive_with_the_unproved_leaves() {
    let qy = hard_at_the_origin(false);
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
fn a_passed_deadline_stops_before_the_symbolic_work() {
    // With taylor2 the compilation builds the symbolic Hessian, which for a network-wide
    // query takes minutes (QL at N = 100): a passed deadline must end it, not the search.
    for taylor2 in [false, true] {
        let qy = hard_at_the_origin(taylor2);
        let opts = ProverOptions {
            deadline: Some(std::time::Instant::now()),
            ..ProverOptions::default()
        };
        match prove(&qy, &opts) {
            Verdict::Inconclusive { unproved, reason } => {
                assert_eq!(reason, "time limit reached");
                assert_eq!(unproved.len(), 1, "taylor2 {taylor2}");
                assert_eq!(unproved[0].0, vec![[-1.0, 1.0], [-1.0, 1.0]]);
            }
            v => panic!("expected inconclusive, got {v:?}"),
        }
        // With taylor2 the same query proves without the deadline (without it, it cannot:
        // the test above).
        if taylor2 {
            assert!(matches!(
                prove(&qy, &ProverOptions::default()),
                Verdict::Certified(_)
            ));
        }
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

/// A one-variable query G(x) on `b`.
fn query1(p: Pool, g: netlyap::model::expr::Id, b: QBox) -> Query {
    Query {
        label: "test".into(),
        pool: p,
        g,
        bx: b,
        strict: false,
        taylor2: true,
        names: vec!["x".into()],
        outside: None,
        basis: None,
    }
}

#[test]
fn an_undefined_value_proves_nothing_issue_12() {
    // G = x²·(1/(x − 1/2))⁰ is x² wherever it is defined, but it has a pole at x = 1/2
    // inside the box: no leaf containing 1/2 may be proved, so the query is not certified.
    let mut p = Pool::new();
    let x = p.var(0);
    let h = p.constant(q(1, 2));
    let d = p.sub(x, h);
    let one = p.one();
    let r = p.div(one, d);
    let r0 = p.powi(r, 0);
    let x2 = p.powi(x, 2);
    let g = p.mul(x2, r0);
    assert!(p.is_partial(g), "the power 0 of a partial node is partial");
    let qy = query1(p, g, bx(&[(-1, 1, 1)]));
    let opts = ProverOptions {
        max_leaves: 2000,
        max_depth: 30,
        ..ProverOptions::default()
    };
    assert!(!prove(&qy, &opts).is_certified());
    // 0·√(x − 2) is undefined on all of [−1, 1]: G = x² + 0·√(x − 2) proves nothing.
    let mut p = Pool::new();
    let x = p.var(0);
    let two = p.int(2);
    let a = p.sub(x, two);
    let s = p.sqrt(a);
    let z = p.zero();
    let zs = p.mul(z, s);
    let x2 = p.powi(x, 2);
    let g = p.add(x2, zs);
    let qy = query1(p, g, bx(&[(-1, 1, 1)]));
    assert!(!prove(&qy, &opts).is_certified());
    // The same without the undefined part is proved.
    let mut p = Pool::new();
    let x = p.var(0);
    let g = p.powi(x, 2);
    assert!(prove(&query1(p, g, bx(&[(-1, 1, 1)])), &opts).is_certified());
}

#[test]
fn outside_leaves_skip_what_the_level_set_excludes() {
    // G = 1 − x² is negative beyond |x| = 1, but with S = x² and c = 1/2 the condition is
    // needed only on |x| ≤ 0.71: the query on [−2, 2] is proved with `outside` leaves, and
    // every leaf that is not `O` lies inside |x| ≤ 1, where G ≥ 0.
    use netlyap::sound::query::Outside;
    let mut p = Pool::new();
    let x = p.var(0);
    let x2 = p.powi(x, 2);
    let one = p.one();
    let g = p.sub(one, x2);
    let mut qy = query1(p, g, bx(&[(-2, 2, 1)]));
    qy.taylor2 = false;
    qy.outside = Some(Outside {
        s: x2,
        level: q(1, 2),
    });
    let Verdict::Certified(t) = prove(&qy, &ProverOptions::default()) else {
        panic!("expected a proof with outside leaves")
    };
    let (.., outside) = t.method_counts();
    assert!(outside >= 2, "{:?}", t.to_wire());
    // Without them the query is false.
    qy.outside = None;
    assert!(!prove(&qy, &ProverOptions::default()).is_certified());
}

#[test]
fn a_basis_proves_badly_conditioned_leaves_that_taylor2_cannot() {
    // G(x, y) = 100(x + y)² + (x − y)² + 30(x + y)²·x: at the origin the Hessian has
    // eigenvalues 400 and 4; over a box of half-width 1/8 its entries vary by ±45 (the
    // cubic term), more than λ_min = 4, so the plain taylor2 test fails on the root box, while
    // in the eigenbasis the variation lies along (x + y) where the curvature is 400.
    let mut p = Pool::new();
    let (x, y) = (p.var(0), p.var(1));
    let s = p.add(x, y);
    let d = p.sub(x, y);
    let s2 = p.powi(s, 2);
    let d2 = p.powi(d, 2);
    let c100 = p.int(100);
    let c30 = p.int(30);
    let a = p.mul(c100, s2);
    let s2x = p.mul(s2, x);
    let b = p.mul(c30, s2x);
    let g = p.sum(&[a, d2, b]);
    let mk = |pool: &Pool, basis| Query {
        label: "test".into(),
        pool: pool.clone(),
        g,
        bx: bx(&[(-1, 1, 8), (-1, 1, 8)]),
        strict: false,
        taylor2: true,
        names: vec!["x".into(), "y".into()],
        outside: None,
        basis,
    };
    let one_leaf = ProverOptions {
        max_leaves: 1,
        max_depth: 0,
        ..ProverOptions::default()
    };
    assert!(!prove(&mk(&p, None), &one_leaf).is_certified());
    let basis = netlyap::sound::query::choose_basis(&mk(&p, None)).expect("badly conditioned");
    match prove(&mk(&p, Some(basis)), &one_leaf) {
        Verdict::Certified(t) => assert_eq!(t.to_wire(), vec!["TB".to_string()]),
        v => panic!("expected one TB leaf, got {v:?}"),
    }
}

/// The taylor2 margin (`taylor_margin`, 2⁻ᵏ of δ over the checker's test): G = x² − x⁴/3 on
/// [−7/10, 7/10] has the Hessian 2 − 4x² ∈ [1/25, 2], so Hc − δ = 1/25 with δ = 49/50: a
/// one-leaf proof holds with the default margin (δ/2²⁰) and not with the repair's (δ/16).
#[test]
fn the_taylor2_margin_is_a_stated_margin_on_delta() {
    let mut p = Pool::new();
    let x = p.var(0);
    let x2 = p.powi(x, 2);
    let x4 = p.powi(x, 4);
    let third = p.constant(q(1, 3));
    let t = p.mul(third, x4);
    let g = p.sub(x2, t);
    let query = Query {
        label: "test".into(),
        pool: p,
        g,
        bx: bx(&[(-7, 7, 10)]),
        strict: false,
        taylor2: true,
        names: vec!["x".into()],
        outside: None,
        basis: None,
    };
    let one_leaf = |k: u32| ProverOptions {
        max_leaves: 1,
        max_depth: 0,
        taylor_margin: k,
        ..ProverOptions::default()
    };
    match prove(&query, &one_leaf(20)) {
        Verdict::Certified(t) => assert_eq!(t.to_wire(), vec!["T".to_string()]),
        v => panic!("expected one T leaf, got {v:?}"),
    }
    assert!(!prove(&query, &one_leaf(4)).is_certified());
    // With room to split, the larger margin still proves it, with more leaves.
    match prove(
        &query,
        &ProverOptions {
            taylor_margin: 4,
            ..ProverOptions::default()
        },
    ) {
        Verdict::Certified(t) => assert!(t.to_wire().len() > 1),
        v => panic!("expected a proof, got {v:?}"),
    }
}

/// A set `cancel` flag ends a proof that would otherwise succeed: Inconclusive,
/// "cancelled" (the region search's rounds that have already failed stop early, and what
/// they return is not a proof). G = x·x − x + 1/2 = (x − 1/2)² + 1/4 needs splits on [−3, 3]
/// (x·x's natural enclosure there is [−9, 9]), and the flag is read before the first. The
/// same query proves without the flag, and with the flag present but not set.
#[test]
fn a_cancelled_proof_is_inconclusive_and_an_unset_flag_changes_nothing() {
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;
    let mut p = Pool::new();
    let x = p.var(0);
    let xx = p.mul(x, x);
    let half = p.constant(q(1, 2));
    let d = p.sub(xx, x);
    let g = p.add(d, half);
    let query = Query {
        label: "test".into(),
        pool: p,
        g,
        bx: bx(&[(-3, 3, 1)]),
        strict: false,
        taylor2: false,
        names: vec!["x".into()],
        outside: None,
        basis: None,
    };
    let plain = prove(&query, &ProverOptions::default());
    match &plain {
        Verdict::Certified(t) => assert!(t.to_wire().len() > 1, "proved without a split"),
        v => panic!("expected a proof, got {v:?}"),
    }
    let flag = Arc::new(AtomicBool::new(false));
    let with = |f: &Arc<AtomicBool>| ProverOptions {
        cancel: Some(f.clone()),
        ..ProverOptions::default()
    };
    match (prove(&query, &with(&flag)), &plain) {
        (Verdict::Certified(a), Verdict::Certified(b)) => assert_eq!(a, *b),
        (v, _) => panic!("an unset flag changed the verdict: {v:?}"),
    }
    flag.store(true, std::sync::atomic::Ordering::Relaxed);
    match prove(&query, &with(&flag)) {
        Verdict::Inconclusive { reason, .. } => assert_eq!(reason, "cancelled"),
        v => panic!("expected a cancelled proof, got {v:?}"),
    }
}
