//! The run's trained models as the stages keep them and the report shows them.

use std::path::Path;

use ropeline_train::Card;
use serde::{Deserialize, Serialize};

use super::plan::Plan;

/// One trained model of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainedModel {
    /// Its method name in the evaluation.
    pub name: String,
    pub dir: String,
    pub random_interactions: u64,
    pub active_interactions: u64,
    pub train_pairs: u64,
    pub val_pairs: u64,
    pub best_epoch: Option<u32>,
    pub epochs: usize,
    pub stop: String,
    pub val_accuracy: Option<ropeline_train::Accuracy>,
    pub nearest_neighbour: Option<ropeline_train::Accuracy>,
}

pub(super) fn trained_model(name: String, dir: &Path, card: &Card, random: u64, active: u64) -> TrainedModel {
    TrainedModel {
        name,
        dir: dir.display().to_string(),
        random_interactions: random,
        active_interactions: active,
        train_pairs: card.shards.train_samples,
        val_pairs: card.shards.val_samples,
        best_epoch: card.best.as_ref().map(|b| b.epoch),
        epochs: card.epochs.len(),
        stop: card.stop.as_ref().map(|s| format!("{s:?}")).unwrap_or_default(),
        val_accuracy: card.best.as_ref().map(|b| b.val_accuracy),
        nearest_neighbour: card.baselines.get("nearest_neighbour").copied(),
    }
}

/// The active model's name in the evaluation and the report.
pub(super) fn active_name(plan: &Plan) -> String {
    format!("random_{}_active_{}", plan.active_parent, plan.active_actions)
}
