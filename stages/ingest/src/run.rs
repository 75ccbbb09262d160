//! One ingest run: discover, hash, skip what the store has, cut the rest in parallel, stage the
//! rows and commit one snapshot per group of files.

use std::collections::{BTreeMap, HashMap};
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crossbeam_channel::{Receiver, Sender};
use rayon::prelude::*;
use ropeline_schemas::Table;
use ropeline_schemas::rows::{EpisodeRow, FrameRow, TransitionRow};
use ropeline_store::{Snapshot, Store, Transaction};

use crate::config::IngestConfig;
use crate::cut::Rows;
use crate::discover::{Input, discover, hash_file};
use crate::error::IngestError;
use crate::format::FileCutter;
use crate::reader::{ChunkSelection, LogEvent, ReadError, ReadLimits, read_log_selected};
use crate::report::{FileReport, FileStatus, RunReport, SplitFile};

/// Annotation key prefix: `ingested/<source hash>` → JSON summary of that source's ingest.
pub const INGESTED_PREFIX: &str = "ingested/";
/// File tag naming the source file's content hash on every file ingest writes.
pub const SOURCE_TAG: &str = "source_file_hash";
/// Store operation name of ingest commits.
pub const OPERATION: &str = "ingest";

/// Live counters for a progress display (read them from another thread).
#[derive(Debug, Default)]
pub struct Progress {
    pub total_bytes: AtomicU64,
    pub bytes: AtomicU64,
    pub transitions: AtomicU64,
    pub files_done: AtomicU64,
}

/// What to ingest and how.
#[derive(Debug, Clone)]
pub struct IngestOptions {
    pub config: IngestConfig,
    /// Re-ingest sources already in the store, replacing their rows.
    pub force: bool,
    /// Retries of a commit that races another writer.
    pub commit_retries: u32,
}

struct Job {
    index: usize,
    /// The file, or the bag folder.
    path: PathBuf,
    /// The file's hash, or the bag's identity ([`bag_identity`]).
    hash: String,
    bytes: u64,
    /// The files read in turn: the file itself, or the bag's split files in order.
    parts: Vec<PartFile>,
    bag: bool,
    /// Other sources whose rows this job replaces (`--force` over a conflicting bag folder).
    replaces: Vec<String>,
    /// How the previous run's read of this source failed, if it did.
    previous_failure: Option<String>,
}

struct PartFile {
    path: PathBuf,
    name: String,
    hash: String,
    bytes: u64,
}

/// The identity of a bag folder: BLAKE3 over its split files' names and hashes in order. It names
/// the bag's `ingested/` annotation, tags its staged files and starts its episode and frame ids.
pub fn bag_identity(files: &[SplitFile]) -> String {
    let mut h = blake3::Hasher::new();
    h.update(b"rosbag2 bag folder\n");
    for f in files {
        h.update(f.name.as_bytes());
        h.update(b"\t");
        h.update(f.hash.as_bytes());
        h.update(b"\n");
    }
    h.finalize().to_hex().to_string()
}

/// The sources an `ingested/` annotation records: a file, or a bag folder with its split files.
struct Known {
    hash: String,
    file_name: String,
    files: Vec<SplitFile>,
}

fn known_sources(ingested: &BTreeMap<String, String>) -> Vec<Known> {
    ingested
        .iter()
        .map(|(hash, v)| {
            let v: serde_json::Value = serde_json::from_str(v).unwrap_or_default();
            let file_name = v.get("file_name").and_then(|n| n.as_str()).unwrap_or("").to_string();
            let files = v
                .get("files")
                .and_then(|f| serde_json::from_value::<Vec<SplitFile>>(f.clone()).ok())
                .unwrap_or_default();
            Known {
                hash: hash.clone(),
                file_name,
                files,
            }
        })
        .collect()
}

/// Where the store already holds rows of a bag folder's files under another source: the sources
/// to replace (with `--force`) and what differs, for the note.
fn conflicts(folder: &str, id: &str, files: &[SplitFile], known: &[Known]) -> (Vec<String>, Vec<String>) {
    let mut replace = Vec::new();
    let mut why = Vec::new();
    for k in known.iter().filter(|k| k.hash != id) {
        if k.files.is_empty() {
            if let Some(f) = files.iter().find(|f| f.hash == k.hash) {
                replace.push(k.hash.clone());
                why.push(format!("{} was ingested by itself (as {})", f.name, k.file_name));
            }
            continue;
        }
        let names = |fs: &[SplitFile]| fs.iter().map(|f| f.name.clone()).collect::<Vec<_>>();
        let overlaps = k.files.iter().any(|o| files.iter().any(|f| f.hash == o.hash));
        let same_folder = k.file_name == folder && names(&k.files) == names(files);
        if !(overlaps || same_folder) {
            continue;
        }
        replace.push(k.hash.clone());
        let mut diffs = Vec::new();
        for old in &k.files {
            match files.iter().find(|f| f.name == old.name) {
                Some(f) if f.hash != old.hash => diffs.push(format!(
                    "{} changed (BLAKE3 {} when ingested, {} now)",
                    old.name,
                    short(&old.hash),
                    short(&f.hash)
                )),
                Some(_) => {}
                None => diffs.push(format!("{} is no longer in it", old.name)),
            }
        }
        for f in files.iter().filter(|f| !k.files.iter().any(|o| o.name == f.name)) {
            diffs.push(format!("{} is new", f.name));
        }
        why.push(format!(
            "it was ingested before as {} (bag {}) and since then {}",
            k.file_name,
            short(&k.hash),
            diffs.join(", ")
        ));
    }
    (replace, why)
}

fn short(hash: &str) -> &str {
    hash.get(..16).unwrap_or(hash)
}

/// The bag folder, if any, that holds a file of this hash among its split files.
fn bag_holding<'k>(hash: &str, known: &'k [Known]) -> Option<(&'k Known, &'k SplitFile)> {
    known
        .iter()
        .find_map(|k| k.files.iter().find(|f| f.hash == hash).map(|f| (k, f)))
}

enum Msg {
    Batch {
        hash: String,
        file: String,
        round: u32,
        rows: Rows,
    },
    Done {
        index: usize,
        report: Box<FileReport>,
    },
}

/// Ingests every MCAP file and rosbag2 bag folder under `inputs` into `store`.
pub fn ingest(
    store: &Store,
    inputs: &[PathBuf],
    opts: &IngestOptions,
    progress: &Progress,
) -> Result<RunReport, IngestError> {
    let inputs = discover(inputs)?;
    let pool = pool(&opts.config)?;
    let files: Vec<&Path> = inputs
        .iter()
        .flat_map(|i| match i {
            Input::File(p) => vec![p.as_path()],
            Input::Bag(b) => b.files.iter().map(PathBuf::as_path).collect(),
            Input::BadBag { .. } => Vec::new(),
        })
        .collect();
    let hashed: HashMap<&Path, std::io::Result<(String, u64)>> =
        pool.install(|| files.par_iter().map(|p| (*p, hash_and_size(p))).collect());
    let mut report = RunReport {
        store: store.root().to_string(),
        ..Default::default()
    };
    let ingested = ingested_sources(store)?;
    let known = known_sources(&ingested);
    let failed = failed_sources(store)?;
    let mut reports: Vec<Option<FileReport>> = Vec::new();
    let mut jobs = Vec::new();
    let mut seen: HashMap<String, String> = HashMap::new();
    for input in &inputs {
        let name = input.path().display().to_string();
        let index = reports.len();
        let (hash, bytes, parts, bag) = match input {
            Input::BadBag { problem, .. } => {
                let mut r = FileReport::new(name, String::new(), 0, FileStatus::Failed);
                r.note = Some(format!("bag folder not ingested: {problem}"));
                reports.push(Some(r));
                continue;
            }
            Input::File(path) => match &hashed[path.as_path()] {
                Err(e) => {
                    let mut r = FileReport::new(name, String::new(), 0, FileStatus::Failed);
                    r.note = Some(format!("cannot read the file: {e}"));
                    reports.push(Some(r));
                    continue;
                }
                Ok((hash, bytes)) => {
                    let part = part_file(path, hash, *bytes);
                    (hash.clone(), *bytes, vec![part], None)
                }
            },
            Input::Bag(b) => {
                let mut parts = Vec::with_capacity(b.files.len());
                let mut unreadable = None;
                for path in &b.files {
                    match &hashed[path.as_path()] {
                        Ok((hash, bytes)) => parts.push(part_file(path, hash, *bytes)),
                        Err(e) => {
                            unreadable
                                .get_or_insert_with(|| format!("cannot read its split file {}: {e}", path.display()));
                        }
                    }
                }
                if let Some(note) = unreadable {
                    let mut r = FileReport::new(name, String::new(), 0, FileStatus::Failed);
                    r.note = Some(format!(
                        "bag folder not ingested: {note}; nothing of the bag is ingested, since its episodes run across the split files"
                    ));
                    reports.push(Some(r));
                    continue;
                }
                let split = split_files(&parts);
                let id = bag_identity(&split);
                let bytes = parts.iter().map(|p| p.bytes).sum();
                (id, bytes, parts, Some((b.name(), split)))
            }
        };
        let skip = |note: String| {
            let mut r = FileReport::new(name.clone(), hash.clone(), bytes, FileStatus::Skipped);
            r.note = Some(note);
            Some(r)
        };
        if let Some(first) = seen.get(&hash) {
            reports.push(skip(format!("same content as {first}, ingested once")));
            continue;
        }
        seen.insert(hash.clone(), name.clone());
        if ingested.contains_key(&hash) && !opts.force {
            reports.push(skip(
                "already in the store (same content hash); use --force to re-ingest".into(),
            ));
            continue;
        }
        if bag.is_none()
            && !opts.force
            && let Some((k, f)) = bag_holding(&hash, &known)
        {
            reports.push(skip(format!(
                "already in the store as split file {} of bag folder {} (bag {}); use --force to re-ingest it by itself",
                f.name,
                k.file_name,
                short(&k.hash)
            )));
            continue;
        }
        if let Some(Failure {
            quarantined: true,
            failure,
            ..
        }) = failed.get(&hash).filter(|_| !opts.force)
        {
            reports.push(Some(quarantined_report(name, hash, bytes, failure)));
            continue;
        }
        let mut replaces = Vec::new();
        if let Some((folder, split)) = &bag {
            let (replace, why) = conflicts(folder, &hash, split, &known);
            if !why.is_empty() && !opts.force {
                let mut r = FileReport::new(name, hash, bytes, FileStatus::Conflicting);
                r.files = split.clone();
                r.note = Some(format!(
                    "bag folder {folder} is at odds with the store: {}; nothing of it is taken. If the folder as it is now is right, run ingest again with --force: its rows then replace those",
                    why.join("; ")
                ));
                reports.push(Some(r));
                continue;
            }
            replaces = replace;
        }
        progress.total_bytes.fetch_add(bytes, Ordering::Relaxed);
        let previous_failure = failed.get(&hash).map(|f| f.failure.clone());
        jobs.push(Job {
            index,
            path: input.path().to_path_buf(),
            hash,
            bytes,
            parts,
            bag: bag.is_some(),
            replaces,
            previous_failure,
        });
        reports.push(None);
    }
    for group in jobs.chunks(opts.config.files_per_commit.max(1)) {
        let (done, snapshot) = ingest_group(store, group, opts, &pool, progress)?;
        for (index, r) in done {
            reports[index] = Some(r);
        }
        report.snapshots.extend(snapshot);
    }
    report.files = reports.into_iter().flatten().collect();
    report.finish_totals();
    Ok(report)
}

/// The split files of a bag as its report and annotation list them.
fn split_files(parts: &[PartFile]) -> Vec<SplitFile> {
    parts
        .iter()
        .map(|p| SplitFile {
            name: p.name.clone(),
            hash: p.hash.clone(),
            bytes: p.bytes,
        })
        .collect()
}

fn part_file(path: &Path, hash: &str, bytes: u64) -> PartFile {
    PartFile {
        path: path.to_path_buf(),
        name: path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        hash: hash.to_string(),
        bytes,
    }
}

fn pool(config: &IngestConfig) -> Result<rayon::ThreadPool, IngestError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(config.threads)
        .thread_name(|i| format!("ingest-{i}"))
        .build()
        .map_err(|e| IngestError::Threads(config.threads, e.to_string()))
}

fn hash_and_size(path: &Path) -> std::io::Result<(String, u64)> {
    let bytes = std::fs::metadata(path)?.len();
    Ok((hash_file(path)?, bytes))
}

/// `ingested/<hash>` annotations of the latest snapshot of sources ingested whole (a source whose
/// annotation says `"partial": true` failed part-way and is read again by the next run).
pub fn ingested_sources(store: &Store) -> Result<BTreeMap<String, String>, IngestError> {
    let snapshot = store.latest_snapshot()?;
    Ok(snapshot
        .manifest()
        .annotations
        .iter()
        .filter(|(_, v)| !is_partial(v) && !is_replaced(v))
        .filter_map(|(k, v)| k.strip_prefix(INGESTED_PREFIX).map(|h| (h.to_string(), v.clone())))
        .collect())
}

/// How a source's last read failed, from its `ingested/` annotation.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Failure {
    /// The source's file name when it was read.
    pub file_name: String,
    /// `io: ...` or `panic: ...` (see [`FileReport::failure`]).
    pub failure: String,
    /// It failed the same way twice and is not read again without `--force`.
    pub quarantined: bool,
}

/// Sources of the latest snapshot whose last read failed, by content hash; the quarantined ones
/// are what `store check` and the ingest report list as needing a person.
pub fn failed_sources(store: &Store) -> Result<BTreeMap<String, Failure>, IngestError> {
    Ok(failures_in(&store.latest_snapshot()?))
}

/// One line per source of `snapshot` that ingest quarantined, saying what to do about it; for
/// `store check`.
pub fn quarantine_lines(snapshot: &Snapshot) -> Vec<String> {
    failures_in(snapshot)
        .into_iter()
        .filter(|(_, f)| f.quarantined)
        .map(|(hash, f)| {
            format!(
                "quarantined source {} (BLAKE3 {hash}): {}; ingest does not read it again: replace or remove the file, or re-ingest it with --force",
                f.file_name, f.failure
            )
        })
        .collect()
}

fn failures_in(snapshot: &Snapshot) -> BTreeMap<String, Failure> {
    snapshot
        .manifest()
        .annotations
        .iter()
        .filter_map(|(k, v)| {
            let hash = k.strip_prefix(INGESTED_PREFIX)?;
            let v: serde_json::Value = serde_json::from_str(v).ok()?;
            let failure = Failure {
                file_name: v
                    .get("file_name")
                    .and_then(serde_json::Value::as_str)
                    .unwrap_or("")
                    .to_string(),
                failure: v.get("failure")?.as_str()?.to_string(),
                quarantined: v
                    .get("quarantined")
                    .and_then(serde_json::Value::as_bool)
                    .unwrap_or(false),
            };
            Some((hash.to_string(), failure))
        })
        .collect()
}

fn quarantined_report(name: String, hash: String, bytes: u64, failure: &str) -> FileReport {
    let mut r = FileReport::new(name, hash, bytes, FileStatus::Quarantined);
    r.note = Some(format!(
        "quarantined: reading it failed the same way twice ({failure}); it is not read again: replace or remove the file, or use --force to retry it"
    ));
    r.failure = Some(failure.to_string());
    r
}

/// Whether an `ingested/` annotation marks a source whose rows a bag folder's replaced
/// (`--force` over a conflicting folder).
fn is_replaced(annotation: &str) -> bool {
    serde_json::from_str::<serde_json::Value>(annotation)
        .ok()
        .is_some_and(|v| v.get("replaced_by").is_some())
}

/// Whether an `ingested/` annotation marks a source whose read failed part-way.
fn is_partial(annotation: &str) -> bool {
    serde_json::from_str::<serde_json::Value>(annotation)
        .ok()
        .and_then(|v| v.get("partial").and_then(serde_json::Value::as_bool))
        .unwrap_or(false)
}

/// Events handed from the reader thread in batches of about this many message bytes.
const EVENT_BATCH_BYTES: usize = 4 << 20;

fn read_in_batches(
    path: &Path,
    limits: ReadLimits,
    select: &ChunkSelection,
    out: &Sender<Vec<LogEvent>>,
) -> Result<crate::reader::ReadSummary, ReadError> {
    let mut batch = Vec::new();
    let mut bytes = 0usize;
    let summary = read_log_selected(path, limits, select, &mut |event: LogEvent| {
        if let LogEvent::Message { data, .. } = &event {
            bytes += data.len();
        }
        batch.push(event);
        if bytes >= EVENT_BATCH_BYTES || batch.len() >= 4096 {
            let _ = out.send(std::mem::take(&mut batch));
            bytes = 0;
        }
    });
    if !batch.is_empty() {
        let _ = out.send(batch);
    }
    summary
}

type GroupResult = (Vec<(usize, FileReport)>, Option<u64>);

fn ingest_group(
    store: &Store,
    group: &[Job],
    opts: &IngestOptions,
    pool: &rayon::ThreadPool,
    progress: &Progress,
) -> Result<GroupResult, IngestError> {
    let mut tx = store.begin(OPERATION)?;
    remove_previous_rows(&mut tx, group)?;
    let (send, recv) = crossbeam_channel::bounded::<Msg>(opts.config.in_flight_batches.max(1));
    let done = std::thread::scope(|scope| {
        scope.spawn(move || {
            pool.install(|| {
                group
                    .par_iter()
                    .for_each(|job| cut_file(job, &opts.config, &send, progress))
            })
        });
        write_batches(&mut tx, &recv)
    })?;
    // Every source read gets its annotation; one whose read failed part-way is marked partial
    // (its rows read so far are committed, and the next run replaces them with the whole file's).
    // An unrecognised file gets none: nothing was taken, and a run configured to read it must.
    for (_, r) in done.iter().filter(|(_, r)| r.status != FileStatus::Unrecognised) {
        tx.annotate(&format!("{INGESTED_PREFIX}{}", r.hash), &annotation(r));
    }
    for job in group {
        for old in &job.replaces {
            let value = serde_json::json!({ "replaced_by": job.hash, "file_name": file_name(&job.path) });
            tx.annotate(&format!("{INGESTED_PREFIX}{old}"), &value.to_string());
        }
    }
    if tx.is_empty() {
        return Ok((done, None));
    }
    let id = tx.commit_with_retries(opts.commit_retries)?;
    Ok((done, Some(id.0)))
}

/// Removes live rows of these sources: the rows of a forced re-ingest, or the partial rows left by
/// a run whose read of the file failed part-way (its `ingested/` annotation says `partial`).
fn remove_previous_rows(tx: &mut Transaction<'_>, group: &[Job]) -> Result<(), IngestError> {
    let hashes: std::collections::HashSet<&str> = group
        .iter()
        .flat_map(|j| std::iter::once(&j.hash).chain(&j.replaces))
        .map(String::as_str)
        .collect();
    let stale: Vec<String> = tx
        .base()
        .files
        .iter()
        .filter(|f| f.tags.get(SOURCE_TAG).is_some_and(|h| hashes.contains(h.as_str())))
        .map(|f| f.path.clone())
        .collect();
    for path in stale {
        tx.remove(&path)?;
    }
    Ok(())
}

fn write_batches(tx: &mut Transaction<'_>, recv: &Receiver<Msg>) -> Result<Vec<(usize, FileReport)>, IngestError> {
    let mut done = Vec::new();
    let mut first_error = None;
    for msg in recv {
        match msg {
            Msg::Done { index, report } => done.push((index, *report)),
            Msg::Batch {
                hash,
                file,
                round,
                rows,
            } if first_error.is_none() => {
                if let Err(e) = stage(tx, &hash, &file, round, &rows) {
                    first_error = Some(e);
                }
            }
            Msg::Batch { .. } => {}
        }
    }
    match first_error {
        Some(e) => Err(e),
        None => Ok(done),
    }
}

fn stage(tx: &mut Transaction<'_>, hash: &str, file: &str, round: u32, rows: &Rows) -> Result<(), IngestError> {
    let tags = BTreeMap::from([(SOURCE_TAG.to_string(), hash.to_string())]);
    let rows_err = |table: &'static str| {
        move |source| IngestError::Rows {
            table,
            file: file.to_string(),
            source,
        }
    };
    if !rows.episodes.is_empty() {
        let b = EpisodeRow::to_batch(&rows.episodes).map_err(rows_err("episodes"))?;
        tx.write(Table::Episodes, round, &[b], tags.clone())?;
    }
    if !rows.transitions.is_empty() {
        let b = TransitionRow::to_batch(&rows.transitions).map_err(rows_err("transitions"))?;
        tx.write(Table::Transitions, round, &[b], tags.clone())?;
    }
    if !rows.frames.is_empty() {
        let b = FrameRow::to_batch(&rows.frames).map_err(rows_err("frames"))?;
        tx.write(Table::Frames, round, &[b], tags)?;
    }
    Ok(())
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default()
}

fn annotation(r: &FileReport) -> String {
    let name = file_name(Path::new(&r.path));
    let mut value = serde_json::json!({
        "file_name": name,
        "bytes": r.bytes,
        "status": r.status,
        "episodes": r.counts.episodes,
        "transitions": r.counts.transitions,
        "frames_copied": r.counts.frames_copied,
        "frames_not_copied": r.counts.frames_not_copied,
        "flagged_transitions": r.counts.flagged_transitions,
        "slipped_transitions": r.counts.slipped_transitions,
        "damage": r.damage_total(),
    });
    if r.counts.lost_at_rotation > 0 {
        value["lost_at_rotation"] = serde_json::json!(r.counts.lost_at_rotation);
    }
    if !r.files.is_empty() {
        value["files"] = serde_json::json!(r.files);
    }
    if !r.split_requests.is_empty() {
        value["split_requests"] = serde_json::json!(r.split_requests);
    }
    if matches!(r.status, FileStatus::Failed | FileStatus::Quarantined) {
        value["partial"] = serde_json::Value::Bool(true);
        value["io_error_offset"] = serde_json::json!(r.io_error_offset);
        value["note"] = serde_json::json!(r.note);
        value["failure"] = serde_json::json!(r.failure);
    }
    if r.status == FileStatus::Quarantined {
        value["quarantined"] = serde_json::Value::Bool(true);
    }
    value.to_string()
}

/// Reads and cuts one file. This is the per-file boundary: a panic anywhere in reading or
/// decoding it becomes that file's failure, and the run goes on with the other files.
fn cut_file(job: &Job, config: &IngestConfig, send: &Sender<Msg>, progress: &Progress) {
    let caught = std::panic::catch_unwind(AssertUnwindSafe(|| read_and_cut(job, config, send, progress)));
    let mut report = caught.unwrap_or_else(|payload| {
        let mut r = FileReport::new(
            job.path.display().to_string(),
            job.hash.clone(),
            job.bytes,
            FileStatus::Failed,
        );
        fail(&mut r, Failed::Panic(panic_message(payload.as_ref())), None);
        r
    });
    quarantine_if_repeated(&mut report, job.previous_failure.as_deref());
    progress.files_done.fetch_add(1, Ordering::Relaxed);
    let _ = send.send(Msg::Done {
        index: job.index,
        report: Box::new(report),
    });
}

/// How reading a file stopped part-way.
enum Failed {
    Io(ReadError),
    Panic(String),
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// Marks `r` failed. Rows cut before the failure are staged and committed like any others, but
/// the source's annotation marks it partial, so the next run reads the whole file again and
/// replaces them: nothing committed is lost, nothing is duplicated.
fn fail(r: &mut FileReport, why: Failed, transitions: Option<u64>) {
    let read = transitions.map_or_else(|| "the transitions".to_string(), |n| format!("the {n} transitions"));
    r.status = FileStatus::Failed;
    let (failure, note) = match why {
        Failed::Io(e) => {
            r.io_error_offset = Some(e.offset);
            (
                format!("io: {}", e.source),
                format!(
                    "failed: I/O error at offset {} ({}), will be retried: {read} read before it are committed as partial rows of this source and the next run replaces them with the whole file's",
                    e.offset, e.source
                ),
            )
        }
        Failed::Panic(msg) => (
            format!("panic: {msg}"),
            format!(
                "failed: reading or decoding it panicked ({msg}); this is a bug in ingest, please report it with the file. {read} read before it are committed as partial rows; the next run retries it once, and quarantines it if it fails the same way"
            ),
        ),
    };
    r.failure = Some(failure);
    r.note = Some(note);
}

/// A panic is deterministic for the same bytes: the second identical one quarantines the file
/// instead of failing it on every run. I/O errors may pass, so they are always retried.
fn quarantine_if_repeated(r: &mut FileReport, previous: Option<&str>) {
    let Some(failure) = r.failure.clone().filter(|f| f.starts_with("panic: ")) else {
        return;
    };
    if r.status == FileStatus::Failed && previous == Some(failure.as_str()) {
        let q = quarantined_report(r.path.clone(), r.hash.clone(), r.bytes, &failure);
        r.status = q.status;
        r.note = q.note;
    }
}

/// `ROPELINE_FAILPOINT=ingest.cut.panic:<file name>` makes cutting the file of that name panic on
/// the ingest worker (the reader thread's panic is [`crate::reader::PANIC_FAILPOINT`]); for tests
/// of the per-file panic boundary.
pub const CUT_PANIC_FAILPOINT: &str = "ingest.cut.panic";

fn read_and_cut(job: &Job, config: &IngestConfig, send: &Sender<Msg>, progress: &Progress) -> FileReport {
    if crate::reader::file_failpoint(CUT_PANIC_FAILPOINT, &job.path) {
        panic!("injected by ROPELINE_FAILPOINT={CUT_PANIC_FAILPOINT}");
    }
    let name = job.path.display().to_string();
    let mut report = FileReport::new(name.clone(), job.hash.clone(), job.bytes, FileStatus::Ingested);
    let mut cutter = if job.bag {
        report.files = split_files(&job.parts);
        let parts = job
            .parts
            .iter()
            .map(|p| crate::ros2::Part {
                name: p.name.clone(),
                hash: p.hash.clone(),
            })
            .collect();
        FileCutter::for_bag(config, job.hash.clone(), file_name(&job.path), report, parts)
    } else {
        FileCutter::for_file(&job.path, config, job.hash.clone(), file_name(&job.path), report)
    };
    let limits = ReadLimits {
        max_record_bytes: config.max_record_mb.max(1) << 20,
    };
    let paths: Vec<&Path> = job.parts.iter().map(|p| p.path.as_path()).collect();
    let selections = cutter.chunks_to_read(&paths, limits);
    let mut counts = crate::reader::ReadSummary::default();
    let mut failed = None;
    let mut read_bytes = 0u64;
    for (i, (part, select)) in job.parts.iter().zip(selections).enumerate() {
        cutter.begin_part(i);
        read_bytes += part.bytes;
        match read_part(job, part, &select, limits, &mut cutter, send, progress) {
            Ok(summary) => {
                counts.chunks += summary.chunks;
                counts.chunks_skipped += summary.chunks_skipped;
                counts.chunks_not_read += summary.chunks_not_read;
            }
            Err(why) => {
                failed = Some((part, why));
                break;
            }
        }
    }
    progress
        .bytes
        .fetch_add(job.bytes.saturating_sub(read_bytes), Ordering::Relaxed);
    let round = cutter.round();
    let (rows, mut report) = cutter.finish();
    report.counts.chunks = counts.chunks;
    report.counts.chunks_skipped = counts.chunks_skipped;
    report.counts.chunks_not_read = counts.chunks_not_read;
    if let Some((part, why)) = failed {
        let n = report.counts.transitions;
        fail(&mut report, why, Some(n));
        if job.bag {
            report.note = report.note.map(|note| format!("in split file {}: {note}", part.name));
        }
    }
    if report.status == FileStatus::Ingested && report.damage_total() > 0 {
        report.status = FileStatus::Damaged;
    }
    let _ = send.send(Msg::Batch {
        hash: job.hash.clone(),
        file: name,
        round,
        rows,
    });
    report
}

/// Reads one file of a job through its cutter, staging full batches as they come; progress
/// counts the file's bytes as they are read.
fn read_part(
    job: &Job,
    part: &PartFile,
    select: &ChunkSelection,
    limits: ReadLimits,
    cutter: &mut FileCutter<'_>,
    send: &Sender<Msg>,
    progress: &Progress,
) -> Result<crate::reader::ReadSummary, Failed> {
    let mut reported_bytes = 0u64;
    let mut reported_transitions = cutter.transitions();
    // Reading and decompressing run on their own thread, cutting and perception on this one.
    let (events_in, events_out) = crossbeam_channel::bounded::<Vec<LogEvent>>(2);
    let read = std::thread::scope(|scope| {
        let reader = scope.spawn(move || read_in_batches(&part.path, limits, select, &events_in));
        // Owned here, so that a panic below drops it and the reader's sends fail instead of
        // blocking the scope's join for ever.
        let events_out = events_out;
        for event in events_out.iter().flatten() {
            if let LogEvent::Message { offset, .. } = &event
                && *offset > reported_bytes
            {
                progress.bytes.fetch_add(offset - reported_bytes, Ordering::Relaxed);
                reported_bytes = *offset;
            }
            cutter.on_event(event);
            let t = cutter.transitions();
            progress
                .transitions
                .fetch_add(t - reported_transitions, Ordering::Relaxed);
            reported_transitions = t;
            if let Some(rows) = cutter.take_batch_if_full() {
                let _ = send.send(Msg::Batch {
                    hash: job.hash.clone(),
                    file: job.path.display().to_string(),
                    round: cutter.round(),
                    rows,
                });
            }
        }
        match reader.join() {
            Ok(read) => read.map_err(Failed::Io),
            Err(payload) => Err(Failed::Panic(panic_message(payload.as_ref()))),
        }
    });
    progress
        .bytes
        .fetch_add(part.bytes.saturating_sub(reported_bytes), Ordering::Relaxed);
    read
}
