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

use std::borrow::Cow;
use std::str::FromStr;
use std::sync::LazyLock;

use exmex::{BinOp, Express, FlatEx, MakeOperators, Operator};
use regex::Regex;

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

/// The binary operators of the table: one definition of the arithmetic,
/// shared by exmex's evaluator and our compiled programs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum BinKind {
    Pow,
    Mul,
    Div,
    Add,
    Sub,
    Lt,
    Le,
    Gt,
    Ge,
    Eq,
    Ne,
    And,
    Or,
    Min,
    Max,
    Atan2,
}

impl BinKind {
    #[inline(always)]
    fn apply(self, a: f64, b: f64) -> f64 {
        match self {
            BinKind::Pow => pow(a, b),
            BinKind::Mul => a * b,
            BinKind::Div => a / b,
            BinKind::Add => a + b,
            BinKind::Sub => a - b,
            BinKind::Lt => truth(a < b),
            BinKind::Le => truth(a <= b),
            BinKind::Gt => truth(a > b),
            BinKind::Ge => truth(a >= b),
            BinKind::Eq => truth(a == b),
            BinKind::Ne => truth(a != b),
            BinKind::And => truth(a != 0.0 && b != 0.0),
            BinKind::Or => truth(a != 0.0 || b != 0.0),
            BinKind::Min => a.min(b),
            BinKind::Max => a.max(b),
            BinKind::Atan2 => a.atan2(b),
        }
    }
}

/// The unary operators (and functions) of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum UnKind {
    Pos,
    Neg,
    Not,
    Abs,
    Signum,
    Sqrt,
    Exp,
    Ln,
    Sin,
    Cos,
    Tan,
    Asin,
    Acos,
    Atan,
    Sinh,
    Cosh,
    Tanh,
    Floor,
    Ceil,
    Round,
}

impl UnKind {
    #[inline(always)]
    fn apply(self, a: f64) -> f64 {
        match self {
            UnKind::Pos => a,
            UnKind::Neg => -a,
            UnKind::Not => truth(a == 0.0),
            UnKind::Abs => a.abs(),
            UnKind::Signum => a.signum(),
            UnKind::Sqrt => a.sqrt(),
            UnKind::Exp => a.exp(),
            UnKind::Ln => a.ln(),
            UnKind::Sin => a.sin(),
            UnKind::Cos => a.cos(),
            UnKind::Tan => a.tan(),
            UnKind::Asin => a.asin(),
            UnKind::Acos => a.acos(),
            UnKind::Atan => a.atan(),
            UnKind::Sinh => a.sinh(),
            UnKind::Cosh => a.cosh(),
            UnKind::Tanh => a.tanh(),
            UnKind::Floor => a.floor(),
            UnKind::Ceil => a.ceil(),
            UnKind::Round => a.round(),
        }
    }
}

fn bin<T: Clone>(prio: i64, apply: fn(T, T) -> T) -> BinOp<T> {
    BinOp {
        apply,
        prio,
        // Never reordered: equal priorities apply left to right.
        is_commutative: false,
    }
}

/// The operator table (see the module docs), for any value type: `$b!(Kind)`
/// and `$u!(Kind)` make the binary and unary functions of a kind. Written
/// once so that the numeric table ([`Ops`]) and the symbolic one
/// ([`SymOps`]) parse every text into the same structure.
macro_rules! operator_table {
    ($t:ty, $b:ident, $u:ident, $pi:expr) => {
        vec![
            Operator::make_bin("^", bin::<$t>(7, $b!(Pow))),
            Operator::make_bin("*", bin::<$t>(6, $b!(Mul))),
            Operator::make_bin("/", bin::<$t>(6, $b!(Div))),
            Operator::make_bin_unary("+", bin::<$t>(5, $b!(Add)), $u!(Pos)),
            Operator::make_bin_unary("-", bin::<$t>(5, $b!(Sub)), $u!(Neg)),
            Operator::make_bin("<", bin::<$t>(4, $b!(Lt))),
            Operator::make_bin("<=", bin::<$t>(4, $b!(Le))),
            Operator::make_bin(">", bin::<$t>(4, $b!(Gt))),
            Operator::make_bin(">=", bin::<$t>(4, $b!(Ge))),
            Operator::make_bin("==", bin::<$t>(4, $b!(Eq))),
            Operator::make_bin("!=", bin::<$t>(4, $b!(Ne))),
            Operator::make_bin("&&", bin::<$t>(3, $b!(And))),
            Operator::make_bin("||", bin::<$t>(2, $b!(Or))),
            Operator::make_bin("min", bin::<$t>(1, $b!(Min))),
            Operator::make_bin("max", bin::<$t>(1, $b!(Max))),
            Operator::make_bin("atan2", bin::<$t>(1, $b!(Atan2))),
            Operator::make_unary("!", $u!(Not)),
            Operator::make_unary("abs", $u!(Abs)),
            Operator::make_unary("signum", $u!(Signum)),
            Operator::make_unary("sqrt", $u!(Sqrt)),
            Operator::make_unary("exp", $u!(Exp)),
            Operator::make_unary("log", $u!(Ln)),
            Operator::make_unary("sin", $u!(Sin)),
            Operator::make_unary("cos", $u!(Cos)),
            Operator::make_unary("tan", $u!(Tan)),
            Operator::make_unary("asin", $u!(Asin)),
            Operator::make_unary("acos", $u!(Acos)),
            Operator::make_unary("atan", $u!(Atan)),
            Operator::make_unary("sinh", $u!(Sinh)),
            Operator::make_unary("cosh", $u!(Cosh)),
            Operator::make_unary("tanh", $u!(Tanh)),
            Operator::make_unary("floor", $u!(Floor)),
            Operator::make_unary("ceil", $u!(Ceil)),
            Operator::make_unary("round", $u!(Round)),
            Operator::make_constant("pi", $pi),
        ]
    };
}

macro_rules! num_bin {
    ($k:ident) => {
        |a: f64, b: f64| BinKind::$k.apply(a, b)
    };
}
macro_rules! num_un {
    ($k:ident) => {
        |a: f64| UnKind::$k.apply(a)
    };
}
macro_rules! sym_bin {
    ($k:ident) => {
        |a: Sym, b: Sym| Sym::Bin(BinKind::$k, Box::new((a, b)))
    };
}
macro_rules! sym_un {
    ($k:ident) => {
        |a: Sym| Sym::Un(UnKind::$k, Box::new(a))
    };
}

/// Our operator table over numbers (see the module docs).
#[derive(Clone, Debug)]
pub struct Ops;

impl MakeOperators<f64> for Ops {
    fn make<'a>() -> Vec<Operator<'a, f64>> {
        operator_table!(f64, num_bin, num_un, std::f64::consts::PI)
    }
}

/// An expression tree built by letting exmex evaluate an expression over
/// symbols: every operator application becomes a node, in exactly the order
/// and grouping exmex's own evaluator uses. exmex keeps its parsed tree
/// private; this is how we get it without writing a parser.
#[derive(Debug, Clone, Default)]
enum Sym {
    Num(f64),
    Var(usize),
    Bin(BinKind, Box<(Sym, Sym)>),
    Un(UnKind, Box<Sym>),
    /// exmex's placeholder for moved-out values; never part of a result.
    #[default]
    Hole,
}

impl FromStr for Sym {
    type Err = std::num::ParseFloatError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        s.parse().map(Sym::Num)
    }
}

/// The same operator table over symbols.
#[derive(Clone, Debug)]
struct SymOps;

impl MakeOperators<Sym> for SymOps {
    fn make<'a>() -> Vec<Operator<'a, Sym>> {
        operator_table!(Sym, sym_bin, sym_un, Sym::Num(std::f64::consts::PI))
    }
}

impl Sym {
    /// Levels of operations, counted without recursion (the tree may be
    /// deeper than the stack allows to recurse).
    fn depth(&self) -> usize {
        let mut deepest = 0;
        let mut stack = vec![(self, 0usize)];
        while let Some((s, d)) = stack.pop() {
            deepest = deepest.max(d);
            match s {
                Sym::Bin(_, ab) => {
                    stack.push((&ab.0, d + 1));
                    stack.push((&ab.1, d + 1));
                }
                Sym::Un(_, a) => stack.push((a, d + 1)),
                Sym::Num(_) | Sym::Var(_) | Sym::Hole => {}
            }
        }
        deepest
    }
}

/// A compiled expression: a tree over buffer slots, evaluated by
/// recursion (small trees of predictable shape: faster than a stack
/// machine, no allocation).
#[derive(Debug, Clone, PartialEq)]
enum Node {
    Const(f64),
    Slot(usize),
    Bin(BinKind, Box<(Node, Node)>),
    Un(UnKind, Box<Node>),
    // An operation on two leaves, in one node: the common `P_total - P_ref`
    // and `P_ref + limit` shapes without two recursive calls.
    SlotSlot(BinKind, usize, usize),
    SlotConst(BinKind, usize, f64),
    ConstSlot(BinKind, f64, usize),
}

impl Node {
    #[inline]
    fn eval(&self, values: &[f64]) -> f64 {
        match self {
            Node::Const(c) => *c,
            Node::Slot(s) => values[*s],
            Node::Bin(k, ab) => k.apply(ab.0.eval(values), ab.1.eval(values)),
            Node::Un(k, a) => k.apply(a.eval(values)),
            Node::SlotSlot(k, a, b) => k.apply(values[*a], values[*b]),
            Node::SlotConst(k, a, b) => k.apply(values[*a], *b),
            Node::ConstSlot(k, a, b) => k.apply(*a, values[*b]),
        }
    }

    fn for_each_slot(&mut self, f: &mut impl FnMut(&mut usize)) {
        match self {
            Node::Const(_) => {}
            Node::Slot(s) => f(s),
            Node::Bin(_, ab) => {
                ab.0.for_each_slot(f);
                ab.1.for_each_slot(f);
            }
            Node::Un(_, a) => a.for_each_slot(f),
            Node::SlotSlot(_, a, b) => {
                f(a);
                f(b);
            }
            Node::SlotConst(_, a, _) | Node::ConstSlot(_, _, a) => f(a),
        }
    }
}

/// The tree for `sym`, with variable `i` read from buffer slot `slots[i]`,
/// and operations on constants done now (with the same arithmetic, so the
/// same bits as at run time).
fn compile(sym: &Sym, slots: &[usize]) -> Result<Node, String> {
    Ok(match sym {
        Sym::Num(x) => Node::Const(*x),
        Sym::Var(i) => Node::Slot(*slots.get(*i).ok_or("variable index out of range")?),
        Sym::Bin(k, ab) => match (compile(&ab.0, slots)?, compile(&ab.1, slots)?) {
            (Node::Const(a), Node::Const(b)) => Node::Const(k.apply(a, b)),
            (Node::Slot(a), Node::Slot(b)) => Node::SlotSlot(*k, a, b),
            (Node::Slot(a), Node::Const(b)) => Node::SlotConst(*k, a, b),
            (Node::Const(a), Node::Slot(b)) => Node::ConstSlot(*k, a, b),
            (a, b) => Node::Bin(*k, Box::new((a, b))),
        },
        Sym::Un(k, a) => match compile(a, slots)? {
            Node::Const(a) => Node::Const(k.apply(a)),
            a => Node::Un(*k, Box::new(a)),
        },
        Sym::Hole => return Err("incomplete expression".into()),
    })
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

/// Longest expression accepted, in characters: far beyond any reward or
/// condition, and short enough that the compiled tree (as deep as the
/// expression has operators, e.g. `x+x+...+x`) is evaluated, compiled and
/// dropped by recursion well within a worker thread's stack (tested).
pub const MAX_EXPRESSION_LEN: usize = 10_000;

/// Deepest nesting of operations accepted (`x+x+...+x` of 1,001 terms,
/// 1,000 nested functions): compiling and evaluating the tree recurse once
/// per level, and must stay well within a worker thread's 2 MiB stack.
pub const MAX_EXPRESSION_DEPTH: usize = 1_000;

/// `source` for messages: expressions longer than a line are cut.
pub fn abbreviate(source: &str) -> Cow<'_, str> {
    const SHOWN: usize = 60;
    match source.char_indices().nth(SHOWN) {
        None => Cow::Borrowed(source),
        Some((i, _)) => Cow::Owned(format!(
            "{}... ({} characters)",
            &source[..i],
            source.chars().count()
        )),
    }
}

/// What is wrong with `source` before exmex sees it: its length, and
/// braces (exmex reads an unclosed `{x` as the name `x` and `{}` as an
/// empty name).
fn lexical_problem(source: &str) -> Option<String> {
    let len = source.chars().count();
    if len > MAX_EXPRESSION_LEN {
        return Some(format!(
            "it is {len} characters long; at most {MAX_EXPRESSION_LEN} are allowed"
        ));
    }
    let mut open: Option<usize> = None;
    for (i, c) in source.char_indices() {
        match (c, open) {
            ('{', None) => open = Some(i),
            ('{', Some(_)) => return Some(format!("a `{{` inside a braced name, at byte {i}")),
            ('}', None) => return Some(format!("a `}}` without its `{{`, at byte {i}")),
            ('}', Some(j)) if j + 1 == i => {
                return Some(format!("an empty braced name `{{}}`, at byte {j}"))
            }
            ('}', Some(_)) => open = None,
            _ => {}
        }
    }
    open.map(|j| format!("the `{{` at byte {j} is never closed"))
}

/// The names our operator table gives a meaning (`pi`, `sin`, `min`, ...):
/// a `[constants]` entry of such a name would be silently ignored.
pub fn builtin_names() -> Vec<String> {
    <Ops as MakeOperators<f64>>::make()
        .iter()
        .map(|op| op.repr().to_string())
        .filter(|r| r.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'))
        .collect()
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

/// The expression of `braced` (as `flat` parsed it) as exmex evaluates
/// it: a tree over variable indices (the positions in [`Parsed::names`]).
fn symbolic(braced: &str, flat: &Flat) -> Result<Sym, String> {
    let sym = FlatEx::<Sym, SymOps>::parse(braced).map_err(|e| e.to_string())?;
    if sym.var_names() != flat.var_names() {
        return Err("symbolic parse named other variables".into());
    }
    let vars: Vec<Sym> = (0..sym.var_names().len()).map(Sym::Var).collect();
    sym.eval(&vars).map_err(|e| e.to_string())
}

/// A parsed expression, not yet bound to slots.
#[derive(Debug, Clone)]
pub struct Parsed {
    source: String,
    flat: Flat,
    /// The tree exmex evaluates (see [`Sym`]).
    sym: Sym,
}

impl Parsed {
    pub fn parse(source: &str) -> Result<Parsed, ExprError> {
        if let Some(message) = lexical_problem(source) {
            return Err(ExprError::Parse {
                expr: abbreviate(source).into_owned(),
                message,
            });
        }
        let braced = braced(source);
        let err = |message: String| ExprError::Parse {
            expr: abbreviate(source).into_owned(),
            message,
        };
        let flat = Flat::parse(&braced).map_err(|e| err(e.to_string()))?;
        let sym = symbolic(&braced, &flat).map_err(err)?;
        let depth = sym.depth();
        if depth > MAX_EXPRESSION_DEPTH {
            return Err(err(format!(
                "it nests {depth} operations deep; at most {MAX_EXPRESSION_DEPTH} are allowed"
            )));
        }
        Ok(Parsed {
            source: source.to_string(),
            flat,
            sym,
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
        let tree = compile(&self.sym, &slots).map_err(|message| ExprError::Parse {
            expr: self.source.clone(),
            message,
        })?;
        Ok(Expression {
            tree,
            slots,
            parsed: self,
        })
    }
}

/// An expression bound to buffer slots and compiled to a tree: evaluation
/// reads the slots it needs straight from the buffer and allocates nothing.
/// The tree is exmex's own evaluation order (see [`Sym`]), so the results
/// are exmex's to the bit (tested).
#[derive(Debug, Clone)]
pub struct Expression {
    parsed: Parsed,
    tree: Node,
    /// The buffer slot of each of `parsed.names()`, for messages.
    slots: Vec<usize>,
}

impl Expression {
    /// Value of the expression for the buffer `values`.
    #[inline]
    pub fn eval(&mut self, values: &[f64]) -> f64 {
        self.tree.eval(values)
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

    /// The names the expression reads and their values in `values`, as
    /// `a = 1, b = 2` (for messages about a value it computed).
    pub fn reads(&self, values: &[f64]) -> String {
        self.parsed
            .flat
            .var_names()
            .iter()
            .zip(&self.slots)
            .map(|(n, &s)| match values.get(s) {
                Some(v) => format!("{n} = {v}"),
                None => format!("{n} = ?"),
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Move the slots (used once while laying out the buffer).
    pub(crate) fn remap_slots(&mut self, f: impl Fn(usize) -> usize) {
        self.tree.for_each_slot(&mut |s| *s = f(*s));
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

    #[test]
    fn expressions_at_the_length_limit_compile_evaluate_and_drop_on_a_small_stack() {
        // The deepest trees the limit allows, on a worker thread's default
        // 2 MiB stack: a left-leaning sum, nested parentheses, nested
        // functions and unary minus.
        let n = MAX_EXPRESSION_LEN;
        let d = MAX_EXPRESSION_DEPTH;
        let sum = |k: usize| vec!["x"; k].join("+");
        let parens = format!("{}x{}", "(".repeat(n / 2 - 1), ")".repeat(n / 2 - 1));
        let abs = |k: usize| format!("{}x{}", "abs(".repeat(k), ")".repeat(k));
        let negs = |k: usize| format!("{}x", "-".repeat(k));
        // at the depth limit, beyond it, and as long as allowed
        let shapes = [
            sum(d + 1),
            abs(d),
            negs(d),
            sum(n / 2),
            parens,
            abs(n / 5 - 1),
            negs(n - 1),
        ];
        assert!(Parsed::parse(&sum(d + 1)).is_ok());
        assert!(Parsed::parse(&sum(d + 2)).is_err());
        assert!(Parsed::parse(&negs(d)).is_ok());
        assert!(Parsed::parse(&negs(d + 1)).is_err());
        std::thread::Builder::new()
            .stack_size(2 << 20)
            .spawn(move || {
                for text in &shapes {
                    assert!(text.chars().count() <= MAX_EXPRESSION_LEN);
                    match Parsed::parse(text) {
                        Ok(p) => {
                            let mut e = p.bind(|_| Ok(0)).unwrap();
                            assert!(e.eval(&[1.0]).is_finite());
                        }
                        Err(e) => assert!(
                            e.to_string().contains("operations deep; at most 1000"),
                            "{}: {e}",
                            abbreviate(text)
                        ),
                    }
                }
            })
            .unwrap()
            .join()
            .unwrap();
        let long = vec!["x"; 200_000].join("+");
        let e = Parsed::parse(&long).unwrap_err().to_string();
        assert!(e.contains("399999 characters long; at most 10000"), "{e}");
        assert!(e.len() < 300, "the message repeats the expression: {e}");
    }

    #[test]
    fn unbalanced_or_empty_braces_do_not_parse() {
        for bad in ["{x", "x}", "{x + {y}}", "{}", "a + {b"] {
            assert!(
                matches!(Parsed::parse(bad), Err(ExprError::Parse { .. })),
                "{bad} parsed"
            );
        }
        assert_eq!(Parsed::parse("{der(x)} + 1").unwrap().names(), ["der(x)"]);
    }

    #[test]
    fn builtins_are_the_named_operators_and_constants() {
        let b = builtin_names();
        for name in ["pi", "sin", "log", "min", "atan2", "signum"] {
            assert!(b.iter().any(|n| n == name), "{name} missing from {b:?}");
        }
        assert!(!b.iter().any(|n| n == "+" || n == "&&"), "{b:?}");
    }

    #[test]
    fn an_expression_reports_the_values_it_read() {
        let mut e = Parsed::parse("log(b - a)")
            .unwrap()
            .bind(|n| Ok(if n == "a" { 2 } else { 0 }))
            .unwrap();
        let values = [1.0, 0.0, 3.0];
        assert!(e.eval(&values).is_nan());
        assert_eq!(e.reads(&values), "a = 3, b = 1");
    }

    /// Random expression texts over `x`, `y`, `z`, with and without
    /// parentheses, so that priorities and grouping are exercised.
    fn expr_text() -> impl Strategy<Value = String> {
        let leaf = prop_oneof![
            prop::sample::select(vec!["x", "y", "z", "pi"]).prop_map(String::from),
            prop::sample::select(vec!["0", "1", "2", "0.5", "3.25", "1000", "2.4", "1e-3"])
                .prop_map(String::from),
        ];
        leaf.prop_recursive(5, 40, 3, |inner| {
            let binop = prop::sample::select(vec![
                "^", "*", "/", "+", "-", "<", "<=", ">", ">=", "==", "!=", "&&", "||",
            ]);
            let func = prop::sample::select(vec![
                "abs", "sqrt", "exp", "log", "sin", "cos", "tanh", "floor", "round", "signum",
            ]);
            let func2 = prop::sample::select(vec!["min", "max", "atan2"]);
            prop_oneof![
                (inner.clone(), binop.clone(), inner.clone())
                    .prop_map(|(a, o, b)| format!("{a} {o} {b}")),
                (inner.clone(), binop, inner.clone())
                    .prop_map(|(a, o, b)| format!("({a} {o} {b})")),
                inner.clone().prop_map(|a| format!("-{a}")),
                inner.clone().prop_map(|a| format!("!({a})")),
                (func, inner.clone()).prop_map(|(f, a)| format!("{f}({a})")),
                (func2, inner.clone(), inner).prop_map(|(f, a, b)| format!("{f}({a}, {b})")),
            ]
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(3000))]
        /// The compiled code gives exmex's own result to the bit, whatever
        /// the expression (exmex is the reference: it parsed it).
        #[test]
        fn compiled_code_is_bit_identical_to_exmex(
            text in expr_text(),
            x in -3.0f64..3.0, y in -3.0f64..3.0, z in prop::sample::select(vec![0.0, 1.0, -2.5, 7.0])
        ) {
            let parsed = Parsed::parse(&text);
            prop_assume!(parsed.is_ok());
            let parsed = parsed.unwrap();
            let names = parsed.names();
            let all = ["x", "y", "z"];
            let values = [x, y, z];
            let ordered: Vec<f64> = names
                .iter()
                .map(|n| values[all.iter().position(|a| a == n).unwrap()])
                .collect();
            let want = parsed.flat.eval(&ordered);
            prop_assume!(want.is_ok());
            let want = want.unwrap();
            let mut e = parsed
                .bind(|n| all.iter().position(|a| *a == n).ok_or_else(String::new))
                .unwrap();
            let got = e.eval(&values);
            prop_assert!(
                got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "`{}`: compiled {} vs exmex {}", text, got, want
            );
        }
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
