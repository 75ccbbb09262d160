//! Ingest: raw MCAP robot logs into the episode store.
//!
//! `ingest` finds `*.mcap` files, hashes each (BLAKE3, streamed), skips sources the store already
//! holds (`ingested/<hash>` annotation), and streams the rest, in parallel over files with
//! `rayon`, through a reader that frames records itself so that damage costs only the damaged
//! chunk. Each file's messages are cut into episodes (stretches between resets) and transitions
//! (one action result with the last frame before it and the first frame after the rope settled,
//! matched by the frame ids in the result); the frames transitions use are segmented (mask, pixel
//! count, point set, thumbnail) and copied with their image bytes as logged. Rows are staged in
//! bounded batches and committed as one snapshot per group of files, each staged file tagged with
//! its source's hash so `--force` can replace a source's rows. Every problem is reported with the
//! file, the byte offset and what was wrong, and counted; nothing on any input panics. A file whose
//! read fails with an I/O error part-way is reported `failed` with the offset: the rows read before
//! it are committed, its `ingested/` annotation marks it `partial`, and the next run reads it whole
//! and replaces them. A panic in reading or decoding a file is caught at the file's boundary and
//! fails that file only; a file that panics the same way on two runs is `quarantined` and not read
//! again without `--force` ([`failed_sources`] lists them).
//!
//! It also reads rosbag2 recordings of a ROS 2 robot (MCAP profile `ros2`, see [`ros2`]), mapped
//! onto the same tables through `[ingest.ros2]`. A file that is neither a ropeline log nor a
//! recording that configuration maps is reported `unrecognised` and not marked ingested. A rosbag2
//! bag folder (`metadata.yaml` and its split files) is one input, its files read in turn as one
//! recording ([`ros2::bagdir`]).
//!
//! What it does not do: it does not talk to robots or Zenoh, does not re-encode images (a rosbag2
//! frame is decoded into the store's `rgb8` layout), does not train or index, and does not delete
//! raw logs. It reads the topics and schemas of `ropeline_schemas::bus`, or of a recording the
//! topics `[ingest.ros2]` names, and ignores (but counts) any other topic. Within one file work is
//! sequential: parallelism is across files.

pub mod config;
pub mod cut;
pub mod discover;
pub mod error;
pub mod format;
pub mod frames;
mod lz4_frame;
pub mod parse;
pub mod partition;
pub mod quality;
pub mod reader;
pub mod report;
pub mod ros2;
pub mod run;
pub mod synth;

pub use config::IngestConfig;
pub use error::IngestError;
pub use partition::{Partition, PartitionError};
pub use quality::{QualitySummary, quality_summary};
pub use report::{Damage, DamageKind, FileCounts, FileReport, FileStatus, RunReport};
pub use run::{
    Failure, INGESTED_PREFIX, IngestOptions, OPERATION, Progress, SOURCE_TAG, failed_sources, ingest, ingested_sources,
    quarantine_lines,
};
