//! Generation of `model.c`: the model's equations as C against the
//! interface in `c/fmu_runtime.h`, one statement per equation, with repeated
//! statements (arrays of components) rolled into loops (module `roll`).

use std::cell::RefCell;
use std::collections::HashMap;
use std::fmt::Write as _;

use crate::analysis::{Analysis, Start, Ty, Value};
use crate::ir::{BinaryOp, CompareOp, Expr, Function, Model, ScalarType, VarId, VarKind};

/// Placeholder for the GUID, replaced once the sources are hashed.
pub(crate) const GUID_PLACEHOLDER: &str = "@FMU_GUID@";

/// Where an expression is evaluated: relations read their frozen value in
/// continuous-time code and are evaluated directly elsewhere (start values,
/// bodies of when-branches).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Ctx {
    Continuous,
    Direct,
}

/// C source literal of a double that reads back bit-identically.
pub(crate) fn c_double(x: f64) -> String {
    if x.is_nan() {
        "NAN".to_string()
    } else if x.is_infinite() {
        if x > 0.0 { "HUGE_VAL" } else { "(-HUGE_VAL)" }.to_string()
    } else {
        let s = format!("{x:?}");
        if x < 0.0 {
            format!("({s})")
        } else {
            s
        }
    }
}

/// A C string literal (ASCII, escapes everything else).
pub(crate) fn c_string(s: &str) -> String {
    let mut out = String::from("\"");
    for b in s.bytes() {
        match b {
            b'"' => out.push_str("\\\""),
            b'\\' => out.push_str("\\\\"),
            b'?' => out.push_str("\\?"), // no trigraphs
            0x20..=0x7e => out.push(b as char),
            _ => {
                let _ = write!(out, "\\{b:03o}");
            }
        }
    }
    out.push('"');
    out
}

/// Text safe inside a C block comment.
fn comment(s: &str) -> String {
    s.replace("*/", "* /")
        .replace(|c: char| c.is_control(), " ")
}

struct Gen<'a> {
    model: &'a Model,
    an: &'a Analysis,
    /// Parameter-only subexpressions of continuous-time code, by their C
    /// text: computed by `fmu_model_parameters` (at initialisation and after
    /// a tunable parameter changed) into `CP[i]` instead of at every
    /// right-hand side evaluation (the same operations give the same bits).
    hoisted: HashMap<String, usize>,
    /// The [`Expr::Sum`] nodes of the statement being generated (by address)
    /// and the slot `S[k]` their value is accumulated in by the statements
    /// emitted before it (see [`Gen::sums_before`]).
    sum_slots: RefCell<HashMap<usize, usize>>,
    /// Slots used by the function being generated.
    n_sum_slots: std::cell::Cell<usize>,
}

/// The statements of one generated function, rolled into loops on output.
struct Body {
    statements: Vec<String>,
    roll: bool,
}

impl Body {
    fn new(roll: bool) -> Self {
        Body {
            statements: Vec::new(),
            roll,
        }
    }

    fn push(&mut self, s: String) {
        self.statements.push(s);
    }

    fn emit(&self, indent: &str, out: &mut String) {
        if self.roll {
            let mut tables = 0;
            crate::roll::emit(&self.statements, indent, &mut tables, out);
        } else {
            for s in &self.statements {
                for line in s.lines() {
                    let _ = writeln!(out, "{indent}{line}");
                }
            }
        }
    }
}

impl Gen<'_> {
    /// `e` reads only literals and parameters, through arithmetic and
    /// smooth functions (no relations, kinks, `if`, `time` or `pre`).
    fn parameter_only(&self, e: &Expr) -> bool {
        match e {
            Expr::Real(_) | Expr::Boolean(_) => true,
            Expr::Var(v) => self.model.variables[v.0].kind == VarKind::Parameter,
            Expr::Neg(a) => self.parameter_only(a),
            Expr::Binary(op, a, b) => {
                !matches!(op, BinaryOp::And | BinaryOp::Or)
                    && self.parameter_only(a)
                    && self.parameter_only(b)
            }
            Expr::Call(f, args) => {
                !matches!(f, Function::Min | Function::Max | Function::Abs)
                    && args.iter().all(|a| self.parameter_only(a))
            }
            // sums are accumulated by statements (see `sums_before`), not
            // written as one expression
            _ => false,
        }
    }

    /// C text of `e` if it is worth computing once: a parameter-only
    /// arithmetic expression or function call of type Real.
    fn hoistable(&self, e: &Expr) -> Option<String> {
        let compound = match e {
            Expr::Binary(..) | Expr::Call(..) => true,
            Expr::Neg(a) => matches!(**a, Expr::Binary(..) | Expr::Call(..)),
            _ => false,
        };
        if !compound || !self.parameter_only(e) {
            return None;
        }
        match self.expr(e, Ctx::Direct) {
            (s, Ty::Real) => Some(s),
            _ => None,
        }
    }

    /// Record the maximal hoistable subexpressions of continuous-time `e`.
    fn collect_hoisted(&mut self, e: &Expr) {
        if let Some(s) = self.hoistable(e) {
            let next = self.hoisted.len();
            self.hoisted.entry(s).or_insert(next);
            return;
        }
        match e {
            Expr::Real(_) | Expr::Boolean(_) | Expr::Time | Expr::Var(_) | Expr::Pre(_) => {}
            Expr::Neg(a) | Expr::Not(a) => self.collect_hoisted(a),
            Expr::Binary(_, a, b) | Expr::Compare(_, a, b) => {
                self.collect_hoisted(a);
                self.collect_hoisted(b);
            }
            Expr::Call(_, args) | Expr::Sum(args) => {
                args.iter().for_each(|a| self.collect_hoisted(a))
            }
            Expr::If(c, a, b) => {
                self.collect_hoisted(c);
                self.collect_hoisted(a);
                self.collect_hoisted(b);
            }
        }
    }

    fn ty(&self, v: VarId) -> Ty {
        self.model.variables[v.0].ty.into()
    }

    fn var_ref(&self, v: VarId, pre: bool) -> String {
        let vr = self.an.vr[v.0];
        let arr = match (self.model.variables[v.0].ty, pre) {
            (ScalarType::Real, false) => "R",
            (ScalarType::Boolean, false) => "B",
            (ScalarType::Integer, false) => "I",
            (ScalarType::Real, true) => "PR",
            (ScalarType::Boolean, true) => "PB",
            (ScalarType::Integer, true) => "PI",
        };
        format!("{arr}[{vr}]")
    }

    fn real(&self, e: &Expr, ctx: Ctx) -> String {
        let (s, t) = self.expr(e, ctx);
        match t {
            Ty::Real => s,
            _ => format!("((double){s})"),
        }
    }

    fn expr(&self, e: &Expr, ctx: Ctx) -> (String, Ty) {
        if ctx == Ctx::Continuous && !self.hoisted.is_empty() {
            if let Some(i) = self.hoistable(e).and_then(|s| self.hoisted.get(&s)) {
                return (format!("CP[{i}]"), Ty::Real);
            }
        }
        match e {
            Expr::Real(x) => (c_double(*x), Ty::Real),
            Expr::Boolean(b) => ((if *b { "1" } else { "0" }).to_string(), Ty::Boolean),
            Expr::Var(v) => (self.var_ref(*v, false), self.ty(*v)),
            Expr::Pre(v) => (self.var_ref(*v, true), self.ty(*v)),
            Expr::Time => ("T".to_string(), Ty::Real),
            Expr::Neg(a) => {
                let (s, t) = self.expr(a, ctx);
                (format!("(-{s})"), t)
            }
            Expr::Not(a) => (format!("(!{})", self.expr(a, ctx).0), Ty::Boolean),
            Expr::Binary(op, a, b) => match op {
                BinaryOp::And | BinaryOp::Or => {
                    let o = if *op == BinaryOp::And { "&&" } else { "||" };
                    (
                        format!("({} {o} {})", self.expr(a, ctx).0, self.expr(b, ctx).0),
                        Ty::Boolean,
                    )
                }
                BinaryOp::Pow => (
                    format!("pow({}, {})", self.real(a, ctx), self.real(b, ctx)),
                    Ty::Real,
                ),
                _ => {
                    let o = match op {
                        BinaryOp::Add => "+",
                        BinaryOp::Sub => "-",
                        BinaryOp::Mul => "*",
                        _ => "/",
                    };
                    (
                        format!("({} {o} {})", self.real(a, ctx), self.real(b, ctx)),
                        Ty::Real,
                    )
                }
            },
            Expr::Compare(op, a, b) => {
                if ctx == Ctx::Continuous {
                    if let Some(k) = self.relation_index(*op, a, b) {
                        return (format!("REL[{k}]"), Ty::Boolean);
                    }
                }
                let (l, r) = self.operands(a, b, ctx);
                (format!("({l} {} {r})", c_op(*op)), Ty::Boolean)
            }
            Expr::Call(f, args) => {
                if ctx == Ctx::Continuous {
                    if let Some(r) = crate::analysis::kink_relation(*f, args) {
                        if let Some(k) = self.relation_index(r.op, &r.lhs, &r.rhs) {
                            let a = self.real(&args[0], ctx);
                            let other = match f {
                                Function::Abs => format!("(-{a})"),
                                _ => self.real(&args[1], ctx),
                            };
                            return match f {
                                Function::Abs => (format!("(REL[{k}] ? {other} : {a})"), Ty::Real),
                                _ => (format!("(REL[{k}] ? {a} : {other})"), Ty::Real),
                            };
                        }
                    }
                }
                let name = match f {
                    Function::Min => "fmin",
                    Function::Max => "fmax",
                    Function::Abs => "fabs",
                    Function::Sqrt => "sqrt",
                    Function::Exp => "exp",
                    Function::Log => "log",
                    Function::Sin => "sin",
                    Function::Cos => "cos",
                };
                let a: Vec<String> = args.iter().map(|a| self.real(a, ctx)).collect();
                (format!("{name}({})", a.join(", ")), Ty::Real)
            }
            Expr::Sum(args) => {
                let slot = self.sum_slots.borrow().get(&address(e)).copied();
                match slot {
                    Some(k) => (format!("S[{k}]"), Ty::Real),
                    // Not prepared by `sums_before`: the same left-to-right
                    // additions as one expression.
                    None => {
                        let terms: Vec<String> = args.iter().map(|a| self.real(a, ctx)).collect();
                        (format!("({})", terms.join(" + ")), Ty::Real)
                    }
                }
            }
            Expr::If(c, a, b) => {
                let cond = self.expr(c, ctx).0;
                let (sa, ta) = self.expr(a, ctx);
                let (sb, tb) = self.expr(b, ctx);
                if ta == Ty::Boolean && tb == Ty::Boolean {
                    (format!("({cond} ? {sa} : {sb})"), Ty::Boolean)
                } else {
                    (
                        format!("({cond} ? {} : {})", self.real(a, ctx), self.real(b, ctx)),
                        Ty::Real,
                    )
                }
            }
        }
    }

    /// Both operands of a comparison as C of a common type.
    fn operands(&self, a: &Expr, b: &Expr, ctx: Ctx) -> (String, String) {
        let (sa, ta) = self.expr(a, ctx);
        let (sb, tb) = self.expr(b, ctx);
        if ta == Ty::Boolean && tb == Ty::Boolean {
            (sa, sb)
        } else {
            (self.real(a, ctx), self.real(b, ctx))
        }
    }

    fn relation_index(&self, op: CompareOp, a: &Expr, b: &Expr) -> Option<usize> {
        self.an.relations.find(op, a, b)
    }

    /// Statements that accumulate every [`Expr::Sum`] in `exprs` into a slot
    /// `S[k]`, term by term from the left (`S[k] = t1; S[k] = (S[k] + t2);
    /// ...`: the same additions in the same order as `((t1 + t2) + ...)`,
    /// but statements that roll into a loop instead of an n-deep
    /// expression). Inner sums come first. The slots stay registered until
    /// [`Gen::end_statement`].
    fn sums_before(&self, exprs: &[&Expr], ctx: Ctx, body: &mut Body) {
        fn walk<'e>(e: &'e Expr, out: &mut Vec<&'e Expr>) {
            match e {
                Expr::Real(_) | Expr::Boolean(_) | Expr::Var(_) | Expr::Pre(_) | Expr::Time => {}
                Expr::Neg(a) | Expr::Not(a) => walk(a, out),
                Expr::Binary(_, a, b) | Expr::Compare(_, a, b) => {
                    walk(a, out);
                    walk(b, out);
                }
                Expr::Call(_, args) => args.iter().for_each(|a| walk(a, out)),
                Expr::Sum(args) => {
                    args.iter().for_each(|a| walk(a, out));
                    out.push(e);
                }
                Expr::If(c, a, b) => {
                    walk(c, out);
                    walk(a, out);
                    walk(b, out);
                }
            }
        }
        let mut sums = Vec::new();
        for e in exprs {
            walk(e, &mut sums);
        }
        for sum in sums {
            let Expr::Sum(terms) = sum else { continue };
            let k = self.sum_slots.borrow().len();
            let mut terms = terms.iter();
            if let Some(first) = terms.next() {
                body.push(format!("S[{k}] = {};", self.real(first, ctx)));
            }
            for t in terms {
                body.push(format!("S[{k}] = (S[{k}] + {});", self.real(t, ctx)));
            }
            self.sum_slots.borrow_mut().insert(address(sum), k);
            self.n_sum_slots.set(self.n_sum_slots.get().max(k + 1));
        }
    }

    /// Forget the slots of the statement just generated.
    fn end_statement(&self) {
        self.sum_slots.borrow_mut().clear();
    }

    /// Declaration of the sum slots a function used (and reset the count).
    fn take_slot_declaration(&self) -> String {
        let n = self.n_sum_slots.replace(0);
        if n == 0 {
            String::new()
        } else {
            format!("    double S[{n}];\n")
        }
    }

    /// `target = value;` (with the statements of its sums before it).
    fn assign(&self, body: &mut Body, target: VarId, value: &Expr, ctx: Ctx) {
        self.sums_before(&[value], ctx, body);
        let v = &self.model.variables[target.0];
        let lhs = self.var_ref(target, false);
        let rhs = match v.ty {
            ScalarType::Real => self.real(value, ctx),
            ScalarType::Boolean => self.expr(value, ctx).0,
            ScalarType::Integer => format!("(int)lround({})", self.real(value, ctx)),
        };
        body.push(format!("{lhs} = {rhs}; /* {} */", comment(&v.name)));
        self.end_statement();
    }
}

/// Identity of an expression node while the model is borrowed.
fn address(e: &Expr) -> usize {
    std::ptr::from_ref(e) as usize
}

/// `prologue`, the sum slots, the rolled `body`, for a function whose
/// signature line is `head`.
fn function(o: &mut String, head: &str, prologue: &str, g: &Gen, body: &Body, tail: &str) {
    o.push_str(head);
    o.push_str(prologue);
    o.push_str(&g.take_slot_declaration());
    body.emit("    ", o);
    o.push_str(tail);
    o.push_str("}\n\n");
}

fn c_op(op: CompareOp) -> &'static str {
    match op {
        CompareOp::Lt => "<",
        CompareOp::Le => "<=",
        CompareOp::Gt => ">",
        CompareOp::Ge => ">=",
        CompareOp::Eq => "==",
        CompareOp::Ne => "!=",
    }
}

const PROLOGUE: &str = "    double *R = m->r;
    int *B = m->b;
    int *I = m->i;
    const double *PR = m->pre_r;
    const int *PB = m->pre_b;
    const int *PI = m->pre_i;
    const int *REL = m->rel;
    const double *CP = m->cp;
    double *DX = m->dx;
    const double T = m->time;
    (void)R; (void)B; (void)I; (void)PR; (void)PB; (void)PI; (void)REL; (void)CP; (void)DX; (void)T;
";

const RELATIONS_PROLOGUE: &str = "    const double *R = m->r;
    const int *B = m->b;
    const int *I = m->i;
    const double *PR = m->pre_r;
    const int *PB = m->pre_b;
    const int *PI = m->pre_i;
    const int *REL = m->rel;
    const double *CP = m->cp;
    const double T = m->time;
    (void)R; (void)B; (void)I; (void)PR; (void)PB; (void)PI; (void)REL; (void)CP; (void)T; (void)g; (void)now;
";

fn table<T: std::fmt::Display>(out: &mut String, ty: &str, name: &str, items: &[T]) -> String {
    if items.is_empty() {
        return "NULL".to_string();
    }
    let _ = writeln!(out, "static const {ty} {name}[{}] = {{", items.len());
    for chunk in items.chunks(8) {
        let row: Vec<String> = chunk.iter().map(|x| x.to_string()).collect();
        let _ = writeln!(out, "    {},", row.join(", "));
    }
    let _ = writeln!(out, "}};");
    name.to_string()
}

/// Generate `model.c` (with [`GUID_PLACEHOLDER`] for the GUID); `roll`:
/// repeated statements as loops.
pub(crate) fn model_c(model: &Model, an: &Analysis, roll: bool) -> String {
    let mut g = Gen {
        model,
        an,
        hoisted: HashMap::new(),
        sum_slots: RefCell::new(HashMap::new()),
        n_sum_slots: std::cell::Cell::new(0),
    };
    for e in model
        .assignments
        .iter()
        .map(|a| &a.value)
        .chain(model.derivatives.iter().map(|d| &d.value))
        .chain(an.relations.iter().flat_map(|r| [&r.lhs, &r.rhs]))
        .chain(
            model
                .whens
                .iter()
                .flat_map(|w| w.branches.iter().map(|b| &b.condition)),
        )
    {
        g.collect_hoisted(e);
    }
    let mut hoisted: Vec<(usize, String)> =
        g.hoisted.iter().map(|(s, &i)| (i, s.clone())).collect();
    hoisted.sort();
    let g = g;
    let vars = &model.variables;
    let mut o = String::new();
    let _ = writeln!(
        o,
        "/* Generated by tclrl fmu-codegen from {}. Do not edit. */",
        comment(&model.class_name)
    );
    o.push_str("#include <math.h>\n#include <stddef.h>\n\n#include \"fmu_runtime.h\"\n\n");

    // Tables: set rules, names, discrete variables per type.
    let n_states = an.states.len();
    let mut real_set = vec![0u8; an.n_real];
    let mut bool_set = vec![0u8; an.n_bool];
    let mut int_set = vec![0u8; an.n_int];
    let mut real_names = vec![String::new(); an.n_real];
    let mut bool_names = vec![String::new(); an.n_bool];
    let mut int_names = vec![String::new(); an.n_int];
    let (mut disc_real, mut disc_bool, mut disc_int) = (Vec::new(), Vec::new(), Vec::new());
    for (i, v) in vars.iter().enumerate() {
        let vr = an.vr[i] as usize;
        let rule = match (v.kind, an.start[i]) {
            (VarKind::Input, _) => 2u8,
            (VarKind::Parameter, Start::Exact(_)) if an.tunable[i] => 3,
            (_, Start::Exact(_)) => 1,
            _ => 0,
        };
        let (set, names, disc) = match v.ty {
            ScalarType::Real => (&mut real_set, &mut real_names, &mut disc_real),
            ScalarType::Boolean => (&mut bool_set, &mut bool_names, &mut disc_bool),
            ScalarType::Integer => (&mut int_set, &mut int_names, &mut disc_int),
        };
        set[vr] = rule;
        names[vr] = c_string(&v.name);
        if v.kind == VarKind::Discrete {
            disc.push(vr);
        }
    }
    for (j, s) in an.states.iter().enumerate() {
        real_names[n_states + j] = c_string(&format!("der({})", vars[s.0].name));
    }
    let t_real_set = table(&mut o, "unsigned char", "real_set", &real_set);
    let t_bool_set = table(&mut o, "unsigned char", "bool_set", &bool_set);
    let t_int_set = table(&mut o, "unsigned char", "int_set", &int_set);
    let t_real_names = table(&mut o, "char *const", "real_names", &real_names);
    let t_bool_names = table(&mut o, "char *const", "bool_names", &bool_names);
    let t_int_names = table(&mut o, "char *const", "int_names", &int_names);
    let t_disc_real = table(&mut o, "int", "disc_real", &disc_real);
    let t_disc_bool = table(&mut o, "int", "disc_bool", &disc_bool);
    let t_disc_int = table(&mut o, "int", "disc_int", &disc_int);
    let t_rel_quiet = table(&mut o, "unsigned char", "rel_quiet", &an.quiet);

    // Relations: one statement each (unless a sum needs statements before
    // it), so that `fmu_model_relation` can evaluate relation k alone. Per
    // relation, the states it reads and whether it reads an algebraic
    // variable (then the runtime evaluates the whole model instead).
    let mut relations = Body::new(roll);
    for (k, r) in an.relations.iter().enumerate() {
        g.sums_before(&[&r.lhs, &r.rhs], Ctx::Continuous, &mut relations);
        let (l, rr) = g.operands(&r.lhs, &r.rhs, Ctx::Continuous);
        relations.push(format!(
            "{{ const double l = {l}, r = {rr}; g[{k}] = l - r; now[{k}] = l {} r; }}",
            c_op(r.op)
        ));
        g.end_statement();
    }
    let one_per_relation = relations.statements.len() == an.relations.len();
    let mut rel_fast = Vec::with_capacity(an.relations.len());
    let mut rel_state_ptr = vec![0usize];
    let mut rel_state_idx = Vec::new();
    for r in an.relations.iter() {
        let mut states = std::collections::BTreeSet::new();
        let mut algebraic = false;
        for e in [&r.lhs, &r.rhs] {
            e.for_each_var(&mut |v| match vars[v.0].kind {
                VarKind::State => {
                    states.insert(an.vr[v.0]);
                }
                VarKind::Algebraic => algebraic = true,
                _ => {}
            });
        }
        rel_fast.push(u8::from(one_per_relation && !algebraic));
        rel_state_idx.extend(states);
        rel_state_ptr.push(rel_state_idx.len());
    }
    let t_rel_fast = table(&mut o, "unsigned char", "rel_fast", &rel_fast);
    let t_rel_state_ptr = table(&mut o, "int", "rel_state_ptr", &rel_state_ptr);
    let t_rel_state_idx = table(&mut o, "int", "rel_state_idx", &rel_state_idx);
    // Per relation: +1 if it is true on the side l > r, -1 if on l < r, 0
    // for == and != (the Model Exchange event indicators' orientation).
    let rel_dir: Vec<i8> = an
        .relations
        .iter()
        .map(|r| match r.op {
            CompareOp::Gt | CompareOp::Ge => 1,
            CompareOp::Lt | CompareOp::Le => -1,
            CompareOp::Eq | CompareOp::Ne => 0,
        })
        .collect();
    let t_rel_dir = table(&mut o, "signed char", "rel_dir", &rel_dir);
    // Time events: relations `time >= e`, `time < e` (or mirrored) whose
    // threshold e reads only literals, parameters and discrete variables
    // change exactly at t = e, known in advance (see `time_event_threshold`).
    let mut time_events = Vec::new();
    let mut rel_time = vec![0u8; an.relations.len()];
    for (k, r) in an.relations.iter().enumerate() {
        if let Some((threshold, before)) = time_event_threshold(model, r.op, &r.lhs, &r.rhs) {
            rel_time[k] = 1 + u8::from(before);
            time_events.push((k, threshold));
        }
    }
    let t_rel_time = table(&mut o, "unsigned char", "rel_time", &rel_time);
    let time_rel: Vec<usize> = time_events.iter().map(|(k, _)| *k).collect();
    let t_time_rel = table(&mut o, "int", "time_rel", &time_rel);
    let n_cond: usize = model.whens.iter().map(|w| w.branches.len()).sum();
    let _ = writeln!(
        o,
        "\nFMU_INTERNAL const ModelInfo fmu_model_info = {{\n    {}, {},\n    {}, {}, {},\n    {n_states}, {}, {n_cond}, {},\n    {}, {}, {},\n    {t_real_set}, {t_bool_set}, {t_int_set},\n    {t_real_names}, {t_bool_names}, {t_int_names},\n    {t_disc_real}, {t_disc_bool}, {t_disc_int},\n    {t_rel_quiet},\n    {t_rel_fast}, {t_rel_state_ptr}, {t_rel_state_idx},\n    {t_rel_dir}, {t_rel_time}, {}, {t_time_rel}\n}};\n",
        c_string(GUID_PLACEHOLDER),
        c_string(&model.identifier),
        an.n_real,
        an.n_bool,
        an.n_int,
        an.relations.len(),
        hoisted.len(),
        disc_real.len(),
        disc_bool.len(),
        disc_int.len(),
        time_rel.len(),
    );

    // Defaults: literal start values.
    let mut body = Body::new(roll);
    for (i, v) in vars.iter().enumerate() {
        if let Start::Exact(val) = an.start[i] {
            let lit = match (v.ty, val) {
                (ScalarType::Real, val) => c_double(as_f64(val)),
                (ScalarType::Boolean, Value::Boolean(b)) => u8::from(b).to_string(),
                (ScalarType::Boolean, Value::Real(x)) => u8::from(x != 0.0).to_string(),
                (ScalarType::Integer, val) => format!("{}", as_f64(val).round() as i64),
            };
            body.push(format!(
                "{} = {lit}; /* {} */",
                g.var_ref(VarId(i), false),
                comment(&v.name)
            ));
        }
    }
    function(
        &mut o,
        "FMU_INTERNAL void fmu_model_defaults(ModelData *m) {\n",
        PROLOGUE,
        &g,
        &body,
        "",
    );

    // Parameters: calculated parameters, then the hoisted subexpressions;
    // at initialisation and again after a tunable parameter changed (the
    // same statements, so the same bits for the same parameter values).
    let mut body = Body::new(roll);
    for p in &an.calculated_parameters {
        if let Some(e) = &vars[p.0].start {
            g.assign(&mut body, *p, e, Ctx::Direct);
        }
    }
    for (i, text) in &hoisted {
        body.push(format!("m->cp[{i}] = {text};"));
    }
    function(
        &mut o,
        "FMU_INTERNAL void fmu_model_parameters(ModelData *m) {\n",
        PROLOGUE,
        &g,
        &body,
        "",
    );

    // Initial: the parameters above, then calculated starts.
    let mut body = Body::new(roll);
    body.push("fmu_model_parameters(m);".to_string());
    for (i, v) in vars.iter().enumerate() {
        if v.kind != VarKind::Parameter && an.start[i] == Start::Calculated {
            if let Some(e) = &v.start {
                g.assign(&mut body, VarId(i), e, Ctx::Direct);
            }
        }
    }
    function(
        &mut o,
        "FMU_INTERNAL void fmu_model_initial(ModelData *m) {\n",
        PROLOGUE,
        &g,
        &body,
        "",
    );

    // Eval: assignments then derivatives.
    let mut body = Body::new(roll);
    for a in &model.assignments {
        g.assign(&mut body, a.target, &a.value, Ctx::Continuous);
    }
    for (j, s) in an.states.iter().enumerate() {
        let d = &model.derivatives[an.derivative_of_state[j]];
        g.sums_before(&[&d.value], Ctx::Continuous, &mut body);
        body.push(format!(
            "DX[{j}] = {}; /* der({}) */",
            g.real(&d.value, Ctx::Continuous),
            comment(&vars[s.0].name)
        ));
        g.end_statement();
    }
    function(
        &mut o,
        "FMU_INTERNAL void fmu_model_eval(ModelData *m) {\n",
        PROLOGUE,
        &g,
        &body,
        "",
    );

    // Relations: indicators and current values.
    function(
        &mut o,
        "FMU_INTERNAL void fmu_model_relations(const ModelData *m, double *g, int *now) {\n",
        RELATIONS_PROLOGUE,
        &g,
        &relations,
        "",
    );

    // Relation k alone (the body above, dispatched on k), for locating
    // events: the same statement computes the same bits.
    o.push_str(
        "FMU_INTERNAL void fmu_model_relation(const ModelData *m, int k, double *g, int *now) {\n",
    );
    o.push_str(RELATIONS_PROLOGUE);
    o.push_str("    (void)k;\n");
    if one_per_relation && !an.relations.is_empty() {
        let mut tables = 0;
        if roll {
            crate::roll::emit_dispatch(&relations.statements, "k", "    ", &mut tables, &mut o);
        } else {
            o.push_str("    switch (k) {\n");
            for (k, st) in relations.statements.iter().enumerate() {
                let _ = writeln!(o, "    case {k}: {{ {st} return; }}");
            }
            o.push_str("    default:\n        break;\n    }\n");
        }
    }
    o.push_str("}\n\n");

    // Time events: the threshold of relation k (HUGE_VAL if it is none).
    o.push_str("FMU_INTERNAL double fmu_model_time_event(const ModelData *m, int k) {\n");
    o.push_str(
        RELATIONS_PROLOGUE
            .replace("(void)g; (void)now;", "")
            .as_str(),
    );
    if !time_events.is_empty() {
        o.push_str("    switch (k) {\n");
        for (k, e) in &time_events {
            let _ = writeln!(o, "    case {k}: return {};", g.real(e, Ctx::Continuous));
        }
        o.push_str("    default:\n        break;\n    }\n");
    } else {
        o.push_str("    (void)k;\n");
    }
    o.push_str("    return HUGE_VAL;\n}\n\n");

    // When equations.
    let mut conditions = Body::new(roll);
    let mut fire = Body::new(roll);
    if n_cond > 0 {
        let mut j = 0;
        for w in &model.whens {
            for br in &w.branches {
                g.sums_before(&[&br.condition], Ctx::Continuous, &mut conditions);
                conditions.push(format!(
                    "c[{j}] = {};",
                    g.expr(&br.condition, Ctx::Continuous).0
                ));
                g.end_statement();
                j += 1;
            }
        }
        // One statement per when equation: its if / else-if chain.
        let mut j = 0;
        for w in &model.whens {
            let mut chain = String::new();
            for (bi, br) in w.branches.iter().enumerate() {
                let kw = if bi == 0 { "if" } else { " else if" };
                let _ = writeln!(chain, "{kw} (c[{j}] && !m->cond[{j}]) {{");
                let mut inner = Body::new(roll);
                for a in &br.assignments {
                    g.assign(&mut inner, a.target, &a.value, Ctx::Direct);
                }
                for st in &inner.statements {
                    for line in st.lines() {
                        let _ = writeln!(chain, "    {line}");
                    }
                }
                chain.push('}');
                j += 1;
            }
            fire.push(chain);
        }
    }
    let mut tail = String::new();
    if n_cond > 0 {
        let _ = writeln!(
            tail,
            "    {{ int j; for (j = 0; j < {n_cond}; j++) if (c[j] != m->cond[j]) changed++; }}"
        );
        tail.push_str("    if (allow_fire) {\n");
        fire.emit("        ", &mut tail);
        tail.push_str("    }\n");
        let _ = writeln!(
            tail,
            "    {{ int j; for (j = 0; j < {n_cond}; j++) m->cond[j] = c[j]; }}"
        );
    }
    tail.push_str("    return changed;\n");
    let mut prologue = String::from(PROLOGUE);
    prologue.push_str("    int changed = 0;\n    (void)allow_fire;\n");
    if n_cond > 0 {
        let _ = writeln!(prologue, "    int c[{n_cond}];");
    }
    function(
        &mut o,
        "FMU_INTERNAL int fmu_model_whens(ModelData *m, int allow_fire) {\n",
        &prologue,
        &g,
        &conditions,
        &tail,
    );
    o.truncate(o.trim_end().len());
    o.push('\n');
    o
}

/// If `lhs op rhs` is a time event, its threshold `e` and whether the
/// relation is true before it (`time < e`) or after it (`time >= e`): a
/// comparison of `time` with an expression of literals, parameters and
/// discrete variables (their `pre` values included) that changes *at* `e`,
/// i.e. `time >= e`, `time < e`, `e <= time`, `e > time`. (`time > e` changes
/// just after `e`; it stays a located event.) Sums are left out: the
/// threshold is written as one expression.
fn time_event_threshold(
    model: &Model,
    op: CompareOp,
    lhs: &Expr,
    rhs: &Expr,
) -> Option<(Expr, bool)> {
    let (e, before) = match (lhs, rhs, op) {
        (Expr::Time, e, CompareOp::Ge) | (e, Expr::Time, CompareOp::Le) => (e, false),
        (Expr::Time, e, CompareOp::Lt) | (e, Expr::Time, CompareOp::Gt) => (e, true),
        _ => return None,
    };
    fn known(model: &Model, e: &Expr) -> bool {
        let mut ok = true;
        e.for_each_var(&mut |v| {
            ok &= matches!(
                model.variables[v.0].kind,
                VarKind::Parameter | VarKind::Discrete
            )
        });
        fn no_time_or_sum(e: &Expr) -> bool {
            match e {
                Expr::Time | Expr::Sum(_) => false,
                Expr::Real(_) | Expr::Boolean(_) | Expr::Var(_) | Expr::Pre(_) => true,
                Expr::Neg(a) | Expr::Not(a) => no_time_or_sum(a),
                Expr::Binary(_, a, b) | Expr::Compare(_, a, b) => {
                    no_time_or_sum(a) && no_time_or_sum(b)
                }
                Expr::Call(_, args) => args.iter().all(no_time_or_sum),
                Expr::If(c, a, b) => no_time_or_sum(c) && no_time_or_sum(a) && no_time_or_sum(b),
            }
        }
        ok && no_time_or_sum(e)
    }
    known(model, e).then(|| (e.clone(), before))
}

fn as_f64(v: Value) -> f64 {
    match v {
        Value::Real(x) => x,
        Value::Boolean(b) => f64::from(u8::from(b)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doubles_round_trip_as_c_literals() {
        assert_eq!(c_double(1.0), "1.0");
        assert_eq!(c_double(0.14), "0.14");
        assert_eq!(c_double(-2.5), "(-2.5)");
        assert_eq!(c_double(1e-10), "1e-10");
        assert_eq!(c_double(f64::INFINITY), "HUGE_VAL");
    }

    #[test]
    fn strings_are_escaped_for_c() {
        assert_eq!(c_string("a\"b\\c"), "\"a\\\"b\\\\c\"");
        assert_eq!(c_string("é"), "\"\\303\\251\"");
        assert_eq!(c_string("x??=y"), "\"x\\?\\?=y\"");
    }
}
