//! Building an index from a pinned store snapshot, and saving / loading it beside the store.
//!
//! File layout (`<dir>/knn-<snapshot>.bin`): the 8-byte magic `RLKNN001`, the header length as a
//! little-endian `u64`, a JSON header `{ snapshot, entries }`, then `entries.len() * PAIR_BYTES`
//! bytes of thumbnail pairs in entry order.

use std::collections::{HashMap, HashSet};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use arrow::array::{Array, AsArray, RecordBatch};
use arrow::datatypes::{Float32Type, Float64Type, UInt32Type};
use ropeline_schemas::tables::THUMBNAIL_BYTES;
use ropeline_schemas::{Source, Split, Table, rows};
use ropeline_store::{ScanOptions, Snapshot, StoreError, fsutil};
use serde::{Deserialize, Serialize};

use crate::knn::{Entry, KnnIndex, PAIR_BYTES};

const MAGIC: &[u8; 8] = b"RLKNN001";

#[derive(Debug, thiserror::Error)]
pub enum IndexError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("index file {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Write(#[from] fsutil::AtomicWriteError),
    #[error("index file {path} is not a ropeline kNN index ({reason}); delete it and run `ropeline index build`")]
    BadFile { path: PathBuf, reason: String },
    #[error(
        "the index in {dir} was built from snapshot {found}, but the store is at snapshot {wanted}; \
         run `ropeline index build --incremental` to bring it up to date"
    )]
    StaleSnapshot { dir: PathBuf, found: u64, wanted: u64 },
    #[error("no kNN index in {dir}; run `ropeline index build` first")]
    Missing { dir: PathBuf },
    #[error("store column {column}: {reason}; is the store's schema current (`ropeline store check`)?")]
    BadColumn { column: &'static str, reason: String },
    #[error("transition {transition} refers to frame {frame}, which has no thumbnail in the snapshot")]
    MissingFrame { transition: String, frame: String },
}

pub type Result<T> = std::result::Result<T, IndexError>;

/// `<dir>/knn-<snapshot>.bin`.
pub fn index_path(dir: &Path, snapshot: u64) -> PathBuf {
    dir.join(format!("knn-{snapshot:020}.bin"))
}

/// One transition row as read for the index.
struct Pending {
    entry: Entry,
    before: String,
    after: String,
}

/// Builds the index of every transition of `snap`.
pub fn build(snap: &Snapshot<'_>) -> Result<KnnIndex> {
    build_incremental(snap, None)
}

/// Builds the index of `snap`, reusing the thumbnails of `previous` for transitions it already
/// holds: only new transitions' frames are copied. Transitions gone from `snap` are dropped.
pub fn build_incremental(snap: &Snapshot<'_>, previous: Option<KnnIndex>) -> Result<KnnIndex> {
    let rows = read_transitions(snap)?;
    let live: HashSet<&str> = rows.iter().map(|r| r.entry.transition_id.as_str()).collect();
    let (mut entries, mut data) = (Vec::new(), Vec::new());
    let mut known = HashSet::new();
    if let Some(prev) = &previous {
        for (i, e) in prev.entries.iter().enumerate() {
            if live.contains(e.transition_id.as_str()) {
                known.insert(e.transition_id.clone());
                entries.push(e.clone());
                data.extend_from_slice(&prev.data[i * PAIR_BYTES..(i + 1) * PAIR_BYTES]);
            }
        }
    }
    let new: Vec<Pending> = rows
        .into_iter()
        .filter(|r| !known.contains(&r.entry.transition_id))
        .collect();
    let wanted: HashSet<&str> = new.iter().flat_map(|r| [r.before.as_str(), r.after.as_str()]).collect();
    let thumbs = read_thumbnails(snap, &wanted)?;
    for r in new {
        for frame in [&r.before, &r.after] {
            let t = thumbs.get(frame.as_str()).ok_or_else(|| IndexError::MissingFrame {
                transition: r.entry.transition_id.clone(),
                frame: frame.clone(),
            })?;
            data.extend_from_slice(t);
        }
        entries.push(r.entry);
    }
    Ok(KnnIndex {
        snapshot: snap.id().0,
        entries,
        data,
        norms: Default::default(),
    })
}

fn bad(column: &'static str, reason: &str) -> IndexError {
    IndexError::BadColumn {
        column,
        reason: reason.into(),
    }
}

fn strings<'b>(b: &'b RecordBatch, column: &'static str) -> Result<&'b arrow::array::StringArray> {
    rows::column(b, column).map_err(|e| bad(column, &e.to_string()))
}

fn prim<'b, T: arrow::datatypes::ArrowPrimitiveType>(
    b: &'b RecordBatch,
    column: &'static str,
) -> Result<&'b arrow::array::PrimitiveArray<T>> {
    rows::column(b, column).map_err(|e| bad(column, &e.to_string()))
}

const TRANSITION_COLUMNS: [&str; 12] = [
    "transition_id",
    "episode_id",
    "round",
    "source",
    "split",
    "before_frame_id",
    "after_frame_id",
    "image_width",
    "image_height",
    "pick_px_x",
    "pick_px_y",
    "theta_rad",
];

fn read_transitions(snap: &Snapshot<'_>) -> Result<Vec<Pending>> {
    let mut columns: Vec<String> = TRANSITION_COLUMNS.iter().map(|s| s.to_string()).collect();
    columns.push("length_m".into());
    let opts = ScanOptions {
        columns: Some(columns),
        batch_size: 8192,
    };
    let mut out = Vec::new();
    for b in snap.read_table(Table::Transitions, &opts)? {
        let (tid, eid, src, split) = (
            strings(&b, "transition_id")?,
            strings(&b, "episode_id")?,
            strings(&b, "source")?,
            strings(&b, "split")?,
        );
        let (before, after) = (strings(&b, "before_frame_id")?, strings(&b, "after_frame_id")?);
        let (round, w, h) = (
            prim::<UInt32Type>(&b, "round")?,
            prim::<UInt32Type>(&b, "image_width")?,
            prim::<UInt32Type>(&b, "image_height")?,
        );
        let (px, py) = (
            prim::<Float32Type>(&b, "pick_px_x")?,
            prim::<Float32Type>(&b, "pick_px_y")?,
        );
        let (theta, len) = (
            prim::<Float64Type>(&b, "theta_rad")?,
            prim::<Float64Type>(&b, "length_m")?,
        );
        for i in 0..b.num_rows() {
            let entry = Entry {
                transition_id: tid.value(i).into(),
                episode_id: eid.value(i).into(),
                split: Split::parse(split.value(i)).ok_or_else(|| bad("split", split.value(i)))?,
                round: round.value(i),
                source: Source::parse(src.value(i)).ok_or_else(|| bad("source", src.value(i)))?,
                image_width: w.value(i),
                image_height: h.value(i),
                pick_px_x: px.value(i),
                pick_px_y: py.value(i),
                theta_rad: theta.value(i),
                length_m: len.value(i),
            };
            out.push(Pending {
                entry,
                before: before.value(i).into(),
                after: after.value(i).into(),
            });
        }
    }
    Ok(out)
}

/// The thumbnails of the `wanted` frames (reads only the `frame_id` and `thumbnail` columns).
fn read_thumbnails(snap: &Snapshot<'_>, wanted: &HashSet<&str>) -> Result<HashMap<String, Vec<u8>>> {
    let mut out = HashMap::new();
    if wanted.is_empty() {
        return Ok(out);
    }
    let opts = ScanOptions {
        columns: Some(vec!["frame_id".into(), "thumbnail".into()]),
        batch_size: 4096,
    };
    for b in snap.read_table(Table::Frames, &opts)? {
        let ids = strings(&b, "frame_id")?;
        let thumbs = b
            .column_by_name("thumbnail")
            .and_then(|c| c.as_fixed_size_binary_opt())
            .ok_or_else(|| bad("thumbnail", "missing or not fixed-size binary"))?;
        if thumbs.value_length() as usize != THUMBNAIL_BYTES {
            return Err(bad("thumbnail", "not 3072 bytes"));
        }
        for i in 0..b.num_rows() {
            if wanted.contains(ids.value(i)) && !thumbs.is_null(i) {
                out.insert(ids.value(i).to_string(), thumbs.value(i).to_vec());
            }
        }
    }
    Ok(out)
}

#[derive(Serialize, Deserialize)]
struct Header {
    snapshot: u64,
    entries: Vec<Entry>,
}

impl KnnIndex {
    /// Writes the index to `index_path(dir, snapshot)`, atomically ([`fsutil::write_atomic_with`]).
    pub fn save(&self, dir: &Path) -> Result<PathBuf> {
        let path = index_path(dir, self.snapshot);
        let io = |source| IndexError::Io {
            path: path.clone(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(io)?;
        let header = Header {
            snapshot: self.snapshot,
            entries: self.entries.clone(),
        };
        let json = serde_json::to_vec(&header).map_err(|e| io(std::io::Error::other(e)))?;
        fsutil::write_atomic_with(&path, |f| {
            f.write_all(MAGIC)?;
            f.write_all(&(json.len() as u64).to_le_bytes())?;
            f.write_all(&json)?;
            f.write_all(&self.data)
        })?;
        Ok(path)
    }

    /// Reads an index file.
    pub fn load(path: &Path) -> Result<Self> {
        let io = |source| IndexError::Io {
            path: path.to_path_buf(),
            source,
        };
        let badf = |reason: &str| IndexError::BadFile {
            path: path.to_path_buf(),
            reason: reason.into(),
        };
        let mut f = std::fs::File::open(path).map_err(io)?;
        let mut head = [0u8; 16];
        f.read_exact(&mut head).map_err(|_| badf("too short"))?;
        if &head[..8] != MAGIC {
            return Err(badf("wrong magic"));
        }
        let len = u64::from_le_bytes(head[8..].try_into().map_err(|_| badf("header"))?) as usize;
        let mut json = vec![0u8; len];
        f.read_exact(&mut json).map_err(|_| badf("truncated header"))?;
        let header: Header = serde_json::from_slice(&json).map_err(|e| badf(&e.to_string()))?;
        let mut data = Vec::with_capacity(header.entries.len() * PAIR_BYTES);
        f.read_to_end(&mut data).map_err(io)?;
        KnnIndex::from_parts(header.snapshot, header.entries, data)
            .ok_or_else(|| badf("thumbnail bytes do not match entries"))
    }
}

/// The newest index file in `dir` (by snapshot id), if any.
pub fn latest_in(dir: &Path) -> Option<(u64, PathBuf)> {
    let rd = std::fs::read_dir(dir).ok()?;
    rd.filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let id = name.strip_prefix("knn-")?.strip_suffix(".bin")?.parse::<u64>().ok()?;
            Some((id, e.path()))
        })
        .max_by_key(|(id, _)| *id)
}

/// Loads the index for `snapshot` from `dir`, refusing one built from another snapshot.
pub fn load_for(dir: &Path, snapshot: u64) -> Result<KnnIndex> {
    let path = index_path(dir, snapshot);
    if path.exists() {
        let index = KnnIndex::load(&path)?;
        if index.snapshot != snapshot {
            return Err(IndexError::StaleSnapshot {
                dir: dir.into(),
                found: index.snapshot,
                wanted: snapshot,
            });
        }
        return Ok(index);
    }
    match latest_in(dir) {
        Some((found, _)) => Err(IndexError::StaleSnapshot {
            dir: dir.into(),
            found,
            wanted: snapshot,
        }),
        None => Err(IndexError::Missing { dir: dir.into() }),
    }
}
