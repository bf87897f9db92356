use super::*;
use crate::certify::target::selection_map;
use num_dual::{Dual64, DualNum, HyperDual64};
use proptest::prelude::*;
use rand::Rng;

// ---- helpers ------------------------------------------------------------------------

fn rand_mat(rng: &mut ChaCha8Rng, r: usize, c: usize, a: f64) -> DMatrix<f64> {
    let v: Vec<f64> = (0..r * c).map(|_| rng.gen_range(-a..=a)).collect();
    DMatrix::from_column_slice(r, c, &v)
}

fn rand_storage(rng: &mut ChaCha8Rng, d: usize, h: usize, m: usize) -> NeuralStorage {
    NeuralStorage {
        w1: rand_mat(rng, h, d, 2.0),
        w2: rand_mat(rng, m, h, 1.5),
        p: sym(&rand_mat(rng, d, d, 1.0)),
    }
}

fn rand_vec(rng: &mut ChaCha8Rng, n: usize, a: f64) -> Vec<f64> {
    (0..n).map(|_| rng.gen_range(-a..=a)).collect()
}

fn lift<D>(m: &DMatrix<f64>, dm: &DMatrix<f64>, mk: impl Fn(f64, f64) -> D) -> Vec<Vec<D>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| mk(m[(i, j)], dm[(i, j)])).collect())
        .collect()
}

/// V over (hyper-)dual numbers, written independently of the closed forms.
fn v_generic<D: DualNum<f64> + Copy>(w1: &[Vec<D>], w2: &[Vec<D>], p: &[Vec<D>], x: &[D]) -> D {
    let t: Vec<D> = w1
        .iter()
        .map(|row| {
            row.iter()
                .zip(x)
                .fold(D::zero(), |acc, (w, xi)| acc + *w * *xi)
                .tanh()
        })
        .collect();
    let mut v = D::zero();
    for row in w2 {
        let a = row
            .iter()
            .zip(&t)
            .fold(D::zero(), |acc, (w, ti)| acc + *w * *ti);
        v += a * a;
    }
    for (j, row) in p.iter().enumerate() {
        for (k, pjk) in row.iter().enumerate() {
            v += *pjk * x[j] * x[k];
        }
    }
    v
}

/// Hyper-dual oracle: V(x + ε₁f(ε₂), θ + ε₂dθ) with f(ε₂) = f + ε₂df; returns
/// (ε₁ part = ∇V·f, ε₁ε₂ part = d(∇V·f)/dε₂).
fn oracle_lie(
    v: &NeuralStorage,
    dir: &NeuralStorage,
    x: &[f64],
    f: &[f64],
    df: &[f64],
) -> (f64, f64) {
    let hd = |a: f64, b: f64| HyperDual64::new(a, 0.0, b, 0.0);
    let w1 = lift(&v.w1, &dir.w1, hd);
    let w2 = lift(&v.w2, &dir.w2, hd);
    let p = lift(&v.p, &dir.p, hd);
    let xs: Vec<HyperDual64> = (0..x.len())
        .map(|j| HyperDual64::new(x[j], f[j], 0.0, df[j]))
        .collect();
    let r = v_generic(&w1, &w2, &p, &xs);
    (r.eps1, r.eps1eps2)
}

fn zero_like(v: &NeuralStorage) -> NeuralStorage {
    NeuralStorage {
        w1: v.w1.map(|_| 0.0),
        w2: v.w2.map(|_| 0.0),
        p: v.p.map(|_| 0.0),
    }
}

fn dot(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    a.iter().zip(b.iter()).map(|(x, y)| x * y).sum()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

fn bits(m: &DMatrix<f64>) -> Vec<u64> {
    m.iter().map(|x| x.to_bits()).collect()
}

fn min_eig(m: &DMatrix<f64>) -> f64 {
    sym(m).symmetric_eigenvalues().min()
}

fn x_dim() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), Just(1e-3), 0.1f64..3.0]
}

// ---- gradient oracles -----------------------------------------------------------------

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// V, ∇V and ∇²V(0) against dual numbers.
    #[test]
    fn value_grad_hessian_match_duals(
        d in 1usize..5, h in 1usize..7, m in 1usize..4, seed in any::<u64>(), xs in x_dim()
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let v = rand_storage(&mut rng, d, h, m);
        let x = rand_vec(&mut rng, d, xs);
        let dl = |a: f64, _b: f64| Dual64::new(a, 0.0);
        let z = zero_like(&v);
        let (w1, w2, p) = (lift(&v.w1, &z.w1, dl), lift(&v.w2, &z.w2, dl), lift(&v.p, &z.p, dl));
        let g = v.grad(&x);
        for (k, gk) in g.iter().enumerate() {
            let xd: Vec<Dual64> = (0..d)
                .map(|j| Dual64::new(x[j], if j == k { 1.0 } else { 0.0 }))
                .collect();
            let r = v_generic(&w1, &w2, &p, &xd);
            prop_assert!(close(r.re, v.value(&x), 1e-12));
            prop_assert!(close(r.eps, *gk, 1e-10), "∂V/∂x{} {} vs {}", k, r.eps, gk);
        }
        let hd = |a: f64, _b: f64| HyperDual64::new(a, 0.0, 0.0, 0.0);
        let (w1, w2, p) = (lift(&v.w1, &z.w1, hd), lift(&v.w2, &z.w2, hd), lift(&v.p, &z.p, hd));
        let hess = v.hessian_at_origin();
        for a in 0..d {
            for b in 0..d {
                let xd: Vec<HyperDual64> = (0..d)
                    .map(|j| HyperDual64::new(
                        0.0,
                        if j == a { 1.0 } else { 0.0 },
                        if j == b { 1.0 } else { 0.0 },
                        0.0,
                    ))
                    .collect();
                let r = v_generic(&w1, &w2, &p, &xd);
                prop_assert!(close(r.eps1eps2, hess[(a, b)], 1e-10));
            }
        }
    }

    /// ℓ = ∇V·f and ∂ℓ/∂(W1, W2, P), one parameter (P: one symmetric pair) at a time,
    /// against hyper-dual numbers.
    #[test]
    fn lie_param_grad_matches_hyperduals(
        d in 1usize..5, h in 1usize..7, m in 1usize..4, seed in any::<u64>(), xs in x_dim()
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let v = rand_storage(&mut rng, d, h, m);
        let x = rand_vec(&mut rng, d, xs);
        let f = rand_vec(&mut rng, d, 3.0);
        let g = v.lie_param_grad(&x, &f);
        let zf = vec![0.0; d];
        let base = zero_like(&v);
        let (l, _) = oracle_lie(&v, &base, &x, &f, &zf);
        prop_assert!(close(l, g.value, 1e-10));
        let gd: f64 = g.grad_v.iter().zip(&f).map(|(a, b)| a * b).sum();
        prop_assert!(close(gd, g.value, 1e-12));
        for idx in 0..v.w1.len() {
            let mut dir = base.clone();
            dir.w1.as_mut_slice()[idx] = 1.0;
            let (_, dl) = oracle_lie(&v, &dir, &x, &f, &zf);
            prop_assert!(close(dl, g.w1.as_slice()[idx], 1e-9), "W1[{}]: {} vs {}", idx, dl, g.w1.as_slice()[idx]);
        }
        for idx in 0..v.w2.len() {
            let mut dir = base.clone();
            dir.w2.as_mut_slice()[idx] = 1.0;
            let (_, dl) = oracle_lie(&v, &dir, &x, &f, &zf);
            prop_assert!(close(dl, g.w2.as_slice()[idx], 1e-9));
        }
        for a in 0..d {
            for b in a..d {
                let mut dir = base.clone();
                dir.p[(a, b)] = 1.0;
                dir.p[(b, a)] = 1.0;
                let (_, dl) = oracle_lie(&v, &dir, &x, &f, &zf);
                prop_assert!(close(dl, dot(&g.p, &dir.p), 1e-9));
            }
        }
    }

    /// The full loss and its gradient (W1, W2, P and K, through F = f0 + B_v K x), along
    /// a random direction, against hyper-dual numbers; and ℓ along that direction
    /// against central finite differences.
    #[test]
    fn loss_grad_matches_oracle_and_fd(
        d in 1usize..4, h in 1usize..6, m in 1usize..4, nv in 1usize..3,
        npieces in 1usize..3, seed in any::<u64>()
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let v = rand_storage(&mut rng, d, h, m);
        let k = rand_mat(&mut rng, nv, d, 1.0);
        let mu = 0.01;
        let pieces: Vec<PieceTarget> = (0..npieces)
            .map(|pi| {
                let n = d + pi; // piece pi has pi input coordinates first
                let x_pos: Vec<usize> = (pi..pi + d).collect();
                let samples = (0..6)
                    .map(|_| Sample {
                        z: rand_vec(&mut rng, n, 2.0),
                        f0: rand_vec(&mut rng, d, 2.0),
                        bv: rand_mat(&mut rng, d, nv, 1.0),
                    })
                    .collect();
                PieceTarget { q: sym(&rand_mat(&mut rng, n, n, 1.0)), x_pos, samples }
            })
            .collect();
        let (loss, g) = loss_and_grad(&pieces, &v, Some(&k), mu);
        let dir = rand_storage(&mut rng, d, h, m);
        let dk = rand_mat(&mut rng, nv, d, 1.0);
        let (mut lo, mut dlo, mut n) = (0.0, 0.0, 0usize);
        for pt in &pieces {
            for s in &pt.samples {
                n += 1;
                let x: Vec<f64> = pt.x_pos.iter().map(|&j| s.z[j]).collect();
                let f = s.field(&pt.x_pos, Some(&k));
                let dfv = &s.bv * (&dk * DVector::from_column_slice(&x));
                let (l, dl) = oracle_lie(&v, &dir, &x, &f, dfv.as_slice());
                let zq = DVector::from_column_slice(&s.z);
                let hinge = l - zq.dot(&(&pt.q * &zq)) + mu * zq.norm_squared();
                if hinge > 0.0 {
                    lo += hinge;
                    dlo += dl;
                }
                // Finite differences of ℓ along (dir, dk).
                let hstep = 1e-6;
                let shift = |sg: f64| {
                    let vs = NeuralStorage {
                        w1: &v.w1 + &dir.w1 * (sg * hstep),
                        w2: &v.w2 + &dir.w2 * (sg * hstep),
                        p: &v.p + &dir.p * (sg * hstep),
                    };
                    let ks = &k + &dk * (sg * hstep);
                    vs.lie(&x, &s.field(&pt.x_pos, Some(&ks)))
                };
                let fd = (shift(1.0) - shift(-1.0)) / (2.0 * hstep);
                prop_assert!(close(fd, dl, 1e-5), "fd {} vs dual {}", fd, dl);
            }
        }
        lo /= n as f64;
        dlo /= n as f64;
        prop_assert!(close(loss, lo, 1e-10));
        let closed = dot(&g.w1, &dir.w1) + dot(&g.w2, &dir.w2) + dot(&g.p, &dir.p) + dot(&g.k, &dk);
        prop_assert!(close(closed, dlo, 1e-9), "closed {} vs oracle {}", closed, dlo);
    }
}

/// G(εz)/ε² → zᵀ(Q − L)z: the linearised term (with a gain) matches the nonlinear query.
#[test]
fn linear_term_is_second_order_of_g() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let v = rand_storage(&mut rng, 2, 4, 2);
    let k = rand_mat(&mut rng, 1, 2, 1.0);
    // z = [u; x1; x2], F = A0 z + cubic terms + B_v(z) K x with B_v = b0 + O(|z|).
    let a0 = rand_mat(&mut rng, 2, 3, 1.0);
    let b0 = rand_mat(&mut rng, 2, 1, 1.0);
    let x_pos = [1usize, 2];
    let sample = |z: &[f64]| {
        let zv = DVector::from_column_slice(z);
        let mut f0 = &a0 * &zv;
        f0[0] += z[0] * z[0] * z[1];
        f0[1] -= z[2].powi(3);
        let bv = &b0 + DMatrix::from_element(2, 1, 0.5 * z[0]);
        Sample {
            z: z.to_vec(),
            f0: f0.as_slice().to_vec(),
            bv,
        }
    };
    let a = jacobian_with_gain(&a0, &b0, Some(&k), &x_pos);
    let lin = linear_term(&(v.hessian_at_origin() * 0.5), &a, &x_pos);
    let q = sym(&rand_mat(&mut rng, 3, 3, 1.0));
    for _ in 0..5 {
        let z = rand_vec(&mut rng, 3, 1.0);
        let eps = 1e-4;
        let ze: Vec<f64> = z.iter().map(|c| c * eps).collect();
        let s = sample(&ze);
        let x: Vec<f64> = x_pos.iter().map(|&j| ze[j]).collect();
        let zq = DVector::from_column_slice(&ze);
        let g = zq.dot(&(&q * &zq)) - v.lie(&x, &s.field(&x_pos, Some(&k)));
        let zv = DVector::from_column_slice(&z);
        let quad = zv.dot(&((&q - &lin) * &zv));
        assert!(
            (g / (eps * eps) - quad).abs() < 1e-3 * (1.0 + quad.abs()),
            "{} vs {quad}",
            g / (eps * eps)
        );
    }
}

#[test]
fn rounding_to_storage_keeps_the_function() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let v = rand_storage(&mut rng, 2, 3, 2);
    let s = v.to_storage(40).unwrap();
    let x = [0.3, -0.7];
    assert!((s.eval_f64(&x) - v.value(&x)).abs() < 1e-9);
    assert_eq!(s.p()[0][1], s.p()[1][0]);
}

#[test]
fn init_is_seeded_and_near_the_warm_start() {
    let p0 = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
    let a = NeuralStorage::init(2, 8, 3, &p0, 11);
    let b = NeuralStorage::init(2, 8, 3, &p0, 11);
    assert_eq!(a, b);
    assert_ne!(a, NeuralStorage::init(2, 8, 3, &p0, 12));
    assert_eq!(a.p, p0);
    let h = a.hessian_at_origin() * 0.5 - &p0;
    assert!(h.norm() < 0.05, "network part at the origin {}", h.norm());
}

// ---- training ---------------------------------------------------------------------------

/// z = [u, x] on an n×n grid over [−a, a]² without the origin.
fn grid(n: usize, a: f64) -> Vec<Vec<f64>> {
    let c = |i: usize| -a + 2.0 * a * i as f64 / (n - 1) as f64;
    let mut out = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let z = vec![c(i), c(j)];
            if z.iter().any(|v| *v != 0.0) {
                out.push(z);
            }
        }
    }
    out
}

fn q_scalar() -> DMatrix<f64> {
    DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, -0.5])
}

fn hinges(pt: &PieceTarget, v: &NeuralStorage, k: Option<&DMatrix<f64>>, mu: f64) -> f64 {
    pt.samples
        .iter()
        .map(|s| {
            let x: Vec<f64> = pt.x_pos.iter().map(|&j| s.z[j]).collect();
            let zq = DVector::from_column_slice(&s.z);
            v.lie(&x, &s.field(&pt.x_pos, k)) - zq.dot(&(&pt.q * &zq)) + mu * zq.norm_squared()
        })
        .fold(f64::NEG_INFINITY, f64::max)
}

/// ẋ = −x + u with Q = [[2, 0], [0, −½]]: feasible for V = p x², p ∈ (0.27, 3.7), but not
/// for the warm start p0 = 0.1; training the network closes the gap.
#[test]
fn training_reaches_zero_loss_on_scalar_system() {
    let samples: Vec<Sample> = grid(13, 2.0)
        .into_iter()
        .map(|z| {
            let f = vec![-z[1] + z[0]];
            Sample::without_gain(z, f)
        })
        .collect();
    let pt = PieceTarget {
        q: q_scalar(),
        x_pos: vec![1],
        samples,
    };
    let p0 = DMatrix::from_element(1, 1, 0.1);
    let init = NeuralStorage::init(1, 8, 2, &p0, 5);
    let opts = TrainOptions {
        mu: 0.01,
        ..TrainOptions::default()
    };
    assert!(hinges(&pt, &init, None, opts.mu) > 0.0);
    let res = train_node(std::slice::from_ref(&pt), &init, None, &opts);
    assert_eq!(
        res.loss,
        0.0,
        "history tail {:?}",
        &res.history[res.history.len().saturating_sub(3)..]
    );
    assert_eq!(res.violations, 0);
    assert!(res.epochs < opts.epochs);
    assert!(hinges(&pt, &res.storage, None, opts.mu) <= 0.0);
    assert_eq!(res.storage.p, p0, "P is not trained by default");
    // Determinism: bit-identical on a second run.
    let again = train_node(std::slice::from_ref(&pt), &init, None, &opts);
    assert_eq!(bits(&again.storage.w1), bits(&res.storage.w1));
    assert_eq!(bits(&again.storage.w2), bits(&res.storage.w2));
    assert_eq!(again.history.len(), res.history.len());
}

/// ẋ = x + ½u + v is unstable at K = 0; the gain is trained jointly (DNCL), with
/// mini-batches and P trained too.
#[test]
fn training_with_gain_and_minibatches() {
    let samples: Vec<Sample> = grid(11, 1.0)
        .into_iter()
        .map(|z| Sample {
            f0: vec![z[1] + 0.5 * z[0]],
            bv: DMatrix::from_element(1, 1, 1.0),
            z,
        })
        .collect();
    let pt = PieceTarget {
        q: q_scalar(),
        x_pos: vec![1],
        samples,
    };
    let init = NeuralStorage::init(1, 6, 2, &DMatrix::from_element(1, 1, 1.0), 9);
    let opts = TrainOptions {
        mu: 0.01,
        batch: Some(32),
        train_p: true,
        p_min: 0.5,
        epochs: 1500,
        seed: 4,
        ..TrainOptions::default()
    };
    let mut k = DMatrix::zeros(1, 1);
    assert!(hinges(&pt, &init, Some(&k), opts.mu) > 0.0);
    let res = train_node(std::slice::from_ref(&pt), &init, Some(&mut k), &opts);
    assert_eq!(res.loss, 0.0);
    assert!(k[(0, 0)] < -1.0, "K = {}", k[(0, 0)]);
    assert!(hinges(&pt, &res.storage, Some(&k), opts.mu) <= 0.0);
    assert!(res.storage.p[(0, 0)] >= 0.5);
    let mut k2 = DMatrix::zeros(1, 1);
    let again = train_node(std::slice::from_ref(&pt), &init, Some(&mut k2), &opts);
    assert_eq!(bits(&k2), bits(&k));
    assert_eq!(bits(&again.storage.w1), bits(&res.storage.w1));
    assert_eq!(bits(&again.storage.p), bits(&res.storage.p));
}

// ---- the supply fit ---------------------------------------------------------------------

/// A node x_i with neighbours a, b: [u; x] = [x_a, x_b, x_i]; pieces own ([x_i]),
/// a ([x_a, x_i]) and b ([x_b, x_i]), with sine couplings.
fn three_piece_node(v: NeuralStorage) -> NodeLearner {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut piece = |embed: Vec<usize>, c: f64| {
        let n = embed.len();
        let samples = (0..60)
            .map(|_| {
                let z = rand_vec(&mut rng, n, 1.0);
                let x = z[n - 1];
                let f = if n == 1 {
                    -x - 0.2 * x.powi(3)
                } else {
                    c * (z[0] - x).sin()
                };
                Sample::without_gain(z, vec![f])
            })
            .collect();
        let jac0 = if n == 1 {
            DMatrix::from_element(1, 1, -1.0)
        } else {
            DMatrix::from_row_slice(1, 2, &[c, -c])
        };
        PieceData {
            x_pos: vec![n - 1],
            embed,
            jac0,
            bv0: DMatrix::zeros(1, 0),
            samples,
        }
    };
    let pieces = vec![
        piece(vec![2], 0.0),
        piece(vec![0, 2], 0.4),
        piece(vec![1, 2], 0.3),
    ];
    NodeLearner {
        pieces,
        n_u: 2,
        dim: 3,
        storage: v,
        gain: None,
    }
}

fn check_fit(node: &NodeLearner, q: &[DMatrix<f64>], mu: f64) {
    for (pf, qp) in node.piece_fits().iter().zip(q) {
        let m = qp - &pf.lin - DMatrix::identity(qp.nrows(), qp.nrows()) * mu;
        assert!(min_eig(&m) >= -1e-7, "linear margin {}", min_eig(&m));
        for (z, l) in &pf.samples {
            let zq = DVector::from_column_slice(z);
            let slack = zq.dot(&(qp * &zq)) - l - mu * zq.norm_squared();
            assert!(slack >= -1e-7, "sampled slack {slack}");
        }
    }
}

#[test]
fn fit_supply_meets_its_constraints_and_reaches_feasible_targets() {
    let v = NeuralStorage::init(1, 6, 2, &DMatrix::from_element(1, 1, 1.0), 2);
    let node = three_piece_node(v);
    let mu = 1e-3;
    let embed = node.embeds();
    let q = fit_supply(&node.piece_fits(), &DMatrix::zeros(3, 3), &embed, mu).unwrap();
    check_fit(&node, &q, mu);
    let r0 = assemble_supply(&q, &embed, 3);
    assert_eq!(r0[(0, 1)], 0.0, "x_a x_b is in no piece");
    assert!(r0[(0, 0)] >= mu - 1e-7 && r0[(1, 1)] >= mu - 1e-7);
    // R0 + I is feasible (add I to the pieces), so the fit reaches it.
    let target = &r0 + DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 1.0, 1.0]));
    let q1 = fit_supply(&node.piece_fits(), &target, &embed, mu).unwrap();
    check_fit(&node, &q1, mu);
    let dist = (assemble_supply(&q1, &embed, 3) - &target).norm();
    assert!(dist < 1e-4, "distance to a feasible target {dist}");
    // Inconsistent shapes.
    assert!(fit_supply(&node.piece_fits(), &DMatrix::zeros(3, 3), &embed[..2], mu).is_none());
}

#[test]
fn split_and_zero_structure() {
    let embed = vec![vec![2], vec![0, 2], vec![1, 2]];
    let t = DMatrix::from_fn(3, 3, |i, j| (i + j) as f64 + 1.0);
    let parts = split_target(&t, &embed);
    let r = assemble_supply(&parts, &embed, 3);
    for (a, b) in [(0, 0), (0, 2), (1, 1), (1, 2), (2, 2), (2, 0)] {
        assert!((r[(a, b)] - t[(a, b)]).abs() < 1e-12);
    }
    assert_eq!(r[(0, 1)], 0.0);
    let zb = ZBlock::from_embedding(2, 3, &embed, 0.1);
    assert_eq!(zb.zeros, vec![(0, 1)]);
}

// ---- Z-update and ADMM ------------------------------------------------------------------

/// Two nodes, y = [x1, x2]; node 1 reads x2, node 2 reads x1; R_i over [x_other; x_self].
fn two_node_phi() -> impl Fn(&[AffMat]) -> SparseSym {
    congruence_phi(vec![selection_map(&[1, 0], 2), selection_map(&[0, 1], 2)])
}

fn phi_f64(z: &[DMatrix<f64>]) -> DMatrix<f64> {
    let t = [selection_map(&[1, 0], 2), selection_map(&[0, 1], 2)];
    z.iter()
        .zip(&t)
        .map(|(z, t)| t.transpose() * z * t)
        .fold(DMatrix::zeros(2, 2), |a, b| a + b)
}

#[test]
fn z_update_satisfies_the_network_lmi() {
    let rps = vec![
        DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.5, 1.0]),
        DMatrix::from_row_slice(2, 2, &[-0.2, 0.3, 0.3, 0.4]),
    ];
    let phi = two_node_phi();
    let eps = 1e-2;
    let blocks = vec![
        ZBlock {
            n_u: 1,
            mu: 0.05,
            zeros: vec![],
        },
        ZBlock {
            n_u: 1,
            mu: 0.05,
            zeros: vec![],
        },
    ];
    let z = z_update(&rps, &phi, eps, &blocks).unwrap();
    let a = -phi_f64(&z) - DMatrix::identity(2, 2) * eps;
    assert!(min_eig(&a) >= -1e-7, "−Φ(Z) − εI min eig {}", min_eig(&a));
    for zi in &z {
        assert!(zi[(0, 0)] >= 0.05 - 1e-7);
        assert_eq!(zi, &zi.transpose());
    }
    // Without blocks too.
    let z = z_update(&rps, &phi, eps, &[]).unwrap();
    assert!(min_eig(&(-phi_f64(&z) - DMatrix::identity(2, 2) * eps)) >= -1e-7);
    // A point already inside stays put.
    let inside = vec![
        DMatrix::from_row_slice(2, 2, &[0.5, 0.0, 0.0, -1.0]),
        DMatrix::from_row_slice(2, 2, &[0.5, 0.0, 0.0, -1.0]),
    ];
    let z = z_update(&inside, &phi, eps, &blocks).unwrap();
    assert!((&z[0] - &inside[0]).norm() < 1e-6);
}

/// ẋ1 = −x1 + ½x2, ẋ2 = −x2 + ½x1 (exact mode, one piece per node).
fn toy_nodes(h: usize) -> Vec<NodeLearner> {
    (0..2)
        .map(|i| {
            let samples = grid(9, 1.0)
                .into_iter()
                .map(|z| {
                    let f = vec![-z[1] + 0.5 * z[0]];
                    Sample::without_gain(z, f)
                })
                .collect();
            let piece = PieceData {
                x_pos: vec![1],
                embed: vec![0, 1],
                jac0: DMatrix::from_row_slice(1, 2, &[0.5, -1.0]),
                bv0: DMatrix::zeros(1, 0),
                samples,
            };
            let v = NeuralStorage::init(1, h, 2, &DMatrix::from_element(1, 1, 1.0), 30 + i);
            NodeLearner {
                pieces: vec![piece],
                n_u: 1,
                dim: 2,
                storage: v,
                gain: None,
            }
        })
        .collect()
}

#[test]
fn admm_converges_on_two_node_linear_network() {
    let mut nodes = toy_nodes(4);
    let phi = two_node_phi();
    let opts = AdmmOptions {
        eta: 1e-4,
        max_iter: 30,
        eps: 1e-2,
        mu: 1e-3,
        ..AdmmOptions::default()
    };
    let z0 = vec![DMatrix::zeros(2, 2), DMatrix::zeros(2, 2)];
    let seen = std::sync::Mutex::new(Vec::new());
    let res = admm(&mut nodes, &z0, &phi, &opts, &|k, r| {
        seen.lock().unwrap().push((k, r));
        true
    })
    .unwrap();
    assert!(res.converged, "residuals {:?}", res.residuals);
    assert!(
        res.residuals.len() <= 15,
        "{} iterations",
        res.residuals.len()
    );
    assert_eq!(seen.lock().unwrap().len(), res.residuals.len());
    let a = -phi_f64(&res.z) - DMatrix::identity(2, 2) * opts.eps;
    assert!(min_eig(&a) >= -1e-7);
    for (i, node) in nodes.iter().enumerate() {
        check_fit(node, &res.q[i], opts.mu);
    }
    // The final joint fit: one set of Q_p meeting both sides.
    let q = joint_fit(&nodes, &res.z, &phi, opts.eps, opts.mu).unwrap();
    let r: Vec<DMatrix<f64>> = nodes
        .iter()
        .zip(&q)
        .map(|(n, q)| assemble_supply(q, &n.embeds(), n.dim))
        .collect();
    assert!(min_eig(&(-phi_f64(&r) - DMatrix::identity(2, 2) * opts.eps)) >= -1e-7);
    for (node, qn) in nodes.iter().zip(&q) {
        check_fit(node, qn, opts.mu);
    }
}

/// ADMM with retraining: bit-identical on 1 and 2 rayon threads.
#[test]
fn admm_with_training_is_thread_count_independent() {
    let run = |threads: usize| {
        let mut nodes = toy_nodes(4);
        let phi = two_node_phi();
        let opts = AdmmOptions {
            eta: 1e-9,
            max_iter: 3,
            eps: 1e-2,
            train: Some(TrainOptions {
                epochs: 60,
                ..TrainOptions::default()
            }),
            seed: 5,
            ..AdmmOptions::default()
        };
        let z0 = vec![DMatrix::zeros(2, 2), DMatrix::zeros(2, 2)];
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let res = pool
            .install(|| admm(&mut nodes, &z0, &phi, &opts, &|_, _| true))
            .unwrap();
        (res, nodes)
    };
    let (a, na) = run(1);
    let (b, nb) = run(2);
    assert_eq!(
        a.residuals.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        b.residuals.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    );
    for i in 0..2 {
        assert_eq!(bits(&a.r[i]), bits(&b.r[i]));
        assert_eq!(bits(&a.z[i]), bits(&b.z[i]));
        assert_eq!(bits(&na[i].storage.w1), bits(&nb[i].storage.w1));
        assert_eq!(bits(&na[i].storage.w2), bits(&nb[i].storage.w2));
    }
    // Retraining happened (and was kept) at least once: the parallel path was exercised.
    assert!(a
        .stats
        .iter()
        .any(|s| s.train_loss.iter().any(Option::is_some)));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// ∂V/∂(W1, W2, P) of the central trainer's value terms, along a random direction,
    /// against dual numbers (V written independently in `v_generic`).
    #[test]
    fn value_param_grad_matches_duals(
        d in 1usize..5, h in 1usize..7, m in 1usize..4, seed in any::<u64>(), xs in x_dim()
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let v = rand_storage(&mut rng, d, h, m);
        let dir = rand_storage(&mut rng, d, h, m);
        let x = rand_vec(&mut rng, d, xs);
        let mk = |a: f64, b: f64| Dual64::new(a, b);
        let (w1, w2, p) = (lift(&v.w1, &dir.w1, mk), lift(&v.w2, &dir.w2, mk), lift(&v.p, &dir.p, mk));
        let xd: Vec<Dual64> = x.iter().map(|&a| Dual64::new(a, 0.0)).collect();
        let r = v_generic(&w1, &w2, &p, &xd);
        let mut w = Work::new(d, h, m);
        v.forward(&x, &vec![0.0; d], &mut w);
        prop_assert!(close(v.value_from(&x, &w), r.re, 1e-12));
        let mut g = ParamGrad::zeros(&v, 0);
        v.value_backward(&x, &w, 1.0, &mut g);
        let closed = dot(&g.w1, &dir.w1) + dot(&g.w2, &dir.w2) + dot(&g.p, &dir.p);
        prop_assert!(close(closed, r.eps, 1e-9), "closed {} vs dual {}", closed, r.eps);
    }
}

/// ẋ = −x − x³ on D = [−1, 1]: the central trainer meets the decrease on its target set and
/// the containment on the faces, its region covers most of D, and it is deterministic.
#[test]
fn central_training_meets_its_hinges_on_a_scalar_system() {
    let dec: Vec<CentralSample> = (0..=200)
        .map(|k| -1.0 + 2.0 * k as f64 / 200.0)
        .filter(|x: &f64| x.abs() > 1e-9)
        .map(|x| CentralSample {
            x: vec![x],
            f0: vec![-x - x * x * x],
            bv: DMatrix::zeros(1, 0),
        })
        .collect();
    let faces = vec![vec![-1.0], vec![1.0]];
    let p0 = DMatrix::from_element(1, 1, 0.5);
    let init = NeuralStorage::init(1, 4, 2, &p0, 3);
    let opts = CentralTrainOptions {
        epsilon: 0.01,
        ..CentralTrainOptions::default()
    };
    let res = train_central(&dec, &faces, &init, None, &opts);
    assert_eq!(res.decrease_violations, 0);
    assert_eq!(
        res.face_violations,
        0,
        "V(±1) = {}, {}",
        res.storage.value(&[-1.0]),
        res.storage.value(&[1.0])
    );
    assert!(res.storage.value(&[1.0]) >= 1.05 - 1e-9 && res.storage.value(&[-1.0]) >= 1.05 - 1e-9);
    assert!(res.inside > 0.8, "share of D with V <= 1: {}", res.inside);
    assert!(res.loss < 1e-2, "loss {}", res.loss);
    // The region term pushed V down inside: more of D below 1 than at the start (V = x²/2
    // + a small network, which is below 1 everywhere, but fails the faces).
    assert!(init.value(&[1.0]) < 1.0);
    let again = train_central(&dec, &faces, &init, None, &opts);
    assert_eq!(bits(&again.storage.w1), bits(&res.storage.w1));
    assert_eq!(bits(&again.storage.p), bits(&res.storage.p));
}

// ---- the "flat inside" shape ---------------------------------------------------------

#[test]
fn the_flat_inside_shape_keeps_the_quadratic_part_at_the_origin_and_adds_k_at_the_faces() {
    let p = DMatrix::from_row_slice(2, 2, &[1.5, 0.2, 0.2, 0.8]);
    let mut v = NeuralStorage::init(2, 6, 3, &p, 1);
    let half = [3.0, 0.5];
    assert!(v.shape_flat_inside(&half, 0.3));
    // The outputs cancel to first order: ∇²V(0) = 2(W1ᵀW2ᵀW2W1 + P) = 2P.
    let h0 = v.hessian_at_origin();
    assert!((&h0 - &p * 2.0).norm() < 1e-12, "{h0}");
    for (j, &hj) in half.iter().enumerate() {
        let mut x = vec![0.0; 2];
        x[j] = hj;
        let quad = p[(j, j)] * hj * hj;
        // At the face the network term is k times the quadratic part there.
        assert!(
            (v.value(&x) - 1.3 * quad).abs() < 1e-9 * quad,
            "{}",
            v.value(&x)
        );
        // Flat inside: at half the distance the network term is below 1/32 of its face
        // value (a sixth-power term gives 1/64; a quadratic one would give 1/4).
        x[j] = hj / 2.0;
        let net = v.value(&x) - p[(j, j)] * x[j] * x[j];
        assert!(net > 0.0 && net < 0.3 * quad / 32.0, "{net}");
        // Near 0 the output is 8β/27·(x/h)³, β = √(k·P_jj)·h / (3 tanh(1/3) − tanh 1).
        let beta = (0.3 * p[(j, j)]).sqrt() * hj / (3.0 * (1.0f64 / 3.0).tanh() - 1.0f64.tanh());
        x[j] = 0.01 * hj;
        let net = v.value(&x) - p[(j, j)] * x[j] * x[j];
        let cubic = 8.0 * beta / 27.0 * 1e-6;
        assert!(
            (net.sqrt() / cubic - 1.0).abs() < 1e-3,
            "{} against {cubic}",
            net.sqrt()
        );
    }
    // A box side of zero width has no shape.
    let mut flat = NeuralStorage::init(2, 6, 3, &p, 1);
    assert!(!flat.shape_flat_inside(&[3.0, 0.0], 0.3));
    // Too few hidden units or outputs for the state dimension: nothing changes.
    let mut small = NeuralStorage::init(2, 3, 3, &p, 1);
    let before = small.clone();
    assert!(!small.shape_flat_inside(&half, 0.3));
    assert_eq!(small, before);
}

/// A retraining that does not bring the fit closer (here: learning rate 0, so the trained
/// V_i is the one it started from) settles the node: it is not retrained again in the run.
#[test]
fn a_node_whose_retraining_was_not_kept_is_not_retrained_again() {
    let mut nodes = toy_nodes(4);
    let phi = two_node_phi();
    let opts = AdmmOptions {
        eta: 1e-12,
        max_iter: 4,
        eps: 1e-2,
        retrain_tol: 0.0,
        train: Some(TrainOptions {
            epochs: 5,
            lr: 0.0,
            ..TrainOptions::default()
        }),
        ..AdmmOptions::default()
    };
    let z0 = vec![DMatrix::from_element(2, 2, 0.3), DMatrix::zeros(2, 2)];
    let res = admm(&mut nodes, &z0, &phi, &opts, &|_, _| true).unwrap();
    assert!(res.stats.len() >= 2, "{:?}", res.residuals);
    assert_eq!(res.stats[0].futile, vec![true, true], "{:?}", res.stats[0]);
    for st in &res.stats[1..] {
        assert_eq!(st.futile, vec![false, false], "{st:?}");
        assert!(st.train_loss.iter().all(Option::is_none), "{st:?}");
    }
}
