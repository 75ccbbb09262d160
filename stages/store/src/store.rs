//! The store: opening roots, listing and pinning snapshots, committing transactions.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, OnceLock};

use arrow::array::{Array, RecordBatch, UInt32Array};
use arrow::datatypes::Schema;
use bytes::Bytes;
use futures::TryStreamExt;
use object_store::path::Path as ObjectPath;
use object_store::{ObjectStore, ObjectStoreExt, PutMode, PutOptions, PutPayload, RenameOptions, RenameTargetMode};
use ropeline_schemas::Table;

use crate::error::{Result, StoreError};
use crate::manifest::{FileEntry, MANIFEST_FORMAT, Manifest, PendingMove, SNAPSHOT_DIR, STAGING_DIR, SnapshotId};
use crate::parquet_io::{self, ScanOptions, WriteOptions};
use crate::root::{self, CreateDir};

/// What [`Store::rename_unless_present`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Renamed {
    Moved,
    TargetPresent,
    SourceMissing,
}

/// An opened episode store. All methods block; call them from plain threads, not from inside an
/// async runtime (wrap them in `spawn_blocking` there).
pub struct Store {
    display: String,
    os: Arc<dyn ObjectStore>,
    prefix: ObjectPath,
    rt: tokio::runtime::Runtime,
    write_options: WriteOptions,
    /// Whether the server may lack the commit's conditional writes (see `probe`).
    probe_commit_support: bool,
    /// The probe's finding, once made: `None` when the server has what the commit needs,
    /// otherwise what it lacks. A probe that failed for another reason is not kept.
    commit_support: OnceLock<Option<String>>,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store").field("root", &self.display).finish()
    }
}

impl Store {
    /// Creates a new, empty store (snapshot 0) at `root`. On a server that lacks what commits
    /// need, nothing is created ([`StoreError::ServerLacksFeatures`]).
    pub fn init(root: &str) -> Result<Store> {
        let store = Self::connect(root, CreateDir::Yes)?;
        if let Some(latest) = store.latest_opt()? {
            return Err(StoreError::AlreadyAStore {
                root: root.into(),
                latest,
            });
        }
        store.ensure_commit_support()?;
        let m = Manifest::empty(SnapshotId(0), now_rfc3339());
        store.create_manifest(&m).map_err(|e| match e {
            StoreError::CommitConflict { winner, .. } => StoreError::AlreadyAStore {
                root: root.into(),
                latest: winner,
            },
            other => other,
        })?;
        Ok(store)
    }

    /// Opens an existing store.
    pub fn open(root: &str) -> Result<Store> {
        let store = Self::connect(root, CreateDir::No)?;
        if store.latest_opt()?.is_none() {
            return Err(StoreError::NotAStore { root: root.into() });
        }
        Ok(store)
    }

    /// Opens the store at `root` for writing, creating it first if there is none: the writer's
    /// open. It checks that the server has what commits need ([`StoreError::ServerLacksFeatures`]
    /// otherwise) and finishes the moves a writer stopped after its commit left pending
    /// ([`finish_moves`](Self::finish_moves)), so a run that then has nothing to write still
    /// leaves every committed file in its table folder.
    pub fn open_or_init(root: &str) -> Result<Store> {
        let store = match Self::open(root) {
            Err(StoreError::NotAStore { .. }) => Self::init(root)?,
            other => other?,
        };
        store.ensure_commit_support()?;
        store.finish_moves()?;
        Ok(store)
    }

    fn connect(root: &str, create: CreateDir) -> Result<Store> {
        let resolved = root::resolve(root, create)?;
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|source| StoreError::Io {
                path: root.into(),
                source,
            })?;
        Ok(Store {
            display: resolved.display,
            os: resolved.store,
            prefix: resolved.prefix,
            rt,
            write_options: WriteOptions::default(),
            probe_commit_support: resolved.probe_commit_support,
            commit_support: OnceLock::new(),
        })
    }

    /// Refuses to write to a server that lacks the conditional put or the create-if-absent copy
    /// of the commit protocol, probing it once per handle; stores on local disks and in memory
    /// have both.
    fn ensure_commit_support(&self) -> Result<()> {
        if !self.probe_commit_support {
            return Ok(());
        }
        let finding = match self.commit_support.get() {
            Some(finding) => finding,
            None => {
                let dir = self.path(&crate::probe::probe_dir());
                let missing = self
                    .rt
                    .block_on(crate::probe::missing_features(self.os.as_ref(), &dir))
                    .map_err(|e| self.os_err(e))?;
                let finding = (!missing.is_empty()).then(|| missing.join("; and "));
                self.commit_support.get_or_init(|| finding)
            }
        };
        match finding {
            None => Ok(()),
            Some(missing) => Err(StoreError::ServerLacksFeatures {
                root: self.display.clone(),
                missing: missing.clone(),
            }),
        }
    }

    /// Finishes the latest snapshot's pending moves (those a writer stopped between its commit
    /// and its moves left undone), so every file its manifest names is in its table folder.
    /// Returns how many files were still in staging. Any writer does it before writing.
    pub fn finish_moves(&self) -> Result<usize> {
        let latest = self.manifest(self.latest()?)?;
        let unfinished = self.unfinished_moves(&latest)?.len();
        self.finish_pending_moves(&latest)?;
        Ok(unfinished)
    }

    /// The pending moves of `m` whose file is not in its table folder.
    fn unfinished_moves<'m>(&self, m: &'m Manifest) -> Result<Vec<&'m PendingMove>> {
        let mut out = Vec::new();
        for mv in &m.pending_moves {
            if self.exists(&mv.path)?.is_none() {
                out.push(mv);
            }
        }
        Ok(out)
    }

    pub fn with_write_options(mut self, opts: WriteOptions) -> Self {
        self.write_options = opts;
        self
    }

    pub fn root(&self) -> &str {
        &self.display
    }

    /// A new connection to the store's root and the prefix of the store inside it, for a query
    /// engine (DataFusion) that reads a snapshot's files on an async runtime of its own: the
    /// store's own object store stays on the store's runtime (a cloud client's pooled connections
    /// belong to the runtime that opened them). Pair it with [`Snapshot::live_objects`].
    pub fn connect_for_engine(&self) -> Result<(Arc<dyn ObjectStore>, ObjectPath)> {
        let resolved = root::resolve(&self.display, CreateDir::No)?;
        Ok((resolved.store, resolved.prefix))
    }

    fn path(&self, rel: &str) -> ObjectPath {
        if self.prefix.as_ref().is_empty() {
            ObjectPath::from(rel)
        } else {
            ObjectPath::from(format!("{}/{rel}", self.prefix))
        }
    }

    fn os_err(&self, source: object_store::Error) -> StoreError {
        if let Some(lacking) = self.lacking(&source) {
            return lacking;
        }
        StoreError::ObjectStore {
            root: self.display.clone(),
            source,
        }
    }

    /// A request the server answered 501 Not Implemented, as the error that says so.
    fn lacking(&self, source: &object_store::Error) -> Option<StoreError> {
        crate::probe::not_implemented(source).map(|n| StoreError::ServerLacksFeatures {
            root: self.display.clone(),
            missing: n.to_string(),
        })
    }

    /// A failed write of `rel`, named, so a full disk or a denied write says what was lost.
    fn write_err(&self, rel: &str, source: object_store::Error) -> StoreError {
        if let Some(lacking) = self.lacking(&source) {
            return lacking;
        }
        StoreError::WriteFailed {
            root: self.display.clone(),
            path: rel.to_owned(),
            source,
        }
    }

    /// Every committed snapshot, oldest first.
    pub fn snapshots(&self) -> Result<Vec<SnapshotId>> {
        let dir = self.path(SNAPSHOT_DIR);
        let listing = self
            .rt
            .block_on(self.os.list_with_delimiter(Some(&dir)))
            .map_err(|e| self.os_err(e))?;
        let mut ids: Vec<SnapshotId> = listing
            .objects
            .iter()
            .filter_map(|o| o.location.filename().and_then(SnapshotId::from_manifest_name))
            .collect();
        ids.sort();
        Ok(ids)
    }

    fn latest_opt(&self) -> Result<Option<SnapshotId>> {
        Ok(self.snapshots()?.last().copied())
    }

    /// The newest committed snapshot.
    pub fn latest(&self) -> Result<SnapshotId> {
        self.latest_opt()?.ok_or_else(|| StoreError::NotAStore {
            root: self.display.clone(),
        })
    }

    pub fn manifest(&self, id: SnapshotId) -> Result<Manifest> {
        let rel = id.manifest_path();
        let bytes = match self.get(&rel) {
            Err(StoreError::ObjectStore {
                source: object_store::Error::NotFound { .. },
                ..
            }) => {
                return Err(StoreError::NoSuchSnapshot(id));
            }
            other => other?,
        };
        Manifest::from_json(&format!("{}/{rel}", self.display), &bytes)
    }

    /// Pins a snapshot for reading: everything read through it is as of that commit.
    pub fn snapshot(&self, id: SnapshotId) -> Result<Snapshot<'_>> {
        Ok(Snapshot {
            store: self,
            manifest: self.manifest(id)?,
        })
    }

    pub fn latest_snapshot(&self) -> Result<Snapshot<'_>> {
        self.snapshot(self.latest()?)
    }

    /// Starts a write on top of the latest snapshot (finishing a previous writer's pending moves),
    /// refused before anything is staged on a server that lacks what the commit needs.
    pub fn begin(&self, operation: &str) -> Result<Transaction<'_>> {
        self.ensure_commit_support()?;
        let base = self.manifest(self.latest()?)?;
        self.finish_pending_moves(&base)?;
        Ok(Transaction {
            store: self,
            base,
            id: uuid::Uuid::new_v4().simple().to_string(),
            operation: operation.into(),
            added: Vec::new(),
            removed: BTreeSet::new(),
            annotations: BTreeMap::new(),
        })
    }

    pub(crate) fn get(&self, rel: &str) -> Result<Bytes> {
        let path = self.path(rel);
        self.rt
            .block_on(async { self.os.get(&path).await?.bytes().await })
            .map_err(|e| self.os_err(e))
    }

    pub(crate) fn exists(&self, rel: &str) -> Result<Option<u64>> {
        match self.rt.block_on(self.os.head(&self.path(rel))) {
            Ok(meta) => Ok(Some(meta.size)),
            Err(object_store::Error::NotFound { .. }) => Ok(None),
            Err(e) => Err(self.os_err(e)),
        }
    }

    fn put(&self, rel: &str, data: Vec<u8>) -> Result<()> {
        self.rt
            .block_on(self.os.put(&self.path(rel), PutPayload::from(data)))
            .map(|_| ())
            .map_err(|e| self.write_err(rel, e))
    }

    /// The atomic commit point: the manifest appears whole or not at all, and only once.
    fn create_manifest(&self, m: &Manifest) -> Result<()> {
        self.ensure_commit_support()?;
        let opts = PutOptions {
            mode: PutMode::Create,
            ..Default::default()
        };
        let path = self.path(&m.id.manifest_path());
        match self
            .rt
            .block_on(self.os.put_opts(&path, PutPayload::from(m.to_json()), opts))
        {
            Ok(_) => Ok(()),
            Err(object_store::Error::AlreadyExists { .. }) => Err(StoreError::CommitConflict {
                base: m.parent.unwrap_or(SnapshotId(0)),
                winner: m.id,
            }),
            Err(e) => Err(self.write_err(&m.id.manifest_path(), e)),
        }
    }

    /// Moves a committed snapshot's staged files into their table folders. Idempotent: safe to
    /// run from any process after any crash.
    fn finish_pending_moves(&self, m: &Manifest) -> Result<()> {
        if !m.pending_moves.is_empty() {
            self.ensure_commit_support()?;
        }
        for mv in &m.pending_moves {
            if self.exists(&mv.path)?.is_some() {
                self.delete_if_present(&mv.staged_path)?;
                continue;
            }
            let opts = RenameOptions {
                target_mode: RenameTargetMode::Create,
                ..Default::default()
            };
            let (from, to) = (self.path(&mv.staged_path), self.path(&mv.path));
            match self.rt.block_on(self.os.rename_opts(&from, &to, opts)) {
                Ok(()) => {}
                // Another process finished this move first.
                Err(object_store::Error::AlreadyExists { .. }) => self.delete_if_present(&mv.staged_path)?,
                Err(object_store::Error::NotFound { .. }) if self.exists(&mv.path)?.is_some() => {}
                // The target was in place when its writer dropped the staged copy, and a vacuum
                // has since parked it: take it back (see `vacuum`).
                Err(object_store::Error::NotFound { .. }) if self.reclaim_parked(&mv.path)? => {}
                Err(e) => return Err(self.os_err(e)),
            }
        }
        Ok(())
    }

    /// Moves a copy a vacuum parked back to `path`; `Ok(false)` when there is none and `path`
    /// is still missing.
    fn reclaim_parked(&self, path: &str) -> Result<bool> {
        let Some(parked) = self.parked_copy(path)? else {
            return Ok(self.exists(path)?.is_some());
        };
        match self.rename_unless_present(&parked, path)? {
            Renamed::Moved => Ok(true),
            Renamed::TargetPresent => self.delete_if_present(&parked).map(|()| true),
            // The vacuum put it back first.
            Renamed::SourceMissing => Ok(self.exists(path)?.is_some()),
        }
    }

    pub(crate) fn delete_if_present(&self, rel: &str) -> Result<()> {
        match self.rt.block_on(self.os.delete(&self.path(rel))) {
            Ok(()) | Err(object_store::Error::NotFound { .. }) => Ok(()),
            Err(e) => Err(self.os_err(e)),
        }
    }

    /// Removes what killed writers left in the staging area: staged files older than `min_age`
    /// that no snapshot's pending moves still need. Returns the number of files removed.
    pub fn gc_staging(&self, min_age: std::time::Duration) -> Result<usize> {
        let latest = self.manifest(self.latest()?)?;
        self.finish_pending_moves(&latest)?;
        let staging = self.path(STAGING_DIR);
        let objects: Vec<object_store::ObjectMeta> = self
            .rt
            .block_on(self.os.list(Some(&staging)).try_collect())
            .map_err(|e| self.os_err(e))?;
        let cutoff = chrono_like_now() - min_age.as_secs_f64();
        let mut removed = 0;
        for o in objects {
            if (o.last_modified.timestamp() as f64) <= cutoff {
                match self.rt.block_on(self.os.delete(&o.location)) {
                    Ok(()) | Err(object_store::Error::NotFound { .. }) => removed += 1,
                    Err(e) => return Err(self.os_err(e)),
                }
            }
        }
        Ok(removed)
    }

    /// Writes a small record into a side folder through the object store (a local store gets a
    /// file under `<root>/<folder>/`, a URL store an object under the same key), created whole or
    /// not at all. Returns the record's key relative to the root. An existing record of the same
    /// name is an error: records are named uniquely by their writer.
    pub fn put_side_object(&self, folder: crate::layout::SideFolder, name: &str, bytes: Vec<u8>) -> Result<String> {
        let rel = format!("{}/{name}", folder.name());
        let opts = PutOptions {
            mode: PutMode::Create,
            ..Default::default()
        };
        self.rt
            .block_on(self.os.put_opts(&self.path(&rel), PutPayload::from(bytes), opts))
            .map_err(|e| self.write_err(&rel, e))?;
        Ok(rel)
    }

    /// Renames `from` to `to` unless `to` exists.
    pub(crate) fn rename_unless_present(&self, from: &str, to: &str) -> Result<Renamed> {
        self.ensure_commit_support()?;
        let opts = RenameOptions {
            target_mode: RenameTargetMode::Create,
            ..Default::default()
        };
        match self
            .rt
            .block_on(self.os.rename_opts(&self.path(from), &self.path(to), opts))
        {
            Ok(()) => Ok(Renamed::Moved),
            Err(object_store::Error::AlreadyExists { .. }) => Ok(Renamed::TargetPresent),
            Err(object_store::Error::NotFound { .. }) => Ok(Renamed::SourceMissing),
            Err(e) => Err(self.os_err(e)),
        }
    }

    /// Relative path and size of every object under `dir`.
    pub(crate) fn list_with_sizes(&self, dir: &str) -> Result<Vec<(String, u64)>> {
        let base = self.path(dir);
        let objects: Vec<object_store::ObjectMeta> = self
            .rt
            .block_on(self.os.list(Some(&base)).try_collect())
            .map_err(|e| self.os_err(e))?;
        let strip = if self.prefix.as_ref().is_empty() {
            String::new()
        } else {
            format!("{}/", self.prefix)
        };
        Ok(objects
            .into_iter()
            .map(|o| (o.location.as_ref().trim_start_matches(&strip).to_string(), o.size))
            .collect())
    }

    /// Relative paths of every object under `dir` (for checks and tests).
    pub fn list_objects(&self, dir: &str) -> Result<Vec<String>> {
        Ok(self.list_with_sizes(dir)?.into_iter().map(|(path, _)| path).collect())
    }
}

fn chrono_like_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

pub(crate) fn now_rfc3339() -> String {
    time::OffsetDateTime::now_utc()
        .format(&time::format_description::well_known::Rfc3339)
        .unwrap_or_else(|_| "unknown".into())
}

/// A pinned, read-only view of one snapshot.
pub struct Snapshot<'s> {
    store: &'s Store,
    manifest: Manifest,
}

impl Snapshot<'_> {
    pub fn id(&self) -> SnapshotId {
        self.manifest.id
    }

    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The moves of this snapshot's files from staging into their table folders that are not
    /// done yet (a writer was stopped between its commit and its moves): until the next writer
    /// finishes them, these files are only at their staged paths, so an engine that reads the
    /// manifest's paths must read them through [`live_objects`](Self::live_objects) or
    /// [`file_locations`](Self::file_locations) instead.
    pub fn unfinished_moves(&self) -> Result<Vec<&PendingMove>> {
        self.store.unfinished_moves(&self.manifest)
    }

    /// Where each live file of `table` (every table when `None`) can be read now, as the root
    /// joined with its path: the staged copy while its move is pending. For engines that read
    /// a snapshot without ropeline (DuckDB, Polars, Spark, Trino).
    pub fn file_locations(&self, table: Option<Table>) -> Result<Vec<(&FileEntry, String)>> {
        let root = self.store.root().trim_end_matches('/');
        Ok(self
            .live_paths(table)?
            .into_iter()
            .map(|(entry, rel)| (entry, format!("{root}/{rel}")))
            .collect())
    }

    /// The object path of each live file of `table` (every table when `None`) inside the object
    /// store of [`Store::connect_for_engine`] (its prefix included), chosen as
    /// [`file_locations`](Self::file_locations) chooses: the staged copy while a move is pending.
    pub fn live_objects(&self, table: Option<Table>) -> Result<Vec<(&FileEntry, ObjectPath)>> {
        Ok(self
            .live_paths(table)?
            .into_iter()
            .map(|(entry, rel)| (entry, self.store.path(rel)))
            .collect())
    }

    /// Each live file of `table` with the path, relative to the root, where it can be read now.
    fn live_paths(&self, table: Option<Table>) -> Result<Vec<(&FileEntry, &str)>> {
        let mut out = Vec::new();
        for entry in self
            .manifest
            .files
            .iter()
            .filter(|f| table.is_none_or(|t| f.table == t))
        {
            let pending = self.manifest.pending_moves.iter().find(|m| m.path == entry.path);
            let rel = match pending {
                Some(mv) if self.store.exists(&entry.path)?.is_none() => mv.staged_path.as_str(),
                _ => entry.path.as_str(),
            };
            out.push((entry, rel));
        }
        Ok(out)
    }

    /// The bytes of one live file (from staging if its move is still pending).
    pub fn read_file_bytes(&self, entry: &FileEntry) -> Result<Bytes> {
        match self.store.get(&entry.path) {
            Ok(b) => return Ok(b),
            Err(StoreError::ObjectStore {
                source: object_store::Error::NotFound { .. },
                ..
            }) => {}
            Err(e) => return Err(e),
        }
        if let Some(mv) = self.manifest.pending_moves.iter().find(|m| m.path == entry.path)
            && let Some(b) = self.read_other_copy(&mv.staged_path, &entry.path)?
        {
            return Ok(b);
        }
        // A vacuum may have parked it for a moment (see `vacuum`); the bytes are the same.
        if let Some(parked) = self.store.parked_copy(&entry.path)?
            && let Some(b) = self.read_other_copy(&parked, &entry.path)?
        {
            return Ok(b);
        }
        Err(StoreError::MissingFile {
            snapshot: self.manifest.id,
            path: entry.path.clone(),
        })
    }

    /// The bytes at `copy`, a staged or parked copy of the file at `path`; when the copy is gone
    /// it was just moved into place, so `path` is read again. `None`: neither is there.
    fn read_other_copy(&self, copy: &str, path: &str) -> Result<Option<Bytes>> {
        match self.store.get(copy) {
            Ok(b) => Ok(Some(b)),
            Err(StoreError::ObjectStore {
                source: object_store::Error::NotFound { .. },
                ..
            }) => Ok(self.store.get(path).ok()),
            Err(e) => Err(e),
        }
    }

    /// Reads one file as record batches in the table's logical schema (partition columns back).
    pub fn read_file(&self, entry: &FileEntry, opts: &ScanOptions) -> Result<Vec<RecordBatch>> {
        let bytes = self.read_file_bytes(entry)?;
        let place = parquet_io::FilePlace {
            partition: &entry.partition,
            schema_version: entry.schema_version,
        };
        parquet_io::decode(&entry.path, entry.table, bytes, place, opts)
    }

    /// Streams a table file by file, so memory holds one file's batches at a time.
    pub fn scan<'a>(
        &'a self,
        table: Table,
        opts: &'a ScanOptions,
    ) -> impl Iterator<Item = Result<Vec<RecordBatch>>> + 'a {
        self.manifest.files_of(table).map(move |f| self.read_file(f, opts))
    }

    /// Reads a whole table into memory (small tables, tests).
    pub fn read_table(&self, table: Table, opts: &ScanOptions) -> Result<Vec<RecordBatch>> {
        let mut out = Vec::new();
        for batches in self.scan(table, opts) {
            out.extend(batches?);
        }
        Ok(out)
    }
}

/// One write: files are staged aside, and `commit` makes them all visible at once.
pub struct Transaction<'s> {
    store: &'s Store,
    base: Manifest,
    id: String,
    operation: String,
    added: Vec<(FileEntry, String)>,
    removed: BTreeSet<String>,
    annotations: BTreeMap<String, String>,
}

impl Transaction<'_> {
    /// The snapshot this write started from.
    pub fn base(&self) -> &Manifest {
        &self.base
    }

    /// Stages `batches` (in the table's logical schema, every row in `round`) as one Parquet file.
    pub fn write(
        &mut self,
        table: Table,
        round: u32,
        batches: &[RecordBatch],
        tags: BTreeMap<String, String>,
    ) -> Result<FileEntry> {
        let file_batches = to_file_batches(table, round, batches)?;
        let schema = table.file_schema();
        let data = parquet_io::encode(table, &schema, &file_batches, &self.store.write_options)?;
        let hash = blake3::hash(&data).to_hex().to_string();
        let path = format!("{}/round={round}/part-{}.parquet", table.name(), &hash[..32]);
        let staged = format!("{STAGING_DIR}/{}/{path}", self.id);
        let entry = FileEntry {
            table,
            path,
            partition: BTreeMap::from([("round".to_string(), round.to_string())]),
            rows: file_batches.iter().map(|b| b.num_rows() as u64).sum(),
            bytes: data.len() as u64,
            blake3: hash,
            schema_version: table.version(),
            tags,
        };
        if self.added.iter().any(|(e, _)| e.path == entry.path) {
            return Err(StoreError::InvalidChange(format!(
                "{} was staged twice in one write",
                entry.path
            )));
        }
        self.store.put(&staged, data)?;
        self.added.push((entry.clone(), staged));
        Ok(entry)
    }

    /// Removes a live file from the next snapshot (its bytes stay for older snapshots).
    pub fn remove(&mut self, path: &str) -> Result<()> {
        if !self.base.files.iter().any(|f| f.path == path) {
            return Err(StoreError::InvalidChange(format!(
                "{path} is not a live file of snapshot {}",
                self.base.id
            )));
        }
        self.removed.insert(path.to_string());
        Ok(())
    }

    pub fn annotate(&mut self, key: &str, value: &str) {
        self.annotations.insert(key.to_string(), value.to_string());
    }

    pub fn is_empty(&self) -> bool {
        self.added.is_empty() && self.removed.is_empty() && self.annotations.is_empty()
    }

    /// Commits on top of the snapshot the write started from; a concurrent commit makes this fail
    /// with [`StoreError::CommitConflict`] and nothing is committed.
    pub fn commit(self) -> Result<SnapshotId> {
        self.commit_with_retries(0)
    }

    /// Like [`commit`](Self::commit), but on a conflict re-applies this write on top of the new
    /// latest snapshot, up to `retries` times, when the two writes do not touch the same files.
    pub fn commit_with_retries(mut self, retries: u32) -> Result<SnapshotId> {
        let mut attempts = 0;
        loop {
            let next = self.build_manifest()?;
            failpoint("store.commit.before_manifest");
            match self.store.create_manifest(&next) {
                Ok(()) => {
                    failpoint("store.commit.after_manifest");
                    self.store.finish_pending_moves(&next)?;
                    return Ok(next.id);
                }
                Err(StoreError::CommitConflict { winner, .. }) if attempts < retries => {
                    attempts += 1;
                    tracing::info!(base = %self.base.id, %winner, "commit conflict, rebasing");
                    self.rebase()?;
                }
                Err(StoreError::CommitConflict { winner, .. }) => {
                    return Err(StoreError::CommitConflict {
                        base: self.base.id,
                        winner,
                    });
                }
                Err(e) => return Err(e),
            }
        }
    }

    fn build_manifest(&self) -> Result<Manifest> {
        let mut files: Vec<FileEntry> = self
            .base
            .files
            .iter()
            .filter(|f| !self.removed.contains(&f.path))
            .cloned()
            .collect();
        for (entry, _) in &self.added {
            if files.iter().any(|f| f.path == entry.path) {
                return Err(StoreError::InvalidChange(format!(
                    "{} is already live in snapshot {}: the same rows were written twice",
                    entry.path, self.base.id
                )));
            }
            files.push(entry.clone());
        }
        let mut annotations = self.base.annotations.clone();
        annotations.extend(self.annotations.clone());
        Ok(Manifest {
            format: MANIFEST_FORMAT,
            id: self.base.id.next(),
            parent: Some(self.base.id),
            committed_at: now_rfc3339(),
            operation: self.operation.clone(),
            schema_versions: Table::ALL.iter().map(|t| (*t, t.version())).collect(),
            files,
            pending_moves: self
                .added
                .iter()
                .map(|(e, staged)| PendingMove {
                    staged_path: staged.clone(),
                    path: e.path.clone(),
                })
                .collect(),
            annotations,
        })
    }

    /// Moves this write on top of the latest snapshot, if nothing it touches changed there.
    fn rebase(&mut self) -> Result<()> {
        let latest = self.store.manifest(self.store.latest()?)?;
        self.store.finish_pending_moves(&latest)?;
        let conflict = |why: String| {
            StoreError::InvalidChange(format!("cannot re-apply the write on snapshot {}: {why}", latest.id))
        };
        for path in &self.removed {
            if !latest.files.iter().any(|f| &f.path == path) {
                return Err(conflict(format!("{path}, which it removes, was removed concurrently")));
            }
        }
        for (key, value) in &self.annotations {
            let before = self.base.annotations.get(key);
            let now = latest.annotations.get(key);
            if now != before && now != Some(value) {
                return Err(conflict(format!("annotation {key} was changed concurrently")));
            }
        }
        self.base = latest;
        Ok(())
    }
}

/// Checks a batch against the table's logical schema and strips the partition column.
fn to_file_batches(table: Table, round: u32, batches: &[RecordBatch]) -> Result<Vec<RecordBatch>> {
    let logical = table.schema();
    let file_schema = table.file_schema();
    let mismatch = |reason: String| StoreError::SchemaMismatch { table, reason };
    let mut out = Vec::with_capacity(batches.len());
    for batch in batches {
        check_fields(&logical, batch.schema().as_ref()).map_err(mismatch)?;
        let rounds = batch
            .column_by_name("round")
            .and_then(|c| c.as_any().downcast_ref::<UInt32Array>())
            .ok_or_else(|| mismatch("round column missing".into()))?;
        if rounds.null_count() > 0 || rounds.values().iter().any(|&r| r != round) {
            return Err(mismatch(format!(
                "rows of another round than {round} in a round={round} file"
            )));
        }
        let columns = file_schema
            .fields()
            .iter()
            .map(|f| {
                batch
                    .column_by_name(f.name())
                    .cloned()
                    .ok_or_else(|| mismatch(format!("column {} missing", f.name())))
            })
            .collect::<Result<Vec<_>>>()?;
        out.push(RecordBatch::try_new(file_schema.clone(), columns)?);
    }
    Ok(out)
}

/// Compares names, types and nullability (metadata aside).
pub(crate) fn check_fields(expected: &Schema, found: &Schema) -> std::result::Result<(), String> {
    if expected.fields().len() != found.fields().len() {
        return Err(format!(
            "expected {} columns, found {}",
            expected.fields().len(),
            found.fields().len()
        ));
    }
    for (e, f) in expected.fields().iter().zip(found.fields()) {
        if e.name() != f.name() || e.data_type() != f.data_type() || e.is_nullable() != f.is_nullable() {
            return Err(format!(
                "column {} {} (nullable: {}) expected where {} {} (nullable: {}) was found",
                e.name(),
                e.data_type(),
                e.is_nullable(),
                f.name(),
                f.data_type(),
                f.is_nullable()
            ));
        }
    }
    Ok(())
}

/// Crash injection for tests of the commit protocol: with `ROPELINE_FAILPOINT=<name>` set, the
/// process aborts at that point, as a `kill -9` would stop it.
fn failpoint(name: &str) {
    if std::env::var("ROPELINE_FAILPOINT").is_ok_and(|v| v == name) {
        eprintln!("ropeline: failpoint {name} reached, aborting");
        std::process::abort();
    }
}
