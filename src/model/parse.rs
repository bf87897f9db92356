//! The expression language of problem files (docs/problem-format.md, "Expressions"):
//! a recursive-descent parser producing a small AST with byte offsets, so that errors can
//! name the offending character.

use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::Zero;

/// Maximum nesting depth of an expression (guards the recursion).
pub const MAX_DEPTH: usize = 200;

/// The longest number literal (docs/problem-format.md, "Limits").
pub const MAX_NUMBER_LEN: usize = 2000;

/// A function of the expression language.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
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

impl Func {
    fn from_name(s: &str) -> Option<Func> {
        Some(match s {
            "sin" => Func::Sin,
            "cos" => Func::Cos,
            "tanh" => Func::Tanh,
            "exp" => Func::Exp,
            "sqrt" => Func::Sqrt,
            _ => return None,
        })
    }
}

/// Names that may not be used as parameters or variables.
pub const RESERVED: [&str; 6] = ["pi", "sin", "cos", "tanh", "exp", "sqrt"];

/// Binary operators.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinOp {
    /// +
    Add,
    /// −
    Sub,
    /// ×
    Mul,
    /// ÷
    Div,
}

/// An expression syntax tree; `usize` fields are byte offsets into the source string.
#[derive(Clone, Debug, PartialEq)]
pub enum Ast {
    /// An exact decimal number.
    Num(BigRational),
    /// π.
    Pi,
    /// A name (parameter or variable), with its offset.
    Name(String, usize),
    /// Unary minus.
    Neg(Box<Ast>),
    /// A binary operation.
    Bin(BinOp, Box<Ast>, Box<Ast>),
    /// An integer power.
    Pow(Box<Ast>, i32),
    /// A function call.
    Call(Func, Box<Ast>),
}

impl Ast {
    /// Every name in the expression with its offset, in order of appearance.
    pub fn names(&self) -> Vec<(&str, usize)> {
        let mut out = Vec::new();
        self.collect_names(&mut out);
        out
    }

    fn collect_names<'a>(&'a self, out: &mut Vec<(&'a str, usize)>) {
        match self {
            Ast::Num(_) | Ast::Pi => {}
            Ast::Name(n, o) => out.push((n, *o)),
            Ast::Neg(a) | Ast::Pow(a, _) | Ast::Call(_, a) => a.collect_names(out),
            Ast::Bin(_, a, b) => {
                a.collect_names(out);
                b.collect_names(out);
            }
        }
    }
}

/// A syntax error at a byte offset of the expression string.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SyntaxError {
    /// Byte offset of the offending character.
    pub offset: usize,
    /// What was expected or found.
    pub message: String,
}

struct Parser<'a> {
    s: &'a [u8],
    pos: usize,
    depth: usize,
}

/// Parse an expression string.
pub fn parse_expr(src: &str) -> Result<Ast, SyntaxError> {
    let mut p = Parser {
        s: src.as_bytes(),
        pos: 0,
        depth: 0,
    };
    p.skip_ws();
    if p.pos >= p.s.len() {
        return Err(p.err("expected an expression, found the end of the string"));
    }
    let e = p.expr()?;
    p.skip_ws();
    if p.pos < p.s.len() {
        return Err(p.err(&format!(
            "expected an operator or the end of the expression, found `{}`",
            p.s[p.pos] as char
        )));
    }
    Ok(e)
}

impl Parser<'_> {
    fn err(&self, m: &str) -> SyntaxError {
        SyntaxError {
            offset: self.pos,
            message: m.to_string(),
        }
    }

    fn skip_ws(&mut self) {
        while self.pos < self.s.len() && (self.s[self.pos] as char).is_ascii_whitespace() {
            self.pos += 1;
        }
    }

    fn peek(&mut self) -> Option<u8> {
        self.skip_ws();
        self.s.get(self.pos).copied()
    }

    fn enter(&mut self) -> Result<(), SyntaxError> {
        self.depth += 1;
        if self.depth > MAX_DEPTH {
            return Err(self.err("expression nested too deeply"));
        }
        Ok(())
    }

    fn expr(&mut self) -> Result<Ast, SyntaxError> {
        self.enter()?;
        let mut lhs = self.term()?;
        while let Some(c) = self.peek() {
            let op = match c {
                b'+' => BinOp::Add,
                b'-' => BinOp::Sub,
                _ => break,
            };
            self.pos += 1;
            let rhs = self.term()?;
            lhs = Ast::Bin(op, Box::new(lhs), Box::new(rhs));
        }
        self.depth -= 1;
        Ok(lhs)
    }

    fn term(&mut self) -> Result<Ast, SyntaxError> {
        let mut lhs = self.unary()?;
        while let Some(c) = self.peek() {
            let op = match c {
                b'*' => BinOp::Mul,
                b'/' => BinOp::Div,
                _ => break,
            };
            self.pos += 1;
            let rhs = self.unary()?;
            lhs = Ast::Bin(op, Box::new(lhs), Box::new(rhs));
        }
        Ok(lhs)
    }

    fn unary(&mut self) -> Result<Ast, SyntaxError> {
        if self.peek() == Some(b'-') {
            self.pos += 1;
            self.enter()?;
            let a = self.unary()?;
            self.depth -= 1;
            return Ok(Ast::Neg(Box::new(a)));
        }
        self.power()
    }

    fn power(&mut self) -> Result<Ast, SyntaxError> {
        let base = self.atom()?;
        if self.peek() == Some(b'^') {
            self.pos += 1;
            let n = self.exponent()?;
            if self.peek() == Some(b'^') {
                return Err(self.err("chained powers `a^b^c` are not allowed; use parentheses"));
            }
            return Ok(Ast::Pow(Box::new(base), n));
        }
        Ok(base)
    }

    fn exponent(&mut self) -> Result<i32, SyntaxError> {
        let paren = self.peek() == Some(b'(');
        if paren {
            self.pos += 1;
        }
        let neg = self.peek() == Some(b'-');
        if neg {
            self.pos += 1;
        }
        self.skip_ws();
        let start = self.pos;
        while self.pos < self.s.len() && self.s[self.pos].is_ascii_digit() {
            self.pos += 1;
        }
        if start == self.pos {
            self.pos = start;
            return Err(self.err("expected an integer exponent after `^`"));
        }
        let text = std::str::from_utf8(&self.s[start..self.pos]).unwrap_or("");
        let mut n: i32 = match text.parse() {
            Ok(n) if n <= 1000 => n,
            _ => {
                self.pos = start;
                return Err(self.err("exponent too large (at most 1000)"));
            }
        };
        if neg {
            n = -n;
        }
        if paren {
            if self.peek() != Some(b')') {
                return Err(self.err("expected `)` after the exponent"));
            }
            self.pos += 1;
        }
        Ok(n)
    }

    fn atom(&mut self) -> Result<Ast, SyntaxError> {
        match self.peek() {
            None => {
                Err(self.err("expected a number, a name or `(`, found the end of the expression"))
            }
            Some(b'(') => {
                self.pos += 1;
                let e = self.expr()?;
                if self.peek() != Some(b')') {
                    return Err(self.err("expected `)`"));
                }
                self.pos += 1;
                Ok(e)
            }
            Some(c) if c.is_ascii_digit() => self.number(),
            Some(c) if c.is_ascii_alphabetic() || c == b'_' => {
                let start = self.pos;
                while self.pos < self.s.len()
                    && (self.s[self.pos].is_ascii_alphanumeric() || self.s[self.pos] == b'_')
                {
                    self.pos += 1;
                }
                let name = std::str::from_utf8(&self.s[start..self.pos])
                    .unwrap_or("")
                    .to_string();
                if name == "pi" {
                    return Ok(Ast::Pi);
                }
                if let Some(f) = Func::from_name(&name) {
                    if self.peek() != Some(b'(') {
                        return Err(self.err(&format!("expected `(` after the function `{name}`")));
                    }
                    self.pos += 1;
                    let arg = self.expr()?;
                    if self.peek() != Some(b')') {
                        return Err(self.err(&format!("expected `)` closing `{name}(`")));
                    }
                    self.pos += 1;
                    return Ok(Ast::Call(f, Box::new(arg)));
                }
                if self.peek() == Some(b'(') {
                    self.pos = start;
                    return Err(self.err(&format!(
                        "unknown function `{name}` (functions: sin, cos, tanh, exp, sqrt)"
                    )));
                }
                Ok(Ast::Name(name, start))
            }
            Some(b'*') if self.pos > 0 && self.s[self.pos - 1] == b'*' => {
                Err(self
                    .err("`**` is not an operator: write a power as `x^2` (an integer exponent)"))
            }
            Some(c) => Err(self.err(&format!(
                "expected a number, a name or `(`, found `{}`",
                c as char
            ))),
        }
    }

    fn number(&mut self) -> Result<Ast, SyntaxError> {
        let start = self.pos;
        let digits = |p: &mut Self| {
            let s = p.pos;
            while p.pos < p.s.len() && p.s[p.pos].is_ascii_digit() {
                p.pos += 1;
            }
            p.pos - s
        };
        digits(self);
        let int_end = self.pos;
        let mut frac = String::new();
        if self.s.get(self.pos) == Some(&b'.') {
            self.pos += 1;
            let fs = self.pos;
            if digits(self) == 0 {
                return Err(self.err("expected digits after the decimal point"));
            }
            frac = String::from_utf8_lossy(&self.s[fs..self.pos]).into_owned();
        }
        let mut exp: i64 = 0;
        if matches!(self.s.get(self.pos), Some(b'e') | Some(b'E')) {
            self.pos += 1;
            let mut neg = false;
            if matches!(self.s.get(self.pos), Some(b'+') | Some(b'-')) {
                neg = self.s[self.pos] == b'-';
                self.pos += 1;
            }
            let es = self.pos;
            if digits(self) == 0 {
                return Err(self.err("expected digits in the exponent"));
            }
            let t = String::from_utf8_lossy(&self.s[es..self.pos]).into_owned();
            exp = match t.parse::<i64>() {
                Ok(e) if e <= 1000 => e,
                _ => {
                    self.pos = es;
                    return Err(self.err("decimal exponent too large (at most ±1000, the limit)"));
                }
            };
            if neg {
                exp = -exp;
            }
        }
        if self.pos - start > MAX_NUMBER_LEN {
            self.pos = start;
            return Err(self.err(&format!(
                "number longer than {MAX_NUMBER_LEN} characters (the limit)"
            )));
        }
        let int_part = String::from_utf8_lossy(&self.s[start..int_end]).into_owned();
        let mantissa: BigInt = format!("{int_part}{frac}")
            .parse()
            .unwrap_or_else(|_| BigInt::zero());
        let scale = exp - frac.len() as i64;
        let ten = BigInt::from(10);
        let p = num_traits::pow(ten, scale.unsigned_abs() as usize);
        let q = if scale >= 0 {
            BigRational::from_integer(mantissa * p)
        } else {
            BigRational::new(mantissa, p)
        };
        if self.pos < self.s.len()
            && (self.s[self.pos].is_ascii_alphabetic() || self.s[self.pos] == b'_')
        {
            return Err(self.err("expected an operator after the number"));
        }
        Ok(Ast::Num(q))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn q(n: i64, d: i64) -> BigRational {
        BigRational::new(n.into(), d.into())
    }

    #[test]
    fn numbers_are_exact_decimals() {
        assert_eq!(parse_expr("0.4528").unwrap(), Ast::Num(q(4528, 10000)));
        assert_eq!(parse_expr("1.5e-3").unwrap(), Ast::Num(q(15, 10000)));
        assert_eq!(parse_expr("12E2").unwrap(), Ast::Num(q(1200, 1)));
    }

    #[test]
    fn precedence() {
        // -a^2 = -(a^2); a - b - c = (a - b) - c
        let e = parse_expr("-a^2").unwrap();
        assert!(matches!(e, Ast::Neg(ref b) if matches!(**b, Ast::Pow(_, 2))));
        let e = parse_expr("a - b - c").unwrap();
        match e {
            Ast::Bin(BinOp::Sub, l, r) => {
                assert!(matches!(*l, Ast::Bin(BinOp::Sub, _, _)));
                assert!(matches!(*r, Ast::Name(ref n, 8) if n == "c"));
            }
            _ => panic!("wrong tree {e:?}"),
        }
        assert!(matches!(parse_expr("x^(-2)").unwrap(), Ast::Pow(_, -2)));
    }

    #[test]
    fn errors_name_the_offset() {
        let cases = [
            ("", 0, "expected an expression"),
            ("1 +", 3, "expected a number"),
            ("(a + b", 6, "expected `)`"),
            ("a ^ b", 4, "integer exponent"),
            ("sin x", 4, "expected `(`"),
            ("foo(x)", 0, "unknown function"),
            ("a b", 2, "expected an operator"),
            ("1.", 2, "digits after the decimal point"),
            ("2x", 1, "operator after the number"),
            ("a^2^3", 3, "chained powers"),
            ("a $ b", 2, "expected an operator"),
        ];
        for (src, off, msg) in cases {
            let e = parse_expr(src).unwrap_err();
            assert_eq!(e.offset, off, "{src}: {e:?}");
            assert!(e.message.contains(msg), "{src}: {e:?}");
        }
    }

    #[test]
    fn deep_nesting_is_an_error_not_a_crash() {
        let src = "(".repeat(10_000) + "1" + &")".repeat(10_000);
        assert!(parse_expr(&src)
            .unwrap_err()
            .message
            .contains("nested too deeply"));
        let src = "-".repeat(10_000) + "1";
        assert!(parse_expr(&src).is_err());
    }
}
