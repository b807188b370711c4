//! Structural check of `report.md`: every expected table present, every cell
//! filled, numbers where numbers are expected.
//!
//! A report with a hole in it (an experiment that silently produced nothing,
//! a NaN from an empty statistic, a "-" placeholder) must not pass as a
//! reproduction, so `reproduce` runs this check on what it wrote and fails
//! if it fails.

/// A table the report must contain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TableSpec {
    /// The heading above the table starts with this text (after the `#`s).
    pub heading: &'static str,
    /// Minimum number of data rows.
    pub min_rows: usize,
    /// Columns `label_cols..` must hold finite numbers; the first
    /// `label_cols` are free text. `usize::MAX`: a text-only table.
    pub label_cols: usize,
}

const TEXT: usize = usize::MAX;

/// The tables of a complete report.
pub const REQUIRED_TABLES: &[TableSpec] = &[
    TableSpec {
        heading: "Table 1",
        min_rows: 9,
        label_cols: 1,
    },
    TableSpec {
        heading: "Table 2",
        min_rows: 9,
        label_cols: 1,
    },
    TableSpec {
        heading: "Q-learning runs",
        min_rows: 9,
        label_cols: 2,
    },
    TableSpec {
        heading: "Dependence on the RPL",
        min_rows: 7,
        label_cols: 0,
    },
    TableSpec {
        heading: "Skipping the transition",
        min_rows: 2,
        label_cols: 1,
    },
    TableSpec {
        heading: "Generalisation",
        min_rows: 4,
        label_cols: 1,
    },
    TableSpec {
        heading: "Table 4",
        min_rows: 12,
        label_cols: 2,
    },
    TableSpec {
        heading: "Verdicts",
        min_rows: 8,
        label_cols: TEXT,
    },
    TableSpec {
        heading: "Wall time",
        min_rows: 10,
        label_cols: 1,
    },
];

/// Words that stand for a missing value.
const PLACEHOLDERS: &[&str] = &[
    "nan", "inf", "infinity", "-", "--", "—", "–", "n/a", "na", "?", "tbd", "todo", "none", "null",
    "missing",
];

/// A markdown table found under a heading.
#[derive(Debug, Clone, PartialEq)]
struct Table {
    heading: String,
    /// 1-based line of the header row.
    line: usize,
    header: Vec<String>,
    rows: Vec<(usize, Vec<String>)>,
}

fn split_row(line: &str) -> Vec<String> {
    let t = line.trim();
    let t = t.strip_prefix('|').unwrap_or(t);
    let t = t.strip_suffix('|').unwrap_or(t);
    t.split('|').map(|c| c.trim().to_string()).collect()
}

fn is_separator(cells: &[String]) -> bool {
    !cells.is_empty()
        && cells.iter().all(|c| {
            let c = c.trim();
            !c.is_empty() && c.chars().all(|ch| matches!(ch, '-' | ':' | ' '))
        })
}

/// Every table of the document with the heading it sits under (tables
/// inside ``` fences are ignored).
fn tables(markdown: &str) -> Vec<Table> {
    let mut out = Vec::new();
    let mut heading = String::new();
    let mut fenced = false;
    let lines: Vec<&str> = markdown.lines().collect();
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i].trim_start();
        if line.starts_with("```") {
            fenced = !fenced;
            i += 1;
            continue;
        }
        if fenced {
            i += 1;
            continue;
        }
        if line.starts_with('#') {
            heading = line.trim_start_matches('#').trim().to_string();
        } else if line.starts_with('|') {
            let start = i;
            let header = split_row(line);
            let mut rows = Vec::new();
            i += 1;
            if i < lines.len() && is_separator(&split_row(lines[i])) {
                i += 1;
            }
            while i < lines.len() && lines[i].trim_start().starts_with('|') {
                rows.push((i + 1, split_row(lines[i])));
                i += 1;
            }
            out.push(Table {
                heading: heading.clone(),
                line: start + 1,
                header,
                rows,
            });
            continue;
        }
        i += 1;
    }
    out
}

/// The cell without emphasis or code markers.
fn bare(cell: &str) -> &str {
    cell.trim().trim_matches('*').trim_matches('`').trim()
}

fn placeholder(cell: &str) -> Option<String> {
    let b = bare(cell);
    if b.is_empty() {
        return Some("empty cell".into());
    }
    let lower = b.to_lowercase();
    if PLACEHOLDERS.contains(&lower.as_str()) {
        return Some(format!("placeholder {b:?} instead of a value"));
    }
    let bad_word = lower
        .split(|c: char| !(c.is_alphanumeric() || c == '.' || c == '+' || c == '-'))
        .map(|w| w.trim_start_matches(['+', '-']))
        .find(|w| matches!(*w, "nan" | "inf" | "infinity"));
    bad_word.map(|w| format!("{w:?} in {b:?}"))
}

/// Check `markdown` (a `report.md`); `Err` lists every problem found.
pub fn check_report(markdown: &str) -> Result<(), Vec<String>> {
    check_tables(markdown, REQUIRED_TABLES)
}

/// Check a markdown report against its `required` tables (a title, every
/// cell filled, numbers where numbers are expected); `Err` lists every
/// problem found.
pub fn check_tables(markdown: &str, required: &[TableSpec]) -> Result<(), Vec<String>> {
    let mut problems = Vec::new();
    if !markdown.lines().any(|l| l.starts_with("# ")) {
        problems.push("no title (a line starting with \"# \")".to_string());
    }
    let all = tables(markdown);
    for t in &all {
        let n = t.header.len();
        for (c, h) in t.header.iter().enumerate() {
            if bare(h).is_empty() {
                problems.push(format!(
                    "table under {:?} (line {}): header column {} is empty",
                    t.heading,
                    t.line,
                    c + 1
                ));
            }
        }
        for (line, row) in &t.rows {
            if row.len() != n {
                problems.push(format!(
                    "table under {:?}, line {line}: {} cells, header has {n}",
                    t.heading,
                    row.len()
                ));
            }
            for (c, cell) in row.iter().enumerate() {
                if let Some(p) = placeholder(cell) {
                    let col = t.header.get(c).map_or("?", |h| bare(h));
                    problems.push(format!(
                        "table under {:?}, line {line}, column {col:?}: {p}",
                        t.heading
                    ));
                }
            }
        }
    }
    for spec in required {
        let Some(t) = all.iter().find(|t| t.heading.starts_with(spec.heading)) else {
            problems.push(format!(
                "missing table under a heading starting with {:?}",
                spec.heading
            ));
            continue;
        };
        if t.rows.len() < spec.min_rows {
            problems.push(format!(
                "table {:?} has {} data rows, expected at least {}",
                spec.heading,
                t.rows.len(),
                spec.min_rows
            ));
        }
        if spec.label_cols == TEXT {
            continue;
        }
        for (line, row) in &t.rows {
            for (c, cell) in row.iter().enumerate().skip(spec.label_cols) {
                let b = bare(cell);
                let ok = b.parse::<f64>().map(f64::is_finite).unwrap_or(false);
                if !ok && placeholder(cell).is_none() {
                    let col = t.header.get(c).map_or("?", |h| bare(h));
                    problems.push(format!(
                        "table {:?}, line {line}, column {col:?}: {b:?} is not a number",
                        spec.heading
                    ));
                }
            }
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(problems)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_split_into_trimmed_cells_and_separators_are_recognised() {
        assert_eq!(split_row("| a | 0.1 |"), vec!["a", "0.1"]);
        assert!(is_separator(&split_row("|---|:--:|")));
        assert!(!is_separator(&split_row("| - | 1 |")));
    }

    #[test]
    fn tables_in_code_fences_are_ignored() {
        let md = "# T\n## X\n```\n| a |\n|---|\n|  |\n```\n";
        assert!(tables(md).is_empty());
    }

    #[test]
    fn placeholders_and_nan_inside_cells_are_flagged() {
        assert!(placeholder("**0.0126**").is_none());
        assert!(placeholder("1.2e-5").is_none());
        assert!(placeholder("k = 7 (fresh)").is_none());
        assert!(placeholder(" ").is_some());
        assert!(placeholder("-").is_some());
        assert!(placeholder("NaN").is_some());
        assert!(placeholder("0.1 (NaN)").is_some());
        assert!(placeholder("-inf").is_some());
    }
}
