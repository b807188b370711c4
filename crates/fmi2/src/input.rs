//! Time-varying inputs from a table, with fmpy's conventions: the first
//! column is the time (whatever its name), one column per variable, rows in
//! non-decreasing time; two rows with the same time mark a discontinuity
//! (the later row applies from that time on).
//!
//! Between rows a value is held (zero-order hold: the last row at or before
//! `t` applies on `[t, t_next)`), for discrete and continuous inputs alike,
//! unless [`Interpolation::Linear`] is asked for, which interpolates
//! continuous Real inputs (the caller decides which) between rows. Before
//! the first row the first row applies, after the last the last.
//!
//! Row times are compared with a relative tolerance of 1e-9, so a row at
//! `t = 3` applies at a communication point computed as `2.9999999999999996`.
//!
//! Every cell is a finite number (`true`/`false` read as 1/0); NaN,
//! infinities and numbers that overflow (`1e400`) are refused naming the
//! line and column. A file is read as a regular file of at most
//! [`infile::INPUT_TABLE`] bytes.

use std::io::Read;
use std::path::Path;

/// How table values apply between rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Interpolation {
    /// Zero-order hold: the last row at or before `t` (the default).
    #[default]
    Hold,
    /// Linear between the rows around `t`; at a discontinuity the later row.
    Linear,
}

/// A table of input values over time (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct InputTable {
    /// Where the table comes from (a file name), for messages.
    source_name: String,
    names: Vec<String>,
    times: Vec<f64>,
    /// 1-based line of each row in its source (the header is line 1).
    lines: Vec<usize>,
    /// Row-major, `names.len()` values per row.
    values: Vec<f64>,
}

/// Why an input table cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InputError {
    /// The file cannot be read (missing, not a regular file, too large).
    #[error(transparent)]
    File(#[from] infile::InputFileError),
    /// The CSV reader failed (bad quoting, bad UTF-8, ...).
    #[error("{source_name}: {message}")]
    Csv {
        /// Where the table comes from (file name).
        source_name: String,
        /// What the CSV reader said.
        message: String,
    },
    /// The table has no columns, or only the time column.
    #[error("{source_name}: needs a time column and at least one input column")]
    NoColumns {
        /// Where the table comes from.
        source_name: String,
    },
    /// Two columns have the same name.
    #[error("{source_name}: column '{name}' appears twice (columns {first} and {second})")]
    DuplicateColumn {
        /// Where the table comes from.
        source_name: String,
        /// The column name.
        name: String,
        /// 1-based column numbers.
        first: usize,
        /// 1-based column numbers.
        second: usize,
    },
    /// The table has no rows.
    #[error("{source_name}: the table has no rows")]
    Empty {
        /// Where the table comes from.
        source_name: String,
    },
    /// A cell is not a number.
    #[error("{source_name}: line {line}, column '{column}': `{text}` is not a number")]
    NotANumber {
        /// Where the table comes from.
        source_name: String,
        /// 1-based line in the file (the header is line 1).
        line: usize,
        /// The column name.
        column: String,
        /// The cell.
        text: String,
    },
    /// A value is NaN or infinite (or too large to be a finite `f64`).
    #[error("{source_name}: line {line}, column '{column}': `{text}` is not a finite number")]
    NotFinite {
        /// Where the table comes from.
        source_name: String,
        /// 1-based line in the file (the header is line 1).
        line: usize,
        /// The column name.
        column: String,
        /// The cell.
        text: String,
    },
    /// A time is NaN or infinite.
    #[error("{source_name}: line {line}: the time `{text}` is not a finite number")]
    BadTime {
        /// Where the table comes from.
        source_name: String,
        /// 1-based line.
        line: usize,
        /// The cell.
        text: String,
    },
    /// Times decrease.
    #[error("{source_name}: line {line}: time {time} is before the previous row's {previous}")]
    TimeGoesBackwards {
        /// Where the table comes from.
        source_name: String,
        /// 1-based line.
        line: usize,
        /// This row's time.
        time: f64,
        /// The previous row's time.
        previous: f64,
    },
    /// A row has another number of cells than the header.
    #[error("{source_name}: line {line} has {found} values, the header has {expected} columns")]
    WrongLength {
        /// Where the table comes from.
        source_name: String,
        /// 1-based line.
        line: usize,
        /// Cells expected.
        expected: usize,
        /// Cells found.
        found: usize,
    },
}

fn parse_cell(text: &str) -> Option<f64> {
    match text {
        "true" => Some(1.0),
        "false" => Some(0.0),
        t => t.parse::<f64>().ok(),
    }
}

impl InputTable {
    /// A table from column names (without the time column) and rows of
    /// `(time, values)`, checked as a file would be.
    pub fn new(names: Vec<String>, rows: Vec<(f64, Vec<f64>)>) -> Result<InputTable, InputError> {
        let source_name = "input table".to_string();
        check_names(&source_name, &names)?;
        let mut table = InputTable {
            source_name,
            times: Vec::with_capacity(rows.len()),
            lines: Vec::with_capacity(rows.len()),
            values: Vec::with_capacity(rows.len() * names.len()),
            names,
        };
        for (k, (t, values)) in rows.into_iter().enumerate() {
            let line = k + 2;
            if values.len() != table.names.len() {
                return Err(InputError::WrongLength {
                    source_name: table.source_name,
                    line,
                    expected: table.names.len() + 1,
                    found: values.len() + 1,
                });
            }
            if let Some(j) = values.iter().position(|x| !x.is_finite()) {
                return Err(InputError::NotFinite {
                    source_name: table.source_name,
                    line,
                    column: table.names[j].clone(),
                    text: format!("{}", values[j]),
                });
            }
            table.push_row(line, t, &format!("{t}"), &values)?;
        }
        table.finish()
    }

    /// Reads a CSV file (see the module docs for the conventions).
    pub fn from_csv_path(path: &Path) -> Result<InputTable, InputError> {
        let bytes = infile::read(path, infile::INPUT_TABLE)?;
        Self::from_csv_reader(bytes.as_slice(), &path.display().to_string())
    }

    /// Reads CSV text; `source_name` names it in errors.
    pub fn from_csv_reader(reader: impl Read, source_name: &str) -> Result<InputTable, InputError> {
        let csv_error = |e: csv::Error| InputError::Csv {
            source_name: source_name.to_string(),
            message: e.to_string(),
        };
        let source_name = source_name.to_string();
        let mut csv = csv::ReaderBuilder::new()
            .has_headers(true)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(reader);
        let header = csv.headers().map_err(csv_error)?.clone();
        if header.len() < 2 {
            return Err(InputError::NoColumns { source_name });
        }
        let names: Vec<String> = header.iter().skip(1).map(str::to_string).collect();
        check_names(&source_name, &names)?;
        let mut table = InputTable {
            source_name,
            names,
            times: Vec::new(),
            lines: Vec::new(),
            values: Vec::new(),
        };
        let mut row = Vec::with_capacity(table.names.len());
        for (k, record) in csv.records().enumerate() {
            let record = record.map_err(csv_error)?;
            let line = record.position().map_or(k + 2, |p| p.line() as usize);
            if record.len() != header.len() {
                return Err(InputError::WrongLength {
                    source_name: table.source_name,
                    line,
                    expected: header.len(),
                    found: record.len(),
                });
            }
            let time_text = &record[0];
            let t = parse_cell(time_text).ok_or_else(|| InputError::NotANumber {
                source_name: table.source_name.clone(),
                line,
                column: header[0].to_string(),
                text: time_text.to_string(),
            })?;
            row.clear();
            for (j, cell) in record.iter().enumerate().skip(1) {
                let bad = |finite: bool| {
                    let (source_name, column, text) = (
                        table.source_name.clone(),
                        header[j].to_string(),
                        cell.to_string(),
                    );
                    if finite {
                        InputError::NotANumber {
                            source_name,
                            line,
                            column,
                            text,
                        }
                    } else {
                        InputError::NotFinite {
                            source_name,
                            line,
                            column,
                            text,
                        }
                    }
                };
                match parse_cell(cell) {
                    Some(x) if x.is_finite() => row.push(x),
                    Some(_) => return Err(bad(false)),
                    None => return Err(bad(true)),
                }
            }
            table.push_row(line, t, time_text, &row)?;
        }
        table.finish()
    }

    fn push_row(
        &mut self,
        line: usize,
        t: f64,
        time_text: &str,
        values: &[f64],
    ) -> Result<(), InputError> {
        if !t.is_finite() {
            return Err(InputError::BadTime {
                source_name: self.source_name.clone(),
                line,
                text: time_text.to_string(),
            });
        }
        if let Some(&previous) = self.times.last() {
            if t < previous {
                return Err(InputError::TimeGoesBackwards {
                    source_name: self.source_name.clone(),
                    line,
                    time: t,
                    previous,
                });
            }
        }
        self.times.push(t);
        self.lines.push(line);
        self.values.extend_from_slice(values);
        Ok(())
    }

    fn finish(self) -> Result<InputTable, InputError> {
        if self.times.is_empty() {
            Err(InputError::Empty {
                source_name: self.source_name,
            })
        } else {
            Ok(self)
        }
    }

    /// Where the table comes from (its file name), as errors name it.
    pub fn source_name(&self) -> &str {
        &self.source_name
    }

    /// The 1-based line of row `row` in the table's source.
    pub fn line(&self, row: usize) -> usize {
        self.lines[row]
    }

    /// The value columns' names (the time column excluded).
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The row times.
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Whether the table has no rows (never true for a constructed table).
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// The value of `column` in row `row`.
    pub fn cell(&self, row: usize, column: usize) -> f64 {
        self.values[row * self.names.len() + column]
    }

    /// The value of `column` at time `t`.
    pub fn value_at(&self, column: usize, t: f64, interpolation: Interpolation) -> f64 {
        let eps = 1e-9 * t.abs().max(1.0);
        // Rows at or before t (within the tolerance); the last of them holds.
        let at_or_before = self.times.partition_point(|&ti| ti <= t + eps);
        if at_or_before == 0 {
            return self.cell(0, column);
        }
        let i = at_or_before - 1;
        let held = self.cell(i, column);
        if interpolation == Interpolation::Hold || at_or_before == self.times.len() {
            return held;
        }
        let (t0, t1) = (self.times[i], self.times[i + 1]);
        if (t - t0).abs() <= eps || t1 <= t0 {
            return held;
        }
        let (v0, v1) = (held, self.cell(i + 1, column));
        v0 + (v1 - v0) * ((t - t0) / (t1 - t0))
    }
}

fn check_names(source_name: &str, names: &[String]) -> Result<(), InputError> {
    if names.is_empty() {
        return Err(InputError::NoColumns {
            source_name: source_name.to_string(),
        });
    }
    for (j, name) in names.iter().enumerate() {
        if let Some(first) = names[..j].iter().position(|n| n == name) {
            return Err(InputError::DuplicateColumn {
                source_name: source_name.to_string(),
                name: name.clone(),
                first: first + 2,
                second: j + 2,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn csv(text: &str) -> Result<InputTable, InputError> {
        InputTable::from_csv_reader(text.as_bytes(), "in.csv")
    }

    #[test]
    fn held_values_apply_from_their_row_until_the_next() {
        let t = csv("time,k\n0,1\n1,2\n2,7\n").unwrap();
        let at = |x| t.value_at(0, x, Interpolation::Hold);
        assert_eq!(
            (at(-1.0), at(0.0), at(0.999), at(1.0), at(5.0)),
            (1.0, 1.0, 1.0, 2.0, 7.0)
        );
        // A communication point a rounding error before a row time.
        assert_eq!(at(0.1 * 3.0 * 10.0 / 3.0 - 1e-15), 2.0);
    }

    #[test]
    fn linear_interpolation_between_rows_and_the_later_row_at_a_discontinuity() {
        let t = csv("t,u\n0,0\n2,4\n2,10\n3,10\n").unwrap();
        let at = |x| t.value_at(0, x, Interpolation::Linear);
        assert_eq!(at(1.0), 2.0);
        assert_eq!(at(0.5), 1.0);
        assert_eq!(at(2.0), 10.0);
        assert_eq!(at(2.5), 10.0);
        assert_eq!(at(9.0), 10.0);
        assert_eq!(t.value_at(0, 1.0, Interpolation::Hold), 0.0);
    }

    #[test]
    fn the_first_column_is_the_time_whatever_its_name() {
        let t = csv("seconds, a , b\n0, 1, true\n").unwrap();
        assert_eq!(t.names(), ["a", "b"]);
        assert_eq!(t.value_at(1, 0.0, Interpolation::Hold), 1.0);
    }

    #[test]
    fn bad_tables_are_refused_naming_the_line_or_column() {
        let text = |r: Result<InputTable, InputError>| r.unwrap_err().to_string();
        assert_eq!(
            text(csv("time,k,k\n0,1,2\n")),
            "in.csv: column 'k' appears twice (columns 2 and 3)"
        );
        assert_eq!(
            text(csv("time,k\n0,1\nNaN,2\n")),
            "in.csv: line 3: the time `NaN` is not a finite number"
        );
        assert_eq!(
            text(csv("time,k\n1,1\n0,2\n")),
            "in.csv: line 3: time 0 is before the previous row's 1"
        );
        assert_eq!(
            text(csv("time,k\n0,x\n")),
            "in.csv: line 2, column 'k': `x` is not a number"
        );
        assert_eq!(
            text(csv("time,k\n0,1,2\n")),
            "in.csv: line 2 has 3 values, the header has 2 columns"
        );
        assert_eq!(text(csv("time,k\n")), "in.csv: the table has no rows");
        assert!(text(csv("time\n0\n")).contains("at least one input column"));
        assert!(InputTable::new(vec!["a".into()], vec![(f64::INFINITY, vec![1.0])]).is_err());
    }

    #[test]
    fn nan_infinite_and_overflowing_cells_are_refused_naming_line_and_column() {
        for cell in ["nan", "NaN", "inf", "-inf", "1e400"] {
            assert_eq!(
                csv(&format!("time,k\n0,1\n1,{cell}\n"))
                    .unwrap_err()
                    .to_string(),
                format!("in.csv: line 3, column 'k': `{cell}` is not a finite number")
            );
        }
        assert!(csv("time,k\n1e400,1\n").is_err());
        let e = InputTable::new(vec!["a".into()], vec![(0.0, vec![f64::NAN])]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "input table: line 2, column 'a': `NaN` is not a finite number"
        );
    }

    #[test]
    fn a_fifo_is_refused_as_an_input_file_without_blocking() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("in.csv");
        let ok = std::process::Command::new("mkfifo")
            .arg(&p)
            .status()
            .unwrap()
            .success();
        assert!(ok);
        let e = InputTable::from_csv_path(&p).unwrap_err();
        assert!(e.to_string().contains("is a FIFO (named pipe)"), "{e}");
    }

    #[test]
    fn rows_keep_their_lines_for_later_messages() {
        let t = csv("time,k\n0,1\n1,2\n").unwrap();
        assert_eq!(t.source_name(), "in.csv");
        assert_eq!((t.line(0), t.line(1)), (2, 3));
    }
}
