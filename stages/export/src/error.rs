//! What can go wrong in an export, each error saying what to do about it.

use std::path::PathBuf;

use ropeline_store::{SnapshotId, StoreError};

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("store table {table}, column {reason}; is the store's schema current (`ropeline store check`)?")]
    Column { table: &'static str, reason: String },
    #[error("invalid export options: {0}")]
    Options(String),
    #[error("--out {}: {reason}; choose a new folder or remove it", path.display())]
    OutExists { path: PathBuf, reason: String },
    #[error("snapshot {0} holds no transitions, so there is nothing to export; ingest logs first")]
    Empty(SnapshotId),
    #[error(
        "transition {transition} names episode {episode}, which snapshot {snapshot} has no row for; \
         run `ropeline store check`"
    )]
    OrphanTransition {
        snapshot: SnapshotId,
        transition: String,
        episode: String,
    },
    #[error("episode {episode} has step {step} twice (transitions {first} and {second}); run `ropeline store check`")]
    DuplicateStep {
        episode: String,
        step: u32,
        first: String,
        second: String,
    },
    #[error(
        "transition {transition} names before frame {frame}, which snapshot {snapshot} does not hold; \
         run `ropeline store check`"
    )]
    MissingFrame {
        snapshot: SnapshotId,
        transition: String,
        frame: String,
    },
    #[error("frame {frame} (store file {file}): {reason}")]
    Frame {
        frame: String,
        file: String,
        reason: String,
    },
    #[error(
        "frame {frame} is {got} pixels but frame {first} is {want}: a LeRobot image feature has one shape; \
         export a snapshot of one camera size"
    )]
    MixedSizes {
        first: String,
        want: String,
        frame: String,
        got: String,
    },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("writing {}: {source}", path.display())]
    Parquet {
        path: PathBuf,
        #[source]
        source: parquet::errors::ParquetError,
    },
    #[error("building {what}: {source}")]
    Arrow {
        what: String,
        #[source]
        source: arrow::error::ArrowError,
    },
}

pub type Result<T> = std::result::Result<T, ExportError>;

pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> ExportError {
    let path = path.into();
    move |source| ExportError::Io { path, source }
}

pub(crate) fn column(table: &'static str) -> impl Fn(ropeline_schemas::rows::ColumnError) -> ExportError {
    move |e| ExportError::Column {
        table,
        reason: e.to_string(),
    }
}

impl From<ropeline_store::frames::FrameColumnError> for ExportError {
    fn from(e: ropeline_store::frames::FrameColumnError) -> Self {
        column("frames")(e.source)
    }
}
