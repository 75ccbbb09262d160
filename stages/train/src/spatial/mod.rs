//! The spatial inverse model: a fully convolutional Siamese encoder–decoder over the current and
//! goal images that predicts the pick as a logit per input pixel, and the place as a direction
//! and a length read from the features at the pick. It sits beside the paper's model
//! ([`crate::model`]), which pools each image into one 200-d vector before its heads and so cannot
//! say where the rope is to the pixel; this family follows Transporter Networks (Zeng et al.
//! 2020) and Goal-Conditioned Transporter Networks (Seita et al. 2021).
//!
//! - [`SpatialConfig`]: the input side (96 by default), the widths per scale, the head's classes.
//! - [`SpatialNet`]: the encoder (shared weights over both images), the fusion of both images'
//!   features at every scale, the decoder with skip connections, the heads, the loss and the
//!   backward pass written out by hand over [`crate::conv_stack::ConvLayer`]s.
//! - [`Adam`]: the optimiser over [`SpatialParams`].
//! - [`labels`]: a shard sample's action as the heads' classes, and back.
//! - [`augment`]: shifts of a pair and its action together, only where the scene stays in view.
//! - [`pairs`]: shard samples as training pairs (masks, shifts, pairs where nothing moved).
//! - [`train`](mod@train): training from shards, resumable, with validation after every epoch.
//! - [`weights`]: weights and checkpoints as safetensors.
//! - [`SpatialPolicy`]: a trained model acting on camera images.
//!
//! It does not read shards or the store: the trainer feeds it batches.

pub mod augment;
mod config;
mod dense;
pub mod labels;
mod maps;
mod net;
pub mod pairs;
mod params;
mod policy;
pub mod train;
pub mod weights;

pub use config::SpatialConfig;
pub use net::{PairInput, SpatialLabel, SpatialLosses, SpatialNet, SpatialPrediction};
pub use params::{Adam, SpatialParams};
pub use policy::SpatialPolicy;
pub use train::{SpatialOutcome, SpatialProgress, SpatialTrainConfig, train_spatial};

/// Why the spatial model could not run.
#[derive(Debug, thiserror::Error)]
pub enum SpatialError {
    #[error("spatial model configuration: {0}")]
    Config(String),
    #[error("{path}: {problem}")]
    File { path: std::path::PathBuf, problem: String },
    #[error(transparent)]
    Shard(#[from] ropeline_shard::ShardError),
    #[error("spatial model input: {0}")]
    Input(String),
    #[error("a backward pass found no tape of its forward pass; this is a bug in ropeline-train, please report it")]
    MissingTape,
    #[error("the spatial model's convolutions: {0}; this is a bug in ropeline-train, please report it")]
    Convolution(#[from] crate::conv_stack::StackError),
}
