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
    /// How often the TPS-RPM baseline, shown the demonstration's own image pairs, picks within one
    /// grid cell of the demonstrator: low means the demonstrator does not share the baseline's rule.
    #[serde(default)]
    pub coupling: Option<PickCoupling>,
}

/// The TPS-RPM baseline's picks against the demonstrator's, on the demonstrations' own steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PickCoupling {
    /// Demonstration steps compared (the baseline acted on every one).
    pub steps: usize,
    /// Of those, steps where the baseline's pick cell is within one cell (Chebyshev) of the
    /// demonstrator's.
    pub within_one_cell: usize,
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
    /// Whether these are the held-out demonstrations (never looked at while tuning anything).
    #[serde(default)]
    pub held_out: bool,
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
    /// The same curve in the true state: mean distance between the rope's segment centres and the
    /// demonstration's, millimetres (simulator only; empty when the true state was not asked for).
    #[serde(default)]
    pub steps_mm: Vec<StepStatMm>,
    /// Whether this is a ceiling (what a perfect model would score under the same rules), not a
    /// method.
    #[serde(default)]
    pub ceiling: bool,
}

/// Each run's distance after its own last step, over the runs: demonstrations of one shape differ
/// in length, so the last step of the longest is not every run's last.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FinalStat {
    pub mean_px: f64,
    pub std_px: f64,
    /// NaN when no run measured the true state.
    pub mean_mm: f64,
    pub std_mm: f64,
    /// Runs with a finite final image distance.
    pub n: usize,
}

/// Mean and population standard deviation of the finite values (NaN, NaN, 0 for none).
pub(crate) fn mean_std(xs: impl Iterator<Item = f64>) -> (f64, f64, usize) {
    let xs: Vec<f64> = xs.filter(|x| x.is_finite()).collect();
    if xs.is_empty() {
        return (f64::NAN, f64::NAN, 0);
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt(), xs.len())
}

impl FinalStat {
    /// The final distances of `runs`, or `None` when no run has one.
    pub fn of_runs<'a>(runs: impl Iterator<Item = &'a RunRecord> + Clone) -> Option<FinalStat> {
        let (mean_px, std_px, n) = mean_std(runs.clone().filter_map(|r| r.distances_px.last().copied()));
        let (mean_mm, std_mm, _) = mean_std(runs.filter_map(|r| r.distances_mm.last().copied()));
        (n > 0).then_some(FinalStat {
            mean_px,
            std_px,
            mean_mm,
            std_mm,
            n,
        })
    }
}

impl MethodCurve {
    /// The runs' final distances, or `None` when no run has one.
    pub fn final_stat(&self) -> Option<FinalStat> {
        FinalStat::of_runs(self.runs.iter())
    }

    /// Steps whose pick missed the rope and was snapped onto it, and steps run, over all runs.
    pub fn snap_count(&self) -> (usize, usize) {
        let snapped = self.runs.iter().map(|r| r.snapped_steps).sum();
        let steps = self.runs.iter().map(|r| r.distances_px.len()).sum();
        (snapped, steps)
    }
}

/// Mean and (population) standard deviation of the true-state distance after one step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepStatMm {
    /// 1-based step number.
    pub step: usize,
    #[serde(deserialize_with = "nan_for_null")]
    pub mean_mm: f64,
    #[serde(deserialize_with = "nan_for_null")]
    pub std_mm: f64,
    pub n: usize,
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
    /// Mean distance between the rope's segment centres and the demonstration's after each step,
    /// millimetres (true state; empty when not measured).
    #[serde(default, deserialize_with = "nans_for_nulls")]
    pub distances_mm: Vec<f64>,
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
    /// Of those, trials on held-out demonstrations.
    #[serde(default)]
    pub held_out_trials: usize,
    #[serde(default)]
    pub held_out_successes: usize,
    /// Whether this is a ceiling rather than a method.
    #[serde(default)]
    pub ceiling: bool,
    /// The 95 % Wilson interval of the success rate, as written to `report.json` (absent in older
    /// reports; [`KnotResult::interval95`] computes it from the counts either way).
    #[serde(default)]
    pub interval95: Option<[f64; 2]>,
    /// Of the successes, how many were pulled (every one whose pull the simulator could run) and
    /// how many of those held (see [`crate::knot::pull`]); 0 in reports that predate the check.
    #[serde(default)]
    pub pull_checked: usize,
    #[serde(default)]
    pub pull_held: usize,
}

impl KnotResult {
    /// The 95 % Wilson score interval of the success rate.
    pub fn interval95(&self) -> (f64, f64) {
        wilson95(self.successes, self.trials)
    }
}

/// The two-sided 95 % quantile of the standard normal distribution (1.96), which every 95 %
/// interval of the evaluation and of the reproduce report is drawn with.
pub const Z95: f64 = 1.959_963_984_540_054;

/// The 95 % Wilson score interval of `successes` out of `trials` (`(0, 1)` for no trials): unlike
/// the normal approximation it stays inside [0, 1] and is sensible at 0 or all successes.
pub fn wilson95(successes: usize, trials: usize) -> (f64, f64) {
    if trials == 0 {
        return (0.0, 1.0);
    }
    let n = trials as f64;
    let p = successes.min(trials) as f64 / n;
    let z2 = Z95 * Z95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z95 / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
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
            distances_mm: vec![2.0],
            snapped_steps: 0,
            knotted: None,
        };
        let back: RunRecord = serde_json::from_str(&serde_json::to_string(&run).unwrap()).unwrap();
        assert_eq!(back.distances_px[0], 1.5);
        assert!(back.distances_px[1].is_nan());
        assert_eq!(back.distances_mm, [2.0]);
    }

    #[test]
    fn wilson_intervals_match_published_values() {
        // 19 of 50 (the paper's knot result): 0.259 to 0.518.
        let (lo, hi) = wilson95(19, 50);
        assert!((lo - 0.2586).abs() < 1e-3 && (hi - 0.5185).abs() < 1e-3, "{lo} {hi}");
        let (lo, hi) = wilson95(0, 20);
        assert!(lo == 0.0 && (hi - 0.1611).abs() < 1e-3, "{hi}");
        let (lo, hi) = wilson95(20, 20);
        assert!((lo - 0.8389).abs() < 1e-3 && hi == 1.0, "{lo}");
        assert_eq!(wilson95(0, 0), (0.0, 1.0));
    }

    #[test]
    fn the_final_distance_is_each_runs_own_last_step() {
        let run = |px: &[f64], mm: &[f64]| RunRecord {
            demo: "d".into(),
            repeat: 0,
            distances_px: px.to_vec(),
            distances_mm: mm.to_vec(),
            snapped_steps: 0,
            knotted: None,
        };
        let curve = MethodCurve {
            method: "m".into(),
            steps: Vec::new(),
            runs: vec![run(&[9.0, 2.0], &[5.0, 1.0]), run(&[4.0], &[3.0]), run(&[], &[])],
            failed: Vec::new(),
            steps_mm: Vec::new(),
            ceiling: false,
        };
        let f = curve.final_stat().unwrap();
        assert_eq!((f.mean_px, f.std_px, f.n), (3.0, 1.0, 2));
        assert_eq!((f.mean_mm, f.std_mm), (2.0, 1.0));
        let empty = MethodCurve {
            runs: Vec::new(),
            ..curve
        };
        assert!(empty.final_stat().is_none());
    }

    #[test]
    fn records_of_an_older_report_still_read() {
        let old = r#"{"demo":"d","repeat":1,"distances_px":[1.0],"snapped_steps":0,"knotted":null}"#;
        let run: RunRecord = serde_json::from_str(old).unwrap();
        assert!(run.distances_mm.is_empty());
        let knot: KnotResult = serde_json::from_str(r#"{"method":"m","trials":5,"successes":2}"#).unwrap();
        assert_eq!((knot.held_out_trials, knot.ceiling), (0, false));
    }
}
