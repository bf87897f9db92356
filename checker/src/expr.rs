//! Problem-file expressions: the grammar of docs/problem-format.md, parsed with byte
//! positions, and evaluated three ways — exactly (the origin checks), over intervals with
//! derivatives ([`Ad`]), and syntactically (affinity in the inputs).

use crate::ad::Ad;
use crate::fail_if;
use crate::ival::{consts, Iv};
use crate::num::{bits, parse_decimal, Work, MAX_BITS, MAX_NUMBER_LEN, Q};
use num_traits::{One, Signed, Zero};

/// Deepest nesting of parentheses, unary minus and function calls.
pub const MAX_NESTING: usize = 256;
/// Deepest expression tree (also bounds chains of binary operators).
pub const MAX_DEPTH: usize = 400;
/// Largest |integer exponent|.
pub const MAX_POW: i64 = 1000;

/// An elementary function.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Func {
    /// sin
    Sin,
    /// cos
    Cos,
    /// tanh
    Tanh,
    /// exp
    Exp,
    /// sqrt
    Sqrt,
}

/// A variable in scope of an expression.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Var {
    /// The node's j-th state.
    State(usize),
    /// The node's j-th primary input.
    Input(usize),
    /// The node's j-th secondary input.
    Secondary(usize),
    /// A coupling term's j-th argument.
    Arg(usize),
}

/// What a name resolves to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sym {
    /// The i-th parameter.
    Param(usize),
    /// A variable.
    Var(Var),
}

/// An expression tree. Numbers keep their exact value and its outward f64 enclosure.
#[derive(Clone, Debug)]
pub enum Expr {
    /// An exact number.
    Num(Box<(Q, Iv)>),
    /// π.
    Pi,
    /// A parameter, by index.
    Param(usize),
    /// A variable.
    Var(Var),
    /// −a.
    Neg(Box<Expr>),
    /// a + b.
    Add(Box<Expr>, Box<Expr>),
    /// a − b.
    Sub(Box<Expr>, Box<Expr>),
    /// a · b.
    Mul(Box<Expr>, Box<Expr>),
    /// a / b.
    Div(Box<Expr>, Box<Expr>),
    /// aⁿ, n an integer.
    Pow(Box<Expr>, i64),
    /// f(a).
    Func(Func, Box<Expr>),
}

/// A parse error at a byte offset of the expression string.
#[derive(Debug)]
pub struct ParseError {
    /// Byte offset of the offending character.
    pub pos: usize,
    /// What is wrong.
    pub msg: String,
}

struct Parser<'a> {
    s: &'a [u8],
    src: &'a str,
    i: usize,
    nest: usize,
    resolve: &'a dyn Fn(&str) -> Option<Sym>,
}

type R = Result<(Expr, usize), ParseError>;

/// Parses `src` with the grammar of the problem format; `resolve` gives the names in scope.
pub fn parse(src: &str, resolve: &dyn Fn(&str) -> Option<Sym>) -> Result<Expr, ParseError> {
    let mut p = Parser { s: src.as_bytes(), src, i: 0, nest: 0, resolve };
    let (e, _) = p.expr()?;
    p.ws();
    fail_if(p.i < p.s.len(), || p.err(format!("unexpected `{}`", p.ch())))?;
    Ok(e)
}

impl Parser<'_> {
    fn err(&self, msg: impl Into<String>) -> ParseError {
        ParseError { pos: self.i, msg: msg.into() }
    }
    fn ch(&self) -> char {
        self.src[self.i..].chars().next().unwrap_or(' ')
    }
    fn ws(&mut self) {
        while self.i < self.s.len() && self.s[self.i].is_ascii_whitespace() {
            self.i += 1;
        }
    }
    fn peek(&mut self) -> Option<u8> {
        self.ws();
        self.s.get(self.i).copied()
    }
    fn bin(&self, op: u8, a: (Expr, usize), b: (Expr, usize)) -> R {
        let d = a.1.max(b.1) + 1;
        fail_if(d > MAX_DEPTH, || self.err(format!("expression deeper than {MAX_DEPTH}")))?;
        let (a, b) = (Box::new(a.0), Box::new(b.0));
        Ok((
            match op {
                b'+' => Expr::Add(a, b),
                b'-' => Expr::Sub(a, b),
                b'*' => Expr::Mul(a, b),
                _ => Expr::Div(a, b),
            },
            d,
        ))
    }
    fn enter(&mut self) -> Result<(), ParseError> {
        self.nest += 1;
        fail_if(self.nest > MAX_NESTING, || self.err(format!("nesting deeper than {MAX_NESTING}")))?;
        Ok(())
    }
    fn expr(&mut self) -> R {
        let mut a = self.term()?;
        while let Some(op @ (b'+' | b'-')) = self.peek() {
            self.i += 1;
            let b = self.term()?;
            a = self.bin(op, a, b)?;
        }
        Ok(a)
    }
    fn term(&mut self) -> R {
        let mut a = self.unary()?;
        while let Some(op @ (b'*' | b'/')) = self.peek() {
            self.i += 1;
            let b = self.unary()?;
            a = self.bin(op, a, b)?;
        }
        Ok(a)
    }
    fn unary(&mut self) -> R {
        if self.peek() == Some(b'-') {
            self.i += 1;
            self.enter()?;
            let (e, d) = self.unary()?;
            self.nest -= 1;
            return Ok((Expr::Neg(Box::new(e)), d + 1));
        }
        let (a, d) = self.atom()?;
        if self.peek() != Some(b'^') {
            return Ok((a, d));
        }
        self.i += 1;
        let n = self.exponent()?;
        fail_if(self.peek() == Some(b'^'), || self.err("`^` cannot be chained (write a^(b*c) as an integer power of one atom)"))?;
        Ok((Expr::Pow(Box::new(a), n), d + 1))
    }
    fn exponent(&mut self) -> Result<i64, ParseError> {
        let paren = self.peek() == Some(b'(');
        if paren {
            self.i += 1;
        }
        let neg = self.peek() == Some(b'-');
        if neg {
            self.i += 1;
        }
        self.ws();
        let start = self.i;
        while self.i < self.s.len() && self.s[self.i].is_ascii_digit() {
            self.i += 1;
        }
        fail_if(start == self.i, || self.err("the exponent must be an integer"))?;
        let txt = &self.src[start..self.i];
        let n = match txt.parse::<i64>() {
            Ok(n) if n <= MAX_POW => n,
            _ => return Err(ParseError { pos: start, msg: format!("exponent beyond ±{MAX_POW}") }),
        };
        if paren {
            fail_if(self.peek() != Some(b')'), || self.err("expected `)` after the exponent"))?;
            self.i += 1;
        }
        Ok(if neg { -n } else { n })
    }
    /// `( expr )`, at the `(`.
    fn group(&mut self) -> R {
        self.i += 1;
        self.enter()?;
        let e = self.expr()?;
        self.nest -= 1;
        fail_if(self.peek() != Some(b')'), || self.err("expected `)`"))?;
        self.i += 1;
        Ok(e)
    }
    fn atom(&mut self) -> R {
        let start = match self.peek() {
            None => return Err(self.err("unexpected end of expression")),
            Some(_) => self.i,
        };
        let c = self.s[start];
        if c == b'(' {
            return self.group();
        }
        if c.is_ascii_digit() {
            while self.i < self.s.len() && (self.s[self.i].is_ascii_alphanumeric() || self.s[self.i] == b'.') {
                let prev_e = matches!(self.s[self.i], b'e' | b'E');
                self.i += 1;
                if prev_e && matches!(self.s.get(self.i), Some(b'+' | b'-')) {
                    self.i += 1;
                }
            }
            let txt = &self.src[start..self.i];
            if txt.len() > MAX_NUMBER_LEN {
                return Err(ParseError { pos: start, msg: format!("number longer than {MAX_NUMBER_LEN} characters (the limit)") });
            }
            return match parse_decimal(txt) {
                Ok(q) => {
                    let iv = Iv::from_q(&q);
                    Ok((Expr::Num(Box::new((q, iv))), 1))
                }
                Err(m) => Err(ParseError { pos: start, msg: format!("bad number `{txt}`: {m}") }),
            };
        }
        if c.is_ascii_alphabetic() || c == b'_' {
            while self.i < self.s.len() && (self.s[self.i].is_ascii_alphanumeric() || self.s[self.i] == b'_') {
                self.i += 1;
            }
            let name = &self.src[start..self.i];
            let f = match name {
                "pi" => return Ok((Expr::Pi, 1)),
                "sin" => Some(Func::Sin),
                "cos" => Some(Func::Cos),
                "tanh" => Some(Func::Tanh),
                "exp" => Some(Func::Exp),
                "sqrt" => Some(Func::Sqrt),
                _ => None,
            };
            if let Some(f) = f {
                fail_if(self.peek() != Some(b'('), || self.err(format!("`{name}` must be followed by `(`")))?;
                let (e, d) = self.group()?;
                return Ok((Expr::Func(f, Box::new(e)), d + 1));
            }
            return match (self.resolve)(name) {
                Some(Sym::Param(k)) => Ok((Expr::Param(k), 1)),
                Some(Sym::Var(v)) => Ok((Expr::Var(v), 1)),
                None => Err(ParseError { pos: start, msg: format!("unknown name `{name}` (not a parameter or a variable in scope here)") }),
            };
        }
        Err(self.err(format!("unexpected `{}`", self.ch())))
    }
}

/// An exactly known rational, or a real known only by an enclosure.
#[derive(Clone, Debug)]
pub enum XVal {
    /// Exactly this rational.
    Q(Q),
    /// Some real in this interval (not established to be rational).
    R(Iv),
}

impl XVal {
    /// An enclosure of the value.
    pub fn iv(&self) -> Iv {
        match self {
            XVal::Q(q) => Iv::from_q(q),
            XVal::R(i) => *i,
        }
    }
    fn is_zero(&self) -> bool {
        matches!(self, XVal::Q(q) if q.is_zero())
    }
}

fn exact_sqrt(q: &Q) -> Option<Q> {
    let (n, d) = (q.numer(), q.denom());
    let (rn, rd) = (n.sqrt(), d.sqrt());
    (&rn * &rn == *n && &rd * &rd == *d).then(|| Q::new(rn, rd))
}

/// Exact evaluation (docs/problem-format.md, Validation 3): rationals stay exact;
/// sin(0) = tanh(0) = 0, cos(0) = exp(0) = 1, √ of a rational square is exact, a product
/// with an exact 0 factor is 0 and u⁰ = 1 — both only for a u that is itself defined, since
/// every operand is evaluated first and an undefined one is an error; anything else becomes
/// an enclosure. Errors: a division by 0 (or by a value not established to be non-zero), √
/// of a number not established to be ≥ 0, 0^(−n), any other undefined value, a rational
/// beyond [`MAX_BITS`] bits, and exact work beyond the meter `w`'s limit.
pub fn eval_exact(e: &Expr, params: &[XVal], var: &dyn Fn(Var) -> XVal, w: &Work) -> Result<XVal, String> {
    use XVal::{Q as X, R};
    let v = match e {
        Expr::Num(b) => X(b.0.clone()),
        Expr::Pi => R(consts().pi),
        Expr::Param(k) => params.get(*k).cloned().ok_or("parameter out of range")?,
        Expr::Var(v) => var(*v),
        Expr::Neg(a) => match eval_exact(a, params, var, w)? {
            X(q) => X(-q),
            R(i) => R(-i),
        },
        Expr::Add(a, b) | Expr::Sub(a, b) => {
            let (x, y) = (eval_exact(a, params, var, w)?, eval_exact(b, params, var, w)?);
            let add = matches!(e, Expr::Add(..));
            match (&x, &y) {
                (X(p), X(q)) => X(w.op(p, q, |p, q| if add { p + q } else { p - q })?),
                _ => R(if add { x.iv() + y.iv() } else { x.iv() - y.iv() }),
            }
        }
        Expr::Mul(a, b) => {
            let (x, y) = (eval_exact(a, params, var, w)?, eval_exact(b, params, var, w)?);
            match (&x, &y) {
                _ if x.is_zero() || y.is_zero() => X(Q::zero()),
                (X(p), X(q)) => X(w.op(p, q, |p, q| p * q)?),
                _ => R(x.iv() * y.iv()),
            }
        }
        Expr::Div(a, b) => {
            let (x, y) = (eval_exact(a, params, var, w)?, eval_exact(b, params, var, w)?);
            fail_if(y.is_zero(), || String::from("division by zero"))?;
            let nonzero = |v: &XVal| match v {
                XVal::Q(_) => true,
                XVal::R(i) => !i.is_nan() && !i.contains_zero(),
            };
            match (&x, &y) {
                (X(p), X(q)) => X(w.op(p, q, |p, q| p / q)?),
                _ if !nonzero(&y) => return Err("cannot establish that a divisor is non-zero".into()),
                _ if x.is_zero() => X(Q::zero()),
                _ => R(x.iv() / y.iv()),
            }
        }
        Expr::Pow(a, n) => match eval_exact(a, params, var, w)? {
            _ if *n == 0 => X(Q::one()),
            X(q) if q.is_zero() && *n < 0 => return Err("0 raised to a negative power".into()),
            X(q) => {
                let b = bits(&q).saturating_mul(n.unsigned_abs());
                fail_if(b > MAX_BITS, || format!("a number of more than {MAX_BITS} bits would arise (the limit)"))?;
                w.charge(2 * (b / 64 + 16).pow(2))?;
                // q is in lowest terms, so are its powers: no gcd needed.
                let k = n.unsigned_abs() as u32;
                let p = Q::new_raw(q.numer().pow(k), q.denom().pow(k));
                X(if *n < 0 { p.recip() } else { p })
            }
            R(i) => R(i.powi(*n)),
        },
        Expr::Func(f, a) => {
            let x = eval_exact(a, params, var, w)?;
            match (f, &x) {
                (Func::Sin | Func::Tanh, _) if x.is_zero() => X(Q::zero()),
                (Func::Cos | Func::Exp, _) if x.is_zero() => X(Q::one()),
                (Func::Sqrt, X(q)) if q.is_negative() => return Err("square root of a negative number".into()),
                (Func::Sqrt, R(i)) if i.lo < 0.0 => return Err("square root of a number not established to be >= 0".into()),
                (Func::Sqrt, X(q)) => match w.charge(8 * (bits(q) / 64 + 16).pow(2)).and(Ok(exact_sqrt(q)))? {
                    Some(r) => X(r),
                    None => R(x.iv().sqrt()),
                },
                _ => {
                    let i = x.iv();
                    R(match f {
                        Func::Sin => i.sin_cos().0,
                        Func::Cos => i.sin_cos().1,
                        Func::Tanh => i.tanh(),
                        Func::Exp => i.exp(),
                        Func::Sqrt => i.sqrt(),
                    })
                }
            }
        }
    };
    match v {
        R(i) if i.is_nan() => Err("the value is undefined (no enclosure)".into()),
        v => Ok(v),
    }
}

/// Values of the variables of one evaluation (missing ones are undefined).
pub struct Env<'a> {
    /// Parameter enclosures.
    pub params: &'a [Iv],
    /// States.
    pub state: &'a [Ad],
    /// Primary inputs.
    pub input: &'a [Ad],
    /// Secondary inputs.
    pub secondary: &'a [Ad],
    /// Coupling-term arguments.
    pub arg: &'a [Ad],
}

/// The natural interval extension of `e` with forward-mode derivatives.
pub fn eval_ad(e: &Expr, env: &Env) -> Ad {
    let get = |s: &[Ad], j: usize| s.get(j).cloned().unwrap_or_else(|| Ad::cst(Iv::NAN));
    match e {
        Expr::Num(b) => Ad::cst(b.1),
        Expr::Pi => Ad::cst(consts().pi),
        Expr::Param(k) => Ad::cst(env.params.get(*k).copied().unwrap_or(Iv::NAN)),
        Expr::Var(Var::State(j)) => get(env.state, *j),
        Expr::Var(Var::Input(j)) => get(env.input, *j),
        Expr::Var(Var::Secondary(j)) => get(env.secondary, *j),
        Expr::Var(Var::Arg(j)) => get(env.arg, *j),
        Expr::Neg(a) => eval_ad(a, env).neg(),
        Expr::Add(a, b) => eval_ad(a, env).add(&eval_ad(b, env)),
        Expr::Sub(a, b) => eval_ad(a, env).sub(&eval_ad(b, env)),
        Expr::Mul(a, b) => eval_ad(a, env).mul(&eval_ad(b, env)),
        Expr::Div(a, b) => eval_ad(a, env).div(&eval_ad(b, env)),
        Expr::Pow(a, n) => eval_ad(a, env).powi(*n),
        Expr::Func(f, a) => {
            let x = eval_ad(a, env);
            match f {
                Func::Sin => x.sin(),
                Func::Cos => x.cos(),
                Func::Tanh => x.tanh(),
                Func::Exp => x.exp(),
                Func::Sqrt => x.sqrt(),
            }
        }
    }
}

/// Does `e` mention a primary input?
pub fn has_input(e: &Expr) -> bool {
    match e {
        Expr::Var(Var::Input(_)) => true,
        Expr::Num(_) | Expr::Pi | Expr::Param(_) | Expr::Var(_) => false,
        Expr::Neg(a) | Expr::Pow(a, _) | Expr::Func(_, a) => has_input(a),
        Expr::Add(a, b) | Expr::Sub(a, b) | Expr::Mul(a, b) | Expr::Div(a, b) => has_input(a) || has_input(b),
    }
}

/// The syntactic affinity rule of certificates/README.md: no input inside a function, a
/// denominator, a power other than 1, or a product of two input-dependent factors. By
/// induction every accepted expression is α(x, v) + Σ_j β_j(x, v)·c_j.
pub fn affine_in_inputs(e: &Expr) -> bool {
    match e {
        Expr::Num(_) | Expr::Pi | Expr::Param(_) | Expr::Var(_) => true,
        Expr::Neg(a) => affine_in_inputs(a),
        Expr::Add(a, b) | Expr::Sub(a, b) => affine_in_inputs(a) && affine_in_inputs(b),
        Expr::Mul(a, b) => affine_in_inputs(a) && affine_in_inputs(b) && !(has_input(a) && has_input(b)),
        Expr::Div(a, b) => affine_in_inputs(a) && !has_input(b),
        Expr::Pow(a, n) => !has_input(a) || (*n == 1 && affine_in_inputs(a)),
        Expr::Func(_, a) => !has_input(a),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn res(n: &str) -> Option<Sym> {
        match n {
            "x" => Some(Sym::Var(Var::State(0))),
            "u" => Some(Sym::Var(Var::Input(0))),
            "k" => Some(Sym::Param(0)),
            _ => None,
        }
    }

    #[test]
    fn parse_errors_have_positions() {
        let cases = [("x +", 3), ("x + y", 4), ("2^x", 2), ("x^2^2", 3), ("sin x", 4), ("(x", 2), ("1.e3", 0), ("x $", 2), ("x^1001", 2)];
        for (s, pos) in cases {
            let e = parse(s, &res).unwrap_err();
            assert_eq!(e.pos, pos, "{s}: {}", e.msg);
        }
        assert!(parse(&"(".repeat(300), &res).is_err());
        assert!(parse(&"-".repeat(300), &res).is_err());
        let long = vec!["x"; 1000].join("+");
        assert!(parse(&long, &res).unwrap_err().msg.contains("deeper"));
    }

    #[test]
    fn precedence_and_exact() {
        let p = [XVal::Q(Q::new(1.into(), 2.into()))];
        let w = Work::new(1 << 20);
        let ev = |s: &str, x: i64| eval_exact(&parse(s, &res).unwrap(), &p, &|_| XVal::Q(Q::from_integer(x.into())), &w).unwrap();
        let q = |v: XVal| match v {
            XVal::Q(q) => q,
            XVal::R(_) => panic!("not exact"),
        };
        assert_eq!(q(ev("-x^2", 3)), Q::from_integer((-9).into()));
        assert_eq!(q(ev("2^-1 + x^(-2)*4 - 1e1/k", 2)), Q::new((-37).into(), 2.into()));
        assert_eq!(q(ev("sin(x) + cos(x) + sqrt(9/4) * tanh(0) + exp(x*0)", 0)), Q::from_integer(2.into()));
        assert_eq!(q(ev("x * sin(pi/7)", 0)), Q::zero());
        assert!(matches!(ev("sqrt(2)", 0), XVal::R(_)));
        assert!(eval_exact(&parse("1/(x - x)", &res).unwrap(), &p, &|_| XVal::Q(Q::zero()), &w).is_err());
        assert!(eval_exact(&parse("0/(pi - pi)", &res).unwrap(), &p, &|_| XVal::Q(Q::zero()), &w).is_err());
    }

    #[test]
    fn affinity() {
        for (s, ok) in [
            ("x*u + k*u - sin(x)", true),
            ("u*u", false),
            ("x/u", false),
            ("u^2", false),
            ("u^1*x", true),
            ("sin(u)", false),
            ("(u+x)*(x+1)", true),
            ("(u+x)*(u+1)", false),
        ] {
            assert_eq!(affine_in_inputs(&parse(s, &res).unwrap()), ok, "{s}");
        }
    }
}
