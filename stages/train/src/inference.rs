//! A trained model as a [`Policy`]: current image and goal image in, action out, with the three
//! distributions behind it (the evaluation report draws the pick distribution as a heat map).

use std::path::Path;

use burn::tensor::activation::softmax;
use burn::tensor::{Device, Tensor};
use ropeline_schemas::action::{LENGTH_BINS, PICK_CLASSES, THETA_BINS};
use ropeline_schemas::policy::{Observation, Policy, PolicyError};
use ropeline_schemas::{Action, ActionGrid, BinOffsets, DiscreteAction, ImageSize};
use ropeline_vision::on_rope::{PickDecoding, decode_with_offsets, masked_argmax, rope_cells};
use ropeline_vision::{SegmentConfig, resize_rgb, segment};

use crate::card::Card;
use crate::checkpoint::{ModelDir, load_safetensors};
use crate::input::{images_to_tensor, to_rows};
use crate::model::InverseNet;
use crate::train::{Chained, argmax_rows};
use crate::{Result, TrainError};

/// One prediction: the action in the chosen bins (at their centres, or at the predicted offsets
/// for a model with them), and the distributions.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    pub action: Action,
    pub discrete: DiscreteAction,
    /// The predicted offsets inside the chosen bins; `None` for a model without offsets.
    pub offsets: Option<BinOffsets>,
    /// Softmax over the 400 pick cells, row-major over the 20×20 grid (row 0 at the top).
    pub pick_probs: Vec<f32>,
    /// Softmax over the 36 direction bins, given the chosen pick.
    pub theta_probs: Vec<f32>,
    /// Softmax over the 10 length bins, given the chosen pick and direction.
    pub length_probs: Vec<f32>,
}

/// A loaded model, ready to predict on the CPU.
pub struct InverseModel {
    net: InverseNet,
    card: Card,
    device: Device,
    name: String,
}

impl InverseModel {
    /// Loads `model.safetensors` of a model directory, shaped by its `card.json`.
    pub fn load(dir: &Path) -> Result<Self> {
        let dir = ModelDir::open(dir)?;
        let card = dir.load_card()?;
        let device = Device::flex();
        let net = load_safetensors(InverseNet::new(&card.model, &device), &dir.weights_path())?;
        Ok(Self {
            net,
            card,
            device,
            name: "inverse_model".into(),
        })
    }

    /// The same model under another report name (the "without imitation" variant, say).
    pub fn with_name(mut self, name: &str) -> Self {
        self.name = name.into();
        self
    }

    pub fn card(&self) -> &Card {
        &self.card
    }

    /// The network's input side, pixels.
    pub fn input_size(&self) -> u32 {
        self.card.model.input_size
    }

    /// The discretisation the model's classes are bins of, for images of `image`'s size.
    pub fn grid(&self, image: ImageSize) -> ActionGrid {
        ActionGrid::new(image).with_region(self.card.model.pick_region)
    }

    pub fn predict(&self, current: &Observation<'_>, goal: &Observation<'_>) -> Result<Prediction> {
        Ok(self.predict_batch(&[(*current, *goal)])?.remove(0))
    }

    /// Predicts a batch of (current, goal) pairs in one pass.
    pub fn predict_batch(&self, pairs: &[(Observation<'_>, Observation<'_>)]) -> Result<Vec<Prediction>> {
        self.predict_batch_masked(pairs, None)
    }

    /// [`predict`](Self::predict) with the pick chosen among the cells `allowed` marks (a masked
    /// argmax: the cells that hold rope); the direction and length heads are then fed that pick.
    /// The pick distribution reported is the model's own, unmasked.
    pub fn predict_masked(
        &self,
        current: &Observation<'_>,
        goal: &Observation<'_>,
        allowed: &[bool],
    ) -> Result<Prediction> {
        Ok(self
            .predict_batch_masked(&[(*current, *goal)], Some(&[allowed]))?
            .remove(0))
    }

    fn predict_batch_masked(
        &self,
        pairs: &[(Observation<'_>, Observation<'_>)],
        allowed: Option<&[&[bool]]>,
    ) -> Result<Vec<Prediction>> {
        if pairs.is_empty() {
            return Ok(Vec::new());
        }
        let side = self.input_size();
        let current: Vec<Vec<u8>> = pairs.iter().map(|(c, _)| resize_rgb(c.rgb, c.size, side)).collect();
        let goal: Vec<Vec<u8>> = pairs.iter().map(|(_, g)| resize_rgb(g.rgb, g.size, side)).collect();
        let s = side as usize;
        let b = images_to_tensor(current.iter().map(Vec::as_slice), s, &self.device);
        let a = images_to_tensor(goal.iter().map(Vec::as_slice), s, &self.device);

        let joint = self.net.joint_features(b, a);
        let pick_logits = self.net.pick_logits(joint.clone());
        let picks = match allowed {
            None => argmax_rows(pick_logits.clone()),
            Some(allowed) => {
                let (_, k, scores) = to_rows(pick_logits.clone());
                scores
                    .chunks_exact(k.max(1))
                    .enumerate()
                    .map(|(i, row)| masked_argmax(row, allowed.get(i).copied().unwrap_or(&[])))
                    .collect()
            }
        };
        let chain = Chained::after_picks(&self.net, joint, &picks);
        let pick_p = probs(pick_logits, PICK_CLASSES as usize);
        let theta_p = probs(chain.theta_logits.clone(), THETA_BINS as usize);
        let length_p = probs(chain.length_logits.clone(), LENGTH_BINS as usize);
        Ok(pairs
            .iter()
            .enumerate()
            .map(|(i, (c, _))| {
                let (d, offsets) = chain.action(i);
                Prediction {
                    action: self.grid(c.size).decode_with_offsets(&d, &offsets),
                    discrete: d,
                    offsets: chain.offsets.as_ref().map(|_| offsets),
                    pick_probs: pick_p[i].clone(),
                    theta_probs: theta_p[i].clone(),
                    length_probs: length_p[i].clone(),
                }
            })
            .collect())
    }

    /// Each image's stream feature (200-d), for embeddings such as the report's t-SNE.
    pub fn features(&self, images: &[Observation<'_>]) -> Result<Vec<Vec<f32>>> {
        if images.is_empty() {
            return Ok(Vec::new());
        }
        let side = self.input_size();
        let small: Vec<Vec<u8>> = images.iter().map(|o| resize_rgb(o.rgb, o.size, side)).collect();
        let x = images_to_tensor(small.iter().map(Vec::as_slice), side as usize, &self.device);
        let (_, k, v) = to_rows(self.net.image_features(x));
        Ok(v.chunks_exact(k.max(1)).map(<[f32]>::to_vec).collect())
    }
}

fn probs(logits: Tensor<2>, k: usize) -> Vec<Vec<f32>> {
    let (_, _, v) = to_rows(softmax(logits, 1));
    v.chunks_exact(k).map(<[f32]>::to_vec).collect()
}

impl Policy for InverseModel {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&self, current: &Observation<'_>, goal: &Observation<'_>) -> std::result::Result<Action, PolicyError> {
        self.predict(current, goal)
            .map(|p| p.action)
            .map_err(|e: TrainError| PolicyError::NoAction(e.to_string()))
    }
}

/// The model as a policy that decodes its picks onto the rope ([`ropeline_vision::on_rope`]): the
/// current image is segmented, the pick is the best-scoring cell holding rope, on the rope pixel
/// nearest the cell's centre. With [`PickDecoding::CellCentre`] it is the plain model (argmax,
/// cell centres).
pub struct DecodedModel<'a> {
    model: &'a InverseModel,
    segment: SegmentConfig,
    decoding: PickDecoding,
}

impl<'a> DecodedModel<'a> {
    /// `segment` is the segmentation of the world the model acts in (its rope and table colours).
    pub fn new(model: &'a InverseModel, segment: SegmentConfig, decoding: PickDecoding) -> Self {
        Self {
            model,
            segment,
            decoding,
        }
    }

    fn act_on_rope(&self, current: &Observation<'_>, goal: &Observation<'_>) -> Result<Action> {
        let mask = segment(current.rgb, current.size, &self.segment)
            .map_err(|e| TrainError::Inference(format!("segmenting the current image: {e}")))?;
        let grid = self.model.grid(current.size);
        let p = self.model.predict_masked(current, goal, &rope_cells(&mask, &grid))?;
        let offsets = p.offsets.unwrap_or_default();
        Ok(decode_with_offsets(&grid, &p.discrete, &offsets, &mask, self.decoding))
    }
}

impl Policy for DecodedModel<'_> {
    fn name(&self) -> &str {
        self.model.name()
    }

    fn act(&self, current: &Observation<'_>, goal: &Observation<'_>) -> std::result::Result<Action, PolicyError> {
        match self.decoding {
            PickDecoding::CellCentre => self.model.act(current, goal),
            PickDecoding::OnRope => self
                .act_on_rope(current, goal)
                .map_err(|e| PolicyError::NoAction(e.to_string())),
        }
    }
}
