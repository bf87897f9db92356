use super::*;
use std::time::Instant;

fn opts() -> SolveOptions {
    SolveOptions::default()
}

fn min_eig(m: &DMatrix<f64>) -> f64 {
    let s = (m + m.transpose()) * 0.5;
    s.symmetric_eigenvalues().min()
}

fn max_eig(m: &DMatrix<f64>) -> f64 {
    let s = (m + m.transpose()) * 0.5;
    s.symmetric_eigenvalues().max()
}

fn c(v: f64) -> AffExpr {
    AffExpr::constant(v)
}

#[test]
fn svec_layout() {
    // Upper triangle, column-major.
    let order: Vec<(usize, usize)> = (0..3).flat_map(|j| (0..=j).map(move |i| (i, j))).collect();
    for (k, &(i, j)) in order.iter().enumerate() {
        assert_eq!(svec_index(i, j), k);
        assert_eq!(svec_index(j, i), k);
    }
}

/// (a) min t s.t. [[t, 1], [1, t]] ⪰ 0 → t = 1 (tests the √2 off-diagonal scaling).
#[test]
fn a_two_by_two_lmi() {
    let mut sdp = Sdp::new();
    let t = sdp.var();
    let m = AffMat::from_rows(vec![vec![t.into(), c(1.0)], vec![c(1.0), t.into()]]).unwrap();
    sdp.psd(&m).unwrap();
    sdp.minimize(t).unwrap();
    let sol = sdp.solve(&opts());
    assert_eq!(sol.status, SdpStatus::Solved);
    assert!(
        (sol.var_value(t) - 1.0).abs() < 1e-7,
        "{}",
        sol.var_value(t)
    );
    assert!((sol.primal_obj - 1.0).abs() < 1e-7);
    assert!((sol.dual_obj - 1.0).abs() < 1e-7);
}

/// (b) Lyapunov: P ⪰ I, AᵀP + PA ⪯ −I for a Hurwitz A, verified by eigenvalues.
#[test]
fn b_lyapunov() {
    #[rustfmt::skip]
    let a = DMatrix::from_row_slice(3, 3, &[
        -1.0,  2.0,  0.0,
         0.0, -2.0,  1.0,
         0.5,  0.0, -3.0,
    ]);
    let eigs = a.complex_eigenvalues();
    assert!(
        eigs.iter().all(|z| z.re < 0.0),
        "A must be Hurwitz: {eigs:?}"
    );

    let mut sdp = Sdp::new();
    let p = sdp.sym_matrix(3);
    let lyap = p.premul(&a.transpose()).unwrap() + p.postmul(&a).unwrap();
    sdp.psd(&(&*p - AffMat::identity(3))).unwrap();
    sdp.psd(&(-&lyap - AffMat::identity(3))).unwrap();
    sdp.minimize(p.trace().unwrap()).unwrap();
    let sol = sdp.solve(&opts());
    assert_eq!(sol.status, SdpStatus::Solved);

    let pv = sol.matrix(&p);
    assert_eq!(pv, pv.transpose());
    let lyap_v = a.transpose() * &pv + &pv * &a;
    assert!((sol.matrix(&lyap) - &lyap_v).abs().max() < 1e-9);
    assert!(min_eig(&pv) >= 1.0 - 1e-6, "λmin(P) = {}", min_eig(&pv));
    assert!(
        max_eig(&lyap_v) <= -1.0 + 1e-6,
        "λmax(AᵀP+PA) = {}",
        max_eig(&lyap_v)
    );
}

/// (c) max s s.t. M − sI ⪰ 0 → λmin(M).
#[test]
fn c_max_lambda_min() {
    #[rustfmt::skip]
    let m = DMatrix::from_row_slice(4, 4, &[
         4.0,  1.0, -2.0,  0.5,
         1.0,  3.0,  0.7, -1.0,
        -2.0,  0.7,  1.0,  0.3,
         0.5, -1.0,  0.3,  2.0,
    ]);
    let mut sdp = Sdp::new();
    let s = sdp.var();
    let lmi = AffMat::from_fn(
        4,
        4,
        |i, j| {
            if i == j {
                m[(i, j)] - s
            } else {
                c(m[(i, j)])
            }
        },
    );
    sdp.psd(&lmi).unwrap();
    sdp.minimize(-s).unwrap();
    let sol = sdp.solve(&opts());
    assert_eq!(sol.status, SdpStatus::Solved);
    let expect = m.clone().symmetric_eigen().eigenvalues.min();
    assert!(
        (sol.var_value(s) - expect).abs() < 1e-6,
        "{} vs {expect}",
        sol.var_value(s)
    );
}

/// (d) X ⪰ I and −I − X ⪰ 0 is infeasible.
#[test]
fn d_infeasible_lmi() {
    let mut sdp = Sdp::new();
    let x = sdp.sym_matrix(3);
    sdp.psd(&(&*x - AffMat::identity(3))).unwrap();
    sdp.psd(&(-AffMat::identity(3) - &*x)).unwrap();
    sdp.minimize(x.trace().unwrap()).unwrap();
    let sol = sdp.solve(&opts());
    assert_eq!(sol.status, SdpStatus::PrimalInfeasible);
    assert!(sol.primal_obj.is_nan());
}

/// (e) min t s.t. ‖(3, 4)‖ ≤ t → 5, with constant and with variable cone entries.
#[test]
fn e_soc() {
    let mut sdp = Sdp::new();
    let t = sdp.var();
    sdp.soc(t, &[c(3.0), c(4.0)]).unwrap();
    sdp.minimize(t).unwrap();
    let sol = sdp.solve(&opts());
    assert_eq!(sol.status, SdpStatus::Solved);
    assert!((sol.var_value(t) - 5.0).abs() < 1e-7);

    let mut sdp = Sdp::new();
    let t = sdp.var();
    let y = sdp.vars(2);
    sdp.eq(y[0] - 3.0).unwrap();
    sdp.eq(y[1] + 4.0).unwrap();
    sdp.soc(t, &[y[0].into(), y[1].into()]).unwrap();
    sdp.minimize(t).unwrap();
    let sol = sdp.solve(&opts());
    assert_eq!(sol.status, SdpStatus::Solved);
    assert!((sol.var_value(t) - 5.0).abs() < 1e-7);
    assert!((sol.var_value(y[1]) + 4.0).abs() < 1e-7);
}

fn indefinite_target() -> DMatrix<f64> {
    #[rustfmt::skip]
    let t = DMatrix::from_row_slice(4, 4, &[
         1.0,  2.0,  0.0, -1.0,
         2.0, -1.0,  0.5,  0.0,
         0.0,  0.5, -2.0,  1.5,
        -1.0,  0.0,  1.5,  0.5,
    ]);
    t
}

/// Nearest PSD matrix to T in Frobenius norm: clip the negative eigenvalues.
fn clip(t: &DMatrix<f64>) -> (DMatrix<f64>, f64) {
    let e = t.clone().symmetric_eigen();
    let lam = e.eigenvalues.map(|l| l.max(0.0));
    let x = &e.eigenvectors * DMatrix::from_diagonal(&lam) * e.eigenvectors.transpose();
    let dist2 = e.eigenvalues.iter().map(|l| l.min(0.0).powi(2)).sum();
    (x, dist2)
}

/// (f) min ‖X − T‖_F² over X ⪰ 0 (quadratic objective), and the same via the
/// `frobenius_le` epigraph.
#[test]
fn f_nearest_psd() {
    let t = indefinite_target();
    let (expect, dist2) = clip(&t);
    assert!(min_eig(&t) < -1.0, "target must be indefinite");

    let mut sdp = Sdp::new();
    let x = sdp.sym_matrix(4);
    sdp.psd(&x).unwrap();
    sdp.minimize_sq_frobenius_distance(&x, &t).unwrap();
    let sol = sdp.solve(&opts());
    assert_eq!(sol.status, SdpStatus::Solved);
    let xv = sol.matrix(&x);
    println!("squared form: |X - X*| = {:e}", (&xv - &expect).abs().max());
    assert!((&xv - &expect).abs().max() < 1e-6, "{xv} vs {expect}");
    assert!(
        (sol.primal_obj - dist2).abs() < 1e-6,
        "{} vs {dist2}",
        sol.primal_obj
    );

    // Epigraph form: min s s.t. ‖X − T‖_F ≤ s, X ⪰ 0.
    let mut sdp = Sdp::new();
    let x = sdp.sym_matrix(4);
    let s = sdp.var();
    sdp.psd(&x).unwrap();
    sdp.frobenius_le(s, &(&*x - AffMat::from_constant(&t)))
        .unwrap();
    sdp.minimize(s).unwrap();
    let sol = sdp.solve(&opts());
    assert_eq!(sol.status, SdpStatus::Solved);
    // The norm is only first-order sharp along the optimal face, so an objective gap
    // of ~1e-8 leaves X accurate to ~√(gap·dist) ≈ 3e-5 only (measured); the squared
    // form above reaches 1e-6 on X. This is why the distance objective uses P.
    let err = (sol.matrix(&x) - &expect).abs().max();
    assert!(err < 1e-4, "{err:e}");
    assert!((sol.var_value(s) - dist2.sqrt()).abs() < 1e-7);

    // Non-symmetric argument (all entries in the cone): ‖[x − 1, 2x]‖ ≤ s.
    let mut sdp = Sdp::new();
    let (x, s) = (sdp.var(), sdp.var());
    let m = AffMat::from_rows(vec![vec![x - 1.0, x * 2.0]]).unwrap();
    sdp.frobenius_le(s, &m).unwrap();
    sdp.minimize(s).unwrap();
    let sol = sdp.solve(&opts());
    assert_eq!(sol.status, SdpStatus::Solved);
    assert!((sol.var_value(x) - 0.2).abs() < 1e-6);
    assert!((sol.var_value(s) - 0.8f64.sqrt()).abs() < 1e-6);
}

/// The ADMM shape: Σ_i ‖Z_i − T_i‖² over two blocks, coupled by an LMI.
#[test]
fn f2_sum_of_frobenius_terms() {
    let t1 = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 1.0]);
    let t2 = DMatrix::from_row_slice(2, 2, &[3.0, 0.0, 0.0, 3.0]);
    let mut sdp = Sdp::new();
    let z1 = sdp.sym_matrix(2);
    let z2 = sdp.sym_matrix(2);
    sdp.minimize_sq_frobenius_distance(&z1, &t1).unwrap();
    sdp.minimize_sq_frobenius_distance(&z2, &t2).unwrap();
    // 5I − Z1 − Z2 ⪰ 0: the unconstrained optimum 4I is feasible → distance 0.
    sdp.psd(&(AffMat::identity(2) * 5.0 - &*z1 - &*z2)).unwrap();
    let sol = sdp.solve(&opts());
    assert!(sol.status.is_solved());
    assert!((sol.matrix(&z1) - &t1).abs().max() < 1e-6);
    assert!(sol.primal_obj.abs() < 1e-6);
    // 2I − Z1 − Z2 ⪰ 0: optimum Z1 = 0, Z2 = 2I by symmetry of the shift, distance 4.
    sdp.psd(&(AffMat::identity(2) * 2.0 - &*z1 - &*z2)).unwrap();
    let sol = sdp.solve(&opts());
    assert!(sol.status.is_solved());
    let z1v = sol.matrix(&z1);
    let z2v = sol.matrix(&z2);
    assert!((z1v - DMatrix::<f64>::zeros(2, 2)).abs().max() < 1e-6);
    assert!((z2v - DMatrix::<f64>::identity(2, 2) * 2.0).abs().max() < 1e-6);
    assert!((sol.primal_obj - 4.0).abs() < 1e-6);
}

/// (g) [[TᵀPT + sI, TᵀP], [PT, P]] built with `blocks`/`congruence` equals the
/// hand-assembled matrix, and both give the same optimum.
#[test]
fn g_blocks_and_congruence() {
    #[rustfmt::skip]
    let t = DMatrix::from_row_slice(2, 3, &[
        1.0, -0.5, 2.0,
        0.0,  1.5, 0.3,
    ]);
    let build = |hand: bool| {
        let mut sdp = Sdp::new();
        let p = sdp.sym_matrix(2);
        let s = sdp.var();
        let lmi = if hand {
            let pe = |k: usize, l: usize| AffExpr::from(p.var(k, l).unwrap());
            AffMat::from_fn(5, 5, |i, j| match (i < 3, j < 3) {
                (true, true) => {
                    let mut e = AffExpr::zero();
                    for k in 0..2 {
                        for l in 0..2 {
                            e += pe(k, l) * (t[(k, i)] * t[(l, j)]);
                        }
                    }
                    if i == j {
                        e += s;
                    }
                    e
                }
                (true, false) => (0..2).map(|k| pe(k, j - 3) * t[(k, i)]).sum(),
                (false, true) => (0..2).map(|k| pe(i - 3, k) * t[(k, j)]).sum(),
                (false, false) => pe(i - 3, j - 3),
            })
        } else {
            let s_i = AffMat::from_fn(3, 3, |i, j| if i == j { s.into() } else { AffExpr::zero() });
            let tpt = p.congruence(&t).unwrap() + s_i;
            let pt = p.postmul(&t).unwrap();
            AffMat::blocks(&[vec![tpt, pt.transpose()], vec![pt, p.as_mat().clone()]]).unwrap()
        };
        sdp.psd(&(&lmi - AffMat::identity(5))).unwrap();
        sdp.minimize(p.trace().unwrap() + s).unwrap();
        (sdp, lmi)
    };
    let (sdp_h, lmi_h) = build(true);
    let (sdp_b, lmi_b) = build(false);
    assert_eq!(lmi_h.shape(), (5, 5));
    assert!(lmi_b.is_exactly_symmetric());
    for (eh, eb) in lmi_h.entries().iter().zip(lmi_b.entries()) {
        assert_eq!(eh.terms().len(), eb.terms().len());
        assert_eq!(eh.constant_part(), eb.constant_part());
        for (&(ih, ah), &(ib, ab)) in eh.terms().iter().zip(eb.terms()) {
            assert_eq!(ih, ib);
            assert!((ah - ab).abs() <= 1e-14 * ah.abs().max(1.0));
        }
    }
    let sh = sdp_h.solve(&opts());
    let sb = sdp_b.solve(&opts());
    assert_eq!(sh.status, SdpStatus::Solved);
    assert_eq!(sb.status, SdpStatus::Solved);
    for (a, b) in sh.x.iter().zip(&sb.x) {
        assert!((a - b).abs() < 1e-7, "{:?} vs {:?}", sh.x, sb.x);
    }
    assert!(min_eig(&sb.matrix(&lmi_b)) >= 1.0 - 1e-6);
}

/// (h) The same model solved twice, and an identical model built afresh, give
/// bit-identical results.
#[test]
fn h_determinism() {
    let build = || {
        let mut sdp = Sdp::new();
        let x = sdp.sym_matrix(4);
        sdp.psd(&x).unwrap();
        sdp.minimize_sq_frobenius_distance(&x, &indefinite_target())
            .unwrap();
        let s = sdp.var();
        sdp.psd(&(&*x - AffMat::identity(4) * 0.1)).unwrap();
        sdp.nonneg(s - 0.5).unwrap();
        sdp.minimize(s * 3.0).unwrap();
        sdp
    };
    let sdp = build();
    let s1 = sdp.solve(&opts());
    let s2 = sdp.solve(&opts());
    let s3 = build().solve(&opts());
    assert_eq!(s1.status, SdpStatus::Solved);
    for other in [&s2, &s3] {
        assert_eq!(other.status, s1.status);
        assert_eq!(other.iterations, s1.iterations);
        assert_eq!(other.primal_obj.to_bits(), s1.primal_obj.to_bits());
        assert_eq!(other.dual_obj.to_bits(), s1.dual_obj.to_bits());
        let b1: Vec<u64> = s1.x.iter().map(|v| v.to_bits()).collect();
        let b2: Vec<u64> = other.x.iter().map(|v| v.to_bits()).collect();
        assert_eq!(b1, b2);
    }
}

/// A 40×40 banded LMI (Lyapunov with a tridiagonal A and a tridiagonal P, so AᵀP + PA
/// is pentadiagonal). Chordal decomposition sees the band; the time is printed.
#[test]
fn banded_40x40_chordal() {
    let n = 40;
    let a = DMatrix::from_fn(n, n, |i, j| match i.abs_diff(j) {
        0 => -2.0,
        1 => 1.0 + 0.1 * (i as f64 - j as f64),
        _ => 0.0,
    });
    let t0 = Instant::now();
    let mut sdp = Sdp::new();
    let d = sdp.vars(n);
    let o = sdp.vars(n - 1);
    let p = AffMat::from_fn(n, n, |i, j| match i.abs_diff(j) {
        0 => d[i].into(),
        1 => o[i.min(j)].into(),
        _ => AffExpr::zero(),
    });
    let lyap = p.premul(&a.transpose()).unwrap() + p.postmul(&a).unwrap();
    sdp.psd(&(&p - AffMat::identity(n))).unwrap();
    sdp.psd(&(-&lyap - AffMat::identity(n))).unwrap();
    sdp.minimize(p.trace().unwrap()).unwrap();
    let t_build = t0.elapsed();
    let t1 = Instant::now();
    let sol = sdp.solve(&opts());
    let t_solve = t1.elapsed();
    println!(
        "banded 40x40 LMI: build {:?}, solve {:?}, {} iterations, status {:?}",
        t_build, t_solve, sol.iterations, sol.status
    );
    assert_eq!(sol.status, SdpStatus::Solved);
    let pv = sol.matrix(&p);
    let lv = a.transpose() * &pv + &pv * &a;
    assert!(min_eig(&pv) >= 1.0 - 1e-6);
    assert!(max_eig(&lv) <= -1.0 + 1e-6);
    // P = cI is feasible for c = 1/(−2λmax(A_sym)), so the optimum is at most n·c.
    let c = 1.0 / (-2.0 * max_eig(&a));
    assert!(sol.primal_obj <= n as f64 * c.max(1.0) + 1e-6);
}

#[test]
fn quadratic_objective() {
    // min x² + xy + y² − 3x → (2, −1), value −3.
    let mut sdp = Sdp::new();
    let (x, y) = (sdp.var(), sdp.var());
    sdp.add_quadratic(x, x, 1.0).unwrap();
    sdp.add_quadratic(y, x, 1.0).unwrap();
    sdp.add_quadratic(y, y, 1.0).unwrap();
    sdp.minimize(x * -3.0).unwrap();
    let sol = sdp.solve(&opts());
    assert_eq!(sol.status, SdpStatus::Solved);
    assert!((sol.var_value(x) - 2.0).abs() < 1e-7);
    assert!((sol.var_value(y) + 1.0).abs() < 1e-7);
    assert!((sol.primal_obj + 3.0).abs() < 1e-7);
}

#[test]
fn other_statuses() {
    // Unbounded below.
    let mut sdp = Sdp::new();
    let x = sdp.var();
    sdp.nonneg(-x).unwrap();
    sdp.minimize(x).unwrap();
    assert_eq!(sdp.solve(&opts()).status, SdpStatus::DualInfeasible);

    // Iteration limit.
    let mut sdp = Sdp::new();
    let x = sdp.sym_matrix(3);
    sdp.psd(&(&*x - AffMat::identity(3))).unwrap();
    sdp.minimize(x.trace().unwrap()).unwrap();
    let few = SolveOptions {
        max_iter: 1,
        ..opts()
    };
    assert_eq!(sdp.solve(&few).status, SdpStatus::MaxIterations);

    // Invalid options are a status, not a panic.
    let bad = SolveOptions {
        tol_feas: -1.0,
        ..opts()
    };
    let sol = sdp.solve(&bad);
    assert!(matches!(sol.status, SdpStatus::Other(_)));
    assert!(sol.x.iter().all(|v| v.is_nan()));
}

#[test]
fn degenerate_models() {
    // No variables at all: a constant feasible LMI.
    let mut sdp = Sdp::new();
    sdp.psd(&AffMat::identity(2)).unwrap();
    let sol = sdp.solve(&opts());
    assert!(sol.status.is_solved(), "{:?}", sol.status);
    assert!(sol.x.is_empty());

    // No constraints, bounded objective.
    let mut sdp = Sdp::new();
    let x = sdp.var();
    sdp.add_quadratic(x, x, 1.0).unwrap();
    sdp.minimize(x * 2.0 + 7.0).unwrap();
    let sol = sdp.solve(&opts());
    assert!(sol.status.is_solved(), "{:?}", sol.status);
    assert!((sol.var_value(x) + 1.0).abs() < 1e-7);
    assert!((sol.primal_obj - 6.0).abs() < 1e-7);

    // 0×0 and 1×1 LMIs, empty SOC.
    let mut sdp = Sdp::new();
    let x = sdp.var();
    sdp.psd(&AffMat::zeros(0, 0)).unwrap();
    sdp.psd(&AffMat::from_fn(1, 1, |_, _| x - 2.0)).unwrap();
    sdp.soc(x - 3.0, &[]).unwrap();
    sdp.minimize(x).unwrap();
    let sol = sdp.solve(&opts());
    assert_eq!(sol.status, SdpStatus::Solved);
    assert!((sol.var_value(x) - 3.0).abs() < 1e-7);
}

#[test]
fn malformed_models_are_errors() {
    let mut sdp = Sdp::new();
    let x = sdp.sym_matrix(2);
    let v = sdp.var();
    let mut m = x.as_mat().clone();
    m.set(0, 1, &m[(0, 1)] + v);
    assert!(matches!(
        sdp.psd(&m),
        Err(SdpError::NotSymmetric { row: 0, col: 1, .. })
    ));
    assert!(matches!(
        sdp.psd(&AffMat::zeros(2, 3)),
        Err(SdpError::NotSquare { rows: 2, cols: 3 })
    ));
    assert!(matches!(
        sdp.nonneg(v * f64::NAN),
        Err(SdpError::NonFinite(_))
    ));
    assert!(matches!(
        sdp.eq(v + f64::INFINITY),
        Err(SdpError::NonFinite(_))
    ));

    let mut other = Sdp::new();
    let w = other.var();
    assert_eq!(sdp.eq(w), Err(SdpError::ForeignVariable));
    assert_eq!(sdp.eq(v + w), Err(SdpError::ForeignVariable));
    assert_eq!(sdp.add_quadratic(v, w, 1.0), Err(SdpError::ForeignVariable));
    assert!(other.solve(&opts()).value(&AffExpr::from(v)).is_nan());

    let t = DMatrix::<f64>::zeros(3, 2);
    assert!(matches!(
        x.congruence(&t),
        Err(SdpError::ShapeMismatch { .. })
    ));
    assert!(matches!(
        sdp.minimize_sq_frobenius_distance(&x, &t),
        Err(SdpError::ShapeMismatch { .. })
    ));
    assert!(matches!(
        AffMat::blocks(&[vec![AffMat::zeros(2, 2)], vec![AffMat::zeros(2, 3)]]),
        Err(SdpError::BadBlocks(_))
    ));
    assert!(matches!(
        AffMat::blocks(&[vec![AffMat::zeros(2, 2), AffMat::zeros(3, 1)]]),
        Err(SdpError::BadBlocks(_))
    ));
    assert!(AffMat::zeros(2, 2).try_add(&AffMat::zeros(2, 1)).is_err());
    // Nothing was added by the failed calls.
    assert_eq!(
        sdp.zero_rows.len() + sdp.nonneg_rows.len() + sdp.psds.len(),
        0
    );
}

#[test]
fn expressions_keep_structural_zeros() {
    let mut sdp = Sdp::new();
    let (x, y) = (sdp.var(), sdp.var());
    let e = (x + y) - x;
    assert_eq!(e.terms(), &[(y.index(), 1.0)]);
    let z = (x * 2.0) - (2.0 * x);
    assert!(z.is_constant());
    assert_eq!(z, AffExpr::zero());
    assert_eq!((x * 0.0).terms().len(), 0);
    let s: AffExpr = [x.into(), y.into(), AffExpr::from(x) * -1.0].iter().sum();
    assert_eq!(s.terms(), &[(y.index(), 1.0)]);

    // Asymmetry from rounding only is accepted; the LMI uses the average.
    let mut m = AffMat::from_fn(2, 2, |i, j| if i == j { x.into() } else { y.into() });
    m.set(1, 0, y * (1.0 + 1e-13));
    sdp.psd(&m).unwrap();
}

// ---- Sparse network LMIs --------------------------------------------------------------

/// Maps T_k (rows × n) with mostly zero entries, from a seed (a small LCG: the test needs
/// structure, not statistics).
fn sparse_maps(seed: u64, n: usize, nodes: usize) -> Vec<DMatrix<f64>> {
    let mut s = seed | 1;
    let mut next = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 33) as f64 / (1u64 << 31) as f64
    };
    (0..nodes)
        .map(|_| {
            let rows = 1 + (next() * 3.0) as usize;
            DMatrix::from_fn(rows, n, |_, _| {
                let u = next();
                if u < 0.7 {
                    0.0
                } else {
                    (u - 0.85) * 7.3
                }
            })
        })
        .collect()
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]

    /// The sparse Φ = Σ T_kᵀZ_kT_k and its LMI slack equal the dense ones entry for entry,
    /// bit for bit (the same floating-point operations), and the PSD rows that reach
    /// clarabel are the dense rows without their structural zeros.
    #[test]
    fn sparse_congruence_is_the_dense_one_bit_for_bit(
        seed in proptest::prelude::any::<u64>(),
        n in 1usize..7,
        nodes in 1usize..4,
    ) {
        let maps = sparse_maps(seed, n, nodes);
        let mut sdp = Sdp::new();
        let zs: Vec<SymMat> = maps.iter().map(|t| sdp.sym_matrix(t.nrows())).collect();
        let eps = AffExpr::from(sdp.var());
        let mut dense = AffMat::zeros(n, n);
        let mut sparse = SparseSym::zeros(n);
        for (z, t) in zs.iter().zip(&maps) {
            dense = dense.try_add(&z.as_mat().congruence(t).unwrap()).unwrap();
            sparse.add_congruence(z.as_mat(), t).unwrap();
        }
        let mut slack = -&dense;
        for j in 0..n {
            let v = slack[(j, j)].clone() - eps.clone();
            slack.set(j, j, v);
        }
        let sparse_slack = sparse.neg_minus_diagonal(&eps);
        for i in 0..n {
            for j in 0..n {
                proptest::prop_assert_eq!(&sparse.get(i, j), &dense[(i, j)]);
                let (a, b) = (sparse_slack.get(i, j), &slack[(i, j)]);
                proptest::prop_assert!(a == *b || (a.is_structural_zero() && b.is_structural_zero()));
            }
        }
        proptest::prop_assert_eq!(sparse_slack.to_dense().shape(), (n, n));
        let (mut a, mut b) = (sdp.clone(), sdp);
        a.psd(&slack).unwrap();
        b.psd_sparse(&sparse_slack).unwrap();
        proptest::prop_assert_eq!(a.psds.len(), b.psds.len());
        for ((na, ra), (nb, rb)) in a.psds.iter().zip(&b.psds) {
            proptest::prop_assert_eq!(na, nb);
            proptest::prop_assert_eq!(ra, rb);
        }
        // A structural zero never reaches the cone's stored rows.
        proptest::prop_assert!(b.psds.iter().all(|(_, r)| r.iter().all(|(_, e)| !e.is_structural_zero())));
    }
}

#[test]
fn sparse_lmi_solves_like_the_dense_one() {
    // A banded Lyapunov-like LMI built both ways solves to the same bits.
    let n = 12;
    let maps: Vec<DMatrix<f64>> = (0..n - 1)
        .map(|k| {
            let mut t = DMatrix::zeros(2, n);
            t[(0, k)] = 1.0;
            t[(1, k + 1)] = 1.0;
            t
        })
        .collect();
    let solve = |sparse: bool| {
        let mut sdp = Sdp::new();
        let zs: Vec<SymMat> = maps.iter().map(|_| sdp.sym_matrix(2)).collect();
        let mut target = DMatrix::zeros(2, 2);
        target[(0, 0)] = -1.0;
        target[(1, 1)] = -1.0;
        target[(0, 1)] = 0.4;
        target[(1, 0)] = 0.4;
        for z in &zs {
            sdp.minimize_sq_frobenius_distance(z.as_mat(), &target)
                .unwrap();
        }
        let eps = AffExpr::constant(0.1);
        if sparse {
            let mut phi = SparseSym::zeros(n);
            for (z, t) in zs.iter().zip(&maps) {
                phi.add_congruence(z.as_mat(), t).unwrap();
            }
            sdp.psd_sparse(&phi.neg_minus_diagonal(&eps)).unwrap();
        } else {
            let mut phi = AffMat::zeros(n, n);
            for (z, t) in zs.iter().zip(&maps) {
                phi = phi.try_add(&z.as_mat().congruence(t).unwrap()).unwrap();
            }
            let mut a = -phi;
            for j in 0..n {
                let v = a[(j, j)].clone() - eps.clone();
                a.set(j, j, v);
            }
            sdp.psd(&a).unwrap();
        }
        let sol = sdp.solve(&opts());
        assert!(sol.status.is_solved(), "{:?}", sol.status);
        zs.iter()
            .map(|z| sol.matrix(z.as_mat()))
            .collect::<Vec<_>>()
    };
    let (a, b) = (solve(false), solve(true));
    assert_eq!(a, b);
    // The solution is feasible: −Φ − εI ⪰ 0 up to solver tolerance.
    let mut phi = DMatrix::zeros(n, n);
    for (z, t) in a.iter().zip(&maps) {
        phi += t.transpose() * z * t;
    }
    assert!(max_eig(&phi) <= -0.1 + 1e-6);
}

#[test]
fn sparse_congruence_names_the_first_asymmetric_entry() {
    let mut sdp = Sdp::new();
    let (x, y) = (sdp.var(), sdp.var());
    let mut z = AffMat::from_fn(2, 2, |i, j| if i == j { x.into() } else { y.into() });
    z.set(1, 0, y * 2.0);
    let mut s = SparseSym::zeros(2);
    match s.add_congruence(&z, &DMatrix::identity(2, 2)) {
        Err(SdpError::NotSymmetric { row, col, defect }) => {
            assert_eq!((row, col), (0, 1));
            assert_eq!(defect, 1.0);
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(s, SparseSym::zeros(2), "nothing added on error");
}

/// Our own chordal decomposition (`Sdp::psd_decomposed`, used above dimension
/// `OWN_CHORDAL_MIN_DIM`) against clarabel's on the undecomposed cone, the oracle: a strictly
/// convex objective has one optimum, so both must find the same Z_k (to the solvers'
/// tolerance), and the decomposed one must be feasible for the undecomposed LMI.
#[test]
fn own_chordal_decomposition_solves_like_clarabels() {
    let maps_of = |n: usize, edges: Vec<(usize, usize)>| -> Vec<DMatrix<f64>> {
        edges
            .into_iter()
            .map(|(a, b)| {
                let mut t = DMatrix::zeros(2, n);
                t[(0, a)] = 1.0;
                t[(1, b)] = 1.0;
                t
            })
            .collect()
    };
    // A random tree on n vertices (parent drawn below each vertex) plus `extra` chords.
    let random = |seed: u64, n: usize, extra: usize| -> Vec<DMatrix<f64>> {
        let mut s = seed | 1;
        let mut next = move |m: usize| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 33) as usize) % m
        };
        let mut edges: Vec<(usize, usize)> = (1..n).map(|k| (next(k), k)).collect();
        for _ in 0..extra {
            let (a, b) = (next(n), next(n));
            if a != b {
                edges.push((a, b));
            }
        }
        maps_of(n, edges)
    };
    let cases: Vec<(&str, Vec<DMatrix<f64>>)> = vec![
        ("chain", maps_of(12, (0..11).map(|k| (k, k + 1)).collect())),
        (
            "cycle (needs fill)",
            maps_of(9, (0..9).map(|k| (k, (k + 1) % 9)).collect()),
        ),
        ("random tree", random(3, 16, 0)),
        ("random meshed", random(11, 14, 4)),
    ];
    for (name, maps) in cases {
        let n = maps[0].ncols();
        let solve = |own: bool| {
            let mut sdp = Sdp::new();
            let zs: Vec<SymMat> = maps.iter().map(|t| sdp.sym_matrix(t.nrows())).collect();
            for z in &zs {
                let d = z.n();
                // Infeasible for the LMI, so that it is active at the optimum.
                let target = DMatrix::from_fn(d, d, |i, j| if i == j { 0.5 } else { 1.0 });
                sdp.minimize_sq_frobenius_distance(z.as_mat(), &target)
                    .unwrap();
            }
            let mut phi = SparseSym::zeros(n);
            for (z, t) in zs.iter().zip(&maps) {
                phi.add_congruence(z.as_mat(), t).unwrap();
            }
            let slack = phi.neg_minus_diagonal(&AffExpr::constant(0.1));
            if own {
                sdp.psd_decomposed(&slack);
            } else {
                sdp.psd_sparse(&slack).unwrap();
            }
            let sol = sdp.solve(&opts());
            assert!(
                sol.status.is_solved(),
                "{name} (own: {own}): {:?}",
                sol.status
            );
            (
                zs.iter()
                    .map(|z| sol.matrix(z.as_mat()))
                    .collect::<Vec<_>>(),
                sol.primal_obj,
                sdp.psds.iter().map(|(d, _)| *d).max().unwrap_or(0),
            )
        };
        let (want, want_obj, whole) = solve(false);
        let (got, got_obj, largest) = solve(true);
        assert_eq!(whole, n, "{name}: the oracle keeps one cone");
        assert!(
            largest < n,
            "{name}: the decomposed cones ({largest}) are smaller than {n}"
        );
        assert!(
            (want_obj - got_obj).abs() <= 1e-6 * (1.0 + want_obj.abs()),
            "{name}: objective {got_obj} against {want_obj}"
        );
        for (a, b) in got.iter().zip(&want) {
            assert!((a - b).amax() <= 1e-4, "{name}: {a} against {b}");
        }
        let mut phi = DMatrix::zeros(n, n);
        for (z, t) in got.iter().zip(&maps) {
            phi += t.transpose() * z * t;
        }
        let top = max_eig(&phi);
        assert!(top <= -0.1 + 1e-6, "{name}: infeasible ({top})");
        assert!(top >= -0.1 - 1e-4, "{name}: the LMI is not active ({top})");
    }
}

/// `psd_sparse` decomposes a large sparse cone itself and leaves a large dense one whole
/// (and a small one alone whatever its pattern).
#[test]
fn psd_sparse_decomposes_large_sparse_cones_only() {
    let cones = |n: usize, band: usize| {
        let mut sdp = Sdp::new();
        let v = AffExpr::from(sdp.var());
        let mut x = SparseSym::zeros(n);
        for i in 0..n {
            for j in i..(i + band + 1).min(n) {
                x.add_entry(i, j, &(v.clone() + AffExpr::constant(1.0)));
            }
        }
        sdp.psd_sparse(&x).unwrap();
        sdp.psds.iter().map(|(d, _)| *d).collect::<Vec<_>>()
    };
    let n = OWN_CHORDAL_MIN_DIM + 44;
    let tridiagonal = cones(n, 1);
    assert_eq!(
        tridiagonal.len(),
        n - 1,
        "one 2 × 2 cone per edge of the path"
    );
    assert!(tridiagonal.iter().all(|&d| d == 2));
    // 40 stored entries per row: dense enough to go to clarabel whole.
    assert_eq!(cones(n, 39), vec![n]);
    assert_eq!(cones(OWN_CHORDAL_MIN_DIM, 1), vec![OWN_CHORDAL_MIN_DIM]);
}
