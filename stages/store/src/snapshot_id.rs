//! Snapshot ids and where their manifests live: below both the manifest and the errors that name
//! snapshots.

use serde::{Deserialize, Serialize};

/// Folder of snapshot manifests.
pub const SNAPSHOT_DIR: &str = "_snapshots";

/// The id of a committed snapshot: 0 for the empty store `init` creates, then 1, 2, ...
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct SnapshotId(pub u64);

impl SnapshotId {
    pub fn next(self) -> Self {
        SnapshotId(self.0 + 1)
    }

    /// Object name of this snapshot's manifest, relative to the store root.
    pub fn manifest_path(self) -> String {
        format!("{SNAPSHOT_DIR}/{:020}.json", self.0)
    }

    /// Parses a manifest object name (`00000000000000000007.json`); other names are not manifests.
    pub fn from_manifest_name(name: &str) -> Option<Self> {
        let digits = name.strip_suffix(".json")?;
        if digits.len() != 20 || !digits.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        digits.parse().ok().map(SnapshotId)
    }
}

impl std::fmt::Display for SnapshotId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

impl std::str::FromStr for SnapshotId {
    type Err = std::num::ParseIntError;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        s.parse().map(SnapshotId)
    }
}
