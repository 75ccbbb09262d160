//! The answer of a query as a table for people, CSV or JSON for programs.

use std::io::Write;

use arrow::array::RecordBatch;
use arrow::datatypes::SchemaRef;

use crate::error::{Result, SqlError};

/// How `ropeline sql` writes its answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Format {
    /// A boxed text table with a header (the whole answer is held to size the columns).
    #[default]
    Table,
    /// RFC 4180 CSV with a header row, streamed; binary columns as hex. No nested columns.
    Csv,
    /// One JSON array of objects, one per row, streamed; NULLs written as `null`.
    Json,
}

impl Format {
    pub fn name(self) -> &'static str {
        match self {
            Format::Table => "table",
            Format::Csv => "csv",
            Format::Json => "json",
        }
    }
}

pub(crate) enum ResultWriter<'w> {
    Table {
        schema: SchemaRef,
        batches: Vec<RecordBatch>,
        out: &'w mut dyn Write,
    },
    // Boxed: the CSV writer holds its formatting options inline (hundreds of bytes).
    Csv(Box<arrow::csv::Writer<&'w mut dyn Write>>),
    Json(arrow::json::Writer<&'w mut dyn Write, arrow::json::writer::JsonArray>),
}

impl<'w> ResultWriter<'w> {
    pub(crate) fn new(format: Format, schema: SchemaRef, out: &'w mut dyn Write) -> Result<Self> {
        Ok(match format {
            Format::Table => ResultWriter::Table {
                schema,
                batches: Vec::new(),
                out,
            },
            Format::Csv => {
                if let Some(f) = schema.fields().iter().find(|f| f.data_type().is_nested()) {
                    return Err(SqlError::Output {
                        format: "csv",
                        reason: format!(
                            "column `{}` is a {}, which CSV cannot hold: leave it out of the SELECT or use --format json",
                            f.name(),
                            f.data_type()
                        ),
                    });
                }
                ResultWriter::Csv(Box::new(arrow::csv::WriterBuilder::new().with_header(true).build(out)))
            }
            Format::Json => ResultWriter::Json(
                arrow::json::WriterBuilder::new()
                    .with_explicit_nulls(true)
                    .build::<_, arrow::json::writer::JsonArray>(out),
            ),
        })
    }

    pub(crate) fn write(&mut self, batch: &RecordBatch) -> Result<()> {
        let format = self.format();
        let failed = |e: arrow::error::ArrowError| SqlError::Output {
            format,
            reason: e.to_string(),
        };
        match self {
            ResultWriter::Table { batches, .. } => {
                batches.push(batch.clone());
                Ok(())
            }
            ResultWriter::Csv(w) => w.write(batch).map_err(failed),
            ResultWriter::Json(w) => w.write(batch).map_err(failed),
        }
    }

    /// Ends the answer (the table format writes everything here, with its row count).
    pub(crate) fn finish(self) -> Result<()> {
        let format = self.format();
        let failed = |reason: String| SqlError::Output { format, reason };
        match self {
            ResultWriter::Table { schema, batches, out } => {
                let rows: u64 = batches.iter().map(|b| b.num_rows() as u64).sum();
                let table = arrow::util::pretty::pretty_format_batches_with_schema(schema, &batches)
                    .map_err(|e| failed(e.to_string()))?;
                writeln!(out, "{table}").map_err(|e| failed(e.to_string()))?;
                writeln!(out, "{rows} row(s)").map_err(|e| failed(e.to_string()))?;
                out.flush().map_err(|e| failed(e.to_string()))
            }
            ResultWriter::Csv(w) => w.into_inner().flush().map_err(|e| failed(e.to_string())),
            ResultWriter::Json(mut w) => {
                w.finish().map_err(|e| failed(e.to_string()))?;
                let out = w.into_inner();
                writeln!(out).map_err(|e| failed(e.to_string()))?;
                out.flush().map_err(|e| failed(e.to_string()))
            }
        }
    }

    fn format(&self) -> &'static str {
        match self {
            ResultWriter::Table { .. } => "table",
            ResultWriter::Csv(_) => "csv",
            ResultWriter::Json(_) => "json",
        }
    }
}
