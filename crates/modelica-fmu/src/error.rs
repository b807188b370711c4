//! Errors of the exporter. Every message about the model names the `.mo` file
//! and line, so the user can fix the source without reading exporter code.

use std::fmt;

/// `file:line`, as compilers print it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SourceRef {
    pub file: String,
    /// 1-based; 0 when rumoca kept no location.
    pub line: u32,
}

impl SourceRef {
    pub fn new(file: &str, line: u32) -> Self {
        Self {
            file: file.to_string(),
            line,
        }
    }
}

impl fmt::Display for SourceRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            write!(f, "{}", self.file)
        } else {
            write!(f, "{}:{}", self.file, self.line)
        }
    }
}

/// `text` without terminal escape sequences. rumoca renders its
/// diagnostics with colours whatever the output (owo-colors, unconditional
/// in its syntax errors); our errors are plain text, whether they are
/// printed on a terminal, captured or embedded in a Python exception.
/// Removes CSI sequences (`ESC [ ... final`, colours), OSC sequences
/// (`ESC ] ... BEL` or `ESC ] ... ESC \`, hyperlinks) and other two-byte
/// escapes.
pub(crate) fn plain_text(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        if c != '\u{1b}' {
            out.push(c);
            continue;
        }
        match chars.next() {
            Some('[') => {
                // parameters and intermediates, then one final byte @ to ~
                for c in chars.by_ref() {
                    if ('@'..='~').contains(&c) {
                        break;
                    }
                }
            }
            Some(']') => {
                while let Some(c) = chars.next() {
                    if c == '\u{7}' {
                        break;
                    }
                    if c == '\u{1b}' && chars.peek() == Some(&'\\') {
                        chars.next();
                        break;
                    }
                }
            }
            _ => {}
        }
    }
    out
}

fn join_lines(lines: &[u32]) -> String {
    lines
        .iter()
        .map(|l| l.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The source is missing, not a regular file, too large or not text.
    #[error(transparent)]
    Read(#[from] infile::InputFileError),

    /// The output would replace the source.
    #[error(transparent)]
    SameFile(#[from] infile::SameFileError),

    #[error("{file}: syntax error (rumoca parser):\n{message}")]
    Syntax { file: String, message: String },

    #[error("{file}: no class `{class}` (classes in the file: {})", available.join(", "))]
    ClassNotFound {
        class: String,
        file: String,
        available: Vec<String>,
    },

    /// rumoca's flattener or checks refused the model.
    #[error("{file}: rumoca could not flatten `{class}`: {message}")]
    Flatten {
        file: String,
        class: String,
        message: String,
    },

    /// A construct the exporter (or rumoca 0.7.28 underneath it) does not handle.
    #[error("{at}: {what}")]
    Unsupported { at: SourceRef, what: String },

    #[error("{file}: algebraic loop between {} ({file}:{})", variables.join(", "), join_lines(lines))]
    AlgebraicLoop {
        file: String,
        variables: Vec<String>,
        lines: Vec<u32>,
    },

    #[error("{at}: under-determined: no equation defines `{variable}` (declared at line {})", at.line)]
    UnderDetermined { at: SourceRef, variable: String },

    #[error(
        "{}: over-determined: {equations} equations for {unknowns} unknowns; extra equation at line {}{}",
        at.file, at.line, detail.as_deref().map(|d| format!(" ({d})")).unwrap_or_default()
    )]
    OverDetermined {
        at: SourceRef,
        equations: usize,
        unknowns: usize,
        detail: Option<String>,
    },

    #[error("{at}: cannot solve `{equation}` explicitly: {reason}")]
    NotCausalisable {
        at: SourceRef,
        equation: String,
        reason: String,
    },

    #[error("{path}: the model identifier `{identifier}` is not a C identifier")]
    BadIdentifier { path: String, identifier: String },

    #[error("FMU generation failed")]
    Codegen(#[from] fmu_codegen::CodegenError),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_text_drops_colours_and_hyperlinks_and_keeps_the_rest() {
        assert_eq!(
            plain_text("Check the \u{1b}[36mModelica syntax\u{1b}[39m near"),
            "Check the Modelica syntax near"
        );
        assert_eq!(
            plain_text("\u{1b}[1;38;2;255;30;30m\u{d7}\u{1b}[0m Syntax error"),
            "\u{d7} Syntax error"
        );
        assert_eq!(
            plain_text("\u{1b}]8;;file:///a.mo\u{1b}\\a.mo\u{1b}]8;;\u{1b}\\:3"),
            "a.mo:3"
        );
        assert_eq!(plain_text("\u{1b}]8;;x\u{7}y"), "y");
        assert_eq!(plain_text("line 1\n  line 2 [ok]"), "line 1\n  line 2 [ok]");
        assert_eq!(plain_text("cut \u{1b}["), "cut ");
    }

    #[test]
    fn no_error_repeats_its_cause() {
        let e = ExportError::Codegen(fmu_codegen::CodegenError::CompilerNotFound {
            compiler: "cc".into(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or directory"),
        });
        assert_eq!(error_text::repeated_cause(&e), None);
        assert_eq!(
            error_text::chain(&e),
            "FMU generation failed: C compiler `cc` not found or not runnable: no such file or directory"
        );
    }
}
