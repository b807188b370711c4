//! Type checking of expressions and equations against the model's variables.

use std::collections::BTreeSet;

use crate::ir::{BinaryOp, CompareOp, Expr, Function, Model, ScalarType, VarId, VarKind, Variable};
use crate::CodegenError;

use super::{collect_vars, invalid};

/// Static type of an expression in the generated C code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Ty {
    Real,
    Boolean,
    Integer,
}

impl From<ScalarType> for Ty {
    fn from(t: ScalarType) -> Ty {
        match t {
            ScalarType::Real => Ty::Real,
            ScalarType::Boolean => Ty::Boolean,
            ScalarType::Integer => Ty::Integer,
        }
    }
}

/// Arity of each built-in function.
pub(crate) fn arity(f: Function) -> usize {
    match f {
        Function::Min | Function::Max => 2,
        _ => 1,
    }
}

/// Type checking against the model's variables.
pub(crate) struct Checker<'a> {
    pub model: &'a Model,
}

impl Checker<'_> {
    pub fn var(&self, id: VarId, ctx: &str) -> Result<&Variable, CodegenError> {
        self.model.variables.get(id.0).ok_or_else(|| {
            invalid(format!(
                "{ctx} refers to variable #{} but the model has only {} variables",
                id.0,
                self.model.variables.len()
            ))
        })
    }

    /// Static type of `e`.
    pub fn infer(&self, e: &Expr, ctx: &str) -> Result<Ty, CodegenError> {
        let numeric = |t: Ty, what: &str| -> Result<(), CodegenError> {
            if t == Ty::Boolean {
                Err(invalid(format!(
                    "in {ctx}: {what} needs a number, got a Boolean"
                )))
            } else {
                Ok(())
            }
        };
        Ok(match e {
            Expr::Real(_) | Expr::Time => Ty::Real,
            Expr::Boolean(_) => Ty::Boolean,
            Expr::Var(v) | Expr::Pre(v) => self.var(*v, ctx)?.ty.into(),
            Expr::Neg(a) => {
                let t = self.infer(a, ctx)?;
                numeric(t, "unary minus")?;
                t
            }
            Expr::Not(a) => {
                self.expect(a, Ty::Boolean, ctx)?;
                Ty::Boolean
            }
            Expr::Binary(op, a, b) => match op {
                BinaryOp::And | BinaryOp::Or => {
                    self.expect(a, Ty::Boolean, ctx)?;
                    self.expect(b, Ty::Boolean, ctx)?;
                    Ty::Boolean
                }
                _ => {
                    numeric(self.infer(a, ctx)?, "arithmetic")?;
                    numeric(self.infer(b, ctx)?, "arithmetic")?;
                    Ty::Real
                }
            },
            Expr::Compare(op, a, b) => {
                let (ta, tb) = (self.infer(a, ctx)?, self.infer(b, ctx)?);
                let both_bool = ta == Ty::Boolean && tb == Ty::Boolean;
                let both_num = ta != Ty::Boolean && tb != Ty::Boolean;
                if !(both_num || both_bool && matches!(op, CompareOp::Eq | CompareOp::Ne)) {
                    return Err(invalid(format!(
                        "in {ctx}: cannot compare {ta:?} with {tb:?} using {op:?}"
                    )));
                }
                Ty::Boolean
            }
            Expr::Call(f, args) => {
                if args.len() != arity(*f) {
                    return Err(invalid(format!(
                        "in {ctx}: {f:?} takes {} argument(s), got {}",
                        arity(*f),
                        args.len()
                    )));
                }
                for a in args {
                    numeric(self.infer(a, ctx)?, "a function argument")?;
                }
                Ty::Real
            }
            Expr::Sum(args) => {
                if args.is_empty() {
                    return Err(invalid(format!("in {ctx}: a sum without terms")));
                }
                for a in args {
                    numeric(self.infer(a, ctx)?, "a sum")?;
                }
                Ty::Real
            }
            Expr::If(c, a, b) => {
                self.expect(c, Ty::Boolean, ctx)?;
                let (ta, tb) = (self.infer(a, ctx)?, self.infer(b, ctx)?);
                match (ta == Ty::Boolean, tb == Ty::Boolean) {
                    (true, true) => Ty::Boolean,
                    (false, false) if ta == Ty::Integer && tb == Ty::Integer => Ty::Integer,
                    (false, false) => Ty::Real,
                    _ => {
                        return Err(invalid(format!(
                            "in {ctx}: if-expression branches have types {ta:?} and {tb:?}"
                        )))
                    }
                }
            }
        })
    }

    pub fn expect(&self, e: &Expr, want: Ty, ctx: &str) -> Result<(), CodegenError> {
        let got = self.infer(e, ctx)?;
        let ok = match want {
            Ty::Boolean => got == Ty::Boolean,
            _ => got != Ty::Boolean,
        };
        if ok {
            Ok(())
        } else {
            Err(invalid(format!("{ctx} must be {want:?}, got {got:?}")))
        }
    }

    pub(super) fn expect_numeric(&self, e: &Expr, ctx: &str) -> Result<(), CodegenError> {
        self.expect(e, Ty::Real, ctx)
    }

    pub(super) fn expect_assignable(
        &self,
        target: &Variable,
        e: &Expr,
        ctx: &str,
    ) -> Result<(), CodegenError> {
        self.expect(e, target.ty.into(), ctx)
    }

    pub(super) fn only_parameters(&self, e: &Expr, ctx: &str) -> Result<(), CodegenError> {
        if contains_time_or_pre(e) {
            return Err(invalid(format!("{ctx} may not use time or pre()")));
        }
        let mut read = BTreeSet::new();
        collect_vars(e, &mut read);
        for r in read {
            let v = self.var(r, ctx)?;
            if v.kind != VarKind::Parameter {
                return Err(invalid(format!(
                    "{ctx} reads {}, which is not a parameter",
                    v.name
                )));
            }
        }
        Ok(())
    }
}

fn contains_time_or_pre(e: &Expr) -> bool {
    match e {
        Expr::Time | Expr::Pre(_) => true,
        Expr::Real(_) | Expr::Boolean(_) | Expr::Var(_) => false,
        Expr::Neg(a) | Expr::Not(a) => contains_time_or_pre(a),
        Expr::Binary(_, a, b) | Expr::Compare(_, a, b) => {
            contains_time_or_pre(a) || contains_time_or_pre(b)
        }
        Expr::Call(_, args) | Expr::Sum(args) => args.iter().any(contains_time_or_pre),
        Expr::If(c, a, b) => {
            contains_time_or_pre(c) || contains_time_or_pre(a) || contains_time_or_pre(b)
        }
    }
}
