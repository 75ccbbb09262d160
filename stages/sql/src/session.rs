//! A DataFusion session over one pinned snapshot, and running one statement in it.

use std::io::Write;
use std::sync::Arc;

use arrow::array::RecordBatch;
use arrow::datatypes::SchemaRef;
use datafusion::dataframe::DataFrame;
use datafusion::execution::object_store::ObjectStoreUrl;
use datafusion::prelude::{SQLOptions, SessionConfig, SessionContext};
use ropeline_schemas::Table;
use ropeline_store::{SnapshotId, Store};

use crate::error::{Result, SqlError};
use crate::output::{Format, ResultWriter};
use crate::table::{LiveFile, SnapshotTable};

/// The tables a query can name, as registered.
pub const TABLES: [Table; 3] = Table::ALL;

/// Where the store's objects are registered with DataFusion (a name, never fetched).
const STORE_URL: &str = "ropeline://store";

/// A snapshot pinned for queries: its tables registered over exactly its live files.
pub struct SqlSession {
    ctx: SessionContext,
    rt: tokio::runtime::Runtime,
    snapshot: SnapshotId,
}

impl std::fmt::Debug for SqlSession {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SqlSession").field("snapshot", &self.snapshot).finish()
    }
}

impl SqlSession {
    /// Pins `snapshot` (the latest when `None`) of `store` and registers every table. Blocks;
    /// call it from a plain thread (the store runs its own runtime), not from async code.
    pub fn open(store: &Store, snapshot: Option<SnapshotId>) -> Result<Self> {
        let id = match snapshot {
            Some(id) => id,
            None => store.latest()?,
        };
        let snap = store.snapshot(id)?;
        let (object_store, _prefix) = store.connect_for_engine()?;
        let url = ObjectStoreUrl::parse(STORE_URL).map_err(SqlError::from_datafusion)?;
        let config = SessionConfig::new()
            .with_information_schema(true)
            .with_default_catalog_and_schema("ropeline", "store");
        let ctx = SessionContext::new_with_config(config);
        ctx.register_object_store(url.as_ref(), object_store);
        for table in TABLES {
            let files = snap
                .live_objects(Some(table))?
                .into_iter()
                .map(|(entry, location)| LiveFile::new(table, entry, location))
                .collect::<Result<Vec<_>>>()?;
            let provider = SnapshotTable::new(table, url.clone(), files);
            ctx.register_table(table.name(), Arc::new(provider))
                .map_err(SqlError::from_datafusion)?;
        }
        // The engine's own runtime; the store's calls above ran on the store's, and finished.
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(std::thread::available_parallelism().map_or(2, |n| n.get()))
            .enable_all()
            .build()
            .map_err(SqlError::Runtime)?;
        Ok(SqlSession { ctx, rt, snapshot: id })
    }

    /// The pinned snapshot.
    pub fn snapshot(&self) -> SnapshotId {
        self.snapshot
    }

    /// Runs one read-only SQL statement (`SELECT`, `WITH`, `EXPLAIN`, `SHOW`/`DESCRIBE`) and
    /// writes its answer to `out` in `format`; returns the number of rows written. Statements that
    /// would change anything (DDL, DML, `COPY`, `SET`) are refused as bad queries.
    pub fn run(&self, sql: &str, format: Format, out: &mut dyn Write) -> Result<u64> {
        self.rt.block_on(self.run_async(sql, format, out))
    }

    /// Runs one read-only statement and returns its whole answer (for callers that compute on it;
    /// `run` streams instead).
    pub fn query(&self, sql: &str) -> Result<(SchemaRef, Vec<RecordBatch>)> {
        self.rt.block_on(async {
            let frame = self.plan(sql).await?;
            let schema = Arc::new(frame.schema().as_arrow().clone());
            let batches = frame.collect().await.map_err(SqlError::from_datafusion)?;
            Ok((schema, batches))
        })
    }

    async fn run_async(&self, sql: &str, format: Format, out: &mut dyn Write) -> Result<u64> {
        use futures::StreamExt;

        let frame = self.plan(sql).await?;
        let schema = Arc::new(frame.schema().as_arrow().clone());
        let mut writer = ResultWriter::new(format, schema, out)?;
        let mut stream = frame.execute_stream().await.map_err(SqlError::from_datafusion)?;
        let mut rows = 0;
        while let Some(batch) = stream.next().await {
            let batch = batch.map_err(SqlError::from_datafusion)?;
            rows += batch.num_rows() as u64;
            writer.write(&batch)?;
        }
        writer.finish()?;
        Ok(rows)
    }

    /// Parses, plans (naming an unknown table if that is why planning failed) and refuses
    /// anything that is not a read.
    async fn plan(&self, sql: &str) -> Result<DataFrame> {
        let state = self.ctx.state();
        let dialect = state.config().options().sql_parser.dialect;
        let statement = state
            .sql_to_statement(sql, &dialect)
            .map_err(SqlError::from_datafusion)?;
        let references = state
            .resolve_table_references(&statement)
            .map_err(SqlError::from_datafusion)?;
        let plan = match state.statement_to_plan(statement).await {
            Ok(plan) => plan,
            Err(e) => {
                // Name the table a query could not find, rather than DataFusion's qualified name.
                for reference in references {
                    if !self.ctx.table_exist(reference.clone()).unwrap_or(true) {
                        return Err(SqlError::UnknownTable {
                            name: reference.to_string(),
                        });
                    }
                }
                return Err(SqlError::from_datafusion(e));
            }
        };
        let read_only = SQLOptions::new()
            .with_allow_ddl(false)
            .with_allow_dml(false)
            .with_allow_copy(false)
            .with_allow_statements(false);
        read_only.verify_plan(&plan).map_err(|e| SqlError::BadQuery {
            reason: format!("{}; `ropeline sql` only reads the store", e.find_root()),
        })?;
        self.ctx
            .execute_logical_plan(plan)
            .await
            .map_err(SqlError::from_datafusion)
    }
}
