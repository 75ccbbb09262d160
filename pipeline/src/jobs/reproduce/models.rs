//! The run's trained models as the stages keep them and the report shows them.

use std::path::Path;

use ropeline_schemas::action::{LENGTH_BINS, MAX_LENGTH_M, MIN_LENGTH_M, PICK_GRID, THETA_BINS};
use ropeline_train::spatial::train::{SpatialDecodedError, SpatialState};
use ropeline_train::{Card, DecodedError};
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
    /// The best epoch's decoded error on the validation pairs (absent from runs made before it
    /// was measured).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decoded_error: Option<ActionError>,
}

/// The side of the simulated camera's image, pixels: what the run's robots record (the active
/// round's simulator is started at it) and the unit both families' pick errors are given in.
pub(super) const CAMERA_SIDE_PX: u32 = 240;

/// How far a model's decoded actions lie from the recorded ones on the validation pairs, in one
/// unit for both families: camera pixels, degrees, millimetres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActionError {
    pub samples: u64,
    pub pick_mean_px: f64,
    pub pick_median_px: f64,
    pub theta_mean_deg: f64,
    pub length_mean_mm: f64,
}

impl ActionError {
    /// The paper family's error, measured in its classes (pick cells, direction and length bins).
    pub fn of_paper(e: &DecodedError) -> ActionError {
        let cell_px = f64::from(CAMERA_SIDE_PX) / f64::from(PICK_GRID);
        let length_bin_mm = (MAX_LENGTH_M - MIN_LENGTH_M) * 1000.0 / f64::from(LENGTH_BINS);
        ActionError {
            samples: e.samples,
            pick_mean_px: e.pick_mean_cells * cell_px,
            pick_median_px: e.pick_median_cells * cell_px,
            theta_mean_deg: e.theta_mean_bins * 360.0 / f64::from(THETA_BINS),
            length_mean_mm: e.length_mean_bins * length_bin_mm,
        }
    }

    /// The spatial family's error, measured in its input's pixels.
    pub fn of_spatial(e: &SpatialDecodedError, input_size: u32) -> ActionError {
        let camera_px = f64::from(CAMERA_SIDE_PX) / f64::from(input_size.max(1));
        ActionError {
            samples: e.samples,
            pick_mean_px: e.pick_mean_px * camera_px,
            pick_median_px: e.pick_median_px * camera_px,
            theta_mean_deg: e.theta_mean_deg,
            length_mean_mm: e.length_mean_mm,
        }
    }
}

/// One trained spatial model of the run: what it computed, never how long it took (the stage's
/// record keeps that), so a resumed run reports the same.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpatialModel {
    pub name: String,
    pub dir: String,
    pub random_interactions: u64,
    /// Pairs trained on and validated on, and those dropped because nothing moved.
    pub train_pairs: u64,
    pub train_unmoved: u64,
    pub val_pairs: u64,
    pub val_unmoved: u64,
    pub best_epoch: Option<u32>,
    pub epochs: usize,
    pub stop: String,
    pub decoded_error: Option<ActionError>,
}

pub(super) fn spatial_model(name: String, dir: &Path, card: &SpatialState, random: u64) -> SpatialModel {
    SpatialModel {
        name,
        dir: dir.display().to_string(),
        random_interactions: random,
        train_pairs: card.train_pairs.kept,
        train_unmoved: card.train_pairs.unmoved,
        val_pairs: card.val_pairs.kept,
        val_unmoved: card.val_pairs.unmoved,
        best_epoch: card.best.as_ref().map(|b| b.epoch),
        epochs: card.history.len(),
        stop: card.finished.as_ref().map(|s| format!("{s:?}")).unwrap_or_default(),
        decoded_error: card
            .best
            .as_ref()
            .map(|b| ActionError::of_spatial(&b.val_error, card.config.model.input_size)),
    }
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
        decoded_error: card
            .best
            .as_ref()
            .and_then(|b| b.val_decoded.as_ref())
            .map(ActionError::of_paper),
    }
}

/// The active model's name in the evaluation and the report.
pub(super) fn active_name(plan: &Plan) -> String {
    format!("random_{}_active_{}", plan.active_parent, plan.active_actions)
}
