//! One store table at one snapshot as a DataFusion table: the manifest's live files, their
//! partition values from the manifest, the store's logical column order, and defaults for
//! columns newer than a file.

use std::sync::Arc;

use arrow::datatypes::{FieldRef, SchemaRef};
use datafusion::catalog::{Session, TableProvider};
use datafusion::common::tree_node::{Transformed, TransformedResult, TreeNode};
use datafusion::common::{DFSchema, ScalarValue};
use datafusion::datasource::file_format::FileFormat;
use datafusion::datasource::file_format::parquet::ParquetFormat;
use datafusion::datasource::listing::PartitionedFile;
use datafusion::datasource::physical_plan::{FileGroup, FileScanConfigBuilder, ParquetSource};
use datafusion::datasource::table_schema::TableSchema;
use datafusion::error::Result as DfResult;
use datafusion::execution::object_store::ObjectStoreUrl;
use datafusion::logical_expr::utils::conjunction;
use datafusion::logical_expr::{Expr, TableProviderFilterPushDown, TableType};
use datafusion::physical_expr::PhysicalExpr;
use datafusion::physical_expr::expressions::{Column, lit};
use datafusion::physical_expr_adapter::{
    DefaultPhysicalExprAdapterFactory, PhysicalExprAdapter, PhysicalExprAdapterFactory,
};
use datafusion::physical_plan::ExecutionPlan;
use datafusion::physical_plan::empty::EmptyExec;
use object_store::ObjectMeta;
use object_store::path::Path as ObjectPath;
use ropeline_schemas::Table;
use ropeline_schemas::tables::AddedColumn;
use ropeline_store::FileEntry;

use crate::error::{Result, SqlError};

/// A live file: where it is in the engine's object store, and its manifest entry's facts.
#[derive(Debug, Clone)]
pub(crate) struct LiveFile {
    pub location: ObjectPath,
    pub bytes: u64,
    /// One value per partition column of the table, in `Table::partition_columns` order.
    pub partition_values: Vec<ScalarValue>,
}

impl LiveFile {
    pub(crate) fn new(table: Table, entry: &FileEntry, location: ObjectPath) -> Result<Self> {
        let logical = table.schema();
        let partition_values = table
            .partition_columns()
            .iter()
            .map(|name| {
                let raw = entry
                    .partition
                    .get(*name)
                    .ok_or_else(|| bad_entry(entry, name, "is missing"))?;
                let ty = logical
                    .field_with_name(name)
                    .map_err(|_| bad_entry(entry, name, "is not a column of the table"))?
                    .data_type();
                ScalarValue::try_from_string(raw.clone(), ty)
                    .map_err(|_| bad_entry(entry, name, &format!("`{raw}` is not a {ty}")))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(LiveFile {
            location,
            bytes: entry.bytes,
            partition_values,
        })
    }
}

fn bad_entry(entry: &FileEntry, column: &str, what: &str) -> SqlError {
    SqlError::Store(ropeline_store::StoreError::SchemaMismatch {
        table: entry.table,
        reason: format!(
            "the manifest's partition value {column} of {} {what}; run `ropeline store check`",
            entry.path
        ),
    })
}

/// A store table pinned at one snapshot.
#[derive(Debug)]
pub(crate) struct SnapshotTable {
    table: Table,
    /// The store reader's schema: every column, partition columns where the table puts them.
    logical: SchemaRef,
    /// DataFusion's order of the same columns: the file's columns, then the partition columns.
    scan_schema: TableSchema,
    /// For each logical column, its index in `scan_schema`'s table schema.
    to_scan: Vec<usize>,
    store_url: ObjectStoreUrl,
    files: Vec<LiveFile>,
}

impl SnapshotTable {
    pub(crate) fn new(table: Table, store_url: ObjectStoreUrl, files: Vec<LiveFile>) -> Self {
        let logical = table.schema();
        let partition_cols: Vec<FieldRef> = table
            .partition_columns()
            .iter()
            .filter_map(|name| logical.field_with_name(name).ok())
            .map(|f| Arc::new(f.clone()))
            .collect();
        let scan_schema = TableSchema::builder(table.file_schema())
            .with_table_partition_cols(partition_cols)
            .build();
        let scan = scan_schema.table_schema().clone();
        let to_scan = logical
            .fields()
            .iter()
            .map(|f| {
                scan.index_of(f.name())
                    .expect("the file and partition columns make up the table")
            })
            .collect();
        SnapshotTable {
            table,
            logical,
            scan_schema,
            to_scan,
            store_url,
            files,
        }
    }
}

#[async_trait::async_trait]
impl TableProvider for SnapshotTable {
    fn schema(&self) -> SchemaRef {
        self.logical.clone()
    }

    fn table_type(&self) -> TableType {
        TableType::Base
    }

    /// Filters go to the Parquet reader for pruning (row groups, pages, partitions), and are
    /// applied again above the scan, so they need not be exact here.
    fn supports_filters_pushdown(&self, filters: &[&Expr]) -> DfResult<Vec<TableProviderFilterPushDown>> {
        Ok(vec![TableProviderFilterPushDown::Inexact; filters.len()])
    }

    async fn scan(
        &self,
        state: &dyn Session,
        projection: Option<&[usize]>,
        filters: &[Expr],
        limit: Option<usize>,
    ) -> DfResult<Arc<dyn ExecutionPlan>> {
        let logical_indices: Vec<usize> = match projection {
            Some(p) => p.to_vec(),
            None => (0..self.logical.fields().len()).collect(),
        };
        if self.files.is_empty() {
            let projected = self.logical.project(&logical_indices)?;
            return Ok(Arc::new(EmptyExec::new(Arc::new(projected))));
        }
        let scan_indices: Vec<usize> = logical_indices.iter().map(|i| self.to_scan[*i]).collect();
        let mut source = ParquetSource::new(self.scan_schema.clone())
            .with_table_parquet_options(state.table_options().parquet.clone());
        if let Some(predicate) = conjunction(filters.iter().cloned()) {
            let df_schema = DFSchema::try_from(self.scan_schema.table_schema().as_ref().clone())?;
            source = source.with_predicate(state.create_physical_expr(predicate, &df_schema)?);
        }
        let partitions = state.config_options().execution.target_partitions.max(1);
        let files: Vec<PartitionedFile> = self
            .files
            .iter()
            .map(|f| {
                PartitionedFile::new_from_meta(ObjectMeta {
                    location: f.location.clone(),
                    last_modified: Default::default(),
                    size: f.bytes,
                    e_tag: None,
                    version: None,
                })
                .with_partition_values(f.partition_values.clone())
            })
            .collect();
        let groups = FileGroup::new(files).split_files(partitions);
        let config = FileScanConfigBuilder::new(self.store_url.clone(), Arc::new(source))
            .with_file_groups(groups)
            .with_projection_indices(Some(scan_indices))?
            .with_limit(limit)
            .with_expr_adapter(Some(Arc::new(DefaultsAdapterFactory { table: self.table })))
            .build();
        ParquetFormat::default()
            .with_options(state.table_options().parquet.clone())
            .create_physical_plan(state, config)
            .await
    }
}

/// Rewrites a reference to a column the file lacks because it was added after the file's schema
/// version into that column's default (as the store's reader fills it in); everything else goes
/// to DataFusion's default adapter (casts; a missing non-nullable column is an error there).
#[derive(Debug)]
struct DefaultsAdapterFactory {
    table: Table,
}

impl PhysicalExprAdapterFactory for DefaultsAdapterFactory {
    fn create(
        &self,
        logical_file_schema: SchemaRef,
        physical_file_schema: SchemaRef,
    ) -> DfResult<Arc<dyn PhysicalExprAdapter>> {
        let inner = DefaultPhysicalExprAdapterFactory.create(logical_file_schema, physical_file_schema.clone())?;
        Ok(Arc::new(DefaultsAdapter {
            table: self.table,
            physical: physical_file_schema,
            inner,
        }))
    }
}

#[derive(Debug)]
struct DefaultsAdapter {
    table: Table,
    physical: SchemaRef,
    inner: Arc<dyn PhysicalExprAdapter>,
}

impl PhysicalExprAdapter for DefaultsAdapter {
    fn rewrite(&self, expr: Arc<dyn PhysicalExpr>) -> DfResult<Arc<dyn PhysicalExpr>> {
        let filled = expr
            .transform(|e| {
                let Some(column) = e.downcast_ref::<Column>() else {
                    return Ok(Transformed::no(e));
                };
                if self.physical.index_of(column.name()).is_ok() {
                    return Ok(Transformed::no(e));
                }
                match self.table.added_column(column.name()) {
                    Some(added) => Ok(Transformed::yes(lit(default_value(added)?))),
                    None => Ok(Transformed::no(e)),
                }
            })
            .data()?;
        self.inner.rewrite(filled)
    }
}

/// The default an added column's rows read as in older files, as a scalar.
fn default_value(added: &AddedColumn) -> DfResult<ScalarValue> {
    ScalarValue::try_from_array(&added.default.array(1), 0)
}
