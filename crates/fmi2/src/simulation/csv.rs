//! [`CsvRecorder`]: rows straight to CSV, a header `time,<columns>` then
//! one line per row (numbers in their shortest round-trip form, Booleans
//! as 1/0), through a buffered writer: memory stays the same however long
//! the run.

use std::fmt::Write as _;
use std::io::Write;

use super::{OutputColumn, Recorder, RecorderError};
use crate::value::Value;

/// Writes a run's rows as CSV to `W` as they come.
#[derive(Debug)]
pub struct CsvRecorder<W: Write> {
    writer: csv::Writer<W>,
    field: String,
}

impl<W: Write> CsvRecorder<W> {
    /// A recorder writing to `writer` (which it buffers).
    pub fn new(writer: W) -> Self {
        CsvRecorder {
            writer: csv::Writer::from_writer(writer),
            field: String::with_capacity(32),
        }
    }

    /// Flushes and returns the writer (call it when the run succeeded, then
    /// commit the writer's file).
    pub fn into_inner(self) -> Result<W, RecorderError> {
        self.writer
            .into_inner()
            .map_err(|e| Box::new(e.into_error()) as RecorderError)
    }
}

impl<W: Write> Recorder for CsvRecorder<W> {
    fn start(&mut self, columns: &[OutputColumn]) -> Result<(), RecorderError> {
        self.writer.write_field("time")?;
        for c in columns {
            self.writer.write_field(&c.name)?;
        }
        self.writer.write_record(None::<&[u8]>)?;
        Ok(())
    }

    fn record(&mut self, time: f64, values: &[Value]) -> Result<(), RecorderError> {
        self.field.clear();
        write!(self.field, "{time:?}")?;
        self.writer.write_field(&self.field)?;
        for v in values {
            match v {
                Value::String(s) => self.writer.write_field(s)?,
                other => {
                    self.field.clear();
                    write!(self.field, "{other}")?;
                    self.writer.write_field(&self.field)?;
                }
            }
        }
        self.writer.write_record(None::<&[u8]>)?;
        Ok(())
    }
}
