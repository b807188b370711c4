//! The causalised model: the contract between a front end (e.g. the rumoca
//! based `modelica-fmu`) and this crate's C back end.
//!
//! Everything here is already *solved*: assignments are in evaluation order,
//! every state has an explicit derivative, every discrete variable is only
//! changed by `when` branches. The back end does no symbolic work beyond
//! finding the relations that become event indicators.

/// Index into [`Model::variables`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct VarId(pub usize);

/// A model ready for code generation.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Model identifier: a C identifier, used for the `.so` name and the
    /// `modelIdentifier` attribute (e.g. `Feeder`).
    pub identifier: String,
    /// Full class name as written in Modelica (e.g. `TCLGrid.Feeder`).
    pub class_name: String,
    pub description: String,
    pub variables: Vec<Variable>,
    /// Explicit assignments `var := expr`, already topologically sorted: an
    /// assignment only reads parameters, inputs, states, discrete variables,
    /// `time` and variables assigned earlier in this list.
    pub assignments: Vec<Assignment>,
    /// One entry per state: `der(state) = derivative`, evaluated after all
    /// `assignments`.
    pub derivatives: Vec<Derivative>,
    /// `when` equations (each with its `elsewhen` branches), in source order.
    pub whens: Vec<When>,
    pub experiment: Experiment,
    /// Text hashed into the GUID (the front end passes the Modelica source
    /// and class name so the same `.mo` always gives the same GUID).
    pub guid_seed: String,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    /// Flattened Modelica name (e.g. `tcl[7].theta`, `k_in`).
    pub name: String,
    pub kind: VarKind,
    pub ty: ScalarType,
    /// Start value. For parameters: the default value. For states and
    /// discrete variables: the initial value. May reference parameters only.
    pub start: Option<Expr>,
    pub unit: Option<String>,
    pub description: String,
    /// Declared with the `output` prefix in the top-level model.
    pub is_output: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VarKind {
    /// Settable before initialisation (causality="parameter", variability="fixed").
    Parameter,
    /// Top-level `input` (causality="input", variability="continuous" for Real).
    Input,
    /// Continuous-time state; its derivative is in [`Model::derivatives`].
    State,
    /// Defined by one entry of [`Model::assignments`].
    Algebraic,
    /// Changed only at events, by `when` branches (variability="discrete").
    Discrete,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScalarType {
    Real,
    Boolean,
    Integer,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Assignment {
    pub target: VarId,
    pub value: Expr,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Derivative {
    pub state: VarId,
    pub value: Expr,
}

/// `when c1 then ... elsewhen c2 then ... end when;` Modelica semantics: a
/// branch fires when its condition becomes true (false -> true edge) at an
/// event, and only the first branch whose condition has just become true
/// fires. When equations do not fire during initialisation.
#[derive(Debug, Clone, PartialEq)]
pub struct When {
    pub branches: Vec<WhenBranch>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct WhenBranch {
    /// Boolean expression.
    pub condition: Expr,
    /// `discrete_var := expr`; each target is a [`VarKind::Discrete`] variable.
    pub assignments: Vec<Assignment>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Experiment {
    pub start_time: f64,
    pub stop_time: f64,
    /// Relative tolerance of the embedded solver, if the model asks for one.
    pub tolerance: Option<f64>,
    /// Suggested communication step (`Interval` annotation), if any.
    pub step_size: Option<f64>,
}

/// Expressions. Every [`Expr::Compare`] that appears in an assignment, a
/// derivative or a `when` condition is an event indicator (`lhs - rhs`): its
/// Boolean value is frozen between events and re-evaluated at events, as
/// Modelica requires.
#[derive(Debug, Clone, PartialEq)]
pub enum Expr {
    Real(f64),
    Boolean(bool),
    Var(VarId),
    Time,
    Neg(Box<Expr>),
    Not(Box<Expr>),
    Binary(BinaryOp, Box<Expr>, Box<Expr>),
    Compare(CompareOp, Box<Expr>, Box<Expr>),
    Call(Function, Vec<Expr>),
    /// `if cond then a else b`
    If(Box<Expr>, Box<Expr>, Box<Expr>),
    /// `pre(v)`: the value of a discrete variable before the current event.
    Pre(VarId),
    /// `e1 + e2 + ... + en`, added left to right, i.e. `((e1 + e2) + ...) + en`
    /// with the same rounding. What `sum(a.x)` over an array of components
    /// becomes: n-ary, so that a sum over 10,000 elements is a list, not a
    /// 10,000-deep tree (for the passes over the IR and for the C compiler).
    Sum(Vec<Expr>),
}

impl Expr {
    /// Calls `f` on every variable the expression reads (`pre(v)` included),
    /// in tree order, once per occurrence: the dependency walk every pass
    /// over the IR needs.
    pub fn for_each_var(&self, f: &mut impl FnMut(VarId)) {
        match self {
            Expr::Var(v) | Expr::Pre(v) => f(*v),
            Expr::Real(_) | Expr::Boolean(_) | Expr::Time => {}
            Expr::Neg(a) | Expr::Not(a) => a.for_each_var(f),
            Expr::Binary(_, a, b) | Expr::Compare(_, a, b) => {
                a.for_each_var(f);
                b.for_each_var(f);
            }
            Expr::Call(_, args) | Expr::Sum(args) => args.iter().for_each(|a| a.for_each_var(f)),
            Expr::If(c, a, b) => {
                c.for_each_var(f);
                a.for_each_var(f);
                b.for_each_var(f);
            }
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BinaryOp {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    And,
    Or,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CompareOp {
    Lt,
    Le,
    Gt,
    Ge,
    Eq,
    Ne,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Function {
    Min,
    Max,
    Abs,
    Sqrt,
    Exp,
    Log,
    Sin,
    Cos,
}
