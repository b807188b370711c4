//! Generation of `model.c`: the model's equations as straight-line C against
//! the interface in `c/fmu_runtime.h`.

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
    /// text: computed once in `fmu_model_initial` into `CP[i]` instead of at
    /// every right-hand side evaluation (parameters cannot change after
    /// initialisation; the same operations give the same bits).
    hoisted: HashMap<String, usize>,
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
            Expr::Call(_, args) => args.iter().for_each(|a| self.collect_hoisted(a)),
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
        self.an
            .relations
            .iter()
            .position(|r| r.op == op && r.lhs == *a && r.rhs == *b)
    }

    fn assign(&self, out: &mut String, indent: &str, target: VarId, value: &Expr, ctx: Ctx) {
        let v = &self.model.variables[target.0];
        let lhs = self.var_ref(target, false);
        let rhs = match v.ty {
            ScalarType::Real => self.real(value, ctx),
            ScalarType::Boolean => self.expr(value, ctx).0,
            ScalarType::Integer => format!("(int)lround({})", self.real(value, ctx)),
        };
        let _ = writeln!(out, "{indent}{lhs} = {rhs}; /* {} */", comment(&v.name));
    }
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

/// Generate `model.c` (with [`GUID_PLACEHOLDER`] for the GUID).
pub(crate) fn model_c(model: &Model, an: &Analysis) -> String {
    let mut g = Gen {
        model,
        an,
        hoisted: HashMap::new(),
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
    let n_cond: usize = model.whens.iter().map(|w| w.branches.len()).sum();
    let _ = writeln!(
        o,
        "\nFMU_INTERNAL const ModelInfo fmu_model_info = {{\n    {}, {},\n    {}, {}, {},\n    {n_states}, {}, {n_cond}, {},\n    {}, {}, {},\n    {t_real_set}, {t_bool_set}, {t_int_set},\n    {t_real_names}, {t_bool_names}, {t_int_names},\n    {t_disc_real}, {t_disc_bool}, {t_disc_int},\n    {t_rel_quiet}\n}};\n",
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
    );

    // Defaults: literal start values.
    o.push_str("FMU_INTERNAL void fmu_model_defaults(ModelData *m) {\n");
    o.push_str(PROLOGUE);
    for (i, v) in vars.iter().enumerate() {
        if let Start::Exact(val) = an.start[i] {
            let lit = match (v.ty, val) {
                (ScalarType::Real, val) => c_double(as_f64(val)),
                (ScalarType::Boolean, Value::Boolean(b)) => u8::from(b).to_string(),
                (ScalarType::Boolean, Value::Real(x)) => u8::from(x != 0.0).to_string(),
                (ScalarType::Integer, val) => format!("{}", as_f64(val).round() as i64),
            };
            let _ = writeln!(
                o,
                "    {} = {lit}; /* {} */",
                g.var_ref(VarId(i), false),
                comment(&v.name)
            );
        }
    }
    o.push_str("}\n\n");

    // Initial: calculated parameters, then calculated starts.
    o.push_str("FMU_INTERNAL void fmu_model_initial(ModelData *m) {\n");
    o.push_str(PROLOGUE);
    for p in &an.calculated_parameters {
        if let Some(e) = &vars[p.0].start {
            g.assign(&mut o, "    ", *p, e, Ctx::Direct);
        }
    }
    for (i, text) in &hoisted {
        let _ = writeln!(o, "    m->cp[{i}] = {text};");
    }
    for (i, v) in vars.iter().enumerate() {
        if v.kind != VarKind::Parameter && an.start[i] == Start::Calculated {
            if let Some(e) = &v.start {
                g.assign(&mut o, "    ", VarId(i), e, Ctx::Direct);
            }
        }
    }
    o.push_str("}\n\n");

    // Eval: assignments then derivatives.
    o.push_str("FMU_INTERNAL void fmu_model_eval(ModelData *m) {\n");
    o.push_str(PROLOGUE);
    for a in &model.assignments {
        g.assign(&mut o, "    ", a.target, &a.value, Ctx::Continuous);
    }
    for (j, s) in an.states.iter().enumerate() {
        let d = &model.derivatives[an.derivative_of_state[j]];
        let _ = writeln!(
            o,
            "    DX[{j}] = {}; /* der({}) */",
            g.real(&d.value, Ctx::Continuous),
            comment(&vars[s.0].name)
        );
    }
    o.push_str("}\n\n");

    // Relations: indicators and current values.
    o.push_str(
        "FMU_INTERNAL void fmu_model_relations(const ModelData *m, double *g, int *now) {\n",
    );
    o.push_str(
        "    const double *R = m->r;\n    const int *B = m->b;\n    const int *I = m->i;\n    const double *PR = m->pre_r;\n    const int *PB = m->pre_b;\n    const int *PI = m->pre_i;\n    const int *REL = m->rel;\n    const double *CP = m->cp;\n    const double T = m->time;\n    (void)R; (void)B; (void)I; (void)PR; (void)PB; (void)PI; (void)REL; (void)CP; (void)T; (void)g; (void)now;\n",
    );
    for (k, r) in an.relations.iter().enumerate() {
        let (l, rr) = g.operands(&r.lhs, &r.rhs, Ctx::Continuous);
        let _ = writeln!(
            o,
            "    {{ const double l = {l}, r = {rr}; g[{k}] = l - r; now[{k}] = l {} r; }}",
            c_op(r.op)
        );
    }
    o.push_str("}\n\n");

    // When equations.
    o.push_str("FMU_INTERNAL int fmu_model_whens(ModelData *m, int allow_fire) {\n");
    o.push_str(PROLOGUE);
    o.push_str("    int changed = 0;\n    (void)allow_fire;\n");
    if n_cond > 0 {
        let _ = writeln!(o, "    int c[{n_cond}];");
        let mut j = 0;
        for w in &model.whens {
            for br in &w.branches {
                let _ = writeln!(
                    o,
                    "    c[{j}] = {};",
                    g.expr(&br.condition, Ctx::Continuous).0
                );
                j += 1;
            }
        }
        let _ = writeln!(
            o,
            "    {{ int j; for (j = 0; j < {n_cond}; j++) if (c[j] != m->cond[j]) changed++; }}"
        );
        o.push_str("    if (allow_fire) {\n");
        let mut j = 0;
        for w in &model.whens {
            for (bi, br) in w.branches.iter().enumerate() {
                let kw = if bi == 0 { "        if" } else { " else if" };
                let _ = writeln!(o, "{kw} (c[{j}] && !m->cond[{j}]) {{");
                for a in &br.assignments {
                    g.assign(&mut o, "            ", a.target, &a.value, Ctx::Direct);
                }
                o.push_str("        }");
                j += 1;
            }
            o.push('\n');
        }
        o.push_str("    }\n");
        let _ = writeln!(
            o,
            "    {{ int j; for (j = 0; j < {n_cond}; j++) m->cond[j] = c[j]; }}"
        );
    }
    o.push_str("    return changed;\n}\n");
    o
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
