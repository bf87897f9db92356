//! `netlyap basin`: the true basin of attraction inside the problem's domain, estimated by
//! simulation, and how much of it each certificate covers.
//!
//! Nothing here is part of a claim: these are measurements (Monte Carlo and numerical
//! integration) for comparing certified regions with what is stable.
//!
//! - **Integrator**: a linearly implicit, L-stable Rosenbrock method of order 2 (ROS2,
//!   γ = 1 + 1/√2) with its embedded first-order error estimate and the exact Jacobian of
//!   the network (symbolic derivatives), so the stiff case III (eigenvalues from −0.19 to
//!   −50 at the origin, more away from it) takes steps of the size of its slow modes.
//! - **Convergence criterion**: a trajectory converges when every state satisfies
//!   |x_j| ≤ 10⁻⁴·h_j (h_j the half-width of its domain) before t = 40/|Re λ| of the slowest
//!   eigenvalue λ of the linearisation (at least 20, at most 2000), or when it enters one of
//!   the certified regions Ω_c given (from there it converges, by the certificate); it
//!   diverges when a state leaves 10× its domain or stops being finite; otherwise it is
//!   counted as not converged.
//! - **Share**: the fraction p of uniform samples of the domain D that converge, with the
//!   95% Wilson interval.
//! - **Certified share**: vol(Ω_c)/vol(D) from [`log_volume`] (Monte Carlo in an ellipsoid
//!   containing Ω_c, so tiny regions are measured too), and vol(Ω_c)/vol(basin ∩ D) =
//!   that / p.
//! - **Inside check**: points sampled uniformly in Ω_c are simulated with the certificate's
//!   gains; each must converge, and Σ_i V_i must not increase along the trajectory (checked
//!   at every accepted step, up to 10⁻⁹ relative).

use std::path::Path;

use nalgebra::{DMatrix, DVector};
use num_rational::BigRational;
use num_traits::{One, ToPrimitive};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::certify::certificate::{
    mat_from_wire, AnyCertificate, CentralCertificate, Certificate, StorageCert,
};
use crate::certify::measure::log_volume;
use crate::model::expr::Tape;
use crate::model::network::{Coupling, Gains, Network};
use crate::model::problem::Problem;
use crate::sound::exact::parse_rational;
use crate::sound::query::{box_f64, node_box};
use crate::sound::storage::{qmat_f64, Storage, StorageF64};

/// Options of a basin estimate.
#[derive(Clone, Debug)]
pub struct BasinOptions {
    /// Uniform samples of the domain.
    pub samples: usize,
    /// Points sampled inside each certified region.
    pub inside: usize,
    /// Seed of the samples.
    pub seed: u64,
}

impl Default for BasinOptions {
    fn default() -> Self {
        BasinOptions {
            samples: 3000,
            inside: 200,
            seed: 1,
        }
    }
}

/// How one trajectory ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fate {
    /// Reached the convergence ball (or a certified region) at time `t`.
    Converged(f64),
    /// Left 10× the domain or stopped being finite at time `t`.
    Diverged(f64),
    /// Neither by the end time (or the integrator's step size collapsed).
    Undecided,
}

/// A certificate's region in f64: Σ_i V_i(x_i) ≤ c inside the boxes X_i, or, for a central
/// certificate, xᵀPx ≤ c.
#[derive(Clone, Debug)]
pub struct RegionF64 {
    storage: Vec<StorageF64>,
    exact: Vec<Storage>,
    /// A central certificate's P (then `storage` and `exact` are empty).
    central: Option<DMatrix<f64>>,
    /// A neural central certificate's V (its P is `central`).
    central_v: Option<StorageF64>,
    boxes: Vec<[f64; 2]>,
    scale: BigRational,
    level: f64,
    gains: Gains,
    /// The linearised model's M of a linearized-mode certificate (the inside check simulates
    /// the model the certificate is about).
    model: Option<DMatrix<f64>>,
}

impl RegionF64 {
    /// The boxes X_i stacked (central: D), one `[lo, hi]` per state.
    pub fn boxes(&self) -> &[[f64; 2]] {
        &self.boxes
    }

    /// The linearised model's M of a linearized-mode certificate (`None`: the true network).
    pub fn model(&self) -> Option<&DMatrix<f64>> {
        self.model.as_ref()
    }

    /// The boundary of the region's projection on the plane of states `ix`, `iy` (the
    /// others 0), by bisection along 361 rays from the origin out to `rmax` (a picture: the
    /// region is assumed star-shaped on the plane).
    pub fn boundary(&self, problem: &Problem, ix: usize, iy: usize, rmax: f64) -> Vec<(f64, f64)> {
        let n = problem.n_states();
        let point = |a: f64, b: f64| {
            let mut x = vec![0.0; n];
            x[ix] = a;
            x[iy] = b;
            x
        };
        (0..=360)
            .map(|k| {
                let th = k as f64 * std::f64::consts::PI / 180.0;
                let (c, s) = (th.cos(), th.sin());
                let (mut lo, mut hi) = (0.0, rmax);
                for _ in 0..50 {
                    let m = 0.5 * (lo + hi);
                    if self.contains(problem, &point(m * c, m * s)) {
                        lo = m;
                    } else {
                        hi = m;
                    }
                }
                (lo * c, lo * s)
            })
            .collect()
    }

    /// The secondary gains of the closed loop the region is about (`None`: all zero).
    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// The region and gains of a certificate of either kind (about `problem`).
    pub fn of_any(problem: &Problem, cert: &AnyCertificate) -> Result<RegionF64, String> {
        match cert {
            AnyCertificate::Compositional(c) => RegionF64::of(problem, c),
            AnyCertificate::Central(c) => RegionF64::of_central(problem, c),
        }
    }

    /// The region and gains of a central certificate: xᵀPx ≤ c, v = Kx (node i's rows).
    pub fn of_central(problem: &Problem, cert: &CentralCertificate) -> Result<RegionF64, String> {
        let n = problem.n_states();
        let storage = cert.storage.to_storage()?;
        let p = qmat_f64(storage.p());
        let central_v =
            matches!(cert.storage, StorageCert::Neural { .. }).then(|| storage.to_f64());
        if p.nrows() != n || p.ncols() != n {
            return Err(format!(
                "P must be {n}x{n} (the certificate is about another problem)"
            ));
        }
        let level = parse_rational(&cert.level)
            .map_err(|e| e.to_string())?
            .to_f64()
            .unwrap_or(0.0);
        let one = BigRational::one();
        let boxes = (0..problem.nodes.len())
            .flat_map(|i| box_f64(&node_box(problem, i, &one)))
            .collect();
        let k = mat_from_wire(&cert.gain)?;
        let any = k.iter().flatten().any(|v| !num_traits::Zero::is_zero(v));
        let k = qmat_f64(&k);
        let mut gains = Vec::new();
        let mut row = 0;
        for node in &problem.nodes {
            let r = node.secondary.len();
            if row + r > k.nrows() || (r > 0 && k.ncols() != n) {
                return Err("the gain does not fit the problem's secondary inputs".into());
            }
            gains.push(k.rows(row, r).into_owned());
            row += r;
        }
        Ok(RegionF64 {
            storage: vec![],
            exact: vec![],
            central: Some(p),
            central_v,
            boxes,
            scale: one,
            level,
            gains: any.then_some(gains),
            model: match &cert.linearized {
                Some(l) => Some(qmat_f64(&l.m.to_dense()?)),
                None => None,
            },
        })
    }

    /// The region and gains of `cert` (about `problem`).
    pub fn of(problem: &Problem, cert: &Certificate) -> Result<RegionF64, String> {
        if cert.nodes.len() != problem.nodes.len() {
            return Err("the certificate is about another problem (node count)".into());
        }
        let exact = cert
            .nodes
            .iter()
            .map(|n| n.storage.to_storage())
            .collect::<Result<Vec<_>, _>>()?;
        let scale = parse_rational(&cert.scale).map_err(|e| e.to_string())?;
        let level = parse_rational(&cert.level)
            .map_err(|e| e.to_string())?
            .to_f64()
            .unwrap_or(0.0);
        let boxes = (0..problem.nodes.len())
            .flat_map(|i| box_f64(&node_box(problem, i, &scale)))
            .collect();
        let mut gains = Vec::new();
        let mut any = false;
        for n in &cert.nodes {
            let k = qmat_f64(&mat_from_wire(&n.gain)?);
            any |= k.iter().any(|v| *v != 0.0);
            gains.push(k);
        }
        Ok(RegionF64 {
            storage: exact.iter().map(Storage::to_f64).collect(),
            exact,
            central: None,
            central_v: None,
            boxes,
            scale,
            level,
            gains: any.then_some(gains),
            model: match &cert.linearized {
                Some(l) => Some(qmat_f64(&l.m.to_dense()?)),
                None => None,
            },
        })
    }

    /// Σ_i V_i(x_i) (central: xᵀPx).
    pub fn value(&self, problem: &Problem, x: &[f64]) -> f64 {
        if let Some(v) = &self.central_v {
            return v.eval(x);
        }
        if let Some(p) = &self.central {
            let xv = DVector::from_column_slice(x);
            return xv.dot(&(p * &xv));
        }
        let mut v = 0.0;
        let mut off = 0;
        for (i, node) in problem.nodes.iter().enumerate() {
            let d = node.states.len();
            v += self.storage[i].eval(&x[off..off + d]);
            off += d;
        }
        v
    }

    /// x ∈ Ω_c.
    pub fn contains(&self, problem: &Problem, x: &[f64]) -> bool {
        x.iter()
            .zip(&self.boxes)
            .all(|(v, [l, h])| l <= v && v <= h)
            && self.value(problem, x) <= self.level
    }

    /// ln vol(Ω_c) (central quadratic: the ellipsoid's volume, exactly; it lies inside D;
    /// central neural: vol(D) times the share of 20 000 uniform points of D in Ω_c).
    pub fn log_volume(&self, problem: &Problem) -> f64 {
        if let Some(v) = &self.central_v {
            let mut rng = ChaCha8Rng::seed_from_u64(crate::certify::measure::BOX_SHARE_SEED);
            let share = crate::certify::measure::share_of_box(v, &self.boxes, self.level, &mut rng);
            let log_box: f64 = self.boxes.iter().map(|[l, h]| (h - l).ln()).sum();
            return log_box + share.ln();
        }
        match &self.central {
            Some(p) => {
                let n = p.nrows() as f64;
                let Some(ch) = p.clone().cholesky() else {
                    return f64::NEG_INFINITY;
                };
                let log_det: f64 = ch.l().diagonal().iter().map(|v| 2.0 * v.ln()).sum();
                0.5 * n * std::f64::consts::PI.ln()
                    - crate::certify::measure::ln_gamma(0.5 * n + 1.0)
                    + 0.5 * n * self.level.ln()
                    - 0.5 * log_det
            }
            None => log_volume(problem, &self.exact, &self.scale, self.level),
        }
    }

    /// The quadratic form of an ellipsoid containing Ω_c: Σ x_iᵀP_ix_i (central: P).
    fn ellipsoid(&self, problem: &Problem) -> DMatrix<f64> {
        if let Some(p) = &self.central {
            return p.clone();
        }
        let dim = problem.n_states();
        let mut p = DMatrix::zeros(dim, dim);
        let mut off = 0;
        for (i, st) in self.exact.iter().enumerate() {
            let d = problem.nodes[i].states.len();
            p.view_mut((off, off), (d, d)).copy_from(&qmat_f64(st.p()));
            off += d;
        }
        p
    }

    /// `n` points uniform in Ω_c (rejection from the ellipsoid Σ x_iᵀP_ix_i ≤ c ⊇ Ω_c).
    fn sample_inside(&self, problem: &Problem, n: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
        let dim = problem.n_states();
        let Some(chol) = self.ellipsoid(problem).cholesky() else {
            return vec![];
        };
        let lt = chol.l().transpose();
        let mut out = Vec::new();
        let mut tries = 0;
        while out.len() < n && tries < 1000 * n.max(1) {
            tries += 1;
            let g: Vec<f64> = (0..dim).map(|_| gaussian(rng)).collect();
            let norm = g.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-300);
            let r = rng.gen_range(0.0f64..1.0).powf(1.0 / dim as f64) * self.level.sqrt();
            let u = DVector::from_iterator(dim, g.iter().map(|v| v / norm * r));
            if let Some(x) = lt.clone().solve_upper_triangular(&u) {
                let x: Vec<f64> = x.iter().copied().collect();
                if self.contains(problem, &x) {
                    out.push(x);
                }
            }
        }
        out
    }
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let (u1, u2): (f64, f64) = (rng.gen_range(1e-12..1.0), rng.gen_range(0.0..1.0));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The network with its Jacobian, the domain and the convergence test.
pub struct Simulator<'a> {
    problem: &'a Problem,
    net: Network,
    jac: Tape,
    half: Vec<f64>,
    t_end: f64,
}

impl<'a> Simulator<'a> {
    /// The true network of `problem` with the gains `gains`.
    pub fn new(problem: &'a Problem, gains: &Gains) -> Result<Simulator<'a>, String> {
        Simulator::with_coupling(problem, gains, &Coupling::True)
    }

    /// The simulator of the network with the given coupling (the linearised model of a
    /// linearized-mode certificate: `Coupling::Linear(M)`).
    pub fn with_coupling(
        problem: &'a Problem,
        gains: &Gains,
        coupling: &Coupling,
    ) -> Result<Simulator<'a>, String> {
        let net = Network::new(problem, gains, coupling)?;
        let n = net.dim();
        let mut pool = net.pool.clone();
        let ids: Vec<_> = net
            .rhs
            .iter()
            .flat_map(|&f| (0..n as u32).map(move |k| (f, k)))
            .collect::<Vec<_>>()
            .into_iter()
            .map(|(f, k)| pool.deriv(f, k))
            .collect();
        let jac = Tape::new(&pool, &ids);
        let one = BigRational::one();
        let half = (0..problem.nodes.len())
            .flat_map(|i| box_f64(&node_box(problem, i, &one)))
            .map(|[l, h]| (-l).min(h))
            .collect();
        let slow = net
            .jacobian_at_origin()
            .complex_eigenvalues()
            .iter()
            .map(|z| z.re.abs())
            .fold(f64::INFINITY, f64::min);
        let t_end = if slow.is_finite() && slow > 0.0 {
            (40.0 / slow).clamp(20.0, 2000.0)
        } else {
            200.0
        };
        Ok(Simulator {
            problem,
            net,
            jac,
            half,
            t_end,
        })
    }

    /// The end time of every simulation.
    pub fn t_end(&self) -> f64 {
        self.t_end
    }

    fn f(&self, x: &[f64]) -> DVector<f64> {
        let mut dx = vec![0.0; x.len()];
        self.net.eval(x, &mut dx);
        DVector::from_vec(dx)
    }

    /// Simulate from `x0` with ROS2 until a fate is decided; `absorbing` regions count as
    /// converged; `monitor` (if any) must not increase along the accepted steps, else the
    /// second value is false.
    pub fn run(
        &self,
        x0: &[f64],
        absorbing: &[&RegionF64],
        monitor: Option<&RegionF64>,
    ) -> (Fate, bool) {
        let n = x0.len();
        let g = 1.0 + std::f64::consts::FRAC_1_SQRT_2;
        let (rtol, atol) = (1e-6, 1e-9);
        let mut x = DVector::from_column_slice(x0);
        let mut t = 0.0;
        let mut h = 1e-3;
        let mut monotone = true;
        let mut v_prev = monitor.map(|m| m.value(self.problem, x0));
        let mut steps = 0usize;
        while t < self.t_end && steps < 200_000 {
            steps += 1;
            let xs = x.as_slice();
            if xs.iter().zip(&self.half).all(|(v, h)| v.abs() <= 1e-4 * h)
                || absorbing.iter().any(|r| r.contains(self.problem, xs))
            {
                return (Fate::Converged(t), monotone);
            }
            if xs
                .iter()
                .zip(&self.half)
                .any(|(v, h)| !v.is_finite() || v.abs() > 10.0 * h)
            {
                return (Fate::Diverged(t), monotone);
            }
            let jv = self.jac.eval_f64(xs);
            let j = DMatrix::from_row_slice(n, n, &jv);
            let f0 = self.f(xs);
            let m = DMatrix::identity(n, n) - j * (g * h);
            let Some(lu) = Some(m.lu()).filter(|l| l.is_invertible()) else {
                h *= 0.5;
                if h < 1e-12 {
                    return (Fate::Undecided, monotone);
                }
                continue;
            };
            let Some(k1) = lu.solve(&f0) else {
                return (Fate::Undecided, monotone);
            };
            let x1 = &x + &k1 * h;
            let f1 = self.f(x1.as_slice());
            let Some(k2) = lu.solve(&(f1 - &k1 * 2.0)) else {
                return (Fate::Undecided, monotone);
            };
            let xn = &x + &k1 * (1.5 * h) + &k2 * (0.5 * h);
            // Embedded first-order solution x + h·k1: error h(k1 + k2)/2.
            let err = (&k1 + &k2) * (0.5 * h);
            let mut e = 0.0f64;
            for i in 0..n {
                let sc = atol + rtol * x[i].abs().max(xn[i].abs());
                e = e.max((err[i] / sc).abs());
            }
            if !e.is_finite() {
                h *= 0.25;
                if h < 1e-12 {
                    return (Fate::Diverged(t), monotone);
                }
                continue;
            }
            if e <= 1.0 {
                t += h;
                x = xn;
                if let (Some(m), Some(vp)) = (monitor, v_prev) {
                    let v = m.value(self.problem, x.as_slice());
                    if v > vp * (1.0 + 1e-9) + 1e-300 {
                        monotone = false;
                    }
                    v_prev = Some(v);
                }
            }
            let fac = (0.9 / e.max(1e-10).sqrt()).clamp(0.2, 5.0);
            h = (h * fac).min(self.t_end - t + 1e-12).max(1e-12);
        }
        (Fate::Undecided, monotone)
    }
}

/// The 95% Wilson interval of k successes in n trials.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (k as f64, n as f64);
    let z = 1.959_963_984_540_054;
    let p = k / n;
    let den = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / den;
    let w = z * ((p * (1.0 - p) + z * z / (4.0 * n)) / n).sqrt() / den;
    ((c - w).max(0.0), (c + w).min(1.0))
}

/// The basin estimate of one closed loop.
#[derive(Clone, Debug)]
pub struct Basin {
    /// Samples that converged, diverged, stayed undecided.
    pub converged: usize,
    /// See `converged`.
    pub diverged: usize,
    /// See `converged`.
    pub undecided: usize,
    /// The share p and its 95% Wilson interval.
    pub share: (f64, f64, f64),
    /// The end time of the simulations.
    pub t_end: f64,
}

/// Estimate the basin of the closed loop with `gains` inside the domain.
pub fn basin(
    problem: &Problem,
    gains: &Gains,
    opts: &BasinOptions,
    absorbing: &[&RegionF64],
) -> Result<Basin, String> {
    let sim = Simulator::new(problem, gains)?;
    let one = BigRational::one();
    let dom: Vec<[f64; 2]> = (0..problem.nodes.len())
        .flat_map(|i| box_f64(&node_box(problem, i, &one)))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let pts: Vec<Vec<f64>> = (0..opts.samples)
        .map(|_| dom.iter().map(|[l, h]| rng.gen_range(*l..=*h)).collect())
        .collect();
    use rayon::prelude::*;
    let fates: Vec<Fate> = pts
        .par_iter()
        .map(|x| sim.run(x, absorbing, None).0)
        .collect();
    let converged = fates
        .iter()
        .filter(|f| matches!(f, Fate::Converged(_)))
        .count();
    let diverged = fates
        .iter()
        .filter(|f| matches!(f, Fate::Diverged(_)))
        .count();
    let n = fates.len();
    let (lo, hi) = wilson(converged, n);
    Ok(Basin {
        converged,
        diverged,
        undecided: n - converged - diverged,
        share: (converged as f64 / n.max(1) as f64, lo, hi),
        t_end: sim.t_end(),
    })
}

/// What one certificate covers.
#[derive(Clone, Debug)]
pub struct Coverage {
    /// ln vol(Ω_c) − ln vol(D).
    pub log_share_domain: f64,
    /// Points sampled in Ω_c, how many converged, and on how many Σ V_i never increased.
    pub inside: (usize, usize, usize),
}

/// Check a certificate's region against simulation: its share of the domain and the inside
/// check.
pub fn coverage(
    problem: &Problem,
    region: &RegionF64,
    opts: &BasinOptions,
) -> Result<Coverage, String> {
    let one = BigRational::one();
    let log_dom: f64 = (0..problem.nodes.len())
        .flat_map(|i| box_f64(&node_box(problem, i, &one)))
        .map(|[l, h]| (h - l).ln())
        .sum();
    let coupling = match &region.model {
        Some(m) => Coupling::Linear(m.clone()),
        None => Coupling::True,
    };
    let sim = Simulator::with_coupling(problem, &region.gains, &coupling)?;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0x696e_7369_6465);
    let pts = region.sample_inside(problem, opts.inside, &mut rng);
    use rayon::prelude::*;
    let res: Vec<(Fate, bool)> = pts
        .par_iter()
        .map(|x| sim.run(x, &[], Some(region)))
        .collect();
    let conv = res
        .iter()
        .filter(|(f, _)| matches!(f, Fate::Converged(_)))
        .count();
    let mono = res.iter().filter(|(_, m)| *m).count();
    Ok(Coverage {
        log_share_domain: region.log_volume(problem) - log_dom,
        inside: (pts.len(), conv, mono),
    })
}

/// Read a certificate file (per-node).
pub fn read_certificate(path: &Path) -> Result<Certificate, String> {
    match read_any_certificate(path)? {
        AnyCertificate::Compositional(c) => Ok(c),
        AnyCertificate::Central(_) => Err(format!(
            "{}: a central certificate, where a per-node one is needed",
            path.display()
        )),
    }
}

/// Read a certificate file of either kind.
pub fn read_any_certificate(path: &Path) -> Result<AnyCertificate, String> {
    let f = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{f}: cannot read: {e}"))?;
    AnyCertificate::from_json(&text).map_err(|e| format!("{f}:{}:{}: {e}", e.line(), e.column()))
}

fn sci(x: f64) -> String {
    if x == 0.0 || (1e-3..1e4).contains(&x.abs()) {
        format!("{x:.4}")
    } else {
        format!("{x:.3e}")
    }
}

/// `netlyap basin PROBLEM [--cert CERT]… [--samples N] [--inside M] [--seed S]`: prints the
/// basin estimate of every closed loop the certificates define (K = 0 first), and per
/// certificate its shares and the inside check. Exit code 1 when a point sampled inside a
/// certified region does not converge or Σ V_i increases along it.
pub fn command(
    path: &Path,
    certs: &[std::path::PathBuf],
    opts: &BasinOptions,
) -> Result<(), crate::tools::cli::CliError> {
    use crate::tools::cli::CliError;
    let p = Problem::from_file(path)?;
    let mut regions = Vec::new();
    for c in certs {
        let cert = read_any_certificate(c).map_err(CliError::input)?;
        let sha = match &cert {
            AnyCertificate::Compositional(x) => &x.problem.sha256,
            AnyCertificate::Central(x) => &x.problem.sha256,
        };
        if sha != &p.sha256 {
            return Err(CliError::input(format!(
                "{}: the certificate is about another problem file (sha256 {sha})",
                c.display(),
            )));
        }
        let r = RegionF64::of_any(&p, &cert)
            .map_err(|e| CliError::input(format!("{}: {e}", c.display())))?;
        regions.push((c.display().to_string(), r));
    }
    // One basin per distinct closed loop (K = 0, and each certificate's nonzero gains).
    let mut loops: Vec<Gains> = vec![None];
    for (_, r) in &regions {
        if !loops.contains(&r.gains) {
            loops.push(r.gains.clone());
        }
    }
    let mut basins = Vec::new();
    let mut out = String::new();
    for g in &loops {
        let absorbing: Vec<&RegionF64> = regions
            .iter()
            .map(|(_, r)| r)
            .filter(|r| &r.gains == g)
            .collect();
        let b = basin(&p, g, opts, &absorbing).map_err(CliError::failed)?;
        out += &format!(
            "basin of {} ({}): {}/{} samples of the domain converge ({} diverge, {} undecided by t = {:.0}); share {:.4} [{:.4}, {:.4}] (95% Wilson)\n",
            p.name,
            if g.is_none() { "the true network, K = 0".to_string() } else { "the true network with a certificate's gains".to_string() },
            b.converged,
            opts.samples,
            b.diverged,
            b.undecided,
            b.t_end,
            b.share.0,
            b.share.1,
            b.share.2
        );
        basins.push((g.clone(), b));
    }
    let mut failed = false;
    for (name, r) in &regions {
        let cov = coverage(&p, r, opts).map_err(CliError::failed)?;
        let b = &basins
            .iter()
            .find(|(g, _)| g == &r.gains)
            .expect("every loop has a basin")
            .1;
        let dom = cov.log_share_domain.exp();
        let ok = cov.inside.1 == cov.inside.0 && cov.inside.2 == cov.inside.0;
        failed |= !ok;
        out += &format!(
            "{name}: vol(Ω_c)/vol(D) = {} (ln {:.3}); vol(Ω_c)/vol(basin ∩ D) = {} [{}, {}]; {}/{} points sampled in Ω_c converge{}, {} non-increasing along {}/{}{}\n",
            sci(dom),
            cov.log_share_domain,
            sci(dom / b.share.0.max(1e-300)),
            sci(dom / b.share.2.max(1e-300)),
            sci(dom / b.share.1.max(1e-300)),
            cov.inside.1,
            cov.inside.0,
            if r.model.is_some() { " (in the linearised model the certificate is about)" } else { "" },
            if r.central.is_some() { "V" } else { "Σ V_i" },
            cov.inside.2,
            cov.inside.0,
            if ok { "" } else { "  ← NOT CONFIRMED" }
        );
    }
    out += "criterion: converged when every |x_j| ≤ 1e-4·(half-width of its domain), or inside a certified Ω_c; diverged beyond 10× the domain; ROS2 (L-stable Rosenbrock), rtol 1e-6, atol 1e-9\n";
    crate::tools::cli::emit(None, &out)?;
    if failed {
        return Err(CliError::failed(
            "a point sampled inside a certified region did not confirm it",
        ));
    }
    Ok(())
}
