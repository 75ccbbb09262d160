//! Active data collection (Nair et al., ICRA 2017, Section IV-E): instead of poking the rope at
//! random, the robot samples a goal image from a *goal buffer* of hand-arranged ropes and executes
//! the action the current inverse model predicts toward it, which biases collection toward
//! interesting configurations.
//!
//! - [`GoalBuffer`]: a content-addressed set of goal images. [`GoalBuffer::generate`] arranges the
//!   simulator's rope by hand through its true state (smooth curves, C and S shapes, loops with a
//!   crossing), lets it settle and renders it, as a person would arrange a real rope;
//!   [`GoalBuffer::from_folder`] takes a user's folder of PNG/JPEG photos. Buffers are saved as
//!   PNGs plus `manifest.json` under `<store>/_goal_buffers/<id>/`.
//! - [`GoalDirectedPolicy`]: a collector [`Controller`](ropeline_collect::Controller) around any
//!   [`ropeline_schemas::policy::Policy`] (the inverse model): goals are sampled with a seed, actions
//!   are recorded with source `active`, a failed prediction falls back to a random action (counted),
//!   and per goal it tracks how close the rope got ([`thumbnail_distance`]).
//!
//! This crate does NOT run the collector, open Zenoh sessions, ingest, build shards, train, or
//! number rounds: `ropeline active-round` (in the pipeline crate) orchestrates those stages.

pub mod goals;
pub mod policy;
pub mod shapes;

pub use goals::{GoalBuffer, GoalManifest, GoalSource};
pub use policy::{GoalDirectedPolicy, GoalProgress, PolicyStats, thumbnail_distance};
pub use shapes::ShapeKind;

use std::path::PathBuf;

/// Why a goal buffer could not be made, read or written.
#[derive(Debug, thiserror::Error)]
pub enum ActiveError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("goal image {path}: {reason}; use an 8-bit PNG or a baseline JPEG")]
    Image { path: PathBuf, reason: String },
    #[error("goal buffer manifest {path}: {reason}")]
    Manifest { path: PathBuf, reason: String },
    #[error("goal buffer {0} holds no images; add PNG or JPEG files, or generate one")]
    Empty(String),
    #[error("goal images must share one size: {path} is {got}, the first was {want}; resize them")]
    MixedSizes {
        path: PathBuf,
        got: ropeline_schemas::ImageSize,
        want: ropeline_schemas::ImageSize,
    },
    #[error("arranging the rope: {0}")]
    Sim(#[from] ropeline_sim::SimError),
    #[error("could not arrange goal {index} ({kind}) after {attempts} attempts: {last}")]
    Arrange {
        index: usize,
        kind: ShapeKind,
        attempts: usize,
        last: String,
    },
}

pub type Result<T> = std::result::Result<T, ActiveError>;
