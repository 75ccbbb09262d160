//! Parquet encoding and decoding with the store's settings: zstd, row groups, page statistics and
//! the page index on (so engines can prune), but no dictionary or statistics on image byte columns
//! (they only cost space and time there).

use std::sync::Arc;

use arrow::array::{ArrayRef, RecordBatch, UInt32Array};
use arrow::datatypes::{DataType, SchemaRef};
use bytes::Bytes;
use parquet::arrow::ArrowWriter;
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::{ArrowReaderOptions, ParquetRecordBatchReaderBuilder};
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::PageIndexPolicy;
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::schema::types::ColumnPath;
use ropeline_schemas::Table;

use crate::error::{Result, StoreError};

/// Tuning of the files the store writes.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct WriteOptions {
    /// Rows per row group at most.
    pub row_group_rows: usize,
    /// Bytes per row group at most (image tables reach this first).
    pub row_group_bytes: usize,
    /// zstd level, 1 (fast) to 22 (small).
    pub zstd_level: i32,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions {
            row_group_rows: 64 * 1024,
            row_group_bytes: 64 * 1024 * 1024,
            zstd_level: 1,
        }
    }
}

/// The writer properties for one table.
pub fn writer_properties(table: Table, opts: &WriteOptions) -> Result<WriterProperties> {
    let level = ZstdLevel::try_new(opts.zstd_level)?;
    let mut b = WriterProperties::builder()
        .set_compression(Compression::ZSTD(level))
        .set_statistics_enabled(EnabledStatistics::Page)
        .set_max_row_group_row_count(Some(opts.row_group_rows.max(1)))
        .set_max_row_group_bytes(Some(opts.row_group_bytes.max(1)))
        // A fixed `created_by` keeps files byte-identical across ropeline builds.
        .set_created_by(format!("ropeline-store (parquet {})", parquet_version()));
    for col in table.blob_columns() {
        let path = ColumnPath::from(*col);
        b = b
            .set_column_dictionary_enabled(path.clone(), false)
            .set_column_statistics_enabled(path, EnabledStatistics::None);
    }
    // List columns' leaves are named `<col>.list.item`: no dictionary for point sets either.
    if table == Table::Frames {
        b = b.set_column_dictionary_enabled(
            ColumnPath::from(vec!["points_px".into(), "list".into(), "item".into()]),
            false,
        );
    }
    Ok(b.build())
}

fn parquet_version() -> &'static str {
    "60"
}

/// Encodes batches (already in the table's file schema) as one Parquet file.
pub fn encode(table: Table, schema: &SchemaRef, batches: &[RecordBatch], opts: &WriteOptions) -> Result<Vec<u8>> {
    let props = writer_properties(table, opts)?;
    let mut out = Vec::new();
    let mut writer = ArrowWriter::try_new(&mut out, schema.clone(), Some(props))?;
    for batch in batches {
        writer.write(batch)?;
    }
    writer.close()?;
    Ok(out)
}

/// Which columns to read, and in batches of how many rows.
#[derive(Debug, Clone, Default)]
pub struct ScanOptions {
    /// Column names to read (partition columns included); `None` reads all.
    pub columns: Option<Vec<String>>,
    /// Rows per batch; 0 means the reader's default.
    pub batch_size: usize,
}

/// Where a file sits in its table: its Hive partition values and the schema version it was
/// written at (from its manifest entry).
#[derive(Debug, Clone, Copy)]
pub struct FilePlace<'a> {
    pub partition: &'a std::collections::BTreeMap<String, String>,
    pub schema_version: u32,
}

/// Decodes a Parquet file of `table` into the table's current logical schema: partition columns
/// come back from the path, and columns added after the file's schema version (which it cannot
/// hold) are filled with their defaults, so stores written by older ropeline builds read on.
pub fn decode(
    path: &str,
    table: Table,
    data: Bytes,
    place: FilePlace<'_>,
    opts: &ScanOptions,
) -> Result<Vec<RecordBatch>> {
    let bad = |e: &dyn std::fmt::Display| StoreError::BadParquet {
        path: path.into(),
        reason: e.to_string(),
    };
    let reader_opts = ArrowReaderOptions::new().with_page_index_policy(PageIndexPolicy::Optional);
    let mut builder = ParquetRecordBatchReaderBuilder::try_new_with_options(data, reader_opts).map_err(|e| bad(&e))?;
    let file_schema = builder.schema().clone();
    let wanted: Option<Vec<usize>> = opts
        .columns
        .as_ref()
        .map(|cols| cols.iter().filter_map(|c| file_schema.index_of(c).ok()).collect());
    if let Some(indices) = &wanted {
        let mask = ProjectionMask::roots(builder.parquet_schema(), indices.iter().copied());
        builder = builder.with_projection(mask);
    }
    if opts.batch_size > 0 {
        builder = builder.with_batch_size(opts.batch_size);
    }
    let reader = builder.build().map_err(|e| bad(&e))?;
    let target = output_schema(table, opts);
    let mut out = Vec::new();
    for batch in reader {
        let batch = batch.map_err(|e| bad(&e))?;
        out.push(with_missing_columns(table, &target, batch, place)?);
    }
    Ok(out)
}

/// The logical schema, projected to the requested columns.
pub fn output_schema(table: Table, opts: &ScanOptions) -> SchemaRef {
    let full = table.schema();
    match &opts.columns {
        None => full,
        Some(cols) => {
            let fields: Vec<_> = full
                .fields()
                .iter()
                .filter(|f| cols.contains(f.name()))
                .cloned()
                .collect();
            Arc::new(arrow::datatypes::Schema::new_with_metadata(
                fields,
                full.metadata().clone(),
            ))
        }
    }
}

/// Completes a decoded batch to `target`: partition columns from the path, columns newer than
/// the file from their defaults. Any other missing column is a schema mismatch.
fn with_missing_columns(
    table: Table,
    target: &SchemaRef,
    batch: RecordBatch,
    place: FilePlace<'_>,
) -> Result<RecordBatch> {
    let mut columns: Vec<ArrayRef> = Vec::with_capacity(target.fields().len());
    for field in target.fields() {
        if let Some(col) = batch.column_by_name(field.name()) {
            columns.push(col.clone());
            continue;
        }
        let newer = table
            .added_column(field.name())
            .filter(|c| c.since_version > place.schema_version);
        if let Some(added) = newer {
            columns.push(added.default.array(batch.num_rows()));
            continue;
        }
        let value = place
            .partition
            .get(field.name())
            .ok_or_else(|| StoreError::SchemaMismatch {
                table,
                reason: format!(
                    "column {} is neither in the file (schema version {}) nor in its partition path",
                    field.name(),
                    place.schema_version
                ),
            })?;
        columns.push(partition_array(
            table,
            field.data_type(),
            field.name(),
            value,
            batch.num_rows(),
        )?);
    }
    Ok(RecordBatch::try_new(target.clone(), columns)?)
}

fn partition_array(table: Table, ty: &DataType, name: &str, value: &str, rows: usize) -> Result<ArrayRef> {
    match ty {
        DataType::UInt32 => {
            let v: u32 = value.parse().map_err(|_| StoreError::SchemaMismatch {
                table,
                reason: format!("partition value {name}={value} is not a u32"),
            })?;
            Ok(Arc::new(UInt32Array::from(vec![v; rows])))
        }
        other => Err(StoreError::SchemaMismatch {
            table,
            reason: format!("partition column {name} of type {other} is not supported"),
        }),
    }
}
