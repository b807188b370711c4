//! Typed `modelDescription.xml` (FMI 2.0): the types, a
//! streaming parser (`parser`) and the static checks (`checks`).
//!
//! [`ModelDescription::parse`] is what the importer uses: it refuses a
//! description the importer cannot work with (with the line and column of
//! the offending element) and logs the lesser deviations as warnings.
//! [`ModelDescription::validate`] returns every problem instead, one per
//! element, for `tclrl fmu validate`.

mod checks;
mod names;
mod parser;
mod structure_checks;
mod types;

pub use checks::Problem;
pub use types::*;

use crate::error::Fmi2Error;

impl ModelDescription {
    /// Parses a `modelDescription.xml` document.
    ///
    /// Fails on malformed XML, on anything the typed description cannot
    /// hold, and on the fatal problems of [`ModelDescription::validate`]
    /// (duplicate names, dangling indices, undefined declared types,
    /// illegal variable definitions); the other problems are only logged,
    /// at debug level (target `fmi2::model_description`):
    /// [`ModelDescription::parse_with_warnings`] returns them.
    pub fn parse(xml: &[u8]) -> Result<ModelDescription, Fmi2Error> {
        Ok(Self::parse_with_warnings(xml)?.0)
    }

    /// [`ModelDescription::parse`], also returning the problems the
    /// importer can live with that are not mere schema deviations (those,
    /// unknown attributes or elements out of order, are logged at debug
    /// level only). A front end shows them as it sees fit: a third-party
    /// FMU can have dozens, repeated by every open, so they are not logged
    /// as warnings here; [`ModelDescription::validate`] lists them all.
    pub fn parse_with_warnings(xml: &[u8]) -> Result<(ModelDescription, Vec<Problem>), Fmi2Error> {
        let parsed = parser::parse(xml)?;
        let problems = checks::check(xml, &parsed);
        if let Some(p) = problems.iter().find(|p| p.fatal) {
            return Err(Fmi2Error::InvalidModelDescription {
                line: p.line.unwrap_or(0),
                column: p.column.unwrap_or(0),
                message: p.message.clone(),
            });
        }
        // The first problems are the schema-level deviations, harmless
        // for loading.
        let schema_count = parsed.schema.len();
        for p in &problems {
            log::debug!(target: "fmi2::model_description", "modelDescription.xml {p}");
        }
        let warnings = problems.into_iter().skip(schema_count).collect();
        Ok((parsed.md, warnings))
    }

    /// Parses from a string.
    pub fn parse_str(xml: &str) -> Result<ModelDescription, Fmi2Error> {
        Self::parse(xml.as_bytes())
    }

    /// Every problem of a document, fatal or not, each with the line of its
    /// element. A document that cannot be parsed at all (malformed XML, a
    /// value of the wrong type, ...) gives the one problem that stopped the
    /// parser. An empty list means the description passed every check.
    pub fn validate(xml: &[u8]) -> Vec<Problem> {
        match parser::parse(xml) {
            Ok(parsed) => checks::check(xml, &parsed),
            Err(e) => vec![problem_of_error(e)],
        }
    }

    /// [`ModelDescription::validate`], also returning the description when
    /// it could be parsed and the position of `<CoSimulation>` (for the
    /// archive checks of [`crate::validate_fmu`]).
    pub(crate) fn validate_detailed(xml: &[u8]) -> Validated {
        match parser::parse(xml) {
            Ok(parsed) => {
                let problems = checks::check(xml, &parsed);
                let co_simulation = parsed
                    .sources
                    .co_simulation
                    .map(|offset| line_column(xml, usize::try_from(offset).unwrap_or(usize::MAX)));
                Validated {
                    problems,
                    md: Some(parsed.md),
                    co_simulation,
                }
            }
            Err(e) => Validated {
                problems: vec![problem_of_error(e)],
                md: None,
                co_simulation: None,
            },
        }
    }

    /// The variable at a 1-based FMI index (as used in `ModelStructure`).
    pub fn variable_by_index(&self, index: u32) -> Option<&ScalarVariable> {
        let i = usize::try_from(index).ok()?.checked_sub(1)?;
        self.model_variables.get(i)
    }
}

/// What [`ModelDescription::validate_detailed`] found.
pub(crate) struct Validated {
    pub problems: Vec<Problem>,
    pub md: Option<ModelDescription>,
    /// Line and column of `<CoSimulation>`.
    pub co_simulation: Option<(usize, usize)>,
}

/// A parse error as a problem with its position.
fn problem_of_error(e: Fmi2Error) -> Problem {
    match e {
        Fmi2Error::MalformedXml {
            line,
            column,
            message,
        } => Problem::at(line, column, format!("malformed XML: {message}"), true),
        Fmi2Error::InvalidModelDescription {
            line,
            column,
            message,
        } => Problem::at(line, column, message, true),
        other => Problem {
            fatal: true,
            ..Problem::unplaced(other.to_string())
        },
    }
}

/// 1-based line and column (in characters) of a byte offset.
pub(crate) fn line_column(input: &[u8], offset: usize) -> (usize, usize) {
    let offset = offset.min(input.len());
    let before = &input[..offset];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let line_start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |p| p + 1);
    let column = String::from_utf8_lossy(&before[line_start..])
        .chars()
        .count()
        + 1;
    (line, column)
}

#[cfg(test)]
mod tests;
