//! What a training run is: the configuration that decides what it computes, and why it stopped.
//! Below the card, the checkpoint and the loop, which all record these.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::model::ModelConfig;

/// Everything that decides what a training run computes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub model: ModelConfig,
    /// Adam's learning rate. The paper used 1e-4 from ImageNet weights; from scratch on the demo
    /// data, 1e-4 sat at the label prior for 13 epochs while 1e-3 learned (measured, see docs/training.md).
    pub learning_rate: f64,
    pub batch_size: usize,
    /// Upper bound on epochs; early stopping usually ends sooner.
    pub max_epochs: u32,
    /// Stop after this many epochs without a lower validation loss.
    pub patience: u32,
    pub seed: u64,
    /// Write a resumable checkpoint every this many steps (and at every epoch end).
    pub checkpoint_every_steps: u64,
    /// Weights (safetensors, our parameter names) to start the streams from, as the paper started
    /// from ImageNet AlexNet; none by default, since none can be fetched here.
    pub init_weights: Option<PathBuf>,
    /// Keep the streams frozen for this many steps (the paper: [`PAPER_FREEZE_STREAM_STEPS`] with
    /// pre-trained weights). 0 by default because the default starts from random weights, which
    /// freezing would only keep random; a run given `init_weights` sets it too.
    pub freeze_stream_steps: u64,
}

/// Steps the paper kept its streams frozen when they started from ImageNet weights: the
/// `freeze_stream_steps` a run started from `init_weights` takes unless told otherwise.
pub const PAPER_FREEZE_STREAM_STEPS: u64 = 5000;

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            model: ModelConfig::cpu(),
            learning_rate: 1e-3,
            batch_size: 32,
            max_epochs: 30,
            patience: 4,
            seed: 0,
            checkpoint_every_steps: 100,
            init_weights: None,
            freeze_stream_steps: 0,
        }
    }
}

/// Why training stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    MaxEpochs,
    EarlyStopping,
    /// `--max-minutes` ran out; rerunning continues from the checkpoint.
    TimeLimit,
    /// [`RunLimits::abort_after_steps`]: stopped as if killed.
    Aborted,
    /// The model directory already holds a finished run of this configuration.
    AlreadyFinished,
}
