//! Reward, termination and metric expressions over variable names, parsed
//! once by exmex (MIT/Apache) with our own operator table and evaluated
//! from a value buffer whose slots were resolved once.
//!
//! Operators, tightest first: unary `-`, `+`, `!` and the functions (`abs`,
//! `sqrt`, `exp`, `log`, `sin`, `cos`, `tan`, `asin`, `acos`, `atan`,
//! `sinh`, `cosh`, `tanh`, `floor`, `ceil`, `round`, `signum`; exmex gives
//! every unary operator priority over binary ones, so `-x^2` is `(-x)^2`:
//! write `-(x^2)`); `^`; `*` `/`; `+` `-`; `<` `<=` `>` `>=` `==` `!=`
//! (1 or 0); `&&`; `||`. `min(a, b)`, `max(a, b)`, `atan2(y, x)` take two
//! arguments; `pi` is a constant. Operators of equal priority apply left to
//! right, so `-c * e * e` is `((-c) * e) * e`, as in Rust.
//!
//! `^` with a whole-number exponent is [`f64::powi`] (exact and
//! deterministic: `x^2` is `x * x`), otherwise [`f64::powf`].
//!
//! Names: plain identifiers (`P_total`, `x_dot`) directly; dotted or indexed
//! names (`tcl7.u`, `controller_New.u2`, `tcl[7].u`) too (they are wrapped
//! in exmex's `{...}` variable syntax before parsing); anything else in
//! braces: `{der(theta)}`.

use std::sync::LazyLock;

use exmex::{BinOp, Express, FlatEx, MakeOperators, Operator};
use regex::Regex;

/// Our operator table (see the module docs).
#[derive(Clone, Debug)]
pub struct Ops;

#[inline]
fn pow(a: f64, b: f64) -> f64 {
    if b == 2.0 {
        // The common case, exactly what powi(2) computes.
        a * a
    } else if b.fract() == 0.0 && b.abs() <= f64::from(i32::MAX) {
        a.powi(b as i32)
    } else {
        a.powf(b)
    }
}

fn truth(x: bool) -> f64 {
    if x {
        1.0
    } else {
        0.0
    }
}

fn bin<'a>(repr: &'a str, prio: i64, apply: fn(f64, f64) -> f64) -> Operator<'a, f64> {
    Operator::make_bin(
        repr,
        BinOp {
            apply,
            prio,
            // Never reordered: equal priorities apply left to right.
            is_commutative: false,
        },
    )
}

impl MakeOperators<f64> for Ops {
    fn make<'a>() -> Vec<Operator<'a, f64>> {
        vec![
            bin("^", 7, pow),
            bin("*", 6, |a, b| a * b),
            bin("/", 6, |a, b| a / b),
            Operator::make_bin_unary(
                "+",
                BinOp {
                    apply: |a, b| a + b,
                    prio: 5,
                    is_commutative: false,
                },
                |a| a,
            ),
            Operator::make_bin_unary(
                "-",
                BinOp {
                    apply: |a, b| a - b,
                    prio: 5,
                    is_commutative: false,
                },
                |a| -a,
            ),
            bin("<", 4, |a, b| truth(a < b)),
            bin("<=", 4, |a, b| truth(a <= b)),
            bin(">", 4, |a, b| truth(a > b)),
            bin(">=", 4, |a, b| truth(a >= b)),
            bin("==", 4, |a, b| truth(a == b)),
            bin("!=", 4, |a, b| truth(a != b)),
            bin("&&", 3, |a, b| truth(a != 0.0 && b != 0.0)),
            bin("||", 2, |a, b| truth(a != 0.0 || b != 0.0)),
            bin("min", 1, f64::min),
            bin("max", 1, f64::max),
            bin("atan2", 1, f64::atan2),
            Operator::make_unary("!", |a| truth(a == 0.0)),
            Operator::make_unary("abs", f64::abs),
            Operator::make_unary("signum", f64::signum),
            Operator::make_unary("sqrt", f64::sqrt),
            Operator::make_unary("exp", f64::exp),
            Operator::make_unary("log", f64::ln),
            Operator::make_unary("sin", f64::sin),
            Operator::make_unary("cos", f64::cos),
            Operator::make_unary("tan", f64::tan),
            Operator::make_unary("asin", f64::asin),
            Operator::make_unary("acos", f64::acos),
            Operator::make_unary("atan", f64::atan),
            Operator::make_unary("sinh", f64::sinh),
            Operator::make_unary("cosh", f64::cosh),
            Operator::make_unary("tanh", f64::tanh),
            Operator::make_unary("floor", f64::floor),
            Operator::make_unary("ceil", f64::ceil),
            Operator::make_unary("round", f64::round),
            Operator::make_constant("pi", std::f64::consts::PI),
        ]
    }
}

type Flat = FlatEx<f64, Ops>;

/// Brace groups are kept; dotted or indexed identifiers get braces.
static NAMES: LazyLock<Regex> = LazyLock::new(|| {
    Regex::new(r"\{[^}]*\}|[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*|\[[0-9, ]*\])+")
        .expect("valid regex")
});

fn braced(source: &str) -> String {
    NAMES
        .replace_all(source, |c: &regex::Captures| {
            let m = &c[0];
            if m.starts_with('{') {
                m.to_string()
            } else {
                format!("{{{m}}}")
            }
        })
        .into_owned()
}

/// Why an expression was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExprError {
    #[error("`{expr}` does not parse: {message}")]
    Parse { expr: String, message: String },
    #[error("`{expr}` names an unknown variable `{name}`{hint}")]
    UnknownName {
        expr: String,
        name: String,
        hint: String,
    },
}

/// A parsed expression, not yet bound to slots.
#[derive(Debug, Clone)]
pub struct Parsed {
    source: String,
    flat: Flat,
}

impl Parsed {
    pub fn parse(source: &str) -> Result<Parsed, ExprError> {
        let flat = Flat::parse(&braced(source)).map_err(|e| ExprError::Parse {
            expr: source.to_string(),
            message: e.to_string(),
        })?;
        Ok(Parsed {
            source: source.to_string(),
            flat,
        })
    }

    /// The names the expression reads (sorted, each once).
    pub fn names(&self) -> Vec<String> {
        self.flat.var_names().to_vec()
    }

    pub fn source(&self) -> &str {
        &self.source
    }

    /// Bind every name to a slot of the value buffer with `slot_of` (which
    /// returns `Err(hint)` for an unknown name).
    pub fn bind(
        self,
        mut slot_of: impl FnMut(&str) -> Result<usize, String>,
    ) -> Result<Expression, ExprError> {
        let mut slots = Vec::new();
        for name in self.flat.var_names() {
            let s = slot_of(name).map_err(|hint| ExprError::UnknownName {
                expr: self.source.clone(),
                name: name.clone(),
                hint,
            })?;
            slots.push(s);
        }
        // An expression of constants only (a reward of "1") is evaluated once.
        let constant = if slots.is_empty() {
            self.flat.eval(&[]).ok()
        } else {
            None
        };
        Ok(Expression {
            scratch: vec![0.0; slots.len()],
            slots,
            constant,
            parsed: self,
        })
    }
}

/// An expression bound to buffer slots: evaluation copies the slots it
/// reads into a scratch array and runs exmex's flat evaluator (no
/// allocation).
#[derive(Debug, Clone)]
pub struct Expression {
    parsed: Parsed,
    slots: Vec<usize>,
    scratch: Vec<f64>,
    constant: Option<f64>,
}

impl Expression {
    /// Value of the expression for the buffer `values` (NaN if exmex fails,
    /// which it only does for a wrong argument count, excluded by `bind`).
    #[inline]
    pub fn eval(&mut self, values: &[f64]) -> f64 {
        if let Some(c) = self.constant {
            return c;
        }
        for (d, &s) in self.scratch.iter_mut().zip(&self.slots) {
            *d = values[s];
        }
        self.parsed.flat.eval(&self.scratch).unwrap_or(f64::NAN)
    }

    /// As a condition: true when nonzero (NaN is false).
    #[inline]
    pub fn holds(&mut self, values: &[f64]) -> bool {
        let v = self.eval(values);
        v != 0.0 && !v.is_nan()
    }

    pub fn source(&self) -> &str {
        self.parsed.source()
    }

    /// Move the slots (used once while laying out the buffer).
    pub(crate) fn remap_slots(&mut self, f: impl Fn(usize) -> usize) {
        for s in &mut self.slots {
            *s = f(*s);
        }
    }
}

/// Evaluate a constant expression (a parameter value such as `85*pi/180`)
/// with the named constants `consts`.
pub fn eval_constant(
    source: &str,
    consts: &std::collections::BTreeMap<String, f64>,
) -> Result<f64, ExprError> {
    let names: Vec<&String> = consts.keys().collect();
    let values: Vec<f64> = consts.values().copied().collect();
    let mut e = Parsed::parse(source)?.bind(|n| {
        names
            .iter()
            .position(|k| *k == n)
            .ok_or_else(|| did_you_mean::hint(n, names.iter().map(|s| s.as_str())))
    })?;
    Ok(e.eval(&values))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn eval(src: &str, names: &[&str], values: &[f64]) -> f64 {
        let mut e = Parsed::parse(src)
            .unwrap()
            .bind(|n| names.iter().position(|k| *k == n).ok_or_else(String::new))
            .unwrap();
        e.eval(values)
    }

    #[test]
    fn precedence_comparisons_and_logic() {
        assert_eq!(eval("1 + 2 * 3", &[], &[]), 7.0);
        assert_eq!(eval("2 * 3 / 4", &[], &[]), 1.5);
        assert_eq!(eval("10 - 2 + 3", &[], &[]), 11.0);
        assert_eq!(eval("2 ^ 3 * 2", &[], &[]), 16.0);
        assert_eq!(eval("x > 2.4 || y < 0", &["x", "y"], &[3.0, 1.0]), 1.0);
        assert_eq!(eval("x >= 2 && y != 1", &["x", "y"], &[2.0, 1.0]), 0.0);
        assert_eq!(eval("!(x > 1)", &["x"], &[0.0]), 1.0);
        assert_eq!(eval("min(x, 2) + max(1, 3)", &["x"], &[5.0]), 5.0);
        assert!((eval("abs(theta - pi/2) > 12*pi/180", &["theta"], &[1.8]) - 1.0).abs() < 1e-15);
        assert_eq!(
            eval("abs(theta - pi/2) > 12*pi/180", &["theta"], &[1.6]),
            0.0
        );
    }

    #[test]
    fn dotted_indexed_and_braced_names_are_variables() {
        let p = Parsed::parse("tcl7.u + tcl[3].theta * {der(v)} + controller_New.u2").unwrap();
        let mut names = p.names();
        names.sort();
        assert_eq!(
            names,
            ["controller_New.u2", "der(v)", "tcl7.u", "tcl[3].theta"]
        );
        assert_eq!(
            eval("x_dot + theta_dot", &["theta_dot", "x_dot"], &[1.0, 2.0]),
            3.0
        );
    }

    #[test]
    fn bad_expressions_and_unknown_names_are_reported() {
        assert!(matches!(
            Parsed::parse("1 +* (2"),
            Err(ExprError::Parse { .. })
        ));
        let e = Parsed::parse("P_totl - P_ref")
            .unwrap()
            .bind(|n| match n {
                "P_ref" => Ok(0),
                _ => Err(" (did you mean `P_total`?)".into()),
            })
            .unwrap_err();
        assert!(
            e.to_string().contains("P_totl") && e.to_string().contains("P_total"),
            "{e}"
        );
    }

    #[test]
    fn constants_evaluate() {
        let c =
            std::collections::BTreeMap::from([("deg".to_string(), std::f64::consts::PI / 180.0)]);
        assert_eq!(
            eval_constant("85*pi/180", &c).unwrap(),
            85.0 * std::f64::consts::PI / 180.0
        );
        assert_eq!(
            eval_constant("85*deg", &c).unwrap(),
            85.0 * (std::f64::consts::PI / 180.0)
        );
    }

    proptest! {
        /// The feeder's reward and MSE sample are bit-identical to the
        /// pre-expression code: `-c * e * e` and `e.powi(2)`.
        #[test]
        fn feeder_expressions_are_bit_identical_to_rust(
            apl in -5.0f64..5.0, rpl in 0.5f64..2.0, c in 1.0f64..5000.0
        ) {
            let names = ["P_ref", "P_total", "reward_scale"];
            let v = [rpl, apl, c];
            let err = apl - rpl;
            let r = eval("-reward_scale * (P_total - P_ref) * (P_total - P_ref)", &names, &v);
            prop_assert_eq!(r.to_bits(), (-c * err * err).to_bits());
            let m = eval("(P_total - P_ref)^2", &names, &v);
            prop_assert_eq!(m.to_bits(), err.powi(2).to_bits());
            let d = eval("P_total > P_ref + 1", &names, &v);
            prop_assert_eq!(d == 1.0, apl > rpl + 1.0);
        }
    }
}
