//! SQL over a pinned snapshot of the episode store, with DataFusion: `ropeline sql`.
//!
//! [`SqlSession::open`] pins a snapshot and registers each store table (`episodes`,
//! `transitions`, `frames`) as a DataFusion table over exactly the files that snapshot's manifest
//! names (the staged copy while a move is pending), so replaced and orphaned files in the table
//! folders are never read. A table shows the columns the store's own reader returns, in the same
//! order and types: the partition column (`round`) comes from the manifest entry, not from
//! parsing paths, and a column added after a file's schema version reads as its default, not as
//! NULL. [`SqlSession::run`] plans one read-only statement and writes its result as a table, CSV
//! or JSON.
//!
//! This crate does not write to the store (DDL, DML and `COPY` are refused), does not know what
//! the rows mean, and does not parse arguments or print anything but the query's answer.
//! DataFusion is built here only, on the workspace's arrow, parquet and object_store, so no other
//! crate pays its compile time.

mod error;
mod output;
mod session;
mod table;

pub use error::{Result, SqlError};
pub use output::Format;
pub use session::{SqlSession, TABLES};
