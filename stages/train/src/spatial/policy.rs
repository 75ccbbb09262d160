//! The spatial model as a [`Policy`]: both camera images resized to the model's input, the pick
//! mask segmented from the current one, the most likely action read off the heads, and the
//! action put back into the camera image's pixels.

use std::path::Path;

use ropeline_schemas::Action;
use ropeline_schemas::policy::{Observation, Policy, PolicyError};
use ropeline_vision::{SegmentConfig, resize_rgb};

use super::labels::action_of_label;
use super::pairs::pick_mask;
use super::train::{CARD_FILE, SpatialState, WEIGHTS_FILE, load_card};
use super::weights::load_weights;
use super::{PairInput, SpatialError, SpatialNet};

/// A trained spatial model, ready to act.
#[derive(Debug, Clone)]
pub struct SpatialPolicy {
    net: SpatialNet,
    segment: SegmentConfig,
    card: Option<SpatialState>,
    name: String,
}

impl SpatialPolicy {
    /// The best weights in `model_dir` (and its card, where there is one); the pick mask of
    /// the colours in `segment`.
    pub fn load(model_dir: &Path, segment: SegmentConfig) -> Result<Self, SpatialError> {
        let net = load_weights(&model_dir.join(WEIGHTS_FILE))?;
        let card = model_dir
            .join(CARD_FILE)
            .exists()
            .then(|| load_card(model_dir))
            .transpose()?;
        Ok(Self::new(net, segment, card))
    }

    pub fn new(net: SpatialNet, segment: SegmentConfig, card: Option<SpatialState>) -> Self {
        Self {
            net,
            segment,
            card,
            name: "spatial_model".into(),
        }
    }

    pub fn with_name(mut self, name: &str) -> Self {
        name.clone_into(&mut self.name);
        self
    }

    /// The same model, its pick mask segmented by `segment` (another world's colours).
    pub fn with_segment(&self, segment: SegmentConfig) -> Self {
        Self {
            segment,
            ..self.clone()
        }
    }

    pub fn card(&self) -> Option<&SpatialState> {
        self.card.as_ref()
    }

    pub fn net(&self) -> &SpatialNet {
        &self.net
    }
}

impl Policy for SpatialPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&self, current: &Observation<'_>, goal: &Observation<'_>) -> Result<Action, PolicyError> {
        let side = self.net.config.input_size;
        let now = resize_rgb(current.rgb, current.size, side);
        let wanted = resize_rgb(goal.rgb, goal.size, side);
        let mask = pick_mask(&now, side as usize, &self.segment, None);
        let prediction = self
            .net
            .predict(&[PairInput {
                current: &now,
                goal: &wanted,
                pick_mask: Some(&mask),
            }])
            .map_err(|e| PolicyError::NoAction(e.to_string()))?;
        let label = prediction
            .first()
            .ok_or_else(|| PolicyError::NoAction("the spatial model predicted nothing".into()))?
            .label;
        action_of_label(&label, current.size, &self.net.config).map_err(|e| PolicyError::NoAction(e.to_string()))
    }
}
