//! What an evaluation measured, as plain serialisable data: the input of the report
//! ([`crate::report`]) and the body of its `report.json`.
//!
//! Distances are TPS-RPM rope distances in pixels of the robot's camera image (the paper's metric);
//! images are `rgb8` buffers of the camera's size. Nothing here runs a robot or a model.

use ropeline_schemas::{ImageSize, PixelPoint};
use serde::{Deserialize, Serialize};

/// JSON has no NaN: serde_json writes one as `null`; reading it back gives the NaN again.
fn nan_for_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

fn nans_for_nulls<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    let values = Vec::<Option<f64>>::deserialize(d)?;
    Ok(values.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect())
}

/// Everything one `ropeline eval` run measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalResults {
    pub settings: EvalSettings,
    /// Method names in the order the report shows them (e.g. `inverse_model`, `no_imitation`,
    /// `nearest_neighbour`, `tps_rpm`).
    pub methods: Vec<String>,
    /// One entry per shape imitated ("L", "S", "W", …), in report order.
    pub shapes: Vec<ShapeResult>,
    /// Knot-tying success per method (Fig. 6); empty when no knot trials ran.
    pub knot: Vec<KnotResult>,
    /// The same evaluation on other rope and table presets (the paper's generalisation test).
    pub generalisation: Vec<GeneralisationResult>,
}

/// How the evaluation was run, for the report's header and reproducibility.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalSettings {
    /// Model directory's name and the model's identity (its `card.json` hash or shard set id).
    pub model: String,
    /// Store snapshot the model and the nearest-neighbour index came from.
    pub snapshot: Option<u64>,
    pub rope: String,
    pub table: String,
    /// Repeats of each demonstration per method (the paper: 10).
    pub repeats: usize,
    /// Demonstrations per shape (the paper: 2).
    pub demos_per_shape: usize,
    /// Points sampled per rope mask for the TPS-RPM distance.
    pub points: usize,
    pub code_version: String,
    /// Wall time of the whole evaluation, seconds.
    pub wall_s: f64,
}

/// One shape's imitation results across methods.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShapeResult {
    pub shape: String,
    /// The demonstration ids used.
    pub demos: Vec<String>,
    /// One curve per method, in `EvalResults::methods` order.
    pub curves: Vec<MethodCurve>,
}

/// Distance versus step for one method on one shape (Fig. 4), with the runs it summarises.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodCurve {
    pub method: String,
    /// `steps[t]` summarises the distance after step `t + 1` over every run that reached it.
    pub steps: Vec<StepStat>,
    pub runs: Vec<RunRecord>,
    /// Runs that failed (a robot or policy error), left out of `steps` and `runs`, with why.
    #[serde(default)]
    pub failed: Vec<RunFailure>,
}

/// A run that did not finish.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunFailure {
    pub demo: String,
    pub repeat: usize,
    pub error: String,
}

/// Mean and (population) standard deviation of the distance after one step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepStat {
    /// 1-based step number (the distance after the robot's `step`-th action).
    pub step: usize,
    #[serde(deserialize_with = "nan_for_null")]
    pub mean_px: f64,
    #[serde(deserialize_with = "nan_for_null")]
    pub std_px: f64,
    /// Runs averaged.
    pub n: usize,
}

/// One imitation run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub demo: String,
    pub repeat: usize,
    /// TPS-RPM distance to the demonstration after each step, pixels.
    #[serde(deserialize_with = "nans_for_nulls")]
    pub distances_px: Vec<f64>,
    /// Steps whose pick missed the rope and was snapped onto it.
    pub snapped_steps: usize,
    /// Whether the final true rope state holds an overhand knot (knot trials; `None` elsewhere).
    pub knotted: Option<bool>,
}

/// Knot-tying success of one method (Fig. 6's table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KnotResult {
    pub method: String,
    pub trials: usize,
    pub successes: usize,
}

/// The evaluation repeated on another rope or table with the same model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeneralisationResult {
    /// e.g. "white_jute rope on green table".
    pub condition: String,
    pub rope: String,
    pub table: String,
    pub shapes: Vec<ShapeResult>,
}

/// Fig. 5: a demonstration's images above the robot's execution of it, with each action drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutionStrip {
    pub shape: String,
    pub method: String,
    pub image_size: ImageSize,
    /// `demo_images[t]` is the demonstration's `t`-th image (the start first).
    pub demo_images: Vec<Vec<u8>>,
    /// `robot_images[t]` is what the robot saw before its `t`-th action (then the final image).
    pub robot_images: Vec<Vec<u8>>,
    /// The robot's actions, `actions[t]` taken from `robot_images[t]`.
    pub actions: Vec<DrawnAction>,
}

/// An action as drawn: an arrow from the pick to the drop point, both in image pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DrawnAction {
    pub pick: PixelPoint,
    pub drop: PixelPoint,
}

/// Fig. 1: the model's predicted pick distribution over one image.
#[derive(Debug, Clone, PartialEq)]
pub struct PickHeatmap {
    pub title: String,
    pub image_size: ImageSize,
    /// The current image (`rgb8`).
    pub image: Vec<u8>,
    /// The goal image (`rgb8`), shown beside it.
    pub goal: Vec<u8>,
    /// `PICK_GRID × PICK_GRID` probabilities, row-major from the image's top-left cell.
    pub pick_probs: Vec<f32>,
    /// The action the model chose.
    pub chosen: DrawnAction,
}

/// Fig. 2: the model's image features of validation images, to be embedded in 2-D (t-SNE).
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureSample {
    /// e.g. the frame's episode and step.
    pub label: String,
    pub features: Vec<f32>,
    /// 32×32 `rgb8` thumbnail drawn at the embedded point.
    pub thumbnail: Vec<u8>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_nan_distance_survives_the_json_round_trip() {
        let run = RunRecord {
            demo: "d".into(),
            repeat: 0,
            distances_px: vec![1.5, f64::NAN],
            snapped_steps: 0,
            knotted: None,
        };
        let back: RunRecord = serde_json::from_str(&serde_json::to_string(&run).unwrap()).unwrap();
        assert_eq!(back.distances_px[0], 1.5);
        assert!(back.distances_px[1].is_nan());
    }
}
