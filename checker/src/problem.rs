//! The problem file (docs/problem-format.md, normative): TOML → a validated model with
//! resolved names, exact parameters, and the exact equilibrium check (Validation 3).
//! Every error names the file position of the offending value.

use crate::expr::{self, eval_exact, Expr, Sym, Var, XVal};
use crate::ival::Iv;
use crate::num::{Work, MAX_WORK, Q};
use crate::wire::Table;
use num_traits::{Signed, Zero};
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap, HashSet};
use toml::Spanned;

/// A validated problem.
#[derive(Debug)]
pub struct Problem {
    /// The problem's `name`.
    pub name: String,
    /// Parameter enclosures, by index.
    pub params: Vec<Iv>,
    /// The nodes, in file order.
    pub nodes: Vec<Node>,
    /// The coupling terms, in file order.
    pub terms: Vec<Term>,
}

/// A node (subsystem).
#[derive(Debug)]
pub struct Node {
    /// Its name.
    pub name: String,
    /// State names.
    pub states: Vec<String>,
    /// Primary input names.
    pub inputs: Vec<String>,
    /// Secondary input names.
    pub secondary: Vec<String>,
    /// Output names.
    pub outputs: Vec<String>,
    /// ẋ_j, one expression per state.
    pub dynamics: Vec<Expr>,
    /// True if output j is exactly the bare name of state j, for every j (y = x).
    pub output_is_state: bool,
    /// The domain box D_i, exact.
    pub domain: Vec<(Q, Q)>,
}

/// A coupling term φ(w) = F(w* + w) − F(w*).
#[derive(Debug)]
pub struct Term {
    /// Its name.
    pub name: String,
    /// The node it feeds.
    pub node: usize,
    /// The input (of that node) it feeds.
    pub input: usize,
    /// F over `Var::Arg(j)` and parameters.
    pub f: Expr,
    /// The arguments, in order.
    pub args: Vec<Arg>,
}

/// One argument of a coupling term.
#[derive(Debug)]
pub struct Arg {
    /// Node whose output it reads.
    pub node: usize,
    /// Which output of that node.
    pub output: usize,
    /// Enclosure of the set point w*.
    pub at: Iv,
}

/// A problem-file error: byte offset (if known) and message.
#[derive(Debug)]
pub struct PErr {
    /// Byte offset in the file.
    pub at: Option<usize>,
    /// What is wrong.
    pub msg: String,
}

impl PErr {
    /// Renders `FILE:LINE:COL: message`.
    pub fn render(&self, file: &str, text: &str) -> String {
        match self.at {
            Some(off) => {
                let off = off.min(text.len());
                let before = text.get(..off).unwrap_or("");
                let line = before.matches('\n').count() + 1;
                let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
                format!("{file}:{line}:{col}: {}", self.msg)
            }
            None => format!("{file}: {}", self.msg),
        }
    }
}

fn err<T>(at: usize, msg: impl Into<String>) -> Result<T, PErr> {
    Err(PErr { at: Some(at), msg: msg.into() })
}

type S<T> = Spanned<T>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProblem {
    format: S<String>,
    name: S<String>,
    #[allow(dead_code)]
    description: Option<String>,
    #[serde(default)]
    parameters: BTreeMap<String, S<toml::Value>>,
    node: Vec<Table<RawNode>>,
    #[serde(default)]
    coupling: Vec<Table<RawCoupling>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNode {
    name: S<String>,
    states: Vec<S<String>>,
    #[serde(default)]
    inputs: Vec<S<String>>,
    #[serde(default)]
    secondary: Vec<S<String>>,
    outputs: Vec<S<String>>,
    dynamics: S<BTreeMap<String, S<String>>>,
    output: S<BTreeMap<String, S<String>>>,
    domain: S<BTreeMap<String, S<Vec<S<toml::Value>>>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCoupling {
    name: S<String>,
    feeds: S<String>,
    #[serde(rename = "F")]
    f: S<String>,
    args: S<Vec<Table<RawArg>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawArg {
    name: S<String>,
    output: S<String>,
    /// The set point; absent means 0.
    #[serde(default)]
    at: Option<S<String>>,
}

const RESERVED: [&str; 6] = ["pi", "sin", "cos", "tanh", "exp", "sqrt"];

fn is_name(s: &str) -> bool {
    let mut b = s.bytes();
    matches!(b.next(), Some(c) if c.is_ascii_alphabetic() || c == b'_') && b.all(|c| c.is_ascii_alphanumeric() || c == b'_')
}

/// Parses and validates a problem file.
pub fn parse_problem(text: &str) -> Result<Problem, PErr> {
    let raw: RawProblem =
        toml::from_str(text).map_err(|e| PErr { at: e.span().map(|s| s.start), msg: e.message().trim().replace('\n', " ") })?;
    Builder { text, work: Work::new(MAX_WORK) }.build(raw)
}

struct Builder<'a> {
    text: &'a str,
    /// The meter of the exact evaluations of the whole file.
    work: Work,
}

impl Builder<'_> {
    /// Parses a TOML string value as an expression; errors point into the string.
    fn expr(&self, v: &S<String>, resolve: &dyn Fn(&str) -> Option<Sym>) -> Result<Expr, PErr> {
        expr::parse(v.get_ref(), resolve).map_err(|e| PErr { at: Some(self.pos_in(v, e.pos)), msg: e.msg })
    }

    /// File offset of byte `i` of a string value (exact unless the TOML string has escapes).
    fn pos_in(&self, v: &S<String>, i: usize) -> usize {
        let sp = v.span();
        let raw = self.text.get(sp.clone()).unwrap_or("");
        let open = if raw.starts_with("\"\"\"") || raw.starts_with("'''") { 3 } else { 1 };
        let body = raw.get(open..).unwrap_or("");
        if raw.starts_with('"') && body.get(..v.get_ref().len()) != Some(v.get_ref().as_str()) {
            return sp.start; // escapes: point at the string
        }
        sp.start + open + i
    }

    fn build(&self, raw: RawProblem) -> Result<Problem, PErr> {
        if raw.format.get_ref() != "netlyap-problem/1" {
            return err(raw.format.span().start, format!("format must be \"netlyap-problem/1\", not {:?}", raw.format.get_ref()));
        }
        let nm = raw.name.get_ref();
        if nm.is_empty() || !nm.bytes().all(|c| c.is_ascii_alphanumeric() || c == b'-' || c == b'_') {
            return err(raw.name.span().start, "name must be letters, digits, `-` and `_`");
        }
        let (params, pnames) = self.parameters(&raw.parameters)?;
        let piv: Vec<Iv> = params.iter().map(XVal::iv).collect();
        let pres = |n: &str| pnames.get(n).map(|&k| Sym::Param(k));

        // Variable names: valid, not reserved, not parameters, unique across the problem.
        let mut seen: HashSet<String> = HashSet::new();
        let check_var = |v: &S<String>, seen: &mut HashSet<String>, global: bool| -> Result<(), PErr> {
            let n = v.get_ref();
            let at = v.span().start;
            if !is_name(n) {
                return err(at, format!("`{n}` is not a valid name"));
            }
            if RESERVED.contains(&n.as_str()) || pnames.contains_key(n) {
                return err(at, format!("`{n}` is a reserved word or a parameter name"));
            }
            if global && !seen.insert(n.clone()) {
                return err(at, format!("`{n}` is declared twice (states, inputs, secondary inputs and outputs must be unique)"));
            }
            Ok(())
        };
        if raw.node.is_empty() {
            return err(0, "at least one [[node]] is required");
        }
        let mut nodes = Vec::new();
        let mut node_names: HashMap<String, usize> = HashMap::new();
        for rn in &raw.node {
            if node_names.insert(rn.name.get_ref().clone(), nodes.len()).is_some() {
                return err(rn.name.span().start, format!("node `{}` is declared twice", rn.name.get_ref()));
            }
            if rn.states.is_empty() || rn.outputs.is_empty() {
                return err(rn.name.span().start, "a node needs at least one state and one output");
            }
            for v in rn.states.iter().chain(&rn.inputs).chain(&rn.secondary).chain(&rn.outputs) {
                check_var(v, &mut seen, true)?;
            }
            nodes.push(self.node(rn, &params, &pres)?);
        }
        let mut terms = Vec::new();
        let mut term_names = HashSet::new();
        for rc in &raw.coupling {
            if !term_names.insert(rc.name.get_ref().clone()) {
                return err(rc.name.span().start, format!("coupling term `{}` is declared twice", rc.name.get_ref()));
            }
            let (node, input) = Self::reference(&rc.feeds, &raw.node, &node_names, true)?;
            let mut args = Vec::new();
            let mut anames: Vec<String> = Vec::new();
            let mut read: HashSet<(usize, usize)> = HashSet::new();
            let mut arg_nodes: HashSet<usize> = HashSet::new();
            if rc.args.get_ref().is_empty() {
                return err(rc.args.span().start, "a coupling term needs at least one argument");
            }
            for a in rc.args.get_ref() {
                let mut none = HashSet::new();
                check_var(&a.name, &mut none, false)?;
                if anames.contains(a.name.get_ref()) {
                    return err(a.name.span().start, format!("argument `{}` is declared twice", a.name.get_ref()));
                }
                anames.push(a.name.get_ref().clone());
                let (an, ao) = Self::reference(&a.output, &raw.node, &node_names, false)?;
                if !read.insert((an, ao)) {
                    return err(a.output.span().start, "two arguments of one term may not name the same output");
                }
                arg_nodes.insert(an);
                let at = match &a.at {
                    None => Iv::point(0.0),
                    Some(s) => {
                        let at_e = self.expr(s, &pres)?;
                        match eval_exact(&at_e, &params, &|_| XVal::R(Iv::NAN), &self.work) {
                            Ok(v) if !v.iv().is_nan() => v.iv(),
                            Ok(_) => return err(s.span().start, "the set point is undefined"),
                            Err(m) => return err(s.span().start, m),
                        }
                    }
                };
                args.push(Arg { node: an, output: ao, at });
            }
            if arg_nodes.len() > 2 {
                return err(rc.args.span().start, "the outputs read by one term must belong to at most two nodes");
            }
            let ares = |n: &str| anames.iter().position(|x| x == n).map(|j| Sym::Var(Var::Arg(j))).or_else(|| pres(n));
            let f = self.expr(&rc.f, &ares)?;
            terms.push(Term { name: rc.name.get_ref().clone(), node, input, f, args });
        }
        Ok(Problem { name: nm.clone(), params: piv, nodes, terms })
    }

    /// Resolves `"node.input"` (want_input) or `"node.output"`.
    fn reference(r: &S<String>, raw: &[Table<RawNode>], names: &HashMap<String, usize>, want_input: bool) -> Result<(usize, usize), PErr> {
        let at = r.span().start;
        let kind = if want_input { "input" } else { "output" };
        let Some((n, v)) = r.get_ref().rsplit_once('.') else {
            return err(at, format!("expected \"node.{kind}\""));
        };
        let Some(&k) = names.get(n) else {
            return err(at, format!("no node named `{n}`"));
        };
        let list = if want_input { &raw[k].inputs } else { &raw[k].outputs };
        match list.iter().position(|x| x.get_ref() == v) {
            Some(j) => Ok((k, j)),
            None => err(at, format!("node `{n}` has no {kind} `{v}`")),
        }
    }

    /// Parameters: parsed, ordered topologically (cycles are errors), evaluated exactly.
    fn parameters(&self, raw: &BTreeMap<String, S<toml::Value>>) -> Result<(Vec<XVal>, HashMap<String, usize>), PErr> {
        let names: HashMap<String, usize> = raw.keys().enumerate().map(|(i, k)| (k.clone(), i)).collect();
        let mut exprs = Vec::new();
        for (k, v) in raw {
            let at = v.span().start;
            if !is_name(k) || RESERVED.contains(&k.as_str()) {
                return err(at, format!("`{k}` is not a valid parameter name"));
            }
            let e = match v.get_ref() {
                toml::Value::Integer(i) => Expr::Num(Box::new((Q::from_integer((*i).into()), Iv::from_q(&Q::from_integer((*i).into()))))),
                toml::Value::String(s) => {
                    let sv = S::new(v.span(), s.clone());
                    self.expr(&sv, &|n: &str| names.get(n).map(|&j| Sym::Param(j)))?
                }
                toml::Value::Float(_) => return err(at, "TOML floats are not exact: write the number as a string"),
                _ => return err(at, "a parameter is a string expression or an integer"),
            };
            exprs.push((at, e));
        }
        // Kahn's algorithm on the dependency graph.
        let n = exprs.len();
        let mut deps: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (i, (_, e)) in exprs.iter().enumerate() {
            collect_params(e, &mut deps[i]);
        }
        let mut indeg: Vec<usize> = deps.iter().map(Vec::len).collect();
        let mut users: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (i, d) in deps.iter().enumerate() {
            for &j in d {
                users[j].push(i);
            }
        }
        let mut ready: Vec<usize> = (0..n).filter(|&i| indeg[i] == 0).collect();
        let mut vals: Vec<XVal> = vec![XVal::R(Iv::NAN); n];
        let mut done = 0;
        while let Some(i) = ready.pop() {
            done += 1;
            let v = eval_exact(&exprs[i].1, &vals, &|_| XVal::R(Iv::NAN), &self.work).map_err(|m| PErr { at: Some(exprs[i].0), msg: m })?;
            if v.iv().is_nan() {
                return err(exprs[i].0, "the parameter's value is undefined");
            }
            vals[i] = v;
            for &u in &users[i] {
                indeg[u] -= 1;
                if indeg[u] == 0 {
                    ready.push(u);
                }
            }
        }
        if done < n {
            let i = (0..n).find(|&i| indeg[i] > 0).unwrap_or(0);
            return err(exprs.get(i).map_or(0, |e| e.0), "parameters depend on each other in a cycle");
        }
        Ok((vals, names))
    }

    fn node(&self, rn: &RawNode, params: &[XVal], pres: &dyn Fn(&str) -> Option<Sym>) -> Result<Node, PErr> {
        let list = |v: &[S<String>]| v.iter().map(|s| s.get_ref().clone()).collect::<Vec<_>>();
        let (states, inputs, secondary, outputs) = (list(&rn.states), list(&rn.inputs), list(&rn.secondary), list(&rn.outputs));
        let find = |l: &[String], n: &str| l.iter().position(|x| x == n);
        let dres = |n: &str| {
            find(&states, n)
                .map(|j| Sym::Var(Var::State(j)))
                .or_else(|| find(&inputs, n).map(|j| Sym::Var(Var::Input(j))))
                .or_else(|| find(&secondary, n).map(|j| Sym::Var(Var::Secondary(j))))
                .or_else(|| pres(n))
        };
        let ores = |n: &str| find(&states, n).map(|j| Sym::Var(Var::State(j))).or_else(|| pres(n));
        let entries = |t: &S<BTreeMap<String, S<String>>>, keys: &[String], what: &str| -> Result<Vec<S<String>>, PErr> {
            if let Some(k) = t.get_ref().keys().find(|k| !keys.contains(k)) {
                return err(t.span().start, format!("{what} has an entry `{k}` that is not one of {keys:?}"));
            }
            keys.iter()
                .map(|k| {
                    t.get_ref()
                        .get(k)
                        .cloned()
                        .ok_or_else(|| PErr { at: Some(t.span().start), msg: format!("{what} has no entry for `{k}`") })
                })
                .collect()
        };
        let dyn_src = entries(&rn.dynamics, &states, "dynamics")?;
        let out_src = entries(&rn.output, &outputs, "output")?;
        let mut dynamics = Vec::new();
        let zero = |v: Var| match v {
            Var::State(_) | Var::Input(_) | Var::Secondary(_) => XVal::Q(Q::zero()),
            Var::Arg(_) => XVal::R(Iv::NAN),
        };
        for (s, src) in states.iter().zip(&dyn_src) {
            let e = self.expr(src, &dres)?;
            // Validation 3: f_i(0, 0, 0) = 0 exactly.
            let why = match eval_exact(&e, params, &zero, &self.work) {
                Ok(XVal::Q(q)) if q.is_zero() => None,
                Ok(XVal::Q(q)) => Some(format!("is {q} at the origin, not 0")),
                Ok(XVal::R(_)) => Some("cannot be established to be exactly 0 at the origin".into()),
                Err(m) => Some(format!("at the origin: {m}")),
            };
            if let Some(why) = why {
                return err(src.span().start, format!("node {}: the dynamics of state {s} {why}", rn.name.get_ref()));
            }
            dynamics.push(e);
        }
        let mut output_is_state = outputs.len() == states.len();
        for (j, (o, src)) in outputs.iter().zip(&out_src).enumerate() {
            let e = self.expr(src, &ores)?;
            match eval_exact(&e, params, &zero, &self.work) {
                Ok(XVal::Q(q)) if q.is_zero() => {}
                Ok(_) => return err(src.span().start, format!("node {}: output {o} is not exactly 0 at the origin", rn.name.get_ref())),
                Err(m) => return err(src.span().start, format!("node {}: output {o} at the origin: {m}", rn.name.get_ref())),
            }
            output_is_state &= matches!(e, Expr::Var(Var::State(k)) if k == j);
        }
        let mut domain = Vec::new();
        let dom = &rn.domain;
        if let Some(k) = dom.get_ref().keys().find(|k| !states.contains(k)) {
            return err(dom.span().start, format!("domain has an entry `{k}` that is not a state"));
        }
        for s in &states {
            let Some(pair) = dom.get_ref().get(s) else {
                return err(dom.span().start, format!("domain has no entry for `{s}`"));
            };
            let [lo, hi] = pair.get_ref().as_slice() else {
                return err(pair.span().start, "a domain entry is [lo, hi]");
            };
            let (l, h) = (self.exact_number(lo, params, pres)?, self.exact_number(hi, params, pres)?);
            if !(l.is_negative() && h.is_positive()) {
                return err(pair.span().start, format!("the domain of {s} must satisfy lo < 0 < hi"));
            }
            domain.push((l, h));
        }
        Ok(Node { name: rn.name.get_ref().clone(), states, inputs, secondary, outputs, dynamics, output_is_state, domain })
    }

    /// A domain bound: a TOML integer, or a string expression over numbers and parameters
    /// whose value is an exact rational.
    fn exact_number(&self, v: &S<toml::Value>, params: &[XVal], pres: &dyn Fn(&str) -> Option<Sym>) -> Result<Q, PErr> {
        let at = v.span().start;
        match v.get_ref() {
            toml::Value::Integer(i) => Ok(Q::from_integer((*i).into())),
            toml::Value::String(s) => {
                let e = self.expr(&S::new(v.span(), s.clone()), pres)?;
                match eval_exact(&e, params, &|_| XVal::R(Iv::NAN), &self.work) {
                    Ok(XVal::Q(q)) => Ok(q),
                    Ok(_) => err(at, "a domain bound must be an exact rational"),
                    Err(m) => err(at, m),
                }
            }
            _ => err(at, "a domain bound is a string or an integer (TOML floats are not exact)"),
        }
    }
}

fn collect_params(e: &Expr, out: &mut Vec<usize>) {
    match e {
        Expr::Param(k) => {
            if !out.contains(k) {
                out.push(*k);
            }
        }
        Expr::Num(_) | Expr::Pi | Expr::Var(_) => {}
        Expr::Neg(a) | Expr::Pow(a, _) | Expr::Func(_, a) => collect_params(a, out),
        Expr::Add(a, b) | Expr::Sub(a, b) | Expr::Mul(a, b) | Expr::Div(a, b) => {
            collect_params(a, out);
            collect_params(b, out);
        }
    }
}
