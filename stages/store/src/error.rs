//! Errors of the episode store. Each message names the store, the snapshot or file, and what to do.

use ropeline_schemas::Table;

use crate::snapshot_id::SnapshotId;

pub type Result<T, E = StoreError> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("store root {root} is a file, not a directory: pass a directory path or an object-store URL")]
    RootIsAFile { root: String },
    #[error("no ropeline store at {root}: create one with `ropeline --store {root} store init`")]
    NotAStore { root: String },
    #[error("a ropeline store already exists at {root} (snapshot {latest}); use it, or pick another path")]
    AlreadyAStore { root: String, latest: SnapshotId },
    #[error("store root {root} is not usable: {reason}")]
    BadRoot { root: String, reason: String },
    #[error("the store root {root} is not a local directory; pass {flag} for {what}")]
    SideFolderNotLocal {
        root: String,
        what: &'static str,
        flag: String,
    },
    #[error(
        "snapshot manifest {path} is corrupt ({reason}); run `ropeline store check` and restore the file from a backup, or move it aside to fall back to the previous snapshot"
    )]
    CorruptManifest { path: String, reason: String },
    #[error(
        "snapshot {snapshot} uses {table} schema version {found}, but this ropeline reads versions {readable}: upgrade ropeline to read this store"
    )]
    UnknownSchemaVersion {
        snapshot: SnapshotId,
        table: Table,
        found: u32,
        readable: String,
    },
    #[error(
        "snapshot manifest {path} has format version {found}; this ropeline reads format {supported}: upgrade ropeline"
    )]
    UnknownManifestFormat { path: String, found: u32, supported: u32 },
    #[error("snapshot {0} does not exist in this store: list them with `ropeline store snapshots`")]
    NoSuchSnapshot(SnapshotId),
    #[error(
        "commit conflict: this write started from snapshot {base}, but another writer committed snapshot {winner} first; nothing was committed, rerun the job to apply it on top"
    )]
    CommitConflict { base: SnapshotId, winner: SnapshotId },
    #[error(
        "the object store at {root} lacks what the store's commit needs: {missing}; nothing was \
         committed. Commits need conditional puts (PutObject with `If-None-Match: *`) and \
         create-if-absent copies (a multipart copy, UploadPartCopy, completed with \
         `If-None-Match: *`), which AWS S3, MinIO, Ceph RGW, Cloudflare R2 and moto have: put the \
         store on one of those"
    )]
    ServerLacksFeatures { root: String, missing: String },
    #[error("cannot commit: {0}")]
    InvalidChange(String),
    #[error("batch for table {table} does not match its schema: {reason}")]
    SchemaMismatch { table: Table, reason: String },
    #[error("file {path} of snapshot {snapshot} is missing: run `ropeline store check` for a full report")]
    MissingFile { snapshot: SnapshotId, path: String },
    #[error("file {path} is not valid Parquet: {reason}")]
    BadParquet { path: String, reason: String },
    #[error(
        "could not write {path} in the store at {root}: {source}; nothing committed is lost \
         (if the disk is full, free space and run the command again)"
    )]
    WriteFailed {
        root: String,
        path: String,
        #[source]
        source: object_store::Error,
    },
    #[error("object store error at {root}: {source}")]
    ObjectStore {
        root: String,
        #[source]
        source: object_store::Error,
    },
    #[error("parquet error: {0}")]
    Parquet(#[from] parquet::errors::ParquetError),
    #[error("arrow error: {0}")]
    Arrow(#[from] arrow::error::ArrowError),
    #[error("I/O error at {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}
