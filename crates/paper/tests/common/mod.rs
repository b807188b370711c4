//! What a generated report cites: a repository file as `` `path.md` ``
//! (relative to the repository root), optionally followed by the section it
//! means, `, section 6` or `, "Heading"`. A reader of `report.md` must find
//! both.

use std::path::{Path, PathBuf};

/// The repository root (this crate is `crates/paper`).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// One citation: the cited `*.md` path and the section named after it.
#[derive(Debug)]
pub struct Citation {
    pub path: String,
    pub section: Option<String>,
}

/// Every `` `*.md` `` code span of `md` outside fenced code blocks.
pub fn md_citations(md: &str) -> Vec<Citation> {
    let mut out = Vec::new();
    let mut fenced = false;
    for line in md.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        // Code spans are the odd pieces between single backticks.
        let pieces: Vec<&str> = line.split('`').collect();
        for i in (1..pieces.len().saturating_sub(1)).step_by(2) {
            let span = pieces[i];
            if span.ends_with(".md") && !span.contains(char::is_whitespace) {
                out.push(Citation {
                    path: span.to_string(),
                    section: section_named(pieces[i + 1]),
                });
            }
        }
    }
    out
}

/// `, section 6 ...` -> `6.`; `, "Our choices" ...` -> `Our choices`.
fn section_named(after: &str) -> Option<String> {
    let rest = after.strip_prefix(", ")?;
    if let Some(n) = rest.strip_prefix("section ") {
        let digits: String = n.chars().take_while(char::is_ascii_digit).collect();
        return (!digits.is_empty()).then(|| format!("{digits}."));
    }
    let quoted = rest.strip_prefix('"')?;
    quoted.find('"').map(|end| quoted[..end].to_string())
}

/// What a reader would not find: cited files that are not in the repository
/// and named sections that are none of the cited file's headings.
pub fn missing_citations(citations: &[Citation]) -> Vec<String> {
    let root = repo_root();
    let mut problems = Vec::new();
    for c in citations {
        let Ok(text) = std::fs::read_to_string(root.join(&c.path)) else {
            problems.push(format!("`{}` is not a file of the repository", c.path));
            continue;
        };
        if let Some(section) = &c.section {
            let found = text
                .lines()
                .filter_map(|l| l.strip_prefix('#'))
                .map(|h| h.trim_start_matches('#').trim())
                .any(|h| h.starts_with(section.as_str()));
            if !found {
                problems.push(format!("`{}` has no section {section:?}", c.path));
            }
        }
    }
    problems
}
