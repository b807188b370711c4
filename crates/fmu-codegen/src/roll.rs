//! Loop rolling of the generated straight-line C.
//!
//! The equations of an array of components come out of the front end as n
//! copies that differ only in their value references (`R[6021] = R[0];`,
//! `R[6031] = R[0];`, ...). Emitted one by one, a 10,000-TCL feeder is some
//! 300,000 lines in a handful of functions, which the C compiler optimises in
//! superlinear time (2.5 minutes at `-O3` for 2,000 TCLs) and which thrash
//! the instruction cache at run time. This module turns every run of
//! statements that repeat with a period of up to [`MAX_PERIOD`] statements
//! into a loop over the repetitions:
//!
//! * a statement's *template* is its text with comments removed and every
//!   number replaced by a hole; statements repeat when their templates are
//!   equal;
//! * a hole whose values are equal in every repetition stays as written, an
//!   array subscript that grows by a constant stride becomes
//!   `base + stride * k_`, any other hole reads a `static const` table.
//!
//! Each repetition executes exactly the statement it replaces (same
//! operations on the same operands, in the same order), so results do not
//! change by a single bit; only the code gets shorter.

use std::collections::hash_map::DefaultHasher;
use std::fmt::Write as _;
use std::hash::{Hash, Hasher};

/// Longest repeating block that is recognised, in statements (one TCL has
/// about a dozen parameters with literal defaults).
pub(crate) const MAX_PERIOD: usize = 32;

/// Fewer repetitions than this stay straight-line code.
pub(crate) const MIN_REPETITIONS: usize = 4;

/// Marks a hole in a template: an array subscript, an integer literal or a
/// floating-point literal (different classes never match).
const HOLE_INDEX: char = '\u{1}';
const HOLE_INT: char = '\u{2}';
const HOLE_FLOAT: char = '\u{3}';

/// A statement split into its template and the texts of its holes.
struct Split {
    template: String,
    hash: u64,
    holes: Vec<String>,
    /// The first comment of the statement (a variable name), for the
    /// comment of a loop.
    comment: Option<String>,
}

fn split(text: &str) -> Split {
    let b = text.as_bytes();
    let mut template = String::with_capacity(text.len());
    let mut holes = Vec::new();
    let mut comment = None;
    let mut i = 0;
    let mut last_significant = b' ';
    while i < b.len() {
        let c = b[i];
        if c == b'/' && b.get(i + 1) == Some(&b'*') {
            let end = text[i + 2..].find("*/").map_or(b.len(), |e| i + 2 + e + 2);
            if comment.is_none() {
                comment = Some(
                    text[i + 2..end.saturating_sub(2).max(i + 2)]
                        .trim()
                        .to_string(),
                );
            }
            // the space before a trailing comment goes with it
            while template.ends_with(' ') && text[end..].trim().is_empty() {
                template.pop();
            }
            i = end;
            continue;
        }
        if c == b'"' {
            // string literal: copied verbatim (no holes inside)
            let start = i;
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i = (i + 1).min(b.len());
            template.push_str(&text[start..i]);
            last_significant = b'"';
            continue;
        }
        if c.is_ascii_alphabetic() || c == b'_' {
            let start = i;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                i += 1;
            }
            template.push_str(&text[start..i]);
            last_significant = b'a';
            continue;
        }
        if c.is_ascii_digit() || (c == b'.' && b.get(i + 1).is_some_and(u8::is_ascii_digit)) {
            let start = i;
            while i < b.len() {
                let d = b[i];
                let exponent_sign =
                    (d == b'+' || d == b'-') && matches!(b[i - 1], b'e' | b'E') && i > start;
                if d.is_ascii_alphanumeric() || d == b'.' || d == b'_' || exponent_sign {
                    i += 1;
                } else {
                    break;
                }
            }
            let number = &text[start..i];
            let next = b[i..].iter().copied().find(|x| !x.is_ascii_whitespace());
            let marker = if last_significant == b'[' && next == Some(b']') {
                HOLE_INDEX
            } else if number.bytes().all(|x| x.is_ascii_digit()) {
                HOLE_INT
            } else {
                HOLE_FLOAT
            };
            template.push(marker);
            holes.push(number.to_string());
            last_significant = b'0';
            continue;
        }
        if !c.is_ascii_whitespace() {
            last_significant = c;
        }
        // copy one UTF-8 character (the generated code is ASCII outside
        // comments, but stay correct for any text)
        let len = text[i..].chars().next().map_or(1, char::len_utf8);
        template.push_str(&text[i..i + len]);
        i += len;
    }
    let mut h = DefaultHasher::new();
    template.hash(&mut h);
    Split {
        hash: h.finish(),
        template,
        holes,
        comment,
    }
}

/// One piece of rolled code: a statement as it is, or `reps` repetitions of
/// the `period` statements from `start`.
enum Unit {
    Single(usize),
    Loop {
        start: usize,
        period: usize,
        reps: usize,
    },
}

/// Greedy cover of the statements by loops: at each position the period
/// with the longest coverage (ties: the shortest period).
fn plan(splits: &[Split]) -> Vec<Unit> {
    let same = |a: usize, b: usize| {
        splits[a].hash == splits[b].hash && splits[a].template == splits[b].template
    };
    let m = splits.len();
    let mut units = Vec::new();
    let mut i = 0;
    while i < m {
        let mut best = (0usize, 0usize); // (period, repetitions)
        for p in 1..=MAX_PERIOD.min((m - i) / MIN_REPETITIONS) {
            let mut reps = 1;
            while i + (reps + 1) * p <= m && (0..p).all(|q| same(i + q, i + reps * p + q)) {
                reps += 1;
            }
            if reps >= MIN_REPETITIONS && reps * p > best.0 * best.1 {
                best = (p, reps);
            }
        }
        let (period, reps) = best;
        if reps == 0 {
            units.push(Unit::Single(i));
            i += 1;
        } else {
            units.push(Unit::Loop {
                start: i,
                period,
                reps,
            });
            i += period * reps;
        }
    }
    units
}

/// Emits `statements` (each one or more complete C statements, without
/// indentation) at `indent`, rolling repeated runs into loops. `tables`
/// numbers the tables of one function so their names stay unique.
pub(crate) fn emit(statements: &[String], indent: &str, tables: &mut usize, out: &mut String) {
    let splits: Vec<Split> = statements.iter().map(|s| split(s)).collect();
    for unit in plan(&splits) {
        match unit {
            Unit::Single(i) => push_indented(out, indent, &statements[i]),
            Unit::Loop {
                start,
                period,
                reps,
            } => {
                let run = &splits[start..start + period * reps];
                let (decls, bodies) = loop_parts(run, period, reps, indent, tables);
                let first = run.first().and_then(|s| s.comment.as_deref());
                let last = run[(reps - 1) * period..]
                    .first()
                    .and_then(|s| s.comment.as_deref());
                match (first, last) {
                    (Some(a), Some(b)) => {
                        let _ = writeln!(out, "{indent}{{ /* {a} ... {b} */");
                    }
                    _ => {
                        let _ = writeln!(out, "{indent}{{");
                    }
                }
                out.push_str(&decls);
                let _ = writeln!(out, "{indent}    int k_;");
                let _ = writeln!(out, "{indent}    for (k_ = 0; k_ < {reps}; k_++) {{");
                for body in bodies {
                    push_indented(out, &format!("{indent}        "), &body);
                }
                let _ = writeln!(out, "{indent}    }}");
                let _ = writeln!(out, "{indent}}}");
            }
        }
    }
}

/// Like [`emit`], but executes only statement number `index` (a C
/// expression): a `switch` for the statements that stay single, and for a
/// rolled run the one repetition and statement of the loop body that
/// `index` falls on, with the same text the loop executes.
pub(crate) fn emit_dispatch(
    statements: &[String],
    index: &str,
    indent: &str,
    tables: &mut usize,
    out: &mut String,
) {
    let splits: Vec<Split> = statements.iter().map(|s| split(s)).collect();
    let units = plan(&splits);
    let singles: Vec<usize> = units
        .iter()
        .filter_map(|u| match u {
            Unit::Single(i) => Some(*i),
            Unit::Loop { .. } => None,
        })
        .collect();
    if !singles.is_empty() {
        let _ = writeln!(out, "{indent}switch ({index}) {{");
        for i in singles {
            let _ = writeln!(out, "{indent}case {i}: {{");
            push_indented(out, &format!("{indent}    "), &statements[i]);
            let _ = writeln!(out, "{indent}    return;");
            let _ = writeln!(out, "{indent}}}");
        }
        let _ = writeln!(out, "{indent}default:\n{indent}    break;\n{indent}}}");
    }
    for unit in units {
        let Unit::Loop {
            start,
            period,
            reps,
        } = unit
        else {
            continue;
        };
        let run = &splits[start..start + period * reps];
        let (decls, bodies) = loop_parts(run, period, reps, indent, tables);
        let end = start + period * reps;
        let _ = writeln!(out, "{indent}if ({index} >= {start} && {index} < {end}) {{");
        out.push_str(&decls);
        let _ = writeln!(
            out,
            "{indent}    const int k_ = ({index} - {start}) / {period};"
        );
        let _ = writeln!(
            out,
            "{indent}    switch (({index} - {start}) % {period}) {{"
        );
        for (q, body) in bodies.iter().enumerate() {
            let _ = writeln!(out, "{indent}    case {q}: {{");
            push_indented(out, &format!("{indent}        "), body);
            let _ = writeln!(out, "{indent}        break;");
            let _ = writeln!(out, "{indent}    }}");
        }
        let _ = writeln!(
            out,
            "{indent}    default:\n{indent}        break;\n{indent}    }}"
        );
        let _ = writeln!(out, "{indent}    return;");
        let _ = writeln!(out, "{indent}}}");
    }
}

fn push_indented(out: &mut String, indent: &str, text: &str) {
    for line in text.lines() {
        out.push_str(indent);
        out.push_str(line);
        out.push('\n');
    }
}

/// The table declarations (at `indent` + 4) and the body text of each of
/// the `period` statements of a loop over `reps` repetitions of `run`, in
/// terms of the repetition `k_`.
fn loop_parts(
    run: &[Split],
    period: usize,
    reps: usize,
    indent: &str,
    tables: &mut usize,
) -> (String, Vec<String>) {
    let mut decls = String::new();
    let mut bodies = Vec::with_capacity(period);
    for q in 0..period {
        let first = &run[q];
        let mut text = String::new();
        let mut hole = 0;
        for ch in first.template.chars() {
            if !matches!(ch, HOLE_INDEX | HOLE_INT | HOLE_FLOAT) {
                text.push(ch);
                continue;
            }
            let values: Vec<&str> = (0..reps)
                .map(|r| run[r * period + q].holes[hole].as_str())
                .collect();
            hole += 1;
            if values.iter().all(|v| *v == values[0]) {
                text.push_str(values[0]);
                continue;
            }
            if ch == HOLE_INDEX {
                if let Some(expr) = progression(&values) {
                    text.push_str(&expr);
                    continue;
                }
            }
            let (ty, name) = match ch {
                HOLE_FLOAT => ("double", format!("L{}_", *tables)),
                _ => ("int", format!("T{}_", *tables)),
            };
            *tables += 1;
            let _ = writeln!(decls, "{indent}    static const {ty} {name}[{reps}] = {{");
            for chunk in values.chunks(8) {
                let _ = writeln!(decls, "{indent}        {},", chunk.join(", "));
            }
            let _ = writeln!(decls, "{indent}    }};");
            let _ = write!(text, "{name}[k_]");
        }
        bodies.push(text);
    }
    (decls, bodies)
}

/// `base + stride * k_` if the subscripts grow by a constant stride.
fn progression(values: &[&str]) -> Option<String> {
    let v: Vec<i64> = values
        .iter()
        .map(|s| s.parse().ok())
        .collect::<Option<_>>()?;
    let stride = v[1].checked_sub(v[0])?;
    if v.windows(2).any(|w| w[1].checked_sub(w[0]) != Some(stride)) {
        return None;
    }
    let term = match stride {
        1 => "k_".to_string(),
        s if s < 0 => format!("{} * k_", -s),
        s => format!("{s} * k_"),
    };
    Some(match (v[0], stride < 0) {
        (0, false) => term,
        (base, false) => format!("{base} + {term}"),
        (base, true) => format!("{base} - {term}"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rolled(statements: &[&str]) -> String {
        let s: Vec<String> = statements.iter().map(|s| s.to_string()).collect();
        let mut out = String::new();
        let mut tables = 0;
        emit(&s, "", &mut tables, &mut out);
        out
    }

    #[test]
    fn templates_replace_numbers_and_drop_comments() {
        let s = split("R[12] = (R[3] * 2.5e-3) + 7; /* tcl[3].P */");
        assert_eq!(s.holes, vec!["12", "3", "2.5e-3", "7"]);
        assert_eq!(s.template, "R[\u{1}] = (R[\u{1}] * \u{3}) + \u{2};");
        assert_eq!(s.comment.as_deref(), Some("tcl[3].P"));
        // identifiers with digits are not holes
        assert_eq!(split("a21 = x1;").holes, Vec::<String>::new());
    }

    #[test]
    fn strided_subscripts_become_a_loop_and_irregular_values_a_table() {
        let stmts: Vec<String> = (0..5)
            .map(|i| {
                format!(
                    "R[{}] = R[0] * {:?}; /* x{} */",
                    10 + 3 * i,
                    [1.5, 2.0, 0.25, 3.0, 9.0][i],
                    i
                )
            })
            .collect();
        let refs: Vec<&str> = stmts.iter().map(String::as_str).collect();
        let out = rolled(&refs);
        assert!(out.contains("for (k_ = 0; k_ < 5; k_++)"), "{out}");
        assert!(out.contains("R[10 + 3 * k_] = R[0] * L0_[k_];"), "{out}");
        assert!(out.contains("1.5, 2.0, 0.25, 3.0, 9.0"), "{out}");
        assert!(out.contains("/* x0 ... x4 */"), "{out}");
    }

    #[test]
    fn alternating_statements_roll_with_period_two() {
        let mut stmts = Vec::new();
        for i in 0..6 {
            stmts.push(format!("g[{}] = R[{}] - 1.0;", 2 * i, i));
            stmts.push(format!("g[{}] = R[{}] + 1.0;", 2 * i + 1, i));
        }
        let refs: Vec<&str> = stmts.iter().map(String::as_str).collect();
        let out = rolled(&refs);
        assert!(out.contains("k_ < 6"), "{out}");
        assert!(out.contains("g[2 * k_] = R[k_] - 1.0;"), "{out}");
        assert!(out.contains("g[1 + 2 * k_] = R[k_] + 1.0;"), "{out}");
    }

    #[test]
    fn dispatch_runs_one_statement_with_the_text_of_its_loop() {
        let mut stmts = vec!["T = 1;".to_string()];
        for i in 0..6 {
            stmts.push(format!("g[{}] = R[{}] - 1.0;", 2 * i + 1, i));
            stmts.push(format!("g[{}] = R[{}] + 1.0;", 2 * i + 2, i));
        }
        let mut out = String::new();
        let mut tables = 0;
        emit_dispatch(&stmts, "k", "", &mut tables, &mut out);
        assert!(out.contains("case 0: {\n    T = 1;\n    return;"), "{out}");
        assert!(out.contains("if (k >= 1 && k < 13) {"), "{out}");
        assert!(out.contains("const int k_ = (k - 1) / 2;"), "{out}");
        assert!(
            out.contains("case 1: {\n        g[2 + 2 * k_] = R[k_] + 1.0;"),
            "{out}"
        );
    }

    #[test]
    fn short_runs_and_different_literal_classes_stay_straight_line() {
        let out = rolled(&["R[1] = 1;", "R[2] = 2;", "R[3] = 3;"]);
        assert!(!out.contains("for"), "{out}");
        // `1` and `1.0` are not interchangeable in C: never one table
        let out = rolled(&[
            "B[1] = 1;",
            "B[2] = 1.0;",
            "B[3] = 0;",
            "B[4] = 0.0;",
            "B[5] = 1;",
        ]);
        assert!(!out.contains("for"), "{out}");
    }
}
