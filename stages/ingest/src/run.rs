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
use crate::discover::{discover, hash_file};
use crate::error::IngestError;
use crate::format::FileCutter;
use crate::reader::{ChunkSelection, LogEvent, ReadError, ReadLimits, read_log_selected};
use crate::report::{FileReport, FileStatus, RunReport};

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
    path: PathBuf,
    hash: String,
    bytes: u64,
    /// How the previous run's read of this source failed, if it did.
    previous_failure: Option<String>,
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
        report: FileReport,
    },
}

/// Ingests every MCAP file under `inputs` into `store`.
pub fn ingest(
    store: &Store,
    inputs: &[PathBuf],
    opts: &IngestOptions,
    progress: &Progress,
) -> Result<RunReport, IngestError> {
    let files = discover(inputs)?;
    let pool = pool(&opts.config)?;
    let hashed: Vec<(PathBuf, std::io::Result<(String, u64)>)> =
        pool.install(|| files.par_iter().map(|p| (p.clone(), hash_and_size(p))).collect());
    let mut report = RunReport {
        store: store.root().to_string(),
        ..Default::default()
    };
    let ingested = ingested_sources(store)?;
    let failed = failed_sources(store)?;
    let mut reports: Vec<Option<FileReport>> = Vec::new();
    let mut jobs = Vec::new();
    let mut seen: HashMap<String, String> = HashMap::new();
    for (path, hashed) in hashed {
        let name = path.display().to_string();
        let index = reports.len();
        match hashed {
            Err(e) => {
                let mut r = FileReport::new(name, String::new(), 0, FileStatus::Failed);
                r.note = Some(format!("cannot read the file: {e}"));
                reports.push(Some(r));
            }
            Ok((hash, bytes)) => {
                if let Some(first) = seen.get(&hash) {
                    let mut r = FileReport::new(name, hash, bytes, FileStatus::Skipped);
                    r.note = Some(format!("same content as {first}, ingested once"));
                    reports.push(Some(r));
                } else if ingested.contains_key(&hash) && !opts.force {
                    seen.insert(hash.clone(), name.clone());
                    let mut r = FileReport::new(name, hash, bytes, FileStatus::Skipped);
                    r.note = Some("already in the store (same content hash); use --force to re-ingest".into());
                    reports.push(Some(r));
                } else if let Some(Failure {
                    quarantined: true,
                    failure,
                    ..
                }) = failed.get(&hash).filter(|_| !opts.force)
                {
                    seen.insert(hash.clone(), name.clone());
                    reports.push(Some(quarantined_report(name, hash, bytes, failure)));
                } else {
                    seen.insert(hash.clone(), name.clone());
                    progress.total_bytes.fetch_add(bytes, Ordering::Relaxed);
                    let previous_failure = failed.get(&hash).map(|f| f.failure.clone());
                    jobs.push(Job {
                        index,
                        path,
                        hash,
                        bytes,
                        previous_failure,
                    });
                    reports.push(None);
                }
            }
        }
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
        .filter(|(_, v)| !is_partial(v))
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
    if tx.is_empty() {
        return Ok((done, None));
    }
    let id = tx.commit_with_retries(opts.commit_retries)?;
    Ok((done, Some(id.0)))
}

/// Removes live rows of these sources: the rows of a forced re-ingest, or the partial rows left by
/// a run whose read of the file failed part-way (its `ingested/` annotation says `partial`).
fn remove_previous_rows(tx: &mut Transaction<'_>, group: &[Job]) -> Result<(), IngestError> {
    let hashes: std::collections::HashSet<&str> = group.iter().map(|j| j.hash.as_str()).collect();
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
            Msg::Done { index, report } => done.push((index, report)),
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

fn annotation(r: &FileReport) -> String {
    let name = Path::new(&r.path)
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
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
        report,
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
    let file_name = job
        .path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let report = FileReport::new(name.clone(), job.hash.clone(), job.bytes, FileStatus::Ingested);
    let mut cutter = FileCutter::for_file(&job.path, config, job.hash.clone(), file_name, report);
    let limits = ReadLimits {
        max_record_bytes: config.max_record_mb.max(1) << 20,
    };
    let mut reported_bytes = 0u64;
    let mut reported_transitions = 0u64;
    // Reading and decompressing run on their own thread, cutting and perception on this one.
    let (events_in, events_out) = crossbeam_channel::bounded::<Vec<LogEvent>>(2);
    let select = cutter.chunks_to_read(&job.path, limits);
    let read = std::thread::scope(|scope| {
        let reader = scope.spawn(move || read_in_batches(&job.path, limits, &select, &events_in));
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
                let round = cutter.round();
                let _ = send.send(Msg::Batch {
                    hash: job.hash.clone(),
                    file: name.clone(),
                    round,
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
        .fetch_add(job.bytes.saturating_sub(reported_bytes), Ordering::Relaxed);
    let round = cutter.round();
    let (rows, mut report) = cutter.finish();
    match read {
        Ok(summary) => {
            report.counts.chunks = summary.chunks;
            report.counts.chunks_skipped = summary.chunks_skipped;
            report.counts.chunks_not_read = summary.chunks_not_read;
        }
        Err(why) => {
            let n = report.counts.transitions;
            fail(&mut report, why, Some(n));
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
