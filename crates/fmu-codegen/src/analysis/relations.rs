//! The relations of a model (`lhs op rhs` in continuous-time code and
//! `when` conditions, the kinks of `min`/`max`/`abs`): they become the
//! event indicators; and which of their changes need no event.

use std::collections::HashMap;
use std::hash::{Hash, Hasher};

use crate::ir::{BinaryOp, CompareOp, Expr, Function, Model};

/// A relation `lhs op rhs` found in a continuous-time expression or a when
/// condition; its index is the event-indicator index.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Relation {
    pub op: CompareOp,
    pub lhs: Expr,
    pub rhs: Expr,
}

/// The relations of a model with a structural index, so that finding the
/// indicator of `lhs op rhs` costs O(size of the expression), not a scan
/// over every relation (a 10,000-TCL feeder has 20,000).
#[derive(Debug, Default)]
pub(crate) struct Relations {
    pub list: Vec<Relation>,
    buckets: HashMap<u64, Vec<usize>>,
}

impl Relations {
    fn key(op: CompareOp, lhs: &Expr, rhs: &Expr) -> u64 {
        let mut h = std::collections::hash_map::DefaultHasher::new();
        op.hash(&mut h);
        hash_expr(lhs, &mut h);
        hash_expr(rhs, &mut h);
        h.finish()
    }

    /// Index of the first relation equal to `lhs op rhs` (`==` on `Expr`).
    pub fn find(&self, op: CompareOp, lhs: &Expr, rhs: &Expr) -> Option<usize> {
        self.buckets
            .get(&Self::key(op, lhs, rhs))?
            .iter()
            .copied()
            .find(|&k| {
                let r = &self.list[k];
                r.op == op && r.lhs == *lhs && r.rhs == *rhs
            })
    }

    /// Appends `r` unless an equal relation is already listed.
    fn insert(&mut self, r: Relation) {
        if self.find(r.op, &r.lhs, &r.rhs).is_some() {
            return;
        }
        let key = Self::key(r.op, &r.lhs, &r.rhs);
        self.buckets.entry(key).or_default().push(self.list.len());
        self.list.push(r);
    }

    pub fn len(&self) -> usize {
        self.list.len()
    }

    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    pub fn iter(&self) -> std::slice::Iter<'_, Relation> {
        self.list.iter()
    }
}

/// A hash consistent with `==` on [`Expr`] (`0.0` and `-0.0` hash alike;
/// NaN never compares equal, so its bits do not matter).
fn hash_expr(e: &Expr, h: &mut impl Hasher) {
    std::mem::discriminant(e).hash(h);
    match e {
        Expr::Real(x) => (if *x == 0.0 { 0 } else { x.to_bits() }).hash(h),
        Expr::Boolean(b) => b.hash(h),
        Expr::Var(v) | Expr::Pre(v) => v.hash(h),
        Expr::Time => {}
        Expr::Neg(a) | Expr::Not(a) => hash_expr(a, h),
        Expr::Binary(op, a, b) => {
            op.hash(h);
            hash_expr(a, h);
            hash_expr(b, h);
        }
        Expr::Compare(op, a, b) => {
            op.hash(h);
            hash_expr(a, h);
            hash_expr(b, h);
        }
        Expr::Call(f, args) => {
            f.hash(h);
            args.iter().for_each(|a| hash_expr(a, h));
        }
        Expr::Sum(args) => args.iter().for_each(|a| hash_expr(a, h)),
        Expr::If(c, a, b) => {
            hash_expr(c, h);
            hash_expr(a, h);
            hash_expr(b, h);
        }
    }
}

/// A true -> false change of the relation cannot make any `when` condition
/// rise and the relation is read by no continuous-time code.
pub(crate) const QUIET_FALL: u8 = 1;
/// Same for a false -> true change.
pub(crate) const QUIET_RISE: u8 = 2;

/// Which value changes of each relation need no event (see [`QUIET_FALL`],
/// [`QUIET_RISE`]).
///
/// A relation read by continuous-time code (an assignment, a derivative or
/// the operands of a relation) always needs one: the equations change with
/// it. A relation read only by `when` conditions needs one only in the
/// direction that can make a condition rise: where it occurs with positive
/// polarity (under an even number of `not`, through `and`/`or` and the
/// branches of `if`) a true -> false change can only make conditions fall;
/// with negative polarity the same holds for false -> true. Any other
/// occurrence (inside an `if` condition, a comparison of Booleans, a
/// `min`/`max`/`abs` kink) counts as both. Because each such change is
/// monotone in the harmless direction, no condition can become true at any
/// time while only such changes happen, whatever their order: the runtime
/// then updates the frozen value at the end of the step instead of locating
/// the change and restarting the integrator.
pub(super) fn quiet_changes(model: &Model, relations: &Relations) -> Vec<u8> {
    let n = relations.len();
    let index = |op: CompareOp, a: &Expr, b: &Expr| relations.find(op, a, b);
    // used[k]: read by continuous-time code; pos/neg: polarities in conditions.
    let mut used = vec![false; n];
    let mut pos = vec![false; n];
    let mut neg = vec![false; n];
    fn continuous(
        e: &Expr,
        index: &dyn Fn(CompareOp, &Expr, &Expr) -> Option<usize>,
        used: &mut [bool],
    ) {
        match e {
            Expr::Real(_) | Expr::Boolean(_) | Expr::Time | Expr::Var(_) | Expr::Pre(_) => {}
            Expr::Neg(a) | Expr::Not(a) => continuous(a, index, used),
            Expr::Binary(_, a, b) => {
                continuous(a, index, used);
                continuous(b, index, used);
            }
            Expr::Compare(op, a, b) => {
                if let Some(k) = index(*op, a, b) {
                    used[k] = true;
                }
                continuous(a, index, used);
                continuous(b, index, used);
            }
            Expr::Call(f, args) => {
                if let Some(r) = kink_relation(*f, args) {
                    if let Some(k) = index(r.op, &r.lhs, &r.rhs) {
                        used[k] = true;
                    }
                }
                args.iter().for_each(|a| continuous(a, index, used));
            }
            Expr::Sum(args) => args.iter().for_each(|a| continuous(a, index, used)),
            Expr::If(c, a, b) => {
                continuous(c, index, used);
                continuous(a, index, used);
                continuous(b, index, used);
            }
        }
    }
    /// `pol`: Some(true) positive, Some(false) negative, None both.
    fn condition(
        e: &Expr,
        pol: Option<bool>,
        index: &dyn Fn(CompareOp, &Expr, &Expr) -> Option<usize>,
        pos: &mut [bool],
        neg: &mut [bool],
    ) {
        match e {
            Expr::Real(_) | Expr::Boolean(_) | Expr::Time | Expr::Var(_) | Expr::Pre(_) => {}
            Expr::Not(a) => condition(a, pol.map(|p| !p), index, pos, neg),
            Expr::Binary(BinaryOp::And | BinaryOp::Or, a, b) => {
                condition(a, pol, index, pos, neg);
                condition(b, pol, index, pos, neg);
            }
            Expr::Neg(a) => condition(a, None, index, pos, neg),
            Expr::Binary(_, a, b) => {
                condition(a, None, index, pos, neg);
                condition(b, None, index, pos, neg);
            }
            Expr::Compare(op, a, b) => {
                if let Some(k) = index(*op, a, b) {
                    pos[k] |= pol != Some(false);
                    neg[k] |= pol != Some(true);
                }
                condition(a, None, index, pos, neg);
                condition(b, None, index, pos, neg);
            }
            Expr::Call(f, args) => {
                if let Some(r) = kink_relation(*f, args) {
                    if let Some(k) = index(r.op, &r.lhs, &r.rhs) {
                        pos[k] = true;
                        neg[k] = true;
                    }
                }
                args.iter()
                    .for_each(|a| condition(a, None, index, pos, neg));
            }
            Expr::Sum(args) => args
                .iter()
                .for_each(|a| condition(a, None, index, pos, neg)),
            Expr::If(c, a, b) => {
                condition(c, None, index, pos, neg);
                condition(a, pol, index, pos, neg);
                condition(b, pol, index, pos, neg);
            }
        }
    }
    for e in model
        .assignments
        .iter()
        .map(|a| &a.value)
        .chain(model.derivatives.iter().map(|d| &d.value))
    {
        continuous(e, &index, &mut used);
    }
    for r in relations.iter() {
        continuous(&r.lhs, &index, &mut used);
        continuous(&r.rhs, &index, &mut used);
    }
    for br in model.whens.iter().flat_map(|w| &w.branches) {
        condition(&br.condition, Some(true), &index, &mut pos, &mut neg);
    }
    (0..n)
        .map(|k| {
            if used[k] {
                0
            } else {
                (if neg[k] { 0 } else { QUIET_FALL }) | (if pos[k] { 0 } else { QUIET_RISE })
            }
        })
        .collect()
}

/// Relations in evaluation order (inner relations first), deduplicated.
pub(super) fn collect_relations(e: &Expr, out: &mut Relations) {
    match e {
        Expr::Real(_) | Expr::Boolean(_) | Expr::Time | Expr::Var(_) | Expr::Pre(_) => {}
        Expr::Neg(a) | Expr::Not(a) => collect_relations(a, out),
        Expr::Binary(_, a, b) => {
            collect_relations(a, out);
            collect_relations(b, out);
        }
        Expr::Compare(op, a, b) => {
            collect_relations(a, out);
            collect_relations(b, out);
            out.insert(Relation {
                op: *op,
                lhs: (**a).clone(),
                rhs: (**b).clone(),
            });
        }
        Expr::Call(f, args) => {
            args.iter().for_each(|a| collect_relations(a, out));
            if let Some(r) = kink_relation(*f, args) {
                out.insert(r);
            }
        }
        Expr::Sum(args) => args.iter().for_each(|a| collect_relations(a, out)),
        Expr::If(c, a, b) => {
            collect_relations(c, out);
            collect_relations(a, out);
            collect_relations(b, out);
        }
    }
}

/// The relation that selects the branch of `min`, `max` or `abs` in
/// continuous-time code: `min(a, b) = if a < b then a else b`,
/// `max(a, b) = if a > b then a else b`, `abs(x) = if x < 0 then -x else x`.
/// Their kinks become events so the integrator never steps across a
/// discontinuous derivative (which its error estimate does not see well).
pub(crate) fn kink_relation(f: Function, args: &[Expr]) -> Option<Relation> {
    let (op, lhs, rhs) = match (f, args) {
        (Function::Min, [a, b]) => (CompareOp::Lt, a.clone(), b.clone()),
        (Function::Max, [a, b]) => (CompareOp::Gt, a.clone(), b.clone()),
        (Function::Abs, [x]) => (CompareOp::Lt, x.clone(), Expr::Real(0.0)),
        _ => return None,
    };
    Some(Relation { op, lhs, rhs })
}
