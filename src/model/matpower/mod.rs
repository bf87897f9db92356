//! MATPOWER case import, bus admittance matrix, Kron reduction and power injections.
//!
//! This module turns a MATPOWER (format version 2) case file into the small network that the
//! microgrid models use: the bus admittance matrix of the whole feeder, Kron-reduced to the
//! buses where the microgrids connect (their points of common coupling, PCCs).
//! `data/ieee123/kron.py` is the reference implementation; the tests check this module
//! against its output `data/ieee123/ieee123_5mg.json`.
//!
//! # Conventions
//!
//! - **Per unit** throughout, on the case's `mpc.baseMVA`. Branch `r`, `x`, `b` are per unit
//!   as in MATPOWER; bus `Pd`, `Qd` (MW, MVAr) and `Gs`, `Bs` (MW, MVAr drawn at 1 p.u.) are
//!   divided by `baseMVA`.
//! - **Admittances:** `Y = G + jB`. A line's series admittance is `y_ik = 1/(r + jx) = g − jb`
//!   (`b > 0` for an inductive line), so off the diagonal `Y_ik = −y_ik`, i.e. `G_ik = −g`,
//!   `B_ik = +b`; on the diagonal `Y_ii = Σ_k y_ik` plus line charging and shunts.
//! - **Branch model:** the standard MATPOWER π model (`makeYbus`): series `y_s = 1/(r + jx)`,
//!   charging `jb/2` at each end, and an ideal transformer at the *from* end with complex tap
//!   `t = ratio·e^{j·angle}` (`ratio = 0` means 1; `angle` in degrees in the file):
//!   `Y_ff += (y_s + jb/2)/|t|²`, `Y_tt += y_s + jb/2`, `Y_ft −= y_s/conj(t)`,
//!   `Y_tf −= y_s/t`. Out-of-service branches (status 0) are skipped.
//! - **Bus order** in every matrix is the order of the rows of `mpc.bus` in the file;
//!   [`Case::bus_index`] maps MATPOWER bus numbers to matrix indices.
//! - **Powers:** `P_i + jQ_i = V_i·conj(Σ_k Y_ik V_k)` with `V_i = E_i e^{jδ_i}`: the power
//!   injected *into* the network at bus `i`. Angles are in **radians** in [`injections`]
//!   (the file's `angle` and `Va` columns are degrees, as in MATPOWER).
//! - **Kron reduction** `Y_red = Y_pp − Y_pi Y_ii⁻¹ Y_ip` (`p` = kept buses, `i` = eliminated
//!   buses) is exact for a linear network: it is the admittance matrix seen from the kept buses
//!   when no current is injected at the eliminated ones. Loads are therefore either dropped
//!   (the default) or turned into constant-impedance shunts first (`load_shunts`).
//!
//! # Errors
//!
//! Nothing here panics on bad input: [`parse_case`] reports problems as `file:line: message`
//! (see [`MatpowerError::Parse`]); [`kron_reduce`] and [`reduce_case`] report bad PCC lists,
//! islands without a kept bus and singular eliminations. The only panics are documented
//! programming errors: [`admittance`] on a hand-built [`Case`] that fails
//! [`Case::validate`], and [`injections`] with mismatched lengths.

use std::collections::HashMap;
use std::fmt;
use std::path::Path;

use nalgebra::DMatrix;
use num_complex::Complex;

mod ieee123;
mod kron;
mod parse;
#[cfg(test)]
mod tests;

pub use ieee123::*;
pub use kron::*;
pub use parse::*;

/// Relative tolerance under which an LU pivot of `Y_ii` counts as zero, as a multiple of
/// `m·ε·max|Y_ii|` (`m` = number of eliminated buses, `ε` = machine epsilon). Legitimate pivots
/// of badly scaled but connected feeders are many orders of magnitude above this.
const PIVOT_TOL_FACTOR: f64 = 16.0;

/// Relative asymmetry `max|Y − Yᵀ| / max|Y|` below which `Y` counts as reciprocal, so that
/// [`kron_reduce`] symmetrizes its result.
const SYMMETRY_TOL: f64 = 1e-12;

/// The balanced IEEE 123-node feeder case (Bolognani & Zampieri), embedded byte for byte from
/// `data/ieee123/case_ieee123.m`; provenance in `data/ieee123/SOURCE.md`.
pub const IEEE123_CASE_M: &str = include_str!("../../../data/ieee123/case_ieee123.m");

/// Everything that can go wrong in this module.
#[derive(Debug, Clone, PartialEq)]
pub enum MatpowerError {
    /// The case text is malformed or inconsistent. Displays as `file:line: message`; `line`
    /// is 1-based (for something missing altogether it is the last line of the file).
    Parse {
        /// The file name given to [`parse_case`].
        file: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The case file could not be read.
    Io {
        /// The path that was read.
        file: String,
        /// The operating system's message.
        message: String,
    },
    /// A [`Case`] built in memory is inconsistent (see [`Case::validate`]).
    InvalidCase(String),
    /// A PCC id is not a bus of the case.
    UnknownPcc(u32),
    /// A PCC id appears twice in the PCC list.
    RepeatedPcc(u32),
    /// A bus reference such as `ieee:150` or `56` could not be understood.
    BadBusRef(String),
    /// The arguments of [`kron_reduce`] do not fit together (non-square matrix, an index out of
    /// range or repeated, an empty keep list, non-finite entries).
    InvalidKeep(String),
    /// Some eliminated buses are not connected, through any chain of nonzero admittances, to a
    /// kept bus. Their part of the network would silently vanish from the reduction (and if it
    /// has no shunt, `Y_ii` is singular), so this is an error.
    Island {
        /// Matrix indices of the stranded buses, ascending.
        indices: Vec<usize>,
        /// Their MATPOWER bus numbers, same order (empty when called without a case).
        ids: Vec<u32>,
    },
    /// `Y_ii` is numerically singular: eliminating the bus at matrix index `index` met a zero
    /// pivot.
    Singular {
        /// Matrix index (in the full `Y`) of the bus whose elimination failed.
        index: usize,
        /// Its MATPOWER bus number, when known.
        id: Option<u32>,
    },
}

impl fmt::Display for MatpowerError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MatpowerError::Parse {
                file,
                line,
                message,
            } => write!(f, "{file}:{line}: {message}"),
            MatpowerError::Io { file, message } => write!(f, "{file}: {message}"),
            MatpowerError::InvalidCase(m) => write!(f, "invalid case: {m}"),
            MatpowerError::UnknownPcc(id) => {
                write!(f, "PCC bus {id} is not a bus of the case")
            }
            MatpowerError::RepeatedPcc(id) => {
                write!(f, "PCC bus {id} is listed more than once")
            }
            MatpowerError::BadBusRef(m) => write!(f, "{m}"),
            MatpowerError::InvalidKeep(m) => write!(f, "Kron reduction: {m}"),
            MatpowerError::Island { indices, ids } => {
                let names: Vec<String> = if ids.is_empty() {
                    indices.iter().map(|i| format!("index {i}")).collect()
                } else {
                    ids.iter().map(|i| format!("bus {i}")).collect()
                };
                let shown = names.len().min(12);
                let more = if names.len() > shown {
                    format!(" and {} more", names.len() - shown)
                } else {
                    String::new()
                };
                write!(
                    f,
                    "Kron reduction: {} bus(es) are not connected to any kept bus (an island \
                     with no PCC): {}{more}",
                    names.len(),
                    names[..shown].join(", ")
                )
            }
            MatpowerError::Singular { index, id } => match id {
                Some(id) => write!(
                    f,
                    "Kron reduction: the eliminated block Y_ii is singular (zero pivot at bus \
                     {id})"
                ),
                None => write!(
                    f,
                    "Kron reduction: the eliminated block Y_ii is singular (zero pivot at \
                     index {index})"
                ),
            },
        }
    }
}

impl std::error::Error for MatpowerError {}

/// One row of `mpc.bus` (MATPOWER columns 1–13; extra result columns are ignored).
#[derive(Debug, Clone, PartialEq)]
pub struct Bus {
    /// `BUS_I`: the MATPOWER bus number (a positive integer, unique in the case).
    pub id: u32,
    /// `BUS_TYPE`: 1 = PQ, 2 = PV, 3 = reference, 4 = isolated.
    pub bus_type: u8,
    /// `PD`: real power demand, MW.
    pub pd: f64,
    /// `QD`: reactive power demand, MVAr.
    pub qd: f64,
    /// `GS`: shunt conductance, MW demanded at 1 p.u.
    pub gs: f64,
    /// `BS`: shunt susceptance, MVAr injected at 1 p.u.
    pub bs: f64,
    /// `BUS_AREA`: area number.
    pub area: u32,
    /// `VM`: voltage magnitude, p.u.
    pub vm: f64,
    /// `VA`: voltage angle, degrees.
    pub va_deg: f64,
    /// `BASE_KV`: base voltage, kV.
    pub base_kv: f64,
    /// `ZONE`: loss zone.
    pub zone: u32,
    /// `VMAX`: maximum voltage magnitude, p.u.
    pub vmax: f64,
    /// `VMIN`: minimum voltage magnitude, p.u.
    pub vmin: f64,
}

/// One row of `mpc.branch` (MATPOWER columns 1–11 that matter for the admittance matrix; the
/// ratings and angle limits are not kept).
#[derive(Debug, Clone, PartialEq)]
pub struct Branch {
    /// `F_BUS`: from bus number (the tap side of a transformer).
    pub from: u32,
    /// `T_BUS`: to bus number.
    pub to: u32,
    /// `BR_R`: series resistance, p.u.
    pub r: f64,
    /// `BR_X`: series reactance, p.u.
    pub x: f64,
    /// `BR_B`: total line charging susceptance, p.u. (`b/2` at each end).
    pub b: f64,
    /// `TAP`: off-nominal turns ratio at the from end; 0 means 1 (a line).
    pub ratio: f64,
    /// `SHIFT`: phase shift of the tap, degrees.
    pub angle_deg: f64,
    /// `BR_STATUS`: in service (file value 1) or not (0).
    pub status: bool,
}

/// A parsed MATPOWER case: base power, buses in file order, branches in file order.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// `mpc.baseMVA`: system base power, MVA.
    pub base_mva: f64,
    /// The rows of `mpc.bus`, in file order (this is the matrix order everywhere).
    pub buses: Vec<Bus>,
    /// The rows of `mpc.branch`, in file order.
    pub branches: Vec<Branch>,
}

impl Case {
    /// Map from MATPOWER bus number to matrix index (= row of `mpc.bus`, 0-based).
    pub fn bus_index(&self) -> HashMap<u32, usize> {
        self.buses
            .iter()
            .enumerate()
            .map(|(i, b)| (b.id, i))
            .collect()
    }

    /// Check the invariants that [`parse_case`] guarantees, for a case built in memory:
    /// finite positive `base_mva`, at least one bus, unique bus ids, every branch between two
    /// distinct existing buses, finite numbers in every field, nonzero impedance on every
    /// in-service branch.
    pub fn validate(&self) -> Result<(), MatpowerError> {
        let bad = |m: String| Err(MatpowerError::InvalidCase(m));
        if !(self.base_mva.is_finite() && self.base_mva > 0.0) {
            return bad(format!(
                "base_mva = {} must be finite and > 0",
                self.base_mva
            ));
        }
        if self.buses.is_empty() {
            return bad("the case has no buses".into());
        }
        let mut seen = HashMap::new();
        for (i, bus) in self.buses.iter().enumerate() {
            if let Some(j) = seen.insert(bus.id, i) {
                return bad(format!("bus {} appears twice (rows {j} and {i})", bus.id));
            }
            let vals = [
                bus.pd,
                bus.qd,
                bus.gs,
                bus.bs,
                bus.vm,
                bus.va_deg,
                bus.base_kv,
                bus.vmax,
                bus.vmin,
            ];
            if vals.iter().any(|v| !v.is_finite()) {
                return bad(format!("bus {} has a non-finite value", bus.id));
            }
        }
        for (k, br) in self.branches.iter().enumerate() {
            for end in [br.from, br.to] {
                if !seen.contains_key(&end) {
                    return bad(format!(
                        "branch {k} ({} -> {}) names bus {end}, which is not in the case",
                        br.from, br.to
                    ));
                }
            }
            if let Some(m) = branch_problem(br) {
                return bad(format!("branch {k} ({} -> {}): {m}", br.from, br.to));
            }
        }
        Ok(())
    }
}

/// What is wrong with a branch in itself (not its bus references), if anything.
fn branch_problem(br: &Branch) -> Option<String> {
    if br.from == br.to {
        return Some(format!("connects bus {} to itself", br.from));
    }
    let vals = [br.r, br.x, br.b, br.ratio, br.angle_deg];
    if vals.iter().any(|v| !v.is_finite()) {
        return Some("non-finite r, x, b, ratio or angle".into());
    }
    if br.status && br.r == 0.0 && br.x == 0.0 {
        return Some("zero impedance (r = x = 0) on an in-service branch".into());
    }
    None
}
