//! Problem files (docs/problem-format.md): TOML → a validated [`Problem`] whose expressions
//! live in one [`Pool`]. Every error names the file, line and column.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fmt;
use std::path::Path;

use num_rational::BigRational;
use num_traits::{Signed, Zero};
use serde::Deserialize;
use sha2::{Digest, Sha256};
use toml::Spanned;

use crate::model::expr::{Id, Pool};
use crate::model::parse::{parse_expr, Ast, BinOp, Func, RESERVED};

/// The `format` string this version reads.
pub const FORMAT: &str = "netlyap-problem/1";

/// An error in a problem file: `FILE:LINE:COL: message`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProblemError {
    /// The file name as given.
    pub file: String,
    /// 1-based line.
    pub line: usize,
    /// 1-based column (in characters).
    pub col: usize,
    /// What is wrong.
    pub message: String,
    /// Further errors of the same file found in the same pass (each its own line).
    pub more: Vec<ProblemError>,
}

impl fmt::Display for ProblemError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}:{}:{}: {}",
            self.file, self.line, self.col, self.message
        )?;
        for e in &self.more {
            write!(f, "\n{e}")?;
        }
        Ok(())
    }
}

impl ProblemError {
    /// All errors of `errs` as one error (the first, with the others in `more`), or `Ok`.
    fn collect(mut errs: Vec<ProblemError>) -> Result<(), ProblemError> {
        if errs.is_empty() {
            return Ok(());
        }
        let mut first = errs.remove(0);
        first.more.extend(errs);
        Err(first)
    }
}

impl std::error::Error for ProblemError {}

/// What a variable of the problem's pool stands for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum VarKind {
    /// State `index` of node `node`.
    State {
        /// node index
        node: usize,
        /// position among the node's states
        index: usize,
    },
    /// Primary input `index` of node `node`.
    Input {
        /// node index
        node: usize,
        /// position among the node's inputs
        index: usize,
    },
    /// Secondary input `index` of node `node`.
    Secondary {
        /// node index
        node: usize,
        /// position among the node's secondary inputs
        index: usize,
    },
    /// Argument `index` of coupling term `coupling` (its deviation w from the set point).
    Arg {
        /// coupling-term index
        coupling: usize,
        /// position among the term's arguments
        index: usize,
    },
}

/// A variable of the problem's pool.
#[derive(Clone, Debug)]
pub struct VarInfo {
    /// Its name in the problem file.
    pub name: String,
    /// What it is.
    pub kind: VarKind,
}

/// A named parameter.
#[derive(Clone, Debug)]
pub struct Param {
    /// Name.
    pub name: String,
    /// Its value as an expression (a constant node when rational).
    pub value: Id,
}

/// A node output y_ij = h_ij(x_i).
#[derive(Clone, Debug)]
pub struct Output {
    /// Name.
    pub name: String,
    /// Expression over the node's states.
    pub expr: Id,
}

/// A node (subsystem).
#[derive(Clone, Debug)]
pub struct Node {
    /// Name.
    pub name: String,
    /// Pool variables of the states, in order.
    pub states: Vec<u32>,
    /// Pool variables of the primary inputs.
    pub inputs: Vec<u32>,
    /// Pool variables of the secondary inputs.
    pub secondary: Vec<u32>,
    /// Outputs, in order.
    pub outputs: Vec<Output>,
    /// dx/dt, one expression per state, over states, inputs, secondary inputs.
    pub dynamics: Vec<Id>,
    /// Per state: whether its dynamics, as written in the file, name a primary input (the
    /// (C2) pieces of certificates/README.md build f_j(x, c_p, v) − f_j(x, 0, v) only for
    /// those; for the others it is exactly 0).
    pub mentions_input: Vec<bool>,
    /// The domain box D_i, one `[lo, hi]` per state.
    pub domain: Vec<[BigRational; 2]>,
}

/// An argument of a coupling term.
#[derive(Clone, Debug)]
pub struct Arg {
    /// Name within the term.
    pub name: String,
    /// Pool variable standing for its deviation w.
    pub var: u32,
    /// The output it reads: (node, output index).
    pub output: (usize, usize),
    /// Its set point w*.
    pub at: Id,
}

/// A coupling term φ(w) = F(w* + w) − F(w*).
#[derive(Clone, Debug)]
pub struct Coupling {
    /// Name.
    pub name: String,
    /// The input it feeds: (node, input index).
    pub feeds: (usize, usize),
    /// Arguments, in order.
    pub args: Vec<Arg>,
    /// φ as a function of the argument deviations (pool variables `args[k].var`).
    pub phi_args: Id,
    /// φ as a function of the states (each argument replaced by its output expression).
    pub phi_states: Id,
    /// F(w*), the term's value at the set point (used for reporting set-point powers).
    pub at_value: Id,
}

impl Coupling {
    /// The distinct nodes whose outputs this term reads, in increasing order.
    pub fn nodes_read(&self) -> Vec<usize> {
        let mut v: Vec<usize> = self.args.iter().map(|a| a.output.0).collect();
        v.sort_unstable();
        v.dedup();
        v
    }
}

/// A validated problem.
#[derive(Clone, Debug)]
pub struct Problem {
    /// The problem's `name`.
    pub name: String,
    /// Its `description`.
    pub description: String,
    /// The file name it was read from (for messages).
    pub file: String,
    /// SHA-256 of the file's bytes, lowercase hex.
    pub sha256: String,
    /// The file's text (for the self-check of certificates about it).
    pub text: String,
    /// All expressions.
    pub pool: Pool,
    /// The pool's variables.
    pub vars: Vec<VarInfo>,
    /// Parameters, in file (alphabetical) order.
    pub params: Vec<Param>,
    /// Nodes, in file order.
    pub nodes: Vec<Node>,
    /// Coupling terms, in file order.
    pub couplings: Vec<Coupling>,
}

/// SHA-256 of `bytes` as lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let d = Sha256::digest(bytes);
    d.iter().map(|b| format!("{b:02x}")).collect()
}

// ---------------------------------------------------------------------------------------
// Wire types (TOML)

/// A struct read only from a TOML table: serde's derived `Deserialize` also accepts the
/// struct's values as an array in field order (`["u", "a.y1", "0"]` for an argument), which
/// the format does not allow.
struct Table<T>(T);

impl<T> std::ops::Deref for Table<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

impl<'de, T: Deserialize<'de>> Deserialize<'de> for Table<T> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<T>(std::marker::PhantomData<T>);
        impl<'de, T: Deserialize<'de>> serde::de::Visitor<'de> for V<T> {
            type Value = T;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a table")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, a: A) -> Result<T, A::Error> {
                T::deserialize(serde::de::value::MapAccessDeserializer::new(a))
            }
        }
        d.deserialize_map(V(std::marker::PhantomData)).map(Table)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WireProblem {
    format: Spanned<String>,
    name: Spanned<String>,
    #[serde(default)]
    description: Option<String>,
    #[serde(default)]
    parameters: BTreeMap<String, Spanned<toml::Value>>,
    node: Vec<Spanned<Table<WireNode>>>,
    #[serde(default)]
    coupling: Vec<Spanned<Table<WireCoupling>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WireNode {
    name: Spanned<String>,
    states: Spanned<Vec<Spanned<String>>>,
    #[serde(default)]
    inputs: Vec<Spanned<String>>,
    #[serde(default)]
    secondary: Vec<Spanned<String>>,
    outputs: Spanned<Vec<Spanned<String>>>,
    dynamics: Spanned<BTreeMap<String, Spanned<String>>>,
    output: Spanned<BTreeMap<String, Spanned<String>>>,
    domain: Spanned<BTreeMap<String, Spanned<Vec<Spanned<toml::Value>>>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WireCoupling {
    name: Spanned<String>,
    feeds: Spanned<String>,
    #[serde(rename = "F")]
    f: Spanned<String>,
    args: Spanned<Vec<Spanned<Table<WireArg>>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WireArg {
    name: Spanned<String>,
    output: Spanned<String>,
    /// The argument's set point (default 0).
    #[serde(default)]
    at: Option<Spanned<toml::Value>>,
}

// ---------------------------------------------------------------------------------------

struct Ctx<'a> {
    file: &'a str,
    text: &'a str,
}

impl Ctx<'_> {
    fn err_at(&self, offset: usize, message: impl Into<String>) -> ProblemError {
        let offset = offset.min(self.text.len());
        let before = &self.text[..offset];
        let line = before.matches('\n').count() + 1;
        let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
        ProblemError {
            file: self.file.to_string(),
            line,
            col,
            message: message.into(),
            more: Vec::new(),
        }
    }

    fn err<T>(&self, s: &Spanned<T>, message: impl Into<String>) -> ProblemError {
        self.err_at(s.span().start, message)
    }

    /// Offset of the first content character of a string value.
    fn content_start<T>(&self, s: &Spanned<T>) -> usize {
        let st = s.span().start;
        let rest = &self.text.get(st..).unwrap_or("");
        if rest.starts_with("\"\"\"") || rest.starts_with("'''") {
            let mut o = st + 3;
            if self.text[o..].starts_with('\n') {
                o += 1;
            }
            o
        } else if rest.starts_with('"') || rest.starts_with('\'') {
            st + 1
        } else {
            st
        }
    }
}

fn valid_name(s: &str) -> bool {
    let mut c = s.chars();
    matches!(c.next(), Some(ch) if ch.is_ascii_alphabetic() || ch == '_')
        && c.all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
}

/// Lower an AST into the pool; `env` resolves names.
fn lower(pool: &mut Pool, ast: &Ast, env: &dyn Fn(&str) -> Option<Id>) -> Id {
    match ast {
        Ast::Num(q) => pool.constant(q.clone()),
        Ast::Pi => pool.pi(),
        Ast::Name(n, _) => env(n).expect("names are resolved before lowering"),
        Ast::Neg(a) => {
            let a = lower(pool, a, env);
            pool.neg(a)
        }
        Ast::Bin(op, a, b) => {
            let a = lower(pool, a, env);
            let b = lower(pool, b, env);
            match op {
                BinOp::Add => pool.add(a, b),
                BinOp::Sub => pool.sub(a, b),
                BinOp::Mul => pool.mul(a, b),
                BinOp::Div => pool.div(a, b),
            }
        }
        Ast::Pow(a, n) => {
            let a = lower(pool, a, env);
            pool.powi(a, *n)
        }
        Ast::Call(f, a) => {
            let a = lower(pool, a, env);
            match f {
                Func::Sin => pool.sin(a),
                Func::Cos => pool.cos(a),
                Func::Tanh => pool.tanh(a),
                Func::Exp => pool.exp(a),
                Func::Sqrt => pool.sqrt(a),
            }
        }
    }
}

impl Problem {
    /// Read and validate a problem file.
    pub fn from_file(path: &Path) -> Result<Problem, ProblemError> {
        let file = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|e| ProblemError {
            file: file.clone(),
            line: 0,
            col: 0,
            message: format!("cannot read the problem file: {e}"),
            more: Vec::new(),
        })?;
        let text = String::from_utf8(bytes).map_err(|e| {
            let ctx = Ctx {
                file: &file,
                text: "",
            };
            let mut err = ctx.err_at(0, "the problem file is not valid UTF-8");
            err.message = format!(
                "the problem file is not valid UTF-8 (byte {})",
                e.utf8_error().valid_up_to()
            );
            err
        })?;
        Problem::from_str(&text, &file)
    }

    /// Parse and validate problem text; `file` is used in messages.
    pub fn from_str(text: &str, file: &str) -> Result<Problem, ProblemError> {
        let ctx = Ctx { file, text };
        let wire: WireProblem = toml::from_str(text).map_err(|e| {
            let off = e.span().map_or(0, |s| s.start);
            let msg = e.message().trim().replace('\n', " ");
            ctx.err_at(off, explain_toml_error(text, off, &msg))
        })?;
        build(&ctx, wire, sha256_hex(text.as_bytes()))
    }

    /// Total number of states.
    pub fn n_states(&self) -> usize {
        self.nodes.iter().map(|n| n.states.len()).sum()
    }

    /// Total number of outputs.
    pub fn n_outputs(&self) -> usize {
        self.nodes.iter().map(|n| n.outputs.len()).sum()
    }

    /// Total number of primary inputs.
    pub fn n_inputs(&self) -> usize {
        self.nodes.iter().map(|n| n.inputs.len()).sum()
    }

    /// Index of a node by name.
    pub fn node_index(&self, name: &str) -> Option<usize> {
        self.nodes.iter().position(|n| n.name == name)
    }

    /// The coupling terms feeding node `i` (indices, in file order).
    pub fn terms_feeding(&self, i: usize) -> Vec<usize> {
        (0..self.couplings.len())
            .filter(|&t| self.couplings[t].feeds.0 == i)
            .collect()
    }

    /// N(i): the nodes other than `i` read by the terms feeding `i`, increasing.
    pub fn neighbours(&self, i: usize) -> Vec<usize> {
        let mut v: Vec<usize> = self
            .terms_feeding(i)
            .into_iter()
            .flat_map(|t| self.couplings[t].nodes_read())
            .filter(|&k| k != i)
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// c_ij as an expression over the states: the sum of the terms feeding input j of node i.
    pub fn input_sum(&mut self, i: usize, j: usize) -> Id {
        let terms: Vec<Id> = self
            .couplings
            .iter()
            .filter(|c| c.feeds == (i, j))
            .map(|c| c.phi_states)
            .collect();
        self.pool.sum(&terms)
    }

    /// True if every output is the state of the same position (y_i = x_i), as certification
    /// requires; otherwise the reason.
    pub fn check_identity_outputs(&self) -> Result<(), String> {
        for n in &self.nodes {
            if n.outputs.len() != n.states.len() {
                return Err(format!(
                    "node {}: certification requires y = x, but it has {} outputs and {} states",
                    n.name,
                    n.outputs.len(),
                    n.states.len()
                ));
            }
            for (k, o) in n.outputs.iter().enumerate() {
                if *self.pool.op(o.expr) != crate::model::expr::Op::Var(n.states[k]) {
                    return Err(format!(
                        "node {}: certification requires y = x, but output {} is not the state {}",
                        n.name, o.name, self.vars[n.states[k] as usize].name
                    ));
                }
            }
        }
        Ok(())
    }

    /// The position of node `i`'s first state in the stacked state vector.
    pub fn state_offset(&self, i: usize) -> usize {
        self.nodes[..i].iter().map(|n| n.states.len()).sum()
    }

    /// The position of node `i`'s first output in the stacked output vector.
    pub fn output_offset(&self, i: usize) -> usize {
        self.nodes[..i].iter().map(|n| n.outputs.len()).sum()
    }

    /// The position of node `i`'s first input in the stacked input vector.
    pub fn input_offset(&self, i: usize) -> usize {
        self.nodes[..i].iter().map(|n| n.inputs.len()).sum()
    }

    /// Names of all states, in stacked order.
    pub fn state_names(&self) -> Vec<String> {
        self.nodes
            .iter()
            .flat_map(|n| n.states.iter().map(|&v| self.vars[v as usize].name.clone()))
            .collect()
    }
}

fn build(ctx: &Ctx, w: WireProblem, sha256: String) -> Result<Problem, ProblemError> {
    if w.format.get_ref() != FORMAT {
        return Err(ctx.err(
            &w.format,
            format!(
                "expected format = \"{FORMAT}\", found \"{}\"",
                w.format.get_ref()
            ),
        ));
    }
    let name = w.name.get_ref().clone();
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(ctx.err(
            &w.name,
            "the problem name must be non-empty letters, digits, `-` or `_`",
        ));
    }
    if w.node.is_empty() {
        return Err(ctx.err_at(
            0,
            "the problem has no [[node]]: at least one node is required",
        ));
    }
    let mut pool = Pool::new();
    let mut vars: Vec<VarInfo> = Vec::new();

    // Parameters: parse all, then lower in dependency order.
    // Every parameter's error is reported, not only the first.
    let mut param_ast: BTreeMap<String, (Ast, usize)> = BTreeMap::new();
    let mut errs = Vec::new();
    for (pname, v) in &w.parameters {
        if !valid_name(pname) || RESERVED.contains(&pname.as_str()) {
            errs.push(ctx.err(v, format!("`{pname}` is not a valid parameter name")));
            continue;
        }
        match value_expr(ctx, v, &format!("parameter {pname}")) {
            Ok((ast, base)) => {
                param_ast.insert(pname.clone(), (ast, base));
            }
            Err(e) => errs.push(e),
        }
    }
    ProblemError::collect(errs)?;
    let mut param_ids: HashMap<String, Id> = HashMap::new();
    let mut params = Vec::new();
    {
        // Resolve by depth-first search with cycle detection.
        fn visit(
            n: &str,
            asts: &BTreeMap<String, (Ast, usize)>,
            ids: &mut HashMap<String, Id>,
            pool: &mut Pool,
            active: &mut Vec<String>,
            ctx: &Ctx,
        ) -> Result<Id, ProblemError> {
            if let Some(&id) = ids.get(n) {
                return Ok(id);
            }
            let (ast, base) = &asts[n];
            if active.iter().any(|a| a == n) {
                return Err(ctx.err_at(
                    *base,
                    format!(
                        "parameter {n} depends on itself (cycle: {} -> {n})",
                        active.join(" -> ")
                    ),
                ));
            }
            active.push(n.to_string());
            for (m, off) in ast.names() {
                if !asts.contains_key(m) {
                    return Err(ctx.err_at(base + off, format!("unknown name `{m}` in parameter {n} (parameters may use numbers, pi, functions and other parameters)")));
                }
                visit(m, asts, ids, pool, active, ctx)?;
            }
            active.pop();
            let env = |s: &str| ids.get(s).copied();
            let id = lower(pool, ast, &env);
            overflow_check(ctx, pool, *base, &format!("parameter {n}"))?;
            ids.insert(n.to_string(), id);
            Ok(id)
        }
        for pname in param_ast.keys() {
            let id = visit(
                pname,
                &param_ast,
                &mut param_ids,
                &mut pool,
                &mut Vec::new(),
                ctx,
            )?;
            params.push(Param {
                name: pname.clone(),
                value: id,
            });
        }
    }

    // Variables: names unique across the problem, not parameters or reserved.
    let mut taken: HashSet<String> = HashSet::new();
    let declare = |s: &Spanned<String>,
                   what: &str,
                   taken: &mut HashSet<String>|
     -> Result<(), ProblemError> {
        let n = s.get_ref();
        if !valid_name(n) {
            return Err(ctx.err(s, format!("`{n}` is not a valid {what} name")));
        }
        if RESERVED.contains(&n.as_str()) || param_ids.contains_key(n) {
            return Err(ctx.err(
                s,
                format!("{what} `{n}` clashes with a parameter or reserved name"),
            ));
        }
        if !taken.insert(n.clone()) {
            return Err(ctx.err(s, format!("{what} name `{n}` is used twice (state, input, secondary and output names are unique across the problem)")));
        }
        Ok(())
    };
    let mut node_names: HashMap<String, usize> = HashMap::new();
    let mut nodes: Vec<Node> = Vec::new();
    for (i, sn) in w.node.iter().enumerate() {
        let wn = sn.get_ref();
        let nname = wn.name.get_ref().clone();
        if !valid_name(&nname) {
            return Err(ctx.err(&wn.name, format!("`{nname}` is not a valid node name")));
        }
        if node_names.insert(nname.clone(), i).is_some() {
            return Err(ctx.err(&wn.name, format!("node name `{nname}` is used twice")));
        }
        if wn.states.get_ref().is_empty() {
            return Err(ctx.err(&wn.states, format!("node {nname} has no states")));
        }
        if wn.outputs.get_ref().is_empty() {
            return Err(ctx.err(&wn.outputs, format!("node {nname} has no outputs")));
        }
        let mut mk = |list: &[Spanned<String>],
                      what: &str,
                      kind: &dyn Fn(usize) -> VarKind,
                      taken: &mut HashSet<String>|
         -> Result<Vec<u32>, ProblemError> {
            let mut out = Vec::new();
            for (k, s) in list.iter().enumerate() {
                declare(s, what, taken)?;
                out.push(vars.len() as u32);
                vars.push(VarInfo {
                    name: s.get_ref().clone(),
                    kind: kind(k),
                });
            }
            Ok(out)
        };
        let states = mk(
            wn.states.get_ref(),
            "state",
            &|k| VarKind::State { node: i, index: k },
            &mut taken,
        )?;
        let inputs = mk(
            &wn.inputs,
            "input",
            &|k| VarKind::Input { node: i, index: k },
            &mut taken,
        )?;
        let secondary = mk(
            &wn.secondary,
            "secondary input",
            &|k| VarKind::Secondary { node: i, index: k },
            &mut taken,
        )?;
        for s in wn.outputs.get_ref() {
            declare(s, "output", &mut taken)?;
        }
        nodes.push(Node {
            name: nname,
            states,
            inputs,
            secondary,
            outputs: Vec::new(),
            dynamics: Vec::new(),
            mentions_input: Vec::new(),
            domain: Vec::new(),
        });
    }

    // Node expressions; every entry's error is reported, not only the first.
    let names_of: HashMap<String, String> = {
        let mut m = HashMap::new();
        for (j, sn) in w.node.iter().enumerate() {
            let wn = sn.get_ref();
            let nn = nodes[j].name.clone();
            for s in wn.states.get_ref() {
                m.insert(s.get_ref().clone(), format!("a state of node {nn}"));
            }
            for s in &wn.inputs {
                m.insert(s.get_ref().clone(), format!("an input of node {nn}"));
            }
            for s in &wn.secondary {
                m.insert(
                    s.get_ref().clone(),
                    format!("a secondary input of node {nn}"),
                );
            }
            for s in wn.outputs.get_ref() {
                m.insert(s.get_ref().clone(), format!("an output of node {nn}"));
            }
        }
        m
    };
    let mut node_errs: Vec<ProblemError> = Vec::new();
    for (i, sn) in w.node.iter().enumerate() {
        let wn = sn.get_ref();
        let nname = nodes[i].name.clone();
        let scope_dyn: HashMap<String, u32> = nodes[i]
            .states
            .iter()
            .chain(&nodes[i].inputs)
            .chain(&nodes[i].secondary)
            .map(|&v| (vars[v as usize].name.clone(), v))
            .collect();
        let scope_out: HashMap<String, u32> = nodes[i]
            .states
            .iter()
            .map(|&v| (vars[v as usize].name.clone(), v))
            .collect();
        let state_names: Vec<String> = wn
            .states
            .get_ref()
            .iter()
            .map(|s| s.get_ref().clone())
            .collect();
        let output_names: Vec<String> = wn
            .outputs
            .get_ref()
            .iter()
            .map(|s| s.get_ref().clone())
            .collect();
        check_keys(
            ctx,
            &wn.dynamics,
            &state_names,
            &format!("node {nname} dynamics"),
            "state",
        )?;
        check_keys(
            ctx,
            &wn.output,
            &output_names,
            &format!("node {nname} output"),
            "output",
        )?;
        check_keys(
            ctx,
            &wn.domain,
            &state_names,
            &format!("node {nname} domain"),
            "state",
        )?;
        for s in &state_names {
            let src = &wn.dynamics.get_ref()[s];
            let id = match expr_in_scope(
                ctx,
                src,
                &scope_dyn,
                &param_ids,
                &mut pool,
                &format!("node {nname} dynamics of {s}"),
                &|m: &str| hint_for(m, &nname, &names_of, "dynamics"),
            ) {
                Ok(id) => id,
                Err(e) => {
                    node_errs.push(e);
                    pool.zero()
                }
            };
            nodes[i].dynamics.push(id);
            let input_names: Vec<&str> = nodes[i]
                .inputs
                .iter()
                .map(|&v| vars[v as usize].name.as_str())
                .collect();
            let mentions = parse_expr(src.get_ref())
                .map(|ast| ast.names().iter().any(|(m, _)| input_names.contains(m)))
                .unwrap_or(true);
            nodes[i].mentions_input.push(mentions);
        }
        for o in &output_names {
            let src = &wn.output.get_ref()[o];
            let id = match expr_in_scope(
                ctx,
                src,
                &scope_out,
                &param_ids,
                &mut pool,
                &format!("node {nname} output {o}"),
                &|m: &str| hint_for(m, &nname, &names_of, "output"),
            ) {
                Ok(id) => id,
                Err(e) => {
                    node_errs.push(e);
                    pool.zero()
                }
            };
            nodes[i].outputs.push(Output {
                name: o.clone(),
                expr: id,
            });
        }
        for s in &state_names {
            let b = &wn.domain.get_ref()[s];
            let what = format!("node {nname} domain of {s}");
            if b.get_ref().len() != 2 {
                return Err(ctx.err(b, format!("{what}: expected [lo, hi]")));
            }
            let lo = exact_number(ctx, &b.get_ref()[0], &what)?;
            let hi = exact_number(ctx, &b.get_ref()[1], &what)?;
            if !(lo.is_negative() && hi.is_positive()) {
                return Err(ctx.err(
                    b,
                    format!("{what}: need lo < 0 < hi (the origin must be interior)"),
                ));
            }
            nodes[i].domain.push([lo, hi]);
        }
    }
    ProblemError::collect(node_errs)?;

    // Coupling terms.
    let mut couplings = Vec::new();
    let mut term_names = HashSet::new();
    for (t, sc) in w.coupling.iter().enumerate() {
        let wc = sc.get_ref();
        let cname = wc.name.get_ref().clone();
        if !term_names.insert(cname.clone()) {
            return Err(ctx.err(
                &wc.name,
                format!("coupling term name `{cname}` is used twice"),
            ));
        }
        let what = format!("coupling term {cname}");
        let (fnode, finput) = {
            let s = wc.feeds.get_ref();
            let (nn, inp) = s.split_once('.').ok_or_else(|| {
                ctx.err(
                    &wc.feeds,
                    format!("{what}: feeds must be \"node.input\", found \"{s}\""),
                )
            })?;
            let ni = *node_names.get(nn).ok_or_else(|| {
                ctx.err(
                    &wc.feeds,
                    format!("{what}: feeds names node `{nn}`, which does not exist"),
                )
            })?;
            let ii = nodes[ni]
                .inputs
                .iter()
                .position(|&v| vars[v as usize].name == inp)
                .ok_or_else(|| {
                    ctx.err(&wc.feeds, format!("{what}: node {nn} has no input `{inp}`"))
                })?;
            (ni, ii)
        };
        if wc.args.get_ref().is_empty() {
            return Err(ctx.err(&wc.args, format!("{what}: needs at least one argument")));
        }
        let mut args = Vec::new();
        let mut arg_scope: HashMap<String, u32> = HashMap::new();
        let mut seen_outputs = HashSet::new();
        for (k, sa) in wc.args.get_ref().iter().enumerate() {
            let wa = sa.get_ref();
            let an = wa.name.get_ref();
            if !valid_name(an) || RESERVED.contains(&an.as_str()) || param_ids.contains_key(an) {
                return Err(ctx.err(
                    &wa.name,
                    format!(
                        "{what}: `{an}` is not a valid argument name (or clashes with a parameter)"
                    ),
                ));
            }
            let os = wa.output.get_ref();
            let (nn, on) = os.split_once('.').ok_or_else(|| {
                ctx.err(
                    &wa.output,
                    format!("{what}: output must be \"node.output\", found \"{os}\""),
                )
            })?;
            let ni = *node_names.get(nn).ok_or_else(|| {
                ctx.err(
                    &wa.output,
                    format!("{what}: argument {an} reads node `{nn}`, which does not exist"),
                )
            })?;
            let oi = nodes[ni]
                .outputs
                .iter()
                .position(|o| o.name == on)
                .ok_or_else(|| {
                    ctx.err(
                        &wa.output,
                        format!("{what}: node {nn} has no output `{on}`"),
                    )
                })?;
            if !seen_outputs.insert((ni, oi)) {
                return Err(ctx.err(
                    &wa.output,
                    format!("{what}: two arguments read the same output {os}"),
                ));
            }
            let var = vars.len() as u32;
            vars.push(VarInfo {
                name: format!("{cname}.{an}"),
                kind: VarKind::Arg {
                    coupling: t,
                    index: k,
                },
            });
            if arg_scope.insert(an.clone(), var).is_some() {
                return Err(ctx.err(
                    &wa.name,
                    format!("{what}: argument name `{an}` is used twice"),
                ));
            }
            let (ast, base) = match &wa.at {
                Some(at) => value_expr(ctx, at, &format!("{what} set point of {an}"))?,
                None => (Ast::Num(BigRational::zero()), sa.span().start),
            };
            for (m, off) in ast.names() {
                if !param_ids.contains_key(m) {
                    return Err(ctx.err_at(base + off, format!("unknown name `{m}` in {what} set point of {an} (set points are expressions over parameters)")));
                }
            }
            let env = |s: &str| param_ids.get(s).copied();
            let at = lower(&mut pool, &ast, &env);
            overflow_check(ctx, &pool, base, &format!("{what} set point of {an}"))?;
            args.push(Arg {
                name: an.clone(),
                var,
                output: (ni, oi),
                at,
            });
        }
        let mut read: Vec<usize> = args.iter().map(|a| a.output.0).collect();
        read.sort_unstable();
        read.dedup();
        if read.len() > 2 {
            return Err(ctx.err(
                &wc.args,
                format!(
                    "{what}: reads the outputs of {} nodes; at most two are allowed",
                    read.len()
                ),
            ));
        }
        // Parse F once, lower three times.
        let base = ctx.content_start(&wc.f);
        let ast = parse_expr(wc.f.get_ref())
            .map_err(|e| ctx.err_at(base + e.offset, format!("{what} F: {}", e.message)))?;
        for (m, off) in ast.names() {
            if !arg_scope.contains_key(m) && !param_ids.contains_key(m) {
                return Err(ctx.err_at(
                    base + off,
                    format!(
                        "unknown name `{m}` in {what} F (F may use its arguments and parameters)"
                    ),
                ));
            }
        }
        // φ(w) in argument deviations.
        let shifted_args: HashMap<String, Id> = args
            .iter()
            .map(|a| {
                let v = pool.var(a.var);
                (a.name.clone(), pool.add(a.at, v))
            })
            .collect();
        let at_only: HashMap<String, Id> = args.iter().map(|a| (a.name.clone(), a.at)).collect();
        let shifted_states: HashMap<String, Id> = args
            .iter()
            .map(|a| {
                let h = nodes[a.output.0].outputs[a.output.1].expr;
                (a.name.clone(), pool.add(a.at, h))
            })
            .collect();
        // Borrowed, not cloned: the parameters are the whole problem's (O(N) of them), and
        // cloning them for every term made building a 1000-node problem quadratic.
        let env_shift = |s: &str| shifted_args.get(s).or_else(|| param_ids.get(s)).copied();
        let env_base = |s: &str| at_only.get(s).or_else(|| param_ids.get(s)).copied();
        let env_states = |s: &str| shifted_states.get(s).or_else(|| param_ids.get(s)).copied();
        let f_shift = lower(&mut pool, &ast, &env_shift);
        let f_base = lower(&mut pool, &ast, &env_base);
        let f_states = lower(&mut pool, &ast, &env_states);
        overflow_check(ctx, &pool, base, &format!("{what} F"))?;
        let phi_args = pool.dev(f_shift, f_base);
        let phi_states = pool.dev(f_states, f_base);
        couplings.push(Coupling {
            name: cname,
            feeds: (fnode, finput),
            args,
            phi_args,
            phi_states,
            at_value: f_base,
        });
    }

    let problem = Problem {
        name,
        description: w.description.unwrap_or_default(),
        file: ctx.file.to_string(),
        sha256,
        text: ctx.text.to_string(),
        pool,
        vars,
        params,
        nodes,
        couplings,
    };

    // Equilibrium at the origin, exactly.
    for (i, sn) in w.node.iter().enumerate() {
        let wn = sn.get_ref();
        let n = &problem.nodes[i];
        for (k, &d) in n.dynamics.iter().enumerate() {
            let sname = &problem.vars[n.states[k] as usize].name;
            let src = &wn.dynamics.get_ref()[sname];
            match problem.pool.exact_at_origin(d) {
                Ok(v) if v.is_zero() => {}
                Ok(v) => {
                    return Err(ctx.err_at(ctx.content_start(src), format!(
                        "node {}: the dynamics of {sname} are {} at the origin (x = 0, inputs = 0, secondary = 0), not 0: the origin must be an equilibrium",
                        n.name,
                        v
                    )))
                }
                Err(why) => {
                    return Err(ctx.err_at(ctx.content_start(src), format!(
                        "node {}: cannot establish exactly that the dynamics of {sname} vanish at the origin: {why}",
                        n.name
                    )))
                }
            }
        }
        for o in &n.outputs {
            let src = &wn.output.get_ref()[&o.name];
            match problem.pool.exact_at_origin(o.expr) {
                Ok(v) if v.is_zero() => {}
                _ => {
                    return Err(ctx.err_at(
                        ctx.content_start(src),
                        format!(
                            "node {}: output {} is not exactly 0 at the origin",
                            n.name, o.name
                        ),
                    ))
                }
            }
        }
    }
    Ok(problem)
}

fn check_keys<T>(
    ctx: &Ctx,
    table: &Spanned<BTreeMap<String, Spanned<T>>>,
    expected: &[String],
    what: &str,
    kind: &str,
) -> Result<(), ProblemError> {
    for k in expected {
        if !table.get_ref().contains_key(k) {
            return Err(ctx.err(table, format!("{what}: missing an entry for {kind} `{k}`")));
        }
    }
    for (k, v) in table.get_ref() {
        if !expected.contains(k) {
            return Err(ctx.err(v, format!("{what}: `{k}` is not a {kind} of this node")));
        }
    }
    Ok(())
}

/// A TOML value holding an expression: a string, or an integer.
fn value_expr(
    ctx: &Ctx,
    v: &Spanned<toml::Value>,
    what: &str,
) -> Result<(Ast, usize), ProblemError> {
    match v.get_ref() {
        toml::Value::String(s) => {
            let base = ctx.content_start(v);
            let ast = parse_expr(s)
                .map_err(|e| ctx.err_at(base + e.offset, format!("{what}: {}", e.message)))?;
            Ok((ast, base))
        }
        toml::Value::Integer(n) => Ok((
            Ast::Num(BigRational::from_integer((*n).into())),
            v.span().start,
        )),
        toml::Value::Float(_) => Err(float_error(ctx, v, what)),
        other => Err(ctx.err(
            v,
            format!(
                "{what}: expected a string expression or an integer, found a {}",
                other.type_str()
            ),
        )),
    }
}

/// A TOML float where an exact number belongs; the fix quotes the number as written.
fn float_error(ctx: &Ctx, v: &Spanned<toml::Value>, what: &str) -> ProblemError {
    let written = ctx.text.get(v.span()).unwrap_or("").trim();
    match v.get_ref() {
        toml::Value::Float(f) if f.is_finite() && !written.is_empty() => ctx.err(
            v,
            format!("{what}: TOML floats are not exact; write the number as a string, \"{written}\""),
        ),
        _ => ctx.err(
            v,
            format!("{what}: `{written}` is not a finite number (numbers are exact, written as strings, e.g. \"1.5\")"),
        ),
    }
}

/// An exact number: a string decimal / `p/q`, or an integer.
fn exact_number(
    ctx: &Ctx,
    v: &Spanned<toml::Value>,
    what: &str,
) -> Result<BigRational, ProblemError> {
    match v.get_ref() {
        toml::Value::String(s) => {
            // An exact number is a constant rational expression (e.g. "-1.5", "-3/2").
            let base = ctx.content_start(v);
            let ast = parse_expr(s)
                .map_err(|e| ctx.err_at(base + e.offset, format!("{what}: {}", e.message)))?;
            if let Some((m, off)) = ast.names().first() {
                return Err(ctx.err_at(
                    base + off,
                    format!("{what}: expected an exact number, found the name `{m}`"),
                ));
            }
            let mut pool = Pool::new();
            let id = lower(&mut pool, &ast, &|_| None);
            overflow_check(ctx, &pool, base, what)?;
            pool.exact_at_origin(id)
                .map_err(|_| ctx.err_at(base, format!("{what}: expected an exact rational number")))
        }
        toml::Value::Integer(n) => Ok(BigRational::from_integer((*n).into())),
        toml::Value::Float(_) => Err(float_error(ctx, v, what)),
        other => Err(ctx.err(
            v,
            format!(
                "{what}: expected an exact number, found a {}",
                other.type_str()
            ),
        )),
    }
}

#[allow(clippy::too_many_arguments)]
fn expr_in_scope(
    ctx: &Ctx,
    src: &Spanned<String>,
    scope: &HashMap<String, u32>,
    params: &HashMap<String, Id>,
    pool: &mut Pool,
    what: &str,
    hint: &dyn Fn(&str) -> Option<String>,
) -> Result<Id, ProblemError> {
    let base = ctx.content_start(src);
    let ast = parse_expr(src.get_ref())
        .map_err(|e| ctx.err_at(base + e.offset, format!("{what}: {}", e.message)))?;
    for (m, off) in ast.names() {
        if !scope.contains_key(m) && !params.contains_key(m) {
            let h = hint(m).map(|h| format!(": {h}")).unwrap_or_default();
            return Err(ctx.err_at(base + off, format!("unknown name `{m}` in {what}{h}")));
        }
    }
    let vars: HashMap<String, Id> = scope
        .iter()
        .map(|(k, &v)| (k.clone(), pool.var(v)))
        .collect();
    let env = |s: &str| vars.get(s).copied().or_else(|| params.get(s).copied());
    let id = lower(pool, &ast, &env);
    overflow_check(ctx, pool, base, what)?;
    Ok(id)
}

/// A TOML error message with the table it is in and, for a missing field, what the field
/// is (serde names neither).
fn explain_toml_error(text: &str, off: usize, msg: &str) -> String {
    let off = off.min(text.len());
    let before = &text[..off];
    // The enclosing [header] (the last one starting before the error) and where it starts.
    let mut header = None;
    let mut start = 0;
    let mut pos = 0;
    for line in text.split_inclusive('\n') {
        if pos > off {
            break;
        }
        if line.trim_start().starts_with('[') {
            header = Some(line.trim().to_string());
            start = pos;
        }
        pos += line.len();
    }
    let mut place = String::new();
    let mut in_args = false;
    let schema = ["missing field", "unknown field", "invalid type"]
        .iter()
        .any(|p| msg.starts_with(p));
    if let (Some(h), true) = (&header, schema) {
        let entry_name = text[start..]
            .lines()
            .skip(1)
            .take_while(|l| !l.trim_start().starts_with('['))
            .find_map(|l| {
                let t = l.trim();
                t.strip_prefix("name")
                    .and_then(|r| r.trim_start().strip_prefix('='))
                    .map(|r| r.trim().trim_matches('"').to_string())
            });
        let line_of_err = text[before.rfind('\n').map_or(0, |p| p + 1)..]
            .lines()
            .next()
            .unwrap_or("");
        in_args = line_of_err.trim_start().starts_with("args") || line_of_err.contains("output =");
        place = format!(
            " (in {}{h}{})",
            if in_args {
                "an entry of `args` of "
            } else {
                ""
            },
            entry_name.map(|n| format!(" \"{n}\"")).unwrap_or_default()
        );
    }
    let fix = match msg
        .strip_prefix("missing field `")
        .and_then(|r| r.strip_suffix('`'))
    {
        Some("output") if in_args => {
            ": every argument names the output it reads, output = \"NODE.OUTPUT\""
        }
        Some("name") => ": every node, coupling term and argument has a name",
        Some("feeds") => ": a coupling term names the input it feeds, feeds = \"NODE.INPUT\"",
        Some("F") => ": a coupling term gives its function of the arguments, F = \"…\"",
        Some("states") | Some("outputs") => ": a node lists its states and outputs, in order",
        Some("dynamics") => ": [node.dynamics] gives d(state)/dt for every state",
        Some("output") | Some("domain") => ": see docs/problem-format.md for the node tables",
        _ => "",
    };
    format!("{msg}{place}{fix}")
}

/// The fix for an unknown name `m` in node `node`'s `what` (dynamics or output), when `m`
/// is declared elsewhere: a neighbour's state or output is reached through a coupling term.
fn hint_for(m: &str, node: &str, names: &HashMap<String, String>, what: &str) -> Option<String> {
    let d = names.get(m)?;
    if d.ends_with(&format!("node {node}")) {
        return Some(format!(
            "`{m}` is {d}, which a node's {what} cannot use (dynamics may use the node's states, inputs and secondary inputs; outputs only its states)"
        ));
    }
    Some(format!(
        "`{m}` is {d}; a node's {what} may use only its own variables — write the cross-node part as a [[coupling]] term that reads the other node's output (args = [{{ name = \"…\", output = \"NODE.OUTPUT\" }}]) and feeds one of node {node}'s inputs (feeds = \"{node}.INPUT\"), then use that input here (docs/problem-format.md, \"Coupling terms\")"
    ))
}

/// The size limit of exact numbers (docs/problem-format.md, "Limits"), reported at the
/// value whose evaluation met it.
fn overflow_check(ctx: &Ctx, pool: &Pool, at: usize, what: &str) -> Result<(), ProblemError> {
    match pool.overflow() {
        Some(bits) => Err(ctx.err_at(
            at,
            format!(
                "{what}: a number of {bits} bits arises, beyond the limit of {} bits",
                crate::model::expr::MAX_RATIONAL_BITS
            ),
        )),
        None => Ok(()),
    }
}
