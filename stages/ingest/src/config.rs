//! `[ingest]` configuration: memory bounds, parallelism, point sets and quality thresholds.

use serde::{Deserialize, Serialize};

/// How ingest runs. Memory per worker is about `frame_window` camera frames plus `batch_mb` of
/// rows waiting to be staged, plus one chunk (`max_record_mb` at most); `threads` workers run at
/// once and `in_flight_batches` finished batches wait for the writer. A frame in the window shares
/// the decompressed chunk it was read from (a few per window in collector logs, whose chunks hold
/// ~20 frames); a frame is shared only where it is at least 1/64 of its chunk, so the window pins
/// at most 64 times its frames' bytes whatever the chunking.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IngestConfig {
    /// Worker threads reading files in parallel; 0 = one per core.
    pub threads: usize,
    /// Largest MCAP record (chunk) accepted, MiB, and largest size a chunk may decompress to; a
    /// larger length is treated as corruption, before anything is allocated for it.
    pub max_record_mb: u64,
    /// Rows of one file are staged as Parquet once their frames reach this many MiB.
    pub batch_mb: u64,
    /// Finished batches waiting for the writer, at most (back-pressure on the workers).
    pub in_flight_batches: usize,
    /// Recent camera frames kept per file to match action results to (older frames that no
    /// transition uses are counted as not copied).
    pub frame_window: usize,
    /// Files per store commit; a very long run commits one snapshot per this many files.
    pub files_per_commit: usize,
    /// Points in each frame's registration point set.
    pub point_count: usize,
    /// Episodes in validation, per mille (see `Split::for_episode`).
    pub val_per_mille: u32,
    /// A transition whose rope moved less than this (mean pixels) is flagged `barely_moved`.
    pub barely_moved_px: f32,
    /// A pick with no rope pixel within this many pixels is flagged `pick_missed_rope`.
    pub pick_radius_px: f32,
    /// Where a frame has depth, a rope pixel must also be at least this far above the table
    /// (metres; the table is the image's median depth). 0 segments by colour alone.
    pub depth_min_height_m: f32,
    /// `[ingest.ros2]`: how rosbag2 recordings map onto the store (unset: they are reported
    /// unrecognised and not marked ingested).
    pub ros2: crate::ros2::Ros2Config,
}

impl Default for IngestConfig {
    fn default() -> Self {
        Self {
            threads: 0,
            max_record_mb: 256,
            batch_mb: 64,
            in_flight_batches: 2,
            frame_window: 128,
            files_per_commit: 256,
            point_count: ropeline_vision::DEFAULT_POINT_COUNT,
            val_per_mille: ropeline_schemas::tables::DEFAULT_VAL_PER_MILLE,
            barely_moved_px: 1.0,
            pick_radius_px: 2.0,
            depth_min_height_m: 0.002,
            ros2: crate::ros2::Ros2Config::default(),
        }
    }
}
