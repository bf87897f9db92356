//! Candidate design: the methods of the pipeline (each implements
//! [`crate::certify::method::Method`]) and the toolkits they share, the SDP layer
//! ([`sdp`], over clarabel) and the learning core ([`learn`]).
//!
//! A new method goes into a file of its own here and into [`by_name`].

pub mod learn;
pub mod neural;
pub mod quadratic;
pub mod sdp;

use num_rational::BigRational;

use crate::certify::method::Method;

/// The options of the methods that have them (the CLI's flags).
#[derive(Clone, Debug)]
pub struct MethodArgs {
    /// dnl/dncl: hidden width of the storage networks.
    pub hidden: usize,
    /// dnl/dncl: output width of the storage networks.
    pub outputs: usize,
    /// Random samples per (C2) piece (`None`: the method's default).
    pub samples: Option<usize>,
    /// dnl/dncl: Adam epochs per retraining.
    pub epochs: usize,
    /// dnl/dncl: ADMM iteration budget per target.
    pub admm_iters: usize,
    /// dnl/dncl: the network part's initial shape ([`neural::Neural::shape`]; `None`: the
    /// method's rule).
    pub shape: Option<f64>,
    /// Attempts of the level search after the box search (`None`: the method's default,
    /// 8 for quadratic, 10 for dnl/dncl; 0: the box search only).
    pub level_steps: Option<usize>,
    /// quadratic: the box scale the box search starts at (`None`: 1, the whole domain).
    pub scale_start: Option<BigRational>,
}

impl Default for MethodArgs {
    fn default() -> Self {
        MethodArgs {
            hidden: 6,
            outputs: 3,
            samples: None,
            epochs: 300,
            admm_iters: 8,
            shape: None,
            level_steps: None,
            scale_start: None,
        }
    }
}

/// The names of the methods.
pub const NAMES: [&str; 3] = ["quadratic", "dnl", "dncl"];

/// The method called `name` with `args`, for a problem with `n_states` states (the neural
/// methods default to 2000 samples per piece, 4000 above 8 states, as in the paper).
pub fn by_name(name: &str, args: &MethodArgs, n_states: usize) -> Option<Box<dyn Method>> {
    match name {
        "quadratic" => {
            let mut q = quadratic::Quadratic::default();
            if let Some(s) = args.samples {
                q.samples = s;
            }
            if let Some(k) = args.level_steps {
                q.level_steps = k;
            }
            if let Some(s) = &args.scale_start {
                q.start_scale = s.clone();
            }
            Some(Box::new(q))
        }
        _ => {
            let kind = neural::Kind::parse(name)?;
            let mut m = neural::Neural::new(kind);
            m.hidden = args.hidden;
            m.outputs = args.outputs;
            m.samples = args
                .samples
                .unwrap_or(if n_states > 8 { 4000 } else { 2000 });
            m.epochs = args.epochs;
            m.admm_iters = args.admm_iters;
            m.shape = args.shape;
            if let Some(k) = args.level_steps {
                m.level_steps = k;
            }
            Some(Box::new(m))
        }
    }
}
