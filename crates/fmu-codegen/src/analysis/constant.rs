//! Constant folding: the value of an expression without variables.

use crate::ir::{BinaryOp, CompareOp, Expr, Function};

/// Scalar value of a constant expression.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Value {
    Real(f64),
    Boolean(bool),
}

impl Value {
    fn as_f64(self) -> f64 {
        match self {
            Value::Real(x) => x,
            Value::Boolean(b) => f64::from(u8::from(b)),
        }
    }
}

/// Value of an expression without variables, if it is one.
pub(crate) fn const_value(e: &Expr) -> Option<Value> {
    use Value::{Boolean as B, Real as R};
    Some(match e {
        Expr::Real(x) => R(*x),
        Expr::Boolean(b) => B(*b),
        Expr::Var(_) | Expr::Pre(_) | Expr::Time => return None,
        Expr::Neg(a) => R(-const_value(a)?.as_f64()),
        Expr::Not(a) => match const_value(a)? {
            B(b) => B(!b),
            R(_) => return None,
        },
        Expr::Binary(op, a, b) => {
            let (x, y) = (const_value(a)?, const_value(b)?);
            match op {
                BinaryOp::And => B(matches!((x, y), (B(true), B(true)))),
                BinaryOp::Or => B(matches!(x, B(true)) || matches!(y, B(true))),
                _ => {
                    let (x, y) = (x.as_f64(), y.as_f64());
                    R(match op {
                        BinaryOp::Add => x + y,
                        BinaryOp::Sub => x - y,
                        BinaryOp::Mul => x * y,
                        BinaryOp::Div => x / y,
                        BinaryOp::Pow => x.powf(y),
                        BinaryOp::And | BinaryOp::Or => unreachable!("handled above"),
                    })
                }
            }
        }
        Expr::Compare(op, a, b) => {
            let (x, y) = (const_value(a)?.as_f64(), const_value(b)?.as_f64());
            B(match op {
                CompareOp::Lt => x < y,
                CompareOp::Le => x <= y,
                CompareOp::Gt => x > y,
                CompareOp::Ge => x >= y,
                CompareOp::Eq => x == y,
                CompareOp::Ne => x != y,
            })
        }
        Expr::Call(f, args) => {
            let xs: Option<Vec<f64>> = args
                .iter()
                .map(|a| const_value(a).map(Value::as_f64))
                .collect();
            let xs = xs?;
            let arg = |k: usize| xs.get(k).copied();
            R(match f {
                Function::Min => arg(0)?.min(arg(1)?),
                Function::Max => arg(0)?.max(arg(1)?),
                Function::Abs => arg(0)?.abs(),
                Function::Sqrt => arg(0)?.sqrt(),
                Function::Exp => arg(0)?.exp(),
                Function::Log => arg(0)?.ln(),
                Function::Sin => arg(0)?.sin(),
                Function::Cos => arg(0)?.cos(),
            })
        }
        Expr::Sum(args) => {
            let mut terms = args.iter();
            let mut acc = const_value(terms.next()?)?.as_f64();
            for t in terms {
                acc += const_value(t)?.as_f64();
            }
            R(acc)
        }
        Expr::If(c, a, b) => match const_value(c)? {
            B(true) => const_value(a)?,
            B(false) => const_value(b)?,
            R(_) => return None,
        },
    })
}
