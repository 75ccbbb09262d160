//! The errors of building and reading shard sets.

use std::path::PathBuf;

use ropeline_store::StoreError;

#[derive(Debug, thiserror::Error)]
pub enum ShardError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("shard set file {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("store column {column}: {reason}; is the store's schema current (`ropeline store check`)?")]
    BadColumn { column: &'static str, reason: String },
    #[error("invalid shard configuration: {0}; fix the `[shard]` section or the `ropeline shard` flags")]
    BadConfig(String),
    #[error("invalid read options: {0}")]
    BadReadOptions(String),
    #[error("cannot decode a {encoding:?} frame: {reason}")]
    Decode { encoding: String, reason: String },
    #[error(
        "shard file {path} is corrupt ({reason}); delete its set directory and run `ropeline shard` again \
         to rebuild it"
    )]
    CorruptShard { path: PathBuf, reason: String },
    #[error(
        "{path} is not a valid shard manifest ({reason}); delete its set directory and run `ropeline shard` \
         again to rebuild it"
    )]
    BadManifest { path: PathBuf, reason: String },
}

pub type Result<T> = std::result::Result<T, ShardError>;

pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> ShardError {
    let path = path.into();
    move |source| ShardError::Io { path, source }
}

impl From<ropeline_store::frames::FrameColumnError> for ShardError {
    fn from(e: ropeline_store::frames::FrameColumnError) -> Self {
        ShardError::BadColumn {
            column: e.column,
            reason: e.source.to_string(),
        }
    }
}
