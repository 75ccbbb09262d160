//! The store's side folders: derived data kept beside the tables (indexes, shard sets, active
//! rounds, goal buffers, evaluation records) and the scheduled jobs' lock files. Manifests never
//! name them; engines never read them; `store check`, vacuum and gc never look in them.
//!
//! This is the one place that says where each lives, so no stage lays them out on its own:
//! - for a local store (a path or a `file://` URL) each is `<root>/<folder name>`;
//! - for a URL store the folders that hold files other programs open (indexes, shards, rounds,
//!   goal buffers) must be given a local directory by the user (the command's flag), because they
//!   are memory-mapped or streamed from local disk; small records (evaluations) are written
//!   through the object store itself ([`Store::put_side_object`](crate::Store::put_side_object));
//!   job locks have no place in a URL store (an `flock` needs a local file), so the job runner
//!   keeps those on the machine that runs the job.

use std::path::{Path, PathBuf};

use crate::error::{Result, StoreError};

/// One kind of side folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SideFolder {
    /// Nearest-neighbour indexes (`ropeline index build`).
    Indexes,
    /// Training shard sets, one folder per set id (`ropeline shard`).
    Shards,
    /// Active-collection rounds, one folder per round number.
    Rounds,
    /// Content-addressed goal buffers, one folder per buffer id.
    GoalBuffers,
    /// One JSON record per finished evaluation.
    Evaluations,
    /// The scheduled jobs' lock files, one per job, so every run on this store sees the others.
    Locks,
}

impl SideFolder {
    pub const ALL: [SideFolder; 6] = [
        SideFolder::Indexes,
        SideFolder::Shards,
        SideFolder::Rounds,
        SideFolder::GoalBuffers,
        SideFolder::Evaluations,
        SideFolder::Locks,
    ];

    /// The folder's name under the store root.
    pub const fn name(self) -> &'static str {
        match self {
            SideFolder::Indexes => "_indexes",
            SideFolder::Shards => "_shards",
            SideFolder::Rounds => "_rounds",
            SideFolder::GoalBuffers => "_goal_buffers",
            SideFolder::Evaluations => "_evaluations",
            SideFolder::Locks => "_locks",
        }
    }

    /// What the folder holds, for error messages.
    const fn what(self) -> &'static str {
        match self {
            SideFolder::Indexes => "the index files",
            SideFolder::Shards => "the shard files",
            SideFolder::Rounds => "the rounds",
            SideFolder::GoalBuffers => "the goal buffers",
            SideFolder::Evaluations => "the evaluation records",
            SideFolder::Locks => "the job locks",
        }
    }
}

/// Where a store root's side folders are on local disk.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoreLayout {
    root: String,
    local: Option<PathBuf>,
}

impl StoreLayout {
    /// The layout of the store at `root` (the store need not exist yet).
    pub fn of(root: &str) -> Self {
        let local = root_as_local_dir(root);
        Self {
            root: root.to_owned(),
            local,
        }
    }

    /// The store root's local directory, when it has one.
    pub fn local_root(&self) -> Option<&Path> {
        self.local.as_deref()
    }

    /// `folder` of a local store; `None` for a URL store, whose caller has a place of its own.
    pub fn local_folder(&self, folder: SideFolder) -> Option<PathBuf> {
        self.local.as_ref().map(|root| root.join(folder.name()))
    }

    /// `folder` of a local store; for a URL store an error naming `flag`, the option that gives
    /// the folder explicitly.
    pub fn local_dir(&self, folder: SideFolder, flag: &str) -> Result<PathBuf> {
        self.local_folder(folder).ok_or_else(|| StoreError::SideFolderNotLocal {
            root: self.root.clone(),
            what: folder.what(),
            flag: flag.to_owned(),
        })
    }

    /// `explicit` when given, else [`local_dir`](Self::local_dir).
    pub fn dir_or(&self, folder: SideFolder, explicit: Option<PathBuf>, flag: &str) -> Result<PathBuf> {
        match explicit {
            Some(dir) => Ok(dir),
            None => self.local_dir(folder, flag),
        }
    }
}

/// A local path, or a `file://` URL's path; `None` for any other URL.
fn root_as_local_dir(root: &str) -> Option<PathBuf> {
    let local = root.strip_prefix("file://").unwrap_or(root);
    (!local.contains("://")).then(|| PathBuf::from(local))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_stores_keep_every_side_folder_under_the_root() {
        let layout = StoreLayout::of("/data/store");
        for folder in SideFolder::ALL {
            assert_eq!(
                layout.local_dir(folder, "--x").unwrap(),
                Path::new("/data/store").join(folder.name())
            );
        }
        assert_eq!(
            StoreLayout::of("file:///data/store")
                .local_dir(SideFolder::Shards, "--x")
                .unwrap(),
            Path::new("/data/store/_shards")
        );
        assert_eq!(
            layout.local_folder(SideFolder::Locks),
            Some(Path::new("/data/store").join(SideFolder::Locks.name()))
        );
    }

    #[test]
    fn url_stores_need_an_explicit_folder_and_say_which_flag() {
        let layout = StoreLayout::of("memory://s");
        let err = layout
            .local_dir(SideFolder::Shards, "--shard-dir")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("memory://s") && err.contains("--shard-dir") && err.contains("shard files"),
            "{err}"
        );
        let given = layout
            .dir_or(SideFolder::Shards, Some(PathBuf::from("/tmp/s")), "--shard-dir")
            .unwrap();
        assert_eq!(given, Path::new("/tmp/s"));
        assert_eq!(layout.local_folder(SideFolder::Locks), None);
    }

    /// A side folder is invisible to the store's own bookkeeping: a check finds nothing wrong,
    /// and vacuum and gc leave it alone.
    #[test]
    fn check_vacuum_and_gc_leave_side_folders_alone() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("store");
        let store = crate::Store::init(root.to_str().unwrap()).unwrap();
        let layout = StoreLayout::of(root.to_str().unwrap());
        let mut kept = Vec::new();
        for folder in SideFolder::ALL {
            let dir = layout.local_folder(folder).unwrap();
            std::fs::create_dir_all(&dir).unwrap();
            let file = dir.join("kept.bin");
            std::fs::write(&file, b"side data").unwrap();
            kept.push(file);
        }
        let latest = store.latest().unwrap();
        let report = store.check(latest).unwrap();
        assert!(report.is_ok() && report.files_checked == 0, "{report:?}");
        let vacuum = store.vacuum(1, false).unwrap();
        assert!(vacuum.deleted_files.is_empty(), "{vacuum:?}");
        store.gc_staging(std::time::Duration::ZERO).unwrap();
        for file in kept {
            assert_eq!(std::fs::read(&file).unwrap(), b"side data", "{}", file.display());
        }
    }
}
