//! Vacuum: forgetting old snapshots and deleting the table files no kept snapshot names, while
//! other writers may be committing.
//!
//! Why it is safe against a concurrent writer: a file reaches a table folder only by the move
//! that follows its snapshot's manifest, so every file the vacuum lists (step 1) belongs to a
//! manifest that already exists when the manifests are read (step 2). The one hazard is a file
//! name reused by a newer commit: names are content hashes, and a commit whose file is already in
//! place drops its staged copy. So doomed files are first moved aside into `_vacuum/<id>/`
//! (step 3), the snapshots are read again (step 4), and a file any newer snapshot names is moved
//! back before the aside folder is deleted (step 5). A commit after step 4 finds its file absent
//! and moves its own staged copy in.
//!
//! Readers pinned to a forgotten snapshot lose it: that is what `keep` chooses.

use std::collections::BTreeSet;

use ropeline_schemas::Table;

use crate::error::{Result, StoreError};
use crate::manifest::{Manifest, SnapshotId};
use crate::store::{Renamed, Store};

/// Where doomed files wait while the snapshots are read a second time.
pub const VACUUM_DIR: &str = "_vacuum";

/// What a vacuum removed (or, dry, would remove).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct VacuumReport {
    pub kept_snapshots: Vec<SnapshotId>,
    pub forgotten_snapshots: Vec<SnapshotId>,
    /// Table files deleted, relative to the root.
    pub deleted_files: Vec<String>,
    pub deleted_bytes: u64,
    /// Doomed files a snapshot committed during the vacuum named, put back.
    pub restored_files: Vec<String>,
    pub dry_run: bool,
}

impl Store {
    /// Keeps the newest `keep` snapshots (at least 1), forgets the older ones and deletes every
    /// table file none of the kept snapshots names. `dry_run` changes nothing and reports what
    /// would go.
    pub fn vacuum(&self, keep: usize, dry_run: bool) -> Result<VacuumReport> {
        if keep == 0 {
            return Err(StoreError::InvalidChange(
                "vacuum must keep at least the newest snapshot: pass --keep 1 or more".into(),
            ));
        }
        // Step 1: list before reading manifests (see the module's comment).
        let mut listed = Vec::new();
        for table in Table::ALL {
            listed.extend(self.list_with_sizes(table.name())?);
        }
        // Step 2.
        let ids = self.snapshots()?;
        let split = ids.len().saturating_sub(keep);
        let (forgotten, kept) = ids.split_at(split);
        let mut named = BTreeSet::new();
        for &id in kept {
            add_names(&mut named, &self.manifest(id)?);
        }
        let doomed: Vec<(String, u64)> = listed.into_iter().filter(|(p, _)| !named.contains(p)).collect();
        let mut report = VacuumReport {
            kept_snapshots: kept.to_vec(),
            forgotten_snapshots: forgotten.to_vec(),
            deleted_files: Vec::new(),
            deleted_bytes: 0,
            restored_files: Vec::new(),
            dry_run,
        };
        if dry_run {
            report.deleted_bytes = doomed.iter().map(|(_, b)| b).sum();
            report.deleted_files = doomed.into_iter().map(|(p, _)| p).collect();
            return Ok(report);
        }
        // Forgotten manifests go first: a crash later leaves only unnamed files, which the next
        // vacuum deletes.
        for id in forgotten {
            self.delete_if_present(&id.manifest_path())?;
        }
        // Step 3.
        let aside = format!("{VACUUM_DIR}/{}", vacuum_id());
        let mut moved = Vec::with_capacity(doomed.len());
        for (path, bytes) in doomed {
            let parked = format!("{aside}/{path}");
            if self.rename_unless_present(&path, &parked)? == Renamed::Moved {
                moved.push((path, parked, bytes));
            }
        }
        // Step 4: any snapshot committed since step 2 names what it needs.
        let newest_kept = kept.last().copied();
        for id in self.snapshots()? {
            if Some(id) > newest_kept {
                add_names(&mut named, &self.manifest(id)?);
            }
        }
        // Step 5.
        for (path, parked, bytes) in moved {
            if named.contains(&path) {
                match self.rename_unless_present(&parked, &path)? {
                    Renamed::Moved => {}
                    Renamed::TargetPresent => self.delete_if_present(&parked)?,
                    // A writer finishing its move took it back first.
                    Renamed::SourceMissing => {}
                }
                report.restored_files.push(path);
            } else {
                self.delete_if_present(&parked)?;
                report.deleted_bytes += bytes;
                report.deleted_files.push(path);
            }
        }
        Ok(report)
    }
}

impl Store {
    /// Where a running vacuum has parked `path` (relative to the root), if one has: a file a
    /// newer snapshot names may sit there until the vacuum puts it back, and is the same bytes
    /// (names are content hashes), so readers and the pending-move step may use it.
    pub(crate) fn parked_copy(&self, path: &str) -> Result<Option<String>> {
        let suffix = format!("/{path}");
        Ok(self
            .list_with_sizes(VACUUM_DIR)?
            .into_iter()
            .map(|(p, _)| p)
            .find(|p| p.ends_with(&suffix)))
    }
}

/// Every table file a manifest needs: its live files and the targets of its pending moves.
fn add_names(named: &mut BTreeSet<String>, m: &Manifest) {
    named.extend(m.files.iter().map(|f| f.path.clone()));
    named.extend(m.pending_moves.iter().map(|mv| mv.path.clone()));
}

/// A name for this vacuum's aside folder, unique per process and moment.
fn vacuum_id() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    format!("{nanos}-{}", std::process::id())
}
