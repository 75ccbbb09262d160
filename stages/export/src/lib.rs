//! Exports of a pinned store snapshot in the formats other tools read; today a LeRobot v3.0
//! dataset ([`export_lerobot`]), which lerobot's `LeRobotDataset` and Hugging Face `datasets`
//! load without conversion.
//!
//! One row of the dataset is one transition: `observation.image` is its before image (PNG bytes
//! in a `struct<bytes, path>` image column, copied when the store holds 8-bit RGB PNG, encoded
//! otherwise), `action` the continuous action (pick pixel, θ, l) with its discretised classes
//! and quality flags beside it. One episode is one store episode, a collection run between
//! resets; its task is the run's kind ("random collection", "active round k"). `meta/` holds
//! `info.json`, `stats.json` (per feature, images per channel in [0, 1]), `tasks.parquet` and
//! the episodes table; the data files are cut at a configured size, never inside an episode.
//! Memory is bounded by one store file and one episode, not by the snapshot: images go through
//! a spill file beside the output.
//!
//! This crate does not write videos (images stay PNG), does not upload to the Hugging Face Hub,
//! does not export depth, masks or point sets, and does not write lerobot's per-episode
//! `stats/*` columns or quantiles (lerobot reads datasets without them). It reads the store
//! through `ropeline-store`'s snapshot API only and never writes it.

mod error;
mod format;
mod frames;
mod lerobot;
mod plan;
mod stats;

pub use error::{ExportError, Result};
pub use format::{
    ACTION, ACTION_NAMES, CLASS_FEATURES, CODEBASE_VERSION, DATA_PATH, EPISODES_PATH, FPS, IMAGE, INFO_PATH,
    PROVENANCE_PATH, STATS_PATH, TASKS_PATH, TRANSITION_ID, data_file_path, flag_features,
};
pub use lerobot::{ExportOptions, ExportSummary, export_lerobot};
