//! Numerical simulation of a network given as a right-hand side `ẋ = f(t, x)`.
//!
//! This module is a *producer* like everything else in the crate: trajectories are pictures
//! and sanity checks, never part of a proof. Integration uses the adaptive Dormand–Prince 5(4)
//! method of `ode_solvers` with its own dense output (order 4) at a fixed output spacing.
//!
//! Failures are data ([`SimError`]), never panics: bad options, a state or right-hand side that
//! stops being finite (blow-up), a collapsing step size, too many steps, or stiffness.
//!
//! Files are written with the crate's atomic writer ([`crate::certify::output::write_atomic`]).

use std::cell::Cell;
use std::fmt;
use std::io;
use std::path::Path;

use nalgebra::DVector;

use crate::certify::output::write_atomic_streaming;
use ode_solvers::dop_shared::IntegrationError;
use ode_solvers::{Dopri5, OutputType, System};

/// Largest number of output points [`simulate`] accepts (`t_end / output_dt`).
///
/// This bounds memory and guarantees `output_dt` is far above the floating-point spacing of
/// `t_end` (ode_solvers advances output times by repeated addition).
pub const MAX_OUTPUT_POINTS: f64 = 1e7;

/// Step budget used when `max_step` does not demand more.
const BASE_MAX_STEPS: u32 = 100_000;

/// Options for [`simulate`]. Integration always starts at `t = 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimOptions {
    /// Final time (must be finite and `> 0`).
    pub t_end: f64,
    /// Relative tolerance of the step-size control (`≥ 0`, finite).
    pub rtol: f64,
    /// Absolute tolerance of the step-size control (`≥ 0`, finite; `rtol + atol > 0`).
    pub atol: f64,
    /// Largest step the integrator may take (`None`: up to `t_end`). Must be finite and `> 0`.
    pub max_step: Option<f64>,
    /// Spacing of the dense output: states are reported at `0, dt, 2·dt, …` up to `t_end`
    /// (finite, `> 0`, and `t_end / output_dt ≤` [`MAX_OUTPUT_POINTS`]).
    pub output_dt: f64,
}

impl Default for SimOptions {
    /// `t_end = 10`, `rtol = 1e-8`, `atol = 1e-10`, no step limit, `output_dt = 0.01`.
    fn default() -> Self {
        SimOptions {
            t_end: 10.0,
            rtol: 1e-8,
            atol: 1e-10,
            max_step: None,
            output_dt: 0.01,
        }
    }
}

/// A sampled solution: `x[k]` is the state at time `t[k]`.
///
/// Times are those produced by the dense output of `ode_solvers`: `0, dt, 2·dt, …` obtained by
/// repeated addition (so `t[k]` may differ from `k·dt` in the last bits). `t_end` itself is the
/// last time when it is a multiple of `dt` (up to rounding); otherwise the last time is the
/// largest multiple of `dt` below `t_end`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    /// Output times, increasing, starting at 0.
    pub t: Vec<f64>,
    /// States, one vector per output time.
    pub x: Vec<Vec<f64>>,
}

impl Trajectory {
    /// Number of output points.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True when there are no output points.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The last output point `(t, x)`, if any.
    pub fn last(&self) -> Option<(f64, &[f64])> {
        match (self.t.last(), self.x.last()) {
            (Some(&t), Some(x)) => Some((t, x.as_slice())),
            _ => None,
        }
    }
}

/// Why a simulation failed.
#[derive(Debug, Clone, PartialEq)]
pub enum SimError {
    /// The options or the initial state are unusable (message says which).
    BadOptions(String),
    /// The state or the right-hand side stopped being finite (blow-up) at about time `t`.
    NonFinite {
        /// Approximate time at which a non-finite value was first seen.
        t: f64,
        /// What was non-finite.
        detail: String,
    },
    /// The step size became too small relative to `t` (a singularity, a blow-up in finite
    /// time, or a right-hand side that returns NaN/∞ beyond some time).
    StepSizeTooSmall {
        /// Time reached.
        t: f64,
        /// Last time at which the right-hand side was evaluated on or returned a non-finite
        /// value (also during rejected trial steps), if ever.
        last_non_finite_rhs: Option<f64>,
    },
    /// The step budget was exhausted before `t_end`.
    MaxStepsReached {
        /// Time reached.
        t: f64,
        /// Step attempts made (accepted and rejected).
        steps: u32,
    },
    /// Dormand–Prince detected stiffness and gave up.
    Stiff {
        /// Time reached.
        t: f64,
    },
}

impl fmt::Display for SimError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SimError::BadOptions(msg) => write!(f, "bad simulation options: {msg}"),
            SimError::NonFinite { t, detail } => {
                write!(f, "solution blew up near t = {t}: {detail}")
            }
            SimError::StepSizeTooSmall {
                t,
                last_non_finite_rhs,
            } => {
                write!(
                    f,
                    "step size became too small at t = {t} (singular or blowing-up solution?)"
                )?;
                if let Some(tb) = last_non_finite_rhs {
                    write!(
                        f,
                        "; the right-hand side last saw or returned a non-finite value at t = {tb}"
                    )?;
                }
                Ok(())
            }
            SimError::MaxStepsReached { t, steps } => write!(
                f,
                "maximum number of steps reached ({steps} step attempts) at t = {t}; \
                 loosen the tolerances or shorten t_end"
            ),
            SimError::Stiff { t } => write!(
                f,
                "the problem appears stiff at t = {t}; the explicit Dormand-Prince method gave up"
            ),
        }
    }
}

impl std::error::Error for SimError {}

fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Adapter from a slice closure to the `ode_solvers` system trait.
struct RhsSystem<'a, F> {
    f: &'a F,
    /// Last time the right-hand side saw or produced a non-finite value.
    last_bad_eval: &'a Cell<Option<f64>>,
    /// Set (with an approximate time) once an accepted output is non-finite; stops integration.
    blow_up: &'a Cell<Option<f64>>,
}

impl<F: Fn(f64, &[f64], &mut [f64])> System<f64, DVector<f64>> for RhsSystem<'_, F> {
    fn system(&self, t: f64, y: &DVector<f64>, dy: &mut DVector<f64>) {
        dy.fill(0.0);
        (self.f)(t, y.as_slice(), dy.as_mut_slice());
        if !all_finite(y.as_slice()) || !all_finite(dy.as_slice()) {
            self.last_bad_eval.set(Some(t));
        }
    }

    fn solout(&mut self, t: f64, y: &DVector<f64>, dy: &DVector<f64>) -> bool {
        if self.blow_up.get().is_some() {
            return true;
        }
        if !all_finite(y.as_slice()) || !all_finite(dy.as_slice()) {
            self.blow_up.set(Some(t));
            return true;
        }
        false
    }
}

fn check_options(x0: &[f64], opts: &SimOptions) -> Result<(), SimError> {
    let bad = |m: String| Err(SimError::BadOptions(m));
    if !(opts.t_end.is_finite() && opts.t_end > 0.0) {
        return bad(format!("t_end must be finite and > 0 (got {})", opts.t_end));
    }
    if !(opts.output_dt.is_finite() && opts.output_dt > 0.0) {
        return bad(format!(
            "output_dt must be finite and > 0 (got {})",
            opts.output_dt
        ));
    }
    if opts.t_end / opts.output_dt > MAX_OUTPUT_POINTS {
        return bad(format!(
            "t_end / output_dt = {} exceeds the limit of {MAX_OUTPUT_POINTS} output points",
            opts.t_end / opts.output_dt
        ));
    }
    if !(opts.rtol.is_finite() && opts.rtol >= 0.0) {
        return bad(format!("rtol must be finite and >= 0 (got {})", opts.rtol));
    }
    if !(opts.atol.is_finite() && opts.atol >= 0.0) {
        return bad(format!("atol must be finite and >= 0 (got {})", opts.atol));
    }
    if opts.rtol == 0.0 && opts.atol == 0.0 {
        return bad("rtol and atol cannot both be 0".to_string());
    }
    if let Some(h) = opts.max_step {
        if !(h.is_finite() && h > 0.0) {
            return bad(format!("max_step must be finite and > 0 (got {h})"));
        }
    }
    if x0.is_empty() {
        return bad("the initial state is empty".to_string());
    }
    if let Some(i) = x0.iter().position(|v| !v.is_finite()) {
        return bad(format!(
            "the initial state is not finite (x0[{i}] = {})",
            x0[i]
        ));
    }
    Ok(())
}

/// Integrates `ẋ = rhs(t, x)` from `x(0) = x0` to `opts.t_end`, like [`simulate`], but also
/// returns what was computed before a failure.
///
/// The trajectory holds every finite output point up to the failure (empty for bad options).
/// `rhs(t, x, dx)` must write `ẋ` into `dx` (which is zeroed before each call).
pub fn simulate_partial<F: Fn(f64, &[f64], &mut [f64])>(
    rhs: F,
    x0: &[f64],
    opts: &SimOptions,
) -> (Trajectory, Option<SimError>) {
    if let Err(e) = check_options(x0, opts) {
        return (Trajectory::default(), Some(e));
    }
    let n = x0.len();

    // A non-finite derivative at the start would only show up as a collapsing step size.
    let mut dx0 = vec![0.0; n];
    rhs(0.0, x0, &mut dx0);
    if let Some(i) = dx0.iter().position(|v| !v.is_finite()) {
        let e = SimError::NonFinite {
            t: 0.0,
            detail: format!(
                "the right-hand side at x0 is not finite (component {i} = {})",
                dx0[i]
            ),
        };
        return (Trajectory::default(), Some(e));
    }

    let h_max = opts.max_step.unwrap_or(opts.t_end).min(opts.t_end);
    let needed = (opts.t_end / h_max).ceil() * 2.0 + 1000.0;
    let n_max = if needed > f64::from(BASE_MAX_STEPS) {
        if needed >= f64::from(u32::MAX) {
            u32::MAX - 1
        } else {
            needed as u32
        }
    } else {
        BASE_MAX_STEPS
    };

    let last_bad_eval = Cell::new(None);
    let blow_up = Cell::new(None);
    let system = RhsSystem {
        f: &rhs,
        last_bad_eval: &last_bad_eval,
        blow_up: &blow_up,
    };
    let mut stepper = Dopri5::from_param(
        system,
        0.0,
        opts.t_end,
        opts.output_dt,
        DVector::from_column_slice(x0),
        opts.rtol,
        opts.atol,
        0.9,  // safety factor (ode_solvers default)
        0.04, // beta of the PI controller (default)
        0.2,  // fac_min (default)
        10.0, // fac_max (default)
        h_max,
        0.0, // initial step: automatic
        n_max,
        1000, // stiffness test every 1000 accepted steps (default)
        OutputType::Dense,
    );
    let result = stepper.integrate();

    // Collect the finite prefix of the dense output.
    let mut traj = Trajectory::default();
    let mut first_bad = None;
    for (&t, y) in stepper.x_out().iter().zip(stepper.y_out()) {
        if !t.is_finite() || !all_finite(y.as_slice()) {
            first_bad = Some(t);
            break;
        }
        traj.t.push(t);
        traj.x.push(y.as_slice().to_vec());
    }

    let err = match result {
        Err(IntegrationError::MaxNumStepReached { x, n_step }) => Some(SimError::MaxStepsReached {
            t: x,
            steps: n_step,
        }),
        Err(IntegrationError::StepSizeUnderflow { x }) => Some(SimError::StepSizeTooSmall {
            t: x,
            last_non_finite_rhs: last_bad_eval.get(),
        }),
        Err(IntegrationError::StiffnessDetected { x }) => Some(SimError::Stiff { t: x }),
        Ok(_) => {
            if let Some(t) = first_bad {
                Some(SimError::NonFinite {
                    t,
                    detail: "the interpolated state is not finite".to_string(),
                })
            } else {
                blow_up.get().map(|t| SimError::NonFinite {
                    t,
                    detail: "the state or its derivative became non-finite".to_string(),
                })
            }
        }
    };
    (traj, err)
}

/// Integrates `ẋ = rhs(t, x)` from `x(0) = x0` to `opts.t_end` with adaptive Dormand–Prince
/// 5(4), reporting the state every `opts.output_dt` (dense output; see [`Trajectory`]).
///
/// `rhs(t, x, dx)` must write `ẋ` into `dx` (which is zeroed before each call).
///
/// # Errors
/// [`SimError::BadOptions`] for unusable options or a non-finite/empty `x0`;
/// [`SimError::NonFinite`] when the solution or its derivative stops being finite;
/// [`SimError::StepSizeTooSmall`], [`SimError::MaxStepsReached`], [`SimError::Stiff`] when
/// the integrator gives up. Use [`simulate_partial`] to keep the points computed before a
/// failure.
pub fn simulate<F: Fn(f64, &[f64], &mut [f64])>(
    rhs: F,
    x0: &[f64],
    opts: &SimOptions,
) -> Result<Trajectory, SimError> {
    match simulate_partial(rhs, x0, opts) {
        (traj, None) => Ok(traj),
        (_, Some(e)) => Err(e),
    }
}

// ---------------------------------------------------------------------------------------------
// CSV
// ---------------------------------------------------------------------------------------------

/// Formats `v` so that `str::parse::<f64>` gives back the same bits: Rust's shortest
/// round-trip `{}` for ordinary magnitudes, its shortest round-trip `{:e}` for very small or
/// very large ones (where `{}` would print hundreds of digits).
fn push_f64(out: &mut String, v: f64) {
    use std::fmt::Write as _;
    let a = v.abs();
    let _ = if v == 0.0 || !v.is_finite() || (1e-5..1e16).contains(&a) {
        write!(out, "{v}")
    } else {
        write!(out, "{v:e}")
    };
}

/// Quotes a CSV field when needed (RFC 4180).
fn push_csv_field(out: &mut String, s: &str) {
    if s.contains([',', '"', '\n', '\r']) {
        out.push('"');
        out.push_str(&s.replace('"', "\"\""));
        out.push('"');
    } else {
        out.push_str(s);
    }
}

/// Writes `traj` as CSV to `path`, atomically (see [`crate::certify::output::write_atomic`]).
///
/// Header `t,<names...>` (names quoted per RFC 4180 if they contain `,`, `"` or newlines),
/// then one row per output time. Numbers round-trip exactly through `str::parse::<f64>`
/// (shortest `{}` form, or shortest `{:e}` form below 1e-5 / from 1e16 in magnitude).
///
/// # Errors
/// `InvalidInput` if `names` does not match the state dimension or `t`/`x` lengths differ
/// (nothing is written); otherwise any I/O error.
pub fn write_csv(path: &Path, names: &[String], traj: &Trajectory) -> Result<(), io::Error> {
    let invalid = |m: String| io::Error::new(io::ErrorKind::InvalidInput, m);
    if traj.t.len() != traj.x.len() {
        return Err(invalid(format!(
            "trajectory has {} times but {} states",
            traj.t.len(),
            traj.x.len()
        )));
    }
    if let Some(k) = traj.x.iter().position(|row| row.len() != names.len()) {
        return Err(invalid(format!(
            "state {k} has {} components but {} names were given",
            traj.x[k].len(),
            names.len()
        )));
    }
    write_atomic_streaming(path, |w| {
        let mut line = String::from("t");
        for name in names {
            line.push(',');
            push_csv_field(&mut line, name);
        }
        line.push('\n');
        w.write_all(line.as_bytes())?;
        for (t, row) in traj.t.iter().zip(&traj.x) {
            line.clear();
            push_f64(&mut line, *t);
            for v in row {
                line.push(',');
                push_f64(&mut line, *v);
            }
            line.push('\n');
            w.write_all(line.as_bytes())?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::certify::output::write_atomic;
    use nalgebra::{DMatrix, Matrix3, Vector3};
    use std::fs;

    fn opts(t_end: f64) -> SimOptions {
        SimOptions {
            t_end,
            ..SimOptions::default()
        }
    }

    fn check_grid(traj: &Trajectory, o: &SimOptions, x0: &[f64]) {
        assert_eq!(traj.t.len(), traj.x.len());
        assert_eq!(traj.t[0], 0.0);
        assert_eq!(traj.x[0], x0);
        let expected = (o.t_end / o.output_dt).round() as usize + 1;
        assert_eq!(traj.len(), expected, "number of output points");
        for (k, w) in traj.t.windows(2).enumerate() {
            assert!((w[1] - w[0] - o.output_dt).abs() < 1e-9, "spacing at {k}");
        }
        let (t_last, _) = traj.last().unwrap();
        assert!((t_last - o.t_end).abs() < 1e-9, "last time {t_last}");
    }

    #[test]
    fn damped_oscillator_matches_closed_form() {
        // ẍ + 2ζω ẋ + ω² x = 0 as a first-order system.
        let (w, z) = (2.0_f64, 0.1_f64);
        let sigma = z * w;
        let wd = w * (1.0 - z * z).sqrt();
        let rhs = |_t: f64, x: &[f64], dx: &mut [f64]| {
            dx[0] = x[1];
            dx[1] = -w * w * x[0] - 2.0 * z * w * x[1];
        };
        let x0 = [1.0, -0.5];
        let o = opts(10.0);
        let traj = simulate(rhs, &x0, &o).unwrap();
        check_grid(&traj, &o, &x0);
        let c1 = x0[0];
        let c2 = (x0[1] + sigma * x0[0]) / wd;
        let mut max_err = 0.0_f64;
        for (t, x) in traj.t.iter().zip(&traj.x) {
            let (e, c, s) = ((-sigma * t).exp(), (wd * t).cos(), (wd * t).sin());
            let pos = e * (c1 * c + c2 * s);
            let vel = e * ((-sigma * c1 + wd * c2) * c + (-sigma * c2 - wd * c1) * s);
            max_err = max_err.max((x[0] - pos).abs()).max((x[1] - vel).abs());
        }
        assert!(max_err < 1e-6, "max error {max_err}");
    }

    #[test]
    fn diagonalisable_3x3_matches_eigen_solution() {
        // A = V D V⁻¹ with known eigenvectors V and eigenvalues D; x(t) = V e^{Dt} V⁻¹ x0.
        let v = Matrix3::new(1.0, 0.5, 0.0, 0.2, 1.0, -0.4, -0.3, 0.1, 1.0);
        let d = Vector3::new(-1.0, -0.3, -2.5);
        let v_inv = v.try_inverse().unwrap();
        let a = v * Matrix3::from_diagonal(&d) * v_inv;
        // Cross-check the construction with nalgebra's eigenvalue routine.
        let mut ev: Vec<f64> = a.complex_eigenvalues().iter().map(|c| c.re).collect();
        ev.sort_by(f64::total_cmp);
        for (e, want) in ev.iter().zip([-2.5, -1.0, -0.3]) {
            assert!((e - want).abs() < 1e-10);
        }
        let ad = DMatrix::from_iterator(3, 3, a.iter().copied());
        let rhs = move |_t: f64, x: &[f64], dx: &mut [f64]| {
            for i in 0..3 {
                dx[i] = (0..3).map(|j| ad[(i, j)] * x[j]).sum();
            }
        };
        let x0 = [0.7, -1.2, 2.0];
        let o = SimOptions {
            t_end: 5.0,
            output_dt: 0.05,
            ..SimOptions::default()
        };
        let traj = simulate(rhs, &x0, &o).unwrap();
        check_grid(&traj, &o, &x0);
        let c = v_inv * Vector3::from_column_slice(&x0);
        let mut max_err = 0.0_f64;
        for (t, x) in traj.t.iter().zip(&traj.x) {
            let e = Vector3::new(
                c[0] * (d[0] * t).exp(),
                c[1] * (d[1] * t).exp(),
                c[2] * (d[2] * t).exp(),
            );
            let exact = v * e;
            for i in 0..3 {
                max_err = max_err.max((x[i] - exact[i]).abs());
            }
        }
        assert!(max_err < 1e-6, "max error {max_err}");
    }

    #[test]
    fn max_step_is_honoured_and_non_multiple_t_end() {
        let rhs = |_t: f64, x: &[f64], dx: &mut [f64]| dx[0] = -x[0];
        let o = SimOptions {
            t_end: 1.005,
            max_step: Some(1e-3),
            output_dt: 0.1,
            ..SimOptions::default()
        };
        let traj = simulate(rhs, &[1.0], &o).unwrap();
        assert_eq!(traj.len(), 11); // 0, 0.1, …, 1.0
        for (t, x) in traj.t.iter().zip(&traj.x) {
            assert!((x[0] - (-t).exp()).abs() < 1e-8);
        }
    }

    #[test]
    fn origin_stays_at_origin() {
        // Nonlinear network-like right-hand side with f(0) = 0.
        let rhs = |_t: f64, x: &[f64], dx: &mut [f64]| {
            dx[0] = -x[0] + x[1].tanh() * x[0];
            dx[1] = -2.0 * x[1] + x[0].sin() + x[2] * x[2] * x[2];
            dx[2] = -x[2] - x[0] * x[1];
        };
        let x0 = [0.0; 3];
        let o = opts(20.0);
        let traj = simulate(rhs, &x0, &o).unwrap();
        check_grid(&traj, &o, &x0);
        assert!(traj.x.iter().all(|x| x.iter().all(|&v| v == 0.0)));
    }

    #[test]
    fn finite_time_blow_up_is_an_error_not_a_panic() {
        // ẋ = x², x(0) = 1: x = 1/(1 - t) blows up at t = 1.
        let rhs = |_t: f64, x: &[f64], dx: &mut [f64]| dx[0] = x[0] * x[0];
        let (partial, err) = simulate_partial(rhs, &[1.0], &opts(2.0));
        let err = err.expect("blow-up must be reported");
        let t = match &err {
            SimError::NonFinite { t, .. }
            | SimError::StepSizeTooSmall { t, .. }
            | SimError::MaxStepsReached { t, .. } => *t,
            other => panic!("unexpected error {other:?}"),
        };
        assert!((t - 1.0).abs() < 1e-3, "failure time {t}");
        assert!(!err.to_string().is_empty());
        // The partial trajectory is finite and tracks the exact solution before the blow-up.
        assert!(partial.len() > 90 && partial.len() <= 101);
        for (t, x) in partial.t.iter().zip(&partial.x) {
            assert!(x[0].is_finite());
            if *t <= 0.9 {
                assert!((x[0] - 1.0 / (1.0 - t)).abs() < 1e-6 * x[0]);
            }
        }
        assert!(simulate(rhs, &[1.0], &opts(2.0)).is_err());
    }

    #[test]
    fn overflow_to_infinity_is_reported() {
        // ẋ = 1e307: the state overflows to ∞ near t = 18 within an *accepted* step (the error
        // estimate of a constant field is 0), so the dense output turns non-finite.
        let rhs = |_t: f64, _x: &[f64], dx: &mut [f64]| dx[0] = 1e307;
        let o = SimOptions {
            t_end: 100.0,
            atol: 1e300,
            output_dt: 0.5,
            ..SimOptions::default()
        };
        let (partial, err) = simulate_partial(rhs, &[0.0], &o);
        let err = err.expect("overflow must be reported");
        // The failing step is long (the step size grows tenfold per step here), so the first
        // non-finite output can lie some way before t = 18.
        assert!(
            matches!(err, SimError::NonFinite { t, .. } if t > 1.0 && t < 18.5),
            "{err}"
        );
        assert!(partial.x.iter().all(|x| x[0].is_finite()));
        assert!(partial.len() > 2);
    }

    #[test]
    fn nan_right_hand_side_is_reported() {
        let rhs = |t: f64, x: &[f64], dx: &mut [f64]| {
            dx[0] = if t > 0.5 { f64::NAN } else { -x[0] };
        };
        let err = simulate(rhs, &[1.0], &opts(1.0)).unwrap_err();
        match err {
            SimError::StepSizeTooSmall {
                t,
                last_non_finite_rhs: Some(tb),
            } => {
                assert!(
                    (t - 0.5).abs() < 1e-6 && (tb - 0.5).abs() < 1e-3,
                    "{t} {tb}"
                );
            }
            SimError::NonFinite { t, .. } => assert!((t - 0.5).abs() < 0.02, "{t}"),
            other => panic!("unexpected {other}"),
        }
        // Non-finite already at the initial state.
        let rhs0 = |_t: f64, _x: &[f64], dx: &mut [f64]| dx[0] = f64::INFINITY;
        let err = simulate(rhs0, &[1.0], &opts(1.0)).unwrap_err();
        assert!(
            matches!(err, SimError::NonFinite { t, .. } if t == 0.0),
            "{err}"
        );
    }

    #[test]
    fn max_steps_reported() {
        let rhs = |_t: f64, x: &[f64], dx: &mut [f64]| {
            dx[0] = x[1];
            dx[1] = -1e6 * x[0];
        };
        // Very fast oscillation over a long horizon: needs far more than 100 000 steps.
        let o = SimOptions {
            t_end: 1000.0,
            output_dt: 1.0,
            rtol: 1e-12,
            atol: 1e-14,
            ..SimOptions::default()
        };
        let err = simulate(rhs, &[1.0, 0.0], &o).unwrap_err();
        assert!(
            matches!(
                err,
                SimError::MaxStepsReached { .. } | SimError::Stiff { .. }
            ),
            "{err}"
        );
    }

    #[test]
    fn bad_options_are_errors() {
        let rhs = |_t: f64, x: &[f64], dx: &mut [f64]| dx[0] = -x[0];
        let d = SimOptions::default();
        let cases = [
            (SimOptions { t_end: 0.0, ..d }, vec![1.0]),
            (SimOptions { t_end: -1.0, ..d }, vec![1.0]),
            (
                SimOptions {
                    t_end: f64::NAN,
                    ..d
                },
                vec![1.0],
            ),
            (
                SimOptions {
                    t_end: f64::INFINITY,
                    ..d
                },
                vec![1.0],
            ),
            (
                SimOptions {
                    output_dt: 0.0,
                    ..d
                },
                vec![1.0],
            ),
            (
                SimOptions {
                    output_dt: 1e-12,
                    ..d
                },
                vec![1.0],
            ),
            (SimOptions { rtol: -1.0, ..d }, vec![1.0]),
            (
                SimOptions {
                    rtol: 0.0,
                    atol: 0.0,
                    ..d
                },
                vec![1.0],
            ),
            (
                SimOptions {
                    atol: f64::NAN,
                    ..d
                },
                vec![1.0],
            ),
            (
                SimOptions {
                    max_step: Some(0.0),
                    ..d
                },
                vec![1.0],
            ),
            (d, vec![]),
            (d, vec![f64::NAN]),
            (d, vec![1.0, f64::INFINITY]),
        ];
        for (o, x0) in cases {
            match simulate(rhs, &x0, &o) {
                Err(SimError::BadOptions(msg)) => assert!(!msg.is_empty()),
                other => panic!("{o:?} {x0:?}: expected BadOptions, got {other:?}"),
            }
        }
    }

    fn tricky_values() -> Vec<f64> {
        vec![
            0.0,
            -0.0,
            1.0,
            -1.5,
            0.1 + 0.2,
            1.0 / 3.0,
            std::f64::consts::PI,
            1e-5,
            9.999_999_999_999_999e-6,
            1e16,
            1e-300,
            -2.5e300,
            f64::MIN_POSITIVE,
            5e-324,
            f64::MAX,
            f64::EPSILON,
            123_456_789.123_456_79,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ]
    }

    #[test]
    fn number_format_round_trips() {
        for v in tricky_values() {
            let mut s = String::new();
            push_f64(&mut s, v);
            let back: f64 = s.parse().unwrap();
            assert_eq!(back.to_bits(), v.to_bits(), "{v} -> {s}");
            assert!(s.len() < 30, "{s}");
        }
        let mut s = String::new();
        push_f64(&mut s, f64::NAN);
        assert!(s.parse::<f64>().unwrap().is_nan());
    }

    fn dir_entries(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    fn parse_csv(text: &str) -> (Vec<String>, Vec<Vec<f64>>) {
        let mut lines = text.lines();
        let header = lines.next().unwrap().split(',').map(String::from).collect();
        let rows = lines
            .map(|l| l.split(',').map(|f| f.parse::<f64>().unwrap()).collect())
            .collect();
        (header, rows)
    }

    #[test]
    fn csv_round_trip_and_no_temp_files() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("traj.csv");
        let rhs = |_t: f64, x: &[f64], dx: &mut [f64]| {
            dx[0] = x[1];
            dx[1] = -x[0] - 0.3 * x[1];
        };
        let mut traj = simulate(rhs, &[1.0, 0.0], &opts(3.0)).unwrap();
        let tricky = tricky_values();
        for (k, pair) in tricky.chunks(2).enumerate() {
            traj.t.push(3.0 + k as f64);
            traj.x.push(vec![pair[0], *pair.get(1).unwrap_or(&7.0)]);
        }
        let names = vec!["theta_1".to_string(), "omega_1".to_string()];
        write_csv(&path, &names, &traj).unwrap();
        // Overwrite once more: the rename must replace the existing file.
        write_csv(&path, &names, &traj).unwrap();
        assert_eq!(dir_entries(dir.path()), vec!["traj.csv".to_string()]);

        let text = fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("t,theta_1,omega_1\n"));
        let (header, rows) = parse_csv(&text);
        assert_eq!(header, vec!["t", "theta_1", "omega_1"]);
        assert_eq!(rows.len(), traj.len());
        for ((row, t), x) in rows.iter().zip(&traj.t).zip(&traj.x) {
            assert_eq!(row.len(), 3);
            assert_eq!(row[0].to_bits(), t.to_bits());
            assert_eq!(row[1].to_bits(), x[0].to_bits());
            assert_eq!(row[2].to_bits(), x[1].to_bits());
        }
    }

    #[test]
    fn csv_quotes_awkward_names() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("q.csv");
        let traj = Trajectory {
            t: vec![0.0],
            x: vec![vec![1.0, 2.0]],
        };
        let names = vec!["a,b".to_string(), "say \"hi\"".to_string()];
        write_csv(&path, &names, &traj).unwrap();
        let text = fs::read_to_string(&path).unwrap();
        assert_eq!(text, "t,\"a,b\",\"say \"\"hi\"\"\"\n0,1,2\n");
    }

    #[test]
    fn failed_writes_leave_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.csv");
        fs::write(&path, "old").unwrap();
        let traj = Trajectory {
            t: vec![0.0, 1.0],
            x: vec![vec![1.0], vec![2.0]],
        };
        // Wrong number of names: rejected before anything is written.
        let err = write_csv(&path, &["a".into(), "b".into()], &traj).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
        // A writer failing half-way: the temporary file is removed, the old file kept.
        let err = write_atomic_streaming(&path, |w| {
            w.write_all(b"partial")?;
            Err(io::Error::other("disk on fire"))
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "disk on fire");
        assert_eq!(fs::read_to_string(&path).unwrap(), "old");
        assert_eq!(dir_entries(dir.path()), vec!["out.csv".to_string()]);
        // A missing directory is an error, not a panic.
        let missing = dir.path().join("no/such/dir/x.csv");
        assert!(write_atomic(&missing, b"x").is_err());
        assert!(write_atomic(Path::new("/"), b"x").is_err());
        // write_atomic itself.
        write_atomic(&path, b"new contents").unwrap();
        assert_eq!(fs::read_to_string(&path).unwrap(), "new contents");
        assert_eq!(dir_entries(dir.path()), vec!["out.csv".to_string()]);
    }
}
