//! The shard file format and the set manifest.
//!
//! A shard file (`train-00000.bin`, `val-00003.bin`, ...) is: the 8-byte magic `RLSHARD1`, the
//! header length as a little-endian `u64`, a JSON [`ShardHeader`] (the transition ids in record
//! order), then `samples` fixed-size records of [`record_bytes`]: the before image, the after image
//! (each `input_size² · 3` bytes of `rgb8`, row-major), `pick_class` as a little-endian `u16`,
//! `theta_bin` as a `u8` and `length_bin` as a `u8`, then the action's [`BinOffsets`] inside those
//! bins as four little-endian `f32` (pick x, pick y, θ, length; each in [-0.5, 0.5]).
//!
//! Format 1 had no offsets; its sets are not read (build the set again: its id changes with the
//! format version).

use std::path::Path;

use ropeline_schemas::{BinOffsets, DiscreteAction, LengthBin, PickClass, PickRegion, Split, ThetaBin};
use serde::{Deserialize, Serialize};

use crate::config::ShardConfig;
use crate::error::{Result, ShardError};

/// The version of the shard file and manifest format; part of every set id.
pub const FORMAT_VERSION: u32 = 2;
/// The first 8 bytes of every shard file.
pub const MAGIC: &[u8; 8] = b"RLSHARD2";
/// The manifest's file name inside a set directory.
pub const MANIFEST_FILE: &str = "manifest.json";

/// One training pair: the images before and after an action, the action's three labels and where
/// inside those bins the action lay.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub transition_id: String,
    /// `rgb8`, row-major, `input_size * input_size * 3` bytes.
    pub before: Vec<u8>,
    /// `rgb8`, row-major, `input_size * input_size * 3` bytes.
    pub after: Vec<u8>,
    pub label: DiscreteAction,
    pub offsets: BinOffsets,
}

/// Bytes of a record's labels and offsets.
const LABEL_BYTES: usize = 4 + 4 * 4;

/// Bytes of one image at `input_size`.
pub fn image_bytes(input_size: u32) -> usize {
    input_size as usize * input_size as usize * 3
}

/// Bytes of one record: two images, 4 bytes of labels and 16 of offsets.
pub fn record_bytes(input_size: u32) -> usize {
    2 * image_bytes(input_size) + LABEL_BYTES
}

/// The JSON header of a shard file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardHeader {
    pub format_version: u32,
    pub set_id: String,
    pub split: Split,
    pub index: u32,
    pub input_size: u32,
    pub transition_ids: Vec<String>,
}

/// A shard set's description: what it was built from and how, and its files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardManifest {
    pub format_version: u32,
    pub set_id: String,
    /// The store snapshot the set was built from.
    pub snapshot: u64,
    /// The configuration, normalised (sources sorted and deduplicated).
    pub config: ShardConfig,
    pub input_size: u32,
    pub samples_per_shard: u32,
    /// The part of the image the pick classes are cells of (the config's `pick_grid` resolved
    /// on this snapshot); absent in sets built before regions existed, which are the whole image.
    #[serde(default)]
    pub pick_region: PickRegion,
    /// The resampling to `input_size` ([`ropeline_vision::RESIZE_METHOD`]).
    pub resize: String,
    pub train: SplitIndex,
    pub val: SplitIndex,
    /// Transitions that passed the filters but could not be made into samples, with why.
    pub skipped: Vec<SkippedTransition>,
    /// How many transitions the filters kept and dropped.
    pub filtered: FilterCounts,
    /// RFC 3339, UTC.
    pub created_at: String,
}

impl ShardManifest {
    pub fn split(&self, split: Split) -> &SplitIndex {
        match split {
            Split::Train => &self.train,
            Split::Val => &self.val,
        }
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SplitIndex {
    pub samples: u64,
    pub shards: Vec<ShardFileEntry>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardFileEntry {
    /// File name inside the set directory.
    pub file: String,
    pub samples: u32,
    pub bytes: u64,
    /// BLAKE3 of the whole file, hex.
    pub blake3: String,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SkippedTransition {
    pub transition_id: String,
    pub reason: String,
}

/// The transitions of the snapshot and what the filters did with them.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FilterCounts {
    /// Transitions in the snapshot.
    pub transitions: u64,
    /// Dropped because their source is not in `config.sources`.
    pub other_source: u64,
    /// Dropped because they carry a quality flag and `config.exclude_flagged` is set.
    pub flagged: u64,
    /// Random training-split transitions outside `config.random_subset`.
    #[serde(default)]
    pub outside_subset: u64,
    /// Validation-split transitions of a source not in `config.val_sources`.
    #[serde(default)]
    pub not_validated: u64,
    /// Kept by the filters (samples + skipped).
    pub kept: u64,
}

/// The file name of shard `index` of `split`.
pub fn shard_file_name(split: Split, index: usize) -> String {
    format!("{}-{index:05}.bin", split.as_str())
}

/// Encodes a sample's labels and offsets as the record's last bytes.
pub(crate) fn label_bytes(label: &DiscreteAction, offsets: &BinOffsets) -> [u8; LABEL_BYTES] {
    let mut out = [0u8; LABEL_BYTES];
    out[..2].copy_from_slice(&(label.pick.index() as u16).to_le_bytes());
    out[2] = label.theta.index() as u8;
    out[3] = label.length.index() as u8;
    for (k, v) in offsets.to_array().into_iter().enumerate() {
        out[4 + 4 * k..8 + 4 * k].copy_from_slice(&v.to_le_bytes());
    }
    out
}

/// The offsets of a record's last 16 bytes, each checked to lie in [-0.5, 0.5].
fn parse_offsets(bytes: &[u8]) -> std::result::Result<BinOffsets, String> {
    let mut v = [0f32; 4];
    for (k, slot) in v.iter_mut().enumerate() {
        *slot = f32::from_le_bytes(bytes[4 * k..4 * k + 4].try_into().expect("4 bytes"));
        if !(-0.5..=0.5).contains(slot) {
            return Err(format!("bin offset {k} is {slot}, outside [-0.5, 0.5]"));
        }
    }
    Ok(BinOffsets::clamped(v))
}

/// Parses a whole shard file, checking it against its manifest entry.
/// The samples of one shard file's bytes, its layout checked as [`crate::ShardSet`] checks a file
/// it loads, without a set manifest to hold its size, hash and sample count against: for tools and
/// the fuzz targets.
pub fn parse_shard_bytes(path: &Path, data: &[u8], input_size: u32) -> Result<Vec<Sample>> {
    parse_layout(path, data, input_size, None)
}

pub(crate) fn parse_shard(path: &Path, data: &[u8], entry: &ShardFileEntry, input_size: u32) -> Result<Vec<Sample>> {
    let corrupt = |reason: String| ShardError::CorruptShard {
        path: path.to_path_buf(),
        reason,
    };
    if data.len() as u64 != entry.bytes {
        return Err(corrupt(format!(
            "{} bytes, the manifest says {}",
            data.len(),
            entry.bytes
        )));
    }
    let hash = blake3::hash(data).to_hex().to_string();
    if hash != entry.blake3 {
        return Err(corrupt(format!(
            "BLAKE3 {hash} differs from the manifest's {}",
            entry.blake3
        )));
    }
    parse_layout(path, data, input_size, Some(entry.samples as usize))
}

/// The samples of a shard file whose size and hash were checked (or are not known): the magic, the
/// header, and `expected` samples where the manifest says how many.
fn parse_layout(path: &Path, data: &[u8], input_size: u32, expected: Option<usize>) -> Result<Vec<Sample>> {
    let corrupt = |reason: String| ShardError::CorruptShard {
        path: path.to_path_buf(),
        reason,
    };
    if data.len() < 16 || &data[..8] != MAGIC {
        let found = String::from_utf8_lossy(&data[..data.len().min(8)]).into_owned();
        let hint = if found == "RLSHARD1" {
            "; it is format 1 (no bin offsets): build the shard set again with this version"
        } else {
            ""
        };
        return Err(corrupt(format!("no RLSHARD2 magic{hint}")));
    }
    let hlen = u64::from_le_bytes(data[8..16].try_into().expect("8 bytes")) as usize;
    let body = 16usize
        .checked_add(hlen)
        .filter(|&b| b <= data.len())
        .ok_or_else(|| corrupt(format!("header length {hlen} runs past the end")))?;
    let header: ShardHeader =
        serde_json::from_slice(&data[16..body]).map_err(|e| corrupt(format!("bad header: {e}")))?;
    if header.input_size != input_size {
        return Err(corrupt(format!(
            "input size {} in the header, {input_size} in the manifest",
            header.input_size
        )));
    }
    let n = header.transition_ids.len();
    if let Some(expected) = expected.filter(|&e| e != n) {
        return Err(corrupt(format!(
            "{n} transition ids in the header, the manifest says {expected}"
        )));
    }
    let rec = record_bytes(input_size);
    let img = image_bytes(input_size);
    if data.len() - body != n * rec {
        return Err(corrupt(format!(
            "{} bytes of records, expected {n} records of {rec}",
            data.len() - body
        )));
    }
    let mut out = Vec::with_capacity(n);
    for (i, id) in header.transition_ids.into_iter().enumerate() {
        let r = &data[body + i * rec..body + (i + 1) * rec];
        let l = &r[2 * img..];
        let pick = u16::from_le_bytes([l[0], l[1]]);
        let bad_label = |e: ropeline_schemas::ActionError| corrupt(format!("record {i} ({id}): {e}"));
        let label = DiscreteAction {
            pick: PickClass::new(u32::from(pick)).map_err(bad_label)?,
            theta: ThetaBin::new(u32::from(l[2])).map_err(bad_label)?,
            length: LengthBin::new(u32::from(l[3])).map_err(bad_label)?,
        };
        let offsets = parse_offsets(&l[4..]).map_err(|e| corrupt(format!("record {i} ({id}): {e}")))?;
        out.push(Sample {
            transition_id: id,
            before: r[..img].to_vec(),
            after: r[img..2 * img].to_vec(),
            label,
            offsets,
        });
    }
    Ok(out)
}
