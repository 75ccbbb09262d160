//! Errors that stop a run (damaged input is not one of them: it is reported and counted).

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    #[error("input {path} does not exist or cannot be read: {source}; check the path")]
    Input { path: PathBuf, source: std::io::Error },
    #[error("no MCAP files (*.mcap) found under {0}; pass log files or folders that hold them")]
    NothingToIngest(String),
    #[error("the store failed: {0}")]
    Store(#[from] ropeline_store::StoreError),
    #[error("building {table} rows of {file} failed: {source}")]
    Rows {
        table: &'static str,
        file: String,
        source: arrow::error::ArrowError,
    },
    #[error("starting {0} ingest worker threads failed: {1}")]
    Threads(usize, String),
}
