//! The paper's self-supervised inverse model (Nair et al., ICRA 2017, Section IV-B/C) on burn's
//! Flex CPU backend: the Siamese network ([`model`]), its training from shards with validation,
//! early stopping, resumable checkpoints and a time limit ([`train`]), the training card
//! ([`card`]), and inference as a [`Policy`](ropeline_schemas::policy::Policy) ([`inference`]).
//!
//! It does not read the store or build shards (`ropeline-shard` does), and it knows nothing of the
//! simulator or the robot. The device is a runtime value: a GPU backend is a burn feature away.

pub mod card;
pub mod checkpoint;
pub mod config;
pub mod conv_stack;
pub mod inference;
pub mod input;
pub mod metrics;
pub mod model;
pub mod spatial;
pub mod train;

use std::path::PathBuf;

pub use card::{Card, EpochRecord, HeadLosses};
pub use config::{StopReason, TrainConfig};
pub use inference::{DecodedModel, InverseModel, Prediction};
pub use metrics::{Accuracy, AccuracyCounter, DecodedError, DecodedErrorCounter};
pub use model::{InverseNet, ModelConfig};
pub use train::{Progress, RunLimits, TrainOutcome, train};

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: PathBuf, reason: String },
    #[error("training configuration: {0}")]
    Config(String),
    #[error("inference: {0}")]
    Inference(String),
    #[error(transparent)]
    Shard(#[from] ropeline_shard::ShardError),
    /// A card, checkpoint state or weights file could not be replaced.
    #[error(transparent)]
    Write(#[from] ropeline_store::fsutil::AtomicWriteError),
    /// The stream's convolutions and their gradient disagree on a size: a bug, not bad input.
    #[error("the stream's convolutions: {0}; this is a bug in ropeline-train, please report it")]
    Convolution(#[from] conv_stack::StackError),
}

pub type Result<T> = std::result::Result<T, TrainError>;
