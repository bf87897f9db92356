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

/// Relative tolerance under which an LU pivot of `Y_ii` counts as zero, as a multiple of
/// `m·ε·max|Y_ii|` (`m` = number of eliminated buses, `ε` = machine epsilon). Legitimate pivots
/// of badly scaled but connected feeders are many orders of magnitude above this.
const PIVOT_TOL_FACTOR: f64 = 16.0;

/// Relative asymmetry `max|Y − Yᵀ| / max|Y|` below which `Y` counts as reciprocal, so that
/// [`kron_reduce`] symmetrizes its result.
const SYMMETRY_TOL: f64 = 1e-12;

/// The balanced IEEE 123-node feeder case (Bolognani & Zampieri), embedded byte for byte from
/// `data/ieee123/case_ieee123.m`; provenance in `data/ieee123/SOURCE.md`.
pub const IEEE123_CASE_M: &str = include_str!("../../data/ieee123/case_ieee123.m");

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

// ------------------------------------------------------------------------------------------
// Parsing
// ------------------------------------------------------------------------------------------

#[derive(Debug, Clone, PartialEq)]
enum TokKind {
    /// A run of characters that is neither blank nor punctuation: a number or a name.
    Word(String),
    /// One of `[ ] { } ( ) ; , =` or a transpose quote.
    Punct(char),
    /// A quoted string (its content is never needed).
    Str,
    /// End of a line (not emitted after a `...` continuation).
    Newline,
}

#[derive(Debug, Clone)]
struct Tok {
    kind: TokKind,
    line: usize,
}

fn perr(file: &str, line: usize, message: impl Into<String>) -> MatpowerError {
    MatpowerError::Parse {
        file: file.to_string(),
        line,
        message: message.into(),
    }
}

/// Split MATLAB text into tokens: `%` comments, `%{ … %}` block comments, `...` continuations
/// and single- or double-quoted strings are handled; everything else is words and punctuation.
fn tokenize(text: &str, file: &str) -> Result<(Vec<Tok>, usize), MatpowerError> {
    let mut toks = Vec::new();
    let mut block_depth = 0usize;
    let mut last_line = 1;
    for (idx, raw) in text.lines().enumerate() {
        let line = idx + 1;
        last_line = line;
        let trimmed = raw.trim();
        if trimmed == "%{" {
            block_depth += 1;
            continue;
        }
        if block_depth > 0 {
            if trimmed == "%}" {
                block_depth -= 1;
            }
            continue;
        }
        let chars: Vec<char> = raw.chars().collect();
        let mut i = 0;
        let mut continued = false;
        // Whether the previous character allows a `'` to open a string (MATLAB: a quote right
        // after a value is the transpose operator).
        let mut quote_opens_string = true;
        while i < chars.len() {
            let c = chars[i];
            if c == '%' {
                break;
            }
            if c == '.' && chars[i..].starts_with(&['.', '.', '.']) {
                continued = true;
                break;
            }
            if c.is_whitespace() {
                quote_opens_string = true;
                i += 1;
                continue;
            }
            if c == '"' || (c == '\'' && quote_opens_string) {
                let mut j = i + 1;
                loop {
                    if j >= chars.len() {
                        return Err(perr(file, line, "unterminated string"));
                    }
                    if chars[j] == c {
                        if chars.get(j + 1) == Some(&c) {
                            j += 2; // doubled quote = literal quote
                            continue;
                        }
                        break;
                    }
                    j += 1;
                }
                toks.push(Tok {
                    kind: TokKind::Str,
                    line,
                });
                i = j + 1;
                quote_opens_string = false;
                continue;
            }
            if matches!(
                c,
                '[' | ']' | '{' | '}' | '(' | ')' | ';' | ',' | '=' | '\''
            ) {
                toks.push(Tok {
                    kind: TokKind::Punct(c),
                    line,
                });
                quote_opens_string = matches!(c, '[' | '{' | '(' | ';' | ',' | '=');
                i += 1;
                continue;
            }
            let start = i;
            while i < chars.len() {
                let d = chars[i];
                if d.is_whitespace()
                    || matches!(
                        d,
                        '%' | '"' | '\'' | '[' | ']' | '{' | '}' | '(' | ')' | ';' | ',' | '='
                    )
                    || (d == '.' && chars[i..].starts_with(&['.', '.', '.']))
                {
                    break;
                }
                i += 1;
            }
            toks.push(Tok {
                kind: TokKind::Word(chars[start..i].iter().collect()),
                line,
            });
            quote_opens_string = false;
        }
        if !continued {
            toks.push(Tok {
                kind: TokKind::Newline,
                line,
            });
        }
    }
    if block_depth > 0 {
        return Err(perr(file, last_line, "unterminated %{ block comment"));
    }
    Ok((toks, last_line))
}

fn describe(kind: &TokKind) -> String {
    match kind {
        TokKind::Word(w) => format!("'{w}'"),
        TokKind::Punct(c) => format!("'{c}'"),
        TokKind::Str => "a string".into(),
        TokKind::Newline => "end of line".into(),
    }
}

fn is_stmt_end(kind: &TokKind) -> bool {
    matches!(
        kind,
        TokKind::Newline | TokKind::Punct(';') | TokKind::Punct(',')
    )
}

/// Skip one statement starting at `i`, including bracketed parts spanning several lines.
/// Returns the index of the terminating token (or `toks.len()`).
fn skip_statement(toks: &[Tok], mut i: usize, file: &str) -> Result<usize, MatpowerError> {
    let mut open: Vec<usize> = Vec::new(); // lines of the unclosed brackets
    while i < toks.len() {
        match &toks[i].kind {
            TokKind::Punct('[' | '{' | '(') => open.push(toks[i].line),
            TokKind::Punct(']' | '}' | ')') => {
                open.pop();
            }
            k if open.is_empty() && is_stmt_end(k) => return Ok(i),
            _ => {}
        }
        i += 1;
    }
    match open.first() {
        Some(&line) => Err(perr(file, line, "bracket opened here is never closed")),
        None => Ok(i),
    }
}

/// A matrix literal read from the file: its rows, each with the line it starts on.
struct RawMatrix {
    line: usize,
    rows: Vec<(usize, Vec<f64>)>,
}

/// Read the numbers of a matrix literal; `i` points just after `[`. Returns the matrix and the
/// index just after `]`.
fn read_matrix(
    toks: &[Tok],
    mut i: usize,
    name: &str,
    open_line: usize,
    file: &str,
) -> Result<(RawMatrix, usize), MatpowerError> {
    let mut rows: Vec<(usize, Vec<f64>)> = Vec::new();
    let mut cur: Vec<f64> = Vec::new();
    let mut cur_line = open_line;
    loop {
        let Some(tok) = toks.get(i) else {
            return Err(perr(
                file,
                open_line,
                format!("{name}: the '[' opened here is never closed"),
            ));
        };
        i += 1;
        match &tok.kind {
            TokKind::Word(w) => {
                let v: f64 = w.parse().map_err(|_| {
                    perr(
                        file,
                        tok.line,
                        format!("{name}: cannot read '{w}' as a number"),
                    )
                })?;
                if cur.is_empty() {
                    cur_line = tok.line;
                }
                cur.push(v);
            }
            TokKind::Punct(',') => {}
            TokKind::Punct(';') | TokKind::Newline => {
                if !cur.is_empty() {
                    rows.push((cur_line, std::mem::take(&mut cur)));
                }
            }
            TokKind::Punct(']') => {
                if !cur.is_empty() {
                    rows.push((cur_line, cur));
                }
                break;
            }
            other => {
                return Err(perr(
                    file,
                    tok.line,
                    format!("{name}: unexpected {} in a numeric matrix", describe(other)),
                ))
            }
        }
    }
    if let Some((first_line, first)) = rows.first() {
        let width = first.len();
        for (line, row) in &rows {
            if row.len() != width {
                return Err(perr(
                    file,
                    *line,
                    format!(
                        "{name}: row has {} columns, but the first row (line {first_line}) has \
                         {width}",
                        row.len()
                    ),
                ));
            }
        }
    }
    Ok((
        RawMatrix {
            line: open_line,
            rows,
        },
        i,
    ))
}

/// A finite number, or a parse error naming the column.
fn finite(v: f64, what: &str, file: &str, line: usize) -> Result<f64, MatpowerError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(perr(file, line, format!("{what} = {v} is not finite")))
    }
}

/// A nonnegative integer that fits in `u32`, or a parse error naming the column.
fn integer(v: f64, what: &str, file: &str, line: usize) -> Result<u32, MatpowerError> {
    if v.is_finite() && v.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&v) {
        Ok(v as u32)
    } else {
        Err(perr(
            file,
            line,
            format!("{what} = {v} is not a nonnegative integer"),
        ))
    }
}

fn bus_number(v: f64, what: &str, file: &str, line: usize) -> Result<u32, MatpowerError> {
    match integer(v, what, file, line) {
        Ok(0) | Err(_) => Err(perr(
            file,
            line,
            format!("{what} = {v} is not a positive integer bus number"),
        )),
        Ok(n) => Ok(n),
    }
}

const BUS_COLS: usize = 13;
const BRANCH_COLS: usize = 11;

fn convert_bus(row: &[f64], line: usize, file: &str) -> Result<Bus, MatpowerError> {
    if row.len() < BUS_COLS {
        return Err(perr(
            file,
            line,
            format!(
                "mpc.bus row has {} columns; MATPOWER needs at least {BUS_COLS} (bus_i type Pd \
                 Qd Gs Bs area Vm Va baseKV zone Vmax Vmin)",
                row.len()
            ),
        ));
    }
    let id = bus_number(row[0], "bus_i", file, line)?;
    let bus_type = match integer(row[1], "bus type", file, line)? {
        t @ 1..=4 => t as u8,
        t => {
            return Err(perr(
                file,
                line,
                format!("bus {id}: type {t} is not 1 (PQ), 2 (PV), 3 (ref) or 4 (isolated)"),
            ))
        }
    };
    let f = |k: usize, what: &str| finite(row[k], &format!("bus {id}: {what}"), file, line);
    Ok(Bus {
        id,
        bus_type,
        pd: f(2, "Pd")?,
        qd: f(3, "Qd")?,
        gs: f(4, "Gs")?,
        bs: f(5, "Bs")?,
        area: integer(row[6], &format!("bus {id}: area"), file, line)?,
        vm: f(7, "Vm")?,
        va_deg: f(8, "Va")?,
        base_kv: f(9, "baseKV")?,
        zone: integer(row[10], &format!("bus {id}: zone"), file, line)?,
        vmax: f(11, "Vmax")?,
        vmin: f(12, "Vmin")?,
    })
}

fn convert_branch(row: &[f64], line: usize, file: &str) -> Result<Branch, MatpowerError> {
    if row.len() < BRANCH_COLS {
        return Err(perr(
            file,
            line,
            format!(
                "mpc.branch row has {} columns; need at least {BRANCH_COLS} (fbus tbus r x b \
                 rateA rateB rateC ratio angle status)",
                row.len()
            ),
        ));
    }
    let from = bus_number(row[0], "fbus", file, line)?;
    let to = bus_number(row[1], "tbus", file, line)?;
    let what = |name: &str| format!("branch {from} -> {to}: {name}");
    let status = if row[10] == 0.0 {
        false
    } else if row[10] == 1.0 {
        true
    } else {
        return Err(perr(
            file,
            line,
            format!("{} = {} is not 0 or 1", what("status"), row[10]),
        ));
    };
    let br = Branch {
        from,
        to,
        r: finite(row[2], &what("r"), file, line)?,
        x: finite(row[3], &what("x"), file, line)?,
        b: finite(row[4], &what("b"), file, line)?,
        ratio: finite(row[8], &what("ratio"), file, line)?,
        angle_deg: finite(row[9], &what("angle"), file, line)?,
        status,
    };
    if let Some(m) = branch_problem(&br) {
        return Err(perr(file, line, format!("branch {from} -> {to}: {m}")));
    }
    Ok(br)
}

/// Parse a MATPOWER version 2 case.
///
/// Reads `mpc.baseMVA`, `mpc.bus` and `mpc.branch`; every other statement (`function`,
/// `mpc.version`, `mpc.gen`, `mpc.gencost`, cell arrays such as `mpc.bus_name`, …) is skipped.
/// MATLAB syntax understood: `%` and `%{ … %}` comments, `...` line continuation, rows ended by
/// `;` or a newline, elements separated by blanks or commas, numbers in any float syntax that
/// Rust's `f64` parser accepts (`1`, `-.5`, `3.0E-008`, `Inf`, `NaN`; non-finite values are
/// rejected where they are used). Extra columns (e.g. OPF results) are ignored.
///
/// `file` is used only in error messages, which read `file:line: message`. Errors include: no
/// `mpc.baseMVA`, `mpc.bus` or `mpc.branch`; a block assigned twice; an indexed assignment
/// such as `mpc.bus(:, 3) = …` (not supported, so refused rather than ignored); ragged rows;
/// fewer than 13 bus or 11 branch columns; a non-number; a bus number that is not a positive
/// integer or is repeated; a branch naming a missing bus, looping on one bus, with status
/// other than 0/1, or in service with `r = x = 0`.
pub fn parse_case(text: &str, file: &str) -> Result<Case, MatpowerError> {
    let (toks, last_line) = tokenize(text, file)?;
    let mut base: Option<(usize, f64)> = None;
    let mut bus_m: Option<RawMatrix> = None;
    let mut branch_m: Option<RawMatrix> = None;
    let mut i = 0;
    while i < toks.len() {
        let tok = &toks[i];
        if is_stmt_end(&tok.kind) {
            i += 1;
            continue;
        }
        let name = match &tok.kind {
            TokKind::Word(w) if matches!(w.as_str(), "mpc.baseMVA" | "mpc.bus" | "mpc.branch") => {
                w.as_str()
            }
            _ => {
                i = skip_statement(&toks, i, file)?;
                continue;
            }
        };
        let line = tok.line;
        match toks.get(i + 1).map(|t| &t.kind) {
            Some(TokKind::Punct('=')) => {}
            Some(TokKind::Punct('(')) => {
                return Err(perr(
                    file,
                    line,
                    format!("indexed assignment to {name} is not supported"),
                ))
            }
            _ => {
                i = skip_statement(&toks, i, file)?;
                continue;
            }
        }
        let first_at = match name {
            "mpc.baseMVA" => base.as_ref().map(|b| b.0),
            "mpc.bus" => bus_m.as_ref().map(|m| m.line),
            _ => branch_m.as_ref().map(|m| m.line),
        };
        if let Some(first) = first_at {
            return Err(perr(
                file,
                line,
                format!("{name} is assigned again (first at line {first})"),
            ));
        }
        let rhs = toks.get(i + 2);
        let after;
        if name == "mpc.baseMVA" {
            let value = match rhs.map(|t| &t.kind) {
                Some(TokKind::Word(w)) => w.parse::<f64>().ok(),
                _ => None,
            };
            match value {
                Some(v) if v.is_finite() && v > 0.0 => base = Some((line, v)),
                Some(v) => {
                    return Err(perr(
                        file,
                        line,
                        format!("mpc.baseMVA = {v} must be finite and > 0"),
                    ))
                }
                None => {
                    return Err(perr(
                        file,
                        line,
                        "mpc.baseMVA must be assigned a single number",
                    ))
                }
            }
            after = i + 3;
        } else {
            match rhs {
                Some(t) if t.kind == TokKind::Punct('[') => {}
                _ => {
                    return Err(perr(
                        file,
                        line,
                        format!("{name} must be assigned a matrix literal [ ... ]"),
                    ))
                }
            }
            let (m, next) = read_matrix(&toks, i + 3, name, line, file)?;
            if name == "mpc.bus" {
                bus_m = Some(m);
            } else {
                branch_m = Some(m);
            }
            after = next;
        }
        match toks.get(after) {
            None => {}
            Some(t) if is_stmt_end(&t.kind) => {}
            Some(t) if t.kind == TokKind::Punct('\'') => {
                return Err(perr(
                    file,
                    t.line,
                    format!("transposed {name} is not supported"),
                ))
            }
            Some(t) => {
                return Err(perr(
                    file,
                    t.line,
                    format!("unexpected {} after {name}", describe(&t.kind)),
                ))
            }
        }
        i = after;
    }

    let Some((_, base_mva)) = base else {
        return Err(perr(file, last_line, "no mpc.baseMVA in the case"));
    };
    let Some(bus_m) = bus_m else {
        return Err(perr(file, last_line, "no mpc.bus matrix in the case"));
    };
    let Some(branch_m) = branch_m else {
        return Err(perr(file, last_line, "no mpc.branch matrix in the case"));
    };
    if bus_m.rows.is_empty() {
        return Err(perr(file, bus_m.line, "mpc.bus has no rows"));
    }
    let mut buses = Vec::with_capacity(bus_m.rows.len());
    let mut bus_line: HashMap<u32, usize> = HashMap::new();
    for (line, row) in &bus_m.rows {
        let bus = convert_bus(row, *line, file)?;
        if let Some(first) = bus_line.insert(bus.id, *line) {
            return Err(perr(
                file,
                *line,
                format!("bus {} is defined again (first at line {first})", bus.id),
            ));
        }
        buses.push(bus);
    }
    let mut branches = Vec::with_capacity(branch_m.rows.len());
    for (line, row) in &branch_m.rows {
        let br = convert_branch(row, *line, file)?;
        for end in [br.from, br.to] {
            if !bus_line.contains_key(&end) {
                return Err(perr(
                    file,
                    *line,
                    format!(
                        "branch {} -> {} names bus {end}, which is not in mpc.bus",
                        br.from, br.to
                    ),
                ));
            }
        }
        branches.push(br);
    }
    Ok(Case {
        base_mva,
        buses,
        branches,
    })
}

/// Read and parse a MATPOWER case file (see [`parse_case`]); errors name the path.
pub fn read_case(path: &Path) -> Result<Case, MatpowerError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| MatpowerError::Io {
        file: file.clone(),
        message: e.to_string(),
    })?;
    parse_case(&text, &file)
}

/// The embedded IEEE 123-node case [`IEEE123_CASE_M`], parsed.
pub fn ieee123_case() -> Result<Case, MatpowerError> {
    parse_case(IEEE123_CASE_M, "data/ieee123/case_ieee123.m")
}

// ------------------------------------------------------------------------------------------
// Admittance matrix, Kron reduction, injections
// ------------------------------------------------------------------------------------------

/// The bus admittance matrix `Y = G + jB` of `case`, per unit, buses in file order (see the
/// module doc for the branch model). Bus shunts `(Gs + jBs)/baseMVA` are always included; with
/// `load_shunts`, each load also adds `(Pd − jQd)/baseMVA` to its diagonal: the constant
/// impedance that draws `Pd + jQd` at 1 p.u. (as `kron.py --load-shunts`).
///
/// # Panics
///
/// If a branch names a bus that is not in `case.buses`. A case from [`parse_case`] never
/// does; check a case built in memory with [`Case::validate`] ([`reduce_case`] does).
pub fn admittance(case: &Case, load_shunts: bool) -> DMatrix<Complex<f64>> {
    let n = case.buses.len();
    let index = case.bus_index();
    let mut y = DMatrix::<Complex<f64>>::zeros(n, n);
    for br in case.branches.iter().filter(|br| br.status) {
        let (Some(&f), Some(&t)) = (index.get(&br.from), index.get(&br.to)) else {
            panic!(
                "admittance: branch {} -> {} names a bus not in the case (run Case::validate)",
                br.from, br.to
            );
        };
        let ratio = if br.ratio == 0.0 { 1.0 } else { br.ratio };
        let tap = Complex::from_polar(ratio, br.angle_deg.to_radians());
        let ys = Complex::new(1.0, 0.0) / Complex::new(br.r, br.x);
        let ytt = ys + Complex::new(0.0, br.b / 2.0);
        y[(f, f)] += ytt / tap.norm_sqr();
        y[(t, t)] += ytt;
        y[(f, t)] -= ys / tap.conj();
        y[(t, f)] -= ys / tap;
    }
    for (i, bus) in case.buses.iter().enumerate() {
        y[(i, i)] += Complex::new(bus.gs, bus.bs) / case.base_mva;
        if load_shunts {
            y[(i, i)] += Complex::new(bus.pd, -bus.qd) / case.base_mva;
        }
    }
    y
}

/// Buses not connected to any kept bus through nonzero off-diagonal entries, ascending.
fn stranded(y: &DMatrix<Complex<f64>>, is_kept: &[bool]) -> Vec<usize> {
    let n = y.nrows();
    let mut reached = is_kept.to_vec();
    let mut stack: Vec<usize> = (0..n).filter(|&i| is_kept[i]).collect();
    while let Some(i) = stack.pop() {
        for j in 0..n {
            if !reached[j] && (y[(i, j)] != Complex::ZERO || y[(j, i)] != Complex::ZERO) {
                reached[j] = true;
                stack.push(j);
            }
        }
    }
    (0..n).filter(|&i| !reached[i]).collect()
}

/// Kron reduction `Y_red = Y_pp − Y_pi Y_ii⁻¹ Y_ip` of `y` onto the buses `keep` (matrix
/// indices), rows and columns of the result in the order of `keep`.
///
/// `Y_ii⁻¹ Y_ip` is computed by an LU factorization with partial pivoting (no explicit
/// inverse). If `y` is symmetric (a reciprocal network: no phase shifters) the result is
/// symmetrized, `(Y_red + Y_redᵀ)/2`, which removes round-off asymmetry; a network with phase
/// shifters is not reciprocal and its reduction is returned as computed.
///
/// # Errors
///
/// [`MatpowerError::InvalidKeep`] if `y` is not square or has non-finite entries, or `keep`
/// is empty, repeats an index or has one out of range; [`MatpowerError::Island`] if some
/// eliminated buses have no path of nonzero admittances to a kept bus (an island with no kept
/// bus: it would vanish from the reduction, and `Y_ii` is singular unless it has shunts);
/// [`MatpowerError::Singular`] if an LU pivot of `Y_ii` is zero to round-off
/// (`|u_kk| ≤ 16·m·ε·max|Y_ii|`) or the result is not finite.
pub fn kron_reduce(
    y: &DMatrix<Complex<f64>>,
    keep: &[usize],
) -> Result<DMatrix<Complex<f64>>, MatpowerError> {
    let bad = |m: String| Err(MatpowerError::InvalidKeep(m));
    let n = y.nrows();
    if y.ncols() != n {
        return bad(format!("the matrix is {}x{}, not square", n, y.ncols()));
    }
    if keep.is_empty() {
        return bad("no bus to keep".into());
    }
    let mut is_kept = vec![false; n];
    for &k in keep {
        if k >= n {
            return bad(format!("index {k} is out of range for a {n}x{n} matrix"));
        }
        if is_kept[k] {
            return bad(format!("index {k} is kept twice"));
        }
        is_kept[k] = true;
    }
    if y.iter().any(|z| !(z.re.is_finite() && z.im.is_finite())) {
        return bad("the matrix has non-finite entries".into());
    }
    let lost = stranded(y, &is_kept);
    if !lost.is_empty() {
        return Err(MatpowerError::Island {
            indices: lost,
            ids: Vec::new(),
        });
    }

    let elim: Vec<usize> = (0..n).filter(|&i| !is_kept[i]).collect();
    let (p, m) = (keep.len(), elim.len());
    let block = |rows: &[usize], cols: &[usize]| {
        DMatrix::from_fn(rows.len(), cols.len(), |a, b| y[(rows[a], cols[b])])
    };
    let mut red = block(keep, keep);
    if m > 0 {
        let y_ii = block(&elim, &elim);
        let y_ip = block(&elim, keep);
        let y_pi = block(keep, &elim);
        let scale = y_ii.iter().fold(0.0f64, |acc, z| acc.max(z.norm()));
        let tol = PIVOT_TOL_FACTOR * m as f64 * f64::EPSILON * scale;
        let lu = y_ii.lu();
        let u = lu.u();
        // Partial pivoting permutes rows only, so pivot k belongs to eliminated column k.
        if let Some(k) = (0..m).find(|&k| {
            let pivot = u[(k, k)].norm();
            pivot.is_nan() || pivot <= tol
        }) {
            return Err(MatpowerError::Singular {
                index: elim[k],
                id: None,
            });
        }
        let Some(x) = lu.solve(&y_ip) else {
            return Err(MatpowerError::Singular {
                index: elim[0],
                id: None,
            });
        };
        red -= y_pi * x;
        if red.iter().any(|z| !(z.re.is_finite() && z.im.is_finite())) {
            return Err(MatpowerError::Singular {
                index: elim[0],
                id: None,
            });
        }
    }
    let ymax = y.iter().fold(0.0f64, |acc, z| acc.max(z.norm()));
    let asym = (0..n)
        .flat_map(|i| (0..i).map(move |j| (i, j)))
        .fold(0.0f64, |acc, (i, j)| {
            acc.max((y[(i, j)] - y[(j, i)]).norm())
        });
    if asym <= SYMMETRY_TOL * ymax {
        let t = red.transpose();
        red = (red + t).map(|z| z * 0.5);
    }
    debug_assert_eq!(red.shape(), (p, p));
    Ok(red)
}

/// Power injections `P_i + jQ_i = V_i·conj(Σ_k Y_ik V_k)`, `V_i = E_i e^{jδ_i}`, for
/// `Y = G + jB`; angles `delta_rad` in **radians**, magnitudes `e` in p.u. Equivalently
/// `P_i = Σ_k E_iE_k (G_ik cos δ_ik + B_ik sin δ_ik)`,
/// `Q_i = Σ_k E_iE_k (G_ik sin δ_ik − B_ik cos δ_ik)`, `δ_ik = δ_i − δ_k`.
///
/// # Panics
///
/// If `g`, `b` are not both `n×n` with `n = delta_rad.len() = e.len()` (a programming error,
/// not an input error).
pub fn injections(
    g: &DMatrix<f64>,
    b: &DMatrix<f64>,
    delta_rad: &[f64],
    e: &[f64],
) -> (Vec<f64>, Vec<f64>) {
    let n = e.len();
    assert!(
        delta_rad.len() == n && g.shape() == (n, n) && b.shape() == (n, n),
        "injections: G {:?}, B {:?}, {} angles and {} magnitudes do not agree",
        g.shape(),
        b.shape(),
        delta_rad.len(),
        n
    );
    let v: Vec<Complex<f64>> = e
        .iter()
        .zip(delta_rad)
        .map(|(&m, &d)| Complex::from_polar(m, d))
        .collect();
    let mut p = Vec::with_capacity(n);
    let mut q = Vec::with_capacity(n);
    for i in 0..n {
        let current: Complex<f64> = (0..n)
            .map(|k| Complex::new(g[(i, k)], b[(i, k)]) * v[k])
            .sum();
        let s = v[i] * current.conj();
        p.push(s.re);
        q.push(s.im);
    }
    (p, q)
}

/// A case Kron-reduced to its PCC buses: `Y_red = G + jB`, per unit, rows and columns in the
/// order of `pcc_ids` (microgrid order).
#[derive(Debug, Clone, PartialEq)]
pub struct ReducedNetwork {
    /// MATPOWER bus numbers of the kept buses, in matrix order.
    pub pcc_ids: Vec<u32>,
    /// Conductance matrix `Re(Y_red)`.
    pub g: DMatrix<f64>,
    /// Susceptance matrix `Im(Y_red)`.
    pub b: DMatrix<f64>,
}

impl ReducedNetwork {
    /// The complex reduced admittance matrix `G + jB`.
    pub fn y(&self) -> DMatrix<Complex<f64>> {
        self.g.zip_map(&self.b, Complex::new)
    }

    /// [`injections`] of this network (angles in radians).
    ///
    /// # Panics
    ///
    /// If `delta_rad` or `e` does not have one entry per PCC.
    pub fn injections(&self, delta_rad: &[f64], e: &[f64]) -> (Vec<f64>, Vec<f64>) {
        injections(&self.g, &self.b, delta_rad, e)
    }
}

/// Build the admittance matrix of `case` ([`admittance`]) and Kron-reduce it onto the buses
/// `pcc_ids` (MATPOWER numbers, kept in this order) ([`kron_reduce`]).
///
/// # Errors
///
/// [`MatpowerError::InvalidCase`] if the case fails [`Case::validate`];
/// [`MatpowerError::UnknownPcc`] / [`MatpowerError::RepeatedPcc`] for a PCC id that is not a
/// bus or is listed twice; [`MatpowerError::InvalidKeep`] for an empty list; and the errors of
/// [`kron_reduce`], with bus numbers filled in.
pub fn reduce_case(
    case: &Case,
    pcc_ids: &[u32],
    load_shunts: bool,
) -> Result<ReducedNetwork, MatpowerError> {
    case.validate()?;
    let index = case.bus_index();
    let mut keep = Vec::with_capacity(pcc_ids.len());
    for (n, &id) in pcc_ids.iter().enumerate() {
        let Some(&k) = index.get(&id) else {
            return Err(MatpowerError::UnknownPcc(id));
        };
        if pcc_ids[..n].contains(&id) {
            return Err(MatpowerError::RepeatedPcc(id));
        }
        keep.push(k);
    }
    let y = admittance(case, load_shunts);
    let red = kron_reduce(&y, &keep).map_err(|e| match e {
        MatpowerError::Island { indices, .. } => MatpowerError::Island {
            ids: indices.iter().map(|&i| case.buses[i].id).collect(),
            indices,
        },
        MatpowerError::Singular { index, .. } => MatpowerError::Singular {
            index,
            id: Some(case.buses[index].id),
        },
        other => other,
    })?;
    Ok(ReducedNetwork {
        pcc_ids: pcc_ids.to_vec(),
        g: red.map(|z| z.re),
        b: red.map(|z| z.im),
    })
}

// ------------------------------------------------------------------------------------------
// IEEE 123-node feeder: bus names and default PCCs
// ------------------------------------------------------------------------------------------

/// MATPOWER bus number → IEEE 123-node name for `case_ieee123.m` (`data/ieee123/README.md`
/// §3: every branch length and every lumped load checks).
#[rustfmt::skip]
const IEEE123_MP_TO_IEEE: [(u32, &str); 56] = [
    (1, "1"), (2, "7"), (3, "8"), (4, "13"), (5, "52"), (6, "53"), (7, "54"), (8, "55"),
    (9, "56"), (10, "57"), (11, "60"), (12, "62"), (13, "63"), (14, "64"), (15, "65"), (16, "66"),
    (17, "67"), (18, "72"), (19, "76"), (20, "77"), (21, "78"), (22, "79"), (23, "80"), (24, "81"),
    (25, "82"), (26, "83"), (27, "86"), (28, "87"), (29, "89"), (30, "91"), (31, "93"), (32, "95"),
    (33, "97"), (34, "98"), (35, "99"), (36, "100"), (37, "101"), (38, "105"), (39, "108"), (40, "18"),
    (41, "21"), (42, "23"), (43, "25"), (44, "28"), (45, "29"), (46, "30"), (47, "35"), (48, "40"),
    (49, "42"), (50, "44"), (51, "47"), (52, "48"), (53, "49"), (54, "50"), (55, "51"), (56, "150"),
];

/// IEEE terminals that the case merges into a neighbouring bus (README §3): 149 with 150
/// (ideal regulator), and the switch terminals 135, 152, 160, 197 with 35, 52, 67, 101.
const IEEE123_MERGED: [(&str, u32); 5] = [
    ("149", 56),
    ("135", 47),
    ("152", 5),
    ("160", 17),
    ("197", 37),
];

/// Default PCC buses of the five microgrids of the IEEE 123-node case, MG1..MG5, as MATPOWER
/// numbers: `[56, 47, 5, 17, 37]` = IEEE nodes 150, 35, 52, 67, 101, the zone side of the
/// switch feeding each zone (`data/ieee123/README.md` §2).
pub fn ieee123_default_pcc() -> [u32; 5] {
    [56, 47, 5, 17, 37]
}

/// MATPOWER bus number of an IEEE 123-node name in `case_ieee123.m`: the 56 buses of the
/// case, plus the merged terminals 149, 135, 152, 160, 197. `None` for any other name (nodes
/// on one- and two-phase laterals are not buses of the balanced case).
pub fn ieee_name_to_bus(name: &str) -> Option<u32> {
    let name = name.trim();
    IEEE123_MP_TO_IEEE
        .iter()
        .find(|(_, n)| *n == name)
        .map(|(mp, _)| *mp)
        .or_else(|| {
            IEEE123_MERGED
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, mp)| *mp)
        })
}

/// IEEE 123-node name of a MATPOWER bus of `case_ieee123.m` (the inverse of
/// [`ieee_name_to_bus`] on the 56 buses; merged terminals map to the bus they merge into).
pub fn bus_to_ieee_name(bus: u32) -> Option<&'static str> {
    IEEE123_MP_TO_IEEE
        .iter()
        .find(|(mp, _)| *mp == bus)
        .map(|(_, n)| *n)
}

/// Read a bus reference as given on a command line: a MATPOWER bus number (`56`) or an IEEE
/// 123-node name (`ieee:150`, for `case_ieee123.m` only). Whether the bus exists in a given
/// case is checked later by [`reduce_case`].
pub fn parse_bus_ref(s: &str) -> Result<u32, MatpowerError> {
    let s = s.trim();
    if let Some(name) = s.strip_prefix("ieee:") {
        return ieee_name_to_bus(name).ok_or_else(|| {
            MatpowerError::BadBusRef(format!(
                "'{s}': IEEE node {name} is not a bus of the balanced IEEE 123-node case"
            ))
        });
    }
    match s.parse::<u32>() {
        Ok(n) if n > 0 => Ok(n),
        _ => Err(MatpowerError::BadBusRef(format!(
            "'{s}' is neither a MATPOWER bus number (e.g. 56) nor an IEEE name (e.g. ieee:150)"
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/ieee123");

    /// Jena et al. (2022), case III set points.
    const DELTA_DEG: [f64; 5] = [0.0, 0.233, 0.110, 0.158, 0.052];
    const E_STAR: [f64; 5] = [1.0, 1.003, 1.0, 1.003, 0.999];

    fn delta_rad() -> Vec<f64> {
        DELTA_DEG.iter().map(|d| d.to_radians()).collect()
    }

    fn case_from_file() -> Case {
        let path = format!("{DATA}/case_ieee123.m");
        read_case(Path::new(&path)).unwrap_or_else(|e| panic!("{e}"))
    }

    fn json() -> serde_json::Value {
        let path = format!("{DATA}/ieee123_5mg.json");
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        serde_json::from_str(&text).expect("JSON")
    }

    fn json_matrix(v: &serde_json::Value) -> DMatrix<f64> {
        let rows = v.as_array().expect("rows");
        let n = rows.len();
        DMatrix::from_fn(n, n, |i, k| rows[i][k].as_f64().expect("number"))
    }

    fn json_vec(v: &serde_json::Value) -> Vec<f64> {
        v.as_array()
            .expect("array")
            .iter()
            .map(|x| x.as_f64().expect("number"))
            .collect()
    }

    fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .fold(0.0, |acc, (x, y)| acc.max((x - y).abs()))
    }

    #[test]
    fn ieee123_case_shape() {
        let case = case_from_file();
        assert_eq!(case, ieee123_case().unwrap(), "embedded copy differs");
        assert_eq!(case.base_mva, 1.0);
        assert_eq!(case.buses.len(), 56);
        assert_eq!(case.branches.len(), 55);
        let pd: f64 = case.buses.iter().map(|b| b.pd).sum();
        let qd: f64 = case.buses.iter().map(|b| b.qd).sum();
        assert!(
            (pd - 3.49).abs() < 1e-12 && (qd - 1.92).abs() < 1e-12,
            "{pd} {qd}"
        );
        assert_eq!(case.buses[55].id, 56);
        assert_eq!(case.buses[55].bus_type, 3);
        let br = &case.branches[0];
        assert_eq!((br.from, br.to), (56, 1));
        assert_eq!(br.r, 0.0013398623);
        assert_eq!(br.b, 3.02770271595392E-008);
        assert!(br.status && br.ratio == 0.0 && br.angle_deg == 0.0);
        assert_eq!(case.bus_index()[&56], 55);
    }

    /// (a) Reduced Y at the default PCCs equals kron.py's JSON.
    #[test]
    fn ieee123_reduced_matches_json() {
        let t0 = Instant::now();
        let case = case_from_file();
        let red = reduce_case(&case, &ieee123_default_pcc(), false).unwrap();
        let j = json();
        assert_eq!(j["load_shunts"], serde_json::Value::Bool(false));
        let pcc: Vec<u32> = json_vec(&j["pcc_matpower"])
            .iter()
            .map(|&x| x as u32)
            .collect();
        assert_eq!(red.pcc_ids, pcc);
        let (g, b) = (json_matrix(&j["G"]), json_matrix(&j["B"]));
        assert_eq!(red.g.shape(), (5, 5));
        let ymax = g.zip_map(&b, |x, y| x.hypot(y)).max();
        let mut worst: f64 = 0.0;
        for i in 0..5 {
            for k in 0..5 {
                let err = Complex::new(red.g[(i, k)] - g[(i, k)], red.b[(i, k)] - b[(i, k)]).norm();
                worst = worst.max(err / ymax);
                if g[(i, k)] == 0.0 && b[(i, k)] == 0.0 {
                    assert!(
                        red.g[(i, k)].abs() <= 1e-9 * ymax && red.b[(i, k)].abs() <= 1e-9 * ymax,
                        "({i},{k}) should be zero: {} {}",
                        red.g[(i, k)],
                        red.b[(i, k)]
                    );
                }
            }
        }
        eprintln!(
            "ieee123 Y_red vs JSON: max |dY|/max|Y| = {worst:.3e} (max|Y| = {ymax:.3}), {:?}",
            t0.elapsed()
        );
        assert!(worst <= 1e-9, "relative error {worst:e}");
        assert_eq!(red.g, red.g.transpose(), "G not symmetric");
        assert_eq!(red.b, red.b.transpose(), "B not symmetric");
    }

    /// (b) P, Q at the paper's set points equal the JSON's derived P*, Q*.
    #[test]
    fn ieee123_injections_match_json() {
        let red = reduce_case(&case_from_file(), &ieee123_default_pcc(), false).unwrap();
        let (p, q) = red.injections(&delta_rad(), &E_STAR);
        let j = json();
        assert_eq!(json_vec(&j["set_points"]["delta_deg"]), DELTA_DEG);
        assert_eq!(json_vec(&j["set_points"]["E"]), E_STAR);
        let (dp, dq) = (
            max_abs_diff(&p, &json_vec(&j["P"])),
            max_abs_diff(&q, &json_vec(&j["Q"])),
        );
        eprintln!("ieee123 P, Q vs JSON: max |dP| = {dp:.3e}, max |dQ| = {dq:.3e}");
        assert!(dp <= 1e-9 && dq <= 1e-9, "{dp:e} {dq:e}");
        // Losses (README §5): ΣP = 0.0033, ΣQ = 0.0067.
        let (sp, sq): (f64, f64) = (p.iter().sum(), q.iter().sum());
        assert!(
            (sp - 0.0033).abs() < 5e-5 && (sq - 0.0067).abs() < 5e-5,
            "{sp} {sq}"
        );
    }

    /// (c) `--load-shunts` values printed in README §5.
    #[test]
    fn ieee123_load_shunts_match_readme() {
        let red = reduce_case(&case_from_file(), &ieee123_default_pcc(), true).unwrap();
        let (p, q) = red.injections(&delta_rad(), &E_STAR);
        let p_ref = [-0.003, 1.400, 0.178, 2.437, -0.516];
        let q_ref = [0.145, 0.770, -0.121, 1.678, -0.537];
        let (dp, dq) = (max_abs_diff(&p, &p_ref), max_abs_diff(&q, &q_ref));
        assert!(dp <= 1e-3 && dq <= 1e-3, "P {p:?} Q {q:?}");
        let sp: f64 = p.iter().sum();
        assert!((sp - 3.496).abs() <= 1e-3, "ΣP = {sp}");
    }

    /// The trigonometric form of the injections agrees with the complex form.
    #[test]
    fn injections_trig_form() {
        let red = reduce_case(&case_from_file(), &ieee123_default_pcc(), false).unwrap();
        let (d, e) = (delta_rad(), E_STAR);
        let (p, q) = red.injections(&d, &e);
        for i in 0..5 {
            let (mut pi, mut qi) = (0.0, 0.0);
            for k in 0..5 {
                let (s, c) = (d[i] - d[k]).sin_cos();
                let (g, b) = (red.g[(i, k)], red.b[(i, k)]);
                pi += e[i] * e[k] * (g * c + b * s);
                qi += e[i] * e[k] * (g * s - b * c);
            }
            assert!((p[i] - pi).abs() < 1e-11 && (q[i] - qi).abs() < 1e-11);
        }
    }

    /// Two buses, one line y = g − jb: P1 = E1² g − E1E2(g cos δ − b sin δ), and so on.
    #[test]
    fn injections_two_bus_by_hand() {
        let (gl, bl) = (0.4, 0.9);
        let g = DMatrix::from_row_slice(2, 2, &[gl, -gl, -gl, gl]);
        let b = DMatrix::from_row_slice(2, 2, &[-bl, bl, bl, -bl]);
        let (d, e1, e2) = (0.3f64, 1.02, 0.97);
        let (p, q) = injections(&g, &b, &[d, 0.0], &[e1, e2]);
        let (s, c) = d.sin_cos();
        assert!((p[0] - (e1 * e1 * gl - e1 * e2 * (gl * c - bl * s))).abs() < 1e-14);
        assert!((q[0] - (e1 * e1 * bl - e1 * e2 * (gl * s + bl * c))).abs() < 1e-14);
        // Power flowing out of bus 1 minus power arriving at bus 2 = series loss g|V1 − V2|².
        let dv = Complex::from_polar(e1, d) - Complex::from_polar(e2, 0.0);
        assert!((p[0] + p[1] - gl * dv.norm_sqr()).abs() < 1e-14);
        assert!((q[0] + q[1] - bl * dv.norm_sqr()).abs() < 1e-14);
    }

    fn case_text(bus_rows: &str, branch_rows: &str) -> String {
        format!(
            "function mpc = t\nmpc.version = '2';\nmpc.baseMVA = 1;\nmpc.bus = [\n{bus_rows}];\n\
             mpc.branch = [\n{branch_rows}];\n"
        )
    }

    fn bus_row(id: u32) -> String {
        format!("{id} 1 0 0 0 0 1 1 0 4.16 1 1.1 0.9;\n")
    }

    fn line_row(f: u32, t: u32, r: f64, x: f64) -> String {
        format!("{f} {t} {r} {x} 0 0 0 0 0 0 1 -360 360;\n")
    }

    /// (d) Kron reduction of a 2-line path onto its ends is the series combination.
    #[test]
    fn three_bus_path_is_series_line() {
        // Exact in binary: z1 = z2 = 1 (resistive), y_series = 1/2.
        let text = case_text(
            &(bus_row(1) + &bus_row(2) + &bus_row(3)),
            &(line_row(1, 2, 1.0, 0.0) + &line_row(2, 3, 1.0, 0.0)),
        );
        let case = parse_case(&text, "path.m").unwrap();
        let red = reduce_case(&case, &[1, 3], false).unwrap();
        assert_eq!(
            red.g,
            DMatrix::from_row_slice(2, 2, &[0.5, -0.5, -0.5, 0.5])
        );
        assert_eq!(red.b, DMatrix::zeros(2, 2));

        // General complex impedances: y = 1/(z1 + z2), to round-off; keep order respected.
        let (z1, z2) = (Complex::new(0.03, 0.11), Complex::new(0.07, 0.05));
        let text = case_text(
            &(bus_row(10) + &bus_row(20) + &bus_row(30)),
            &(line_row(10, 20, z1.re, z1.im) + &line_row(30, 20, z2.re, z2.im)),
        );
        let case = parse_case(&text, "path.m").unwrap();
        let red = reduce_case(&case, &[30, 10], false).unwrap();
        let y = Complex::new(1.0, 0.0) / (z1 + z2);
        let want = DMatrix::from_row_slice(2, 2, &[y, -y, -y, y]);
        let err = (red.y() - want).map(|z| z.norm()).max();
        assert!(err <= 1e-14 * y.norm(), "{err:e}");
        assert_eq!(red.pcc_ids, vec![30, 10]);
    }

    /// π model with tap and phase shift, bus shunts, load shunts, out-of-service branches.
    #[test]
    fn admittance_pi_tap_shift_shunts() {
        let text = "mpc.baseMVA = 100;\nmpc.bus = [\n\
            1 3 50 20 10 -5 1 1 0 230 1 1.1 0.9;\n\
            2 1 0 0 0 30 1 1 0 230 1 1.1 0.9;\n\
            3 1 0 0 0 0 1 1 0 230 1 1.1 0.9;\n];\n\
            mpc.branch = [\n\
            1 2 0.01 0.1 0.04 0 0 0 1.05 -3 1 -360 360;\n\
            2 3 0.02 0.2 0 0 0 0 0 0 0 -360 360;\n];\n";
        let case = parse_case(text, "tap.m").unwrap();
        let y = admittance(&case, false);
        let ys = Complex::new(1.0, 0.0) / Complex::new(0.01, 0.1);
        let t = Complex::from_polar(1.05, (-3.0f64).to_radians());
        let ytt = ys + Complex::new(0.0, 0.02);
        let want = [
            [
                ytt / (1.05 * 1.05) + Complex::new(0.1, -0.05),
                -ys / t.conj(),
                Complex::ZERO,
            ],
            [-ys / t, ytt + Complex::new(0.0, 0.3), Complex::ZERO],
            [Complex::ZERO; 3],
        ];
        for i in 0..3 {
            for k in 0..3 {
                assert!(
                    (y[(i, k)] - want[i][k]).norm() < 1e-12,
                    "({i},{k}) {}",
                    y[(i, k)]
                );
            }
        }
        let yl = admittance(&case, true);
        assert!((yl[(0, 0)] - y[(0, 0)] - Complex::new(0.5, -0.2)).norm() < 1e-15);
        // Bus 3 hangs on an out-of-service branch: an island when not kept.
        let e = reduce_case(&case, &[1, 2], false).unwrap_err();
        assert_eq!(
            e,
            MatpowerError::Island {
                indices: vec![2],
                ids: vec![3]
            }
        );
        assert!(e.to_string().contains("bus 3"), "{e}");
        // With a phase shifter Y is not symmetric and is not symmetrized.
        let red = reduce_case(&case, &[1, 2, 3], false).unwrap();
        assert!((red.y()[(0, 1)] - want[0][1]).norm() < 1e-12);
        assert!((red.y()[(1, 0)] - want[1][0]).norm() < 1e-12);
    }

    #[test]
    fn parser_syntax_variants() {
        let text = "% header\n\
            function mpc = odd\n\
            mpc.version = '2';\n\
            %{\nmpc.baseMVA = 7;\n%}\n\
            mpc.baseMVA = 1e2 ; % base\n\
            mpc.bus_name = { 'a%b'; 'it''s [' };\n\
            mpc.gen = [ 1 0 0 Inf -Inf 1 100 1 ...\n   300 10 ];\n\
            mpc.bus = [ 1, 3, 0.0, 0, 0, 0, 1, 1.0, 0, 4.16, 1, 1.1, .9 ; 2 1 +1.5E+001 \
            -2.5e-1 0 0 1 1 0 4.16 1 1.1 0.9 % comment\n];\n\
            mpc.branch = [1 2 0.01 ...  continued\n  0.02 0 0 0 0 0 0 1 -360 360]; mpc.x = [1 2];\n\
            mpc.gencost = [\n 2 0 0 3 0.01 40 0;\n];\nend\n";
        let case = parse_case(text, "odd.m").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(case.base_mva, 100.0);
        assert_eq!(case.buses.len(), 2);
        assert_eq!(case.buses[1].pd, 15.0);
        assert_eq!(case.buses[1].qd, -0.25);
        assert_eq!(case.buses[0].vmin, 0.9);
        assert_eq!(case.branches.len(), 1);
        assert_eq!(case.branches[0].x, 0.02);
        // An extra column on every row (e.g. OPF results) is fine; CRLF line ends too.
        let text = case_text(
            "1 3 0 0 0 0 1 1 0 4.16 1 1.1 0.9 5.5;\r\n2 1 0 0 0 0 1 1 0 4.16 1 1.1 0.9 6;\r\n",
            "1 2 0.1 0.2 0 0 0 0 0 0 1 -360 360 1 2 3 4;\r\n",
        );
        assert_eq!(parse_case(&text, "x.m").unwrap().buses.len(), 2);
    }

    /// (e) Malformed cases: the message names the file, the line and the problem.
    #[test]
    fn malformed_cases_name_the_line() {
        let good_bus = bus_row(1) + &bus_row(2);
        let good_branch = line_row(1, 2, 0.1, 0.2);
        // Lines: 1 function, 2 version, 3 baseMVA, 4 "mpc.bus = [", 5.. bus rows.
        let cases: Vec<(String, &str)> = vec![
            (
                case_text(&good_bus, &good_branch).replace("mpc.baseMVA = 1;\n", ""),
                "bad.m:9: no mpc.baseMVA",
            ),
            (
                case_text(&good_bus, "1 2 0.1 0.2 0 0 0 0 0 0;\n"),
                "bad.m:9: mpc.branch row has 10 columns",
            ),
            (
                case_text(
                    &good_bus,
                    &(good_branch.clone() + &line_row(2, 7, 0.1, 0.2)),
                ),
                "bad.m:10: branch 2 -> 7 names bus 7, which is not in mpc.bus",
            ),
            (
                case_text(
                    &(good_bus.clone() + "3 1 0 0 0 0 1 1 0 4.16 1 1.1;\n"),
                    &good_branch,
                ),
                "bad.m:7: mpc.bus: row has 12 columns, but the first row (line 5) has 13",
            ),
            (
                case_text("3 1 0 0 0 0 1 1 0 4.16 1 1.1;\n", &good_branch),
                "bad.m:5: mpc.bus row has 12 columns",
            ),
            (
                case_text(&(good_bus.clone() + &bus_row(1)), &good_branch),
                "bad.m:7: bus 1 is defined again (first at line 5)",
            ),
            (
                case_text(&good_bus.replace("4.16", "4.1x6"), &good_branch),
                "bad.m:5: mpc.bus: cannot read '4.1x6' as a number",
            ),
            (
                case_text(&good_bus, &line_row(1, 2, 0.0, 0.0)),
                "bad.m:9: branch 1 -> 2: zero impedance",
            ),
            (
                case_text(&good_bus, &line_row(2, 2, 0.1, 0.1)),
                "bad.m:9: branch 2 -> 2: connects bus 2 to itself",
            ),
            (
                case_text(&good_bus.replace("2 1 0", "2.5 1 0"), &good_branch),
                "bad.m:6: bus_i = 2.5 is not a positive integer",
            ),
            (
                case_text(&good_bus, &good_branch)
                    .strip_suffix("];\n")
                    .unwrap_or_default()
                    .to_string(),
                "bad.m:8: mpc.branch: the '[' opened here is never closed",
            ),
            (
                case_text(&good_bus, &good_branch).replacen("];\n", "\n", 1),
                "bad.m:8: mpc.bus: cannot read 'mpc.branch' as a number",
            ),
            (
                case_text(&good_bus, &good_branch).replace("mpc.baseMVA = 1", "mpc.baseMVA = 0"),
                "bad.m:3: mpc.baseMVA = 0 must be finite and > 0",
            ),
            (
                case_text(&good_bus, &good_branch) + "mpc.bus(:, 3) = 0;\n",
                "bad.m:11: indexed assignment to mpc.bus",
            ),
            (
                case_text(&good_bus, &good_branch) + "mpc.bus = [];\n",
                "bad.m:11: mpc.bus is assigned again (first at line 4)",
            ),
            (
                case_text(&good_bus, &good_branch).replace("mpc.version = '2'", "x = 'oops"),
                "bad.m:2: unterminated string",
            ),
        ];
        for (text, want) in &cases {
            let err = parse_case(text, "bad.m").expect_err(want).to_string();
            assert!(err.starts_with(want), "got  {err}\nwant {want}...\n{text}");
        }
        // PCC errors (no file line: the PCC list comes from the caller).
        let case = parse_case(&case_text(&good_bus, &good_branch), "ok.m").unwrap();
        let pcc_cases: [(&[u32], &str); 3] = [
            (&[1, 99], "PCC bus 99 is not a bus of the case"),
            (&[2, 2], "PCC bus 2 is listed more than once"),
            (&[], "Kron reduction: no bus to keep"),
        ];
        for (pcc, want) in pcc_cases {
            let err = reduce_case(&case, pcc, false).unwrap_err().to_string();
            assert_eq!(err, want);
        }
    }

    #[test]
    fn kron_errors() {
        let z = Complex::ZERO;
        let one = Complex::new(1.0, -2.0);
        // 0 - 1 connected, 2 - 3 a separate island of pure series lines.
        let y = DMatrix::from_row_slice(
            4,
            4,
            &[
                one, -one, z, z, -one, one, z, z, z, z, one, -one, z, z, -one, one,
            ],
        );
        assert!(matches!(
            kron_reduce(&y, &[0]),
            Err(MatpowerError::Island { ref indices, .. }) if indices == &vec![2, 3]
        ));
        assert!(kron_reduce(&y, &[0, 2]).is_ok());
        assert!(matches!(
            kron_reduce(&y, &[0, 0]),
            Err(MatpowerError::InvalidKeep(_))
        ));
        assert!(matches!(
            kron_reduce(&y, &[4]),
            Err(MatpowerError::InvalidKeep(_))
        ));
        assert!(matches!(
            kron_reduce(&DMatrix::zeros(2, 3), &[0]),
            Err(MatpowerError::InvalidKeep(_))
        ));
        let mut y_nan = y.clone();
        y_nan[(0, 0)] = Complex::new(f64::NAN, 0.0);
        assert!(matches!(
            kron_reduce(&y_nan, &[0, 2]),
            Err(MatpowerError::InvalidKeep(_))
        ));
        // Connected but singular: bus 2 has zero self-admittance (a lone mutual term).
        let a = Complex::new(0.0, 1.0);
        let y = DMatrix::from_row_slice(3, 3, &[one, -one, z, -one, one, z, z, z, z]);
        let mut y2 = y.clone();
        y2[(1, 2)] = a;
        y2[(2, 1)] = a;
        assert!(matches!(
            kron_reduce(&y2, &[0, 1]),
            Err(MatpowerError::Singular { index: 2, .. })
        ));
        // Singular only to round-off: bus 1's tie to the kept bus 0 is cancelled by a
        // negative shunt, leaving the floating line 1-2 (pivot ~ ε|y|, not exactly zero).
        let (a, yl) = (
            Complex::new(0.1, 0.3),
            Complex::new(1.0, 0.0) / Complex::new(0.07, 0.13),
        );
        let y3 = DMatrix::from_row_slice(3, 3, &[a, -a, z, -a, a + yl - a, -yl, z, -yl, yl]);
        assert!(matches!(
            kron_reduce(&y3, &[0]),
            Err(MatpowerError::Singular { .. })
        ));
        // Keeping everything returns the (permuted) matrix itself.
        let red = kron_reduce(&y, &[2, 1, 0]).unwrap();
        assert_eq!(red[(2, 2)], y[(0, 0)]);
        assert_eq!(red[(1, 2)], y[(1, 0)]);
    }

    #[test]
    fn ieee_names() {
        assert_eq!(ieee123_default_pcc(), [56, 47, 5, 17, 37]);
        let names = ["150", "35", "52", "67", "101"];
        let merged = ["149", "135", "152", "160", "197"];
        for (k, mp) in ieee123_default_pcc().into_iter().enumerate() {
            assert_eq!(ieee_name_to_bus(names[k]), Some(mp));
            assert_eq!(ieee_name_to_bus(merged[k]), Some(mp));
            assert_eq!(bus_to_ieee_name(mp), Some(names[k]));
        }
        // The table is a bijection onto the 56 buses of the case.
        let case = case_from_file();
        let mut seen = std::collections::HashSet::new();
        for bus in &case.buses {
            let name = bus_to_ieee_name(bus.id).expect("every bus named");
            assert_eq!(ieee_name_to_bus(name), Some(bus.id));
            assert!(seen.insert(name));
        }
        assert_eq!(ieee_name_to_bus("114"), None);
        assert_eq!(parse_bus_ref("56").unwrap(), 56);
        assert_eq!(parse_bus_ref("ieee:150").unwrap(), 56);
        assert_eq!(parse_bus_ref(" ieee:135 ").unwrap(), 47);
        for bad in ["ieee:114", "0", "-3", "x", "ieee:", ""] {
            assert!(
                matches!(parse_bus_ref(bad), Err(MatpowerError::BadBusRef(_))),
                "{bad}"
            );
        }
        // Same reduction whichever way the PCCs are named.
        let by_name: Vec<u32> = names
            .iter()
            .map(|n| parse_bus_ref(&format!("ieee:{n}")).unwrap())
            .collect();
        assert_eq!(by_name, ieee123_default_pcc());
    }

    /// Never panic: every prefix of the real case, and single-character corruptions of it.
    #[test]
    fn parse_never_panics() {
        let text = IEEE123_CASE_M;
        for end in (0..=text.len()).step_by(3) {
            let _ = parse_case(&text[..end], "prefix.m");
        }
        let bytes = text.as_bytes();
        const ALPHABET: &[u8] = b"[];,'%.= \n0-eE{}(\"x";
        let mut state = 0x2545F4914F6CDD1Du64;
        for _ in 0..2000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let pos = (state % bytes.len() as u64) as usize;
            let repl = ALPHABET[(state >> 40) as usize % ALPHABET.len()];
            let mut b = bytes.to_vec();
            b[pos] = repl;
            let s = String::from_utf8(b).expect("ascii");
            if let Ok(case) = parse_case(&s, "mutant.m") {
                let _ = reduce_case(&case, &ieee123_default_pcc(), false);
            }
        }
    }
}
