//! Evaluation of the expressions the exporter must know at export time:
//! array sizes, `for` ranges and the values of array modifiers
//! (`C = {2.0 + 0.1 * (i - 1) for i in 1:n}`). They may use literals,
//! structural parameters (`n`), `for` and comprehension indices, arithmetic,
//! relations, `and`/`or`/`not`, `if` expressions and the functions below,
//! with Modelica's typing: `+ - *` of Integers stay Integer (overflow is an
//! error), `/` and `^` give Real, `div`, `mod`, `rem`, `integer`, `min`,
//! `max`, `abs` of Integers give Integer, `floor`, `ceil` and the elementary
//! functions give Real. Real arithmetic is IEEE double, operation by
//! operation as written, so a rule evaluated here gives the same bits as the
//! same rule written in Rust (the native model relies on this).

use rumoca::ir::ast::{Expression, OpBinary, OpUnary, TerminalType};

/// A constant value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Value {
    Int(i64),
    Real(f64),
    Bool(bool),
}

impl Value {
    fn type_name(self) -> &'static str {
        match self {
            Value::Int(_) => "Integer",
            Value::Real(_) => "Real",
            Value::Bool(_) => "Boolean",
        }
    }

    fn real(self, what: &str) -> Result<f64, String> {
        match self {
            Value::Int(i) => Ok(i as f64),
            Value::Real(x) => Ok(x),
            Value::Bool(_) => Err(format!("{what} needs a number, got a Boolean")),
        }
    }

    fn boolean(self, what: &str) -> Result<bool, String> {
        match self {
            Value::Bool(b) => Ok(b),
            other => Err(format!("{what} needs a Boolean, got {}", other.type_name())),
        }
    }

    /// The value as an Integer (array sizes, indices, ranges).
    pub fn integer(self, what: &str) -> Result<i64, String> {
        match self {
            Value::Int(i) => Ok(i),
            other => Err(format!(
                "{what} must be an Integer, got the {} {}",
                other.type_name(),
                other.text()
            )),
        }
    }

    /// Modelica source text that reads back as this value.
    pub fn text(self) -> String {
        match self {
            Value::Int(i) => i.to_string(),
            Value::Real(x) => format!("{x:?}"),
            Value::Bool(b) => b.to_string(),
        }
    }
}

/// Names with known values: structural parameters, then the indices of the
/// enclosing `for` loops and comprehensions (the innermost last).
#[derive(Debug, Default, Clone)]
pub(crate) struct Env {
    vars: Vec<(String, Value)>,
}

impl Env {
    pub fn push(&mut self, name: &str, value: Value) {
        self.vars.push((name.to_string(), value));
    }

    pub fn pop(&mut self) {
        self.vars.pop();
    }

    pub fn get(&self, name: &str) -> Option<Value> {
        self.vars
            .iter()
            .rev()
            .find(|(n, _)| n == name)
            .map(|(_, v)| *v)
    }

    /// The names, for messages.
    pub fn names(&self) -> Vec<&str> {
        let mut names: Vec<&str> = self.vars.iter().map(|(n, _)| n.as_str()).collect();
        names.dedup();
        names
    }
}

fn checked(r: Option<i64>, what: &str) -> Result<Value, String> {
    r.map(Value::Int)
        .ok_or_else(|| format!("Integer overflow in {what}"))
}

/// Evaluates `e`; the error says what is not constant or not allowed.
pub(crate) fn eval(e: &Expression, env: &Env) -> Result<Value, String> {
    match e {
        Expression::Terminal {
            terminal_type,
            token,
        } => match terminal_type {
            TerminalType::UnsignedInteger => token
                .text
                .parse()
                .map(Value::Int)
                .map_err(|_| format!("the Integer `{}` is out of range", token.text)),
            TerminalType::UnsignedReal => token
                .text
                .parse()
                .map(Value::Real)
                .map_err(|_| format!("malformed number `{}`", token.text)),
            TerminalType::Bool => Ok(Value::Bool(token.text == "true")),
            _ => Err(format!("`{}` is not a constant number", token.text)),
        },
        Expression::ComponentReference(cref) => {
            let name = cref.to_string();
            if cref.parts.len() == 1 && cref.parts[0].subs.is_none() {
                if let Some(v) = env.get(&name) {
                    return Ok(v);
                }
            }
            let known = env.names();
            Err(format!(
                "`{name}` is not known at export time (only literals, {} can be used here)",
                if known.is_empty() {
                    "structural parameters and for-indices".to_string()
                } else {
                    format!("`{}`", known.join("`, `"))
                }
            ))
        }
        Expression::Parenthesized { inner } => eval(inner, env),
        Expression::Unary { op, rhs } => {
            let x = eval(rhs, env)?;
            match (op, x) {
                (OpUnary::Minus(_), Value::Int(i)) => checked(i.checked_neg(), "a negation"),
                (OpUnary::Minus(_), v) => Ok(Value::Real(-v.real("unary minus")?)),
                (OpUnary::Plus(_), v) => {
                    v.real("unary plus")?;
                    Ok(v)
                }
                (OpUnary::Not(_), v) => Ok(Value::Bool(!v.boolean("`not`")?)),
                (other, _) => Err(format!("the operator `{other}` is not supported here")),
            }
        }
        Expression::Binary { op, lhs, rhs } => binary(op, lhs, rhs, env),
        Expression::If {
            branches,
            else_branch,
        } => {
            for (cond, value) in branches {
                if eval(cond, env)?.boolean("an `if` condition")? {
                    return eval(value, env);
                }
            }
            eval(else_branch, env)
        }
        Expression::FunctionCall { comp, args } => call(&comp.to_string(), args, env),
        other => Err(format!("`{other}` is not a constant scalar expression")),
    }
}

fn binary(op: &OpBinary, lhs: &Expression, rhs: &Expression, env: &Env) -> Result<Value, String> {
    use Value::{Bool, Int, Real};
    // `and` / `or` evaluate their right side only when needed
    match op {
        OpBinary::And(_) => {
            return Ok(Bool(
                eval(lhs, env)?.boolean("`and`")? && eval(rhs, env)?.boolean("`and`")?,
            ))
        }
        OpBinary::Or(_) => {
            return Ok(Bool(
                eval(lhs, env)?.boolean("`or`")? || eval(rhs, env)?.boolean("`or`")?,
            ))
        }
        _ => {}
    }
    let (a, b) = (eval(lhs, env)?, eval(rhs, env)?);
    let what = format!("`{op}`");
    Ok(match op {
        OpBinary::Add(_) | OpBinary::Sub(_) | OpBinary::Mul(_) => match (a, b) {
            (Int(x), Int(y)) => {
                let r = match op {
                    OpBinary::Add(_) => x.checked_add(y),
                    OpBinary::Sub(_) => x.checked_sub(y),
                    _ => x.checked_mul(y),
                };
                return checked(r, &what);
            }
            _ => {
                let (x, y) = (a.real(&what)?, b.real(&what)?);
                Real(match op {
                    OpBinary::Add(_) => x + y,
                    OpBinary::Sub(_) => x - y,
                    _ => x * y,
                })
            }
        },
        OpBinary::Div(_) => Real(a.real(&what)? / b.real(&what)?),
        OpBinary::Exp(_) => Real(a.real(&what)?.powf(b.real(&what)?)),
        OpBinary::Lt(_) | OpBinary::Le(_) | OpBinary::Gt(_) | OpBinary::Ge(_) => {
            let (x, y) = (a.real(&what)?, b.real(&what)?);
            Bool(match op {
                OpBinary::Lt(_) => x < y,
                OpBinary::Le(_) => x <= y,
                OpBinary::Gt(_) => x > y,
                _ => x >= y,
            })
        }
        OpBinary::Eq(_) | OpBinary::Neq(_) => {
            let equal = match (a, b) {
                (Bool(x), Bool(y)) => x == y,
                (Bool(_), _) | (_, Bool(_)) => {
                    return Err(format!("{what} compares a Boolean with a number"))
                }
                _ => a.real(&what)? == b.real(&what)?,
            };
            Bool(equal == matches!(op, OpBinary::Eq(_)))
        }
        other => return Err(format!("the operator `{other}` is not supported here")),
    })
}

fn call(name: &str, args: &[Expression], env: &Env) -> Result<Value, String> {
    use Value::{Int, Real};
    let arity = match name {
        "div" | "mod" | "rem" | "min" | "max" => 2,
        "floor" | "ceil" | "integer" | "abs" | "sqrt" | "exp" | "log" | "sin" | "cos" => 1,
        _ => {
            return Err(format!(
                "the function `{name}` cannot be evaluated at export time (supported: div, mod, \
                 rem, min, max, floor, ceil, integer, abs, sqrt, exp, log, sin, cos)"
            ))
        }
    };
    if args.len() != arity {
        return Err(format!(
            "`{name}` takes {arity} argument(s), got {}",
            args.len()
        ));
    }
    let v: Vec<Value> = args
        .iter()
        .map(|a| eval(a, env))
        .collect::<Result<_, _>>()?;
    let what = format!("`{name}`");
    let x = v[0].real(&what)?;
    Ok(match (name, v.as_slice()) {
        ("div", [Int(a), Int(b)]) => {
            if *b == 0 {
                return Err("`div` by zero".to_string());
            }
            return checked(a.checked_div(*b), &what);
        }
        ("mod", [Int(a), Int(b)]) => {
            if *b == 0 {
                return Err("`mod` by zero".to_string());
            }
            return checked(
                a.checked_rem_euclid(*b)
                    .map(|r| if *b < 0 && r != 0 { r + b } else { r }),
                &what,
            );
        }
        ("rem", [Int(a), Int(b)]) => {
            if *b == 0 {
                return Err("`rem` by zero".to_string());
            }
            return checked(a.checked_rem(*b), &what);
        }
        ("min", [Int(a), Int(b)]) => Int(*a.min(b)),
        ("max", [Int(a), Int(b)]) => Int(*a.max(b)),
        ("abs", [Int(a)]) => return checked(a.checked_abs(), &what),
        ("integer", [_]) => {
            let f = x.floor();
            if !(f.is_finite() && f.abs() < 9.0e15) {
                return Err(format!("`integer({x})` is out of range"));
            }
            Int(f as i64)
        }
        _ => {
            let y = v.get(1).map(|b| b.real(&what)).transpose()?.unwrap_or(0.0);
            Real(match name {
                "div" => (x / y).trunc(),
                "mod" => x - (x / y).floor() * y,
                "rem" => x - (x / y).trunc() * y,
                "min" => x.min(y),
                "max" => x.max(y),
                "floor" => x.floor(),
                "ceil" => x.ceil(),
                "abs" => x.abs(),
                "sqrt" => x.sqrt(),
                "exp" => x.exp(),
                "log" => x.ln(),
                "sin" => x.sin(),
                _ => x.cos(),
            })
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Evaluates the binding of `p` in a one-parameter model, with `n = 20`.
    fn value(expr: &str) -> Result<Value, String> {
        let src = format!("model A\n  parameter Real p = {expr};\nend A;\n");
        let def = rumoca::parse_source(&src, "t.mo").unwrap();
        let mut env = Env::default();
        env.push("n", Value::Int(20));
        eval(&def.class_list["A"].components["p"].start, &env)
    }

    #[test]
    fn integer_arithmetic_stays_integer_and_division_is_real() {
        assert_eq!(value("n - 1").unwrap(), Value::Int(19));
        assert_eq!(value("div(n + 1, 2)").unwrap(), Value::Int(10));
        assert_eq!(value("div(-7, 2)").unwrap(), Value::Int(-3));
        assert_eq!(value("mod(-7, 2)").unwrap(), Value::Int(1));
        assert_eq!(value("rem(-7, 2)").unwrap(), Value::Int(-1));
        assert_eq!(value("n / 8").unwrap(), Value::Real(2.5));
        assert_eq!(value("max(n - 1, 1)").unwrap(), Value::Int(19));
        assert_eq!(value("integer(2.7)").unwrap(), Value::Int(2));
        assert_eq!(value("floor(2.7)").unwrap(), Value::Real(2.0));
    }

    #[test]
    fn real_arithmetic_is_ieee_in_the_written_order() {
        assert_eq!(value("0.06 * n").unwrap(), Value::Real(0.06 * 20.0));
        let c = value("floor(1e4 * (2.0 + 1.6 / 7 * 19 * (3 - 1) / max(n - 1, 1)) + 0.5) / 1e4");
        assert_eq!(c.unwrap(), Value::Real(2.4571));
        assert_eq!(
            value("if n > 10 then 1.5 else 1 / 0").unwrap(),
            Value::Real(1.5)
        );
        assert_eq!(value("n <= 20 and not false").unwrap(), Value::Bool(true));
    }

    #[test]
    fn non_constants_and_overflow_are_errors() {
        let e = value("k + 1").unwrap_err();
        assert!(
            e.contains("`k` is not known at export time") && e.contains("`n`"),
            "{e}"
        );
        assert!(value("9223372036854775807 + n")
            .unwrap_err()
            .contains("overflow"));
        assert!(value("tan(1)").unwrap_err().contains("`tan`"));
        assert!(value("div(n, 0)").unwrap_err().contains("by zero"));
        assert!(value("true + 1").unwrap_err().contains("needs a number"));
        assert!(value("\"s\"").is_err());
    }
}
