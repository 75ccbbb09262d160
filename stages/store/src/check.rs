//! `store check`: verifies every file of a snapshot against its manifest entry.

use bytes::Bytes;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde::Serialize;

use crate::error::{Result, StoreError};
use crate::manifest::{FileEntry, PendingMove, SnapshotId};
use crate::store::{Store, check_fields};

#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ProblemKind {
    Missing,
    SizeMismatch,
    HashMismatch,
    NotParquet,
    SchemaMismatch,
    RowCountMismatch,
}

#[derive(Debug, Clone, Serialize)]
pub struct Problem {
    pub path: String,
    pub kind: ProblemKind,
    pub detail: String,
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {:?}: {}", self.path, self.kind, self.detail)
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct CheckReport {
    pub snapshot: SnapshotId,
    pub files_checked: usize,
    pub bytes_checked: u64,
    pub problems: Vec<Problem>,
    /// Committed files still only at their staged paths (a writer was stopped between its commit
    /// and its moves). No damage: ropeline's readers and `store files` read the staged copies, and
    /// the next writer, or [`Store::finish_moves`], moves them; an engine reading the manifest's
    /// paths would miss them until then.
    pub pending_moves: Vec<PendingMove>,
}

impl CheckReport {
    /// Whether every file is sound (pending moves are not damage).
    pub fn is_ok(&self) -> bool {
        self.problems.is_empty()
    }
}

impl Store {
    /// Reads every file of the snapshot and compares its size, BLAKE3 hash, Parquet schema and
    /// row count with the manifest. Problems are collected, not raised: the report lists them all.
    pub fn check(&self, id: SnapshotId) -> Result<CheckReport> {
        let snap = self.snapshot(id)?;
        let mut report = CheckReport {
            snapshot: id,
            files_checked: 0,
            bytes_checked: 0,
            problems: Vec::new(),
            pending_moves: snap.unfinished_moves()?.into_iter().cloned().collect(),
        };
        for entry in &snap.manifest().files {
            report.files_checked += 1;
            let bytes = match snap.read_file_bytes(entry) {
                Ok(b) => b,
                Err(StoreError::MissingFile { .. }) => {
                    report
                        .problems
                        .push(problem(entry, ProblemKind::Missing, "the file does not exist".into()));
                    continue;
                }
                Err(e) => return Err(e),
            };
            report.bytes_checked += bytes.len() as u64;
            report.problems.extend(check_file(entry, bytes));
        }
        Ok(report)
    }
}

fn problem(entry: &FileEntry, kind: ProblemKind, detail: String) -> Problem {
    Problem {
        path: entry.path.clone(),
        kind,
        detail,
    }
}

fn check_file(entry: &FileEntry, bytes: Bytes) -> Vec<Problem> {
    let mut out = Vec::new();
    if bytes.len() as u64 != entry.bytes {
        out.push(problem(
            entry,
            ProblemKind::SizeMismatch,
            format!("{} bytes, manifest says {}", bytes.len(), entry.bytes),
        ));
    }
    let hash = blake3::hash(&bytes).to_hex().to_string();
    if hash != entry.blake3 {
        out.push(problem(
            entry,
            ProblemKind::HashMismatch,
            format!("BLAKE3 {hash}, manifest says {}", entry.blake3),
        ));
    }
    let builder = match ParquetRecordBatchReaderBuilder::try_new(bytes) {
        Ok(b) => b,
        Err(e) => {
            out.push(problem(entry, ProblemKind::NotParquet, e.to_string()));
            return out;
        }
    };
    // A file is checked against the schema of the version it was written at, not today's.
    if let Err(why) = check_fields(&entry.table.file_schema_at(entry.schema_version), builder.schema()) {
        out.push(problem(entry, ProblemKind::SchemaMismatch, why));
    }
    let rows = builder.metadata().file_metadata().num_rows() as u64;
    if rows != entry.rows {
        out.push(problem(
            entry,
            ProblemKind::RowCountMismatch,
            format!("{rows} rows, manifest says {}", entry.rows),
        ));
    }
    out
}
