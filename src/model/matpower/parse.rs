//! The MATPOWER (format version 2) case-file parser.

use super::*;

// ------------------------------------------------------------------------------------------
// Parsing
// ------------------------------------------------------------------------------------------

#[derive(Debug, Clone, PartialEq)]
pub(super) enum TokKind {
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
pub(super) struct Tok {
    kind: TokKind,
    line: usize,
}

pub(super) fn perr(file: &str, line: usize, message: impl Into<String>) -> MatpowerError {
    MatpowerError::Parse {
        file: file.to_string(),
        line,
        message: message.into(),
    }
}

/// Split MATLAB text into tokens: `%` comments, `%{ … %}` block comments, `...` continuations
/// and single- or double-quoted strings are handled; everything else is words and punctuation.
pub(super) fn tokenize(text: &str, file: &str) -> Result<(Vec<Tok>, usize), MatpowerError> {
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

pub(super) fn describe(kind: &TokKind) -> String {
    match kind {
        TokKind::Word(w) => format!("'{w}'"),
        TokKind::Punct(c) => format!("'{c}'"),
        TokKind::Str => "a string".into(),
        TokKind::Newline => "end of line".into(),
    }
}

pub(super) fn is_stmt_end(kind: &TokKind) -> bool {
    matches!(
        kind,
        TokKind::Newline | TokKind::Punct(';') | TokKind::Punct(',')
    )
}

/// Skip one statement starting at `i`, including bracketed parts spanning several lines.
/// Returns the index of the terminating token (or `toks.len()`).
pub(super) fn skip_statement(
    toks: &[Tok],
    mut i: usize,
    file: &str,
) -> Result<usize, MatpowerError> {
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
pub(super) struct RawMatrix {
    line: usize,
    rows: Vec<(usize, Vec<f64>)>,
}

/// Read the numbers of a matrix literal; `i` points just after `[`. Returns the matrix and the
/// index just after `]`.
pub(super) fn read_matrix(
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
pub(super) fn finite(v: f64, what: &str, file: &str, line: usize) -> Result<f64, MatpowerError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(perr(file, line, format!("{what} = {v} is not finite")))
    }
}

/// A nonnegative integer that fits in `u32`, or a parse error naming the column.
pub(super) fn integer(v: f64, what: &str, file: &str, line: usize) -> Result<u32, MatpowerError> {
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

pub(super) fn bus_number(
    v: f64,
    what: &str,
    file: &str,
    line: usize,
) -> Result<u32, MatpowerError> {
    match integer(v, what, file, line) {
        Ok(0) | Err(_) => Err(perr(
            file,
            line,
            format!("{what} = {v} is not a positive integer bus number"),
        )),
        Ok(n) => Ok(n),
    }
}

pub(super) const BUS_COLS: usize = 13;
pub(super) const BRANCH_COLS: usize = 11;

pub(super) fn convert_bus(row: &[f64], line: usize, file: &str) -> Result<Bus, MatpowerError> {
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

pub(super) fn convert_branch(
    row: &[f64],
    line: usize,
    file: &str,
) -> Result<Branch, MatpowerError> {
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
