//! The training card (`card.json` beside the weights): what the model was trained on, how, and how
//! well it did, epoch by epoch, with the baselines on the same validation pairs.

use std::collections::BTreeMap;

use ropeline_shard::ShardSet;
use serde::{Deserialize, Serialize};

use crate::config::{StopReason, TrainConfig};
use crate::metrics::{Accuracy, DecodedError};
use crate::model::ModelConfig;

/// Version of the card's layout.
pub const CARD_VERSION: u32 = 1;

/// Cross-entropy of each head, nats; and, for a model with bin offsets, the offsets' squared
/// error (see [`HeadLosses::offsets`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct HeadLosses {
    pub pick: f64,
    pub theta: f64,
    pub length: f64,
    /// The true classes' predicted offsets against the actions' own: the squared error summed
    /// over the four components (bins²), averaged over pairs. 0 and absent from the card for a
    /// model without offsets.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub offsets: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl HeadLosses {
    /// The training objective: the sum of the three cross-entropies and the offsets' error.
    pub fn total(&self) -> f64 {
        self.pick + self.theta + self.length + self.offsets
    }
}

/// Sample-weighted means of per-batch losses.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LossMeans {
    sum: HeadLosses,
    samples: u64,
}

impl LossMeans {
    pub fn add(&mut self, batch_mean: &HeadLosses, samples: usize) {
        let w = samples as f64;
        self.sum.pick += batch_mean.pick * w;
        self.sum.theta += batch_mean.theta * w;
        self.sum.length += batch_mean.length * w;
        self.sum.offsets += batch_mean.offsets * w;
        self.samples += samples as u64;
    }

    pub fn mean(&self) -> HeadLosses {
        let n = self.samples.max(1) as f64;
        HeadLosses {
            pick: self.sum.pick / n,
            theta: self.sum.theta / n,
            length: self.sum.length / n,
            offsets: self.sum.offsets / n,
        }
    }
}

/// One finished epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    pub epoch: u32,
    /// Optimiser steps so far, all epochs.
    pub steps: u64,
    pub train_loss: HeadLosses,
    pub val_loss: HeadLosses,
    pub val_accuracy: Accuracy,
    /// For a model with bin offsets: what `val_loss.offsets` would be if every offset were 0 (the
    /// bins' centres, as a model without offsets decodes), on the same validation pairs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_offsets_at_centres: Option<f64>,
    /// How far the decoded chained predictions lie from the recorded actions (absent from cards
    /// written before it was measured).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_decoded: Option<DecodedError>,
    pub seconds: f64,
    pub samples_per_s: f64,
}

/// The shard set a model was trained on, and through it the store snapshot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardLineage {
    pub set_id: String,
    pub snapshot: u64,
    pub dir: String,
    /// The shards' filters and preprocessing, as their manifest records them.
    pub shard_config: serde_json::Value,
    pub resize: String,
    pub train_samples: u64,
    pub val_samples: u64,
}

impl ShardLineage {
    pub fn of(set: &ShardSet) -> Self {
        let m = set.manifest();
        Self {
            set_id: set.id().to_string(),
            snapshot: m.snapshot,
            dir: set.dir().display().to_string(),
            shard_config: serde_json::to_value(&m.config).unwrap_or(serde_json::Value::Null),
            resize: m.resize.clone(),
            train_samples: set.samples(ropeline_schemas::Split::Train),
            val_samples: set.samples(ropeline_schemas::Split::Val),
        }
    }
}

/// `card.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Card {
    pub card_version: u32,
    /// ropeline's version and, where the build knew it, its git commit.
    pub code_version: String,
    pub model: ModelConfig,
    pub train: TrainConfig,
    pub shards: ShardLineage,
    /// The model this one was fine-tuned from, if any (active rounds set it).
    #[serde(default)]
    pub parent_model: Option<String>,
    pub epochs: Vec<EpochRecord>,
    /// The epoch whose weights `model.safetensors` holds (lowest validation loss).
    pub best: Option<EpochRecord>,
    pub global_step: u64,
    /// `None` while training can still continue.
    pub stop: Option<StopReason>,
    /// Other policies on the same validation pairs ("nearest_neighbour", "uniform_chance", …).
    #[serde(default)]
    pub baselines: BTreeMap<String, Accuracy>,
    pub weights_file: String,
}

/// The name of the weights file in a model directory.
pub const WEIGHTS_FILE: &str = "model.safetensors";

/// `ropeline-train <version> (<git commit>)`.
pub fn code_version() -> String {
    match option_env!("ROPELINE_GIT_COMMIT") {
        Some(c) if !c.is_empty() => format!("ropeline {} ({c})", env!("CARGO_PKG_VERSION")),
        _ => format!("ropeline {}", env!("CARGO_PKG_VERSION")),
    }
}
