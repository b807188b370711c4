//! `check_report` on a complete report and on broken ones.

use paper::check::REQUIRED_TABLES;
use paper::check_report;

/// A report with every required table, filled with numbers.
fn good_report() -> String {
    let mut md = String::from("# Reproduction report\n\nSome text.\n\n");
    for spec in REQUIRED_TABLES {
        md.push_str(&format!("## {} (details)\n\nIntro.\n\n", spec.heading));
        let cols = 4;
        md.push_str("| name | a | b | c |\n|---|---|---|---|\n");
        for r in 0..spec.min_rows {
            let cells: Vec<String> = (0..cols)
                .map(|c| {
                    if c < spec.label_cols {
                        format!("row {r}")
                    } else {
                        format!("{:.4}", 0.01 * (r + c + 1) as f64)
                    }
                })
                .collect();
            md.push_str(&format!("| {} |\n", cells.join(" | ")));
        }
        md.push('\n');
    }
    md.push_str("## Configuration\n\n```toml\n| not | a | table |\n```\n");
    md
}

#[test]
fn complete_report_passes() {
    assert_eq!(check_report(&good_report()), Ok(()));
}

#[test]
fn report_missing_a_required_table_fails_and_names_it() {
    let md = good_report().replace("## Table 4", "## Something else");
    let problems = check_report(&md).unwrap_err();
    assert!(
        problems.iter().any(|p| p.contains("Table 4")),
        "{problems:?}"
    );
}

#[test]
fn empty_cell_fails() {
    let md = good_report().replacen("| 0.0200 |", "|  |", 1);
    assert_ne!(md, good_report());
    let problems = check_report(&md).unwrap_err();
    assert!(
        problems.iter().any(|p| p.contains("empty cell")),
        "{problems:?}"
    );
}

#[test]
fn nan_cell_fails() {
    let md = good_report().replacen("0.0300", "NaN", 1);
    let problems = check_report(&md).unwrap_err();
    assert!(problems.iter().any(|p| p.contains("NaN")), "{problems:?}");
}

#[test]
fn dash_placeholder_fails() {
    let md = good_report().replacen("| 0.0200 |", "| - |", 1);
    assert!(check_report(&md).is_err());
}

#[test]
fn text_where_a_number_is_expected_fails() {
    let md = good_report().replacen("| 0.0200 |", "| pending |", 1);
    let problems = check_report(&md).unwrap_err();
    assert!(
        problems.iter().any(|p| p.contains("not a number")),
        "{problems:?}"
    );
}

#[test]
fn table_with_too_few_rows_fails() {
    // Drop the last data row of the first table (Table 1 needs 9).
    let md = good_report();
    let start = md.find("## Table 1").unwrap();
    let row = md[start..].find("| row 8 |").unwrap() + start;
    let end = md[row..].find('\n').unwrap() + row + 1;
    let md = format!("{}{}", &md[..row], &md[end..]);
    let problems = check_report(&md).unwrap_err();
    assert!(
        problems.iter().any(|p| p.contains("data rows")),
        "{problems:?}"
    );
}

#[test]
fn row_with_missing_cells_fails() {
    let md = good_report().replacen("| row 0 | 0.0200 |", "| row 0 |", 1);
    let problems = check_report(&md).unwrap_err();
    assert!(problems.iter().any(|p| p.contains("cells")), "{problems:?}");
}

#[test]
fn report_without_title_fails() {
    let md = good_report().replacen("# Reproduction report", "Reproduction report", 1);
    assert!(check_report(&md).is_err());
}
