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

    #[error("FMU generation failed: {0}")]
    Codegen(#[from] fmu_codegen::CodegenError),
}
