//! The episode store: Hive-partitioned Parquet tables (`episodes`, `transitions`, `frames`) under a
//! root that is a local path or an object-store URL, changed only by atomic, versioned snapshots.
//!
//! A write stages its files under `_staging/<write id>/`, then commits by creating one manifest
//! file, `_snapshots/<id>.json`, that names every live file with its row count, size, hash and
//! schema version, and its parent snapshot. Creating that file is the only atomic step: a writer
//! killed before it changes nothing visible; two writers racing for the same id cannot both win.
//! After the commit, staged files are moved into their table folders; readers of a snapshot whose
//! moves are still pending read the staged copies, and the next writer finishes the moves.
//!
//! The files are plain Parquet (zstd, row groups, page statistics and page index), readable by
//! DuckDB, Polars, pyarrow or DataFusion with `hive_partitioning` and no ropeline code.
//!
//! This crate does not know what rows mean: stages build the record batches (with the schemas of
//! `ropeline-schemas`) and decide what to write; the store only keeps them safe and findable.

mod check;
pub mod error;
pub mod fetch;
pub mod frames;
pub mod fsutil;
pub mod layout;
pub mod manifest;
pub mod parquet_io;
mod probe;
mod root;
mod snapshot_id;
mod store;
mod vacuum;

pub use check::{CheckReport, Problem, ProblemKind};
pub use error::{Result, StoreError};
pub use layout::{SideFolder, StoreLayout};
pub use manifest::{FileEntry, Manifest, PendingMove, SnapshotId};
pub use parquet_io::{ScanOptions, WriteOptions};
pub use store::{Snapshot, Store, Transaction};
pub use vacuum::{VACUUM_DIR, VacuumReport};
