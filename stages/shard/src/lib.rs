//! Training shards for the inverse model.
//!
//! From a pinned store snapshot, [`build`] makes the training and validation sets of
//! (before image, after image, action labels) samples: transitions filtered by source (and,
//! optionally, quality flags), split by the store's `split` column (decided at ingest by hashing
//! the episode), frames decoded ([`ropeline_vision::decode_frame`]) and resized to the model's
//! input size by area averaging ([`ropeline_vision::resize_rgb`]), shuffled deterministically by
//! seed, and written as shard files of a fixed number of samples with a manifest, under
//! `<shards_root>/<set id>/`. The set id hashes the format version, the snapshot and the config,
//! so a model names exactly what it was trained on, and re-sharding an unchanged snapshot with
//! the same config is a no-op. Building never holds the data set in memory: frames are streamed
//! from the store and spilled to a temporary file.
//!
//! A [`ShardReader`] serves shard `j` to rank `j % world_size`, optionally permuting shards and
//! samples per epoch, and streams with bounded prefetch from a background thread.
//!
//! This crate does NOT train or augment (random crops, colour jitter belong to the trainer), does
//! not keep the aspect ratio of non-square frames (they are squashed to the square), does not
//! build incrementally from an older set (a new snapshot means a new set), does not delete old
//! sets, and does not read object-store URLs for the shard files: sets live on a local directory.

mod build;
mod config;
mod error;
mod format;
mod set;

pub use build::{BuildOutcome, build, set_id};
pub use config::{PickGrid, ShardConfig};
pub use error::{Result, ShardError};
pub use format::{
    FORMAT_VERSION, FilterCounts, MAGIC, MANIFEST_FILE, Sample, ShardFileEntry, ShardHeader, ShardManifest,
    SkippedTransition, SplitIndex, image_bytes, parse_shard_bytes, record_bytes, shard_file_name,
};
pub use set::{ReadOptions, ShardReader, ShardSet};
