//! What a run did, per file or bag folder: the machine-readable report (`--report`) and its human summary.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// What was wrong with one part of a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DamageKind {
    /// Not an MCAP file at all.
    NotMcap,
    /// The file ends early (the writer crashed): what came before was read.
    Truncated,
    /// A record's framing or content does not parse.
    CorruptRecord,
    /// A chunk fails decompression or its CRC.
    CorruptChunk,
    /// A ropeline topic logged with a schema this version does not read.
    UnknownSchema,
    /// A topic ingest needs is not in the file.
    MissingTopic,
    /// A message's log time is earlier than the one before it.
    OutOfOrder,
    /// A message that does not decode (bad JSON, bad CDR).
    BadMessage,
    /// An action request with NaN or out-of-range values.
    BadAction,
    /// An action result whose before or after frame is not in the log.
    MissingFrame,
    /// A camera image whose size is not the calibrated camera's.
    WrongImageSize,
    /// The `ropeline` metadata record is missing or unreadable.
    BadMetadata,
}

/// One problem, with where it was.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Damage {
    /// Byte offset in the file of the record (or chunk) concerned; 0 for whole-file problems (a missing topic).
    pub offset: u64,
    pub kind: DamageKind,
    pub message: String,
    /// Of a bag folder's report: the split file the offset is in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
}

impl Damage {
    pub fn new(offset: u64, kind: DamageKind, message: String) -> Self {
        Self {
            offset,
            kind,
            message,
            file: None,
        }
    }
}

/// One split file of a bag folder.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SplitFile {
    /// Its name in the folder.
    pub name: String,
    /// BLAKE3 of the file, 64 hex digits.
    pub hash: String,
    pub bytes: u64,
}

/// A transition of a bag folder whose action started in an earlier split file than the one that
/// holds its done message: the row's `source_file_hash` and `result_log_offset` are the done
/// message's, and its `request_log_offset` is an offset in this file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SplitRequest {
    pub transition_id: String,
    /// The split file holding the start message, by name and hash.
    pub file: String,
    pub file_hash: String,
    pub offset: u64,
}

/// What happened to one input file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FileStatus {
    /// Read whole, every row written.
    Ingested,
    /// Already in the store (same content hash), or a duplicate of another input of this run.
    Skipped,
    /// Read with problems: every recoverable row written, the problems listed.
    Damaged,
    /// An I/O error stopped reading it: at the start (`note`), or part-way (`io_error_offset`),
    /// in which case the rows read before it are committed, the store marks the source partial,
    /// and the next run reads the whole file again and replaces them. A bag folder whose
    /// `metadata.yaml` cannot be read, or names a split file that is not there, is failed too
    /// (`note` says what to do), and nothing of it is read.
    Failed,
    /// Reading or decoding it failed the same way (`failure`) on two runs, so it is not read again
    /// (`--force` retries it). Rows read before the failure stay committed as partial rows.
    Quarantined,
    /// Read cleanly, but nothing in it is a log ingest can use with the configuration given: no
    /// ropeline metadata record and none of ropeline's topics, or a rosbag2 recording that
    /// `[ingest.ros2]` does not map (`note` says what to set). Nothing is taken and the file is
    /// not marked ingested, so a run with the right settings reads it.
    Unrecognised,
    /// A rosbag2 bag folder that disagrees with what the store holds of it: it was ingested before
    /// and one of its split files has changed since, or one of its files was ingested by itself.
    /// Nothing is taken; `note` names the files, and `--force` replaces those rows with the folder's.
    Conflicting,
}

/// Rows and events counted for one file.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileCounts {
    pub messages: u64,
    pub chunks: u64,
    pub chunks_skipped: u64,
    /// Chunks of a rosbag2 recording that hold no frame ingest keeps, not decompressed (not damage).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub chunks_not_read: u64,
    pub episodes: u64,
    pub transitions: u64,
    pub frames_copied: u64,
    pub frames_not_copied: u64,
    /// Actions the robot reported as failed (`ok: false`): no transition, the episode ends.
    pub failed_actions: u64,
    /// Transitions with at least one quality flag.
    pub flagged_transitions: u64,
    /// Transitions whose grasp slipped (the `slipped` flag); absent in reports written before it.
    #[serde(default)]
    pub slipped_transitions: u64,
    /// Transitions lost because the file's first action starts from a frame of the previous file
    /// (logs rotated by a collector that did not repeat that frame); not damage, see `note`.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub lost_at_rotation: u64,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

/// The report of one file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FileReport {
    pub path: String,
    /// BLAKE3 of the file, 64 hex digits (empty if it could not be read).
    pub hash: String,
    pub bytes: u64,
    pub status: FileStatus,
    /// Why it was skipped, the I/O error that failed it, or why its first transition was lost at
    /// a rotation (`counts.lost_at_rotation`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// Where reading failed with an I/O error part-way (status `failed`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub io_error_offset: Option<u64>,
    /// What failed the file (status `failed` or `quarantined`): `io: ...` for an I/O error, which
    /// is retried on every run, or `panic: ...` for a reader or decoder that panicked, which
    /// quarantines the file when it happens again.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    pub counts: FileCounts,
    /// Messages on topics ingest does not read, by topic (kept in the raw log, not an error).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub foreign_topics: BTreeMap<String, u64>,
    /// Of a bag folder: its split files, in the order they were read.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub files: Vec<SplitFile>,
    /// Of a bag folder: the transitions whose start message is in an earlier split file.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub split_requests: Vec<SplitRequest>,
    /// Problems by kind.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub damage_counts: BTreeMap<DamageKind, u64>,
    /// The first problems in file order (at most [`MAX_LISTED_DAMAGE`]); all are counted above.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub damage: Vec<Damage>,
}

/// Problems listed per file in the report; the rest are only counted.
pub const MAX_LISTED_DAMAGE: usize = 100;

impl FileReport {
    pub fn new(path: String, hash: String, bytes: u64, status: FileStatus) -> Self {
        Self {
            path,
            hash,
            bytes,
            status,
            note: None,
            io_error_offset: None,
            failure: None,
            counts: FileCounts::default(),
            foreign_topics: BTreeMap::new(),
            files: Vec::new(),
            split_requests: Vec::new(),
            damage_counts: BTreeMap::new(),
            damage: Vec::new(),
        }
    }

    pub fn add_damage(&mut self, d: Damage) {
        tracing::warn!(file = %self.path, offset = d.offset, kind = ?d.kind, "{}", d.message);
        *self.damage_counts.entry(d.kind).or_insert(0) += 1;
        if self.damage.len() < MAX_LISTED_DAMAGE {
            self.damage.push(d);
        }
    }

    pub fn damage_total(&self) -> u64 {
        self.damage_counts.values().sum()
    }
}

/// The report of one run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    pub store: String,
    /// Snapshots this run committed, in order (empty when nothing changed).
    pub snapshots: Vec<u64>,
    pub files: Vec<FileReport>,
    pub totals: Totals,
}

#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Totals {
    pub ingested: u64,
    pub skipped: u64,
    pub damaged: u64,
    pub failed: u64,
    /// Files not read because they failed the same way twice; absent in reports written before it.
    #[serde(default)]
    pub quarantined: u64,
    /// Files nothing could be taken from with this configuration (see [`FileStatus::Unrecognised`]).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub unrecognised: u64,
    /// Bag folders at odds with the store (see [`FileStatus::Conflicting`]).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub conflicting: u64,
    pub bytes: u64,
    pub episodes: u64,
    pub transitions: u64,
    pub frames_copied: u64,
    pub damage: u64,
    /// Transitions whose grasp slipped; absent in reports written before it.
    #[serde(default)]
    pub slipped_transitions: u64,
    /// Transitions lost where an older collector rotated a log (see `FileCounts::lost_at_rotation`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub lost_at_rotation: u64,
}

impl RunReport {
    pub fn finish_totals(&mut self) {
        let mut t = Totals::default();
        for f in &self.files {
            match f.status {
                FileStatus::Ingested => t.ingested += 1,
                FileStatus::Skipped => t.skipped += 1,
                FileStatus::Damaged => t.damaged += 1,
                FileStatus::Failed => t.failed += 1,
                FileStatus::Quarantined => t.quarantined += 1,
                FileStatus::Unrecognised => t.unrecognised += 1,
                FileStatus::Conflicting => t.conflicting += 1,
            }
            t.bytes += f.bytes;
            t.episodes += f.counts.episodes;
            t.transitions += f.counts.transitions;
            t.frames_copied += f.counts.frames_copied;
            t.damage += f.damage_total();
            t.slipped_transitions += f.counts.slipped_transitions;
            t.lost_at_rotation += f.counts.lost_at_rotation;
        }
        self.totals = t;
    }

    /// Whether any file was damaged, failed, is quarantined or unrecognised (a quarantined file
    /// keeps the run from being clean until it is fixed, removed or retried with `--force`; an
    /// unrecognised one until the configuration maps it).
    pub fn any_damage(&self) -> bool {
        let t = &self.totals;
        t.damaged + t.failed + t.quarantined + t.unrecognised + t.conflicting > 0
    }

    /// One line for people.
    pub fn human_summary(&self) -> String {
        let t = &self.totals;
        let quarantined = match t.quarantined {
            0 => String::new(),
            n => format!(", {n} quarantined"),
        };
        let unrecognised = match t.unrecognised {
            0 => String::new(),
            n => format!(", {n} unrecognised"),
        };
        let conflicting = match t.conflicting {
            0 => String::new(),
            n => format!(", {n} conflicting"),
        };
        let lost = match t.lost_at_rotation {
            0 => String::new(),
            n => format!(", {n} lost at rotation (logs of an older collector, see docs/ingest.md)"),
        };
        let snap = match self.snapshots.last() {
            Some(s) => format!("snapshot {s}"),
            None => "store unchanged".into(),
        };
        format!(
            "ingest: {} files ({} ingested, {} skipped, {} damaged, {} failed{quarantined}{unrecognised}{conflicting}), {:.1} MB, {} episodes, {} transitions ({} slipped), {} frames, {} problems{lost}; {snap}",
            self.files.len(),
            t.ingested,
            t.skipped,
            t.damaged,
            t.failed,
            t.bytes as f64 / 1e6,
            t.episodes,
            t.transitions,
            t.slipped_transitions,
            t.frames_copied,
            t.damage
        )
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
    }
}
