//! Snapshot manifests: the single source of truth of what a store contains.
//!
//! A manifest names every live file of every table, with its row count, size and BLAKE3 hash, the
//! schema version of each table, and its parent snapshot. Committing a snapshot is creating its
//! manifest file, `_snapshots/<id, 20 digits>.json`, with create-if-absent semantics: it either
//! appears whole or not at all, and of two writers racing for the same id exactly one wins.

use std::collections::BTreeMap;

use ropeline_schemas::Table;
use serde::{Deserialize, Serialize};

use crate::error::{Result, StoreError};
pub use crate::snapshot_id::{SNAPSHOT_DIR, SnapshotId};

/// Version of the manifest format itself (not of the tables).
pub const MANIFEST_FORMAT: u32 = 1;

/// Folder where writers put files before committing them. Engines ignore `_`-prefixed folders.
pub const STAGING_DIR: &str = "_staging";

/// One live Parquet file of a table.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileEntry {
    pub table: Table,
    /// Object path relative to the store root, e.g. `transitions/round=0/part-<hash>.parquet`.
    pub path: String,
    /// Hive partition values, e.g. `round -> "0"`.
    pub partition: BTreeMap<String, String>,
    pub rows: u64,
    pub bytes: u64,
    /// BLAKE3 of the file's bytes, 64 lowercase hex digits.
    pub blake3: String,
    pub schema_version: u32,
    /// Free-form lineage tags set by the writing stage, e.g. `source_file_hash`.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub tags: BTreeMap<String, String>,
}

/// A file the committing writer had not yet moved from staging into its table folder. Readers
/// fall back to `staged_path` until the move is done; the next writer completes it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PendingMove {
    pub staged_path: String,
    pub path: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: u32,
    pub id: SnapshotId,
    pub parent: Option<SnapshotId>,
    /// RFC 3339 wall-clock time of the commit (informational only).
    pub committed_at: String,
    /// What made the snapshot, e.g. `init`, `ingest`, `write`.
    pub operation: String,
    /// Schema version of every table at this snapshot.
    pub schema_versions: BTreeMap<Table, u32>,
    pub files: Vec<FileEntry>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub pending_moves: Vec<PendingMove>,
    /// Store-level facts the stages keep, e.g. `ingested/<source hash>` → a JSON summary.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub annotations: BTreeMap<String, String>,
}

impl Manifest {
    pub fn empty(id: SnapshotId, committed_at: String) -> Self {
        Manifest {
            format: MANIFEST_FORMAT,
            id,
            parent: None,
            committed_at,
            operation: "init".into(),
            schema_versions: Table::ALL.iter().map(|t| (*t, t.version())).collect(),
            files: Vec::new(),
            pending_moves: Vec::new(),
            annotations: BTreeMap::new(),
        }
    }

    pub fn files_of(&self, table: Table) -> impl Iterator<Item = &FileEntry> {
        self.files.iter().filter(move |f| f.table == table)
    }

    pub fn rows_of(&self, table: Table) -> u64 {
        self.files_of(table).map(|f| f.rows).sum()
    }

    pub fn bytes_of(&self, table: Table) -> u64 {
        self.files_of(table).map(|f| f.bytes).sum()
    }

    pub fn to_json(&self) -> Vec<u8> {
        // Serialising plain data with string keys cannot fail.
        serde_json::to_vec_pretty(self).unwrap_or_default()
    }

    /// Parses and validates a manifest read from `path`.
    pub fn from_json(path: &str, bytes: &[u8]) -> Result<Self> {
        let m: Manifest = serde_json::from_slice(bytes).map_err(|e| StoreError::CorruptManifest {
            path: path.to_string(),
            reason: e.to_string(),
        })?;
        if m.format != MANIFEST_FORMAT {
            return Err(StoreError::UnknownManifestFormat {
                path: path.into(),
                found: m.format,
                supported: MANIFEST_FORMAT,
            });
        }
        if SnapshotId::from_manifest_name(path.rsplit('/').next().unwrap_or_default()) != Some(m.id) {
            return Err(StoreError::CorruptManifest {
                path: path.into(),
                reason: format!("it says it is snapshot {}, but its name says otherwise", m.id),
            });
        }
        for (table, &found) in &m.schema_versions {
            if !table.readable_versions().contains(&found) {
                let r = table.readable_versions();
                return Err(StoreError::UnknownSchemaVersion {
                    snapshot: m.id,
                    table: *table,
                    found,
                    readable: format!("{}..={}", r.start(), r.end()),
                });
            }
        }
        // A file written by a newer build may hold columns this build would misread.
        for f in &m.files {
            if !f.table.readable_versions().contains(&f.schema_version) {
                let r = f.table.readable_versions();
                return Err(StoreError::UnknownSchemaVersion {
                    snapshot: m.id,
                    table: f.table,
                    found: f.schema_version,
                    readable: format!("{}..={}", r.start(), r.end()),
                });
            }
        }
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manifest_names_round_trip() {
        let id = SnapshotId(42);
        let path = id.manifest_path();
        assert_eq!(path, "_snapshots/00000000000000000042.json");
        assert_eq!(
            SnapshotId::from_manifest_name(path.rsplit('/').next().unwrap()),
            Some(id)
        );
        assert_eq!(SnapshotId::from_manifest_name("00000000000000000042.json#1"), None);
        assert_eq!(SnapshotId::from_manifest_name("42.json"), None);
    }

    #[test]
    fn json_round_trips_and_rejects_bad_input() {
        let m = Manifest::empty(SnapshotId(0), "2026-01-01T00:00:00Z".into());
        let path = SnapshotId(0).manifest_path();
        assert_eq!(Manifest::from_json(&path, &m.to_json()).unwrap(), m);
        assert!(matches!(
            Manifest::from_json(&path, b"{ nope"),
            Err(StoreError::CorruptManifest { .. })
        ));
        let wrong_name = SnapshotId(3).manifest_path();
        assert!(matches!(
            Manifest::from_json(&wrong_name, &m.to_json()),
            Err(StoreError::CorruptManifest { .. })
        ));
        let mut future = m.clone();
        future.schema_versions.insert(Table::Transitions, 99);
        assert!(matches!(
            Manifest::from_json(&path, &future.to_json()),
            Err(StoreError::UnknownSchemaVersion { found: 99, .. })
        ));
    }
}
